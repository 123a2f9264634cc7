"""Errors speak the interface they are raised through (issue 14, item 3).

The command line names its own options (``--repair``), never a Python keyword
(``repair=True``); ``str()`` of the same error names the keyword. Every fixable input error is
run through :func:`fmap_hier.cli.main`, and two scans keep a keyword-only message from coming
back: one over the raise sites of the three packages, one over every fix they register.
"""

from __future__ import annotations

import ast
import pickle
import re
from pathlib import Path

import numpy as np
import pytest
from meshes import icosphere

from fmap_hier.cli import build_parser, main
from fmap_hier.commands import COMMANDS
from fmap_hier.commands._common import OptionSpelling
from fmap_hier.shape import REPAIR, load_mesh
from simplify.errors import Fix, MeshError, SimplificationError
from simplify.mesh_io import write_mesh
from simplify.validation import validate_mesh

REPO = Path(__file__).resolve().parents[2]
#: The three packages' source folders.
PACKAGE_DIRS = tuple(REPO / name for name in ("fmap_hier", "matching", "simplify"))
#: A Python keyword argument in a message: ``name=`` (not ``==``, ``<=``, ``>=``, ``!=``).
KEYWORD = re.compile(r"\b[A-Za-z_]\w*=(?!=)")

# ---------------------------------------------------------------------------------------------
# the defects of validate_mesh that the repair fixes, one small mesh each
# ---------------------------------------------------------------------------------------------


def _sphere() -> tuple[np.ndarray, np.ndarray]:
    return icosphere(2)  # 162 vertices, 320 faces


def _unreferenced(V, F):
    return np.vstack([V, [[5.0, 5.0, 5.0]]]), F


def _nan(V, F):
    V = V.copy()
    V[3, 1] = np.nan
    return V, F


def _collapsed(V, F):
    return V, np.vstack([F, [[F[0, 0], F[0, 0], F[0, 1]]]])


def _duplicate(V, F):
    return V, np.vstack([F, F[5]])


def _degenerate(V, F):
    a, b = F[0, :2]
    return np.vstack([V, (V[a] + V[b]) / 2]), np.vstack([F, [[a, len(V), b]]])


def _nonmanifold_edge(V, F):
    a, b = F[0, :2]
    return np.vstack([V, (V[a] + V[b]) * 0.7]), np.vstack([F, [[a, b, len(V)]]])


def _nonmanifold_vertex(V, F):
    n = len(V)
    return np.vstack([V, V[0] * 1.5 + [0.2, 0, 0], V[0] * 1.5 - [0.2, 0, 0]]), \
        np.vstack([F, [[0, n, n + 1]]])


def _misoriented(V, F):
    F = F.copy()
    F[7] = F[7, ::-1]
    return V, F


#: defect name -> (mesh maker, what validate_mesh says).
DEFECTS = {
    "unreferenced": (_unreferenced, "vertices not used by any face"),
    "nan": (_nan, "NaN or infinite coordinates"),
    "collapsed": (_collapsed, "faces using the same vertex twice"),
    "duplicate": (_duplicate, "duplicate faces"),
    "degenerate": (_degenerate, r"degenerate \(zero-area\) faces"),
    "nonmanifold-edge": (_nonmanifold_edge, "non-manifold edges"),
    "nonmanifold-vertex": (_nonmanifold_vertex, "non-manifold vertices"),
    "orientation": (_misoriented, "inconsistent face orientation"),
}


@pytest.fixture(scope="module")
def meshes(tmp_path_factory) -> dict[str, Path]:
    """A folder with ``clean.off``, ``small.off`` and ``<defect>.off`` for every defect."""
    folder = tmp_path_factory.mktemp("defects")
    V, F = _sphere()
    write_mesh(folder / "clean.off", V, F)
    write_mesh(folder / "small.off", *icosphere(1))  # 42 vertices
    for name, (make, _) in DEFECTS.items():
        Vd, Fd = make(V, F)
        # write_mesh refuses NaN coordinates: that file is written by hand.
        if np.isfinite(Vd).all():
            write_mesh(folder / f"{name}.off", Vd, Fd)
        else:
            rows = [f"{x!r} {y!r} {z!r}" for x, y, z in Vd.tolist()]
            faces = [f"3 {a} {b} {c}" for a, b, c in Fd.tolist()]
            (folder / f"{name}.off").write_text(
                "\n".join(["OFF", f"{len(Vd)} {len(Fd)} 0", *rows, *faces]) + "\n")
    return {p.stem: p for p in folder.glob("*.off")}


