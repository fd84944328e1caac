"""The run record as a file: its published schema, its checks, its name, reading a folder of them.

A run record is what :func:`pagar_bench.training.train` returns and writes as ``run.json``
(schema :data:`RUN_SCHEMA_ID`, its fields laid out by :func:`run_record`). The same checks guard every place a record is read: a
sweep deciding whether a cell is finished, the statistics and the publisher, and
``pagar-bench submit`` taking results from strangers. A record is accepted only when

1. the file is at most :data:`MAX_RECORD_BYTES` and nested at most :data:`MAX_RECORD_DEPTH`
   deep (checked before parsing, :func:`pagar_bench.files.load_json_limited`);
2. it satisfies ``pagar_bench/schemas/run.schema.json`` (types, required fields, rates in
   [0, 1], seeds in the range the seed scheme allows, positive budgets, size limits on
   strings and lists) - the schema is the published contract, shipped with the package
   and copied next to every published leaderboard;
3. it is consistent in ways a schema cannot say: the task is registered (and named by its
   canonical id), the acceptance threshold and verdict are the task's own (a submission
   cannot lower the bar), the fields repeated in ``run`` agree, frames and protagonist
   frames never decrease along the curve, protagonist frames never exceed all frames, and
   the curve runs from frame 0 to the run's frames and protagonist frames (the statistics
   read it at fractions of the budget); the optional ``train_curve`` (the training episodes'
   return at each iteration) never goes back in protagonist frames nor past the run's, nor do the
   optional ``learner_curve``'s (the learner's metrics at each iteration), whose columns are
   equally long; the optional ``transfer`` entries (a fresh agent on
   the run's saved reward, :mod:`pagar_bench.transfer`) name registered tasks by their ids,
   one entry per task and protocol, with successes, rate and interval that agree.

Every failure is an :class:`InvalidRunError`, one line naming the file, the field and the
problem. The identity of a run - task, algorithm, demonstrations, seed - gives its file
name (:func:`cell_name`), so a folder holds at most one record per grid cell.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable

from pagar_bench.errors import CorruptFileError, PagarBenchError
from pagar_bench.files import load_json_limited
from pagar_bench.provenance import git_commit, git_dirty, machine, versions
from pagar_bench.tasks import spec

RUN_SCHEMA_ID = "pagar-bench-run/1"  # the schema file's $id (and its "schema" const)
#: the protocol (and its version) of the transfer entries :mod:`pagar_bench.transfer` makes now:
#: 2, the fresh agent learns from the reward normalised on MiniGrid (``retrain``'s
#: ``normalize_reward`` default; the entry's ``normalize_reward`` says); 1 (older entries, kept
#: in their records and off the boards) from the raw reward everywhere
TRANSFER_PROTOCOL = "pagar-bench-transfer/2"
#: the first transfer protocol: the fresh agent learned from the raw reward (records, rows and
#: files made before an entry named its protocol are this one's)
FIRST_TRANSFER_PROTOCOL = "pagar-bench-transfer/1"


def transfer_normalises(task: str) -> bool:
    """Whether protocol 2's fresh agent learns from the normalised reward on ``task`` (a
    registered id): on MiniGrid, as our learners' PPO does there; elsewhere from the raw one."""
    return spec(task).family == "minigrid"
SCHEMA_FILE = Path(__file__).resolve().parent / "schemas" / "run.schema.json"
MAX_RECORD_BYTES = 1 << 20  # a real record is ~5 KB (a 2000-point curve ~400 KB)
MAX_RECORD_DEPTH = 16


class InvalidRunError(CorruptFileError):
    """A run record (or a submission) that is not valid under the published schema and checks."""


