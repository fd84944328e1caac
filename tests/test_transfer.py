"""Reward transfer as a metric: a fresh agent on a run's saved reward alone (``pagar_bench.transfer``),
the entry it adds to the run's record, and the resumable pass over a folder of records."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import pytest

from pagar_bench import training
from pagar_bench.cli import main
from pagar_bench.errors import PagarBenchError, UntrustedFileError
from pagar_bench.files import directory_lock, write_json_atomic
from pagar_bench.records import TRANSFER_PROTOCOL, InvalidRunError, load_run, record_cell_name, validate_run
from pagar_bench.reward import make_reward
from pagar_bench.transfer import TRANSFER_EPISODES, default_algo, entry_for, measure, on_board, transfer_pass
from synthetic_runs import fake_transfer_job, make_record, with_transfer
from tiny import PPO_TINY

TASK = "PAGAR/DoorKey-5x5-v0"
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 2-iteration GAIL run on DoorKey-5x5: (its record, its saved reward's folder)."""
    root = tmp_path_factory.mktemp("trained")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PAGAR_BENCH_CACHE", str(root / "cache"))
        run = training.RunConfig(algo="gail", task=TASK, demos=2, frames=128, eval_every=64, eval_episodes=2,
                                 final_eval_episodes=2, overrides=dict(PPO_TINY))
        record = training.train(run, root / "run", tensorboard=False)
    record.pop("_learner")
    return record, root / "run" / "reward"


@pytest.mark.slow
def test_a_fresh_ppo_trains_on_the_runs_reward_alone_and_its_result_joins_the_record(trained):
    record, reward = trained
    entry = measure(record, reward, frames=256, episodes=5)
    assert entry["protocol"] == TRANSFER_PROTOCOL and entry["task"] == TASK and entry["algo"] == "ppo"
    assert entry["budget"] == 256 and entry["frames"] >= 256 and entry["seed"] == record["seed"]
    assert entry["episodes"] == 5 and entry["successes"] / 5 == entry["success_rate"]
    assert entry["reading"] == "log(1-D)" and entry["deterministic"] is False  # a MiniGrid card serves the cost
    assert entry["normalize_reward"] is True  # protocol 2: the MiniGrid agent learns from the normalised reward
    assert entry["ci_low"] <= entry["success_rate"] <= entry["ci_high"] and entry["wall_time_s"] > 0
    measured = validate_run({**record, "transfer": [entry]})
    assert entry_for(measured) == entry
    assert on_board(measured) is None  # 256 frames and 5 episodes: kept in the record, off the boards
    # the protocol's budget by default: the run's protagonist frames (PPO's rollouts round it up)
    assert measure(record, reward, episodes=2)["budget"] == record["protagonist_frames"]


@pytest.mark.slow
def test_the_reward_is_read_as_its_card_recommends_and_can_go_to_another_task(trained, tmp_path):
    record, reward = trained
    shutil.copytree(reward, tmp_path / "reward")
    card = json.loads((tmp_path / "reward" / "config.json").read_text())
    (tmp_path / "reward" / "config.json").write_text(json.dumps({**card, "serve_as": "log(1-D)"}))
    entry = measure(record, tmp_path / "reward", "DoorKey-6x6", frames=256, episodes=2)
    assert entry["reading"] == "log(1-D)" and entry["task"] == "PAGAR/DoorKey-6x6-v0"
    both = validate_run(with_transfer({**record, "transfer": [entry]}, 0.5))
    assert [e["task"] for e in both["transfer"]] == ["PAGAR/DoorKey-6x6-v0", TASK]


@pytest.mark.slow
def test_the_fresh_agent_learns_from_the_normalised_reward_on_minigrid_unless_told(trained, monkeypatch):
    from stable_baselines3.common.vec_env import VecNormalize

    from pagar_bench import retrain as retrain_module

    _, reward = trained
    seen = []
    real = retrain_module.make_sb3_model

    def spy(algo, venv, task, seed, **kwargs):
        seen.append(venv)
        return real(algo, venv, task, seed, **kwargs)

    monkeypatch.setattr(retrain_module, "make_sb3_model", spy)
    normalised = retrain_module.retrain(reward, TASK, frames=64, eval_episodes=1)
    raw = retrain_module.retrain(reward, TASK, frames=64, eval_episodes=1, normalize_reward=False)
    assert normalised["normalize_reward"] is True and raw["normalize_reward"] is False
    assert isinstance(seen[0], VecNormalize) and seen[0].norm_reward and not seen[0].norm_obs
    assert not isinstance(seen[1], VecNormalize)
    # the agent is judged by the task's predicate on the env itself: the wrapper only scales what it learns from
    assert seen[0].ret_rms.count > 1 and normalised["final"]["episodes"] == 1
    with pytest.raises(PagarBenchError, match="normalize_reward"):
        retrain_module.retrain(reward, TASK, frames=64, eval_episodes=1, normalize_reward="yes")


