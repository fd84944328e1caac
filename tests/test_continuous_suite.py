"""The continuous-control suite: locomotion tasks, PointMaze-Medium, AntMaze, FetchPush,
their predicates, scripted experts, and the trained-expert pipeline (train, resume, export, load)."""

from __future__ import annotations

import dataclasses
import json
import pickle
import shutil

import gymnasium as gym
import numpy as np
import pytest
from script_modules import load_script

import pagar_bench  # noqa: F401  (registers PAGAR/*)
from pagar_bench.errors import PagarBenchError
from pagar_bench.experts import expert_available, make_expert
from pagar_bench.experts.continuous import FetchPushController, PointMazeWaypoints
from pagar_bench.experts.locomotion import ExpertNotTrainedError, HopperExpert, MLPActor
from pagar_bench.tasks import EpisodeOutcome, all_specs, eval_seeds, spec
from pagar_bench.tasks.continuous import (
    LOCOMOTION_FRACTION,
    LOCOMOTION_REFERENCES,
    LOCOMOTION_THRESHOLDS,
    ReturnAtLeast,
)

trainer = load_script("scripts/train_locomotion.py")  # the maintainer's tool, not a module of the package
LocomotionTrainConfig, export, snapshots, train = trainer.LocomotionTrainConfig, trainer.export, trainer.snapshots, \
    trainer.train

LOCOMOTION = ["Hopper", "Walker2d", "HalfCheetah", "Ant", "Swimmer"]
NEW = [f"PAGAR/{n}-v0" for n in LOCOMOTION + ["PointMaze-Medium", "AntMaze-UMaze", "FetchPush"]]
TINY = {"learning_starts": 50, "buffer_size": 2_000, "batch_size": 32, "policy_kwargs": {"net_arch": [16, 16]}}


def _outcome(episode_return: float, terminated: bool = False, info: dict | None = None) -> EpisodeOutcome:
    return EpisodeOutcome(env=None, info=info or {}, episode_return=episode_return, length=1000,
                          terminated=terminated, truncated=not terminated)


def test_issue_7_tasks_are_registered_on_the_current_envs():
    ids = [t.id for t in all_specs()]
    for task_id in NEW:
        assert task_id in ids
    assert spec("PAGAR/Hopper-v0").make_base().spec.id == "Hopper-v5"
    assert spec("PAGAR/FetchPush-v0").make_base().goal_env.spec.id == "FetchPush-v4"
    assert gym.make("PAGAR/Ant-v0").observation_space.shape == (105,)
    assert gym.make("PAGAR/FetchPush-v0").observation_space.shape == (31,)  # 3 + 3 + 25, flattened


@pytest.mark.parametrize("name", LOCOMOTION)
def test_locomotion_threshold_follows_the_stated_rule(name):
    random_return, reference = LOCOMOTION_REFERENCES[name]
    threshold = LOCOMOTION_THRESHOLDS[name]
    assert threshold == round(random_return + LOCOMOTION_FRACTION * (reference - random_return))
    task = spec(f"PAGAR/{name}-v0")
    assert task.success.threshold == threshold
    assert f"{threshold:g}" in task.success_doc and "random" in task.success_doc


def test_locomotion_thresholds_have_the_expected_values():
    assert LOCOMOTION_THRESHOLDS == {"Hopper": 2404.0, "Walker2d": 3200.0, "HalfCheetah": 3943.0,
                                     "Ant": 2788.0, "Swimmer": 273.0}


def test_return_predicate_on_hand_made_outcomes():
    hopper = spec("PAGAR/Hopper-v0").success
    assert hopper(_outcome(2404.0)) and hopper(_outcome(3500.0))
    assert not hopper(_outcome(2403.9)) and not hopper(_outcome(-10.0))
    # a fall ends the episode early; a high enough return before it still counts
    assert hopper(_outcome(2500.0, terminated=True))
    assert repr(ReturnAtLeast(273)) == "ReturnAtLeast(273)"


def _real_outcome(env, info, episode_return, length, terminated, truncated) -> EpisodeOutcome:
    return EpisodeOutcome(env=env.unwrapped, info=info, episode_return=episode_return, length=length,
                          terminated=terminated, truncated=truncated)


@pytest.mark.parametrize("task_id", ["PAGAR/PointMaze-Medium-v0", "PAGAR/AntMaze-UMaze-v0", "PAGAR/FetchPush-v0"])
def test_goal_task_predicate_follows_the_envs_own_goal_test_on_a_real_step(task_id):
    """Each task's own predicate, given the base env's real info: a few idle steps reach no goal,
    and the predicate reads the env's flag (PointMaze/AntMaze say ``success``, Fetch ``is_success``)."""
    task = spec(task_id)
    env = task.make_base()
    env.reset(seed=eval_seeds(1)[0])
    for step in range(1, 4):
        _, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert "success" in info or "is_success" in info
    assert not task.success(_real_outcome(env, info, reward, step, terminated, truncated))
    flag = "success" if "success" in info else "is_success"
    assert task.success(_real_outcome(env, {**info, flag: True}, reward, step, True, False))
    env.close()


def test_locomotion_random_returns_match_the_reference_file():
    from pagar_bench.tasks.references import _table

    table = _table()
    for name in LOCOMOTION:
        entry = table.get(f"PAGAR/{name}-v0")
        assert entry is not None, f"tasks/reference_returns.json (package data) has no PAGAR/{name}-v0 row"
        assert entry["random"] == pytest.approx(LOCOMOTION_REFERENCES[name][0], abs=0.01)


def _run(env, expert, seed):
    """One episode through the shared rollout loop, every action checked against the box."""
    from pagar_bench.acceptance import play_episode

    def act(obs):
        action = expert(obs)
        assert env.action_space.contains(action)
        return action

    _, length, info = play_episode(env, act, seed)
    return info, length


