"""Statistics over run records, with rliable: what a leaderboard says and how sure it is.

Two layers, in rliable's style (STYLE.md):

- **Array functions** (:func:`aggregates`, :func:`improvement`, :func:`profiles`,
  :func:`sample_efficiency`) take ``{algorithm: scores[run, task]}`` (or
  ``[run, task, checkpoint]``) and return plain numbers: rliable's metrics on rliable's
  stratified-bootstrap resamples, the same bits as its ``get_interval_estimates`` (see Speed);
  nothing else is estimated here.
- **Boards** (:func:`analyse`): the run records grouped into leaderboards and turned into
  those matrices. A board is one suite at one demonstration setting (count and quality):
  the setting is an experimental condition, not a task, so it is never averaged over.

Decisions:

- **Scores.** Per run and task: the final held-out success rate (already in [0, 1]), and
  the normalised return ``(R - random) / (expert - random)`` with the task's recorded
  references (:mod:`pagar_bench.tasks.references`; absent for custom tasks, and then not
  aggregated). Headline: the fraction of runs whose final policy is *acceptable* (the
  task's Definition-1 verdict in ``run["final"]``), with a Wilson 95% interval.
- **Rectangles.** rliable's bootstrap needs the same number of runs on every task. An
  algorithm's matrix uses, on each task, its runs with the lowest seeds, as many as its
  least-run task has (the others are counted as left out, never silently mixed in). Where
  tasks have fewer runs than others so far (a sweep under way), the ranking keeps the
  task set whose rectangles hold the most runs: every task, without the algorithms lacking
  one (listed as not ranked), or the tasks every algorithm has run at least k times (the
  others listed as not in the ranking yet, their runs still in the per-task table). A
  complete, even grid is ranked over all of it.
- **Seeded, and independent of the company.** rliable draws from numpy's *global* RNG.
  Every bootstrap here runs inside :func:`seeded`, which seeds it from ``(seed, statistic,
  algorithm...)`` and restores the caller's state afterwards; an algorithm's interval
  does not change when another algorithm is added. Same records, same ``reps`` and seed:
  the same numbers, so the published files are byte-for-byte reproducible.
- **Probability of improvement** ``P(X > Y)`` (X the candidate, rliable's argument order)
  is bootstrapped once per unordered pair in the matrix; ``P(Y > X) = 1 - P(X > Y)`` holds
  exactly for rliable's Mann-Whitney estimate on every resample (ties count one half), so
  the reverse interval is the mirror image. A claim is bootstrapped candidate first. Both
  take ``IMPROVEMENT_REPS`` (50,000) resamples, rliable's own default for
  ``get_interval_estimates``: with 5 runs a side the statistic takes few values, and 2000
  resamples put a CI end on either side of 0.5 depending on the seed (a DoorKey-6x6 verdict
  did). :func:`improvement_interval` draws rliable's resamples and computes them all at once.
- **At equal protagonist frames, both sides are read at the same checkpoints**
  (:func:`common_knots`: the baseline's, whose checkpoints are half as dense per protagonist
  frame as PAGAR's). Read on its own, denser checkpoints, PAGAR's curve is measured where
  the baseline's is a straight line between two evaluations; for a curve that rises early
  and levels off, that alone made PAGAR look sooner (three published verdicts went from
  "supported" to "inconclusive" when the comparison was put on common checkpoints).
- **Boards do not share resamples**: each board's bootstraps are seeded from the seed and
  the board (suite, demonstrations), each task's interval from the task's name.
- **Sample efficiency.** Curves are checkpointed at frames that differ by task (budgets
  differ) and slightly by algorithm (rollout sizes); each run's curve is interpolated at
  fixed fractions of its own budget, then IQM'd across runs and tasks at each fraction.
  The x axis is frames where the board has one budget, the fraction of it otherwise.
  The per-task curves (the paper's Figure 2) are against protagonist frames; where an
  algorithm's runs of a task have different budgets (a custom board) they are read at
  fractions of the smallest, so every point averages the same frames of every run.
- **Speed.** Inside a bootstrap, ``rliable.metrics.aggregate_iqm`` and
  ``probability_of_improvement`` spend ~1 ms a call in scipy's argument handling, which
  makes 2000 resamples of a six-algorithm board take minutes (rliable's profile function,
  one Python call per threshold, likewise). :func:`iqm`, :func:`probability_of_improvement`
  and :func:`score_distribution` here perform the *same* numpy operations (the same
  partition and mean; the same Mann-Whitney U, counted pairwise, which is exact in
  floating point for halves), so they give the same bits; the tests check them, and the
  intervals, against rliable's functions called directly. The bootstraps draw rliable's
  own resamples from the seeded global RNG, but in a few calls instead of one or two per
  resample (:func:`bootstrap`, :func:`_interleaved_draws`), and compute a board's
  statistics on all of them at once: publishing the 106 records of the MiniGrid boards
  went from 4m42 to 45 s (2 busy cores), every file byte for byte the same.
- ``reps`` is configurable (default: 2000, rliable's default for profiles, and
  ``IMPROVEMENT_REPS`` for P(X > Y); a number given is used for every bootstrap); tests use less.
"""

