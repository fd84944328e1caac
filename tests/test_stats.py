"""Statistics: our aggregates against rliable's own functions, seeding, boards from records."""

import copy

import numpy as np
import pytest
from rliable import library, metrics

from pagar_bench import leaderboard, report, stats
from pagar_bench.errors import PagarBenchError
from pagar_bench.protocol import record_placement, record_suite
from synthetic_runs import make_record

REPS = 200


def _scores(seed, runs=5, tasks=2, levels=None):
    rng = np.random.default_rng(seed)
    if levels:
        return rng.integers(0, levels + 1, (runs, tasks)) / levels  # success rates, with ties
    return rng.random((runs, tasks))


@pytest.mark.parametrize("seed", range(20))
def test_fast_metrics_give_rliables_bits(seed):
    x, y = _scores(seed, runs=3 + seed % 7, levels=4 if seed % 2 else None), _scores(seed + 100, runs=2 + seed % 5)
    assert stats.iqm(x) == metrics.aggregate_iqm(x)
    assert stats.probability_of_improvement(x, y) == metrics.probability_of_improvement(x, y)
    assert stats.probability_of_improvement(x, x) == 0.5
    taus = np.asarray(stats.PROFILE_TAUS)
    assert np.array_equal(stats.score_distribution(x, taus), library.score_distributions(x, taus))
    c = np.random.default_rng(seed).random((4, 3, 11))
    assert np.array_equal(stats.iqm_over_checkpoints(c), [metrics.aggregate_iqm(c[..., k]) for k in range(11)])


def test_aggregates_match_rliable_called_directly_on_the_same_matrix():
    scores = {"gail": _scores(1, levels=20), "pagar-gail": _scores(2, levels=20)}
    ours = stats.aggregates(scores, reps=REPS, seed=7)
    for algo, matrix in scores.items():
        np.random.seed(stats.seed_for(7, "aggregates", "success", algo))
        func = lambda s: np.array([metrics.aggregate_iqm(s), metrics.aggregate_mean(s),
                                   metrics.aggregate_optimality_gap(s)])
        point, ci = library.get_interval_estimates({algo: matrix}, func, reps=REPS)
        for i, m in enumerate(stats.AGGREGATE_METRICS):
            assert ours[algo][m] == (point[algo][i], ci[algo][0][i], ci[algo][1][i])
        assert ours[algo]["iqm"][0] == pytest.approx(np.mean(np.sort(matrix.ravel())[2:8]))  # IQM of 10 by hand
        assert ours[algo]["mean"][0] == pytest.approx(matrix.mean())
        assert ours[algo]["iqm"][1] <= ours[algo]["iqm"][0] <= ours[algo]["iqm"][2]


def test_improvement_matches_rliable_and_the_reverse_is_its_mirror():
    scores = {"a": _scores(3, runs=6, levels=10), "b": _scores(4, runs=4, levels=10), "c": _scores(5, runs=5)}
    ours = stats.improvement(scores, reps=REPS, seed=0)
    assert len(ours) == 6
    np.random.seed(stats.seed_for(0, "improvement", "a", "b"))
    point, ci = library.get_interval_estimates({"ab": [scores["a"], scores["b"]]}, metrics.probability_of_improvement,
                                               reps=REPS)
    assert ours[("a", "b")] == (point["ab"], ci["ab"][0], ci["ab"][1])  # P(a > b): the candidate first
    p, lo, hi = ours[("a", "b")]
    assert ours[("b", "a")] == pytest.approx((1 - p, 1 - hi, 1 - lo))
    assert metrics.probability_of_improvement(scores["b"], scores["a"]) == pytest.approx(1 - p)


def test_profiles_and_sample_efficiency_match_rliable():
    scores = {"x": _scores(6, levels=5)}
    ours = stats.profiles(scores, reps=REPS, seed=1)
    np.random.seed(stats.seed_for(1, "profile", "x"))
    prof, ci = library.create_performance_profile(scores, np.asarray(stats.PROFILE_TAUS), reps=REPS)
    assert np.array_equal(ours["x"][0], prof["x"]) and np.array_equal(ours["x"][1], ci["x"][0])
    assert np.array_equal(ours["x"][2], ci["x"][1])
    curves = {"x": np.random.default_rng(0).random((5, 2, 11))}
    eff = stats.sample_efficiency(curves, reps=REPS, seed=1)
    np.random.seed(stats.seed_for(1, "curve", "x"))
    point, ci = library.get_interval_estimates(
        curves, lambda s: np.array([metrics.aggregate_iqm(s[..., k]) for k in range(s.shape[-1])]), reps=REPS)
    assert np.array_equal(eff["x"][0], point["x"]) and np.array_equal(eff["x"][1], ci["x"][0])


@pytest.mark.parametrize("runs", [3, 10])
def test_task_means_match_rliable_called_directly(runs):
    matrix = _scores(9, runs=runs, levels=None if runs == 3 else 7)
    ours = stats.task_means({"a": matrix}, reps=REPS, seed=2, tasks=["t0", "t1"])["a"]
    for t, name in enumerate(["t0", "t1"]):
        np.random.seed(stats.seed_for(2, "task", name, "a"))
        point, ci = library.get_interval_estimates({"a": matrix[:, [t]]}, metrics.aggregate_mean, reps=REPS)
        assert ours[t] == (point["a"], ci["a"][0], ci["a"][1])


def test_bootstraps_across_chunks_give_rliables_bits(monkeypatch):
    monkeypatch.setattr(stats, "BOOTSTRAP_ELEMENTS", 7 * 10 * 2)  # chunks of 7 resamples
    scores = {"a": _scores(8, runs=10, levels=4)}
    reps = 50
    np.random.seed(stats.seed_for(3, "aggregates", "success", "a"))
    point, ci = library.get_interval_estimates(scores, stats.aggregate_metrics, reps=reps)
    got = stats.aggregates(scores, reps=reps, seed=3)["a"]
    assert [got[m] for m in stats.AGGREGATE_METRICS] == [(point["a"][i], ci["a"][0][i], ci["a"][1][i]) for i in range(3)]
    with pytest.raises(PagarBenchError, match="positive integer"):
        stats.improvement_interval(scores["a"], scores["a"][:3], 0, 0)


def test_bootstraps_leave_the_callers_rng_alone_and_do_not_depend_on_the_other_algorithms():
    np.random.seed(42)
    expected = np.random.random()
    np.random.seed(42)
    one = stats.aggregates({"a": _scores(1)}, reps=REPS)
    assert np.random.random() == expected
    both = stats.aggregates({"a": _scores(1), "z": _scores(2)}, reps=REPS)
    assert both["a"] == one["a"]
    assert stats.aggregates({"a": _scores(1)}, reps=REPS, seed=1)["a"] != one["a"]


def _board_records():
    records = []
    for seed in range(4):
        for task in ("PAGAR/DoorKey-6x6-v0", "PAGAR/SimpleCrossingS9N1-v0"):
            frames = {"PAGAR/DoorKey-6x6-v0": 300_000, "PAGAR/SimpleCrossingS9N1-v0": 300_000}[task]
            records.append(make_record(task, "pagar-gail", seed, frames=frames, success=0.95, protagonist_share=0.5))
            records.append(make_record(task, "gail", seed, frames=frames, success=0.25 * seed))
    records.append(make_record("PAGAR/DoorKey-6x6-v0", "vail", 0, frames=300_000, success=1.0))  # one task only
    return records


