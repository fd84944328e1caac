"""Faults: killed runs resume, numerical faults are clamped and counted, divergence and full or
read-only disks fail clearly and leave nothing partial.

tests/test_sweep.py kills a real training sweep's driver once; the last test
here kills a sweep's driver and workers at random moments, several times.

- Checkpoints: a checkpoint holds everything training state is made of (weights, optimiser
  moments, multiplier and duals, return scalers, RNG streams, frame counters, IQ-Learn's
  replay), checked piece by piece after a round trip for every algorithm. A run killed in
  process (an exception from inside an iteration) or for real (``kill -9`` of a ``pagar-bench
  train`` process at random moments, twice) resumes to exactly the frame count, iteration
  count and evaluation points of an uninterrupted run: no frame lost or counted twice, no
  curve point repeated. Resumed from the frame-0 checkpoint a run is bit-identical to an
  uninterrupted one (later resumes restart the env episodes, see pagar_bench/training.py).
- Numerical faults: a discriminator (or Q) with weights scaled by 1e30 gives infinite
  logits; every learner keeps training with finite rewards, advantages and policy losses,
  skips the poisoned reward steps and counts all of it in ``run["warnings"]``. NaN injected
  into a policy's weights stops the run with a DivergedError whose message names the
  network, and ``run.json`` keeps the record (status "diverged", the curve so far).
- Disk: a read-only results folder (real permissions: as root through ``setpriv`` dropping
  CAP_DAC_OVERRIDE, since root ignores them) fails before any training with one line and
  exit 2; a disk that fills up while the results are saved (``os.fsync`` and safetensors'
  writer raising ENOSPC) raises WriteError, leaves no partial file, keeps the last
  checkpoint, and the run resumes once there is space.
"""

from __future__ import annotations

import errno
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from pagar_bench import records, training
from pagar_bench.algorithms import learner_class
from pagar_bench.algorithms.agent import PPOAgent
from pagar_bench.algorithms.learner import Learner
from pagar_bench.algorithms.rollout import Rollout
from pagar_bench.cli import main
from pagar_bench.errors import DivergedError, PagarBenchError
from pagar_bench.files import WriteError, clean_interrupted_writes, write_json_atomic
from digests import learner_digest
from tiny import PPO_TINY, TINY_BY_ALGO

TASK = "PAGAR/DoorKey-5x5-v0"
TINY = PPO_TINY
ALGOS = list(TINY_BY_ALGO)


def test_the_fault_tests_cover_every_registered_algorithm():
    from pagar_bench.algorithms import ALGORITHMS

    assert sorted(TINY_BY_ALGO) == sorted(ALGORITHMS)  # a new learner needs its tiny settings here


def _run(algo: str, frames: int = 512, every: int = 128, **kwargs) -> training.RunConfig:
    return training.RunConfig(algo=algo, task=TASK, demos=2, frames=frames, eval_every=every, eval_episodes=2,
                              final_eval_episodes=2, overrides=dict(TINY_BY_ALGO[algo]), **kwargs)


def _without_wall_time(curve):
    return [{k: v for k, v in p.items() if k != "wall_time_s"} for p in curve]


def _killed_at_iteration(monkeypatch, algo: str, n: int) -> None:
    """Make the ``n``-th iteration of ``algo`` raise, as a kill would interrupt it."""
    klass = learner_class(algo)
    original = klass._iteration
    calls = [0]

    def iteration(self):
        calls[0] += 1
        if calls[0] == n:
            raise KeyboardInterrupt("simulated kill")
        return original(self)

    monkeypatch.setattr(klass, "_iteration", iteration)


def _hidden_leftovers(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob(".*") if p.name.endswith((".tmp", ".old")))


# --------------------------------------------------------------------------- checkpoints


def _optimizer_states(learner):
    return {name: opt.state_dict()["state"] for name, opt in learner._optimizers().items()}


