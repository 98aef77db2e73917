"""Table 2 of the paper from a folder of traces (and the human annotations beside them).

Per coder model, over the finished runs (``status: finished``; runs that broke off on an
unreachable endpoint are counted apart, never as failures of the model):

- final pass rate: accepted runs / runs;
- first-attempt pass rate: runs accepted at iteration 1 / runs;
- syntax pass rate: iterations that compiled / iterations (all iterations of all runs);
- semantic pass rate: iterations the judge passed / iterations the judge assessed;
- recovery rate: accepted runs among the runs whose first attempt was not accepted ("--" if none);
- iteration budget left: mean over runs of (max - n) / (max - 1) for accepted runs (n: iterations
  used; 1 when max = 1), 0 for runs that were not accepted;
- judge-human agreement: annotated iterations (y / n) where the judge's verdict equals the human's;
- final correctness: accepted runs whose accepted program the human marked correct;
- tokens and wall time per run: mean, p50, p95.

Every rate carries its numerator and denominator, and each row its runs and seeds, so a
one-seed table is visibly one seed.
"""

from __future__ import annotations

import csv
import io
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.files import atomic_write_text

from .trace import load_annotations, load_trace, trace_files

__all__ = ["Rate", "TableRow", "compute_rows", "render_csv", "render_latex", "render_markdown", "write_table"]

RATES = (
    "final",
    "first_attempt",
    "syntax",
    "semantic",
    "recovery",
    "budget_left",
    "judge_human",
    "final_correct",
)
_HEAD = {
    "final": "Final",
    "first_attempt": "1st Attempt",
    "syntax": "Syntax",
    "semantic": "Semantic",
    "recovery": "Recov. Rate",
    "budget_left": "Iter. Bu. Left",
    "judge_human": "Judge-Human Agreement",
    "final_correct": "Final Corr. Rate",
}


@dataclass(frozen=True)
class Rate:
    """A mean of ``count`` values summing to ``total``; None when there is nothing to average ("--")."""

    total: float
    count: int

    @property
    def value(self) -> float | None:
        return self.total / self.count if self.count else None

    def text(self, counts: bool = True) -> str:
        if self.value is None:
            return "--"
        num = f"{self.total:g}" if float(self.total).is_integer() else f"{self.total:.3f}"
        return f"{self.value:.3f} ({num}/{self.count})" if counts else f"{self.value:.3f}"


@dataclass
class TableRow:
    """One model's Table 2 row."""

    model: str
    runs: int
    seeds: int
    regulations: int
    iterations: int
    unfinished: int  # runs with status error or running: not in the rates
    rates: dict[str, Rate]
    tokens: tuple[float, float, float]  # mean, p50, p95 per run
    seconds: tuple[float, float, float]


def _stats(values: list[float]) -> tuple[float, float, float]:
    if not values:
        return (float("nan"),) * 3
    arr = np.asarray(values, dtype=float)
    return float(arr.mean()), float(np.percentile(arr, 50)), float(np.percentile(arr, 95))


def _row(model: str, runs: list[tuple[dict[str, Any], dict[int, bool | None]]], unfinished: int) -> TableRow:
    n = len(runs)
    accepted = [t["accepted"] for t, _ in runs]
    first = [bool(t["iterations"]) and t["iterations"][0]["accepted"] for t, _ in runs]
    its = [it for t, _ in runs for it in t["iterations"]]
    judged = [it for it in its if it.get("judge") and not it["judge"].get("skipped")]
    failed_first = [a for a, f in zip(accepted, first, strict=True) if not f]
    budget = []
    for t, _ in runs:
        m, used = t["settings"]["max_iterations"], len(t["iterations"])
        budget.append(0.0 if not t["accepted"] else 1.0 if m == 1 else (m - used) / (m - 1))
    agree = [
        ann[it["iteration"]] == bool(it["judge"]["verdict"])
        for t, ann in runs
        for it in t["iterations"]
        if ann.get(it["iteration"]) is not None and it.get("judge") and not it["judge"].get("skipped")
    ]
    correct = [
        ann[t["accepted_iteration"]]
        for t, ann in runs
        if t["accepted"] and ann.get(t["accepted_iteration"]) is not None
    ]
    rates = {
        "final": Rate(sum(accepted), n),
        "first_attempt": Rate(sum(first), n),
        "syntax": Rate(sum(bool(it["verifier"]["compiled"]) for it in its), len(its)),
        "semantic": Rate(sum(bool(it["judge"]["verdict"]) for it in judged), len(judged)),
        "recovery": Rate(sum(failed_first), len(failed_first)),
        "budget_left": Rate(sum(budget), n),
        "judge_human": Rate(sum(agree), len(agree)),
        "final_correct": Rate(sum(bool(c) for c in correct), len(correct)),
    }
    return TableRow(
        model,
        n,
        len({t["settings"].get("seed") for t, _ in runs}),
        len({t["regulation"].get("name") or t["regulation"]["digest"] for t, _ in runs}),
        len(its),
        unfinished,
        rates,
        _stats([t["totals"]["tokens"] for t, _ in runs]),
        _stats([t["totals"]["seconds"] for t, _ in runs]),
    )