def test_board_ranks_by_iqm_counts_acceptable_runs_and_keeps_the_frame_columns():
    boards = leaderboard.analyse(_board_records(), reps=REPS)
    assert [(b["suite"], b["demos"]) for b in boards] == [("minigrid-small", 10)]
    board = boards[0]
    top, second = board["entries"]
    assert (top["algo"], top["rank"], second["algo"]) == ("pagar-gail", 1, "gail")
    assert top["acceptable"] == 8 and top["runs"] == 8 and top["acceptance"][0] == 1.0
    assert second["acceptable"] == 0 and second["acceptance"][:2] == [0.0, 0.0]  # 0.75 < the 0.9 threshold
    assert top["iqm"][0] == pytest.approx(0.95) and second["mean"][0] == pytest.approx(0.375)
    assert top["frames"] == [300_000, 300_000] and top["protagonist_frames"] == [150_000, 150_000]
    assert top["seeds"] == "0-3" and top["runs_per_task"] == 4
    assert board["unranked"] == [{"algo": "vail", "reason": "no run on PAGAR/SimpleCrossingS9N1-v0", "runs": 1}]
    pair = {(d["x"], d["y"]): d["p"] for d in board["improvement"]}
    assert pair[("pagar-gail", "gail")][0] == pytest.approx(1.0) and pair[("gail", "pagar-gail")][0] == pytest.approx(0.0)
    # normalised return: (R - random) / (expert - random) with the recorded references
    from pagar_bench.tasks.references import normalised_return

    row = next(r for r in board["per_task"] if r["algo"] == "gail" and r["task"] == "PAGAR/DoorKey-6x6-v0")
    expected = np.mean([normalised_return("PAGAR/DoorKey-6x6-v0", 0.9 * 0.25 * s) for s in range(4)])
    assert row["normalised_return"] == pytest.approx(expected, abs=1e-6)  # rounded to 6 places in the JSON
    curves = board["curves"]
    assert curves["frames"][-1] == 300_000 and curves["algos"]["pagar-gail"]["protagonist_frames"][-1] == 150_000
    assert curves["algos"]["pagar-gail"]["iqm"][-1] == pytest.approx(0.95)
    assert curves["algos"]["pagar-gail"]["iqm"][5] == pytest.approx(0.475)  # halfway up the synthetic curve


def test_uneven_seed_counts_use_the_lowest_seeds_on_every_task_and_say_how_many_were_left_out():
    records = [r for r in _board_records() if not (r["algo"] == "gail" and r["seed"] == 3
                                                   and r["task"] == "PAGAR/DoorKey-6x6-v0")]
    gail = next(e for e in leaderboard.analyse(records, reps=REPS)[0]["entries"] if e["algo"] == "gail")
    assert (gail["runs_per_task"], gail["runs"], gail["left_out"], gail["seeds"]) == (3, 6, 1, "0-2")
    assert report.leaderboard_rows({"entries": [gail]})[0][-1] == "0-2 (3 per task; +1 on some tasks, not in this ranking)"
    # the per-task table counts every run of a task, the one the ranking leaves out included
    board = leaderboard.analyse(records, reps=REPS)[0]
    per_task = {(r["task"], r["algo"]): r for r in board["per_task"]}
    s9n1 = per_task[("PAGAR/SimpleCrossingS9N1-v0", "gail")]
    assert (s9n1["runs"], per_task[("PAGAR/DoorKey-6x6-v0", "gail")]["runs"]) == (4, 3)
    assert s9n1["success"][0] == pytest.approx(np.mean([0.25 * s for s in range(4)]))
    # and a task's row does not depend on the other tasks' runs: the same as on a board of it alone
    alone = leaderboard.analyse([r for r in records if r["task"] == "PAGAR/SimpleCrossingS9N1-v0"], reps=REPS)[0]
    assert next(r for r in alone["per_task"] if r["algo"] == "gail") == s9n1
    assert report.PER_TASK_TITLE + ":" in report.board_markdown(board)


def test_a_task_with_fewer_runs_so_far_waits_beside_the_ranking_until_it_holds_as_much():
    s9n1 = "PAGAR/SimpleCrossingS9N1-v0"

    def board(s9n1_seeds):
        records = [r for r in _board_records() if r["algo"] != "vail" and (r["task"] != s9n1 or r["seed"] < s9n1_seeds)]
        return leaderboard.analyse(records, reps=REPS)[0]

    # a sweep under way: 4 seeds of DoorKey against 1 of S9N1 a side. Ranking over both would
    # hold 2 x (1 + 1) runs, over DoorKey alone 4 + 4: DoorKey it is, S9N1 beside it
    early = board(1)
    assert early["tasks"] == ["PAGAR/DoorKey-6x6-v0"] and early["unranked"] == []
    assert [e["runs_per_task"] for e in early["entries"]] == [4, 4]
    # the S9N1 runs are not "left out" of the ranking's rectangle: they wait beside it
    assert [(e["left_out"], e["unranked_task_runs"]) for e in early["entries"]] == [(0, 1), (0, 1)]
    assert early["partial_tasks"] == [{"task": s9n1, "runs": {"gail": 1, "pagar-gail": 1}}]
    # a task not ranked yet still gets its learning curves
    assert early["task_curves"][s9n1]["gail"]["runs"] == 1 and len(early["task_curves"]) == 2
    assert {(r["task"], r["algo"], r["runs"]) for r in early["per_task"]} >= {(s9n1, "gail", 1), (s9n1, "pagar-gail", 1)}
    text = report.board_markdown(early)
    assert "Not in the ranking yet" in text and "SimpleCrossingS9N1-v0 (runs so far: gail 1, pagar-gail 1)" in text
    # at 2 seeds both ways hold 8 runs: the tie goes to more tasks
    later = board(2)
    assert later["tasks"] == ["PAGAR/DoorKey-6x6-v0", s9n1] and later["partial_tasks"] == []
    assert [e["runs_per_task"] for e in later["entries"]] == [2, 2] and "Not in the ranking" not in report.board_markdown(later)


def test_runs_off_a_suite_budget_go_to_the_custom_board_and_boards_split_by_demos():
    records = [make_record(seed=s, frames=1000, demos=d) for s in range(2) for d in (1, 10)]
    boards = leaderboard.analyse(records, reps=REPS)
    assert [(b["suite"], b["demos"], b["title"]) for b in boards] == [
        ("custom", 1, "custom, 1 demonstration"), ("custom", 10, "custom, 10 demonstrations")]


@pytest.mark.parametrize("change", [{"eval_episodes": 5}, {"final_eval_episodes": 10}, {"eval_every": 1000},
                                    {"eval_deterministic": True}, {"demo_seed": 3}, {"overrides": {"lr": 0.01}}])
def test_a_run_at_a_suites_budget_but_not_with_its_settings_is_ranked_on_the_custom_board(change):
    base = make_record("PAGAR/DoorKey-6x6-v0", "gail", 0, frames=600_000)
    assert leaderboard.board_key(base) == ("minigrid", 10, "optimal")
    other = {**base, "run": {**base["run"], **change}}
    assert leaderboard.board_key(other) == ("custom", 10, "optimal")