def _assert_same_tensors(a, b, where=""):
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, dict):
        assert set(a) == set(b), where
        for k in a:
            _assert_same_tensors(a[k], b[k], f"{where}.{k}")
    else:
        assert a == b, where


@pytest.mark.parametrize("algo", ALGOS)
def test_checkpoint_restores_every_piece_of_training_state(algo, tmp_path):
    learner = learner_class(algo)(TASK, demos=2, seed=1, **TINY_BY_ALGO[algo])
    learner.learn(256 if algo != "iq-learn" else 64)
    rng = (torch.get_rng_state(), np.random.get_state()[1].copy(), learner.generator.get_state())
    learner.save(tmp_path / "ckpt", training_state=True)
    torch.rand(100), np.random.rand(100)  # move every stream on: load must bring them back
    back = Learner.load(tmp_path / "ckpt", demos=learner.demos)
    assert torch.equal(torch.get_rng_state(), rng[0]) and np.array_equal(np.random.get_state()[1], rng[1])
    assert torch.equal(back.generator.get_state(), rng[2])
    for name, module in learner._all_modules().items():
        _assert_same_tensors(module.state_dict(), back._all_modules()[name].state_dict(), name)
    states = _optimizer_states(learner)
    assert states and all(states.values()), "the optimisers have taken steps: their moments must be saved"
    _assert_same_tensors(states, _optimizer_states(back), "optimizers")
    assert back._extra_state() == learner._extra_state()  # multiplier, duals, scalers, counters
    assert back._frame_counts() == learner._frame_counts() == (learner.frames, learner.protagonist_frames)
    assert (back.frames, back.protagonist_frames, back.iterations) == \
        (learner.frames, learner.protagonist_frames, learner.iterations)
    if algo == "iq-learn":
        _assert_same_tensors(learner._extra_tensors(), back._extra_tensors(), "replay")
        assert back.replay.size == learner.replay.size > 0


@pytest.mark.parametrize("algo", ["gail", "pagar-firl", "iq-learn"])
def test_every_optimizer_a_learner_steps_is_checkpointed(algo):
    learner = learner_class(algo)(TASK, demos=1, seed=0, **TINY_BY_ALGO[algo])
    learner.learn(128)
    found, seen, todo = set(), set(), [learner]
    while todo:  # every object reachable through attributes, two SB3/torch levels deep at most
        obj = todo.pop()
        if id(obj) in seen or isinstance(obj, (torch.Tensor, np.ndarray, str, bytes, int, float)):
            continue
        seen.add(id(obj))
        if isinstance(obj, torch.optim.Optimizer):
            if obj.state:  # SB3's own DQN optimizer, never stepped by IQ-Learn, holds nothing to save
                found.add(id(obj))
            continue
        values = list(vars(obj).values()) if hasattr(obj, "__dict__") and not isinstance(obj, torch.nn.Module) \
            else []
        if isinstance(obj, torch.nn.Module) and hasattr(obj, "optimizer"):
            values.append(obj.optimizer)
        todo.extend(v for v in values if hasattr(v, "__dict__"))
    assert found == {id(o) for o in learner._optimizers().values()}


