"""Publishing: a leaderboard folder regenerated from its run records alone.

``pagar-bench publish DIR --out leaderboards/`` files the valid records of ``DIR`` into
``leaderboards/runs/<suite>/`` (:mod:`pagar_bench.store`) and regenerates the rest from
``leaderboards/runs/``: the boards (:mod:`pagar_bench.leaderboard`) as Markdown
(:mod:`pagar_bench.report`), ``index.html`` (:mod:`pagar_bench.page`), ``plots/*.png``
(:mod:`pagar_bench.plots`) and ``leaderboard.json``; the same records, the same bytes. What
it writes, and why: docs/publishing.md.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

from pagar_bench.files import atomic_file, clean_interrupted_writes, write_json_atomic
from pagar_bench.leaderboard import analyse, board_suites
from pagar_bench.page import index_html
from pagar_bench.plots import board_plots, draw_plots
from pagar_bench.records import SCHEMA_FILE
from pagar_bench.report import index_markdown, provenance_text, suite_markdown, suite_progress
from pagar_bench.stats import check_reps
from pagar_bench.store import (PUBLISH_COMMAND, REWARD_SUFFIX, add_records, file_by_suite, last_index, load_records,
                               load_records_with_paths, output_lock, published_path, reward_path, runs_folder,
                               suite_folders)
from pagar_bench.tasks.suites import SUITES


def _write_text(path: Path, text: str) -> None:
    with atomic_file(path) as tmp:
        tmp.write_bytes(text.encode("utf-8"))


def publish(results: str | os.PathLike, out: str | os.PathLike = "leaderboards", *, reps: int | None = None,
            seed: int = 0, warn: Any = None) -> dict[str, Any]:
    """Copy the valid records of ``results`` into ``out/runs/<suite>`` and regenerate ``out`` from
    ``out/runs`` (see the module doc). Returns the ``leaderboard.json`` data."""
    check_reps(reps)  # before anything is copied
    source = runs_folder(results)
    with output_lock(out, warn):
        return _publish(source, Path(out), reps=reps, seed=seed, warn=warn or (lambda message: None))


def clean_published(out: Path) -> None:
    """Remove what a publish killed mid-write (SIGTERM, ``kill -9``) left in ``out``: the
    hidden temporary files of :func:`~pagar_bench.files.atomic_file`, in the folders publish
    owns (``plots/``, ``schema/``, ``runs/<suite>/``) and, in ``out`` itself, beside the
    files it writes there only (the folder may hold hidden files of its owner's)."""
    for folder in (out / "plots", out / "schema", out / "runs", *suite_folders(out / "runs")):
        clean_interrupted_writes(folder)
    clean_interrupted_writes(out, {"README.md", "index.html", "leaderboard.json", "custom.md",
                                   *(f"{name}.md" for name in SUITES)})


def _publish(source: Path, out: Path, *, reps: int | None, seed: int, warn: Any) -> dict[str, Any]:
    clean_published(out)
    target_runs = out / "runs"
    file_by_suite(target_runs, warn)
    found, problems = load_records_with_paths(source)
    records = [r for r, _ in found]
    for problem in problems:
        warn(f"skipped {problem}")
    if source.resolve() != target_runs.resolve():
        # each run's saved reward, where the folder keeps one (a sweep's artifacts/<cell>/reward/)
        add_records(records, out, raw=[path.read_bytes() for _, path in found],
                    rewards=[reward_path(path) for _, path in found])
        records, problems = load_records(target_runs)
        for problem in problems:
            warn(f"skipped {problem}")
    boards = analyse(records, reps=reps, seed=seed)
    generated: list[str] = []

    def emit(rel: str, text: str) -> None:
        _write_text(out / rel, text)
        generated.append(rel)

    for board in boards:
        draw_plots(board, out)
        generated += [rel for rel, _ in board_plots(board)]
    progress = {suite: line for suite in board_suites(boards) if (line := suite_progress(suite, records))}
    for suite in board_suites(boards):
        emit(f"{suite}.md", suite_markdown(suite, [b for b in boards if b["suite"] == suite], progress.get(suite, "")))
    provenance = provenance_text(records)
    rewards = sum(published_path(target_runs, r).with_suffix(REWARD_SUFFIX).is_dir() for r in records)
    emit("README.md", index_markdown(boards, len(records), progress, provenance, rewards))
    emit("index.html", index_html(boards, len(records), progress, provenance, rewards))
    schema_rel = "schema/run.schema.json"
    (out / "schema").mkdir(parents=True, exist_ok=True)
    with atomic_file(out / schema_rel) as tmp:
        shutil.copyfile(SCHEMA_FILE, tmp)
    generated.append(schema_rel)
    data = {"schema": "pagar-bench-leaderboard/1", "command": PUBLISH_COMMAND, "runs": len(records),
            "files": sorted(generated + ["leaderboard.json"]), "progress": progress, "boards": boards}
    stale = [f for f in (last_index(out) or {}).get("files", []) if f not in data["files"]]
    write_json_atomic(out / "leaderboard.json", data, indent=1)
    for rel in stale:
        path = (out / rel).resolve()
        if out.resolve() in path.parents and path.is_file() and not rel.startswith("runs/"):
            path.unlink()
    return data
