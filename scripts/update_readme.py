"""Regenerate the tables of README.md and docs/*.md from the recorded benchmark results.

Every figure in the README and the docs comes from a JSON file written by a command of this
repository: ``benchmarks/results/*.json`` by the scripts in ``benchmarks/``, and
``leaderboards/leaderboard.json`` by ``pagar-bench publish``. This fills the blocks between
``<!-- table:NAME -->`` and ``<!-- /table:NAME -->`` markers; :data:`PAGES` says which page
holds each block (``TABLES`` says how each is made). Every page it scans (the README and
every ``docs/*.md``) is checked for blocks it does not own: a block on the wrong page, or of
a table no function makes, is reported instead of being left stale.

Run it after the commands that write those files, listed in docs/benchmarking.md under
"Regenerating every number" (each table also names the command that produced it):

    python scripts/update_readme.py            # rewrite the pages whose blocks changed
    python scripts/update_readme.py --check    # change nothing; exit 1 if a page is stale or a block misplaced
"""

from __future__ import annotations

import argparse
import json
import posixpath
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
LEADERBOARD = ROOT / "leaderboards" / "leaderboard.json"

#: the page (relative to the repository root) that holds each generated block
PAGES = {
    "headline": "README.md",
    "experts": "docs/tasks.md",
    "experts_trained": "docs/tasks.md",
    "sanity_bar": "docs/results.md",
    "sanity_doorkey6": "docs/results.md",
    "ablation_pagar": "docs/results.md",
    "ablation_pagar_vail": "docs/results.md",
    "sanity_hopper": "docs/results.md",
    "transfer": "docs/results.md",
    "view": "docs/performance.md",
    "throughput": "docs/performance.md",
    "throughput_sac": "docs/algorithms/sac.md",
    "leaderboard": "docs/benchmarking.md",
    "iq_learn_diagnosis": "docs/algorithms/iq_learn.md",
    "transfer_remedies": "docs/results.md",
    "fair_tuning": "docs/algorithms/pagar.md",
}
MARKER = re.compile(r"^<!-- table:([\w-]+) -->$", re.M)  # a block opens on a line of its own


def scanned_pages(root: Path = ROOT) -> list[str]:
    """The pages that may hold blocks: the README, every ``docs/*.md`` and each page of :data:`PAGES`."""
    found = ["README.md"] + [p.relative_to(root).as_posix() for p in sorted((root / "docs").glob("*.md"))]
    return list(dict.fromkeys(found + list(PAGES.values())))


def link(page: str, path: str) -> str:
    """``path`` (relative to the repository root) as a Markdown link target from ``page``."""
    return posixpath.relpath(path, posixpath.dirname(page) or ".")


def _load(name: str) -> dict | None:
    path = RESULTS / name
    return json.loads(path.read_text()) if path.is_file() else None


def table_experts() -> str:
    rows = ["| task | expert | action noise | episodes | success | mean return | mean length |",
            "|---|---|---|---|---|---|---|"]
    mg = _load("experts_minigrid.json")
    if mg:
        for r in mg["results"]:
            rows.append(f"| {r['task']} | {mg['expert']} | none | {r['episodes']} | {r['success_rate']:.3f} | "
                        f"{r['mean_return']:.3f} | {r['mean_length']:.1f} |")
    ct = _load("experts_continuous.json")
    if ct:
        for r in ct["results"]:
            noise = r["noise_std_fraction_of_range"]
            rows.append(f"| {r['task']} | {r['expert']} | {'none' if noise == 0 else f'gaussian {noise:g} x range'} | "
                        f"{r['episodes']} | {r['success_rate']:.3f} | {r['mean_return']:.2f} | {r['mean_length']:.1f} |")
    src = []
    if mg:
        src.append("`python benchmarks/experts_minigrid.py`")
    if ct:
        src.append("`python benchmarks/experts_continuous.py`")
    return "\n".join(rows) + f"\n\nHeld-out evaluation seeds from 1e9. Produced by {' and '.join(src)}."


