"""The remedies for a saved reward that does not train a fresh agent (issue 33): AIRL's objective
and reward (learners ``airl`` and ``pagar-airl``), the discriminator's replay of past rollouts
(``disc_replay``) and the saved reward as the mean of snapshots (``reward_ensemble``)."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from gymnasium import spaces

from pagar_bench import training
from pagar_bench.algorithms import learner_class
from pagar_bench.algorithms.adversarial import AdversarialConfig
from pagar_bench.algorithms.irl import AIRLObjective
from pagar_bench.algorithms.learner import Learner
from pagar_bench.algorithms.pagar import PAGARConfig
from pagar_bench.algorithms.rollout import evaluate_policy
from pagar_bench.errors import CorruptFileError, PagarBenchError
from pagar_bench.records import TRANSFER_PROTOCOL
from pagar_bench.reward import AIRLReward, EnsembleReward, LearnedReward
from pagar_bench.vec_env import make_task_vec_env
from pagar_bench.wrappers import LearnedRewardWrapper, VecLearnedReward
from digests import learner_digest
from test_faults import _killed_at_iteration
from test_reward import transitions
from tiny import tiny

torch.set_num_threads(1)

TASK = "PAGAR/DoorKey-5x5-v0"
BOX = spaces.Box(-1.0, 1.0, (3,), np.float32)
W_G, B_G, W_H, B_H = [1.0, 2.0, 3.0], 0.5, [-1.0, 0.5, 0.25], 0.25


def hand_set_airl(gamma: float = 0.9, shaping: bool = True) -> AIRLReward:
    """g(s) = W_G . s + B_G and h(s) = W_H . s + B_H on 3-dim states (one linear layer each)."""
    reward = AIRLReward(BOX, spaces.Discrete(2), hidden=[], gamma=gamma, shaping=shaping, clip=100.0)
    with torch.no_grad():
        reward.g_net[0].weight.copy_(torch.tensor([W_G]))
        reward.g_net[0].bias.fill_(B_G)
        if shaping:
            reward.h_net[0].weight.copy_(torch.tensor([W_H]))
            reward.h_net[0].bias.fill_(B_H)
    return reward


def box_batch(n: int = 6, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.rand(n, 3, generator=g) * 2 - 1, "actions": torch.randint(2, (n,), generator=g),
            "next_obs": torch.rand(n, 3, generator=g) * 2 - 1,
            "terminated": torch.tensor([i % 3 == 2 for i in range(n)]),
            "log_probs": -torch.rand(n, generator=g) * 2}


def by_hand(batch: dict[str, torch.Tensor], gamma: float) -> torch.Tensor:
    """f = g(s) + gamma (1 - d) h(s') - h(s), with the hand-set g and h."""
    g = batch["obs"] @ torch.tensor(W_G) + B_G
    h = batch["obs"] @ torch.tensor(W_H) + B_H
    h_next = batch["next_obs"] @ torch.tensor(W_H) + B_H
    return g + gamma * (1.0 - batch["terminated"].float()) * h_next - h


# --------------------------------------------------------------------------- AIRL's objective and reward


def test_airls_logit_is_log_pi_minus_g_plus_gamma_h_next_minus_h_and_its_loss_is_gails_bce_on_it():
    reward = hand_set_airl(gamma=0.9)
    objective = AIRLObjective(reward, policy=None)
    agent, expert = box_batch(6, seed=0), box_batch(5, seed=1)
    logit_agent, logit_expert = objective.logits([agent, expert])
    f_agent, f_expert = by_hand(agent, 0.9), by_hand(expert, 0.9)
    # our D is P(agent) = pi / (exp f + pi) = 1 - D_AIRL: the logit is AIRL's own, f - log pi, negated
    torch.testing.assert_close(logit_agent, agent["log_probs"] - f_agent)
    torch.testing.assert_close(logit_expert, expert["log_probs"] - f_expert)
    pi = agent["log_probs"].exp()
    torch.testing.assert_close(torch.sigmoid(logit_agent), pi / (f_agent.exp() + pi))
    loss, stats = objective.loss(expert, agent)
    expected = F.softplus(-(agent["log_probs"] - f_agent)).mean() + F.softplus(expert["log_probs"] - f_expert).mean()
    torch.testing.assert_close(loss, expected)
    assert stats["irl_loss"] == pytest.approx(float(expected))
    # PPO's reward off the logit (the default transform) is AIRL's: f - log pi = log D_AIRL - log(1 - D_AIRL)
    torch.testing.assert_close(objective.policy_rewards(agent), f_agent - agent["log_probs"])
    # the rewards PAGAR's regret reads come from the same pass
    _, _, r_agent, (r_other,) = objective.loss_and_rewards(expert, agent, [expert])
    torch.testing.assert_close(r_agent, f_agent - agent["log_probs"])
    torch.testing.assert_close(r_other, f_expert - expert["log_probs"])


def test_a_terminal_transition_drops_h_of_the_next_state():
    reward = hand_set_airl(gamma=0.9)
    batch = box_batch(2)
    moved = {**batch, "next_obs": batch["next_obs"] + 0.5}
    for done in (True, False):
        term = torch.tensor([done, done])
        f = reward.shaped(batch["obs"], batch["next_obs"], term)
        f_moved = reward.shaped(moved["obs"], moved["next_obs"], term)
        if done:  # f = g(s) - h(s): s' does not enter
            torch.testing.assert_close(f, f_moved)
            torch.testing.assert_close(f, batch["obs"] @ torch.tensor(W_G) + B_G - (batch["obs"] @ torch.tensor(W_H) + B_H))
        else:  # gamma h(s') moves by gamma * W_H . 0.5
            torch.testing.assert_close(f_moved - f, torch.full((2,), 0.9 * 0.5 * sum(W_H)))
    # without shaping f is g(s)
    plain = hand_set_airl(shaping=False)
    torch.testing.assert_close(plain.shaped(batch["obs"], batch["next_obs"], batch["terminated"]),
                               batch["obs"] @ torch.tensor(W_G) + B_G)
    assert plain.h_net is None and all(not k.startswith("h_net") for k in plain.state_dict())


def test_the_exported_reward_is_g_alone_whatever_the_action_next_state_or_termination(tmp_path):
    reward = hand_set_airl()
    reward.serve_as = "g"
    assert reward.reading == "f"  # as trained: the f inside D
    reward.save(tmp_path / "airl")
    card = json.loads((tmp_path / "airl" / "config.json").read_text())
    assert card["kind"] == "airl" and card["serve_as"] == "g" and card["architecture"]["shaping"] is True
    served = LearnedReward.load(tmp_path / "airl")
    assert isinstance(served, AIRLReward) and served.reading == "g"
    batch = {k: v.numpy() for k, v in box_batch(6).items() if k != "log_probs"}
    g = batch["obs"] @ np.array(W_G, np.float32) + B_G
    np.testing.assert_allclose(served.reward(**batch), g, rtol=1e-6)
    other = {"obs": batch["obs"], "actions": 1 - batch["actions"], "next_obs": -batch["next_obs"],
             "terminated": ~batch["terminated"]}
    np.testing.assert_array_equal(served.reward(**other), served.reward(**batch))
    np.testing.assert_array_equal(served.reward(batch["obs"], batch["actions"]), served.reward(**batch))  # no s'
    trained = LearnedReward.load(tmp_path / "airl", as_trained=True)
    assert trained.reading == "f"
    np.testing.assert_allclose(trained.reward(**batch), by_hand({k: torch.as_tensor(v) for k, v in batch.items()},
                                                                0.9).numpy(), rtol=1e-5)
    with pytest.raises(PagarBenchError, match="needs next_obs"):
        trained.reward(batch["obs"], batch["actions"])
    with pytest.raises(PagarBenchError, match="one of g, f"):
        trained.read_as("log(1-D)")


def _rewards_ppo_sees(learner, monkeypatch) -> list:
    """(agent, rollout, rewards) of every ``compute_advantages`` call: what PPO is paid, seen
    before the policies' updates."""
    seen = []
    for agent in learner.agents:
        original = agent.compute_advantages

        def capture(rollout, rewards, normalize, agent=agent, original=original):
            seen.append((agent, rollout, rewards.clone(), expected_now(learner, agent, rollout)))
            return original(rollout, rewards, normalize)

        monkeypatch.setattr(agent, "compute_advantages", capture)
    return seen


@torch.no_grad()
def expected_now(learner, agent, rollout) -> torch.Tensor:
    """AIRL's policy reward by hand: f - log pi of the agent's own policy, clamped (for PAGAR's
    protagonist through the "corrected" reward: (f - log pi_A) clamped, + log pi_A - log pi_P)."""
    reward, b = learner.irl.reward, rollout.transitions()
    f = reward.shaped(b["obs"], b["next_obs"], b["terminated"])
    log_pi = evaluate_policy(learner.irl.policy, b["obs"], b["actions"])[1]  # the agent's (pagar: pi_A)
    r = (f - log_pi).clamp(-reward.clip, reward.clip)
    if agent is learner.agents[0] and len(learner.agents) == 2:
        own = evaluate_policy(agent.policy, b["obs"], b["actions"])[1]
        r = (r + log_pi - own).clamp(-reward.clip, reward.clip)
    return r


@pytest.mark.parametrize("algo", ["airl", "pagar-airl"])
def test_airl_learners_pay_ppo_f_minus_its_own_log_pi(algo, monkeypatch):
    learner = learner_class(algo)(TASK, demos=2, seed=0, **tiny(algo, normalize_reward=False))
    assert learner.irl.policy is learner.agents[-1].policy  # the agent's; PAGAR's antagonist's
    seen = _rewards_ppo_sees(learner, monkeypatch)
    learner.learn(256 if algo == "airl" else 512)
    assert len(seen) == 4 * len(learner.agents)  # 4 iterations
    for _, _, rewards, expected in seen:
        torch.testing.assert_close(rewards, expected, rtol=1e-5, atol=1e-5)


def _airl_run(algo: str, folder, **overrides) -> dict:
    run = training.RunConfig(algo=algo, task=TASK, demos=2, frames=256, seed=3, eval_every=128, eval_episodes=2,
                             final_eval_episodes=2, overrides=tiny(algo, **overrides))
    return training.train(run, folder, tensorboard=False)


def _batch(n: int = 24) -> dict[str, np.ndarray]:
    env = gym.make(TASK)
    try:
        return transitions(env, n)
    finally:
        env.close()


@pytest.mark.parametrize("algo", ["airl", "pagar-airl"])
def test_airl_learners_train_save_reload_bit_exact_and_serve_g_to_sb3_ppo(algo, tmp_path):
    record = _airl_run(algo, tmp_path / "run")
    learner = record.pop("_learner")
    assert record["iterations"] == (4 if algo == "airl" else 2) and record["algo"] == algo
    assert all(math.isfinite(v) for v in learner.metrics.values())
    back = Learner.load(tmp_path / "run" / "learner", demos=learner.demos)
    assert type(back) is type(learner) and learner_digest(back) == learner_digest(learner)
    saved = LearnedReward.load(tmp_path / "run" / "reward")
    assert saved.kind == "airl" and saved.reading == "g" and saved.algorithm == algo
    batch = _batch()
    learner.reward.read_as("g")
    np.testing.assert_array_equal(saved.reward(**batch), learner.reward.reward(**batch))
    np.testing.assert_array_equal(LearnedReward.load(tmp_path / "run" / "learner" / "reward").reward(**batch),
                                  saved.reward(**batch))
    # through the wrapper, given the folder: the card's reading, g(s) of the state left
    from pagar_bench.retrain import make_sb3_model
    from pagar_bench.tasks import spec

    venv = VecLearnedReward(make_task_vec_env([lambda: gym.make(TASK)] * 2), tmp_path / "run" / "reward")
    assert venv.learned_reward.reading == "g"
    obs = venv.reset()
    _, rewards, _, _ = venv.step(np.array([2, 1]))
    np.testing.assert_allclose(rewards, saved.reward(obs, np.array([0, 0])), rtol=1e-6)
    model = make_sb3_model("ppo", venv, spec(TASK), seed=0, n_steps=32, batch_size=32, n_epochs=1)
    model.learn(64)
    assert model.num_timesteps == 64
    env = LearnedRewardWrapper(gym.make(TASK), tmp_path / "run" / "reward")
    o, _ = env.reset(seed=5)
    _, r, _, _, info = env.step(2)
    assert r == pytest.approx(float(saved.reward(o[None], np.array([2]))[0])) and "original_reward" in info


# --------------------------------------------------------------------------- disc_replay


def _row_keys(batch: dict[str, torch.Tensor]) -> list[bytes]:
    return [b"".join(batch[k][i].numpy().tobytes() for k in ("obs", "actions", "next_obs", "terminated"))
            for i in range(batch["obs"].shape[0])]


@pytest.mark.parametrize("algo", ["gail", "pagar-gail", "airl"])
def test_disc_replays_agent_batch_holds_samples_of_an_older_rollout(algo, monkeypatch):
    learner = learner_class(algo)(TASK, demos=2, seed=0, **tiny(algo, disc_replay=1))
    source = learner.agents[-1]  # the discriminator's agent: PAGAR's antagonist
    rollouts, batches = [], []
    collect, loss_and_rewards = source.collect, learner.irl.loss_and_rewards
    monkeypatch.setattr(source, "collect", lambda: rollouts.append(collect()) or rollouts[-1])
    # GAIL's loss is loss_and_rewards without the rewards: every step passes here
    monkeypatch.setattr(learner.irl, "loss_and_rewards",
                        lambda e, a, *x, **k: batches.append(a) or loss_and_rewards(e, a, *x, **k))
    per_iteration = 128 if algo.startswith("pagar") else 64
    learner.learn(3 * per_iteration)
    first, second, third = (set(_row_keys(r.transitions())) for r in rollouts)
    assert len(batches) == 3  # one reward step an iteration
    assert _row_keys(batches[0]) == _row_keys(rollouts[0].transitions())  # nothing kept yet: the rollout itself
    for batch, now, before in ((batches[1], second, first), (batches[2], third, second)):
        rows = _row_keys(batch)
        assert len(rows) == 64  # as many as one rollout holds
        assert set(rows) <= now | before
        assert set(rows) & (before - now), "no sample of the older rollout in the agent batch"
    assert not set(_row_keys(batches[2])) & (first - second - third)  # disc_replay=1: the oldest is gone
    assert len(learner.memory.replay.batches) == 1


# --------------------------------------------------------------------------- reward_ensemble


@pytest.mark.parametrize("algo, every", [("gail", 1), ("pagar-vail", 2), ("airl", 1)])
def test_the_saved_ensemble_is_the_mean_of_its_snapshots_and_round_trips(algo, every, tmp_path):
    learner = learner_class(algo)(TASK, demos=2, seed=0, **tiny(algo, reward_ensemble=3, reward_ensemble_every=every))
    taken = []

    def snapshot(lrn):
        if lrn.iterations % every == 0:
            taken.append(copy.deepcopy(lrn.irl.reward))

    per_iteration = 128 if algo.startswith("pagar") else 64
    learner.learn(8 * per_iteration, on_iteration=snapshot)
    assert len(taken) == 8 // every
    ensemble = learner.export_reward()
    assert isinstance(ensemble, EnsembleReward) and len(ensemble.members) == 3
    assert learner.reward is learner.irl.reward  # the one that trains; the saved one is the ensemble
    batch = _batch()
    last = [m.reward(**batch) for m in taken[-3:]]
    np.testing.assert_allclose(ensemble.reward(**batch), np.mean(last, axis=0), rtol=1e-5, atol=1e-6)
    assert not np.allclose(last[0], last[-1])  # the snapshots differ: the mean is not one of them
    ensemble.save(tmp_path / "ens")
    card = json.loads((tmp_path / "ens" / "config.json").read_text())
    assert card["kind"] == "ensemble" and card["architecture"]["members"] == 3
    assert card["architecture"]["base_kind"] == learner.irl.reward.kind and card["algorithm"] == learner.algo
    back = LearnedReward.load(tmp_path / "ens")
    assert isinstance(back, EnsembleReward)
    # the base kind's reading recommended: AIRL's g, a MiniGrid discriminator's cost log(1-D)
    assert card["serve_as"] == ("g" if algo == "airl" else "log(1-D)") and back.reading == card["serve_as"]
    ensemble.read_as(card["serve_as"])
    np.testing.assert_array_equal(back.reward(**batch), ensemble.reward(**batch))
    # the wrappers serve it unchanged
    env = LearnedRewardWrapper(gym.make(TASK), tmp_path / "ens")
    o, _ = env.reset(seed=1)
    o2, r, term, _, _ = env.step(2)
    assert r == pytest.approx(float(back.reward(o[None], np.array([2]), o2[None], np.array([term]))[0]))
    vec = VecLearnedReward(make_task_vec_env([lambda: gym.make(TASK)] * 2), tmp_path / "ens")
    vec.reset()
    assert vec.step(np.array([0, 1]))[1].shape == (2,)


@pytest.mark.parametrize("algo", ["gail", "pagar-gail"])
def test_a_learner_with_replay_and_ensemble_saves_its_memory_and_resumes_exactly(algo, tmp_path, monkeypatch):
    settings = tiny(algo, disc_replay=2, reward_ensemble=2)
    per_iteration = 128 if algo.startswith("pagar") else 64
    learner = learner_class(algo)(TASK, demos=2, seed=4, **settings)
    learner.learn(3 * per_iteration)
    learner.save(tmp_path / "ckpt", training_state=True)
    back = Learner.load(tmp_path / "ckpt", demos=learner.demos)
    assert back._extra_state() == learner._extra_state() and back._extra_state()["reward_snapshots"] == 2
    assert len(back.memory.replay.batches) == 2 and set(back._extra_tensors()) == set(learner._extra_tensors())
    assert all(torch.equal(v, learner._extra_tensors()[k]) for k, v in back._extra_tensors().items())
    assert learner_digest(back) == learner_digest(learner)  # the trained reward among them (irl_reward)
    batch = _batch()
    np.testing.assert_array_equal(back.export_reward().reward(**batch), learner.export_reward().reward(**batch))
    # a run killed in its first iteration resumes from its frame-0 checkpoint (the ensemble then
    # the reward itself, no snapshot taken) to the weights and saved reward of an uninterrupted one
    run = training.RunConfig(algo=algo, task=TASK, demos=2, frames=4 * per_iteration, seed=4,
                             eval_every=2 * per_iteration, eval_episodes=2, final_eval_episodes=2, overrides=settings)
    reference = training.train(run, tmp_path / "reference", tensorboard=False)
    with monkeypatch.context() as m:
        _killed_at_iteration(m, algo, 1)
        with pytest.raises(KeyboardInterrupt):
            training.train(run, tmp_path / "killed", tensorboard=False)
    resumed = training.resume(tmp_path / "killed", tensorboard=False)
    assert learner_digest(resumed["_learner"]) == learner_digest(reference["_learner"])
    np.testing.assert_array_equal(LearnedReward.load(tmp_path / "killed" / "reward").reward(**batch),
                                  LearnedReward.load(tmp_path / "reference" / "reward").reward(**batch))


# --------------------------------------------------------------------------- the cards


def _saved_ensemble(tmp_path):
    env = gym.make(TASK)
    reward = AIRLReward(env.observation_space, env.action_space, algorithm="airl", task=TASK, serve_as="g")
    env.close()
    EnsembleReward.of_states(reward, [reward.state_dict()] * 2).save(tmp_path / "ens")
    return tmp_path / "ens", json.loads((tmp_path / "ens" / "config.json").read_text())


@pytest.mark.parametrize("edit, message", [
    (lambda c: c["architecture"].update(base_kind="ensemble"), "base_kind 'ensemble' is none of"),
    (lambda c: c["architecture"].update(base_kind="nope"), "base_kind 'nope' is none of"),
    (lambda c: c["architecture"].update(members=0), "1 to 32 members"),
    (lambda c: c["architecture"].update(members=33), "1 to 32 members"),
    (lambda c: c["architecture"].update(members="2"), "1 to 32 members"),
    (lambda c: c["architecture"].pop("members"), "lacks 'members'"),
    (lambda c: c["architecture"].update(base_architecture=[1]), "base_architecture must be a JSON object"),
    (lambda c: c["architecture"]["base_architecture"].update(bottleneck=4), "unknown architecture key"),
    (lambda c: c["architecture"]["base_architecture"].update(hidden=[64] * 9), "beyond 8 layers"),
    (lambda c: c["architecture"].update(extra=1), "unknown architecture key"),
    (lambda c: c.update(serve_as="log(1-D)"), "not a reading of kind 'ensemble' \\(one of g, f\\)"),
    (lambda c: c["architecture"].update(members=3), "missing members.2"),
])
def test_a_bad_ensemble_card_is_refused_before_any_network_is_built(tmp_path, edit, message):
    folder, card = _saved_ensemble(tmp_path)
    edit(card)
    (folder / "config.json").write_text(json.dumps(card))
    with pytest.raises(CorruptFileError, match=message):
        LearnedReward.load(folder)


def test_a_bad_airl_card_is_refused(tmp_path):
    reward = hand_set_airl()
    reward.save(tmp_path / "a")
    card = json.loads((tmp_path / "a" / "config.json").read_text())
    for edit, message in (({"serve_as": "-log(D)"}, "not a reading of kind 'airl' \\(one of g, f\\)"),
                          ({"architecture": {**card["architecture"], "transform": "-log(D)"}}, "unknown architecture"),
                          ({"architecture": {**card["architecture"], "shaping": "yes"}}, "shaping must be true or false"),
                          ({"architecture": {**card["architecture"], "shaping": False}}, "unexpected h_net")):
        (tmp_path / "a" / "config.json").write_text(json.dumps({**card, **edit}))
        with pytest.raises(CorruptFileError, match=message):
            LearnedReward.load(tmp_path / "a")


# --------------------------------------------------------------------------- settings


@pytest.mark.parametrize("algo, overrides, message", [
    ("gail", {"disc_replay": -1}, "disc_replay must be an integer in \\[0, 256\\]"),
    ("gail", {"disc_replay": 257}, "disc_replay must be an integer in \\[0, 256\\]"),
    ("vail", {"reward_ensemble": 0}, "reward_ensemble must be an integer in \\[1, 32\\]"),
    ("pagar-gail", {"reward_ensemble": 33}, "reward_ensemble must be an integer in \\[1, 32\\]"),
    ("airl", {"reward_ensemble_every": 0}, "reward_ensemble_every must be an integer in \\[1, 1000000\\]"),
    ("airl", {"airl_shaping": 1}, "airl_shaping must be true or false"),
    ("pagar-firl", {"disc_replay": 2}, "disc_replay replays past agent samples to a discriminator"),
    ("airl", {"grad_penalty": 1.0}, "grad_penalty is GAIL's"),
    ("pagar-airl", {"disc_action_encoding": "index"}, "AIRL's g and h read no action"),
])
def test_bad_settings_are_refused_with_a_clear_message(algo, overrides, message):
    with pytest.raises(PagarBenchError, match=message):
        learner_class(algo)(TASK, demos=1, seed=0, **tiny(algo, **overrides))


def test_the_defaults_leave_every_learner_as_it_was():
    from pagar_bench.algorithms.adversarial import serving_reading

    for config in (AdversarialConfig(), PAGARConfig()):
        assert (config.disc_replay, config.reward_ensemble, config.reward_ensemble_every, config.airl_shaping) == \
            (0, 1, 1, True)
        added = type(config).ADDED_FIELDS  # records made before these settings existed match their cells
        assert {k: added[k] for k in ("disc_replay", "reward_ensemble", "reward_ensemble_every", "airl_shaping")} == \
            {"disc_replay": 0, "reward_ensemble": 1, "reward_ensemble_every": 1, "airl_shaping": True}
    for algo in ("gail", "vail", "pagar-gail", "pagar-vail", "pagar-firl"):
        learner = learner_class(algo)(TASK, demos=1, seed=0, **tiny(algo))
        assert learner.memory.replay is None and learner.memory.snapshots is None
        assert learner.export_reward() is learner.reward and "irl_reward" not in learner._modules()
        assert "reward_snapshots" not in learner._extra_state() and learner._extra_tensors() == {}
        served = serving_reading(TASK, learner.config.transform) if learner.reward.kind == "state-action" else None
        assert learner.reward.serve_as == served  # a discriminator on MiniGrid: the cost; f-IRL's r(s): none
        batch = learner.agents[0].collect().transitions()
        assert learner.irl.prepare(batch) is batch


# --------------------------------------------------------------------------- benchmarks/transfer_remedies.py


@pytest.mark.slow
def test_the_remedies_benchmark_measures_every_reading_keeps_each_run_and_tabulates_them(tmp_path, monkeypatch):
    from script_modules import load_script

    bench = load_script("benchmarks/transfer_remedies.py")
    folder = bench.run_folder(tmp_path, "gail_ens2", TASK, 2, 100)
    job = {"folder": str(folder), "name": "gail_ens2", "algo": "gail", "task": TASK, "demos": 2, "seed": 100,
           "frames": 256, "overrides": tiny("gail", reward_ensemble=2), "eval_episodes": 2, "final_eval_episodes": 2,
           "transfer_frames": 64, "episodes": 2}
    row = bench.one(job)
    # the card recommends the cost on MiniGrid: that first, then the discriminator's other two readings
    assert row["default_reading"] == "log(1-D)"
    assert list(row["transfer"]) == ["log(1-D)", "log(1-D)-log(D)", "-log(D)"]
    assert all(0.0 <= v <= 1.0 for v in row["transfer"].values())
    assert len(set(row["transfer_frames"].values())) == 1 and min(row["transfer_frames"].values()) >= 64  # SB3 rounds up
    assert row["frames"] == 256 and row["protagonist_frames"] == 256 and 0.0 <= row["success"] <= 1.0
    entries = {r: json.loads((folder / f"transfer-v2_{bench.reading_slug(r)}.json").read_text()) for r in row["transfer"]}
    assert {e["reading"] for e in entries.values()} == set(row["transfer"])  # each measured in its own reading
    assert {e["budget"] for e in entries.values()} == {64}
    assert {e["protocol"] for e in entries.values()} == {row["transfer_protocol"]} == {TRANSFER_PROTOCOL}
    assert LearnedReward.load(folder / "reward").kind == "ensemble"
    # done is done: the row is read back, nothing trains or measures again
    monkeypatch.setattr(training, "train", lambda *a, **k: pytest.fail("trained again"))
    assert bench.one(job) == row
    # a row of the first protocol: its run stands (resumed: done), its readings are measured anew
    from pagar_bench import transfer as transfer_module

    old = {k: v for k, v in row.items() if k != "transfer_protocol"}
    (folder / "row.json").write_text(json.dumps(old))
    for r in row["transfer"]:  # protocol 1's files keep their names and are not read as protocol 2's
        (folder / f"transfer_{bench.reading_slug(r)}.json").write_text(json.dumps({"success_rate": 0.5}))
    measured = []
    monkeypatch.setattr(training, "train", lambda run, out, **k: json.loads((Path(out) / "run.json").read_text()))
    monkeypatch.setattr(transfer_module, "measure", lambda *a, **k: measured.append(k["reading"]) or entries[
        k["reading"] or row["default_reading"]])
    for r in row["transfer"]:
        (folder / f"transfer-v2_{bench.reading_slug(r)}.json").unlink()
    again = bench.one(job)
    assert again["transfer_protocol"] == TRANSFER_PROTOCOL and again["transfer"] == row["transfer"]
    assert len(measured) == len(row["transfer"])
    (table,) = bench.summary(tmp_path)
    assert table["name"] == "gail_ens2" and table["seeds"] == [100] and table["transfer"] == row["transfer"]
    assert bench.main(["--summary", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "summary.json").read_text())["rows"] == [table]