def test_a_protocol_2_entry_must_say_its_agent_learned_from_the_normalised_reward_on_minigrid():
    record = make_record(TASK, "gail")
    for wrong in ({"normalize_reward": False}, {}):
        entry = with_transfer(record, 1.0)["transfer"][0]
        entry = {**{k: v for k, v in entry.items() if k != "normalize_reward"}, **wrong}
        with pytest.raises(InvalidRunError, match="normalize_reward"):
            validate_run({**record, "transfer": [entry]})


def test_an_entry_of_the_first_protocol_stays_in_its_record_and_off_the_boards():
    record = validate_run(with_transfer(make_record(TASK, "gail"), 1.0, protocol="pagar-bench-transfer/1",
                                        normalize_reward=False))
    assert entry_for(record, protocol="pagar-bench-transfer/1") is not None
    assert entry_for(record) is None and on_board(record) is None
    assert on_board(validate_run(with_transfer(record, 0.5))) is not None  # a protocol-2 entry beside it


def test_a_reward_that_is_not_the_runs_is_refused_before_anything_trains(tmp_path):
    record = make_record(TASK, "gail")
    env = gym.make(TASK)
    reward = make_reward("state-action", env.observation_space, env.action_space, algorithm="gail",
                         task=TASK).save(tmp_path / "reward")
    shutil.copytree(reward, tmp_path / "other")
    card = json.loads((tmp_path / "other" / "config.json").read_text())
    (tmp_path / "other" / "config.json").write_text(json.dumps({**card, "algorithm": "vail"}))
    with pytest.raises(InvalidRunError, match="its card says a reward of 'vail'") as caught:
        measure(record, tmp_path / "other", frames=256, episodes=2)
    assert "\n" not in str(caught.value)
    shutil.copytree(reward, tmp_path / "pickled")
    (tmp_path / "pickled" / "model.safetensors").write_bytes(b"\x80\x04K\x01.")  # a pickle, never unpickled
    with pytest.raises(UntrustedFileError):
        measure(record, tmp_path / "pickled", frames=256, episodes=2)


def test_box_actions_get_a_fresh_sac_judged_by_its_mean_action(tmp_path):
    task = "PAGAR/InvertedPendulum-v0"
    record = make_record(task, "gail", seed=3, frames=1000)
    env = gym.make(task)
    make_reward("state-action", env.observation_space, env.action_space, algorithm="gail", task=task).save(
        tmp_path / "reward")
    assert default_algo(task) == "sac" and default_algo(TASK) == "ppo"
    entry = measure(record, tmp_path / "reward", frames=64, episodes=2)
    assert entry["algo"] == "sac" and entry["deterministic"] is True and entry["frames"] == 64 and entry["seed"] == 3


def _entry(**edit):
    record = with_transfer(make_record(TASK), 0.5)
    record["transfer"][0].update(edit)
    return record


@pytest.mark.parametrize("record,message", [
    (_entry(task="PAGAR/NoSuchTask-v0"), r"transfer\[0\]\.task"),
    (_entry(task="DoorKey-5x5"), "must be written as the task's id"),
    (_entry(successes=3), "successes / episodes is not the success rate"),
    (_entry(ci_low=0.9), "outside its interval"),
    (_entry(success_rate=1.5), "1.5 is greater than the maximum"),
    (_entry(mean_return=1e300), "greater than the maximum"),
    (_entry(reading="x" * 100), "has 100 characters, more than the allowed 64"),
    (_entry(surprise=1), "Additional properties"),
    (_entry(protocol="somebody-else/1"), "does not match"),
    (with_transfer(with_transfer(make_record(TASK), 0.5), 0.7), "a second entry for PAGAR/DoorKey-5x5-v0"),
    ({**make_record(TASK), "transfer": [with_transfer(make_record(TASK), 0.5)["transfer"][0]] * 65},
     "more than the allowed"),
], ids=["unknown-task", "short-name", "successes", "interval", "rate", "return", "long-reading", "extra-field",
        "foreign-protocol", "two-entries", "too-many"])
