"""A saved reward's card, ``config.json``, read from a file somebody else may have written.

Everything is checked before a network is built from it: the format tag and version, the
keys and their types, the kind, the architecture's keys and sizes (capped, so that a hostile
card cannot make the loader allocate gigabytes), the spaces; then the weights must fit the
architecture exactly. Anything wrong raises :class:`CorruptFileError`. No pickle, ever.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from torch import nn

from pagar_bench.errors import CorruptFileError, PagarBenchError
from pagar_bench.files import load_json_limited, read_safetensors

FORMAT = "pagar-bench/learned-reward"
FORMAT_VERSION = 1
WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
#: the card's settings every kind takes (the rest of a kind's arguments are its ``architecture``)
COMMON_KEYS = {"normalize_obs", "clip", "gamma", "algorithm", "task", "serve_as"}
#: the kind whose card holds another kind's architecture (the mean of snapshots of that kind)
ENSEMBLE_KIND = "ensemble"
MAX_ENSEMBLE_MEMBERS = 32
_MAX_CONFIG_BYTES = 1 << 20
_MAX_CONFIG_DEPTH = 16
# sizes a loaded config may ask for: far above any task's, low enough that a hostile
# config.json cannot make the loader allocate gigabytes
_MAX_SPACE_SIZE = 1 << 20
_MAX_ACTIONS = 1 << 16
_MAX_LAYERS = 8
_MAX_WIDTH = 4096


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and not math.isnan(x)


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_positive_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x > 0


def check_hidden(hidden: Any) -> tuple[int, ...]:
    is_list = isinstance(hidden, Sequence) and not isinstance(hidden, (str, bytes))
    if not is_list or not all(_is_positive_int(h) for h in hidden):
        raise PagarBenchError(f"hidden must be a list of positive layer sizes, got {hidden!r}")
    return tuple(hidden)


def check_alpha(alpha: Any) -> None:
    if not _is_number(alpha) or not 0 < alpha < math.inf:
        raise PagarBenchError(f"alpha must be a positive finite number, got {alpha!r}")


def check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise PagarBenchError(f"{name} must be true or false, got {value!r}")
    return value


def check_choice(name: str, value: Any, choices: Any) -> Any:
    if not isinstance(value, str) or value not in choices:
        raise PagarBenchError(f"unknown {name} {value!r}; choose one of {', '.join(choices)}")
    return value


_REQUIRED = {
    "format": str,
    "format_version": int,
    "kind": str,
    "architecture": dict,
    "observation_space": dict,
    "action_space": dict,
}
_OPTIONAL = {
    "normalize_obs": bool,
    "clip": (int, float),
    "gamma": (int, float),
    "algorithm": (str, type(None)),
    "task": (str, type(None)),
    "serve_as": (str, type(None)),  # the reading a fresh agent gets by default (absent or None: as trained)
    "pagar_bench_version": (str, type(None)),
}


def read_config(path: Path, kinds: dict[str, type]) -> dict[str, Any]:
    """The checked card at ``path``; ``kinds``: the registered reward kinds by name."""
    if not path.is_file():
        raise CorruptFileError(
            f"{path.parent}: no {CONFIG_FILE}; a learned reward is the directory LearnedReward.save wrote"
        )
    # size and depth are checked before parsing; NaN and numbers overflowing to inf refused
    config = load_json_limited(path, _MAX_CONFIG_BYTES, _MAX_CONFIG_DEPTH)
    if not isinstance(config, dict):
        raise CorruptFileError(f"{path}: expected a JSON object, got {type(config).__name__}")
    unknown = sorted(set(config) - set(_REQUIRED) - set(_OPTIONAL))
    if unknown:
        raise CorruptFileError(
            f"{path}: unknown key(s) {', '.join(map(repr, unknown))}; was it written by a newer pagar-bench?"
        )
    missing = sorted(set(_REQUIRED) - set(config))
    if missing:
        raise CorruptFileError(f"{path}: missing key(s) {', '.join(map(repr, missing))}")
    for key, types in {**_REQUIRED, **_OPTIONAL}.items():
        value = config.get(key)
        # JSON true/false are Python bools, which isinstance() also counts as ints.
        if key in config and (not isinstance(value, types) or (isinstance(value, bool) and types is not bool)):
            raise CorruptFileError(f"{path}: {key!r} has the wrong type ({type(value).__name__})")
    if config["format"] != FORMAT:
        raise CorruptFileError(f"{path}: format {config['format']!r} is not {FORMAT!r}")
    if config["format_version"] > FORMAT_VERSION:
        raise PagarBenchError(
            f"{path}: format version {config['format_version']} is newer than this pagar-bench reads "
            f"({FORMAT_VERSION}); upgrade pagar-bench"
        )
    kind = config["kind"]
    if kind not in kinds:
        raise CorruptFileError(f"{path}: unknown reward kind {kind!r}; known kinds: {', '.join(sorted(kinds))}")
    if kind.startswith("soft-q") and "absorbing_value" in config["architecture"] and \
            config["architecture"].get("absorbing_value") == 0:
        # soft-q rewards saved between commits 8161196 and 9994696 carried absorbing_value; at 0
        # (every discrete IQ-Learn run) they are the reward this version computes
        config["architecture"] = {k: v for k, v in config["architecture"].items() if k != "absorbing_value"}
    _check_architecture(path, kind, config["architecture"], kinds)
    # an ensemble reads as its base kind does
    readings_of = config["architecture"]["base_kind"] if kind == ENSEMBLE_KIND else kind
    readings = getattr(kinds[readings_of], "READINGS", ())
    if config.get("serve_as") is not None and config["serve_as"] not in readings:
        known = f"one of {', '.join(readings)}" if readings else "absent: the kind has one reading"
        raise CorruptFileError(f"{path}: serve_as {str(config['serve_as'])[:80]!r} is not a reading of kind "
                               f"{kind!r} ({known})")
    return config


def _check_architecture(path: Path, kind: str, arch: dict[str, Any], kinds: dict[str, type]) -> None:
    """The keys and sizes of kind ``kind``'s ``arch``; an ensemble's base architecture too."""
    allowed = _architecture_keys(kinds[kind])
    extra = sorted(set(arch) - allowed)
    if extra:
        raise CorruptFileError(
            f"{path}: unknown architecture key(s) {', '.join(map(repr, extra))[:200]} for kind {kind!r}; "
            f"known: {', '.join(sorted(allowed))}"
        )
    hidden = arch.get("hidden")
    if isinstance(hidden, list) and (len(hidden) > _MAX_LAYERS or any(_is_positive_int(h) and h > _MAX_WIDTH
                                                                     for h in hidden)):
        raise CorruptFileError(f"{path}: hidden sizes beyond {_MAX_LAYERS} layers of {_MAX_WIDTH} units; "
                               "not a reward pagar-bench saves")
    for key, cap in (("bottleneck", _MAX_WIDTH), ("value_samples", 1024)):
        if _is_positive_int(arch.get(key)) and arch[key] > cap:
            raise CorruptFileError(f"{path}: {key} {arch[key]} is above {cap}; not a reward pagar-bench saves")
    if kind != ENSEMBLE_KIND:
        return
    missing = sorted({"base_kind", "base_architecture", "members"} - set(arch))
    if missing:
        raise CorruptFileError(f"{path}: an ensemble's architecture lacks {', '.join(map(repr, missing))}")
    base, members = arch["base_kind"], arch["members"]
    if not isinstance(base, str) or base not in kinds or base == ENSEMBLE_KIND:
        known = ", ".join(sorted(k for k in kinds if k != ENSEMBLE_KIND))
        raise CorruptFileError(f"{path}: an ensemble's base_kind {str(base)[:80]!r} is none of {known}")
    if not _is_positive_int(members) or members > MAX_ENSEMBLE_MEMBERS:
        raise CorruptFileError(f"{path}: an ensemble has 1 to {MAX_ENSEMBLE_MEMBERS} members, not "
                               f"{str(members)[:80]}")
    if not isinstance(arch["base_architecture"], dict):
        raise CorruptFileError(f"{path}: an ensemble's base_architecture must be a JSON object")
    _check_architecture(path, base, arch["base_architecture"], kinds)


def _architecture_keys(reward_cls: type) -> set[str]:
    params = inspect.signature(reward_cls.__init__).parameters.values()
    return {p.name for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY} - COMMON_KEYS


def _bounds(values: Any, shape: tuple[int, ...], fill: Any, dtype: np.dtype, where: str) -> np.ndarray:
    if values is None:  # describe() leaves out the bounds of very large boxes
        return np.full(shape, fill, dtype=dtype)
    if not isinstance(values, list):
        raise ValueError(f"{where} must be a list of numbers")
    infinities = {"inf": math.inf, "-inf": -math.inf}  # how describe() writes them
    parsed = [infinities[v] if isinstance(v, str) else _number(v, where) for v in values]
    return np.asarray(parsed, dtype=np.float64).reshape(shape).astype(dtype)


def _number(v: Any, where: str) -> float:
    if not _is_number(v):
        raise ValueError(f"{where} must be a list of numbers")
    return float(v)


def space_from_description(desc: dict[str, Any], path: Path, name: str) -> spaces.Space:
    """Rebuild the space that :func:`pagar_bench.spaces.describe` described."""
    try:
        kind = desc.get("type")
        if kind == "Box":
            shape = tuple(desc["shape"])
            if not all(_is_positive_int(s) for s in shape):
                raise ValueError("shape must be positive integers")
            if len(shape) > 8 or math.prod(shape) > _MAX_SPACE_SIZE:
                raise ValueError(f"shape {shape} is larger than {_MAX_SPACE_SIZE} elements")
            dtype = np.dtype(desc["dtype"])
            if dtype.kind not in "fiub":
                raise ValueError(f"dtype {dtype} is not numeric")
            big = np.iinfo(dtype).max if dtype.kind in "iu" else math.inf
            small = np.iinfo(dtype).min if dtype.kind in "iu" else -math.inf
            low = _bounds(desc.get("low"), shape, small, dtype, "low")
            high = _bounds(desc.get("high"), shape, big, dtype, "high")
            return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)
        if kind == "Discrete":
            if not _is_positive_int(desc["n"]) or desc["n"] > _MAX_ACTIONS or not _is_int(desc.get("start", 0)):
                raise ValueError(f"n must be a positive integer up to {_MAX_ACTIONS}")
            return spaces.Discrete(desc["n"], start=desc.get("start", 0))
        if kind == "MultiDiscrete":
            nvec = desc["nvec"]
            if (not isinstance(nvec, list) or not nvec or not all(_is_positive_int(k) for k in nvec)
                    or sum(nvec) > _MAX_ACTIONS):
                raise ValueError(f"nvec must be a list of positive integers summing to at most {_MAX_ACTIONS}")
            return spaces.MultiDiscrete(nvec)
        if kind == "MultiBinary":
            n = desc["n"]
            sizes = n if isinstance(n, list) else [n]
            if not sizes or not all(_is_positive_int(k) for k in sizes) or math.prod(sizes) > _MAX_ACTIONS:
                raise ValueError(f"n must be positive integers of at most {_MAX_ACTIONS} elements")
            return spaces.MultiBinary(n)
        raise ValueError(f"unsupported space type {kind!r}")
    except (KeyError, TypeError, ValueError, OverflowError, AssertionError) as e:
        raise CorruptFileError(f"{path / CONFIG_FILE}: malformed {name} ({e})") from None


def load_weights(reward: nn.Module, weights: Path) -> None:
    """Load ``weights`` into ``reward``, after checking they fit its architecture exactly."""
    tensors = read_safetensors(weights, fix="save the reward again")
    expected = reward.state_dict()
    missing = sorted(set(expected) - set(tensors))
    extra = sorted(set(tensors) - set(expected))
    if missing or extra:
        parts = [f"missing {', '.join(missing[:3])}"] if missing else []
        parts += [f"unexpected {', '.join(extra[:3])}"] if extra else []
        raise CorruptFileError(f"{weights}: tensors do not fit config.json ({'; '.join(parts)}); save the reward again")
    for key, value in expected.items():
        if tuple(tensors[key].shape) != tuple(value.shape):
            raise CorruptFileError(
                f"{weights}: tensor {key} has shape {tuple(tensors[key].shape)}, config.json implies "
                f"{tuple(value.shape)}; save the reward again"
            )
    reward.load_state_dict(tensors, strict=True)
