"""``ComplianceStream``: TraCS scores frame by frame, recomputing only what a frame changed.

Per map (once, at construction): the rules are compiled (one ``TraCSScorer``) and the
map's StaR Map features are prepared (the same shared map part ``TraCSScorer`` uses).
Per frame: the history window slides, the other agents' last states are read from the
window, and the program's atoms are recomputed by input group, each only when its
inputs differ from the previous frame's:

========================  =============================================================
group                     inputs
========================  =============================================================
``context`` (``is_*``)    the focal agent's class (computed once)
``kinematics``            the candidates and the last two focal positions
``map:<feature>``         the candidates and the last two focal positions (velocities);
                          ``focal_lane`` also the whole focal window
``agents:<class>``        as ``map``, plus that class's agents in the window
========================  =============================================================

The compiled program then runs on the atoms, eq. 3 and eq. 4 follow. The result equals
``TraCSScorer.score`` on the window's scene (:func:`~tracs_plugins.stream.frames.score_from_scratch`).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch

from tracs_plugins.constants import AV2_HISTORY_STEPS
from tracs_plugins.scene import Scene, load_scene
from tracs_plugins.scorer import Rules, StarMapSettings, TraCSScorer
from tracs_plugins.scoring import DEFAULT_EPS, scores_one_row
from tracs_plugins.sources import Normal
from tracs_plugins.starmap import SceneFeatures, StarMapConfig
from tracs_plugins.starmap.agents import AgentStates
from tracs_plugins.vocabulary import (
    AGENT_CLASSES,
    AGENT_FEATURES,
    AV2_OBJECT_TYPE_TO_CLASS,
    CONTEXT_ATOMS,
    lookup,
)

from .frames import Frame, StreamError, focal_class_of

__all__ = ["ComplianceStream", "StreamScores", "map_scene"]

_TOKENS = itertools.count()


@dataclass
class StreamScores:
    """TraCS outputs of one frame (float64, CPU).

    Attributes:
        timestep: the frame's timestep.
        point_probability: ``[K, T]`` P(C | x_t).
        symbolic: ``[K]`` eq. 3 scores (sum to 1).
        fused: ``[K]`` eq. 4 probabilities, None without a weight.
        weight: the fusion weight used (None without one).
        recomputed: the atom groups this frame recomputed (the others were reused).
        seconds: wall time of the ``update`` call.
    """

    timestep: int
    point_probability: torch.Tensor
    symbolic: torch.Tensor
    fused: torch.Tensor | None
    weight: float | None
    recomputed: tuple[str, ...]
    seconds: float


def _group_of(atom: str) -> str:
    voc = lookup(atom)
    if voc is None:  # the scorer's program only holds vocabulary atoms; the StaR Map names the bad one
        return "kinematics"
    if voc.name in CONTEXT_ATOMS:
        return "context"
    if voc.argument is None:
        return "kinematics"
    feature = str(voc.argument)
    return f"agents:{feature}" if feature in AGENT_FEATURES else f"map:{feature}"


def map_scene(map_path: str | Path, focal_track_id: str, scenario_id: str | None = None) -> Scene:
    """A :class:`Scene` holding only a map (an AV2 ``log_map_archive_*.json``) and no tracks.

    What a stream needs when there is no recorded scenario: the map (with its file digest,
    so its prepared features are shared) and the focal track id the frames will carry.
    """
    from av2.datasets.motion_forecasting.data_schema import ArgoverseScenario

    from tracs_plugins.av2io import read_map_file
    from tracs_plugins.scene import static_map_from_json

    path = Path(map_path)
    map_file = read_map_file(path)
    try:
        static_map = static_map_from_json(map_file.json, path)
    except Exception as exc:  # av2's own parser: name the file
        raise StreamError(f"{path}: av2 cannot load this map ({type(exc).__name__}: {exc})") from exc
    sid = scenario_id or path.stem.replace("log_map_archive_", "")
    scenario = ArgoverseScenario(scenario_id=sid, timestamps_ns=np.zeros(0, dtype=np.int64), tracks=[],
                                 focal_track_id=str(focal_track_id), city_name="", map_id=None, slice_id="")
    scene = Scene(scenario, static_map, map_file.json, path.parent, 0)
    scene.set_map_digest(map_file.digest)
    return scene


def _base_scene(scene_or_map: Scene | str | Path, focal_track_id: str | None) -> Scene:
    if isinstance(scene_or_map, str | Path):
        path = Path(scene_or_map)
        if path.is_file():  # a map JSON alone
            if focal_track_id is None:
                raise ValueError("Expected `focal_track_id` with a map file (there is no scenario to take it from)")
            return map_scene(path, focal_track_id)
        return load_scene(path)
    if not hasattr(scene_or_map, "static_map") or not hasattr(scene_or_map, "map_json"):
        raise TypeError(
            f"Expected `scene_or_map` to be a tracs Scene, a scenario folder or a map JSON but got "
            f"{type(scene_or_map).__name__}"
        )
    return scene_or_map


class ComplianceStream:
    """Per-candidate TraCS scores of a live focal agent, one observation frame at a time.

    Args:
        rules: as for :class:`~tracs_plugins.scorer.TraCSScorer` (compiled once, reused).
        scene_or_map: a loaded :class:`~tracs_plugins.scene.Scene`, a scenario folder, or an AV2
            map JSON (``log_map_archive_*.json``, then ``focal_track_id`` is required): its map
            is used (prepared once) and, unless given, its focal track id. A scene's recorded
            agents are not: the agents come from the frames.
        history_steps: length H of the sliding history window, in timesteps.
        focal_track_id: the focal agent's track id (default: the scene's).
        starmap: StaR Map settings, as for ``TraCSScorer``.
        eps: clamp of P(C) before the log of eq. 3.
        target: program target (default: the program's).
        w: default fusion weight per frame (None: no fusion unless ``update`` gets one).

    Example::

        stream = ComplianceStream("all", scene, history_steps=50)
        for frame in frames_from_scene(scene):
            scores = stream.update(frame)      # scores.symbolic [K], scores.fused [K]
    """

    def __init__(
        self,
        rules: Rules,
        scene_or_map: Scene | str | Path,
        history_steps: int = AV2_HISTORY_STEPS,
        *,
        focal_track_id: str | None = None,
        starmap: StarMapSettings = None,
        eps: float = DEFAULT_EPS,
        target: str | None = None,
        w: float | None = None,
    ) -> None:
        if not isinstance(history_steps, int) or isinstance(history_steps, bool) or history_steps < 1:
            raise ValueError(f"Expected `history_steps` to be a positive int but got {history_steps!r}")
        self.scorer = TraCSScorer(rules, starmap, eps, target)
        self.config: StarMapConfig = self.scorer.starmap_config or StarMapConfig()
        self.base = _base_scene(scene_or_map, focal_track_id)
        self.history_steps = history_steps
        self.focal_track_id = str(self.base.scenario.focal_track_id if focal_track_id is None else focal_track_id)
        self.w = None if w is None else float(w)
        self.scenario_id = str(self.base.scenario_id)
        self._digest = self.base.map_digest or f"tracs-stream-{next(_TOKENS)}-{id(self)}"
        atoms: Mapping[str, Any] = self.scorer.required_atoms
        self._groups: dict[str, dict[str, Any]] = {}
        for atom, kind in atoms.items():
            self._groups.setdefault(_group_of(atom), {})[atom] = kind
        self._needs_focal_lane = "map:focal_lane" in self._groups
        self._context_atoms = frozenset(self._groups.get("context", {}))
        # prepared once per map and config (the focal lane, which needs a history, is redone per frame)
        self._map_features = self._map_for(np.full((history_steps, 2), np.nan))
        self.reset()

    # -- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the frames seen (the map preparation and the compiled program are kept)."""
        self._table = _AgentTable()
        h = self.history_steps
        self._focal_ring = np.full((h, 2), np.nan)  # focal position of timestep s at row s % H
        self._focal_ring_step = np.full(h, np.iinfo(np.int64).min, dtype=np.int64)
        self._last_timestep: int | None = None
        self._cache: dict[str, tuple[Any, dict[str, Any]]] = {}
        self._focal_class: str | None = None

    @property
    def last_timestep(self) -> int | None:
        """Timestep of the last frame (None before the first)."""
        return self._last_timestep

    # -- per frame -----------------------------------------------------------------------------
    def update(self, frame: Frame, w: float | None = None) -> StreamScores:
        """Add ``frame`` (the next one in time) and score its candidates.

        Args:
            frame: observations at one timestep and the backbone's K candidates.
            w: fusion weight for this frame (default: the stream's ``w``; None: no fusion).

        Raises:
            StreamError: a frame not later than the previous one, or one without the focal agent.
        """
        t0 = time.perf_counter()
        if self._last_timestep is not None and frame.timestep <= self._last_timestep:
            raise StreamError(
                f"frames must arrive in time order: timestep {frame.timestep} after {self._last_timestep}; "
                "call reset() to start over"
            )
        focal_class = focal_class_of(frame, self.focal_track_id)  # also checks that the focal agent is there
        history = self._add(frame)
        feats = SceneFeatures(
            scenario_id=self.scenario_id,
            map_features=self._map_for(history) if self._needs_focal_lane else self._map_features,
            agents=self._table.agents(frame.timestep, frame.timestep - self.history_steps + 1,
                                      self.config.agent_max_staleness_steps, self.focal_track_id),
            focal_class=focal_class,
            history=history,
        )
        if focal_class != self._focal_class:
            self._cache.pop("context", None)
            self._focal_class = focal_class
        traj = frame.trajectories
        motion = (traj.shape, traj.tobytes(), history[-2:].tobytes())
        sources: dict[str, Any] = {}
        stale: dict[str, Any] = {}
        for group in self._groups:
            key = self._input_key(group, motion, history, feats)
            hit = self._cache.get(group)
            if hit is not None and hit[0] == key:
                sources.update(hit[1])
            else:
                stale[group] = key
        if stale:  # one StaR Map call for every stale group (probes and kinematics shared)
            wanted = {a: kind for g in stale for a, kind in self._groups[g].items()}
            values = self.scorer.starmap.sources(feats, traj, wanted)
            sources.update(values)
            for group, key in stale.items():
                self._cache[group] = (key, {a: values[a] for a in self._groups[group] if a in values})
        recomputed = tuple(stale)
        missing = [a for a in self.scorer.required_atoms if a not in sources]
        if missing:
            raise StreamError(f"the StaR Map returned no values for atoms {missing}; the program needs them")
        k, t = traj.shape[:2]
        point = self._point_probability(sources, k, t)
        weight = self.w if w is None else float(w)
        symbolic, fused = scores_one_row(point, frame.probabilities, weight, self.scorer.eps)
        self._last_timestep = frame.timestep
        return StreamScores(frame.timestep, torch.from_numpy(point), symbolic, fused, weight, recomputed,
                            time.perf_counter() - t0)

    # -- internals -----------------------------------------------------------------------------
    def _map_for(self, history: np.ndarray) -> Any:
        """The map features (shared map part; the focal lane from ``history``)."""
        proxy = SimpleNamespace(
            static_map=self.base.static_map,
            map_json=self.base.map_json,
            map_digest=self._digest,
            scenario=SimpleNamespace(scenario_id=self.scenario_id, focal_track_id=self.focal_track_id, tracks=[]),
            scenario_id=self.scenario_id,
            focal_history=history,
            focal_class=None,
            num_history_steps=len(history),
            _cache=None,
        )
        return SceneFeatures.from_scene(proxy, self.config).map_features

    def _add(self, frame: Frame) -> np.ndarray:
        """Record the frame's states; the focal history window ``[H, 2]`` (NaN where unobserved)."""
        h, now = self.history_steps, frame.timestep
        self._table.prune(now - h + 1)
        self._table.add(frame)
        i = frame.track_ids.index(self.focal_track_id)
        self._focal_ring[now % h] = frame.positions[i]
        self._focal_ring_step[now % h] = now
        steps = np.arange(now - h + 1, now + 1)
        rows = steps % h
        seen = self._focal_ring_step[rows] == steps
        history = np.full((h, 2), np.nan)
        history[seen] = self._focal_ring[rows[seen]]
        return history

    def _point_probability(self, sources: Mapping[str, Any], k: int, t: int) -> np.ndarray:
        """``[K, T]`` P(C | x_t): the compiled program on the flat StaR Map outputs.

        The values are the StaR Map's own (checked there), so the program's input checks are
        skipped (:meth:`CompiledProgram.evaluate_flat`); a NaN would still fail eq. 3's check.
        Context atoms (constant over a frame) go in as scalars.
        """
        n = k * t
        env: dict[str, Any] = {}
        for atom, v in sources.items():
            if isinstance(v, Normal):
                env[atom] = Normal(v.mean.reshape(-1), v.std.reshape(-1))
            elif atom in self._context_atoms:
                env[atom] = np.float64(v.flat[0]) if v.size else np.float64(0.0)
            else:
                env[atom] = v.reshape(-1)
        return np.asarray(self.scorer.program.evaluate_flat(env, n, self.scorer.target)).reshape(k, t)

    def _input_key(self, group: str, motion: tuple, history: np.ndarray, feats: SceneFeatures) -> Any:
        if group == "context":
            return (motion[0], feats.focal_class)
        if group == "map:focal_lane":
            return (motion, history.tobytes())
        if group.startswith("agents:"):
            cls = group.split(":", 1)[1]
            a = feats.agents
            return (motion, a.last_position[cls].tobytes(), a.last_velocity[cls].tobytes(),
                    a.lag_steps[cls].tobytes())
        return motion


class _AgentTable:
    """The latest state of every track seen, as arrays with one row per track.

    Why: a frame updates its tracks' rows with a few array assignments, and the per-class
    agent arrays of the window are masks and gathers, instead of a Python pass over every
    track's states per frame. Rows are read in track-id order (the order ``TraCSScorer``'s
    window scene has, which the StaR Map's seeded per-agent samples follow).
    """

    _CLASS_CODE = {c: i for i, c in enumerate(AGENT_CLASSES)}

    def __init__(self) -> None:
        self.slot: dict[str, int] = {}
        self.ids: list[str] = []
        self.position = np.zeros((0, 2))
        self.velocity = np.zeros((0, 2))
        self.step = np.zeros(0, dtype=np.int64)
        self.code = np.zeros(0, dtype=np.int64)  # AGENT_CLASSES index, -1 for other AV2 types
        self.order = np.zeros(0, dtype=np.intp)  # rows in track-id order

    def _grow(self, new: list[str]) -> None:
        n0 = len(self.ids)
        for i, tid in enumerate(new):
            self.slot[tid] = n0 + i
        self.ids.extend(new)
        m = len(new)
        self.position = np.concatenate([self.position, np.full((m, 2), np.nan)])
        self.velocity = np.concatenate([self.velocity, np.full((m, 2), np.nan)])
        self.step = np.concatenate([self.step, np.full(m, np.iinfo(np.int64).min, dtype=np.int64)])
        self.code = np.concatenate([self.code, np.full(m, -1, dtype=np.int64)])
        self.order = np.array(sorted(range(len(self.ids)), key=self.ids.__getitem__), dtype=np.intp)

    def prune(self, start: int) -> None:
        """Drop the tracks last seen before timestep ``start`` once they are most of the table,
        so a long-running stream keeps only about the window's tracks (amortised: rare rebuilds)."""
        old = self.step < start
        stale = int(np.count_nonzero(old))
        if stale <= max(32, len(self.ids) // 2):
            return
        keep = (~old).nonzero()[0]
        self.ids = [self.ids[i] for i in keep]
        self.slot = {tid: i for i, tid in enumerate(self.ids)}
        self.position, self.velocity = self.position[keep], self.velocity[keep]
        self.step, self.code = self.step[keep], self.code[keep]
        self.order = np.array(sorted(range(len(self.ids)), key=self.ids.__getitem__), dtype=np.intp)

    def add(self, frame: Frame) -> None:
        new = [tid for tid in frame.track_ids if tid not in self.slot]
        if new:
            self._grow(new)
        rows = np.fromiter((self.slot[tid] for tid in frame.track_ids), dtype=np.intp, count=len(frame.track_ids))
        self.position[rows] = frame.positions
        self.velocity[rows] = frame.velocities
        self.step[rows] = frame.timestep
        codes = self._CLASS_CODE
        self.code[rows] = [codes.get(AV2_OBJECT_TYPE_TO_CLASS.get(o), -1) for o in frame.object_types]

    def agents(self, now: int, start: int, max_age: int, focal: str) -> AgentStates:
        """Per class, the last state of each track seen in the window ``start .. now`` whose class
        is known, no older than ``max_age`` steps and finite, except the focal track."""
        order = self.order
        step, code = self.step[order], self.code[order]
        pos, vel = self.position[order], self.velocity[order]
        keep = (code >= 0) & (step >= start) & (now - step <= max_age)
        keep &= np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1)
        if focal in self.slot:
            keep &= order != self.slot[focal]
        pos_of, vel_of, lag_of = {}, {}, {}
        for i, cls in enumerate(AGENT_CLASSES):
            sel = keep & (code == i)
            pos_of[cls] = pos[sel]
            vel_of[cls] = vel[sel]
            lag_of[cls] = (now - step[sel]).astype(np.float64)
        return AgentStates(pos_of, vel_of, lag_of)