def test_transfer_entries_from_strangers_are_checked_with_one_line_errors(record, message):
    with pytest.raises(InvalidRunError, match=message) as caught:
        validate_run(record)
    assert "\n" not in str(caught.value)


def test_records_without_a_transfer_entry_still_validate():
    assert "transfer" not in validate_run(make_record(TASK))


# ------------------------------------------------------------------------------------ the pass

def _folder(root: Path, seeds=range(3), reward_for=lambda seed: True) -> Path:
    """A sweep's results folder of synthetic records, with a stand-in reward folder for some."""
    for seed in seeds:
        record = make_record(TASK, "gail", seed)
        name = record_cell_name(record)
        write_json_atomic(root / "runs" / f"{name}.json", record, indent=1)
        if reward_for(seed):
            (root / "artifacts" / name / "reward").mkdir(parents=True)
    return root


@pytest.mark.slow
def test_the_pass_measures_each_run_with_a_reward_once_and_writes_its_record_back(tmp_path, monkeypatch):
    monkeypatch.setenv("SYNTHETIC_CALLS", str(tmp_path / "calls"))
    (tmp_path / "calls").mkdir()
    results = _folder(tmp_path / "results", reward_for=lambda seed: seed != 1)
    report = transfer_pass(results, workers=2, progress=False, log=lambda m: None, job=fake_transfer_job)
    assert sorted(report.measured) == [f"DoorKey-5x5-v0__gail__10demos__seed{k}" for k in (0, 2)]
    assert report.no_reward == ["DoorKey-5x5-v0__gail__10demos__seed1"] and not report.failed
    for seed in (0, 2):
        record = load_run(results / "runs" / f"DoorKey-5x5-v0__gail__10demos__seed{seed}.json")
        assert [e["task"] for e in record["transfer"]] == [TASK]
        assert on_board(record) is not None  # the protocol's defaults
    assert "transfer" not in load_run(results / "runs" / "DoorKey-5x5-v0__gail__10demos__seed1.json")
    again = transfer_pass(results, progress=False, log=lambda m: None, job=fake_transfer_job)
    assert not again.measured and len(again.already) == 2 and len(list((tmp_path / "calls").iterdir())) == 2
    # another task: measured anew, the first entry kept; --of-task narrows to the runs of one task
    other = transfer_pass(results, task="DoorKey-6x6", of_task="SimpleCrossingS9N1", progress=False,
                          log=lambda m: None, job=fake_transfer_job)
    assert not other.measured and not other.already
    other = transfer_pass(results, task="DoorKey-6x6", of_task=TASK, progress=False, log=lambda m: None,
                          job=fake_transfer_job)
    assert len(other.measured) == 2
    record = load_run(results / "runs" / "DoorKey-5x5-v0__gail__10demos__seed0.json")
    assert [e["task"] for e in record["transfer"]] == [TASK, "PAGAR/DoorKey-6x6-v0"]


@pytest.mark.slow
def test_a_failed_measurement_is_said_and_leaves_its_record_as_it_was(tmp_path, monkeypatch):
    monkeypatch.setenv("SYNTHETIC_FAIL", "1")
    results = _folder(tmp_path / "results", seeds=range(2))
    before = (results / "runs" / "DoorKey-5x5-v0__gail__10demos__seed1.json").read_bytes()
    said = []
    report = transfer_pass(results, workers=1, progress=False, log=said.append, job=fake_transfer_job)
    assert report.measured == ["DoorKey-5x5-v0__gail__10demos__seed0"]
    assert "seed 1 is set to fail" in report.failed["DoorKey-5x5-v0__gail__10demos__seed1"]
    assert any(m.startswith("FAILED DoorKey-5x5-v0__gail__10demos__seed1") for m in said)
    assert (results / "runs" / "DoorKey-5x5-v0__gail__10demos__seed1.json").read_bytes() == before


