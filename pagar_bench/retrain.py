"""Train a fresh SB3 / sb3-contrib agent on a saved learned reward: the transfer use case.

The reward (``LearnedReward.load``) replaces the env's reward through
:class:`pagar_bench.wrappers.VecLearnedReward`, one forward pass per vectorised step; the
agent is then judged by the task's own success predicate on held-out seeds.
"""

from __future__ import annotations

import importlib
import os
import time
from pathlib import Path
from typing import Any

import torch

from pagar_bench.acceptance import evaluate
from pagar_bench.errors import PagarBenchError
from pagar_bench.files import check_writable, write_json_atomic
from pagar_bench.networks import policy_kwargs_for
from pagar_bench.records import transfer_normalises
from pagar_bench.reward import TRANSFORMS, LearnedReward
from pagar_bench.sb3_algos import SB3_ALGOS
from pagar_bench.tasks import spec, train_seed
from pagar_bench.tasks.spec import TaskSpec
from pagar_bench.vec_env import make_task_vec_env
from pagar_bench.wrappers.learned_reward import VecLearnedReward

# The paper's PPO settings on MiniGrid (docs/algorithms/ppo.md); other algorithms keep SB3's defaults.
_MINIGRID_PPO = dict(n_steps=128, batch_size=256, n_epochs=4, learning_rate=1e-3, gamma=0.99, gae_lambda=0.95,
                     ent_coef=0.01, vf_coef=0.5, clip_range=0.2)
#: the discount VecNormalize's return estimate uses (the agents' own: the paper's and SB3's default)
NORMALIZE_GAMMA = 0.99


def default_normalize_reward(task: TaskSpec) -> bool:
    """Whether a fresh agent sees the reward over the running std of its discounted return by
    default (:func:`pagar_bench.records.transfer_normalises`): on MiniGrid, as our learners' PPO
    does there (``normalize_reward``) and as SB3's zoo trains MiniGrid; elsewhere the raw reward.
    On MiniGrid a learned cost pays from about 0 to -10 a step, and an unnormalised PPO fails on
    scale alone: a constant cost of -1 a step trains no DoorKey-6x6 agent raw and good ones
    normalised (docs/results.md)."""
    return transfer_normalises(task.id)


def normalised_rewards(venv):
    """``venv`` with its rewards over their discounted return's running std (SB3's
    ``VecNormalize``, rewards only: the observations pass unchanged)."""
    from stable_baselines3.common.vec_env import VecNormalize

    return VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=NORMALIZE_GAMMA)


def make_sb3_model(algo: str, venv, task: TaskSpec, seed: int, **kwargs: Any):
    """An SB3 / sb3-contrib model ``algo`` on ``venv`` with the suite's networks."""
    if algo not in SB3_ALGOS:
        raise PagarBenchError(f"unknown SB3 algorithm {algo!r}; choose one of {', '.join(SB3_ALGOS)}")
    module, cls_name, policy, _ = SB3_ALGOS[algo]
    cls = getattr(importlib.import_module(module), cls_name)
    defaults: dict[str, Any] = {}
    if algo == "ppo" and task.family == "minigrid":
        defaults.update(_MINIGRID_PPO)
    defaults.update(kwargs)
    pk = policy_kwargs_for(venv.observation_space, "ppo" if algo == "recurrentppo" else algo)
    torch.manual_seed(seed)
    try:
        return cls(policy, venv, policy_kwargs=pk, device="cpu", verbose=0, **defaults)
    except AssertionError as e:  # SB3 asserts on an action space the algorithm cannot take
        raise PagarBenchError(f"{algo} cannot train on {task.id}: {e}") from None


