"""benchmarks/transfer.py's bookkeeping: which retrain files a table reads, where it goes, and
which finished retrains it refuses to mix in (no training here)."""

import json
from pathlib import Path

from script_modules import load_script


def _transfer():
    return load_script("benchmarks/transfer.py")


TASK = "PAGAR/DoorKey-6x6-v0"


def _write(out_dir: Path, name: str, success: float, **config) -> None:
    settings = {"frames": 1000, "episodes": 10, "demos": 10, "artifacts": "runs/minigrid/artifacts", **config}
    (out_dir / f"{name}.json").write_text(json.dumps({"final": {"success_rate": success}, "config": settings}))


def test_a_one_demo_table_has_its_own_learned_cells_and_shares_the_controls(tmp_path, capsys):
    transfer = _transfer()
    gail, control = {"source": "gail", "transform": None, "seed": 3}, {"source": "env-reward", "transform": None,
                                                                          "seed": 3}
    assert transfer.cell_name(TASK, gail) == "DoorKey-6x6-v0__gail__as-trained__seed3"  # the 10-demo names stand
    assert transfer.cell_name(TASK, gail, 1) == "DoorKey-6x6-v0__gail__1demos__as-trained__seed3"
    assert transfer.cell_name(TASK, control, 1) == transfer.cell_name(TASK, control) == \
        "DoorKey-6x6-v0__env-reward__as-trained__seed3"
    assert transfer.table_path(tmp_path, TASK).name == "transfer_DoorKey-6x6-v0.json"
    assert transfer.table_path(tmp_path, TASK, 1).name == "transfer_DoorKey-6x6-v0_1demos.json"
    assert transfer.table_path(tmp_path, "PAGAR/DoorKey-5x5-v0").name == "transfer.json"

    out = tmp_path / "transfer"
    out.mkdir()
    _write(out, "DoorKey-6x6-v0__gail__as-trained__seed3", 0.25)  # 10 demos
    _write(out, "DoorKey-6x6-v0__gail__1demos__as-trained__seed3", 0.75, demos=1)
    _write(out, "DoorKey-6x6-v0__env-reward__as-trained__seed3", 0.5, artifacts=None)  # made by the 10-demo table
    argv = ["--task", TASK, "--seeds", "3", "--frames", "1000", "--episodes", "10", "--sources", "gail,env-reward",
            "--artifacts", "runs/minigrid/artifacts", "--results", str(tmp_path), "--table-only"]
    assert transfer.main([*argv, "--demos", "1"]) == 0
    one = json.loads((tmp_path / "transfer_DoorKey-6x6-v0_1demos.json").read_text())
    assert {(r["reward"], r["read as"]): r["per_seed"] for r in one["rows"]} == {
        ("gail", "as trained"): [0.75], ("env-reward", "as trained"): [0.5]}
    assert one["config"]["demos"] == 1
    assert transfer.main([*argv, "--demos", "10"]) == 0
    ten = json.loads((tmp_path / "transfer_DoorKey-6x6-v0.json").read_text())
    assert {r["reward"]: r["per_seed"] for r in ten["rows"]} == {"gail": [0.25], "env-reward": [0.5]}
    # a learned reward's retrain made with other settings is refused, not mixed in
    _write(out, "DoorKey-6x6-v0__gail__1demos__cost__seed3", 0.1, demos=1, frames=2000)
    capsys.readouterr()
    assert transfer.main([*argv, "--demos", "1"]) == 2
    assert "DoorKey-6x6-v0__gail__1demos__cost__seed3.json (frames=2000" in capsys.readouterr().err
    # a control made without demos or artifacts in its config (as run_cell's records are now) is no clash
    (out / "DoorKey-6x6-v0__gail__1demos__cost__seed3.json").unlink()
    (out / "DoorKey-6x6-v0__env-reward__as-trained__seed3.json").write_text(json.dumps(
        {"final": {"success_rate": 0.5}, "config": {"frames": 1000, "episodes": 10}}))
    assert transfer.main([*argv, "--demos", "1"]) == 0


def test_a_normalised_table_has_its_own_cells_and_file_and_old_cells_count_as_raw(tmp_path):
    transfer = _transfer()
    gail = {"source": "gail", "transform": "log(1-D)", "seed": 3}
    assert transfer.cell_name(TASK, gail, 10, True) == "DoorKey-6x6-v0__gail__cost__normalised__seed3"
    assert transfer.table_path(tmp_path, TASK, 10, True).name == "transfer_DoorKey-6x6-v0_normalised.json"
    assert transfer.table_path(tmp_path, "PAGAR/DoorKey-5x5-v0", 10, True).name == "transfer_normalised.json"
    out = tmp_path / "transfer"
    out.mkdir()
    _write(out, "DoorKey-6x6-v0__gail__cost__seed3", 0.0)  # made before the setting: raw
    _write(out, "DoorKey-6x6-v0__gail__cost__normalised__seed3", 1.0, normalize_reward=True)
    argv = ["--task", TASK, "--seeds", "3", "--frames", "1000", "--episodes", "10", "--sources", "gail",
            "--artifacts", "runs/minigrid/artifacts", "--results", str(tmp_path), "--table-only"]
    assert transfer.main(argv) == 0 and transfer.main([*argv, "--normalize-reward"]) == 0
    raw = json.loads((tmp_path / "transfer_DoorKey-6x6-v0.json").read_text())
    normalised = json.loads((tmp_path / "transfer_DoorKey-6x6-v0_normalised.json").read_text())
    assert {r["read as"]: r["per_seed"] for r in raw["rows"]} == {"cost log(1-D)": [0.0]}
    assert {r["read as"]: r["per_seed"] for r in normalised["rows"]} == {"cost log(1-D)": [1.0]}
    assert normalised["config"]["normalize_reward"] is True and raw["config"]["normalize_reward"] is False
