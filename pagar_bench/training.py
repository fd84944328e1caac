"""One training run, recorded and resumable: what ``pagar-bench train`` and the sweeps execute.

A run learns with one algorithm on one task from one set of demonstrations, evaluates the
policy on held-out seeds at fixed frame checkpoints (the learning curve), and writes into
its directory: ``run.json`` (config, seeds, versions, both frame counts, the curve, final
metrics, wall time, peak memory, what it takes to reproduce it), ``learner/`` (weights, no
pickle), ``reward/`` (loadable by :meth:`LearnedReward.load`) and TensorBoard logs under
``tb/``.

How runs are evaluated, checkpointed, resumed and recorded when they fail, and why: ``docs/runs.md``.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import json
import math
import os
import resource
import shlex
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from pagar_bench import demos as demos_module
from pagar_bench.acceptance import evaluate
from pagar_bench.algorithms import ALGORITHMS, learner_class
from pagar_bench.algorithms.persistence import load_learner
from pagar_bench.algorithms.protocols import PROTOCOLS, protocol_overrides
from pagar_bench.errors import CorruptFileError, DivergedError, PagarBenchError
from pagar_bench.files import atomic_dir, check_writable, clean_interrupted_writes, load_json_limited, \
    write_json_atomic
from pagar_bench.records import MAX_RECORD_BYTES, MAX_RECORD_DEPTH, run_record, validate_run
from pagar_bench.tasks import spec
from pagar_bench.tasks.seeds import MAX_RUN_SEED, PER_DEMO_SET
from pagar_bench.validation import MAX_FRAMES, check_config_values, check_int, is_number

CHECKPOINT_DIR = "checkpoint"
CHECKPOINT_FORMAT = "pagar-bench-checkpoint"
CHECKPOINT_FORMAT_VERSION = 1
MAX_STATE_BYTES = 16 << 20  # state.json: mostly the curve
MAX_STATE_DEPTH = 16
#: what a run writes into its folder (all that interrupted-write clean-up may touch there)
OUTPUTS = ("run.json", "learner", "reward", CHECKPOINT_DIR, "write-probe")


@dataclass
class RunConfig:
    """What defines a run (the CLI's ``train`` flags, one to one)."""

    algo: str
    task: str
    demos: int = 10
    demo_quality: str = "optimal"
    demo_task: str | None = None  # transfer: demonstrations of another task
    demo_seed: int = 0
    frames: int = 200_000
    seed: int = 0
    eval_every: int = 25_000
    eval_episodes: int = 20
    final_eval_episodes: int = 100
    eval_deterministic: bool | None = None  # None: the task's default (default_eval_deterministic)
    overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    checkpoint_every: int | None = None  # frames between checkpoints (None: every evaluation; 0: none)
    protocol: str = "ours"  # the learner settings it runs with before its overrides (protocols.PROTOCOLS)
    train_curve: bool = False  # record the training episodes' return at every iteration (the paper's plot)

    def __post_init__(self) -> None:
        if self.eval_deterministic is None and isinstance(self.task, str):
            try:
                self.eval_deterministic = default_eval_deterministic(self.task)
            except PagarBenchError:
                pass  # an unknown task: check_run_config names it

    def recorded(self) -> dict[str, Any]:
        """The run as its record's ``run`` holds it: every field, except those added since
        records were first made while they are at their default (so a record made without
        them is the same bytes; a record without one had its default)."""
        out = dataclasses.asdict(self)
        for key, default in RECORDED_IF_SET.items():
            if out[key] == default:
                del out[key]
        return out


#: run fields a record holds only when set: those added after records were made, and their default
RECORDED_IF_SET = {"protocol": "ours", "train_curve": False}
#: the most points of a run's ``train_curve`` (one an iteration: the first this many are kept)
MAX_TRAIN_CURVE = 10_000
#: the learner's metrics a run with ``train_curve`` also records at every iteration, in its
#: ``learner_curve`` (those the learner reports: PAGAR's multiplier c, J_IRL, the regret and
#: the regret's share of the reward's gradient; GAIL's and VAIL's J_IRL)
LEARNER_CURVE_METRICS = {"multiplier": "reward/multiplier", "irl_loss": "reward/irl_loss",
                         "regret": "reward/regret", "regret_grad_share": "reward/regret_grad_share"}
#: the most iterations of a ``learner_curve`` (the first this many: the minigrid-authors suite's
#: longest runs have 1000; the record stays well under MAX_RECORD_BYTES)
MAX_LEARNER_CURVE = 2_000


def default_eval_deterministic(task: str | Any) -> bool:
    """How a task's runs are evaluated unless told: the mean action for Box action spaces,
    sampled actions otherwise (see the module docstring)."""
    return _box_actions(spec(task).id)


@functools.lru_cache(maxsize=None)
def _box_actions(task_id: str) -> bool:
    t = spec(task_id)
    env = t.make()
    try:
        return isinstance(env.action_space, spaces.Box)
    finally:
        env.close()


def check_run_config(run: RunConfig, where: str = "run") -> None:
    """Check every field of ``run`` (types, ranges, the overrides against the learner's
    config); raise a :class:`PagarBenchError` naming the field, before anything runs."""
    if not isinstance(run.algo, str) or run.algo not in ALGORITHMS:
        raise PagarBenchError(f"{where}: unknown algorithm {str(run.algo)[:40]!r}; choose one of {', '.join(ALGORITHMS)}")
    for name in ("task", "demo_task"):
        value = getattr(run, name)
        if value is None and name == "demo_task":
            continue
        if not isinstance(value, str) or len(value) > 128:
            raise PagarBenchError(f"{where}: {name} must be a task id, got {value!r}"[:200])
        spec(value)  # UnknownTaskError, with the nearest ids
    check_int(run.demos, "demos", 1, PER_DEMO_SET, where)
    if run.demo_quality not in demos_module.QUALITIES:
        raise PagarBenchError(f"{where}: demo_quality must be one of {', '.join(demos_module.QUALITIES)}, "
                              f"got {run.demo_quality!r}"[:200])
    check_int(run.demo_seed, "demo_seed", 0, MAX_RUN_SEED, where)
    check_int(run.frames, "frames", 1, MAX_FRAMES, where)
    check_int(run.seed, "seed", 0, MAX_RUN_SEED, where)
    check_int(run.eval_every, "eval_every", 1, MAX_FRAMES, where)
    check_int(run.eval_episodes, "eval_episodes", 1, 100_000, where)
    check_int(run.final_eval_episodes, "final_eval_episodes", 1, 100_000, where)
    if not isinstance(run.eval_deterministic, bool):
        raise PagarBenchError(f"{where}: eval_deterministic must be true or false, got {run.eval_deterministic!r}")
    if run.checkpoint_every is not None:
        check_int(run.checkpoint_every, "checkpoint_every", 0, MAX_FRAMES, where)
    if not isinstance(run.train_curve, bool):
        raise PagarBenchError(f"{where}: train_curve must be true or false, got {run.train_curve!r}"[:200])
    if not isinstance(run.protocol, str) or run.protocol not in PROTOCOLS:
        raise PagarBenchError(f"{where}: protocol must be one of {', '.join(PROTOCOLS)}, got {run.protocol!r}"[:200])
    check_config_values(learner_class(run.algo).Config, learner_overrides(run), f"{where} protocol {run.protocol}")
    check_config_values(learner_class(run.algo).Config, run.overrides, f"{where} overrides")


def learner_overrides(run: RunConfig) -> dict[str, Any]:
    """What the run changes of its learner's defaults: its protocol's settings, then its overrides."""
    return {**protocol_overrides(run.protocol, run.algo, run.task), **run.overrides}


def run_config_from_dict(values: Any, where: str) -> RunConfig:
    """A :class:`RunConfig` from JSON (a checkpoint's, a record's ``run``), fully checked."""
    if not isinstance(values, dict):
        raise CorruptFileError(f"{where}: the run config must be a JSON object")
    names = {f.name for f in dataclasses.fields(RunConfig)}
    unknown = sorted(set(values) - names)
    missing = sorted({"algo", "task"} - set(values))
    if unknown or missing:
        raise CorruptFileError(f"{where}: run config has unknown {unknown} / missing {missing} fields"[:300])
    run = RunConfig(**values)
    try:
        check_run_config(run, where)
    except PagarBenchError as e:
        raise CorruptFileError(str(e)) from None
    return run


def peak_memory_mb() -> float:
    """Peak resident memory of this process (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def reproduce_command(run: RunConfig) -> str:
    """The ``pagar-bench train`` command line that runs ``run`` again."""
    args = ["pagar-bench", "train", "--algo", run.algo, "--task", run.task, "--demos", str(run.demos),
            "--demo-quality", run.demo_quality, "--demo-seed", str(run.demo_seed), "--frames", str(run.frames),
            "--seed", str(run.seed), "--eval-every", str(run.eval_every), "--eval-episodes", str(run.eval_episodes),
            "--final-eval-episodes", str(run.final_eval_episodes)]
    if run.demo_task:
        args += ["--demo-task", run.demo_task]
    if run.eval_deterministic is not None:
        args += ["--eval-deterministic" if run.eval_deterministic else "--eval-sampled"]
    if run.protocol != "ours":
        args += ["--protocol", run.protocol]
    if run.train_curve:
        args += ["--train-curve"]
    for key, value in sorted(run.overrides.items()):
        text = str(value).lower() if isinstance(value, bool) else (json.dumps(value) if isinstance(value, (list, dict))
                                                                  else str(value))
        args += ["--set", f"{key}={text}"]
    return shlex.join(args)


class _TensorBoard:
    def __init__(self, directory: Path):
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(str(directory))

    def log(self, metrics: dict[str, float], step: int) -> None:
        for k, v in metrics.items():
            if isinstance(v, (int, float)) and np.isfinite(v):
                self.writer.add_scalar(k, v, step)

    def close(self) -> None:
        self.writer.close()


# ---------------------------------------------------------------------------------------
# checkpoints


def _as_json(run: RunConfig) -> dict[str, Any]:
    """``run`` as its record holds it, read back from JSON (tuples become lists), for comparisons."""
    return json.loads(json.dumps(run.recorded()))


def read_checkpoint(directory: str | os.PathLike) -> dict[str, Any] | None:
    """The checkpoint ``state.json`` in ``directory`` (a run's ``checkpoint/``), validated; None
    when there is none. Raises :class:`CorruptFileError` for anything malformed."""
    state_path = Path(directory) / "state.json"
    if not state_path.is_file():
        return None
    state = load_json_limited(state_path, MAX_STATE_BYTES, MAX_STATE_DEPTH)
    where = str(state_path)
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CorruptFileError(f"{where}: not a pagar-bench checkpoint")
    if state.get("format_version") != CHECKPOINT_FORMAT_VERSION:
        raise CorruptFileError(f"{where}: checkpoint format version {state.get('format_version')!r}, "
                               f"this pagar-bench reads {CHECKPOINT_FORMAT_VERSION}")
    expected = {"format", "format_version", "run", "curve", "warnings", "resumes", "elapsed_s", "demos_fingerprint",
                "frames"}
    optional = {"train_curve", "train_recent", "learner_curve"}  # a run recording its training episodes' returns
    if not expected <= set(state) <= expected | optional:
        raise CorruptFileError(f"{where}: checkpoint fields {sorted(state)} are not {sorted(expected)}"[:300])
    state["run"] = run_config_from_dict(state["run"], where)
    _check_curve(state["curve"], where)
    _check_train_curve(state.get("train_curve", []), state.get("train_recent", []), where)
    _check_learner_curve(state.get("learner_curve", {}), where)
    if (not isinstance(state["warnings"], dict) or len(state["warnings"]) > 64
            or not all(isinstance(k, str) and check_int(v, "warnings", 0, 10**15, where) >= 0
                       for k, v in state["warnings"].items())):
        raise CorruptFileError(f"{where}: warnings must map names to counts")
    if not isinstance(state["resumes"], list) or len(state["resumes"]) > 10_000 or not all(
            isinstance(r, dict) and set(r) == {"frames", "wall_time_s"} for r in state["resumes"]):
        raise CorruptFileError(f"{where}: resumes is malformed")
    if not is_number(state["elapsed_s"]) or state["elapsed_s"] < 0:
        raise CorruptFileError(f"{where}: elapsed_s must be a non-negative number")
    if not isinstance(state["demos_fingerprint"], str) or len(state["demos_fingerprint"]) > 80:
        raise CorruptFileError(f"{where}: demos_fingerprint is malformed")
    check_int(state["frames"], "frames", 0, MAX_FRAMES, where)
    return state


_POINT_KEYS = {"frames", "protagonist_frames", "success_rate", "ci_low", "ci_high", "mean_return", "episodes",
               "wall_time_s"}


def _check_curve(curve: Any, where: str) -> None:
    if not isinstance(curve, list) or len(curve) > 100_000:
        raise CorruptFileError(f"{where}: curve must be a list of evaluation points")
    previous = -1
    for i, point in enumerate(curve):
        if not isinstance(point, dict) or set(point) != _POINT_KEYS or not all(is_number(v) for v in point.values()):
            raise CorruptFileError(f"{where}: curve[{i}] is not an evaluation point")
        if not isinstance(point["frames"], int) or point["frames"] <= previous:
            raise CorruptFileError(f"{where}: curve[{i}]: frames must increase along the curve")
        previous = point["frames"]


def _check_train_curve(points: Any, recent: Any, where: str) -> None:
    if (not isinstance(points, list) or len(points) > MAX_TRAIN_CURVE
            or not all(isinstance(p, list) and len(p) == 2 and all(is_number(v) for v in p) for p in points)):
        raise CorruptFileError(f"{where}: train_curve must be a list of [protagonist frames, return] pairs")
    if not isinstance(recent, list) or len(recent) > 4096 or not all(is_number(v) for v in recent):
        raise CorruptFileError(f"{where}: train_recent must be a list of returns")


def _check_learner_curve(columns: Any, where: str) -> None:
    if (not isinstance(columns, dict) or len(columns) > 1 + len(LEARNER_CURVE_METRICS)
            or not set(columns) <= {"protagonist_frames", *LEARNER_CURVE_METRICS}
            or not all(isinstance(v, list) and len(v) <= MAX_LEARNER_CURVE
                       and all(x is None or is_number(x) for x in v) for v in columns.values())
            or len({len(v) for v in columns.values()}) > 1):
        raise CorruptFileError(f"{where}: learner_curve must map metric names to equally long lists of numbers")


def _six_digits(value: Any) -> float | None:
    """``value`` to 6 significant digits; None when it is not a finite number."""
    return float(f"{value:.6g}") if is_number(value) and math.isfinite(value) else None


class TrainCurve:
    """The training episodes' return at every iteration, as the PAGAR authors' logs have it
    (their plots' y): the mean env return of the protagonist's episodes that ended during the
    iteration's rollout, padded with the latest earlier ones (at first with zeros) up to one
    episode per env when fewer ended (torch-ac's ``keep = max(done, procs)``); one point
    ``[protagonist_frames, return]`` per iteration, the first :data:`MAX_TRAIN_CURVE` kept."""

    def __init__(self, n_envs: int, points: list[list[float]] | None = None, recent: list[float] | None = None,
                 learner_columns: dict[str, list[float | None]] | None = None):
        self.points = [list(p) for p in points or []]
        self.recent = collections.deque(recent if recent is not None else [0.0] * n_envs, maxlen=n_envs)
        #: the learner curve: protagonist frames and each of LEARNER_CURVE_METRICS the learner
        #: reported at its first iteration, one entry per iteration (None: not finite, or not reported)
        self.learner_columns = {k: list(v) for k, v in (learner_columns or {}).items()}

    def add(self, learner: Any) -> None:
        returns = learner.agents[0].stats.drained
        self.recent.extend(returns)
        value = float(np.mean(returns)) if len(returns) >= self.recent.maxlen else float(np.mean(self.recent))
        if len(self.points) < MAX_TRAIN_CURVE:
            self.points.append([learner.protagonist_frames, round(value, 6)])
        metrics = getattr(learner, "metrics", None) or {}
        if not self.learner_columns:
            self.learner_columns = {"protagonist_frames": [], **{name: [] for name, key in LEARNER_CURVE_METRICS.items()
                                                                 if key in metrics}}
        if len(self.learner_columns["protagonist_frames"]) < MAX_LEARNER_CURVE:
            self.learner_columns["protagonist_frames"].append(learner.protagonist_frames)
            for name, column in self.learner_columns.items():
                if name != "protagonist_frames":
                    column.append(_six_digits(metrics.get(LEARNER_CURVE_METRICS[name])))

    def state(self) -> dict[str, Any]:
        return {"train_curve": [list(p) for p in self.points], "train_recent": list(self.recent),
                "learner_curve": {k: list(v) for k, v in self.learner_columns.items()}}


def _save_checkpoint(out_dir: Path, learner, state: dict[str, Any]) -> None:
    with atomic_dir(out_dir / CHECKPOINT_DIR) as tmp:
        learner.save(tmp / "learner", training_state=True)
        write_json_atomic(tmp / "state.json", state, indent=1)


def _existing_record(out_dir: Path, run: RunConfig) -> dict[str, Any] | None:
    """The finished record of ``run`` in ``out_dir`` (None if there is none); a diverged run raises again."""
    path = out_dir / "run.json"
    if not path.is_file():
        return None
    record = load_json_limited(path, MAX_RECORD_BYTES, MAX_RECORD_DEPTH)
    if not isinstance(record, dict):
        raise CorruptFileError(f"{path}: not a run record")
    wanted = _as_json(run)
    recorded = record.get("run")
    if isinstance(recorded, dict):
        recorded = {"checkpoint_every": None, **recorded}
    if recorded != wanted:
        raise PagarBenchError(f"{out_dir} holds another run (its run.json has other settings); "
                              "resume it with its own settings (pagar-bench train --resume DIR) or pick a new --out")
    if record.get("status") == "diverged":
        raise DivergedError(f"{record.get('error', 'the run diverged')} (recorded in {path})"[:600])
    return validate_run(record, what=str(path))


# ---------------------------------------------------------------------------------------
# the run


def train(run: RunConfig, out: str | os.PathLike | None = None, *, progress: bool = False,
          tensorboard: bool = True, resume: bool = False) -> dict[str, Any]:
    """Execute ``run``; return its record (also written to ``out/run.json`` when ``out`` is given).

    With ``resume=True`` and ``out`` holding this run's checkpoint, training continues from
    it; holding this run's finished record, that record is returned and nothing runs.
    Raises :class:`DivergedError` (after writing the diverged record) when the weights
    become non-finite, :class:`WriteError` when ``out`` cannot be written.
    """
    torch.set_num_threads(1)
    check_run_config(run)
    task = spec(run.task)
    demo_task = spec(run.demo_task) if run.demo_task else task
    klass = learner_class(run.algo)
    out_dir = Path(out) if out is not None else None
    saved = None
    if out_dir is not None:
        check_writable(out_dir)  # a read-only or full folder fails now, not after hours of training
        clean_interrupted_writes(out_dir, OUTPUTS)
        if resume:
            done = _existing_record(out_dir, run)
            if done is not None:
                return done
            saved = read_checkpoint(out_dir / CHECKPOINT_DIR)
            if saved is not None and _as_json(saved["run"]) != _as_json(run):
                raise PagarBenchError(f"the checkpoint in {out_dir} is of another run (other settings); resume it "
                                      "with `pagar-bench train --resume DIR`, or train into a new --out")
    session_start = time.time()
    elapsed_before = saved["elapsed_s"] if saved else 0.0

    def wall_time() -> float:
        return round(elapsed_before + time.time() - session_start, 2)

    demos = demos_module.load(demo_task, episodes=run.demos, quality=run.demo_quality, seed=run.demo_seed)
    fingerprint = demos.fingerprint()
    if saved is not None:
        if saved["demos_fingerprint"] != fingerprint:
            raise PagarBenchError(f"the demonstrations differ from those the checkpoint in {out_dir} was trained on "
                                  "(a changed expert or cache?); the run cannot be resumed: start it again")
        learner = load_learner(out_dir / CHECKPOINT_DIR / "learner", demos)  # RNG streams included
        curve: list[dict[str, Any]] = saved["curve"]
        learner.warnings = dict(saved["warnings"])
        resumes = saved["resumes"] + [{"frames": learner.frames, "wall_time_s": round(elapsed_before, 2)}]
    else:
        learner = klass(task, demos, seed=run.seed, **learner_overrides(run))
        curve, resumes = [], []
    train_curve = None
    if run.train_curve:
        train_curve = TrainCurve(getattr(learner.config, "n_envs", 1), saved.get("train_curve") if saved else None,
                                 saved.get("train_recent") if saved else None,
                                 saved.get("learner_curve") if saved else None)
    tb = None
    if out_dir is not None and tensorboard:
        tb = _TensorBoard(out_dir / "tb")
        learner.logger = tb

    last_evaluation: list[Any] = [None, None]  # (frames, result) of the curve's latest point

    def evaluation_point(l) -> None:
        episodes = run.final_eval_episodes if l.frames >= run.frames else run.eval_episodes
        result = evaluate(l.policy, task, episodes=episodes, deterministic=run.eval_deterministic)
        last_evaluation[:] = [l.frames, result]
        curve.append({
            "frames": l.frames,
            "protagonist_frames": l.protagonist_frames,
            "success_rate": result.success_rate,
            "ci_low": result.ci_low,
            "ci_high": result.ci_high,
            "mean_return": result.mean_return,
            "episodes": result.episodes,
            "wall_time_s": wall_time(),
        })
        if tb is not None:
            tb.log({"eval/success_rate": result.success_rate, "eval/mean_return": result.mean_return}, l.frames)

    every = run.eval_every if run.checkpoint_every is None else run.checkpoint_every

    def checkpoint(l) -> None:
        _save_checkpoint(out_dir, l, {
            "format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_FORMAT_VERSION,
            "run": dataclasses.asdict(run), "curve": curve, "warnings": dict(l.warnings), "resumes": resumes,
            "elapsed_s": wall_time(), "demos_fingerprint": fingerprint, "frames": l.frames,
            **(train_curve.state() if train_curve is not None else {}),
        })

    next_checkpoint = [(learner.frames // every + 1) * every if every else None]

    def after_iteration(l) -> None:
        if train_curve is not None:
            train_curve.add(l)
        if out_dir is None or next_checkpoint[0] is None or l.frames < next_checkpoint[0] or l.frames >= run.frames:
            return
        checkpoint(l)
        next_checkpoint[0] = (l.frames // every + 1) * every

    def record(status: str, final: dict[str, Any] | None, error: str | None = None) -> dict[str, Any]:
        return run_record(run, status, task=task.id, demo_task=demo_task.id, demos=demos, fingerprint=fingerprint,
                          learner=learner, curve=curve, resumes=resumes, wall_time_s=wall_time(),
                          peak_memory_mb=round(peak_memory_mb(), 1),
                          reproduce={"command": reproduce_command(run), "torch_threads": torch.get_num_threads(),
                                     "torch_deterministic_algorithms": torch.are_deterministic_algorithms_enabled(),
                                     "device": "cpu"},
                          final=final, error=error,
                          train_curve=train_curve.points if train_curve is not None else None,
                          learner_curve=train_curve.learner_columns if train_curve is not None else None)

    try:
        if saved is None:
            evaluation_point(learner)  # the untrained policy: the curve starts at frame 0
            if out_dir is not None and every:
                checkpoint(learner)  # so that a run killed at once resumes (bit-identically) from here
        learner.learn(run.frames, checkpoint_every=run.eval_every, on_checkpoint=evaluation_point,
                      on_iteration=after_iteration, progress=progress)
    except DivergedError as e:
        if out_dir is not None:
            write_json_atomic(out_dir / "run.json", record("diverged", None, str(e)), indent=1)
        raise
    finally:
        if tb is not None:
            tb.close()
    frames_then, final = last_evaluation
    # the curve's last point played the final episodes already: with the mean action (Box
    # actions) the same policy on the same seeds plays them the same way, so it is the final
    # verdict too. Sampled actions are drawn again: the final verdict is an independent draw
    if not (run.eval_deterministic and frames_then == learner.frames and final is not None
            and final.episodes == run.final_eval_episodes):
        final = evaluate(learner.policy, task, episodes=run.final_eval_episodes, deterministic=run.eval_deterministic)
    result = record("finished", {k: v for k, v in final.to_dict().items() if k != "seeds"})
    if out_dir is not None:
        learner.save(out_dir / "learner")
        learner.export_reward().save(out_dir / "reward")
        write_json_atomic(out_dir / "run.json", result, indent=1)  # the commit point
        shutil.rmtree(out_dir / CHECKPOINT_DIR, ignore_errors=True)
    result["_learner"] = learner
    return result


def resume(out: str | os.PathLike, *, progress: bool = False, tensorboard: bool = True) -> dict[str, Any]:
    """Continue the run whose checkpoint is in ``out`` to its final frame count; return its record.

    A finished run's record is returned as it is; a diverged run raises its
    :class:`DivergedError` again.
    """
    out_dir = Path(out)
    if not out_dir.is_dir():
        raise PagarBenchError(f"nothing to resume at {out_dir}: no such directory")
    clean_interrupted_writes(out_dir, OUTPUTS)
    saved = read_checkpoint(out_dir / CHECKPOINT_DIR)
    if saved is None:
        if (out_dir / "run.json").is_file():
            record = load_json_limited(out_dir / "run.json", 1 << 20, 16)
            if not isinstance(record, dict) or not isinstance(record.get("run"), dict):
                raise CorruptFileError(f"{out_dir / 'run.json'}: not a run record")
            run = run_config_from_dict({"checkpoint_every": None, **record["run"]}, str(out_dir / "run.json"))
            return train(run, out_dir, progress=progress, tensorboard=tensorboard, resume=True)
        raise PagarBenchError(f"nothing to resume in {out_dir}: no {CHECKPOINT_DIR}/ and no run.json; "
                              "start the run with `pagar-bench train ... --out DIR`")
    return train(saved["run"], out_dir, progress=progress, tensorboard=tensorboard, resume=True)
