"""What is committed under ``leaderboards/`` and in the tables of the README and ``docs/`` is what
the repository's commands make of the committed results, so no figure there can be typed in
or left stale: ``pagar-bench publish`` regenerates every leaderboard file from
``leaderboards/runs/`` alone, and ``scripts/update_readme.py`` every table of the README and
of ``docs/*.md`` from ``benchmarks/results/`` and ``leaderboards/leaderboard.json``.

Both read the files as committed (``HEAD``) when the tests run in a git checkout: a sweep
publishing beside them changes the working tree's ``leaderboards/`` at any moment, and a
record that has landed but is not committed yet is not a published figure. The code that
regenerates them is the checkout's own."""

from __future__ import annotations

import io
import shutil
import subprocess
import tarfile
from pathlib import Path

import pytest
from script_modules import load_script

ROOT = Path(__file__).resolve().parents[1]
#: what the two commands read and write
PUBLISHED = ("leaderboards", "benchmarks/results", "README.md", "docs", "scripts/update_readme.py")


@pytest.fixture(scope="module")
def committed(tmp_path_factory) -> Path:
    """A folder holding :data:`PUBLISHED` as committed, or as they are outside a git checkout."""
    out = tmp_path_factory.mktemp("committed")
    try:
        archive = subprocess.run(["git", "archive", "--format=tar", "HEAD", *PUBLISHED], cwd=ROOT,
                                 capture_output=True, timeout=120, check=True).stdout
    except (OSError, subprocess.SubprocessError):  # an sdist, no git: the files as they are
        for name in PUBLISHED:
            (shutil.copytree if (ROOT / name).is_dir() else shutil.copy2)(ROOT / name, out / name)
        return out
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(out, filter="data")
    return out


def _files(folder: Path) -> dict[str, Path]:
    return {p.relative_to(folder).as_posix(): p for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_the_committed_leaderboards_are_what_publish_makes_of_their_runs(committed, tmp_path):
    from pagar_bench.publish import publish

    out = tmp_path / "leaderboards"
    shutil.copytree(committed / "leaderboards" / "runs", out / "runs")
    publish(out, out)
    have, made = _files(committed / "leaderboards"), _files(out)
    assert sorted(have) == sorted(made)  # no file missing, none left over from older boards
    assert len([n for n in made if n.startswith("runs/")]) >= 100  # the real boards, not an empty folder
    # the text files byte for byte; a PNG's bytes depend on matplotlib's and freetype's
    # versions, which the package does not pin, so plots are checked for presence only
    stale = [name for name, path in made.items()
             if path.suffix != ".png" and path.read_bytes() != have[name].read_bytes()]
    assert not stale, (f"{stale}: the committed leaderboards differ from what "
                       "`pagar-bench publish leaderboards --out leaderboards` makes of leaderboards/runs")


def test_the_readme_and_docs_tables_are_what_update_readme_makes_of_the_recorded_results(committed):
    script = committed / "scripts" / "update_readme.py"  # its ROOT: the committed files
    update_readme = load_script(script)
    missing = []
    pages = update_readme.render_pages(committed, warn=missing.append)
    stale = [page for page, (text, made) in pages.items() if made != text]
    assert not stale, (f"{stale}: the committed tables are stale: run `python scripts/update_readme.py` and "
                       "commit what it changed")
    # every table has its block, on its page and nowhere else
    assert not missing, missing
    assert len(update_readme.TABLES) >= 10 and set(update_readme.TABLES) == set(update_readme.PAGES)
    holders = {name: [page for page, (text, _) in pages.items() if f"<!-- table:{name} -->\n" in text]
               for name in update_readme.TABLES}
    assert holders == {name: [page] for name, page in update_readme.PAGES.items()}, holders
    # the README holds the headline board; the detail went to the docs pages
    assert update_readme.PAGES["headline"] == "README.md"
    assert {page for page in update_readme.PAGES.values() if page != "README.md"} >= {
        "docs/tasks.md", "docs/results.md", "docs/performance.md", "docs/benchmarking.md"}
