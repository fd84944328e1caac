"""Leaderboards and the paper's claims: run records grouped into boards, each board's numbers.

A board is one suite at one demonstration setting (count and quality), never averaged over;
:func:`analyse` turns its records into ``scores[run, task]`` rectangles (each algorithm's
lowest seeds, as many on every task as it has on its fewest) and computes with
:mod:`pagar_bench.stats` all that the board shows, as plain JSON-able data, with
:func:`check_claims`: the suite's claims as P(candidate > baseline). The decisions:
docs/statistics.md.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from pagar_bench.acceptance import wilson_interval
from pagar_bench.errors import PagarBenchError
from pagar_bench.protocol import record_suite
from pagar_bench.stats import (AGGREGATE_METRICS, DEFAULT_REPS, IMPROVEMENT_REPS, PROFILE_TAUS, aggregates, check_reps,
                               improvement, improvement_interval, improvement_resamples, percentile_interval,
                               probability_of_improvement, profiles, sample_efficiency, seed_for, task_means)
from pagar_bench.tasks import spec
from pagar_bench.tasks.references import normalised_return
from pagar_bench.tasks.suites import SUITES
from pagar_bench.transfer import on_board

#: where a run's curve is read: fractions of its budget (the sample-efficiency x axis)
CURVE_FRACTIONS = tuple(round(i / 10, 1) for i in range(11))
MIN_CLAIM_RUNS = 5  # runs per task of each side before a claim gets a verdict


def curve_at_fractions(record: dict[str, Any], key: str = "success_rate",
                       fractions: Sequence[float] = CURVE_FRACTIONS, budget: int | None = None) -> np.ndarray:
    """The run's curve (``key`` against all frames) interpolated at fractions of its budget
    (or of ``budget`` frames, at most the run's own: past its end there is no curve)."""
    if budget is not None and budget > record["run"]["frames"]:
        raise PagarBenchError(f"a curve of {record['run']['frames']:,} frames read up to {budget:,}")
    xs = np.array([p["frames"] for p in record["curve"]], dtype=float)
    ys = np.array([p[key] for p in record["curve"]], dtype=float)
    return np.interp(np.asarray(fractions) * (record["run"]["frames"] if budget is None else budget), xs, ys)


def board_key(record: dict[str, Any]) -> tuple[str, int, str]:
    """(suite, demonstrations, quality): the leaderboard a run is compared on."""
    return record_suite(record), record["demos"]["episodes"], record["run"].get("demo_quality", "optimal")


def board_suites(boards: Sequence[dict[str, Any]]) -> list[str]:
    """The boards' suites, each once, in the boards' order."""
    return list(dict.fromkeys(b["suite"] for b in boards))


def short_task(task: str) -> str:
    """A task id as the tables print it: without the ``PAGAR/`` prefix."""
    return task.removeprefix("PAGAR/")


def seed_list(seeds: Iterable[int]) -> str:
    """[0, 1, 2, 5] -> "0-2, 5"."""
    seeds = sorted(set(seeds))
    parts, i = [], 0
    while i < len(seeds):
        j = i
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        parts.append(str(seeds[i]) if i == j else f"{seeds[i]}-{seeds[j]}")
        i = j + 1
    return ", ".join(parts)


def _triple(t: tuple[float, float, float] | Sequence[float]) -> list[float]:
    # 6 decimals: what leaderboard.json stores and the ranking compares
    return [round(float(v), 6) for v in t]


def verdict(p: Sequence[float], null: float = 0.5) -> str:
    """What a P(candidate > baseline) with its 95% CI says of "the candidate is better"
    (``null``: the value of no difference; 0 for a difference of two such P): supported when
    the CI lies above ``null``, contradicted below, tied when the point and both ends are
    ``null`` exactly (as when every run of both sides has one score), inconclusive otherwise
    (the CI holds ``null``)."""
    if p[1] > null:
        return "supported"
    if p[2] < null:
        return "contradicted"
    if p[0] == p[1] == p[2] == null:
        return "tied"
    return "inconclusive"


def _claim_head(claim: Any) -> dict[str, Any]:
    head = {"candidate": claim.candidate, "baseline": claim.baseline, "statement": claim.statement,
            "source": claim.source, "tasks": list(claim.tasks)}
    if claim.caveat:
        head["caveat"] = claim.caveat
    return head


# the readings of "higher return sooner", each a score per run: final held-out success, the
# area under the success curve over the budget (env frames), success at the most protagonist
# frames both sides reached, and the area up to there
CLAIM_READINGS = ("final", "area", "matched", "matched_area")


def _compared(claim: Any, by_algo: Mapping[str, Mapping[str, list[dict[str, Any]]]], tasks: Sequence[str]
              ) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """The runs a claim compares on ``tasks``, side -> task -> runs: each side's lowest seeds,
    as many on every task as it has on its fewest."""
    out = {}
    for a in (claim.candidate, claim.baseline):
        n = min(len(by_algo[a][t]) for t in tasks)
        out[a] = {t: sorted(by_algo[a][t], key=lambda r: r["seed"])[:n] for t in tasks}
    return out


def _demo_sets(chosen: Mapping[str, Mapping[str, list[dict[str, Any]]]]) -> list[int]:
    """The demonstration sets (``demo_seed``) the runs ``chosen`` (side -> task -> runs, as
    :func:`_compared` returns them) learn from."""
    return sorted({r["demos"].get("seed", 0) for side in chosen.values() for runs in side.values() for r in runs})


def common_knots(runs: Sequence[dict[str, Any]], upto: float) -> np.ndarray:
    """The protagonist frames at which every one of ``runs`` is read when they are compared
    up to ``upto`` protagonist frames: the checkpoints (up to there, and ``upto`` itself) of
    the run that has the fewest. Checkpoints are spaced in env frames, so PAGAR's protagonist
    (half of them) is evaluated twice as often per protagonist frame as a baseline; read on
    its own checkpoints, its curve would be measured where the baseline's is a straight line
    between two evaluations, and a curve that rises early and levels off (most learning
    curves) would favour PAGAR for being looked at more often. On common knots both sides
    are interpolated across the same gaps (PAGAR's in-between evaluations are left out)."""
    def own(r: dict[str, Any]) -> list[float]:
        return [float(p["protagonist_frames"]) for p in r["curve"] if p["protagonist_frames"] <= upto]

    coarsest = min((own(r) for r in runs), key=len)
    return np.array(coarsest + ([float(upto)] if not coarsest or coarsest[-1] < upto else []))


def _claim_scores(claim: Any, by_algo: Mapping[str, Mapping[str, list[dict[str, Any]]]], tasks: Sequence[str]
                  ) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], list[int], list[int], list[int]]:
    """For a claim over ``tasks`` (every one of which both algorithms have run): each
    reading's (candidate, baseline) [run, task] score matrices, the runs a side (its fewest
    on a task; the lowest seeds), each task's matched protagonist frames and the
    demonstration sets the compared runs learn from."""
    pair = (claim.candidate, claim.baseline)
    chosen = _compared(claim, by_algo, tasks)
    n = {a: len(chosen[a][tasks[0]]) for a in pair}
    # the paper's x-axis: protagonist frames. Both sides read off their learning curves at the
    # largest protagonist-frame count both reached (PAGAR's protagonist gets half the frames)
    x = {t: min(r["curve"][-1]["protagonist_frames"] for a in pair for r in chosen[a][t]) for t in tasks}
    knots = {t: common_knots([r for a in pair for r in chosen[a][t]], x[t]) for t in tasks}

    def protagonist_curve(r: dict[str, Any], t: str, at: np.ndarray) -> np.ndarray:
        own = np.interp(knots[t], [p["protagonist_frames"] for p in r["curve"]], [p["success_rate"] for p in r["curve"]])
        return np.interp(at, knots[t], own)

    score: dict[str, Callable[[dict[str, Any], str], float]] = {
        "final": lambda r, t: r["final"]["success_rate"],
        "area": lambda r, t: float(np.mean(curve_at_fractions(r))),
        "matched": lambda r, t: float(protagonist_curve(r, t, np.array([x[t]]))[0]),
        "matched_area": lambda r, t: float(np.mean(protagonist_curve(r, t, np.asarray(CURVE_FRACTIONS) * x[t]))),
    }
    matrices = {k: tuple(np.array([[f(r, t) for r in chosen[a][t]] for t in tasks], dtype=float).T for a in pair)
                for k, f in score.items()}
    return matrices, [n[a] for a in pair], [int(x[t]) for t in tasks], _demo_sets(chosen)


