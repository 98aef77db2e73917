"""TraCS post-processing of one batch of forecasts, without Lightning.

Two stages, split where the work changes character:

1. :class:`SymbolicStage` (CPU-heavy, per scenario): load the scenes, evaluate the
   StaR Map and the compiled rules for all K x T points, score the trajectories
   (eq. 3). It can run inline or in a pool of worker *processes*
   (:class:`ScoringPool`): av2's scene loader and the StaR Map geometry are
   Python/GEOS work that holds the GIL, so threads would not overlap it with the
   backbone, processes do.
2. :meth:`TraCSPostProcessor.finish` (cheap, batched torch): trust features, trust
   gate, fusion (eq. 4) and per-scenario metrics for Base and +TraCS, as
   :class:`~tracs_plugins.lightning.results.ScenarioResults` rows.

The callback and ``tools/bench_callback.py`` both use these classes, so the benchmark
measures exactly what ``trainer.test`` runs.
"""

from __future__ import annotations

import gc
import logging
import multiprocessing
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tracs_plugins.contracts import Forecast, GroundTruth, OtherAgentsForecast
from tracs_plugins.lightning.results import ScenarioResults
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = [
    "ScoringSpec",
    "SymbolicStage",
    "ScoringPool",
    "SymbolicBatch",
    "TraCSPostProcessor",
    "resolve_rules",
]

logger = logging.getLogger(__name__)

#: The rules the paper's experiments use: the conjunction of all seven programs.
DEFAULT_RULES = "configs/rules/all.resin"


def resolve_rules(rules: str | Path | Sequence[str | Path]) -> tuple[str, ...]:
    """Rule file paths as absolute strings, checked to exist (before any long work starts)."""
    items = [rules] if isinstance(rules, str | Path) else list(rules)
    if not items:
        raise ValueError("Expected `rules` to name at least one .resin file but got an empty list")
    out = []
    for item in items:
        path = Path(item).expanduser()
        if not path.is_file():
            raise FileNotFoundError(
                f"rules file {str(item)!r} does not exist (resolved to {path.resolve()}); "
                f"pass an existing .resin file, e.g. {DEFAULT_RULES!r} from the repository root"
            )
        out.append(str(path.resolve()))
    return tuple(out)


@dataclass(frozen=True)
class ScoringSpec:
    """Everything a worker process needs to build its scorer (plain, picklable values)."""

    rules: tuple[str, ...]
    starmap: Any = None  # StarMapConfig, a dict of its fields, or None for the defaults
    eps: float = 1e-6
    num_history_steps: int = 50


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


def _starmap_config(starmap: Any) -> Any:
    if starmap is None or not isinstance(starmap, dict):
        return starmap
    from tracs_plugins.starmap import StarMapConfig

    try:
        return StarMapConfig(**starmap)
    except TypeError as exc:
        raise ValueError(f"Expected `starmap` to hold StarMapConfig fields but got {sorted(starmap)}: {exc}") from exc


def _make_scorer(spec: ScoringSpec) -> Any:
    from tracs_plugins.scorer import TraCSScorer

    return TraCSScorer(list(spec.rules), starmap=_starmap_config(spec.starmap), eps=spec.eps)


class SymbolicStage:
    """Scenes -> StaR Map -> rules -> trajectory scores for one batch (the heavy stage)."""

    def __init__(self, spec: ScoringSpec, scorer: Any | None = None) -> None:
        self.spec = spec
        self.scorer = _make_scorer(spec) if scorer is None else scorer

    def load_scenes(self, scenario_dirs: Sequence[str | Path]) -> list[Any]:
        """Scenes of the batch's folders (:func:`tracs_plugins.scene.load_scene`)."""
        from tracs_plugins.scene import load_scene

        return [load_scene(d, self.spec.num_history_steps) for d in scenario_dirs]

    def run(self, scenes: Sequence[Any], forecast: Forecast) -> SymbolicBatch:
        scores = self.scorer.score(list(scenes), forecast, w=None)
        point = torch.as_tensor(scores.point_probability).detach().cpu().double()
        symbolic = torch.as_tensor(scores.symbolic).detach().cpu().double().numpy()
        origin = np.stack([np.asarray(s.focal_history[-1], dtype=np.float64) for s in scenes])
        return SymbolicBatch(symbolic, origin, point.amin(dim=-1).numpy())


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


