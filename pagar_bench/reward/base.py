"""``LearnedReward``: the base of every learned reward r(s, a[, s', done]), saved without pickle.

A reward is an ``nn.Module`` with its spaces, encoder, optional observation normalisation
and clamp (every reward leaving :meth:`LearnedReward.forward` is finite and inside
``[-clip, clip]``), and its save and load: a directory with ``model.safetensors`` and
``config.json`` (the card, :mod:`pagar_bench.reward.card`). The kinds are in
:mod:`pagar_bench.reward.kinds`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import safetensors.torch
import torch
import torch.nn.functional as F
from gymnasium import spaces
from torch import nn

from pagar_bench import __version__
from pagar_bench.errors import CorruptFileError, PagarBenchError, SpaceMismatchError, UntrustedFileError
from pagar_bench.files import atomic_dir
from pagar_bench.networks import MINIGRID_HIDDEN, MUJOCO_HIDDEN, is_minigrid_view, make_encoder
from pagar_bench.reward.card import (COMMON_KEYS, CONFIG_FILE, FORMAT, FORMAT_VERSION, WEIGHTS_FILE, check_choice,
                                     check_hidden, load_weights, read_config, space_from_description)
from pagar_bench.spaces import check_matches, describe
from pagar_bench.validation import is_number

#: File suffixes of formats that run code when loaded (pickle, torch.save, SB3 zips).
PICKLE_SUFFIXES = frozenset({".pt", ".pth", ".pkl", ".pickle", ".zip", ".ckpt", ".bin", ".joblib"})

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}

#: How a discriminator logit becomes a reward, with D = sigmoid(logit) = P(agent | s, a).
TRANSFORMS = ("log(1-D)-log(D)", "-log(D)", "log(1-D)")

REWARD_KINDS: dict[str, type[LearnedReward]] = {}

_OBS_CLIP = 10.0  # normalised observations are clipped like SB3's VecNormalize


def register_kind(cls: type[LearnedReward]) -> type[LearnedReward]:
    """Class decorator: make ``cls`` loadable under its ``kind`` (what ``config.json`` names)."""
    REWARD_KINDS[cls.kind] = cls
    return cls


def reward_from_logits(logits: torch.Tensor, transform: str = "log(1-D)-log(D)") -> torch.Tensor:
    """The GAIL-style reward of discriminator logits, computed stably (no log of 0).

    With D = sigmoid(logit) the probability that (s, a) came from the agent:
    ``"log(1-D)-log(D)"`` = -logit (default), ``"-log(D)"`` = softplus(-logit) >= 0 (biased
    toward long episodes), ``"log(1-D)"`` = -softplus(logit) <= 0 (toward short ones).
    """
    if transform == "log(1-D)-log(D)":
        return -logits
    if transform == "-log(D)":
        return -F.logsigmoid(logits)
    if transform == "log(1-D)":
        return F.logsigmoid(-logits)
    raise PagarBenchError(f"unknown reward transform {transform!r}; choose one of {', '.join(TRANSFORMS)}")


class LearnedReward(nn.Module):
    """Base of the learned rewards: spaces, encoder, normalisation, clamping, save and load.

    Subclasses implement :meth:`raw_reward` and :meth:`architecture`; use them through
    :meth:`forward` (tensors, for training) or :meth:`reward` (numpy, for wrappers).

    Args:
        observation_space: the Box observation space the reward reads.
        action_space: Discrete, Box, MultiDiscrete or MultiBinary.
        normalize_obs: keep running mean/variance of observations (buffers, saved with the
            weights) and normalise inputs with them; the learner feeds the statistics with
            :meth:`update_obs_stats`.
        clip: rewards are clamped into ``[-clip, clip]`` (NaN becomes 0).
        gamma: discount of the IRL method (used by ``"soft-q"``; recorded for all).
        algorithm: name of the algorithm that learned the reward (recorded).
        task: id of the task it was learned on (recorded).
        serve_as: the reading a fresh agent gets by default, one of the kind's ``READINGS``
            (saved in the card; :meth:`load` applies it unless asked for the trained
            reading); None: as trained.
    """

    kind: ClassVar[str] = ""
    #: the readings this kind's reward can be served in (``serve_as``, :meth:`read_as`); none
    #: besides the one it was trained with for a kind that leaves it empty
    READINGS: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        *,
        normalize_obs: bool = False,
        clip: float = 10.0,
        gamma: float = 0.99,
        algorithm: str | None = None,
        task: str | None = None,
        serve_as: str | None = None,
    ):
        super().__init__()
        if not isinstance(observation_space, spaces.Box):
            raise SpaceMismatchError(
                f"a learned reward reads Box observations, got {observation_space!r}; "
                "flatten Dict/Tuple observations with gymnasium.wrappers.FlattenObservation"
            )
        if not isinstance(action_space, (spaces.Discrete, spaces.Box, spaces.MultiDiscrete, spaces.MultiBinary)):
            raise SpaceMismatchError(
                f"a learned reward takes Discrete, Box, MultiDiscrete or MultiBinary actions, got {action_space!r}"
            )
        if not isinstance(normalize_obs, bool):
            raise PagarBenchError(f"normalize_obs must be true or false, got {normalize_obs!r}")
        if not is_number(clip) or not (0 < clip < math.inf):
            raise PagarBenchError(f"clip must be a positive finite number, got {clip!r}")
        if not is_number(gamma) or not 0.0 <= gamma <= 1.0:
            raise PagarBenchError(f"gamma must be a number in [0, 1], got {gamma!r}")
        for name, value in (("algorithm", algorithm), ("task", task)):
            if value is not None and not isinstance(value, str):
                raise PagarBenchError(f"{name} must be a string or None, got {value!r}")
        self.observation_space = observation_space
        self.action_space = action_space
        self.normalize_obs = normalize_obs
        self.clip = float(clip)
        self.gamma = float(gamma)
        self.algorithm = algorithm
        self.task = task
        self.serve_as = serve_as
        self.nonfinite = 0  # NaN/inf rewards replaced by forward() since the owner last looked
        if normalize_obs:
            shape = observation_space.shape
            self.register_buffer("obs_mean", torch.zeros(shape, dtype=torch.float64))
            self.register_buffer("obs_var", torch.ones(shape, dtype=torch.float64))
            self.register_buffer("obs_count", torch.zeros((), dtype=torch.float64))
        self.encoder, self.feature_dim = make_encoder(observation_space)

    # -- readings ---------------------------------------------------------------------------

    @property
    def serve_as(self) -> str | None:
        """The reading a fresh agent should get by default (None: as trained); saved in the card."""
        return self._serve_as

    @serve_as.setter
    def serve_as(self, value: str | None) -> None:
        if value is not None and (not isinstance(value, str) or value not in self.READINGS):
            known = f"one of {', '.join(self.READINGS)}" if self.READINGS else "None: it has no other reading"
            raise PagarBenchError(f"serve_as of a {self.kind!r} reward must be {known}; got {value!r}")
        self._serve_as = value

    @property
    def reading(self) -> str:
        """How the reward reads now: ``"as trained"`` for a kind with one reading (a
        discriminator's: its ``transform``)."""
        return "as trained"

    def read_as(self, reading: str) -> None:
        """Read the reward as ``reading`` (one of the kind's ``READINGS``) from now on."""
        raise PagarBenchError(f"a {self.kind!r} reward has one reading (as trained); {reading!r} is none of its")

    # -- what a kind provides -------------------------------------------------------------

    def raw_reward(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        next_obs: torch.Tensor | None,
        terminated: torch.Tensor | None,
    ) -> torch.Tensor:
        """The unclamped reward, shape ``(batch,)``."""
        raise NotImplementedError

    def architecture(self) -> dict[str, Any]:
        """The keyword arguments that rebuild this kind's networks (stored in config.json)."""
        raise NotImplementedError

    # -- computing rewards ----------------------------------------------------------------

    def forward(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        next_obs: torch.Tensor | None = None,
        terminated: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The reward of a batch of transitions, finite and in ``[-clip, clip]``; shape ``(batch,)``."""
        return self.bounded(self.raw_reward(obs, actions, next_obs, terminated))

    def unclamped(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        next_obs: torch.Tensor | None = None,
        terminated: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The reward made finite but not clamped (:meth:`finite`), with its gradient."""
        return self.finite(self.raw_reward(obs, actions, next_obs, terminated))

    def finite(self, r: torch.Tensor) -> torch.Tensor:
        """A raw reward made finite, not clamped: NaN 0 and +-inf +-clip (so one infinite sample
        cannot swamp a batch), each counted in ``nonfinite``; :meth:`bounded` clamps it."""
        bad = ~torch.isfinite(r)
        if bool(bad.any()):
            self.nonfinite += int(bad.sum())
        return torch.nan_to_num(r, nan=0.0, posinf=self.clip, neginf=-self.clip)

    def bounded(self, r: torch.Tensor) -> torch.Tensor:
        """A raw reward made finite and clamped to ``[-clip, clip]`` (what :meth:`forward` returns)."""
        # A saturated discriminator or a diverged Q must never hand the agent NaN or inf;
        # the learners report how often it happened (``nonfinite``, the run's warnings).
        return self.finite(r).clamp(-self.clip, self.clip)

    @torch.no_grad()
    def reward(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        next_obs: np.ndarray | None = None,
        terminated: np.ndarray | None = None,
    ) -> np.ndarray:
        """The reward of a batch of transitions, numpy in and float32 numpy ``(batch,)`` out.

        ``obs`` and ``next_obs`` are ``(batch, *observation_shape)``; ``actions`` is ``(batch,)``
        or ``(batch, 1)`` for Discrete, ``(batch, *action_shape)`` otherwise; ``terminated``
        is true termination only (not time-limit truncation).
        """
        obs_t = self._obs_tensor(obs, "obs")
        n = obs_t.shape[0]
        act_t = self._action_tensor(actions, n)
        next_t = None if next_obs is None else self._obs_tensor(next_obs, "next_obs")
        if next_t is not None and next_t.shape[0] != n:
            raise SpaceMismatchError(f"reward: next_obs holds {next_t.shape[0]} transitions, obs holds {n}")
        term_t = None
        if terminated is not None:
            term = np.asarray(terminated, dtype=np.float32)
            if term.size != n:
                raise SpaceMismatchError(f"reward: terminated holds {term.size} flags for {n} transitions")
            term_t = torch.as_tensor(term.reshape(n), device=obs_t.device)
        return self(obs_t, act_t, next_t, term_t).cpu().numpy().astype(np.float32, copy=False)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """The encoder's features of (normalised, when enabled) observations."""
        return self.encoder(self.normalise(obs))

    def normalise(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations standardised by the running statistics (unchanged when disabled)."""
        if not self.normalize_obs:
            return obs
        obs = obs.float()
        std = torch.sqrt(self.obs_var + 1e-8).to(obs.dtype)
        return ((obs - self.obs_mean.to(obs.dtype)) / std).clamp(-_OBS_CLIP, _OBS_CLIP)

    @torch.no_grad()
    def update_obs_stats(self, obs: torch.Tensor | np.ndarray) -> None:
        """Fold a batch of observations into the running mean and variance."""
        if not self.normalize_obs:
            raise PagarBenchError("update_obs_stats: this reward was built with normalize_obs=False")
        batch = torch.as_tensor(np.asarray(obs) if not isinstance(obs, torch.Tensor) else obs)
        batch = batch.to(self.obs_mean.device, torch.float64).reshape(-1, *self.observation_space.shape)
        count = float(batch.shape[0])
        if count == 0:
            return
        mean, var = batch.mean(0), batch.var(0, unbiased=False)
        total = self.obs_count + count
        delta = mean - self.obs_mean
        # Chan et al.'s parallel update of mean and variance.
        m2 = self.obs_var * self.obs_count + var * count + delta**2 * self.obs_count * count / total
        self.obs_mean += delta * count / total
        self.obs_var.copy_(m2 / total)
        self.obs_count.copy_(total)

    def _device(self) -> torch.device:
        return next(self.parameters()).device

    def _obs_tensor(self, obs: Any, name: str) -> torch.Tensor:
        arr = np.asarray(obs)
        shape = self.observation_space.shape
        if arr.shape[1:] != shape:
            raise SpaceMismatchError(
                f"reward: {name} has shape {arr.shape}, expected (batch, {', '.join(map(str, shape))}); "
                "pass a batch of observations from the env the reward was learned on"
            )
        if arr.dtype != np.uint8:
            arr = arr.astype(np.float32, copy=False)
        return torch.as_tensor(arr, device=self._device())

    def _action_tensor(self, actions: Any, n: int) -> torch.Tensor:
        arr = np.asarray(actions)
        space = self.action_space
        per_sample = 1 if isinstance(space, spaces.Discrete) else int(np.prod(space.shape))
        if arr.size != n * per_sample:
            raise SpaceMismatchError(
                f"reward: actions has shape {arr.shape}, expected {n} actions of {space!r}"
            )
        if isinstance(space, (spaces.Discrete, spaces.MultiDiscrete)):
            arr = arr.astype(np.int64).reshape(n, -1)
        else:
            arr = arr.astype(np.float32).reshape(n, *space.shape)
        return torch.as_tensor(arr, device=self._device())

    def encode_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """Actions as float features: one-hot for Discrete/MultiDiscrete, raw otherwise."""
        n = actions.shape[0]
        space = self.action_space
        if isinstance(space, spaces.Discrete):
            return F.one_hot(self._action_index(actions), int(space.n)).float()
        if isinstance(space, spaces.MultiDiscrete):
            columns = actions.reshape(n, -1).long()
            nvec = space.nvec.reshape(-1).tolist()
            return torch.cat([F.one_hot(columns[:, i].clamp(0, k - 1), k).float() for i, k in enumerate(nvec)], 1)
        return actions.float().reshape(n, -1)

    def _action_index(self, actions: torch.Tensor) -> torch.Tensor:
        index = actions.reshape(actions.shape[0]).long() - int(self.action_space.start)
        n = int(self.action_space.n)
        if bool(((index < 0) | (index >= n)).any()):
            raise SpaceMismatchError(f"reward: actions outside {self.action_space!r}")
        return index

    def _action_dim(self) -> int:
        space = self.action_space
        if isinstance(space, spaces.Discrete):
            return int(space.n)
        if isinstance(space, spaces.MultiDiscrete):
            return int(space.nvec.sum())
        return int(np.prod(space.shape))

    def _default_hidden(self) -> tuple[int, ...]:
        return MINIGRID_HIDDEN if is_minigrid_view(self.observation_space) else MUJOCO_HIDDEN

    # -- spaces ---------------------------------------------------------------------------

    def _set_network_options(self, hidden: Sequence[int] | None, activation: str) -> None:
        """Validate and keep the hidden sizes (default per observation type) and activation."""
        self.hidden = check_hidden(hidden if hidden is not None else self._default_hidden())
        self.activation = check_choice("activation", activation, ACTIVATIONS)

    def check_spaces(self, env: Any, what: str = "env") -> None:
        """Raise :class:`SpaceMismatchError` unless ``env`` (a Gymnasium env or SB3 VecEnv) has this reward's spaces."""
        check_matches(describe(self.observation_space), env.observation_space, f"reward observation space vs {what}")
        check_matches(describe(self.action_space), env.action_space, f"reward action space vs {what}")

    # -- save and load --------------------------------------------------------------------

    def config(self) -> dict[str, Any]:
        """The JSON document saved as config.json beside the weights."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "kind": self.kind,
            "architecture": self.architecture(),
            "observation_space": describe(self.observation_space),
            "action_space": describe(self.action_space),
            "normalize_obs": self.normalize_obs,
            "clip": self.clip,
            "gamma": self.gamma,
            "algorithm": self.algorithm,
            "task": self.task,
            # only where one is set: the cards of rewards served as trained are as they were
            **({"serve_as": self.serve_as} if self.serve_as is not None else {}),
            "pagar_bench_version": __version__,
        }

    def save(self, directory: str | os.PathLike) -> Path:
        """Write ``model.safetensors`` and ``config.json`` into ``directory``, atomically.

        Both files are written into a temporary sibling directory that is then renamed into
        place, so ``directory`` never holds a half-written reward. An existing saved reward
        there is replaced; a directory holding anything else is refused.
        """
        target = Path(directory)
        if target.exists():
            if not target.is_dir():
                raise PagarBenchError(f"cannot save a reward to {target}: it is a file; pass a directory path")
            others = sorted(p.name for p in target.iterdir() if p.name not in (WEIGHTS_FILE, CONFIG_FILE))
            if others:
                raise PagarBenchError(
                    f"refusing to overwrite {target}: it holds files that are not a saved reward "
                    f"({', '.join(others[:3])}); save into a new or empty directory"
                )
        target.parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps(self.config(), indent=2, allow_nan=False) + "\n"
        tensors = {k: v.detach().cpu().contiguous().clone() for k, v in self.state_dict().items()}
        with atomic_dir(target) as tmp:
            safetensors.torch.save_file(tensors, str(tmp / WEIGHTS_FILE), metadata={"format": FORMAT})
            with open(tmp / CONFIG_FILE, "w", encoding="utf-8") as f:
                f.write(text)
            for name in (WEIGHTS_FILE, CONFIG_FILE):
                with open(tmp / name, "rb") as f:
                    os.fsync(f.fileno())
        return target

    @classmethod
    def load(cls, directory: str | os.PathLike, env: Any = None, *, as_trained: bool = False) -> LearnedReward:
        """Rebuild a reward saved by :meth:`save`; never unpickles anything.

        Where the card names a ``serve_as`` reading, the reward comes back read that way
        (what a fresh agent should get), unless ``as_trained``.

        Args:
            directory: the directory :meth:`save` wrote.
            env: optional Gymnasium env or SB3 VecEnv whose spaces must match the reward's.
            as_trained: read it as it was trained, whatever its card's ``serve_as``.

        Raises:
            UntrustedFileError: the directory holds a pickle-like file and no safetensors.
            CorruptFileError: config.json or model.safetensors is malformed, truncated, of
                the wrong shapes or holds NaN/inf.
            SpaceMismatchError: ``env``'s spaces differ from the reward's.
            PagarBenchError: the path does not exist, or other bad input.
        """
        path = Path(directory)
        if not path.exists():
            raise PagarBenchError(
                f"no learned reward at {path}: the path does not exist; pass the directory LearnedReward.save wrote"
            )
        if path.is_file():
            if path.suffix.lower() in PICKLE_SUFFIXES:
                raise UntrustedFileError(
                    f"{path}: pickled files are never loaded (unpickling can run arbitrary code); "
                    "ask for the reward saved with LearnedReward.save (config.json + model.safetensors)"
                )
            raise PagarBenchError(
                f"{path} is a file; a learned reward is a directory holding {CONFIG_FILE} and {WEIGHTS_FILE}"
            )
        weights = path / WEIGHTS_FILE
        if not weights.is_file():
            pickled = sorted(p.name for p in path.iterdir() if p.suffix.lower() in PICKLE_SUFFIXES)
            if pickled:
                raise UntrustedFileError(
                    f"{path} holds {pickled[0]} but no {WEIGHTS_FILE}: pickled files are never loaded "
                    "(unpickling can run arbitrary code); re-save the reward with LearnedReward.save"
                )
            raise CorruptFileError(
                f"{path}: no {WEIGHTS_FILE}; a learned reward is the directory LearnedReward.save wrote"
            )
        config = read_config(path / CONFIG_FILE, REWARD_KINDS)
        reward_cls = REWARD_KINDS[config["kind"]]
        if cls is not LearnedReward and not issubclass(reward_cls, cls):
            raise PagarBenchError(
                f"{path} holds a {config['kind']!r} reward, not a {cls.__name__}; use LearnedReward.load"
            )
        observation_space = space_from_description(config["observation_space"], path, "observation_space")
        action_space = space_from_description(config["action_space"], path, "action_space")
        common = {k: config[k] for k in COMMON_KEYS if k in config}
        try:
            reward = reward_cls(observation_space, action_space, **config["architecture"], **common)
        except PagarBenchError as e:
            raise CorruptFileError(f"{path / CONFIG_FILE}: {e}") from None
        load_weights(reward, weights)
        if env is not None:
            reward.check_spaces(env)
        if not as_trained and reward.serve_as is not None:
            reward.read_as(reward.serve_as)
        return reward


def make_reward(kind: str, observation_space: spaces.Space, action_space: spaces.Space, **kwargs: Any) -> LearnedReward:
    """Build a fresh reward of a registered ``kind`` (``"state-action"``, ``"state"``, ``"soft-q"``,
    ``"soft-q-continuous"``, ``"airl"``, ``"ensemble"``)."""
    if kind not in REWARD_KINDS:
        raise PagarBenchError(f"unknown reward kind {kind!r}; known kinds: {', '.join(sorted(REWARD_KINDS))}")
    return REWARD_KINDS[kind](observation_space, action_space, **kwargs)