def test_a_custom_runs_placement_says_why_it_is_not_the_suites():
    base = make_record("PAGAR/DoorKey-6x6-v0", "gail", 0, frames=600_000)
    assert record_placement(base) == ("minigrid", "")
    board, why = record_placement({**base, "run": {**base["run"], "eval_episodes": 5}})
    # each suite that runs the task at that budget, with what differs from its cell
    assert board == "custom" and why == ("minigrid: eval_episodes=5 (the suite's: 30); "
                                         "doorkey6: eval_episodes=5 (the suite's: 30)")
    board, why = record_placement(make_record("PAGAR/DoorKey-6x6-v0", "gail", 0, frames=1234))
    assert board == "custom" and why == "no suite runs PAGAR/DoorKey-6x6-v0 at 1,234 frames from its own demonstrations"


def test_what_does_not_change_a_runs_protocol_keeps_it_on_the_suites_board():
    base = make_record("PAGAR/DoorKey-6x6-v0", "gail", 0, frames=600_000)
    # how often it saved itself; its own task named as the source of its demonstrations
    for change in ({"checkpoint_every": 12_345}, {"demo_task": "PAGAR/DoorKey-6x6-v0"}):
        assert record_suite({**base, "run": {**base["run"], **change}}) == "minigrid", change
    # a submission stating only what the schema requires is not judged by defaults it never chose
    bare = {k: base["run"][k] for k in ("task", "demos", "frames", "seed")}
    assert record_suite({**base, "algo": "bc", "run": {**bare, "algo": "bc"}}) == "minigrid"
    # no sweep cell has 0 demonstrations: a board of its own, not a crash
    zero = {**base, "run": {**base["run"], "demos": 0}, "demos": {**base["demos"], "episodes": 0}}
    assert leaderboard.board_key(zero) == ("custom", 0, "optimal")


def test_a_run_made_with_other_learner_settings_than_the_suites_is_ranked_on_the_custom_board():
    from pagar_bench.algorithms import learner_class
    from pagar_bench.tasks import spec

    base = make_record("PAGAR/DoorKey-6x6-v0", "gail", 0, frames=600_000)
    lr = learner_class("gail").default_config(spec("PAGAR/DoorKey-6x6-v0")).lr
    assert record_suite({**base, "learner_config": {"lr": lr}}) == "minigrid"
    # a hyperparameter tuned by hand (or a default changed since): another experiment
    assert record_suite({**base, "learner_config": {"lr": lr * 3}}) == "custom"
    # somebody else's algorithm (a submission) follows the protocol by its evaluation and demonstrations
    theirs = {**base, "algo": "bc", "learner_config": {"lr": 5.0}, "run": {**base["run"], "algo": "bc",
                                                                           "overrides": {"lr": 5.0}}}
    assert record_suite(theirs) == "minigrid"
    assert record_suite({**theirs, "run": {**theirs["run"], "final_eval_episodes": 20}}) == "custom"


def test_same_records_same_report_byte_for_byte():
    a = report.format_report(leaderboard.analyse(_board_records(), reps=REPS))
    b = report.format_report(leaderboard.analyse(list(reversed(_board_records())), reps=REPS))
    assert a == b and "| 1 | pagar-gail | 8/8 = 1.00" in a


def test_markdown_cells_escape_html_and_pipes():
    assert report.md_escape("<script>alert(1)</script>|x") == "&lt;script&gt;alert(1)&lt;/script&gt;&#124;x"


def _claim_board(seeds, cand_success, base_success, algos=("pagar-gail", "gail"),
                 tasks=(("PAGAR/DoorKey-6x6-v0", 600_000), ("PAGAR/SimpleCrossingS9N1-v0", 2_000_000))):
    records = [make_record(task, a, s, frames=frames, episodes=20,
                           success=(cand_success if a.startswith("pagar") else base_success)[s % 5],
                           protagonist_share=0.5 if a.startswith("pagar") else 1.0)
               for a in algos for s in seeds for task, frames in tasks]
    boards = leaderboard.analyse(records, reps=REPS)
    assert [b["suite"] for b in boards] == ["minigrid"]
    # the row over every task the claim has runs on (the last of each claim's rows)
    return {**{(c["candidate"], c["baseline"]): c for c in boards[0]["claims"]}, "rows": boards[0]["claims"]}


def test_the_papers_claims_are_checked_with_the_probability_of_improvement():
    ahead = _claim_board(range(5), [0.9, 0.95, 1.0, 0.85, 0.9], [0.3, 0.4, 0.2, 0.5, 0.35])
    claim_rows = ahead.pop("rows")
    assert [(r["candidate"], r["on"]) for r in claim_rows[:3]] == [
        ("pagar-gail", ["DoorKey-6x6-v0"]), ("pagar-gail", ["SimpleCrossingS9N1-v0"]),
        ("pagar-gail", ["DoorKey-6x6-v0", "SimpleCrossingS9N1-v0"])]  # each task, then all of them
    assert all(r["verdict"] == "equal env frames: final supported, sooner supported; equal protagonist frames (the "
                              "paper's): success there supported, sooner supported" for r in claim_rows[:3])
    # at equal protagonist frames the baseline is read halfway through its run (the synthetic
    # curves reach half their final success there): PAGAR's 300k protagonist frames on DoorKey-6x6
    assert claim_rows[0]["matched_protagonist_frames"] == [300_000] and claim_rows[0]["matched"][0] == 1.0
    # and averaged up to there: PAGAR's whole curve (mean success 0.45 at 0.9 final) against the
    # first half of the baseline's (0.1 at 0.4 final)
    assert claim_rows[0]["matched_area"][0] == 1.0
    c = ahead[("pagar-gail", "gail")]
    assert c["final"][0] == 1.0 and c["final"][1] > 0.5 and c["runs"] == [5, 5]
    assert c["on"] == ["DoorKey-6x6-v0", "SimpleCrossingS9N1-v0"]
    assert c["verdict"].startswith("equal env frames: final supported, sooner supported; equal protagonist frames")
    assert ahead[("pagar-vail", "vail")]["verdict"] == "not run yet" and \
        ahead[("pagar-vail", "vail")]["missing"] == ["pagar-vail", "vail"]
    behind = _claim_board(range(5), [0.3, 0.4, 0.2, 0.5, 0.35], [0.9, 0.95, 1.0, 0.85, 0.9])
    assert behind[("pagar-gail", "gail")]["verdict"].startswith("equal env frames: final contradicted, sooner contradicted")
    level = _claim_board(range(5), [0.5, 0.9, 0.2, 0.7, 0.4], [0.6, 0.3, 0.8, 0.5, 0.4])
    assert level[("pagar-gail", "gail")]["verdict"].startswith("equal env frames: final inconclusive, sooner inconclusive")
    few = _claim_board(range(3), [0.9, 0.95, 1.0, 0, 0], [0.3, 0.4, 0.2, 0, 0])
    assert few[("pagar-gail", "gail")]["verdict"] == "no verdict before 5 runs per task on each side"
    rows = report.claim_rows([{"demos": 10, "claims": [ahead[("pagar-gail", "gail")]]}])
    assert rows[0][:4] == ["10", "pagar-gail > gail", "DoorKey-6x6-v0, SimpleCrossingS9N1-v0", "5 vs 5"]
    assert rows[0][-1].startswith("equal env frames: final supported")
    text = report.claims_markdown([{"demos": 10, "claims": claim_rows}])
    assert text.startswith("## What the paper claims") and "\n> PAGAR-GAIL and PAGAR-VAIL reach a higher return" in text
    assert "(Zhou &amp; Li (NeurIPS 2024), in our words)" in text
    # the bottom line: the paper's reading over all the claim's tasks, of the pairs with a verdict only
    short = report.claims_in_short([{"demos": 10, "claims": claim_rows}])
    assert short.startswith("In short, on the paper's reading (the area under the success curve at equal "
                            "protagonist frames") and report.md_escape(short) in text
    assert f"with 10 demonstrations, pagar-gail > gail supported {report.fmt_interval(c['matched_area'])}" in short
    assert "pagar-vail > vail" not in short  # not run: no verdict to give
    # then the same pairs at equal env frames: the area over the whole budget
    assert short.index("at equal protagonist frames") < short.index("At equal env frames (the area over the whole "
                                                                     "budget, PAGAR's two policies counted; not the "
                                                                     "paper's axis")
    assert f"pagar-gail > gail supported {report.fmt_interval(c['area'])}" in short.split("At equal env frames")[1]
    # every synthetic run learns from demonstration set 0: the intervals do not cover that draw
    assert all(r["demo_sets"] == [0] for r in claim_rows if r["final"] is not None)
    assert report.md_escape(report.claims_demo_note(claim_rows)) in text
    assert "demonstration set 0 of the task it learns from" in report.claims_demo_note(claim_rows)
    two_sets = [{**claim_rows[0], "demo_sets": [0]}, {**claim_rows[1], "demo_sets": [1]}]
    assert report.claims_demo_note(two_sets).startswith("The runs these claims compare learn from demonstration sets 0, 1")
    assert report.claims_demo_note([{k: v for k, v in r.items() if k != "demo_sets"} for r in claim_rows]) == ""
    few_rows = few.pop("rows")
    assert report.claims_in_short([{"demos": 10, "claims": few_rows}]) == ""  # 3 runs a side: no verdict yet
    assert "In short" not in report.claims_markdown([{"demos": 10, "claims": few_rows}])


