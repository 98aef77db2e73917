"""Learning clause weights from trajectories: rank each scenario's ground truth first.

The paper scores each of a backbone's K candidate futures by eq. 3 (the geometric mean
of P(C | x_t) over its states, normalised over the modes) and pools it with the
backbone's own mode probabilities by eq. 4 (the log-linear opinion pool,
``p_fused ∝ p_neural · (K p_sym)^w``). The metrics then judge the pooled posterior by its
best mode: the candidate closest to the recorded future (the FDE-best one, as
``tracs_plugins.metrics.best_mode`` defines it for brier-minFDE and the miss rate).

The objective here is the log score of that pooled posterior: the mean over scenarios of
``-log p_fused[b, best_b]``, the cross-entropy towards the best mode. It is the
likelihood of "which candidate is the truth's" under the pool read as a categorical
model, a proper scoring rule, and what brier-minFDE rewards (probability on the best
mode). Only the rule weights move; the backbone's probabilities, the StaR Map's source
values and ``w`` stay fixed. Everything is computed once per scenario (scenes, StaR Map:
the slow part) and then every gradient step is one batched evaluation of the program on
all ``[B, K, T]`` states through the torch evaluator, eq. 3 and eq. 4 of
``tracs_plugins.scoring``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.resin.errors import Diagnostic
from tracs_plugins.resin.learn import FitResult, ResinLearnError, fit_weights
from tracs_plugins.resin.program import CompiledProgram
from tracs_plugins.sources import Normal

__all__ = ["TrajectorySet", "collect_trajectories", "pooled_cross_entropy", "learn_from_trajectories"]


@dataclass
class TrajectorySet:
    """What learning needs of a split: per-state source values and per-scenario targets."""

    scenario_id: list[str]
    sources: dict[str, Any]  # atom -> [B, K, T] (Normal of two for Density atoms)
    p_neural: np.ndarray  # [B, K], rows summing to 1
    best: np.ndarray  # [B] the FDE-best mode (tracs_plugins.metrics.best_mode)
    agent_class: np.ndarray  # [B]

    def __len__(self) -> int:
        return len(self.scenario_id)


def _spec(program_path: str, cache_dir: Path, config: str | None):
    """The scoring settings: the run config's (``--config``) or the callback's defaults; the time axis
    from the prediction cache's manifest, as ``tracs trust fit`` reads it."""
    from tracs_plugins.cache import read_manifest
    from tracs_plugins.pipeline.scoring_spec import ScoringSettings

    if config is not None:
        from tracs_plugins.pipeline.run_config import read_run_config

        settings = replace(read_run_config([config]), rules=[program_path])
    else:
        settings = ScoringSettings([program_path], source="tracs rules learn defaults")
    manifest = read_manifest(cache_dir)
    steps = settings.num_history_steps or manifest.get("num_history_steps")
    dt = settings.dt or manifest.get("dt")
    return settings.spec(num_history_steps=None if steps is None else int(steps),
                         dt=None if dt is None else float(dt)), manifest


def collect_trajectories(program: CompiledProgram, data_root: Path, cache_dir: Path, split: str | None = None,
                         limit: int | None = None, config: str | None = None,
                         progress: Callable[[int, int], None] | None = None) -> tuple[TrajectorySet, Any]:
    """Source values of every cached candidate's states, the pooled inputs and the best modes.

    The StaR Map runs per scene with the scoring settings of ``tracs trust fit`` / the
    callback (the same ``TraCSScorer`` code path), other agents as the callback sees them.
    """
    from tracs_plugins.cache import load_cache
    from tracs_plugins.metrics import best_mode
    from tracs_plugins.other_agents import select_other_agents
    from tracs_plugins.pipeline.scoring_pool import SymbolicStage
    from tracs_plugins.pipeline.symbolic_cache import scene_dir
    from tracs_plugins.scorer import _stack_sources

    if program.path is None:
        raise ResinLearnError(Diagnostic("learning from trajectories needs the program as a file", code="no-file",
                                         hint="save the program to a .resin file"))
    spec, manifest = _spec(program.path, cache_dir, config)
    cached = load_cache(cache_dir)
    fc = cached.forecast
    n = fc.batch_size if limit is None else min(limit, fc.batch_size)
    if n == 0:
        raise ResinLearnError(Diagnostic(f"{cache_dir}: the prediction cache holds no scenarios", path=str(cache_dir),
                                         code="empty", hint="fill it with `tracs predict`"))
    fc = fc.rows(0, n)
    split = split or manifest.get("split")
    stage = SymbolicStage(spec)
    scorer = stage.scorer
    if fc.other_agents is not None and scorer.agent_selection is not None:
        fc = replace(fc, other_agents=select_other_agents(fc.other_agents, fc.trajectories, fc.probabilities,
                                                          scorer.agent_selection))
    per_scene = []
    for b, sid in enumerate(fc.scenario_id):
        scene = stage.load_scenes([scene_dir(data_root, split, sid)])[0]
        features = scorer.scene_features(scene, fc, b) if fc.other_agents is not None else scene
        per_scene.append(scorer._sources(features, fc.trajectories[b]))
        if progress is not None:
            progress(b + 1, n)
    sources = _stack_sources(per_scene)
    p_neural = fc.probabilities.detach().double().cpu().numpy()
    p_neural = p_neural / p_neural.sum(axis=-1, keepdims=True)
    truth = cached.truth
    best = best_mode(fc.trajectories.double(), fc.probabilities.double(), truth.positions[:n].double(),
                     k=fc.trajectories.shape[1], gt_valid=truth.valid[:n], on_unnormalized="renormalize")
    data = TrajectorySet(list(fc.scenario_id), sources, p_neural, np.asarray(best.cpu().numpy(), dtype=np.int64),
                         fc.agent_class.cpu().numpy())
    return data, spec


