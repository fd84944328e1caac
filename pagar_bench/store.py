"""The record store: the run records of a results folder or a leaderboard, read, filed, added.

A sweep's results folder is flat (``runs/<cell>.json``, the run's saved reward in
``artifacts/<cell>/reward/``); a leaderboard files its records by suite
(``runs/<suite>/<cell>.json``, :func:`pagar_bench.protocol.record_suite`), each run's reward,
where it has one, beside its record (``runs/<suite>/<cell>.reward/``), and its writers
(:func:`submit`, :func:`pagar_bench.publish.publish`) hold :func:`output_lock`. The
decisions: docs/publishing.md.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, NamedTuple, Sequence

from pagar_bench.errors import PagarBenchError
from pagar_bench.files import atomic_dir, atomic_file, directory_lock, load_json_limited, write_json_atomic
from pagar_bench.protocol import record_placement, record_suite
from pagar_bench.records import MAX_RECORD_DEPTH, InvalidRunError, load_runs, record_cell_name, validate_run


MAX_SUBMISSION_BYTES = 8 << 20
MAX_SUBMISSION_RUNS = 1000
PUBLISH_COMMAND = "pagar-bench publish leaderboards --out leaderboards"
#: a published reward: the folder beside its record, and the two files of a saved reward
#: (pagar_bench.reward.CONFIG_FILE and WEIGHTS_FILE; named here so that reading a store imports no torch)
REWARD_SUFFIX = ".reward"
REWARD_FILES = ("config.json", "model.safetensors")
#: the most a published reward may weigh (the suites' are tens of KB): the leaderboards live in git
MAX_REWARD_BYTES = 4 << 20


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
    """The per-suite sub-folders of a leaderboard's ``runs/`` (none in a sweep's flat folder;
    a reward beside a flat record is no suite's)."""
    return sorted(p for p in runs.iterdir() if p.is_dir() and not p.name.startswith(".")
                  and not p.name.endswith(REWARD_SUFFIX)) if runs.is_dir() else []


def reward_path(record_path: Path) -> Path | None:
    """The saved reward of the run whose record is at ``record_path``, None if it has none
    there: ``<cell>.reward/`` beside the record (a leaderboard's, a submission's), else a
    sweep's ``artifacts/<cell>/reward/`` (``record_path`` being ``DIR/runs/<cell>.json``)."""
    beside = record_path.with_suffix(REWARD_SUFFIX)
    if beside.is_dir():
        return beside
    swept = record_path.parent.parent / "artifacts" / record_path.stem / "reward"
    return swept if record_path.parent.name == "runs" and swept.is_dir() else None


def check_reward(record: dict[str, Any], folder: Path) -> None:
    """Refuse, with a one-line :class:`PagarBenchError`, a ``folder`` that is not ``record``'s
    saved reward: its two files (:data:`REWARD_FILES`, plain files, :data:`MAX_REWARD_BYTES` at
    most) must load with :meth:`~pagar_bench.reward.LearnedReward.load` (safetensors and a
    checked card, never a pickle), its card must name the record's algorithm and task, and
    its spaces must be the task's."""
    from pagar_bench.reward import LearnedReward  # torch: only where there is a reward to check
    from pagar_bench.tasks import spec

    cell = record_cell_name(record)
    for name in REWARD_FILES:
        path = folder / name
        if path.is_symlink() or not path.is_file():
            raise InvalidRunError(f"{folder}: the reward of {cell} needs {name} as a plain file "
                                  f"(a saved reward is {' and '.join(REWARD_FILES)})")
        if path.stat().st_size > MAX_REWARD_BYTES:
            raise InvalidRunError(f"{path}: {path.stat().st_size:,} bytes, more than the {MAX_REWARD_BYTES:,} a "
                                  "published reward may have")
    reward = LearnedReward.load(folder, as_trained=True)
    if (reward.algorithm, reward.task) != (record["algo"], record["task"]):
        raise InvalidRunError(f"{folder}: its card says a reward of {reward.algorithm!r} on {reward.task!r}, not "
                              f"of the run {cell} ({record['algo']!r} on {record['task']!r})")
    env = spec(record["task"]).make()
    try:
        reward.check_spaces(env, record["task"])
    finally:
        env.close()


def _same_reward(a: Path, b: Path) -> bool:
    return all((a / n).is_file() and (b / n).is_file() and (a / n).read_bytes() == (b / n).read_bytes()
               for n in REWARD_FILES)