def table_experts_trained() -> str:
    """The trained experts of the locomotion tasks (and AntMaze's, which steers the Ant's):
    the success predicate, the field's reference return, what our expert reached."""
    from pagar_bench.tasks import spec
    from pagar_bench.tasks.continuous import LOCOMOTION_REFERENCES

    ct = _load("experts_continuous.json") or {"results": [], "skipped": []}
    measured = {r["task"]: r for r in ct["results"] if r["noise_std_fraction_of_range"] == 0}
    skipped = {r["task"]: r for r in ct.get("skipped", [])}
    rows = ["| task | success predicate | field's expert return | our expert | training frames | "
            "held-out success | held-out mean return (± std) |", "|---|---|---|---|---|---|---|"]
    names = list(LOCOMOTION_REFERENCES) + ["AntMaze-UMaze"]
    for name in names:
        task_id = f"PAGAR/{name}-v0"
        task = spec(task_id)
        reference = f"{LOCOMOTION_REFERENCES[name][1]:g}" if name in LOCOMOTION_REFERENCES else "n/a"
        r = measured.get(task_id)
        if r is not None:
            frames = r.get("training", {}).get("frames")
            rows.append(f"| {task_id} | {task.success_doc} | {reference} | {r['expert']} | "
                        f"{'scripted' if frames is None else f'{frames:,}'} | {r['success_rate']:.2f} | "
                        f"{r['mean_return']:.1f} ± {r.get('return_std', 0.0):.1f} |")
        else:
            status = "not trained yet" if task.expert else "none yet"
            if task_id not in skipped:
                status = "not measured"
            rows.append(f"| {task_id} | {task.success_doc} | {reference} | {status} | | | |")
    counts = sorted({measured[f"PAGAR/{n}-v0"]["episodes"] for n in names if f"PAGAR/{n}-v0" in measured})
    seeds = f"{', '.join(map(str, counts))} held-out evaluation seeds per expert" if counts else "Held-out evaluation seeds"
    return ("\n".join(rows) + f"\n\n{seeds}, deterministic actions. Experts are trained by "
            "`python scripts/train_locomotion.py train --task ID --out runs/experts/NAME` (TQC; SAC "
            "for Ant; ARS with a linear policy for Swimmer; rl-baselines3-zoo's hyperparameters, 1M steps, 2M for "
            "ARS; the expert's name says which) and shipped with "
            "`... export runs/experts/NAME --install` (its latest checkpoint; `--step N`: the actor checkpoint N left, "
            "picked with `... snapshots runs/experts/NAME` on training-range seeds, the frames column says which); "
            "a task marked *not trained yet* raises a clear error "
            "from `make_expert` naming that command. Produced by `python benchmarks/experts_continuous.py`.")


def table_view() -> str:
    v = _load("view_equivalence.json")
    if not v:
        return "_not measured yet: run `python benchmarks/view_equivalence.py`_"
    rows = ["| task | stock steps/s | PAGAR steps/s | ratio | steps compared | mismatches |", "|---|---|---|---|---|---|"]
    for name, s in v["speed"].items():
        eq = v["equivalence"].get(name, {})
        rows.append(f"| {name} | {s['stock_steps_per_s']:,} | {s['fast_steps_per_s']:,} | {s['ratio']:.1f}x | "
                    f"{eq.get('steps', 0):,} | {eq.get('mismatches', 0)} |")
    return ("\n".join(rows) + f"\n\n{v['steps_compared']:,} steps compared image-for-image with minigrid, "
            f"{v['mismatches']} mismatches. Raw random-action steps/s on {v['machine']['cpus']} cores "
            f"(load {v['machine']['load_avg_1min']:.1f}); produced by `python benchmarks/view_equivalence.py`.")


