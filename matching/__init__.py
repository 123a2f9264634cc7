"""Functional-map matching between two triangle meshes (built in a later issue).

Conventions: a functional map ``C_12`` is a (k2, k1) array mapping coefficients of functions on
shape 1 to shape 2 in M-orthonormal eigenbases; a point map ``p2p_21`` has length n2 and gives,
for each vertex of shape 2, a vertex of shape 1.
"""
