"""LearnedReward: the kinds' formulas, save/load round trips, and what loading refuses."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import safetensors.torch
import torch

import pagar_bench  # noqa: F401  (registers PAGAR/*)
from pagar_bench.errors import CorruptFileError, PagarBenchError, SpaceMismatchError, UntrustedFileError
from pagar_bench.reward import (
    LearnedReward,
    SoftQReward,
    StateActionReward,
    StateReward,
    make_reward,
    reward_from_logits,
)

torch.set_num_threads(1)

DOORKEY = "PAGAR/DoorKey-5x5-v0"
PENDULUM = "PAGAR/InvertedPendulum-v0"


@pytest.fixture(scope="module")
def envs():
    made = {DOORKEY: gym.make(DOORKEY), PENDULUM: gym.make(PENDULUM)}
    yield made
    for env in made.values():
        env.close()


def transitions(env: gym.Env, n: int = 16, seed: int = 0):
    """A batch of random-policy transitions (obs, actions, next_obs, terminated)."""
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    batch = {"obs": [], "actions": [], "next_obs": [], "terminated": []}
    for _ in range(n):
        action = env.action_space.sample()
        next_obs, _, terminated, truncated, _ = env.step(action)
        for key, value in zip(batch, (obs, action, next_obs, terminated)):
            batch[key].append(value)
        obs = env.reset()[0] if terminated or truncated else next_obs
    return {k: np.asarray(v) for k, v in batch.items()}


CASES = [
    (DOORKEY, "state-action"),
    (DOORKEY, "state"),
    (DOORKEY, "soft-q"),
    (PENDULUM, "state-action"),
    (PENDULUM, "state"),
]


def built(envs, task, kind, **kwargs) -> tuple[LearnedReward, dict]:
    env = envs[task]
    torch.manual_seed(0)
    reward = make_reward(kind, env.observation_space, env.action_space, algorithm="test", task=task, **kwargs)
    batch = transitions(env)
    if reward.normalize_obs:
        reward.update_obs_stats(batch["obs"])
    return reward, batch


@pytest.mark.parametrize("normalize_obs", [False, True])
@pytest.mark.parametrize("task,kind", CASES)
def test_save_then_load_gives_identical_rewards(envs, tmp_path, task, kind, normalize_obs):
    reward, batch = built(envs, task, kind, normalize_obs=normalize_obs)
    before = reward.reward(**batch)
    reward.save(tmp_path / "reward")
    loaded = LearnedReward.load(tmp_path / "reward", env=envs[task])
    assert type(loaded) is type(reward)
    assert before.dtype == np.float32 and before.shape == (16,)
    np.testing.assert_array_equal(loaded.reward(**batch), before)
    assert np.ptp(before) > 0  # a constant output would make the comparison vacuous
    config = json.loads((tmp_path / "reward" / "config.json").read_text())
    assert (config["kind"], config["task"], config["algorithm"]) == (kind, task, "test")
    assert config["normalize_obs"] is normalize_obs and config["clip"] == 10.0
    assert sorted(p.name for p in (tmp_path / "reward").iterdir()) == ["config.json", "model.safetensors"]


def test_save_replaces_a_previous_save_and_leaves_no_temporary_files(envs, tmp_path):
    first, batch = built(envs, DOORKEY, "state-action")
    first.save(tmp_path / "reward")
    torch.manual_seed(1)
    second = StateActionReward(first.observation_space, first.action_space)
    second.save(tmp_path / "reward")
    np.testing.assert_array_equal(LearnedReward.load(tmp_path / "reward").reward(**batch), second.reward(**batch))
    assert [p.name for p in tmp_path.iterdir()] == ["reward"]


def test_failed_save_keeps_the_previous_reward_intact(envs, tmp_path, monkeypatch):
    first, batch = built(envs, DOORKEY, "state")
    first.save(tmp_path / "reward")

    def half_write(tensors, filename, metadata=None):
        Path(filename).write_bytes(b"\x00" * 10)
        raise OSError("disk full")

    monkeypatch.setattr(safetensors.torch, "save_file", half_write)
    with pytest.raises(OSError, match="disk full"):
        StateReward(first.observation_space, first.action_space).save(tmp_path / "reward")
    np.testing.assert_array_equal(LearnedReward.load(tmp_path / "reward").reward(**batch), first.reward(**batch))
    assert [p.name for p in tmp_path.iterdir()] == ["reward"]


def test_save_refuses_a_directory_holding_other_files(envs, tmp_path):
    reward, _ = built(envs, DOORKEY, "state")
    (tmp_path / "notes.txt").write_text("keep me")
    with pytest.raises(PagarBenchError, match="refusing to overwrite"):
        reward.save(tmp_path)
    assert (tmp_path / "notes.txt").read_text() == "keep me"


class _CreatesMarker:
    """Unpickling this runs ``open(marker, "w")``: what a malicious reward file would do."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_load_refuses_pickled_files_without_unpickling_them(tmp_path):
    marker = tmp_path / "pwned"
    bad = tmp_path / "bad"
    bad.mkdir()
    torch.save({"weights": _CreatesMarker(marker)}, bad / "reward.pt")
    with pytest.raises(UntrustedFileError, match="pickled files are never loaded"):
        LearnedReward.load(bad)
    with pytest.raises(UntrustedFileError, match="pickled files are never loaded"):
        LearnedReward.load(bad / "reward.pt")
    assert not marker.exists()
    torch.load(bad / "reward.pt", weights_only=False)  # the file really was dangerous
    assert marker.exists()