def _copy_reward(source: Path, target: Path) -> None:
    """Copy the two files of a checked reward into ``target``, atomically (the folder whole or not at all)."""
    with atomic_dir(target) as tmp:
        for name in REWARD_FILES:
            (tmp / name).write_bytes((source / name).read_bytes())


def _move_reward(source_record: Path, target_record: Path, warn: Any) -> None:
    """Move the reward beside ``source_record`` (if any) to beside ``target_record``; one
    already there, the same, makes it a copy to remove; a different one leaves it where it is."""
    source, target = source_record.with_suffix(REWARD_SUFFIX), target_record.with_suffix(REWARD_SUFFIX)
    if not source.is_dir():
        return
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(source, target)
    elif _same_reward(source, target):
        shutil.rmtree(source)
    else:
        warn(f"kept {source}: {target} holds a different reward")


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
                _move_reward(source, target, warn)  # the reward first: a record never waits for it
                os.replace(source, target)
                moved.append(record_cell_name(r))
                warn(f"moved {source} to {target} (records are filed by suite)")
            elif _same_record(target, r):
                _move_reward(source, target, warn)
                source.unlink()
                warn(f"removed {source}: the same record is filed as {target}")
            else:
                warn(f"kept {source}: {target} holds a different run of that cell")
    return moved


def _read_record(path: Path) -> dict[str, Any] | None:
    try:
        return load_json_limited(path, what=str(path))
    except PagarBenchError:
        return None


def _same_record(path: Path, record: dict[str, Any]) -> bool:
    return _read_record(path) == record


def transfer_key(entry: dict[str, Any]) -> tuple[str, str]:
    """What a record holds one ``transfer`` entry per: (task, protocol)."""
    return entry["task"], entry["protocol"]


def merge_transfer(published: Any, record: dict[str, Any]) -> tuple[dict[str, Any] | None, str]:
    """``published`` with the ``transfer`` entries of ``record`` it lacks added, when the two
    are the same run: equal but for ``transfer``, and equal entries where both have one for a
    task (a measurement is never replaced). Otherwise (None, why)."""
    if not isinstance(published, dict):
        return None, "holds no readable record"
    if {k: v for k, v in published.items() if k != "transfer"} != {k: v for k, v in record.items() if k != "transfer"}:
        return None, "already holds a different run"
    entries = {transfer_key(e): e for e in published.get("transfer", [])}
    for entry in record.get("transfer", []):
        if entries.setdefault(transfer_key(entry), entry) != entry:
            task, protocol = transfer_key(entry)
            return None, f"already holds another transfer measurement on {task} ({protocol}) of the same run"
    merged = dict(published)
    if entries:
        merged["transfer"] = list(entries.values())
    return merged, ""


class Added(NamedTuple):
    """What :func:`add_records` did: cells added, already there, updated (their record given
    newer ``transfer`` entries) and given their reward."""

    added: list[str]
    present: list[str]
    updated: list[str]
    rewards: list[str]


def add_records(records: Sequence[dict[str, Any]], into: str | os.PathLike, *, raw: Sequence[bytes] | None = None,
                rewards: Sequence[Path | None] | None = None) -> Added:
    """Add valid ``records`` to ``into/runs/<suite>``, each with its saved reward where
    ``rewards`` (one folder or None per record) gives one, beside it as ``<cell>.reward/``.

    All are checked before any is written: a record whose cell holds a different record
    (other than by newer ``transfer`` entries, which are added: :func:`merge_transfer`), a
    reward that is not the run's (:func:`check_reward`) or one whose cell holds a different
    reward refuses the whole batch. ``raw`` (the records' original bytes) is written as it
    is. ``into/runs`` is expected filed by suite already (:func:`file_by_suite`).
    """
    runs = Path(into) / "runs"
    names = [record_cell_name(r) for r in records]
    targets = [published_path(runs, r) for r in records]
    rewards = list(rewards) if rewards is not None else [None] * len(records)
    seen: dict[Path, int] = {}
    for i, (name, target) in enumerate(zip(names, targets)):
        if target in seen:
            raise PagarBenchError(f"the runs {seen[target]} and {i} are both {name}: one record per cell")
        seen[target] = i
    done = Added([], [], [], [])
    merged: dict[str, dict[str, Any]] = {}
    for name, record, target in zip(names, records, targets):
        if not target.exists():
            done.added.append(name)
            continue
        published = _read_record(target)
        if published == record:
            done.present.append(name)
            continue
        update, why = merge_transfer(published, record)
        if update is None:
            raise PagarBenchError(f"{target} {why} of cell {name}; nothing was added "
                                  "(a published run is never replaced: remove it by hand if it is wrong)")
        if update == published:
            done.present.append(name)
        else:
            merged[name] = update
            done.updated.append(name)
    copies = []
    for name, record, target, folder in zip(names, records, targets, rewards):
        if folder is None:
            continue
        beside = target.with_suffix(REWARD_SUFFIX)
        if beside.exists():  # checked when it was published
            if not _same_reward(Path(folder), beside):
                raise PagarBenchError(f"{beside} already holds a different reward of cell {name}; nothing was added "
                                      "(a published reward is never replaced: remove it by hand if it is wrong)")
        else:
            check_reward(record, Path(folder))
            copies.append((Path(folder), beside))
            done.rewards.append(name)
    for folder, beside in copies:  # the rewards first: a record on the board never waits for its reward
        beside.parent.mkdir(parents=True, exist_ok=True)
        _copy_reward(folder, beside)
    for name, target, record, data in zip(names, targets, records, raw or [None] * len(records)):
        if name in done.added:
            if data is None:
                write_json_atomic(target, record, indent=1)
            else:
                with atomic_file(target) as tmp:
                    tmp.write_bytes(data)
        elif name in merged:
            write_json_atomic(target, merged[name], indent=1)
    return done


