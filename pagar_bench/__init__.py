"""pagar-bench: task suite, learned-reward wrappers and benchmark for PAGAR and its baselines.

``import pagar_bench`` registers every ``PAGAR/*`` Gymnasium id; it imports torch only
when a reward or a learner is first used.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"  # first: modules imported below read it

from pagar_bench.errors import PagarBenchError  # noqa: E402
from pagar_bench import tasks  # noqa: E402,F401  (registers the PAGAR/* ids)
from pagar_bench.tasks import make_task, spec  # noqa: E402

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