def test_load_never_unpickles_a_pickle_named_model_safetensors(envs, tmp_path):
    reward, _ = built(envs, DOORKEY, "state-action")
    reward.save(tmp_path / "reward")
    marker = tmp_path / "pwned"
    torch.save({"weights": _CreatesMarker(marker)}, tmp_path / "reward" / "model.safetensors")
    with pytest.raises(UntrustedFileError, match="pickle or zip file .* never unpickles: save the reward again"):
        LearnedReward.load(tmp_path / "reward")
    assert not marker.exists()


def test_load_of_a_missing_path_says_it_does_not_exist(tmp_path):
    with pytest.raises(PagarBenchError, match="does not exist"):
        LearnedReward.load(tmp_path / "nowhere")


def _edit_config(directory: Path, edit) -> None:
    path = directory / "config.json"
    config = json.loads(path.read_text())
    edit(config)
    path.write_text(json.dumps(config))


@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda c: c.update(kind="mystery"), "unknown reward kind 'mystery'"),
        (lambda c: c.update(surprise=1), "unknown key"),
        (lambda c: c["architecture"].update(dropout=0.5), "unknown architecture key"),
        (lambda c: c.update(clip="big"), "'clip' has the wrong type"),
        (lambda c: c.update(format="something-else"), "format"),
        (lambda c: c.pop("observation_space"), "missing key"),
        (lambda c: c["architecture"].update(hidden=[32]), "has shape"),
        (lambda c: c["architecture"].update(transform="exp(D)"), "unknown transform"),
        (lambda c: c["observation_space"].update(type="Graph"), "malformed observation_space"),
    ],
    ids=["unknown-kind", "unknown-key", "unknown-arch-key", "wrong-type", "foreign-format", "missing-key",
         "shape-mismatch", "bad-transform", "bad-space"],
)
def test_load_refuses_a_bad_config(envs, tmp_path, edit, message):
    reward, _ = built(envs, DOORKEY, "state-action")
    reward.save(tmp_path / "reward")
    _edit_config(tmp_path / "reward", edit)
    with pytest.raises(CorruptFileError, match=message) as caught:
        LearnedReward.load(tmp_path / "reward")
    assert "\n" not in str(caught.value)


def test_load_refuses_corrupt_json(envs, tmp_path):
    reward, _ = built(envs, DOORKEY, "state")
    reward.save(tmp_path / "reward")
    (tmp_path / "reward" / "config.json").write_text('{"kind": "state", ')
    with pytest.raises(CorruptFileError, match="not valid JSON"):
        LearnedReward.load(tmp_path / "reward")


def test_load_refuses_nan_in_config(envs, tmp_path):
    reward, _ = built(envs, DOORKEY, "state")
    reward.save(tmp_path / "reward")
    path = tmp_path / "reward" / "config.json"
    path.write_text(path.read_text().replace('"clip": 10.0', '"clip": NaN'))
    with pytest.raises(CorruptFileError, match="not valid JSON"):
        LearnedReward.load(tmp_path / "reward")


def test_load_refuses_truncated_safetensors(envs, tmp_path):
    reward, _ = built(envs, PENDULUM, "state-action")
    reward.save(tmp_path / "reward")
    weights = tmp_path / "reward" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    with pytest.raises(CorruptFileError, match="not a readable safetensors file"):
        LearnedReward.load(tmp_path / "reward")


