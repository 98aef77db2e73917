"""Fig. 4: case-study panels of single scenarios (map, candidates, probabilities, compliance, failed rules).

The run's results keep per mode only the TraCS score and the least compliant state's
P(C); the per-state compliance and the rule components are recomputed here for the chosen
scenarios with :class:`~tracs_plugins.scorer.TraCSScorer` from the scenario folder and the
stored candidates (the run's rules, StaR Map settings, eps and agent selection from its
``run_info.json``, and the backbone's other agents where the prediction cache keeps them).
The recomputed TraCS scores are compared with the stored ones and the largest difference is
written to the data file.

Components: for the shipped conjunction ``all.resin`` the seven programs it is made of
(its ``from configs/rules/<name>.resin`` lines), otherwise each rule file of the run. A
component *fails* on a candidate where its least compliant state has ``P(C) < 0.5``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tracs_plugins.reports.figures import new_figure, save_png
from tracs_plugins.reports.run_data import ReportRun
from tracs_plugins.reports.style import BETTER, UNCHANGED, WORSE, change_colour, relative_change_pct

__all__ = ["CaseStudy", "FAIL_BELOW", "draw_scene_map", "rule_components", "worst_scenarios", "compute_case", "plot_case"]

#: A component fails on a candidate when its least compliant state is below this P(C).
FAIL_BELOW = 0.5
_LANE_COLOURS = {"VEHICLE": "lightsteelblue", "BIKE": "plum", "BUS": "khaki"}
#: Candidates of equal score share a colour: each also has its own line style and marker.
_STYLES = ("-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1, 1, 1)))
_MARKERS = ("o", "s", "^", "v", "D", "P")


@dataclass
class CaseStudy:
    """One scenario's recomputed TraCS view (``modes``: one row per candidate; ``states``: one per state)."""

    scenario_id: str
    agent_class: str
    scene: object
    trajectories: np.ndarray
    modes: pd.DataFrame
    states: pd.DataFrame
    components: list[str]
    max_score_difference: float
    base_metric: float
    tracs_metric: float
    #: per mode its decisive states and atoms (:func:`tracs_plugins.explain.explanation_frame`)
    explanation: pd.DataFrame = field(default_factory=pd.DataFrame)
    #: one sentence per mode (:func:`tracs_plugins.explain.summary_lines`)
    explanation_lines: list[str] = field(default_factory=list)


def rule_components(rules: list[str]) -> dict[str, list[str]]:
    """``{component name: rule files}`` for the run's rules (see the module docstring)."""
    from tracs_plugins.resources import locate_rules, shipped_rules

    shipped = shipped_rules()
    out: dict[str, list[str]] = {}
    for rule in rules:
        path = Path(rule) if Path(rule).is_file() else locate_rules(rule)
        names = re.findall(r"from configs/rules/(\w+)\.resin", path.read_text(encoding="utf-8"))
        parts = [n for n in names if n in shipped]
        if parts:
            out.update({n: [str(shipped[n])] for n in parts})
        else:
            out[path.stem] = [str(path)]
    return out


def worst_scenarios(run: ReportRun, n: int, metric: str = "bMinADE1") -> list[str]:
    """The ``n`` scenario ids with the largest Base ``metric`` (ties: scenario id order)."""
    if f"base_{metric}" not in run.results.columns:
        return [str(s) for s in run.results["scenario_id"][:n]]
    base = run.results[f"base_{metric}"].astype(np.float64)
    order = np.lexsort((run.results["scenario_id"].astype(str), -np.nan_to_num(base, nan=-np.inf)))
    return [str(run.results["scenario_id"][i]) for i in order[:n]]


def _scorer_settings(run: ReportRun) -> dict[str, Any]:
    """The StaR Map settings, eps and agent selection the run's scores were made with (``run_info.json``;
    the defaults for runs that did not record them)."""
    from tracs_plugins.other_agents import agent_selection_from
    from tracs_plugins.scoring import DEFAULT_EPS

    info = run.info
    return {"starmap": info.get("starmap") or None, "eps": float(info.get("eps") or DEFAULT_EPS),
            "agent_selection": agent_selection_from(info.get("agent_selection"))}


