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

# name -> "module:Class"
EXPERTS: dict[str, str] = {
    "minigrid-planner": "pagar_bench.experts.minigrid:MiniGridPlanner",
    "pendulum-controller": "pagar_bench.experts.continuous:PendulumController",
    "pointmaze-waypoints": "pagar_bench.experts.continuous:PointMazeWaypoints",
    "fetchreach-controller": "pagar_bench.experts.continuous:FetchReachController",
}


def expert_class(name: str) -> type:
    """The class registered under ``name``."""
    if name not in EXPERTS:
        raise PagarBenchError(f"unknown expert {name!r}; known: {', '.join(sorted(EXPERTS))}")
    module, cls = EXPERTS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def make_expert(task: Any, env: gym.Env) -> Callable[[Any], Any]:
    """The expert of ``task`` (an id or a TaskSpec) acting in ``env``."""
    from pagar_bench.tasks import spec

    task = spec(task)
    if task.expert is None:
        raise PagarBenchError(
            f"task {task.id} has no expert: record demonstrations from your own policy with "
            "pagar_bench.demos.record(task, policy, episodes=N)"
        )
    return expert_class(task.expert)(env)