def _cli(argv, capsys) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _assert_speaks_cli(err: str, *flags: str) -> None:
    """``err`` names every flag and no Python keyword argument, and has no traceback."""
    for flag in flags:
        assert flag in err, (flag, err)
    assert not KEYWORD.search(err), err
    assert "Traceback" not in err


# ---------------------------------------------------------------------------------------------
# every fixable input error, through the command line
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("defect", sorted(DEFECTS))
def test_simplify_names_the_flags(defect, meshes, tmp_path, capsys):
    out = tmp_path / "o.h5"
    code, _, err = _cli(["simplify", meshes[defect], "-n", "50", "--k", "8", "-o", out], capsys)
    assert code == 2 and re.search(DEFECTS[defect][1], err), err
    if defect == "unreferenced":
        _assert_speaks_cli(err, "rerun with --drop-unreferenced (remove them and reindex the "
                                "faces) or --repair (repair the mesh before use)")
    else:
        _assert_speaks_cli(err, "rerun with --repair (repair the mesh before use)")
    assert not out.exists()


@pytest.mark.parametrize("defect", sorted(DEFECTS))
def test_match_names_repair(defect, meshes, tmp_path, capsys):
    out = tmp_path / "o.h5"
    code, _, err = _cli(["match", meshes[defect], meshes["clean"], "-o", out, "--no-cache",
                         "--k", "8", "--coarse", "40"], capsys)
    assert code == 2 and re.search(DEFECTS[defect][1], err), err
    _assert_speaks_cli(err, "rerun with --repair")
    assert "--drop-unreferenced" not in err  # not an option of match
    assert not out.exists()


def test_run_names_repair_for_its_failed_pairs(meshes, tmp_path, capsys):
    data = tmp_path / "data"
    data.mkdir()
    for name in ("clean", "nonmanifold-edge", "unreferenced"):
        (data / f"{name}.off").write_bytes(meshes[name].read_bytes())
    (data / "pairs.txt").write_text("nonmanifold-edge clean\nunreferenced clean\n")
    code, _, err = _cli(["run", data, "--pairs", data / "pairs.txt", "-o", tmp_path / "res",
                         "--jobs", "1", "--no-cache", "--quiet", "--k", "8", "--coarse", "40"],
                        capsys)
    assert code == 1
    lines = [line for line in err.splitlines() if line.startswith("failed")]
    assert len(lines) == 2 and "non-manifold edges" in lines[0] and "not used" in lines[1]
    for line in lines:
        _assert_speaks_cli(line, "rerun with --repair")
    # The summary file is the Python API's: there the same fix is a keyword.
    summary = (tmp_path / "res" / "summary.csv").read_text()
    assert "pass repair=True" in summary


@pytest.mark.parametrize("argv", [
    ["distances", "{mesh}", "--kind", "hks", "-o", "{out}.h5"],
    ["plot", "quality", "{mesh}", "--sizes", "0.5", "-o", "{out}.png"],
])
def test_commands_without_repair_point_to_the_repair_command(argv, meshes, tmp_path, capsys):
    out = tmp_path / "o"
    code, _, err = _cli([a.format(mesh=meshes["unreferenced"], out=out) for a in argv], capsys)
    assert code == 2 and "vertices not used by any face" in err
    _assert_speaks_cli(err, "repair the mesh first with 'fmap-hier repair MESH -o REPAIRED.ply'")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv, match, flags", [
    (["simplify", "{clean}", "-n", "50", "--k", "8", "--cost", "qem", "--placement", "quadric",
      "-o", "{out}"], "quadric placement is an option of the spectral cost",
     ["--cost spectral", "--placement optimal"]),
    (["simplify", "{clean}", "-n", "50", "--k", "8", "--cost", "qem", "--mass-weight", "1",
      "-o", "{out}"], "mass-preservation weight", ["--cost spectral", "--mass-weight 0.0"]),
    (["simplify", "{clean}", "-n", "50", "--k", "8", "--prereduce", "40", "-o", "{out}"],
     "working mesh of 40 vertices must be larger than the target", ["--prereduce auto"]),
    (["match", "{clean}", "{clean}", "--k", "20", "--coarse", "15", "--no-cache", "-o",
      "{out}"], "cannot hold k = 20 eigenvectors", ["--coarse 60", "--coarse 0"]),
    (["match", "{clean}", "{clean}", "--k", "8", "--coarse", "500", "--no-cache", "-o",
      "{out}"], "not below the mesh's 162 vertices", ["--coarse 0"]),
    (["match", "{nonmanifold-edge}", "{clean}", "--k", "8", "--coarse", "40", "--no-cache",
      "--repair", "--min-component-vertices", "1000", "-o", "{out}"],
     "no component left", ["--min-component-vertices 162"]),
    (["match", "{clean}", "{clean}", "--k", "8", "--coarse", "40", "--cache-dir",
      "{clean}/sub", "-o", "{out}"], "cannot create the cache folder", ["--no-cache"]),
])
def test_option_errors_name_the_option(argv, match, flags, meshes, tmp_path, capsys):
    out = tmp_path / "o.h5"
    code, _, err = _cli([a.format(out=out, **{k: str(v) for k, v in meshes.items()})
                         for a in argv], capsys)
    assert code == 2 and match in err, err
    _assert_speaks_cli(err, *flags)
    assert not out.exists()


