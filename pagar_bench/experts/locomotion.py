"""Trained experts of the locomotion tasks: a TQC/SAC or ARS actor shipped as safetensors weights.

The expert of ``PAGAR/Hopper-v0`` (and Walker2d, HalfCheetah, Ant, Swimmer) is the
deterministic action of an SB3 actor trained by the repository's ``scripts/train_locomotion.py``
(a maintainer's tool, not part of the package; ``docs/experts.md``):

    action = low + (tanh(mu(relu-MLP(obs))) + 1) / 2 * (high - low)     (squash "tanh")
    action = clip(mu(relu-MLP(obs)), low, high)                          (squash "clip")

which is what ``model.predict(obs, deterministic=True)`` computes for SAC and TQC (a
squashed Gaussian's mean, rescaled into the action box) and for ARS's policies (an
unsquashed output, which SB3 clips into the box; a linear policy is the MLP without hidden
layers, its missing bias exported as zeros). Only the actor's weights ship, as
``weights/<name>.safetensors`` beside a JSON card (architecture, action box, training
command, seed, frames, final return); they are read with ``safetensors`` into numpy arrays
and the MLP is rebuilt here, so loading never unpickles anything. A task whose expert has
not been trained yet raises :class:`ExpertNotTrainedError` naming the command that trains it.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from safetensors.numpy import save_file

from pagar_bench.errors import PagarBenchError
from pagar_bench.files import atomic_file, load_json_limited, parse_safetensors, read_safetensors_bytes, write_json_atomic
from pagar_bench.tasks.continuous import LOCOMOTION_EXPERT_ALGOS

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
CARD_FORMAT = "pagar-bench-actor/1"


class ExpertNotTrainedError(PagarBenchError):
    """The task names a trained expert whose weights are not shipped (yet)."""


MAX_WEIGHTS_BYTES = 64 << 20  # a [256, 256] actor is ~0.3 MB; far more is not an exported actor


#: the maintainer's tool that trains and exports these actors, as the messages here name it and
#: as the commands it records (``result.json``, the cards) run it: from the root of a checkout
#: of the repository (``scripts/`` is not part of the installed package)
TRAINER = "python scripts/train_locomotion.py"
EXPORT_FIX = f"export a trained model with `{TRAINER} export`"


def _read_safetensors_file(path: Path) -> bytes:
    """The bytes of an actor's safetensors file, read once (size capped, pickles and zips
    refused before any parser sees them: :func:`pagar_bench.files.read_safetensors_bytes`)."""

    if path.suffix != ".safetensors":
        raise PagarBenchError(
            f"{path}: expert weights are read only from .safetensors files (got {path.suffix or 'no suffix'}); "
            + EXPORT_FIX
        )
    if not path.is_file():
        raise PagarBenchError(f"{path}: no such weights file")
    return read_safetensors_bytes(path, MAX_WEIGHTS_BYTES, fix=EXPORT_FIX)


def _number_list(card: dict, key: str, card_path: Path) -> np.ndarray:
    value = card.get(key)
    if (not isinstance(value, list) or not value
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise PagarBenchError(f"{card_path}: {key!r} must be a non-empty list of numbers, got {value!r:.80}")
    array = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(array)):
        raise PagarBenchError(f"{card_path}: {key!r} has a non-finite bound")
    return array


SQUASHES = ("tanh", "clip")


class MLPActor:
    """A deterministic actor rebuilt from exported weights (numpy only).

    Args:
        layers: ``[(W, b), ...]`` of the hidden layers (ReLU after each), then the mean head.
        low, high: the action box the output is mapped into.
        squash: ``"tanh"`` rescales tanh of the head into the box (SAC/TQC); ``"clip"`` clips
            the head into it (ARS).
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]], low: np.ndarray, high: np.ndarray,
                 squash: str = "tanh"):
        if not layers:
            raise PagarBenchError("MLPActor needs at least the mean head")
        if squash not in SQUASHES:
            raise PagarBenchError(f"MLPActor squash must be one of {SQUASHES}, got {squash!r:.40}")
        self.squash = squash
        self.layers = [(np.asarray(w, dtype=np.float32), np.asarray(b, dtype=np.float32)) for w, b in layers]
        self.low = np.asarray(low, dtype=np.float32)
        self.high = np.asarray(high, dtype=np.float32)
        self.obs_dim = self.layers[0][0].shape[1]
        self.action_dim = self.layers[-1][0].shape[0]

    def __call__(self, obs: Any) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        for i, (w, b) in enumerate(self.layers):
            x = x @ w.T + b
            if i < len(self.layers) - 1:
                x = np.maximum(x, 0.0)
        if self.squash == "clip":
            return np.clip(x, self.low, self.high).astype(np.float32)
        squashed = np.tanh(x)
        return (self.low + 0.5 * (squashed + 1.0) * (self.high - self.low)).astype(np.float32)

    @classmethod
    def load(cls, path: str | Path) -> tuple["MLPActor", dict]:
        """The actor in ``path`` (``.safetensors``) and its card (the ``.json`` beside it).

        The file is read once; its sha256 must be the card's; the layers must chain
        (``obs_dim`` -> hidden -> action) and the action box must have one bound per action.
        Anything else raises :class:`PagarBenchError` with the reason.
        """

        path = Path(path)
        data = _read_safetensors_file(path)
        card_path = path.with_suffix(".json")
        if not card_path.is_file():
            raise PagarBenchError(f"{path}: its card {card_path.name} (architecture, action box) is missing")
        card = load_json_limited(card_path)
        if not isinstance(card, dict):
            raise PagarBenchError(f"{card_path}: a card is a JSON object, got {type(card).__name__}")
        if card.get("format") != CARD_FORMAT:
            raise PagarBenchError(f"{card_path}: format {card.get('format')!r}, expected {CARD_FORMAT!r}")
        if not isinstance(card.get("sha256"), str):
            raise PagarBenchError(f"{card_path}: no sha256 of the weights; re-export the pair")
        if card["sha256"] != hashlib.sha256(data).hexdigest():
            raise PagarBenchError(f"{path}: its sha256 does not match the card's; the pair was not exported together")
        names = card.get("layers")
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise PagarBenchError(f"{card_path}: 'layers' must be a non-empty list of layer names, got {names!r:.80}")
        obs_dim = card.get("obs_dim")
        if isinstance(obs_dim, bool) or not isinstance(obs_dim, int) or obs_dim < 1:
            raise PagarBenchError(f"{card_path}: 'obs_dim' must be a positive integer, got {obs_dim!r:.80}")
        low, high = _number_list(card, "action_low", card_path), _number_list(card, "action_high", card_path)
        squash = card.get("squash", "tanh")
        if squash not in SQUASHES:
            raise PagarBenchError(f"{card_path}: 'squash' must be one of {SQUASHES}, got {squash!r:.40}")
        tensors = parse_safetensors(data, path, fix=EXPORT_FIX, numpy=True)
        layers, width = [], obs_dim
        for name in names:
            w, b = tensors.get(f"{name}.weight"), tensors.get(f"{name}.bias")
            if w is None or b is None:
                raise PagarBenchError(f"{path}: layer {name!r} named by the card is missing")
            if w.ndim != 2 or b.shape != (w.shape[0],) or w.shape[1] != width:
                raise PagarBenchError(
                    f"{path}: layer {name!r} is weight {w.shape} + bias {b.shape}; expected weight (n, {width}) "
                    f"+ bias (n,) after {'obs_dim' if not layers else 'the layer before'}"
                )
            layers.append((w, b))
            width = w.shape[0]
        if low.shape != (width,) or high.shape != (width,):
            raise PagarBenchError(
                f"{card_path}: action box of {low.size}/{high.size} bounds for an actor with {width} actions"
            )
        if not np.all(low < high):
            raise PagarBenchError(f"{card_path}: action_low must be below action_high in every dimension")
        return cls(layers, low, high, squash), card


