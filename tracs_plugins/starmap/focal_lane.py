"""The focal lane: the lane the focal agent occupies at its last observed step, and its successors.

It depends on the focal agent, not only on the map, so it is found per scene (by
:mod:`.scene_map`) from the shared map part's lanes.
"""

from __future__ import annotations

import numpy as np
import shapely

from .config import StarMapConfig
from .map_part import _MapPart


def _focal_lane(
    hist: np.ndarray, part: _MapPart, config: StarMapConfig
) -> tuple[int | None, list[np.ndarray]]:
    """The lane the focal agent occupies at the last observed step (``hist [H, 2]``), and its successors."""
    finite = np.flatnonzero(np.all(np.isfinite(hist), axis=1))
    if len(finite) == 0 or not part.lane_rows:
        return None, []
    lanes, poly_of, centerline_of = part.lanes, part.lane_poly_of, part.centerline_of
    p = hist[finite[-1]]
    heading = None
    if len(finite) >= 2:
        d = hist[finite[-1]] - hist[finite[-2]]
        if np.hypot(*d) > 1e-3:
            heading = d / np.hypot(*d)
    point = shapely.Point(p)
    best, best_score = None, np.inf
    for lane_id, poly in poly_of.items():
        dist_poly = poly.distance(point)
        if dist_poly > config.focal_lane_max_distance:
            continue
        line = shapely.LineString(centerline_of[lane_id])
        s = line.project(point)
        a, b = line.interpolate(max(s - 0.5, 0.0)), line.interpolate(min(s + 0.5, line.length))
        tangent = np.array([b.x - a.x, b.y - a.y])
        misalign = 0.0
        if heading is not None and np.hypot(*tangent) > 0:
            misalign = 1.0 - float(np.dot(tangent / np.hypot(*tangent), heading))
        score = dist_poly + 0.1 * line.distance(point) + 2.0 * misalign
        if score < best_score:
            best, best_score = lane_id, score
    if best is None:
        return None, []
    lines = [centerline_of[best]]
    frontier = [(best, 0.0)]
    seen = {best}
    while frontier:  # successors up to the look-ahead length, every branch
        lane_id, length = frontier.pop()
        length += float(np.sum(np.hypot(*np.diff(centerline_of[lane_id], axis=0).T)))
        if length >= config.focal_lane_lookahead:
            continue
        for succ in lanes[lane_id].successors:
            succ = int(succ)
            if succ in centerline_of and succ not in seen:
                seen.add(succ)
                lines.append(centerline_of[succ])
                frontier.append((succ, length))
    return best, lines