def _sanity(page: str, preset: str, command: str, also: str = "") -> str:
    data = _load(f"sanity_{preset}.json")
    if not data:
        return f"_no recorded runs yet: `{command}`_"
    plot = f"\n\n![held-out success against frames]({link(page, f'benchmarks/results/sanity_{preset}.png')})" \
        if (RESULTS / f"sanity_{preset}.png").is_file() else ""
    return (data["table_markdown"] + f"\n\nSuccess = held-out success rate ({data.get('eval_episodes', 30)} episodes per checkpoint, "
            f"{data.get('final_eval_episodes', 100)} at the end, "
            f"actions sampled from the policy on MiniGrid, the policy's mean action on the MuJoCo tasks), mean over seeds; final return: mean held-out return at the end, normalised: random 0, expert 1 (`tasks/reference_returns.json`). Produced by `{command}`{also}; one JSON record per run "
            f"in `benchmarks/results/sanity/runs/`." + plot)


def _leaderboard() -> dict | None:
    return json.loads(LEADERBOARD.read_text()) if LEADERBOARD.is_file() else None


_NOTHING_PUBLISHED = ("_Nothing published yet: `bash scripts/leaderboard_smoke.sh` runs the first small sweep and "
                      "publishes it into `leaderboards/`._")


def table_leaderboard(page: str) -> str:
    """The ranking of every published board, and the minigrid suite's claims in full (from
    leaderboards/leaderboard.json)."""
    data = _leaderboard()
    if not data:
        return _NOTHING_PUBLISHED
    from pagar_bench import leaderboard, plots, report

    parts = [f"**{report.md_escape(suite)}**: {report.md_escape(line)}\n" for suite, line in data.get("progress", {}).items()]
    for board in data["boards"]:
        tasks = ", ".join(leaderboard.short_task(t) for t in board["tasks"])
        parts += report.ranking_summary(board, f"**{report.md_escape(board['title'])}** ({report.md_escape(tasks)}; "
                                              f"[full leaderboard]({link(page, 'leaderboards/' + board['suite'] + '.md')})):")
    for board in data["boards"]:  # the paper's Figure 2 view of our runs
        plot = f"leaderboards/plots/{plots.board_slug(board)}-tasks.png"
        if board["suite"] == "minigrid" and board["quality"] == "optimal" and (ROOT / plot).is_file():
            parts += [f"![{report.md_escape(board['title'])}: held-out success against protagonist frames, each task]"
                      f"({link(page, plot)})", ""]
    claims = report.claims_markdown([b for b in data["boards"] if b["suite"] == "minigrid"], heading="####")
    if claims:
        parts += [claims, ""]
    return "\n".join(parts) + (f"\nFrom {data['runs']} run records in `leaderboards/runs/`, by `{data['command']}`; "
                               "the web page is `leaderboards/index.html`.")


#: the columns of the headline's rankings (of ``report.LEADERBOARD_COLUMNS``)
HEADLINE_COLUMNS = ("rank", "algorithm", "acceptable runs", "IQM success [95% CI]", "seeds")


def table_headline(page: str) -> str:
    """The README's front-page board: the ``minigrid`` suite (the paper's MiniGrid grid) as far
    as it is published, its rankings in brief, the paper's claim, its caveat and what our runs
    say of it in short; the other suites by their progress line only."""
    data = _leaderboard()
    if not data:
        return _NOTHING_PUBLISHED
    from pagar_bench import leaderboard, report

    boards = [b for b in data["boards"] if b["suite"] == "minigrid" and b["quality"] == "optimal"]
    if not boards:
        return (f"_No board of the `minigrid` suite published yet: see [the leaderboards]"
                f"({link(page, 'leaderboards/README.md')})._")
    progress = data.get("progress", {})
    parts = []
    if "minigrid" in progress:
        parts += [f"**minigrid** (the paper's MiniGrid grid): {report.md_escape(progress['minigrid'])}", ""]
    keep = [report.LEADERBOARD_COLUMNS.index(c) for c in HEADLINE_COLUMNS]
    for board in boards:
        tasks = ", ".join(leaderboard.short_task(t) for t in board["tasks"])
        rows = [[row[i] for i in keep] for row in report.leaderboard_rows(board)]
        parts += [f"**{report.md_escape(board['title'])}** ({report.md_escape(tasks)}), ranked by IQM of the final "
                  "held-out success rate:", "", report.markdown_table(HEADLINE_COLUMNS, rows), ""]
        if board["unranked"]:
            parts += ["Not ranked: " + "; ".join(f"{report.md_escape(u['algo'])} ({report.md_escape(u['reason'])})"
                                                 for u in board["unranked"]) + ".", ""]
        waiting = report.partial_tasks_text(board)
        if waiting:
            parts += [report.md_escape(waiting), ""]
    claims = [c for b in boards for c in b.get("claims", [])]
    parts += ["> " + report.md_escape(q) for q in dict.fromkeys(report.claim_quote(c) for c in claims)]
    if claims:
        parts.append("")
    parts += [line for caveat in report.claim_caveats(claims) for line in (report.md_escape(caveat), "")]
    short = report.claims_in_short(boards)
    if short:
        parts += [report.md_escape(short), ""]
    others = [f"`{report.md_escape(b['suite'])}`" for b in data["boards"] if b["suite"] != "minigrid"]
    others = ", ".join(dict.fromkeys(others))
    return "\n".join(parts) + (
        f"From {data['runs']} run records in `leaderboards/runs/`, by `{data['command']}`. Every board in full "
        f"(intervals, per-task tables, probability of improvement, plots, every claim reading"
        + (f"; the other suites, {others}" if others else "") + "): "
        f"[leaderboards/README.md]({link(page, 'leaderboards/README.md')}), and the web page "
        f"[leaderboards/index.html]({link(page, 'leaderboards/index.html')}).")