def _claim_seed(seed: int, claim: Any, reading: str, tasks: Sequence[str], *more: str) -> int:
    """Each claim, reading and set of tasks its own resamples."""
    return seed_for(seed, f"claim-{reading.replace('_', '-')}", claim.candidate, claim.baseline, ",".join(tasks), *more)


def _claim_row(claim: Any, by_algo: Mapping[str, Mapping[str, list[dict[str, Any]]]], tasks: Sequence[str], *,
               reps: int, seed: int) -> dict[str, Any]:
    """One claim checked over ``tasks`` (every one of which both algorithms have run)."""
    matrices, runs, matched_frames, demo_sets = _claim_scores(claim, by_algo, tasks)
    p = {k: improvement_interval(*matrices[k], reps, _claim_seed(seed, claim, k, tasks)) for k in CLAIM_READINGS}
    v = {k: verdict(p[k]) for k in CLAIM_READINGS}
    enough = min(runs) >= MIN_CLAIM_RUNS
    said = (f"equal env frames: final {v['final']}, sooner {v['area']}; equal protagonist "
            f"frames (the paper's): success there {v['matched']}, sooner {v['matched_area']}"
            if enough else f"no verdict before {MIN_CLAIM_RUNS} runs per task on each side")
    return {**_claim_head(claim), "on": [short_task(t) for t in tasks], **{k: _triple(p[k]) for k in CLAIM_READINGS},
            "matched_protagonist_frames": matched_frames, "runs": runs, "demo_sets": demo_sets, "verdict": said,
            **({"verdicts": v} if enough else {})}