def run_record(run: Any, status: str, *, task: str, demo_task: str, demos: Any, fingerprint: str, learner: Any,
               curve: list[dict[str, Any]], resumes: list[dict[str, Any]], wall_time_s: float, peak_memory_mb: float,
               reproduce: dict[str, Any], final: dict[str, Any] | None = None, error: str | None = None,
               train_curve: list[list[float]] | None = None,
               learner_curve: dict[str, list[float | None]] | None = None) -> dict[str, Any]:
    """The record of a run, as ``run.json`` holds it (the schema's fields, in this order).

    :param run: the run's :class:`~pagar_bench.training.RunConfig`
    :param status: ``"finished"`` or ``"diverged"``
    :param task: the task's canonical id; ``demo_task``: that of the demonstrations' task
    :param demos: the :class:`~pagar_bench.demos.Demonstrations` learnt from, ``fingerprint`` theirs
    :param learner: the learner as it ends (its config, frames, iterations and warnings)
    :param curve: the evaluation points; ``resumes``: each resume's frames and wall time
    :param wall_time_s: the wall time spent, all sessions; ``peak_memory_mb``: this process's peak
    :param reproduce: what it takes to run it again (command, torch threads and determinism, device)
    :param final: the final held-out evaluation (None for a diverged run)
    :param error: why the run stopped (a diverged run)
    :param train_curve: the training episodes' return at each iteration, ``[protagonist frames,
        return]`` (a run made with ``train_curve``; none: the record has no such field)
    :param learner_curve: with ``train_curve``, the learner's metrics at each iteration, as
        columns: ``protagonist_frames`` and each metric the learner reports (PAGAR's
        ``multiplier``, ``irl_loss``, ``regret``, ``regret_grad_share``), None where not finite
    """
    record = {
        "schema": RUN_SCHEMA_ID,
        "status": status,
        "run": run.recorded() if hasattr(run, "recorded") else dataclasses.asdict(run),
        "algo": run.algo,
        "task": task,
        "demo_task": demo_task,
        "seed": run.seed,
        "demos": {"episodes": run.demos, "quality": run.demo_quality, "seed": run.demo_seed,
                  "steps": demos.num_steps, "expert_success": demos.success_rate, "fingerprint": fingerprint,
                  # a "successful" set: the failed episodes' seeds it passed over
                  **({"passed_over_seeds": demos.header["passed_over_seeds"]}
                     if "passed_over_seeds" in demos.header else {})},
        "learner_config": dataclasses.asdict(learner.config),
        "frames": learner.frames,
        "protagonist_frames": learner.protagonist_frames,
        "iterations": learner.iterations,
        "curve": curve,
        "eval": {"deterministic": run.eval_deterministic, "seed_range": "eval_seeds(n) from 1e9",
                 "episodes_per_checkpoint": run.eval_episodes, "final_episodes": run.final_eval_episodes},
        "warnings": dict(learner.warnings),
        "resumes": resumes,
        "wall_time_s": wall_time_s,
        "peak_memory_mb": peak_memory_mb,
        "reproduce": reproduce,
        "versions": versions(),
        "git_commit": git_commit(),
        "git_dirty": git_dirty(),
        "host": machine(),
    }
    if final is not None:
        record["final"] = final
    if error is not None:
        record["error"] = error
    if train_curve is not None:
        record["train_curve"] = [list(p) for p in train_curve]
    if learner_curve and len(learner_curve) > 1:  # protagonist frames and a metric at least
        record["learner_curve"] = {k: list(v) for k, v in learner_curve.items()}
    return record


