"""Train, resume and export the locomotion experts (TQC, SAC or ARS, rl-baselines3-zoo hyperparameters).

    python scripts/train_locomotion.py train --task PAGAR/Hopper-v0 --out runs/experts/hopper [--carry carry/hopper]
    python scripts/train_locomotion.py resume carry/ant27 [--steps N]
    python scripts/train_locomotion.py snapshots runs/experts/hopper [--episodes 20]
    python scripts/train_locomotion.py export runs/experts/hopper --install [--step N] [--as antmaze-ant]

``train`` trains the task's expert into ``OUT`` (a checkpoint every ``--checkpoint-every``
steps; the same command continues a killed run; ``--carry DIR`` also copies each checkpoint,
less its replay buffer, into a folder to commit), ``resume`` goes on with a carried run with
its own settings, ``snapshots`` compares the actors the checkpoints left, and ``export`` writes
one as safetensors + card (``--install``: into ``pagar_bench/experts/weights/``, where
:mod:`pagar_bench.experts.locomotion` loads it). A maintainer's tool, not part of the installed
package (which never imports it). Where the hyperparameters come from, why Ant reads 27
observation dimensions and Swimmer is ARS's, and how checkpoints, carries, resumes, snapshots
and exports work: ``docs/experts.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import json
import shlex
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from pagar_bench.errors import PagarBenchError
from pagar_bench.experts.locomotion import TRAINER, AntExpert, SteeredAnt
from pagar_bench.validation import is_int

# task name -> its algorithm's keyword arguments: for TQC and SAC, beyond rl-zoo's MuJoCo block
# (docs/experts.md says where each comes from)
ZOO_HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    "Hopper": {"top_quantiles_to_drop_per_net": 5},
    "Walker2d": {},
    "HalfCheetah": {"top_quantiles_to_drop_per_net": 0},
    "Ant": {},
    "Swimmer": {"n_delta": 1, "n_top": 1, "learning_rate": 0.02, "delta_std": 0.01, "alive_bonus_offset": 0},
}
ZOO_MUJOCO_BLOCK: dict[str, Any] = {"learning_starts": 10_000}
# task name -> how many leading dimensions of the task's observation its expert reads (the
# others: all). Ant's: qpos[2:] and qvel, not the 78 contact forces, as rl-zoo's Ant agents
# (docs/experts.md says why); its exported actor takes the whole observation, its first
# layer's weights on the contact forces zero (export_actor(obs_dim=...)).
OBSERVATION_DIMS: dict[str, int] = {"Ant": 27}
# algorithm -> (SB3 policy name, the block its tasks share, where the settings come from)
ALGOS: dict[str, tuple[str, dict[str, Any], str]] = {
    "TQC": ("MlpPolicy", ZOO_MUJOCO_BLOCK,
            "rl-baselines3-zoo hyperparams/sac.yml MuJoCo block (c94924e) applied to sb3-contrib TQC; "
            "TQC paper's quantiles dropped per net"),
    "SAC": ("MlpPolicy", ZOO_MUJOCO_BLOCK, "rl-baselines3-zoo hyperparams/sac.yml MuJoCo block (c94924e)"),
    "ARS": ("LinearPolicy", {}, "rl-baselines3-zoo hyperparams/ars.yml Swimmer-v3 (its hub agent card), 1 env"),
}
CHECKPOINT = "checkpoint"
# other names an exported actor installs under (``export --as``) -> the task it was trained on
INSTALL_NAMES: dict[str, str] = {SteeredAnt.NAME: AntExpert.NAME}  # AntMaze's planner steers SteeredAnt


def algo_class(algo: str) -> type:
    import sb3_contrib
    import stable_baselines3

    return getattr(stable_baselines3 if algo == "SAC" else sb3_contrib, algo)


@dataclass
class LocomotionTrainConfig:
    """One expert-training run; the CLI flags map onto these fields."""

    task: str = "PAGAR/Hopper-v0"
    steps: int = 1_000_000
    seed: int = 0
    checkpoint_every: int = 50_000
    log_every: int = 10_000
    eval_episodes: int = 5
    final_eval_episodes: int = 10
    algo_kwargs: dict[str, Any] = field(default_factory=dict)  # overrides (tests: tiny budgets)

    def __post_init__(self) -> None:
        for name in ("steps", "checkpoint_every", "log_every", "eval_episodes", "final_eval_episodes"):
            value = getattr(self, name)
            if not is_int(value) or value < 1:
                raise PagarBenchError(f"--{name.replace('_', '-')} must be a positive integer, got {value!r}")
        if not isinstance(self.algo_kwargs, dict):
            raise PagarBenchError(f"--algo-kwargs must be a JSON object, got {self.algo_kwargs!r}")

    def task_name(self) -> str:
        from pagar_bench.tasks import spec

        name = spec(self.task).id.removeprefix("PAGAR/").removesuffix("-v0")
        if name not in ZOO_HYPERPARAMETERS:
            raise PagarBenchError(
                f"{self.task} is not a locomotion task; train_locomotion knows {', '.join(ZOO_HYPERPARAMETERS)}"
            )
        return name

    def algo(self) -> str:
        """The algorithm of this task's expert: the task suite's ``LOCOMOTION_EXPERT_ALGOS``,
        which also names the expert."""
        from pagar_bench.tasks.continuous import LOCOMOTION_EXPERT_ALGOS

        return LOCOMOTION_EXPERT_ALGOS[self.task_name()]

    def obs_dims(self) -> int | None:
        """How many leading observation dimensions the expert reads (None: all); see
        :data:`OBSERVATION_DIMS`."""
        return OBSERVATION_DIMS.get(self.task_name())

    def hyperparameters(self) -> dict[str, Any]:
        # a deep copy: SB3 writes into policy_kwargs, which must not change the run's config
        block = ALGOS[self.algo()][1]
        return copy.deepcopy({**block, **ZOO_HYPERPARAMETERS[self.task_name()], **self.algo_kwargs})


def _log(message: str) -> None:
    print(f"[{time.strftime('%Y-%m-%d %H:%M:%S')}] {message}", flush=True)


MONITOR = "train.monitor.csv"


def _monitor_rows(lines: list[str]) -> list[str]:
    """The episode rows of a monitor file's lines (its ``#{...}`` header and ``r,l,t`` line dropped)."""
    return [line for line in lines if line.strip() and not line.startswith("#") and not line.startswith("r,")]


