"""Publishing: reproducible files, submissions validated and refused with the reason, escaping."""

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from pagar_bench import report
from pagar_bench.cli import main
from pagar_bench.files import write_json_atomic
from pagar_bench.publish import publish
from pagar_bench.records import InvalidRunError, cell_name
from pagar_bench.store import submit
from synthetic_runs import make_record

REPS = 100
XSS = "<script>alert(1)</script>"


def _results(folder: Path, records) -> Path:
    for r in records:
        write_json_atomic(folder / "runs" / f"{cell_name(r['task'], r['algo'], r['demos']['episodes'], r['seed'])}.json",
                          r, indent=1)
    return folder


def _grid(algos=("gail", "pagar-gail"), seeds=range(3)):
    return [make_record(task, algo, seed, frames=300_000, success=(0.3 + 0.2 * seed + 0.1 * i) % 1.0,
                        protagonist_share=0.5 if algo.startswith("pagar") else 1.0)
            for i, algo in enumerate(algos) for seed in seeds
            for task in ("PAGAR/DoorKey-6x6-v0", "PAGAR/SimpleCrossingS9N1-v0")]


def _digest(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_publish_writes_tables_plots_page_and_changes_no_byte_the_second_time(tmp_path):
    results = _results(tmp_path / "sweep", _grid())
    out = tmp_path / "leaderboards"
    data = publish(results, out, reps=REPS)
    assert data["runs"] == 12 and [b["suite"] for b in data["boards"]] == ["minigrid-small"]
    expected = {"README.md", "index.html", "leaderboard.json", "minigrid-small.md", "schema/run.schema.json"} | {
        f"plots/minigrid-small-10demos-{k}.png" for k in ("intervals", "profiles", "sample-efficiency", "tasks", "improvement")}
    assert set(data["files"]) == expected
    for rel in expected:
        assert (out / rel).stat().st_size > 0
    assert len(list((out / "runs" / "minigrid-small").glob("*.json"))) == 12
    for png in (out / "plots").glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and b"Software" not in png.read_bytes()
    first = _digest(out)
    publish(out, out, reps=REPS)  # regenerated from leaderboards/runs alone
    assert _digest(out) == first
    publish(results, out, reps=REPS)  # the same results again: nothing new
    assert _digest(out) == first
    md = (out / "minigrid-small.md").read_text()
    assert "| rank | algorithm | acceptable runs | IQM success [95% CI]" in md
    assert "| 1 | pagar-gail |" in md and "150,000" in md and "300,000" in md  # both frame counts
    assert "![Sample efficiency](plots/minigrid-small-10demos-sample-efficiency.png)" in md
    # a board that disappears takes its files with it
    for p in (out / "runs").rglob("*.json"):
        p.unlink()
    _results(out, [make_record("PAGAR/DoorKey-6x6-v0", "gail", seed, frames=1000) for seed in range(2)])
    data = publish(out, out, reps=REPS)
    assert [b["suite"] for b in data["boards"]] == ["custom"]
    assert not (out / "minigrid-small.md").exists() and not list((out / "plots").glob("minigrid-small*"))
    assert (out / "custom.md").is_file()


def test_publish_refuses_to_replace_a_published_run_with_a_different_one(tmp_path):
    out = tmp_path / "leaderboards"
    publish(_results(tmp_path / "a", _grid(seeds=[0])), out, reps=REPS)
    other = _grid(seeds=[0])
    other[0]["final"]["mean_return"] = 0.123
    with pytest.raises(Exception, match="already holds a different run of cell DoorKey-6x6-v0__gail__10demos__seed0"):
        publish(_results(tmp_path / "b", other), out, reps=REPS)


@pytest.mark.slow
def test_one_cell_at_two_budgets_is_two_runs_of_two_suites(tmp_path):
    """DoorKey-6x6 GAIL seed 0 at 300k frames (minigrid-small) and at 600k (minigrid) share a
    cell name; the leaderboard files them by suite, so both are published on their boards."""
    out = tmp_path / "leaderboards"
    small = [make_record("PAGAR/DoorKey-6x6-v0", a, 0, frames=300_000, success=0.5) for a in ("gail", "pagar-gail")]
    paper = [make_record("PAGAR/DoorKey-6x6-v0", a, 0, frames=600_000, success=0.7) for a in ("gail", "pagar-gail")]
    publish(_results(tmp_path / "a", small), out, reps=REPS)
    data = publish(_results(tmp_path / "b", paper), out, reps=REPS)
    assert data["runs"] == 4 and [b["suite"] for b in data["boards"]] == ["minigrid", "minigrid-small"]
    cell = "DoorKey-6x6-v0__gail__10demos__seed0.json"
    assert json.loads((out / "runs" / "minigrid" / cell).read_text())["run"]["frames"] == 600_000
    assert json.loads((out / "runs" / "minigrid-small" / cell).read_text())["run"]["frames"] == 300_000
    # the paper's suite shows its claims next to our numbers, on the Markdown board and the page
    assert "## What the paper claims, and what our runs say" in (out / "minigrid.md").read_text()
    assert "2 of the 240 runs of the suite's grid published (2 tasks x 6 algorithms x 2 demonstration counts x " \
           "10 seeds); partial" in (out / "minigrid.md").read_text()
    assert "minigrid: 2 of the 240 runs" in (out / "index.html").read_text()
    # and in leaderboard.json, for the README's headline: per task, the seeds its cells have
    assert data["progress"]["minigrid"].endswith(
        "partial: seeds per cell (algorithm x demonstrations) so far, of the 10 planned: DoorKey-6x6-v0 0 to 1, "
        "SimpleCrossingS9N1-v0 none yet.")
    assert data["progress"]["minigrid-small"].startswith("2 of the 12 runs")
    # one line per suite, the same on the suite's page, the index and the web page
    import html

    for suite, line in data["progress"].items():
        assert line in (out / f"{suite}.md").read_text() and line in (out / "README.md").read_text()
        assert f"<li>{suite}: {html.escape(line)}</li>" in (out / "index.html").read_text()
    assert "What the paper claims" not in (out / "minigrid-small.md").read_text()
    page = (out / "index.html").read_text()
    assert 'id="claims-minigrid-10demos"' in page and "pagar-gail &gt; gail" in page
    # each board's section says what its suite is, as the suite's Markdown page does
    from pagar_bench.report import suite_about

    for suite in ("minigrid", "minigrid-small"):
        assert f"<p>{html.escape(suite_about(suite))}</p>" in page
        assert f"\n\n{report.md_escape(suite_about(suite))}\n\n" in (out / f"{suite}.md").read_text()
    assert suite_about("minigrid").startswith("The paper's Figure 2 tasks") and suite_about("minigrid").endswith(".")
    # the IQ-Learn caveat once per board on the page, under the claim
    from pagar_bench.tasks.suites import IQ_LEARN_CAVEAT

    assert page.count(f"<p>{html.escape(IQ_LEARN_CAVEAT)}</p>") == len([b for b in data["boards"] if b.get("claims")])
    # a record in another suite's folder is filed under its own; where that holds a different
    # run of the cell, it stays put and is refused, never counted twice
    (out / "runs" / "minigrid" / cell).rename(tmp_path / "paper.json")
    (out / "runs" / "minigrid-small" / cell).rename(out / "runs" / "minigrid" / cell)
    warnings = []
    assert publish(out, out, reps=REPS, warn=warnings.append)["runs"] == 3
    assert (out / "runs" / "minigrid-small" / cell).is_file() and not (out / "runs" / "minigrid" / cell).exists()
    assert len(warnings) == 1 and warnings[0].startswith("moved ") and "(records are filed by suite)" in warnings[0]
    (out / "runs" / "minigrid-small" / cell).rename(out / "runs" / "minigrid" / cell)
    small[0]["final"]["mean_return"] = 0.123  # another run of the same cell, filed right
    write_json_atomic(out / "runs" / "minigrid-small" / cell, small[0], indent=1)
    warnings = []
    data = publish(out, out, reps=REPS, warn=warnings.append)
    assert data["runs"] == 3 and any("a run of suite minigrid-small, filed under minigrid" in w for w in warnings)


@pytest.mark.slow
def test_a_leaderboard_of_the_flat_layout_is_filed_by_suite_and_counts_each_run_once(tmp_path):
    out = tmp_path / "leaderboards"
    old = _grid(seeds=[0])  # 4 records of minigrid-small, as published before the suite folders
    _results(out, old)
    data = publish(out, out, reps=REPS)
    assert data["runs"] == 4 and not list((out / "runs").glob("*.json"))
    assert len(list((out / "runs" / "minigrid-small").glob("*.json"))) == 4
    _results(out, old[:1])  # a stray flat copy of a filed record is removed, not counted
    assert publish(out, out, reps=REPS)["runs"] == 4 and not list((out / "runs").glob("*.json"))
    misfiled = out / "runs" / "minigrid" / "DoorKey-6x6-v0__gail__10demos__seed0.json"
    misfiled.parent.mkdir()  # e.g. a suite's budget changed since it was published
    (out / "runs" / "minigrid-small" / misfiled.name).rename(misfiled)
    warnings = []
    assert publish(out, out, reps=REPS, warn=warnings.append)["runs"] == 4 and not misfiled.exists()
    assert any("records are filed by suite" in w for w in warnings)


def test_each_record_is_copied_from_the_file_it_was_read_from(tmp_path):
    """A source shaped like a leaderboard can hold one cell twice, at two budgets: a flat
    600k record and a filed 300k one. Each lands under its own suite with its own bytes."""
    source = tmp_path / "source"
    paper = make_record("PAGAR/DoorKey-6x6-v0", "gail", 0, frames=600_000, success=0.7)
    small = make_record("PAGAR/DoorKey-6x6-v0", "gail", 0, frames=300_000, success=0.5)
    cell = "DoorKey-6x6-v0__gail__10demos__seed0.json"
    write_json_atomic(source / "runs" / cell, paper, indent=1)
    write_json_atomic(source / "runs" / "minigrid-small" / cell, small, indent=1)
    out = tmp_path / "leaderboards"
    assert publish(source, out, reps=REPS)["runs"] == 2
    assert (out / "runs" / "minigrid" / cell).read_bytes() == (source / "runs" / cell).read_bytes()
    assert (out / "runs" / "minigrid-small" / cell).read_bytes() == \
        (source / "runs" / "minigrid-small" / cell).read_bytes()


def test_submit_adds_valid_runs_and_the_cli_publishes_them(tmp_path, capsys):
    out = tmp_path / "leaderboards"
    sub = tmp_path / "submission.json"
    sub.write_text(json.dumps(_grid(algos=("my-method",), seeds=[0, 1])))
    assert main(["submit", str(sub), "--into", str(out), "--publish", "--reps", str(REPS)]) == 0
    printed = capsys.readouterr().out
    assert "4 run(s) added" in printed and "DoorKey-6x6-v0__my-method__10demos__seed1: board minigrid-small\n" in printed
    assert (out / "runs" / "minigrid-small" / "DoorKey-6x6-v0__my-method__10demos__seed1.json").is_file()
    assert "my-method" in (out / "README.md").read_text()
    assert main(["submit", str(sub), "--into", str(out)]) == 0  # the same again: nothing new
    printed = capsys.readouterr().out
    assert "0 run(s) added to" in printed and "4 already there" in printed


def _mutated(change):
    record = make_record("PAGAR/DoorKey-6x6-v0", "mine", 0, frames=300_000, success=0.5)
    change(record)
    return record


BAD_SUBMISSIONS = [
    (lambda r: r["final"].update(success_rate=1.2), "final.success_rate: 1.2 is greater than the maximum of 1"),
    (lambda r: r.pop("final"), "'final' is a required property"),
    (lambda r: r.update(task="PAGAR/DoorKey-7x7-v0"), "task: unknown task 'PAGAR/DoorKey-7x7-v0'"),
    (lambda r: r.update(seed=10_000), "seed: 10000 is greater than the maximum of 9999"),
    (lambda r: r.update(seed=1.5), "seed: 1.5 is not of type 'integer'"),
    (lambda r: r.update(frames=0), "frames: 0 is less than the minimum of 1"),
    (lambda r: r["run"].update(frames=-5), "run.frames: -5 is less than the minimum of 1"),
    (lambda r: r["final"].update(threshold=0.1, acceptable=True), "not the task's acceptance threshold 0.9"),
    (lambda r: r["final"].update(acceptable=True), "final.acceptable: True contradicts success rate 0.5"),
    (lambda r: r.update(protagonist_frames=r["frames"] + 1), "protagonist_frames: more than frames"),
    (lambda r: r.update(algo="x" * 65), "algo: has 65 characters, more than the allowed 64"),
    (lambda r: r.update(algo="bad\nname"), "algo: 'bad\\nname' does not match"),
    (lambda r: r.update(curve=r["curve"] * 700), "curve: has 2,100 items, more than the allowed 2,000"),
    (lambda r: r.update(schema="pagar-bench-run/2"), "schema: 'pagar-bench-run/1' was expected"),
    (lambda r: r["run"].update(seed=3), "run.seed: 3 disagrees with 0 at the top level"),
    (lambda r: r["run"].update(demo_task="Nowhere"), "run.demo_task: unknown task 'Nowhere'"),
    # the statistics read curves at fractions of the budget and at equal protagonist frames
    (lambda r: r.update(curve=r["curve"][1:]), "curve: must run from frame 0 to the run's 300,000 frames"),
    (lambda r: r.update(curve=r["curve"][:-1]), "curve: must run from frame 0 to the run's 300,000 frames"),
    (lambda r: r["curve"][2].update(protagonist_frames=100_000) or r.update(protagonist_frames=100_000),
     "curve[2].protagonist_frames: protagonist frames go down along the curve"),
]


@pytest.mark.parametrize("change,reason", BAD_SUBMISSIONS, ids=[r[1][:30] for r in BAD_SUBMISSIONS])
def test_bad_submissions_are_refused_with_the_reason_on_one_line(tmp_path, capsys, change, reason):
    sub = tmp_path / "bad.json"
    sub.write_text(json.dumps([make_record("PAGAR/DoorKey-6x6-v0", "mine", 1, frames=300_000), _mutated(change)]))
    with pytest.raises(InvalidRunError, match="run 1"):
        submit(sub, tmp_path / "lb")
    assert main(["submit", str(sub), "--into", str(tmp_path / "lb")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pagar-bench: error: ") and reason in err, err
    assert not list((tmp_path / "lb").rglob("*.json"))  # none added


def test_oversized_deep_or_malformed_files_are_refused_before_parsing(tmp_path, capsys):
    cases = {"big.json": b"[" + b"1," * (5 << 20) + b"1]", "deep.json": b"[" * 500 + b"]" * 500,
             "broken.json": b'{"schema": "pagar-bench-run/1", ', "nan.json": b'{"frames": NaN}', "empty.json": b"[]"}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        assert main(["submit", str(tmp_path / name), "--into", str(tmp_path / "lb")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and name in err, err
    assert not (tmp_path / "lb").exists()


def test_every_text_on_the_page_is_escaped(tmp_path):
    records = _grid(algos=(XSS, "gail"), seeds=[0, 1])
    sub = tmp_path / "xss.json"
    sub.write_text(json.dumps(records))
    out = tmp_path / "lb"
    submit(sub, out)
    publish(out, out, reps=REPS)
    page = (out / "index.html").read_text()
    assert "<script>alert" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert page.count("<script") == 1  # only the page's own sorting script
    for md in ("README.md", "minigrid-small.md"):
        text = (out / md).read_text()
        assert "<script>" not in text and "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    names = [p.name for p in (out / "runs" / "minigrid-small").iterdir()]
    assert all("<" not in n and "/" not in n for n in names) and len(names) == 8


def test_cli_stats_prints_the_tables_and_json(tmp_path, capsys):
    results = _results(tmp_path / "sweep", _grid())
    assert main(["stats", str(results), "--reps", str(REPS)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("## minigrid-small, 10 demonstrations") and "| 1 | pagar-gail |" in text
    assert "Probability of improvement, P(row > column)" in text
    assert main(["stats", str(results), "--reps", str(REPS), "--json"]) == 0
    boards = json.loads(capsys.readouterr().out)
    assert [e["algo"] for e in boards[0]["entries"]] == ["pagar-gail", "gail"]
    (results / "runs" / "junk.json").write_text("{")
    assert main(["stats", str(results), "--reps", str(REPS)]) == 0
    assert "skipped" in capsys.readouterr().err


def test_a_suite_counts_the_cells_of_its_grid_only():
    """"N of the M runs of the suite's grid": runs of the suite's board that are not cells of its
    grid (another seed, algorithm or demonstration count) are published, not counted."""
    from pagar_bench.report import _grid_suite, suite_progress

    assert _grid_suite(make_record("PAGAR/DoorKey-6x6-v0", "gail", 2, frames=300_000)) == "minigrid-small"
    assert _grid_suite(make_record("PAGAR/DoorKey-6x6-v0", "gail", 12, frames=300_000)) is None  # seeds 0-2
    assert _grid_suite(make_record("PAGAR/DoorKey-6x6-v0", "vail", 0, frames=300_000)) is None  # gail, pagar-gail
    assert _grid_suite(make_record("PAGAR/DoorKey-6x6-v0", "gail", 0, frames=300_000, demos=1)) is None
    assert _grid_suite(make_record("PAGAR/DoorKey-5x5-v0", "gail", 0, frames=1000)) is None  # custom
    older = make_record("PAGAR/DoorKey-6x6-v0", "gail", 1, frames=300_000)
    older["demos"].pop("quality")
    older["run"].pop("demo_quality")  # both optional: the boards read such a record as optimal demos
    assert _grid_suite(older) == "minigrid-small"
    grid = [make_record("PAGAR/DoorKey-6x6-v0", algo, seed, frames=300_000)
            for algo in ("gail", "pagar-gail") for seed in range(3)] + \
        [make_record("PAGAR/SimpleCrossingS9N1-v0", algo, seed, frames=300_000)
         for algo in ("gail", "pagar-gail") for seed in range(3)]
    assert all(_grid_suite(r) == "minigrid-small" for r in grid)
    assert suite_progress("minigrid-small", grid) == (
        "12 of the 12 runs of the suite's grid published (2 tasks x 2 algorithms x 1 demonstration count x "
        "3 seeds); complete.")
    # a second record of one cell is one run of the grid, not two
    assert suite_progress("minigrid-small", grid + grid[:1]).endswith("; complete.")
    assert suite_progress("minigrid-small", grid[:3] + grid[4:6]).endswith(
        "; partial: seeds per cell (algorithm x demonstrations) so far, of the 3 planned: "
        "DoorKey-6x6-v0 2 to 3, SimpleCrossingS9N1-v0 none yet.")
    assert suite_progress("minigrid-small", grid[:6]).startswith("6 of the 12 runs")
    # every cell with the same seeds: said once, with the seeds
    same = [r for r in grid if r["seed"] in (0, 2)]
    assert suite_progress("minigrid-small", same).endswith(
        "; partial: every cell (task x algorithm x demonstrations) has 2 of the 3 planned seeds (0, 2).")
    assert suite_progress("custom", grid) == ""
    # records that are no cells of the grid (another task, algorithm, count or seed) do not count
    strays = [make_record("PAGAR/DoorKey-5x5-v0", "gail", 0, frames=150_000),
              make_record("PAGAR/DoorKey-6x6-v0", "vail", 0, frames=300_000),
              make_record("PAGAR/DoorKey-6x6-v0", "gail", 7, frames=300_000)]
    assert suite_progress("minigrid-small", grid[:6] + strays) == suite_progress("minigrid-small", grid[:6])


def test_bad_reps_are_refused_before_anything_is_copied(tmp_path):
    from pagar_bench.errors import PagarBenchError

    with pytest.raises(PagarBenchError, match="reps must be a positive integer"):
        publish(_results(tmp_path / "a", _grid(seeds=[0])), tmp_path / "lb", reps=0)
    assert not (tmp_path / "lb").exists()


def test_the_index_names_the_records_made_from_uncommitted_code():
    from pagar_bench.report import index_markdown, provenance_text

    clean = make_record("PAGAR/DoorKey-6x6-v0", "gail", 0, frames=300_000)
    dirty = {**make_record("PAGAR/DoorKey-6x6-v0", "gail", 1, frames=300_000), "git_dirty": True}
    assert provenance_text([clean, {**clean, "git_dirty": False}]) == ""
    text = provenance_text([clean, dirty])
    assert "1 were made from a checkout with uncommitted edits" in text
    assert text.endswith(": runs/minigrid-small/DoorKey-6x6-v0__gail__10demos__seed1.")  # as filed in runs/<suite>/
    assert text in index_markdown([], 2, provenance=text) and "uncommitted" not in index_markdown([], 2)



@pytest.mark.slow
@pytest.mark.parametrize("writer", ["publish", "submit"])
def test_a_writer_waits_for_another_publish_into_the_same_folder(tmp_path, writer):
    import threading

    from pagar_bench.store import output_lock

    out = tmp_path / "leaderboards"
    results = _results(tmp_path / "sweep", _grid(seeds=[0]))
    sub = tmp_path / "submission.json"
    sub.write_text(json.dumps(_grid(algos=("my-method",), seeds=[0])))
    heard, done = [], []
    work = {"publish": lambda: done.append(publish(results, out, reps=REPS, warn=heard.append)),
            "submit": lambda: done.append(submit(sub, out))}[writer]
    with output_lock(out):  # as a sweep's publish would hold it
        thread = threading.Thread(target=work, daemon=True)
        thread.start()
        thread.join(timeout=2.0)
        assert thread.is_alive() and not done  # waiting
        assert not (out / "runs").exists()  # nothing written while the other holds the folder
        assert heard == ([f"waiting for another publish or submit into {out} to finish"] if writer == "publish" else [])
    thread.join(timeout=120)
    assert not thread.is_alive() and len(done) == 1
    if writer == "publish":
        assert done[0]["runs"] == 4 and (out / "leaderboard.json").is_file()
    else:
        assert len(done[0].added) == 2 and not (out / "leaderboard.json").exists()


def test_publishing_into_a_file_says_so_and_writes_nothing(tmp_path):
    from pagar_bench.files import WriteError

    results = _results(tmp_path / "sweep", _grid(seeds=[0]))
    (tmp_path / "lb").write_text("not a folder")
    with pytest.raises(WriteError, match="cannot write .*lb: a file is there where a folder is needed"):
        publish(results, tmp_path / "lb", reps=REPS)
    with pytest.raises(WriteError, match="cannot write .*lb/sub: a file on its path is not a folder"):
        publish(results, tmp_path / "lb" / "sub", reps=REPS)
    assert (tmp_path / "lb").read_text() == "not a folder"


def test_a_publish_removes_what_a_killed_publish_left_behind(tmp_path):
    """A publish killed mid-write (the sweep stopped by SIGTERM while publishing) leaves the
    hidden temporary file of the write it was in; the next publish removes it, in the folders
    it owns and beside its own files, and leaves the owner's hidden files alone."""
    results = _results(tmp_path / "sweep", _grid(seeds=[0]))
    out = tmp_path / "leaderboards"
    publish(results, out, reps=REPS)
    left = [out / "plots" / ".minigrid-small-10demos-profiles.png.ezkaocu1.tmp", out / ".README.md.x1y2z3.tmp",
            out / "runs" / "minigrid-small" / ".DoorKey-6x6-v0__gail__10demos__seed0.json.abc123.tmp",
            out / "schema" / ".run.schema.json.q1w2e3.tmp"]
    mine = [out / ".notes.md.draft.tmp", out / ".git-keep"]
    for path in left + mine:
        path.write_bytes(b"")
    before = _digest(out)
    publish(out, out, reps=REPS)
    assert not any(p.exists() for p in left) and all(p.exists() for p in mine)
    assert {k: v for k, v in _digest(out).items() if not k.split("/")[-1].startswith(".")} == \
        {k: v for k, v in before.items() if not k.split("/")[-1].startswith(".")}  # the page itself unchanged


# ------------------------------------------------- rewards beside records, transfer measurements

def _save_reward(record: dict, folder: Path, **card) -> Path:
    """An (untrained) saved reward whose card names ``record``'s run, ``card`` edits on top."""
    import gymnasium as gym

    from pagar_bench.reward import make_reward

    env = gym.make(record["task"])
    reward = make_reward("state-action", env.observation_space, env.action_space,
                         **{"algorithm": record["algo"], "task": record["task"], **card})
    return reward.save(folder)


def _sweep_with_rewards(folder: Path, records) -> Path:
    _results(folder, records)
    for r in records:
        _save_reward(r, folder / "artifacts" / cell_name(r["task"], r["algo"], r["demos"]["episodes"], r["seed"])
                     / "reward")
    return folder


@pytest.mark.slow
def test_publish_puts_a_sweeps_saved_reward_beside_its_record_and_never_replaces_it(tmp_path):
    from pagar_bench.reward import LearnedReward
    from pagar_bench.store import file_by_suite, is_published

    records = _grid(seeds=[0])
    sweep = _sweep_with_rewards(tmp_path / "sweep", records)
    out = tmp_path / "leaderboards"
    publish(sweep, out, reps=REPS)
    cell = "DoorKey-6x6-v0__gail__10demos__seed0"
    beside = out / "runs" / "minigrid-small" / f"{cell}.reward"
    assert sorted(p.name for p in beside.iterdir()) == ["config.json", "model.safetensors"]
    for name in ("config.json", "model.safetensors"):
        assert (beside / name).read_bytes() == (sweep / "artifacts" / cell / "reward" / name).read_bytes()
    assert LearnedReward.load(beside).algorithm == "gail" and is_published(sweep, out)
    first = _digest(out)
    publish(sweep, out, reps=REPS)
    publish(out, out, reps=REPS)
    assert _digest(out) == first
    # the index says that rewards are there; the boards are those of the same records without
    index = (out / "README.md").read_text()
    assert "4 of the 4 published runs keep their learned reward beside their record" in index
    bare = tmp_path / "bare"
    publish(_results(tmp_path / "plain", records), bare, reps=REPS)
    assert (bare / "minigrid-small.md").read_bytes() == (out / "minigrid-small.md").read_bytes()
    assert "learned reward beside" not in (bare / "README.md").read_text()
    # another reward for a published one: the whole batch refused, nothing replaced
    other = _sweep_with_rewards(tmp_path / "other", records)
    with pytest.raises(Exception, match=f"{cell}.reward already holds a different reward of cell {cell}"):
        publish(other, out, reps=REPS)
    assert _digest(out) == first
    # a publish stopped between a record and its reward: not published yet, so a sweep publishes again
    shutil.move(beside, tmp_path / "aside")
    assert not is_published(sweep, out)
    shutil.move(tmp_path / "aside", beside)
    # filed by suite: a record moved from the flat layout takes its reward along
    flat = tmp_path / "flat"
    (flat / "runs").mkdir(parents=True)
    shutil.copy(out / "runs" / "minigrid-small" / f"{cell}.json", flat / "runs" / f"{cell}.json")
    shutil.copytree(beside, flat / "runs" / f"{cell}.reward")
    file_by_suite(flat / "runs")
    assert (flat / "runs" / "minigrid-small" / f"{cell}.reward" / "model.safetensors").is_file()
    assert not (flat / "runs" / f"{cell}.reward").exists()


@pytest.mark.parametrize("spoil,message", [
    (lambda d: _edit_card(d, algorithm="vail"), "its card says a reward of 'vail' on 'PAGAR/DoorKey-6x6-v0', not of"),
    (lambda d: _edit_card(d, task="PAGAR/DoorKey-5x5-v0"), "its card says a reward of 'gail' on 'PAGAR/DoorKey-5x5"),
    (lambda d: (d / "model.safetensors").unlink(), "needs model.safetensors as a plain file"),
    (lambda d: (d / "model.safetensors").write_bytes(b"\x80\x04K\x01."), "pagar-bench never unpickles"),
    (lambda d: _edit_card(d, serve_as="exp(D)"), "serve_as 'exp(D)' is not a reading of kind"),
], ids=["other-algorithm", "other-task", "no-weights", "pickle", "bad-reading"])
def test_a_reward_that_is_not_the_runs_saved_reward_is_refused_and_nothing_is_published(tmp_path, capsys, spoil,
                                                                                       message):
    records = _grid(seeds=[0])
    sweep = _sweep_with_rewards(tmp_path / "sweep", records)
    spoil(sweep / "artifacts" / "DoorKey-6x6-v0__gail__10demos__seed0" / "reward")
    out = tmp_path / "leaderboards"
    assert main(["publish", str(sweep), "--out", str(out), "--reps", str(REPS)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not list((out / "runs").rglob("*.json")) and not list((out / "runs").rglob("*.reward"))


def _edit_card(folder: Path, **edit) -> None:
    card = json.loads((folder / "config.json").read_text())
    (folder / "config.json").write_text(json.dumps({**card, **edit}))


def test_submit_publishes_the_reward_beside_a_one_run_submission(tmp_path, capsys):
    from synthetic_runs import with_transfer

    record = with_transfer(make_record("PAGAR/DoorKey-6x6-v0", "mine", 1, frames=300_000), 0.4)
    sub = tmp_path / "mine.json"
    sub.write_text(json.dumps(record))
    _save_reward(record, tmp_path / "mine.reward")
    out = tmp_path / "lb"
    assert main(["submit", str(sub), "--into", str(out)]) == 0
    assert "the reward of DoorKey-6x6-v0__mine__10demos__seed1 published beside its record" in capsys.readouterr().out
    assert (out / "runs" / "minigrid-small" / "DoorKey-6x6-v0__mine__10demos__seed1.reward" / "config.json").is_file()
    both = tmp_path / "both.json"
    both.write_text(json.dumps([record, make_record("PAGAR/DoorKey-6x6-v0", "mine", 2, frames=300_000)]))
    with pytest.raises(InvalidRunError, match="a reward goes with a submission of one run, this one holds 2"):
        submit(both, out, reward=tmp_path / "mine.reward")


@pytest.mark.slow
def test_publish_takes_newer_transfer_measurements_of_a_published_run_and_never_replaces_one(tmp_path):
    from synthetic_runs import with_transfer

    out = tmp_path / "leaderboards"
    plain = _grid(seeds=[0])
    publish(_results(tmp_path / "a", plain), out, reps=REPS)
    path = out / "runs" / "minigrid-small" / "DoorKey-6x6-v0__gail__10demos__seed0.json"
    measured = [with_transfer(r, 0.25) if r["algo"] == "gail" else r for r in plain]
    publish(_results(tmp_path / "b", measured), out, reps=REPS)  # the same runs, measured: taken
    assert json.loads(path.read_text())["transfer"][0]["success_rate"] == 0.25
    publish(_results(tmp_path / "c", plain), out, reps=REPS)  # the same runs, not measured: kept as they are
    assert json.loads(path.read_text())["transfer"][0]["success_rate"] == 0.25
    more = [with_transfer(r, 0.5, task="PAGAR/DoorKey-5x5-v0") for r in measured]  # a measurement on another task
    publish(_results(tmp_path / "d", more), out, reps=REPS)
    assert [e["task"] for e in json.loads(path.read_text())["transfer"]] == ["PAGAR/DoorKey-6x6-v0",
                                                                              "PAGAR/DoorKey-5x5-v0"]
    other = [with_transfer(r, 0.75) for r in plain]  # another measurement of the same: refused
    with pytest.raises(Exception, match="already holds another transfer measurement on PAGAR/DoorKey-6x6-v0"):
        publish(_results(tmp_path / "e", other), out, reps=REPS)
    changed = [{**r, "wall_time_s": 2.0} for r in measured]  # measured and otherwise different: refused
    with pytest.raises(Exception, match="already holds a different run of cell"):
        publish(_results(tmp_path / "f", changed), out, reps=REPS)


@pytest.mark.slow
def test_the_boards_show_transfer_only_where_runs_were_measured_by_the_protocol(tmp_path):
    """A transfer entry off the boards (other episodes, another task) changes no byte of a
    board; measured runs add the column to the ranking and the per-task tables, of the
    Markdown and of the page, and the claim rows PAGAR against its base once enough are."""
    from synthetic_runs import with_transfer

    grid = _grid(seeds=range(5))
    base = tmp_path / "base"
    publish(_results(tmp_path / "a", grid), base, reps=REPS)
    off = tmp_path / "off"
    publish(_results(tmp_path / "b", [with_transfer(with_transfer(r, 0.5, episodes=5), 0.5, task="DoorKey-5x5")
                                      for r in grid]), off, reps=REPS)
    same = [rel for rel in _digest(base) if not rel.startswith("runs/")]
    assert {rel: _digest(base)[rel] for rel in same} == {rel: _digest(off)[rel] for rel in same}
    measured = [with_transfer(r, 0.2 * r["seed"]) if r["seed"] < 4 or r["algo"] == "gail" else r for r in grid]
    out = tmp_path / "measured"
    data = publish(_results(tmp_path / "c", measured), out, reps=REPS)
    (board,) = data["boards"]
    assert board["transfer_runs"] == 18 and "transfer_claims" not in board  # minigrid-small has no claims
    cells = {e["algo"]: (e["transfer"], e["transfer_runs"]) for e in board["entries"]}
    assert cells["gail"][1] == 10 and cells["pagar-gail"][1] == 8  # 4 seeds on each task
    md = (out / "minigrid-small.md").read_text()
    assert md.count("transfer: IQM success of a fresh agent on the run's reward [95% CI] (runs)") == 2
    assert "(8 of 10 runs) |" in md and "(4 of 5 runs) |" in md
    page = (out / "index.html").read_text()
    assert "<button type=\"button\">transfer: IQM success of a fresh agent" in page
