"""TraCS symbolic scores for every scenario of a prediction cache, cached beside it.

Scoring needs the scenes (map + focal history), so it is the slow part of a trust fit.
The result is written atomically to ``<cache_dir>/symbolic_<key>.pt`` where ``key``
hashes the rule files' text, the StaR Map settings and the cache's scenario ids: a
re-run with the same inputs loads it, a change to any of them recomputes.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
from collections.abc import Sequence
from dataclasses import asdict, is_dataclass, replace
from pathlib import Path
from typing import Any

import torch

from tracs_plugins.cache import CachedPredictions, atomic_write_bytes, load_cache
from tracs_plugins.contracts import Forecast
from tracs_plugins.trust.features import TrustInputError, focal_origins
from tracs_plugins.trust.inputs import SymbolicScores, load_symbolic_file

__all__ = ["scene_dir", "symbolic_cache_key", "slice_forecast", "compute_symbolic", "cached_symbolic"]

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


def _rules_text(rules: str | Path | Sequence[str | Path]) -> str:
    paths = [rules] if isinstance(rules, str | Path) else list(rules)
    parts = []
    for p in paths:
        p = Path(p)
        try:
            parts.append(f"{p.name}\n{p.read_text(encoding='utf-8')}")
        except OSError as exc:
            raise TrustInputError(f"{p}: cannot read the rules file ({exc})") from exc
    return "\n\x00\n".join(parts)


def symbolic_cache_key(rules: str | Path | Sequence[str | Path], starmap: Any, scenario_ids: Sequence[str]) -> str:
    """16 hex digits identifying (rules text, StaR Map settings, scenario ids)."""
    settings = asdict(starmap) if is_dataclass(starmap) else repr(starmap)
    h = hashlib.sha256()
    h.update(_rules_text(rules).encode("utf-8"))
    h.update(json.dumps(settings, sort_keys=True, default=str).encode("utf-8"))
    h.update("\n".join(scenario_ids).encode("utf-8"))
    return h.hexdigest()[:16]


def slice_forecast(forecast: Forecast, start: int, stop: int) -> Forecast:
    """Rows ``start:stop`` of a Forecast (no copy of the caller's tensors is modified)."""
    sl = slice(start, stop)
    return replace(
        forecast,
        scenario_id=forecast.scenario_id[sl],
        track_id=forecast.track_id[sl],
        agent_class=forecast.agent_class[sl],
        trajectories=forecast.trajectories[sl],
        probabilities=forecast.probabilities[sl],
        focal_embedding=forecast.focal_embedding[sl],
        scene_embedding=forecast.scene_embedding[sl],
        other_agents=None,
        extras={},
    )


def _make_scorer(rules: Any, starmap: Any) -> Any:
    from tracs_plugins.scorer import TraCSScorer

    return TraCSScorer(rules, starmap=starmap)


def _starmap_settings(starmap: Any) -> Any:
    """The StaR Map settings that will be used (the defaults when None), for the cache key."""
    if starmap is not None:
        return getattr(starmap, "config", starmap)
    try:
        from tracs_plugins.starmap import StarMapConfig
    except ImportError:
        return None
    return StarMapConfig()


def compute_symbolic(
    cached: CachedPredictions,
    data_root: str | Path,
    split: str | None,
    rules: Any,
    starmap: Any = None,
    batch_size: int = 32,
) -> SymbolicScores:
    """Score every cached scenario with TraCS (``batch_size`` scenes per scorer call)."""
    from tracs_plugins.scene import load_scene

    scorer = _make_scorer(rules, starmap)
    fc = cached.forecast
    symbolic, origins = [], []
    for start in range(0, fc.batch_size, batch_size):
        stop = min(start + batch_size, fc.batch_size)
        scenes = [load_scene(scene_dir(data_root, split, sid)) for sid in fc.scenario_id[start:stop]]
        for scene, sid in zip(scenes, fc.scenario_id[start:stop], strict=True):
            if scene.scenario_id != sid:
                raise TrustInputError(f"{scene.directory}: holds scenario {scene.scenario_id!r}, cache says {sid!r}")
        scores = scorer.score(scenes, slice_forecast(fc, start, stop))
        symbolic.append(torch.as_tensor(scores.symbolic).detach().cpu().float())
        origins.append(focal_origins(scenes))
        log.info("TraCS scores: %d / %d scenarios", stop, fc.batch_size)
    return SymbolicScores(list(fc.scenario_id), torch.cat(symbolic), torch.cat(origins))


def cached_symbolic(
    cache_dir: str | Path,
    data_root: str | Path,
    split: str | None,
    rules: str | Path | Sequence[str | Path],
    starmap: Any = None,
    batch_size: int = 32,
    cached: CachedPredictions | None = None,
) -> tuple[SymbolicScores, Path]:
    """Load ``symbolic_<key>.pt`` beside the cache, computing and writing it first if absent."""
    cache_dir = Path(cache_dir)
    cached = cached if cached is not None else load_cache(cache_dir)
    key = symbolic_cache_key(rules, _starmap_settings(starmap), cached.forecast.scenario_id)
    path = cache_dir / f"symbolic_{key}.pt"
    if path.is_file():
        log.info("%s: reusing TraCS scores", path)
        return load_symbolic_file(path), path
    scores = compute_symbolic(cached, data_root, split, rules, starmap, batch_size)
    buffer = io.BytesIO()
    torch.save(scores.to_dict(), buffer)
    atomic_write_bytes(path, buffer.getvalue())
    return scores, path