def _prepare_monitor(path: Path, env_id: str, state: dict | None) -> float:
    """Make ``path`` hold a header and exactly the episodes the checkpoint ``state`` has trained on.

    A fresh run (``state`` None) starts a new file. A resume cuts the file back to its size at
    the checkpoint (``state["monitor"]["bytes"]``), dropping the episodes of the stretch lost
    at the kill, which are trained again. A checkpoint written before that field existed (no
    ``monitor`` in its state.json) is cut by steps instead: the episodes whose lengths add up
    to at most the checkpoint's ``num_timesteps`` (exact for a run never resumed before, the
    only kind such a checkpoint can come from); a file without SB3's header gets one. Returns
    the run's ``t_start``, so that the ``t`` column keeps counting from the first start.
    """
    from pagar_bench.files import atomic_file

    def header(t_start: float) -> str:
        return f"#{json.dumps({'t_start': t_start, 'env_id': env_id})}\nr,l,t\n"

    if state is None or not path.is_file():
        t_start = time.time()
        with atomic_file(path) as tmp:
            tmp.write_text(header(t_start))
        return t_start
    monitor = state.get("monitor")
    if monitor is not None:
        with open(path, "r+b") as f:
            f.truncate(min(int(monitor["bytes"]), path.stat().st_size))
        return float(monitor["t_start"])
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    if lines and lines[0].startswith("#"):
        t_start = float(json.loads(lines[0][1:])["t_start"])
    else:  # no header: the t column counted from the run's start; the last row was written at mtime
        rows = _monitor_rows(lines)
        t_start = path.stat().st_mtime - (float(rows[-1].split(",")[2]) if rows else 0.0)
    kept, steps = [], 0
    for row in _monitor_rows(lines):
        steps += int(row.split(",")[1])
        if steps > int(state["num_timesteps"]):
            break
        kept.append(row if row.endswith("\n") else row + "\n")
    with atomic_file(path) as tmp:
        tmp.write_text(header(t_start) + "".join(kept))
    return t_start


def _leading_dims(env: Any, dims: int | None) -> Any:
    """``env`` seen through the first ``dims`` dimensions of its Box observation (None: as it is)."""
    import gymnasium as gym

    if dims is None:
        return env
    space = env.observation_space
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1 or not 0 < dims <= space.shape[0]:
        raise PagarBenchError(f"cannot keep the first {dims} dimensions of observation space {space}")
    return gym.wrappers.TransformObservation(
        env, lambda obs: obs[:dims], gym.spaces.Box(space.low[:dims], space.high[:dims], dtype=space.dtype))


def _make_env(task_id: str, out: Path, t_start: float, obs_dims: int | None = None):
    from stable_baselines3.common.monitor import Monitor

    from pagar_bench.tasks import spec

    # appends to the file _prepare_monitor made ready (header written, lost stretch cut off)
    env = Monitor(_leading_dims(spec(task_id).make(), obs_dims), filename=str(out / MONITOR),
                  override_existing=False)
    env.t_start = t_start  # the t column counts from the run's first start, across resumes
    return env


def _evaluate(model: Any, task_id: str, seeds: list[int], obs_dims: int | None = None) -> float:
    """Mean return of the deterministic policy on ``seeds`` (training-range seeds)."""
    from pagar_bench.acceptance import play_episode
    from pagar_bench.tasks import spec

    env = _leading_dims(spec(task_id).make(), obs_dims)  # the dims the model reads, as in training
    act = lambda obs: model.predict(obs, deterministic=True)[0]  # noqa: E731
    returns = [play_episode(env, act, s)[0] for s in seeds]
    env.close()
    return float(np.mean(returns))


def _eval_seeds(config: LocomotionTrainConfig, count: int) -> list[int]:
    from pagar_bench.tasks import train_seed

    # the last seeds of this run's training range: never used by the training env itself
    return [train_seed(config.seed, 99_000 + i) for i in range(count)]