def test_a_claims_demo_sets_are_those_of_the_runs_it_compares():
    """A sixth baseline seed on one task only, learnt from another demonstration set: the
    DoorKey-6x6 row compares it (6 against 5) and names its set; the row over both tasks
    compares each side's runs of every task (5 a side) and does not."""
    tasks = (("PAGAR/DoorKey-6x6-v0", 600_000), ("PAGAR/SimpleCrossingS9N1-v0", 2_000_000))
    records = [make_record(t, a, s, frames=f, episodes=20, success=0.5 + 0.1 * (s % 5),
                           protagonist_share=0.5 if a.startswith("pagar") else 1.0)
               for a in ("pagar-gail", "gail") for s in range(5) for t, f in tasks]
    extra = make_record(tasks[0][0], "gail", 5, frames=600_000, episodes=20, success=0.5)
    extra["demos"]["seed"] = 3
    rows = [c for c in leaderboard.analyse(records + [extra], reps=REPS)[0]["claims"] if c["baseline"] == "gail"]
    assert [(r["on"], r["runs"], r["demo_sets"]) for r in rows] == [
        (["DoorKey-6x6-v0"], [5, 6], [0, 3]), (["SimpleCrossingS9N1-v0"], [5, 5], [0]),
        (["DoorKey-6x6-v0", "SimpleCrossingS9N1-v0"], [5, 5], [0])]


def test_a_claims_caveat_is_stored_with_its_rows_and_printed_once_under_the_claim():
    from pagar_bench.tasks.suites import IQ_LEARN_CAVEAT

    rows = _claim_board(range(5), [0.9, 0.95, 1.0, 0.85, 0.9], [0.3, 0.4, 0.2, 0.5, 0.35]).pop("rows")
    # the IQ-Learn pairs carry it (each task's row and the row over all), the others do not
    assert {(r["baseline"], r.get("caveat")) for r in rows} == {("gail", None), ("vail", None),
                                                                ("iq-learn", IQ_LEARN_CAVEAT)}
    assert "update_parameters(demos, exps)" in IQ_LEARN_CAVEAT
    text = report.claims_markdown([{"demos": 1, "claims": rows}, {"demos": 10, "claims": rows}])
    assert text.count(report.md_escape(IQ_LEARN_CAVEAT)) == 1
    # after the quoted claim, before the explanation of the readings
    assert text.index("\n> PAGAR-GAIL") < text.index(report.md_escape(IQ_LEARN_CAVEAT)) < \
        text.index(report.md_escape(report.CLAIMS_EXPLAINED))
    # rows without one (an older leaderboard.json) print none
    bare = [{k: v for k, v in r.items() if k != "caveat"} for r in rows]
    assert report.claim_caveats(bare) == [] and "IQ-Learn rows" not in report.claims_markdown([{"demos": 1, "claims": bare}])


def _same_curve_records(successes):
    """PAGAR-GAIL and GAIL on DoorKey-6x6 (600k frames), 5 seeds each, with one learning curve
    over env frames: ``successes`` at evenly spaced checkpoints, the last the final success.
    PAGAR's protagonist has half of each checkpoint's frames."""
    records = []
    for algo, share in (("pagar-gail", 0.5), ("gail", 1.0)):
        for seed in range(5):
            r = make_record("PAGAR/DoorKey-6x6-v0", algo, seed, frames=600_000, success=successes[-1],
                            protagonist_share=share)
            point = r["curve"][-1]
            frames = [round(600_000 * i / (len(successes) - 1)) for i in range(len(successes))]
            r["curve"] = [{**point, "frames": f, "protagonist_frames": int(f * share), "success_rate": v, "mean_return": v}
                          for f, v in zip(frames, successes)]
            records.append(r)
    (board,) = leaderboard.analyse(records, reps=REPS)
    (row, _unrun) = [c for c in board["claims"] if (c["candidate"], c["baseline"]) == ("pagar-gail", "gail")]
    return board, row


def test_sooner_at_equal_protagonist_frames_is_the_area_up_to_the_frames_both_reached():
    """Both sides reach success 1.0 halfway through their runs (checkpoints every quarter), so
    they tie at an equal budget (final and area) and at the protagonist frames both reached;
    PAGAR's protagonist got there on half the frames, which only the area at equal
    protagonist frames sees."""
    board, row = _same_curve_records([0.0, 0.0, 1.0, 1.0, 1.0])
    assert row["on"] == ["DoorKey-6x6-v0"] and row["matched_protagonist_frames"] == [300_000]
    assert [row[k][0] for k in ("final", "area", "matched", "matched_area")] == [0.5, 0.5, 0.5, 1.0]
    # every run at 1.00 on the first three readings: tied, every resample exactly 0.5
    assert row["verdict"] == ("equal env frames: final tied, sooner tied; equal protagonist frames (the paper's): "
                              "success there tied, sooner supported")
    # the per-task curves (the paper's Figure 2) put each algorithm on its own protagonist frames
    curves = board["task_curves"]["PAGAR/DoorKey-6x6-v0"]
    assert [curves[a]["protagonist_frames"][-1] for a in ("pagar-gail", "gail")] == [300_000, 600_000]
    # and the per-task table shows both counts: the budget in env frames and the protagonist's share
    assert [(r[1], r[3], r[4]) for r in report.per_task_rows(board)] == [("gail", "600,000", "600,000"),
                                                                       ("pagar-gail", "600,000", "300,000")]
    assert curves["gail"]["runs"] == 5 and curves["gail"]["iqm"][5:] == [1.0] * 6 and curves["gail"]["iqm"][0] == 0


