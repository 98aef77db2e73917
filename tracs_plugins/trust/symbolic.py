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
import shutil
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


_WORKER_SCORER: Any = None


def _init_worker(rules: Any, starmap: Any) -> None:
    """Process-pool initializer: one scorer per worker, one torch thread (the pool is the parallelism)."""
    global _WORKER_SCORER
    torch.set_num_threads(1)
    _WORKER_SCORER = _make_scorer(rules, starmap)


def _score_chunk(
    scorer: Any, dirs: list[Path], forecast: Forecast
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(symbolic [b, K], origin [b, 2])`` of one chunk of scenes."""
    from tracs_plugins.scene import load_scene

    scenes = [load_scene(d) for d in dirs]
    for scene, sid in zip(scenes, forecast.scenario_id, strict=True):
        if scene.scenario_id != sid:
            raise TrustInputError(f"{scene.directory}: holds scenario {scene.scenario_id!r}, cache says {sid!r}")
    scores = scorer.score(scenes, forecast)
    return torch.as_tensor(scores.symbolic).detach().cpu().float(), focal_origins(scenes)


def _score_chunk_in_worker(dirs: list[Path], forecast: Forecast) -> tuple[torch.Tensor, torch.Tensor]:
    return _score_chunk(_WORKER_SCORER, dirs, forecast)


def _save(path: Path, data: dict[str, Any]) -> None:
    buffer = io.BytesIO()
    torch.save(data, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def compute_symbolic(
    cached: CachedPredictions,
    data_root: str | Path,
    split: str | None,
    rules: Any,
    starmap: Any = None,
    batch_size: int = 32,
    workers: int = 0,
    partial_dir: str | Path | None = None,
) -> SymbolicScores:
    """Score every cached scenario with TraCS, ``batch_size`` scenes per scorer call.

    Args:
        workers: processes scoring chunks in parallel (0: in this process).
        partial_dir: if given, each finished chunk is written there atomically and
            skipped on a re-run, so an interrupted scoring resumes where it stopped.
    """
    fc = cached.forecast
    starts = list(range(0, fc.batch_size, batch_size))
    partial = None if partial_dir is None else Path(partial_dir)
    results: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
    todo = []
    for i, start in enumerate(starts):
        part = None if partial is None else partial / f"part_{i:05d}.pt"
        if part is not None and part.is_file():
            data = torch.load(part, map_location="cpu", weights_only=True)
            if list(data["scenario_id"]) == fc.scenario_id[start : start + batch_size]:
                results[i] = (data["symbolic"], data["origin"])
                continue
        stop = min(start + batch_size, fc.batch_size)
        dirs = [scene_dir(data_root, split, sid) for sid in fc.scenario_id[start:stop]]
        todo.append((i, dirs, slice_forecast(fc, start, stop), part))
    if results:
        log.info("TraCS scores: resuming, %d of %d chunks already done", len(results), len(starts))

    def done(i: int, value: tuple[torch.Tensor, torch.Tensor], forecast: Forecast, part: Path | None) -> None:
        results[i] = value
        if part is not None:
            _save(part, {"scenario_id": forecast.scenario_id, "symbolic": value[0], "origin": value[1]})
        log.info("TraCS scores: %d / %d chunks", len(results), len(starts))

    if workers and len(todo) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                                 initargs=(rules, starmap)) as pool:
            futures = [(pool.submit(_score_chunk_in_worker, d, f), i, f, p) for i, d, f, p in todo]
            for future, i, f, p in futures:
                done(i, future.result(), f, p)
    elif todo:
        scorer = _make_scorer(rules, starmap)
        for i, d, f, p in todo:
            done(i, _score_chunk(scorer, d, f), f, p)
    symbolic = torch.cat([results[i][0] for i in range(len(starts))])
    origin = torch.cat([results[i][1] for i in range(len(starts))])
    return SymbolicScores(list(fc.scenario_id), symbolic, origin)


def cached_symbolic(
    cache_dir: str | Path,
    data_root: str | Path,
    split: str | None,
    rules: str | Path | Sequence[str | Path],
    starmap: Any = None,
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
    key = symbolic_cache_key(rules, _starmap_settings(starmap), cached.forecast.scenario_id)
    path = cache_dir / f"symbolic_{key}.pt"
    if path.is_file():
        log.info("%s: reusing TraCS scores", path)
        return load_symbolic_file(path), path
    partial = cache_dir / f".symbolic_{key}.partial"
    scores = compute_symbolic(cached, data_root, split, rules, starmap, batch_size, workers, partial)
    _save(path, scores.to_dict())
    shutil.rmtree(partial, ignore_errors=True)
    return scores, path
