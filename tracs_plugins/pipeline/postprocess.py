"""Trust gate, fusion and per-scenario metrics for one scored batch (the cheap, batched stage).

After the scoring pool has produced the TraCS scores of a batch
(:class:`~tracs_plugins.pipeline.scoring_pool.SymbolicBatch`), this stage computes the
trust features and the gate's decision, fuses with the log-linear pool (eq. 4) and
measures Base and +TraCS per scenario, all as batched torch operations, returning
:class:`~tracs_plugins.pipeline.results.ScenarioResults` rows.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from tracs_plugins.contracts import Forecast, GroundTruth
from tracs_plugins.metrics.functional import MetricConvention, check_convention, forecast_metrics, metric_key
from tracs_plugins.pipeline.results import ScenarioResults
from tracs_plugins.pipeline.scoring_pool import SymbolicBatch
from tracs_plugins.scoring import fuse
from tracs_plugins.trust.features import trust_features, trust_latents
from tracs_plugins.trust.gate import TrustGate
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["TraCSPostProcessor"]


class TraCSPostProcessor:
    """Trust gate, fusion and metrics for one batch (the cheap, batched stage).

    Args:
        gate: a trust gate (``TrustGate.from_checkpoint(path)``) or None for a fixed ``w``.
        w: fixed fusion weight when ``gate`` is None (the paper's gate outputs 0/1).
        ks: metrics at these k (AV2: 1 and 6).
        use_focal_origin: trust features measure endpoint displacement from the focal
            agent's last observed position (else from each candidate's first point);
            must match how the trust head was fitted.
        convention: metric convention, ``"av2"`` (official, default) or ``"paper"`` (the TraCS
            authors' evaluation script; see docs/scoring.md).
    """

    def __init__(
        self,
        gate: TrustGate | None = None,
        w: float = 1.0,
        ks: Sequence[int] = (1, 6),
        use_focal_origin: bool = True,
        convention: MetricConvention = "av2",
    ) -> None:
        if gate is None and not (isinstance(w, int | float) and 0.0 <= float(w)):
            raise ValueError(f"Expected `w` to be a number >= 0 but got {w!r}")
        self.gate = gate
        self.w = float(w)
        self.ks = tuple(int(k) for k in ks)
        self.use_focal_origin = use_focal_origin
        self.convention = check_convention(convention)

    def weights(self, forecast: Forecast, symbolic: torch.Tensor, origin: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(trust[B], w[B])``: the trust head's score (NaN for a fixed w) and the fusion weight."""
        b = forecast.batch_size
        if self.gate is None:
            return torch.full((b,), float("nan"), dtype=torch.float64), torch.full((b,), self.w, dtype=torch.float64)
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
        """Per-scenario rows for one batch (see :mod:`tracs_plugins.pipeline.results`)."""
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
        """``base_<metric><k>`` and ``tracs_<metric><k>`` per scenario (under :attr:`convention`)."""
        traj = forecast.trajectories.detach().cpu().double()
        gt = truth.positions.detach().cpu().double()
        valid = truth.valid.detach().cpu().bool()
        out: dict[str, np.ndarray] = {}
        for arm, probs in (("base", p_base), ("tracs", fused)):
            for k in self.ks:
                values = forecast_metrics(
                    traj, probs, gt, k, gt_valid=valid, on_unnormalized="renormalize", convention=self.convention
                )
                for name, v in values.items():
                    out[f"{arm}_{metric_key(name, k, 'x').split('/')[0]}"] = v.numpy()
        return out
