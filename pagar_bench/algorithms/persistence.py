"""A learner on disk, without pickle: ``learner.json``, ``weights.safetensors``, ``reward/``.

``torch.save(optimizer.state_dict())`` is a pickle, and so is SB3's ``.zip``; neither may
reach a user. What a learner needs to continue training exactly is written instead as
tensors (safetensors) and JSON scalars: the weights of its networks, each optimiser's state
(Adam's moments and step counts; the hyper-parameters come from the config, never from the
file), its RNG streams (torch's global generator, the learner's own and numpy's global
MT19937) and what the method keeps besides (multipliers, duals, replay). Everything read back
is checked first; a bad file raises :class:`CorruptFileError` and changes nothing. The file
format and its checks: ``docs/reliability.md``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file

from pagar_bench.algorithms import ALGORITHMS, learner_class
from pagar_bench.demos import Demonstrations
from pagar_bench.errors import CorruptFileError, PagarBenchError, UntrustedFileError
from pagar_bench.files import atomic_dir, load_json_limited, read_safetensors
from pagar_bench.reward import PICKLE_SUFFIXES, LearnedReward
from pagar_bench.spaces import check_matches, describe as describe_space
from pagar_bench.tasks.seeds import MAX_RUN_SEED
from pagar_bench.validation import MAX_FRAMES, check_config_values, check_int, is_int, is_number

LEARNER_FORMAT = "pagar-bench-learner"
LEARNER_FORMAT_VERSION = 1

_META_REQUIRED: dict[str, type | tuple[type, ...]] = {
    "format": str, "format_version": int, "algo": str, "task": str, "seed": int, "config": dict,
    "frames": int, "protagonist_frames": int, "iterations": int, "state": dict,
    "observation_space": dict, "action_space": dict,
}
_META_OPTIONAL: dict[str, type | tuple[type, ...]] = {"optimizers": dict, "training_state": bool, "rng": dict}


# ---------------------------------------------------------------------------------------
# optimisers


def optimizer_state(optimizers: dict[str, torch.optim.Optimizer]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """(tensors, JSON) holding the ``state`` of each optimiser (not its hyper-parameters)."""
    tensors: dict[str, torch.Tensor] = {}
    meta: dict[str, Any] = {}
    for name, opt in optimizers.items():
        sd = opt.state_dict()
        scalars: dict[str, dict[str, Any]] = {}
        for index, entries in sd["state"].items():
            for key, value in entries.items():
                if isinstance(value, torch.Tensor):
                    tensors[f"{name}/{index}/{key}"] = value.detach().cpu().clone().contiguous()
                elif isinstance(value, (bool, int, float)) and math.isfinite(float(value)):
                    scalars.setdefault(str(index), {})[key] = value
                else:
                    raise PagarBenchError(f"optimizer {name}: state entry {key} of type {type(value).__name__} "
                                          "cannot be saved without pickle")
        meta[name] = {"type": type(opt).__name__, "params": sum(len(g["params"]) for g in sd["param_groups"]),
                      "scalars": scalars}
    return tensors, meta


def load_optimizer_state(optimizers: dict[str, torch.optim.Optimizer], tensors: dict[str, torch.Tensor],
                         meta: Any, where: str) -> None:
    """Restore what :func:`optimizer_state` wrote into freshly built ``optimizers``.

    Each state tensor must have the shape of its parameter (or be a scalar: Adam's
    ``step``), be finite, and belong to a parameter index the optimiser has.
    """
    if not isinstance(meta, dict) or set(meta) != set(optimizers):
        raise CorruptFileError(f"{where}: optimizer state is for {sorted(meta) if isinstance(meta, dict) else meta!r}, "
                               f"the learner has {sorted(optimizers)}; save the learner again")
    known = {f"{name}/" for name in optimizers}
    stray = [k for k in tensors if not any(k.startswith(p) for p in known)]
    if stray:
        raise CorruptFileError(f"{where}: unexpected optimizer tensors ({', '.join(stray[:3])})")
    for name, opt in optimizers.items():
        entry = meta[name]
        sd = opt.state_dict()
        params = [p for group in opt.param_groups for p in group["params"]]
        if (not isinstance(entry, dict) or entry.get("type") != type(opt).__name__
                or entry.get("params") != len(params) or not isinstance(entry.get("scalars", {}), dict)):
            raise CorruptFileError(f"{where}: optimizer {name} does not match the learner's "
                                   f"({type(opt).__name__} over {len(params)} parameter tensors)")
        state: dict[int, dict[str, Any]] = {}
        for key, value in tensors.items():
            if not key.startswith(f"{name}/"):
                continue
            parts = key.split("/")
            if len(parts) != 3 or not parts[1].isdigit() or int(parts[1]) >= len(params):
                raise CorruptFileError(f"{where}: optimizer tensor {key} names no parameter of {name}")
            index, field = int(parts[1]), parts[2]
            param = params[index]
            if value.dim() == 0:
                restored = value.to(torch.float32)
            elif tuple(value.shape) == tuple(param.shape) and value.dtype == param.dtype:
                restored = torch.empty_like(param).copy_(value)  # keeps the parameter's memory format
            else:
                raise CorruptFileError(f"{where}: optimizer tensor {key} has shape {tuple(value.shape)} "
                                       f"({value.dtype}), its parameter {tuple(param.shape)} ({param.dtype})")
            if value.is_floating_point() and not bool(torch.isfinite(value).all()):
                raise CorruptFileError(f"{where}: optimizer tensor {key} holds NaN or inf")
            state.setdefault(index, {})[field] = restored
        for index, entries in entry.get("scalars", {}).items():
            if not str(index).isdigit() or int(index) >= len(params) or not isinstance(entries, dict):
                raise CorruptFileError(f"{where}: optimizer {name} scalar state names no parameter ({index!r})")
            for field, value in entries.items():
                if not is_number(value) and not isinstance(value, bool):
                    raise CorruptFileError(f"{where}: optimizer {name} scalar {field} is not a number")
                state.setdefault(int(index), {})[field] = value
        sd["state"] = state
        try:
            opt.load_state_dict(sd)
        except (ValueError, KeyError, TypeError, RuntimeError) as e:
            raise CorruptFileError(f"{where}: optimizer {name} state does not load ({str(e)[:200]})") from None


# ---------------------------------------------------------------------------------------
# random number generators


def rng_state(generator: torch.Generator) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """(tensors, JSON) of torch's global RNG, ``generator`` and numpy's global RNG."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    tensors = {"rng/torch": torch.get_rng_state().clone(), "rng/generator": generator.get_state().clone(),
               "rng/numpy_keys": torch.from_numpy(np.asarray(keys, dtype=np.uint32).astype(np.int64))}
    return tensors, {"numpy": {"kind": kind, "pos": int(pos), "has_gauss": int(has_gauss), "cached": float(cached)}}


