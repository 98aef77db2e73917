"""The built-in reference forecaster: compact, agent-centric, trainable on a CPU.

Agents (focal + neighbours) are encoded from their flattened histories, lane and
crossing polylines by a PointNet; a small Transformer lets every agent attend to all
agents and polylines; the focal token goes through ``focal_head_in`` (the 128-d focal
latent), agent tokens are averaged by ``scene_pool`` (the scene latent), and K learned
mode queries decode K trajectories of T steps and K mode logits. Each mode's trajectory
is a learned residual on a kinematic prior: a constant-speed, constant-turn-rate rollout
of the focal agent's recent velocity with a per-mode speed factor and yaw rate (the
residual head starts at zero, so training starts from K distinct plausible modes
instead of K identical ones, which WTA training would have to break apart first).
Training: winner-takes-all Huber regression on the mode with the lowest ADE +
cross-entropy on that mode.

Hook paths for :class:`tracs_plugins.lightning.BackboneWrapper`:
``focal_head_in`` -> ``[B, D]``, ``scene_pool`` -> ``[B, D]``, ``mode_head`` -> ``[B, K]``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from backbones.common import (
    MaskedMeanPool,
    ctrv_rollout,
    future_in_agent_frame,
    recent_velocity,
    require_keys,
    step_velocities,
)
from tracs_plugins.constants import AV2_DT, AV2_FUTURE_STEPS, AV2_HISTORY_STEPS

__all__ = ["ReferenceForecaster", "wta_loss", "HOOKS"]

#: Default hook paths (names of the Forecast contract -> module paths in this model).
HOOKS: dict[str, str] = {"focal_embedding": "focal_head_in", "scene_embedding": "scene_pool",
                         "mode_logits": "mode_head"}

_INPUT_KEYS = ("agent_positions", "agent_valid", "agent_type", "agent_mask", "lane_points", "lane_type",
               "lane_intersection", "lane_mask")


def _mlp(sizes: list[int], dropout: float = 0.0) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers += [nn.LayerNorm(sizes[i + 1]), nn.GELU()]
            if dropout:
                layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class AgentEncoder(nn.Module):
    """Flattened history (position, step displacement, validity per step) + agent type -> token."""

    def __init__(self, num_history_steps: int, hidden_dim: int, num_agent_types: int, scale: float) -> None:
        super().__init__()
        self.scale = scale
        self.mlp = _mlp([num_history_steps * 5, 2 * hidden_dim, hidden_dim])
        self.type_embedding = nn.Embedding(num_agent_types, hidden_dim)
        self.focal_embedding = nn.Embedding(2, hidden_dim)

    def forward(self, positions: torch.Tensor, valid: torch.Tensor, agent_type: torch.Tensor) -> torch.Tensor:
        disp = step_velocities(positions, valid)
        feats = torch.cat([positions / self.scale, disp, valid[..., None].to(positions.dtype)], dim=-1)
        x = self.mlp(feats.flatten(-2))
        is_focal = torch.zeros_like(agent_type)
        is_focal[:, 0] = 1
        return x + self.type_embedding(agent_type.clamp(0, self.type_embedding.num_embeddings - 1)) \
            + self.focal_embedding(is_focal)


class PolylineEncoder(nn.Module):
    """PointNet over resampled polyline points (position, direction) + kind and intersection flag."""

    def __init__(self, hidden_dim: int, num_lane_types: int, scale: float) -> None:
        super().__init__()
        self.scale = scale
        self.point_mlp = _mlp([4, hidden_dim, hidden_dim])
        self.out = _mlp([hidden_dim, hidden_dim, hidden_dim])
        self.type_embedding = nn.Embedding(num_lane_types, hidden_dim)
        self.intersection_embedding = nn.Embedding(2, hidden_dim)

    def forward(self, points: torch.Tensor, lane_type: torch.Tensor, intersection: torch.Tensor) -> torch.Tensor:
        direction = torch.zeros_like(points)
        direction[..., :-1, :] = points[..., 1:, :] - points[..., :-1, :]
        direction[..., -1, :] = direction[..., -2, :]
        direction = direction / direction.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        x = self.point_mlp(torch.cat([points / self.scale, direction], dim=-1)).amax(dim=-2)
        return self.out(x) + self.type_embedding(lane_type.clamp(0, self.type_embedding.num_embeddings - 1)) \
            + self.intersection_embedding(intersection.long())


class ModeHead(nn.Module):
    """Per-mode features ``[B, K, D]`` -> mode logits ``[B, K]`` (hookable as ``mode_head``)."""

    def __init__(self, hidden_dim: int) -> None:
        super().__init__()
        self.mlp = _mlp([hidden_dim, hidden_dim, 1])

    def forward(self, modes: torch.Tensor) -> torch.Tensor:
        return self.mlp(modes).squeeze(-1)


class ReferenceForecaster(nn.Module):
    """Compact multi-modal forecaster for the focal agent (agent frame in, agent frame out).

    Args:
        num_modes: K trajectories per agent.
        num_future_steps: T predicted steps (AV2: 60); must match the data module.
        num_history_steps: H observed steps (AV2: 50); must match the data module.
        hidden_dim: token width; also the size of both latents (the paper's 128).
        num_heads, num_layers, dropout: the interaction Transformer.
        num_agent_types, num_lane_types: embedding sizes (AV2 object types, polyline kinds).
        position_scale: metres per unit of the network's inputs and outputs.
        classification_weight: weight of the mode cross-entropy in the loss.
        dt: seconds per step (AV2: 0.1), for the kinematic prior.
        prior_speed_factors, prior_yaw_rates: the prior of each mode (K entries each;
            default for K = 6: speeds x(1, 0.7, 1.3, 1, 1, 0.3), yaw rates (0, 0, 0, 0.2,
            -0.2, 0) rad/s; other K: speeds spread over 0.3..1.3, no turn).
        velocity_window: observed steps averaged for the prior's velocity.

    Example:
        >>> model = ReferenceForecaster(num_future_steps=60)
        >>> sum(p.numel() for p in model.parameters()) < 2_000_000
        True
    """

    frame = "agent"  # outputs are in the focal agent frame (the wrapper maps them to global)

    def __init__(
        self,
        num_modes: int = 6,
        num_future_steps: int = AV2_FUTURE_STEPS,
        num_history_steps: int = AV2_HISTORY_STEPS,
        hidden_dim: int = 128,
        num_heads: int = 4,
        num_layers: int = 2,
        dropout: float = 0.1,
        num_agent_types: int = 10,
        num_lane_types: int = 4,
        position_scale: float = 10.0,
        classification_weight: float = 1.0,
        dt: float = AV2_DT,
        prior_speed_factors: Sequence[float] | None = None,
        prior_yaw_rates: Sequence[float] | None = None,
        velocity_window: int = 5,
    ) -> None:
        super().__init__()
        if num_modes < 1 or num_future_steps < 1:
            raise ValueError(f"Expected positive `num_modes` and `num_future_steps` but got {num_modes}, {num_future_steps}")
        self.num_modes = num_modes
        self.num_future_steps = num_future_steps
        self.num_history_steps = num_history_steps
        self.hidden_dim = hidden_dim
        self.position_scale = position_scale
        self.classification_weight = classification_weight
        self.agent_encoder = AgentEncoder(num_history_steps, hidden_dim, num_agent_types, position_scale)
        self.lane_encoder = PolylineEncoder(hidden_dim, num_lane_types, position_scale)
        layer = nn.TransformerEncoderLayer(hidden_dim, num_heads, 2 * hidden_dim, dropout, batch_first=True,
                                           norm_first=True, activation="gelu")
        self.interaction = nn.TransformerEncoder(layer, num_layers, enable_nested_tensor=False)
        self.scene_pool = MaskedMeanPool()
        self.focal_head_in = _mlp([2 * hidden_dim, hidden_dim, hidden_dim])
        self.mode_queries = nn.Parameter(torch.randn(num_modes, hidden_dim) * 0.1)
        self.mode_mlp = _mlp([hidden_dim, hidden_dim, hidden_dim])
        self.traj_head = _mlp([hidden_dim, 2 * hidden_dim, num_future_steps * 2])
        self.mode_head = ModeHead(hidden_dim)
        nn.init.zeros_(self.traj_head[-1].weight)  # start exactly at the kinematic prior
        nn.init.zeros_(self.traj_head[-1].bias)
        speeds, yaws = _prior(num_modes, prior_speed_factors, prior_yaw_rates)
        self.register_buffer("prior_speed_factors", speeds)
        self.register_buffer("prior_yaw_rates", yaws)
        self.dt = dt
        self.velocity_window = velocity_window

    def forward(self, batch: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        """``trajectories`` ``[B, K, T, 2]`` (agent frame, metres) and ``logits`` ``[B, K]``."""
        require_keys(batch, _INPUT_KEYS, type(self).__name__)
        positions = batch["agent_positions"]
        h = positions.shape[-2]
        if h != self.num_history_steps:
            raise ValueError(
                f"{type(self).__name__} was built for num_history_steps={self.num_history_steps} "
                f"but the batch has {h}; set both from the same config value"
            )
        agents = self.agent_encoder(positions, batch["agent_valid"], batch["agent_type"])
        lanes = self.lane_encoder(batch["lane_points"], batch["lane_type"], batch["lane_intersection"])
        tokens = torch.cat([agents, lanes], dim=1)
        mask = torch.cat([batch["agent_mask"], batch["lane_mask"]], dim=1)
        tokens = self.interaction(tokens, src_key_padding_mask=~mask)
        num_agents = agents.shape[1]
        scene = self.scene_pool(tokens[:, :num_agents], batch["agent_mask"])
        focal = self.focal_head_in(torch.cat([tokens[:, 0], agents[:, 0]], dim=-1))
        modes = self.mode_mlp(focal[:, None, :] + self.mode_queries[None])
        vel = recent_velocity(positions[:, 0], batch["agent_valid"][:, 0], self.velocity_window, self.dt)
        prior = ctrv_rollout(positions[:, 0, -1], vel, self.prior_speed_factors, self.prior_yaw_rates,
                             self.num_future_steps, self.dt)
        residual = self.traj_head(modes).view(*modes.shape[:2], self.num_future_steps, 2) * self.position_scale
        traj = prior + residual
        return {"trajectories": traj, "logits": self.mode_head(modes), "focal_embedding": focal,
                "scene_embedding": scene}

    def loss(self, output: Mapping[str, torch.Tensor], batch: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        """Winner-takes-all loss against the batch's ``future`` (see :func:`wta_loss`)."""
        return wta_loss(output["trajectories"], output["logits"], future_in_agent_frame(batch),
                        batch["future_valid"], self.classification_weight, self.position_scale)


def _prior(k: int, speeds: Sequence[float] | None, yaws: Sequence[float] | None) -> tuple[torch.Tensor, torch.Tensor]:
    if speeds is None:
        speeds = (1.0, 0.7, 1.3, 1.0, 1.0, 0.3) if k == 6 else torch.linspace(0.3, 1.3, k).tolist()
    if yaws is None:
        yaws = (0.0, 0.0, 0.0, 0.2, -0.2, 0.0) if k == 6 else [0.0] * k
    if len(speeds) != k or len(yaws) != k:
        raise ValueError(f"Expected {k} `prior_speed_factors` and `prior_yaw_rates` (one per mode) but got "
                         f"{len(speeds)} and {len(yaws)}")
    return torch.tensor(list(speeds), dtype=torch.float), torch.tensor(list(yaws), dtype=torch.float)


def wta_loss(trajectories: torch.Tensor, logits: torch.Tensor, target: torch.Tensor, valid: torch.Tensor,
             classification_weight: float = 1.0, scale: float = 1.0) -> dict[str, torch.Tensor]:
    """Winner-takes-all: Huber on the mode with the lowest ADE + CE on that mode.

    Args:
        trajectories: ``[B, K, T, 2]``; logits ``[B, K]``; target ``[B, T, 2]`` (same frame,
            NaN allowed where ``valid`` ``[B, T]`` is False).
        scale: metres per unit for the Huber (so its quadratic zone is ``scale`` metres).

    Returns:
        ``loss``, ``regression``, ``classification`` (scalars) and ``winner`` ``[B]``;
        scenarios without any valid future step are left out.
    """
    if trajectories.shape[-2] != target.shape[-2]:
        raise ValueError(
            f"The backbone predicts {trajectories.shape[-2]} steps but the batch future has {target.shape[-2]}; "
            "set the backbone's `num_future_steps` to the data module's"
        )
    has_gt = valid.any(-1)
    v = valid[:, None, :].to(trajectories.dtype)
    tgt = torch.nan_to_num(target)[:, None]
    dist = (trajectories - tgt).norm(dim=-1)  # [B, K, T]
    ade = (dist * v).sum(-1) / v.sum(-1).clamp_min(1.0)
    winner = ade.detach().argmin(dim=1)
    rows = torch.arange(trajectories.shape[0], device=trajectories.device)
    best = trajectories[rows, winner]  # [B, T, 2]
    huber = F.smooth_l1_loss(best / scale, tgt[:, 0] / scale, reduction="none").sum(-1)  # [B, T]
    per_scene = (huber * valid).sum(-1) / valid.sum(-1).clamp_min(1)
    ce = F.cross_entropy(logits, winner, reduction="none")
    n = has_gt.sum().clamp_min(1)
    reg = (per_scene * has_gt).sum() / n
    cls = (ce * has_gt).sum() / n
    return {"loss": reg + classification_weight * cls, "regression": reg.detach(),
            "classification": cls.detach(), "winner": winner}