@pytest.mark.parametrize("task_id, cls", [("PAGAR/PointMaze-Medium-v0", PointMazeWaypoints),
                                          ("PAGAR/FetchPush-v0", FetchPushController)])
def test_scripted_expert_succeeds_on_held_out_seeds(task_id, cls):
    env = gym.make(task_id)
    expert = make_expert(task_id, env)
    assert isinstance(expert, cls)
    for seed in eval_seeds(8, start=500):
        info, length = _run(env, expert, seed)
        assert info["is_success"], f"{task_id} seed {seed} failed after {length} steps"
    env.close()


def test_fetchpush_pushes_from_the_far_side_of_the_goal():
    env = gym.make("PAGAR/FetchPush-v0")
    expert = FetchPushController(env)
    env.reset(seed=eval_seeds(1)[0])
    gripper, block, goal = expert._positions()
    for _ in range(50):
        phase, target = expert.phase_and_target()
        if phase == "push":
            break
        env.step(expert(None))
    assert phase == "push"
    gripper, block, goal = expert._positions()
    to_goal = (goal - block)[:2] / np.linalg.norm((goal - block)[:2])
    assert float((gripper - block)[:2] @ to_goal) < -0.025  # behind the block, seen from the goal
    assert float((target - gripper)[:2] @ to_goal) > 0  # and moving towards the goal


def test_antmaze_expert_waits_for_the_ant_expert_and_says_so(tmp_path, monkeypatch):
    import pagar_bench.experts.locomotion as locomotion

    monkeypatch.setattr(locomotion, "WEIGHTS_DIR", tmp_path)  # no Ant expert shipped
    task = spec("PAGAR/AntMaze-UMaze-v0")
    assert task.expert == "antmaze-waypoints" and "else PAGAR/Ant-v0's expert" in task.description
    assert not expert_available(task)
    with pytest.raises(ExpertNotTrainedError, match="AntMaze's expert steers the Ant expert, and PAGAR/Ant-v0 has no "
                                                    "trained expert yet.*scripts/train_locomotion.py train "
                                                    "--task PAGAR/Ant-v0"):
        make_expert(task, gym.make(task.id))


def test_untrained_locomotion_expert_names_the_command_that_trains_it(tmp_path):
    env = gym.make("PAGAR/Hopper-v0")
    with pytest.raises(ExpertNotTrainedError, match="scripts/train_locomotion.py train --task PAGAR/Hopper-v0"):
        HopperExpert(env, weights_dir=tmp_path)


