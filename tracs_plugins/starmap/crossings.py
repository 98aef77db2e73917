"""Pedestrian crossings as polygon rings and central lines.

An av2 crossing is two edges; its polygon is edge1 + reversed edge2 (edge2 first turned to
run like edge1), and its central line (the ``directions`` of ``follows``) the mean of the two.
Kept apart from the map part because the rings are read in one pass over the av2 points.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from operator import attrgetter
from typing import Any

import numpy as np

from .av2_points import _points_xy, _polyline_xy

_EDGE1_POINTS, _EDGE2_POINTS = attrgetter("edge1.waypoints"), attrgetter("edge2.waypoints")


def _crossing_rings(crossings: list[Any]) -> tuple[np.ndarray, np.ndarray, Callable[[], list]]:
    """The crossings' polygon rings (edge1 + reversed edge2, edge2 first turned to run like edge1:
    their directions' dot product >= 0) back to back, their lengths, and a callable giving
    each crossing's ``(edge1, turned edge2)``. The av2 ``Point`` objects are put in ring order
    (a crossing's edges have a few points each) and read in one pass."""
    n = len(crossings)
    try:
        first, second = list(map(_EDGE1_POINTS, crossings)), list(map(_EDGE2_POINTS, crossings))
        points: list[Any] = []
        for e1, e2 in zip(first, second, strict=True):
            a, b, c, d = e1[0], e1[-1], e2[0], e2[-1]
            # the dot product of the edges' directions, formed as numpy forms it
            turn = (b.x - a.x) * (d.x - c.x) + (b.y - a.y) * (d.y - c.y) < 0
            points += e1
            points += e2 if turn else e2[::-1]
        xy = _points_xy(points)
    except AttributeError:  # not av2 Points
        blocks = []
        first = [_polyline_xy(pc.edge1) for pc in crossings]
        second = [_polyline_xy(pc.edge2) for pc in crossings]
        for e1, e2 in zip(first, second, strict=True):
            d1, d2 = e1[-1] - e1[0], e2[-1] - e2[0]
            turn = d1[0] * d2[0] + d1[1] * d2[1] < 0
            blocks += [e1, e2 if turn else e2[::-1]]
        xy = np.concatenate(blocks) if blocks else np.zeros((0, 2))
    l1 = np.fromiter(map(len, first), dtype=np.intp, count=n)
    ring_len = l1 + np.fromiter(map(len, second), dtype=np.intp, count=n)
    return xy, ring_len, partial(_crossing_edges, xy, ring_len, l1)


def _crossing_edges(
    xy: np.ndarray, ring_len: np.ndarray, l1: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each crossing's ``(edge1, edge2 turned to run like edge1)`` from :func:`_crossing_rings`' rings."""
    out = []
    start = 0
    for length, k in zip(ring_len.tolist(), l1.tolist(), strict=True):
        ring = xy[start : start + length]
        out.append((ring[:k], ring[k:][::-1]))
        start += length
    return out


def _crossing_mids(edges: Callable[[], list]) -> list[np.ndarray]:
    """The crossings' central lines: the mean of the two edges (their ends' midpoints when of unequal lengths)."""
    return [
        0.5 * (e1 + e2) if len(e1) == len(e2) else np.stack([0.5 * (e1[0] + e2[0]), 0.5 * (e1[-1] + e2[-1])])
        for e1, e2 in edges()
    ]
