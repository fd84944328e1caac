"""Protocols: named sets of learner settings a run is made with, by algorithm and task.

``"ours"`` is every learner's defaults. ``"authors"`` reproduces the PAGAR authors' MiniGrid
code (github.com/zwc662/PAGAR, ``minigrid/{gail,vail,pgail,pvail}`` as their ``run.sh`` runs
it) with settings of our learners, none of them a fork: :func:`authors` maps an algorithm and
a task to the overrides, each one a setting documented in ``docs/algorithms/pagar.md`` and
``docs/algorithms/gail.md`` ("The authors' protocol as settings"). A run names its protocol
(``RunConfig.protocol``, ``--protocol``); ``--set`` goes on top of it.

:data:`FACTORS` groups the settings by the differences the factor table switches back to ours
one at a time (``benchmarks/authors_factors.py``; :func:`switched_to_ours`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

from pagar_bench.errors import PagarBenchError
from pagar_bench.tasks import spec
from pagar_bench.tasks.spec import TaskSpec

#: the algorithms the authors' MiniGrid code has (their GAIL, VAIL, PAGAR-GAIL, PAGAR-VAIL)
AUTHORS_ALGOS = ("gail", "vail", "pagar-gail", "pagar-vail")


def _entropy_flag(task: TaskSpec) -> bool:
    """The authors' ``--entropy`` flag as their run.sh passes it: on for every task but DoorKey-6x6."""
    return task.id != "PAGAR/DoorKey-6x6-v0"


def authors(algo: str, task: str | TaskSpec) -> dict[str, Any]:
    """The overrides that make ``algo`` on ``task`` run as the authors' MiniGrid code ran
    (the values their code holds as it runs, including two of its slips: PAGAR-GAIL's delta
    is 0.5 on every task because of a swapped positional argument, and its pair losses are
    computed on an N x N outer product). The PPO, discriminator and budget settings that are
    already theirs (16 envs x 128 steps, 4 epochs of 256, lr 1e-3, 4 full-batch reward steps,
    c_0 = 1e-3, ...) are left at our defaults."""
    task = spec(task)
    if task.family != "minigrid":
        raise PagarBenchError(f"the authors' protocol is their MiniGrid code's; {task.id} is not a MiniGrid task")
    if algo not in AUTHORS_ALGOS:
        raise PagarBenchError(f"the authors' protocol has {', '.join(AUTHORS_ALGOS)}; not {algo!r}")
    entropy = _entropy_flag(task)
    pagar = algo.startswith("pagar-")
    out: dict[str, Any] = {
        # PPO (torch-ac): PPO2's clipped value loss, time-outs as terminations, Adam eps 1e-8, its init
        "clip_value_loss": 0.2, "bootstrap_timeouts": False, "adam_eps": 1e-8, "init": "torch-ac",
        # gradients: GAIL and VAIL clip the norm of both networks' at 0.5 (the policy's as ours
        # does); PAGAR clips none (clip_grad_value only replaces NaN and inf)
        **({"grad_clip": "nan_to_num"} if pagar else {}), "reward_grad_clip": "nan_to_num" if pagar else "norm",
        # the discriminator: the action as its index, every expert frame in every step, the
        # reward step last (the rollouts are scored by the previous iteration's reward)
        "disc_action_encoding": "index", "expert_batch": "all", "reward_first": False,
        # the rewards: neither clamped nor normalised
        "reward_clamp": False, "normalize_reward": False,
    }
    if algo.endswith("vail"):  # their VAIL discriminator, and beta reset to 0 at every iteration
        out.update(bottleneck=4, vail_head="categorical", vail_reward_z="sample", beta_reset=True,
                   beta_update="before_step")
    if not pagar:  # --entropy off: r = g + log pi(a|s)
        out["log_pi_reward"] = not entropy
        return out
    out.update({
        # the protagonist's reward: max(g + log pi_A, log 1e-6), minus log pi_P with --entropy;
        # the antagonist's g, plus log pi_A without it
        "policy_reward": "corrected" if entropy else "log-pi-A", "protagonist_reward_floor": True,
        # the multiplier: unbounded, moved before each of the 4 steps on that step's J_IRL
        "multiplier_bounds": False, "multiplier_update": "before_step",
        # the pair losses as the code computes them
        "pair_broadcast": "outer", "regret_reward": "log-pi", "regret_clamp": False, "regret_slack_grad": True,
        "alpha_per_batch": True, "ratio_clamp": False, "regret_policies": "collection",
        # the protagonist's off-policy term: plain clipped PPO on B_P's minibatch positions
        "off_policy_dual_clip": 0.0, "off_policy_same_indices": True,
        # both policies' env i seeded alike
        "antagonist_stream": "same",
    })
    if algo == "pagar-gail":
        out.update(delta=0.5, pair_terms="1+2+3+4")
    else:  # pagar-vail: terms 1 and 2, r on B_A floored; delta 1.0 (SimpleCrossing), 0.8 (FourRooms), else c fixed
        out.update(pair_terms="1+2", regret_floor=True)
        name = task.id.removeprefix("PAGAR/")
        if name.startswith("FourRooms"):
            out["delta"] = 0.8
        elif name.startswith("SimpleCrossing"):
            out["delta"] = 1.0
        else:
            out["adaptive"] = False
    return out


#: protocol name -> (algorithm, task) -> the learner overrides that make a run follow it
PROTOCOLS: dict[str, Callable[[str, str | TaskSpec], dict[str, Any]]] = {
    "ours": lambda algo, task: {},
    "authors": authors,
}

#: the differences between the authors' protocol and ours that the factor table switches, one
#: at a time, to ours: name -> the settings that make it up
FACTORS: dict[str, tuple[str, ...]] = {
    "gradient clipping": ("grad_clip", "reward_grad_clip"),
    "delta": ("delta", "adaptive"),
    "multiplier bounds": ("multiplier_bounds",),
    "reward form and clamp": ("policy_reward", "protagonist_reward_floor", "log_pi_reward", "reward_clamp"),
    "normalisation": ("normalize_reward",),
    "reward order": ("reward_first",),
}


def protocol_overrides(protocol: str, algo: str, task: str | TaskSpec) -> dict[str, Any]:
    """The learner overrides ``protocol`` gives ``algo`` on ``task`` (a fresh dict)."""
    if protocol not in PROTOCOLS:
        raise PagarBenchError(f"unknown protocol {str(protocol)[:40]!r}; choose one of {', '.join(PROTOCOLS)}")
    return dict(PROTOCOLS[protocol](algo, task))


def switched_to_ours(algo: str, task: str | TaskSpec, factor: str) -> dict[str, Any]:
    """The overrides that put ``factor``'s settings back at our defaults in a run of the authors'
    protocol: those of :data:`FACTORS` ``[factor]`` the authors' protocol sets for ``algo`` on
    ``task``, at their values in ``algo``'s default config (``{}``: the factor is not one of
    ``algo``'s, e.g. delta for GAIL)."""
    from pagar_bench.algorithms import learner_class

    if factor not in FACTORS:
        raise PagarBenchError(f"unknown factor {factor!r}; choose one of {', '.join(FACTORS)}")
    task = spec(task)
    ours = dataclasses.asdict(learner_class(algo).default_config(task))
    theirs = authors(algo, task)
    return {name: ours[name] for name in FACTORS[factor] if name in theirs and theirs[name] != ours[name]}
