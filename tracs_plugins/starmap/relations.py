"""The ten transitional relations of one feature type, per state and sampled map.

A probe answers ``relation -> [M, N]`` samples (0/1 or a degree in [0, 1] for
Probability relations, metres for ``distance``) for M states with positions ``x``,
extrapolated next positions ``x' = x + dt * x_dot`` and the N samples of the feature.
Shared intermediate results (distance at x and x', inside tests, segment hits) are
computed once per probe and reused by every relation that needs them.
The probes are :class:`~.map_probe.MapProbe` (static feature types) and
:class:`~.agent_probe.AgentProbe` (other agents); this module holds what they share: the
definitions below and the value of a relation to a feature type the scene does not have.

Definitions (appendix A.1 of the paper, choices it leaves open in ``docs/starmap.md``):

- over: x in the area (areas); within ``line_tolerance`` (lines); inside the disc (agents).
- distance: shapely distance (0 inside an area).
- approaches: distance(x') < distance(x) (or, with ``approach_metric="vertices"``, the
  paper's literal distance to the nearest vertex of X).
- enters / exits: over flips from false to true / true to false between x and x'.
- intersects: the closed step segment [x, x'] meets the feature (lines: within tolerance).
- crosses: the step segment meets both the feature's interior and exterior (areas, discs),
  or properly crosses a line (lines): shapely's ``crosses``.
- follows / opposes: clamp(+-cos(x_dot, tangent), 0, 1), tangent of the nearest central
  line segment (lines: themselves; lanes: their centerlines; agents: their velocity).
- faces: moving, and the look-ahead segment [x, x + faces_range * x_dot/|x_dot|] meets the feature.
"""

from __future__ import annotations

from .config import StarMapConfig

__all__ = ["absent_value"]


def absent_value(relation: str, config: StarMapConfig) -> float:
    """The value of a relation to a feature type the scene does not have."""
    return float(config.absent_distance) if relation == "distance" else 0.0