def _checkpoint_dir(out: Path) -> Path | None:
    """The folder of the run's latest whole checkpoint in ``out`` (None: none). Only reads:
    ``export`` and ``snapshots`` look at a folder another process may be training, so a
    ``.checkpoint.*.old`` is read where it lies, not put back as
    :func:`pagar_bench.files.clean_interrupted_writes` would (the next save removes it)."""
    from pagar_bench.files import load_json_limited

    target = out / CHECKPOINT
    if (target / "state.json").is_file():
        return target
    # killed between the two renames of a checkpoint swap: the previous one is still whole.
    # Several may be left (killed so more than once); the one furthest on is the latest.
    best, best_steps = None, -1
    for old in sorted(out.glob(f".{CHECKPOINT}.*.old")):
        try:
            steps = int(load_json_limited(old / "state.json")["num_timesteps"])
        except (PagarBenchError, KeyError, TypeError, ValueError):
            continue
        if steps > best_steps:
            best, best_steps = old, steps
    return best


def _checkpoint_algo(ckpt: Path, state: dict) -> str:
    """The algorithm that made the checkpoint in ``ckpt``: its ``state.json`` says so; one from
    before ``algo`` was recorded is read from the policy class SB3 wrote into ``model.zip``.
    Refused, naming the checkpoint, when neither tells."""
    if "algo" in state:
        return state["algo"]
    import zipfile

    from pagar_bench.files import ARCHIVE_ERRORS

    module = None
    try:
        with zipfile.ZipFile(ckpt / "model.zip") as archive:
            module = json.loads(archive.read("data"))["policy_class"]["__module__"]
    except ARCHIVE_ERRORS:
        pass
    by_module = {"stable_baselines3.sac.": "SAC", "sb3_contrib.tqc.": "TQC", "sb3_contrib.ars.": "ARS"}
    algo = next((a for prefix, a in by_module.items() if isinstance(module, str) and module.startswith(prefix)), None)
    if algo is None:
        raise PagarBenchError(
            f"{ckpt}: state.json does not say which algorithm made this checkpoint, and model.zip's policy "
            f"class ({module!r}) names none of {', '.join(sorted(set(by_module.values())))}: "
            "train into another --out"
        )
    return algo


def _saved_config(out: Path, ckpt: Path, state: dict) -> LocomotionTrainConfig:
    """The config of the run whose checkpoint (in ``ckpt``) ``state`` is, refused when this
    version trains its task with another algorithm than the one that made the checkpoint."""
    config = LocomotionTrainConfig(**state["config"])
    saved, now = _checkpoint_algo(ckpt, state), config.algo()
    if saved != now:
        raise PagarBenchError(
            f"{out} holds a {saved} run of {config.task}; its expert is trained with {now} now: "
            "train into another --out"
        )
    return config


def _check_same_run(where: Path, ckpt: Path, state: dict, config: LocomotionTrainConfig) -> None:
    """Refuse to go on, in ``config``, with the run whose checkpoint (in ``ckpt``, of the run
    folder or carry ``where``) ``state`` is, when it is another run: another task, seed,
    algorithm overrides or observation dims."""
    saved = _saved_config(where, ckpt, state)
    if (saved.task, saved.seed, saved.algo_kwargs) != (config.task, config.seed, config.algo_kwargs):
        raise PagarBenchError(
            f"{where} holds a run of {saved.task} seed {saved.seed} (algo overrides {saved.algo_kwargs}); "
            "resume it with the same --task/--seed, or train into another --out (and --carry)"
        )
    if state.get("obs_dims") != config.obs_dims():  # a state.json from before the field: all dims
        def reads(dims: int | None) -> str:
            return "the whole observation" if dims is None else f"its first {dims} observation dimensions"
        raise PagarBenchError(
            f"{where} holds a run that read {reads(state.get('obs_dims'))}; {config.task}'s expert reads "
            f"{reads(config.obs_dims())} now (OBSERVATION_DIMS in scripts/train_locomotion.py): "
            "train into another --out"
        )


def _save_checkpoint(model: Any, out: Path, config: LocomotionTrainConfig, wall_s: float, evals: list,
                     resumes: int, t_start: float, refills: list) -> None:
    from pagar_bench.files import atomic_dir, clean_interrupted_writes, write_json_atomic

    monitor = {"bytes": (out / MONITOR).stat().st_size, "t_start": t_start}
    with atomic_dir(out / CHECKPOINT) as tmp:
        model.save(tmp / "model.zip")
        if hasattr(model, "save_replay_buffer"):  # off-policy (TQC); ARS keeps none
            model.save_replay_buffer(tmp / "replay_buffer.pkl")
        write_json_atomic(tmp / "state.json", {"config": asdict(config), "algo": config.algo(),
                                               "obs_dims": config.obs_dims(),
                                               "num_timesteps": int(model.num_timesteps),
                                               "wall_s": wall_s, "evals": evals, "resumes": resumes,
                                               "monitor": monitor, "refills": refills})
    # checkpoint/ is whole again: older ones left by a kill mid-swap (.old) and half-written
    # ones left by a kill mid-save (.tmp) are stale
    clean_interrupted_writes(out, names=[CHECKPOINT])
    _export_card(model, _snapshot_path(out, config, int(model.num_timesteps)),
                 _card(config, out, int(model.num_timesteps), evals, wall_s, None, config.obs_dims()), config)


ACTORS = "actors"
SNAPSHOTS = "snapshots.json"
# a checkpoint restored from a carry (below) has no replay buffer; its state.json says so
NOT_CARRIED = "not carried"