def restore_rng_state(generator: torch.Generator, tensors: dict[str, torch.Tensor], meta: Any, where: str) -> None:
    """Set the three streams :func:`rng_state` saved, after checking them all."""
    current = torch.get_rng_state()
    for key, like in (("rng/torch", current), ("rng/generator", generator.get_state())):
        t = tensors.get(key)
        if t is None or t.dtype != torch.uint8 or tuple(t.shape) != tuple(like.shape):
            raise CorruptFileError(f"{where}: {key} is missing or malformed")
    keys = tensors.get("rng/numpy_keys")
    np_meta = meta.get("numpy") if isinstance(meta, dict) else None
    if (keys is None or tuple(keys.shape) != (624,) or keys.dtype != torch.int64
            or bool(((keys < 0) | (keys > 2**32 - 1)).any()) or not isinstance(np_meta, dict)
            or np_meta.get("kind") != "MT19937" or not is_int(np_meta.get("pos"))
            or not 0 <= np_meta["pos"] <= 624 or np_meta.get("has_gauss") not in (0, 1)
            or not is_number(np_meta.get("cached"))):
        raise CorruptFileError(f"{where}: the numpy RNG state is missing or malformed")
    try:
        torch.set_rng_state(tensors["rng/torch"])
        generator.set_state(tensors["rng/generator"])
    except RuntimeError as e:
        torch.set_rng_state(current)
        raise CorruptFileError(f"{where}: the torch RNG state does not load ({str(e)[:200]})") from None
    np.random.set_state(("MT19937", keys.numpy().astype(np.uint32), np_meta["pos"], np_meta["has_gauss"],
                         float(np_meta["cached"])))


# ---------------------------------------------------------------------------------------
# learner.json