def pooled_cross_entropy(program: CompiledProgram, data: TrajectorySet, w: float = 1.0, eps: float = 1e-6,
                         target: str | None = None) -> Callable[[dict[str, Any]], Any]:
    """``mean_b -log p_fused[b, best_b]`` as an objective of the clause weights (see the module doc)."""
    import torch

    from tracs_plugins.scoring import fuse_logits, trajectory_scores

    def t(x: Any) -> Any:
        return torch.as_tensor(np.asarray(x, dtype=np.float64))

    env = {k: Normal(t(v.mean), t(v.std)) if isinstance(v, Normal) else t(v) for k, v in data.sources.items()}
    p_neural = t(data.p_neural)
    rows = torch.arange(len(data))
    best = torch.as_tensor(data.best)

    def objective(parameters: dict[str, Any]) -> Any:
        point = program.evaluate(env, target, parameters=parameters, validate=False).clamp(0.0, 1.0)
        p_sym = trajectory_scores(point, eps=eps)
        log_fused = torch.log_softmax(fuse_logits(p_neural, p_sym, w, on_unnormalized="renormalize"), dim=-1)
        return -log_fused[rows, best].mean()

    return objective


def learn_from_trajectories(program: CompiledProgram, data_root: Path, cache_dir: Path, *, split: str | None = None,
                            limit: int | None = None, config: str | None = None, w: float = 1.0,
                            target: str | None = None, fixed: dict[str, float] | None = None,
                            collect_progress: Callable[[int, int], None] | None = None,
                            **options: Any) -> tuple[FitResult, str]:
    """Fit the clause weights on one split's cached predictions; returns the fit and a summary.

    The summary gives the loss with the backbone alone (w = 0), with the written weights
    and with the learned ones, and how often the best mode ranks first under each.
    """
    import torch

    data, spec = collect_trajectories(program, data_root, cache_dir, split, limit, config, collect_progress)
    objective = pooled_cross_entropy(program, data, w, spec.eps, target)
    result = fit_weights(program, objective, fixed=fixed, **options)

    def top1(parameters: dict[str, float] | None, weight: float) -> tuple[float, float]:
        from tracs_plugins.scoring import fuse_logits, trajectory_scores

        with torch.no_grad():
            point = program.evaluate(pooled_env(data), target, parameters=parameters, validate=False)
            logits = fuse_logits(torch.as_tensor(data.p_neural), trajectory_scores(point.clamp(0, 1), eps=spec.eps),
                                 weight, on_unnormalized="renormalize")
            log_fused = torch.log_softmax(logits, dim=-1)
            rows = torch.arange(len(data))
            best = torch.as_tensor(data.best)
            return (float(-log_fused[rows, best].mean()),
                    float((logits.argmax(dim=-1) == best).double().mean()))

    base = top1(None, 0.0)
    written = top1(program.parameters, w)
    learned = top1(result.parameters, w)
    summary = (f"{len(data)} scenarios of {cache_dir}; cross-entropy towards the FDE-best mode (top-1 = best): "
               f"backbone alone {base[0]:.4f} ({base[1]:.1%}), written weights {written[0]:.4f} ({written[1]:.1%}), "
               f"learned {learned[0]:.4f} ({learned[1]:.1%}); pool weight w = {w:g}")
    return result, summary


def pooled_env(data: TrajectorySet) -> dict[str, Any]:
    import torch

    def t(x: Any) -> Any:
        return torch.as_tensor(np.asarray(x, dtype=np.float64))

    return {k: Normal(t(v.mean), t(v.std)) if isinstance(v, Normal) else t(v) for k, v in data.sources.items()}