def test_at_equal_protagonist_frames_both_sides_are_read_at_the_same_checkpoints():
    """Checkpoints are spaced in env frames, so PAGAR's protagonist is evaluated twice as
    often per protagonist frame. Here both reach 1.0 at the first checkpoint after 0: PAGAR's
    at 150k protagonist frames, the baseline's at 300k, and the baseline was not evaluated in
    between. Read on its own checkpoints PAGAR would be 'sooner' for having been looked at
    where the baseline's curve is a straight line; on the baseline's checkpoints they tie."""
    _board, row = _same_curve_records([0.0, 1.0, 1.0])
    assert row["matched_protagonist_frames"] == [300_000]
    assert row["matched_area"] == [0.5, 0.5, 0.5] and row["verdicts"]["matched_area"] == "tied"
    runs = [{"curve": [{"protagonist_frames": f} for f in frames]}
            for frames in ([0, 75, 150, 225, 300], [0, 150, 300, 450, 600], [0, 100, 200, 300])]
    assert leaderboard.common_knots(runs[:2], 300).tolist() == [0, 150, 300]  # the coarser run's, up to there
    assert leaderboard.common_knots(runs[:2], 200).tolist() == [0, 150, 200]  # and the end itself
    assert leaderboard.common_knots(runs, 300).tolist() == [0, 150, 300]


def _contrast_records(success_by_demos):
    """PAGAR-GAIL and GAIL on DoorKey-6x6, 5 seeds, at each demonstration count: final
    successes (candidate's, baseline's) a seed."""
    return [make_record("PAGAR/DoorKey-6x6-v0", algo, s, frames=600_000, demos=n, success=side[s],
                        protagonist_share=0.5 if algo == "pagar-gail" else 1.0)
            for n, sides in success_by_demos.items() for algo, side in zip(("pagar-gail", "gail"), sides)
            for s in range(5)]


def test_most_of_all_with_one_demonstration_is_the_gap_with_one_minus_the_gap_with_ten():
    ahead, level = [0.9, 0.95, 1.0, 0.85, 0.9], [0.3, 0.4, 0.2, 0.5, 0.35]
    # 1 demo: PAGAR well ahead (P = 1); 10 demos: the same runs on both sides (P = 0.5)
    boards = leaderboard.analyse(_contrast_records({1: (ahead, level), 10: (level, level)}), reps=REPS)
    assert [b["demos"] for b in boards] == [1, 10] and "demo_contrast" not in boards[1]
    (row,) = [c for c in boards[0]["demo_contrast"] if c["baseline"] == "gail"]
    assert row["on"] == ["DoorKey-6x6-v0"] and row["demos"] == [1, 10] and row["runs"] == [[5, 5], [5, 5]]
    assert row["final"][0] == 0.5 and row["final"][1] > 0  # 1.0 - 0.5, its CI above 0
    assert row["verdict"].startswith("equal env frames: final supported, sooner supported")
    # the same gap at both counts: no contrast
    same = leaderboard.analyse(_contrast_records({1: (ahead, level), 10: (ahead, level)}), reps=REPS)
    (row,) = [c for c in same[0]["demo_contrast"] if c["baseline"] == "gail"]
    assert row["final"] == [0.0, 0.0, 0.0] and row["verdict"].startswith("equal env frames: final tied")
    # wider with 10: contradicted
    wider = leaderboard.analyse(_contrast_records({1: (level, level), 10: (ahead, level)}), reps=REPS)
    assert [c for c in wider[0]["demo_contrast"] if c["baseline"] == "gail"][0]["verdict"].startswith(
        "equal env frames: final contradicted")
    # on the page: its own table after the claims, the counts in its header
    header, rows = report.contrast_table(boards)[1:]
    assert header[2] == "runs per task (1 demo; 10)" and header[3].startswith("P with 1 minus P with 10")
    assert rows[0][:3] == ["pagar-gail > gail", "DoorKey-6x6-v0", "5 vs 5; 5 vs 5"]
    assert "Most of all with 1 demonstration?" in report.claims_markdown(boards)
    # what the runs learn from, read off their records
    assert row["demo_sets"] == [[0], [0]]
    explained = report.contrast_table(boards)[0]
    assert "(they share seeds and the first demonstration:" in explained
    assert ("every run of a task with 1 demonstration learns from the same one, the first episode of the task's "
            "demonstration set 0, and every run with 10 from that set's first 10: the verdicts are about these "
            "demonstrations.") in explained
    other = _contrast_records({1: (ahead, level), 10: (level, level)})
    for r in other[:3]:
        r["demos"]["seed"] = 4
    moved = leaderboard.analyse(other, reps=REPS)
    assert [c for c in moved[0]["demo_contrast"] if c["baseline"] == "gail"][0]["demo_sets"] == [[0, 4], [0]]
    explained = report.contrast_table(moved)[0]
    assert "(they share seeds:" in explained and "from demonstration sets 0, 4 with 1 and 0 with 10." in explained
    assert report._demo_sets_said(2, 10, {(0, 3), (1, 3)}).startswith(
        "every run of a task with 2 demonstrations learns from the same 2, the first 2 episodes of the task's "
        "demonstration set 3, and every run with 10 from that set's first 10")
    # rows that do not say (a leaderboard.json from before demo_sets): no garbled list
    older = copy.deepcopy(boards)
    for row in (c for b in older for c in b.get("demo_contrast", [])):
        row.pop("demo_sets")
    explained = report.contrast_table(older)[0]
    assert "(they share seeds:" in explained and "which demonstration sets the runs learn from is in their records." \
        in explained
    # the suite's counts, 1 and 10, whatever else was run: a 20-demonstration board changes nothing
    extra = leaderboard.analyse(_contrast_records({1: (ahead, level), 10: (level, level), 20: (level, ahead)}), reps=REPS)
    assert [b["demos"] for b in extra] == [1, 10, 20]
    assert extra[0]["demo_contrast"] == boards[0]["demo_contrast"]
    # one demonstration count only: nothing to contrast
    assert all("demo_contrast" not in b for b in leaderboard.analyse(_contrast_records({1: (ahead, level)}), reps=REPS))


