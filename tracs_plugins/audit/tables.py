"""The audit's tables: class x program, component x class, the labels' confusion, the worst cases.

All shares are of scenarios whose recorded future scores below
:data:`~tracs_plugins.audit.run.COMPLIANT_FROM` (judged non-compliant).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from tracs_plugins.audit.run import COMPLIANT_FROM, AuditResult
from tracs_plugins.sources import Normal

__all__ = ["class_program_table", "class_shares", "component_table", "confusion_table", "worst_cases", "markdown"]


def _classes(result: AuditResult) -> list[str]:
    return sorted(set(result.agent_class))


def _kept(result: AuditResult, labelled: str | None) -> np.ndarray:
    return np.ones(len(result.scenario_ids), bool) if labelled is None else np.asarray(result.labels) == labelled


def class_shares(result: AuditResult, fails: np.ndarray, keep: np.ndarray) -> dict[str, float]:
    """Per focal class, the share of the kept scenarios in ``fails`` (NaN for a class with none kept)."""
    classes = np.asarray(result.agent_class)
    return {c: float(fails[keep & (classes == c)].mean()) if (keep & (classes == c)).any() else np.nan
            for c in _classes(result)}


def class_program_table(result: AuditResult, labelled: str | None = None) -> pd.DataFrame:
    """Share judged non-compliant per program (rows) and focal class (columns); ``n`` per class last row.

    ``labelled="compliant"`` keeps only the scenarios the simulator labels compliant.
    """
    keep = _kept(result, labelled)
    table = {p.name: class_shares(result, result.scores(p.name) < COMPLIANT_FROM, keep) for p in result.programs}
    out = pd.DataFrame(table).T
    classes = np.asarray(result.agent_class)
    out.loc["n"] = [int((keep & (classes == c)).sum()) for c in out.columns]
    return out


def component_table(result: AuditResult, program: str, labelled: str | None = None) -> pd.DataFrame:
    """Share judged non-compliant per component of ``program`` (rows) and class (columns)."""
    keep = _kept(result, labelled)
    table = {comp: class_shares(result, result.scores(program, comp) < COMPLIANT_FROM, keep)
             for comp in result.program(program).components}
    return pd.DataFrame(table).T


def confusion_table(result: AuditResult) -> pd.DataFrame | None:
    """Per program and label (compliant / each violation kind): n, judged non-compliant (count, share).

    None without the simulator's labels. A scenario with several kinds counts under each.
    "violating: X" is the label (injected, or observed anywhere in the 11 s window); "X in
    the future" those whose violation the simulator's checker saw within the scored future,
    the only part a rule can judge.
    """
    if not result.settings.get("labelled"):
        return None
    groups: dict[str, np.ndarray] = {"compliant": np.asarray(result.labels) == "compliant"}
    for kind in sorted({k for ks in result.kinds for k in ks}):
        groups[f"violating: {kind}"] = np.array([kind in ks for ks in result.kinds])
    for kind in sorted({k for ks in result.future_kinds for k in ks}):
        groups[f"{kind} in the future"] = np.array([kind in ks for ks in result.future_kinds])
    rows = []
    for prog in result.programs:
        fails = result.scores(prog.name) < COMPLIANT_FROM
        for name, mask in groups.items():
            n = int(mask.sum())
            bad = int((fails & mask).sum())
            rows.append({"program": prog.name, "label": name, "n": n, "judged compliant": n - bad,
                         "judged non-compliant": bad, "share non-compliant": bad / n if n else np.nan})
    return pd.DataFrame(rows)


def _value(v: Any, s: int, t: int) -> float:
    return float(np.asarray(v.mean if isinstance(v, Normal) else v)[s, t])


def worst_cases(result: AuditResult, program: str, n: int = 5, labelled: str | None = "compliant") -> list[dict]:
    """The ``n`` lowest-scoring scenarios of ``program`` (of the labelled-compliant ones where labelled).

    Each: scenario, class, label, score, the least compliant step (0 = the first future step),
    P there, the atoms the program reads at that step and the components below 0.5 there.
    """
    prog = result.program(program)
    scores = result.scores(program)
    pool = np.arange(len(scores))
    if labelled and result.settings.get("labelled"):
        pool = pool[np.asarray(result.labels)[pool] == labelled]
    order = pool[np.lexsort((np.asarray(result.scenario_ids)[pool], scores[pool]))][:n]
    atoms = list(prog.program.target_atoms(prog.target))
    out = []
    for s in order:
        point = result.point[program][prog.target][s]
        t = int(point.argmin())
        failed = [c for c in prog.components if c != prog.target and result.point[program][c][s, t] < COMPLIANT_FROM]
        out.append({"scenario_id": result.scenario_ids[s], "scenario_dir": result.scenario_dirs[s],
                    "agent_class": result.agent_class[s], "label": result.labels[s],
                    "kinds": result.kinds[s], "score": float(scores[s]), "worst_step": t, "p": float(point[t]),
                    "state": {a: _value(result.sources[a], s, t) for a in atoms if a in result.sources},
                    "failed_components": failed})
    return out


def markdown(frame: pd.DataFrame, percent: bool = True, index: bool = True) -> str:
    """A small GitHub table (shares as percentages)."""
    def cell(v: Any) -> str:
        if isinstance(v, float | np.floating):
            if np.isnan(v):
                return "-"
            return f"{100 * v:.0f}%" if percent and 0 <= v <= 1 else f"{v:.3g}"
        return str(v)

    cols = list(frame.columns)
    head = ([""] if index else []) + [str(c) for c in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, row in frame.iterrows():
        counts = str(key) == "n"  # the class sizes under a table of shares
        cells = ([str(key)] if index else []) + [str(int(row[c])) if counts else cell(row[c]) for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
