"""A permanent guard on the test suite itself (an AST scan of every ``.py`` file under tests/).

It fails on:

* a test function that asserts nothing: no ``assert`` statement, no ``pytest.raises`` /
  ``pytest.warns`` / ``pytest.fail``, no call of an ``assert*`` function (e.g.
  ``np.testing.assert_allclose``) and no call of a helper in the same module that does one of
  these (followed transitively);
* ``pytest.raises`` without ``match=``: every expected failure names its message, so that a
  different failure of the same type cannot pass (``RAISES_WITHOUT_MATCH`` allows the few cases
  where no message is ours to match, each with its reason);
* a string literal that is an absolute path (starting with ``/``): machine paths belong in
  ``meshes.SHARED_DATA`` (``../shared/data`` relative to the checkout) or in ``tmp_path``;
* a wall-clock timing in a test (``time.time``, ``time.perf_counter``, ``time.monotonic`` and
  their ``_ns`` forms, ``time.process_time``, ``timeit``): timings are benchmarks and live in
  ``scripts/bench_*.py``, where they are compared with a baseline measured in the same process.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
FILES = sorted(p for p in TESTS.rglob("*.py") if "__pycache__" not in p.parts)

#: ``pytest.raises`` calls allowed without ``match=``, as (file relative to tests/, test function):
#: reason. Keep it short; a new entry needs a reason that no message can be matched.
RAISES_WITHOUT_MATCH: dict[tuple[str, str], str] = {}

TIMING = {"time", "perf_counter", "perf_counter_ns", "monotonic", "monotonic_ns", "process_time",
          "process_time_ns", "time_ns"}
ASSERTING_PYTEST = {"raises", "warns", "fail", "deprecated_call"}
# A string that starts with "/" and then a path component: "/work/x", "/tmp", "/etc/passwd".
ABSOLUTE_PATH = re.compile(r"^/[A-Za-z0-9_.~-]")


def _parse(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def _rel(path: Path) -> str:
    return path.relative_to(TESTS).as_posix() if path.is_relative_to(TESTS) else path.name


def _call_name(node: ast.Call) -> str:
    f = node.func
    if isinstance(f, ast.Name):
        return f.id
    if isinstance(f, ast.Attribute):
        return f.attr
    return ""


def _is_pytest_attr(node: ast.AST, names: set[str]) -> bool:
    """``pytest.<name>`` (attribute of the name ``pytest``)."""
    return (isinstance(node, ast.Attribute) and node.attr in names
            and isinstance(node.value, ast.Name) and node.value.id == "pytest")


def _directly_asserts(fn: ast.AST) -> bool:
    for node in ast.walk(fn):
        if isinstance(node, ast.Assert):
            return True
        if isinstance(node, ast.Call):
            if _is_pytest_attr(node.func, ASSERTING_PYTEST):
                return True
            if _call_name(node).lstrip("_").startswith("assert"):
                return True
    return False


def _functions(tree: ast.Module) -> dict[str, ast.FunctionDef | ast.AsyncFunctionDef]:
    """Every function of the module by name (module level, nested and methods alike)."""
    return {n.name: n for n in ast.walk(tree)
            if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}


def _asserting_functions(tree: ast.Module) -> set[str]:
    """Names of the module's functions that assert, directly or through the module's helpers."""
    funcs = _functions(tree)
    calls = {name: {_call_name(c) for c in ast.walk(fn) if isinstance(c, ast.Call)}
             for name, fn in funcs.items()}
    asserting = {name for name, fn in funcs.items() if _directly_asserts(fn)}
    changed = True
    while changed:
        new = {name for name, called in calls.items() if called & asserting} - asserting
        asserting |= new
        changed = bool(new)
    return asserting


def _test_functions(tree: ast.Module):
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.name.startswith(
                "test"):
            yield node


def _enclosing_test(tree: ast.Module) -> dict[ast.AST, str]:
    """Map every node inside a test function to that function's name."""
    owner: dict[ast.AST, str] = {}
    for fn in _test_functions(tree):
        for node in ast.walk(fn):
            owner[node] = fn.name
    return owner


# ---------------------------------------------------------------------------------------------
# Scans (each returns "file:line: what" strings, empty when clean)
# ---------------------------------------------------------------------------------------------


def assertion_free_tests(path: Path) -> list[str]:
    tree = _parse(path)
    asserting = _asserting_functions(tree)
    return [f"{_rel(path)}:{fn.lineno}: {fn.name} asserts nothing"
            for fn in _test_functions(tree) if fn.name not in asserting]


