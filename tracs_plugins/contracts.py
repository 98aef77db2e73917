"""Data contracts shared by backbones, the StaR Map, scoring, trust and Lightning parts.

Every backbone adapter produces a :class:`Forecast`; everything downstream reads only
this contract, so swapping the backbone never changes the rest of the pipeline.
Trajectories are in the global (city) frame, in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import torch

from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["Forecast", "OtherAgentsForecast", "GroundTruth", "class_index", "class_name"]


def class_index(name: str) -> int:
    """Index of an agent class in :data:`AGENT_CLASSES`; raises with the allowed names."""
    try:
        return AGENT_CLASSES.index(name)
    except ValueError:
        raise ValueError(f"Expected an agent class in {list(AGENT_CLASSES)} but got {name!r}") from None


def class_name(index: int) -> str:
    return AGENT_CLASSES[int(index)]


@dataclass
class OtherAgentsForecast:
    """A backbone's predictions for the other agents of each scenario (optional).

    Attributes:
        positions: ``[B, A, T, 2]`` most likely future positions of up to A other agents.
        valid: ``[B, A]`` bool, which of the A slots hold an agent.
        agent_class: ``[B, A]`` long, index into :data:`AGENT_CLASSES` (-1 for other types).
    """

    positions: torch.Tensor
    valid: torch.Tensor
    agent_class: torch.Tensor


@dataclass
class GroundTruth:
    """The focal agent's observed future, for metrics and trust targets.

    Attributes:
        positions: ``[B, T, 2]`` global frame.
        valid: ``[B, T]`` bool (AV2 focal agents are fully observed; kept for generality).
    """

    positions: torch.Tensor
    valid: torch.Tensor


@dataclass
class Forecast:
    """A batch of backbone predictions for focal agents.

    Attributes:
        scenario_id: ``B`` scenario ids.
        track_id: ``B`` focal track ids.
        agent_class: ``[B]`` long, index into :data:`AGENT_CLASSES`.
        trajectories: ``[B, K, T, 2]`` candidate trajectories, global frame, metres.
        probabilities: ``[B, K]`` mode probabilities summing to 1.
        focal_embedding: ``[B, D]`` penultimate latent of the focal agent.
        scene_embedding: ``[B, D]`` latent averaged over the scene's agents.
        other_agents: optional predictions for the other agents.
    """

    scenario_id: list[str]
    track_id: list[str]
    agent_class: torch.Tensor
    trajectories: torch.Tensor
    probabilities: torch.Tensor
    focal_embedding: torch.Tensor
    scene_embedding: torch.Tensor
    other_agents: OtherAgentsForecast | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        b = len(self.scenario_id)
        if self.trajectories.ndim != 4 or self.trajectories.shape[-1] != 2:
            raise ValueError(
                f"Expected `trajectories` of shape [B, K, T, 2] but got {tuple(self.trajectories.shape)}"
            )
        checks = {
            "track_id": len(self.track_id),
            "agent_class": self.agent_class.shape[0],
            "trajectories": self.trajectories.shape[0],
            "probabilities": self.probabilities.shape[0],
            "focal_embedding": self.focal_embedding.shape[0],
            "scene_embedding": self.scene_embedding.shape[0],
        }
        for name, n in checks.items():
            if n != b:
                raise ValueError(f"Expected `{name}` to have batch size {b} (len(scenario_id)) but got {n}")
        if tuple(self.probabilities.shape) != tuple(self.trajectories.shape[:2]):
            raise ValueError(
                "Expected `probabilities` of shape [B, K] matching `trajectories` "
                f"{tuple(self.trajectories.shape[:2])} but got {tuple(self.probabilities.shape)}"
            )

    @property
    def batch_size(self) -> int:
        return len(self.scenario_id)

    @property
    def num_modes(self) -> int:
        return int(self.trajectories.shape[1])

    @property
    def agent_type(self) -> list[str]:
        """Class names of the focal agents (the contract's ``agent_type[B]``)."""
        return [class_name(i) for i in self.agent_class.tolist()]

    def rows(self, start: int, stop: int) -> Forecast:
        """Rows ``start:stop`` (views of the tensors; the caller's object is not changed)."""
        sl = slice(start, stop)
        other = None
        if self.other_agents is not None:
            oa = self.other_agents
            other = OtherAgentsForecast(oa.positions[sl], oa.valid[sl], oa.agent_class[sl])
        return replace(
            self,
            scenario_id=self.scenario_id[sl],
            track_id=self.track_id[sl],
            agent_class=self.agent_class[sl],
            trajectories=self.trajectories[sl],
            probabilities=self.probabilities[sl],
            focal_embedding=self.focal_embedding[sl],
            scene_embedding=self.scene_embedding[sl],
            other_agents=other,
            extras={},
        )

    def to(self, device: torch.device | str) -> Forecast:
        """A copy with every tensor on ``device`` (the caller's object is not changed)."""
        moved = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, torch.Tensor):
                moved[f.name] = value.to(device)
        if self.other_agents is not None:
            oa = self.other_agents
            moved["other_agents"] = OtherAgentsForecast(
                oa.positions.to(device), oa.valid.to(device), oa.agent_class.to(device)
            )
        return replace(self, **moved)