def test_pmf_on_unequal_meshes_names_the_other_refinements(meshes, tmp_path, capsys):
    out = tmp_path / "o.h5"
    code, _, err = _cli(["match", meshes["clean"], meshes["small"], "--coarse", "0", "--k",
                         "8", "--refine", "pmf", "--no-cache", "-o", out], capsys)
    # (the first failure: the initial map of the pipeline is larger than --k 8)
    assert code == 2 and "initial map (20 x 20) exceeds the 8 eigenpairs" in err, err
    _assert_speaks_cli(err, "rerun with --k 20 (or more eigenpairs)")
    code, _, err = _cli(["match", meshes["clean"], meshes["small"], "--coarse", "0", "--k",
                         "20", "--refine", "pmf", "--no-cache", "-o", out], capsys)
    assert code == 2 and "Product Manifold Filter needs shapes of equal size" in err, err
    _assert_speaks_cli(err, "rerun with --refine bcicp or --refine zoomout")


# ---------------------------------------------------------------------------------------------
# the same errors in Python
# ---------------------------------------------------------------------------------------------


def test_python_rendering_names_the_keywords():
    V, F = _unreferenced(*_sphere())
    with pytest.raises(MeshError, match=r"not used by any face: 1 of 163 \(vertices 162\); "
                                        r"pass drop_unreferenced=True \(remove them and "
                                        r"reindex the faces\)$") as info:
        validate_mesh(V, F)
    assert info.value.repairable and info.value.message.endswith("(vertices 162)")
    with pytest.raises(MeshError, match=r"; pass drop_unreferenced=True \(.*\) or repair=True "
                                        r"\(repair the mesh before use\)$") as info:
        load_mesh((V, F))
    assert info.value.fixes[-1] == REPAIR
    # The Python-only advice is the api_hint: in str(), never on the command line.
    with pytest.raises(MeshError, match=r"non-manifold edges.*; pass repair=True .*; "
                                        r"simplify\.repair\.repair_mesh\(V, F\) repairs it$"):
        load_mesh(_nonmanifold_edge(*_sphere()))


def test_errors_keep_their_fixes_through_pickle_and_prefixes():
    err = MeshError("bad", fixes=[Fix("drop_unreferenced")], repairable=True, api_hint="h")
    back = pickle.loads(pickle.dumps(err))
    assert (type(back), back.message, back.fixes, back.repairable, back.api_hint) == \
        (MeshError, "bad", err.fixes, True, "h")
    longer = err.with_fixes(REPAIR, prefix="m.off: ")
    assert longer.message == "m.off: bad" and longer.fixes == (Fix("drop_unreferenced"), REPAIR)
    assert str(longer) == "m.off: bad; pass drop_unreferenced=True or repair=True (repair the " \
                          "mesh before use); h"


# ---------------------------------------------------------------------------------------------
# scans: no new keyword-only message, no fix without a spelling
# ---------------------------------------------------------------------------------------------

#: Messages that may show ``name=``, with the reason (file relative to the checkout, start
#: of message).
KEYWORD_MESSAGES_ALLOWED = {
    ("matching/api.py", "{} was computed with orientation="):
        "reports the state of terms a Python caller passed (no command line path; "
        "tests/matching matches the text)",
}

#: Fix keywords that no command-line option sets, with the reason. The command line then says
#: what the Python API would do, in words (OptionSpelling.explain).
PYTHON_ONLY_FIXES = {
    "method": "the eigensolver is chosen automatically on the command line",
    "tol": "the eigensolver tolerance is fixed on the command line",
    "max_rounds": "the repair rounds are fixed on the command line",
    "w_orient": "orientation terms are always computed for both shapes on the command line",
    "all_pairs": "--pairs and --all-pairs exclude each other on the command line",
    "k_init": "the initial map keeps the pipeline's size on the command line",
}


