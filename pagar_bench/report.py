"""The boards as text: the Markdown of ``pagar-bench stats`` and of the leaderboards' pages,
and the table rows and sentences the web page shows too.

Every string from a record reaches Markdown through :func:`md_escape`. What publishing
writes, and why: docs/publishing.md.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from pagar_bench.leaderboard import (CONTRAST_READINGS, MIN_CLAIM_RUNS, TRANSFER_STATEMENT, board_key, board_suites,
                                     seed_list, short_task, verdict)
from pagar_bench.plots import board_plots
from pagar_bench.store import PUBLISH_COMMAND, published_path
from pagar_bench.tasks.suites import SUITES


def md_escape(text: Any) -> str:
    """Text for a Markdown table cell: ``<``, ``>`` and ``&`` HTML-escaped (GitHub renders
    inline HTML; without ``<`` no tag can open, so quotes stay as they are) and no ``|``."""
    return html.escape(str(text), quote=False).replace("|", "&#124;").replace("\n", " ")


def fmt_interval(t: Sequence[float] | None, digits: int = 2) -> str:
    """(point, low, high) as ``0.50 [0.20, 0.80]``; ``n/a`` for None."""
    if t is None:
        return "n/a"
    p, lo, hi = t
    return f"{p:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def fmt_frames(span: Sequence[int]) -> str:
    """[fewest, most] frames as ``300,000`` or ``290,000-300,000``."""
    lo, hi = span
    return f"{lo:,}" if lo == hi else f"{lo:,}-{hi:,}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table, every cell through :func:`md_escape`."""
    lines = ["| " + " | ".join(md_escape(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(md_escape(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


#: how the ranking breaks what the rounded tables show as equal
RANK_TIES = ("compared to 6 decimals, so equal IQMs as printed can rank apart, and then both rows print their IQM "
             "and mean to 3; ties go to the mean, then to the acceptable share, and algorithms equal on all three "
             "share a rank, as 1=")

LEADERBOARD_COLUMNS = ("rank", "algorithm", "acceptable runs", "IQM success [95% CI]", "mean success [95% CI]",
                       "optimality gap [95% CI]", "IQM normalised return [95% CI]", "frames per run, all policies (lowest-highest)",
                       "protagonist frames per run (lowest-highest)", "seeds")


#: the column a board with transfer measurements adds to its ranking and per-task tables (last)
TRANSFER_COLUMN = "transfer: IQM success of a fresh agent on the run's reward [95% CI] (runs)"


def has_transfer(board: Mapping[str, Any]) -> bool:
    """Whether ``board`` has runs whose reward a fresh agent was trained on (it then shows them)."""
    return board.get("transfer_runs", 0) > 0


def leaderboard_columns(board: Mapping[str, Any]) -> tuple[str, ...]:
    """The ranking table's columns: :data:`LEADERBOARD_COLUMNS`, and the transfer column where measured."""
    return LEADERBOARD_COLUMNS + ((TRANSFER_COLUMN,) if has_transfer(board) else ())


def per_task_columns(board: Mapping[str, Any]) -> tuple[str, ...]:
    """The per-task table's columns: :data:`PER_TASK_COLUMNS`, and the transfer column where measured."""
    return PER_TASK_COLUMNS + ((TRANSFER_COLUMN,) if has_transfer(board) else ())


def transfer_cell(row: Mapping[str, Any]) -> list[str]:
    """A row's transfer cell (none on a board without measurements): IQM [95% CI] (runs), "—" before any."""
    if "transfer" not in row:
        return []
    if row["transfer"] is None:
        return ["—"]
    return [f"{fmt_interval(row['transfer'])} ({row['transfer_runs']} of {row['runs']} runs)"]


def _rank_digits(entries: Sequence[dict[str, Any]]) -> list[int]:
    """Decimals of each entry's IQM and mean: 3 where the next rank up or down prints the same
    IQM at 2 (so that a rank decided below the printed digits shows why), else 2."""
    def printed(e: dict[str, Any]) -> str:
        return f"{e['iqm'][0]:.2f}"

    wider = set()  # ranks whose rows get a third decimal (every row of a shared rank alike)
    for a, b in zip(entries, entries[1:]):
        if a["rank"] != b["rank"] and printed(a) == printed(b):
            wider |= {a["rank"], b["rank"]}
    return [3 if e["rank"] in wider else 2 for e in entries]


def leaderboard_rows(board: dict[str, Any]) -> list[list[str]]:
    """The leaderboard's cells as (unescaped) text, one list per ranked algorithm."""
    rows = []
    for e, digits in zip(board["entries"], _rank_digits(board["entries"])):
        # runs of seeds that not every task has: counted in the per-task table, not in the ranking
        left = f"; +{e['left_out']} on some tasks, not in this ranking" if e["left_out"] else ""
        rows.append([f"{e['rank']}=" if e.get("tied") else str(e["rank"]), e["algo"],
                     f"{e['acceptable']}/{e['runs']} = {e['acceptance'][0]:.2f} "
                     f"[{e['acceptance'][1]:.2f}, {e['acceptance'][2]:.2f}]",
                     fmt_interval(e["iqm"], digits), fmt_interval(e["mean"], digits), fmt_interval(e["optimality_gap"]),
                     fmt_interval(e["normalised_iqm"]), fmt_frames(e["frames"]), fmt_frames(e["protagonist_frames"]),
                     f"{e['seeds']} ({e['runs_per_task']} per task{left})", *transfer_cell(e)])
    return rows


PER_TASK_TITLE = "Per task (every run of each task, also those the ranking above leaves out)"
PER_TASK_COLUMNS = ("task", "algorithm", "runs", "budget (env frames)", "protagonist frames per run",
                    "mean success [95% CI]", "acceptable runs", "mean normalised return")


def per_task_rows(board: dict[str, Any]) -> list[list[str]]:
    """The per-task table's cells as (unescaped) text, one list per (task, algorithm)."""
    return [[short_task(r["task"]), r["algo"], str(r["runs"]),
             f"{r['budget']:,}" + (f"-{r['budget_max']:,}" if "budget_max" in r else ""),
             fmt_frames(r["protagonist_frames"]) if "protagonist_frames" in r else "n/a", fmt_interval(r["success"]),
             f"{r['acceptable']}/{r['runs']}",
             "n/a" if r["normalised_return"] is None else f"{r['normalised_return']:.2f}", *transfer_cell(r)]
            for r in board["per_task"]]


def improvement_rows(board: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Matrix of P(row > column): header and rows."""
    algos = [e["algo"] for e in board["entries"]]
    table = {(d["x"], d["y"]): d["p"] for d in board["improvement"]}
    rows = [[x] + ["-" if x == y else fmt_interval(table[(x, y)]) for y in algos] for x in algos]
    return ["P(row > column)"] + algos, rows


def resamples_text(board: dict[str, Any]) -> str:
    """How a board's intervals were bootstrapped, for its Markdown and its web page."""
    return (f"{board['reps']:,} resamples, {board.get('improvement_reps', board['reps']):,} for P(X > Y); "
            f"seed {board['seed']}")


def partial_tasks_text(board: dict[str, Any]) -> str:
    """The sentence naming the tasks left out of a board's ranking for now (``""`` if none)."""
    if not board.get("partial_tasks"):
        return ""
    what = "; ".join(f"{short_task(p['task'])} (runs so far: "
                     + ", ".join(f"{a} {n}" for a, n in sorted(p["runs"].items())) + ")" for p in board["partial_tasks"])
    return (f"Not in the ranking yet, with fewer runs than the ranked tasks so far (or none of some algorithms): "
            f"{what}; their runs are in the per-task table.")


def ranking_summary(board: dict[str, Any], head: str) -> list[str]:
    """Markdown lines of a board in brief (the leaderboards' index, the README): ``head``, the
    ranking table and, mid-sweep, the tasks waiting beside it."""
    parts = [head, "", markdown_table(leaderboard_columns(board), leaderboard_rows(board)), ""]
    waiting = partial_tasks_text(board)
    if waiting:
        parts += [md_escape(waiting), ""]
    return parts


def board_markdown(board: dict[str, Any], heading: str = "###") -> str:
    """One board as Markdown: the leaderboard, the per-task table, probability of improvement."""
    tasks = ", ".join(short_task(t) for t in board["tasks"])
    parts = [f"{heading} {md_escape(board['title'])}", "",
             f"Tasks: {md_escape(tasks)}. Ranked by IQM of the final held-out success rate over runs and tasks ("
             f"{RANK_TIES}); "
             f"95% stratified-bootstrap intervals ({resamples_text(board)}). "
             "Acceptable runs: final policy in the task's acceptable set (success rate at least the task's "
             "threshold), with a Wilson interval." + (f" {TRANSFER_EXPLAINED}" if has_transfer(board) else ""), "",
             markdown_table(leaderboard_columns(board), leaderboard_rows(board))]
    if board["unranked"]:
        parts += ["", "Not ranked: " + "; ".join(f"{md_escape(u['algo'])} ({md_escape(u['reason'])})"
                                                 for u in board["unranked"]) + "."]
    waiting = partial_tasks_text(board)
    if waiting:
        parts += ["", md_escape(waiting)]
    parts += ["", f"{PER_TASK_TITLE}:", "", markdown_table(per_task_columns(board), per_task_rows(board))]
    if len(board["entries"]) > 1:
        header, rows = improvement_rows(board)
        parts += ["", "Probability of improvement, P(row > column) [95% CI]:", "", markdown_table(header, rows)]
    return "\n".join(parts)


def format_report(boards: Sequence[dict[str, Any]]) -> str:
    """What ``pagar-bench stats`` prints."""
    if not boards:
        return "no valid run records"
    return "\n\n".join(board_markdown(b, heading="##") for b in boards)


CLAIM_COLUMNS = ("demos", "candidate > baseline", "on", "runs per task", "P(cand. > base), final success [95% CI]",
                 "P(cand. > base), area under the curve [95% CI]",
                 "P(cand. > base), at equal protagonist frames [95% CI]",
                 "P(cand. > base), area at equal protagonist frames [95% CI]", "our runs say")


CLAIMS_EXPLAINED = (
    "Each claim is checked by the probability that a run of the candidate beats a run of its baseline (rliable's "
    "P(X > Y), candidate first, 95% stratified-bootstrap CI) over the tasks the claim is about, on the final held-out "
    "success rate and on the area under the success curve (its mean at 0%, 10%, ..., 100% of the budget, "
    "interpolated between checkpoints: higher when success comes sooner), both at an equal budget of env frames (PAGAR's two policies counted, so its protagonist "
    "has had half its baseline's interactions); and, as the paper's plots count, at equal protagonist frames (the "
    "authors' plot script, minigrid/plots/draw.py of github.com/zwc662/PAGAR, reads one training log per algorithm and "
    "task and draws PAGAR against its protagonist's frames and each baseline against its own, both cut at the same "
    "number of updates; its y-axis is the training "
    "episodes' return, smoothed over 30 updates, where ours is held-out success): both "
    "sides' learning-curve success (30 held-out episodes a checkpoint, 100 at the last; interpolated; the last is drawn apart from the "
    "final success, on the same held-out seeds with the policy's actions sampled anew, so the two can differ) at the most "
    "protagonist frames both reached, i.e. the baseline halfway through its run (a checkpoint of 30 episodes there, "
    "where PAGAR's is its last, of 100: the baseline's point is the noisier), and its area up to there (the mean "
    "at 0%, 10%, ..., 100% of those frames), both sides read at the same checkpoints, the baseline's: checkpoints "
    "are spaced in env frames, so PAGAR's protagonist is evaluated twice as often per protagonist frame, and its "
    "in-between evaluations are left out, so that neither curve is a straight line where the other was measured "
    "(a curve that rises early would otherwise favour the side looked at more often). One row per task of the claim (each of the paper's "
    "plots is one instance of it) and, once every task has runs, one over all of them; a task of the suite that the "
    "claim is not about gets a row of its own, marked \"not part of the claim\", is in no row over all tasks, and is "
    "summed up apart. Supported: the CI lies above "
    "0.5; contradicted: below; tied: exactly 0.5 at the point and both ends (as when every run of both sides has "
    "the same score, all at 1.00 say: the reading cannot tell the two apart); "
    f"inconclusive: the CI holds 0.5 otherwise, an end at 0.5 included. No verdict before {MIN_CLAIM_RUNS} runs per task on each side. The comparisons are not corrected for "
    "their number (a dozen per board and reading): read one verdict alone with care.")


def claim_rows(boards: Sequence[dict[str, Any]]) -> list[list[str]]:
    """One row per (board, claim): the paper's statement next to our probability of improvement."""
    rows = []
    for board in boards:
        for c in board.get("claims", []):
            pair = f"{c['candidate']} > {c['baseline']}"
            if c["final"] is None:
                rows.append([str(board["demos"]), pair, "-", "-", "-", "-", "-", "-",
                             f"not run yet ({', '.join(c['missing'])})"])
            else:
                on = ", ".join(c["on"]) + (" (not part of the claim)" if c.get("outside_claim") else "")
                rows.append([str(board["demos"]), pair, on, f"{c['runs'][0]} vs {c['runs'][1]}",
                             fmt_interval(c["final"]), fmt_interval(c["area"]), fmt_interval(c.get("matched")),
                             fmt_interval(c.get("matched_area")), c["verdict"]])
    return rows


TRANSFER_EXPLAINED = (
    "Transfer: a fresh agent (SB3 PPO with the paper's MiniGrid settings for Discrete actions, SAC for Box) trained "
    "on a run's saved reward alone, read as its card recommends, for the run's protagonist frames with the run's "
    "seed, and judged by the task's own predicate on 100 held-out episodes (`pagar-bench transfer`); the IQM of "
    "those agents' success with its 95% stratified-bootstrap CI over the runs measured so far (on each task the "
    "lowest seeds, as many as the task with the fewest), of the runs in the row; — before every task has one.")

TRANSFER_CLAIM_COLUMNS = ("demos", "candidate > baseline", "on", "runs per task",
                          "P(cand. > base), fresh agent's success on the run's reward [95% CI]", "our runs say")


def transfer_claims_table(boards: Sequence[dict[str, Any]]) -> tuple[str, list[list[str]]] | None:
    """The transfer rows of a suite's claims (:func:`pagar_bench.leaderboard.transfer_claims`):
    their explanation and rows; None where no board has one."""
    rows = [[str(board["demos"]), f"{c['candidate']} > {c['baseline']}", ", ".join(c["on"]),
             f"{c['runs'][0]} vs {c['runs'][1]}", fmt_interval(c["transfer"]), c["verdict"]]
            for board in boards for c in board.get("transfer_claims", [])]
    if not rows:
        return None
    explained = (f"{TRANSFER_STATEMENT}? Our question, not the paper's: are PAGAR's rewards more task-aligned than "
                 f"its base's? P(candidate > baseline) on the success of the fresh agents trained on their runs' "
                 f"rewards alone (the transfer column above), 95% stratified-bootstrap CI; one row per task of the "
                 f"claim and one over all of them, each once both sides have {MIN_CLAIM_RUNS} measured runs per "
                 f"task (their lowest seeds). Supported: the CI lies above 0.5; contradicted: below; tied: exactly "
                 f"0.5 at the point and both ends; inconclusive otherwise.")
    return explained, rows


def contrast_table(boards: Sequence[dict[str, Any]]) -> tuple[str, list[str], list[list[str]]] | None:
    """The "most of all with few demonstrations" contrast of a suite's boards: its
    explanation, header and rows (None when no board has one)."""
    rows, counts, sets = [], None, set()
    for board in boards:
        for c in board.get("demo_contrast", []):
            counts = c["demos"]
            sets |= {(i, k) for i, side in enumerate(c.get("demo_sets", ())) for k in side}
            rows.append([f"{c['candidate']} > {c['baseline']}", ", ".join(c["on"]),
                         f"{c['runs'][0][0]} vs {c['runs'][0][1]}; {c['runs'][1][0]} vs {c['runs'][1][1]}",
                         *[fmt_interval(c[k]) for k in CONTRAST_READINGS], c["verdict"]])
    if not rows:
        return None
    few, many = counts
    header = ["candidate > baseline", "on", f"runs per task ({few} demo{'s' if few != 1 else ''}; {many})",
              *[f"P with {few} minus P with {many}, {what} [95% CI]"
                for what in ("final success", "area under the curve", "area at equal protagonist frames")],
              "our runs say"]
    explained = (f"Most of all with {few} demonstration{'s' if few != 1 else ''}? P(candidate > baseline) with {few} "
                 f"minus the same with {many}, on three of the readings above (final success and the area at equal env "
                 f"frames, and the area at equal protagonist frames, the paper's), one row per task and one over all of them, as above. Each bootstrap resample of the "
                 f"difference subtracts one resample of each P, as if the two boards' runs were independent (they "
                 f"share seeds{f' and the first {_first(few)}' if _one_demo_set(sets) else ''}: if anything, the CI "
                 f"is wider than a paired one); {_demo_sets_said(few, many, sets)} "
                 f"Supported: the CI lies above 0 (the gap is wider with {few}); contradicted: below 0; tied: exactly 0 at "
                 f"the point and both ends (P the same with both, as when it is 0.00 or 1.00 with each: every resample the same); inconclusive otherwise. This reads "
                 f"the contrast alone: whether the candidate is ahead is the table above's question.")
    return explained, header, rows


def _count(n: int) -> str:
    return f"{n} demonstration{'s' if n != 1 else ''}"


def _first(n: int) -> str:
    """"demonstration" or "3 demonstrations": what follows "the first"."""
    return "demonstration" if n == 1 else _count(n)


def _one_demo_set(sets: set[tuple[int, int]]) -> bool:
    """Whether both counts' runs learn from one and the same demonstration set (of each task)."""
    return len({k for _, k in sets}) == 1 and len(sets) == 2


def _demo_sets_said(few: int, many: int, sets: set[tuple[int, int]]) -> str:
    """What the contrast's runs learn from: ``sets`` holds (0 for ``few``, 1 for ``many``;
    demonstration set) pairs; empty where the rows do not say (an older leaderboard.json)."""
    few_sets, many_sets = (sorted(k for i, k in sets if i == side) for side in (0, 1))
    if _one_demo_set(sets):
        first = "the first episode" if few == 1 else f"the first {few} episodes"
        return (f"every run of a task with {_count(few)} learns from the same {'one' if few == 1 else few}, "
                f"{first} of the task's demonstration set {few_sets[0]}, and every run with "
                f"{many} from that set's first {many}: the verdicts are about these demonstrations.")
    if not few_sets or not many_sets:
        return "which demonstration sets the runs learn from is in their records."
    return (f"the runs learn from demonstration sets {', '.join(map(str, few_sets))} with {few} and "
            f"{', '.join(map(str, many_sets))} with {many}.")


def claim_quote(claim: Mapping[str, Any]) -> str:
    """The claim as the page quotes it: the paper's statement in our words, and whose."""
    return f"{claim['statement']} ({claim['source']}, in our words)"


def claim_caveats(claims: Sequence[Mapping[str, Any]]) -> list[str]:
    """The claims' caveats, each once, in order (rows of an older leaderboard.json have none)."""
    return [c for c in dict.fromkeys(c.get("caveat", "") for c in claims) if c]


def claims_demo_note(claims: Sequence[Mapping[str, Any]]) -> str:
    """What the claims' intervals do not cover: the draw of the demonstrations (empty where
    the rows do not say which sets the runs learn from, as in an older leaderboard.json)."""
    sets = sorted({k for c in claims for k in c.get("demo_sets", ())})
    if not sets:
        return ""
    if len(sets) == 1:
        return (f"Every run these claims compare learns from demonstration set {sets[0]} of the task it learns "
                "from (every seed "
                "the same demonstrations): the intervals resample runs, so they cover the learner's seed, not the "
                "draw of the demonstrations.")
    return (f"The runs these claims compare learn from demonstration sets {', '.join(map(str, sets))}: the intervals "
            "resample runs, not demonstration sets.")


def _has_verdict(row: Mapping[str, Any]) -> bool:
    """A claim or contrast row with enough runs for a verdict, and the paper's reading."""
    runs = row.get("runs")
    flat = [n for side in runs for n in (side if isinstance(side, list) else [side])] if runs else []
    return bool(flat) and min(flat) >= MIN_CLAIM_RUNS and row.get("matched_area") is not None


def _covers_claim(row: Mapping[str, Any]) -> bool:
    """A claim or contrast row over every task of its claim, with enough runs for a verdict."""
    return _has_verdict(row) and len(row.get("on") or []) == len(row["tasks"]) and not row.get("outside_claim")


#: a contrast's verdict (of P with 1 demonstration minus P with 10) in the summary's words: of
#: where P is higher, not of who is ahead ("tied" would read as the latter)
CONTRAST_WORDS = {"supported": "P higher with fewer demonstrations", "contradicted": "P lower with fewer demonstrations",
                  "tied": "P the same with both", "inconclusive": "inconclusive"}


def claims_in_short(boards: Sequence[dict[str, Any]]) -> str:
    """The bottom line of the claim tables of ``boards``: the paper's reading (the area at
    equal protagonist frames) over all of each claim's tasks, and, where the boards have it,
    the contrast of demonstration counts on the same reading; then the same claims at equal
    env frames (the area over the whole budget); then, apart, the rows of tasks outside the
    claim (``outside_claim``) on both readings; empty before any row over a claim's tasks."""
    def said(c: Mapping[str, Any], null: float, reading: str) -> str:  # the row's own words; older rows: the stored P
        words = c.get("verdicts", {}).get(reading) or verdict(c[reading], null)
        if null == 0.0:
            return f"for {c['candidate']} > {c['baseline']} {CONTRAST_WORDS[words]} {fmt_interval(c[reading])}"
        return f"{c['candidate']} > {c['baseline']} {words} {fmt_interval(c[reading])}"

    parts, contrasts, env_frames, outside = [], [], [], []
    for board in boards:
        rows = [c for c in board.get("claims", []) if _covers_claim(c)]
        label = board.get("title", "").removeprefix(f"{board.get('suite')}, ") or _count(board.get("demos", 0))
        if rows:
            parts.append(f"with {label}, " + ", ".join(said(c, 0.5, "matched_area") for c in rows))
            env_frames.append(f"with {label}, " + ", ".join(said(c, 0.5, "area") for c in rows))
        gaps = [c for c in board.get("demo_contrast", []) if _covers_claim(c)]
        if gaps:
            few, many = gaps[0]["demos"]
            contrasts.append(f"P higher with {_count(few)} than with {many}? (P with {few} minus P with {many}) "
                             + ", ".join(said(c, 0.0, "matched_area") for c in gaps))
        extra = [c for c in board.get("claims", []) if c.get("outside_claim") and _has_verdict(c)]
        for task in dict.fromkeys(t for c in extra for t in c["on"]):
            on = [c for c in extra if c["on"] == [task]]
            outside.append(f"on {task} with {label}, at equal protagonist frames "
                           + ", ".join(said(c, 0.5, "matched_area") for c in on) + "; at equal env frames "
                           + ", ".join(said(c, 0.5, "area") for c in on))
    if not parts + contrasts:
        return ""
    return ("In short, on the paper's reading (the area under the success curve at equal protagonist frames, over "
            "all of the claim's tasks; P(candidate > baseline) [95% CI]): " + "; ".join(parts + contrasts) +
            (". At equal env frames (the area over the whole budget, PAGAR's two policies counted; not the paper's "
             "axis: PAGAR's protagonist has had half its baseline's interactions there): "
             + "; ".join(env_frames) if env_frames else "") +
            (". Not part of the claim (a task of this suite the paper does not plot), the same readings: "
             + "; ".join(outside) if outside else "") +
            ". The tables below give every reading and each task on its own.")


def claims_markdown(boards: Sequence[dict[str, Any]], heading: str = "##") -> str:
    """The "paper vs ours" section of a suite (empty when the suite has no claims)."""
    rows = claim_rows(boards)
    if not rows:
        return ""
    claims = [c for b in boards for c in b.get("claims", [])]
    said = dict.fromkeys(claim_quote(c) for c in claims)
    contrast = contrast_table(boards)
    short = claims_in_short(boards)
    transferred = transfer_claims_table(boards)
    return "\n".join([f"{heading} What the paper claims, and what our runs say", "",
                      *["> " + md_escape(q) for q in said], "",
                      *[line for caveat in claim_caveats(claims) for line in (md_escape(caveat), "")],
                      *([md_escape(short), ""] if short else []),
                      md_escape(CLAIMS_EXPLAINED), "",
                      *([md_escape(note), ""] if (note := claims_demo_note(claims)) else []),
                      markdown_table(CLAIM_COLUMNS, rows),
                      *(["", md_escape(contrast[0]), "", markdown_table(contrast[1], contrast[2])] if contrast else []),
                      *(["", md_escape(transferred[0]), "", markdown_table(TRANSFER_CLAIM_COLUMNS, transferred[1])]
                        if transferred else [])])


def _grid_suite(record: dict[str, Any]) -> str | None:
    """The suite whose default grid ``record`` is a cell of (task, algorithm, demonstration
    count and quality, seed), else None: what a suite's "N of the M runs" counts."""
    suite, n_demos, quality = board_key(record)
    s = SUITES.get(suite)
    inside = s is not None and record["task"] in s.tasks and record["algo"] in s.algos and n_demos in s.demos \
        and quality == "optimal" and record["seed"] in s.seeds
    return suite if inside else None


def suite_progress(suite: str, published: Iterable[dict[str, Any]]) -> str:
    """How much of a suite's default grid the published runs are ("" for custom runs), and
    per task how many of the planned seeds its cells (algorithm x demonstration count) have;
    of ``published``, only the records that are cells of that grid count (:func:`_grid_suite`)."""
    if suite not in SUITES:
        return ""
    s = SUITES[suite]
    seeds: dict[tuple[str, str, int], set[int]] = {(t, a, d): set() for t in s.tasks for a in s.algos for d in s.demos}
    for record in (r for r in published if _grid_suite(r) == suite):
        seeds[(record["task"], record["algo"], board_key(record)[1])].add(record["seed"])
    done = sum(len(v) for v in seeds.values())
    planned = len(seeds) * len(s.seeds)
    grid = (f"{done} of the {planned} runs of the suite's grid published ({len(s.tasks)} tasks x "
            f"{len(s.algos)} algorithms x {len(s.demos)} demonstration count{'s' if len(s.demos) != 1 else ''} x "
            f"{len(s.seeds)} seeds)")
    if done >= planned:
        return f"{grid}; complete."
    held = {frozenset(v) for v in seeds.values()}
    if len(held) == 1 and done:  # every cell the same seeds: say which
        (same,) = held
        return (f"{grid}; partial: every cell (task x algorithm x demonstrations) has {len(same)} of the "
                f"{len(s.seeds)} planned seeds ({seed_list(same)}).")
    per_task = []
    for task in s.tasks:
        counts = sorted(len(seeds[(task, a, d)]) for a in s.algos for d in s.demos)
        many = f"{counts[0]}" if counts[0] == counts[-1] else f"{counts[0]} to {counts[-1]}"
        per_task.append(f"{short_task(task)} {'none yet' if counts[-1] == 0 else many}")
    return (f"{grid}; partial: seeds per cell (algorithm x demonstrations) so far, of the {len(s.seeds)} planned: "
            f"{', '.join(per_task)}.")


def suite_about(suite: str) -> str:
    """What a suite is, in one sentence (its description; the custom board's own)."""
    about = SUITES[suite].description if suite in SUITES else \
        "runs that follow no suite's protocol (custom grids, a changed --frames, evaluation or learner setting)"
    return about[:1].upper() + about[1:] + "."


def suite_markdown(suite: str, boards: Sequence[dict[str, Any]], progress: str = "") -> str:
    """A suite's page; ``progress``: its :func:`suite_progress` line."""
    parts = [f"# Leaderboard: {md_escape(suite)}", "", md_escape(suite_about(suite)), "",
             *([md_escape(progress), ""] if progress else []),
             f"Generated from the run records in `runs/` by `{PUBLISH_COMMAND}`; do not edit by hand."]
    claims = claims_markdown(boards)
    if claims:
        parts += ["", claims]
    for board in boards:
        parts += ["", board_markdown(board, heading="##")]
        for rel, caption in board_plots(board):
            parts += ["", f"![{md_escape(caption)}]({rel})"]
    return "\n".join(parts) + "\n"


def provenance_text(records: Iterable[dict[str, Any]]) -> str:
    """What the records say of the code they were made with: the records made from a
    checkout with uncommitted edits (``git_dirty``), named; ``""`` when there are none."""
    dirty = sorted(published_path(Path("runs"), r).with_suffix("").as_posix() for r in records if r.get("git_dirty"))
    if not dirty:
        return ""
    return (f"A record names the commit of the code that made it (git_commit, where given); {len(dirty)} were made "
            f"from a checkout with uncommitted edits (git_dirty: true), so their code is that commit and edits no "
            f"commit holds: {', '.join(dirty)}.")


def rewards_text(rewards: int, n_runs: int) -> str:
    """What the index says of the rewards published beside their records (``""`` when none is)."""
    if not rewards:
        return ""
    return (f"{rewards} of the {n_runs} published runs keep their learned reward beside their record "
            "(runs/<suite>/<cell>.reward/: model.safetensors and its JSON card, no pickle), ready to train a fresh "
            "agent on: LearnedReward.load(folder), the wrappers, or pagar-bench retrain --reward folder; "
            "pagar-bench transfer measures them.")


def index_markdown(boards: Sequence[dict[str, Any]], n_runs: int, progress: Mapping[str, str] | None = None,
                   provenance: str = "", rewards: int = 0) -> str:
    """The leaderboards' index; ``progress``: suite -> its :func:`suite_progress` line;
    ``provenance``: :func:`provenance_text`; ``rewards``: how many runs have their reward
    beside their record (:func:`rewards_text`)."""
    parts = ["# Leaderboards", "",
             f"{n_runs} run records in [`runs/`](runs/), one JSON file per (task, algorithm, demonstrations, seed), "
             "filed by suite. "
             "Everything else here is generated from them by", "", "```bash", PUBLISH_COMMAND, "```", "",
             "and is reproducible byte for byte (seeded bootstraps). The web page is [`index.html`](index.html). "
             "Add a sweep's results with `pagar-bench publish RESULTS_DIR --out leaderboards`, external results "
             "with `pagar-bench submit RESULTS.json` (validated against [`schema/run.schema.json`]"
             "(schema/run.schema.json)).", "", *([md_escape(provenance), ""] if provenance else []),
             *([md_escape(said), ""] if (said := rewards_text(rewards, n_runs)) else [])]
    if not boards:
        parts += ["No results published yet."]
    for suite in board_suites(boards):
        parts += [f"## [{md_escape(suite)}]({suite}.md)", ""]
        if (progress or {}).get(suite):
            parts += [md_escape(progress[suite]), ""]
        for board in (b for b in boards if b["suite"] == suite):
            parts += ranking_summary(
                board, f"**{md_escape(board['title'])}**: {', '.join(short_task(t) for t in board['tasks'])}")
        claims = claims_markdown([b for b in boards if b["suite"] == suite], heading="###")
        if claims:
            parts += [claims, ""]
    return "\n".join(parts).rstrip("\n") + "\n"