def forecast_to_arrays(forecast: Forecast) -> dict[str, Any]:
    """The parts of a Forecast the heavy stage reads, as numpy (cheap to pickle)."""
    out: dict[str, Any] = {
        "scenario_id": list(forecast.scenario_id),
        "track_id": list(forecast.track_id),
        "agent_class": forecast.agent_class.detach().cpu().numpy(),
        "trajectories": forecast.trajectories.detach().cpu().numpy(),
        "probabilities": forecast.probabilities.detach().cpu().numpy(),
    }
    if forecast.other_agents is not None:
        oa = forecast.other_agents
        out["other_agents"] = tuple(t.detach().cpu().numpy() for t in (oa.positions, oa.valid, oa.agent_class))
    return out


def forecast_from_arrays(arrays: dict[str, Any]) -> Forecast:
    b = len(arrays["scenario_id"])
    other = None
    if "other_agents" in arrays:
        other = OtherAgentsForecast(*(torch.from_numpy(a) for a in arrays["other_agents"]))
    return Forecast(
        scenario_id=list(arrays["scenario_id"]),
        track_id=list(arrays["track_id"]),
        agent_class=torch.from_numpy(arrays["agent_class"]),
        trajectories=torch.from_numpy(arrays["trajectories"]),
        probabilities=torch.from_numpy(arrays["probabilities"]),
        focal_embedding=torch.zeros(b, 0),
        scene_embedding=torch.zeros(b, 0),
        other_agents=other,
    )