def check_learner_meta(meta: Any, path: Path) -> dict[str, Any]:
    """Validate a parsed ``learner.json``; return its config checked against the learner's Config.

    Raises :class:`CorruptFileError` for a wrong format tag, unknown or missing keys, wrong
    types, out-of-range counters or config values, and :class:`PagarBenchError` (unknown
    algorithm, newer format) where the fix is the user's.
    """
    if not isinstance(meta, dict) or meta.get("format") != LEARNER_FORMAT:
        raise CorruptFileError(f"{path} is not a pagar-bench learner record (format tag {LEARNER_FORMAT!r})")
    unknown = sorted(set(meta) - set(_META_REQUIRED) - set(_META_OPTIONAL))
    if unknown:
        raise CorruptFileError(f"{path}: unknown key(s) {', '.join(map(repr, unknown))[:200]}; "
                               "was it written by a newer pagar-bench?")
    missing = sorted(set(_META_REQUIRED) - set(meta))
    if missing:
        raise CorruptFileError(f"{path}: missing key(s) {', '.join(map(repr, missing))}")
    for key, types in {**_META_REQUIRED, **_META_OPTIONAL}.items():
        if key in meta:
            value = meta[key]
            if not isinstance(value, types) or (isinstance(value, bool) and types is not bool):
                raise CorruptFileError(f"{path}: {key!r} has the wrong type ({type(value).__name__})")
    if meta["format_version"] > LEARNER_FORMAT_VERSION:
        raise PagarBenchError(f"{path}: format version {meta['format_version']} is newer than this pagar-bench "
                              f"reads ({LEARNER_FORMAT_VERSION}); upgrade pagar-bench")
    if meta["algo"] not in ALGORITHMS:
        raise CorruptFileError(f"{path}: unknown algorithm {meta['algo'][:40]!r}; known: {', '.join(ALGORITHMS)}")
    try:
        check_int(meta["seed"], "seed", 0, MAX_RUN_SEED, str(path))
        check_int(meta["frames"], "frames", 0, MAX_FRAMES, str(path))
        check_int(meta["protagonist_frames"], "protagonist_frames", 0, meta["frames"], str(path))
        check_int(meta["iterations"], "iterations", 0, MAX_FRAMES, str(path))
        config = check_config_values(learner_class(meta["algo"]).Config, meta["config"], f"{path} config")
    except CorruptFileError:
        raise
    except PagarBenchError as e:
        raise CorruptFileError(str(e)) from None
    return config


# ---------------------------------------------------------------------------------------
# the learner


def save_learner(learner: Any, directory: str | os.PathLike, *, training_state: bool = False) -> Path:
    """Write ``learner`` (a :class:`pagar_bench.algorithms.learner.Learner`) into ``directory``
    atomically (see :meth:`Learner.save`)."""
    target = Path(directory)
    obs_space, act_space = learner.task_spaces()
    with atomic_dir(target) as tmp:
        learner.export_reward().save(tmp / "reward")
        # clone: SB3 shares the features extractor between actor and critic, safetensors
        # refuses aliased tensors
        tensors = {f"{name}.{k}": v.detach().cpu().clone().contiguous()
                   for name, module in learner._modules().items() for k, v in module.state_dict().items()}
        opt_tensors, opt_meta = optimizer_state(learner._optimizers())
        tensors.update({f"optimizer:{k}": v for k, v in opt_tensors.items()})
        save_file(tensors, str(tmp / "weights.safetensors"))
        meta = {
            "format": LEARNER_FORMAT,
            "format_version": LEARNER_FORMAT_VERSION,
            "algo": learner.algo,
            "task": learner.task.id,
            "seed": learner.seed,
            "config": dataclasses.asdict(learner.config),
            "frames": learner.frames,
            "protagonist_frames": learner.protagonist_frames,
            "iterations": learner.iterations,
            "state": learner._extra_state(),
            "optimizers": opt_meta,
            "training_state": training_state,
            "observation_space": describe_space(obs_space),
            "action_space": describe_space(act_space),
        }
        if training_state:
            extra, meta["rng"] = rng_state(learner.generator)
            extra.update({f"extra/{k}": v.detach().cpu().contiguous() for k, v in learner._extra_tensors().items()})
            save_file(extra, str(tmp / "training_state.safetensors"))
        (tmp / "learner.json").write_text(json.dumps(meta, indent=2, sort_keys=True, allow_nan=False))
    return target