def test_train_resumes_from_its_checkpoint_and_exports_the_same_actions(tmp_path, capsys, monkeypatch):
    from sb3_contrib import TQC

    import pagar_bench.tasks as tasks

    seeds_used = []
    real_train_seed = tasks.train_seed
    monkeypatch.setattr(tasks, "train_seed", lambda run, index=0: seeds_used.append(index) or real_train_seed(run, index))

    out = tmp_path / "run"
    # the short name: normalised to the full id, so resuming with the full id is the same run
    config = LocomotionTrainConfig(task="Hopper", steps=120, checkpoint_every=60, log_every=60,
                                   eval_episodes=1, final_eval_episodes=1, algo_kwargs=TINY)
    first = train(config, out)
    assert first["frames"] == 120 and [e["step"] for e in first["evals"]] == [60, 120]
    assert first["task"] == "PAGAR/Hopper-v0"
    assert 0 in seeds_used and 1 not in seeds_used
    capsys.readouterr()

    # the monitor file has SB3's header and, at the checkpoint, exactly the checkpoint's episodes
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    monitor = out / "train.monitor.csv"
    header, rows = _read_monitor(monitor)
    assert state["monitor"] == {"bytes": monitor.stat().st_size, "t_start": header["t_start"]}
    assert state["resumes"] == 0 and rows and sum(int(r["l"]) for r in rows) <= 120
    # killed after the checkpoint: an episode of the lost stretch is in the file, and a
    # swap killed between its renames left an older checkpoint as .old
    with open(monitor, "a") as f:
        f.write("99.0,7,1234.5\n")
    shutil.copytree(out / "checkpoint", out / ".checkpoint.1234abcd.old")
    (out / ".checkpoint.5678abcd.tmp").mkdir()  # and a save killed mid-write its half

    # the same command again, longer (a fresh config, as from the CLI): picks up at step 120
    # with its replay buffer
    config = LocomotionTrainConfig(task="PAGAR/Hopper-v0", steps=180, checkpoint_every=60, log_every=60,
                                   eval_episodes=1, final_eval_episodes=1, algo_kwargs=json.loads(json.dumps(TINY)))
    second = train(config, out)
    assert TINY["policy_kwargs"] == {"net_arch": [16, 16]}  # SB3 did not write into our config
    log = capsys.readouterr().out
    assert "resumed PAGAR/Hopper-v0 from checkpoint at step 120 (replay buffer 120 transitions, resume 1)" in log
    assert seeds_used.count(1) == 1  # the first resume's seeds: index 1, not the fresh run's 0
    header_after, rows_after = _read_monitor(monitor)
    assert header_after == header and rows_after[:len(rows)] == rows  # the lost episode is gone
    assert all(r["t"] != "1234.5" for r in rows_after) and len(rows_after) > len(rows)
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["resumes"] == 1 and state["monitor"]["bytes"] == monitor.stat().st_size
    assert not list(out.glob(".checkpoint.*"))  # stale ones removed after a good save
    assert second["frames"] == 180 and [e["step"] for e in second["evals"]] == [60, 120, 180]
    assert json.loads((out / "result.json").read_text())["frames"] == 180
    model = TQC.load(out / "checkpoint" / "model.zip", device="cpu")
    assert model.num_timesteps == 180

    with pytest.raises(PagarBenchError, match="resume it with the same --task/--seed"):
        train(LocomotionTrainConfig(task="PAGAR/Hopper-v0", seed=1, algo_kwargs=TINY), out)

    weights = tmp_path / "weights"
    installed = export(out, install=True, weights_dir=weights)
    assert installed == weights / "hopper.safetensors"
    card = json.loads((weights / "hopper.json").read_text())
    assert card["training"]["frames"] == 180 and card["training"]["seed"] == 0
    assert card["training"]["finished"] and card["training"]["final_return"] == second["final_return"]
    assert card["training"]["return"] == {"mean": second["final_return"], "episodes": 1,
                                          "seeds": "training range, train_seed(seed, 99000 + i)"}
    assert card["training"]["export_command"] == f"python scripts/train_locomotion.py export {out} --install"

    obs = np.random.default_rng(0).normal(size=(32, 11)).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    actor, _ = MLPActor.load(installed)
    np.testing.assert_allclose(actor(obs), expected, atol=1e-5)

    env = gym.make("PAGAR/Hopper-v0")
    expert = HopperExpert(env, weights_dir=weights)
    np.testing.assert_allclose(expert(obs[0]), expected[0], atol=1e-5)
    first_obs, _ = env.reset(seed=eval_seeds(1)[0])
    assert env.action_space.contains(expert(first_obs))

    # every checkpoint left its actor: the last one acts as the checkpoint does, an earlier
    # one installs with its own step's card, and a step without a snapshot names those there are
    assert sorted(p.name for p in (out / "actors").glob("*.safetensors")) == [
        "hopper-120.safetensors", "hopper-180.safetensors", "hopper-60.safetensors"]
    last, _ = MLPActor.load(out / "actors" / "hopper-180.safetensors")
    np.testing.assert_allclose(last(obs), expected, atol=1e-5)
    earlier = export(out, install=True, weights_dir=tmp_path / "weights-60", step=60)
    card = json.loads((tmp_path / "weights-60" / "hopper.json").read_text())
    assert earlier.name == "hopper.safetensors"
    assert card["training"]["frames"] == 60 and [e["step"] for e in card["training"]["evals"]] == [60]
    assert not card["training"]["finished"] and card["training"]["final_return"] is None
    # the snapshot's own return: its checkpoint's evaluation; and how it was installed
    assert card["training"]["return"]["mean"] == second["evals"][0]["mean_return"]
    assert card["training"]["return"]["episodes"] == second["evals"][0]["episodes"]
    assert card["training"]["export_command"].endswith(f"export {out} --install --step 60")
    assert HopperExpert(env, weights_dir=tmp_path / "weights-60")(obs[0]).shape == (3,)
    with pytest.raises(PagarBenchError, match="no actor of step 90; it has steps 60, 120, 180"):
        export(out, step=90)


    (out / "actors" / "hopper-best.safetensors").write_bytes(b"")  # not a snapshot's name: ignored
    rows = snapshots(out, episodes=1)
    assert [r["step"] for r in rows] == [60, 120, 180] and all(r["episodes"] == 1 for r in rows)
    # the last snapshot is the checkpoint's actor: its mean over the same seeds is the final eval's
    assert rows[-1]["mean_return"] == pytest.approx(second["final_return"], rel=1e-4)
    assert all(r["success_rate"] in (0.0, 1.0) and r["min_return"] == r["mean_return"] for r in rows)
    assert all(r["ended_early"] == int(r["mean_length"] < 1000) for r in rows)  # Hopper's horizon: 1000
    assert json.loads((out / "snapshots.json").read_text())["rows"] == rows
    # called again as the run goes on: the actors already played are not played again
    import pagar_bench.acceptance

    real_play = pagar_bench.acceptance.play_episode

    def no_play(*args, **kwargs):
        raise AssertionError("a snapshot already in snapshots.json was played again")

    monkeypatch.setattr(pagar_bench.acceptance, "play_episode", no_play)
    assert snapshots(out, episodes=1) == rows
    monkeypatch.setattr(pagar_bench.acceptance, "play_episode", real_play)
    assert [r["episodes"] for r in snapshots(out, episodes=2)] == [2, 2, 2]  # another count is played
    # a row played under another success threshold is played again
    saved = json.loads((out / "snapshots.json").read_text())
    saved["rows"][0]["threshold"] += 1
    (out / "snapshots.json").write_text(json.dumps(saved))
    played = []
    monkeypatch.setattr(pagar_bench.acceptance, "play_episode",
                        lambda env, actor, seed: played.append(seed) or real_play(env, actor, seed))
    assert snapshots(out, episodes=2)[0]["threshold"] == saved["rows"][1]["threshold"] and len(played) == 2
    # the newest actor half-written by a checkpoint is skipped, an older one is not
    newest = out / "actors" / "hopper-180.safetensors"
    newest.write_bytes(newest.read_bytes()[:-8])
    assert [r["step"] for r in snapshots(out, episodes=2)] == [60, 120]
    (out / "actors" / "hopper-60.safetensors").write_bytes(b"broken")
    with pytest.raises(PagarBenchError):
        snapshots(out, episodes=2)


def test_weight_loader_refuses_anything_but_safetensors(tmp_path):
    zipped = tmp_path / "model.zip"
    zipped.write_bytes(b"PK\x03\x04rest")
    with pytest.raises(PagarBenchError, match="only from .safetensors"):
        MLPActor.load(zipped)
    disguised = tmp_path / "evil.safetensors"
    disguised.write_bytes(pickle.dumps({"layer0.weight": np.zeros(3)}))
    with pytest.raises(PagarBenchError, match="pickle or zip"):
        MLPActor.load(disguised)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00not json")
    with pytest.raises(PagarBenchError, match="not a safetensors file"):
        MLPActor.load(garbage)