def compute_case(run: ReportRun, scenario_id: str, trajectories: np.ndarray, metric: str = "bMinADE1",
                 num_history_steps: int | None = None, other_agents: Any = None) -> CaseStudy:
    """Recompute per-state compliance (whole program and per component) for one scenario's candidates.

    With the run's StaR Map settings, eps and agent selection (``run_info.json``) and, where the
    backbone predicted them, ``other_agents`` (one row of its ``OtherAgentsForecast``), so the
    recomputed scores are the run's own.
    """
    import torch

    from tracs_plugins.constants import AV2_DT, AV2_HISTORY_STEPS
    from tracs_plugins.contracts import Forecast
    from tracs_plugins.scene import load_scene
    from tracs_plugins.scorer import TraCSScorer

    folder = run.scenario_dir(scenario_id)
    if folder is None:
        raise FileNotFoundError(f"scenario {scenario_id}: no folder under data root {run.data_root}")
    i = int(np.flatnonzero(run.results["scenario_id"].astype(str) == scenario_id)[0])
    scene = load_scene(folder, int(num_history_steps or run.info.get("num_history_steps") or AV2_HISTORY_STEPS))
    rules = [str(r) for r in run.info.get("rules") or ["all"]]
    traj = np.asarray(trajectories, dtype=np.float64)
    p_base = np.asarray(run.results["p_base"][i], dtype=np.float64)
    forecast = Forecast([scenario_id], [str(run.results["track_id"][i])], torch.tensor([-1]),
                        torch.from_numpy(traj)[None], torch.from_numpy(p_base / p_base.sum())[None],
                        torch.zeros(1, 1), torch.zeros(1, 1), other_agents=other_agents)
    settings = _scorer_settings(run)

    def score(files: list[str]) -> Any:
        return TraCSScorer(files, **settings).score([scene], forecast)

    whole = score(rules)
    point = torch.as_tensor(whole.point_probability)[0].double().numpy()  # [K, T]
    symbolic = torch.as_tensor(whole.symbolic)[0].double().numpy()
    components = rule_components(rules)
    comp_min = {name: torch.as_tensor(score(files).point_probability)[0].double().numpy().min(axis=1)
                for name, files in components.items()}
    r = run.results
    k, t = point.shape
    modes = pd.DataFrame({
        "mode": np.arange(1, k + 1), "p_base": r["p_base"][i], "p_symbolic": r["p_symbolic"][i],
        "p_symbolic_recomputed": symbolic, "p_fused": r["p_fused"][i],
        "min_compliance": point.min(axis=1), "min_compliance_stored": r["min_point_probability"][i],
        **{f"min_compliance[{name}]": v for name, v in comp_min.items()},
        "failed_components": [";".join(n for n, v in comp_min.items() if v[m] < FAIL_BELOW) for m in range(k)],
    })
    dt = float(run.info.get("dt") or AV2_DT)
    states = pd.DataFrame({
        "mode": np.repeat(np.arange(1, k + 1), t), "step": np.tile(np.arange(1, t + 1), k),
        "time_s": np.tile(np.arange(1, t + 1) * dt, k), "x": traj[..., 0].reshape(-1),
        "y": traj[..., 1].reshape(-1), "compliance": point.reshape(-1),
    })
    has = f"base_{metric}" in r.columns
    explanation, lines = _explain(rules, settings, scene, forecast, point, symbolic, p_base, dt)
    return CaseStudy(scenario_id, str(r["agent_class"][i]), scene, traj, modes, states, list(components),
                     float(np.abs(symbolic - np.asarray(r["p_symbolic"][i], dtype=np.float64)).max()),
                     float(r[f"base_{metric}"][i]) if has else np.nan,
                     float(r[f"tracs_{metric}"][i]) if has else np.nan, explanation, lines)