@lru_cache(maxsize=1)
def _validator():
    import jsonschema

    schema = json.loads(SCHEMA_FILE.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


_SIZE_LIMITS = {"maxItems": "items, more than the allowed", "minItems": "items, fewer than the required",
                "maxLength": "characters, more than the allowed", "minLength": "characters, fewer than the required",
                "maxProperties": "fields, more than the allowed"}


def _where(path: Iterable[Any]) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "the record"


def validate_run(record: Any, what: str = "run record") -> dict[str, Any]:
    """Check ``record`` against the schema and the semantic checks; return it.

    Raises :class:`InvalidRunError` naming ``what``, the field and the problem.
    """
    import jsonschema

    errors = sorted(_validator().iter_errors(record), key=lambda e: (list(e.path), e.message))
    if errors:
        err = jsonschema.exceptions.best_match(errors)
        if err.validator in _SIZE_LIMITS and hasattr(err.instance, "__len__"):  # not the whole list
            message = f"has {len(err.instance):,} {_SIZE_LIMITS[err.validator]} {err.validator_value:,}"
        else:
            message = err.message if len(err.message) <= 160 else err.message[:160] + "..."
        raise InvalidRunError(f"{what}: {_where(err.absolute_path)}: {message}")

    def bad(field: str, problem: str) -> InvalidRunError:
        return InvalidRunError(f"{what}: {field}: {problem}")

    try:
        task = spec(record["task"])
    except PagarBenchError as e:
        raise bad("task", str(e)) from None
    if task.id != record["task"]:
        raise bad("task", f"{record['task']!r} must be written as the task's id {task.id!r}")
    run = record["run"]
    for field, value in (("algo", record["algo"]), ("seed", record["seed"]),
                         ("demos", record["demos"]["episodes"])):
        if run[field] != value:
            raise bad(f"run.{field}", f"{run[field]!r} disagrees with {value!r} at the top level")
    try:
        run_task = spec(run["task"]).id
    except PagarBenchError as e:
        raise bad("run.task", str(e)) from None
    if run_task != task.id:
        raise bad("run.task", f"{run['task']!r} disagrees with task {task.id!r}")
    if run.get("demo_task") is not None:
        try:
            spec(run["demo_task"])
        except PagarBenchError as e:
            raise bad("run.demo_task", str(e)) from None
    if record["protagonist_frames"] > record["frames"]:
        raise bad("protagonist_frames", "more than frames (every policy's frames count in frames)")
    previous, previous_protagonist = -1, -1
    for i, point in enumerate(record["curve"]):
        if point["frames"] < previous:
            raise bad(f"curve[{i}].frames", "frames go down along the curve")
        if point["protagonist_frames"] < previous_protagonist:
            raise bad(f"curve[{i}].protagonist_frames", "protagonist frames go down along the curve")
        if point["protagonist_frames"] > point["frames"] or point["frames"] > record["frames"]:
            raise bad(f"curve[{i}]", "frames out of order (protagonist <= point <= the run's frames)")
        previous, previous_protagonist = point["frames"], point["protagonist_frames"]
    # the statistics read the curve at fractions of the budget and at the protagonist frames
    # both sides reached: it must span the run, from the untrained policy to the last frame
    curve = record["curve"]
    if curve and (curve[0]["frames"] != 0 or curve[-1]["frames"] != record["frames"]
                  or curve[-1]["protagonist_frames"] != record["protagonist_frames"]):
        raise bad("curve", f"must run from frame 0 to the run's {record['frames']:,} frames "
                           f"({record['protagonist_frames']:,} protagonist frames); it runs from "
                           f"{curve[0]['frames']:,} to {curve[-1]['frames']:,} ({curve[-1]['protagonist_frames']:,})")
    final = record["final"]
    if final["threshold"] != task.acceptance:
        raise bad("final.threshold", f"{final['threshold']} is not the task's acceptance threshold {task.acceptance}")
    if final["acceptable"] != (final["success_rate"] >= task.acceptance):
        raise bad("final.acceptable", f"{final['acceptable']} contradicts success rate {final['success_rate']} "
                                      f"against threshold {task.acceptance}")
    if "successes" in final and abs(final["successes"] / final["episodes"] - final["success_rate"]) > 1e-9:
        raise bad("final.successes", "successes / episodes is not the success rate")
    previous = 0
    for i, (frames, _) in enumerate(record.get("train_curve", [])):
        if frames < previous or frames > record["protagonist_frames"]:
            raise bad(f"train_curve[{i}]", "protagonist frames go down or exceed the run's protagonist frames")
        previous = frames
    columns = record.get("learner_curve", {})
    if len({len(v) for v in columns.values()}) > 1:
        raise bad("learner_curve", "its columns differ in length")
    previous = 0
    for i, frames in enumerate(columns.get("protagonist_frames", [])):
        if frames < previous or frames > record["protagonist_frames"]:
            raise bad(f"learner_curve.protagonist_frames[{i}]",
                      "protagonist frames go down or exceed the run's protagonist frames")
        previous = frames
    _check_transfer(record.get("transfer", []), bad)
    return record


def _check_transfer(entries: list[dict[str, Any]], bad: Any) -> None:
    """The checks of the ``transfer`` entries a schema cannot make."""
    seen: set[tuple[str, str]] = set()
    for i, entry in enumerate(entries):
        where = f"transfer[{i}]"
        try:
            task = spec(entry["task"]).id
        except PagarBenchError as e:
            raise bad(f"{where}.task", str(e)) from None
        if task != entry["task"]:
            raise bad(f"{where}.task", f"{entry['task']!r} must be written as the task's id {task!r}")
        if (task, entry["protocol"]) in seen:
            raise bad(where, f"a second entry for {task} ({entry['protocol']}): one per task and protocol")
        seen.add((task, entry["protocol"]))
        if "successes" in entry and abs(entry["successes"] / entry["episodes"] - entry["success_rate"]) > 1e-9:
            raise bad(f"{where}.successes", "successes / episodes is not the success rate")
        if not entry.get("ci_low", 0.0) <= entry["success_rate"] <= entry.get("ci_high", 1.0):
            raise bad(where, "the success rate lies outside its interval")
        normalised = entry.get("normalize_reward")
        if entry["protocol"] == "pagar-bench-transfer/2" and normalised is not transfer_normalises(task):
            raise bad(f"{where}.normalize_reward", "protocol 2's fresh agent learns from the normalised reward on a "
                                                   "MiniGrid task and from the raw one elsewhere; the entry must say so")


def load_run(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check the record at ``path`` (:class:`CorruptFileError` on any problem)."""
    return validate_run(load_json_limited(path, MAX_RECORD_BYTES, MAX_RECORD_DEPTH), what=str(path))


_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


def slug(text: str) -> str:
    """``text`` as a file-name part: itself when already safe, else a sanitised form plus a
    short hash of the original (two names never share a slug)."""
    safe = _SAFE.sub("-", text).strip("-.")[:48]
    if safe == text:
        return text
    return f"{safe or 'x'}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"


def cell_name(task: str, algo: str, demos: int, seed: int, *, quality: str = "optimal",
              demo_task: str | None = None) -> str:
    """The file name (without ``.json``) of a run: ``DoorKey-6x6-v0__gail__10demos__seed3``.

    ``task`` and ``demo_task`` must be canonical ids. The ``PAGAR/`` prefix is dropped;
    noisy demonstrations and transfer (demonstrations of another task) are spelled out.
    """
    demo_part = f"{demos}demos" + ("" if quality == "optimal" else f"-{quality}")
    if demo_task and demo_task != task:
        demo_part += f"-of-{slug(demo_task.removeprefix('PAGAR/'))}"
    return f"{slug(task.removeprefix('PAGAR/'))}__{slug(algo)}__{demo_part}__seed{seed}"


def record_cell_name(record: dict[str, Any]) -> str:
    """:func:`cell_name` of a (valid) record."""
    demo_task = record["run"].get("demo_task")
    return cell_name(record["task"], record["algo"], record["demos"]["episodes"], record["seed"],
                     quality=record["run"].get("demo_quality", "optimal"),
                     demo_task=spec(demo_task).id if demo_task else None)


def load_runs(folder: str | os.PathLike) -> tuple[list[dict[str, Any]], list[str]]:
    """Every valid record in ``folder`` (``*.json``, sorted by name) and one line per file refused.

    A record stored under a name other than its :func:`cell_name` is refused too: the name
    is how sweeps know a cell is done, so it must not lie.
    """
    records, problems = [], []
    for path in sorted(Path(folder).glob("*.json")):
        try:
            record = load_run(path)
        except PagarBenchError as e:
            problems.append(str(e))
            continue
        if path.stem != record_cell_name(record):
            problems.append(f"{path}: holds the run {record_cell_name(record)}, not the one its name says")
            continue
        records.append(record)
    return records, problems
