"""End-to-end hierarchical matching (fmap_hier.pipeline, fmap_hier.match, Correspondence)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

import fmap_hier
from fmap_hier.correspondence import Correspondence, read_parameters
from fmap_hier.demo import bend, demo_pair
from fmap_hier.pipeline import PairOptions, evaluate_point_map, ground_truth, match_shapes
from fmap_hier.shape import ShapeOptions, prepare_shape
from matching.errors import MatchingError
from simplify.errors import MeshError, SimplificationError, StorageError

#: Mean geodesic error (× sqrt(area)) the demo pair must stay under: 1.5× the 0.0138 measured
#: with the defaults (2026-12-18); a left/right flip or a broken lift gives > 0.1.
DEMO_BOUND = 0.021
#: The same for each stage variant of test_pair_stage_variants_stay_accurate: 1.5× the measured
#: error (2026-12-18), but 0.08 without fine refinement (measured 0.0600; an earlier bound kept).
VARIANT_BOUNDS = {
    "zoomout_samples": 0.025,  # measured 0.0161
    "lift": 0.021,  # measured 0.0138
    "fine_refine": {"icp": 0.027, "none": 0.08},  # measured 0.0178, 0.0600
    "regularization": 0.021,  # measured 0.0138
    "init": 0.021,  # measured 0.0138
    "zoomout_final_iterations": 0.021,  # measured 0.0138
    "subcell_size": 0.021,  # measured 0.0138 (sub-cells of ≤ 2 of the 600 ~5-vertex cells)
}
#: The demo pair matched as a non-isometric one (wide-band init, fine-level BCICP polish):
#: 1.5× its measured 0.0139 (2026-12-18; ZoomOut's default path 0.0138).
NONISOMETRIC_BOUND = 0.021
#: The direct (coarse = 0) baseline of test_direct_matching_baseline: 1.5× its measured 0.0147.
DIRECT_BOUND = 0.022


@pytest.fixture(scope="module")
def demo():
    return demo_pair()


@pytest.fixture(scope="module")
def demo_result(demo, tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    corr = fmap_hier.match((demo.V1, demo.F1), (demo.V2, demo.F2),
                           gt=(demo.gt_source, demo.gt_target), cache_dir=cache)
    return corr, cache


def test_demo_pair_is_matched_within_the_bound(demo_result, demo):
    corr, _ = demo_result
    assert corr.p2p.shape == (demo.V2.shape[0],)
    assert corr.fmap.shape == (100, 100)
    assert corr.coarse_p2p.shape == (600,)
    assert corr.evaluation is not None
    assert corr.mean_geodesic_error < DEMO_BOUND
    for stage in ("prepare_source", "prepare_target", "fine_init", "coarse_match", "lift",
                  "fine_refine", "total"):
        assert stage in corr.timings


def test_second_match_reads_both_shapes_from_the_cache(demo_result, demo):
    corr, cache = demo_result
    x = prepare_shape((demo.V1, demo.F1), cache_dir=cache)
    y = prepare_shape((demo.V2, demo.F2), cache_dir=cache)
    assert x.from_cache and y.from_cache
    again = match_shapes(x, y)
    np.testing.assert_array_equal(again.p2p, corr.p2p)  # deterministic
    np.testing.assert_array_equal(again.fmap, corr.fmap)


def test_evaluate_point_map_is_the_evaluation_of_match(demo_result, demo):
    corr, _ = demo_result
    gt = (demo.gt_source, demo.gt_target)
    ev = evaluate_point_map(corr.p2p, demo.V1, demo.F1, gt, demo.V2.shape[0])
    assert ev.mean_error == corr.mean_geodesic_error
    np.testing.assert_array_equal(ev.errors, corr.evaluation.errors)
    # The truth itself scores 0 (each truth row maps the target vertex to its source vertex).
    perfect = corr.p2p.copy()
    perfect[demo.gt_target] = demo.gt_source
    assert evaluate_point_map(perfect, demo.V1, demo.F1, gt, demo.V2.shape[0]).mean_error == 0
    with pytest.raises(MatchingError, match="point map must have shape"):
        evaluate_point_map(corr.p2p[:-1], demo.V1, demo.F1, gt, demo.V2.shape[0])
    with pytest.raises(MatchingError, match="empty"):
        evaluate_point_map(corr.p2p, demo.V1, demo.F1, (demo.gt_source[:0], demo.gt_target[:0]),
                           demo.V2.shape[0])


@pytest.mark.parametrize("options", [
    {"zoomout_samples": "proxy"}, {"lift": "p2p"}, {"fine_refine": "icp"},
    {"fine_refine": "none", "n_probe": 0}, {"regularization": 1e-3}, {"init": "proxy"},
    {"zoomout_final_iterations": 2}, {"subcell_size": 2},
])
def test_pair_stage_variants_stay_accurate(demo_result, demo, options):
    _, cache = demo_result
    x = prepare_shape((demo.V1, demo.F1), cache_dir=cache)
    y = prepare_shape((demo.V2, demo.F2), cache_dir=cache)
    corr = match_shapes(x, y, PairOptions(**options), gt=(demo.gt_source, demo.gt_target))
    key = next(iter(options))
    bound = VARIANT_BOUNDS[key]
    bound = bound[options[key]] if isinstance(bound, dict) else bound
    assert corr.mean_geodesic_error < bound, corr.mean_geodesic_error
    for key, value in options.items():
        assert corr.parameters["pair"][key] == value


def test_subcells_only_split_large_proxy_cells(demo_result, demo):
    from fmap_hier.polish import source_subcells

    _, cache = demo_result
    x = prepare_shape((demo.V1, demo.F1), cache_dir=cache)
    cells = x.simplification.assignment  # 2,930 vertices in 600 cells
    assert source_subcells(x, PairOptions()) is None  # cells of ~5 ≤ 2 × 128: one level
    assert source_subcells(x, PairOptions(subcell_size=None)) is None
    sub = source_subcells(x, PairOptions(subcell_size=2))
    assert np.bincount(sub).max() <= 2
    parent = np.zeros(sub.max() + 1, dtype=np.int64)
    parent[sub] = cells
    np.testing.assert_array_equal(parent[sub], cells)  # nested in the proxy cells
    with pytest.raises(MatchingError, match="subcell_size"):
        PairOptions(subcell_size=1)


def test_fine_init_is_the_fine_map_restricted_to_the_proxies(demo_result, demo, monkeypatch):
    import fmap_hier.pipeline as pipeline
    from fmap_hier.lift import restrict_fmap
    from matching.api import fit_initial_map

    _, cache = demo_result
    x = prepare_shape((demo.V1, demo.F1), cache_dir=cache)
    y = prepare_shape((demo.V2, demo.F2), cache_dir=cache)
    seen = {}
    real = pipeline.match_meshes

    def spy(*args, **kwargs):
        seen["fmap_init"] = kwargs.get("fmap_init")
        return real(*args, **kwargs)

    monkeypatch.setattr(pipeline, "match_meshes", spy)
    match_shapes(x, y, PairOptions(fine_refine="none"))
    C_fine, _ = fit_initial_map(x.vertices, x.faces, x.fine, y.vertices, y.faces, y.fine,
                                k_init=20)
    expected = restrict_fmap(C_fine, x.simplification.fmap, y.simplification.fmap,
                             size=(20, 20))
    np.testing.assert_allclose(seen["fmap_init"], expected, atol=1e-12)
    # The restriction keeps the near-orthogonal init near-orthogonal (no blow-up).
    assert np.linalg.norm(expected, 2) < 1.5 * max(1.0, np.linalg.norm(C_fine, 2))
    match_shapes(x, y, PairOptions(init="proxy", fine_refine="none"))
    assert seen["fmap_init"] is None
    # Direct matching fits its own init on the fine meshes; the option is recorded as unused.
    dx = prepare_shape((demo.V1, demo.F1), k=30, coarse=0, cache=False)
    dy = prepare_shape((demo.V2, demo.F2), k=30, coarse=0, cache=False)
    corr = match_shapes(dx, dy, PairOptions(fine_refine="none"))
    assert seen["fmap_init"] is None and corr.parameters["pair"]["init"] is None


def test_correspondence_round_trip(tmp_path, demo_result):
    corr, _ = demo_result
    path = corr.save(tmp_path / "pair.h5")
    back = Correspondence.load(path)
    np.testing.assert_array_equal(back.p2p, corr.p2p)
    np.testing.assert_array_equal(back.fmap, corr.fmap)
    np.testing.assert_array_equal(back.coarse_p2p, corr.coarse_p2p)
    np.testing.assert_array_equal(back.coarse_fmap, corr.coarse_fmap)
    assert back.parameters == corr.parameters
    assert back.mean_geodesic_error == pytest.approx(corr.mean_geodesic_error)
    np.testing.assert_array_equal(back.evaluation.errors, corr.evaluation.errors)
    assert (back.source_hash, back.target_hash) == (corr.source_hash, corr.target_hash)
    with h5py.File(path) as fh:  # readable with h5py alone, documented names
        assert fh.attrs["format"] == "fmap-hier/correspondence"
        assert fh["p2p"].dtype == np.int64 and fh["fmap"].shape == (100, 100)
        assert "coarse/fmap" in fh and "coarse/p2p" in fh
        assert fh.attrs["mean_geodesic_error"] > 0
    assert read_parameters(path)["source_hash"] == corr.source_hash
    assert read_parameters(tmp_path / "missing.h5") is None
    assert not [p for p in tmp_path.iterdir() if "tmp" in p.name]


def test_load_rejects_other_files(tmp_path):
    bad = tmp_path / "bad.h5"
    with h5py.File(bad, "w") as fh:
        fh.attrs["format"] = "something-else"
    with pytest.raises(StorageError, match="not a"):
        Correspondence.load(bad)
    with pytest.raises(StorageError, match="no such"):
        Correspondence.load(tmp_path / "nope.h5")
    (tmp_path / "text.h5").write_text("hello")
    with pytest.raises(StorageError, match="is not an HDF5 file"):
        Correspondence.load(tmp_path / "text.h5")
    with pytest.raises(StorageError, match="not a regular file"):
        Correspondence.load(tmp_path)
    # an HDF5 file of the right format whose datasets are missing: named, as this kind of file
    with h5py.File(bad, "w") as fh:
        fh.attrs["format"] = "fmap-hier/correspondence"
        fh.attrs["format_version"] = 1
    with pytest.raises(StorageError, match="bad.h5"):
        Correspondence.load(bad)


def test_direct_matching_baseline(demo, tmp_path):
    corr = fmap_hier.match((demo.V1, demo.F1), (demo.V2, demo.F2),
                           shape=ShapeOptions(coarse=0, k=40),
                           gt=(demo.gt_source, demo.gt_target), cache_dir=tmp_path)
    assert corr.coarse_p2p is None and corr.coarse_fmap is None
    assert corr.fmap.shape == (40, 40)
    assert corr.parameters["refine_used"] == "zoomout"
    assert corr.mean_geodesic_error < DIRECT_BOUND


def test_paths_and_arrays_give_the_same_shape(tmp_path):
    from fmap_hier.demo import example_mesh_path
    from simplify.mesh_io import read_mesh

    a = prepare_shape(example_mesh_path(), k=20, coarse=100, cache=False)
    b = prepare_shape(read_mesh(example_mesh_path()), k=20, coarse=100, cache=False)
    assert a.name == "spot" and b.name == "mesh"
    assert a.mesh_hash == b.mesh_hash and a.key == b.key
    np.testing.assert_array_equal(a.simplification.assignment, b.simplification.assignment)


def test_bad_inputs_are_clear_errors(tmp_path, demo):
    with pytest.raises(MeshError, match="not found"):
        prepare_shape(tmp_path / "missing.off")
    with pytest.raises(MeshError, match="input mesh not found.*'not a pair'"):
        prepare_shape("not a pair")
    with pytest.raises(SimplificationError, match="cannot hold"):
        prepare_shape((demo.V1, demo.F1), k=100, coarse=50, cache=False)
    with pytest.raises(SimplificationError, match="not below"):
        prepare_shape((demo.V1, demo.F1), k=10, coarse=5000, cache=False)
    with pytest.raises(MatchingError, match="refine"):
        PairOptions(refine="magic")
    with pytest.raises(MatchingError, match="k_lift"):
        PairOptions(k_lift=0)
    with pytest.raises(MatchingError, match="zoomout_samples"):
        PairOptions(zoomout_samples="some")
    with pytest.raises(MatchingError, match="n_probe"):
        PairOptions(n_probe=-1)
    with pytest.raises(MatchingError, match="zoomout_final_iterations"):
        PairOptions(zoomout_final_iterations=-1)
    with pytest.raises(MatchingError, match="unknown init"):
        PairOptions(init="coarse")
    with pytest.raises(MatchingError, match="equal size"):
        ground_truth("identity", 10, 11)
    with pytest.raises(MatchingError, match="exceed"):
        ground_truth((np.array([0, 20]), np.array([0, 1])), 10, 10)
    x = prepare_shape((demo.V1, demo.F1), k=20, coarse=100, cache=False)
    y = prepare_shape((demo.V2, demo.F2), k=30, coarse=100, cache=False)
    with pytest.raises(MatchingError, match="different k"):
        match_shapes(x, y)
    # Descriptors of different kinds cannot be compared: a clear error, not a wrong map.
    hks = prepare_shape((demo.V2, demo.F2), k=30, coarse=0, descriptor="hks", cache=False)
    wks = prepare_shape((demo.V1, demo.F1), k=30, coarse=0, cache=False)
    with pytest.raises(MatchingError, match="different descriptor options"):
        match_shapes(wks, hks)


def test_bend_is_nearly_isometric():
    from fmap_hier.demo import example_mesh_path
    from simplify.mesh_io import read_mesh
    from simplify.operators import face_areas

    V, F = read_mesh(example_mesh_path())
    B = bend(V, angle=0.9)
    assert not np.allclose(B, V)
    ratio = face_areas(B, F).sum() / face_areas(V, F).sum()
    assert abs(ratio - 1) < 0.05


def test_precomputed_init_terms_give_the_same_match(demo, monkeypatch):
    # The shapes' fine-init terms are exactly what the pair stage computes without them.
    import dataclasses

    import fmap_hier.pipeline as pipeline

    opts = {"k": 30, "coarse": 200, "cache": False}
    x = prepare_shape((demo.V1, demo.F1), **opts)
    y = prepare_shape((demo.V2, demo.F2), **opts)
    assert x.init_terms is not None and y.init_terms is not None
    given = []
    fit = pipeline.fit_initial_map

    def spy(*args, **kw):
        given.append(kw.get("terms") is not None)
        return fit(*args, **kw)

    monkeypatch.setattr(pipeline, "fit_initial_map", spy)
    with_terms = match_shapes(x, y)
    without = match_shapes(dataclasses.replace(x, init_terms=None),
                           dataclasses.replace(y, init_terms=None))
    other_k = match_shapes(x, y, PairOptions(k_init=16))     # terms are for k_init = 20
    threaded = match_shapes(x, y, PairOptions(threads=2))    # terms were made with 1 thread
    # each match fits three maps for the orientation search (the demo's shapes both have a
    # self-symmetry): X → Y, Y → X and the 14 × 14 X → Y (from the terms' leading blocks)
    assert x.symmetry is not None and y.symmetry is not None
    assert given == [True] * 3 + [False] * 9
    assert threaded.p2p.shape == with_terms.p2p.shape
    np.testing.assert_array_equal(with_terms.fmap, without.fmap)
    np.testing.assert_array_equal(with_terms.p2p, without.p2p)
    np.testing.assert_array_equal(with_terms.coarse_p2p, without.coarse_p2p)
    assert other_k.p2p.shape == with_terms.p2p.shape
    import fmap_hier.shape as shape_module

    assert shape_module.FINE_INIT_K == PairOptions().k_init


@pytest.mark.parametrize("coarse", [0, 200])
def test_precomputed_zoomout_samples_give_the_same_match(demo, monkeypatch, coarse):
    # The per-shape farthest-point samples are exactly those ZoomOut would draw: the same
    # correspondence, and no sampling in the pair stage.
    import dataclasses
    import importlib

    import fmap_hier.shape as shape_module

    monkeypatch.setattr(shape_module, "FINE_SAMPLES_COUNT", 1000)  # both demo meshes are larger
    opts = {"k": 30, "coarse": coarse, "cache": False}
    x = prepare_shape((demo.V1, demo.F1), **opts)
    y = prepare_shape((demo.V2, demo.F2), **opts)
    assert x.fine_samples.shape == y.fine_samples.shape == (1000,)
    zoomout_module = importlib.import_module("matching.zoomout")
    calls = []
    fps = zoomout_module.farthest_point_sampling

    def counting(*args, **kw):
        calls.append(args[1])
        return fps(*args, **kw)

    pair = PairOptions(zoomout_samples=1000)
    monkeypatch.setattr(zoomout_module, "farthest_point_sampling", counting)
    cached = match_shapes(x, y, pair)
    assert calls == []
    # a shape without samples draws them itself (PreparedShape lives in fmap_hier.shape_data)
    monkeypatch.setattr(importlib.import_module("fmap_hier.shape_data"),
                        "farthest_point_sampling", counting)
    fresh = match_shapes(dataclasses.replace(x, fine_samples=None, fine_sample_masses=None),
                         dataclasses.replace(y, fine_samples=None, fine_sample_masses=None),
                         pair)
    assert len(calls) == 2  # drawn on the fly for both shapes
    np.testing.assert_array_equal(cached.p2p, fresh.p2p)
    np.testing.assert_array_equal(cached.fmap, fresh.fmap)
    # the shape's sample masses are the Voronoi masses ZoomOut computes, used only for the
    # precomputed samples' settings
    from matching.zoomout import voronoi_masses

    np.testing.assert_array_equal(
        y.fine_sample_masses, voronoi_masses(y.fine.evecs[:, :20], y.fine_samples, y.fine.mass))
    assert y.zoomout_sample_masses(20, 1000) is y.fine_sample_masses
    assert y.zoomout_sample_masses(20, 900) is None and y.zoomout_sample_masses(15, 1000) is None
    # other sample counts are drawn on the fly, not read from the shape
    assert np.array_equal(x.zoomout_samples(20, 1000), x.fine_samples)
    assert x.zoomout_samples(20, 900).shape == (900,)
    # and the precomputed samples are exactly what zoomout draws itself from a 20 × 20 start
    from matching import zoomout
    from matching.api import match_meshes

    C0 = cached.fmap[:20, :20]
    phi_x, phi_y, m_y = x.fine.evecs, y.fine.evecs, y.fine.mass
    own = zoomout(C0, phi_x, phi_y, m_y, k_final=30, step=2, subsample=1000)
    given = zoomout(C0, phi_x, phi_y, m_y, k_final=30, step=2,
                    subsample=(x.fine_samples, y.fine_samples))
    np.testing.assert_array_equal(own.fmap_12, given.fmap_12)
    np.testing.assert_array_equal(own.p2p_21, given.p2p_21)
    weighted = zoomout(C0, phi_x, phi_y, m_y, k_final=30, step=2,
                       subsample=(x.fine_samples, y.fine_samples),
                       sample_masses=y.fine_sample_masses)
    np.testing.assert_array_equal(own.fmap_12, weighted.fmap_12)
    if coarse == 0:
        # PairOptions' zoomout_final_iterations (0), not match_meshes's default (2)
        kw = {"k": 30, "spectrum1": x.fine, "spectrum2": y.fine, "zoomout_final_iterations": 0}
        a = match_meshes(x.vertices, x.faces, y.vertices, y.faces, zoomout_samples=1000, **kw)
        b = match_meshes(x.vertices, x.faces, y.vertices, y.faces,
                         zoomout_samples=(x.fine_samples, y.fine_samples), **kw)
        np.testing.assert_array_equal(a.p2p_21, b.p2p_21)
        np.testing.assert_array_equal(a.p2p_21, cached.p2p)


def test_the_pair_kind_is_told_by_the_spectra_and_recorded(demo_result, demo, tmp_path,
                                                           monkeypatch):
    import fmap_hier.pipeline as pipeline

    corr, cache = demo_result
    # The demo's bend is nearly isometric: matched as such, and recorded.
    assert corr.isometry["kind"] == "near-isometric" and not corr.isometry["forced"]
    assert 0 <= corr.isometry["spectral_distortion"] < 0.2
    back = Correspondence.load(corr.save(tmp_path / "pair.h5"))
    assert back.isometry == corr.isometry
    # Forced non-isometric: the wide-band initial map at k_init_nonisometric and the fine-level
    # BCICP polish instead of ZoomOut.
    x = prepare_shape((demo.V1, demo.F1), cache_dir=cache)
    y = prepare_shape((demo.V2, demo.F2), cache_dir=cache)
    seen = {}
    real_fit = pipeline.fit_initial_map

    def spy(*args, **kwargs):
        seen.update(kwargs)
        return real_fit(*args, **kwargs)

    monkeypatch.setattr(pipeline, "fit_initial_map", spy)
    noniso = match_shapes(x, y, PairOptions(pair_kind="non-isometric"),
                          gt=(demo.gt_source, demo.gt_target))
    assert noniso.isometry["kind"] == "non-isometric" and noniso.isometry["forced"]
    assert (seen["k_init"], seen["n_descr"], seen["subsample"]) == (30, 50, 10)
    assert seen["terms"] is None  # the shapes' cached terms are for their own descriptors
    assert noniso.coarse_fmap is not None and "fine_refine" in noniso.timings
    assert noniso.isometry["fine_refine"] == "bcicp" and noniso.fmap.shape == (50, 50)
    # still a correct map of this (isometric) pair
    assert noniso.mean_geodesic_error < NONISOMETRIC_BOUND, noniso.mean_geodesic_error
    # without the fine polish: the bound of fine_refine="none"
    bare = match_shapes(x, y, PairOptions(pair_kind="non-isometric",
                                          fine_refine_nonisometric="none"),
                        gt=(demo.gt_source, demo.gt_target))
    assert bare.isometry["fine_refine"] == "none" and bare.fmap.shape == (20, 20)
    assert bare.mean_geodesic_error < VARIANT_BOUNDS["fine_refine"]["none"]
    # Direct matching of a non-isometric pair: the fine-level BCICP instead of ZoomOut.
    dx = prepare_shape((demo.V1, demo.F1), k=40, coarse=0, cache_dir=cache)
    dy = prepare_shape((demo.V2, demo.F2), k=40, coarse=0, cache_dir=cache)
    direct = match_shapes(dx, dy, PairOptions(pair_kind="non-isometric"),
                          gt=(demo.gt_source, demo.gt_target))
    assert direct.isometry["fine_refine"] == "bcicp" and direct.fmap.shape == (40, 40)
    assert direct.mean_geodesic_error < NONISOMETRIC_BOUND, direct.mean_geodesic_error
    with pytest.raises(MatchingError, match="pair_kind"):
        PairOptions(pair_kind="isometric")
    with pytest.raises(MatchingError, match="fine_refine_nonisometric"):
        PairOptions(fine_refine_nonisometric="pmf")
    # the fine-level BCICP: the local smoothing refines a point map read off the initial map
    # (direct), not a lifted one; the iterations are the options'
    import fmap_hier.polish as polish

    calls = []
    real_bcicp = polish.bcicp_fine_refine

    def count(*args, **kwargs):
        calls.append((kwargs["n_iter"], kwargs["smoothing"]))
        return real_bcicp(*args, **kwargs)

    monkeypatch.setattr(polish, "bcicp_fine_refine", count)
    for iterations in (10, 2):
        for shapes in ((x, y), (dx, dy)):
            match_shapes(*shapes, PairOptions(pair_kind="non-isometric",
                                              fine_bcicp_iterations=iterations))
    assert PairOptions().fine_bcicp_iterations == 10
    assert calls == [(10, False), (10, True), (2, False), (2, True)]
    with pytest.raises(MatchingError, match="fine_bcicp_iterations"):
        PairOptions(fine_bcicp_iterations=-1)


@pytest.mark.parametrize("coarse", [600, 0])
def test_a_given_initial_map_is_refined_instead_of_the_fitted_one(demo, tmp_path, coarse):
    k = 100 if coarse else 40
    x = prepare_shape((demo.V1, demo.F1), k=k, coarse=coarse, cache_dir=tmp_path)
    y = prepare_shape((demo.V2, demo.F2), k=k, coarse=coarse, cache_dir=tmp_path)
    gt = (demo.gt_source, demo.gt_target)
    # The truth with a third of the target vertices sent to random source vertices.
    rng = np.random.default_rng(1)
    start = demo.gt_source.copy()
    hit = rng.random(start.size) < 1 / 3
    start[hit] = rng.integers(0, x.n_vertices, hit.sum())
    before = evaluate_point_map(start, x.vertices, x.faces, gt, y.n_vertices).mean_error
    corr = match_shapes(x, y, initial_map=start, gt=gt)
    assert corr.mean_geodesic_error < min(DEMO_BOUND if coarse else DIRECT_BOUND, before / 3)
    assert corr.orientation["search"] is None  # the given map's orientation is kept
    assert "fine_init" not in corr.timings
    with pytest.raises(MatchingError, match="one .* vertex per"):
        match_shapes(x, y, initial_map=start[:-1])
    with pytest.raises(MatchingError, match="point map"):
        match_shapes(x, y, initial_map=np.full_like(start, x.n_vertices))


def test_match_takes_its_options_whole(demo, tmp_path) -> None:
    # every field is reachable: a ShapeOptions field match() never had as a keyword
    shape = ShapeOptions(k=30, coarse=200, n_descr=40)
    corr = fmap_hier.match((demo.V1, demo.F1), (demo.V2, demo.F2), shape=shape,
                           pair=PairOptions(k_lift=10, zoomout_step=5), cache_dir=tmp_path)
    assert corr.parameters["shape"]["n_descr"] == 40
    assert corr.parameters["pair"]["k_lift"] == 10
    assert corr.parameters["pair"]["zoomout_step"] == 5
    with pytest.raises(MatchingError, match="shape must be a ShapeOptions"):
        fmap_hier.match((demo.V1, demo.F1), (demo.V2, demo.F2), shape={"k": 30})
    with pytest.raises(MatchingError, match="pair must be a PairOptions"):
        fmap_hier.match((demo.V1, demo.F1), (demo.V2, demo.F2), pair=ShapeOptions())


def test_prepare_shape_takes_options_or_keywords_not_both(demo, tmp_path) -> None:
    shape = prepare_shape((demo.V1, demo.F1), options=ShapeOptions(k=30, coarse=200,
                                                                   descr_subsample=10),
                          cache_dir=tmp_path)
    assert shape.options.descr_subsample == 10 and shape.options.k == 30
    with pytest.raises(SimplificationError, match="not both"):
        prepare_shape((demo.V1, demo.F1), options=ShapeOptions(k=30, coarse=200), k=30,
                      cache=False)
    with pytest.raises(SimplificationError, match="options must be a ShapeOptions"):
        prepare_shape((demo.V1, demo.F1), options={"k": 30}, cache=False)