def _explain(rules: list[str], settings: dict[str, Any], scene: Any, forecast: Any, point: np.ndarray,
             symbolic: np.ndarray, p_base: np.ndarray, dt: float) -> tuple[pd.DataFrame, list[str]]:
    """The decisive states and atoms of each candidate (``tracs rules explain``'s), from the scorer's own sources."""
    from tracs_plugins.explain import explain_trajectories, explanation_frame, summary_lines
    from tracs_plugins.scorer import TraCSScorer

    scorer = TraCSScorer(rules, **settings)
    sources = scorer.forecast_sources([scene], forecast)[0]
    modes = explain_trajectories(scorer.program, sources, point, scorer.eps, scorer.target, states=2, critical=3,
                                 dt=dt, scores=symbolic, p_base=p_base / p_base.sum())
    return explanation_frame(modes), summary_lines(modes)


def draw_scene_map(ax, scene) -> list:  # noqa: ANN001
    from matplotlib.patches import Patch, Polygon

    static = scene.static_map
    handles = []
    for area in getattr(static, "vector_drivable_areas", {}).values():
        ax.add_patch(Polygon(np.asarray(area.xyz)[:, :2], closed=True, facecolor="oldlace", edgecolor="tan", lw=0.6))
    handles.append(Patch(facecolor="oldlace", edgecolor="tan", label="drivable area"))
    seen = set()
    for lane in getattr(static, "vector_lane_segments", {}).values():
        kind = str(getattr(lane.lane_type, "value", lane.lane_type)).upper()
        colour = _LANE_COLOURS.get(kind, "lavender")
        ax.add_patch(Polygon(np.asarray(lane.polygon_boundary)[:, :2], closed=True, facecolor=colour,
                             edgecolor="slategray", lw=0.4, alpha=0.8))
        seen.add(kind)
    handles += [Patch(facecolor=_LANE_COLOURS.get(k, "lavender"), edgecolor="slategray", label=f"{k.lower()} lane")
                for k in sorted(seen)]
    crossings = list(getattr(static, "vector_pedestrian_crossings", {}).values())
    for pc in crossings:
        ax.add_patch(Polygon(np.asarray(pc.polygon)[:, :2], closed=True, facecolor="white", edgecolor="black",
                             hatch="||", lw=0.6))
    if crossings:
        handles.append(Patch(facecolor="white", edgecolor="black", hatch="||", label="pedestrian crossing"))
    return handles


