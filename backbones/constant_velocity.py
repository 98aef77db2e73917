"""Constant-velocity baseline with K kinematic variants (no learned parameters).

Mode k rolls the focal agent's last observed velocity forward with a speed factor
``speed_factors[k]`` and a constant yaw rate ``yaw_rates[k]`` (rad/s); mode 0 with
factor 1 and yaw rate 0 is the plain constant-velocity forecast. Mode probabilities
are fixed (``mode_probabilities``). Velocity is the mean displacement over the last
``velocity_window`` observed steps, which damps the noise of AV2's tracked positions.

Hookable latents (small but real, for the wrapper's Forecast contract):
``focal_head_in`` -> ``[B, 6]`` focal kinematic state, ``scene_pool`` -> ``[B, 6]`` the
mean state over all agents, ``mode_head`` -> ``[B, K]`` the fixed logits (same paths as the
reference model, so a config swaps the two by ``model.backbone`` alone).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from backbones.common import MaskedMeanPool, ctrv_rollout, recent_velocity, require_keys
from tracs_plugins.constants import AV2_DT, AV2_FUTURE_STEPS

__all__ = ["ConstantVelocityForecaster", "HOOKS"]

HOOKS: dict[str, str] = {"focal_embedding": "focal_head_in", "scene_embedding": "scene_pool",
                         "mode_logits": "mode_head"}


class ConstantVelocityForecaster(nn.Module):
    """K constant-velocity / constant-turn-rate rollouts of the focal agent.

    Args:
        num_future_steps: T predicted steps.
        dt: seconds per step (AV2: 0.1).
        velocity_window: observed steps averaged for the velocity.
        speed_factors, yaw_rates: one entry per mode (K = their length).
        mode_probabilities: fixed probability per mode (normalised); default: half on mode 0.

    Example:
        >>> ConstantVelocityForecaster().num_modes
        6
    """

    frame = "agent"

    def __init__(
        self,
        num_future_steps: int = AV2_FUTURE_STEPS,
        dt: float = AV2_DT,
        velocity_window: int = 5,
        speed_factors: Sequence[float] = (1.0, 0.7, 1.3, 1.0, 1.0, 0.3),
        yaw_rates: Sequence[float] = (0.0, 0.0, 0.0, 0.2, -0.2, 0.0),
        mode_probabilities: Sequence[float] | None = (0.5, 0.1, 0.1, 0.1, 0.1, 0.1),
    ) -> None:
        super().__init__()
        if len(speed_factors) != len(yaw_rates):
            raise ValueError(
                f"Expected `speed_factors` and `yaw_rates` of equal length (one per mode) but got "
                f"{len(speed_factors)} and {len(yaw_rates)}"
            )
        k = len(speed_factors)
        probs = torch.full((k,), 1.0 / k) if mode_probabilities is None else torch.tensor(mode_probabilities, dtype=torch.float)
        if probs.shape != (k,) or bool((probs <= 0).any()):
            raise ValueError(f"Expected {k} positive `mode_probabilities` but got {mode_probabilities!r}")
        self.num_modes = k
        self.num_future_steps = num_future_steps
        self.dt = dt
        self.velocity_window = velocity_window
        self.register_buffer("speed_factors", torch.tensor(speed_factors, dtype=torch.float))
        self.register_buffer("yaw_rates", torch.tensor(yaw_rates, dtype=torch.float))
        self.register_buffer("log_probabilities", torch.log(probs / probs.sum()))
        self.focal_head_in = nn.Identity()
        self.scene_pool = MaskedMeanPool()
        self.mode_head = nn.Identity()  # the fixed logits pass through it, so the same hooks fit both backbones

    def forward(self, batch: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        require_keys(batch, ("agent_positions", "agent_valid", "agent_mask"), type(self).__name__)
        positions, valid = batch["agent_positions"], batch["agent_valid"]
        vel = recent_velocity(positions, valid, self.velocity_window, self.dt)  # [B, A, 2] agent frame, m/s
        speed = vel.norm(dim=-1)
        last = positions[..., -1, :]
        state = torch.cat([last, vel, speed[..., None], torch.atan2(vel[..., 1], vel[..., 0])[..., None]], dim=-1)
        focal_state = self.focal_head_in(state[:, 0])
        scene = self.scene_pool(state, batch["agent_mask"])
        traj = ctrv_rollout(last[:, 0], vel[:, 0], self.speed_factors, self.yaw_rates, self.num_future_steps, self.dt)
        logits = self.mode_head(self.log_probabilities.expand(traj.shape[0], -1))
        return {"trajectories": traj, "logits": logits, "focal_embedding": focal_state,
                "scene_embedding": scene}