def check_claim(claim: Any, by_algo: Mapping[str, Mapping[str, list[dict[str, Any]]]], tasks: Sequence[str], *,
                reps: int = IMPROVEMENT_REPS, seed: int = 0) -> dict[str, Any]:
    """One claim (a :class:`~pagar_bench.tasks.suites.Claim`, of a suite or not) over ``tasks``,
    every one of which both its algorithms have runs of in ``by_algo`` (algorithm -> task ->
    runs), read as :func:`check_claims` reads a suite's: P(candidate > baseline) with its 95%
    CI on the final success (``final``), on the area under the success curve (``area``), and
    at equal protagonist frames (``matched``, ``matched_area``)."""
    return _claim_row(claim, by_algo, tasks, reps=reps, seed=seed)


# the readings the "most of all with 1 demonstration" contrast is made on
CONTRAST_READINGS = ("final", "area", "matched_area")


def demo_contrast(suite: str, few: tuple[int, Mapping[str, Mapping[str, list[dict[str, Any]]]]],
                  many: tuple[int, Mapping[str, Mapping[str, list[dict[str, Any]]]]], *, reps: int, seed: int
                  ) -> list[dict[str, Any]]:
    """The "most of all with 1 demonstration" part of a suite's claims: for each claim, how
    much larger P(candidate > baseline) is with ``few`` demonstrations than with ``many``
    (each a (count, algorithm -> task -> runs) pair): one row per claimed task both sides
    have run at both counts, as the claim rows, and one over all of them once every claimed
    task has those runs. Each resample of the difference is one resample of each P (own
    seeds) subtracted, as if the boards' runs were independent samples; they share learner
    and evaluation seeds and, where both counts draw on one demonstration set of a task
    (``demo_sets``: the ``demo_seed``s each count's runs used), the first ``few``
    demonstrations, so if that makes them correlate positively the interval is wider than a
    paired bootstrap's: cautious. Every run of a task with ``few`` demonstrations then learns
    from the same ones: the verdict is about them. 95% percentile interval. Supported: the
    interval lies above 0 (the gap is wider with fewer demonstrations); contradicted: below
    0; no verdict before ``MIN_CLAIM_RUNS`` runs per task on each side at both counts. It
    reads the contrast alone: whether the candidate is ahead at all is the claim rows'
    question."""
    out = []
    for claim in SUITES[suite].claims if suite in SUITES else ():
        pair = (claim.candidate, claim.baseline)
        ran = [t for t in claim.tasks if all(b.get(a, {}).get(t) for _, b in (few, many) for a in pair)]
        out += [_contrast_row(claim, few, many, tasks, reps=reps, seed=seed) for tasks in _claim_rows(claim, ran)]
    return out


def _claim_rows(claim: Any, ran: list[str]) -> list[list[str]]:
    """The task sets a claim gets a row on: each claimed task with runs, then all of them
    once every one has runs (when it claims more than one)."""
    return [[t] for t in ran] + ([ran] if len(claim.tasks) > 1 and len(ran) == len(claim.tasks) else [])


