"""Leaderboards: Markdown tables, PNG plots and a static web page, regenerated from run records.

``pagar-bench publish DIR --out leaderboards/`` copies the valid run records of ``DIR``
(``DIR/runs/*.json``, or ``DIR/*.json``) into ``leaderboards/runs/<suite>/`` and
regenerates, from ``leaderboards/runs/`` alone, everything else there::

    README.md          every suite's leaderboards (the folder's front page on a forge)
    <suite>.md         one suite: leaderboard, per-task table, probability of improvement
    index.html         the same as a static page: sortable tables and the plots
    plots/*.png        interval estimates, performance profiles, sample efficiency,
                       probability of improvement; one set per board
    leaderboard.json   the numbers behind all of it (and the list of generated files)
    schema/run.schema.json   the schema submissions are validated against

``pagar-bench submit RESULTS.json`` validates external records (one, or a list) with the
same schema and checks as our own and adds them to ``leaderboards/runs/<suite>/``.

Decisions:

- **Raw records are the source of truth.** Nothing is read from the previous tables; the
  page can be deleted and regenerated. Copying refuses a record whose cell already holds a
  different one (a finished run is never replaced by publishing).
- **Byte-for-byte reproducible.** No timestamps, sorted iteration everywhere, seeded
  bootstraps (:mod:`pagar_bench.stats`), PNGs without the ``Software`` metadata chunk and
  drawn by Agg with fixed sizes; so publishing twice changes nothing, and a diff of
  ``leaderboards/`` shows only what new results changed.
- **Everything shown is escaped.** Algorithm names and every other string come from
  records that strangers may submit: each reaches HTML through :func:`html.escape` (text
  and attributes), Markdown through :func:`pagar_bench.stats.md_escape`, matplotlib with
  ``$`` escaped (no mathtext). The page's own script and style are inline (no CDN: it
  works offline) and whitelisted by hash in a Content-Security-Policy, so even a markup
  injection that slipped through could not run a script.
- **Published records are filed by suite** (``runs/<suite>/<cell>.json``, the suite of
  :func:`pagar_bench.protocol.record_suite`). A cell's name says task, algorithm, demos and
  seed but not the budget, so two suites that run one task at two budgets (DoorKey-6x6 at
  300k frames in ``minigrid-small``, 600k in ``minigrid``) would otherwise claim the same
  file. A sweep's results folder stays flat: one sweep is one budget per task.
- **One writer at a time.** ``publish`` and ``submit`` hold an exclusive ``flock`` on the
  output folder itself (nothing is left in it) and wait for another holder: a publish by
  hand beside a sweep that publishes each run as it lands cannot interleave its files with
  the sweep's, so every file on the page comes from the same records.
- **Files from an earlier publish that are no longer produced** (a board that has gone)
  are removed: ``leaderboard.json`` lists what was generated.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import os
import shutil
from pathlib import Path
from typing import Any, Iterable, Mapping, NamedTuple, Sequence

from pagar_bench import stats
from pagar_bench.errors import PagarBenchError
from pagar_bench.files import atomic_file, clean_interrupted_writes, directory_lock, load_json_limited, write_json_atomic
from pagar_bench.protocol import record_placement, record_suite
from pagar_bench.records import (MAX_RECORD_DEPTH, SCHEMA_FILE, InvalidRunError, load_runs, record_cell_name,
                                 validate_run)

MAX_SUBMISSION_BYTES = 8 << 20
MAX_SUBMISSION_RUNS = 1000
PUBLISH_COMMAND = "pagar-bench publish leaderboards --out leaderboards"


def runs_folder(results: str | os.PathLike) -> Path:
    """``DIR/runs`` when it exists (a sweep's results folder), else ``DIR`` itself."""
    results = Path(results)
    if not results.is_dir():
        raise PagarBenchError(f"{results}: no such folder of run records")
    if (results / "runs").is_dir() or (results / "leaderboard.json").is_file():  # a leaderboard may have no runs/ yet
        return results / "runs"
    return results


def published_path(runs: Path, record: dict[str, Any]) -> Path:
    """Where a published leaderboard keeps ``record``: ``runs/<suite>/<cell>.json``."""
    return runs / record_suite(record) / f"{record_cell_name(record)}.json"


def _suite_folders(runs: Path) -> list[Path]:
    """The per-suite sub-folders of a leaderboard's ``runs/`` (none in a sweep's flat folder)."""
    return sorted(p for p in runs.iterdir() if p.is_dir() and not p.name.startswith(".")) if runs.is_dir() else []


def load_records(folder: str | os.PathLike) -> tuple[list[dict[str, Any]], list[str]]:
    """The valid records of a results folder (flat ``*.json``) or of a leaderboard's
    ``runs/`` (one sub-folder per suite; a record filed under another suite than its own is
    refused), and one line per file refused."""
    found, problems = load_records_with_paths(folder)
    return [r for r, _ in found], problems


def load_records_with_paths(folder: str | os.PathLike) -> tuple[list[tuple[dict[str, Any], Path]], list[str]]:
    """:func:`load_records`, each record with the file it was read from. A flat record
    that is also filed in its suite's folder is read once (the filed copy): a leaderboard
    from before records were filed by suite never counts a run twice."""
    folder = Path(folder)
    flat, problems = load_runs(folder)
    found: list[tuple[dict[str, Any], Path]] = []
    filed: set[Path] = set()
    for sub in _suite_folders(folder):
        records, bad = load_runs(sub)
        problems += bad
        for r in records:
            path = sub / f"{record_cell_name(r)}.json"
            if record_suite(r) != sub.name:
                problems.append(f"{path}: a run of suite {record_suite(r)}, filed under {sub.name}")
            else:
                found.append((r, path))
                filed.add(path)
    for r in flat:
        path = folder / f"{record_cell_name(r)}.json"
        if published_path(folder, r) in filed:
            problems.append(f"{path}: also filed as {published_path(folder, r)}; read once, from there")
        else:
            found.append((r, path))
    return found, problems


def file_by_suite(runs: str | os.PathLike, warn: Any = None) -> list[str]:
    """File every record of a leaderboard's ``runs/`` under its suite, ``runs/<suite>/<cell>.json``:
    flat ``runs/<cell>.json`` (the layout before records were filed by suite) and records in
    another suite's folder (a suite's budget or order changed since they were published) are
    moved there; a copy of an already filed, identical record is removed; one that differs
    is left where it is (and refused when read). Returns the cells moved."""
    runs, warn = Path(runs), warn or (lambda message: None)
    moved: list[str] = []
    if not runs.is_dir():
        return moved
    for folder in [runs, *_suite_folders(runs)]:
        for r in load_runs(folder)[0]:
            source, target = folder / f"{record_cell_name(r)}.json", published_path(runs, r)
            if source == target:
                continue
            if not target.exists():
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(source, target)
                moved.append(record_cell_name(r))
                warn(f"moved {source} to {target} (records are filed by suite)")
            elif _same_record(target, r):
                source.unlink()
                warn(f"removed {source}: the same record is filed as {target}")
            else:
                warn(f"kept {source}: {target} holds a different run of that cell")
    return moved


def _same_record(path: Path, record: dict[str, Any]) -> bool:
    try:
        return load_json_limited(path, what=str(path)) == record
    except PagarBenchError:
        return False


def add_records(records: Sequence[dict[str, Any]], into: str | os.PathLike, *, raw: Sequence[bytes] | None = None
                ) -> tuple[list[str], list[str]]:
    """Add valid ``records`` to ``into/runs/<suite>``; return (added, already there) cell names.

    All are checked before any is written: a record whose cell holds a different record
    refuses the whole batch. ``raw`` (the records' original bytes) is written as it is.
    ``into/runs`` is expected filed by suite already (:func:`file_by_suite`).
    """
    runs = Path(into) / "runs"
    names = [record_cell_name(r) for r in records]
    targets = [published_path(runs, r) for r in records]
    seen: dict[Path, int] = {}
    for i, (name, target) in enumerate(zip(names, targets)):
        if target in seen:
            raise PagarBenchError(f"the runs {seen[target]} and {i} are both {name}: one record per cell")
        seen[target] = i
    added, present = [], []
    for name, record, target in zip(names, records, targets):
        if target.exists():
            if not _same_record(target, record):
                raise PagarBenchError(f"{target} already holds a different run of cell {name}; nothing was added "
                                      "(a published run is never replaced: remove it by hand if it is wrong)")
            present.append(name)
        else:
            added.append(name)
    for name, target, record, data in zip(names, targets, records, raw or [None] * len(records)):
        if name in added:
            if data is None:
                write_json_atomic(target, record, indent=1)
            else:
                with atomic_file(target) as tmp:
                    tmp.write_bytes(data)
    return added, present


class Submitted(NamedTuple):
    """What :func:`submit` did: the cells added, those already there, and for each of them
    (board, why): the board it is ranked on and, for ``custom``, why it is not a suite's
    (:func:`pagar_bench.protocol.record_placement`)."""

    added: list[str]
    present: list[str]
    boards: dict[str, tuple[str, str]]


def submit(path: str | os.PathLike, into: str | os.PathLike = "leaderboards") -> Submitted:
    """Validate the external results in ``path`` (one record or a list) and add them to
    ``into/runs/<suite>``. Raises :class:`~pagar_bench.records.InvalidRunError` naming the first
    problem; nothing is added unless everything is valid."""
    path = Path(path)
    data = load_json_limited(path, MAX_SUBMISSION_BYTES, MAX_RECORD_DEPTH + 1, what=str(path))
    items = data if isinstance(data, list) else [data]
    if not items:
        raise InvalidRunError(f"{path}: an empty list holds no runs")
    if len(items) > MAX_SUBMISSION_RUNS:
        raise InvalidRunError(f"{path}: {len(items):,} runs, more than the {MAX_SUBMISSION_RUNS} one submission may hold")
    records = [validate_run(r, what=f"{path}" + (f": run {i}" if isinstance(data, list) else ""))
               for i, r in enumerate(items)]
    for i, r in enumerate(records):
        encoded = json.dumps(r).encode()
        if len(encoded) > (1 << 20):
            raise InvalidRunError(f"{path}: run {i}: {len(encoded):,} bytes, more than the 1 MiB a record may have")
    with output_lock(into):
        file_by_suite(Path(into) / "runs")
        added, present = add_records(records, into)
    return Submitted(added, present, {record_cell_name(r): record_placement(r) for r in records})


def is_published(results: str | os.PathLike, out: str | os.PathLike) -> bool:
    """Whether ``out`` shows every valid record of ``results``: each is filed there as it
    is, and ``out/leaderboard.json`` was generated from as many records as ``out/runs``
    holds. False after a publish stopped between filing a record and regenerating the
    boards (the record is there, its boards are not) or before it filed one."""
    out = Path(out)
    index = _last_index(out)
    if index is None:
        return False
    found, _ = load_records_with_paths(runs_folder(results))
    target_runs = out / "runs"
    if any(not _same_record(published_path(target_runs, r), r) for r, _ in found):
        return False
    return index.get("runs") == len(load_records(target_runs)[0])


def _last_index(out: Path) -> dict[str, Any] | None:
    """``out/leaderboard.json`` as the last publish wrote it; None if missing or unreadable."""
    try:
        index = load_json_limited(out / "leaderboard.json", 64 << 20, 64)
    except PagarBenchError:
        return None
    return index if isinstance(index, dict) else None


# ---------------------------------------------------------------------------------- plots

def _label(text: str, limit: int = 40) -> str:
    """A string for matplotlib: literal (``$`` would start mathtext), not too long."""
    text = str(text)
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return text.replace("\\", "\\\\").replace("$", r"\$")


def _fit(fig: Any, text: str) -> str:
    """A 10 pt title wrapped to ``fig``'s width (a one-task figure is narrow)."""
    import textwrap

    per_line = max(int(fig.get_figwidth() * 12.5), 20)  # characters of 10 pt text an inch, about
    return "\n".join(textwrap.wrap(text, per_line, break_on_hyphens=False))


def _save(fig: Any, path: Path) -> None:
    import matplotlib.pyplot as plt

    with atomic_file(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90, metadata={"Software": None})
    plt.close(fig)


def _colors(board: dict[str, Any]) -> dict[str, str]:
    """One colour per algorithm of the board, ranked or not, the same in each of its plots."""
    algos = {e["algo"] for e in board["entries"]} | {u["algo"] for u in board.get("unranked", [])} | \
        {a for curves in board.get("task_curves", {}).values() for a in curves}
    return {a: f"C{i % 10}" for i, a in enumerate(sorted(algos))}


def plot_intervals(board: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    entries = board["entries"]
    panels = [("iqm", "IQM success"), ("mean", "mean success"), ("optimality_gap", "optimality gap"),
              ("acceptance", "acceptable runs")]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.0 * len(panels), 0.45 * len(entries) + 1.4), sharey=True,
                             squeeze=False)
    colors = _colors(board)
    ys = list(range(len(entries)))[::-1]
    for ax, (key, title) in zip(axes[0], panels):
        for y, e in zip(ys, entries):
            p, lo, hi = e[key]
            ax.plot([lo, hi], [y, y], color=colors[e["algo"]], linewidth=6, alpha=0.55, solid_capstyle="butt")
            ax.plot([p], [y], marker="|", color="black", markersize=14)
        ax.set_title(title, fontsize=10)
        ax.set_xlim(-0.02, 1.02)
        ax.grid(axis="x", alpha=0.3)
    axes[0][0].set_yticks(ys)
    axes[0][0].set_yticklabels([_label(e["algo"]) for e in entries])
    fig.suptitle(_fit(fig, _label(board["title"], 80) + ": 95% stratified-bootstrap CIs (acceptable runs: Wilson)"),
                 fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def plot_profiles(board: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    prof = board["profiles"]
    taus = prof["taus"]
    colors = _colors(board)
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    for algo, d in sorted(prof["algos"].items()):
        ax.plot(taus, d["profile"], color=colors[algo], label=_label(algo))
        ax.fill_between(taus, d["low"], d["high"], color=colors[algo], alpha=0.15, linewidth=0)
    ax.set_xlabel(r"final held-out success rate $\tau$")
    ax.set_ylabel(r"fraction of runs with score > $\tau$")
    ax.set_xlim(0, 1)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title(_fit(fig, _label(board["title"], 80) + ": performance profiles"), fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def _frames_axis() -> Any:
    """A tick formatter for frame counts: 250k, 1.5M."""
    import matplotlib.ticker

    return matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1e6:g}M" if x >= 1e6 else f"{x / 1e3:g}k")


def plot_sample_efficiency(board: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    curves = board["curves"]
    colors = _colors(board)
    one_budget = curves["frames"] is not None
    fig, axes = plt.subplots(1, 2 if one_budget else 1, figsize=(9.0 if one_budget else 5.2, 3.6), sharey=True,
                             squeeze=False)
    axes = axes[0]
    for algo, d in sorted(curves["algos"].items()):
        xs_all = curves["frames"] if one_budget else curves["fractions"]
        for ax, xs in zip(axes, (xs_all, d["protagonist_frames"])):
            ax.plot(xs, d["iqm"], color=colors[algo], label=_label(algo))
            ax.fill_between(xs, d["low"], d["high"], color=colors[algo], alpha=0.15, linewidth=0)
    if one_budget:
        fmt = _frames_axis()
        for ax in axes:
            ax.xaxis.set_major_formatter(fmt)
        axes[0].set_xlabel("env frames (every policy)")
        axes[1].set_xlabel("protagonist frames (mean over runs)")
    else:
        axes[0].set_xlabel("fraction of each task's budget of env frames, every policy (budgets differ)")
    axes[0].set_ylabel("IQM held-out success rate")
    axes[0].set_ylim(-0.02, 1.02)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(_fit(fig, _label(board["title"], 80) + ": sample efficiency (IQM, 95% CI)"), fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def plot_task_curves(board: dict[str, Any], path: Path) -> None:
    """One panel per task: held-out success against protagonist frames, as the paper plots
    it (Figure 2), every run of the task on the board (IQM over runs, 95% band)."""
    import matplotlib.pyplot as plt

    tasks = list(board["task_curves"])
    colors = _colors(board)
    fig, axes = plt.subplots(1, len(tasks), figsize=(0.4 + 4.3 * len(tasks), 3.6), sharey=True, squeeze=False)
    fmt = _frames_axis()
    for ax, task in zip(axes[0], tasks):
        for algo, d in sorted(board["task_curves"][task].items()):
            xs = d["protagonist_frames"]
            upto = f", to {d['up_to_frames']:,} frames in all" if "up_to_frames" in d else ""  # shortest budget
            ax.plot(xs, d["iqm"], color=colors[algo], label=_label(f"{algo} ({d['runs']}{upto})"))
            ax.fill_between(xs, d["low"], d["high"], color=colors[algo], alpha=0.15, linewidth=0)
        ax.set_title(_label(stats.short_task(task), 60))
        ax.xaxis.set_major_formatter(fmt)
        ax.set_xlabel("protagonist frames")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0][0].set_ylabel("IQM held-out success rate")
    axes[0][0].set_ylim(-0.02, 1.02)
    fig.suptitle(_fit(fig, _label(board["title"], 80) + ": each task against protagonist frames (runs in brackets)"),
                 fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def plot_improvement(board: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    algos = [e["algo"] for e in board["entries"]]
    table = {(d["x"], d["y"]): d["p"] for d in board["improvement"]}
    n = len(algos)
    grid = [[table[(x, y)][0] if x != y else float("nan") for y in algos] for x in algos]
    fig, ax = plt.subplots(figsize=(1.2 * n + 2.6, 0.8 * n + 1.6))
    image = ax.imshow(grid, vmin=0, vmax=1, cmap="RdBu")
    for i, x in enumerate(algos):
        for j, y in enumerate(algos):
            if x != y:
                p, lo, hi = table[(x, y)]
                ax.text(j, i, f"{p:.2f}\n[{lo:.2f}, {hi:.2f}]", ha="center", va="center", fontsize=7,
                        color="white" if abs(p - 0.5) > 0.3 else "black")
    ax.set_xticks(range(n))
    ax.set_xticklabels([_label(a, 20) for a in algos], rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(n))
    ax.set_yticklabels([_label(a, 20) for a in algos], fontsize=8)
    ax.set_xlabel("Y (baseline)")
    ax.set_ylabel("X (candidate)")
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="P(X > Y)")
    fig.suptitle(_fit(fig, _label(board["title"], 80) + ": probability of improvement, final held-out success"), fontsize=10)
    fig.tight_layout()
    _save(fig, path)


PLOTS = (("intervals", "Interval estimates", plot_intervals),
         ("profiles", "Performance profiles", plot_profiles),
         ("sample-efficiency", "Sample efficiency", plot_sample_efficiency),
         ("tasks", "Each task against protagonist frames", plot_task_curves),
         ("improvement", "Probability of improvement", plot_improvement))


def board_slug(board: dict[str, Any]) -> str:
    from pagar_bench.records import _slug

    return _slug(f"{board['suite']}-{board['demos']}demos" + ("" if board["quality"] == "optimal"
                                                               else f"-{board['quality']}"))


def board_plots(board: dict[str, Any]) -> list[tuple[str, str]]:
    """(file under the output folder, caption) of each plot this board gets."""
    out = []
    for kind, caption, _ in PLOTS:
        if kind == "improvement" and len(board["entries"]) < 2:
            continue
        if not board["entries"]:
            continue
        out.append((f"plots/{board_slug(board)}-{kind}.png", caption))
    return out


def draw_plots(board: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    drawers = {kind: fn for kind, _, fn in PLOTS}
    with plt.rc_context({"figure.dpi": 90, "font.size": 9, "axes.titlesize": 10, "svg.hashsalt": "pagar-bench",
                         "text.usetex": False}):
        for rel, _ in board_plots(board):
            kind = rel.removeprefix(f"plots/{board_slug(board)}-").removesuffix(".png")
            drawers[kind](board, out / rel)


# -------------------------------------------------------------------------------- Markdown

def _grid_suite(record: dict[str, Any]) -> str | None:
    """The suite whose default grid ``record`` is a cell of (task, algorithm, demonstration
    count and quality, seed), else None: what a suite's "N of the M runs" counts."""
    from pagar_bench.tasks.suites import SUITES

    suite, n_demos, quality = stats.board_key(record)
    s = SUITES.get(suite)
    inside = s is not None and record["task"] in s.tasks and record["algo"] in s.algos and n_demos in s.demos \
        and quality == "optimal" and record["seed"] in s.seeds
    return suite if inside else None


def _suites(boards: Sequence[dict[str, Any]]) -> list[str]:
    """The boards' suites, each once, in the boards' order."""
    return list(dict.fromkeys(b["suite"] for b in boards))


def suite_progress(suite: str, published: Iterable[dict[str, Any]]) -> str:
    """How much of a suite's default grid the published runs are ("" for custom runs), and
    per task how many of the planned seeds its cells (algorithm x demonstration count) have;
    of ``published``, only the records that are cells of that grid count (:func:`_grid_suite`)."""
    from pagar_bench.tasks.suites import SUITES

    if suite not in SUITES:
        return ""
    s = SUITES[suite]
    seeds: dict[tuple[str, str, int], set[int]] = {(t, a, d): set() for t in s.tasks for a in s.algos for d in s.demos}
    for record in (r for r in published if _grid_suite(r) == suite):
        seeds[(record["task"], record["algo"], stats.board_key(record)[1])].add(record["seed"])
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
                f"{len(s.seeds)} planned seeds ({stats.seed_list(same)}).")
    per_task = []
    for task in s.tasks:
        counts = sorted(len(seeds[(task, a, d)]) for a in s.algos for d in s.demos)
        many = f"{counts[0]}" if counts[0] == counts[-1] else f"{counts[0]} to {counts[-1]}"
        per_task.append(f"{stats.short_task(task)} {'none yet' if counts[-1] == 0 else many}")
    return (f"{grid}; partial: seeds per cell (algorithm x demonstrations) so far, of the {len(s.seeds)} planned: "
            f"{', '.join(per_task)}.")


def suite_about(suite: str) -> str:
    """What a suite is, in one sentence (its description; the custom board's own)."""
    from pagar_bench.tasks.suites import SUITES

    about = SUITES[suite].description if suite in SUITES else \
        "runs that follow no suite's protocol (custom grids, a changed --frames, evaluation or learner setting)"
    return about[:1].upper() + about[1:] + "."


def suite_markdown(suite: str, boards: Sequence[dict[str, Any]], progress: str = "") -> str:
    """A suite's page; ``progress``: its :func:`suite_progress` line."""
    parts = [f"# Leaderboard: {stats.md_escape(suite)}", "", stats.md_escape(suite_about(suite)), "",
             *([stats.md_escape(progress), ""] if progress else []),
             f"Generated from the run records in `runs/` by `{PUBLISH_COMMAND}`; do not edit by hand."]
    claims = stats.claims_markdown(boards)
    if claims:
        parts += ["", claims]
    for board in boards:
        parts += ["", stats.board_markdown(board, heading="##")]
        for rel, caption in board_plots(board):
            parts += ["", f"![{stats.md_escape(caption)}]({rel})"]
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


def index_markdown(boards: Sequence[dict[str, Any]], n_runs: int, progress: Mapping[str, str] | None = None,
                   provenance: str = "") -> str:
    """The leaderboards' index; ``progress``: suite -> its :func:`suite_progress` line;
    ``provenance``: :func:`provenance_text`."""
    parts = ["# Leaderboards", "",
             f"{n_runs} run records in [`runs/`](runs/), one JSON file per (task, algorithm, demonstrations, seed), "
             "filed by suite. "
             "Everything else here is generated from them by", "", "```bash", PUBLISH_COMMAND, "```", "",
             "and is reproducible byte for byte (seeded bootstraps). The web page is [`index.html`](index.html). "
             "Add a sweep's results with `pagar-bench publish RESULTS_DIR --out leaderboards`, external results "
             "with `pagar-bench submit RESULTS.json` (validated against [`schema/run.schema.json`]"
             "(schema/run.schema.json)).", "", *([stats.md_escape(provenance), ""] if provenance else [])]
    if not boards:
        parts += ["No results published yet."]
    for suite in _suites(boards):
        parts += [f"## [{stats.md_escape(suite)}]({suite}.md)", ""]
        if (progress or {}).get(suite):
            parts += [stats.md_escape(progress[suite]), ""]
        for board in (b for b in boards if b["suite"] == suite):
            parts += stats.ranking_summary(
                board, f"**{stats.md_escape(board['title'])}**: {', '.join(stats.short_task(t) for t in board['tasks'])}")
        claims = stats.claims_markdown([b for b in boards if b["suite"] == suite], heading="###")
        if claims:
            parts += [claims, ""]
    return "\n".join(parts).rstrip("\n") + "\n"


# ------------------------------------------------------------------------------------ HTML

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5rem auto; max-width: 82rem; padding: 0 1rem; color: #1d1d1f; }
table { border-collapse: collapse; margin: 0.6rem 0 1.2rem; font-size: 0.9rem; }
th, td { border: 1px solid #ccc; padding: 0.25rem 0.5rem; text-align: left; vertical-align: top; }
th { background: #f2f2f4; }
th button { all: unset; cursor: pointer; font-weight: 600; }
th[aria-sort="ascending"] button::after { content: " \\25B2"; }
th[aria-sort="descending"] button::after { content: " \\25BC"; }
td.algo { font-family: ui-monospace, monospace; white-space: pre-wrap; }
figure { display: inline-block; margin: 0.5rem 1rem 0.5rem 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.85rem; color: #555; }
code { background: #f2f2f4; padding: 0 0.2rem; }
""".strip()

_SCRIPT = """
(function () {
  "use strict";
  function key(cell, numeric) {
    var v = cell.getAttribute("data-value");
    if (v === null) { v = cell.textContent; }
    if (!numeric) { return v.toLowerCase(); }
    var x = parseFloat(v);
    return isNaN(x) ? -Infinity : x;
  }
  var tables = document.querySelectorAll("table.sortable");
  Array.prototype.forEach.call(tables, function (table) {
    var headers = table.tHead.rows[0].cells;
    Array.prototype.forEach.call(headers, function (th, col) {
      th.querySelector("button").addEventListener("click", function () {
        var numeric = th.getAttribute("data-type") === "number";
        var ascending = th.getAttribute("aria-sort") !== "ascending";
        Array.prototype.forEach.call(headers, function (h) { h.removeAttribute("aria-sort"); });
        th.setAttribute("aria-sort", ascending ? "ascending" : "descending");
        var body = table.tBodies[0];
        var rows = Array.prototype.slice.call(body.rows);
        rows.sort(function (a, b) {
          var x = key(a.cells[col], numeric), y = key(b.cells[col], numeric);
          var c = x < y ? -1 : (x > y ? 1 : 0);
          return ascending ? c : -c;
        });
        rows.forEach(function (row) { body.appendChild(row); });
      });
    });
  });
})();
""".strip()


def _csp_hash(text: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _html_table(header: Sequence[str], rows: Sequence[Sequence[str]], *, numeric: Iterable[int] = (),
                values: Sequence[Sequence[Any]] | None = None, sortable: bool = True, table_id: str = "",
                algo_columns: Iterable[int] = ()) -> str:
    numeric, algo_columns = set(numeric), set(algo_columns)
    attrs = f' id="{_e(table_id)}"' if table_id else ""
    cls = ' class="sortable"' if sortable else ""
    number = ' data-type="number"'
    head = "".join(
        f'<th scope="col"{number if i in numeric else ""}>'
        + (f'<button type="button">{_e(h)}</button>' if sortable else _e(h)) + "</th>"
        for i, h in enumerate(header))
    body = []
    for r, row in enumerate(rows):
        cells = []
        for i, c in enumerate(row):
            value = "" if values is None or values[r][i] is None else f' data-value="{_e(values[r][i])}"'
            css = ' class="algo"' if i in algo_columns else ""
            cells.append(f"<td{css}{value}>{_e(c)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table{attrs}{cls}><thead><tr>{head}</tr></thead><tbody>\n" + "\n".join(body) + "\n</tbody></table>"


def _board_html(board: dict[str, Any]) -> str:
    slug = board_slug(board)
    entries = board["entries"]
    values = [[e["rank"], e["algo"], e["acceptance"][0], e["iqm"][0], e["mean"][0], e["optimality_gap"][0],
               None if e["normalised_iqm"] is None else e["normalised_iqm"][0], e["frames"][1],
               e["protagonist_frames"][1], e["runs_per_task"]] for e in entries]
    values = [[("" if v is None else v) for v in row] for row in values]
    parts = [f'<section id="{_e(slug)}">', f"<h2>{_e(board['title'])}</h2>", f"<p>{_e(suite_about(board['suite']))}</p>",
             f"<p>Tasks: {_e(', '.join(stats.short_task(t) for t in board['tasks']))}. Ranked by IQM of the final "
             f"held-out success rate over runs and tasks ({_e(stats.RANK_TIES)}), 95% stratified-bootstrap "
             f"intervals "
             f"({_e(stats.resamples_text(board))}); acceptable runs with a Wilson interval.</p>",
             _html_table(stats.LEADERBOARD_COLUMNS, stats.leaderboard_rows(board), numeric=(0, 2, 3, 4, 5, 6, 7, 8, 9),
                         values=values, table_id=f"leaderboard-{slug}", algo_columns=(1,))]
    if board["unranked"]:
        parts.append("<p>Not ranked: " + "; ".join(f'<span class="algo">{_e(u["algo"])}</span> ({_e(u["reason"])})'
                                                   for u in board["unranked"]) + ".</p>")
    waiting = stats.partial_tasks_text(board)
    if waiting:
        parts.append(f"<p>{_e(waiting)}</p>")
    per_values = [[r["task"], r["algo"], r["runs"], r["budget"], r.get("protagonist_frames", [""])[0],
                   r["success"][0], r["acceptable"], "" if r["normalised_return"] is None else r["normalised_return"]]
                  for r in board["per_task"]]
    parts += [f"<h3>{_e(stats.PER_TASK_TITLE)}</h3>",
              _html_table(stats.PER_TASK_COLUMNS, stats.per_task_rows(board), numeric=(2, 3, 4, 5, 6, 7),
                          values=per_values, table_id=f"tasks-{slug}", algo_columns=(1,))]
    if len(entries) > 1:
        header, rows = stats.improvement_rows(board)
        parts += ["<h3>Probability of improvement, P(row &gt; column) [95% CI]</h3>",
                  _html_table(header, rows, sortable=False, table_id=f"improvement-{slug}", algo_columns=(0,))]
    claim_rows = stats.claim_rows([board])
    if claim_rows:
        parts += ["<h3>What the paper claims, and what our runs say</h3>",
                  *[f"<blockquote>{_e(stats.claim_quote(c))}</blockquote>" for c in board["claims"][:1]],
                  *[f"<p>{_e(caveat)}</p>" for caveat in stats.claim_caveats(board["claims"])],
                  *([f"<p><strong>{_e(short)}</strong></p>"] if (short := stats.claims_in_short([board])) else []),
                  f"<p>{_e(stats.CLAIMS_EXPLAINED)}</p>",
                  *([f"<p>{_e(note)}</p>"] if (note := stats.claims_demo_note(board["claims"])) else []),
                  _html_table(stats.CLAIM_COLUMNS, claim_rows, sortable=False, table_id=f"claims-{slug}")]
    contrast = stats.contrast_table([board])
    if contrast:
        explained, header, rows = contrast
        parts += [f"<p>{_e(explained)}</p>",
                  _html_table(header, rows, sortable=False, table_id=f"contrast-{slug}")]
    figures = [f'<figure><img src="{_e(rel)}" alt="{_e(caption)}: {_e(board["title"])}">'
               f"<figcaption>{_e(caption)}</figcaption></figure>" for rel, caption in board_plots(board)]
    parts += ['<div class="plots">', *figures, "</div>", "</section>"]
    return "\n".join(parts)


def index_html(boards: Sequence[dict[str, Any]], n_runs: int, progress: Mapping[str, str] | None = None,
               provenance: str = "") -> str:
    csp = (f"default-src 'none'; img-src 'self'; style-src {_csp_hash(_STYLE)}; script-src {_csp_hash(_SCRIPT)}; "
           "base-uri 'none'; form-action 'none'")
    nav = "".join(f'<li><a href="#{_e(board_slug(b))}">{_e(b["title"])}</a></li>' for b in boards)
    progress_items = "".join(f"<li>{_e(suite)}: {_e(line)}</li>" for suite, line in (progress or {}).items() if line)
    body = "\n".join(_board_html(b) for b in boards) if boards else "<p>No results published yet.</p>"
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{_e(csp)}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>pagar-bench leaderboards</title>
<style>{_STYLE}</style>
</head>
<body>
<header>
<h1>pagar-bench leaderboards</h1>
<p>{n_runs} run records in <a href="runs/">runs/</a> (filed by suite); this page, the Markdown tables and the plots are regenerated
from them by <code>{_e(PUBLISH_COMMAND)}</code>. Submissions are validated against
<a href="schema/run.schema.json">schema/run.schema.json</a>. Click a column heading to sort.</p>
{f"<p>{_e(provenance)}</p>" if provenance else ""}
<nav><ul>{nav}</ul></nav>
<ul class="progress">{progress_items}</ul>
</header>
<main>
{body}
</main>
<script>{_SCRIPT}</script>
</body>
</html>
"""


# --------------------------------------------------------------------------------- publish

def _write_text(path: Path, text: str) -> None:
    with atomic_file(path) as tmp:
        tmp.write_bytes(text.encode("utf-8"))


def publish(results: str | os.PathLike, out: str | os.PathLike = "leaderboards", *, reps: int | None = None,
            seed: int = 0, warn: Any = None) -> dict[str, Any]:
    """Copy the valid records of ``results`` into ``out/runs/<suite>`` and regenerate ``out`` from
    ``out/runs`` (see the module doc). Returns the ``leaderboard.json`` data."""
    stats.check_reps(reps)  # before anything is copied
    source = runs_folder(results)
    with output_lock(out, warn):
        return _publish(source, Path(out), reps=reps, seed=seed, warn=warn or (lambda message: None))


def output_lock(out: str | os.PathLike, warn: Any = None) -> Any:
    """The lock :func:`publish` and :func:`submit` hold on ``out`` (see the module doc);
    ``warn`` hears once that it waits for another holder."""
    return directory_lock(out, None if warn is None else lambda: warn(
        f"waiting for another publish or submit into {out} to finish"))


def clean_published(out: Path) -> None:
    """Remove what a publish killed mid-write (SIGTERM, ``kill -9``) left in ``out``: the
    hidden temporary files of :func:`~pagar_bench.files.atomic_file`, in the folders publish
    owns (``plots/``, ``schema/``, ``runs/<suite>/``) and, in ``out`` itself, beside the
    files it writes there only (the folder may hold hidden files of its owner's)."""
    from pagar_bench.tasks.suites import SUITES

    for folder in (out / "plots", out / "schema", out / "runs", *_suite_folders(out / "runs")):
        clean_interrupted_writes(folder)
    clean_interrupted_writes(out, {"README.md", "index.html", "leaderboard.json", "custom.md",
                                   *(f"{name}.md" for name in SUITES)})


def _publish(source: Path, out: Path, *, reps: int | None, seed: int, warn: Any) -> dict[str, Any]:
    clean_published(out)
    target_runs = out / "runs"
    file_by_suite(target_runs, warn)
    found, problems = load_records_with_paths(source)
    records = [r for r, _ in found]
    for problem in problems:
        warn(f"skipped {problem}")
    if source.resolve() != target_runs.resolve():
        add_records(records, out, raw=[path.read_bytes() for _, path in found])
        records, problems = load_records(target_runs)
        for problem in problems:
            warn(f"skipped {problem}")
    boards = stats.analyse(records, reps=reps, seed=seed)
    generated: list[str] = []

    def emit(rel: str, text: str) -> None:
        _write_text(out / rel, text)
        generated.append(rel)

    for board in boards:
        draw_plots(board, out)
        generated += [rel for rel, _ in board_plots(board)]
    progress = {suite: line for suite in _suites(boards) if (line := suite_progress(suite, records))}
    for suite in _suites(boards):
        emit(f"{suite}.md", suite_markdown(suite, [b for b in boards if b["suite"] == suite], progress.get(suite, "")))
    provenance = provenance_text(records)
    emit("README.md", index_markdown(boards, len(records), progress, provenance))
    emit("index.html", index_html(boards, len(records), progress, provenance))
    schema_rel = "schema/run.schema.json"
    (out / "schema").mkdir(parents=True, exist_ok=True)
    with atomic_file(out / schema_rel) as tmp:
        shutil.copyfile(SCHEMA_FILE, tmp)
    generated.append(schema_rel)
    data = {"schema": "pagar-bench-leaderboard/1", "command": PUBLISH_COMMAND, "runs": len(records),
            "files": sorted(generated + ["leaderboard.json"]), "progress": progress, "boards": boards}
    stale = [f for f in (_last_index(out) or {}).get("files", []) if f not in data["files"]]
    write_json_atomic(out / "leaderboard.json", data, indent=1)
    for rel in stale:
        path = (out / rel).resolve()
        if out.resolve() in path.parents and path.is_file() and not rel.startswith("runs/"):
            path.unlink()
    return data