def _save_carry(out: Path, carry: Path) -> None:
    """Copy into ``carry`` what another machine needs to go on with the run in ``out``: the
    latest checkpoint's model (weights and optimiser states, a few MB) and state, the monitor
    file, the actor snapshots and ``snapshots.json``. Not the replay buffer (up to 1M
    transitions, hundreds of MB): a run restored from a carry refills it (:func:`train`).
    ``carry`` is replaced as a whole, so a kill leaves the previous carry (as ``.NAME.*.old``,
    put back by :func:`_training_locks` at the next start).

    A carry is meant to be committed: a session's machine (and ``runs/``) can be gone at the
    next session, and an expert's 1M steps take longer than one session (Ant: ~3.6 h)."""
    from pagar_bench.files import atomic_dir

    ckpt = _checkpoint_dir(out)
    if ckpt is None:
        raise PagarBenchError(f"{out}: no checkpoint to carry")
    with atomic_dir(carry) as tmp:
        (tmp / CHECKPOINT).mkdir()
        for name in ("model.zip", "state.json"):
            shutil.copy2(ckpt / name, tmp / CHECKPOINT / name)
        shutil.copy2(out / MONITOR, tmp / MONITOR)
        if (out / ACTORS).is_dir():
            shutil.copytree(out / ACTORS, tmp / ACTORS)
        if (out / SNAPSHOTS).is_file():
            shutil.copy2(out / SNAPSHOTS, tmp / SNAPSHOTS)


def _restore_carry(carry: Path, state: dict, out: Path) -> None:
    """Make ``out`` hold the run ``carry`` holds, ``state`` its checkpoint's state.json
    (replacing an older checkpoint of that run); the checkpoint is written last, so a kill
    mid-way leaves the old one (or none) and the next start restores again."""
    from pagar_bench.files import atomic_dir, write_json_atomic

    shutil.copy2(carry / MONITOR, out / MONITOR)
    shutil.rmtree(out / ACTORS, ignore_errors=True)  # the carry's history is the run's now
    if (carry / ACTORS).is_dir():
        shutil.copytree(carry / ACTORS, out / ACTORS)
    if (carry / SNAPSHOTS).is_file():
        shutil.copy2(carry / SNAPSHOTS, out / SNAPSHOTS)
    with atomic_dir(out / CHECKPOINT) as tmp:
        shutil.copy2(carry / CHECKPOINT / "model.zip", tmp / "model.zip")
        write_json_atomic(tmp / "state.json", {**state, "replay_buffer": NOT_CARRIED})


def _snapshot_path(out: Path, config: LocomotionTrainConfig, step: int) -> Path:
    return out / ACTORS / f"{config.task_name().lower()}-{step}.safetensors"


def _snapshot_steps(out: Path, config: LocomotionTrainConfig) -> list[int]:
    """The steps of the actor snapshots in ``out/actors/``, ascending (other files ignored)."""
    import re

    pattern = re.compile(rf"{re.escape(config.task_name().lower())}-(\d+)\.safetensors")
    return sorted(int(m[1]) for p in (out / ACTORS).glob("*.safetensors") if (m := pattern.fullmatch(p.name)))


def train_command(config: LocomotionTrainConfig, out: Path) -> str:
    """The ``train`` command line of ``config``: every flag that differs from the default (the
    checkpoint stretch changes where learning is cut, so it is part of the run), plus
    ``--steps`` and ``--seed`` always."""
    defaults = LocomotionTrainConfig(task=config.task)
    flags = [f"--task {shlex.quote(config.task)}", f"--out {shlex.quote(str(out))}", f"--steps {config.steps}",
             f"--seed {config.seed}"]
    for name in ("checkpoint_every", "log_every", "eval_episodes", "final_eval_episodes"):
        if getattr(config, name) != getattr(defaults, name):
            flags.append(f"--{name.replace('_', '-')} {getattr(config, name)}")
    if config.algo_kwargs:
        flags.append(f"--algo-kwargs {shlex.quote(json.dumps(config.algo_kwargs))}")
    return f"{TRAINER} train " + " ".join(flags)


def _card(config: LocomotionTrainConfig, out: Path, frames: int, evals: list, wall_s: float,
          result: dict | None, obs_dims: int | None) -> dict:
    """The training half of an exported actor's card (``result``: the finished run's record;
    ``obs_dims``: the leading observation dimensions the model read, None for all)."""
    return {
        "task": config.task,
        "algo": config.algo(),
        "training": {
            "command": (result or {}).get("command", train_command(config, out)),
            "seed": config.seed,
            "frames": frames,
            "finished": result is not None,
            **({"observation_dims": obs_dims} if obs_dims else {}),
            "hyperparameters": config.hyperparameters(),
            "final_return": (result or {}).get("final_return"),
            "return": _weights_return(frames, evals, result),
            "evals": [e for e in evals if e["step"] <= frames],
            "wall_s": wall_s,
        },
    }


EVAL_SEEDS = "training range, train_seed(seed, 99000 + i)"


def _weights_return(frames: int, evals: list, result: dict | None) -> dict | None:
    """The deterministic return of the weights a card goes with: the finished run's final
    evaluation, else the checkpoint evaluation of step ``frames`` (a snapshot's); None if
    there is neither."""
    if result is not None:
        return {"mean": result["final_return"], "episodes": result["final_return_episodes"], "seeds": EVAL_SEEDS}
    at = [e for e in evals if e["step"] == frames]
    return {"mean": at[-1]["mean_return"], "episodes": at[-1]["episodes"], "seeds": EVAL_SEEDS} if at else None


