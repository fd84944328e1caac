import json
import subprocess
import sys

import pytest

from pagar_bench.cli import build_parser, main
from pagar_bench.errors import PagarBenchError

SUBCOMMANDS = ["tasks", "demos", "evaluate", "train", "retrain", "demo"]


def test_every_subcommand_has_help(capsys):
    parser = build_parser()
    names = set(parser._subparsers._group_actions[0].choices)
    assert set(SUBCOMMANDS) <= names
    for name in names:
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0
        assert "usage: pagar-bench " + name in capsys.readouterr().out


def test_version_prints_the_package_version(capsys):
    from pagar_bench import __version__

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"pagar-bench {__version__}"


def test_tasks_lists_the_suite_with_predicate_threshold_and_expert(capsys):
    assert main(["tasks", "--json"]) == 0
    rows = {r["id"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["PAGAR/DoorKey-6x6-v0"]["expert"] == "minigrid-planner"
    assert rows["PAGAR/InvertedPendulum-v0"]["horizon"] == 1000
    assert all({"success", "acceptance", "family", "horizon"} <= set(r) for r in rows.values())
    assert main(["tasks"]) == 0
    table = capsys.readouterr().out
    assert "PAGAR/FourRooms-v0" in table and "success predicate" in table


def test_bad_input_prints_one_line_and_exits_2(capsys):
    assert main(["evaluate", "PAGAR/DorKey-6x6-v0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "did you mean PAGAR/DoorKey-6x6-v0" in err
    assert main(["train", "--algo", "gail", "--task", "DoorKey-5x5", "--set", "nope=1"]) == 2
    assert "no option 'nope'" in capsys.readouterr().err


def test_evaluate_prints_the_acceptance_verdict(capsys):
    assert main(["evaluate", "PAGAR/DoorKey-5x5-v0", "--policy", "expert", "--episodes", "5"]) == 0
    assert "success 1.000" in capsys.readouterr().out


def test_console_script_module_entry_runs():
    out = subprocess.run([sys.executable, "-m", "pagar_bench", "tasks"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "PAGAR/DoorKey-5x5-v0" in out.stdout


def test_train_writes_a_complete_run_record_and_retrain_uses_its_reward(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--algo", "gail", "--task", "PAGAR/DoorKey-5x5-v0", "--demos", "2", "--frames", "128",
                 "--eval-every", "64", "--eval-episodes", "2", "--final-eval-episodes", "3", "--set", "n_envs=2",
                 "--set", "n_steps=32", "--set", "minibatch_size=32", "--out", str(out), "--no-progress"]) == 0
    record = json.loads((out / "run.json").read_text())
    assert record["frames"] == 128 and record["protagonist_frames"] == 128
    assert [p["frames"] for p in record["curve"]] == [0, 64, 128]
    assert record["final"]["episodes"] == 3 and 0.0 <= record["final"]["success_rate"] <= 1.0
    for key in ("learner_config", "versions", "wall_time_s", "peak_memory_mb", "git_commit", "demos", "seed"):
        assert key in record
    assert (out / "reward" / "model.safetensors").is_file() and (out / "learner" / "learner.json").is_file()
    capsys.readouterr()
    assert main(["retrain", "--reward", str(out / "reward"), "--task", "PAGAR/DoorKey-5x5-v0", "--algo", "a2c",
                 "--frames", "64", "--eval-episodes", "2", "--no-progress"]) == 0
    assert "a2c retrained on the gail reward" in capsys.readouterr().out
    # a reward of other spaces is refused with a clear message
    assert main(["retrain", "--reward", str(out / "reward"), "--task", "PAGAR/InvertedPendulum-v0", "--algo", "sac",
                 "--frames", "64", "--no-progress"]) == 2
    assert "observation space" in capsys.readouterr().err


def test_retrain_can_read_a_discriminator_as_a_cost(tmp_path):
    import torch

    from pagar_bench.algorithms.gail import GAIL
    from pagar_bench.retrain import retrain

    learner = GAIL("PAGAR/DoorKey-5x5-v0", demos=2, seed=0, n_envs=2, n_steps=32, minibatch_size=32)
    learner.reward.save(tmp_path / "reward")
    record = retrain(tmp_path / "reward", "PAGAR/DoorKey-5x5-v0", algo="a2c", frames=32, eval_episodes=2,
                     transform="log(1-D)", out=tmp_path / "again")
    assert record["transform"] == "log(1-D)"
    assert json.loads((tmp_path / "again" / "retrain.json").read_text())["transform"] == "log(1-D)"
    # the cost reading is log(1 - D) = -softplus(logit): never positive
    from pagar_bench.reward import LearnedReward

    reward = LearnedReward.load(tmp_path / "reward")
    reward.transform = "log(1-D)"
    obs = torch.randint(0, 5, (64, 7, 7, 3), dtype=torch.uint8)
    actions = torch.randint(0, 7, (64,))
    with torch.no_grad():
        r = reward(obs, actions)
        torch.testing.assert_close(r, -torch.nn.functional.softplus(reward.logits(obs, actions)))
    assert bool((r <= 0).all())
    with pytest.raises(PagarBenchError, match="unknown transform"):
        retrain(tmp_path / "reward", "PAGAR/DoorKey-5x5-v0", algo="a2c", frames=32, transform="exp(D)")


def test_retrain_reads_as_trained_or_another_way_but_not_both(capsys):
    from pagar_bench.cli import build_parser

    args = build_parser().parse_args(["retrain", "--reward", "r", "--task", "DoorKey-5x5", "--as-trained"])
    assert args.as_trained and args.transform is None
    with pytest.raises(SystemExit):
        build_parser().parse_args(["retrain", "--reward", "r", "--task", "DoorKey-5x5", "--as-trained",
                                   "--transform", "log(1-D)"])
    assert "not allowed with argument" in capsys.readouterr().err


def test_transfer_on_a_folder_without_rewards_measures_nothing_and_says_so(tmp_path, capsys):
    from pagar_bench.files import write_json_atomic
    from synthetic_runs import make_record

    write_json_atomic(tmp_path / "runs" / "DoorKey-5x5-v0__gail__10demos__seed0.json", make_record(), indent=1)
    assert main(["transfer", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "0 run(s) to measure on each run's own task (0 done, 1 without a saved reward)" in out
    assert "transfer: 0 run(s) measured this time, 0 measured before, 1 without a saved reward" in out
