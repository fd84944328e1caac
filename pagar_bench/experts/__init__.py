"""Experts that make the suite's demonstrations.

An expert is a class built on one env instance, ``Expert(env)``, and called as
``expert(obs) -> action``. It may read the env's true state (``env.unwrapped``): scripted
planners do. Tasks name their expert by a string (``TaskSpec.expert``); this module maps
the names to classes, imported only when used.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable

import gymnasium as gym

from pagar_bench.errors import PagarBenchError
from pagar_bench.tasks import spec

# name -> "module:Class"
EXPERTS: dict[str, str] = {
    "minigrid-planner": "pagar_bench.experts.minigrid:MiniGridPlanner",
    "pendulum-controller": "pagar_bench.experts.continuous:PendulumController",
    "pointmaze-waypoints": "pagar_bench.experts.continuous:PointMazeWaypoints",
    "antmaze-waypoints": "pagar_bench.experts.continuous:AntMazeWaypoints",  # steers an Ant actor
    "fetchreach-controller": "pagar_bench.experts.continuous:FetchReachController",
    "fetchpush-controller": "pagar_bench.experts.continuous:FetchPushController",
    # trained experts (TQC; SAC for Ant, ARS for Swimmer), shipped as safetensors in weights/; see experts/locomotion.py
    "hopper-tqc": "pagar_bench.experts.locomotion:HopperExpert",
    "walker2d-tqc": "pagar_bench.experts.locomotion:Walker2dExpert",
    "halfcheetah-tqc": "pagar_bench.experts.locomotion:HalfCheetahExpert",
    "ant-sac": "pagar_bench.experts.locomotion:AntExpert",
    "swimmer-ars": "pagar_bench.experts.locomotion:SwimmerExpert",
}


def expert_class(name: str) -> type:
    """The class registered under ``name``."""
    if name not in EXPERTS:
        raise PagarBenchError(f"unknown expert {name!r}; known: {', '.join(sorted(EXPERTS))}")
    module, cls = EXPERTS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def expert_available(task: Any) -> bool:
    """Whether ``task`` has an expert that can act now (a trained one needs its shipped weights)."""
    task = spec(task)
    if task.expert is None:
        return False
    return bool(getattr(expert_class(task.expert), "available", lambda: True)())


def make_expert(task: Any, env: gym.Env) -> Callable[[Any], Any]:
    """The expert of ``task`` (an id or a TaskSpec) acting in ``env``."""
    task = spec(task)
    if task.expert is None:
        raise PagarBenchError(
            f"task {task.id} has no expert ({task.description}): record demonstrations from your own "
            "policy with pagar_bench.demos.record(task, policy, episodes=N)"
        )
    return expert_class(task.expert)(env)
