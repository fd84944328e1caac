"""benchmarks/ablation.py: variants of a learner's config run through the leaderboard's
pipeline, finished runs reused, the table written."""

import json

import pytest
from script_modules import load_script


def _ablation(tmp_path, monkeypatch):
    module = load_script("benchmarks/ablation.py")
    monkeypatch.setattr(module, "RESULTS", tmp_path)
    return module


@pytest.mark.slow
def test_variants_run_with_their_overrides_are_reused_and_tabulated(tmp_path, monkeypatch, capsys):
    ablation = _ablation(tmp_path, monkeypatch)
    argv = ["--name", "tiny", "--algo", "pagar-gail", "--task", "PAGAR/DoorKey-5x5-v0", "--demos", "1",
            "--frames", "4096", "--seeds", "7", "--eval-every", "2048", "--eval-episodes", "2",
            "--variant", "default", "--variant", "once:off_policy_entropy=false,n_envs=8", "--reference", "gail"]
    assert ablation.main(argv) == 0
    table = json.loads((tmp_path / "tiny.json").read_text())
    rows = {r["variant"]: r for r in table["rows"]}
    assert list(rows) == ["default", "once", "gail (reference)"]
    assert all(r["runs"] == 1 and r["seeds"] == [7] and len(r["final_success"]) == 1 for r in rows.values())
    assert rows["default"]["curve_frames"][0] == 0 and rows["default"]["protagonist_frames"] < 4096
    once = json.loads((tmp_path / "tiny" / "once__seed7" / "run.json").read_text())
    assert once["learner_config"]["off_policy_entropy"] is False and once["learner_config"]["n_envs"] == 8
    assert json.loads((tmp_path / "tiny" / "gail__seed7" / "run.json").read_text())["algo"] == "gail"
    assert table["command"].startswith("python benchmarks/ablation.py --name tiny")
    capsys.readouterr()
    # again: every run is finished, so nothing trains and the table is the same
    import pagar_bench.training

    monkeypatch.setattr(pagar_bench.training, "learner_class",
                        lambda algo: (_ for _ in ()).throw(AssertionError("a finished run was trained again")))
    assert ablation.main(argv + ["--table-only"]) == 0
    assert json.loads((tmp_path / "tiny.json").read_text()) == table
    assert "once" in capsys.readouterr().out
    assert all(r["made_with"] == {} for r in table["rows"])
    # a run made before a default changed keeps its place, and the table says what it was made with
    from pagar_bench.algorithms.pagar import PAGARConfig

    path = tmp_path / "tiny" / "default__seed7" / "run.json"
    record = json.loads(path.read_text())
    del record["learner_config"]["reward_first"]
    path.write_text(json.dumps(record))
    monkeypatch.setitem(PAGARConfig.ADDED_FIELDS, "reward_first", not PAGARConfig().reward_first)
    assert ablation.main(argv + ["--table-only"]) == 0
    rows = {r["variant"]: r for r in json.loads((tmp_path / "tiny.json").read_text())["rows"]}
    assert rows["default"]["made_with"] == {"reward_first": not PAGARConfig().reward_first}
    assert rows["once"]["made_with"] == {} and "today's defaults differ" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--variant", "a/b"], "a name"),
    (["--variant", "x:no_such_field=1"], "no option 'no_such_field'"),
])
def test_bad_variants_are_refused(tmp_path, monkeypatch, argv, message):
    from pagar_bench.errors import PagarBenchError

    ablation = _ablation(tmp_path, monkeypatch)
    base = ["--name", "bad", "--algo", "pagar-gail", "--task", "PAGAR/DoorKey-5x5-v0", "--frames", "1000"]
    with pytest.raises((SystemExit, PagarBenchError), match=message):
        ablation.main(base + argv)