def test_a_claim_is_checked_on_its_own_tasks_only():
    """The minigrid claim is about DoorKey-6x6 and S9N1: with runs on DoorKey-6x6 alone it
    shows the numbers and the verdict there, and a row saying S9N1 has not run (no row over
    all the claim's tasks before it has); a run on a task outside the claim changes nothing."""
    one = _claim_board(range(5), [0.9, 0.95, 1.0, 0.85, 0.9], [0.3, 0.4, 0.2, 0.5, 0.35],
                       tasks=(("PAGAR/DoorKey-6x6-v0", 600_000),))
    rows = [r for r in one["rows"] if r["candidate"] == "pagar-gail" and r["baseline"] == "gail"]
    assert [r["on"] for r in rows] == [["DoorKey-6x6-v0"], []]
    assert rows[0]["final"][0] == 1.0 and rows[0]["verdict"].startswith("equal env frames: final supported")
    assert rows[1]["verdict"] == "not run yet" and rows[1]["final"] is None
    assert rows[1]["missing"] == ["pagar-gail on SimpleCrossingS9N1-v0", "gail on SimpleCrossingS9N1-v0"]
    shown = report.claim_rows([{"demos": 10, "claims": rows}])
    assert shown[1][-1] == "not run yet (pagar-gail on SimpleCrossingS9N1-v0, gail on SimpleCrossingS9N1-v0)"
    from pagar_bench.tasks.suites import SUITES

    transfer = SUITES["minigrid-transfer"].claims[0]
    assert transfer.tasks == ("PAGAR/SimpleCrossingS9N2-v0", "PAGAR/SimpleCrossingS9N3-v0")  # not FourRooms
    assert transfer.also_on == ("PAGAR/FourRooms-v0",)


def test_a_task_outside_the_claim_gets_its_own_marked_row_and_no_part_in_the_verdict_over_all():
    """The transfer suite's FourRooms, which the paper does not plot: PAGAR behind there and
    ahead on the claim's tasks. Its row is shown, marked; the row over all tasks and the
    summary's verdicts on the claim are the claim's tasks' alone, and the summary names the
    outside row apart."""
    tasks = ("PAGAR/SimpleCrossingS9N2-v0", "PAGAR/SimpleCrossingS9N3-v0", "PAGAR/FourRooms-v0")
    by_algo = {a: {t: [make_record(t, a, s, frames=600_000, episodes=20,
                                   success=(0.2 if t.endswith("FourRooms-v0") else 0.9) if a == "pagar-gail" else 0.5,
                                   protagonist_share=0.5 if a == "pagar-gail" else 1.0) for s in range(5)]
                   for t in tasks} for a in ("pagar-gail", "gail")}
    rows = [r for r in leaderboard.check_claims("minigrid-transfer", by_algo, reps=REPS, seed=0) if r["baseline"] == "gail"]
    assert [(r["on"], r.get("outside_claim", False)) for r in rows] == [
        (["SimpleCrossingS9N2-v0"], False), (["SimpleCrossingS9N3-v0"], False),
        (["SimpleCrossingS9N2-v0", "SimpleCrossingS9N3-v0"], False), (["FourRooms-v0"], True)]
    assert rows[2]["final"][0] == 1.0 and rows[3]["final"][0] == 0.0  # ahead on the claim's, behind outside
    shown = report.claim_rows([{"demos": 10, "claims": rows}])
    assert shown[3][2] == "FourRooms-v0 (not part of the claim)" and shown[2][2] == "SimpleCrossingS9N2-v0, SimpleCrossingS9N3-v0"
    short = report.claims_in_short([{"suite": "minigrid-transfer", "demos": 10, "claims": rows}])
    claimed, outside = short.split(". Not part of the claim")
    assert claimed.count("pagar-gail > gail") == 2  # the row over the claim's tasks, at both frame counts
    assert f"pagar-gail > gail supported {report.fmt_interval(rows[2]['matched_area'])}" in claimed
    assert outside.startswith(" (a task of this suite the paper does not plot), the same readings: on FourRooms-v0 "
                              "with 10 demonstrations, at equal protagonist frames pagar-gail > gail ")
    assert f"at equal env frames pagar-gail > gail contradicted {report.fmt_interval(rows[3]['area'])}" in outside


@pytest.mark.parametrize("margin", [stats._DRAW_MARGIN, 0.01])  # 0.01: words run out, more are drawn
@pytest.mark.parametrize("shape", [((5, 2), (3, 2)), ((1, 3), (4, 3)), ((4, 1), (1, 1)), ((10, 2), (9, 2)), ((2, 7), (7, 7))])
def test_interleaved_draws_are_the_rep_by_rep_draws(monkeypatch, shape, margin):
    monkeypatch.setattr(stats, "_DRAW_MARGIN", margin)
    (shape_x, shape_y), reps = shape, 2 * stats.BOOTSTRAP_CHUNK + 1  # words carried from chunk to chunk
    np.random.seed(4)
    one_by_one = [(np.random.randint(0, shape_x[0], size=shape_x), np.random.randint(0, shape_y[0], size=shape_y))
                  for _ in range(reps)]
    np.random.seed(4)
    ix, iy = stats._interleaved_draws(shape_x, shape_y, reps)
    assert np.array_equal(ix, [a for a, _ in one_by_one]) and np.array_equal(iy, [b for _, b in one_by_one])


@pytest.mark.parametrize("shape", [((5, 1), (5, 1)), ((5, 2), (5, 2)), ((3, 3), (5, 3)), ((10, 2), (7, 2))])
@pytest.mark.parametrize("levels", [None, 4])
def test_improvement_interval_gives_rliables_bits(shape, levels):
    """All resamples at once: the same point, resamples and percentile interval as rliable's
    get_interval_estimates on probability_of_improvement, to the bit (ties included)."""
    rng = np.random.default_rng(sum(shape[0]) + (levels or 0))
    x, y = ((rng.integers(0, levels + 1, s) / levels) if levels else rng.random(s) for s in shape)
    np.random.seed(11)
    point, ci = library.get_interval_estimates({"xy": [x, y]}, metrics.probability_of_improvement, reps=REPS)
    state = np.random.get_state()
    assert stats.improvement_interval(x, y, REPS, 11) == (point["xy"], ci["xy"][0], ci["xy"][1])
    assert np.array_equal(np.random.get_state()[1], state[1])  # the caller's RNG left alone
    assert stats.improvement_interval(np.ones((4, 1)), np.ones((4, 1)), REPS, 0) == (0.5, 0.5, 0.5)


def test_a_five_against_five_verdict_does_not_hang_on_the_bootstrap_seed():
    """One candidate run beating 4 of 5 baseline runs, the others beating none: the bootstrapped
    P takes the values k * m / 25, and the exact 97.5% point is 0.48 (P(> 0.48) = 0.022). With
    2000 resamples some seeds put the CI's end at 0.60 (inconclusive); with the default
    IMPROVEMENT_REPS every seed finds 0.48: contradicted."""
    cand = np.array([[0.9], [0.1], [0.1], [0.1], [0.1]])
    base = np.array([[0.5], [0.5], [0.5], [0.5], [0.95]])
    assert stats.probability_of_improvement(cand, base) == pytest.approx(0.16)
    few = {stats.improvement_interval(cand, base, 2000, seed)[2] for seed in range(40)}
    assert few >= {0.48, 0.6}  # the verdict the seed picks
    highs = [stats.improvement_interval(cand, base, stats.IMPROVEMENT_REPS, seed)[2] for seed in range(3)]
    assert highs == [0.48] * 3 and leaderboard.verdict((0.16, 0.0, highs[0])) == "contradicted"