def export_command(out: Path | str, step: int | None = None, name: str | None = None) -> str:
    """The command that installs the actor of the run in ``out`` (of checkpoint ``step``, as
    ``name``)."""
    return (f"{TRAINER} export {shlex.quote(str(out))} --install"
            + ("" if step is None else f" --step {step}") + ("" if name is None else f" --as {name}"))


def installed_card(card: dict, config: LocomotionTrainConfig, out: Path | str, step: int | None,
                   name: str | None = None) -> dict:
    """``card`` as it is shipped: the run's training command rebuilt from its saved config (older
    snapshot cards left flags out), the command that exported it, and the weights' own return
    (cards written before that field get it from their evaluations)."""
    training = dict(card["training"])
    training["command"] = train_command(config, Path(out))
    training["export_command"] = export_command(out, step, name)
    if training.get("return") is None:
        training["return"] = _weights_return(training["frames"], training.get("evals", []), None)
    return {**card, "training": training}


def _export_card(model: Any, path: Path, card: dict, config: LocomotionTrainConfig) -> Path:
    """``model``'s actor and ``card`` at ``path``, taking the task's whole observation."""
    from pagar_bench.experts.locomotion import export_actor
    from pagar_bench.tasks import spec

    path.parent.mkdir(parents=True, exist_ok=True)
    env = spec(config.task).make()
    obs_dim = int(env.observation_space.shape[0])
    env.close()
    return export_actor(model, path, card, obs_dim=obs_dim)


class _ProgressLog:
    """SB3 callback factory: a log line every ``every`` steps (steps/s over that stretch)."""

    @staticmethod
    def make(every: int):
        from stable_baselines3.common.callbacks import BaseCallback

        class ProgressLog(BaseCallback):
            def _on_training_start(self) -> None:
                self._t0, self._n0 = time.perf_counter(), self.model.num_timesteps

            def _on_step(self) -> bool:
                n = self.model.num_timesteps
                if n // every > self._n0 // every:  # crossed a multiple (robust to steps counted n_envs at once)
                    rate = (n - self._n0) / max(time.perf_counter() - self._t0, 1e-9)
                    recent = [e["r"] for e in list(self.model.ep_info_buffer)[-10:]]
                    mean = f"{np.mean(recent):.1f}" if recent else "n/a"
                    _log(f"step {n:,}  {rate:.1f} steps/s  mean return (last {len(recent)} episodes) {mean}")
                    self._t0, self._n0 = time.perf_counter(), n
                return True

        return ProgressLog()


def train(config: LocomotionTrainConfig, out: str | Path, command: str | None = None,
          carry: str | Path | None = None) -> dict:
    """Train (or resume) the expert of ``config.task`` into ``out``; the result record.

    ``carry``: after each checkpoint, :func:`_save_carry` copies the run there; when ``carry``
    holds the run further on than ``out`` (a new machine: ``out`` has no checkpoint), the run
    goes on from the carry; one of another run is refused before anything is written. Its replay
    buffer was not carried: the first ``learning_starts`` steps after such a restore only
    collect transitions with the restored policy (no gradient steps), as a fresh run's first
    steps do with random actions; these steps count as env steps and are listed in the state's
    and the result's ``refills``.

    One process at a time trains a run folder, and a carry: a second is refused (it would cut
    the first one's monitor file back to the checkpoint and overwrite its checkpoints)."""
    from pagar_bench.tasks import spec

    out = Path(out)
    config.task = spec(config.task).id  # "Hopper" and "PAGAR/Hopper-v0" are the same run
    config.task_name()  # refuses a non-locomotion task before anything is written
    carry = None if carry is None else Path(carry)
    with _training_locks(out, carry):
        return _train(config, out, command, carry)


@contextlib.contextmanager
def _training_locks(out: Path, carry: Path | None) -> Iterator[None]:
    """Hold the locks of the run folder ``out`` and of the carry (one process trains each);
    with the carry's held, undo what a :func:`_save_carry` killed mid-write left beside it (a
    kill between its two renames leaves the previous carry only as ``.NAME.*.old``)."""
    from pagar_bench.files import clean_interrupted_writes, exclusive_lock

    busy = "another process (pid {pid}) is training "
    with contextlib.ExitStack() as locks:
        locks.enter_context(exclusive_lock(out / ".train.lock", f"{busy}{out}: wait for it to end, or stop it"))
        if carry is not None:
            locks.enter_context(exclusive_lock(carry.parent / f".{carry.name}.lock",
                                               f"{busy}into the carry {carry}: wait for it to end, or stop it"))
            clean_interrupted_writes(carry.parent, names=[carry.name])
        yield