from __future__ import annotations

import contextlib
import html
import zlib
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from pagar_bench.errors import PagarBenchError
from pagar_bench.protocol import record_suite

DEFAULT_REPS = 2000
# P(X > Y)'s resamples (rliable's get_interval_estimates default): with 5 runs a side its
# bootstrap distribution has few values, and a verdict's CI end can sit on one that 2000
# resamples put on either side of 2.5% (a verdict that changed with the bootstrap seed)
IMPROVEMENT_REPS = 50_000
CURVE_FRACTIONS = tuple(round(i / 10, 1) for i in range(11))
PROFILE_TAUS = tuple(round(i / 50, 2) for i in range(51))
AGGREGATE_METRICS = ("iqm", "mean", "optimality_gap")


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Seed numpy's global RNG (which rliable's bootstrap draws from); restore it afterwards."""
    state = np.random.get_state()
    np.random.seed(seed % 2**32)
    try:
        yield
    finally:
        np.random.set_state(state)


def seed_for(seed: int, *keys: str) -> int:
    """A bootstrap seed for one statistic of one algorithm (or pair), stable across runs."""
    return (zlib.crc32("\x1f".join(keys).encode()) + 1_000_003 * seed) % 2**32


def iqm(scores: np.ndarray, axis: int | None = None) -> np.ndarray:
    """Interquartile mean, as ``scipy.stats.trim_mean(scores, 0.25, axis)`` (which
    ``rliable.metrics.aggregate_iqm`` is) computes it, without scipy's per-call overhead."""
    a = np.asarray(scores)
    if axis is None:
        a, axis = a.ravel(), 0
    n = a.shape[axis]
    low = int(0.25 * n)
    high = n - low
    part = np.partition(a, (low, high - 1), axis)
    cut = [slice(None)] * part.ndim
    cut[axis] = slice(low, high)
    return np.mean(part[tuple(cut)].astype(float, copy=False), axis=axis)


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """``rliable.metrics.probability_of_improvement``: P(X > Y) per task (Mann-Whitney U over
    ``n_x * n_y``, ties one half), averaged over tasks; the U counted pairwise."""
    x = np.asarray(scores_x, dtype=float)[:, None, :]
    y = np.asarray(scores_y, dtype=float)[None, :, :]
    u = (x > y).sum(axis=(0, 1)) + 0.5 * (x == y).sum(axis=(0, 1))
    return float(np.mean(u / (x.shape[0] * y.shape[1])))


def aggregate_metrics(scores: np.ndarray) -> np.ndarray:
    """IQM, mean and optimality gap of ``scores[run, task]`` (rliable's metrics)."""
    from rliable import metrics

    return np.array([iqm(scores), metrics.aggregate_mean(scores), metrics.aggregate_optimality_gap(scores)])


def mean_score(scores: np.ndarray, axis: int = 0) -> np.ndarray:
    """rliable's ``aggregate_mean``: the mean over tasks of each task's mean over runs
    (``axis``: the runs' axis, 1 for a stack of resamples)."""
    return np.mean(np.mean(scores, axis=axis), axis=axis)


def _aggregate_metrics_batched(stack: np.ndarray) -> np.ndarray:
    """:func:`aggregate_metrics` of each ``stack[rep]``, the same numpy reductions row by row."""
    flat = stack.reshape(len(stack), -1)
    return np.stack([iqm(flat, axis=1), mean_score(stack, axis=1), 1 - np.mean(np.minimum(flat, 1), axis=1)], axis=1)


