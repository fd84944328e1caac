"""Array statistics in rliable's style: interval estimates over ``scores[run, task]``.

Every function takes ``{algorithm: scores[run, task]}`` (or ``[run, task, checkpoint]``) and
returns plain numbers: rliable's metrics (IQM, the mean of the middle half of all scores;
mean; optimality gap; P(X > Y), the Mann-Whitney U over ``n_x * n_y`` averaged over tasks;
performance profiles) with 95% percentile intervals over rliable's stratified-bootstrap
resamples, bit for bit what ``rliable.library.get_interval_estimates`` returns, seeded
(:func:`seeded`). The decisions: docs/statistics.md.
"""

from __future__ import annotations

import contextlib
import zlib
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from pagar_bench.errors import PagarBenchError

DEFAULT_REPS = 2000
# P(X > Y)'s resamples (rliable's get_interval_estimates default): with 5 runs a side its
# bootstrap distribution has few values, and a verdict's CI end can sit on one that 2000
# resamples put on either side of 2.5% (a verdict that changed with the bootstrap seed)
IMPROVEMENT_REPS = 50_000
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


def check_reps(reps: Any) -> None:
    """Refuse a resample count that is not a positive integer (None: the defaults)."""
    if reps is not None and (isinstance(reps, bool) or not isinstance(reps, (int, np.integer)) or reps < 1):
        raise PagarBenchError(f"reps must be a positive integer (bootstrap resamples), got {reps!r}")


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
    from rliable import metrics  # scipy, pandas and arch: not for every command that reads the defaults above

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
