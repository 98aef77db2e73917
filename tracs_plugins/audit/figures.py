"""Pictures of the audit's worst cases: where the recorded future leaves compliance, and which clause says so."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from tracs_plugins.audit.run import COMPLIANT_FROM, AuditResult
from tracs_plugins.reports.case_study import draw_scene_map
from tracs_plugins.reports.figures import new_figure, save_png

__all__ = ["plot_worst_case"]

#: Components drawn besides the target: those whose P(C) dips below this somewhere.
SHOWN_BELOW = 0.9


def plot_worst_case(result: AuditResult, program: str, case: dict, path: str | Path) -> Path:
    """Map, focal history and recorded future coloured by P(C); P(C) per component over the future."""
    import matplotlib as mpl

    from tracs_plugins.scene import load_scene

    prog = result.program(program)
    s = result.scenario_ids.index(case["scenario_id"])
    scene = load_scene(case["scenario_dir"], int(result.settings.get("num_history_steps", 50)))
    history, future = np.asarray(scene.focal_history), np.asarray(scene.focal_future)
    point = result.point[program][prog.target][s]
    fig, (ax_map, ax_p) = new_figure(1, 2, figsize=(12, 5), gridspec_kw={"width_ratios": [1.1, 1]})
    handles = draw_scene_map(ax_map, scene)
    ax_map.plot(history[:, 0], history[:, 1], color="black", lw=1.5, label="history")
    norm = mpl.colors.Normalize(0, 1)
    sc = ax_map.scatter(future[:, 0], future[:, 1], c=point, cmap="RdYlGn", norm=norm, s=14, zorder=5,
                        label="recorded future, P(C)")
    t = case["worst_step"]
    ax_map.scatter([future[t, 0]], [future[t, 1]], marker="x", color="black", s=60, zorder=6,
                   label=f"least compliant state (step {t + 1})")
    span = np.concatenate([history, future])
    centre, half = span.mean(axis=0), max(20.0, 0.6 * float(np.ptp(span, axis=0).max()))
    ax_map.set_xlim(centre[0] - half, centre[0] + half)
    ax_map.set_ylim(centre[1] - half, centre[1] + half)
    ax_map.set_aspect("equal")
    fig.colorbar(sc, ax=ax_map, fraction=0.04, pad=0.02, label=f"P({prog.target})")
    fig.subplots_adjust(wspace=0.35)
    ax_map.legend(handles=[*ax_map.get_legend_handles_labels()[0], *handles], fontsize=6, loc="upper left",
                  framealpha=0.7)
    ax_map.set_title(f"{case['scenario_id']} ({case['agent_class']}, {case['label']})", fontsize=9)
    steps = np.arange(1, point.shape[0] + 1)
    for comp in prog.components:
        values = result.point[program][comp][s]
        if comp == prog.target or values.min() < SHOWN_BELOW:
            ax_p.plot(steps, values, lw=2.5 if comp == prog.target else 1.2, label=comp)
    ax_p.axhline(COMPLIANT_FROM, color="grey", ls=":", lw=1)
    ax_p.set_ylim(-0.02, 1.02)
    ax_p.set_xlabel("future step (10 Hz)")
    ax_p.set_ylabel("P(C)")
    ax_p.set_title(f"{program}: score {case['score']:.3f}; components that dip below {SHOWN_BELOW}", fontsize=9)
    ax_p.legend(fontsize=7)
    state = ", ".join(f"{k}={v:.3g}" for k, v in case["state"].items())
    fig.text(0.01, -0.06, textwrap.fill(f"state at step {t + 1}: {state}", 200), fontsize=6, va="top")
    return save_png(fig, path)
