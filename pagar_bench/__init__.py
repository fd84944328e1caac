"""pagar-bench: task suite, learned-reward wrappers and benchmark for PAGAR and its baselines.

``import pagar_bench`` registers every ``PAGAR/*`` Gymnasium id.
"""

from pagar_bench.errors import PagarBenchError
from pagar_bench.reward import LearnedReward
from pagar_bench import tasks  # noqa: F401  (registers the PAGAR/* ids)
from pagar_bench.tasks import make_task, spec

__version__ = "0.1.0"

__all__ = ["LearnedReward", "PagarBenchError", "make_task", "spec", "tasks", "__version__"]