def _train(config: LocomotionTrainConfig, out: Path, command: str | None, carry: Path | None) -> dict:
    """:func:`train`, its locks held."""
    import torch

    from pagar_bench.files import load_json_limited, write_json_atomic
    from pagar_bench.provenance import git_commit, versions
    from pagar_bench.tasks import train_seed

    torch.set_num_threads(1)
    ckpt = _checkpoint_dir(out)
    state = None if ckpt is None else load_json_limited(ckpt / "state.json")
    if state is not None:
        _check_same_run(out, ckpt, state, config)
    if carry is not None and not (carry / CHECKPOINT / "state.json").is_file():
        _log(f"no carry in {carry} yet: the first checkpoint writes it")
    elif carry is not None:
        carried = load_json_limited(carry / CHECKPOINT / "state.json")
        _check_same_run(carry, carry / CHECKPOINT, carried, config)  # before it is overwritten
        # another machine may have taken the run further than this one's own checkpoint
        if state is None or int(carried["num_timesteps"]) > int(state["num_timesteps"]):
            _restore_carry(carry, carried, out)
            ckpt = _checkpoint_dir(out)
            state = load_json_limited(ckpt / "state.json")
            _log(f"restored {out} from the carry in {carry} (step {int(state['num_timesteps']):,})")
    evals: list = []
    refills: list = []
    refill = 0
    wall_before = 0.0
    resumes = 0
    obs_dims = config.obs_dims()
    env = _make_env(config.task, out, _prepare_monitor(out / MONITOR, config.task, state), obs_dims)
    algo = config.algo()
    cls = algo_class(algo)
    if state is not None:
        model = cls.load(ckpt / "model.zip", env=env, device="cpu")
        buffer = ""
        refills = list(state.get("refills", []))
        if hasattr(model, "load_replay_buffer"):
            if state.get("replay_buffer") == NOT_CARRIED:
                refill = max(0, min(int(model.learning_starts), config.steps - model.num_timesteps))
                buffer = f"replay buffer not carried: {refill:,} steps refill it, "
            else:
                model.load_replay_buffer(ckpt / "replay_buffer.pkl")
                buffer = f"replay buffer {model.replay_buffer.size():,} transitions, "
        evals, wall_before = list(state["evals"]), float(state["wall_s"])
        # fresh episode seeds for the rest of the run: the fresh run used index 0, the k-th
        # resume (k = 1, 2, ...) uses index k (a state.json from before the counter: no resumes)
        resumes = int(state.get("resumes", 0)) + 1
        model.set_random_seed(train_seed(config.seed, resumes))
        _log(f"resumed {config.task} from {ckpt.name} at step {model.num_timesteps:,} "
             f"({buffer}resume {resumes})")
    else:
        model = cls(ALGOS[algo][0], env, seed=train_seed(config.seed), device="cpu", verbose=0,
                    **config.hyperparameters())
        _log(f"new run: {algo} on {config.task}, seed {config.seed}, hyperparameters {config.hyperparameters()}")
    t_start = env.t_start
    callback = _ProgressLog.make(config.log_every)
    start = time.perf_counter()
    while model.num_timesteps < config.steps:
        chunk = min(config.checkpoint_every - model.num_timesteps % config.checkpoint_every,
                    config.steps - model.num_timesteps)
        if refill > 0:  # collect with the restored policy, no updates (see the docstring)
            take = min(refill, chunk)
            gradient_steps, model.gradient_steps = model.gradient_steps, 0
            refills.append({"step": int(model.num_timesteps), "steps": take})
            model.learn(take, reset_num_timesteps=False, callback=callback, progress_bar=False)
            model.gradient_steps = gradient_steps
            refill, chunk = refill - take, chunk - take
        if chunk > 0:
            model.learn(chunk, reset_num_timesteps=False, callback=callback, progress_bar=False)
        mean = _evaluate(model, config.task, _eval_seeds(config, config.eval_episodes), obs_dims)
        evals.append({"step": int(model.num_timesteps), "mean_return": mean, "episodes": config.eval_episodes})
        wall = wall_before + time.perf_counter() - start
        _save_checkpoint(model, out, config, wall, evals, resumes, t_start, refills)
        if carry is not None:
            _save_carry(out, carry)
        _log(f"checkpoint at step {model.num_timesteps:,}: deterministic return {mean:.1f} "
             f"({config.eval_episodes} training-range seeds), {wall / 3600:.2f} h so far")
    final = _evaluate(model, config.task, _eval_seeds(config, config.final_eval_episodes), obs_dims)
    wall = wall_before + time.perf_counter() - start
    record = {
        "task": config.task,
        "algo": algo,
        "command": command or train_command(config, out),
        "seed": config.seed,
        "frames": int(model.num_timesteps),
        "hyperparameters": config.hyperparameters(),
        "hyperparameters_source": ALGOS[algo][2],
        "observation_dims": obs_dims,
        "final_return": final,
        "final_return_episodes": config.final_eval_episodes,
        "final_return_seeds": EVAL_SEEDS,
        "evals": evals,
        "refills": refills,
        "wall_s": round(wall, 1),
        "git_commit": git_commit(),
        "versions": versions(("stable-baselines3", "sb3-contrib", "torch")),
    }
    write_json_atomic(out / "result.json", record)
    _log(f"done: {record['frames']:,} steps, final deterministic return {final:.1f}")
    env.close()
    return record


