"""GAIL (Ho & Ermon, 2016), VAIL (Peng et al., 2019) and AIRL (Fu et al., 2018) with a PPO generator.

Each iteration: roll out pi (``n_envs x n_steps`` frames); take ``reward_steps`` steps on the
discriminator loss J_IRL (D = P(agent | s, a); VAIL: through a variational bottleneck),

    J(D) = E_pi[-log D(s, a)] + E_E[-log(1 - D(s, a))],

over the rollout against as many expert samples; score the rollout with the updated reward
r = log(1 - D) - log D (or the selected ``transform``) in one forward pass; one PPO update.
AIRL is the same loop on D's structured logit log pi(a|s) - f(s, a, s') (``irl.AIRLObjective``).
Settings, decisions and their evidence: ``docs/algorithms/gail.md``, ``docs/algorithms/airl.md``.
"""

from __future__ import annotations

from typing import ClassVar

from pagar_bench.algorithms.adversarial import (AdversarialConfig, agent_batches, check_remedies, make_irl,
                                                reward_stepper, reward_steps)
from pagar_bench.algorithms.agent import PPOAgent, iteration_metrics
from pagar_bench.algorithms.learner import Learner, adam
from pagar_bench.algorithms.memory import AdversarialMemory
from pagar_bench.tasks.spec import TaskSpec


class GAIL(Learner):
    """Generative adversarial imitation learning with a PPO generator.

    ``GAIL(task, demos, seed=0, **config)``: see :class:`AdversarialConfig` for the options.
    ``.agent`` is the PPO agent; ``.irl`` the discriminator's objective, whose reward is ``.reward``.
    """

    algo: ClassVar[str] = "gail"
    Config: ClassVar[type] = AdversarialConfig
    irl_name: ClassVar[str] = "gail"

    @classmethod
    def default_config(cls, task: TaskSpec) -> AdversarialConfig:
        return AdversarialConfig.for_task(task)

    def _build(self) -> None:
        c = self.config
        check_remedies(c, self.irl_name)
        self.agent = PPOAgent(self.task, c, self.seed, warn=self.warn)
        self.irl = make_irl(self.irl_name, (self.agent.venv.observation_space, self.agent.venv.action_space), c,
                            self.algo, self.task.id, policy=self.agent.policy)
        self.reward_optimizer = adam(self.irl.reward.parameters(), lr=c.reward_lr)
        self.memory = AdversarialMemory(c, self.irl.reward)  # disc_replay, reward_ensemble

    def _iteration(self) -> dict[str, float]:
        c = self.config
        rollout = self.agent.collect()
        # the discriminator learns from this rollout first, then scores it: PPO sees the current
        # reward (reward_first=False: the authors' order, the previous iteration's reward scores it)
        if c.reward_first:
            disc = self._reward_update(rollout)
        # the policy has not moved since it collected: the rollout's log-probs are its own (AIRL's D reads them)
        batch = self.irl.prepare(rollout.transitions(), rollout.flat("log_probs"))
        rewards = self.irl.policy_rewards(batch, clamp=c.reward_clamp)
        if c.log_pi_reward:  # r + log pi(a|s), the behaviour policy's log-prob (the authors' DoorKey runs)
            finish = self.irl.reward.bounded if c.reward_clamp else self.irl.reward.finite
            rewards = finish(rewards + rollout.flat("log_probs"))
        self.agent.compute_advantages(rollout, rewards, c.normalize_reward)
        ppo = self.agent.update([(rollout, True)], self.generator)
        if not c.reward_first:
            disc = self._reward_update(rollout)
        self.memory.after_iteration(self.iterations + 1)
        return iteration_metrics(disc, ppo, rewards, self.agent)

    def _reward_update(self, rollout) -> dict[str, float]:
        c = self.config
        self.irl.start_iteration()
        # the rollout's log-probs are the policy's as it is now unless PPO has just moved it
        disc, _, draw = agent_batches(self.irl, self.memory.replay, rollout.transitions(),
                                      rollout.flat("log_probs") if c.reward_first else None)
        stats = reward_steps(self.irl, self.reward_optimizer, self.expert, disc, c, self.generator,
                             reward_stepper(self), draw=draw)
        if self.memory.replay is not None:
            self.memory.replay.push(rollout.transitions())
        return stats

    @property
    def reward(self):
        return self.irl.reward

    @property
    def policy(self):
        return self.agent.model

    @property
    def agents(self):
        return (self.agent,)

    def _modules(self):
        return {"policy": self.agent.policy, **self.memory.modules()}

    def _optimizers(self):
        return {"policy": self.agent.policy.optimizer, "reward": self.reward_optimizer}

    def export_reward(self):
        return self.memory.export()

    def _load_reward(self, saved) -> None:
        self.memory.load_reward(saved)

    def _extra_state(self):
        return {"irl": self.irl.state(), "return_scaler": self.agent.scaler.state(), **self.memory.state()}

    def _load_extra_state(self, state):
        self.irl.load_state(state.get("irl", {}))
        if "return_scaler" in state:
            self.agent.scaler.load_state(state["return_scaler"])
        self.memory.load_state(state)

    def _extra_tensors(self):
        return self.memory.tensors()

    def _load_extra_tensors(self, tensors):
        self.memory.load_tensors(tensors)


class VAIL(GAIL):
    """Variational adversarial imitation learning: GAIL's discriminator through a bottleneck."""

    algo: ClassVar[str] = "vail"
    irl_name: ClassVar[str] = "vail"


class AIRL(GAIL):
    """Adversarial inverse RL: GAIL's loop on AIRL's discriminator, D's logit log pi(a|s) - f(s, a, s')
    with f = g(s) + gamma (1 - d) h(s') - h(s); its saved reward is served as g(s)."""

    algo: ClassVar[str] = "airl"
    irl_name: ClassVar[str] = "airl"
