"""The audit as text (what the CLI prints) and as files (CSV rows, JSON, Markdown, PNG worst cases)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tracs_plugins.audit.run import COMPLIANT_FROM, AuditResult
from tracs_plugins.audit.tables import (
    class_program_table,
    class_shares,
    component_table,
    confusion_table,
    markdown,
    worst_cases,
)
from tracs_plugins.files import atomic_write_text

__all__ = ["KNOWN_DISAGREEMENTS", "render", "write_outputs", "summary"]


def _header(result: AuditResult) -> str:
    s = result.settings
    labelled = "the simulator's labels: yes" if s.get("labelled") else "no simulator labels (e.g. real AV2)"
    sel = s.get("agent_selection")
    selection = "" if s["others"] != "truth" else (
        " (every agent)" if not sel else
        f" (moving > {sel['min_speed']:g} m/s, within {sel['max_distance']:g} m, at most {sel['max_agents']})")
    return (f"Audit of the recorded focal futures of {len(result.scenario_ids)} scenarios ({s['root']}, split "
            f"{s['split']}); other agents: {s['others']}{selection}; eps {s['eps']:g}; {labelled}.\n"
            f"A future is judged non-compliant when its eq. 3 score (geometric mean of P(C) over its "
            f"states) is below {COMPLIANT_FROM}. Shares below are of the scenarios of each focal class.")


def _case_line(case: dict[str, Any]) -> str:
    state = ", ".join(f"{k}={v:.3g}" for k, v in case["state"].items())
    failed = ", ".join(case["failed_components"]) or "-"
    kinds = f" [{';'.join(case['kinds'])}]" if case["kinds"] else ""
    return (f"  {case['scenario_id']} ({case['agent_class']}, {case['label']}{kinds}): score {case['score']:.3f}, "
            f"least P(C) {case['p']:.3f} at future step {case['worst_step'] + 1}; failing there: {failed}; "
            f"state: {state}")


#: Disagreements between the simulator's labels and a shipped rule whose cause was measured (docs/sim.md,
#: "Against the rules"): component -> what the audit of the default benchmark found.
KNOWN_DISAGREEMENTS: dict[str, str] = {
    "no_sharp_turn": "a 12 m bus body turning 90 degrees inside a junction: even at SUMO's comfortable turn "
                     "speed (sqrt(2 m/s^2 * r), 10 m corners) the body's yaw rate passes 0.4 rad/s for 0.3 s or "
                     "more in some turns (0.4 rad/s is a 3.9 s quarter turn)",
    "no_hard_accel": "a bus body leaving a tight turn: its centre cuts the corner and then regains the front's "
                     "speed, above 5 (km/h)/s for a few steps although SUMO's bus accelerates at 1.2 m/s^2 "
                     "(4.3 (km/h)/s)",
    "use_bus_lane": "a bus-lane connector inside the junction (joining a general and a bus lane, typed BUS as "
                    "AV2 does) lies within 5 m before the bus is over the intersection",
    "cyclist_lane_ok": "a bike-lane connector inside the junction (joining a general and a bike lane, typed "
                       "BIKE as AV2 does) lies within 5 m before the cyclist is over the intersection, or just "
                       "behind it after",
    "safe_distance": "a moving vehicle in the next lane is one lane width (3.2 m) away: 'no vehicle within 5 m "
                     "in any direction' cannot hold beside multi-lane traffic",
}


def _known(result: AuditResult) -> list[str]:
    """The measured causes of the components that fail agents the simulator labels compliant (over 5%)."""
    if not result.settings.get("labelled"):
        return []
    ok = np.asarray(result.labels) == "compliant"
    lines = []
    for prog in result.programs:
        for comp, why in KNOWN_DISAGREEMENTS.items():
            if comp not in prog.components:
                continue
            shares = class_shares(result, result.scores(prog.name, comp) < COMPLIANT_FROM, ok)
            over = {c: v for c, v in shares.items() if v > 0.05}  # NaN (no compliant agent of c) drops out
            worst = [f"{c} {100 * v:.0f}%" for c, v in sorted(over.items(), key=lambda kv: -kv[1])]
            if worst:
                lines.append(f"  {prog.name}/{comp} (labelled-compliant agents judged non-compliant: "
                             f"{', '.join(worst)}): {why}")
    return lines


def render(result: AuditResult, worst: int = 5) -> str:
    """Every table, as GitHub Markdown (readable in a terminal)."""
    parts = [_header(result), "", "## Judged non-compliant, all scenarios", "", markdown(class_program_table(result))]
    labelled = bool(result.settings.get("labelled"))
    if labelled:
        parts += ["", "## Judged non-compliant, scenarios the simulator labels compliant", "",
                  markdown(class_program_table(result, "compliant"))]
    for prog in result.programs:
        parts += ["", f"## {prog.name}: components (share judged non-compliant"
                  + (", labelled compliant)" if labelled else ")"), "",
                  markdown(component_table(result, prog.name, "compliant" if labelled else None))]
    confusion = confusion_table(result)
    if confusion is not None:
        parts += ["", "## The simulator's labels vs the rules' verdicts", "",
                  markdown(confusion.set_index(["program", "label"]).reset_index(), index=False)]
    known = _known(result)
    if known:
        parts += ["", "## Known disagreements (causes measured on the default benchmark: docs/sim.md, "
                  "'Against the rules')", *known]
    for prog in result.programs:
        cases = worst_cases(result, prog.name, worst)
        parts += ["", f"## {prog.name}: worst {len(cases)}" + (" labelled compliant" if labelled else ""),
                  *[_case_line(c) for c in cases]]
    return "\n".join(parts)


def _jsonable(frame: pd.DataFrame | None) -> Any:
    if frame is None:
        return None
    return json.loads(frame.to_json(orient="split", double_precision=6))


def summary(result: AuditResult, worst: int = 5) -> dict[str, Any]:
    """Settings and every table, JSON-ready."""
    labelled = "compliant" if result.settings.get("labelled") else None
    return {
        "settings": result.settings,
        "num_scenarios": len(result.scenario_ids),
        "compliant_from": COMPLIANT_FROM,
        "class_program": _jsonable(class_program_table(result)),
        "class_program_labelled_compliant": _jsonable(class_program_table(result, "compliant")) if labelled else None,
        "components": {p.name: _jsonable(component_table(result, p.name, labelled)) for p in result.programs},
        "confusion": _jsonable(confusion_table(result)),
        "worst": {p.name: worst_cases(result, p.name, worst) for p in result.programs},
    }


def write_outputs(result: AuditResult, out: Path, worst: int = 5, pictures: int = 3) -> list[Path]:
    """``audit_rows.csv``, ``audit.json``, ``audit.md`` and ``worst_<program>_<i>.png`` under ``out``."""
    from tracs_plugins.audit.figures import plot_worst_case

    out.mkdir(parents=True, exist_ok=True)
    rows = pd.DataFrame(list(result.rows()))
    written = [out / "audit_rows.csv", out / "audit.json", out / "audit.md"]
    atomic_write_text(written[0], rows.to_csv(index=False))
    atomic_write_text(written[1], json.dumps(summary(result, worst), indent=1, default=_default))
    atomic_write_text(written[2], render(result, worst) + "\n")
    for prog in result.programs:
        for i, case in enumerate(worst_cases(result, prog.name, pictures)):
            written.append(plot_worst_case(result, prog.name, case, out / f"worst_{prog.name}_{i + 1}.png"))
    return written


def _default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
