"""TraCS symbolic scores for every scenario of a prediction cache, cached beside it.

Scoring needs the scenes (map + focal history), so it is the slow part of a trust fit.
It runs on the project's one scoring pool (:mod:`tracs_plugins.pipeline.scoring_pool`,
inline or in worker processes), with the scenes loaded as the prediction cache's data
module loaded them (its ``num_history_steps``, recorded in the cache manifest). The
result is written atomically to ``<cache_dir>/symbolic_<key>.pt`` where ``key`` hashes
the rule files' text, the StaR Map settings, the history length, the agent selection,
whether the cache holds other agents' predictions and the cache's scenario ids: a re-run
with the same inputs loads it, a change to any of them recomputes.

When the backbone predicted the other agents (``Forecast.other_agents``, kept in the
prediction cache), the StaR Map sees them, filtered by ``spec.agent_selection``, exactly
as ``TraCSCallback`` does at test time; otherwise the other agents are extrapolated at
constant velocity, as there.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import shutil
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from tracs_plugins.cache import CachedPredictions, load_cache
from tracs_plugins.contracts import Forecast
from tracs_plugins.files import atomic_write_bytes
from tracs_plugins.pipeline.scoring_pool import ScoringPool, ScoringSpec, SymbolicBatch
from tracs_plugins.starmap import StarMapConfig
from tracs_plugins.trust.features import TrustInputError
from tracs_plugins.trust.inputs import SymbolicScores, load_symbolic_file

__all__ = ["scene_dir", "symbolic_cache_key", "compute_symbolic", "cached_symbolic"]

log = logging.getLogger(__name__)


def scene_dir(data_root: str | Path, split: str | None, scenario_id: str) -> Path:
    """``<root>/<split>/<id>`` (AV2 layout), or ``<root>/<id>`` when ``root`` is a split folder."""
    root = Path(data_root)
    candidates = ([root / split / scenario_id] if split else []) + [root / scenario_id]
    for c in candidates:
        if c.is_dir():
            return c
    raise TrustInputError(
        f"scenario {scenario_id!r}: no folder {' or '.join(str(c) for c in candidates)}; "
        "pass the data root that the prediction cache was made from (--data-root, --*-split)"
    )


def _rules_text(rules: Sequence[str]) -> str:
    parts = []
    for p in map(Path, rules):
        try:
            parts.append(f"{p.name}\n{p.read_text(encoding='utf-8')}")
        except OSError as exc:
            raise TrustInputError(f"{p}: cannot read the rules file ({exc})") from exc
    return "\n\x00\n".join(parts)


def symbolic_cache_key(spec: ScoringSpec, scenario_ids: Sequence[str], other_agents: bool = False) -> str:
    """16 hex digits identifying (rules text, StaR Map settings, eps, history length, agent
    selection, whether the cache has other agents' predictions (``other_agents``), scenario ids)."""
    settings = {
        "starmap": asdict(spec.starmap or StarMapConfig()),
        "eps": spec.eps,
        "num_history_steps": spec.num_history_steps,
        "agent_selection": None if spec.agent_selection is None else asdict(spec.agent_selection),
        "other_agents": bool(other_agents),
    }
    h = hashlib.sha256()
    h.update(_rules_text(spec.rules).encode("utf-8"))
    h.update(json.dumps(settings, sort_keys=True, default=str).encode("utf-8"))
    h.update("\n".join(scenario_ids).encode("utf-8"))
    return h.hexdigest()[:16]


def _save(path: Path, data: dict[str, Any]) -> None:
    buffer = io.BytesIO()
    torch.save(data, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def compute_symbolic(
    cached: CachedPredictions,
    data_root: str | Path,
    split: str | None,
    spec: ScoringSpec,
    batch_size: int = 32,
    workers: int = 0,
    partial_dir: str | Path | None = None,
) -> SymbolicScores:
    """Score every cached scenario with TraCS, ``batch_size`` scenes per pool job.

    Args:
        spec: rules, StaR Map settings, eps, the scenes' history length and the agent
            selection applied to the cache's other-agent predictions (if it has them).
        workers: scoring processes (0: in this process).
        partial_dir: if given, each finished chunk is written there atomically and
            skipped on a re-run, so an interrupted scoring resumes where it stopped.
    """
    fc = cached.forecast  # other_agents included: rows() slices them with the rest
    starts = list(range(0, fc.batch_size, batch_size))
    partial = None if partial_dir is None else Path(partial_dir)
    results: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
    todo: list[tuple[int, list[Path], Forecast, Path | None]] = []
    for i, start in enumerate(starts):
        part = None if partial is None else partial / f"part_{i:05d}.pt"
        if part is not None and part.is_file():
            data = torch.load(part, map_location="cpu", weights_only=True)
            if list(data["scenario_id"]) == fc.scenario_id[start : start + batch_size]:
                results[i] = (data["symbolic"], data["origin"])
                continue
        rows = fc.rows(start, min(start + batch_size, fc.batch_size))
        todo.append((i, [scene_dir(data_root, split, sid) for sid in rows.scenario_id], rows, part))
    if results:
        log.info("TraCS scores: resuming, %d of %d chunks already done", len(results), len(starts))

    def finish(i: int, batch: SymbolicBatch, forecast: Forecast, part: Path | None) -> None:
        value = (torch.from_numpy(batch.symbolic).float(), torch.from_numpy(batch.origin))
        results[i] = value
        if part is not None:
            _save(part, {"scenario_id": forecast.scenario_id, "symbolic": value[0], "origin": value[1]})
        log.info("TraCS scores: %d / %d chunks", len(results), len(starts))

    with ScoringPool(spec, workers if len(todo) > 1 else 0) as pool:
        batches = pool.score_in_order((forecast, dirs) for _, dirs, forecast, _ in todo)
        for (i, _, forecast, part), batch in zip(todo, batches, strict=True):
            finish(i, batch, forecast, part)
    symbolic = torch.cat([results[i][0] for i in range(len(starts))])
    origin = torch.cat([results[i][1] for i in range(len(starts))])
    return SymbolicScores(list(fc.scenario_id), symbolic, origin)


def cached_symbolic(
    cache_dir: str | Path,
    data_root: str | Path,
    split: str | None,
    spec: ScoringSpec,
    batch_size: int = 32,
    cached: CachedPredictions | None = None,
    workers: int = 0,
) -> tuple[SymbolicScores, Path]:
    """Load ``symbolic_<key>.pt`` beside the cache, computing and writing it first if absent.

    Finished chunks are kept in ``.symbolic_<key>.partial/`` until the whole file is
    written, so an interrupted run resumes instead of starting over.
    """
    cache_dir = Path(cache_dir)
    cached = cached if cached is not None else load_cache(cache_dir)
    key = symbolic_cache_key(spec, cached.forecast.scenario_id, cached.forecast.other_agents is not None)
    path = cache_dir / f"symbolic_{key}.pt"
    if path.is_file():
        log.info("%s: reusing TraCS scores", path)
        return load_symbolic_file(path), path
    partial = cache_dir / f".symbolic_{key}.partial"
    scores = compute_symbolic(cached, data_root, split, spec, batch_size, workers, partial)
    _save(path, scores.to_dict())
    shutil.rmtree(partial, ignore_errors=True)
    return scores, path
