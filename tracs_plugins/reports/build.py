"""``tracs report build``: the paper's figures and Table 1 for one or more runs, as files and one ``index.html``.

Writes into ``out``: ``table1.{md,csv,tex}`` (all runs), ``gate_rates.csv``, per figure a
PNG and its data as CSV (``fig3_tail_risk``, ``fig4_case_<id>``, ``fig5_class_kde``,
``fig6_learning_curves_<run>``, ``fig7_threshold_sweep_<run>``) and ``index.html``
showing all of them (see docs/report.md). Figures need only the results rows, except
Fig. 4 (scenario folders and the stored candidates) and Figs. 6-7 (a trust fit's folder);
what a run lacks is listed under the page's notes instead of being drawn.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tracs_plugins.pipeline.results import ScenarioResults
from tracs_plugins.pipeline.run_result import RunResult
from tracs_plugins.reports.figures import save_csv
from tracs_plugins.reports.run_data import ReportError, ReportRun, load_case_inputs
from tracs_plugins.reports.table1 import DEFAULT_METRICS, convention_line, table1_frame, write_table1
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["Report", "build_report", "log_report", "report_from_callback"]

log = logging.getLogger(__name__)


@dataclass
class Report:
    """What :func:`build_report` wrote: ``figures`` (dicts with key, title, png, csv, caption), tables, notes."""

    out: Path
    index: Path
    figures: list[dict[str, Any]] = field(default_factory=list)
    tables: dict[str, Path] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _gate_rates(runs: Sequence[ReportRun]) -> pd.DataFrame:
    rows = []
    for run in runs:
        cls = run.results["agent_class"].astype(str)
        fired = run.results["gate"].astype(np.float64) > 0
        for group in ["overall", *AGENT_CLASSES]:
            mask = np.ones(len(cls), bool) if group == "overall" else cls == group
            if mask.any():
                rows.append({"backbone": run.name, "group": group, "n": int(mask.sum()),
                             "gate_fired": int((fired & mask).sum()), "gate_share": float(fired[mask].mean())})
    return pd.DataFrame(rows)


def _fig3(runs: Sequence[ReportRun], out: Path, metric: str, frac: float, n_boot: int, seed: int) -> dict[str, Any]:
    from tracs_plugins.reports.tail_risk import plot_tail_risk_lowess, tail_risk_curve, tail_risk_points

    points = pd.concat([tail_risk_points(r, metric) for r in runs], ignore_index=True)
    curve = tail_risk_curve(points, frac=frac, n_boot=n_boot, seed=seed)
    png = plot_tail_risk_lowess(curve, out / "fig3_tail_risk.png", metric)
    save_csv(curve, out / "fig3_tail_risk.csv")
    save_csv(points, out / "fig3_tail_risk_points.csv")
    return {"key": "fig3_tail_risk", "title": "Fig. 3 - TraCS as a tail-risk treatment", "png": png,
            "csv": out / "fig3_tail_risk.csv",
            "caption": f"LOWESS (statsmodels, frac = {frac}, no robustifying iterations) of the per-scenario "
                       f"relative change of {metric} against the backbone-error percentile (rank of Base {metric}), "
                       f"with a 95 % bootstrap band ({n_boot} resamples); green where the smoothed mean improves, "
                       "red where it regresses. Per-scenario points: fig3_tail_risk_points.csv."}


def _fig5(runs: Sequence[ReportRun], out: Path, metric: str) -> dict[str, Any]:
    from tracs_plugins.reports.class_kde import class_kde, gated_changes, plot_class_kde

    inputs = pd.concat([gated_changes(r, metric) for r in runs], ignore_index=True)
    density, summary = class_kde(inputs)
    png = plot_class_kde(inputs, density, summary, out / "fig5_class_kde.png", [r.name for r in runs], metric)
    save_csv(density, out / "fig5_class_kde.csv")
    save_csv(inputs, out / "fig5_class_kde_inputs.csv")
    save_csv(summary, out / "fig5_class_kde_summary.csv")
    return {"key": "fig5_class_kde", "title": "Fig. 5 - impact per mode of mobility where the gate fired",
            "png": png, "csv": out / "fig5_class_kde.csv",
            "caption": f"Gaussian KDE (Scott bandwidth) of the per-scenario relative change of {metric} of the "
                       "scenarios with w_gate = 1, per class and backbone; green mass improves, red regresses, grey "
                       "is unchanged. Inputs: fig5_class_kde_inputs.csv; n, median and masses: "
                       "fig5_class_kde_summary.csv."}


def _class_intervals(runs: Sequence[ReportRun], out: Path, metric: str, seed: int) -> dict[str, Any]:
    from tracs_plugins.reports.draws import draw_changes, plot_class_intervals

    changes = {r.name: draw_changes(r.results, [metric], seed=seed) for r in runs}
    png = plot_class_intervals(changes, metric, out / "class_intervals.png")
    rows = [{"run": name, "group": g, **v} for name, c in changes.items() for g, v in c.get(metric, {}).items()]
    save_csv(pd.DataFrame(rows), out / "class_intervals.csv")
    return {"key": "class_intervals", "title": f"Table 1 per class, with intervals ({metric})", "png": png,
            "csv": out / "class_intervals.csv",
            "caption": f"Relative change of {metric} per class and overall, with a 95 % paired bootstrap interval "
                       "over the run's test scenarios (2,000 resamples, stratified by class; Base and +TraCS of the "
                       "same resampled scenarios). One draw: for intervals over draws run `tracs demo --repeats N` "
                       "(its draws/ folder)."}


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in str(text))


def fig4_stem(scenario_id: str, run_name: str, several: bool) -> str:
    """File stem of one case study: ``fig4_case_<id>``, with ``_<run>`` appended when the report has several runs."""
    stem = f"fig4_case_{_slug(scenario_id)}"
    return f"{stem}_{_slug(run_name)}" if several else stem


def _fig4(run: ReportRun, out: Path, scenarios: Sequence[str], metric: str, predictions: Any,
          notes: list[str], several: bool = False) -> list[dict[str, Any]]:
    from tracs_plugins.reports.case_study import compute_case, plot_case

    made = []
    forecasts, others = load_case_inputs(run, scenarios, predictions)
    present = set(run.results["scenario_id"].astype(str))
    for sid in scenarios:
        if sid not in present:
            notes.append(f"Fig. 4 {sid} ({run.name}): the run has no result for this scenario")
            continue
        if sid not in forecasts:
            notes.append(f"Fig. 4 {sid} ({run.name}): the run keeps no candidates for it (no submission.parquet, "
                         "prediction cache or in-memory predictions); run the callback with write_submission=True")
            continue
        if run.scenario_dir(sid) is None:
            notes.append(f"Fig. 4 {sid} ({run.name}): scenario folder not found (data root {run.data_root}); "
                         f"pass --data-root {run.name}=DIR")
            continue
        if run.info.get("other_agents") and sid not in others:
            notes.append(f"Fig. 4 {sid} ({run.name}): the run scored with the backbone's other-agent predictions, "
                         "which only a prediction cache keeps; recomputed with constant-velocity other agents "
                         "(the caption gives the difference to the stored scores)")
        case = compute_case(run, sid, forecasts[sid], metric, other_agents=others.get(sid))
        stem = fig4_stem(sid, run.name, several)
        png = plot_case(case, out / f"{stem}.png", run.name, metric)
        data = out / f"{stem}.csv"
        save_csv(case.modes, data)
        save_csv(case.states, out / f"{stem}_states.csv")
        save_csv(case.explanation, out / f"{stem}_explain.csv")
        made.append({"key": stem, "scenario_id": sid, "title": f"Fig. 4 - case study {sid} ({run.name})", "png": png,
                     "csv": data, "explain": case.explanation_lines,
                     "caption": f"Map (lanes by type, crossings, drivable area), the candidates coloured by their "
                                "TraCS score, the ground truth, mode probabilities before and after fusion, P(C) "
                                "per predicted state and the rule components' least compliant state (recomputed "
                                f"with TraCSScorer; largest difference to the stored TraCS score "
                                f"{case.max_score_difference:.1e}). Per-state data: {stem}_states.csv. Below: what "
                                "decided each candidate's score (`tracs rules explain`: its least compliant state, "
                                "the most probable violation there and the change that would flip the verdict "
                                f"P(C) >= 0.5); two states per candidate in {stem}_explain.csv."})
    return made


def build_report(
    runs: Sequence[ReportRun],
    out: str | Path,
    scenarios: Sequence[str] | None = None,
    n_cases: int = 2,
    metric: str = "bMinADE1",
    frac: float = 0.3,
    n_boot: int = 200,
    seed: int = 0,
    predictions: Any = None,
    title: str = "TraCS report",
) -> Report:
    """Write the report of ``runs`` into ``out``; Fig. 4 shows the same scenarios for every run.

    Args:
        runs: one :class:`ReportRun` per backbone (see :func:`~tracs_plugins.reports.run_data.load_run`).
        out: output folder (created).
        scenarios: Fig. 4 scenario ids (default: the ``n_cases`` worst Base scenarios of the first
            run), drawn for every run that has them (side by side in ``index.html``).
        metric: the metric of Figs. 3-5.
        frac, n_boot, seed: LOWESS span and bootstrap of Fig. 3.
        predictions: the first run's in-memory ``(scenario ids, track ids, trajectories, probabilities)``.
    """
    from tracs_plugins.reports.case_study import worst_scenarios
    from tracs_plugins.reports.html_page import write_index
    from tracs_plugins.reports.trust_figures import trust_figures

    if not runs:
        raise ReportError("Expected at least one run but got none")
    names = [r.name for r in runs]
    if len(set(names)) != len(names):
        raise ReportError(f"Expected distinct backbone names but got {names}; name them NAME=PATH")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    report = Report(out, out / "index.html")
    with_metric = [r for r in runs if r.result is not None and f"base_{metric}" in r.results.columns]
    if not with_metric:
        raise ReportError(f"no run has per-scenario {metric} (a split without ground truth?)")
    results = [r.result.renamed(r.name) for r in with_metric if r.result is not None]
    report.tables.update(write_table1(results, out))
    frame = table1_frame(results, DEFAULT_METRICS)
    conventions = {r.backbone: r.convention or "av2" for r in results}  # (said under Table 1)
    gates = _gate_rates(runs)
    save_csv(gates, out / "gate_rates.csv")
    report.tables["gate_rates"] = out / "gate_rates.csv"
    report.figures.append(_fig3(with_metric, out, metric, frac, n_boot, seed))
    chosen = list(scenarios) if scenarios else worst_scenarios(with_metric[0], n_cases, metric)
    several = len(runs) > 1
    cases: list[tuple[int, int, dict[str, Any]]] = []
    for i, run in enumerate(runs):  # the same scenarios per run: one backbone's candidates beside another's
        for fig in _fig4(run, out, chosen, metric, predictions if i == 0 else None, report.notes, several):
            cases.append((chosen.index(fig.pop("scenario_id")), i, fig))
    report.figures += [fig for _, _, fig in sorted(cases, key=lambda c: c[:2])]  # by scenario, then run
    report.figures.append(_fig5(with_metric, out, metric))
    report.figures.append(_class_intervals(with_metric, out, metric, seed))
    for run in runs:
        if run.trust_dir is None:
            report.notes.append(f"Figs. 6-7 ({run.name}): no trust fit folder known; pass --trust DIR")
            continue
        made = trust_figures(run.trust_dir, out, run.name)
        if not made:
            report.notes.append(f"Figs. 6-7 ({run.name}): {run.trust_dir} has no summary.json with "
                                "logs/fit/metrics.csv or sweep_test.csv")
        report.figures += made
    sources = [f"{r.name}: {r.results_dir}" for r in runs]
    write_index(out, title, frame, DEFAULT_METRICS, report.figures,
                [("Gate firing rate (share of scenarios with w > 0)", gates)], report.notes + sources,
                convention_line(conventions))
    log.info("report: %d figures, index %s", len(report.figures), report.index)
    return report


def log_report(loggers: Sequence[Any], report: Report, step: int = 0) -> int:
    """Every figure to every logger that takes pictures: ``log_image`` (wandb) or a TensorBoard ``add_figure``.

    Returns the number of (logger, figure) pairs logged.
    """
    logged = 0
    for lg in loggers:
        for fig in report.figures:
            key = f"tracs_report/{fig['key']}"
            if hasattr(lg, "log_image"):
                lg.log_image(key=key, images=[str(fig["png"])], caption=[str(fig["title"])])
                logged += 1
            elif hasattr(getattr(lg, "experiment", None), "add_figure"):
                lg.experiment.add_figure(key, _png_figure(Path(fig["png"])), global_step=step, close=True)
                logged += 1
    return logged


def _png_figure(path: Path) -> Any:
    """A matplotlib figure showing the PNG at its pixel size (TensorBoard stores figures, not files)."""
    import matplotlib.image as mpimg

    from tracs_plugins.reports.figures import new_figure

    pixels = mpimg.imread(path)
    fig, ax = new_figure(figsize=(pixels.shape[1] / 100.0, pixels.shape[0] / 100.0), dpi=100)
    ax.imshow(pixels)
    ax.set_axis_off()
    fig.subplots_adjust(0, 0, 1, 1)
    return fig


def report_from_callback(
    results_dir: str | Path,
    rows: ScenarioResults,
    result: RunResult,
    info: Mapping[str, Any],
    data_root: str | None,
    predictions: Any,
    loggers: Sequence[Any],
    step: int = 0,
    num_history_steps: int | None = None,
) -> Report:
    """``TraCSCallback(report=True)``'s end of test: the report of the run's rows and result (in memory, not
    read back from the files just written) into ``<folder>/report``, every figure logged to ``loggers``."""
    run = ReportRun(result.backbone, rows, Path(results_dir), result, dict(info),
                    data_root=Path(data_root) if data_root else None)
    if num_history_steps is not None:
        run.info["num_history_steps"] = int(num_history_steps)
    report = build_report([run], Path(results_dir) / "report", predictions=predictions)
    log_report(loggers, report, step)
    return report