def output_lock(out: str | os.PathLike, warn: Any = None) -> Any:
    """The lock :func:`pagar_bench.publish.publish` and :func:`submit` hold on ``out``: an
    exclusive ``flock`` on the folder itself, one writer at a time (docs/publishing.md);
    ``warn`` hears once that it waits for another holder."""
    return directory_lock(out, None if warn is None else lambda: warn(
        f"waiting for another publish or submit into {out} to finish"))


class Submitted(NamedTuple):
    """What :func:`submit` did: the cells added, those already there, and for each of them
    (board, why): the board it is ranked on and, for ``custom``, why it is not a suite's
    (:func:`pagar_bench.protocol.record_placement`); the cells whose published record got
    newer ``transfer`` entries, and those given their reward."""

    added: list[str]
    present: list[str]
    boards: dict[str, tuple[str, str]]
    updated: list[str]
    rewards: list[str]


def submit(path: str | os.PathLike, into: str | os.PathLike = "leaderboards",
           reward: str | os.PathLike | None = None) -> Submitted:
    """Validate the external results in ``path`` (one record or a list) and add them to
    ``into/runs/<suite>``; a one-record submission may bring the run's saved reward
    (``reward``, by default the folder ``<path stem>.reward/`` beside it where there is
    one), checked as a sweep's is (:func:`check_reward`) and published beside the record.
    Raises :class:`~pagar_bench.records.InvalidRunError` naming the first problem; nothing
    is added unless everything is valid."""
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
    if reward is None and not isinstance(data, list) and path.with_suffix(REWARD_SUFFIX).is_dir():
        reward = path.with_suffix(REWARD_SUFFIX)
    if reward is not None and isinstance(data, list):
        raise InvalidRunError(f"{path}: a reward goes with a submission of one run, this one holds {len(items)}")
    with output_lock(into):
        file_by_suite(Path(into) / "runs")
        done = add_records(records, into, rewards=None if reward is None else [Path(reward)])
    return Submitted(done.added, done.present, {record_cell_name(r): record_placement(r) for r in records},
                     done.updated, done.rewards)


def is_published(results: str | os.PathLike, out: str | os.PathLike) -> bool:
    """Whether ``out`` shows every valid record of ``results``: each is filed there as it
    is (or with more ``transfer`` entries), with its reward where ``results`` has one, and
    ``out/leaderboard.json`` was generated from as many records as ``out/runs`` holds. False
    after a publish stopped between filing a record and regenerating the boards (the record
    is there, its boards are not) or before it filed one."""
    out = Path(out)
    index = last_index(out)
    if index is None:
        return False
    found, _ = load_records_with_paths(runs_folder(results))
    target_runs = out / "runs"
    for r, path in found:
        target = published_path(target_runs, r)
        published = _read_record(target)
        if published is None or merge_transfer(published, r)[0] != published:
            return False
        if reward_path(path) is not None and not target.with_suffix(REWARD_SUFFIX).is_dir():
            return False
    return index.get("runs") == len(load_records(target_runs)[0])


def last_index(out: Path) -> dict[str, Any] | None:
    """``out/leaderboard.json`` as the last publish wrote it; None if missing or unreadable."""
    try:
        index = load_json_limited(out / "leaderboard.json", 64 << 20, 64)
    except PagarBenchError:
        return None
    return index if isinstance(index, dict) else None