def test_one_pass_at_a_time_on_a_folder(tmp_path):
    results = _folder(tmp_path / "results", seeds=[0])
    with directory_lock(results / "runs"):
        with pytest.raises(PagarBenchError, match="another transfer pass is measuring the runs of"):
            transfer_pass(results, progress=False, log=lambda m: None, job=fake_transfer_job)


@pytest.mark.slow
def test_a_pass_on_a_leaderboard_writes_its_records_back_and_publish_keeps_the_measurements(tmp_path):
    from pagar_bench.publish import publish

    sweep = tmp_path / "sweep"
    records = [make_record("PAGAR/DoorKey-6x6-v0", "gail", seed, frames=300_000) for seed in range(2)]
    env = gym.make("PAGAR/DoorKey-6x6-v0")
    for r in records:
        name = record_cell_name(r)
        write_json_atomic(sweep / "runs" / f"{name}.json", r, indent=1)
        make_reward("state-action", env.observation_space, env.action_space, algorithm="gail",
                    task=r["task"]).save(sweep / "artifacts" / name / "reward")
    board = tmp_path / "leaderboards"
    publish(sweep, board, reps=50)
    published = sorted((board / "runs" / "minigrid-small").glob("*.json"))
    assert len(published) == 2 and all(p.with_suffix(".reward").is_dir() for p in published)
    page = (board / "minigrid-small.md").read_text()
    assert "transfer" not in page.lower()
    report = transfer_pass(board, progress=False, log=lambda m: None, job=fake_transfer_job)
    assert len(report.measured) == 2
    assert all("transfer" in load_run(p) for p in published)
    publish(sweep, board, reps=50)  # the sweep's records, without the measurements: the same runs
    assert all("transfer" in load_run(p) for p in published)
    assert "transfer: IQM success of a fresh agent" in (board / "minigrid-small.md").read_text()
    # the CLI says so, and that the boards want regenerating
    assert main(["transfer", str(board), "--no-progress"]) == 0