def _batched(func: Callable[..., np.ndarray]) -> Callable[..., np.ndarray] | None:
    """The version of ``func`` that takes a stack of resamples ``[rep, run, task, ...]``, if any."""
    return {aggregate_metrics: _aggregate_metrics_batched,
            mean_score: lambda stack: mean_score(stack, axis=1)[:, None],
            iqm_over_checkpoints: lambda stack: np.stack(
                [iqm(stack[..., k].reshape(len(stack), -1), axis=1) for k in range(stack.shape[-1])], axis=1),
            }.get(func)


def _interval(func: Callable[..., np.ndarray], scores: Any, reps: int, seed: int,
              batched: Callable[..., np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``func``'s point estimate and 95% interval over ``scores[run, task, ...]``: what
    ``rliable.library.get_interval_estimates`` returns for it, seeded (see :func:`bootstrap`)."""
    scores = np.asarray(scores, dtype=float)
    resampled = bootstrap(func, scores, reps, seed, batched)
    ci = np.array([percentile_interval(resampled[:, i]) for i in range(resampled.shape[1])]).T  # arch's, column by column
    return np.atleast_1d(np.asarray(func(scores), dtype=float)), ci


BOOTSTRAP_CHUNK = 2048  # resamples drawn at once, at most
BOOTSTRAP_ELEMENTS = 1 << 22  # resampled scores held at once, at most (~64 MB with their indices)


def bootstrap(func: Callable[..., np.ndarray], scores: np.ndarray, reps: int, seed: int,
              batched: Callable[..., np.ndarray] | None = None) -> np.ndarray:
    """``func`` on each of ``reps`` resamples of rliable's stratified bootstrap, seeded:
    ``[rep, ...]``. The same resamples as ``rliable.library.StratifiedBootstrap`` draws from
    numpy's global RNG (an index into the runs for every entry of ``scores``, one resample
    per call: drawn here a chunk of resamples per call, the same numbers), and ``func`` on
    each as arch's bootstrap calls it, without arch's per-resample bookkeeping. The
    statistics of the boards (:func:`aggregate_metrics`, :func:`mean_score`,
    :func:`iqm_over_checkpoints`; :func:`profiles` passes its own) are computed for a whole
    chunk at once by the same numpy reductions row by row (``batched``: such a version of
    ``func``). A chunk holds ``BOOTSTRAP_ELEMENTS`` resampled scores at most. The tests check
    the bits against rliable."""
    n = scores.shape[0]
    strata = tuple(np.ogrid[tuple(slice(x) for x in (0, *scores.shape[1:]))][1:])
    check_reps(reps)
    batched = batched or _batched(func)
    chunk = max(1, min(BOOTSTRAP_CHUNK, BOOTSTRAP_ELEMENTS // max(scores.size, 1)))
    out = []
    with seeded(seed):
        for start in range(0, reps, chunk):
            drawn = np.random.randint(0, n, size=(min(chunk, reps - start), *scores.shape))
            stack = scores[(drawn, *strata)]
            out.append(batched(stack) if batched else
                       np.array([np.atleast_1d(np.asarray(func(x), dtype=float)) for x in stack]))
    return np.concatenate(out)


def aggregates(scores: Mapping[str, np.ndarray], *, reps: int = DEFAULT_REPS, seed: int = 0,
               label: str = "success") -> dict[str, dict[str, tuple[float, float, float]]]:
    """``{algo: {"iqm"|"mean"|"optimality_gap": (point, ci_low, ci_high)}}`` with
    stratified-bootstrap 95% intervals."""
    out = {}
    for algo in sorted(scores):
        point, ci = _interval(aggregate_metrics, np.asarray(scores[algo], dtype=float), reps,
                              seed_for(seed, "aggregates", label, algo))
        out[algo] = {m: (float(point[i]), float(ci[0, i]), float(ci[1, i])) for i, m in enumerate(AGGREGATE_METRICS)}
    return out


def task_means(scores: Mapping[str, np.ndarray], *, reps: int = DEFAULT_REPS, seed: int = 0,
               tasks: Sequence[str] | None = None) -> dict[str, list[tuple[float, float, float]]]:
    """Per task: the mean over runs with its bootstrap 95% interval, ``{algo: [per task]}``;
    ``tasks`` names the columns (seeding each task's interval by its name, so that it does not
    move when the board ranks over other tasks), else they are seeded by their index."""
    out = {}
    for algo in sorted(scores):
        s = np.asarray(scores[algo], dtype=float)
        rows = []
        for t in range(s.shape[1]):
            name = str(t) if tasks is None else tasks[t]
            point, ci = _interval(mean_score, s[:, [t]], reps, seed_for(seed, "task", name, algo))
            rows.append((float(point[0]), float(ci[0, 0]), float(ci[1, 0])))
        out[algo] = rows
    return out


def improvement_interval(scores_x: np.ndarray, scores_y: np.ndarray, reps: int, seed: int
                         ) -> tuple[float, float, float]:
    """P(X > Y) and its 95% interval: what ``rliable.library.get_interval_estimates`` returns
    for :func:`probability_of_improvement` on ``(scores_x, scores_y)``, seeded (the same
    resamples, drawn the same way from numpy's global RNG: each side's runs with replacement,
    task by task, x before y; the same percentile interval), computed for all resamples at
    once: each resample's U is its run counts against the pairwise win matrix (exact in
    floating point: integers and halves), so ``reps`` in the tens of thousands take a second
    where rliable's per-resample calls take minutes. The tests check the bits against rliable.
    With unequal run counts the two sides' draws interleave with different ranges, so they are
    drawn as rliable interleaves them (:func:`_interleaved_draws`)."""
    return (probability_of_improvement(scores_x, scores_y),
            *percentile_interval(improvement_resamples(scores_x, scores_y, reps, seed)))


def percentile_interval(resampled: np.ndarray) -> tuple[float, float]:
    """The 95% percentile interval of bootstrap resamples (arch's, as rliable asks for it)."""
    alpha = (1.0 - 0.95) / 2
    low, high = np.percentile(resampled, [100 * alpha, 100 * (1.0 - alpha)])
    return float(low), float(high)


def improvement_resamples(scores_x: np.ndarray, scores_y: np.ndarray, reps: int, seed: int) -> np.ndarray:
    """P(X > Y) on each of ``reps`` seeded stratified-bootstrap resamples (see
    :func:`improvement_interval`)."""
    check_reps(reps)
    x = np.asarray(scores_x, dtype=float)
    y = np.asarray(scores_y, dtype=float)
    (n_x, tasks), n_y = x.shape, y.shape[0]
    with seeded(seed):
        if n_x == n_y:  # one range: one call draws what rliable's x-then-y calls draw, in order
            drawn = np.random.randint(0, n_x, size=(reps, 2, n_x, tasks))
            ix, iy = drawn[:, 0], drawn[:, 1]
        else:
            ix, iy = _interleaved_draws((n_x, tasks), (n_y, tasks), reps)

    def counts(idx: np.ndarray, n: int) -> np.ndarray:  # [rep, task, run]: times each run was drawn
        flat = idx + n * (np.arange(tasks)[None, None, :] + tasks * np.arange(reps)[:, None, None])
        return np.bincount(flat.ravel(), minlength=reps * tasks * n).reshape(reps, tasks, n).astype(float)

    wins = (x.T[:, :, None] > y.T[:, None, :]) + 0.5 * (x.T[:, :, None] == y.T[:, None, :])  # [task, x run, y run]
    u = np.einsum("rti,tij,rtj->rt", counts(ix, n_x), wins, counts(iy, n_y))
    return np.mean(u / (n_x * n_y), axis=1)


_DRAW_MARGIN = 1.1  # words drawn per expected word (too few: more are drawn)


def _interleaved_draws(shape_x: tuple[int, int], shape_y: tuple[int, int], reps: int) -> tuple[np.ndarray, np.ndarray]:
    """What ``reps`` rounds of ``randint(0, shape_x[0], shape_x)`` then ``randint(0, shape_y[0],
    shape_y)`` draw from numpy's global RNG, ``[rep, *shape]`` each, in a few calls instead of
    ``2 * reps``. numpy's legacy bounded integers of a range n take one 32-bit word a draw,
    masked to the next power of two and rejected if not below n (no word for n = 1). The
    words are drawn a chunk of resamples at a time; for every word, where a side's draw
    starting there would end is computed at once, and the resamples' starts follow from one
    another; the words a chunk did not use begin the next one. The tests check it against
    the rep-by-rep calls."""
    sides = [(n, n * tasks, (1 << (n - 1).bit_length()) - 1) for n, tasks in (shape_x, shape_y)]
    expected = sum(size * (mask + 1) / n for n, size, mask in sides if n > 1)  # words per resample
    out: tuple[list[np.ndarray], list[np.ndarray]] = ([], [])
    words = np.empty(0, dtype=np.uint64)
    for done in range(0, reps, BOOTSTRAP_CHUNK):
        chunk = min(BOOTSTRAP_CHUNK, reps - done)
        while True:  # too few words: draw more (the stream runs on where the draw stopped)
            words = np.concatenate([words, np.random.randint(0, 2**32, size=int(_DRAW_MARGIN * expected * chunk) + 64,
                                                             dtype=np.uint64)])
            found, ends = [], []  # per side: accepted values and how many come before each word; draw ends
            for n, size, mask in sides:
                values = (words & np.uint64(mask)).astype(np.int64)
                accepted = values < n
                before = np.concatenate([[0], np.cumsum(accepted)])
                positions = np.append(np.flatnonzero(accepted) + 1, -1)  # -1: past the words drawn
                found.append((values[accepted], before))
                ends.append(np.arange(len(before)) if n == 1 else
                            positions[np.minimum(before + size - 1, len(positions) - 1)])
            after_x = ends[0]
            # a whole resample (x then y) from each word; -1 where it runs past the words drawn
            step = np.where(after_x >= 0, ends[1][after_x], -1).tolist()
            starts, p = [], 0
            for _ in range(chunk):
                starts.append(p)
                p = step[p]
                if p < 0:
                    break
            if p >= 0:
                break
        x_starts = np.array(starts)
        for side, begin in enumerate((x_starts, after_x[x_starts])):
            (n, size, _), (values, before), shape = sides[side], found[side], (shape_x, shape_y)[side]
            out[side].append(np.zeros((chunk, *shape), dtype=np.int64) if n == 1 else
                             values[before[begin][:, None] + np.arange(size)].reshape(chunk, *shape))
        words = words[p:]
    return np.concatenate(out[0]), np.concatenate(out[1])


def improvement(scores: Mapping[str, np.ndarray], *, reps: int = IMPROVEMENT_REPS, seed: int = 0
                ) -> dict[tuple[str, str], tuple[float, float, float]]:
    """``{(x, y): (P(X > Y), ci_low, ci_high)}`` for every ordered pair of algorithms."""
    algos = sorted(scores)
    out = {}
    for i, x in enumerate(algos):
        for y in algos[i + 1:]:
            p, lo, hi = improvement_interval(scores[x], scores[y], reps, seed_for(seed, "improvement", x, y))
            out[(x, y)] = (p, lo, hi)
            out[(y, x)] = (1.0 - p, 1.0 - hi, 1.0 - lo)
    return out


def score_distribution(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """Fraction of all (run, task) scores above each tau: rliable's default profile
    (``library.score_distributions``), one comparison for all taus instead of one call each.
    Counts of 0/1 sum exactly, so the bits are the same."""
    return (np.asarray(scores, dtype=float).reshape(-1, 1) > np.asarray(taus)[None, :]).mean(axis=0)


def profiles(scores: Mapping[str, np.ndarray], taus: Sequence[float] = PROFILE_TAUS, *, reps: int = DEFAULT_REPS,
             seed: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Performance profiles (fraction of runs scoring above each tau): ``{algo: (profile, low, high)}``,
    rliable's ``create_performance_profile`` with :func:`score_distribution` (its default, faster)."""
    taus = np.asarray(taus, dtype=float)
    out = {}
    for algo in sorted(scores):
        prof, ci = _interval(lambda s: score_distribution(s, taus), scores[algo], reps, seed_for(seed, "profile", algo),
                             batched=lambda stack: (stack.reshape(len(stack), -1, 1) > taus).mean(axis=1))
        out[algo] = (prof, ci[0], ci[1])
    return out


def iqm_over_checkpoints(scores: np.ndarray) -> np.ndarray:
    """IQM across runs and tasks at each checkpoint of ``scores[run, task, checkpoint]``;
    the same numbers as ``rliable.metrics.aggregate_iqm(scores[..., k])`` for each k."""
    # one checkpoint at a time: a mean along a strided axis sums in another order (other bits)
    return np.array([iqm(scores[..., k]) for k in range(scores.shape[-1])])


def sample_efficiency(curves: Mapping[str, np.ndarray], *, reps: int = DEFAULT_REPS, seed: int = 0
                      ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """IQM curves with 95% bands: ``curves[algo][run, task, checkpoint]`` -> ``{algo: (iqm, low, high)}``."""
    out = {}
    for algo in sorted(curves):
        point, ci = _interval(iqm_over_checkpoints, np.asarray(curves[algo], dtype=float), reps,
                              seed_for(seed, "curve", algo))
        out[algo] = (point, ci[0], ci[1])
    return out


# ------------------------------------------------------------------------------- boards

def wilson(successes: int, n: int) -> tuple[float, float]:
    from pagar_bench.acceptance import wilson_interval

    return wilson_interval(successes, n)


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
    return [round(float(v), 6) for v in t]


MIN_CLAIM_RUNS = 5  # runs per task of each side before a claim gets a verdict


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
    from pagar_bench.tasks.suites import SUITES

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
    from pagar_bench.tasks.suites import SUITES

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
                  success: tuple[float, float, float]) -> dict[str, Any]:
    from pagar_bench.tasks.references import normalised_return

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
    }


def partial_tasks_text(board: dict[str, Any]) -> str:
    """The sentence naming the tasks left out of a board's ranking for now (``""`` if none)."""
    if not board.get("partial_tasks"):
        return ""
    what = "; ".join(f"{short_task(p['task'])} (runs so far: "
                     + ", ".join(f"{a} {n}" for a, n in sorted(p["runs"].items())) + ")" for p in board["partial_tasks"])
    return (f"Not in the ranking yet, with fewer runs than the ranked tasks so far (or none of some algorithms): "
            f"{what}; their runs are in the per-task table.")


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
    from pagar_bench.tasks import spec

    def source(record: dict[str, Any]) -> str | None:
        other = record["run"].get("demo_task")
        return None if other is None or spec(other).id == spec(record["task"]).id else spec(other).id

    sources = {source(r) for r in records}
    return sources.pop() if len(sources) == 1 else None


def analyse_board(key: tuple[str, int, str], records: Sequence[dict[str, Any]], *, reps: int | None = None,
                  seed: int = 0) -> dict[str, Any]:
    """Everything one leaderboard shows, as plain JSON-able data (see the module doc).
    ``reps``: the resamples of every bootstrap; None: ``DEFAULT_REPS``, and ``IMPROVEMENT_REPS``
    for P(X > Y) (the matrix and the claims)."""
    from pagar_bench.tasks.references import normalised_return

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
    entries = []
    for algo in used:
        runs = [r for t in tasks for r in used[algo][t]]
        accepted = sum(bool(r["final"]["acceptable"]) for r in runs)
        lo, hi = wilson(accepted, len(runs))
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
            per_task.append(_per_task_row(task, algo, runs, means[algo][0]))
        if task in partial:  # not ranked yet
            partial_tasks.append({"task": task, "runs": {a: len(rs) for a, rs in ran.items()}})
    pairs = improvement(success, reps=improvement_reps, seed=board_seed) if len(used) > 1 else {}
    claims = check_claims(suite, by_algo, reps=improvement_reps, seed=board_seed)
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
    }


def resamples_text(board: dict[str, Any]) -> str:
    """How a board's intervals were bootstrapped, for its Markdown and its web page."""
    return (f"{board['reps']:,} resamples, {board.get('improvement_reps', board['reps']):,} for P(X > Y); "
            f"seed {board['seed']}")


def check_reps(reps: Any) -> None:
    """Refuse a resample count that is not a positive integer (None: the defaults)."""
    if reps is not None and (isinstance(reps, bool) or not isinstance(reps, (int, np.integer)) or reps < 1):
        raise PagarBenchError(f"reps must be a positive integer (bootstrap resamples), got {reps!r}")


def analyse(records: Sequence[dict[str, Any]], *, reps: int | None = None, seed: int = 0) -> list[dict[str, Any]]:
    """Every leaderboard the records make, ordered by suite (in ``SUITES`` order, custom last) and setting."""
    check_reps(reps)
    from pagar_bench.tasks.suites import SUITES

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


# ------------------------------------------------------------------------------- tables

def md_escape(text: Any) -> str:
    """Text for a Markdown table cell: ``<``, ``>`` and ``&`` HTML-escaped (GitHub renders
    inline HTML; without ``<`` no tag can open, so quotes stay as they are) and no ``|``."""
    return html.escape(str(text), quote=False).replace("|", "&#124;").replace("\n", " ")


def fmt_interval(t: Sequence[float] | None, digits: int = 2) -> str:
    if t is None:
        return "n/a"
    p, lo, hi = t
    return f"{p:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def fmt_frames(span: Sequence[int]) -> str:
    lo, hi = span
    return f"{lo:,}" if lo == hi else f"{lo:,}-{hi:,}"


def short_task(task: str) -> str:
    return task.removeprefix("PAGAR/")


#: how the ranking breaks what the rounded tables show as equal
RANK_TIES = ("compared to 6 decimals, so equal IQMs as printed can rank apart, and then both rows print their IQM "
             "and mean to 3; ties go to the mean, then to the acceptable share, and algorithms equal on all three "
             "share a rank, as 1=")

LEADERBOARD_COLUMNS = ("rank", "algorithm", "acceptable runs", "IQM success [95% CI]", "mean success [95% CI]",
                       "optimality gap [95% CI]", "IQM normalised return [95% CI]", "frames per run, all policies (lowest-highest)",
                       "protagonist frames per run (lowest-highest)", "seeds")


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
                     f"{e['seeds']} ({e['runs_per_task']} per task{left})"])
    return rows


