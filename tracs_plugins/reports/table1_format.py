"""Table 1 as text: Markdown and LaTeX (the paper's colour macros), and the metric-convention line."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import pandas as pd

__all__ = ["CONVENTION_TEXT", "NEGLIGIBLE_PCT", "convention_line"]

#: |relative change| below this (percent) is negligible.
NEGLIGIBLE_PCT = 0.05

_LATEX_HEADER = r"""% Table 1 (TraCS). Needs \usepackage{booktabs,multirow,xcolor}.
\providecolor{impcol}{RGB}{0,140,60}
\providecolor{degcol}{RGB}{200,30,30}
\providecolor{neucol}{RGB}{130,130,130}
\providecommand{\dgood}[1]{\,{\scriptsize\textcolor{impcol}{#1\%}}}
\providecommand{\dbad}[1]{\,{\scriptsize\textcolor{degcol}{#1\%}}}
\providecommand{\dflat}[1]{\,{\scriptsize\textcolor{neucol}{#1\%}}}
"""


def _num(x: float, decimals: int) -> str:
    return f"{x:.{decimals}f}" if math.isfinite(x) else "–"


def _markdown(df: pd.DataFrame, metrics: Sequence[str], decimals: int) -> str:
    head = ["Backbone", "Mode"] + [f"{m} {arm}" for m in metrics for arm in ("Base", "+TraCS")]
    lines = [
        "| " + " | ".join(head) + " |",
        "|" + "|".join(["---"] * 2 + ["---:"] * (2 * len(metrics))) + "|",
    ]
    last = None
    for _, r in df.iterrows():
        cells = [f"**{r['backbone']}**" if r["backbone"] != last else "", r["mode"]]
        last = r["backbone"]
        for m in metrics:
            change, status = r[f"{m}_change_pct"], r[f"{m}_status"]
            tracs = _num(r[f"{m}_tracs"], decimals)
            if status == "negligible":
                tracs += " (±0.0%)"
            elif status:
                tracs += f" ({change:+.1f}%)"
            cells += [_num(r[f"{m}_base"], decimals), tracs]
        lines.append("| " + " | ".join(cells) + " |")
    legend = (
        f"\nRelative change of +TraCS vs Base in brackets; lower is better for every metric; "
        f"|change| < {NEGLIGIBLE_PCT}% is shown as ±0.0% (negligible).\n"
    )
    return "\n".join(lines) + "\n" + legend


_MACRO = {"improved": r"\dgood", "degraded": r"\dbad", "negligible": r"\dflat"}


def _latex_name(m: str) -> str:
    for prefix in ("bMinADE", "bMinFDE", "minADE", "minFDE", "MR"):
        if m.startswith(prefix) and m[len(prefix) :].isdigit():
            return f"{prefix}$_{m[len(prefix) :]}$"
    return m


def _latex(df: pd.DataFrame, metrics: Sequence[str], decimals: int) -> str:
    n = len(metrics)
    lines = [_LATEX_HEADER, r"\begin{tabular}{l l " + " ".join(["r r"] * n) + "}", r"\toprule"]
    lines.append(
        " & & "
        + " & ".join(rf"\multicolumn{{2}}{{c}}{{{_latex_name(m)} (\textdownarrow)}}" for m in metrics)
        + r" \\"
    )
    lines.append("".join(rf"\cmidrule(lr){{{3 + 2 * i}-{4 + 2 * i}}}" for i in range(n)))
    lines.append("Backbone & Mode & " + " & ".join(["Base & +TraCS"] * n) + r" \\")
    for backbone, block in df.groupby("backbone", sort=False):
        lines.append(r"\midrule")
        for j, (_, r) in enumerate(block.iterrows()):
            first = rf"\multirow{{{len(block)}}}{{*}}{{{backbone}}}" if j == 0 else ""
            cells = [first, r["mode"]]
            for m in metrics:
                tracs = _num(r[f"{m}_tracs"], decimals)
                status = r[f"{m}_status"]
                if status:
                    tracs += f"{_MACRO[status]}{{{abs(r[f'{m}_change_pct']):.1f}}}"
                cells += [_num(r[f"{m}_base"], decimals), tracs]
            lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", ""]
    return "\n".join(lines)


#: What each metric convention means, for the tables' legends.
CONVENTION_TEXT = {
    "av2": "AV2's official definitions (av2.datasets.motion_forecasting.eval.metrics)",
    "paper": "the TraCS authors' evaluation script (independent minima over the modes; brier at the ADE-/FDE-best "
             "mode; k = 1 at the most probable mode)",
}


def convention_line(convention: str | Mapping[str, str] | None) -> str:
    """One sentence naming the metric convention(s) of a table (empty when unknown)."""
    if convention is None:
        return ""
    if isinstance(convention, str):
        return f"Metric convention: `{convention}`, {CONVENTION_TEXT.get(convention, convention)}."
    kinds = set(convention.values())
    if len(kinds) == 1:
        return convention_line(next(iter(kinds)))
    per = ", ".join(f"{name}: `{c}`" for name, c in convention.items())
    return (f"Metric conventions differ between backbones ({per}); their numbers are not comparable: re-run "
            "the callbacks with one metric_convention.")