def test_load_refuses_missing_extra_or_nan_tensors(envs, tmp_path):
    reward, _ = built(envs, DOORKEY, "soft-q")
    reward.save(tmp_path / "reward")
    weights = tmp_path / "reward" / "model.safetensors"
    good = safetensors.torch.load_file(weights)

    missing = dict(good)
    missing.pop("q_net.0.bias")
    safetensors.torch.save_file(missing, weights)
    with pytest.raises(CorruptFileError, match="missing q_net.0.bias"):
        LearnedReward.load(tmp_path / "reward")

    safetensors.torch.save_file({**good, "backdoor": torch.zeros(1)}, weights)
    with pytest.raises(CorruptFileError, match="unexpected backdoor"):
        LearnedReward.load(tmp_path / "reward")

    poisoned = dict(good)
    poisoned["q_net.0.bias"] = torch.full_like(good["q_net.0.bias"], float("nan"))
    safetensors.torch.save_file(poisoned, weights)
    with pytest.raises(CorruptFileError, match="NaN or inf"):
        LearnedReward.load(tmp_path / "reward")


def test_load_refuses_a_reward_whose_spaces_do_not_match_the_env(envs, tmp_path):
    reward, _ = built(envs, DOORKEY, "state-action")
    reward.save(tmp_path / "reward")
    with pytest.raises(SpaceMismatchError, match="reward observation space vs env"):
        LearnedReward.load(tmp_path / "reward", env=envs[PENDULUM])
    few_actions = gym.Env()
    few_actions.observation_space = envs[DOORKEY].observation_space
    few_actions.action_space = gym.spaces.Discrete(3)
    with pytest.raises(SpaceMismatchError, match=r"expected Discrete\(7\)"):
        LearnedReward.load(tmp_path / "reward", env=few_actions)


def test_reward_refuses_observations_of_the_wrong_shape(envs):
    reward, batch = built(envs, DOORKEY, "state")
    with pytest.raises(SpaceMismatchError, match="expected \\(batch, 7, 7, 3\\)"):
        reward.reward(batch["obs"][0], batch["actions"][:1])


@pytest.mark.parametrize("transform", ["log(1-D)-log(D)", "-log(D)", "log(1-D)"])
def test_saturated_discriminator_gives_finite_clamped_rewards(envs, transform):
    reward, batch = built(envs, DOORKEY, "state-action", transform=transform, clip=5.0)
    final = reward.trunk[-1]
    for bias in (1e30, -1e30, float("inf"), float("-inf"), float("nan")):
        with torch.no_grad():
            final.bias.fill_(bias)
        out = reward.reward(**batch)
        assert np.isfinite(out).all() and np.abs(out).max() <= 5.0
    logits = torch.tensor([-1e6, -50.0, 0.0, 50.0, 1e6])
    assert torch.isfinite(reward_from_logits(logits, transform)).all()


def test_reward_transforms_follow_the_discriminator_formulas():
    logits = torch.linspace(-4, 4, 9, dtype=torch.float64)
    d = torch.sigmoid(logits)  # D = P(agent)
    torch.testing.assert_close(reward_from_logits(logits, "log(1-D)-log(D)"), torch.log(1 - d) - torch.log(d))
    torch.testing.assert_close(reward_from_logits(logits, "-log(D)"), -torch.log(d))
    torch.testing.assert_close(reward_from_logits(logits, "log(1-D)"), torch.log(1 - d))


def test_state_action_reward_is_the_negated_logit_by_default(envs):
    reward, batch = built(envs, DOORKEY, "state-action")
    logits = reward.logits(torch.as_tensor(batch["obs"]), torch.as_tensor(batch["actions"]))
    np.testing.assert_allclose(reward.reward(**batch), -logits.detach().numpy(), rtol=1e-6)


def test_vail_bottleneck_reward_reads_the_code_mean(envs, tmp_path):
    reward, batch = built(envs, PENDULUM, "state-action", bottleneck=4)
    obs, actions = torch.as_tensor(batch["obs"]), torch.as_tensor(batch["actions"])
    mean, logvar = reward.encode(obs, actions)
    assert mean.shape == logvar.shape == (16, 4)
    expected = -reward.discriminate(mean).detach().numpy()
    np.testing.assert_allclose(reward.reward(**batch), expected, rtol=1e-6)
    reward.save(tmp_path / "vail")
    np.testing.assert_array_equal(LearnedReward.load(tmp_path / "vail").reward(**batch), reward.reward(**batch))


