"""The scoring pool: scenes -> StaR Map -> compiled rules -> trajectory scores, per batch.

This is the CPU-heavy stage of TraCS (per scenario: load the scene, evaluate the StaR
Map and the compiled rules for all K x T points, score the trajectories by eq. 3). It
runs inline or in worker *processes*: av2's scene objects and the StaR Map geometry are
Python/GEOS work that holds the GIL, so threads would not overlap it with the
backbone, processes do.

Every consumer uses this one pool: ``TraCSCallback`` during ``trainer.test``, the
trust head's scoring of a prediction cache (:mod:`tracs_plugins.pipeline.symbolic_cache`) and
``tools/bench_callback.py``, so the benchmark measures exactly what they run.
"""

from __future__ import annotations

import gc
import logging
import multiprocessing
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tracs_plugins.constants import AV2_HISTORY_STEPS
from tracs_plugins.contracts import Forecast
from tracs_plugins.other_agents import AgentSelection
from tracs_plugins.pipeline.forecast_io import forecast_from_arrays, forecast_to_arrays, slice_arrays
from tracs_plugins.scene import Scene, load_scene
from tracs_plugins.scorer import TraCSScorer
from tracs_plugins.scoring import DEFAULT_EPS
from tracs_plugins.starmap import StarMapConfig
from tracs_plugins.trust.features import focal_origins

__all__ = ["ScoringSpec", "SymbolicStage", "ScoringPool", "SymbolicBatch"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ScoringSpec:
    """Everything a worker process needs to build its scorer (plain, picklable values).

    Attributes:
        rules: rule file paths (:func:`tracs_plugins.resources.resolve_rules`).
        starmap: StaR Map settings (None: the defaults).
        eps: clamp of P(C) before the log of eq. 3.
        num_history_steps: observed steps of the scenes (the data's setting).
        agent_selection: which of a forecast's ``other_agents`` the StaR Map sees
            (``TraCSScorer(agent_selection=...)``; None: every valid one).
    """

    rules: tuple[str, ...]
    starmap: StarMapConfig | None = None
    eps: float = DEFAULT_EPS
    num_history_steps: int = AV2_HISTORY_STEPS
    agent_selection: AgentSelection | None = None


@dataclass
class SymbolicBatch:
    """Output of the heavy stage for one batch.

    Attributes:
        symbolic: ``[B, K]`` TraCS trajectory scores (eq. 3), rows summing to 1.
        origin: ``[B, 2]`` last observed focal positions (trust features' displacement origin).
        min_point_probability: ``[B, K]`` the least compliant state's P(C) per trajectory.
    """

    symbolic: np.ndarray
    origin: np.ndarray
    min_point_probability: np.ndarray

    @classmethod
    def concat(cls, parts: Sequence[SymbolicBatch]) -> SymbolicBatch:
        """The parts' rows in order (a batch scored in several worker jobs)."""
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("symbolic", "origin", "min_point_probability")))


def _make_scorer(spec: ScoringSpec) -> TraCSScorer:
    return TraCSScorer(list(spec.rules), starmap=spec.starmap, eps=spec.eps, agent_selection=spec.agent_selection)


class SymbolicStage:
    """Scenes -> StaR Map -> rules -> trajectory scores for one batch (the heavy stage)."""

    def __init__(self, spec: ScoringSpec) -> None:
        self.spec = spec
        self.scorer = _make_scorer(spec)

    def load_scenes(self, scenario_dirs: Sequence[str | Path]) -> list[Scene]:
        """Scenes of the batch's folders, with the data's number of observed steps."""
        return [load_scene(d, self.spec.num_history_steps) for d in scenario_dirs]

    def run(self, scenes: Sequence[Scene], forecast: Forecast) -> SymbolicBatch:
        scores = self.scorer.score(list(scenes), forecast, w=None)
        point = torch.as_tensor(scores.point_probability).detach().cpu().double()
        symbolic = torch.as_tensor(scores.symbolic).detach().cpu().double().numpy()
        return SymbolicBatch(symbolic, focal_origins(scenes).numpy(), point.amin(dim=-1).numpy())


# -- worker processes ---------------------------------------------------------------------
_WORKER_STAGE: SymbolicStage | None = None


def _init_worker(spec: ScoringSpec) -> None:
    global _WORKER_STAGE
    torch.set_num_threads(1)  # one process per core; intra-op threads would oversubscribe
    _WORKER_STAGE = SymbolicStage(spec)
    # Everything alive now (torch, av2, shapely, the compiled rules) lives as long as the
    # worker: keep it out of the cyclic GC's scans. Decoding a scene allocates ~10^5 objects,
    # which triggers full collections that would otherwise re-scan this heap each time
    # (15-20% of a worker's CPU time, measured); values are unaffected.
    gc.collect()
    gc.freeze()