def _text(node: ast.AST) -> str:
    """The literal text of a message expression (f-string fields as ``{}``)."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        return "".join(v.value if isinstance(v, ast.Constant) else "{}" for v in node.values)
    if isinstance(node, ast.BinOp):
        return _text(node.left) + _text(node.right)
    return ""


def _calls(name_test):
    """(path relative to the checkout, call node) of every call in the three packages whose
    callee name passes."""
    for path in sorted(p for d in PACKAGE_DIRS for p in d.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call):
                name = getattr(node.func, "id", getattr(node.func, "attr", ""))
                if name_test(name):
                    yield path.relative_to(REPO).as_posix(), node


def test_no_raise_site_spells_a_fix_as_a_keyword():
    """An error's message names no ``keyword=``: a fix goes into ``fixes=[Fix(...)]``, Python
    code into ``api_hint``; below the command line no message names a ``--flag`` either."""
    found = []
    for rel, call in _calls(lambda n: n.endswith(("Error", "Warning")) or n == "warn"):
        if not call.args:
            continue
        text = _text(call.args[0])
        cli_flag = not rel.startswith("fmap_hier") and re.search(r"(?<![\w-])--[a-z]", text)
        if (KEYWORD.search(text) or cli_flag) and not any(
                rel == f and text.startswith(start) for f, start in KEYWORD_MESSAGES_ALLOWED):
            found.append(f"{rel}:{call.lineno}: {text[:90]!r}")
    assert not found, "messages that spell a fix in one interface only:\n" + "\n".join(found)


def _registered_fixes() -> list[tuple[str, str, Fix | None]]:
    """(file, keyword, the Fix when all its arguments are literals else None) of every
    ``Fix("keyword", ...)`` call in the packages; their effects name no keyword."""
    out = []
    for rel, call in _calls(lambda n: n == "Fix"):
        if not call.args or not isinstance(call.args[0], ast.Constant):
            continue
        literal = all(isinstance(a, ast.Constant) for a in call.args) and not call.keywords
        if len(call.args) > 2:
            assert not KEYWORD.search(_text(call.args[2])), (rel, call.lineno)
        out.append((rel, call.args[0].value,
                    Fix(*(a.value for a in call.args)) if literal else None))
    return out


def _spellings() -> dict[str, OptionSpelling]:
    """An OptionSpelling per (sub-)subcommand of the command line: {"match": ..., "plot fmap":
    ..., ...}."""
    out: dict[str, OptionSpelling] = {}

    def walk(parser, names):
        subs = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
        if names:
            out[" ".join(names)] = OptionSpelling(parser, " ".join(names))
        for sub in subs:
            for choice, child in sub.choices.items():
                walk(child, [*names, choice])

    walk(build_parser(), [])
    assert set(COMMANDS) <= set(out)
    return out


def test_every_registered_fix_has_a_command_line_spelling():
    """Each keyword a fix names is the ``dest`` of an option of some subcommand (or a known
    Python-only one); each fix given as literals is spelled by every subcommand that has the
    option, as a flag."""
    spellings = _spellings()
    fixes = _registered_fixes()
    assert len(fixes) >= 15  # the scan sees them
    dests = {dest for s in spellings.values() for dest in s._actions}
    unknown = sorted({kw for _, kw, _ in fixes if kw not in dests and kw not in PYTHON_ONLY_FIXES})
    assert not unknown, f"fix keywords without an option (or a PYTHON_ONLY_FIXES reason): {unknown}"
    for rel, kw, fix in fixes:
        if fix is None or kw in PYTHON_ONLY_FIXES:
            continue
        spelled = {name: s(fix) for name, s in spellings.items() if kw in s._actions}
        assert spelled, (rel, fix)
        for name, text in spelled.items():
            assert text is not None and re.fullmatch(r"--[a-z-]+( \S+)?", text), (name, fix)
    assert spellings["match"](REPAIR) == spellings["run"](REPAIR) == "--repair"
    assert spellings["match"](Fix("cache", False)) == "--no-cache"


def test_python_only_fixes_are_told_in_words():
    spell = _spellings()["repair"]
    text = spell.explain("repair could not make the mesh valid",
                         [Fix("max_rounds", 8, "more repair rounds")])
    assert text == ("repair could not make the mesh valid; no option of 'fmap-hier repair' "
                    "changes this; through the Python API: max_rounds 8 (more repair rounds)")
    err = SimplificationError("x", fixes=[Fix("nonmanifold_edges", "remove")], api_hint="code=1")
    assert spell.error_text(err) == "x; rerun with --nonmanifold-edges remove"
