"""The other agents' recorded futures in place of a backbone's predictions of them.

``tracs rules audit`` and ``tracs rules explain`` score a recorded (ground-truth) future,
so the interaction relations should read where the other agents really were, not a
constant-velocity guess. An agent absent at a future step is put :data:`ABSENT_OFFSET_M`
away from its last position, out of reach of every relation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from tracs_plugins.contracts import OtherAgentsForecast
from tracs_plugins.vocabulary import AGENT_CLASSES, AV2_OBJECT_TYPE_TO_CLASS

__all__ = ["ABSENT_OFFSET_M", "truth_other_agents"]

#: Where an agent that is not in the scene at a future step is put (metres from its last position).
ABSENT_OFFSET_M = 1.0e6


def truth_other_agents(scene: Any) -> OtherAgentsForecast:
    """The other agents' recorded futures of a :class:`~tracs_plugins.scene.Scene` as ``[1, A, T, 2]``."""
    h = scene.num_history_steps
    focal = str(scene.scenario.focal_track_id)
    rows, classes = [], []
    for track in scene.scenario.tracks:
        cls = AV2_OBJECT_TYPE_TO_CLASS.get(track.object_type.value)
        if cls is None or str(track.track_id) == focal:
            continue
        pos, valid = scene.track_positions(track)
        future, present = pos[h:], valid[h:]
        if not present.any():
            continue
        anchor = pos[valid][-1] if valid.any() else np.zeros(2)
        rows.append(np.where(present[:, None], future, anchor + ABSENT_OFFSET_M))
        classes.append(AGENT_CLASSES.index(cls))
    t = scene.num_future_steps
    positions = np.stack(rows)[None] if rows else np.zeros((1, 1, t, 2))
    valid = torch.ones((1, len(rows)), dtype=torch.bool) if rows else torch.zeros((1, 1), dtype=torch.bool)
    agent_class = torch.tensor([classes or [-1]], dtype=torch.long)
    return OtherAgentsForecast(torch.from_numpy(positions.astype(np.float64)), valid, agent_class)
