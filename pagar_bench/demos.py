"""Expert demonstrations: the trajectory type, its file format, recording and the cache.

A trajectory keeps observations (including the final one), actions, rewards, and the
episode's ``terminated`` and ``truncated`` flags separately (soft-Bellman learners must
not treat a time-out as a terminal state), plus the episode seed.

File format: one ``.npz`` loaded with ``allow_pickle=False`` holding the concatenated
arrays and a JSON header (task id, space descriptions, expert, quality, versions)
stored as UTF-8 bytes. Nothing is ever pickled or unpickled.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import gymnasium as gym
import numpy as np

from pagar_bench import __version__, spaces as space_desc
from pagar_bench.acceptance import EpisodeTrace, play_episode
from pagar_bench.errors import CorruptFileError, PagarBenchError, UntrustedFileError
from pagar_bench.experts import expert_class
from pagar_bench.files import ARCHIVE_ERRORS, atomic_file, parse_json_limited
from pagar_bench.policy import add_noise, as_action_fn
from pagar_bench.provenance import versions
from pagar_bench.tasks import demo_seeds, spec
from pagar_bench.tasks.seeds import PER_DEMO_SET
from pagar_bench.tasks.spec import TaskSpec

FORMAT = "pagar-bench-demos"
FORMAT_VERSION = 1
# "optimal": the expert's episodes, whatever their outcome; "noisy": the same with action noise;
# "successful": the expert's episodes that the task counts as successes, in the set's seed
# order (a failed episode's seed is passed over for the set's next one): for tasks whose
# expert sometimes fails (AntMaze-UMaze's succeeds on about 81% of its episodes)
QUALITIES = ("optimal", "noisy", "successful")
# epsilon of "noisy" demonstrations: random-action probability (discrete actions) or
# Gaussian std as a fraction of the half range (continuous actions)
NOISY_EPSILON = {"discrete": 0.2, "continuous": 0.1}
_MAX_HEADER_BYTES = 1 << 20
_MAX_HEADER_DEPTH = 16
_MAX_ARRAY_BYTES = 4 << 30  # all arrays, uncompressed: far above any demonstration set
_KEYS = ("header", "observations", "actions", "rewards", "lengths", "terminated", "truncated", "seeds", "success")


@dataclass
class Trajectory:
    """One episode.

    Attributes:
        observations: ``(T + 1, *obs_shape)``: every observation, the final one included.
        actions: ``(T, *act_shape)``.
        rewards: ``(T,)`` the env's own rewards.
        terminated: the episode ended in a terminal state.
        truncated: the episode was cut by a time limit.
        seed: the episode's reset seed (``None`` if unknown).
        success: the task's verdict on the episode (``None`` if unknown).
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: bool
    truncated: bool
    seed: int | None = None
    success: bool | None = None

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def episode_return(self) -> float:
        return float(np.sum(self.rewards))


@dataclass
class Transitions:
    """Flat (s, a, s', terminated) arrays over all steps of a set of trajectories.

    ``terminated[i]`` is true only on the last step of an episode that really terminated;
    ``episode_end[i]`` marks the last step of every episode (terminated or truncated).
    """

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    episode_end: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)