def table_throughput() -> str:
    t = _load("throughput.json")
    if not t:
        return "_not measured yet: run `python benchmarks/throughput.py`_"
    rows = ["| measurement | per second | / stock raw step rate | peak memory (MB) |", "|---|---|---|---|"]
    runs = ["| whole run | frames/s all in | frames/s without evaluation | held-out evaluation: share of the wall time "
            "| episodes played | final success |", "|---|---|---|---|---|---|"]
    for name, r in t["rows"].items():
        rate = r.get("steps_per_s", r.get("frames_per_s"))
        if name.startswith("run: "):
            runs.append(f"| {name[5:]} | {rate:,.0f} | {r['frames_per_s_without_eval']:,.0f} | {r['eval_share']:.1%} "
                        f"({r['eval_s']:.1f} of {r['wall_s']:.0f} s) | {r['eval_episodes_played']} | "
                        f"{r['final_success']:.2f} |")
            continue
        rows.append(f"| {name} | {rate:,.0f} | {r['ratio_to_stock_raw']:.2f}x | {r['peak_mb']:.0f} |")
    m = t["machine"]
    text = ("\n".join(rows) + f"\n\nOne run, each measurement in a fresh single-threaded process, on {m['cpus']} cores "
            f"(load {m['load_avg_1min']:.1f} at the end); `raw` rows are env steps/s with random actions, `train` rows "
            f"are training frames/s with every env interaction counted ({t['config']['frames']:,} frames after a "
            "warm-up). MiniGrid rows are relative to stock MiniGrid-DoorKey-6x6, InvertedPendulum rows to stock "
            "InvertedPendulum-v5. Produced by `python benchmarks/throughput.py`.")
    if len(runs) > 2:
        text += ("\n\n" + "\n".join(runs) + "\n\nWhole runs as a sweep makes them (`training.train` into a folder, "
                 "checkpoints included) at the suite's budget and evaluation schedule (`hopper`: 10 checkpoints of 10 "
                 "episodes; `minigrid`: 10 of 30), with 100 final episodes; the time in held-out evaluation is measured "
                 "around each call. Same run of `python benchmarks/throughput.py`.")
    return text


def _sac_label(kind: str) -> str:
    """A ``--sac-kinds`` name as the table says it."""
    if kind == "sb3":
        return "SB3's SAC"
    parts = kind.split(":")
    settings = ([f"`precision={parts[1]}`"] if len(parts) > 1 else []) + (["`compile=true`"] if "compile" in parts[2:]
                                                                          else [])
    return "ours, " + ", ".join(settings) if settings else "ours (defaults)"


