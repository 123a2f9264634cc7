"""The errors modules: one per package, every error a FmapHierError, old homes kept."""

from __future__ import annotations

import inspect

import pytest

import fmap_hier.errors
import matching.errors
import simplify.errors
from fmap_hier.shape import ShapeOptions


@pytest.mark.parametrize("module", [simplify.errors, matching.errors, fmap_hier.errors])
def test_every_error_derives_from_the_project_base(module) -> None:
    classes = [c for _, c in inspect.getmembers(module, inspect.isclass)
               if c.__module__ == module.__name__]
    assert classes
    for cls in classes:
        if not issubclass(cls, Exception) or issubclass(cls, Warning):
            continue  # Fix (a fix's description), the warnings
        assert issubclass(cls, simplify.errors.FmapHierError), cls


def test_the_application_module_names_every_error_of_the_layers_below() -> None:
    for module in (simplify.errors, matching.errors):
        for name, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == module.__name__ and issubclass(cls, Exception) \
                    and not issubclass(cls, Warning):
                assert getattr(fmap_hier.errors, name) is cls, name


def test_old_homes_name_the_same_classes() -> None:
    import fmap_hier.cache
    import fmap_hier.dataset
    import matching.knn
    import matching.symmetry
    import simplify.spectral_distances

    assert matching.knn.MatchingError is matching.errors.MatchingError
    assert matching.symmetry.MirroredMapWarning is matching.errors.MirroredMapWarning
    assert simplify.spectral_distances.SpectralDistanceError is \
        simplify.errors.SpectralDistanceError
    assert fmap_hier.dataset.DatasetError is fmap_hier.errors.DatasetError
    assert fmap_hier.cache.CacheWarning is fmap_hier.errors.CacheWarning


def test_a_bad_descriptor_name_is_a_matching_error() -> None:
    with pytest.raises(matching.errors.MatchingError, match="unknown descriptor 'x'"):
        ShapeOptions(descriptor="x")
