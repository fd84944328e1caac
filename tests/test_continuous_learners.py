"""Every learner runs on every continuous task (issues 3 and 7), for a tiny budget.

Quality is the benchmarks' business (benchmarks/sanity.py); this checks that each algorithm
takes each task's observation and action spaces end to end: it learns, counts its frames,
keeps its metrics and rewards finite and acts inside the action box. A task whose expert is
not available (an expert not shipped, e.g. with the weights folder emptied) learns from a
random policy's episodes: the learners do not care who made the demonstrations.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pagar_bench import demos as demos_module
from pagar_bench.algorithms import ALGORITHMS, learner_class
from pagar_bench.errors import PagarBenchError
from pagar_bench.tasks import spec

CONTINUOUS = ["PAGAR/InvertedPendulum-v0", "PAGAR/PointMaze-UMaze-v0", "PAGAR/FetchReach-v0",
              "PAGAR/Hopper-v0", "PAGAR/Walker2d-v0", "PAGAR/HalfCheetah-v0", "PAGAR/Ant-v0", "PAGAR/Swimmer-v0",
              "PAGAR/PointMaze-Medium-v0", "PAGAR/AntMaze-UMaze-v0", "PAGAR/FetchPush-v0"]
# the smallest settings of each family: a couple of updates in a few hundred frames
TINY = {"n_envs": 2, "n_steps": 32, "minibatch_size": 32, "epochs": 1, "reward_steps": 1, "classifier_steps": 1,
        "classifier_batch": 32, "learning_starts": 32, "batch_size": 16, "iteration_frames": 64}
FRAMES = 128
_DEMOS: dict[str, demos_module.Demonstrations] = {}


def _demos(task: str) -> demos_module.Demonstrations:
    """One episode of the task's expert, or of a seeded random policy where it has none."""
    if task not in _DEMOS:
        try:
            _DEMOS[task] = demos_module.load(task, episodes=1)
        except PagarBenchError:  # no expert (yet): the learners only need episodes in the task's spaces
            env = spec(task).make()
            low, high = env.action_space.low, env.action_space.high
            env.close()
            rng = np.random.default_rng(0)
            _DEMOS[task] = demos_module.record(task, lambda obs: rng.uniform(low, high).astype(np.float32),
                                               episodes=1, quality="random")
    return _DEMOS[task]


def _tiny(algo: str) -> dict:
    fields = {f.name for f in dataclasses.fields(learner_class(algo).Config)}
    return {k: v for k, v in TINY.items() if k in fields}


def test_the_list_covers_every_registered_continuous_task():
    from pagar_bench.tasks import all_specs

    # PAGAR's own tasks: other tests register custom ones (custom/CartPoleBalance-v0) in the same process
    assert sorted(CONTINUOUS) == sorted(s.id for s in all_specs() if s.family != "minigrid" and s.id.startswith("PAGAR/"))


@pytest.mark.parametrize("task", CONTINUOUS)
@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_every_learner_runs_on_every_continuous_task(algo, task):
    learner = learner_class(algo)(task, _demos(task), seed=0, **_tiny(algo))
    learner.learn(FRAMES)
    assert learner.frames == FRAMES  # every interaction counted, the budget met exactly
    assert learner.protagonist_frames == (FRAMES // 2 if algo.startswith("pagar") else FRAMES)
    assert learner.metrics and all(math.isfinite(v) for v in learner.metrics.values()), learner.metrics
    env = learner.task.make()
    obs, _ = env.reset(seed=1_000_000_000)
    action, _ = learner.policy.predict(obs[None], deterministic=True)
    assert env.action_space.contains(action[0].astype(env.action_space.dtype))
    next_obs = env.step(action[0])[0]
    value = learner.reward.reward(obs[None], action, next_obs[None])
    assert value.shape == (1,) and np.isfinite(value).all()
    env.close()