def table_throughput_sac() -> str:
    t = _load("throughput_sac.json")
    if not t:
        return "_not measured yet: run `python benchmarks/throughput.py --sac`_"
    rows = ["| implementation | frames/s | / SB3's SAC | frames per CPU second | / SB3's SAC | peak memory (MB) |",
            "|---|---|---|---|---|---|"]
    for kind in t["config"]["kinds"]:  # in the order measured (the file's keys are sorted)
        r = t["rows"][kind]
        rows.append(f"| {_sac_label(kind)} | {r['frames_per_s']:,.1f} | {r['ratio_to_sb3']:.2f}x | "
                    f"{r['frames_per_cpu_s']:,.1f} | {r['cpu_ratio_to_sb3']:.2f}x | {r['peak_mb']:.0f} |")
    c, m = t["config"], t["machine"]
    load = next(iter(t["rows"].values()))["load_avg_1min"]
    return ("\n".join(rows) + f"\n\nOne run on {c['task']}, {m['cpus']} cores (1-minute load {load[0]:.1f} at the start, "
            f"{load[1]:.1f} at the end): each implementation in its own process with one torch thread, at the same "
            f"settings (SB3's SAC defaults, one env, `learning_starts` {c['learning_starts']:,}), {c['frames']:,} "
            f"training frames each after the random-action phase and 200 warm-up updates, measured in {c['rounds']} "
            "alternating turns so that all see the same load. Produced by `python benchmarks/throughput.py --sac` "
            f"at commit {t['git_commit'][:7]}.")


def table_transfer() -> str:
    """One table per task measured: DoorKey-5x5's (``transfer.json``) first, then ``transfer_<task>.json``."""
    tables = [t for t in [_load("transfer.json")] + [_load(p.name) for p in sorted(RESULTS.glob("transfer_*.json"))]
              if t and t["rows"]]
    if not tables:
        return "_not measured yet: run `python benchmarks/transfer.py`_"
    out = []
    for t in tables:
        c = t["config"]
        rows = ["| reward | read as | held-out success (mean ± std) | seeds |", "|---|---|---|---|"]
        for r in t["rows"]:
            rows.append(f"| {r['reward']} | {r['read as']} | {r['success_mean']:.2f} ± {r['success_std']:.2f} | "
                        f"{r['seeds']} |")
        source = c.get("rewards", "the quality-bar runs'")
        source = "the quality-bar runs' rewards" if source == "the quality-bar runs'" else f"the rewards in `{source}`"
        seeds = c.get("seeds") or []
        runs = f", the rewards of the runs of seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}" \
            if seeds else ""
        learns = ("learning from the reward over its discounted return's running std (`--normalize-reward`, the "
                  "transfer metric's protocol 2)" if c.get("normalize_reward") else "learning from the raw reward")
        if {r["reward"] for r in t["rows"]} <= {"env-reward", "constant-cost"}:  # the controls alone
            out.append("\n".join(rows) + f"\n\nThe controls alone: a fresh SB3 PPO trained for {c['frames']:,} frames "
                       f"on {t['task']}, {learns}, with the task's own sparse reward or a constant cost of -1 per "
                       f"step (seeds {', '.join(map(str, seeds))}; {c['episodes']} held-out episodes each). Produced by "
                       "`python benchmarks/transfer.py` with `--sources constant-cost,env-reward`.")
            continue
        out.append("\n".join(rows) + f"\n\nA fresh SB3 PPO trained for {c['frames']:,} frames on {t['task']} with the "
                   f"saved reward alone, {learns} ({c['demos']} demos behind each reward{runs}; {c['episodes']} held-out "
                   "episodes each); controls: the task's own sparse reward and a constant cost of -1 per step. "
                   f"Produced by `python benchmarks/transfer.py` from {source}.")
    return "\n\n".join(out)


def _settings(overrides: dict | None) -> str:
    """A variant's settings as the tables print them: `key=value`, ..., or "defaults"."""
    return ", ".join(f"`{k}={json.dumps(v)}`" for k, v in (overrides or {}).items()) or "defaults"


