"""Everything the trust head reads about one split, aligned by scenario: :class:`TrustInputs`.

The backbone side comes from the prediction cache (:func:`tracs_plugins.cache.load_cache`);
the TraCS side (symbolic scores ``p_tracs[B, K]`` and the focal agent's last observed
position) from :mod:`tracs_plugins.pipeline.symbolic_cache`, or from a symbolic-scores file
computed elsewhere. Rows are joined by scenario id, never by position.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from tracs_plugins.cache import CachedPredictions, load_cache
from tracs_plugins.trust.features import TrustInputError, trust_features, trust_latents

__all__ = ["TrustInputs", "SymbolicScores", "join_inputs", "load_symbolic_file"]


@dataclass
class SymbolicScores:
    """TraCS scores of one split: ``scenario_id[B]``, ``symbolic[B, K]``, ``origin[B, 2]``."""

    scenario_id: list[str]
    symbolic: torch.Tensor
    origin: torch.Tensor | None = None

    def to_dict(self) -> dict:
        return {"scenario_id": list(self.scenario_id), "symbolic": self.symbolic, "origin": self.origin}


@dataclass
class TrustInputs:
    """Per-scenario inputs of a split (all tensors share the row order of ``scenario_id``).

    ``scoring`` is the record of the spec the TraCS scores were made with
    (:func:`tracs_plugins.pipeline.scoring_spec.spec_record`), None for precomputed scores;
    a fitted gate keeps it so whoever applies the gate can check theirs against it.
    """

    scenario_id: list[str]
    agent_class: torch.Tensor  # [B] long
    trajectories: torch.Tensor  # [B, K, T, 2]
    p_backbone: torch.Tensor  # [B, K]
    p_tracs: torch.Tensor  # [B, K]
    gt: torch.Tensor  # [B, T, 2]
    gt_valid: torch.Tensor  # [B, T]
    latents: torch.Tensor  # [B, 2D]
    origin: torch.Tensor | None = None  # [B, 2]
    source: str = "inputs"
    scoring: dict[str, Any] | None = None

    def __len__(self) -> int:
        return len(self.scenario_id)

    @property
    def latent_dim(self) -> int:
        return int(self.latents.shape[1] // 2)

    def features(self) -> torch.Tensor:
        """``[B, 43]`` hand-crafted trust features."""
        return trust_features(self.p_backbone, self.p_tracs, self.trajectories, self.agent_class, self.origin)

    def subset(self, index: torch.Tensor) -> TrustInputs:
        idx = index.tolist()
        return TrustInputs(
            [self.scenario_id[i] for i in idx],
            self.agent_class[index],
            self.trajectories[index],
            self.p_backbone[index],
            self.p_tracs[index],
            self.gt[index],
            self.gt_valid[index],
            self.latents[index],
            None if self.origin is None else self.origin[index],
            self.source,
            self.scoring,
        )


def load_symbolic_file(path: str | Path) -> SymbolicScores:
    """Read a symbolic-scores file (``torch.save`` of a dict with ``scenario_id``, ``symbolic``, ``origin``)."""
    path = Path(path)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise TrustInputError(f"{path}: not a readable symbolic-scores file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(data, dict) or not {"scenario_id", "symbolic"} <= set(data):
        raise TrustInputError(f"{path}: expected a dict with keys `scenario_id` and `symbolic` (and `origin`)")
    sym = torch.as_tensor(data["symbolic"])
    origin = data.get("origin")
    if sym.ndim != 2 or sym.shape[0] != len(data["scenario_id"]):
        raise TrustInputError(
            f"{path}: `symbolic` must be [B, K] with B = len(scenario_id) = {len(data['scenario_id'])}, "
            f"got {tuple(sym.shape)}"
        )
    return SymbolicScores(list(data["scenario_id"]), sym, None if origin is None else torch.as_tensor(origin))


def join_inputs(cached: CachedPredictions | str | Path, symbolic: SymbolicScores, source: str | None = None) -> TrustInputs:
    """Join a prediction cache and its symbolic scores by scenario id.

    Raises:
        TrustInputError: scenarios without symbolic scores, mismatched K, or unusable latents.
    """
    if not isinstance(cached, CachedPredictions):
        source = source or str(cached)
        cached = load_cache(cached)
    source = source or "prediction cache"
    fc, truth = cached.forecast, cached.truth
    where = {sid: i for i, sid in enumerate(symbolic.scenario_id)}
    missing = [sid for sid in fc.scenario_id if sid not in where]
    if missing:
        raise TrustInputError(
            f"{source}: {len(missing)} scenarios have no symbolic scores (first: {missing[:3]}); "
            "recompute them for this cache (delete stale symbolic_*.pt files)"
        )
    rows = torch.tensor([where[sid] for sid in fc.scenario_id], dtype=torch.long)
    p_tracs = symbolic.symbolic[rows].float()
    if p_tracs.shape != fc.probabilities.shape:
        raise TrustInputError(
            f"{source}: symbolic scores {tuple(p_tracs.shape)} do not match the backbone's {tuple(fc.probabilities.shape)}"
        )
    latents = trust_latents(fc.focal_embedding, fc.scene_embedding, source)
    origin = None if symbolic.origin is None else symbolic.origin[rows].double()
    return TrustInputs(
        list(fc.scenario_id),
        fc.agent_class.long(),
        fc.trajectories,
        fc.probabilities.float(),
        p_tracs,
        truth.positions,
        truth.valid.bool(),
        latents,
        origin,
        source,
    )
