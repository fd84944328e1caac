"""The record store: the run records of a results folder or a leaderboard, read, filed, added.

A sweep's results folder is flat (``runs/<cell>.json``); a leaderboard files its records by
suite (``runs/<suite>/<cell>.json``, :func:`pagar_bench.protocol.record_suite`), and its
writers (:func:`submit`, :func:`pagar_bench.publish.publish`) hold :func:`output_lock`.
The decisions: docs/publishing.md.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, NamedTuple, Sequence

from pagar_bench.errors import PagarBenchError
from pagar_bench.files import atomic_file, directory_lock, load_json_limited, write_json_atomic
from pagar_bench.protocol import record_placement, record_suite
from pagar_bench.records import MAX_RECORD_DEPTH, InvalidRunError, load_runs, record_cell_name, validate_run


MAX_SUBMISSION_BYTES = 8 << 20
MAX_SUBMISSION_RUNS = 1000
PUBLISH_COMMAND = "pagar-bench publish leaderboards --out leaderboards"


def runs_folder(results: str | os.PathLike) -> Path:
    """``DIR/runs`` when it exists (a sweep's results folder), else ``DIR`` itself."""
    results = Path(results)
    if not results.is_dir():
        raise PagarBenchError(f"{results}: no such folder of run records")
    if (results / "runs").is_dir() or (results / "leaderboard.json").is_file():  # a leaderboard may have no runs/ yet
        return results / "runs"
    return results


def published_path(runs: Path, record: dict[str, Any]) -> Path:
    """Where a published leaderboard keeps ``record``: ``runs/<suite>/<cell>.json``."""
    return runs / record_suite(record) / f"{record_cell_name(record)}.json"


def suite_folders(runs: Path) -> list[Path]:
    """The per-suite sub-folders of a leaderboard's ``runs/`` (none in a sweep's flat folder)."""
    return sorted(p for p in runs.iterdir() if p.is_dir() and not p.name.startswith(".")) if runs.is_dir() else []


def load_records(folder: str | os.PathLike) -> tuple[list[dict[str, Any]], list[str]]:
    """The valid records of a results folder (flat ``*.json``) or of a leaderboard's
    ``runs/`` (one sub-folder per suite; a record filed under another suite than its own is
    refused), and one line per file refused."""
    found, problems = load_records_with_paths(folder)
    return [r for r, _ in found], problems


def load_records_with_paths(folder: str | os.PathLike) -> tuple[list[tuple[dict[str, Any], Path]], list[str]]:
    """:func:`load_records`, each record with the file it was read from. A flat record
    that is also filed in its suite's folder is read once (the filed copy): a leaderboard
    from before records were filed by suite never counts a run twice."""
    folder = Path(folder)
    flat, problems = load_runs(folder)
    found: list[tuple[dict[str, Any], Path]] = []
    filed: set[Path] = set()
    for sub in suite_folders(folder):
        records, bad = load_runs(sub)
        problems += bad
        for r in records:
            path = sub / f"{record_cell_name(r)}.json"
            if record_suite(r) != sub.name:
                problems.append(f"{path}: a run of suite {record_suite(r)}, filed under {sub.name}")
            else:
                found.append((r, path))
                filed.add(path)
    for r in flat:
        path = folder / f"{record_cell_name(r)}.json"
        if published_path(folder, r) in filed:
            problems.append(f"{path}: also filed as {published_path(folder, r)}; read once, from there")
        else:
            found.append((r, path))
    return found, problems


def file_by_suite(runs: str | os.PathLike, warn: Any = None) -> list[str]:
    """File every record of a leaderboard's ``runs/`` under its suite, ``runs/<suite>/<cell>.json``:
    flat ``runs/<cell>.json`` (the layout before records were filed by suite) and records in
    another suite's folder (a suite's budget or order changed since they were published) are
    moved there; a copy of an already filed, identical record is removed; one that differs
    is left where it is (and refused when read). Returns the cells moved."""
    runs, warn = Path(runs), warn or (lambda message: None)
    moved: list[str] = []
    if not runs.is_dir():
        return moved
    for folder in [runs, *suite_folders(runs)]:
        for r in load_runs(folder)[0]:
            source, target = folder / f"{record_cell_name(r)}.json", published_path(runs, r)
            if source == target:
                continue
            if not target.exists():
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(source, target)
                moved.append(record_cell_name(r))
                warn(f"moved {source} to {target} (records are filed by suite)")
            elif _same_record(target, r):
                source.unlink()
                warn(f"removed {source}: the same record is filed as {target}")
            else:
                warn(f"kept {source}: {target} holds a different run of that cell")
    return moved


def _same_record(path: Path, record: dict[str, Any]) -> bool:
    try:
        return load_json_limited(path, what=str(path)) == record
    except PagarBenchError:
        return False


def add_records(records: Sequence[dict[str, Any]], into: str | os.PathLike, *, raw: Sequence[bytes] | None = None
                ) -> tuple[list[str], list[str]]:
    """Add valid ``records`` to ``into/runs/<suite>``; return (added, already there) cell names.

    All are checked before any is written: a record whose cell holds a different record
    refuses the whole batch. ``raw`` (the records' original bytes) is written as it is.
    ``into/runs`` is expected filed by suite already (:func:`file_by_suite`).
    """
    runs = Path(into) / "runs"
    names = [record_cell_name(r) for r in records]
    targets = [published_path(runs, r) for r in records]
    seen: dict[Path, int] = {}
    for i, (name, target) in enumerate(zip(names, targets)):
        if target in seen:
            raise PagarBenchError(f"the runs {seen[target]} and {i} are both {name}: one record per cell")
        seen[target] = i
    added, present = [], []
    for name, record, target in zip(names, records, targets):
        if target.exists():
            if not _same_record(target, record):
                raise PagarBenchError(f"{target} already holds a different run of cell {name}; nothing was added "
                                      "(a published run is never replaced: remove it by hand if it is wrong)")
            present.append(name)
        else:
            added.append(name)
    for name, target, record, data in zip(names, targets, records, raw or [None] * len(records)):
        if name in added:
            if data is None:
                write_json_atomic(target, record, indent=1)
            else:
                with atomic_file(target) as tmp:
                    tmp.write_bytes(data)
    return added, present


def output_lock(out: str | os.PathLike, warn: Any = None) -> Any:
    """The lock :func:`pagar_bench.publish.publish` and :func:`submit` hold on ``out``: an
    exclusive ``flock`` on the folder itself, one writer at a time (docs/publishing.md);
    ``warn`` hears once that it waits for another holder."""
    return directory_lock(out, None if warn is None else lambda: warn(
        f"waiting for another publish or submit into {out} to finish"))


class Submitted(NamedTuple):
    """What :func:`submit` did: the cells added, those already there, and for each of them
    (board, why): the board it is ranked on and, for ``custom``, why it is not a suite's
    (:func:`pagar_bench.protocol.record_placement`)."""

    added: list[str]
    present: list[str]
    boards: dict[str, tuple[str, str]]


def submit(path: str | os.PathLike, into: str | os.PathLike = "leaderboards") -> Submitted:
    """Validate the external results in ``path`` (one record or a list) and add them to
    ``into/runs/<suite>``. Raises :class:`~pagar_bench.records.InvalidRunError` naming the first
    problem; nothing is added unless everything is valid."""
    path = Path(path)
    data = load_json_limited(path, MAX_SUBMISSION_BYTES, MAX_RECORD_DEPTH + 1, what=str(path))
    items = data if isinstance(data, list) else [data]
    if not items:
        raise InvalidRunError(f"{path}: an empty list holds no runs")
    if len(items) > MAX_SUBMISSION_RUNS:
        raise InvalidRunError(f"{path}: {len(items):,} runs, more than the {MAX_SUBMISSION_RUNS} one submission may hold")
    records = [validate_run(r, what=f"{path}" + (f": run {i}" if isinstance(data, list) else ""))
               for i, r in enumerate(items)]
    for i, r in enumerate(records):
        encoded = json.dumps(r).encode()
        if len(encoded) > (1 << 20):
            raise InvalidRunError(f"{path}: run {i}: {len(encoded):,} bytes, more than the 1 MiB a record may have")
    with output_lock(into):
        file_by_suite(Path(into) / "runs")
        added, present = add_records(records, into)
    return Submitted(added, present, {record_cell_name(r): record_placement(r) for r in records})


def is_published(results: str | os.PathLike, out: str | os.PathLike) -> bool:
    """Whether ``out`` shows every valid record of ``results``: each is filed there as it
    is, and ``out/leaderboard.json`` was generated from as many records as ``out/runs``
    holds. False after a publish stopped between filing a record and regenerating the
    boards (the record is there, its boards are not) or before it filed one."""
    out = Path(out)
    index = last_index(out)
    if index is None:
        return False
    found, _ = load_records_with_paths(runs_folder(results))
    target_runs = out / "runs"
    if any(not _same_record(published_path(target_runs, r), r) for r, _ in found):
        return False
    return index.get("runs") == len(load_records(target_runs)[0])


def last_index(out: Path) -> dict[str, Any] | None:
    """``out/leaderboard.json`` as the last publish wrote it; None if missing or unreadable."""
    try:
        index = load_json_limited(out / "leaderboard.json", 64 << 20, 64)
    except PagarBenchError:
        return None
    return index if isinstance(index, dict) else None