def _gather(parts: list[Future[SymbolicBatch]]) -> Future[SymbolicBatch]:
    """One Future for a batch split into ``parts``: their rows in order, or the first error."""
    out: Future[SymbolicBatch] = Future()
    lock = threading.Lock()

    def on_done(_: Future[SymbolicBatch]) -> None:
        with lock:  # parts finish on the executor's thread(s): set the result once
            if out.done() or not all(p.done() for p in parts):
                return
            try:
                out.set_result(SymbolicBatch.concat([p.result() for p in parts]))
            except BaseException as exc:  # a worker's error or a cancellation
                out.set_exception(exc)

    for part in parts:
        part.add_done_callback(on_done)
    return out


def _worker_job(scenario_dirs: list[str], arrays: dict[str, Any]) -> SymbolicBatch:
    assert _WORKER_STAGE is not None, "worker used before its initializer ran"
    stage = _WORKER_STAGE
    return stage.run(stage.load_scenes(scenario_dirs), forecast_from_arrays(arrays))


class ScoringPool:
    """Runs :class:`SymbolicStage` in ``workers`` processes (``0``: inline, in this process).

    ``submit`` returns a Future; results are consumed in submission order by the caller,
    so the outcome does not depend on which worker finished first.
    """

    def __init__(self, spec: ScoringSpec, workers: int = 0) -> None:
        if not isinstance(workers, int) or workers < 0:
            raise ValueError(f"Expected `workers` to be an int >= 0 but got {workers!r}")
        self.spec = spec
        self.workers = workers
        self._inline = SymbolicStage(spec) if workers == 0 else None
        self._executor: ProcessPoolExecutor | None = None
        if workers > 0:
            # spawn: never fork a process that holds torch/gloo threads (DDP) or CUDA state
            ctx = multiprocessing.get_context("spawn")
            self._executor = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=(spec,))

    def submit(
        self,
        forecast: Forecast,
        scenario_dirs: Sequence[str | Path] | None = None,
        scenes: Sequence[Scene] | None = None,
        scene_loader: Callable[[str], Scene] | None = None,
    ) -> Future[SymbolicBatch]:
        """Score one batch; pass ``scenes`` (inline only), or ``scenario_dirs``."""
        if self._executor is not None:
            if scenario_dirs is None:
                raise ValueError("Expected `scenario_dirs` for pooled scoring (scenes are loaded in the workers)")
            dirs, arrays = [str(d) for d in scenario_dirs], forecast_to_arrays(forecast)
            # one job per worker and batch: every worker is busy on every batch, so a run of few
            # batches does not leave a core idle at the end (scenarios are scored independently)
            bounds = np.linspace(0, len(dirs), min(self.workers, max(len(dirs), 1)) + 1).round().astype(int)
            parts = [
                self._executor.submit(_worker_job, dirs[a:b], slice_arrays(arrays, slice(a, b)))
                for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True)
            ]
            return parts[0] if len(parts) == 1 else _gather(parts)
        assert self._inline is not None
        future: Future[SymbolicBatch] = Future()
        try:
            if scenes is None:
                if scene_loader is not None:
                    scenes = [scene_loader(s) for s in forecast.scenario_id]
                elif scenario_dirs is not None:
                    scenes = self._inline.load_scenes(scenario_dirs)
                else:
                    raise ValueError("Expected `scenes`, `scene_loader` or `scenario_dirs`")
            future.set_result(self._inline.run(scenes, forecast.to("cpu")))
        except BaseException as exc:  # delivered through the future, like the pooled path
            future.set_exception(exc)
        return future

    def score_in_order(
        self, jobs: Iterable[tuple[Forecast, Sequence[str | Path]]], in_flight: int | None = None
    ) -> Iterator[SymbolicBatch]:
        """Each job's result, in job order, with at most ``in_flight`` batches submitted ahead
        (default ``2 * workers``: every worker busy, memory bounded)."""
        limit = max(1, 2 * self.workers) if in_flight is None else max(1, int(in_flight))
        pending: deque[Future[SymbolicBatch]] = deque()
        for forecast, dirs in jobs:
            pending.append(self.submit(forecast, scenario_dirs=dirs))
            if len(pending) > limit:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def __enter__(self) -> ScoringPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