def resume(carry: str | Path, out: str | Path | None = None, steps: int | None = None) -> dict:
    """Go on with the run that the carry ``carry`` holds, with its own settings (its state.json),
    in ``out`` (default ``runs/experts/<the carry's folder name>``), up to ``steps`` (default:
    the run's own ``--steps``): the same as its ``train ... --carry`` command, without having to
    know that command."""
    from pagar_bench.files import load_json_limited

    carry = Path(carry)
    out = Path("runs") / "experts" / carry.name if out is None else Path(out)
    with _training_locks(out, carry):  # before anything of the carry is read
        if not (carry / CHECKPOINT / "state.json").is_file():
            raise PagarBenchError(f"{carry}: no carried run here (train ... --carry {carry} writes one)")
        state = load_json_limited(carry / CHECKPOINT / "state.json")
        config = _saved_config(carry, carry / CHECKPOINT, state)
        if steps is not None:
            config = dataclasses.replace(config, steps=steps)  # checked by __post_init__
        if config.steps <= int(state["num_timesteps"]):
            raise PagarBenchError(f"{carry} holds its run at step {int(state['num_timesteps']):,} already, "
                                  f"{config.steps:,} asked: nothing to train (--steps N to go further)")
        command = f"{train_command(config, out)} --carry {shlex.quote(str(carry))}"
        return _train(config, out, command, carry)


def export(out: str | Path, install: bool = False, weights_dir: str | Path | None = None,
           step: int | None = None, name: str | None = None) -> Path:
    """Export the actor of the run in ``out`` to safetensors (and install it in the package).

    ``step``: the snapshot a checkpoint of that step left in ``out/actors/`` instead of the
    latest checkpoint. ``name``: install it under another name than its task's (one of
    :data:`INSTALL_NAMES`: an actor another expert uses, such as AntMaze's steered ant).
    """
    from pagar_bench.experts.locomotion import WEIGHTS_DIR, MLPActor
    from pagar_bench.files import load_json_limited

    out = Path(out)
    ckpt = _checkpoint_dir(out)
    if ckpt is None:
        raise PagarBenchError(f"{out}: no checkpoint to export; train first (train --out {out})")
    state = load_json_limited(ckpt / "state.json")
    config = _saved_config(out, ckpt, state)
    own = config.task_name().lower()
    if name is not None and name not in INSTALL_NAMES:
        raise PagarBenchError(f"--as {name}: an actor installs under its task's name or as {', '.join(INSTALL_NAMES)}")
    if name is not None and INSTALL_NAMES[name] != own:
        raise PagarBenchError(f"--as {name} is for an actor of a {INSTALL_NAMES[name]} run; {out} is a "
                              f"{config.task} run (it installs as {own} without --as)")
    if name is not None and not install:
        raise PagarBenchError("--as names the installed file: give --install with it")
    if step is None:
        model = algo_class(config.algo()).load(ckpt / "model.zip", device="cpu")
        result_path = out / "result.json"
        result = load_json_limited(result_path) if result_path.is_file() else None
        if result is not None and result["frames"] != model.num_timesteps:
            result = None  # a result of an earlier, shorter run: this checkpoint is newer
        path = _export_card(model, out / f"{own}.safetensors",
                            _card(config, out, int(model.num_timesteps), state["evals"], state["wall_s"], result,
                                  state.get("obs_dims")),
                            config)
    else:
        path = _snapshot_path(out, config, step)
        if not path.is_file():
            have = _snapshot_steps(out, config)
            raise PagarBenchError(f"{out} has no actor of step {step:,}; it has steps "
                                  f"{', '.join(f'{h:,}' for h in have) or 'none'}")
        _, card = MLPActor.load(path)  # its card and hash check out before it goes anywhere
    if install:
        from pagar_bench.files import atomic_file, write_json_atomic

        dest = Path(weights_dir or WEIGHTS_DIR)
        dest.mkdir(parents=True, exist_ok=True)
        installed = name or own
        with atomic_file(dest / f"{installed}.safetensors") as tmp:  # never a half-copied actor in the package
            shutil.copyfile(path, tmp)
        if step is None:
            card = load_json_limited(path.with_suffix(".json"))
        write_json_atomic(dest / f"{installed}.json", installed_card(card, config, out, step, name))
        path = dest / f"{installed}.safetensors"
    return path