def plot_case(case: CaseStudy, path: str | Path, run_name: str, metric: str = "bMinADE1") -> Path:
    """The panel: map + candidates (by TraCS score) + truth; probabilities; per-state P(C); failed components."""
    import matplotlib as mpl
    from matplotlib.lines import Line2D

    fig, _ = new_figure(figsize=(16.0, 9.0))
    fig.clf()
    grid = fig.add_gridspec(2, 3, width_ratios=[1.35, 1.0, 1.0], hspace=0.45, wspace=0.35)
    ax_map = fig.add_subplot(grid[:, 0])
    ax_p, ax_c, ax_h = fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[0, 2]), fig.add_subplot(grid[1, 1:])
    modes, k = case.modes, len(case.modes)
    score = modes["p_symbolic"].to_numpy(dtype=np.float64)
    cmap, norm = mpl.colormaps["viridis"], mpl.colors.Normalize(0.0, max(float(score.max()), 1e-9))
    colours = [cmap(norm(s)) for s in score]

    handles = draw_scene_map(ax_map, case.scene)
    hist = np.asarray(case.scene.focal_history, dtype=np.float64)
    future = np.asarray(case.scene.focal_future, dtype=np.float64)
    ax_map.plot(hist[:, 0], hist[:, 1], color="black", lw=2.0)
    handles.append(Line2D([], [], color="black", lw=2.0, label="focal history"))
    if np.isfinite(future).any():
        ax_map.plot(future[:, 0], future[:, 1], color="black", ls="--", lw=2.0)
        ax_map.plot(future[-1, 0], future[-1, 1], marker="*", color="black", ms=12, ls="none")
        handles.append(Line2D([], [], color="black", ls="--", marker="*", lw=2.0, label="ground truth"))
    for m in range(k):
        xy = case.trajectories[m]
        ax_map.plot(xy[:, 0], xy[:, 1], color=colours[m], lw=1.8, ls=_STYLES[m % 6], marker=_MARKERS[m % 6],
                    markevery=[len(xy) - 1], ms=5)
        ax_map.annotate(f"τ{m + 1}", xy[-1], fontsize=8, color="black", xytext=(3, 3), textcoords="offset points")
    handles.append(Line2D([], [], color=cmap(0.6), lw=1.8, label="candidate τk (colour: TraCS score)"))
    pts = np.concatenate([hist, case.trajectories.reshape(-1, 2)] + ([future] if np.isfinite(future).any() else []))
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.15 * float(max(hi - lo)) + 5.0
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(max(hi - lo)) + pad
    ax_map.set_xlim(centre[0] - half, centre[0] + half)
    ax_map.set_ylim(centre[1] - half, centre[1] + half)
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("x [m] (global frame)")
    ax_map.set_ylabel("y [m] (global frame)")
    ax_map.set_title("map, candidates and ground truth", fontsize=10)
    bar = fig.colorbar(mpl.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax_map, fraction=0.04, pad=0.02)
    bar.set_label("TraCS score of the candidate (eq. 3)")
    ax_map.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3,
                  frameon=False)

    x = np.arange(1, k + 1)
    ax_p.bar(x - 0.27, modes["p_base"], width=0.27, color="tab:blue", label="Base (backbone)")
    ax_p.bar(x, score, width=0.27, color="tab:purple", label="TraCS score")
    ax_p.bar(x + 0.27, modes["p_fused"], width=0.27, color="tab:orange", label="after fusion (+TraCS)")
    ax_p.set_xticks(x, [f"τ{m}" for m in x])
    ax_p.set_xlabel("candidate")
    ax_p.set_ylabel("probability [0-1]")
    ax_p.set_title("mode probabilities before and after fusion", fontsize=10)
    ax_p.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=3, frameon=False)

    st = case.states
    for m in range(k):
        s = st[st["mode"] == m + 1]
        ax_c.plot(s["time_s"], s["compliance"], color=colours[m], lw=1.4, ls=_STYLES[m % 6], marker=_MARKERS[m % 6],
                  markevery=(2 * m, 12), ms=4, label=f"τ{m + 1} (score {score[m]:.2f})")
    ax_c.axhline(FAIL_BELOW, color="black", ls=":", lw=0.8, label=f"P(C) = {FAIL_BELOW}")
    ax_c.set_ylim(-0.02, 1.02)
    ax_c.set_xlabel("prediction time [s]")
    ax_c.set_ylabel("P(C | x_t) [0-1]")
    ax_c.set_title("per-state compliance along each candidate", fontsize=10)
    ax_c.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=3, frameon=False)

    comp = np.stack([modes[f"min_compliance[{c}]"].to_numpy() for c in case.components], axis=1)
    image = ax_h.imshow(comp, cmap="viridis", vmin=0.0, vmax=1.0, aspect="auto")
    for (m, c), v in np.ndenumerate(comp):
        ax_h.text(c, m, f"{v:.2f}" + ("\nfailed" if v < FAIL_BELOW else ""), ha="center", va="center",
                  fontsize=7, color="white" if v < 0.5 else "black")
    ax_h.set_xticks(range(len(case.components)), case.components, rotation=20, fontsize=8)
    ax_h.set_yticks(range(k), [f"τ{m + 1}" for m in range(k)])
    ax_h.set_xlabel("rule component")
    ax_h.set_ylabel("candidate")
    ax_h.set_title(f"least compliant state per rule component (failed: P(C) < {FAIL_BELOW})", fontsize=10)
    fig.colorbar(image, ax=ax_h, fraction=0.03, pad=0.01).set_label("min over states of P(C) [0-1]")

    change = float(relative_change_pct(np.array([case.base_metric]), np.array([case.tracs_metric]))[0])
    status = {BETTER: "improved", WORSE: "regressed", UNCHANGED: "unchanged"}[change_colour(change)]
    title = (f"Fig. 4 - case study {case.scenario_id} ({run_name}, focal {case.agent_class}): {metric} "
             f"{case.base_metric:.3f} m -> {case.tracs_metric:.3f} m ({change:+.2f} %, {status})")
    fig.suptitle(title, fontsize=12)
    return save_png(fig, path)