def retrain(reward_dir: str | os.PathLike, task: str | TaskSpec, algo: str = "ppo", frames: int = 100_000,
            seed: int = 0, n_envs: int | None = None, eval_episodes: int = 100, deterministic: bool = False,
            progress: bool = False, out: str | os.PathLike | None = None,
            transform: str | None = None, as_trained: bool = False,
            normalize_reward: bool | None = None) -> dict[str, Any]:
    """Train ``algo`` from scratch on the reward saved in ``reward_dir``, on ``task``.

    The reward is read as its card's ``serve_as`` recommends (as trained where it names
    none), or as trained with ``as_trained``. ``transform`` reads a reward in another of its
    kind's ``READINGS``: an AIRL reward as ``"g"`` or ``"f"``; a discriminator reward (GAIL,
    VAIL, PAGAR-GAIL/VAIL) another way than it was trained with: ``"log(1-D)"`` (a cost, <= 0), ``"-log(D)"`` (a bonus, >= 0)
    or ``"log(1-D)-log(D)"`` (the logit). The reading matters for a fresh agent: the
    logit pays it for (s, a) the discriminator last saw rarely, so wandering can pay
    better than finishing; a cost only pays for ending the episode well. Whether a reading
    transfers is an empirical question per reward: ``benchmarks/transfer.py`` measures
    both against a constant cost (the results: ``docs/results.md``).

    ``normalize_reward``: the agent learns from the reward over the running std of its
    discounted return (SB3's ``VecNormalize``, rewards only; what is judged is the task's own
    success predicate either way); default :func:`default_normalize_reward` (on for MiniGrid).

    Returns a record with the held-out success rate under the task's own predicate.
    """
    torch.set_num_threads(1)
    task = spec(task)
    if algo not in SB3_ALGOS:
        raise PagarBenchError(f"unknown SB3 algorithm {algo!r}; choose one of {', '.join(SB3_ALGOS)}")
    if normalize_reward is None:
        normalize_reward = default_normalize_reward(task)
    if not isinstance(normalize_reward, bool):
        raise PagarBenchError(f"normalize_reward must be true, false or None (the task's default), "
                              f"got {normalize_reward!r}")
    if out is not None:
        check_writable(out)  # a read-only or full folder fails now, not after the training
    on_policy = SB3_ALGOS[algo][3]
    n_envs = n_envs or (16 if on_policy and task.family == "minigrid" else (4 if on_policy else 1))
    venv = make_task_vec_env([task.make for _ in range(n_envs)])
    reward = LearnedReward.load(reward_dir, env=venv, as_trained=as_trained)  # refuses a reward of other spaces
    if transform is not None:
        if transform not in reward.READINGS:
            raise PagarBenchError(f"transform applies to rewards with several readings (discriminators: "
                                  f"{', '.join(TRANSFORMS)}; AIRL's: g, f); {reward_dir} holds a {reward.kind!r} reward"
                                  if not reward.READINGS else
                                  f"unknown transform {transform!r} for a {reward.kind!r} reward; choose one of "
                                  f"{', '.join(reward.READINGS)}")
        reward.read_as(transform)
    venv.seed(train_seed(seed, 500))
    wrapped = VecLearnedReward(venv, reward)
    if normalize_reward:
        wrapped = normalised_rewards(wrapped)
    model = make_sb3_model(algo, wrapped, task, seed)
    start = time.time()
    model.learn(total_timesteps=frames, progress_bar=progress)
    result = evaluate(model, task, episodes=eval_episodes, deterministic=deterministic)
    record = {
        "reward": str(reward_dir),
        "reward_algorithm": reward.algorithm,
        "reward_task": reward.task,
        "transform": getattr(reward, "transform", None),
        "reading": reward.reading,
        "normalize_reward": normalize_reward,
        "task": task.id,
        "algo": algo,
        "frames": int(model.num_timesteps),
        "seed": seed,
        "final": {k: v for k, v in result.to_dict().items() if k != "seeds"},
        "wall_time_s": round(time.time() - start, 2),
    }
    if out is not None:
        out = Path(out)
        write_json_atomic(out / "retrain.json", record)
    record["_model"] = model
    return record