def _has_match(call: ast.Call) -> bool:
    return any(k.arg == "match" and not (isinstance(k.value, ast.Constant) and k.value.value
                                         in (None, ""))
               for k in call.keywords)


def raises_without_match(path: Path) -> list[str]:
    tree = _parse(path)
    owner = _enclosing_test(tree)
    found = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and _is_pytest_attr(node.func, {"raises"})
                and not _has_match(node)):
            test = owner.get(node, "<module>")
            if (_rel(path), test) not in RAISES_WITHOUT_MATCH:
                found.append(f"{_rel(path)}:{node.lineno}: pytest.raises without match= "
                             f"in {test}")
    return found


def absolute_path_literals(path: Path) -> list[str]:
    tree = _parse(path)
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, ast.Module | ast.FunctionDef | ast.AsyncFunctionDef
                                | ast.ClassDef)
                  and n.body and isinstance(n.body[0], ast.Expr)
                  and isinstance(n.body[0].value, ast.Constant)}
    found = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                and id(node) not in docstrings and ABSOLUTE_PATH.match(node.value)):
            found.append(f"{_rel(path)}:{node.lineno}: absolute path {node.value!r}")
    return found


def timings(path: Path) -> list[str]:
    tree = _parse(path)
    # the names the module gives the time module (``import time``, ``import time as t``)
    aliases = {a.asname or a.name for n in ast.walk(tree) if isinstance(n, ast.Import)
               for a in n.names if a.name == "time"}
    found = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr in TIMING
                and isinstance(node.value, ast.Name) and node.value.id in aliases):
            found.append(f"{_rel(path)}:{node.lineno}: time.{node.attr}")
        elif isinstance(node, ast.ImportFrom) and node.module == "time":
            bad = sorted(a.name for a in node.names if a.name in TIMING)
            if bad:
                found.append(f"{_rel(path)}:{node.lineno}: from time import {', '.join(bad)}")
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
            if "timeit" in names:
                found.append(f"{_rel(path)}:{node.lineno}: timeit")
    return found


SCANS = [assertion_free_tests, raises_without_match, absolute_path_literals, timings]


@pytest.mark.parametrize("scan", SCANS, ids=lambda s: s.__name__)
def test_suite_is_clean(scan):
    problems = [p for path in FILES for p in scan(path)]
    assert not problems, "\n".join(problems)


def test_allow_list_entries_exist_and_have_reasons():
    for (rel, test), reason in RAISES_WITHOUT_MATCH.items():
        assert len(reason) > 20, f"{rel}::{test}: state why no message can be matched"
        tree = _parse(TESTS / rel)
        assert test in {fn.name for fn in _test_functions(tree)}, f"{rel}::{test} is gone"


# ---------------------------------------------------------------------------------------------
# The scans find what they are meant to find (on small sources, so a broken scan cannot pass)
# ---------------------------------------------------------------------------------------------

BAD_SOURCE = '''
import time
import time as clock
from time import perf_counter
import pytest

DATA = "/work/shared/data/x.obj"

def helper(x):
    assert x

def test_no_assert():
    print(1)

def test_via_helper():
    helper(1)

def test_via_numpy(np):
    np.testing.assert_allclose(1, 1)

def test_bare_raises():
    with pytest.raises(ValueError):
        int("x")

def test_raises_with_empty_match():
    with pytest.raises(ValueError, match=""):
        int("x")

def test_raises_with_match():
    with pytest.raises(ValueError, match="invalid literal"):
        int("x")

def test_timed():
    t0 = time.perf_counter()
    assert clock.monotonic() - t0 < 1
'''


def test_scans_find_what_they_should(tmp_path):
    path = tmp_path / "test_bad.py"
    path.write_text(BAD_SOURCE)

    def what(scan):
        return [p.split(": ", 1)[1] for p in scan(path)]

    assert what(assertion_free_tests) == ["test_no_assert asserts nothing"]
    assert what(raises_without_match) == ["pytest.raises without match= in test_bare_raises",
                                          "pytest.raises without match= in "
                                          "test_raises_with_empty_match"]
    assert what(absolute_path_literals) == ["absolute path '/work/shared/data/x.obj'"]
    assert sorted(what(timings)) == ["from time import perf_counter", "time.monotonic",
                                     "time.perf_counter"]
