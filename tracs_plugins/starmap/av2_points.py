"""Reading av2 map objects into NumPy arrays fast.

Reading a map is dominated by av2's per-point ``xyz`` arrays; these helpers read the ``Point``
attributes directly (the same numbers) and are shared by the lane table, the crossings and
the map part.
"""

from __future__ import annotations

from operator import attrgetter
from typing import Any

import numpy as np


def _xy(points: Any) -> np.ndarray:
    return np.asarray(points, dtype=np.float64)[:, :2]


def _centerline_array(cl: list | None) -> np.ndarray | None:
    """``[n, 2]`` of a JSON ``centerline`` (a list of ``{x, y, z}``), None when missing."""
    if not cl:
        return None
    return np.array([[p["x"], p["y"]] for p in cl], dtype=np.float64)


_X, _Y = attrgetter("x"), attrgetter("y")


def _points_xy(points: list[Any]) -> np.ndarray:
    """``[n, 2]`` x/y of a list of av2 ``Point`` objects (two ``fromiter`` passes, no per-point tuples)."""
    n = len(points)
    out = np.empty((n, 2), dtype=np.float64)
    out[:, 0] = np.fromiter(map(_X, points), dtype=np.float64, count=n)
    out[:, 1] = np.fromiter(map(_Y, points), dtype=np.float64, count=n)
    return out


def _points_of(obj: Any) -> list[Any] | None:
    """The av2 ``Point`` list of a ``Polyline`` (``waypoints``) or ``DrivableArea`` (``area_boundary``)."""
    pts = getattr(obj, "waypoints", None)
    return getattr(obj, "area_boundary", None) if pts is None else pts


def _polyline_xy(obj: Any) -> np.ndarray:
    """``[n, 2]`` x/y of an av2 ``Polyline`` (``waypoints``) or ``DrivableArea`` (``area_boundary``).

    The same numbers as ``obj.xyz[:, :2]``, read from the av2 ``Point`` attributes directly:
    av2's ``xyz`` builds one array per point and stacks them on every call, the slowest
    step of reading a map.
    """
    pts = _points_of(obj)
    if pts is None:
        return _xy(obj.xyz)
    return _points_xy(pts)
