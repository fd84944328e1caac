"""The wheel ships every module and data file of the package (pyproject's setuptools tables).

Building a wheel here would cost a build per test run; instead the tables are checked
against the tree: every folder holding a module or a data file is a listed package
(setuptools warns and drops the folder otherwise), and every data file matches one of its
package's package-data globs (the expert weights, the run schema, the reference returns, the web page's
templates).
"""

from __future__ import annotations

import fnmatch
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

ROOT = Path(__file__).resolve().parent.parent
SKIP = {"__pycache__"}


def _setuptools_tables() -> tuple[dict[str, Path], list[str], dict[str, list[str]]]:
    table = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    package_dir = {name: ROOT / path for name, path in table["package-dir"].items()}
    return package_dir, table["packages"], table["package-data"]


def _shipped_folders(package_dir: dict[str, Path]) -> dict[str, Path]:
    """Dotted name -> folder, for every folder under a package root that holds a file."""
    folders: dict[str, Path] = {}
    for root_name, root in package_dir.items():
        for folder in [root, *sorted(p for p in root.rglob("*") if p.is_dir())]:
            parts = folder.relative_to(root).parts
            if SKIP & set(parts) or not any(child.is_file() for child in folder.iterdir()):
                continue
            folders[".".join((root_name, *parts))] = folder
    return folders


def test_every_folder_with_files_is_a_listed_package():
    package_dir, packages, _ = _setuptools_tables()
    folders = _shipped_folders(package_dir)
    assert "pagar_bench.experts.weights" in folders and "pagar_bench.schemas" in folders
    missing = sorted(set(folders) - set(packages))
    assert not missing, f"add to [tool.setuptools] packages: {missing}"
    stale = sorted(set(packages) - set(folders))
    assert not stale, f"listed packages without a folder: {stale}"


def test_every_data_file_matches_its_package_data():
    package_dir, _, package_data = _setuptools_tables()
    unshipped = []
    for name, folder in _shipped_folders(package_dir).items():
        globs = package_data.get(name, [])
        for path in sorted(folder.iterdir()):
            if path.is_file() and path.suffix != ".py" and not any(fnmatch.fnmatch(path.name, g) for g in globs):
                unshipped.append(str(path.relative_to(ROOT)))
    assert not unshipped, f"data files no package-data glob ships: {unshipped}"
    # the files the package reads at run time are among them
    for needed in ("pagar_bench/experts/weights/hopper.safetensors", "pagar_bench/schemas/run.schema.json",
                   "tasks/reference_returns.json", "pagar_bench/templates/index.html",
                   "pagar_bench/templates/page.css", "pagar_bench/templates/page.js"):
        assert (ROOT / needed).is_file()


def test_the_maintainer_tools_stay_out_of_the_wheel_and_the_package_never_imports_them():
    """``scripts/`` (the expert trainer ``scripts/train_locomotion.py`` among them) is no package
    folder, and no module of the package imports a script of it."""
    import ast

    package_dir, _, _ = _setuptools_tables()
    scripts = ROOT / "scripts"
    assert (scripts / "train_locomotion.py").is_file()
    assert not any(scripts == root or root in scripts.parents for root in package_dir.values())
    tools = {p.stem for p in scripts.glob("*.py")}
    imports = []
    for root in package_dir.values():
        for path in sorted(root.rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                         else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                imports += [f"{path.relative_to(ROOT)}: {n}" for n in names if set(n.split(".")) & tools]
    assert not imports, imports