def snapshots(out: str | Path, episodes: int = 20) -> list[dict]:
    """Each actor snapshot of ``out`` played on ``episodes`` training-range seeds (the ones the
    checkpoint evaluations use, and more): its step, mean/std/min return and the share of
    episodes that meet the task's success predicate, the mean length and how many episodes ended
    before the horizon (falls, on the tasks that end then). Also written to ``out/snapshots.json``;
    a row already there for the same actor (its card's sha256), episode count, seed, success
    threshold and horizon is reused, so that calling this again while the run goes on plays
    only the new snapshots. The newest snapshot is skipped while its actor does not load yet
    (a checkpoint is writing it)."""
    from pagar_bench.acceptance import play_episode
    from pagar_bench.experts.locomotion import MLPActor
    from pagar_bench.files import load_json_limited, write_json_atomic
    from pagar_bench.tasks import spec

    out = Path(out)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise PagarBenchError(f"--episodes must be a positive integer, got {episodes!r}")
    ckpt = _checkpoint_dir(out)
    if ckpt is None:
        raise PagarBenchError(f"{out}: no training run here (train --out {out} first)")
    config = _saved_config(out, ckpt, load_json_limited(ckpt / "state.json"))
    steps = _snapshot_steps(out, config)
    if not steps:
        raise PagarBenchError(f"{out}/{ACTORS} holds no actor snapshots (checkpoints write them)")
    task = spec(config.task)
    threshold = getattr(task.success, "threshold", None)
    env = task.make()
    # a row is reused only when played the same way: same step and actor, episodes, seeds, threshold, horizon
    def played_as(row: dict) -> tuple:
        return tuple(row.get(k) for k in ("step", "sha256", "episodes", "seed", "threshold", "horizon"))

    path = out / SNAPSHOTS
    cached: dict[tuple, dict] = {}
    try:
        cached = {played_as(r): r for r in load_json_limited(path)["rows"]}
    except (PagarBenchError, KeyError, TypeError):
        pass  # none yet (or unreadable): every snapshot is played

    def save(rows: list[dict]) -> None:
        write_json_atomic(path, {"task": config.task, "seeds": EVAL_SEEDS,
                                 "rows": rows})

    rows: list[dict] = []
    for step in steps:
        try:
            actor, card = MLPActor.load(_snapshot_path(out, config, step))
        except PagarBenchError as err:
            if step != steps[-1]:
                raise
            _log(f"step {step:>9,}: skipped, its actor does not load yet (a checkpoint writing it?): {err}")
            break
        how = {"step": step, "sha256": card["sha256"], "episodes": episodes, "seed": config.seed,
               "threshold": threshold, "horizon": task.horizon}
        row = cached.get(played_as(how))
        if row is None:
            played = [play_episode(env, actor, s) for s in _eval_seeds(config, episodes)]
            returns = np.array([p[0] for p in played])
            lengths = np.array([p[1] for p in played])
            row = {**how,
                   "mean_return": float(returns.mean()), "std_return": float(returns.std()),
                   "min_return": float(returns.min()),
                   "success_rate": None if threshold is None else float(np.mean(returns >= threshold)),
                   "mean_length": float(lengths.mean()),
                   # episodes that ended before the horizon: a fall (Hopper, Walker2d, Ant terminate then)
                   "ended_early": int(np.sum(lengths < task.horizon))}
            # saved into the cache as it comes: an interrupted call loses nothing it played
            cached[played_as(row)] = row
            save(list(cached.values()))
        rows.append(row)
        success = "" if threshold is None else f", success {row['success_rate']:.2f} (return >= {threshold:g})"
        _log(f"step {row['step']:>9,}: return {row['mean_return']:.1f} +- {row['std_return']:.1f} "
             f"(min {row['min_return']:.1f}){success}, {row['ended_early']} of {episodes} ended early")
    env.close()
    save(rows)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=TRAINER,
                                     description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("train", help="train or resume an expert (same command resumes)")
    defaults = LocomotionTrainConfig()
    p.add_argument("--task", required=True, help="PAGAR/Hopper-v0, Walker2d, HalfCheetah, Ant or Swimmer")
    p.add_argument("--out", required=True, type=Path, help="run folder (checkpoint, logs, result.json)")
    p.add_argument("--steps", type=int, default=defaults.steps)
    p.add_argument("--seed", type=int, default=defaults.seed)
    p.add_argument("--checkpoint-every", type=int, default=defaults.checkpoint_every)
    p.add_argument("--log-every", type=int, default=defaults.log_every)
    p.add_argument("--eval-episodes", type=int, default=defaults.eval_episodes)
    p.add_argument("--final-eval-episodes", type=int, default=defaults.final_eval_episodes)
    p.add_argument("--algo-kwargs", default="{}", help="JSON dict of TQC/SAC/ARS overrides (tiny test budgets)")
    p.add_argument("--carry", type=Path, default=None,
                   help="copy each checkpoint (no replay buffer) here, to commit; a new machine goes on from it")
    e = sub.add_parser("export", help="export a run's actor to safetensors")
    e.add_argument("out", type=Path)
    e.add_argument("--install", action="store_true", help="copy into pagar_bench/experts/weights/")
    e.add_argument("--step", type=int, default=None,
                   help="export the actor a checkpoint of this step left in OUT/actors/ (default: the latest)")
    e.add_argument("--as", dest="name", default=None, choices=sorted(INSTALL_NAMES),
                   help="install under this name (antmaze-ant: the Ant actor AntMaze's planner steers)")
    r = sub.add_parser("resume", help="go on with a carried run (carry/NAME) with its own settings")
    r.add_argument("carry", type=Path)
    r.add_argument("--out", type=Path, default=None, help="run folder (default runs/experts/NAME)")
    r.add_argument("--steps", type=int, default=None, help="train up to this many steps (default: the run's own)")
    n = sub.add_parser("snapshots", help="compare the actors every checkpoint left (training-range seeds)")
    n.add_argument("out", type=Path)
    n.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args(argv)
    try:
        if args.command == "train":
            try:
                algo_kwargs = json.loads(args.algo_kwargs)
            except ValueError as err:
                raise PagarBenchError(f"--algo-kwargs is not valid JSON ({err}): {args.algo_kwargs!r}") from None
            config = LocomotionTrainConfig(
                task=args.task, steps=args.steps, seed=args.seed, checkpoint_every=args.checkpoint_every,
                log_every=args.log_every, eval_episodes=args.eval_episodes,
                final_eval_episodes=args.final_eval_episodes, algo_kwargs=algo_kwargs)
            command = f"{TRAINER} " + " ".join(
                shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
            train(config, args.out, command=command, carry=args.carry)
        elif args.command == "resume":
            resume(args.carry, out=args.out, steps=args.steps)
        elif args.command == "snapshots":
            snapshots(args.out, episodes=args.episodes)
        else:
            print(export(args.out, install=args.install, step=args.step, name=args.name))
    except PagarBenchError as err:
        # one line, exit 2: the convention of pagar_bench.cli
        print(f"pagar-bench: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
