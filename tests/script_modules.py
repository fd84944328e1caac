"""The repository's scripts (``benchmarks/*.py``, ``scripts/*.py``) as modules, for the tests
of their bookkeeping: they are files run by path, not an importable package."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def load_script(path: str | Path) -> ModuleType:
    """The script at ``path`` (relative to the repository root, or absolute), freshly executed.

    It is in ``sys.modules`` under its file's stem while it runs and afterwards, as an imported
    module is: ``dataclasses`` (and pickle) look a class's module up there."""
    path = ROOT / path
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(spec.name, None)
        raise
    return module
