"""Episode-seed ranges: training, evaluation and demonstration seeds never overlap.

A policy is judged on layouts (MiniGrid) or initial states (MuJoCo) it was not trained
on and that the expert did not demonstrate, by construction: each use draws from its own
disjoint range of 32-bit seeds.
"""

from __future__ import annotations

TRAIN_BASE = 0
EVAL_BASE = 1_000_000_000
DEMO_BASE = 2_000_000_000
RANGE = 1_000_000_000
_PER_RUN = 100_000  # seeds reserved for each run / demo set
PER_DEMO_SET = _PER_RUN  # the most episodes one demonstration set has seeds for
#: the largest run (and demonstration-set) seed: 100k episode seeds per run in a 1e9 range
#: leave room for 10,000; the run schema says the same
MAX_RUN_SEED = 9_999


def _check(kind: str, index: int) -> None:
    if index < 0 or index >= RANGE:
        raise ValueError(f"{kind} seed index {index} is outside [0, {RANGE})")


def train_seed(run_seed: int, index: int = 0) -> int:
    """Seed of the ``index``-th training episode stream of run ``run_seed``."""
    _check("train", run_seed * _PER_RUN + index)
    return TRAIN_BASE + run_seed * _PER_RUN + index


def eval_seeds(episodes: int, start: int = 0) -> list[int]:
    """The held-out evaluation seeds ``start .. start+episodes-1`` of the evaluation range."""
    _check("eval", start + episodes - 1)
    return [EVAL_BASE + start + i for i in range(episodes)]


def demo_seeds(episodes: int, seed: int = 0) -> list[int]:
    """Seeds of the ``episodes`` demonstration episodes of demonstration set ``seed``."""
    if episodes > PER_DEMO_SET:
        raise ValueError(f"at most {PER_DEMO_SET} demonstration episodes per set")
    _check("demo", seed * _PER_RUN + episodes - 1)
    return [DEMO_BASE + seed * _PER_RUN + i for i in range(episodes)]


def kind_of(seed: int) -> str:
    """``"train"``, ``"eval"`` or ``"demo"``: which range an episode seed belongs to."""
    if TRAIN_BASE <= seed < TRAIN_BASE + RANGE:
        return "train"
    if EVAL_BASE <= seed < EVAL_BASE + RANGE:
        return "eval"
    if DEMO_BASE <= seed < DEMO_BASE + RANGE:
        return "demo"
    return "other"