PER_TASK_TITLE = "Per task (every run of each task, also those the ranking above leaves out)"
PER_TASK_COLUMNS = ("task", "algorithm", "runs", "budget (env frames)", "protagonist frames per run",
                    "mean success [95% CI]", "acceptable runs", "mean normalised return")


def per_task_rows(board: dict[str, Any]) -> list[list[str]]:
    return [[short_task(r["task"]), r["algo"], str(r["runs"]),
             f"{r['budget']:,}" + (f"-{r['budget_max']:,}" if "budget_max" in r else ""),
             fmt_frames(r["protagonist_frames"]) if "protagonist_frames" in r else "n/a", fmt_interval(r["success"]),
             f"{r['acceptable']}/{r['runs']}",
             "n/a" if r["normalised_return"] is None else f"{r['normalised_return']:.2f}"]
            for r in board["per_task"]]


def improvement_rows(board: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Matrix of P(row > column): header and rows."""
    algos = [e["algo"] for e in board["entries"]]
    table = {(d["x"], d["y"]): d["p"] for d in board["improvement"]}
    rows = [[x] + ["-" if x == y else fmt_interval(table[(x, y)]) for y in algos] for x in algos]
    return ["P(row > column)"] + algos, rows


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
    return "\n".join([f"{heading} What the paper claims, and what our runs say", "",
                      *["> " + md_escape(q) for q in said], "",
                      *[line for caveat in claim_caveats(claims) for line in (md_escape(caveat), "")],
                      *([md_escape(short), ""] if short else []),
                      md_escape(CLAIMS_EXPLAINED), "",
                      *([md_escape(note), ""] if (note := claims_demo_note(claims)) else []),
                      markdown_table(CLAIM_COLUMNS, rows),
                      *(["", md_escape(contrast[0]), "", markdown_table(contrast[1], contrast[2])] if contrast else [])])


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(md_escape(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(md_escape(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def ranking_summary(board: dict[str, Any], head: str) -> list[str]:
    """Markdown lines of a board in brief (the leaderboards' index, the README): ``head``, the
    ranking table and, mid-sweep, the tasks waiting beside it."""
    parts = [head, "", markdown_table(LEADERBOARD_COLUMNS, leaderboard_rows(board)), ""]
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
             "threshold), with a Wilson interval.", "",
             markdown_table(LEADERBOARD_COLUMNS, leaderboard_rows(board))]
    if board["unranked"]:
        parts += ["", "Not ranked: " + "; ".join(f"{md_escape(u['algo'])} ({md_escape(u['reason'])})"
                                                 for u in board["unranked"]) + "."]
    waiting = partial_tasks_text(board)
    if waiting:
        parts += ["", md_escape(waiting)]
    parts += ["", f"{PER_TASK_TITLE}:", "", markdown_table(PER_TASK_COLUMNS, per_task_rows(board))]
    if len(board["entries"]) > 1:
        header, rows = improvement_rows(board)
        parts += ["", "Probability of improvement, P(row > column) [95% CI]:", "", markdown_table(header, rows)]
    return "\n".join(parts)


def format_report(boards: Sequence[dict[str, Any]]) -> str:
    """What ``pagar-bench stats`` prints."""
    if not boards:
        return "no valid run records"
    return "\n\n".join(board_markdown(b, heading="##") for b in boards)
