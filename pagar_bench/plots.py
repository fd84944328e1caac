"""The boards' PNG plots: interval estimates, performance profiles, sample efficiency, each
task against protagonist frames, probability of improvement.

matplotlib is imported when a plot is drawn (Agg, fixed sizes, no ``Software`` metadata
chunk, every label literal: no mathtext). See docs/publishing.md.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

from pagar_bench.files import atomic_file
from pagar_bench.leaderboard import short_task
from pagar_bench.records import slug


def _label(text: str, limit: int = 40) -> str:
    """A string for matplotlib: literal (``$`` would start mathtext), not too long."""
    text = str(text)
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return text.replace("\\", "\\\\").replace("$", r"\$")


def _fit(fig: Any, text: str) -> str:
    """A 10 pt title wrapped to ``fig``'s width (a one-task figure is narrow)."""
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
    """Each ranked algorithm's IQM, mean, optimality gap and acceptable share with their 95% intervals."""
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
    """Performance profiles: the fraction of runs above each final success rate, with 95% bands."""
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
    """IQM success against env frames (or budget fractions) and protagonist frames, with 95% bands."""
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


def _task_panel(ax: Any, task: str, xlabel: str, fmt: Any) -> None:
    """A one-task panel's title, frame axis, grid and legend (the task curves, the paper's plot)."""
    ax.set_title(_label(short_task(task), 60))
    ax.xaxis.set_major_formatter(fmt)
    ax.set_xlabel(xlabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")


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
        _task_panel(ax, task, "protagonist frames", fmt)
    axes[0][0].set_ylabel("IQM held-out success rate")
    axes[0][0].set_ylim(-0.02, 1.02)
    fig.suptitle(_fit(fig, _label(board["title"], 80) + ": each task against protagonist frames (runs in brackets)"),
                 fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def plot_improvement(board: dict[str, Any], path: Path) -> None:
    """The matrix of P(row > column) on final held-out success, with 95% intervals."""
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


def plot_paper(board: dict[str, Any], path: Path) -> None:
    """The paper's own plot (the authors' ``minigrid/plots/draw.py``): one panel per task, one run
    of each algorithm, its training episodes' return at each update against the policy's own
    frames (PAGAR: the protagonist's), a rolling mean over 30 updates with the rolling standard
    deviation as the band, cut at the paper's update count."""
    import matplotlib.pyplot as plt

    curves = board["paper_curves"]
    tasks = list(curves)
    colors = _colors(board)
    fig, axes = plt.subplots(1, len(tasks), figsize=(0.4 + 4.3 * len(tasks), 3.6), squeeze=False)
    fmt = _frames_axis()
    for ax, task in zip(axes[0], tasks):
        for algo, d in sorted(curves[task].items()):
            xs, mean = d["frames"], d["mean"]
            low = [m - s if s is not None else float("nan") for m, s in zip(mean, d["std"])]
            high = [m + s if s is not None else float("nan") for m, s in zip(mean, d["std"])]
            color = colors.get(algo, "C0")
            ax.plot(xs, mean, color=color, label=_label(f"{algo} (seed {d['seed']})"))
            ax.fill_between(xs, low, high, color=color, alpha=0.2, linewidth=0)
        _task_panel(ax, task, "frames (the policy's own; PAGAR: the protagonist's)", fmt)
    axes[0][0].set_ylabel("average return per episode (training)")
    fig.suptitle(_fit(fig, _label(board["title"], 80) + ": the paper's plot (one run each; rolling mean and std "
                                                         "over 30 updates)"), fontsize=10)
    fig.tight_layout()
    _save(fig, path)


PLOTS = (("intervals", "Interval estimates", plot_intervals),
         ("profiles", "Performance profiles", plot_profiles),
         ("sample-efficiency", "Sample efficiency", plot_sample_efficiency),
         ("tasks", "Each task against protagonist frames", plot_task_curves),
         ("improvement", "Probability of improvement", plot_improvement),
         ("paper", "The paper's plot: one run's training return per update (rolling 30), against its policy's frames",
          plot_paper))


def board_slug(board: dict[str, Any]) -> str:
    """A board's name in file names and page anchors: ``minigrid-10demos``."""
    return slug(f"{board['suite']}-{board['demos']}demos" + ("" if board["quality"] == "optimal"
                                                               else f"-{board['quality']}"))


def board_plots(board: dict[str, Any]) -> list[tuple[str, str]]:
    """(file under the output folder, caption) of each plot this board gets."""
    out = []
    for kind, caption, _ in PLOTS:
        if kind == "improvement" and len(board["entries"]) < 2:
            continue
        if kind == "paper":  # a board of runs with training curves and a cut (suites.Suite.paper_plot)
            if board.get("paper_curves"):
                out.append((f"plots/{board_slug(board)}-{kind}.png", caption))
            continue
        if not board["entries"]:
            continue
        out.append((f"plots/{board_slug(board)}-{kind}.png", caption))
    return out


def draw_plots(board: dict[str, Any], out: Path) -> None:
    """Draw each of :func:`board_plots` into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    drawers = {kind: fn for kind, _, fn in PLOTS}
    with plt.rc_context({"figure.dpi": 90, "font.size": 9, "axes.titlesize": 10, "svg.hashsalt": "pagar-bench",
                         "text.usetex": False}):
        for rel, _ in board_plots(board):
            kind = rel.removeprefix(f"plots/{board_slug(board)}-").removesuffix(".png")
            drawers[kind](board, out / rel)
