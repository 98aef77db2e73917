"""What a report reads from a run folder: per-scenario results, its name, trust run, scenes and forecasts.

A *run* is either the TraCS callback's output folder (``results.parquet``,
``result.json``, ``run_info.json``, ``table1.*``, optionally ``submission.parquet``)
or a ``tracs demo`` run folder (``test/tracs/`` is the callback's folder, ``trust/``
the trust fit, ``cache/test`` the prediction cache, ``demo_state.json`` the data root).
``NAME=PATH`` names the backbone; otherwise the name is Table 1's backbone column
(``table1.csv``), else the folder's name.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.errors import TracsError
from tracs_plugins.pipeline.results import ScenarioResults
from tracs_plugins.pipeline.run_result import RESULT_FILE, ResultError, RunResult

__all__ = ["ReportError", "ReportRun", "load_run", "load_case_inputs", "load_forecasts"]


class ReportError(TracsError, ValueError):
    """A run folder that does not hold what the report needs; the message names the file and the fix."""


@dataclass
class ReportRun:
    """One run (one backbone) of a report.

    Attributes:
        name: the backbone's label.
        results: the per-scenario rows (``results.parquet``).
        results_dir: the callback's output folder.
        result: the run's typed result (``result.json``; for a folder written before it existed, made from
            the rows and ``run_info.json`` by the same code the callback runs). None without ground truth.
        info: ``run_info.json`` (rules, theta, w, split, ...).
        trust_dir: the trust fit's folder (``summary.json``, ``sweep_test.csv``), if known.
        data_root: AV2-layout root of the scenes, if known.
        cache_dir: the prediction cache of the tested split, if known.
    """

    name: str
    results: ScenarioResults
    results_dir: Path
    result: RunResult | None = None
    info: dict[str, Any] = field(default_factory=dict)
    trust_dir: Path | None = None
    data_root: Path | None = None
    cache_dir: Path | None = None

    @property
    def split(self) -> str:
        return str(self.info.get("split") or "test")

    def scenario_dir(self, scenario_id: str) -> Path | None:
        """The scenario's folder under the data root (None when the root is unknown or lacks it)."""
        if self.data_root is None:
            return None
        for candidate in (self.data_root / self.split / scenario_id, self.data_root / scenario_id):
            if candidate.is_dir():
                return candidate
        return None


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ReportError(f"{path}: not readable JSON ({exc})") from exc
    return data if isinstance(data, dict) else {}


def _name_from_table(results_dir: Path) -> str | None:
    table = results_dir / "table1.csv"
    if not table.is_file():
        return None
    import pandas as pd

    try:
        names = pd.read_csv(table)["backbone"].dropna().astype(str).unique()
    except (OSError, ValueError, KeyError):
        return None
    return str(names[0]) if len(names) == 1 else None


def locate_recorded(recorded: str | Path, anchor: Path) -> Path:
    """A path a run recorded, found from any working directory.

    Runs record paths relative to the folder of the file that records them (``anchor``), or
    absolute where outside it (``files.recorded_path``): a relative one is under ``anchor``. An
    absolute one that is gone but runs through the folder ``anchor`` (or one above it) was
    created as (the run folder moved): the rest of it under that folder now. Runs recorded
    before this recorded paths as they were given (``runs/demo-x/data``, relative to where the
    run started): those are tried from here, through the run folder's name and against
    ``anchor``'s parent folders, nearest first. Not found: as recorded.
    """
    path = Path(recorded)
    if not path.is_absolute() and (anchor / path).exists():
        return anchor / path
    if path.exists():
        return path
    for base in (anchor, *anchor.parents):
        if base.name in path.parts:
            rest = path.parts[len(path.parts) - 1 - path.parts[::-1].index(base.name) + 1:]
            candidate = base.joinpath(*rest)
            if candidate.exists():
                return candidate
    if not path.is_absolute():
        for base in anchor.parents:
            if (base / path).exists():
                return base / path
    return path


def _result(results_dir: Path, rows: ScenarioResults, info: Mapping[str, Any], name: str) -> RunResult | None:
    try:
        if (results_dir / RESULT_FILE).is_file():
            result = RunResult.read(results_dir / RESULT_FILE).renamed(name)
            return result if result.metrics else None
        if not rows.metric_names:
            return None
        return RunResult.from_rows(rows, name, convention=info.get("metric_convention"), theta=info.get("theta"),
                                   w=info.get("w"), split=info.get("split"))
    except ResultError as exc:
        raise ReportError(str(exc)) from exc