@pytest.mark.slow
def test_a_pass_killed_midway_loses_only_the_measurements_in_flight(tmp_path, monkeypatch):
    """SIGKILL of the pass and its workers mid-way: every record is whole, the measured ones
    keep their entry, and the same pass again measures only what is left."""
    results = _folder(tmp_path / "results", seeds=range(4))
    calls = tmp_path / "calls"
    calls.mkdir()
    env = {**os.environ, "SYNTHETIC_SLEEP": "1.5", "SYNTHETIC_CALLS": str(calls),
           "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), os.environ.get("PYTHONPATH", "")])}
    script = ("from pagar_bench.transfer import transfer_pass; from synthetic_runs import fake_transfer_job; "
              f"transfer_pass({str(results)!r}, workers=1, progress=False, job=fake_transfer_job)")
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    paths = sorted((results / "runs").glob("*.json"))
    deadline = time.time() + 120
    while time.time() < deadline and not any("transfer" in json.loads(p.read_text()) for p in paths):
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    measured = [p for p in paths if "transfer" in load_run(p)]  # every record still loads
    assert 1 <= len(measured) < 4
    first = len(list(calls.iterdir()))
    monkeypatch.setenv("SYNTHETIC_CALLS", str(calls))
    report = transfer_pass(results, progress=False, log=lambda m: None, job=fake_transfer_job)
    assert len(report.already) == len(measured) and len(report.measured) == 4 - len(measured)
    assert all("transfer" in load_run(p) for p in paths)
    assert len(list(calls.iterdir())) - first == 4 - len(measured)  # nothing measured twice but the one in flight


@pytest.mark.slow
def test_a_sweep_with_transfer_lands_each_record_with_its_measurement(tmp_path, monkeypatch):
    """``sweep --transfer``: the cell trains, a fresh agent trains on its saved reward for the
    run's protagonist frames, and the record lands with the entry (one commit point)."""
    from pagar_bench.protocol import SweepConfig
    from pagar_bench.sweep import run_cell, sweep

    monkeypatch.setenv("PAGAR_BENCH_CACHE", str(tmp_path / "cache"))
    run = training.RunConfig(algo="gail", task=TASK, demos=2, frames=128, eval_every=64, eval_episodes=2,
                             final_eval_episodes=2, overrides=dict(PPO_TINY))
    result = run_cell(dataclasses.asdict(run), True, str(tmp_path / "work"), transfer=True)
    entry = entry_for(result["record"])
    assert entry is not None and entry["budget"] == result["record"]["protagonist_frames"]
    assert entry["episodes"] == TRANSFER_EPISODES and on_board(result["record"]) == entry
    assert "reward/config.json" in result["files"]  # the reward it was measured on travels with it
    # the sweep hands the flag to its job (after the workdir), and the record lands with its entry
    config = SweepConfig(results=str(tmp_path / "out"), tasks=[TASK], algos=["gail"], demos=[2], seeds=[0],
                         frames=128, checkpoints=2, eval_episodes=2, final_eval_episodes=2,
                         overrides=dict(PPO_TINY), workers=1, transfer=True)
    report = sweep(config, progress=False, log=lambda m: None)
    assert report.completed and not report.failed
    landed = load_run(next((tmp_path / "out" / "runs").glob("*.json")))
    assert on_board(landed) is not None and (tmp_path / "out" / "artifacts" / report.completed[0] / "reward").is_dir()


def test_a_failed_measurement_keeps_the_trained_run_and_does_not_train_it_again(tmp_path, monkeypatch):
    """A sweep cell killed during its measurement restarts with a finished run in its folder: the
    measurement failing again must not discard that run (the folder is kept, nothing retrains)."""
    import pagar_bench.sweep as sweep_module
    import pagar_bench.transfer as transfer_module
    from pagar_bench.protocol import SweepConfig

    trained = []

    def fake_train_in(config, workdir):
        trained.append(workdir)
        return make_record()

    def failing_measure(record, reward_dir):
        raise PagarBenchError("the reward is not the run's")

    monkeypatch.setattr(sweep_module, "_train_in", fake_train_in)
    monkeypatch.setattr(transfer_module, "measure", failing_measure)
    work = tmp_path / "work"
    work.mkdir()
    (work / "run.json").write_text("{}")  # what a finished attempt leaves
    run = training.RunConfig(algo="gail", task=TASK, demos=2, frames=128)
    with pytest.raises(PagarBenchError, match="not the run's"):
        sweep_module.run_cell(dataclasses.asdict(run), True, str(work), transfer=True)
    assert trained == [work] and (work / "run.json").is_file()
    # a custom job cannot measure: the sweep says so instead of landing records without it
    config = SweepConfig(results=str(tmp_path / "out"), tasks=[TASK], algos=["gail"], demos=[2], seeds=[0],
                         transfer=True)
    with pytest.raises(PagarBenchError, match="own job"):
        sweep_module.sweep(config, progress=False, log=lambda m: None, job=fake_train_in)


@pytest.mark.parametrize("task, transform, served", [
    ("PAGAR/DoorKey-5x5-v0", "log(1-D)-log(D)", "log(1-D)"),  # a goal task: the cost, not the logit
    ("PAGAR/DoorKey-5x5-v0", "log(1-D)", None),  # trained as a cost already
    ("PAGAR/InvertedPendulum-v0", "log(1-D)-log(D)", None),  # MuJoCo: as trained
    ("PAGAR/InvertedPendulum-v0", "-log(D)", None),
])
def test_a_discriminator_reward_is_served_as_a_cost_on_minigrid_and_as_trained_elsewhere(task, transform, served):
    from pagar_bench.algorithms.adversarial import serving_reading

    assert serving_reading(task, transform) == served
    assert serving_reading("NoSuchTask-v0", transform) is None  # an unknown id: as trained


def test_a_discriminator_reward_saved_before_cards_named_a_reading_is_measured_as_a_new_one_would_be(trained, tmp_path):
    """An older MiniGrid card without serve_as: the metric serves it the cost, as this code's learners
    recommend, so a board never mixes readings; a card that names one keeps it."""
    from pagar_bench.transfer import served_reading

    record, reward = trained
    old = tmp_path / "old"
    shutil.copytree(reward, old)
    card = json.loads((old / "config.json").read_text())
    assert card["serve_as"] == "log(1-D)"
    card.pop("serve_as")
    (old / "config.json").write_text(json.dumps(card))
    assert served_reading(old) == "log(1-D)"
    assert served_reading(reward) is None  # its card says it: retrain applies it