def test_exact_ties_share_a_rank_and_boards_do_not_share_resamples():
    records = [make_record("PAGAR/DoorKey-6x6-v0", algo, s, frames=300_000, success=1.0, demos=d)
               for algo in ("gail", "vail", "f-irl") for s in range(3) for d in (1, 10)]
    spread = [0.05, 0.3, 0.55, 0.1, 0.8, 0.45, 0.2, 0.65, 0.35, 0.9]
    records += [make_record("PAGAR/DoorKey-6x6-v0", "iq-learn", s, frames=300_000, success=spread[s], demos=d)
                for s in range(10) for d in (1, 10)]
    boards = leaderboard.analyse(records, reps=REPS)
    entries = boards[0]["entries"]
    assert [(e["algo"], e["rank"], e["tied"]) for e in entries] == [
        ("f-irl", 1, True), ("gail", 1, True), ("vail", 1, True), ("iq-learn", 4, False)]
    assert [row[0] for row in report.leaderboard_rows(boards[0])] == ["1=", "1=", "1=", "4"]
    # the same scores on two boards (1 and 10 demos): their own resamples, so other intervals
    one, ten = ({e["algo"]: e["iqm"] for e in b["entries"]} for b in boards)
    assert one["iq-learn"][0] == ten["iq-learn"][0] and one["iq-learn"] != ten["iq-learn"]


def test_ranks_decided_below_the_printed_digits_print_a_third_decimal():
    def entry(algo, rank, iqm, mean, tied=False):
        return {"algo": algo, "rank": rank, "tied": tied, "iqm": [iqm, iqm, 1.0], "mean": [mean, mean, 1.0],
                "acceptable": 3, "runs": 3, "acceptance": [1.0, 0.4, 1.0], "optimality_gap": [0.0, 0.0, 0.0],
                "normalised_iqm": None, "frames": [10, 10], "protagonist_frames": [10, 10], "seeds": "0-2",
                "runs_per_task": 3, "left_out": 0}

    # two tied at 1.000, then one at 0.998 (prints 1.00 too), then one well below
    board = {"entries": [entry("f-irl", 1, 1.0, 1.0, True), entry("vail", 1, 1.0, 1.0, True),
                         entry("gail", 3, 0.998, 0.998), entry("iq-learn", 4, 0.1, 0.1)]}
    rows = report.leaderboard_rows(board)
    assert [r[3] for r in rows] == ["1.000 [1.000, 1.000]", "1.000 [1.000, 1.000]", "0.998 [0.998, 1.000]",
                                    "0.10 [0.10, 1.00]"]
    assert [r[4].split(" ")[0] for r in rows] == ["1.000", "1.000", "0.998", "0.10"]
    assert rows[0][5] == "0.00 [0.00, 0.00]"  # the other columns keep 2
    # the same IQM as printed, means apart: the IQM decided the rank, so both show 3 decimals
    board["entries"][2] = entry("gail", 3, 0.998, 0.97)
    assert [r[3].split(" ")[0] for r in report.leaderboard_rows(board)] == ["1.000", "1.000", "0.998", "0.10"]
    # apart as printed: 2 decimals everywhere
    board["entries"][2] = entry("gail", 3, 0.9, 0.9)
    assert [r[3].split(" ")[0] for r in report.leaderboard_rows(board)] == ["1.00", "1.00", "0.90", "0.10"]


def test_reps_must_be_a_positive_integer():
    with pytest.raises(stats.PagarBenchError, match="reps must be a positive integer"):
        leaderboard.analyse(_board_records(), reps=0)


def test_a_custom_boards_task_curve_reads_runs_of_two_budgets_up_to_the_shorter():
    """Runs of one task at different budgets share the custom board; each point of its
    per-task curve averages the same frames of every run (the shortest budget's fractions),
    not the same fraction of budgets that differ, and the per-task table names both budgets."""
    records = [make_record("PAGAR/DoorKey-5x5-v0", "gail", s, frames=1000, success=1.0) for s in (0, 1)]
    records.append(make_record("PAGAR/DoorKey-5x5-v0", "gail", 2, frames=2000, success=1.0))
    (board,) = leaderboard.analyse(records, reps=REPS)
    assert board["suite"] == "custom"
    curve = board["task_curves"]["PAGAR/DoorKey-5x5-v0"]["gail"]
    assert curve["up_to_frames"] == 1000 and curve["protagonist_frames"][-1] == 1000.0
    # at 1000 frames the 2000-frame run is halfway up its curve (0.5), the others at 1.0
    assert curve["iqm"][-1] == pytest.approx(stats.iqm(np.array([1.0, 1.0, 0.5])))
    (row,) = report.per_task_rows(board)
    assert row[3] == "1,000-2,000" and row[4] == "1,000-2,000"  # its protagonist frames too: all of them
    # one budget: the curve is read to each run's own end, as before, and says nothing more
    (same,) = leaderboard.analyse(records[:2], reps=REPS)
    assert "up_to_frames" not in same["task_curves"]["PAGAR/DoorKey-5x5-v0"]["gail"]
    assert report.per_task_rows(same)[0][3] == "1,000"
    with pytest.raises(PagarBenchError, match="a curve of 1,000 frames read up to 2,000"):
        leaderboard.curve_at_fractions(records[0], budget=2000)


def test_a_verdict_says_tied_only_when_every_resample_is_the_null():
    assert leaderboard.verdict([0.5, 0.5, 0.5]) == "tied" and leaderboard.verdict([0.0, 0.0, 0.0], 0.0) == "tied"
    assert leaderboard.verdict([0.7, 0.5, 0.9]) == "inconclusive"  # an end at 0.5: not above it
    assert leaderboard.verdict([0.5, 0.3, 0.7]) == "inconclusive" and leaderboard.verdict([0.3, 0.1, 0.5]) == "inconclusive"
    assert leaderboard.verdict([0.8, 0.6, 0.9]) == "supported" and leaderboard.verdict([-0.2, -0.3, -0.1], 0.0) == "contradicted"


def test_a_board_whose_runs_all_learn_from_another_tasks_demonstrations_says_whose():
    s9n1 = "PAGAR/SimpleCrossingS9N1-v0"

    def transfer(seed, source=s9n1):
        record = make_record("PAGAR/SimpleCrossingS9N2-v0", "gail", seed, frames=1000)
        return {**record, "run": {**record["run"], "demo_task": source}}

    (board,) = leaderboard.analyse([transfer(0), transfer(1)], reps=REPS)
    assert board["title"] == "custom, 10 demonstrations of SimpleCrossingS9N1-v0"
    # its own task named as the source is not a transfer; a mix of sources names none
    (own,) = leaderboard.analyse([transfer(0, "PAGAR/SimpleCrossingS9N2-v0")], reps=REPS)
    assert own["title"] == "custom, 10 demonstrations"
    (mixed,) = leaderboard.analyse([transfer(0), make_record("PAGAR/SimpleCrossingS9N2-v0", "gail", 1, frames=1000)],
                             reps=REPS)
    assert mixed["title"] == "custom, 10 demonstrations"


