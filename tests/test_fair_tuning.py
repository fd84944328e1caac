"""benchmarks/fair_tuning.py: the same number of settings per algorithm, each run once, the choice by the rule."""

from __future__ import annotations

import json

import pytest

from tiny import shrink_runs


def test_every_algorithm_gets_the_same_number_of_settings_the_defaults_among_them():
    from script_modules import load_script

    module = load_script("benchmarks/fair_tuning.py")
    counts = {algo: len(settings) for algo, settings in module.SETTINGS.items()}
    assert len(set(counts.values())) == 1 and set(counts) == {"pagar-gail", "gail"}
    for algo, settings in module.SETTINGS.items():
        assert ("defaults", {}) in settings
        names = [name for name, _ in settings]
        assert len(set(names)) == len(names) and all("__" not in n and "/" not in n for n in names)
    # every live setting lets c past our ceiling, keeps it at its ceiling and reads the regret unclamped
    from pagar_bench.algorithms import learner_class
    from pagar_bench.tasks import spec

    ours = learner_class("pagar-gail").default_config(spec(module.TASK))
    for name, overrides in module.SETTINGS["pagar-gail"]:
        if name.startswith("live"):
            assert overrides["c_max"] > ours.c_max and overrides["regret_clamp"] is False
            assert overrides["delta"] > 2 * 0.6931  # above GAIL's chance level


def test_the_choice_is_the_largest_mean_area_then_final_and_only_once_complete():
    from script_modules import load_script
    import argparse

    module = load_script("benchmarks/fair_tuning.py")
    args = argparse.Namespace(task=module.TASK, frames=1000, demos=[1], seeds=[100])

    def rec(final, curve):
        return {"final": {"success_rate": final}, "curve": [{"success_rate": c} for c in curve],
                "demos": {"episodes": 1}, "run": {"demos": 1, "seed": 100}, "seed": 100, "learner_curve": {"multiplier": [0.5, 1.0], "regret_grad_share": [0.2, 0.4]}}

    landed = {("pagar-gail", "defaults"): [rec(1.0, [0.0, 1.0])], ("pagar-gail", "live-c1"): [rec(0.5, [0.5, 0.7])],
              ("pagar-gail", "live-c10"): [rec(0.9, [0.4, 0.8])],
              ("gail", "defaults"): [rec(1.0, [0.2, 1.0])], ("gail", "reward_lr-3e-4"): [rec(0.8, [0.2, 1.0])]}
    result = module.table(args, landed, [])
    # areas: defaults 0.5, live-c1 0.6, live-c10 0.6: a tie the final success breaks (0.9 against 0.5)
    assert result["chosen"]["pagar-gail"]["setting"] == "live-c10"
    assert "gail" not in result["chosen"]  # one of its settings has not landed
    row = next(r for r in result["rows"] if r["setting"] == "live-c1")
    assert row["cells"] == [{"demos": 1, "seed": 100, "final": 0.5, "area": 0.6}]
    assert row["area_mean"] == 0.6 and row["multiplier_mean"] == 0.75 and row["regret_grad_share_mean"] == pytest.approx(0.3)
    landed[("gail", "reward_steps-1")] = [rec(1.0, [0.2, 1.0])]
    result = module.table(args, landed, [])
    assert result["chosen"]["gail"]["setting"] == "defaults"  # the first of a tie in area and final
    # a run that diverged failed: 0 final and 0 area, and the row says it diverged
    landed[("gail", "defaults")] = [{**rec(1.0, [0.2, 1.0]), "status": "diverged", "final": None}]
    result = module.table(args, landed, [])
    row = next(r for r in result["rows"] if (r["algo"], r["setting"]) == ("gail", "defaults"))
    assert (row["final_mean"], row["area_mean"], row["diverged"]) == (0.0, 0.0, 1)
    assert result["chosen"]["gail"]["setting"] == "reward_steps-1"  # area 0.6 as reward_lr-3e-4, final 1.0 over 0.8


@pytest.mark.slow
def test_the_runner_runs_each_cell_once_and_tabulates_what_landed(tmp_path, monkeypatch, capsys):
    from script_modules import load_script

    module = load_script("benchmarks/fair_tuning.py")
    monkeypatch.setattr(module, "RESULTS", tmp_path)
    monkeypatch.setattr(module, "SETTINGS", {"pagar-gail": (("defaults", {}), ("live-c1", {**module.LIVE, "c_max": 1.0})),
                                             "gail": (("defaults", {}), ("reward_steps-1", {"reward_steps": 1}))})
    shrink_runs(module, monkeypatch)
    argv = ["--seeds", "100", "--demos", "1", "--frames", "128"]
    assert module.main(argv) == 0
    runs = sorted(p.parent.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("run.json"))
    assert runs == ["1demos/gail/defaults__seed100", "1demos/gail/reward_steps-1__seed100",
                    "1demos/pagar-gail/defaults__seed100", "1demos/pagar-gail/live-c1__seed100"]
    record = json.loads((tmp_path / "1demos/pagar-gail/live-c1__seed100/run.json").read_text())
    assert record["learner_config"]["c_max"] == 1.0 and record["learner_config"]["regret_clamp"] is False
    assert record["learner_curve"]["multiplier"]  # train_curve on: c and the regret share are logged
    table = json.loads((tmp_path / "table.json").read_text())
    assert set(table["chosen"]) == {"pagar-gail", "gail"} and all(r["complete"] for r in table["rows"])
    assert "<- chosen" in capsys.readouterr().out
    # run again: every run is finished, none is trained again (its record unchanged, byte for byte and in time)
    made = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in tmp_path.rglob("run.json")}
    assert module.main(argv) == 0
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in tmp_path.rglob("run.json")} == made
    assert json.loads((tmp_path / "table.json").read_text()) == table
    # a table asked for with other settings leaves those runs out rather than mislabel them
    capsys.readouterr()
    assert module.main(["--seeds", "100", "--demos", "1", "--frames", "256", "--table-only"]) == 0
    assert "made with other settings" in capsys.readouterr().err
    assert all(r["runs"] == 0 for r in json.loads((tmp_path / "table.json").read_text())["rows"])
