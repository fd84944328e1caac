"""The PAGAR task suite: specs, success predicates, acceptance rules, ``PAGAR/*`` ids.

Importing this package (``import pagar_bench`` does) registers every ``PAGAR/*`` id with
Gymnasium, so ``gym.make("PAGAR/DoorKey-6x6-v0")`` works; after a bare ``import gymnasium``,
``gym.make("pagar_bench:PAGAR/DoorKey-6x6-v0")`` imports and registers in one go.
"""

from pagar_bench.tasks.continuous import continuous_specs
from pagar_bench.tasks.minigrid import minigrid_specs
from pagar_bench.tasks.seeds import demo_seeds, eval_seeds, train_seed
from pagar_bench.tasks.spec import (
    EpisodeOutcome,
    SuccessPredicate,
    TaskSpec,
    all_specs,
    make_task,
    register,
    spec,
)

for _task in minigrid_specs() + continuous_specs():
    register(_task, overwrite=True)
del _task

__all__ = [
    "EpisodeOutcome",
    "SuccessPredicate",
    "TaskSpec",
    "all_specs",
    "demo_seeds",
    "eval_seeds",
    "make_task",
    "register",
    "spec",
    "train_seed",
]
