"""Other agents' futures from the backbone's own predictions, selected as the TraCS authors do.

A backbone that predicts every agent of the scene (QCNet, for example) can hand those
predictions to the StaR Map through :class:`~tracs_plugins.contracts.OtherAgentsForecast`
instead of the constant-velocity extrapolation used otherwise. The authors' evaluation
(``tracs/av2/av2_loader.py`` of ``simon-kohaut/TraCS``, ``AV2AgentLoader``) does not keep
every agent; :class:`AgentSelection` reproduces their filter:

1. each other agent at its **most probable mode** (:func:`most_probable_others`);
2. **moving**: path length of that mode divided by ``T * dt`` above ``min_speed`` (0.25 m/s;
   the authors divide by the number of predicted steps T, not T - 1; agents below it are
   dropped, not kept as standing obstacles);
3. **close**: the smallest distance over the common steps between the agent's path and
   the focal agent's reference path at most ``max_distance`` (25 m, inclusive);
4. at most ``max_agents`` (15): if more pass, the nearest by that distance (stable order).

The focal reference path is the focal agent's most probable candidate by default. The
authors' loader measures against the *last* focal row of the submission file it reads
(every focal row overwrites the reference in turn); ``focal_mode="last"`` takes mode
K - 1 of the forecast instead, for a literal comparison.

Example:
    >>> import torch
    >>> from tracs_plugins.contracts import OtherAgentsForecast
    >>> t = torch.arange(1, 61, dtype=torch.float64)[:, None] * torch.tensor([1.0, 0.0])  # 10 m/s along x
    >>> others = OtherAgentsForecast(torch.stack([t, t * 0 + 3.0, t + 100.0])[None],
    ...                              torch.ones(1, 3, dtype=torch.bool), torch.zeros(1, 3, dtype=torch.long))
    >>> focal = (t * 0.1)[None, None].expand(1, 6, 60, 2)
    >>> select_other_agents(others, focal, torch.full((1, 6), 1 / 6)).valid.tolist()
    [[True, False, False]]
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import torch

from tracs_plugins.config_io import closest_names
from tracs_plugins.constants import AV2_DT
from tracs_plugins.contracts import OtherAgentsForecast

__all__ = [
    "AgentSelection",
    "AUTHORS_SELECTION",
    "agent_selection_from",
    "most_probable_others",
    "select_other_agents",
]


@dataclass(frozen=True)
class AgentSelection:
    """Which of a backbone's other-agent predictions the StaR Map sees (the authors' filter by default).

    Attributes:
        min_speed: m/s; an agent is moving when its predicted path length over ``T * dt`` exceeds it.
        max_distance: m; kept when its closest approach to the focal reference path is at most this.
        max_agents: at most this many (the nearest); None: no cap.
        focal_mode: the focal reference path, ``"most_probable"`` or ``"last"`` (mode K - 1).
        dt: seconds per predicted step.
    """

    min_speed: float = 0.25
    max_distance: float = 25.0
    max_agents: int | None = 15
    focal_mode: str = "most_probable"
    dt: float = AV2_DT

    def __post_init__(self) -> None:
        if self.focal_mode not in ("most_probable", "last"):
            raise ValueError(
                f"Expected `focal_mode` to be one of ['most_probable', 'last'] but got {self.focal_mode!r}"
            )
        if self.min_speed < 0 or self.max_distance < 0 or not self.dt > 0:
            raise ValueError("Expected `min_speed` >= 0, `max_distance` >= 0 and `dt` > 0")
        if self.max_agents is not None and (not isinstance(self.max_agents, int) or self.max_agents < 0):
            raise ValueError(f"Expected `max_agents` to be an int >= 0 or None but got {self.max_agents!r}")


#: The TraCS authors' selection: moving (> 0.25 m/s), within 25 m, at most 15.
AUTHORS_SELECTION = AgentSelection()


_SELECTION_FIELDS: dict[str, str] = {
    "min_speed": "a number", "max_distance": "a number", "dt": "a number", "max_agents": "an int or null",
    "focal_mode": "a string",
}


def agent_selection_from(value: Any) -> AgentSelection | None:
    """An :class:`AgentSelection` from None, an AgentSelection or a mapping of its fields (a
    config file's or a caller's): the one parser for the callback's and the trust head's option.

    Raises:
        TypeError: ``value`` is none of these.
        ValueError: naming the offending ``agent_selection`` field (unknown ones with the
            closest names).
    """
    if value is None or isinstance(value, AgentSelection):
        return value
    if not isinstance(value, Mapping):
        raise TypeError(f"Expected `agent_selection` to be an AgentSelection, a mapping of its fields "
                        f"{sorted(_SELECTION_FIELDS)} or None but got {type(value).__name__} {value!r}")
    known = {f.name for f in fields(AgentSelection)}
    kwargs: dict[str, Any] = {}
    for key, item in value.items():
        if key not in known:
            close = closest_names(str(key), known)
            hint = f"; did you mean {' or '.join(repr('agent_selection.' + c) for c in close)}?" if close else ""
            raise ValueError(f"unknown key 'agent_selection.{key}'{hint} (valid keys of agent_selection: "
                             f"{', '.join(sorted(known))})")
        kind = _SELECTION_FIELDS[key]
        ok = {
            "a number": isinstance(item, (int, float)) and not isinstance(item, bool),
            "an int or null": item is None or (isinstance(item, int) and not isinstance(item, bool)),
            "a string": isinstance(item, str),
        }[kind]
        if not ok:
            raise ValueError(f"Expected `agent_selection.{key}` to be {kind} but got {item!r}")
        kwargs[key] = float(item) if kind == "a number" else item
    try:
        return AgentSelection(**kwargs)
    except ValueError as exc:
        raise ValueError(f"`agent_selection`: {exc}") from None


def most_probable_others(positions: Any, probabilities: Any, valid: Any, agent_class: Any) -> OtherAgentsForecast:
    """An ``OtherAgentsForecast`` holding each agent's most probable mode.

    Args:
        positions: ``[B, A, M, T, 2]`` the backbone's M modes per other agent (global frame).
        probabilities: ``[B, A, M]`` mode probabilities (ties: the lower mode index).
        valid: ``[B, A]`` bool.
        agent_class: ``[B, A]`` long, index into ``AGENT_CLASSES`` (-1 for other types).
    """
    pos = torch.as_tensor(positions)
    prob = torch.as_tensor(probabilities)
    if pos.ndim != 5 or pos.shape[-1] != 2 or tuple(prob.shape) != tuple(pos.shape[:3]):
        raise ValueError(
            f"Expected `positions` [B, A, M, T, 2] and `probabilities` [B, A, M] but got {tuple(pos.shape)} and "
            f"{tuple(prob.shape)}"
        )
    best = prob.argmax(dim=-1)  # first maximum
    index = best[..., None, None, None].expand(*pos.shape[:2], 1, *pos.shape[3:])
    chosen = pos.gather(2, index).squeeze(2)
    return OtherAgentsForecast(chosen, torch.as_tensor(valid).bool(), torch.as_tensor(agent_class).long())


def select_other_agents(
    others: OtherAgentsForecast,
    focal_trajectories: Any,
    focal_probabilities: Any,
    selection: AgentSelection = AUTHORS_SELECTION,
) -> OtherAgentsForecast:
    """``others`` with ``valid`` cleared for every agent the selection drops (shapes unchanged).

    Args:
        others: one path per other agent ``[B, A, T, 2]`` (e.g. from :func:`most_probable_others`).
        focal_trajectories: ``[B, K, T_f, 2]`` the focal agent's candidates.
        focal_probabilities: ``[B, K]``.
        selection: the filter's settings.
    """
    pos = others.positions.detach().to(torch.float64)
    focal = torch.as_tensor(focal_trajectories).detach().to(device=pos.device, dtype=torch.float64)
    prob = torch.as_tensor(focal_probabilities).detach().to(pos.device)
    b, a, t = pos.shape[:3]
    if focal.ndim != 4 or focal.shape[0] != b or tuple(prob.shape) != tuple(focal.shape[:2]):
        raise ValueError(
            f"Expected `focal_trajectories` [B={b}, K, T, 2] and `focal_probabilities` [B, K] but got "
            f"{tuple(focal.shape)} and {tuple(prob.shape)}"
        )
    mode = prob.argmax(dim=-1) if selection.focal_mode == "most_probable" else torch.full(
        (b,), focal.shape[1] - 1, device=pos.device, dtype=torch.long)
    ref = focal[torch.arange(b, device=pos.device), mode]  # [B, T_f, 2]
    valid = others.valid.to(pos.device).bool().clone()
    finite = torch.isfinite(pos).all(dim=-1)  # [B, A, T]
    step = (pos[:, :, 1:] - pos[:, :, :-1]).norm(dim=-1)
    step = torch.where(finite[:, :, 1:] & finite[:, :, :-1], step, torch.zeros((), dtype=step.dtype))
    speed = step.sum(dim=-1) / (t * selection.dt)
    n = min(t, ref.shape[1])
    gap = (pos[:, :, :n] - ref[:, None, :n]).norm(dim=-1)
    gap = torch.where(finite[:, :, :n], gap, torch.full((), float("inf"), dtype=gap.dtype))
    closest = gap.amin(dim=-1) if n else torch.full((b, a), float("inf"), dtype=pos.dtype)
    keep = valid & (speed > selection.min_speed) & (closest <= selection.max_distance)
    if selection.max_agents is not None:
        for row in range(b):
            idx = keep[row].nonzero().flatten()
            if len(idx) > selection.max_agents:
                order = torch.sort(closest[row, idx], stable=True).indices
                drop = idx[order[selection.max_agents:]]
                keep[row, drop] = False
    return OtherAgentsForecast(others.positions, keep.to(others.valid.device), others.agent_class)
