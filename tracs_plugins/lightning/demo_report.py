"""What ``tracs demo`` prints when its stages are done: Table 1, the second program beside the
first, where the files are, and the changes over ``--repeats`` draws with their intervals."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from tracs_plugins.files import atomic_write_text
from tracs_plugins.lightning.demo_config import STAGES
from tracs_plugins.lightning.demo_state import DemoError, DemoState
from tracs_plugins.metrics.change import relative_change_pct
from tracs_plugins.pipeline.run_result import RESULT_FILE, RunResult
from tracs_plugins.reports.run_data import load_run
from tracs_plugins.reports.table1 import DEFAULT_METRICS, POINT_METRICS
from tracs_plugins.reports.table1_format import NEGLIGIBLE_PCT

__all__ = ["compare_table", "report", "report_draws", "summary_table"]

_COMPARE_GROUPS = ("overall", "balanced", "vehicle", "bus", "cyclist", "motorcyclist", "pedestrian")


def compare_table(results: dict[str, Any], metric: str = "bMinADE1") -> str:
    """Markdown: ``metric`` per class, Base and each program ungated / gated (relative change in %)."""
    labels = list(results.get("labels") or results["metrics"])
    head = "| group | Base | " + " | ".join(f"{lb} ungated | {lb} gated" for lb in labels) + " |"
    rates = ", ".join(f"{lb} {100 * results.get('gate_rate', {}).get(lb, float('nan')):.0f}%" for lb in labels)
    lines = [f"{metric}, metric convention `{results['metric_convention']}`; gate (theta = "
             f"{results['theta']}) fitted on the `{labels[0]}` program's scores and applied to both "
             f"(fired on: {rates})", "",
             head, "|" + "---|" * (2 + 2 * len(labels))]
    first = results["metrics"][labels[0]]["base"]
    for g in _COMPARE_GROUPS:
        base = first.get(f"{metric}/{g}")
        if base is None or base != base:  # absent class: NaN
            continue
        cells = [f"{base:.4f}"]
        for lb in labels:
            for arm in ("ungated", "gated"):
                v = results["metrics"][lb][arm][f"{metric}/{g}"]
                change = relative_change_pct(base, v)
                cells.append(f"{v:.4f} (±0.0%)" if abs(change) < NEGLIGIBLE_PCT else f"{v:.4f} ({change:+.1f}%)")
        lines.append(f"| {g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# -- reporting -----------------------------------------------------------------------------
_TABLE_METRICS = (*DEFAULT_METRICS, *POINT_METRICS)
_GROUPS = ("overall", "balanced", "bus", "cyclist", "motorcyclist", "pedestrian", "vehicle")


def summary_table(result: RunResult) -> str:
    """Base vs +TraCS per group (relative change in %), as a Markdown table of the run's result."""
    metrics = [m for m in _TABLE_METRICS if m in result.metrics]
    head = "| Mode | n | " + " | ".join(f"{m} Base | {m} +TraCS" for m in metrics) + " |"
    lines = [head, "|" + "---|" * (2 + 2 * len(metrics))]
    for g in _GROUPS:
        n = result.count(g)
        if g != "balanced" and not n:
            continue
        cells = []
        for m in metrics:
            base, tracs, d = result.value("base", m, g), result.value("tracs", m, g), result.change_pct(m, g)
            cells += [f"{base:.4f}", f"{tracs:.4f} ({d:+.1f}%)" if d == d else f"{tracs:.4f}"]
        lines.append(f"| {g} | {'' if n != n else int(n)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def report(run_dir: Path, state: DemoState, started: float) -> str:
    out = Path(state.done("test")["output_dir"])
    # the run's one result file; a run folder from before result.json existed: made from its rows
    result = RunResult.read(out / RESULT_FILE) if (out / RESULT_FILE).is_file() else load_run(out).result
    if result is None:
        raise DemoError(f"{out}: the test stage wrote no metrics (a split without ground truth?); re-run its stage")
    table_md = out / "table1.md"
    text = [f"\nTraCS demo: {int(result.count('overall'))} test scenarios, "
            f"trust gate theta = {state.done('trust').get('theta')}, "
            f"gate fired on {100 * (result.gate_rate.get('overall') or 0):.0f}% of them\n"]
    text.append(table_md.read_text(encoding="utf-8") if table_md.exists() else summary_table(result))
    text.append("\nminADE6/minFDE6/MR6 cannot move: re-weighting changes probabilities, not trajectories.")
    if not table_md.exists():  # table1.md states the convention itself
        text.append(f"metric convention: {result.convention or 'av2'}")
    compare = state.done("compare")
    if compare and compare.get("output") and Path(compare["output"]).exists():
        results = json.loads(Path(compare["output"]).read_text(encoding="utf-8"))
        text.append("\nSecond program on the same cached test predictions (re-scored only):\n")
        text.append(compare_table(results))
    stage_times = ", ".join(f"{s} {state.done(s).get('seconds', 0):.0f}s" for s in STAGES if state.done(s))
    text.append(f"\nstages: {stage_times}; this invocation {time.time() - started:.0f}s")
    pictures = sorted((out / "plots").glob("*.png")) + sorted((run_dir / "trust").glob("*.png"))
    text.append(f"\nrun folder:      {run_dir}")
    text.append(f"results:         {out / 'results.parquet'} (one row per scenario)")
    text.append(f"result:          {out / RESULT_FILE}, {out / 'metrics.csv'}")
    for p in sorted(out.glob("table1.*")):
        text.append(f"table 1:         {p}")
    if (out / "submission.parquet").exists():
        text.append(f"AV2 submission:  {out / 'submission.parquet'}")
    for p in pictures:
        text.append(f"picture:         {p}")
    wandb_dirs = sorted((run_dir / "logs").rglob("offline-run-*"))
    if wandb_dirs:
        text.append(f"wandb (offline): {wandb_dirs[-1]}  (upload: wandb sync {wandb_dirs[-1]})")
    return "\n".join(text)


def report_draws(run_dir: Path, draws: list[tuple[Path, DemoState]], started: float) -> str:
    """Table 1's changes over the draws with intervals (``<run>/draws/``: JSON, Markdown, one PNG per metric)."""
    from tracs_plugins.pipeline.results import ScenarioResults
    from tracs_plugins.reports.draws import DRAW_METRICS, combine_draws, draw_changes, draws_table, plot_draws

    per_draw = []
    for i, (_, state) in enumerate(draws):
        results = ScenarioResults.read_parquet(Path(state.done("test")["output_dir"]) / "results.parquet")
        per_draw.append(draw_changes(results, seed=i))
    combined = combine_draws(per_draw)
    out = run_dir / "draws"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "draws.json", json.dumps({"draws": [str(d) for d, _ in draws], "per_draw": per_draw,
                                                      "combined": combined}, indent=1, default=float) + "\n")
    table = draws_table(combined)
    atomic_write_text(out / "draws.md", table + "\n")
    pictures = [plot_draws(combined, m, out / f"draws_{m}.png") for m in DRAW_METRICS if m in combined]
    lines = [f"\nTraCS demo over {len(draws)} draws (seeds + 0..{len(draws) - 1}):\n", table,
             f"\nthis invocation {time.time() - started:.0f}s", f"draws:           {out / 'draws.json'}, {out / 'draws.md'}"]
    lines += [f"picture:         {p}" for p in pictures]
    lines += [f"draw {i + 1}:          {d}" for i, (d, _) in enumerate(draws)]
    return "\n".join(lines)
