"""The report's ``index.html``: one self-contained page (inline CSS, no script, images by relative path)."""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from tracs_plugins.files import atomic_write_text
from tracs_plugins.reports.table1 import NEGLIGIBLE_PCT

__all__ = ["write_index"]

_CSS = """
body { font-family: sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; border-bottom: 1px solid #ccc; }
figure { margin: 1em 0 2em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; margin-top: 0.4em; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0 1em 0; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #f3f3f3; } td.l { text-align: left; }
.improved { color: #008c3c; } .degraded { color: #c81e1e; } .negligible { color: #828282; }
.note { font-size: 0.85em; color: #555; }
"""


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "–" if not math.isfinite(value) else f"{value:.4f}"
    return html.escape(str(value))


def _table1_html(frame: pd.DataFrame, metrics: Sequence[str]) -> str:
    head = "".join(f"<th colspan='2'>{html.escape(m)} (lower is better)</th>" for m in metrics)
    sub = "".join("<th>Base</th><th>+TraCS</th>" for _ in metrics)
    rows = [f"<tr><th>Backbone</th><th>Mode</th><th>n</th>{head}</tr>", f"<tr><th></th><th></th><th></th>{sub}</tr>"]
    for _, r in frame.iterrows():
        n = r.get("n")
        cells = [f"<td class='l'>{html.escape(str(r['backbone']))}</td>", f"<td class='l'>{html.escape(r['mode'])}</td>",
                 f"<td>{'' if n is None or not math.isfinite(float(n)) else int(n)}</td>"]
        for m in metrics:
            change, status = r[f"{m}_change_pct"], r[f"{m}_status"]
            mark = f" <span class='{status}'>({change:+.1f}%)</span>" if status else ""
            cells += [f"<td>{_cell(r[f'{m}_base'])}</td>", f"<td>{_cell(r[f'{m}_tracs'])}{mark}</td>"]
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return "<table class='table1'>" + "".join(rows) + "</table>"


def _frame_html(frame: pd.DataFrame) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>"
                   for row in frame.itertuples(index=False))
    return f"<table><tr>{head}</tr>{body}</table>"


def write_index(out: Path, title: str, table1: pd.DataFrame, metrics: Sequence[str],
                figures: Sequence[dict[str, Any]], tables: Sequence[tuple[str, pd.DataFrame]],
                notes: Sequence[str] = (), convention: str = "") -> Path:
    """Write ``out/index.html`` linking every figure (relative path) and its CSV, and every table inline."""
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
             f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"]
    parts.append("<h2>Table 1 - Base vs +TraCS per backbone and mode of mobility</h2>")
    parts.append(_table1_html(table1, metrics))
    parts.append(f"<p class='note'>Relative change of +TraCS vs Base in brackets: <span class='improved'>green = "
                 f"improvement</span>, <span class='degraded'>red = degradation</span>, <span class='negligible'>"
                 f"grey = negligible (|change| &lt; {NEGLIGIBLE_PCT}%)</span>. Files: table1.md, table1.csv, "
                 "table1.tex.</p>")
    if convention:
        parts.append(f"<p class='note'>{html.escape(convention.replace('`', ''))}</p>")
    for name, frame in tables:
        parts.append(f"<h2>{html.escape(name)}</h2>{_frame_html(frame)}")
    for fig in figures:
        png, data = Path(fig["png"]).name, Path(fig["csv"]).name
        parts.append(f"<h2>{html.escape(str(fig['title']))}</h2><figure><img src='{html.escape(png)}' "
                     f"alt='{html.escape(str(fig['title']))}'><figcaption>{html.escape(str(fig['caption']))} "
                     f"Data: <a href='{html.escape(data)}'>{html.escape(data)}</a>.</figcaption></figure>")
        if fig.get("explain"):  # the case study's explanation: one line per candidate
            parts.append("<ul class='note'>" + "".join(f"<li>{html.escape(str(line))}</li>"
                                                       for line in fig["explain"]) + "</ul>")
    if notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>")
    parts.append("</body></html>\n")
    path = out / "index.html"
    atomic_write_text(path, "\n".join(parts))
    return path