def actor_layers(model: Any) -> tuple[list[str], dict[str, np.ndarray], str]:
    """Names and tensors of an SB3 actor's ReLU MLP and head, and its squash (for export).

    SAC/TQC: ``actor.latent_pi`` then ``actor.mu``, squashed by tanh. ARS: its
    ``policy.action_net`` (a linear policy is one layer, maybe without bias), squashed by tanh
    where the policy was built with ``squash_output``, else clipped.
    """
    import torch

    if hasattr(model, "actor"):
        actor = model.actor
        if getattr(actor, "use_sde", False):
            raise PagarBenchError("export supports actors without gSDE (use_sde=False)")
        modules, squash = [*actor.latent_pi, actor.mu], "tanh"
    else:
        modules = list(model.policy.action_net)
        squash = "clip"
        if modules and isinstance(modules[-1], torch.nn.Tanh):
            modules, squash = modules[:-1], "tanh"
    linear = [m for m in modules if isinstance(m, torch.nn.Linear)]
    activations = [m for m in modules if not isinstance(m, torch.nn.Linear)]
    if not linear or not all(isinstance(m, torch.nn.ReLU) for m in activations):
        raise PagarBenchError("export supports ReLU MLP actors only (SB3's default for SAC/TQC and ARS)")
    names, tensors = [], {}
    for i, layer in enumerate(linear):
        name = f"layer{i}"
        names.append(name)
        weight = layer.weight.detach().cpu().numpy().astype(np.float32)
        tensors[f"{name}.weight"] = weight
        tensors[f"{name}.bias"] = (np.zeros(weight.shape[0], np.float32) if layer.bias is None
                                   else layer.bias.detach().cpu().numpy().astype(np.float32))
    return names, tensors, squash


