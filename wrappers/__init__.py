"""Gymnasium wrappers: how a task's success and a learned reward reach an agent.

Exports load lazily: making a MiniGrid env must not import torch, and one wrapper's
module never stands in the way of another's.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "EgocentricView": "pagar_bench.wrappers.minigrid_view",
    "LearnedRewardWrapper": "pagar_bench.wrappers.learned_reward",
    "SuccessInfo": "pagar_bench.wrappers.success",
    "VecLearnedReward": "pagar_bench.wrappers.learned_reward",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'pagar_bench.wrappers' has no attribute {name!r}")
