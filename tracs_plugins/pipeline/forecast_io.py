"""A Forecast as plain NumPy arrays, the form in which it crosses to a scoring process.

Only what the heavy scoring stage reads travels (ids, classes, trajectories,
probabilities, other agents' futures); latents stay in the parent process, where the
trust gate needs them. NumPy arrays pickle without torch's shared-memory machinery.
"""

from __future__ import annotations

from typing import Any

import torch

from tracs_plugins.contracts import Forecast, OtherAgentsForecast

__all__ = ["forecast_to_arrays", "forecast_from_arrays", "slice_arrays"]


def forecast_to_arrays(forecast: Forecast) -> dict[str, Any]:
    """The parts of a Forecast the scoring stage reads, as numpy (cheap to pickle)."""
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
    """The Forecast of :func:`forecast_to_arrays` (empty latents: the scoring stage does not read them)."""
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


def slice_arrays(arrays: dict[str, Any], rows: slice) -> dict[str, Any]:
    """Rows ``rows`` of :func:`forecast_to_arrays`' output (every entry is batch-first)."""
    return {k: tuple(a[rows] for a in v) if isinstance(v, tuple) else v[rows] for k, v in arrays.items()}