def table_iq_learn_diagnosis(page: str) -> str:
    """IQ-Learn's settings tried on the tuning seeds: its own success and a fresh PPO's on its reward."""
    t = _load("iq_learn_diagnosis/summary.json")
    if not t or not t["rows"]:
        return "_not measured yet: run `python benchmarks/iq_learn_diagnosis.py`, then `--summary`_"

    def mean(xs: list[float]) -> str:
        return f"{sum(xs) / len(xs):.2f}"

    def each(xs: list[float]) -> str:
        return " / ".join(f"{x:.2f}" for x in xs)

    rows = ["| task | demos | setting | seeds | final (100 ep) per seed | final mean | best checkpoint (mean) "
            "| mean of the curve | fresh PPO on its reward, raw | normalised |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in t["rows"]:
        setting = _settings(r["overrides"])
        normalised = r.get("fresh_ppo_normalised") or []
        shown = " / ".join("-" if x is None else f"{x:.2f}" for x in normalised) if any(
            x is not None for x in normalised) else "-"
        rows.append(f"| {r['task'].split('/')[-1]} | {r['demos']} | {setting} | {', '.join(map(str, r['seeds']))} | "
                    f"{each(r['final'])} | {mean(r['final'])} | {mean(r['best'])} | {mean(r['curve_mean'])} | "
                    f"{each(r['fresh_ppo'])} | {shown} |")
    curves = link(page, "benchmarks/results/iq_learn_diagnosis/curves.png")
    return ("\n".join(rows) + "\n\nIQ-Learn trained 600k frames (the leaderboard's DoorKey-6x6 budget) on seeds 100 and up, "
            "which the leaderboard never uses; held-out success of its sampled policy, 30 episodes a checkpoint "
            "every 50k frames and 100 at the end; then a fresh SB3 PPO trained 300k frames on the exported reward "
            "alone, 100 held-out episodes, once on the raw reward and once on the reward normalised for it (the "
            "transfer metric's protocol 2; `--backfill` measures it for the runs made before; -: not yet). "
            f"The curves: [{curves.rsplit('/', 1)[-1]}]({curves}). Produced by "
            "`python benchmarks/iq_learn_diagnosis.py [--set ...] --name NAME`, tabulated by `--summary`.")


def table_transfer_remedies() -> str:
    """The remedies for rewards that do not train a fresh agent, on the tuning seeds."""
    from pagar_bench.records import FIRST_TRANSFER_PROTOCOL

    t = _load("transfer_remedies/summary.json")
    if not t or not t["rows"]:
        return "_not measured yet: run the commands in `benchmarks/transfer_remedies.py`'s docstring, then `--summary`_"
    rows = ["| variant | settings | seeds | protagonist's success | the fresh PPO's reward | fresh PPO's success by "
            "reading (the card's first) | reward a step on the expert's demonstrations | on a random policy's steps |",
            "|---|---|---|---|---|---|---|---|"]
    for r in t["rows"]:
        setting = _settings(r["overrides"])
        order = [r["default_reading"], *(k for k in r["transfer"] if k != r["default_reading"])]  # the card's first
        shown = ", ".join(f"`{k}` {r['transfer'][k]:.2f}" for k in order if r["transfer"].get(k) is not None)
        p = r.get("reward_profile") or {}
        step = (lambda k: f"{p[k]:+.2f}" if p.get(k) is not None else "")
        agent = "raw" if r.get("transfer_protocol", FIRST_TRANSFER_PROTOCOL) == FIRST_TRANSFER_PROTOCOL else "normalised"
        rows.append(f"| {r['name']} | {setting} | {', '.join(map(str, r['seeds']))} | {r['success']:.2f} | {agent} | "
                    f"{shown} | {step('expert_step')} | {step('random_step')} |")
    first = t["rows"][0]
    return ("\n".join(rows) + f"\n\n{first['task'].split('/')[-1]}, {first['demos']} demonstrations, "
            f"{first['frames']:,} env frames a run (the minigrid board's budget), seeds 100 and up (never the "
            "leaderboard's); then a fresh SB3 PPO on the saved reward alone for the run's protagonist frames, 100 "
            "held-out episodes, once per reading (means over seeds), learning from the raw reward (the transfer "
            "protocol 1) or from the reward over its discounted return's running std (protocol 2, the metric's "
            "now). The reward columns are the saved reward in its "
            "card's reading, averaged over the expert's steps and over the steps of 8 episodes of a uniformly random policy "
            "(`transfer_remedies.reward_profile`). Produced by the commands in `benchmarks/transfer_remedies.py`'s "
            "docstring, tabulated by `--summary`.")


def table_fair_tuning() -> str:
    """PAGAR-GAIL with a live regret against GAIL, the same number of settings each, on the tuning seeds."""
    t = _load("fair_tuning/table.json")
    if not t or not any(r["runs"] for r in t["rows"]):
        return "_not measured yet: run `python benchmarks/fair_tuning.py --jobs 2`_"
    fmt = lambda v, spec: "-" if v is None else format(v, spec)  # noqa: E731
    rows = ["| algorithm | setting | settings | runs | final success per run (demos/seed) | final mean | area mean "
            "| c (mean) | regret's share of the reward's gradient (mean) | chosen |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in t["rows"]:
        cells = ", ".join(f"{c['final']:.2f} ({c['demos']}/{c['seed']})" for c in r["cells"]) or "-"
        chosen = "yes" if t["chosen"].get(r["algo"], {}).get("setting") == r["setting"] else ""
        diverged = f" ({r['diverged']} diverged)" if r.get("diverged") else ""
        rows.append(f"| {r['algo']} | {r['setting']} | {_settings(r['overrides'])} | {r['runs']}{diverged} | {cells} | "
                    f"{fmt(r['final_mean'], '.2f')} | {fmt(r['area_mean'], '.2f')} | {fmt(r['multiplier_mean'], '.3f')} | "
                    f"{fmt(r['regret_grad_share_mean'], '.3f')} | {chosen} |")
    pending = [a for a in t["settings_per_algorithm"] if a not in t["chosen"]]
    return ("\n".join(rows) + f"\n\n{t['task'].split('/')[-1]}, {t['frames']:,} env frames a run (the minigrid board's "
            f"budget), demonstrations {', '.join(map(str, t['demos']))}, seeds {', '.join(map(str, t['seeds']))} (never "
            f"the leaderboard's); the rule: {t['rule']}. c and the regret's share are means over every iteration of "
            "every run (`learner_curve`). "
            + (f"Not chosen yet (runs missing): {', '.join(pending)}. " if pending else "")
            + f"Produced by `{t['command']}`.")


def table_ablation(name: str) -> str:
    t = _load(f"ablation/{name}.json")
    if not t or not t["rows"]:
        return "_not measured yet: run the command in `benchmarks/ablation.py`'s docstring_"
    done = [r for r in t["rows"] if r["runs"]]  # a variant with no finished run yet has no row
    if not done:
        return "_not measured yet: run the command in `benchmarks/ablation.py`'s docstring_"
    frames = done[0]["curve_frames"]
    picks = [i for i, f in enumerate(frames) if f and any(abs(f - k) <= 8_192 for k in (200_000, 300_000, 400_000))]
    head = " | ".join(f"success at {frames[i] // 1000}k" for i in picks)
    rows = [f"| variant | setting | runs | {head} | mean of the curve | final (100 ep) per seed | final mean |",
            "|---|---|---|" + "---|" * len(picks) + "---|---|---|"]
    for r in done:
        setting = _settings(r["overrides"])
        if r.get("made_with"):  # runs made before a default changed
            setting += " (made with " + _settings(r["made_with"]) \
                + ", the default then)"
        at = " | ".join(f"{r['curve_mean_success'][i]:.2f}" if i < len(r["curve_mean_success"]) else "-"
                        for i in picks)
        rows.append(f"| {r['variant']} | {setting} | {r['runs']} | {at} | {r['area_under_curve']:.2f} | "
                    f"{', '.join(f'{v:.2f}' for v in r['final_success'])} | {r['final_mean']:.2f} |")
    algos = " and ".join(dict.fromkeys(f"{r['algo']}" for r in done))
    return ("\n".join(rows) + f"\n\n{algos} on {t['task']}, {t['demos']} "
            f"demonstration, {t['frames']:,} env frames, seeds {t['seeds'][0]}-{t['seeds'][-1]} (not the "
            "leaderboard's); success: held-out, mean over seeds (30 episodes a checkpoint, 100 at the end). "
            f"Produced by `{t['command']}`.")


#: how each block is made: name -> function of the page it goes on (for its links)
TABLES = {
    "headline": table_headline,
    "experts": lambda page: table_experts(),
    "experts_trained": lambda page: table_experts_trained(),
    "view": lambda page: table_view(),
    "sanity_bar": lambda page: _sanity(page, "bar", "python benchmarks/sanity.py"),
    "sanity_doorkey6": lambda page: _sanity(page, "doorkey6", "python benchmarks/sanity.py --preset doorkey6",
                                            " (its cells are the leaderboard's: `... --preset doorkey6 --import-from "
                                            "runs/minigrid --table-only` copies them from there)"),
    "sanity_hopper": lambda page: _sanity(page, "hopper", "python benchmarks/sanity.py --preset hopper"),
    "leaderboard": table_leaderboard,
    "throughput": lambda page: table_throughput(),
    "throughput_sac": lambda page: table_throughput_sac(),
    "transfer": lambda page: table_transfer(),
    "iq_learn_diagnosis": table_iq_learn_diagnosis,
    "transfer_remedies": lambda page: table_transfer_remedies(),
    "fair_tuning": lambda page: table_fair_tuning(),
    "ablation_pagar": lambda page: table_ablation("pagar-gail-doorkey6-1demo"),
    "ablation_pagar_vail": lambda page: table_ablation("pagar-vail-doorkey6-1demo"),
}


def _default_warn(message: str) -> None:
    print(message, file=sys.stderr)


def render(text: str, page: str = "README.md", warn=_default_warn) -> str:
    """``text``, the page ``page`` (relative to the repository root), with every block
    :data:`PAGES` puts there filled from the recorded results. ``warn`` is told of each such
    block the page lacks, and of each block it holds that belongs elsewhere or to no table
    (those are left as they are)."""
    for name in MARKER.findall(text):
        if name not in TABLES:
            warn(f"{page} has a table:{name} block, but no table is called {name} (scripts/update_readme.py TABLES)")
        elif PAGES.get(name) != page:
            warn(f"{page} has a table:{name} block, which belongs in {PAGES.get(name)}")
    for name, fn in TABLES.items():
        if PAGES.get(name) != page:
            continue
        pattern = re.compile(rf"(<!-- table:{name} -->\n)(?:.*?\n)?(<!-- /table:{name} -->)", re.S)
        if not pattern.search(text):
            warn(f"{page} has no table:{name} block")
            continue
        text = pattern.sub(lambda m: m.group(1) + fn(page) + "\n" + m.group(2), text)
    return text


def render_pages(root: Path = ROOT, warn=_default_warn) -> dict[str, tuple[str, str]]:
    """Every scanned page as ``{page: (its text, the text with its blocks regenerated)}``."""
    out = {}
    for page in scanned_pages(root):
        path = root / page
        if not path.is_file():
            warn(f"{page} is missing: it should hold the blocks {', '.join(n for n, p in PAGES.items() if p == page)}")
            continue
        text = path.read_text()
        out[page] = (text, render(text, page, warn))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="write nothing; list the pages whose blocks are stale or misplaced and exit 1 if any is")
    args = parser.parse_args(argv)
    problems: list[str] = []

    def warn(message: str) -> None:
        problems.append(message)
        _default_warn(message)

    stale = []
    for page, (old, new) in render_pages(warn=warn).items():
        if new != old:
            stale.append(page)
            if not args.check:
                (ROOT / page).write_text(new)
    for page in stale:
        print(f"{page}: {'stale' if args.check else 'updated'}", file=sys.stderr)
    # writing, a block it could not place is reported and the rest still written (the sweep
    # scripts call this after every stage and must not stop on it); --check fails on either
    return 1 if args.check and (problems or stale) else 0


if __name__ == "__main__":
    sys.exit(main())