def test_soft_q_reward_is_q_minus_discounted_soft_value_of_next_state(envs):
    reward, batch = built(envs, DOORKEY, "soft-q", gamma=0.9, alpha=0.5)
    obs, next_obs = torch.as_tensor(batch["obs"]), torch.as_tensor(batch["next_obs"])
    q = reward.q_values(obs).detach().numpy()
    q_next = reward.q_values(next_obs).detach().numpy()
    q_sa = q[np.arange(16), batch["actions"]]
    v_next = 0.5 * np.log(np.exp(q_next / 0.5).sum(1))
    terminated = np.zeros(16, dtype=bool)
    terminated[::3] = True
    out = reward.reward(batch["obs"], batch["actions"], batch["next_obs"], terminated)
    np.testing.assert_allclose(out, np.where(terminated, q_sa, q_sa - 0.9 * v_next), rtol=1e-5, atol=1e-6)
    with pytest.raises(PagarBenchError, match="needs next_obs"):
        reward.reward(batch["obs"], batch["actions"])


def test_soft_q_reward_refuses_continuous_actions(envs):
    env = envs[PENDULUM]
    with pytest.raises(PagarBenchError, match="takes Discrete actions"):
        SoftQReward(env.observation_space, env.action_space)


def test_state_reward_ignores_actions_and_can_score_the_next_state(envs):
    reward, batch = built(envs, PENDULUM, "state")
    shuffled = dict(batch, actions=batch["actions"][::-1].copy())
    np.testing.assert_array_equal(reward.reward(**batch), reward.reward(**shuffled))
    on_next = StateReward(reward.observation_space, reward.action_space, use_next_obs=True)
    on_next.load_state_dict(reward.state_dict())
    expected = reward.reward(batch["next_obs"], batch["actions"])
    np.testing.assert_array_equal(on_next.reward(**batch), expected)


def test_update_obs_stats_tracks_mean_and_variance_over_batches(envs):
    env = envs[PENDULUM]
    reward = StateReward(env.observation_space, env.action_space, normalize_obs=True)
    rng = np.random.default_rng(0)
    a, b = rng.normal(3.0, 2.0, (50, 4)), rng.normal(-1.0, 0.5, (30, 4))
    reward.update_obs_stats(a)
    reward.update_obs_stats(b)
    both = np.concatenate([a, b])
    np.testing.assert_allclose(reward.obs_mean.numpy(), both.mean(0), rtol=1e-10)
    np.testing.assert_allclose(reward.obs_var.numpy(), both.var(0), rtol=1e-10)
    normalised = reward.normalise(torch.as_tensor(both, dtype=torch.float32))
    np.testing.assert_allclose(normalised.mean(0).numpy(), 0.0, atol=1e-5)


def test_bad_constructor_arguments_get_clear_errors(envs):
    env = envs[DOORKEY]
    with pytest.raises(PagarBenchError, match="clip must be a positive finite number"):
        StateReward(env.observation_space, env.action_space, clip=float("inf"))
    with pytest.raises(PagarBenchError, match="unknown reward kind 'nope'"):
        make_reward("nope", env.observation_space, env.action_space)
    with pytest.raises(PagarBenchError, match="hidden must be a list"):
        StateReward(env.observation_space, env.action_space, hidden=[64, 0])


def test_load_of_a_newer_format_asks_to_upgrade(envs, tmp_path):
    reward, _ = built(envs, DOORKEY, "state")
    reward.save(tmp_path / "reward")
    _edit_config(tmp_path / "reward", lambda c: c.update(format_version=99))
    with pytest.raises(PagarBenchError, match="upgrade pagar-bench"):
        LearnedReward.load(tmp_path / "reward")


def test_soft_q_rewards_saved_with_a_zero_absorbing_value_still_load(envs, tmp_path):
    """Soft-q rewards saved by commits 8161196..9994696 carry architecture.absorbing_value;
    at 0 they are the same reward, otherwise the reward has changed meaning and is refused."""
    reward, batch = built(envs, DOORKEY, "soft-q")
    reward.save(tmp_path / "r")
    expected = reward.reward(batch["obs"], batch["actions"], batch["next_obs"], batch["terminated"])
    config_path = tmp_path / "r" / "config.json"
    config = json.loads(config_path.read_text())
    config["architecture"]["absorbing_value"] = 0.0
    config_path.write_text(json.dumps(config))
    loaded = LearnedReward.load(tmp_path / "r")
    np.testing.assert_array_equal(loaded.reward(batch["obs"], batch["actions"], batch["next_obs"], batch["terminated"]),
                                  expected)
    config["architecture"]["absorbing_value"] = -200.0
    config_path.write_text(json.dumps(config))
    with pytest.raises(CorruptFileError, match="absorbing_value"):
        LearnedReward.load(tmp_path / "r")


