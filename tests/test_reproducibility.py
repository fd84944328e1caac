"""Reproducibility: the same config and seed on the same machine give the same run record.

For every algorithm a tiny run (a couple of thousand frames on
DoorKey-5x5) is trained, then trained again from nothing but its own record
(``RunConfig(**record["run"])``): the two records must be equal in every field but the
ones that measure the machine rather than the run (wall times, peak memory, load
average). Equal means equal - the learning curve, the final evaluation, frame and
iteration counts, warnings, the full learner config, the demonstrations' fingerprint -
not "close": every source of randomness is seeded (torch and numpy from the run seed,
episode seeds from disjoint ranges, a ``torch.Generator`` per learner, one torch thread),
so any difference is a bug.

One run is also reproduced from the command line the record carries
(``record["reproduce"]["command"]``) in a fresh interpreter with another
``PYTHONHASHSEED``: the command is complete, and nothing depends on the process (hash
order, import order, a warm cache).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from pagar_bench import training
from pagar_bench.algorithms import ALGORITHMS, learner_class
from digests import learner_digest
from script_modules import load_script
from tiny import tiny

TASK = "PAGAR/DoorKey-5x5-v0"
BUDGETS = {  # (frames, overrides): the tiny settings a little longer, every loss term exercised, seconds each
    "pagar-gail": (768, tiny("pagar-gail", epochs=2, reward_steps=2)),
    "pagar-vail": (768, tiny("pagar-vail", epochs=2, reward_steps=2)),
    "pagar-firl": (768, tiny("pagar-firl", epochs=2)),  # each reward step fits f-IRL's classifier 20 times
    "gail": (768, tiny("gail", epochs=2, reward_steps=2)),
    "vail": (768, tiny("vail", epochs=2, reward_steps=2)),
    "airl": (768, tiny("airl", epochs=2, reward_steps=2)),
    "pagar-airl": (768, tiny("pagar-airl", epochs=2, reward_steps=2)),
    "f-irl": (768, tiny("f-irl", epochs=2, reward_steps=2, classifier_steps=4, classifier_batch=64)),
    "iq-learn": (384, tiny("iq-learn", learning_starts=128, iteration_frames=64)),
}
# evaluation dominates these runs (an untrained policy plays to the 250-step horizon), so
# the curve has three points: frame 0, the middle and the end
#: what measures the machine, not the run; and the checkout's state (commit, uncommitted
#: edits), which other people's work can change between two runs of one test (the code in
#: memory does not change)
MACHINE_FIELDS = {"wall_time_s", "peak_memory_mb", "host", "git_commit", "git_dirty"}


def _run(algo: str) -> training.RunConfig:
    frames, overrides = BUDGETS[algo]
    return training.RunConfig(algo=algo, task=TASK, demos=3, frames=frames, seed=7, eval_every=frames // 2,
                              eval_episodes=3, final_eval_episodes=6, overrides=overrides)


def _comparable(record: dict) -> dict:
    """The record without what measures the machine (wall times, memory, load)."""
    out = {k: v for k, v in record.items() if k not in MACHINE_FIELDS and k != "_learner"}
    out["curve"] = [{k: v for k, v in p.items() if k != "wall_time_s"} for p in record["curve"]]
    return json.loads(json.dumps(out))


def test_the_budgets_cover_every_registered_algorithm():
    assert sorted(BUDGETS) == sorted(ALGORITHMS)  # a new learner needs its tiny budget here


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(BUDGETS))
def test_the_same_config_and_seed_give_the_same_record(algo):
    first = training.train(_run(algo), tensorboard=False)
    again = training.train(training.RunConfig(**first["run"]), tensorboard=False)  # from the record alone
    a, b = _comparable(first), _comparable(again)
    assert a["curve"] == b["curve"]
    assert a["final"] == b["final"]
    assert a == b, sorted(k for k in a if a[k] != b.get(k))
    # the run really learned something that could differ: rewards moved, episodes were scored.
    # The tiny runs' curves are all zeros alike, so the last iteration's losses and the reward's
    # weights are what shows the two runs trained the same weights
    assert first["iterations"] > 1 and len(first["curve"]) == 3 and first["final"]["episodes"] == 6
    assert first["_learner"].metrics == again["_learner"].metrics
    assert learner_digest(first["_learner"]) == learner_digest(again["_learner"])


@pytest.mark.slow
def test_another_seed_gives_another_record():
    run = _run("gail")
    first = training.train(run, tensorboard=False)
    other = training.train(training.RunConfig(**{**first["run"], "seed": 8}), tensorboard=False)
    # the comparison above is not vacuous: another seed trains other weights (the tiny runs'
    # curves are all zeros alike, so the losses of the last iteration are what tells them apart)
    assert first["_learner"].metrics != other["_learner"].metrics
    assert learner_digest(first["_learner"]) != learner_digest(other["_learner"])


@pytest.mark.slow
def test_a_run_on_successful_demonstrations_records_the_seeds_they_passed_over():
    record = training.train(dataclasses.replace(_run("gail"), demo_quality="successful"), tensorboard=False)
    assert record["demos"]["quality"] == "successful" and record["demos"]["passed_over_seeds"] == []  # never fails
    from pagar_bench.records import InvalidRunError, validate_run

    valid = _comparable(record)
    validate_run({**valid, "demos": {**valid["demos"], "passed_over_seeds": [2_000_000_001]}})
    with pytest.raises(InvalidRunError, match="passed_over_seeds"):
        validate_run({**valid, "demos": {**valid["demos"], "passed_over_seeds": [-1]}})
    assert "passed_over_seeds" not in training.train(_run("gail"), tensorboard=False)["demos"]


@pytest.mark.slow
def test_the_record_says_everything_needed_to_reproduce_it_and_its_command_does_in_a_fresh_process(tmp_path):
    record = training.train(_run("pagar-gail"), tensorboard=False)
    assert record["demos"]["fingerprint"].startswith("sha256:") and len(record["demos"]["fingerprint"]) == 71
    assert record["reproduce"]["torch_threads"] == 1
    assert record["learner_config"]["n_envs"] == 2 and record["learner_config"]["irl"] == "gail"  # the full config
    assert record["run"]["overrides"] == BUDGETS["pagar-gail"][1]
    for key in ("versions", "git_commit", "seed", "eval", "learner_config", "run"):
        assert key in record
    assert {"torch", "numpy", "gymnasium", "minigrid", "stable-baselines3"} <= set(record["versions"])
    from pagar_bench.provenance import git_dirty
    from pagar_bench.records import InvalidRunError, validate_run

    assert record["status"] == "finished" and record["resumes"] == []
    # None outside a git checkout (an sdist, no git, a repository git will not read); the
    # checkout's state itself may change under a test run, so only its type is pinned
    assert record["git_dirty"] in (True, False, None) and (record["git_dirty"] is None) == (git_dirty() is None)
    validate_run(json.loads(json.dumps({k: v for k, v in record.items() if k != "_learner"})))  # as train wrote it
    valid = _comparable(record)
    for bad in ({"git_dirty": "no"}, {"status": "done"}, {"status": "diverged"}, {"resumes": [{"frames": 5, "wall_time_s": 1.0, "x": 1}]},
                {"reproduce": {**valid["reproduce"], "torch_threads": 0}}, {"error": 3}):
        with pytest.raises(InvalidRunError, match=next(iter(bad))):
            validate_run({**valid, **bad})
    command = shlex.split(record["reproduce"]["command"])
    assert command[:2] == ["pagar-bench", "train"] and "--out" not in command
    env = dict(os.environ, PYTHONHASHSEED="12345", OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-m", "pagar_bench", *command[1:], "--out", str(tmp_path / "again"),
                          "--no-progress"], capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    again = json.loads((tmp_path / "again" / "run.json").read_text())
    a, b = _comparable(again), _comparable(record)
    assert a == b, sorted(k for k in a if a[k] != b.get(k))


@pytest.mark.parametrize("task, deterministic", [("PAGAR/InvertedPendulum-v0", True), (TASK, False)])
def test_the_final_episodes_are_played_once_with_the_mean_action_and_drawn_again_when_sampled(task, deterministic,
                                                                                               monkeypatch):
    played = []
    real = training.evaluate
    monkeypatch.setattr(training, "evaluate", lambda *a, **k: played.append(k["episodes"]) or real(*a, **k))
    run = training.RunConfig(algo="gail", task=task, demos=2, frames=256, seed=7, eval_every=128, eval_episodes=2,
                             final_eval_episodes=5, overrides=tiny("gail", n_steps=64))
    record = training.train(run, tensorboard=False)
    assert record["eval"]["deterministic"] is deterministic
    last = record["curve"][-1]
    assert last["frames"] == record["frames"] and last["episodes"] == record["final"]["episodes"] == 5
    if deterministic:  # the last curve point's evaluation is the final verdict: played once
        assert played == [2, 2, 5]
        assert (last["success_rate"], last["mean_return"]) == (record["final"]["success_rate"],
                                                               record["final"]["mean_return"])
    else:  # sampled actions: the final verdict is an independent draw of the same episodes
        assert played == [2, 2, 5, 5]


GOLDEN = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "equivalence" / "1792b2c.json"


@pytest.mark.slow
@pytest.mark.parametrize("algo, task", [("pagar-gail", "PAGAR/InvertedPendulum-v0"), ("iq-learn", TASK)])
def test_a_run_gives_the_record_the_code_gave_before_it_was_restructured(algo, task):
    """The records of ``benchmarks/equivalence.py`` at 1792b2c, before the learners were recomposed
    and evaluation made cheaper: the same bytes (machine fields aside). A change that means to
    change a number regenerates that file with the command in its module docstring."""
    golden = next(r for r in json.loads(GOLDEN.read_text())["runs"]
                  if (r["algo"], r["task"], r["overrides"]) == (algo, task, {}))
    equivalence = load_script("benchmarks/equivalence.py")
    run = training.RunConfig(**golden["record"]["run"])
    record = training.train(run, tensorboard=False)
    learner = record.pop("_learner")
    ours = {k: v for k, v in record.items() if k not in equivalence.MACHINE_FIELDS}
    ours["curve"] = [{k: v for k, v in p.items() if k != "wall_time_s"} for p in record["curve"]]
    # settings added since, at the value the golden runs had (the learner config's ADDED_FIELDS)
    added = getattr(learner_class(algo).Config, "ADDED_FIELDS", {})
    ours["learner_config"] = {k: v for k, v in ours["learner_config"].items()
                              if k in golden["record"]["learner_config"] or added.get(k, object()) != v}
    assert json.loads(json.dumps(ours)) == golden["record"]
    from pagar_bench.algorithms.persistence import weights_digest

    assert weights_digest(learner) == golden["weights"]