def test_a_loaded_learner_counts_on_from_its_saved_frames(tmp_path):
    learner = learner_class("pagar-gail")(TASK, demos=2, seed=0, **TINY).learn(256)
    learner.save(tmp_path / "l")
    back = Learner.load(tmp_path / "l", demos=learner.demos)
    back.learn(512)  # 256 more frames, not 512 more
    assert back.frames == 512 and back.protagonist_frames == 256 and back.iterations == 4


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["gail", "pagar-gail", "f-irl", "iq-learn"])
def test_a_killed_run_resumes_to_the_frames_of_an_uninterrupted_one(algo, tmp_path, monkeypatch):
    frames, every = (384, 128) if algo != "iq-learn" else (256, 64)
    per_iteration = 128 if algo == "pagar-gail" else 64 if algo != "iq-learn" else \
        TINY_BY_ALGO["iq-learn"].get("iteration_frames", 1)
    kill_at = (int(frames * 0.7) // per_iteration) + 1  # after the second-to-last checkpoint
    # the uninterrupted run, for one algorithm (the others are checked against the exact counts)
    reference = training.train(_run(algo, frames, every), tmp_path / "reference", tensorboard=False) \
        if algo == "gail" else None
    with monkeypatch.context() as m:
        _killed_at_iteration(m, algo, kill_at)
        with pytest.raises(KeyboardInterrupt):
            training.train(_run(algo, frames, every), tmp_path / "killed", tensorboard=False)
    checkpoint = training.read_checkpoint(tmp_path / "killed" / "checkpoint")
    assert 0 < checkpoint["frames"] < frames and not (tmp_path / "killed" / "run.json").exists()
    resumed = training.resume(tmp_path / "killed", tensorboard=False)
    assert resumed["frames"] == frames and resumed["iterations"] == frames // per_iteration
    assert resumed["protagonist_frames"] == (frames // 2 if algo.startswith("pagar") else frames)
    assert [p["frames"] for p in resumed["curve"]] == list(range(0, frames + 1, every))
    assert _without_wall_time(resumed["curve"][:len(checkpoint["curve"])]) == _without_wall_time(checkpoint["curve"])
    if reference is not None:
        for key in ("frames", "protagonist_frames", "iterations"):
            assert resumed[key] == reference[key], key
        # the points before the checkpoint are the uninterrupted run's own (deterministic until the kill)
        before = [p for p in reference["curve"] if p["frames"] <= checkpoint["frames"]]
        assert _without_wall_time(resumed["curve"][:len(before)]) == _without_wall_time(before)
    assert resumed["resumes"] == [{"frames": checkpoint["frames"], "wall_time_s": checkpoint["elapsed_s"]}]
    assert resumed["status"] == "finished" and resumed["wall_time_s"] >= checkpoint["elapsed_s"]
    out = tmp_path / "killed"
    assert not (out / "checkpoint").exists() and _hidden_leftovers(out) == []
    records.load_run(out / "run.json")  # a valid record under the published schema
    assert Learner.load(out / "learner").frames == frames


@pytest.mark.parametrize("algo", ["gail", "pagar-vail"])
def test_resuming_from_the_frame_zero_checkpoint_is_bit_identical(algo, tmp_path, monkeypatch):
    reference = training.train(_run(algo, 256, 128), tmp_path / "reference", tensorboard=False)
    with monkeypatch.context() as m:
        _killed_at_iteration(m, algo, 1)
        with pytest.raises(KeyboardInterrupt):
            training.train(_run(algo, 256, 128), tmp_path / "killed", tensorboard=False)
    resumed = training.resume(tmp_path / "killed", tensorboard=False)
    assert _without_wall_time(resumed["curve"]) == _without_wall_time(reference["curve"])
    assert resumed["final"] == reference["final"]
    # the tiny runs' curves are alike whatever the weights: the weights and losses are the proof
    assert resumed["_learner"].metrics == reference["_learner"].metrics
    assert learner_digest(resumed["_learner"]) == learner_digest(reference["_learner"])


def test_resume_refuses_another_runs_checkpoint_and_changed_demonstrations(tmp_path, monkeypatch):
    with monkeypatch.context() as m:
        _killed_at_iteration(m, "gail", 3)
        with pytest.raises(KeyboardInterrupt):
            training.train(_run("gail"), tmp_path / "killed", tensorboard=False)
    with pytest.raises(PagarBenchError, match="another run"):
        training.train(_run("gail", frames=1024), tmp_path / "killed", resume=True, tensorboard=False)
    state_path = tmp_path / "killed" / "checkpoint" / "state.json"
    state = json.loads(state_path.read_text())
    state["demos_fingerprint"] = "sha256:" + "0" * 64
    state_path.write_text(json.dumps(state))
    with pytest.raises(PagarBenchError, match="demonstrations differ"):
        training.resume(tmp_path / "killed", tensorboard=False)
    with pytest.raises(PagarBenchError, match="nothing to resume"):
        training.resume(tmp_path / "empty-does-not-exist")


def test_resuming_a_finished_run_returns_its_record_and_trains_nothing(tmp_path, monkeypatch, capsys):
    first = training.train(_run("gail", 256, 128), tmp_path / "run", tensorboard=False)
    monkeypatch.setattr(learner_class("gail"), "_iteration", lambda self: pytest.fail("trained again"))
    again = training.resume(tmp_path / "run", tensorboard=False)
    assert _without_wall_time(again["curve"]) == _without_wall_time(first["curve"])
    assert main(["train", "--resume", str(tmp_path / "run"), "--no-progress"]) == 0
    assert "already finished" in capsys.readouterr().out
    assert main(["train", "--resume", str(tmp_path / "run"), "--algo", "gail"]) == 2
    assert "drop --algo" in capsys.readouterr().err


def _start_train(out: Path, resume: bool) -> subprocess.Popen:
    args = ["--resume", str(out)] if resume else [
        "--algo", "gail", "--task", TASK, "--demos", "2", "--frames", "2048", "--eval-every", "256",
        "--eval-episodes", "2", "--final-eval-episodes", "2", "--set", "n_envs=2", "--set", "n_steps=32",
        "--set", "minibatch_size=32", "--set", "epochs=1", "--set", "reward_steps=1", "--out", str(out)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "pagar_bench", "train", *args, "--no-progress"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _checkpoint_frames(out: Path) -> int:
    try:
        state = training.read_checkpoint(out / "checkpoint")
    except PagarBenchError:  # caught between the writer's two renames: not there yet
        return -1
    return -1 if state is None else state["frames"]


@pytest.mark.slow
def test_kill_9_at_random_moments_then_resume_loses_and_double_counts_nothing(tmp_path):
    out, rng = tmp_path / "run", random.Random(6)
    seen_frames = []
    for attempt in range(2):
        before = _checkpoint_frames(out)
        proc = _start_train(out, resume=attempt > 0)
        deadline = time.time() + 120
        # wait until this process trains (its first checkpoint is on disk), then pick a random moment
        while _checkpoint_frames(out) <= before and time.time() < deadline and proc.poll() is None:
            time.sleep(0.02)
        time.sleep(rng.uniform(0.1, 0.8))
        assert proc.poll() is None, f"the run ended before the kill: {proc.stderr.read().decode()[-500:]}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        assert proc.returncode == -signal.SIGKILL
        assert not (out / "run.json").exists()
        clean_interrupted_writes(out)  # what resume() does first: a kill mid-checkpoint leaves temp entries
        seen_frames.append(_checkpoint_frames(out))
    record = training.resume(out, tensorboard=False)
    assert record["frames"] == record["protagonist_frames"] == 2048 and record["iterations"] == 2048 // 64
    assert [p["frames"] for p in record["curve"]] == list(range(0, 2049, 256))
    resumed_from = [r["frames"] for r in record["resumes"]]
    assert resumed_from == seen_frames and resumed_from == sorted(resumed_from)
    assert _hidden_leftovers(out) == [] and not (out / "checkpoint").exists()
    records.load_run(out / "run.json")


# ---------------------------------------------------------------------- numerical faults


@pytest.mark.parametrize("algo", ALGOS)
def test_a_saturated_reward_network_never_puts_nan_into_rewards_advantages_or_policy_losses(algo, monkeypatch):
    learner = learner_class(algo)(TASK, demos=2, seed=0, **TINY_BY_ALGO[algo])
    with torch.no_grad():
        for p in learner.reward.parameters():
            p.mul_(1e30)  # finite weights, infinite logits: a discriminator saturated far past float range
    seen = {"rewards": [], "advantages": [], "actions": []}
    if algo == "iq-learn":  # no rollouts: its NaN Q must still sample actions the env takes
        original_act = learner.collector.act

        def watch_actions(obs):
            actions = original_act(obs)
            seen["actions"].append(actions[1])
            return actions

        monkeypatch.setattr(learner.collector, "act", watch_actions)
    else:
        original = PPOAgent.compute_advantages

        def watch(self, rollout, rewards, normalize):
            original(self, rollout, rewards, normalize)
            seen["rewards"].append(rollout.rewards.clone())
            seen["advantages"].append(rollout.advantages.clone())

        monkeypatch.setattr(PPOAgent, "compute_advantages", watch)
    learner.learn(192 if algo != "iq-learn" else 48)
    for kind in ("rewards", "advantages"):
        assert all(bool(torch.isfinite(t).all()) for t in seen[kind]), kind
    if algo == "iq-learn":
        # every step acted (n_envs 1), each on a non-finite Q, warned
        assert len(seen["actions"]) == learner.collector.frames == learner.warnings["q_nonfinite"] > 0
        assert all(learner.venv.action_space.contains(int(a)) for step in seen["actions"] for a in step)
    else:
        assert seen["rewards"], "PPO learners check their advantages"
    clip = learner.reward.clip
    assert all(float(t.abs().max()) <= clip for t in seen["rewards"])
    policy_losses = {k: v for k, v in learner.metrics.items()
                     if k.split("/")[0] in ("policy", "protagonist", "antagonist")}
    assert all(math.isfinite(v) for v in policy_losses.values()), policy_losses
    learner.check_finite()  # no weight was poisoned: the bad reward steps were skipped
    assert sum(learner.warnings.values()) > 0 and all(v > 0 for v in learner.warnings.values())
    skipped = [k for k in learner.warnings if k.endswith(("_nonfinite_loss", "_nonfinite_grad"))]
    assert skipped, learner.warnings


def test_the_run_record_counts_the_clamped_faults(tmp_path, monkeypatch):
    klass = learner_class("gail")
    original = klass._build

    def saturated(self):
        original(self)
        with torch.no_grad():
            for p in self.irl.reward.parameters():
                p.mul_(1e30)

    monkeypatch.setattr(klass, "_build", saturated)
    record = training.train(_run("gail", 128, 64), tmp_path / "run", tensorboard=False)
    warnings = json.loads((tmp_path / "run" / "run.json").read_text())["warnings"]
    assert warnings == record["warnings"] and warnings["reward_nonfinite"] > 0
    assert warnings["reward_nonfinite_loss"] == record["iterations"]  # every reward step was skipped
    records.load_run(tmp_path / "run" / "run.json")


def test_finite_advantages_and_finite_step_clamp_and_count():
    learner = learner_class("gail")(TASK, demos=1, seed=0, **TINY)
    n = 4
    rollout = Rollout(obs=torch.zeros(n, 1, 1), actions=torch.zeros(n, 1), log_probs=torch.zeros(n, 1),
                      values=torch.zeros(n, 1), next_obs=torch.zeros(n, 1, 1), next_values=torch.zeros(n, 1),
                      terminated=torch.zeros(n, 1, dtype=torch.bool), truncated=torch.zeros(n, 1, dtype=torch.bool),
                      env_rewards=torch.zeros(n, 1))
    rollout.advantages = torch.tensor([[1.0], [math.nan], [math.inf], [-2.0]])
    rollout.returns = torch.tensor([[0.5], [0.5], [-math.inf], [0.5]])
    learner.agent.finite_advantages(rollout)
    assert rollout.advantages.flatten().tolist() == [1.0, 0.0, 0.0, -2.0]
    assert rollout.returns.flatten().tolist() == [0.5, 0.5, 0.0, 0.5]
    assert learner.warnings == {"advantages_nonfinite": 2, "returns_nonfinite": 1}
    w = torch.nn.Parameter(torch.ones(3))
    opt = torch.optim.SGD([w], lr=0.1)
    assert not learner.finite_step(opt, (w * math.nan).sum(), "test")
    assert not learner.finite_step(opt, (w * torch.tensor([1.0, 1e38, 1e38])).sum() * 1e38, "test")
    assert torch.equal(w.detach(), torch.ones(3))  # both steps skipped
    assert learner.finite_step(opt, w.sum(), "test") and torch.allclose(w.detach(), torch.full((3,), 0.9))
    assert learner.warnings["test_nonfinite_loss"] + learner.warnings.get("test_nonfinite_grad", 0) == 2


@pytest.mark.parametrize("algo,network", [("gail", "policy"), ("pagar-gail", "antagonist"), ("iq-learn", "q")])
def test_a_run_that_diverges_stops_with_a_clear_error_and_keeps_its_record(algo, network, tmp_path, monkeypatch):
    klass = learner_class(algo)
    original = klass._iteration
    calls = [0]

    def poisoned(self):
        metrics = original(self)
        calls[0] += 1
        if calls[0] == 3:
            with torch.no_grad():
                next(iter(self._modules()[network].parameters())).fill_(math.nan)
        return metrics

    monkeypatch.setattr(klass, "_iteration", poisoned)
    frames = 1024 if algo != "iq-learn" else 256
    with pytest.raises(DivergedError, match=f"diverged after iteration 3.*NaN or inf in the weights of {network}"):
        training.train(_run(algo, frames, 64), tmp_path / "run", tensorboard=False)
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["status"] == "diverged" and network in record["error"] and "final" not in record
    assert record["curve"] and record["curve"][0]["frames"] == 0 and record["frames"] < frames
    with pytest.raises(records.InvalidRunError, match="final"):
        records.load_run(tmp_path / "run" / "run.json")  # not a result any leaderboard takes
    assert training.read_checkpoint(tmp_path / "run" / "checkpoint")["frames"] < record["frames"]
    with pytest.raises(DivergedError):  # resuming says so again instead of training
        training.resume(tmp_path / "run", tensorboard=False)


def test_a_diverged_run_prints_one_line_and_exits_2(tmp_path, monkeypatch, capsys):
    original = learner_class("gail")._iteration

    def nan_policy(self):
        with torch.no_grad():
            next(iter(self.agent.policy.parameters())).fill_(math.inf)
        return original(self)

    monkeypatch.setattr(learner_class("gail"), "_iteration", nan_policy)
    assert main(["train", "--algo", "gail", "--task", TASK, "--demos", "1", "--frames", "128", "--eval-every", "64",
                 "--eval-episodes", "1", "--final-eval-episodes", "1", "--set", "n_envs=2", "--set", "n_steps=32",
                 "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "diverged" in err and "lower the learning rates" in err


def test_weights_with_nan_in_a_saved_learner_are_refused(tmp_path):
    learner = learner_class("gail")(TASK, demos=1, seed=0, **TINY)
    with torch.no_grad():
        next(iter(learner.agent.policy.parameters()))[0] = math.nan
    learner.save(tmp_path / "l")
    with pytest.raises(PagarBenchError, match="NaN or inf"):
        Learner.load(tmp_path / "l")


# ------------------------------------------------------------------------- disk faults


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_disk_that_fills_while_saving_leaves_nothing_partial_and_the_run_resumes(tmp_path, monkeypatch):
    import safetensors.torch

    out = tmp_path / "run"
    full = [False]
    real_fsync, real_save = os.fsync, safetensors.torch.save_file

    def fsync(fd):
        return _enospc() if full[0] else real_fsync(fd)

    def save_file(tensors, filename, metadata=None):
        if full[0]:
            Path(filename).write_bytes(b"\0" * 100)  # half a file, then the disk is full
            _enospc()
        return real_save(tensors, filename, metadata=metadata)

    original_learn = Learner.learn

    def learn_then_fill_the_disk(self, *args, **kwargs):
        result = original_learn(self, *args, **kwargs)
        full[0] = True  # the final evaluation is done; saving the results is what fails
        return result

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(safetensors.torch, "save_file", save_file)
    monkeypatch.setattr(Learner, "learn", learn_then_fill_the_disk)
    with pytest.raises(WriteError, match="the disk is full; nothing was written there") as info:
        training.train(_run("gail", 256, 128), out, tensorboard=False)
    assert isinstance(info.value, OSError) and "\n" not in str(info.value)
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint"], "no partial learner/, reward/ or run.json"
    assert _hidden_leftovers(out) == []
    full[0] = False
    monkeypatch.setattr(Learner, "learn", original_learn)
    record = training.resume(out, tensorboard=False)
    assert record["frames"] == 256 and (out / "run.json").is_file()


def test_write_json_atomic_on_a_full_disk_keeps_the_previous_version(tmp_path, monkeypatch):
    write_json_atomic(tmp_path / "r.json", {"v": 1})

    def half_write(self, text, *args, **kwargs):
        with open(self, "w") as f:
            f.write(text[: len(text) // 2])
        _enospc()

    monkeypatch.setattr(Path, "write_text", half_write)
    with pytest.raises(WriteError, match="disk is full"):
        write_json_atomic(tmp_path / "r.json", {"v": 2, "pad": "x" * 1000})
    assert json.loads(open(tmp_path / "r.json").read()) == {"v": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_a_read_only_file_system_fails_before_any_training(tmp_path, monkeypatch):
    import tempfile

    from pagar_bench import demos

    demos.load(TASK, episodes=2)  # in the cache already: only the run folder is written to

    def erofs(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(tempfile, "mkstemp", erofs)
    monkeypatch.setattr(tempfile, "mkdtemp", erofs)
    monkeypatch.setattr(learner_class("gail"), "_build", lambda self: pytest.fail("trained on a read-only disk"))
    monkeypatch.setattr(demos, "load", lambda *a, **k: pytest.fail("got as far as loading demonstrations"))
    (tmp_path / "run").mkdir()
    with pytest.raises(WriteError, match=f"cannot write {tmp_path / 'run'}: the file system is read-only"):
        training.train(_run("gail"), tmp_path / "run", tensorboard=False)
    assert list((tmp_path / "run").iterdir()) == []


def test_a_read_only_results_folder_fails_at_once_with_one_line(tmp_path):
    folder = tmp_path / "results"
    folder.mkdir()
    folder.chmod(0o555)
    cmd = [sys.executable, "-m", "pagar_bench", "train", "--algo", "gail", "--task", TASK, "--demos", "1",
           "--frames", "64", "--out", str(folder / "run"), "--no-progress"]
    if os.geteuid() == 0:  # root ignores permissions: drop the capability that lets it
        if shutil.which("setpriv") is None:
            pytest.skip("running as root without setpriv: cannot make a folder read-only")
        cmd = ["setpriv", "--inh-caps=-all", "--bounding-set=-dac_override,-dac_read_search", *cmd]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=dict(os.environ, OMP_NUM_THREADS="1"))
    finally:
        folder.chmod(0o755)
    err = out.stderr.strip()
    assert out.returncode == 2 and err.count("\n") == 0, err
    assert err.startswith("pagar-bench: error: cannot write") and "permission denied" in err
    assert list(folder.iterdir()) == []


def test_what_a_writer_killed_mid_write_leaves_is_cleaned_or_put_back(tmp_path):
    (tmp_path / "checkpoint").mkdir()  # killed between replace_dir's two renames: the previous
    os.replace(tmp_path / "checkpoint", tmp_path / ".checkpoint.1a2b3c4d.old")  # version is aside
    (tmp_path / ".checkpoint.1a2b3c4d.old" / "state.json").write_text("{}")
    (tmp_path / ".checkpoint.x7.tmp").mkdir()  # killed while filling the next one
    (tmp_path / ".run.json.abc.tmp").write_text("{")  # killed while writing a file
    (tmp_path / "learner").mkdir()  # killed after the swap, before removing the old version
    (tmp_path / ".learner.99aa00bb.old").mkdir()
    clean_interrupted_writes(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint", "learner"]
    assert (tmp_path / "checkpoint" / "state.json").read_text() == "{}"


def test_clean_up_of_a_run_folder_leaves_the_users_own_hidden_files_alone(tmp_path):
    (tmp_path / ".notes.draft.tmp").write_text("mine")
    (tmp_path / ".run.json.k3j.tmp").write_text("{")
    clean_interrupted_writes(tmp_path, training.OUTPUTS)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".notes.draft.tmp"]


# ------------------------------------------------------------------- sweeps under kill -9


def _sweep_workers(driver: int) -> list[int]:
    """The driver's spawned worker processes (not multiprocessing's resource tracker)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (stat.parent / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == driver and b"spawn_main" in cmdline:
            out.append(int(stat.parent.name))
    return out


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to find the workers")
def test_a_sweep_killed_at_random_moments_driver_and_workers_ends_with_one_valid_record_per_cell(tmp_path):
    """Several kill -9 at seeded random moments, of the driver (its workers die with it) or of
    a worker (the driver retries its run), then a last uninterrupted start. The runs are the
    sweep tests' stand-in job (a valid record after a short sleep), so that the test is about
    the sweep's bookkeeping, not training; tests/test_sweep.py kills a real training sweep."""
    from pagar_bench.records import load_runs

    results, rng = tmp_path / "results", random.Random(11)
    tests_dir = str(Path(__file__).resolve().parent)
    script = ("import sys; sys.path.insert(0, sys.argv[1]);"
              "from synthetic_runs import fake_job; from pagar_bench.protocol import SweepConfig;"
              "from pagar_bench.sweep import sweep;"
              "sweep(SweepConfig(results=sys.argv[2], tasks=[sys.argv[3]], algos=['gail', 'pagar-gail'], demos=[2],"
              " seeds=[0, 1, 2, 3], frames=256, checkpoints=2, eval_episodes=2, final_eval_episodes=4, workers=2),"
              " progress=False, log=lambda m: None, job=fake_job)")
    env = dict(os.environ, SYNTHETIC_SLEEP="1.0")
    cmd = [sys.executable, "-c", script, tests_dir, str(results), TASK]
    kills = {"driver": 0, "worker": 0}
    for round_ in range(3):
        driver = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.time() + 60
        while not _sweep_workers(driver.pid) and driver.poll() is None and time.time() < deadline:
            time.sleep(0.02)  # the driver is past its imports and has started runs
        time.sleep(rng.uniform(0.0, 1.2))
        if round_ == 0:  # the first start has all 8 runs to do, so a worker is there to be killed
            workers = _sweep_workers(driver.pid)
            while not workers and driver.poll() is None and time.time() < deadline:
                time.sleep(0.01)  # between two runs: the next worker is being spawned
                workers = _sweep_workers(driver.pid)
            if workers and driver.poll() is None:
                os.kill(rng.choice(workers), signal.SIGKILL)  # a worker: the driver goes on, retrying its run
                kills["worker"] += 1
                time.sleep(rng.uniform(0.2, 1.0))
        if driver.poll() is None:
            os.kill(driver.pid, signal.SIGKILL)
            kills["driver"] += 1
        driver.wait(timeout=60)
    assert kills["driver"] >= 2 and kills["worker"] >= 1, kills
    last = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180)
    assert last.returncode == 0, last.stderr[-2000:]
    records_, problems = load_runs(results / "runs")
    names = sorted(f"{TASK.split('/')[1]}__{a}__2demos__seed{s}" for a in ("gail", "pagar-gail") for s in range(4))
    assert problems == [] and sorted(r["algo"] + str(r["seed"]) for r in records_) == \
        sorted(a + str(s) for a in ("gail", "pagar-gail") for s in range(4))
    assert sorted(p.stem for p in (results / "runs").glob("*.json")) == names  # exactly one record per cell
    assert not [p for p in (results / "runs").iterdir() if p.name.startswith(".")]
    assert not list((results / "failures").glob("*.json")) if (results / "failures").exists() else True