def test_the_in_short_line_uses_each_rows_own_verdict_and_the_boards_title():
    """The summary repeats the table's words (decided on the unrounded P), not a second
    verdict of the stored, rounded values; the board is named as its title names it."""
    row = {"candidate": "pagar-gail", "baseline": "gail", "tasks": ["PAGAR/DoorKey-6x6-v0"], "on": ["DoorKey-6x6-v0"],
           "runs": [5, 5], "matched_area": [0.7, 0.5, 0.9], "area": [0.2, 0.0, 0.4],
           "verdicts": {"matched_area": "supported", "area": "contradicted"}}
    board = {"suite": "minigrid-transfer", "demos": 10, "title": "minigrid-transfer, 10 demonstrations of S9N1",
             "claims": [row]}
    short = report.claims_in_short([board])
    assert "with 10 demonstrations of S9N1, pagar-gail > gail supported 0.70 [0.50, 0.90]" in short
    assert ("At equal env frames (the area over the whole budget, PAGAR's two policies counted; not the paper's "
            "axis: PAGAR's protagonist has had half its baseline's interactions there): with 10 "
            "demonstrations of S9N1, pagar-gail > gail contradicted 0.20 [0.00, 0.40]") in short
    # the contrast of demonstration counts speaks of the gap's width, not of who is ahead
    gap = {**row, "candidate": "pagar-gail", "baseline": "iq-learn", "demos": [1, 10], "runs": [[5, 5], [5, 5]],
           "matched_area": [0.0, 0.0, 0.0], "verdicts": {"matched_area": "tied"}}
    wider = {**gap, "baseline": "gail", "matched_area": [0.3, 0.1, 0.5], "verdicts": {"matched_area": "supported"}}
    short = report.claims_in_short([{**board, "demos": 1, "demo_contrast": [gap, wider]}])
    assert ("P higher with 1 demonstration than with 10? (P with 1 minus P with 10) for pagar-gail > iq-learn P the "
            "same with both 0.00 [0.00, 0.00], for pagar-gail > gail P higher with fewer demonstrations 0.30 [0.10, "
            "0.50]") in short
    older = {**row}
    older.pop("verdicts")  # a leaderboard.json from before the words were stored: judged from the stored P
    assert "gail inconclusive 0.70" in report.claims_in_short([{**board, "claims": [older]}])
    assert "gail contradicted 0.20" in report.claims_in_short([{**board, "claims": [older]}])  # CI below 0.5


# ------------------------------------------------- transfer: a fresh agent on each run's reward

def _measured_board(measured, tasks=(("PAGAR/DoorKey-6x6-v0", 600_000), ("PAGAR/SimpleCrossingS9N1-v0", 2_000_000)),
                    algos=("pagar-gail", "gail"), seeds=range(6)):
    """The minigrid board of ``algos`` x ``seeds`` on ``tasks``; ``measured(algo, task, seed)``:
    the fresh agent's success on that run's reward, or None where the run was not measured."""
    from synthetic_runs import with_transfer

    records = []
    for a in algos:
        for s in seeds:
            for task, frames in tasks:
                r = make_record(task, a, s, frames=frames, success=0.5,
                                protagonist_share=0.5 if a.startswith("pagar") else 1.0)
                success = measured(a, task, s)
                records.append(r if success is None else with_transfer(r, success))
    (board,) = leaderboard.analyse(records, reps=REPS)
    return board


def test_the_transfer_column_is_the_iqm_of_the_measured_runs_lowest_seeds_as_many_on_every_task():
    # gail: 4 seeds measured on DoorKey-6x6, 2 on S9N1; pagar-gail: none yet
    success = {s: 0.1 * (s + 1) for s in range(6)}
    board = _measured_board(lambda a, t, s: None if a == "pagar-gail" or s >= (4 if "DoorKey" in t else 2)
                            else success[s])
    assert board["transfer_runs"] == 6
    gail = next(e for e in board["entries"] if e["algo"] == "gail")
    expected = stats.aggregates({"gail": np.array([[success[s]] * 2 for s in range(2)])}, reps=REPS,
                                seed=stats.seed_for(0, "board", "minigrid", "10", "optimal"), label="transfer")
    assert gail["transfer"] == [round(v, 6) for v in expected["gail"]["iqm"]] and gail["transfer_runs"] == 4
    pagar = next(e for e in board["entries"] if e["algo"] == "pagar-gail")
    assert pagar["transfer"] is None and pagar["transfer_runs"] == 0
    row = report.leaderboard_rows(board)[[e["algo"] for e in board["entries"]].index("gail")]
    assert row[-1] == f"{report.fmt_interval(gail['transfer'])} (4 of 12 runs)"
    assert report.leaderboard_rows(board)[[e["algo"] for e in board["entries"]].index("pagar-gail")][-1] == "—"
    assert report.leaderboard_columns(board)[-1] == report.TRANSFER_COLUMN
    # per task: every measured run of the task
    per = {(r["algo"], r["task"]): r for r in board["per_task"]}
    assert per[("gail", "PAGAR/DoorKey-6x6-v0")]["transfer_runs"] == 4
    assert per[("gail", "PAGAR/SimpleCrossingS9N1-v0")]["transfer_runs"] == 2
    assert per[("pagar-gail", "PAGAR/DoorKey-6x6-v0")]["transfer"] is None
    assert "transfer_claims" not in board  # pagar-gail has no measured run


def test_a_board_without_measured_runs_has_no_transfer_field_at_all():
    board = _measured_board(lambda a, t, s: None, seeds=range(2))
    assert "transfer_runs" not in board and "transfer_claims" not in board
    assert all("transfer" not in e for e in board["entries"]) and all("transfer" not in r for r in board["per_task"])
    assert report.leaderboard_columns(board) == report.LEADERBOARD_COLUMNS
    assert report.per_task_columns(board) == report.PER_TASK_COLUMNS


def test_pagars_reward_against_its_bases_is_a_claim_row_once_both_have_enough_measured_runs():
    def measured(pagar_runs):
        return lambda a, t, s: (0.9 if a == "pagar-gail" else 0.3) if s < (pagar_runs if a == "pagar-gail" else 6) \
            else None

    board = _measured_board(measured(6))
    rows = board["transfer_claims"]
    assert [r["on"] for r in rows] == [["DoorKey-6x6-v0"], ["SimpleCrossingS9N1-v0"],
                                       ["DoorKey-6x6-v0", "SimpleCrossingS9N1-v0"]]
    assert all(r["candidate"] == "pagar-gail" and r["baseline"] == "gail" and r["runs"] == [6, 6] for r in rows)
    assert rows[-1]["transfer"] == [1.0, 1.0, 1.0] and rows[-1]["verdict"] == "supported"
    assert rows[-1]["statement"] == "PAGAR's reward trains a fresh agent better than its base's"
    text = report.claims_markdown([board])
    assert "\n\nPAGAR's reward trains a fresh agent better than its base's? Our question" in text
    assert "| 10 | pagar-gail &gt; gail | DoorKey-6x6-v0, SimpleCrossingS9N1-v0 | 6 vs 6 | 1.00 [1.00, 1.00] | " \
           "supported |" in text
    from pagar_bench.page import index_html

    assert 'id="transfer-claims-minigrid-10demos"' in index_html([board], 24)  # and on the web page
    # the candidate's reward beaten: contradicted; 4 measured runs of PAGAR's: no row yet
    behind = _measured_board(lambda a, t, s: 0.2 if a == "pagar-gail" else 0.8)
    assert behind["transfer_claims"][-1]["verdict"] == "contradicted"
    assert "transfer_claims" not in _measured_board(measured(4))
    # against IQ-Learn (not PAGAR's base): no transfer row
    vs_iq = _measured_board(lambda a, t, s: 0.5, algos=("pagar-gail", "iq-learn"))
    assert "transfer_claims" not in vs_iq