def _contrast_row(claim: Any, few: tuple[int, Mapping[str, Mapping[str, list[dict[str, Any]]]]],
                  many: tuple[int, Mapping[str, Mapping[str, list[dict[str, Any]]]]], tasks: Sequence[str], *,
                  reps: int, seed: int) -> dict[str, Any]:
    (n_few, by_few), (n_many, by_many) = few, many
    m_few, runs_few, _, sets_few = _claim_scores(claim, by_few, tasks)
    m_many, runs_many, _, sets_many = _claim_scores(claim, by_many, tasks)
    readings = {}
    for k in CONTRAST_READINGS:
        draws = [improvement_resamples(*m, reps, _claim_seed(seed, claim, k, tasks, "contrast", str(n)))
                 for m, n in ((m_few[k], n_few), (m_many[k], n_many))]
        point = probability_of_improvement(*m_few[k]) - probability_of_improvement(*m_many[k])
        readings[k] = _triple((point, *percentile_interval(draws[0] - draws[1])))
    v = {k: verdict(readings[k], 0.0) for k in CONTRAST_READINGS}  # of the readings as stored (rounded)
    said = (f"equal env frames: final {v['final']}, sooner {v['area']}; equal protagonist frames (the paper's): "
            f"sooner {v['matched_area']}")
    enough = min(runs_few + runs_many) >= MIN_CLAIM_RUNS
    # which demonstration sets (``demo_seed``) the two counts' runs learn from
    demo_sets = [sets_few, sets_many]
    return {**_claim_head(claim), "on": [short_task(t) for t in tasks], "demos": [n_few, n_many],
            "runs": [runs_few, runs_many], "demo_sets": demo_sets, **readings,
            "verdict": said if enough else
            f"no verdict before {MIN_CLAIM_RUNS} runs per task on each side at both counts",
            **({"verdicts": v} if enough else {})}


def check_claims(suite: str, by_algo: Mapping[str, Mapping[str, list[dict[str, Any]]]], *, reps: int,
                 seed: int) -> list[dict[str, Any]]:
    """The suite's published claims against these runs (``by_algo``: algorithm -> task ->
    runs), each over the tasks the claim is about and nothing else: one row per claimed
    task (each of the paper's plots is one instance of the claim) and, once every claimed
    task has runs, one row over all of them; then one row for each of the claim's ``also_on``
    tasks (the suite's additions, marked ``outside_claim``: in no row over all tasks, and
    summed up apart by :func:`claims_in_short`). "Higher return sooner" is read four ways:
    P(candidate > baseline) on the final success rate and on the area under the success
    curve (its mean over the curve checkpoints, which rewards getting there first), both at
    an equal budget of env frames and at equal protagonist frames (the paper's x-axis: the
    curves read at, and averaged up to, the most protagonist frames both sides reached). A
    reading is supported when the CI's lower end is above 0.5, contradicted when its upper
    end is below, tied when the point and both ends are exactly 0.5, inconclusive otherwise
    (:func:`verdict`); a row gets no verdict
    before both algorithms have ``MIN_CLAIM_RUNS`` runs (the least seed count a cell of the
    grid may have) on each of its tasks. The claim's tasks that not both sides have run
    yet get one "not run yet" row naming what is missing."""
    if suite not in SUITES:
        return []
    out = []
    for claim in SUITES[suite].claims:
        pair = (claim.candidate, claim.baseline)
        ran = [t for t in claim.tasks if all(by_algo.get(a, {}).get(t) for a in pair)]
        unrun = [t for t in claim.tasks if t not in ran]
        missing = [f"{a} on {short_task(t)}" for t in unrun for a in pair if not by_algo.get(a, {}).get(t)]
        if not ran:  # an algorithm with no run at all is named alone
            missing = [a for a in pair if not any(by_algo.get(a, {}).get(t) for t in claim.tasks)] or missing
        out += [_claim_row(claim, by_algo, tasks, reps=reps, seed=seed) for tasks in _claim_rows(claim, ran)]
        out += [{**_claim_row(claim, by_algo, [t], reps=reps, seed=seed), "outside_claim": True}
                for t in claim.also_on if all(by_algo.get(a, {}).get(t) for a in pair)]
        if unrun:  # the claim's tasks without runs of both sides: said, not silently dropped
            out.append({**_claim_head(claim), "on": [], "final": None, "area": None, "runs": None,
                        "verdict": "not run yet", "missing": missing})
    return out


#: the question the transfer rows of a suite's claims answer (ours, not the paper's)
TRANSFER_STATEMENT = "PAGAR's reward trains a fresh agent better than its base's"


