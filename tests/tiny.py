"""The tiny settings of each registered learner: a couple of updates in a few hundred frames.

Every test that trains a learner takes its settings from here (``tiny(algo)``, or the
``tiny_config`` fixture of ``conftest.py``), so a new learner needs its entry once.
"""

from __future__ import annotations

from typing import Any

#: PPO-based learners: 2 envs x 32 steps an iteration, one epoch, one reward step
PPO_TINY: dict[str, Any] = dict(n_envs=2, n_steps=32, minibatch_size=32, epochs=1, reward_steps=1)

TINY_BY_ALGO: dict[str, dict[str, Any]] = {
    "gail": PPO_TINY, "vail": PPO_TINY, "pagar-gail": PPO_TINY, "pagar-vail": PPO_TINY, "pagar-firl": PPO_TINY,
    "airl": PPO_TINY, "pagar-airl": PPO_TINY,
    "f-irl": dict(n_envs=2, n_steps=32, minibatch_size=32, epochs=1, classifier_steps=2, classifier_batch=32),
    "iq-learn": dict(n_envs=1, learning_starts=32, buffer_size=4096, iteration_frames=32),  # an iteration: 32 steps
}


def tiny(algo: str, **more: Any) -> dict[str, Any]:
    """``algo``'s tiny settings, with ``more`` on top (a fresh dict each call)."""
    return {**TINY_BY_ALGO[algo], **more}


def shrink_runs(module: Any, monkeypatch: Any) -> None:
    """Make a benchmark script's ``run_config(cell, args)`` (``benchmarks/authors_factors.py``,
    ``fair_tuning.py``) give tiny runs: the cell's algorithm's tiny settings over its overrides,
    one held-out episode per verdict."""
    import dataclasses

    real = module.run_config

    def tiny_run(cell: dict, args: Any) -> Any:
        run = real(cell, args)
        return dataclasses.replace(run, overrides={**run.overrides, **tiny(cell["algo"])}, eval_episodes=1,
                                   final_eval_episodes=1)

    monkeypatch.setattr(module, "run_config", tiny_run)