def compute_rows(folder: str | Path) -> list[TableRow]:
    """Table 2's rows for every coder model with traces under ``folder`` (sorted by model name)."""
    finished: dict[str, list] = defaultdict(list)
    unfinished: dict[str, int] = defaultdict(int)
    for path in trace_files(folder):
        trace = load_trace(path)
        model = trace["settings"]["coder"]["model"]
        if trace.get("status") == "finished":
            finished[model].append((trace, load_annotations(path)))
        else:
            unfinished[model] += 1
    return [
        _row(m, finished.get(m, []), unfinished.get(m, 0)) for m in sorted(set(finished) | set(unfinished))
    ]


def _f(x: float) -> str:
    return "--" if x != x else f"{x:.1f}"


def render_markdown(rows: list[TableRow]) -> str:
    head = [
        "model",
        "runs",
        "seeds",
        *(_HEAD[r] for r in RATES),
        "tokens mean / p50 / p95",
        "wall s mean / p50 / p95",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [
            r.model,
            f"{r.runs}" + (f" (+{r.unfinished} unfinished)" if r.unfinished else ""),
            str(r.seeds),
            *(r.rates[k].text() for k in RATES),
            " / ".join(_f(x) for x in r.tokens),
            " / ".join(_f(x) for x in r.seconds),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def render_csv(rows: list[TableRow]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    header = ["model", "runs", "seeds", "regulations", "iterations", "unfinished"]
    for k in RATES:
        header += [k, f"{k}_num", f"{k}_den"]
    header += ["tokens_mean", "tokens_p50", "tokens_p95", "seconds_mean", "seconds_p50", "seconds_p95"]
    writer.writerow(header)
    for r in rows:
        line: list[Any] = [r.model, r.runs, r.seeds, r.regulations, r.iterations, r.unfinished]
        for k in RATES:
            rate = r.rates[k]
            line += ["" if rate.value is None else f"{rate.value:.6g}", f"{rate.total:g}", rate.count]
        line += [f"{x:.6g}" for x in (*r.tokens, *r.seconds)]
        writer.writerow(line)
    return out.getvalue()


def _tex(text: str) -> str:
    return text.replace("\\", "\\textbackslash{}").replace("_", "\\_").replace("&", "\\&").replace("%", "\\%")


def render_latex(rows: list[TableRow]) -> str:
    lines = [
        r"\begin{tabular}{lcc" + "c" * len(RATES) + "rr}",
        r"\toprule",
        r" & & & \multicolumn{4}{c}{Pass Rate} & Recov. & Iter.~Bu. & Judge--Human & Final Corr."
        r" & Tokens & Wall [s] \\",
        r"\cmidrule(lr){4-7}",
        r"Model & Runs & Seeds & Final & 1st Attempt & Syntax & Semantic & Rate & Left & Agreement & Rate"
        r" & p50 & p50 \\",
        r"\midrule",
    ]
    for r in rows:
        cells = [
            _tex(r.model),
            str(r.runs),
            str(r.seeds),
            *(r.rates[k].text(counts=False) for k in RATES),
            _f(r.tokens[1]),
            _f(r.seconds[1]),
        ]
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def write_table(folder: str | Path, out: str | Path | None = None) -> tuple[list[TableRow], dict[str, Path]]:
    """Compute Table 2 for ``folder`` and write ``table2.md``, ``table2.csv``, ``table2.tex`` to ``out``."""
    rows = compute_rows(folder)
    out = Path(out or folder)
    paths = {"md": out / "table2.md", "csv": out / "table2.csv", "tex": out / "table2.tex"}
    atomic_write_text(paths["md"], render_markdown(rows))
    atomic_write_text(paths["csv"], render_csv(rows))
    atomic_write_text(paths["tex"], render_latex(rows))
    return rows, paths
