"""Reactive TraCS: compliance scores frame by frame for a live focal agent.

``ComplianceStream(rules, scene_or_map, history_steps=50).update(frame)`` scores one
observation frame's K candidates, reusing the compiled program, the map's prepared
features and every atom whose inputs the frame did not change; the result equals a
from-scratch :class:`~tracs_plugins.scorer.TraCSScorer` on the window's scene
(:func:`score_from_scratch`). ``tracs stream replay SCENARIO_DIR`` replays a recorded
scenario. See ``docs/stream.md``.
"""

from .compliance import ComplianceStream, StreamScores, map_scene
from .frames import (
    Frame,
    StreamError,
    fan_candidates,
    frame_forecast,
    frames_from_scene,
    recorded_candidates,
    score_from_scratch,
    window_frames,
    window_scene,
)

__all__ = [
    "ComplianceStream",
    "Frame",
    "StreamError",
    "StreamScores",
    "fan_candidates",
    "frame_forecast",
    "frames_from_scene",
    "map_scene",
    "recorded_candidates",
    "score_from_scratch",
    "window_frames",
    "window_scene",
]