def _slice_arrays(arrays: dict[str, Any], rows: slice) -> dict[str, Any]:
    """Rows ``rows`` of :func:`forecast_to_arrays`' output (every entry is batch-first)."""
    return {k: tuple(a[rows] for a in v) if isinstance(v, tuple) else v[rows] for k, v in arrays.items()}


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

    def __init__(self, spec: ScoringSpec, workers: int = 0, scorer: Any | None = None) -> None:
        if not isinstance(workers, int) or workers < 0:
            raise ValueError(f"Expected `workers` to be an int >= 0 but got {workers!r}")
        self.spec = spec
        self.workers = workers
        self._inline = SymbolicStage(spec, scorer) if workers == 0 else None
        self._executor: ProcessPoolExecutor | None = None
        if workers > 0:
            # spawn: never fork a process that holds torch/gloo threads (DDP) or CUDA state
            ctx = multiprocessing.get_context("spawn")
            self._executor = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=(spec,))

    def submit(
        self,
        forecast: Forecast,
        scenario_dirs: Sequence[str | Path] | None = None,
        scenes: Sequence[Any] | None = None,
        scene_loader: Callable[[str], Any] | None = None,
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
                self._executor.submit(_worker_job, dirs[a:b], _slice_arrays(arrays, slice(a, b)))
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

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def __enter__(self) -> ScoringPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class TraCSPostProcessor:
    """Trust gate, fusion and metrics for one batch (the cheap, batched stage).

    Args:
        gate: a trust gate (``TrustGate.from_checkpoint(path)``) or None for a fixed ``w``.
        w: fixed fusion weight when ``gate`` is None (the paper's gate outputs 0/1).
        ks: metrics at these k (AV2: 1 and 6).
        use_focal_origin: trust features measure endpoint displacement from the focal
            agent's last observed position (else from each candidate's first point);
            must match how the trust head was fitted.
    """

    def __init__(
        self,
        gate: Any | None = None,
        w: float = 1.0,
        ks: Sequence[int] = (1, 6),
        use_focal_origin: bool = True,
    ) -> None:
        if gate is None and not (isinstance(w, int | float) and 0.0 <= float(w)):
            raise ValueError(f"Expected `w` to be a number >= 0 but got {w!r}")
        self.gate = gate
        self.w = float(w)
        self.ks = tuple(int(k) for k in ks)
        self.use_focal_origin = use_focal_origin

    def weights(self, forecast: Forecast, symbolic: torch.Tensor, origin: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(trust[B], w[B])``: the trust head's score (NaN for a fixed w) and the fusion weight."""
        b = forecast.batch_size
        if self.gate is None:
            return torch.full((b,), float("nan"), dtype=torch.float64), torch.full((b,), self.w, dtype=torch.float64)
        from tracs_plugins.trust.features import trust_features, trust_latents

        p_base = forecast.probabilities.detach().cpu().double()
        features = trust_features(
            p_base,
            symbolic,
            forecast.trajectories.detach().cpu().double(),
            forecast.agent_class.detach().cpu(),
            origin=origin if self.use_focal_origin else None,
        ).float()
        latents = trust_latents(forecast.focal_embedding.detach().cpu(), forecast.scene_embedding.detach().cpu())
        with torch.no_grad():
            trust = torch.as_tensor(self.gate.trust(features, latents)).detach().cpu().reshape(b)
            w = torch.as_tensor(self.gate.gate(trust)).detach().cpu().double().reshape(b)  # theta + policy
        return trust.double().reshape(b), w

    def finish(self, forecast: Forecast, truth: GroundTruth | None, batch: SymbolicBatch) -> ScenarioResults:
        """Per-scenario rows for one batch (see :mod:`tracs_plugins.lightning.results`)."""
        from tracs_plugins.scoring import fuse

        p_base = forecast.probabilities.detach().cpu().double()
        p_base = p_base / p_base.sum(dim=-1, keepdim=True)  # float32 rows: re-close the sum in float64
        symbolic = torch.from_numpy(batch.symbolic).double()
        trust, w = self.weights(forecast, symbolic, torch.from_numpy(batch.origin))
        fused = fuse(p_base, symbolic, w)
        index = forecast.agent_class.detach().cpu().long().numpy()
        names = np.array([AGENT_CLASSES[i] if 0 <= i < len(AGENT_CLASSES) else "other" for i in index], dtype=object)
        columns: dict[str, np.ndarray] = {
            "scenario_id": np.asarray(forecast.scenario_id, dtype=object),
            "track_id": np.asarray([str(t) for t in forecast.track_id], dtype=object),
            "agent_class": names,
            "p_base": p_base.numpy(),
            "p_symbolic": batch.symbolic,
            "p_fused": fused.numpy(),
            "min_point_probability": batch.min_point_probability,
            "trust": trust.numpy(),
            "gate": w.numpy(),
        }
        if truth is not None:
            columns.update(self.metrics(forecast, truth, p_base, fused))
        return ScenarioResults(columns)

    def metrics(
        self, forecast: Forecast, truth: GroundTruth, p_base: torch.Tensor, fused: torch.Tensor
    ) -> dict[str, np.ndarray]:
        """``base_<metric><k>`` and ``tracs_<metric><k>`` per scenario (AV2 definitions)."""
        from tracs_plugins.metrics.functional import forecast_metrics, metric_key

        traj = forecast.trajectories.detach().cpu().double()
        gt = truth.positions.detach().cpu().double()
        valid = truth.valid.detach().cpu().bool()
        out: dict[str, np.ndarray] = {}
        for arm, probs in (("base", p_base), ("tracs", fused)):
            for k in self.ks:
                values = forecast_metrics(traj, probs, gt, k, gt_valid=valid, on_unnormalized="renormalize")
                for name, v in values.items():
                    out[f"{arm}_{metric_key(name, k, 'x').split('/')[0]}"] = v.numpy()
        return out