def _write_pair(tmp_path, tensors=None, **card_changes):
    """A hand-made weights file (one 11 -> 3 layer) and its card, with ``card_changes`` applied
    (a value of None drops the key); returns the weights path."""
    import hashlib

    from safetensors.numpy import save_file

    path = tmp_path / "hopper.safetensors"
    if tensors is None:
        tensors = {"layer0.weight": np.zeros((3, 11), np.float32), "layer0.bias": np.zeros(3, np.float32)}
    save_file(tensors, str(path))
    card = {"format": "pagar-bench-actor/1", "algo": "TQC", "layers": ["layer0"], "obs_dim": 11,
            "action_low": [-1.0] * 3, "action_high": [1.0] * 3, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    card.update(card_changes)
    card = {k: v for k, v in card.items() if v is not None}
    (tmp_path / "hopper.json").write_text(json.dumps(card))
    return path


def test_weight_loader_needs_the_card_and_a_matching_hash(tmp_path):
    path = _write_pair(tmp_path)
    actor, _ = MLPActor.load(path)
    np.testing.assert_array_equal(actor(np.ones(11)), np.zeros(3, np.float32))  # tanh(0) mid-box
    (tmp_path / "hopper.json").unlink()
    with pytest.raises(PagarBenchError, match="card"):
        MLPActor.load(path)
    _write_pair(tmp_path, sha256="0" * 64)
    with pytest.raises(PagarBenchError, match="sha256 does not match"):
        MLPActor.load(path)
    _write_pair(tmp_path, sha256=None)  # the hash is required, not optional
    with pytest.raises(PagarBenchError, match="no sha256"):
        MLPActor.load(path)


@pytest.mark.parametrize("changes, reason", [
    ({"layers": None}, "'layers' must be a non-empty list"),
    ({"layers": []}, "'layers' must be a non-empty list"),
    ({"layers": "layer0"}, "'layers' must be a non-empty list"),
    ({"layers": ["layer9"]}, "layer 'layer9' named by the card is missing"),
    ({"obs_dim": None}, "'obs_dim' must be a positive integer"),
    ({"obs_dim": 17}, r"expected weight \(n, 17\)"),  # the card's obs_dim is checked against layer0
    ({"action_low": [-1.0], "action_high": [1.0]}, "action box of 1/1 bounds for an actor with 3 actions"),
    ({"action_low": [-1.0] * 4, "action_high": [1.0] * 4}, "action box of 4/4 bounds"),
    ({"action_low": None}, "'action_low' must be a non-empty list"),
    ({"action_high": ["1"] * 3}, "'action_high' must be a non-empty list of numbers"),
    ({"action_low": [1.0] * 3}, "action_low must be below action_high"),
    ({"format": None}, "format None"),
])
def test_weight_loader_refuses_a_card_that_does_not_fit_its_weights(tmp_path, changes, reason):
    path = _write_pair(tmp_path, **changes)
    with pytest.raises(PagarBenchError, match=reason) as err:
        MLPActor.load(path)
    assert "\n" not in str(err.value)


def test_weight_loader_refuses_a_broken_layer_chain_a_list_card_and_a_huge_file(tmp_path, monkeypatch):
    import pagar_bench.experts.locomotion as locomotion

    tensors = {"layer0.weight": np.zeros((8, 11), np.float32), "layer0.bias": np.zeros(8, np.float32),
               "layer1.weight": np.zeros((3, 7), np.float32), "layer1.bias": np.zeros(3, np.float32)}
    path = _write_pair(tmp_path, tensors=tensors, layers=["layer0", "layer1"])
    with pytest.raises(PagarBenchError, match=r"layer 'layer1' is weight \(3, 7\).*expected weight \(n, 8\)"):
        MLPActor.load(path)
    tensors["layer0.bias"] = np.zeros(5, np.float32)
    path = _write_pair(tmp_path, tensors=tensors, layers=["layer0"])
    with pytest.raises(PagarBenchError, match="layer 'layer0' is weight"):
        MLPActor.load(path)
    path = _write_pair(tmp_path)
    (tmp_path / "hopper.json").write_text(json.dumps([1, 2]))
    with pytest.raises(PagarBenchError, match="a card is a JSON object, got list"):
        MLPActor.load(path)
    monkeypatch.setattr(locomotion, "MAX_WEIGHTS_BYTES", 100)
    with pytest.raises(PagarBenchError, match="more than the 100"):
        MLPActor.load(path)


def test_expert_refuses_weights_for_another_action_box(tmp_path):
    # a Hopper-shaped actor whose card says the box is [-2, 2]: Hopper's is [-1, 1]
    _write_pair(tmp_path, action_low=[-2.0] * 3, action_high=[2.0] * 3)
    with pytest.raises(PagarBenchError, match="trained for the action box"):
        HopperExpert(gym.make("PAGAR/Hopper-v0"), weights_dir=tmp_path)
    _write_pair(tmp_path)
    with pytest.raises(PagarBenchError, match=r"takes obs \(11,\) -> action \(3,\); this env has \(8,\)"):
        HopperExpert(gym.make("PAGAR/Swimmer-v0"), weights_dir=tmp_path)
    HopperExpert(gym.make("PAGAR/Hopper-v0"), weights_dir=tmp_path)


def _read_monitor(path):
    """What stable_baselines3.common.monitor.load_results reads (without pandas): the
    ``#{json}`` header, the ``r,l,t`` line, then one row per episode."""
    import csv

    with open(path) as f:
        first = f.readline()
        assert first[0] == "#"
        header = json.loads(first[1:])
        rows = list(csv.DictReader(f))
    assert header["t_start"] > 0 and all(set(r) == {"r", "l", "t"} for r in rows)
    return header, rows


def test_monitor_of_an_old_checkpoint_without_header_is_cut_back_by_steps(tmp_path):
    _prepare_monitor = trainer._prepare_monitor
    path = tmp_path / "train.monitor.csv"
    # as the first version wrote it: no header; episodes of 30 + 40 steps before the
    # checkpoint at step 80, then the episodes of the lost stretch
    path.write_text("10.5,30,1.5\n12.0,40,3.0\n20.0,50,4.0\n9.0,20,5.0\n")
    state = {"num_timesteps": 80, "config": {}, "evals": [], "wall_s": 1.0}
    t_start = _prepare_monitor(path, "PAGAR/Hopper-v0", state)
    header, rows = _read_monitor(path)
    assert header == {"t_start": t_start, "env_id": "PAGAR/Hopper-v0"}
    assert [r["l"] for r in rows] == ["30", "40"]
    # a fresh run starts a new file, header first
    _prepare_monitor(path, "PAGAR/Hopper-v0", None)
    assert _read_monitor(path)[1] == []


def test_checkpoint_fallback_takes_the_latest_of_several_old_ones(tmp_path):
    _checkpoint_dir = trainer._checkpoint_dir
    for name, steps in [(".checkpoint.00000000.old", 100), (".checkpoint.ffffffff.old", 50),
                        (".checkpoint.77777777.old", 150)]:
        (tmp_path / name).mkdir()
        (tmp_path / name / "state.json").write_text(json.dumps({"num_timesteps": steps}))
    (tmp_path / ".checkpoint.99999999.old").mkdir()  # no state.json: never chosen
    assert _checkpoint_dir(tmp_path).name == ".checkpoint.77777777.old"
    (tmp_path / "checkpoint").mkdir()
    (tmp_path / "checkpoint" / "state.json").write_text(json.dumps({"num_timesteps": 10}))
    assert _checkpoint_dir(tmp_path).name == "checkpoint"


@pytest.mark.parametrize("argv, message", [
    (["--algo-kwargs", "{bad"], "--algo-kwargs is not valid JSON"),
    (["--algo-kwargs", "[1]"], "--algo-kwargs must be a JSON object"),
    (["--checkpoint-every", "0"], "--checkpoint-every must be a positive integer"),
    (["--steps", "-5"], "--steps must be a positive integer"),
    (["--log-every", "0"], "--log-every must be a positive integer"),
    (["--task", "PAGAR/DoorKey-5x5-v0"], "not a locomotion task"),
])
def test_train_cli_refuses_bad_flags_in_one_line(tmp_path, capsys, argv, message):
    main = trainer.main

    args = ["train", "--task", "Hopper", "--out", str(tmp_path / "run"), *argv]
    if "--task" in argv:
        args = ["train", "--out", str(tmp_path / "run"), *argv]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("pagar-bench: error: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "run" / "checkpoint").exists()


def test_installed_weights_serve_evaluate_and_demos_as_the_tasks_expert(tmp_path, monkeypatch):
    import pagar_bench.experts.locomotion as locomotion
    from pagar_bench import demos
    from pagar_bench.acceptance import evaluate

    # Swimmer's expert is ARS: one update (2 episodes of 1000 steps) covers the 60 steps asked
    config = LocomotionTrainConfig(task="PAGAR/Swimmer-v0", steps=60, checkpoint_every=60, log_every=60,
                                   eval_episodes=1, final_eval_episodes=1)
    train(config, tmp_path / "run")
    monkeypatch.setattr(locomotion, "WEIGHTS_DIR", tmp_path / "weights")
    task = spec("PAGAR/Swimmer-v0")
    assert not expert_available(task)
    untrained_key = demos.expert_fingerprint(task)
    export(tmp_path / "run", install=True)
    assert expert_available(task)
    assert demos.expert_fingerprint(task) != untrained_key  # new weights, new demo cache key

    result = evaluate("expert", task, episodes=2)
    assert result.episodes == 2 and result.success_rate == 0.0  # one ARS update: far below 273
    recorded = demos.record(task, "expert", episodes=1, seed=0)
    assert recorded.header["expert"] == "swimmer-ars" and len(recorded) == 1
    trajectory = recorded[0]
    expert = make_expert(task, gym.make(task.id))
    np.testing.assert_allclose(trajectory.actions, np.stack([expert(o) for o in trajectory.observations[:-1]]),
                               atol=1e-6)


def test_swimmer_trains_with_ars_resumes_and_exports_its_clipped_linear_policy(tmp_path, capsys):
    from sb3_contrib import ARS

    out = tmp_path / "run"
    config = LocomotionTrainConfig(task="Swimmer", steps=2_000, checkpoint_every=2_000, log_every=1_000,
                                   eval_episodes=1, final_eval_episodes=1)
    assert config.algo() == "ARS" and config.hyperparameters()["n_delta"] == 1
    first = train(config, out)
    log = capsys.readouterr().out
    assert "new run: ARS on PAGAR/Swimmer-v0" in log
    assert log.count("steps/s") == 2  # ARS adds 1000 steps a candidate episode: both multiples logged
    assert first["algo"] == "ARS" and first["frames"] == 2_000 and "ars.yml" in first["hyperparameters_source"]
    assert not (out / "checkpoint" / "replay_buffer.pkl").exists()  # nothing to replay

    second = train(LocomotionTrainConfig(task="PAGAR/Swimmer-v0", steps=4_000, checkpoint_every=2_000,
                                         log_every=1_000, eval_episodes=1, final_eval_episodes=1), out)
    assert "resumed PAGAR/Swimmer-v0 from checkpoint at step 2,000 (resume 1)" in capsys.readouterr().out
    assert second["frames"] == 4_000 and [e["step"] for e in second["evals"]] == [2_000, 4_000]
    # the search resumed from the checkpoint's policy, not from a fresh one
    import torch

    resumed = ARS.load(out / "checkpoint" / "model.zip", device="cpu")
    params = torch.nn.utils.parameters_to_vector(resumed.policy.parameters())
    assert torch.equal(resumed.weights, params) and params.abs().sum() > 0
    assert json.loads((out / "checkpoint" / "state.json").read_text())["algo"] == "ARS"

    path = export(out, weights_dir=tmp_path / "weights", install=True)
    card = json.loads(path.with_suffix(".json").read_text())
    assert card["algo"] == "ARS" and card["squash"] == "clip" and card["layers"] == ["layer0"]
    # a snapshot's card (written before the run finished) names every flag that is not the default
    snapshot = json.loads((out / "actors" / "swimmer-2000.json").read_text())
    assert snapshot["training"]["command"] == (
        f"python scripts/train_locomotion.py train --task PAGAR/Swimmer-v0 --out {out} --steps 2000 "
        "--seed 0 --checkpoint-every 2000 --log-every 1000 --eval-episodes 1 --final-eval-episodes 1")
    installed = export(out, weights_dir=tmp_path / "weights-2000", install=True, step=2_000)
    card = json.loads(installed.with_suffix(".json").read_text())
    # the run's command (the resumed one, to 4000 steps; the snapshot lies on its way)
    assert card["training"]["command"] == snapshot["training"]["command"].replace("--steps 2000", "--steps 4000")
    assert card["training"]["frames"] == 2_000 and MLPActor.load(installed)
    assert card["training"]["return"]["mean"] == second["evals"][0]["mean_return"]
    # a snapshot card written before cards carried their return gets it from its evaluations
    older = json.loads((out / "actors" / "swimmer-2000.json").read_text())
    del older["training"]["return"]
    (out / "actors" / "swimmer-2000.json").write_text(json.dumps(older))
    export(out, weights_dir=tmp_path / "weights-older", install=True, step=2_000)
    assert json.loads((tmp_path / "weights-older" / "swimmer.json").read_text())["training"]["return"] == \
        card["training"]["return"]
    model = ARS.load(out / "checkpoint" / "model.zip", device="cpu")
    # large observations drive the linear head out of the box: the clip must match SB3's
    obs = np.random.default_rng(0).normal(scale=30.0, size=(64, 8)).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    actor, _ = MLPActor.load(path)
    assert np.abs(expected).max() == pytest.approx(1.0) and actor.squash == "clip"
    np.testing.assert_allclose(actor(obs), expected, atol=1e-5)


def test_each_locomotion_expert_is_trained_by_its_named_algorithm_and_registered_under_it():
    from pagar_bench.experts import expert_class

    for name, algo in {"Hopper": "TQC", "Walker2d": "TQC", "HalfCheetah": "TQC", "Ant": "SAC",
                       "Swimmer": "ARS"}.items():
        config = LocomotionTrainConfig(task=name)
        assert config.algo() == algo
        task = spec(f"PAGAR/{name}-v0")
        assert task.expert == f"{name.lower()}-{algo.lower()}" and algo in task.description
        assert expert_class(task.expert).TASK == task.id
        hyper = config.hyperparameters()
        assert ("learning_starts" in hyper) == (algo != "ARS")  # rl-zoo's MuJoCo block: off-policy only


def test_ant_trains_with_sac_on_the_first_27_dims_and_exports_an_actor_of_the_whole_observation(tmp_path):
    from stable_baselines3 import SAC

    out = tmp_path / "run"
    config = LocomotionTrainConfig(task="PAGAR/Ant-v0", steps=60, checkpoint_every=60, log_every=60,
                                   eval_episodes=1, final_eval_episodes=1, algo_kwargs=TINY)
    record = train(config, out)
    assert record["algo"] == "SAC" and (out / "checkpoint" / "replay_buffer.pkl").is_file()
    assert record["observation_dims"] == 27
    path = export(out)
    model = SAC.load(out / "checkpoint" / "model.zip", device="cpu")
    assert model.observation_space.shape == (27,)  # qpos[2:] and qvel: the contact forces left out
    full = gym.make("PAGAR/Ant-v0").observation_space.shape[0]
    obs = np.random.default_rng(1).normal(size=(16, full)).astype(np.float32)
    actor, card = MLPActor.load(path)
    assert card["algo"] == "SAC" and card["squash"] == "tanh"
    assert card["obs_dim"] == full == 105 and card["training"]["observation_dims"] == 27
    np.testing.assert_allclose(actor(obs), model.predict(obs[:, :27], deterministic=True)[0], atol=1e-5)
    changed = obs.copy()
    changed[:, 27:] = 5.0  # the contact forces do not move the exported actor
    np.testing.assert_array_equal(actor(changed), actor(obs))
    # a run from before Ant's expert read 27 dims (its state.json has no obs_dims) is not resumed
    state_path = out / "checkpoint" / "state.json"
    state = json.loads(state_path.read_text())
    del state["obs_dims"]
    state_path.write_text(json.dumps(state))
    with pytest.raises(PagarBenchError, match="read the whole observation; PAGAR/Ant-v0's expert reads its "
                                              "first 27 observation dimensions now"):
        train(dataclasses.replace(config, steps=120), out)


@pytest.mark.slow
def test_a_run_goes_on_from_its_carry_on_a_new_machine_refilling_its_replay_buffer_first(tmp_path, capsys):
    from stable_baselines3 import SAC

    main = trainer.main

    out, carry = tmp_path / "run", tmp_path / "repo" / "carry" / "ant"
    common = ["train", "--task", "PAGAR/Ant-v0", "--out", str(out), "--checkpoint-every", "60", "--log-every", "60",
              "--eval-episodes", "1", "--final-eval-episodes", "1", "--algo-kwargs", json.dumps(TINY),
              "--carry", str(carry)]
    assert main([*common, "--steps", "120"]) == 0
    # the carry: the checkpoint without its replay buffer, the monitor, the actors
    assert sorted(p.name for p in (carry / "checkpoint").iterdir()) == ["model.zip", "state.json"]
    assert (carry / "train.monitor.csv").read_bytes() == (out / "train.monitor.csv").read_bytes()
    assert sorted(p.name for p in (carry / "actors").glob("*.safetensors")) == ["ant-120.safetensors",
                                                                               "ant-60.safetensors"]
    before = SAC.load(out / "checkpoint" / "model.zip", device="cpu")
    assert before.num_timesteps == 120
    header, rows = _read_monitor(carry / "train.monitor.csv")
    shutil.rmtree(out)  # a new machine: runs/ is gone, the committed carry is there
    capsys.readouterr()

    assert main([*common, "--steps", "240"]) == 0
    log = capsys.readouterr().out
    assert f"restored {out} from the carry in {carry}" in log
    assert "from checkpoint at step 120 (replay buffer not carried: 50 steps refill it, resume 1)" in log
    record = json.loads((out / "result.json").read_text())
    assert record["frames"] == 240 and record["refills"] == [{"step": 120, "steps": 50}]
    assert [e["step"] for e in record["evals"]] == [60, 120, 180, 240]
    after = SAC.load(out / "checkpoint" / "model.zip", device="cpu")
    # the 50 refill steps took no gradient step; the other 70 one each
    assert after._n_updates == before._n_updates + 70
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert "replay_buffer" not in state and state["resumes"] == 1 and state["refills"] == record["refills"]
    assert (out / "checkpoint" / "replay_buffer.pkl").is_file()  # a whole checkpoint again
    assert json.loads((carry / "checkpoint" / "state.json").read_text())["num_timesteps"] == 240
    assert sorted(p.name for p in (out / "actors").glob("*.safetensors")) == [
        "ant-120.safetensors", "ant-180.safetensors", "ant-240.safetensors", "ant-60.safetensors"]
    # the monitor kept the first machine's episodes and went on after them
    header_after, rows_after = _read_monitor(out / "train.monitor.csv")
    assert header_after == header and rows_after[:len(rows)] == rows and len(rows_after) > len(rows)

    # this machine's runs/ is kept while another machine takes the carried run on to 300: the
    # carry is further on, so it is restored over the older checkpoint here
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(out, elsewhere)
    assert main([*common[:4], str(elsewhere), *common[5:], "--steps", "300"]) == 0
    shutil.copytree(carry, tmp_path / "carry-at-300")
    capsys.readouterr()
    assert main([*common, "--steps", "360"]) == 0
    log = capsys.readouterr().out
    assert "from the carry in" in log and "(step 300)" in log and "at step 300 (replay buffer not carried" in log
    assert json.loads((out / "result.json").read_text())["refills"] == [{"step": 120, "steps": 50},
                                                                        {"step": 300, "steps": 50}]
    # a checkpoint here (360) further on than the carry (an older commit's, 300) is not replaced by it
    shutil.rmtree(carry)
    shutil.copytree(tmp_path / "carry-at-300", carry)
    capsys.readouterr()
    assert main([*common, "--steps", "420"]) == 0
    log = capsys.readouterr().out
    # (its buffer: the 50 refilled at 300 and the 10 steps to 360)
    assert "from the carry" not in log and "at step 360 (replay buffer 60 transitions" in log
    assert json.loads((carry / "checkpoint" / "state.json").read_text())["num_timesteps"] == 420
    # a _save_carry killed between its two renames left only the previous carry, as .ant.*.old
    carried = (carry / "checkpoint" / "state.json").read_bytes()
    carry.rename(carry.parent / ".ant.1234abcd.old")
    # a refill longer than the stretch to the next checkpoint (50 > 30) does not skip that
    # checkpoint: 30 refill steps, checkpoint at 450, 20 more and 10 updated steps, checkpoint at 480
    fresh = tmp_path / "fresh"
    stretch = [*common[:4], str(fresh), "--checkpoint-every", "30", *common[7:]]
    assert main([*stretch, "--steps", "480"]) == 0
    assert "(step 420)" in capsys.readouterr().out and {p.name for p in carry.parent.glob(".ant.*")} == {".ant.lock"}
    record = json.loads((fresh / "result.json").read_text())
    assert [e["step"] for e in record["evals"]][-3:] == [420, 450, 480]
    assert record["refills"][-2:] == [{"step": 420, "steps": 30}, {"step": 450, "steps": 20}]
    assert SAC.load(fresh / "checkpoint" / "model.zip", device="cpu")._n_updates == \
        SAC.load(out / "checkpoint" / "model.zip", device="cpu")._n_updates + 10
    # a carry of another run is refused before anything is written (a new machine: no checkpoint here)
    carried = (carry / "checkpoint" / "state.json").read_bytes()
    other = tmp_path / "other"
    assert main([*common[:4], str(other), *common[5:], "--steps", "540", "--seed", "1"]) == 2
    assert f"{carry} holds a run of PAGAR/Ant-v0 seed 0" in capsys.readouterr().err
    assert (carry / "checkpoint" / "state.json").read_bytes() == carried and not (other / "checkpoint").exists()
    # `resume CARRY` goes on with the carried run's own settings, without its command line
    resumed = tmp_path / "resumed"
    assert main(["resume", str(carry), "--out", str(resumed), "--steps", "540"]) == 0
    record = json.loads((resumed / "result.json").read_text())
    assert record["frames"] == 540 and record["evals"][-1]["step"] == 540 and record["seed"] == 0
    assert record["command"].startswith("python scripts/train_locomotion.py train --task PAGAR/Ant-v0 "
                                        f"--out {resumed} --steps 540 --seed 0 --checkpoint-every 30 ")
    assert record["command"].endswith(f" --carry {carry}") and "--algo-kwargs" in record["command"]
    assert main(["resume", str(tmp_path / "nothing")]) == 2
    assert "no carried run here" in capsys.readouterr().err
    assert main(["resume", str(carry), "--out", str(resumed), "--steps", "540"]) == 2
    assert "at step 540 already, 540 asked: nothing to train" in capsys.readouterr().err
    # one process at a time trains a run folder, and a carry
    import os

    from pagar_bench.files import exclusive_lock

    with exclusive_lock(resumed / ".train.lock", "held"):
        assert main(["resume", str(carry), "--out", str(resumed), "--steps", "600"]) == 2
        assert f"another process (pid {os.getpid()}) is training {resumed}" in capsys.readouterr().err
    with exclusive_lock(carry.parent / ".ant.lock", "held"):
        assert main(["resume", str(carry), "--out", str(tmp_path / "third"), "--steps", "600"]) == 2
        assert f"is training into the carry {carry}" in capsys.readouterr().err
    assert json.loads((carry / "checkpoint" / "state.json").read_text())["num_timesteps"] == 540


def test_a_run_of_another_algorithm_is_not_resumed_exported_or_served(tmp_path):
    import pagar_bench.experts.locomotion as locomotion

    out = tmp_path / "run"
    train(LocomotionTrainConfig(task="PAGAR/Ant-v0", steps=60, checkpoint_every=60, log_every=60,
                                eval_episodes=1, final_eval_episodes=1, algo_kwargs=TINY), out)
    path = export(out, install=True, weights_dir=tmp_path / "weights")
    assert locomotion.AntExpert(gym.make("PAGAR/Ant-v0"), weights_dir=tmp_path / "weights")
    # a checkpoint from before "algo" was recorded: the algorithm is read from its model.zip
    state_path = out / "checkpoint" / "state.json"
    state = json.loads(state_path.read_text())
    del state["algo"]
    state_path.write_text(json.dumps(state))
    assert json.loads(export(out).with_suffix(".json").read_text())["algo"] == "SAC"
    # ... and when model.zip cannot tell, the run is refused, not guessed
    model_zip = out / "checkpoint" / "model.zip"
    model_bytes = model_zip.read_bytes()
    model_zip.write_bytes(b"not a zip")
    with pytest.raises(PagarBenchError, match="does not say which algorithm made this checkpoint"):
        export(out)
    model_zip.write_bytes(model_bytes)
    # an Ant run from before Ant's expert was SAC's
    state_path.write_text(json.dumps({**state, "algo": "TQC"}))
    for call in (lambda: train(LocomotionTrainConfig(task="PAGAR/Ant-v0", steps=120, algo_kwargs=TINY), out),
                 lambda: export(out), lambda: snapshots(out, episodes=1)):
        with pytest.raises(PagarBenchError, match="holds a TQC run of PAGAR/Ant-v0; its expert is trained with SAC"):
            call()
    # a card of another algorithm is not served as the task's expert
    card_path = path.with_suffix(".json")
    card_path.write_text(json.dumps({**json.loads(card_path.read_text()), "algo": "TQC"}))
    with pytest.raises(PagarBenchError, match="trained with 'TQC'; PAGAR/Ant-v0's expert is SAC's"):
        locomotion.AntExpert(gym.make("PAGAR/Ant-v0"), weights_dir=tmp_path / "weights")


def test_actor_card_with_an_unknown_squash_is_refused(tmp_path):
    config = LocomotionTrainConfig(task="PAGAR/Swimmer-v0", steps=60, checkpoint_every=60, log_every=60,
                                   eval_episodes=1, final_eval_episodes=1)
    train(config, tmp_path / "run")
    path = export(tmp_path / "run")
    card_path = path.with_suffix(".json")
    card = json.loads(card_path.read_text())
    card_path.write_text(json.dumps({**card, "squash": "sigmoid"}))
    with pytest.raises(PagarBenchError, match="'squash' must be one of"):
        MLPActor.load(path)


def test_an_ant_snapshot_installed_as_antmaze_ant_is_the_one_antmaze_steers(tmp_path, capsys, monkeypatch):
    import pagar_bench.experts.locomotion as locomotion
    from pagar_bench.demos import expert_fingerprint
    from pagar_bench.experts.continuous import AntMazeWaypoints
    INSTALL_NAMES, main = trainer.INSTALL_NAMES, trainer.main

    out, weights = tmp_path / "run", tmp_path / "weights"
    train(LocomotionTrainConfig(task="PAGAR/Ant-v0", steps=120, checkpoint_every=60, log_every=60,
                                eval_episodes=1, final_eval_episodes=1, algo_kwargs=TINY), out)
    export(out, install=True, weights_dir=weights)
    env = gym.make("PAGAR/AntMaze-UMaze-v0")
    assert AntMazeWaypoints(env, weights_dir=weights).card["training"]["frames"] == 120  # the Ant expert
    monkeypatch.setattr(locomotion, "WEIGHTS_DIR", weights)  # these are the package's weights now
    antmaze = spec("PAGAR/AntMaze-UMaze-v0")
    before, ant_before = expert_fingerprint(antmaze), expert_fingerprint(spec("PAGAR/Ant-v0"))
    installed = export(out, install=True, weights_dir=weights, step=60, name="antmaze-ant")
    assert expert_fingerprint(antmaze) != before  # AntMaze's cached demos follow the actor it steers
    assert expert_fingerprint(spec("PAGAR/Ant-v0")) == ant_before  # Ant's do not
    assert installed == weights / "antmaze-ant.safetensors"
    card = json.loads(installed.with_suffix(".json").read_text())
    assert card["training"]["export_command"].endswith(f"export {out} --install --step 60 --as antmaze-ant")
    assert AntMazeWaypoints(env, weights_dir=weights).card["training"]["frames"] == 60  # its own ant now
    assert json.loads((weights / "ant.json").read_text())["training"]["frames"] == 120  # Ant's expert unchanged
    with pytest.raises(PagarBenchError, match="give --install with it"):
        export(out, step=60, name="antmaze-ant")
    with pytest.raises(PagarBenchError, match="--as hopper: an actor installs under its task's name or as antmaze-ant"):
        export(out, install=True, weights_dir=weights, name="hopper")
    monkeypatch.setitem(INSTALL_NAMES, "hopper-twin", "hopper")  # a name for another task's actors
    with pytest.raises(PagarBenchError, match="--as hopper-twin is for an actor of a hopper run; .* is a "
                                              "PAGAR/Ant-v0 run \\(it installs as ant without --as\\)"):
        export(out, install=True, weights_dir=weights, name="hopper-twin")
    with pytest.raises(SystemExit):  # argparse: not a choice
        main(["export", str(out), "--as", "walker2d"])
    assert "invalid choice: 'walker2d'" in capsys.readouterr().err
