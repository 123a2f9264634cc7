"""The distribution as users get it: the wheel holds every module of the tree, and under CI the
tests exercise the installed package, never the checkout."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import fmap_hier
import matching
import simplify

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("fmap_hier", "matching", "simplify")


def tree_files(suffixes: tuple[str, ...]) -> set[str]:
    """Paths (relative to the checkout, '/'-separated) of the tree's files with these suffixes
    inside the three import packages, caches excluded."""
    found = set()
    for package in PACKAGES:
        for path in (REPO / package).rglob("*"):
            if path.is_file() and path.suffix in suffixes and "__pycache__" not in path.parts:
                found.add(path.relative_to(REPO).as_posix())
    return found


@pytest.fixture(scope="module")
def wheel_names(tmp_path_factory: pytest.TempPathFactory) -> set[str]:
    """The file names inside a wheel built from a copy of the tree's sources."""
    if not (REPO / "pyproject.toml").is_file():
        pytest.skip("not run from a source checkout")
    work = tmp_path_factory.mktemp("wheel")
    source = work / "source"
    for package in PACKAGES:
        shutil.copytree(REPO / package, source / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, source / name)
    # Build isolation, as `pip install .` does (the registry is reachable wherever CI runs).
    done = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(work / "dist"),
         str(source)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    (wheel,) = (work / "dist").glob("fmap_hier-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        return set(archive.namelist())


def test_wheel_holds_every_module_of_the_tree(wheel_names: set[str]) -> None:
    in_wheel = {name for name in wheel_names if name.endswith(".py")}
    in_tree = tree_files((".py",))
    assert in_tree - in_wheel == set(), "modules missing from the wheel"
    assert in_wheel - in_tree == set(), "wheel modules that are not in the tree"
    # Every folder with modules is a regular package (discovery skips namespace folders).
    for name in in_tree:
        folder = (REPO / name).parent
        assert (folder / "__init__.py").is_file(), f"{folder} has no __init__.py"


def test_wheel_holds_the_package_data(wheel_names: set[str]) -> None:
    data = tree_files((".obj",))
    assert data == {"fmap_hier/data/spot.obj"}
    assert data <= wheel_names


def test_wheel_installs_the_command() -> None:
    from importlib.metadata import entry_points

    (script,) = [ep for ep in entry_points(group="console_scripts") if ep.name == "fmap-hier"]
    assert script.value == "fmap_hier.cli:main"


@pytest.mark.skipif(not os.environ.get("CI"), reason="only CI must test an installed copy")
def test_ci_imports_the_installed_package_not_the_checkout() -> None:
    site = {Path(sysconfig.get_paths()[key]).resolve() for key in ("purelib", "platlib")}
    for module in (fmap_hier, matching, simplify):
        location = Path(module.__file__).resolve()
        # (The README's venv may sit inside the checkout: what matters is site-packages.)
        assert not any(location.is_relative_to(REPO / p) for p in PACKAGES), (
            f"{module.__name__} was imported from the checkout ({location}); CI must test the "
            "installed package (`pip install .`, not -e)")
        assert any(location.is_relative_to(folder) for folder in site), (
            f"{module.__name__} was imported from {location}, outside {sorted(map(str, site))}")