# ------------------------------------------------------------ the reading a fresh agent gets

def test_a_card_without_serve_as_loads_as_trained_and_keeps_its_bytes(envs, tmp_path):
    reward, _ = built(envs, DOORKEY, "state-action")
    reward.save(tmp_path / "r")
    card = json.loads((tmp_path / "r" / "config.json").read_text())
    assert "serve_as" not in card  # the cards of rewards served as trained are as before
    loaded = LearnedReward.load(tmp_path / "r")
    assert loaded.serve_as is None and loaded.reading == "log(1-D)-log(D)" == loaded.transform


def test_serve_as_is_saved_and_applied_by_load_unless_the_trained_reading_is_asked_for(envs, tmp_path):
    reward, batch = built(envs, DOORKEY, "state-action")
    reward.serve_as = "log(1-D)"
    reward.save(tmp_path / "r")
    card = json.loads((tmp_path / "r" / "config.json").read_text())
    assert card["serve_as"] == "log(1-D)" and card["architecture"]["transform"] == "log(1-D)-log(D)"
    obs, actions = torch.as_tensor(batch["obs"]), torch.as_tensor(batch["actions"])
    served = LearnedReward.load(tmp_path / "r")
    assert served.reading == "log(1-D)"
    with torch.no_grad():
        torch.testing.assert_close(served(obs, actions), -torch.nn.functional.softplus(served.logits(obs, actions)))
    trained = LearnedReward.load(tmp_path / "r", as_trained=True)
    assert trained.reading == "log(1-D)-log(D)" and trained.serve_as == "log(1-D)"
    with torch.no_grad():
        torch.testing.assert_close(trained(obs, actions), -trained.logits(obs, actions))
    # a served reward saved again keeps its card: trained under the logit, served as the cost
    served.save(tmp_path / "again")
    assert json.loads((tmp_path / "again" / "config.json").read_text()) == card
    # the wrappers, given the folder, serve the recommended reading
    from pagar_bench.wrappers import LearnedRewardWrapper

    assert LearnedRewardWrapper(gym.make(DOORKEY), tmp_path / "r").learned_reward.reading == "log(1-D)"


@pytest.mark.parametrize(
    "kind,serve_as,message",
    [("state-action", "exp(D)", "is not a reading of kind 'state-action'"),
     ("soft-q", "log(1-D)", "is not a reading of kind 'soft-q'"),
     ("state-action", 3, "'serve_as' has the wrong type")],
    ids=["unknown-reading", "kind-with-one-reading", "wrong-type"])
def test_load_refuses_a_serve_as_the_kind_cannot_be_read_as(envs, tmp_path, kind, serve_as, message):
    reward, _ = built(envs, DOORKEY, kind)
    reward.save(tmp_path / "r")
    _edit_config(tmp_path / "r", lambda c: c.update(serve_as=serve_as))
    with pytest.raises(CorruptFileError, match=message) as caught:
        LearnedReward.load(tmp_path / "r")
    assert "\n" not in str(caught.value)
    with pytest.raises(PagarBenchError, match="serve_as of a"):
        reward.serve_as = "log(1-D)" if kind == "soft-q" else "exp(D)"


def test_a_learner_that_sets_serve_as_saves_it_and_a_fresh_agent_gets_that_reading(tmp_path, tiny_config):
    """The mechanism a learner recommends a reading with (which one each learner recommends
    is its own decision: a MiniGrid discriminator the cost, docs/algorithms/gail.md)."""
    from pagar_bench.algorithms.gail import GAIL
    from pagar_bench.retrain import retrain

    class ServedGAIL(GAIL):
        def _build(self):
            super()._build()
            self.reward.serve_as = "-log(D)"

    learner = ServedGAIL(DOORKEY, demos=2, seed=0, **tiny_config("gail")).learn(128)
    assert learner.reward.reading == "log(1-D)-log(D)"  # it trains as configured
    learner.save(tmp_path / "learner")
    assert json.loads((tmp_path / "learner" / "reward" / "config.json").read_text())["serve_as"] == "-log(D)"
    record = retrain(tmp_path / "learner" / "reward", DOORKEY, algo="a2c", frames=32, eval_episodes=2)
    assert record["reading"] == "-log(D)"
    record = retrain(tmp_path / "learner" / "reward", DOORKEY, algo="a2c", frames=32, eval_episodes=2,
                     as_trained=True)
    assert record["reading"] == "log(1-D)-log(D)"
    assert GAIL(DOORKEY, demos=2, seed=0, **tiny_config("gail")).reward.serve_as == "log(1-D)"  # the default
