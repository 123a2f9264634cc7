"""The orientation search in the application: per-shape symmetry (cached), the pair file's
orientation record, the suspect flag, the command line."""

from __future__ import annotations

import json
import warnings

import h5py
import numpy as np
import pytest
from meshes import bilateral_creature_pair, chiral_blob, write_off

from fmap_hier import cache as shape_cache
from fmap_hier.cli import main
from fmap_hier.correspondence import Correspondence
from fmap_hier.pair_records import orientation_record
from fmap_hier.pipeline import PairOptions, match_shapes
from fmap_hier.shape import prepare_shape
from matching.errors import MatchingError, MirroredMapWarning

SHAPE = {"k": 40, "coarse": 400}


@pytest.fixture(scope="module")
def creatures():
    """(V, F) of the creature, of a bent copy (identity truth) and the exact mirror map."""
    return bilateral_creature_pair()


@pytest.fixture(scope="module")
def prepared(creatures, tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    src, tgt, _ = creatures
    return (prepare_shape(src, name="creature", cache_dir=cache, **SHAPE),
            prepare_shape(tgt, name="bent", cache_dir=cache, **SHAPE), cache)


def test_each_shape_carries_its_symmetry_and_the_cache_keeps_it(prepared, creatures):
    x, y, cache = prepared
    assert x.symmetry is not None and x.symmetry.accepted
    assert x.symmetry.p2p.shape == (SHAPE["coarse"],)  # on the proxy
    assert "symmetry" in x.timings
    again = prepare_shape(creatures[0], name="creature", cache_dir=cache, **SHAPE)
    assert again.from_cache
    np.testing.assert_array_equal(again.symmetry.p2p, x.symmetry.p2p)
    assert again.symmetry.descriptor_residual == x.symmetry.descriptor_residual


def test_the_proxys_symmetry_maps_each_proxy_vertex_near_its_mirror(prepared, creatures):
    """Fitted on the fine mesh and carried to the proxy (shape._self_symmetry): each proxy
    vertex goes where the exact mirror sends the fine vertices merged into it."""
    x, _, _ = prepared
    (V, _), _, mirror = creatures
    U = x.unit_vertices
    reps = x.proxy_representatives()
    images = reps[x.symmetry.p2p]  # a fine vertex in each image cell
    error = np.linalg.norm(U[images] - U[mirror[reps]], axis=1)
    # mean and largest distance from the true mirror image, against the proxy's mean edge
    s = x.simplification
    edges = np.concatenate([s.faces[:, [0, 1]], s.faces[:, [1, 2]], s.faces[:, [2, 0]]])
    edge = np.linalg.norm(U[reps[edges[:, 0]]] - U[reps[edges[:, 1]]], axis=1).mean()
    assert error.mean() < 0.5 * edge and error.max() < 3 * edge


def test_the_proxys_symmetry_starts_from_the_fine_meshs_fits_and_signs(creatures,
                                                                      monkeypatch):
    from fmap_hier import shape as shape_module
    from fmap_hier.lift import restrict_fmap
    from matching.symmetry import reversing_fits, sign_starts

    seen = {}
    real = shape_module.self_symmetry

    def spy(*args, **kwargs):
        seen["starts"] = kwargs["starts"]
        return real(*args, **kwargs)

    monkeypatch.setattr(shape_module, "self_symmetry", spy)
    x = prepare_shape(creatures[0], cache=False, **SHAPE)
    fits = reversing_fits(x.init_terms, x.fine.evals, x.fine.evecs, x.fine.mass)
    signs = sign_starts(x.init_terms.coefficients, x.fine.evals)
    assert signs and len(seen["starts"]) == len(fits) + len(signs)
    for start, fit in zip(seen["starts"], fits + signs, strict=True):
        np.testing.assert_allclose(
            start, restrict_fmap(fit, x.simplification.fmap, x.simplification.fmap,
                                 size=(min(len(fit), 20),) * 2), rtol=0, atol=1e-12)
    direct = prepare_shape(creatures[0], cache=False, k=40, coarse=0)
    assert direct.symmetry is not None and seen["starts"] is None  # fitted on the fine mesh


def test_a_bad_stored_symmetry_makes_the_file_a_miss(creatures, tmp_path):
    x = prepare_shape(creatures[0], cache_dir=tmp_path, **SHAPE)
    (path,) = tmp_path.glob("*.h5")
    with h5py.File(path, "r+") as fh:
        del fh["symmetry"]
        fh.create_dataset("symmetry", data=np.full(SHAPE["coarse"], 10**6, dtype=np.int64))
        for name in shape_cache.SYMMETRY_FIELDS:
            fh["symmetry"].attrs[name] = 0.0
        fh.attrs["checksum"] = shape_cache.checksum(fh)
    with pytest.warns(shape_cache.CacheWarning, match="point map values must lie in"):
        rebuilt = prepare_shape(creatures[0], cache_dir=tmp_path, **SHAPE)
    assert not rebuilt.from_cache
    np.testing.assert_array_equal(rebuilt.symmetry.p2p, x.symmetry.p2p)


def test_a_shape_without_symmetry_gets_none_and_no_search(tmp_path):
    V, F = chiral_blob(level=4)
    x = prepare_shape((V, F), name="chiral", cache=False, **SHAPE)
    assert x.symmetry is None
    corr = match_shapes(x, x, PairOptions())
    assert corr.orientation["search"] is None and corr.orientation["source_symmetry"] is False
    off = match_shapes(x, x, PairOptions(symmetry=False))
    np.testing.assert_array_equal(corr.p2p, off.p2p)  # nothing changes without a symmetry


def test_the_pair_records_its_orientation_and_the_file_keeps_it(prepared, tmp_path):
    x, y, _ = prepared
    n = x.n_vertices
    corr = match_shapes(x, y, PairOptions(), gt=(np.arange(n), np.arange(n)))
    record = corr.orientation
    assert set(record) == {"score", "suspect", "source_symmetry", "target_symmetry", "search",
                           "mirror_check"}
    assert record["score"] > 0.9 and not record["suspect"]
    assert record["source_symmetry"] and record["target_symmetry"]
    assert record["search"]["choice"] in record["search"]["scores"]
    assert record["mirror_check"] is None  # near-isometric: the search chose
    assert "coarse_orientation_search" in corr.timings
    assert corr.parameters["pair"]["symmetry"] is True
    loaded = Correspondence.load(corr.save(tmp_path / "pair.h5"))
    assert loaded.orientation == record
    scores = record["search"]["scores"]
    assert "init 14×14" in scores and "reverse" in scores  # both directions, two sizes
    assert record["search"]["reverse_choice"] is not None
    one_size = match_shapes(x, y, PairOptions(k_init_search=None)).orientation["search"]
    assert not any(name.startswith("init") for name in one_size["scores"])
    with pytest.raises(MatchingError, match="k_init_search"):
        PairOptions(k_init_search=1)
    with pytest.raises(MatchingError, match="k_search"):
        PairOptions(k_search=1)
    off = match_shapes(x, y, PairOptions(symmetry=False), gt=(np.arange(n), np.arange(n)))
    assert off.orientation["search"] is None and off.parameters["pair"]["symmetry"] is False
    # the search keeps the direct map here: measured 0.0773 against 0.0770 without it
    assert corr.mean_geodesic_error <= 1.02 * off.mean_geodesic_error


def test_large_matched_meshes_search_with_the_source_symmetry_only(prepared, monkeypatch):
    import fmap_hier.pipeline as pipeline

    x, y, _ = prepared
    monkeypatch.setattr(pipeline, "SEARCH_EXTRAS_MAX_VERTICES", 10)  # below the proxies
    search = match_shapes(x, y, PairOptions()).orientation["search"]
    assert search["reverse_choice"] is None
    assert not any(name.startswith(("init", "reverse", "commuted")) for name in search["scores"])


def test_non_isometric_pairs_are_not_searched(prepared):
    """The search's choice ranks an isometry's candidates; a non-isometric pair keeps its own
    map, still scored and flagged (docs/benchmarks.md: the search cost gorilla -> man pairs)."""
    x, y, _ = prepared
    corr = match_shapes(x, y, PairOptions(pair_kind="non-isometric"))
    assert corr.orientation["search"] is None and "score" in corr.orientation
    assert x.symmetry is not None and y.symmetry is not None


def test_direct_matching_searches_on_the_fine_meshes(creatures):
    src, tgt, _ = creatures
    x = prepare_shape(src, cache=False, k=40, coarse=0)
    y = prepare_shape(tgt, cache=False, k=40, coarse=0)
    assert x.symmetry is not None and x.symmetry.p2p.shape == (x.n_vertices,)
    corr = match_shapes(x, y, PairOptions())
    assert corr.orientation["search"] is not None and "orientation_search" in corr.timings


def test_a_mirrored_map_is_flagged_suspect(prepared, creatures):
    x, y, _ = prepared
    mirror = creatures[2]
    with pytest.warns(MirroredMapWarning, match="probably mirrored in part"):
        record = orientation_record(x, y, mirror, None)
    assert record["suspect"] is True and record["score"] == 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error", MirroredMapWarning)
        assert orientation_record(x, y, np.arange(x.n_vertices), None)["suspect"] is False


def test_command_line_reports_and_switches_the_search(creatures, tmp_path, capsys):
    (V1, F1), (V2, F2), _ = creatures
    a, b = write_off(tmp_path / "a.off", V1, F1), write_off(tmp_path / "b.off", V2, F2)
    common = [str(a), str(b), "--coarse", "400", "--k", "40", "--cache-dir",
              str(tmp_path / "cache"), "--gt", "identity"]
    assert main(["match", *common, "-o", str(tmp_path / "on.h5"), "--json"]) == 0
    on = json.loads(capsys.readouterr().out)
    assert on["orientation"]["search"] is not None and on["parameters"]["pair"]["symmetry"]
    assert main(["match", *common, "-o", str(tmp_path / "off.h5"), "--no-symmetry"]) == 0
    text = capsys.readouterr().out
    assert "orientation:  score" in text and "searched" not in text
    assert Correspondence.load(tmp_path / "off.h5").parameters["pair"]["symmetry"] is False