def _measured(runs: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """The runs with a transfer entry on the boards (:func:`pagar_bench.transfer.on_board`), by seed."""
    return sorted((r for r in runs if on_board(r) is not None), key=lambda r: r["seed"])


def _transfer_matrix(runs: Mapping[str, Sequence[dict[str, Any]]], tasks: Sequence[str]) -> np.ndarray | None:
    """The fresh agents' success ``[run, task]`` of the measured runs among ``runs`` (task ->
    runs): on each task the lowest seeds, as many as the task with the fewest has; None
    where a task has none."""
    measured = {t: _measured(runs.get(t, [])) for t in tasks}
    n = min(len(v) for v in measured.values())
    if n == 0:
        return None
    return np.array([[on_board(r)["success_rate"] for r in measured[t][:n]] for t in tasks], dtype=float).T


def _transfer_iqm(runs: Mapping[str, Sequence[dict[str, Any]]], tasks: Sequence[str], algo: str, *, reps: int,
                  seed: int) -> dict[str, Any]:
    """An algorithm's transfer cell: the IQM of its fresh agents' success with its 95% CI
    (None before every task has a measured run) and how many runs it is over."""
    m = _transfer_matrix(runs, tasks)
    if m is None:
        return {"transfer": None, "transfer_runs": 0}
    agg = aggregates({algo: m}, reps=reps, seed=seed, label="transfer")
    return {"transfer": _triple(agg[algo]["iqm"]), "transfer_runs": int(m.size)}


def transfer_claims(suite: str, by_algo: Mapping[str, Mapping[str, list[dict[str, Any]]]], *, reps: int,
                    seed: int) -> list[dict[str, Any]]:
    """For each claim of the suite that sets a PAGAR variant against its own base
    (pagar-gail > gail, pagar-vail > vail): P(candidate > baseline) on the success of the
    fresh agents trained on their runs' rewards (:data:`TRANSFER_STATEMENT`), one row per
    claimed task and one over all of them, as the claim rows; a row only where both sides
    have ``MIN_CLAIM_RUNS`` measured runs on each of its tasks (their lowest seeds, as many
    on every task as the fewest)."""
    out = []
    for claim in SUITES[suite].claims if suite in SUITES else ():
        if claim.candidate != f"pagar-{claim.baseline}":
            continue
        pair = (claim.candidate, claim.baseline)
        runs = {a: {t: by_algo.get(a, {}).get(t, []) for t in claim.tasks} for a in pair}
        enough = [t for t in claim.tasks if all(len(_measured(runs[a][t])) >= MIN_CLAIM_RUNS for a in pair)]
        for tasks in _claim_rows(claim, enough):
            x, y = (_transfer_matrix(runs[a], tasks) for a in pair)
            p = _triple(improvement_interval(x, y, reps, _claim_seed(seed, claim, "transfer", tasks)))
            out.append({"candidate": claim.candidate, "baseline": claim.baseline, "statement": TRANSFER_STATEMENT,
                        "on": [short_task(t) for t in tasks], "runs": [len(x), len(y)], "transfer": p,
                        "verdict": verdict(p)})
    return out


def _ranked_tasks(tasks: list[str], by_algo: dict[str, dict[str, list]]) -> list[str]:
    """The tasks a board ranks over: of every task (the algorithms lacking one not ranked)
    and, for each k, the tasks every algorithm has run k times or more (all algorithms
    ranked), the choice whose rectangles hold the most runs; ties go to more tasks. A
    complete, even grid is ranked over every task."""
    def held(chosen: list[str]) -> int:
        algos = [a for a in by_algo if all(t in by_algo[a] for t in chosen)]
        return len(chosen) * sum(min(len(by_algo[a][t]) for t in chosen) for a in algos)

    candidates = [tasks]
    for k in sorted({min(len(ran.get(t, [])) for ran in by_algo.values()) for t in tasks} - {0}):
        chosen = [t for t in tasks if all(len(ran.get(t, [])) >= k for ran in by_algo.values())]
        if chosen and chosen not in candidates:
            candidates.append(chosen)
    return max(candidates, key=lambda c: (held(c), len(c)))


def _span(runs: Sequence[dict[str, Any]], key: str) -> list[int]:
    """[fewest, most] of the runs' ``key`` (``frames`` or ``protagonist_frames``)."""
    return [min(r[key] for r in runs), max(r[key] for r in runs)]


def _per_task_row(task: str, algo: str, runs: Sequence[dict[str, Any]],
                  success: tuple[float, float, float], transfer: Mapping[str, Any] | None = None) -> dict[str, Any]:
    norm = [normalised_return(task, r["final"]["mean_return"]) for r in runs]
    budgets = _budgets(runs)
    return {
        "task": task, "algo": algo, "runs": len(runs),
        "success": _triple(success),
        "normalised_return": None if None in norm else round(float(np.mean(norm)), 6),
        "acceptable": sum(bool(r["final"]["acceptable"]) for r in runs),
        "budget": budgets[0],  # the smallest; "budget_max" too where the runs' budgets differ (custom boards)
        **({"budget_max": budgets[-1]} if len(budgets) > 1 else {}),
        # the frames the runs' protagonists had (PAGAR's: about half the budget; the others' all of it)
        "protagonist_frames": _span(runs, "protagonist_frames"),
        **(transfer or {}),  # a board without transfer measurements: none
    }


def _by_algo(records: Iterable[dict[str, Any]]) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """algorithm -> task -> its runs, in the order given."""
    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for r in records:
        out.setdefault(r["algo"], {}).setdefault(r["task"], []).append(r)
    return out


def _task_runs(by_algo: Mapping[str, Mapping[str, list[dict[str, Any]]]], task: str
               ) -> dict[str, list[dict[str, Any]]]:
    """Each algorithm's runs of ``task`` (those that have any), by seed."""
    return {a: sorted(by_algo[a][task], key=lambda r: r["seed"]) for a in sorted(by_algo) if task in by_algo[a]}


def _budgets(runs: Iterable[dict[str, Any]]) -> list[int]:
    """The runs' budgets (total frames), each once, smallest first."""
    return sorted({r["run"]["frames"] for r in runs})


def _protagonist_x(runs: Sequence[dict[str, Any]], budget: int | None = None) -> list[float]:
    """The runs' mean protagonist frames at the curve fractions of their budgets (or of
    ``budget``): a curve's x-axis."""
    return [round(float(v), 1)
            for v in np.mean([curve_at_fractions(r, "protagonist_frames", budget=budget) for r in runs], axis=0)]


def _demo_source(records: Iterable[dict[str, Any]]) -> str | None:
    """The one other task every run of ``records`` learns from (transfer), else None."""
    def source(record: dict[str, Any]) -> str | None:
        other = record["run"].get("demo_task")
        return None if other is None or spec(other).id == spec(record["task"]).id else spec(other).id

    sources = {source(r) for r in records}
    return sources.pop() if len(sources) == 1 else None


def analyse_board(key: tuple[str, int, str], records: Sequence[dict[str, Any]], *, reps: int | None = None,
                  seed: int = 0) -> dict[str, Any]:
    """Everything one leaderboard shows, as plain JSON-able data (docs/statistics.md).
    ``reps``: the resamples of every bootstrap; None: ``DEFAULT_REPS``, and ``IMPROVEMENT_REPS``
    for P(X > Y) (the matrix and the claims)."""
    reps, improvement_reps = (DEFAULT_REPS, IMPROVEMENT_REPS) if reps is None else (reps, reps)

    suite, n_demos, quality = key
    board_seed = seed_for(seed, "board", suite, str(n_demos), quality)  # boards do not share resamples
    tasks = sorted({r["task"] for r in records})
    by_algo = _by_algo(records)
    ranked = _ranked_tasks(tasks, by_algo)
    partial = [t for t in tasks if t not in ranked]
    tasks = ranked
    unranked, used = [], {}
    for algo in sorted(by_algo):
        missing = [t for t in tasks if t not in by_algo[algo]]
        if missing:
            unranked.append({"algo": algo, "reason": f"no run on {', '.join(missing)}",
                             "runs": sum(len(v) for v in by_algo[algo].values())})
            continue
        n = min(len(by_algo[algo][t]) for t in tasks)
        used[algo] = {t: sorted(by_algo[algo][t], key=lambda r: r["seed"])[:n] for t in tasks}

    def matrix(algo: str, value: Callable[[dict[str, Any]], Any]) -> np.ndarray:
        cols = [[value(r) for r in used[algo][t]] for t in tasks]
        return np.array(cols, dtype=float).T  # [run, task]

    success = {a: matrix(a, lambda r: r["final"]["success_rate"]) for a in used}
    normalised = {a: matrix(a, lambda r: np.nan if (v := normalised_return(r["task"], r["final"]["mean_return"]))
                            is None else v) for a in used}
    have_norm = all(not np.isnan(m).any() for m in normalised.values())
    agg = aggregates(success, reps=reps, seed=board_seed)
    agg_norm = aggregates(normalised, reps=reps, seed=board_seed, label="normalised") if have_norm else {}
    # the fresh agents on the runs' rewards: only a board with measured runs says anything of them
    measured = len(_measured(records))
    entries = []
    for algo in used:
        runs = [r for t in tasks for r in used[algo][t]]
        accepted = sum(bool(r["final"]["acceptable"]) for r in runs)
        lo, hi = wilson_interval(accepted, len(runs))
        entries.append({
            "algo": algo,
            "runs_per_task": len(used[algo][tasks[0]]),
            "runs": len(runs),
            "left_out": sum(len(by_algo[algo][t]) for t in tasks) - len(runs),  # seeds beyond the rectangle
            "unranked_task_runs": sum(len(by_algo[algo].get(t, [])) for t in partial),
            "seeds": seed_list(r["seed"] for r in runs),
            "acceptable": accepted,
            "acceptance": _triple((accepted / len(runs), lo, hi)),
            **{m: _triple(agg[algo][m]) for m in AGGREGATE_METRICS},
            "normalised_iqm": _triple(agg_norm[algo]["iqm"]) if have_norm else None,
            "frames": _span(runs, "frames"),
            "protagonist_frames": _span(runs, "protagonist_frames"),
            "wall_time_s": round(float(np.median([r.get("wall_time_s", 0.0) for r in runs])), 1),
            **(_transfer_iqm(used[algo], tasks, algo, reps=reps, seed=board_seed) if measured else {}),
        })
    def standing(e: dict[str, Any]) -> tuple[float, float, float]:
        return (-e["iqm"][0], -e["mean"][0], -e["acceptance"][0])

    entries.sort(key=lambda e: (*standing(e), e["algo"]))
    for i, e in enumerate(entries):  # equal on all three: the same rank (listed by name), as in "1, 1, 3"
        e["rank"] = entries[i - 1]["rank"] if i and standing(e) == standing(entries[i - 1]) else i + 1
    for e in entries:
        e["tied"] = sum(o["rank"] == e["rank"] for o in entries) > 1
    per_task, partial_tasks = [], []
    for task in tasks + partial:  # every run of each task, also those the ranking leaves out
        ran = _task_runs(by_algo, task)
        means = task_means({a: np.array([[r["final"]["success_rate"]] for r in rs]) for a, rs in ran.items()},
                           reps=reps, seed=board_seed, tasks=[task])
        for algo, runs in ran.items():
            transfer = _transfer_iqm({task: runs}, [task], algo, reps=reps,
                                     seed=seed_for(board_seed, "task transfer", task)) if measured else None
            per_task.append(_per_task_row(task, algo, runs, means[algo][0], transfer))
        if task in partial:  # not ranked yet
            partial_tasks.append({"task": task, "runs": {a: len(rs) for a, rs in ran.items()}})
    pairs = improvement(success, reps=improvement_reps, seed=board_seed) if len(used) > 1 else {}
    claims = check_claims(suite, by_algo, reps=improvement_reps, seed=board_seed)
    transferred = transfer_claims(suite, by_algo, reps=improvement_reps, seed=board_seed) if measured else []
    prof = profiles(success, reps=reps, seed=board_seed)
    curves = {a: np.stack([np.stack([curve_at_fractions(r) for r in used[a][t]]) for t in tasks], axis=1)
              for a in used}  # [run, task, checkpoint]
    eff = sample_efficiency(curves, reps=reps, seed=board_seed)
    task_curves = {}  # the paper's Figure 2: each task on its own, against protagonist frames; every run of it
    for task in tasks + partial:
        ran = _task_runs(by_algo, task)
        # an algorithm's runs of a task at different budgets (a custom board) are read up to the
        # smallest, so that every point of its curve averages the same frames of every run
        task_budgets = {a: _budgets(rs) for a, rs in ran.items()}
        curves_of = {a: np.stack([curve_at_fractions(r, budget=task_budgets[a][0]) for r in rs])[:, None, :]
                     for a, rs in ran.items()}
        band = sample_efficiency(curves_of, reps=reps, seed=seed_for(board_seed, "task curve", task))
        task_curves[task] = {a: {"runs": len(rs), "iqm": _triple(band[a][0]), "low": _triple(band[a][1]),
                                 "high": _triple(band[a][2]),
                                 "protagonist_frames": _protagonist_x(rs, task_budgets[a][0]),
                                 **({"up_to_frames": task_budgets[a][0]} if len(task_budgets[a]) > 1 else {})}
                             for a, rs in ran.items()}
    budgets = _budgets([r for a in used for t in tasks for r in used[a][t]])
    prot_x = {a: _protagonist_x([r for t in tasks for r in used[a][t]]) for a in used}
    return {
        "suite": suite, "demos": n_demos, "quality": quality,
        "title": f"{suite}, {n_demos} demonstration{'s' if n_demos != 1 else ''}"
                 + (f" of {source.removeprefix('PAGAR/')}" if (source := _demo_source(records)) else "")
                 + ("" if quality == "optimal" else f" ({quality})"),
        "tasks": tasks,
        "reps": reps, "improvement_reps": improvement_reps, "seed": seed,
        "entries": entries,
        "unranked": unranked,
        "partial_tasks": partial_tasks,
        "per_task": per_task,
        "improvement": [{"x": x, "y": y, "p": _triple(v)} for (x, y), v in sorted(pairs.items())],
        "claims": claims,
        "profiles": {"taus": list(PROFILE_TAUS),
                     "algos": {a: {"profile": _triple(p), "low": _triple(lo), "high": _triple(hi)}
                               for a, (p, lo, hi) in prof.items()}},
        "curves": {"fractions": list(CURVE_FRACTIONS),
                   "frames": [round(f * budgets[0]) for f in CURVE_FRACTIONS] if len(budgets) == 1 else None,
                   "algos": {a: {"iqm": _triple(p), "low": _triple(lo), "high": _triple(hi),
                                 "protagonist_frames": prot_x[a]} for a, (p, lo, hi) in eff.items()}},
        "task_curves": task_curves,
        # only where runs were measured: a board without is as it was before the metric
        **({"transfer_runs": measured} if measured else {}),
        # only where runs recorded their training returns: a board without is as it was before
        **({"paper_curves": paper} if (paper := paper_curves(suite, records)) else {}),
        **({"transfer_claims": transferred} if transferred else {}),
    }


#: the authors' plot script: a rolling window of 30 updates (mean, and the band: mean +- std)
PAPER_WINDOW = 30
#: the seed the authors' runs had (their train.py's default; run.sh passes none)
PAPER_SEED = 1


def rolling(values: Sequence[float], window: int = PAPER_WINDOW) -> tuple[list[float], list[float | None]]:
    """pandas' ``rolling(window, min_periods=1)``: the mean and the standard deviation (ddof 1;
    None where the window holds one value) of the last ``window`` values at each point."""
    x = np.asarray(values, dtype=float)
    means, stds = [], []
    for i in range(len(x)):
        w = x[max(0, i - window + 1):i + 1]
        means.append(round(float(w.mean()), 6))
        stds.append(round(float(w.std(ddof=1)), 6) if len(w) > 1 else None)
    return means, stds


def paper_curves(suite: str, records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The data of the paper's own plot of a board (the authors' ``minigrid/plots/draw.py``), for
    a suite with ``paper_plot``: per task and algorithm one run (seed :data:`PAPER_SEED` where it
    ran, else the lowest seed with a ``train_curve``), x the policy's own frames (PAGAR: the
    protagonist's), y the training episodes' return at each iteration, cut at the suite's frames
    for the task, smoothed by :func:`rolling`; ``{}`` when no run recorded a ``train_curve``."""
    cut = SUITES[suite].paper_plot if suite in SUITES else {}
    out: dict[str, Any] = {}
    for task, upto in sorted(cut.items()):
        by_algo = _by_algo(r for r in records if r["task"] == task and r.get("train_curve"))
        for algo, runs in sorted(by_algo.items()):
            chosen = min(runs[task], key=lambda r: (r["seed"] != PAPER_SEED, r["seed"]))
            points = [p for p in chosen["train_curve"] if p[0] <= upto]
            mean, std = rolling([p[1] for p in points])
            out.setdefault(task, {})[algo] = {"seed": chosen["seed"], "up_to_frames": upto,
                                              "frames": [p[0] for p in points], "mean": mean, "std": std}
    return out


def analyse(records: Sequence[dict[str, Any]], *, reps: int | None = None, seed: int = 0) -> list[dict[str, Any]]:
    """Every leaderboard the records make, ordered by suite (in ``SUITES`` order, custom last) and setting."""
    check_reps(reps)
    groups: dict[tuple[str, int, str], list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault(board_key(r), []).append(r)
    order = {name: i for i, name in enumerate(SUITES)}
    keys = sorted(groups, key=lambda k: (order.get(k[0], len(order)), k[0], k[1], k[2]))
    boards = [analyse_board(k, groups[k], reps=reps, seed=seed) for k in keys]
    for suite in dict.fromkeys(k[0] for k in keys):  # the suite's fewest demonstrations against its most
        if not (suite in SUITES and SUITES[suite].claims and len(SUITES[suite].demos) > 1):
            continue
        counts = [min(SUITES[suite].demos), max(SUITES[suite].demos)]
        if not all((suite, n, "optimal") in groups for n in counts):
            continue
        few, many = ((n, _by_algo(groups[(suite, n, "optimal")])) for n in counts)
        contrast = demo_contrast(suite, few, many,
                                 reps=IMPROVEMENT_REPS if reps is None else reps,
                                 seed=seed_for(seed, "contrast", suite))
        boards[keys.index((suite, counts[0], "optimal"))]["demo_contrast"] = contrast
    return boards