def export_actor(model: Any, path: str | Path, card: dict, obs_dim: int | None = None) -> Path:
    """Write ``model``'s actor to ``path`` (``.safetensors``) with ``card`` beside it (``.json``).

    ``obs_dim``: the observation size the exported actor takes, when the model read only its
    first dimensions: the first layer gets zero weights on the rest, so it acts the same.
    """


    path = Path(path)
    if path.suffix != ".safetensors":
        raise PagarBenchError(f"{path}: export to a .safetensors path")
    names, tensors, squash = actor_layers(model)
    read = int(model.observation_space.shape[0])
    obs_dim = read if obs_dim is None else obs_dim
    if obs_dim < read:
        raise PagarBenchError(f"the actor reads {read} observation dimensions; cannot export it for {obs_dim}")
    first = tensors[f"{names[0]}.weight"]
    tensors[f"{names[0]}.weight"] = np.concatenate([first, np.zeros((first.shape[0], obs_dim - read), np.float32)], 1)
    space = model.action_space
    with atomic_file(path) as tmp:
        save_file(tensors, str(tmp))
        tmp.chmod(0o644)  # shipped with the package: readable by all, like the card
    full = {
        "format": CARD_FORMAT,
        "layers": names,
        "activation": "relu",
        "squash": squash,
        "obs_dim": obs_dim,
        "action_low": [float(v) for v in space.low],
        "action_high": [float(v) for v in space.high],
        **card,
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
    }
    write_json_atomic(path.with_suffix(".json"), full)
    return path


class LocomotionExpert:
    """The shipped trained expert of a locomotion task; ``expert(obs) -> action``.

    Subclasses name their weights file (``NAME``) and task (``TASK``). Unlike the scripted
    experts it acts on the observation only, so it works on any env with the task's spaces.
    """

    NAME = ""
    TASK = ""

    def __init__(self, env: gym.Env, weights_dir: str | Path | None = None):
        self.actor, self.card = self.load_actor(weights_dir)
        obs_shape = env.observation_space.shape
        space = env.action_space
        if obs_shape != (self.actor.obs_dim,) or getattr(space, "shape", None) != (self.actor.action_dim,):
            raise PagarBenchError(
                f"{self.NAME} expert takes obs ({self.actor.obs_dim},) -> action ({self.actor.action_dim},); "
                f"this env has {obs_shape} -> {getattr(space, 'shape', None)}"
            )
        if not (np.allclose(space.low, self.actor.low) and np.allclose(space.high, self.actor.high)):
            raise PagarBenchError(
                f"{self.NAME} expert was trained for the action box {self.actor.low.tolist()} .. "
                f"{self.actor.high.tolist()}; this env's is {space.low.tolist()} .. {space.high.tolist()}"
            )
        self.action_space = space

    @classmethod
    def load_actor(cls, weights_dir: str | Path | None = None) -> tuple[MLPActor, dict]:
        """The shipped actor and its card; :class:`ExpertNotTrainedError` naming the training
        command where it is not shipped, :class:`PagarBenchError` where its card names
        another algorithm than the task's."""

        path = cls.weights_path(weights_dir)
        if not path.is_file():
            raise ExpertNotTrainedError(
                f"{cls.TASK} has no trained expert yet ({path.name} is not shipped): train one with "
                f"`{TRAINER} train --task {cls.TASK} --out runs/experts/{cls.NAME}` and install it with "
                f"`{TRAINER} export runs/experts/{cls.NAME} --install` (in a checkout of the repository)"
            )
        actor, card = MLPActor.load(path)
        algo = LOCOMOTION_EXPERT_ALGOS[cls.TASK.removeprefix("PAGAR/").removesuffix("-v0")]
        if card.get("algo") != algo:
            raise PagarBenchError(
                f"{path}: an actor trained with {card.get('algo')!r:.40}; {cls.TASK}'s expert is {algo}'s "
                "(train and export it again)"
            )
        return actor, card

    @classmethod
    def weights_path(cls, weights_dir: str | Path | None = None) -> Path:
        return Path(weights_dir or WEIGHTS_DIR) / f"{cls.NAME}.safetensors"

    @classmethod
    def available(cls) -> bool:
        return cls.weights_path().is_file()

    @classmethod
    def weights_fingerprint(cls) -> str:
        """sha256 of the shipped weights ("untrained" without): part of the demo cache key."""
        path = cls.weights_path()
        return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else "untrained"

    def __call__(self, obs: Any) -> np.ndarray:
        return self.actor(obs)


class HopperExpert(LocomotionExpert):
    NAME, TASK = "hopper", "PAGAR/Hopper-v0"


class Walker2dExpert(LocomotionExpert):
    NAME, TASK = "walker2d", "PAGAR/Walker2d-v0"


class HalfCheetahExpert(LocomotionExpert):
    NAME, TASK = "halfcheetah", "PAGAR/HalfCheetah-v0"


class AntExpert(LocomotionExpert):
    NAME, TASK = "ant", "PAGAR/Ant-v0"


class SteeredAnt(AntExpert):
    """A snapshot of the Ant run shipped for AntMaze's planner to steer
    (:class:`pagar_bench.experts.continuous.AntMazeWaypoints`), installed with
    ``python scripts/train_locomotion.py export RUN --install --step N --as antmaze-ant``."""

    NAME = "antmaze-ant"


class SwimmerExpert(LocomotionExpert):
    NAME, TASK = "swimmer", "PAGAR/Swimmer-v0"
