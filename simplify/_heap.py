"""Indexed binary min-heap over edge ids, keyed by e_cost (ties broken by edge id); numba kernels.

``heap`` holds edge ids, ``hpos`` the position of each edge in the heap (or -1), ``key`` the
queue keys (:attr:`simplify._kernel_state.State.e_cost`); used by the greedy loop of
:mod:`simplify._collapse` and by :mod:`simplify.engine`.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, inline="always")
def _less(key, e1, e2):
    k1 = key[e1]
    k2 = key[e2]
    return k1 < k2 or (k1 == k2 and e1 < e2)


@njit(cache=True)
def _sift_up(heap, hpos, key, i):
    e = heap[i]
    while i > 0:
        p = (i - 1) >> 1
        q = heap[p]
        if _less(key, e, q):
            heap[i] = q
            hpos[q] = i
            i = p
        else:
            break
    heap[i] = e
    hpos[e] = i


@njit(cache=True)
def _sift_down(heap, hpos, key, size, i):
    e = heap[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and _less(key, heap[c + 1], heap[c]):
            c += 1
        q = heap[c]
        if _less(key, q, e):
            heap[i] = q
            hpos[q] = i
            i = c
        else:
            break
    heap[i] = e
    hpos[e] = i


@njit(cache=True)
def _heap_fix(heap, hpos, key, size, e):
    i = hpos[e]
    _sift_up(heap, hpos, key, i)
    _sift_down(heap, hpos, key, size, hpos[e])


@njit(cache=True)
def _heap_remove(heap, hpos, key, size, e):
    """Remove edge e from the heap; returns the new size."""
    i = hpos[e]
    if i < 0:
        return size
    last = heap[size - 1]
    size -= 1
    hpos[e] = -1
    if i < size:
        heap[i] = last
        hpos[last] = i
        _sift_up(heap, hpos, key, i)
        _sift_down(heap, hpos, key, size, hpos[last])
    return size


@njit(cache=True)
def heap_build_from(heap, hpos, key, size):
    """Restore the heap property of heap[:size] after keys changed in place."""
    for i in range(size // 2 - 1, -1, -1):
        _sift_down(heap, hpos, key, size, i)
