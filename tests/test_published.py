"""What is committed under ``leaderboards/`` and in the README's tables is what the repository's
commands make of the committed results, so no figure there can be typed in or left stale:
``pagar-bench publish`` regenerates every leaderboard file from ``leaderboards/runs/`` alone,
and ``scripts/update_readme.py`` every README table from ``benchmarks/results/`` and
``leaderboards/leaderboard.json``."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEADERBOARDS = ROOT / "leaderboards"


def _files(folder: Path) -> dict[str, Path]:
    return {p.relative_to(folder).as_posix(): p for p in sorted(folder.rglob("*")) if p.is_file()}


def test_the_committed_leaderboards_are_what_publish_makes_of_their_runs(tmp_path):
    from pagar_bench.publish import publish

    out = tmp_path / "leaderboards"
    shutil.copytree(LEADERBOARDS / "runs", out / "runs")
    publish(out, out)
    committed, made = _files(LEADERBOARDS), _files(out)
    assert sorted(committed) == sorted(made)  # no file missing, none left over from older boards
    assert len([n for n in made if n.startswith("runs/")]) >= 100  # the real boards, not an empty folder
    # the text files byte for byte; a PNG's bytes depend on matplotlib's and freetype's
    # versions, which the package does not pin, so plots are checked for presence only
    stale = [name for name, path in made.items()
             if path.suffix != ".png" and path.read_bytes() != committed[name].read_bytes()]
    assert not stale, (f"{stale}: committed leaderboards differ from what "
                       "`pagar-bench publish leaderboards --out leaderboards` makes of leaderboards/runs")


def test_the_readme_tables_are_what_update_readme_makes_of_the_recorded_results():
    spec = importlib.util.spec_from_file_location("update_readme", ROOT / "scripts" / "update_readme.py")
    update_readme = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(update_readme)
    missing = []
    text = (ROOT / "README.md").read_text()
    assert update_readme.render(text, warn=missing.append) == text, \
        "README tables are stale: run `python scripts/update_readme.py`"
    assert not missing and len(update_readme.TABLES) >= 10  # every table has its block
