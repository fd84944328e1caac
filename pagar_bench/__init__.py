"""pagar-bench: task suite, learned-reward wrappers and benchmark for PAGAR and its baselines.

``import pagar_bench`` registers every ``PAGAR/*`` Gymnasium id; it imports torch only
when a reward or a learner is first used.
"""

from __future__ import annotations

import importlib

from pagar_bench.errors import PagarBenchError
from pagar_bench import tasks  # noqa: F401  (registers the PAGAR/* ids)
from pagar_bench.tasks import make_task, spec

__version__ = "0.1.0"

_LAZY = {
    "LearnedReward": "pagar_bench.reward",
    "LearnedRewardWrapper": "pagar_bench.wrappers.learned_reward",
    "VecLearnedReward": "pagar_bench.wrappers.learned_reward",
    "evaluate": "pagar_bench.acceptance",
}

__all__ = ["PagarBenchError", "make_task", "spec", "tasks", "__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pagar_bench' has no attribute {name!r}")