def load_run(
    spec: str | Path,
    name: str | None = None,
    trust_dir: str | Path | None = None,
    data_root: str | Path | None = None,
) -> ReportRun:
    """A :class:`ReportRun` from a callback output folder or a ``tracs demo`` run folder (``NAME=PATH`` too)."""
    text = str(spec)
    label, sep, rest = text.partition("=")
    if sep and not Path(text).exists():
        name, text = name or label, rest
    path = Path(text)
    demo_root: Path | None = None
    if (path / "results.parquet").is_file():
        results_dir = path
    elif (path / "test" / "tracs" / "results.parquet").is_file():
        results_dir, demo_root = path / "test" / "tracs", path
    else:
        raise ReportError(
            f"{path}: no results.parquet here nor in test/tracs/; pass the TraCS callback's output folder "
            "(`output_dir`, default <log_dir>/tracs) or a `tracs demo` run folder"
        )
    results = ScenarioResults.read_parquet(results_dir / "results.parquet")
    if not len(results):
        raise ReportError(f"{results_dir / 'results.parquet'}: no scenarios")
    info = _read_json(results_dir / "run_info.json") if (results_dir / "run_info.json").is_file() else {}
    label = name or _name_from_table(results_dir) or (demo_root or results_dir).name
    run = ReportRun(label, results, results_dir, _result(results_dir, results, info, label), info)
    if demo_root is not None:
        if (demo_root / "trust" / "summary.json").is_file():
            run.trust_dir = demo_root / "trust"
        state_file = demo_root / "demo_state.json"
        state = _read_json(state_file).get("stages", {}) if state_file.is_file() else {}
        root = (state.get("data") or {}).get("root")
        if root:
            run.data_root = locate_recorded(root, demo_root.resolve())
            if not run.data_root.exists() and (demo_root / "data").is_dir():  # the demo writes it there
                run.data_root = demo_root / "data"
        cache = demo_root / "cache" / run.split
        if (cache / "manifest.json").is_file():
            run.cache_dir = cache
    if trust_dir is not None:
        run.trust_dir = Path(trust_dir)
    if data_root is not None:
        run.data_root = Path(data_root)
    elif run.data_root is None and info.get("data_root"):
        run.data_root = locate_recorded(str(info["data_root"]), results_dir.resolve())
    return run


def _from_submission(path: Path, rows: Mapping[str, int], results: ScenarioResults) -> dict[str, np.ndarray]:
    """Trajectories in the run's mode order from an AV2 submission (which stores modes by probability).

    Each stored mode is matched to the unused mode of the results row with the nearest fused
    probability; the submission keeps that probability in float32.
    """
    from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

    submission = ChallengeSubmission.from_parquet(path)
    out: dict[str, np.ndarray] = {}
    for sid, i in rows.items():
        if sid not in submission.predictions:
            continue
        probs, tracks = submission.predictions[sid]
        traj = np.asarray(tracks.get(str(results["track_id"][i]), next(iter(tracks.values()))), dtype=np.float64)
        fused = np.asarray(results["p_fused"][i], dtype=np.float64)
        fused = fused / fused.sum()
        ordered = np.empty_like(traj)
        free = list(range(len(fused)))
        for j, p in enumerate(np.asarray(probs, dtype=np.float64)):
            k = min(free, key=lambda m: abs(fused[m] - p))
            free.remove(k)
            ordered[k] = traj[j]
        out[sid] = ordered
    return out


def load_case_inputs(
    run: ReportRun, scenario_ids: Sequence[str], predictions: Any = None
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """What Fig. 4 needs per scenario: ``{id: [K, T, 2]}`` candidates (global frame, the results'
    mode order) and ``{id: OtherAgentsForecast}`` (one row) of the backbone's other agents.

    Candidates, first source that has the scenario wins: ``predictions`` (the callback's
    gathered ``(scenario ids, track ids, trajectories, probabilities)``), the run's
    prediction cache, its ``submission.parquet``. Other agents only a prediction cache
    keeps, and only runs that scored with them (``run_info.json``'s ``other_agents``) are
    looked up. The cache is read at most once. Scenarios no source holds are left out.
    """
    index = {str(s): i for i, s in enumerate(run.results["scenario_id"])}
    wanted = {s: index[s] for s in scenario_ids if s in index}
    out: dict[str, np.ndarray] = {}
    others: dict[str, Any] = {}
    if predictions is not None:
        sids, _, traj, _ = predictions
        pos = {str(s): i for i, s in enumerate(sids)}
        out.update({s: np.asarray(traj[pos[s]], dtype=np.float64) for s in wanted if s in pos})
    missing = {s: i for s, i in wanted.items() if s not in out}
    if run.cache_dir is not None and (missing or run.info.get("other_agents")):
        from tracs_plugins.cache import load_cache

        forecast = load_cache(run.cache_dir).forecast
        pos = {str(s): i for i, s in enumerate(forecast.scenario_id)}
        traj = forecast.trajectories
        out.update({s: traj[pos[s]].double().numpy() for s in missing if s in pos})
        missing = {s: i for s, i in missing.items() if s not in out}
        if forecast.other_agents is not None:
            others = {s: forecast.rows(pos[s], pos[s] + 1).other_agents for s in wanted if s in pos}
    if missing and (run.results_dir / "submission.parquet").is_file():
        out.update(_from_submission(run.results_dir / "submission.parquet", missing, run.results))
    return out, others


def load_forecasts(
    run: ReportRun, scenario_ids: Sequence[str], predictions: Any = None
) -> dict[str, np.ndarray]:
    """``{scenario_id: [K, T, 2]}`` candidate trajectories (see :func:`load_case_inputs`)."""
    return load_case_inputs(run, scenario_ids, predictions)[0]
