"""The leaderboards' web page, ``index.html``: every board's tables (sortable) and plots.

Filled in from the template files of ``pagar_bench/templates/``: ``index.html``, and
``page.css`` and ``page.js`` inlined into it and whitelisted by their SHA-256 in the page's
Content-Security-Policy; every other text is :func:`html.escape`'d. See docs/publishing.md.
"""

from __future__ import annotations

import base64
import hashlib
import html
import string
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from pagar_bench import report
from pagar_bench.leaderboard import short_task
from pagar_bench.plots import board_plots, board_slug
from pagar_bench.store import PUBLISH_COMMAND

TEMPLATES = Path(__file__).resolve().parent / "templates"
# the hashes in the Content-Security-Policy are of these exact texts
_STYLE = (TEMPLATES / "page.css").read_text(encoding="utf-8").strip()
_SCRIPT = (TEMPLATES / "page.js").read_text(encoding="utf-8").strip()
_PAGE = string.Template((TEMPLATES / "index.html").read_text(encoding="utf-8"))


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
    transfer = report.has_transfer(board)

    def transfer_value(row: dict[str, Any]) -> list[Any]:  # the transfer column's sort key, where it has one
        return [None if row.get("transfer") is None else row["transfer"][0]] if transfer else []

    values = [[e["rank"], e["algo"], e["acceptance"][0], e["iqm"][0], e["mean"][0], e["optimality_gap"][0],
               None if e["normalised_iqm"] is None else e["normalised_iqm"][0], e["frames"][1],
               e["protagonist_frames"][1], e["runs_per_task"], *transfer_value(e)] for e in entries]
    values = [[("" if v is None else v) for v in row] for row in values]
    parts = [f'<section id="{_e(slug)}">', f"<h2>{_e(board['title'])}</h2>", f"<p>{_e(report.suite_about(board['suite']))}</p>",
             f"<p>Tasks: {_e(', '.join(short_task(t) for t in board['tasks']))}. Ranked by IQM of the final "
             f"held-out success rate over runs and tasks ({_e(report.RANK_TIES)}), 95% stratified-bootstrap "
             f"intervals "
             f"({_e(report.resamples_text(board))}); acceptable runs with a Wilson interval."
             + (f" {_e(report.TRANSFER_EXPLAINED)}" if transfer else "") + "</p>",
             _html_table(report.leaderboard_columns(board), report.leaderboard_rows(board),
                         numeric=(0, 2, 3, 4, 5, 6, 7, 8, 9, 10), values=values, table_id=f"leaderboard-{slug}",
                         algo_columns=(1,))]
    if board["unranked"]:
        parts.append("<p>Not ranked: " + "; ".join(f'<span class="algo">{_e(u["algo"])}</span> ({_e(u["reason"])})'
                                                   for u in board["unranked"]) + ".</p>")
    waiting = report.partial_tasks_text(board)
    if waiting:
        parts.append(f"<p>{_e(waiting)}</p>")
    per_values = [[r["task"], r["algo"], r["runs"], r["budget"], r.get("protagonist_frames", [""])[0],
                   r["success"][0], r["acceptable"], "" if r["normalised_return"] is None else r["normalised_return"],
                   *transfer_value(r)] for r in board["per_task"]]
    per_values = [[("" if v is None else v) for v in row] for row in per_values]
    parts += [f"<h3>{_e(report.PER_TASK_TITLE)}</h3>",
              _html_table(report.per_task_columns(board), report.per_task_rows(board), numeric=(2, 3, 4, 5, 6, 7, 8),
                          values=per_values, table_id=f"tasks-{slug}", algo_columns=(1,))]
    if len(entries) > 1:
        header, rows = report.improvement_rows(board)
        parts += ["<h3>Probability of improvement, P(row &gt; column) [95% CI]</h3>",
                  _html_table(header, rows, sortable=False, table_id=f"improvement-{slug}", algo_columns=(0,))]
    claim_rows = report.claim_rows([board])
    if claim_rows:
        parts += ["<h3>What the paper claims, and what our runs say</h3>",
                  *[f"<blockquote>{_e(report.claim_quote(c))}</blockquote>" for c in board["claims"][:1]],
                  *[f"<p>{_e(caveat)}</p>" for caveat in report.claim_caveats(board["claims"])],
                  *([f"<p><strong>{_e(short)}</strong></p>"] if (short := report.claims_in_short([board])) else []),
                  f"<p>{_e(report.CLAIMS_EXPLAINED)}</p>",
                  *([f"<p>{_e(note)}</p>"] if (note := report.claims_demo_note(board["claims"])) else []),
                  _html_table(report.CLAIM_COLUMNS, claim_rows, sortable=False, table_id=f"claims-{slug}")]
    contrast = report.contrast_table([board])
    if contrast:
        explained, header, rows = contrast
        parts += [f"<p>{_e(explained)}</p>",
                  _html_table(header, rows, sortable=False, table_id=f"contrast-{slug}")]
    transferred = report.transfer_claims_table([board])
    if transferred:
        parts += [f"<p>{_e(transferred[0])}</p>",
                  _html_table(report.TRANSFER_CLAIM_COLUMNS, transferred[1], sortable=False,
                              table_id=f"transfer-claims-{slug}")]
    figures = [f'<figure><img src="{_e(rel)}" alt="{_e(caption)}: {_e(board["title"])}">'
               f"<figcaption>{_e(caption)}</figcaption></figure>" for rel, caption in board_plots(board)]
    parts += ['<div class="plots">', *figures, "</div>", "</section>"]
    return "\n".join(parts)


def index_html(boards: Sequence[dict[str, Any]], n_runs: int, progress: Mapping[str, str] | None = None,
               provenance: str = "", rewards: int = 0) -> str:
    """The web page of ``boards`` (``progress``, ``provenance``, ``rewards``: as for
    :func:`pagar_bench.report.index_markdown`)."""
    csp = (f"default-src 'none'; img-src 'self'; style-src {_csp_hash(_STYLE)}; script-src {_csp_hash(_SCRIPT)}; "
           "base-uri 'none'; form-action 'none'")
    nav = "".join(f'<li><a href="#{_e(board_slug(b))}">{_e(b["title"])}</a></li>' for b in boards)
    progress_items = "".join(f"<li>{_e(suite)}: {_e(line)}</li>" for suite, line in (progress or {}).items() if line)
    body = "\n".join(_board_html(b) for b in boards) if boards else "<p>No results published yet.</p>"
    return _PAGE.substitute(csp=_e(csp), style=_STYLE, runs=n_runs, command=_e(PUBLISH_COMMAND),
                            provenance="".join(f"<p>{_e(text)}</p>" for text in (provenance,
                                                                                 report.rewards_text(rewards, n_runs))
                                               if text), nav=nav,
                            progress=progress_items, body=body, script=_SCRIPT)