class Demonstrations(Sequence[Trajectory]):
    """A set of trajectories on one task, with the header that says where they came from."""

    def __init__(self, trajectories: list[Trajectory], header: dict[str, Any]):
        if not trajectories:
            raise PagarBenchError("a demonstration set needs at least one trajectory")
        self.trajectories = list(trajectories)
        self.header = dict(header)

    def __len__(self) -> int:
        return len(self.trajectories)

    def __getitem__(self, i):  # type: ignore[override]
        return self.trajectories[i]

    def __iter__(self) -> Iterator[Trajectory]:
        return iter(self.trajectories)

    def __repr__(self) -> str:
        return (f"Demonstrations(task={self.task_id!r}, episodes={len(self)}, "
                f"steps={self.num_steps}, quality={self.header.get('quality')!r})")

    @property
    def task_id(self) -> str:
        return self.header.get("task", "unknown")

    @property
    def num_steps(self) -> int:
        return sum(len(t) for t in self.trajectories)

    @property
    def mean_return(self) -> float:
        return float(np.mean([t.episode_return for t in self.trajectories]))

    @property
    def success_rate(self) -> float | None:
        flags = [t.success for t in self.trajectories if t.success is not None]
        return float(np.mean(flags)) if flags else None

    def fingerprint(self) -> str:
        """``"sha256:..."`` of the trajectories (arrays, flags, seeds; not the header): two sets
        with the same fingerprint hold the same data. Run records carry it."""
        h = hashlib.sha256()
        for t in self.trajectories:
            for a in (t.observations, t.actions, t.rewards):
                a = np.ascontiguousarray(a)
                h.update(f"{a.dtype.str}{a.shape}".encode())
                h.update(a.tobytes())
            flags = [bool(t.terminated), bool(t.truncated), None if t.seed is None else int(t.seed),
                     None if t.success is None else bool(t.success)]
            h.update(json.dumps(flags).encode())
        return "sha256:" + h.hexdigest()

    def transitions(self) -> Transitions:
        """All steps as flat (s, a, s', terminated) arrays, for the learners."""
        obs, nxt, acts, rews, term, end = [], [], [], [], [], []
        for t in self.trajectories:
            n = len(t)
            obs.append(t.observations[:-1])
            nxt.append(t.observations[1:])
            acts.append(t.actions)
            rews.append(t.rewards)
            last = np.zeros(n, dtype=bool)
            last[-1] = True
            end.append(last)
            term.append(last & t.terminated)
        return Transitions(
            observations=np.concatenate(obs),
            actions=np.concatenate(acts),
            next_observations=np.concatenate(nxt),
            rewards=np.concatenate(rews).astype(np.float32),
            terminated=np.concatenate(term),
            episode_end=np.concatenate(end),
        )

    def check_spaces(self, env: gym.Env) -> None:
        """Raise :class:`SpaceMismatchError` unless ``env``'s spaces are the demonstrations'."""
        space_desc.check_matches(self.header["observation_space"], env.observation_space,
                                 f"demonstrations of {self.task_id}: observation space vs env")
        space_desc.check_matches(self.header["action_space"], env.action_space,
                                 f"demonstrations of {self.task_id}: action space vs env")

    # -- file format ---------------------------------------------------------------------

    def save(self, path: str | os.PathLike) -> Path:
        """Write the set to ``path`` (``.npz`` is appended if missing), atomically."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        ts = self.trajectories
        arrays = {
            "header": np.frombuffer(json.dumps(self.header, sort_keys=True).encode(), dtype=np.uint8),
            "observations": np.concatenate([t.observations for t in ts]),
            "actions": np.concatenate([t.actions for t in ts]),
            "rewards": np.concatenate([t.rewards for t in ts]).astype(np.float32),
            "lengths": np.array([len(t) for t in ts], dtype=np.int64),
            "terminated": np.array([t.terminated for t in ts], dtype=bool),
            "truncated": np.array([t.truncated for t in ts], dtype=bool),
            "seeds": np.array([-1 if t.seed is None else t.seed for t in ts], dtype=np.int64),
            "success": np.array([-1 if t.success is None else int(t.success) for t in ts], dtype=np.int8),
        }
        with atomic_file(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, task: str | TaskSpec | gym.Env | None = None) -> "Demonstrations":
        """Read a demonstration file; with ``task``, also check its spaces against the task's env.

        Raises :class:`UntrustedFileError` for pickles (never unpickled),
        :class:`CorruptFileError` for truncated, malformed or non-finite files, and
        :class:`SpaceMismatchError` when the spaces do not fit ``task``.
        """
        path = Path(path)
        if not path.is_file():
            raise PagarBenchError(f"no demonstration file at {path}: make one with `pagar-bench demos TASK --out {path}`")
        with open(path, "rb") as f:
            magic = f.read(4)
        if magic[:1] == b"\x80":
            raise UntrustedFileError(f"{path} is a pickle; pickled files are never loaded: "
                                     "convert it with pagar_bench.demos.record or Demonstrations.save")
        if magic != b"PK\x03\x04":
            raise CorruptFileError(f"{path} is not a pagar-bench demonstration file (.npz); "
                                   "re-create it with `pagar-bench demos`")
        try:
            with zipfile.ZipFile(path) as zf:
                foreign = [n for n in zf.namelist() if not n.endswith(".npy")]
                if foreign:
                    raise UntrustedFileError(
                        f"{path} holds non-array entries ({', '.join(foreign[:3])}): a torch/SB3 archive or pickled "
                        "objects; refused, never unpickled. Convert your data with pagar_bench.demos.record"
                    )
                _check_array_headers(zf, path)
        except PagarBenchError:
            raise
        except ARCHIVE_ERRORS as e:
            raise CorruptFileError(f"{path} is truncated or corrupt ({type(e).__name__}: {str(e)[:200]}); "
                                   "re-create it with `pagar-bench demos`") from None
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in _KEYS if k not in data.files]
                if missing:
                    raise CorruptFileError(
                        f"{path} is not a pagar-bench demonstration file (missing {', '.join(missing)}); "
                        "SB3 and torch archives are refused: re-create it with `pagar-bench demos`"
                    )
                arrays = {k: data[k] for k in _KEYS}
        except PagarBenchError:
            raise
        except ValueError as e:
            if "pickle" in str(e).lower() or "object" in str(e).lower():
                raise UntrustedFileError(f"{path} holds object arrays (pickled data); refused, never unpickled") from None
            raise CorruptFileError(f"{path} is corrupt ({e}); re-create it with `pagar-bench demos`") from None
        except ARCHIVE_ERRORS as e:
            raise CorruptFileError(f"{path} is truncated or corrupt ({type(e).__name__}: {str(e)[:200]}); "
                                   "re-create it with `pagar-bench demos`") from None
        demos = cls._from_arrays(arrays, path)
        if task is not None:
            env = task if isinstance(task, gym.Env) else spec(task).make()
            try:
                demos.check_spaces(env)
            finally:
                if not isinstance(task, gym.Env):
                    env.close()
        return demos

    @classmethod
    def _from_arrays(cls, a: dict[str, np.ndarray], path: Path) -> "Demonstrations":
        def bad(why: str) -> CorruptFileError:
            return CorruptFileError(f"{path}: {why}; re-create it with `pagar-bench demos`")

        raw = a["header"]
        if raw.dtype != np.uint8 or raw.ndim != 1 or raw.size > _MAX_HEADER_BYTES:
            raise bad("malformed header")
        try:
            header = parse_json_limited(raw.tobytes(), _MAX_HEADER_BYTES, _MAX_HEADER_DEPTH, what="header")
        except CorruptFileError as e:
            raise bad(str(e)) from None
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            raise bad("not a pagar-bench demonstration file (wrong format tag)")
        if header.get("format_version") != FORMAT_VERSION:
            raise bad(f"format version {header.get('format_version')!r}, expected {FORMAT_VERSION}")
        for key in ("observation_space", "action_space"):
            if not isinstance(header.get(key), dict):
                raise bad(f"header lacks {key}")
        for key in ("task", "quality", "expert"):
            if header.get(key) is not None and not isinstance(header[key], str):
                raise bad(f"header field {key!r} is not a string")
        passed = header.get("passed_over_seeds", [])
        if not isinstance(passed, list) or not all(type(s) is int and s >= 0 for s in passed):
            raise bad("header field 'passed_over_seeds' is not a list of episode seeds")
        lengths = a["lengths"]
        n = len(lengths)
        if lengths.ndim != 1 or n == 0 or lengths.dtype.kind not in "iu" or np.any(lengths <= 0):
            raise bad("episode lengths are malformed")
        steps = int(lengths.sum())
        obs, acts, rews = a["observations"], a["actions"], a["rewards"]
        if len(obs) != steps + n or len(acts) != steps or rews.shape != (steps,):
            raise bad(f"array sizes disagree with the {n} episode lengths (file truncated?)")
        for name in ("terminated", "truncated", "seeds", "success"):
            if a[name].shape != (n,):
                raise bad(f"'{name}' has shape {a[name].shape}, expected ({n},)")
        for name, arr in (("observations", obs), ("actions", acts), ("rewards", rews)):
            if arr.dtype.kind not in "biuf":
                raise bad(f"'{name}' has non-numeric dtype {arr.dtype}")
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                raise bad(f"'{name}' holds NaN or inf")
        obs_desc = header["observation_space"]
        shape = obs_desc.get("shape", [])
        if obs_desc.get("type") == "Box" and (not isinstance(shape, list) or list(obs.shape[1:]) != shape):
            raise bad(f"observations have shape {obs.shape[1:]}, the header says {shape!r}"[:200])
        trajectories = []
        o_start = a_start = 0
        for i, length in enumerate(lengths.tolist()):
            seed = int(a["seeds"][i])
            success = int(a["success"][i])
            trajectories.append(Trajectory(
                observations=obs[o_start:o_start + length + 1],
                actions=acts[a_start:a_start + length],
                rewards=rews[a_start:a_start + length],
                terminated=bool(a["terminated"][i]),
                truncated=bool(a["truncated"][i]),
                seed=None if seed < 0 else seed,
                success=None if success < 0 else bool(success),
            ))
            o_start += length + 1
            a_start += length
        return cls(trajectories, header)


def _check_array_headers(zf: zipfile.ZipFile, path: Path) -> None:
    """Refuse object arrays and arrays larger than their zip entries, reading only the .npy headers.

    A header may claim any shape; without this check ``np.load`` would allocate it first
    (a few bytes of file asking for terabytes), and only then find the data missing.
    """
    infos = zf.infolist()
    total = sum(info.file_size for info in infos)
    if total > _MAX_ARRAY_BYTES:
        raise CorruptFileError(f"{path}: {total:,} bytes of arrays uncompressed, more than the "
                               f"{_MAX_ARRAY_BYTES:,} allowed; not a demonstration file pagar-bench writes")
    for info in infos:
        with zf.open(info) as f:
            version = np.lib.format.read_magic(f)
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, _, dtype = read(f)
        if dtype.hasobject:
            raise UntrustedFileError(f"{path} holds object arrays (pickled data) in {info.filename}; refused, "
                                     "never unpickled")
        if math.prod(shape) * dtype.itemsize > info.file_size:
            raise CorruptFileError(f"{path}: {info.filename} claims shape {shape} ({dtype}), larger than its "
                                   f"{info.file_size:,} bytes; the file is corrupt: re-create it with `pagar-bench demos`")


def record(
    env_or_task: str | TaskSpec | gym.Env,
    policy: Any = "expert",
    episodes: int = 10,
    seed: int = 0,
    *,
    seeds: Sequence[int] | None = None,
    epsilon: float = 0.0,
    deterministic: bool = True,
    quality: str | None = None,
    successful_only: bool = False,
    progress: bool = False,
) -> Demonstrations:
    """Record ``episodes`` episodes of ``policy`` into a :class:`Demonstrations` set.

    Args:
        env_or_task: a task id, a TaskSpec, or any Gymnasium env (a user's own).
        policy: ``"expert"`` (the task's expert), an SB3 model, or a callable obs -> action.
        episodes: number of episodes.
        seed: demonstration-set seed; episode seeds come from the demonstration range
            (disjoint from training and evaluation seeds), noise from ``seed`` too.
        seeds: explicit episode reset seeds (overrides ``seed``'s range).
        epsilon: action noise (see :func:`pagar_bench.policy.add_noise`).
        quality: label stored in the header (default "optimal" if epsilon is 0, else "noisy";
            "successful" with ``successful_only``).
        successful_only: keep only the episodes the task counts as successes: each failed
            one's seed is passed over (the header lists them) for the next seed of the range
            (or of ``seeds``), up to ``successful_attempts(episodes)`` episodes in all.
    """
    if episodes <= 0:
        raise PagarBenchError(f"episodes must be positive, got {episodes}")
    if quality is not None and (quality == "successful") != successful_only:
        raise PagarBenchError(f"quality {quality!r} with successful_only={successful_only}: a set is labelled "
                              "'successful' exactly when only successful episodes are kept")
    if seeds is None and episodes > PER_DEMO_SET:
        raise PagarBenchError(f"at most {PER_DEMO_SET} episodes per demonstration set, got {episodes}")
    if isinstance(env_or_task, gym.Env):
        env, task, owns = env_or_task, None, False
        task_id = env.spec.id if env.spec is not None else f"custom/{type(env.unwrapped).__name__}"
    else:
        task = spec(env_or_task)
        env, task_id, owns = task.make(), task.id, True
    if seeds is not None:
        episode_seeds = list(seeds)
    else:
        try:
            episode_seeds = demo_seeds(successful_attempts(episodes) if successful_only else episodes, seed)
        except ValueError as e:  # a set seed past the demonstration range
            raise PagarBenchError(f"demonstration set {seed}: {e}") from None
    if len(episode_seeds) != episodes and not (successful_only and len(episode_seeds) >= episodes):
        raise PagarBenchError(f"got {len(episode_seeds)} seeds for {episodes} episodes")
    rng = np.random.default_rng(seed)
    act = as_action_fn(policy, env, task, deterministic=deterministic, rng=rng)

    def noisy(obs: Any) -> Any:
        return add_noise(act(obs), env.action_space, epsilon, rng)

    trajectories: list[Trajectory] = []
    passed_over: list[int] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, desc=f"recording {task_id}", unit="ep")
    try:
        for episode_seed in episode_seeds:
            if len(trajectories) == episodes:
                break
            trace = EpisodeTrace()
            _, _, info = play_episode(env, noisy, int(episode_seed), trace)
            success = info.get("is_success")
            if successful_only and success is None:
                raise PagarBenchError(f"{task_id} does not report success (info['is_success']): its successful "
                                      "episodes cannot be told apart")
            if successful_only and not success:
                passed_over.append(int(episode_seed))
                continue
            trajectories.append(Trajectory(
                observations=np.stack(trace.observations),
                actions=np.stack(trace.actions),
                rewards=np.asarray(trace.rewards, dtype=np.float32),
                terminated=trace.terminated,
                truncated=trace.truncated,
                seed=int(episode_seed),
                success=success,
            ))
            if bar is not None:
                bar.update()
    finally:
        if bar is not None:
            bar.close()
        if owns:
            env.close()
    if len(trajectories) < episodes:
        raise PagarBenchError(f"the policy succeeded on {len(trajectories)} of {len(episode_seeds)} episodes of "
                              f"{task_id}; {episodes} successful ones were asked for")
    header = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "task": task_id,
        "observation_space": space_desc.describe(env.observation_space),
        "action_space": space_desc.describe(env.action_space),
        "expert": (task.expert if task is not None else None) if isinstance(policy, str) and policy == "expert"
        else type(policy).__name__,
        "quality": quality or ("successful" if successful_only else "optimal" if epsilon == 0 else "noisy"),
        "epsilon": float(epsilon),
        "episodes": episodes,
        "seed": seed,
        **({"passed_over_seeds": passed_over} if successful_only else {}),
        "versions": versions(("pagar-bench", "gymnasium", "minigrid", "mujoco", "gymnasium-robotics", "numpy")),
    }
    return Demonstrations(trajectories, header)


def _check_quality(quality: str) -> None:
    if quality not in QUALITIES:
        raise PagarBenchError(f"quality must be one of {', '.join(QUALITIES)}, got {quality!r}")


def successful_attempts(episodes: int) -> int:
    """The most episodes ``record(..., successful_only=True)`` plays to find ``episodes``
    successful ones (an expert that succeeds half the time finds them well within it), within
    the seeds of one demonstration set."""
    return min(10 * episodes + 10, PER_DEMO_SET)


def generate(task_id: str | TaskSpec, episodes: int = 10, quality: str = "optimal", seed: int = 0, *,
             progress: bool = False) -> Demonstrations:
    """Record the task's expert demonstrations of ``quality`` (:data:`QUALITIES`), uncached."""
    task = spec(task_id)
    _check_quality(quality)
    epsilon = 0.0
    if quality == "noisy":
        probe = task.make()
        epsilon = noisy_epsilon(probe.action_space)
        probe.close()
    return record(task, "expert", episodes=episodes, seed=seed, epsilon=epsilon, quality=quality,
                  successful_only=quality == "successful", progress=progress)


def cache_dir() -> Path:
    """Where :func:`load` caches generated demonstrations (``$PAGAR_BENCH_CACHE`` or ~/.cache)."""
    return Path(os.environ.get("PAGAR_BENCH_CACHE", Path.home() / ".cache" / "pagar-bench")) / "demos"


def noisy_epsilon(action_space: gym.Space) -> float:
    return NOISY_EPSILON["discrete" if isinstance(action_space, gym.spaces.Discrete) else "continuous"]


def expert_fingerprint(task: TaskSpec) -> str:
    """A short hash of the source of the task's expert (part of the demo cache key)."""
    if task.expert is None:
        return "noexpert"
    cls = expert_class(task.expert)
    source = Path(inspect.getsourcefile(cls) or "").read_bytes()
    # a trained expert is its weights too: retrained weights never serve stale demos
    weights = getattr(cls, "weights_fingerprint", None)
    if weights is not None:
        source += weights().encode()
    return hashlib.sha256(source).hexdigest()[:12]


def load(task_id: str | TaskSpec, episodes: int = 10, quality: str = "optimal", seed: int = 0,
         *, cache: bool = True) -> Demonstrations:
    """The expert demonstrations of a task: generated on first use, then read from the cache.

    The same arguments always give the same demonstrations (the expert and the noise are
    seeded, episode seeds come from the demonstration range).
    """
    task = spec(task_id)
    _check_quality(quality)
    # the expert's source is part of the key: a changed expert never serves stale demos
    name = (f"{task.id.replace('/', '__')}__{quality}__{episodes}ep__seed{seed}__v{__version__}"
            f"__{expert_fingerprint(task)}.npz")
    path = cache_dir() / name
    if cache and path.is_file():
        try:
            return Demonstrations.load(path)
        except CorruptFileError:
            path.unlink(missing_ok=True)  # a damaged cache entry is regenerated, not trusted
    demos = generate(task, episodes, quality, seed)
    if cache:
        demos.save(path)
    return demos
