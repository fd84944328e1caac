"""Sweeps: the grid, resuming after kill -9, damaged results, dead workers, failures, Ray."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pagar_bench.errors import PagarBenchError
from pagar_bench.publish import publish
from pagar_bench.records import cell_name, load_run
from pagar_bench.protocol import SweepConfig, grid, parse_int_list
from pagar_bench.store import is_published
from pagar_bench.sweep import eta_seconds, plan, sweep
from synthetic_runs import fake_job, make_record

TASK = "PAGAR/DoorKey-5x5-v0"


def _config(results, **kw):
    base = dict(results=str(results), tasks=[TASK], algos=["gail", "pagar-gail"], demos=[2], seeds=[0, 1],
                frames=256, checkpoints=2, eval_episodes=2, final_eval_episodes=4, workers=2)
    base.update(kw)
    return SweepConfig(**base)


def _snapshot(folder: Path) -> dict:
    return {p.name: (p.read_bytes(), p.stat().st_ino, p.stat().st_mtime_ns) for p in sorted(folder.glob("*.json"))}


def test_int_lists_take_ranges_and_lists():
    assert parse_int_list("0-3") == [0, 1, 2, 3]
    assert parse_int_list("1,10") == [1, 10]
    assert parse_int_list("0,3,5-7,3") == [0, 3, 5, 6, 7]
    for bad in ("", "a", "3-1", "-1", "1,,2"):
        with pytest.raises(PagarBenchError, match="0-9 or 1,10"):
            parse_int_list(bad)


def test_grid_is_seed_major_with_deterministic_names_and_the_suites_settings(tmp_path):
    cells = grid(SweepConfig(results=str(tmp_path), suite="smoke"))
    assert [c.name for c in cells] == [
        "DoorKey-5x5-v0__gail__2demos__seed0", "DoorKey-5x5-v0__pagar-gail__2demos__seed0",
        "DoorKey-5x5-v0__gail__2demos__seed1", "DoorKey-5x5-v0__pagar-gail__2demos__seed1"]
    run = cells[1].run
    assert (run.task, run.frames, run.eval_every, run.eval_episodes, run.final_eval_episodes) == (TASK, 256, 128, 2, 4)
    assert run.overrides["n_envs"] == 2 and run.overrides["n_steps"] == 32
    # short task names are canonicalised; a paper-suite budget comes from the suite
    minigrid = grid(SweepConfig(results=str(tmp_path), suite="minigrid", tasks=["DoorKey-6x6"], algos=["gail"],
                                demos=[1], seeds=[0]))
    assert [c.name for c in minigrid] == ["DoorKey-6x6-v0__gail__1demos__seed0"]
    assert minigrid[0].run.frames == 600_000 and minigrid[0].run.eval_every == 50_000
    with pytest.raises(PagarBenchError, match="needs tasks and algorithms"):
        grid(SweepConfig(results=str(tmp_path)))
    with pytest.raises(PagarBenchError, match="unknown algorithm"):
        grid(_config(tmp_path, algos=["gial"]))
    with pytest.raises(PagarBenchError, match=r"seeds must be in \[0, 9999\]"):
        grid(_config(tmp_path, seeds=[10_000]))
    with pytest.raises(PagarBenchError, match="no algorithm of this sweep has the option"):
        grid(_config(tmp_path, overrides={"nope": 1}))


def test_sweep_runs_missing_cells_only_and_never_touches_finished_ones(tmp_path):
    report = sweep(_config(tmp_path), progress=False, log=lambda m: None, job=fake_job)
    assert report.total == 4 and len(report.completed) == 4 and not report.failed
    runs = tmp_path / "runs"
    before = _snapshot(runs)
    assert sorted(before) == sorted(f"{c.name}.json" for c in grid(_config(tmp_path)))
    assert (tmp_path / "artifacts" / "DoorKey-5x5-v0__gail__2demos__seed1" / "learner" / "learner.json").read_bytes() == b"{}"
    # a bigger grid over the same folder runs just the new cells
    report = sweep(_config(tmp_path, seeds=[0, 1, 2]), progress=False, log=lambda m: None, job=fake_job)
    assert report.already_done == 4 and sorted(report.completed) == [
        "DoorKey-5x5-v0__gail__2demos__seed2", "DoorKey-5x5-v0__pagar-gail__2demos__seed2"]
    after = _snapshot(runs)
    assert all(after[name] == before[name] for name in before)  # same bytes, same inode, same mtime
    assert load_run(runs / "DoorKey-5x5-v0__gail__2demos__seed2.json")["final"]["success_rate"] == 0.5


def test_damaged_results_are_moved_aside_and_rerun(tmp_path):
    sweep(_config(tmp_path), progress=False, log=lambda m: None, job=fake_job)
    runs = tmp_path / "runs"
    names = sorted(p.name for p in runs.glob("*.json"))
    truncated, bad_value, wrong_cell, wrong_schema = (runs / n for n in names)
    truncated.write_bytes(truncated.read_bytes()[:300])
    record = json.loads(bad_value.read_text())
    record["final"]["success_rate"] = 1.5
    bad_value.write_text(json.dumps(record))
    wrong_cell.write_bytes(wrong_schema.read_bytes())
    record = json.loads(wrong_schema.read_text())
    record["schema"] = "pagar-bench-run/0"
    wrong_schema.write_text(json.dumps(record))
    (runs / ".leftover.json.abc.tmp").write_text("{")  # what an interrupted atomic write leaves
    todo, done, damaged = plan(tmp_path, grid(_config(tmp_path)), log=lambda m: None, move=False)
    assert len(todo) == 4 and not done and len(damaged) == 4
    messages = []
    report = sweep(_config(tmp_path), progress=False, log=messages.append, job=fake_job)
    assert len(report.quarantined) == 4 and len(report.completed) == 4
    assert len(list((tmp_path / "corrupt").glob("*.json"))) == 4  # kept, not deleted
    assert any("not valid JSON" in m for m in messages) and any("greater than the maximum" in m for m in messages)
    assert not list(runs.glob(".*"))
    for name in names:
        assert load_run(runs / name)["final"]["success_rate"] in (0.0, 0.25)


def test_a_finished_run_made_with_other_settings_is_never_overwritten(tmp_path):
    sweep(_config(tmp_path), progress=False, log=lambda m: None, job=fake_job)
    before = _snapshot(tmp_path / "runs")
    with pytest.raises(PagarBenchError, match=r"4 finished run\(s\).*frames=256 \(this sweep: 512\).*another --results"):
        sweep(_config(tmp_path, frames=512), progress=False, log=lambda m: None, job=fake_job)
    assert _snapshot(tmp_path / "runs") == before


def test_a_run_made_before_a_learner_default_changed_is_another_experiment(tmp_path):
    """A record's resolved learner config is compared with what the cell would train with
    now (defaults for the task plus the run's overrides): a tuned default makes the old
    record a conflict, not a finished cell."""
    import dataclasses

    from pagar_bench.algorithms import learner_class
    from pagar_bench.tasks import spec

    sweep(_config(tmp_path), progress=False, log=lambda m: None, job=fake_job)
    runs = tmp_path / "runs"
    for path in sorted(runs.glob("*.json")):  # the synthetic records carry the current resolved config
        record = json.loads(path.read_text())
        config = learner_class(record["algo"]).default_config(spec(TASK))
        record["learner_config"] = json.loads(json.dumps(dataclasses.asdict(config)))
        path.write_text(json.dumps(record))
    sweep(_config(tmp_path), progress=False, log=lambda m: None, job=fake_job)  # all done, nothing to redo
    old = runs / f"{cell_name(TASK, 'pagar-gail', 2, 1)}.json"
    record = json.loads(old.read_text())
    record["learner_config"]["c_max"] = 100.0
    record["learner_config"].pop("c_min")  # a field an older record lacks is not compared
    old.write_text(json.dumps(record))
    before = _snapshot(runs)
    with pytest.raises(PagarBenchError, match=r"1 finished run\(s\).*learner.c_max=100.0 \(this sweep: 0.1\)"):
        sweep(_config(tmp_path), progress=False, log=lambda m: None, job=fake_job)
    assert _snapshot(runs) == before
    # a field added since: a record without it had the value ADDED_FIELDS names; a conflict
    # exactly when today's default differs from that
    from pagar_bench.algorithms.pagar import PAGARConfig

    now = PAGARConfig().reward_first
    record["learner_config"]["c_max"] = 0.1
    record["learner_config"].pop("reward_first")
    old.write_text(json.dumps(record))
    before = _snapshot(runs)
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(PAGARConfig.ADDED_FIELDS, "reward_first", not now)
        with pytest.raises(PagarBenchError, match=rf"learner.reward_first={not now} \(this sweep: {now}\)"):
            sweep(_config(tmp_path), progress=False, log=lambda m: None, job=fake_job)
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(PAGARConfig.ADDED_FIELDS, "reward_first", now)
        sweep(_config(tmp_path), progress=False, log=lambda m: None, job=fake_job)  # all done
    assert _snapshot(runs) == before


@pytest.mark.slow
def test_a_checkpoint_made_before_a_learner_default_changed_is_discarded_not_resumed(tmp_path):
    """A killed run's checkpoint holds its learner config; if a default changed since, going
    on from it would land a record the next plan() refuses: the sweep starts that run over."""
    import dataclasses

    from pagar_bench.algorithms import learner_class
    from pagar_bench.sweep import _stale_checkpoint
    from pagar_bench.tasks import spec

    name = cell_name(TASK, "gail", 2, 0)
    workdir = tmp_path / "partial" / name
    (workdir / "checkpoint" / "learner").mkdir(parents=True)
    config = json.loads(json.dumps(dataclasses.asdict(learner_class("gail").default_config(spec(TASK)))))
    config["normalize_reward"] = not config["normalize_reward"]
    (workdir / "checkpoint" / "learner" / "learner.json").write_text(json.dumps({"config": config}))
    (workdir / "checkpoint" / "state.json").write_text("{}")
    from pagar_bench.training import RunConfig

    wanted = RunConfig(algo="gail", task=TASK, demos=2, seed=0, frames=256)
    assert _stale_checkpoint(workdir, wanted) == {"learner.normalize_reward": (config["normalize_reward"],
                                                                               not config["normalize_reward"])}
    assert _stale_checkpoint(tmp_path / "nowhere", wanted) == {}
    lines = []
    sweep(_config(tmp_path, algos=["gail"], seeds=[0], workers=1), progress=False, log=lines.append)
    assert any(line.startswith(f"discard the checkpoint of {name}, made with other settings "
                               "(learner.normalize_reward=") for line in lines), lines
    assert not any(line.startswith("resume ") for line in lines)
    record = load_run(tmp_path / "runs" / f"{name}.json")
    assert record["learner_config"]["normalize_reward"] == (not config["normalize_reward"])
    assert record["resumes"] == []


def test_a_killed_worker_takes_only_its_run_which_is_retried(tmp_path, monkeypatch):
    monkeypatch.setenv("SYNTHETIC_KILL_ONCE", str(tmp_path / "markers"))
    (tmp_path / "markers").mkdir()
    messages = []
    report = sweep(_config(tmp_path / "out", seeds=[0]), progress=False, log=messages.append, job=fake_job)
    assert len(report.completed) == 2 and not report.failed
    assert sum("killed by signal 9" in m for m in messages) == 2
    assert len(list((tmp_path / "out" / "runs").glob("*.json"))) == 2


def test_a_failing_run_is_recorded_the_others_finish_and_the_next_start_retries_it(tmp_path, monkeypatch):
    monkeypatch.setenv("SYNTHETIC_FAIL", "pagar-gail")
    report = sweep(_config(tmp_path), progress=False, log=lambda m: None, job=fake_job)
    assert sorted(report.completed) == ["DoorKey-5x5-v0__gail__2demos__seed0", "DoorKey-5x5-v0__gail__2demos__seed1"]
    assert set(report.failed) == {"DoorKey-5x5-v0__pagar-gail__2demos__seed0", "DoorKey-5x5-v0__pagar-gail__2demos__seed1"}
    failure = json.loads((tmp_path / "failures" / "DoorKey-5x5-v0__pagar-gail__2demos__seed0.json").read_text())
    assert failure["error"] == "RuntimeError: pagar-gail is set to fail" and "Traceback" in failure["details"]
    monkeypatch.delenv("SYNTHETIC_FAIL")
    report = sweep(_config(tmp_path), progress=False, log=lambda m: None, job=fake_job)
    assert report.already_done == 2 and len(report.completed) == 2
    assert not list((tmp_path / "failures").glob("*.json"))


def test_two_sweeps_cannot_write_to_one_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("SYNTHETIC_SLEEP", "30")
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys; sys.path.insert(0, sys.argv[1]);"
        "from synthetic_runs import fake_job; from pagar_bench.protocol import SweepConfig; from pagar_bench.sweep import sweep;"
        f"sweep(SweepConfig(results=sys.argv[2], tasks=['{TASK}'], algos=['gail'], seeds=[0], frames=256,"
        " workers=1), progress=False, job=fake_job)"), str(Path(__file__).parent), str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.time() + 60
        while not (tmp_path / ".sweep.lock").exists() or not (tmp_path / ".sweep.lock").read_text().strip():
            assert time.time() < deadline and holder.poll() is None
            time.sleep(0.1)
        with pytest.raises(PagarBenchError, match=rf"another sweep \(pid {holder.pid}\) is writing to"):
            sweep(_config(tmp_path), progress=False, log=lambda m: None, job=fake_job)
    finally:
        holder.kill()
        holder.wait()


def test_eta_spreads_the_mean_run_time_over_the_workers():
    assert eta_seconds([], [1.0], 3, 2) is None
    # mean 10 s; two running for 4 s (6 s each to go), four left: (12 + 40) / 2 workers
    assert eta_seconds([8.0, 12.0], [4.0, 4.0], 4, 2) == pytest.approx(26.0)
    assert eta_seconds([10.0], [], 0, 2) == 0.0


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to find the workers")
def test_cli_sweep_killed_with_sigkill_midway_resumes_to_exactly_one_record_per_cell(tmp_path):
    """The real thing: `pagar-bench sweep --suite smoke` (real training), kill -9 of the
    driver once the first runs have landed, then the same command again."""
    results = tmp_path / "results"
    cmd = [sys.executable, "-m", "pagar_bench", "sweep", "--suite", "smoke", "--results",
           str(results), "--workers", "2"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    deadline = time.time() + 240
    runs = results / "runs"
    while not (runs.is_dir() and list(runs.glob("*.json"))):
        assert first.poll() is None, first.communicate()
        assert time.time() < deadline, "no run finished in 240 s"
        time.sleep(0.2)
    workers = _children(first.pid)
    os.kill(first.pid, signal.SIGKILL)
    first.wait()
    deadline = time.time() + 30  # the workers die with the driver (PR_SET_PDEATHSIG)
    while any(_alive(w) for w in workers):
        assert time.time() < deadline, f"orphaned workers {[w for w in workers if _alive(w)]}"
        time.sleep(0.1)
    # what the killed sweep left, read once no worker can write any more (a dying worker may
    # still land a record or a checkpoint between the driver's death and its own)
    finished = _snapshot(runs)
    checkpointed = sorted(p.parent.name for p in (results / "partial").glob("*/checkpoint"))
    assert 1 <= len(finished) < 4
    second = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert second.returncode == 0, second.stderr
    assert f"{len(finished)} done, {4 - len(finished)} to run" in second.stdout
    assert "running" in second.stderr and "left" in second.stderr and "ETA" in second.stderr  # the progress bar
    after = _snapshot(runs)
    assert sorted(after) == sorted(f"{cell_name(TASK, a, 2, s)}.json" for a in ("gail", "pagar-gail") for s in (0, 1))
    assert all(after[name] == finished[name] for name in finished)  # finished runs were not redone
    for name in after:
        record = load_run(runs / name)
        assert [p["frames"] for p in record["curve"]] == [0, 128, 256] and record["final"]["episodes"] == 4
        assert (results / "artifacts" / name.removesuffix(".json") / "reward" / "model.safetensors").is_file()
    assert not [p for p in runs.iterdir() if p.name.startswith(".")]
    for name in checkpointed:  # a run killed after a checkpoint went on from it
        assert f"resume {name} from its last checkpoint" in second.stdout
        assert len(load_run(runs / f"{name}.json")["resumes"]) == 1
        # its line says this sweep's share and, in brackets, the wall time its record counts
        done = next(line for line in second.stdout.splitlines() if line.startswith(f"done   {name}:"))
        assert done.endswith(" recorded in all, resumed)")
    assert not (results / "partial").exists() or not list((results / "partial").iterdir())
    third = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert third.returncode == 0 and "nothing to do" in third.stdout and _snapshot(runs) == after


@pytest.mark.slow
def test_ray_backend_runs_the_same_job_on_a_local_ray(tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed: pip install 'pagar-bench[ray]'")
    config = _config(tmp_path / "ray", seeds=[0], backend="ray")
    report = sweep(config, progress=False, log=lambda m: None)
    assert sorted(report.completed) == ["DoorKey-5x5-v0__gail__2demos__seed0", "DoorKey-5x5-v0__pagar-gail__2demos__seed0"]
    local = sweep(_config(tmp_path / "local", seeds=[0], algos=["gail"], workers=1), progress=False,
                  log=lambda m: None)
    assert local.completed == ["DoorKey-5x5-v0__gail__2demos__seed0"]
    by_ray = load_run(tmp_path / "ray" / "runs" / "DoorKey-5x5-v0__gail__2demos__seed0.json")
    by_pool = load_run(tmp_path / "local" / "runs" / "DoorKey-5x5-v0__gail__2demos__seed0.json")
    assert by_ray["final"] == by_pool["final"]  # the same run, whichever backend ran it
    assert [p["success_rate"] for p in by_ray["curve"]] == [p["success_rate"] for p in by_pool["curve"]]
    # the tiny run's success is 0 whatever it learned: the saved rewards show it trained the same weights
    reward = Path("artifacts", "DoorKey-5x5-v0__gail__2demos__seed0", "reward", "model.safetensors")
    assert (tmp_path / "ray" / reward).read_bytes() == (tmp_path / "local" / reward).read_bytes()
    assert (tmp_path / "ray" / "artifacts" / "DoorKey-5x5-v0__pagar-gail__2demos__seed0" / "learner").is_dir()


def test_synthetic_records_are_valid():
    from pagar_bench.records import validate_run

    validate_run(make_record(success=0.95))
    assert make_record(success=0.95)["final"]["acceptable"] is True


def test_cli_dry_run_lists_what_is_left_and_bad_flags_exit_2(tmp_path, capsys):
    from pagar_bench.cli import main

    sweep(_config(tmp_path, seeds=[0]), progress=False, log=lambda m: None, job=fake_job)
    args = ["sweep", "--tasks", "DoorKey-5x5", "--algos", "gail,pagar-gail", "--demos", "2", "--seeds", "0-1",
            "--frames", "256", "--checkpoints", "2", "--eval-episodes", "2", "--final-eval-episodes", "4",
            "--results", str(tmp_path), "--dry-run"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert out.splitlines() == ["missing  DoorKey-5x5-v0__gail__2demos__seed1 (256 frames)",
                                "missing  DoorKey-5x5-v0__pagar-gail__2demos__seed1 (256 frames)", "2 done, 2 to run"]
    assert main(args[:-1] + ["--set", "n_envs=two"]) == 2
    assert "--set n_envs: 'two' is not a valid int" in capsys.readouterr().err
    assert main(args[:-1] + ["--seeds", "x"]) == 2
    assert "bad --seeds list" in capsys.readouterr().err


def test_run_cell_discards_a_checkpoint_it_cannot_resume_and_reuses_a_finished_record(tmp_path):
    from pagar_bench.sweep import run_cell

    run = grid(SweepConfig(results=str(tmp_path), suite="smoke", seeds=[0], algos=["gail"]))[0].run
    workdir = tmp_path / "partial" / "cell"
    (workdir / "checkpoint").mkdir(parents=True)
    (workdir / "checkpoint" / "state.json").write_text("{ damaged")
    import dataclasses

    result = run_cell(dataclasses.asdict(run), True, str(workdir))
    assert result["record"]["frames"] == 256 and result["record"].get("resumes", []) == []
    assert "reward/model.safetensors" in result["files"]
    assert (workdir / "run.json").is_file() and not (workdir / "checkpoint").exists()
    again = run_cell(dataclasses.asdict(run), True, str(workdir))  # the driver died before committing it
    assert again["record"]["wall_time_s"] == result["record"]["wall_time_s"]  # returned, not retrained


def test_transfer_cells_learn_from_another_tasks_demonstrations():
    from pagar_bench.tasks.suites import suites_of

    cells = grid(SweepConfig(results="unused", suite="minigrid-transfer", algos=["gail"], seeds=[0]))
    assert {c.run.task for c in cells} == {"PAGAR/SimpleCrossingS9N2-v0", "PAGAR/SimpleCrossingS9N3-v0",
                                           "PAGAR/FourRooms-v0"}
    assert {c.run.demo_task for c in cells} == {"PAGAR/SimpleCrossingS9N1-v0"}
    assert all(c.name.endswith("__gail__10demos-of-SimpleCrossingS9N1-v0__seed0") for c in cells)
    # the board of a transfer run is the transfer suite; the same task and budget on its own demos is not
    assert suites_of("PAGAR/SimpleCrossingS9N2-v0", 2_000_000, "PAGAR/SimpleCrossingS9N1-v0") == ["minigrid-transfer"]
    assert suites_of("PAGAR/SimpleCrossingS9N2-v0", 2_000_000) == []
    # --demo-task overrides: every task of the sweep learns from it
    (cell,) = grid(SweepConfig(results="unused", tasks=["DoorKey-8x8"], algos=["gail"], seeds=[1], frames=1000,
                               demo_task="DoorKey-6x6"))
    assert cell.run.demo_task == "PAGAR/DoorKey-6x6-v0" and "10demos-of-DoorKey-6x6-v0" in cell.name


def test_sanity_imports_a_presets_finished_runs_from_another_sweep_only_with_its_settings(tmp_path, capsys):
    import dataclasses

    from script_modules import load_script

    sanity = load_script("benchmarks/sanity.py")
    cells = grid(SweepConfig(results=str(tmp_path), suite="doorkey6", seeds=[0]))
    source, dest = tmp_path / "leaderboard", tmp_path / "sanity"
    (source / "runs").mkdir(parents=True)
    run = json.loads(json.dumps(dataclasses.asdict(cells[0].run)))
    record = make_record(task=run["task"], algo=run["algo"], seed=0, demos=run["demos"], run=run)
    (source / "runs" / f"{cells[0].name}.json").write_text(json.dumps(record))
    assert sanity.import_runs(source, cells, dest) == 1
    assert load_run(dest / "runs" / f"{cells[0].name}.json") == load_run(source / "runs" / f"{cells[0].name}.json")
    assert sanity.import_runs(source, cells, dest) == 0  # already there, same bytes
    other = make_record(task=run["task"], algo=run["algo"], seed=0, demos=run["demos"], run={**run, "frames": 1234})
    (source / "runs" / f"{cells[0].name}.json").write_text(json.dumps(other))
    with pytest.raises(PagarBenchError, match="nothing imported from .*made with other settings") as err:
        sanity.import_runs(source, cells, dest)
    assert "--results" not in str(err.value)  # the sweep's advice does not fit an import
    (source / "runs" / f"{cells[0].name}.json").write_text("{")  # damaged: named, not copied
    assert sanity.import_runs(source, cells, dest) == 0
    assert f"not imported (damaged): {cells[0].name}" in capsys.readouterr().err


@pytest.mark.slow
def test_a_sweeps_publish_waits_for_a_publish_by_hand_and_says_so(tmp_path):
    import subprocess
    import sys

    out, release = tmp_path / "leaderboards", tmp_path / "release"
    holder = subprocess.Popen(  # a publish by hand into the same folder, holding it until told to let go
        [sys.executable, "-c", "import sys, time; from pathlib import Path; from pagar_bench.store import output_lock\n"
         "with output_lock(sys.argv[1]):\n    print('held', flush=True)\n    t = time.monotonic()\n"
         "    while not Path(sys.argv[2]).exists() and time.monotonic() - t < 120: time.sleep(0.02)",
         str(out), str(release)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        messages = []

        def log(message):
            messages.append(message)
            if message.startswith("waiting for another publish"):
                assert not (out / "runs").exists()  # nothing written while the other holds the folder
                release.touch()

        report = sweep(_config(tmp_path / "results", publish_to=str(out)), progress=False, log=log, job=fake_job)
    finally:
        release.touch()
        holder.wait(timeout=60)
    assert f"waiting for another publish or submit into {out} to finish" in messages
    assert len(report.completed) == 4 and is_published(tmp_path / "results", out)


@pytest.mark.slow
def test_a_sweep_can_publish_each_run_as_it_lands(tmp_path):
    out = tmp_path / "leaderboards"
    messages = []
    report = sweep(_config(tmp_path / "results", publish_to=str(out)), progress=False, log=messages.append,
                   job=fake_job)
    assert len(report.completed) == 4
    published = sorted(p.name for p in (out / "runs").rglob("*.json"))
    assert published == sorted(f"{c.name}.json" for c in grid(_config(tmp_path)))
    assert (out / "README.md").read_text().startswith("# Leaderboards\n\n4 run records")
    assert not any("publish into" in m for m in messages)
    assert is_published(tmp_path / "results", out)
    # nothing to run and nothing unpublished: the boards are left as they are
    stamp = (out / "leaderboard.json").stat().st_mtime_ns
    sweep(_config(tmp_path / "results", publish_to=str(out)), progress=False, log=messages.append, job=fake_job)
    assert (out / "leaderboard.json").stat().st_mtime_ns == stamp
    # a publish stopped after filing a record and before its boards: the next sweep publishes first
    filed = sorted((out / "runs").rglob("*.json"))[-1]
    kept, three = filed.read_bytes(), tmp_path / "three"
    (three / "runs").mkdir(parents=True)
    filed.unlink()
    for p in (tmp_path / "results" / "runs").glob("*.json"):
        if p.name != filed.name:
            (three / "runs" / p.name).write_bytes(p.read_bytes())
    publish(three, out)
    filed.write_bytes(kept)
    assert not is_published(tmp_path / "results", out)
    sweep(_config(tmp_path / "results", publish_to=str(out)), progress=False, log=messages.append, job=fake_job)
    assert any("does not show every finished run" in m for m in messages)
    assert (out / "README.md").read_text().startswith("# Leaderboards\n\n4 run records")
    assert is_published(tmp_path / "results", out)
    filed.unlink()  # a record the publish never filed: not published either
    assert not is_published(tmp_path / "results", out)
    # a leaderboards folder that cannot be written: said, and the sweep goes on
    blocked = tmp_path / "blocked"
    blocked.write_text("a file, not a folder")
    report = sweep(_config(tmp_path / "again", publish_to=str(blocked)), progress=False, log=messages.append,
                   job=fake_job)
    assert len(report.completed) == 4 and sum("publish into" in m and "failed" in m for m in messages) == 4