def load_learner(directory: str | os.PathLike, demos: Demonstrations | int | None = None,
                 expected: type | None = None) -> Any:
    """Rebuild the learner saved in ``directory`` (see :meth:`Learner.load`); with ``expected``,
    refuse one that is not of that class."""
    d = Path(directory)
    if d.is_file():
        if d.suffix.lower() in PICKLE_SUFFIXES:
            raise UntrustedFileError(f"{d}: pickled files (torch.save, SB3 .zip) are never loaded (unpickling "
                                     "can run arbitrary code); ask for the directory Learner.save wrote")
        raise PagarBenchError(f"{d} is a file; a saved learner is a directory holding learner.json")
    meta_path = d / "learner.json"
    if not meta_path.is_file():
        pickled = sorted(p.name for p in d.iterdir() if p.suffix.lower() in PICKLE_SUFFIXES) if d.is_dir() else []
        if pickled:
            raise UntrustedFileError(f"{d} holds {pickled[0]} but no learner.json: pickled files are never "
                                     "loaded (unpickling can run arbitrary code); save the learner with learner.save")
        raise PagarBenchError(f"no learner at {d} (missing learner.json); save one with learner.save(dir)")
    meta = load_json_limited(meta_path)
    config_values = check_learner_meta(meta, meta_path)
    klass = learner_class(meta["algo"])
    if expected is not None and not issubclass(klass, expected):
        raise PagarBenchError(f"{meta_path} holds a {meta['algo']} learner, not a {expected.__name__}; use Learner.load")
    try:
        learner = klass(meta["task"], demos, seed=meta["seed"], config=klass.Config(**config_values))
    except PagarBenchError:
        raise
    except (TypeError, ValueError, KeyError, IndexError, OverflowError, RuntimeError) as e:
        raise CorruptFileError(f"{meta_path}: no learner can be built from it ({type(e).__name__}: "
                               f"{str(e)[:200]})") from None
    obs_space, act_space = learner.task_spaces()
    check_matches(meta["observation_space"], obs_space, f"{meta_path}: observation space vs {learner.task.id}")
    check_matches(meta["action_space"], act_space, f"{meta_path}: action space vs {learner.task.id}")
    weights = d / "weights.safetensors"
    tensors = _read_weights(weights)
    modules = learner._modules()
    stray = [k for k in tensors if not k.startswith("optimizer:") and k.split(".", 1)[0] not in modules]
    if stray:
        raise CorruptFileError(f"{weights}: tensors of no module of the learner ({', '.join(stray[:3])})")
    for name, module in modules.items():
        prefix = f"{name}."
        state = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
        try:
            module.load_state_dict(state, strict=True)
        except RuntimeError as e:
            raise CorruptFileError(f"{d}: weights of '{name}' do not fit the architecture ({str(e)[:200]})") from None
    if "optimizers" in meta:
        opt_tensors = {k[len("optimizer:"):]: v for k, v in tensors.items() if k.startswith("optimizer:")}
        load_optimizer_state(learner._optimizers(), opt_tensors, meta["optimizers"], str(weights))
    saved_reward = LearnedReward.load(d / "reward", as_trained=True)
    try:
        learner._load_reward(saved_reward)
    except RuntimeError as e:
        raise CorruptFileError(f"{d / 'reward'} does not fit the learner's reward ({str(e)[:200]})") from None
    try:
        learner._load_extra_state(meta["state"])
    except (TypeError, ValueError, KeyError, IndexError, AttributeError, OverflowError) as e:
        raise CorruptFileError(f"{meta_path}: 'state' is malformed ({type(e).__name__}: {str(e)[:200]})") from None
    if meta.get("training_state"):
        extra = _read_weights(d / "training_state.safetensors")
        restore_rng_state(learner.generator, extra, meta.get("rng"), str(d / "training_state.safetensors"))
        try:
            learner._load_extra_tensors({k[len("extra/"):]: v for k, v in extra.items() if k.startswith("extra/")})
        except (TypeError, ValueError, KeyError, IndexError, RuntimeError) as e:
            raise CorruptFileError(f"{d / 'training_state.safetensors'}: malformed ({str(e)[:200]})") from None
    if len(learner.agents) == 1 and meta["protagonist_frames"] != meta["frames"]:
        raise CorruptFileError(f"{meta_path}: a {meta['algo']} learner's protagonist frames are all its frames, "
                               f"not {meta['protagonist_frames']} of {meta['frames']}")
    learner.iterations = meta["iterations"]
    # the agents count on from here: training after load neither loses nor recounts frames
    learner._restore_frame_counts(meta["frames"], meta["protagonist_frames"])
    learner.check_finite("in the saved weights")
    return learner


def _read_weights(path: Path) -> dict[str, torch.Tensor]:
    """The tensors of a learner's safetensors file; anything else (a pickle, a truncated file) is refused unread."""
    if not path.is_file():
        raise CorruptFileError(f"{path} is missing; save the learner again")
    return read_safetensors(path, fix="save the learner again")


def weights_digest(learner: Any) -> str:
    """sha256 over every network the learner saves (its ``_modules()``) and its reward, each
    tensor named, with shape and dtype: two learners that hold the same weights have the same
    digest, one step apart and they differ."""
    digest = hashlib.sha256()
    for prefix, module in sorted({**learner._modules(), "reward": learner.reward}.items()):
        for name, tensor in sorted(module.state_dict().items()):
            array = tensor.detach().cpu().numpy()
            digest.update(f"{prefix}.{name}:{array.dtype}:{array.shape}".encode() + array.tobytes())
    return digest.hexdigest()
