"""The Transitional StaR Map: atom values for every state of every candidate trajectory.

Example:
    >>> from tracs_plugins.starmap import StarMap, StarMapConfig
    >>> smap = StarMap(StarMapConfig(num_samples=32, seed=0))
    >>> # values = smap.sources(scene, trajectories[K, T, 2], ["over(bike_lane)", "speed"])
    >>> # values["over(bike_lane)"].shape == (K, T)
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from tracs_plugins.sources import Normal
from tracs_plugins.vocabulary import (
    AGENT_FEATURES,
    CONTEXT_ATOMS,
    FEATURE_TYPES,
    KINEMATICS,
    RELATIONS,
    SourceKind,
    lookup,
)

from . import compiled_moments
from .agent_probe import AgentProbe
from .config import StarMapConfig
from .errors import StarMapError
from .features import SceneFeatures
from .kinematics import KMH_PER_MS, Kinematics, kinematics
from .map_probe import MapProbe
from .members import check_members
from .probe_states import _States
from .relations import absent_value

__all__ = ["StarMap"]

log = logging.getLogger(__name__)

_MAX_STATES = 4096  # states per chunk: bounds the [pairs, N] temporaries of grids with 10^5 states


def _to_numpy(x: Any) -> tuple[np.ndarray, Any]:
    """A float64 numpy copy and the torch tensor it came from (or None)."""
    if hasattr(x, "detach"):
        return x.detach().cpu().double().numpy(), x
    return np.asarray(x, dtype=np.float64), None


class StarMap:
    """Computes vocabulary atoms (relations, kinematics, context) for candidate states.

    Args:
        config: sampling and relation settings; defaults to :class:`StarMapConfig`.
    """

    def __init__(self, config: StarMapConfig | None = None) -> None:
        self.config = config or StarMapConfig()
        self._draws: dict[tuple, np.ndarray] = {}  # seeded samples, drawn once per config

    # --- samples --------------------------------------------------------------------------
    def _drawn(self, key: tuple, draw: Any) -> np.ndarray:
        """The samples ``draw()`` for ``key`` under the current config, drawn once (read-only)."""
        full = (self.config.key, *key)
        out = self._draws.get(full)
        if out is None:
            if len(self._draws) > 256:
                self._draws.clear()
            out = draw()
            out.setflags(write=False)
            self._draws[full] = out
        return out

    def map_offsets(self, feature: str) -> np.ndarray:
        """``[N, 2]`` translations of feature type ``feature`` in the N sampled maps (seeded, read-only)."""

        def draw() -> np.ndarray:
            rng = np.random.default_rng([int(self.config.seed), FEATURE_TYPES.index(feature)])
            return rng.standard_normal((self.config.num_samples, 2)) * float(
                self.config.placement_std[feature]
            )

        return self._drawn(("map", feature), draw)

    def agent_draws(self, cls: str, count: int) -> np.ndarray:
        """``[N, A, 2]`` standard-normal draws of the A agents of class ``cls`` (scaled by their std; read-only)."""

        def draw() -> np.ndarray:
            rng = np.random.default_rng([int(self.config.seed), FEATURE_TYPES.index(cls)])
            return rng.standard_normal((self.config.num_samples, count, 2))

        return self._drawn(("agents", cls, int(count)), draw)

    # --- features -------------------------------------------------------------------------
    def features(self, scene: Any, other_agents: Any = None, batch_index: int = 0) -> SceneFeatures:
        """Scene features under this map's config (static parts cached on the scene)."""
        return SceneFeatures.from_scene(
            scene, self.config, other_agents=other_agents, batch_index=batch_index
        )

    # --- atoms ----------------------------------------------------------------------------
    def sources(
        self,
        scene_or_features: Any,
        trajectories: Any,
        atoms: Iterable[str] | Mapping[str, SourceKind],
        history: Any = None,
    ) -> dict[str, Any]:
        """Atom values for ``trajectories [K, T, 2]`` (global frame, metres) of one scene.

        Args:
            scene_or_features: a Scene or its :class:`SceneFeatures`.
            trajectories: ``[K, T, 2]`` numpy array or torch tensor.
            atoms: atom keys, or ``CompiledProgram.required_atoms`` (key -> SourceKind; the
                kind decides the returned form).
            history: ``[H, 2]`` focal history; defaults to the scene's.

        Returns:
            atom key -> ``[K, T]`` array (Probability/Boolean/Number) or ``Normal`` of two
            ``[K, T]`` arrays (Density), torch tensors on the input's device if it was torch.
        """
        feats = (
            scene_or_features
            if isinstance(scene_or_features, SceneFeatures)
            else self.features(scene_or_features)
        )
        traj, torch_ref = _to_numpy(trajectories)
        if traj.ndim != 3 or traj.shape[-1] != 2 or traj.shape[0] < 1 or traj.shape[1] < 1:
            raise StarMapError(f"Expected `trajectories` of shape [K, T, 2] but got {tuple(traj.shape)}")
        finite = np.isfinite(traj)
        bad = () if np.logical_and.reduce(finite, axis=None) else np.argwhere(~finite.all(axis=-1))
        if len(bad):
            k, t = bad[0]
            raise StarMapError(
                f"scene {feats.scenario_id}: trajectories contain {len(bad)} non-finite state(s), first at "
                f"mode k={k}, step t={t}; drop or repair NaN/inf predictions before scoring"
            )
        hist = feats.history if history is None else _to_numpy(history)[0]
        if hist is not None and (hist.ndim != 2 or hist.shape[-1] != 2):
            raise StarMapError(f"Expected `history` of shape [H, 2] but got {tuple(hist.shape)}")
        wanted = self._parse_atoms(atoms)
        kin = kinematics(traj, hist, self.config.dt, self.config.heading_min_speed)
        return _convert(self._compute(feats, traj, kin, wanted), torch_ref)

    def sources_batch(
        self,
        scenes: Sequence[Any],
        trajectories: Any,
        atoms: Iterable[str] | Mapping[str, SourceKind],
        other_agents: Any = None,
    ) -> dict[str, Any]:
        """``[B, K, T]`` atom values for a batch: one :meth:`sources` call per scene, stacked."""
        traj, torch_ref = _to_numpy(trajectories)
        if traj.ndim != 4 or len(scenes) != traj.shape[0]:
            raise StarMapError(
                f"Expected `trajectories` [B, K, T, 2] with B = len(scenes) = {len(scenes)} but got {tuple(traj.shape)}"
            )
        per_scene = []
        for b, scene in enumerate(scenes):
            feats = self.features(scene, other_agents=other_agents, batch_index=b)
            per_scene.append(self.sources(feats, traj[b], atoms))
        out: dict[str, Any] = {}
        for key, first in per_scene[0].items():
            if isinstance(first, Normal):
                out[key] = Normal(
                    np.stack([v[key].mean for v in per_scene]), np.stack([v[key].std for v in per_scene])
                )
            else:
                out[key] = np.stack([v[key] for v in per_scene])
        return _convert(out, torch_ref)

    # --- internals ------------------------------------------------------------------------
    def _parse_atoms(
        self, atoms: Iterable[str] | Mapping[str, SourceKind]
    ) -> dict[str, tuple[SourceKind, Any]]:
        """Atom key -> (the kind asked for, its vocabulary entry)."""
        kinds = dict(atoms) if isinstance(atoms, Mapping) else {a: None for a in atoms}
        parsed: dict[str, tuple[SourceKind, Any]] = {}
        for key, kind in kinds.items():
            voc = lookup(str(key))
            if voc is None:
                raise StarMapError(
                    f"atom `{key}` is not a StaR Map vocabulary atom; expected a relation(feature) over "
                    f"{list(RELATIONS)} x {list(FEATURE_TYPES)}, one of {list(KINEMATICS)} or {list(CONTEXT_ATOMS)}"
                )
            kind = voc.kind if kind is None else kind if isinstance(kind, SourceKind) else SourceKind(kind)
            if kind is not voc.kind and voc.kind.is_numeric != kind.is_numeric:
                raise StarMapError(
                    f"atom `{key}` is a {voc.kind.value} atom but was requested as {kind.value}; "
                    f"declare it as `source(..., {voc.kind.value})`"
                )
            parsed[str(key)] = (kind, voc)
        return parsed

    def states_sources(
        self,
        features: SceneFeatures,
        positions: Any,
        velocities: Any,
        atoms: Iterable[str] | Mapping[str, SourceKind],
    ) -> dict[str, Any]:
        """Atom values for free states ``positions [K, T, 2]`` with given ``velocities [K, T, 2]`` (m/s).

        For maps and landscapes, where the states are grid points rather than trajectories:
        speed comes from the velocity, acceleration and yaw rate are 0, and step t still
        means future step t+1 for the other agents.
        """
        pos, torch_ref = _to_numpy(positions)
        vel = _to_numpy(velocities)[0]
        if pos.ndim != 3 or pos.shape[-1] != 2 or vel.shape != pos.shape:
            raise StarMapError(
                f"Expected `positions` and `velocities` of one shape [K, T, 2] but got {tuple(pos.shape)} and {tuple(vel.shape)}"
            )
        if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
            raise StarMapError("`positions`/`velocities` contain NaN or inf; give finite states")
        speed = np.linalg.norm(vel, axis=-1)
        kin = Kinematics(
            vel,
            speed * KMH_PER_MS,
            np.zeros_like(speed),
            np.zeros_like(speed),
            speed >= self.config.heading_min_speed,
        )
        return _convert(self._compute(features, pos, kin, self._parse_atoms(atoms)), torch_ref)

    def _compute(
        self,
        feats: SceneFeatures,
        traj: np.ndarray,
        kin: Kinematics,
        wanted: dict[str, tuple[SourceKind, Any]],
    ) -> dict[str, Any]:
        """All wanted atoms; very many states (grids for pictures) go in chunks of modes to bound memory."""
        k, t = traj.shape[:2]
        step = max(1, _MAX_STATES // t)
        if k <= step:
            return self._compute_chunk(feats, traj, kin, wanted)
        parts = []
        for i in range(0, k, step):
            sl = slice(i, i + step)
            sub = Kinematics(
                kin.velocity[sl], kin.speed[sl], kin.acceleration[sl], kin.yaw_rate[sl], kin.moving[sl]
            )
            parts.append(self._compute_chunk(feats, traj[sl], sub, wanted))
        out: dict[str, Any] = {}
        for key, first in parts[0].items():
            if isinstance(first, Normal):
                out[key] = Normal(
                    np.concatenate([p[key].mean for p in parts]), np.concatenate([p[key].std for p in parts])
                )
            else:
                out[key] = np.concatenate([p[key] for p in parts])
        return out

    def _compute_chunk(
        self,
        feats: SceneFeatures,
        traj: np.ndarray,
        kin: Kinematics,
        wanted: dict[str, tuple[SourceKind, Any]],
    ) -> dict[str, Any]:
        cfg = self.config
        k, t = traj.shape[:2]
        states = _States(traj.reshape(-1, 2), kin.velocity.reshape(-1, 2), kin.moving.reshape(-1), cfg)
        probes: dict[str, Any] = {}
        asked: dict[str, set[str]] = {}  # feature -> its relations
        for _, voc in wanted.values():
            if voc.name not in KINEMATICS and voc.name not in CONTEXT_ATOMS:
                asked.setdefault(str(voc.argument), set()).add(voc.name)
        for feature in asked:
            probes[feature] = self._probe(feats, feature, states, (k, t))
        # the member polygons every probe will check, in one batch (a few per area type)
        check_members([r for f, p in probes.items() if isinstance(p, MapProbe) for r in p.pending(asked[f])])
        out: dict[str, Any] = {}
        for key, (kind, voc) in wanted.items():
            if voc.name in KINEMATICS:
                value = getattr(kin, voc.name)
                out[key] = Normal(value, np.zeros(value.shape)) if kind == SourceKind.DENSITY else value
                continue
            if voc.name in CONTEXT_ATOMS:
                out[key] = np.zeros((k, t))
                if feats.focal_class == CONTEXT_ATOMS[voc.name]:
                    out[key] += 1.0
                continue
            feature, relation = str(voc.argument), voc.name
            if feature not in probes:
                probes[feature] = self._probe(feats, feature, states, (k, t))
            probe = probes[feature]
            if probe is None:  # the moments of one constant sample
                value = np.empty((k, t))
                value.fill(absent_value(relation, cfg))
                out[key] = Normal(value, np.zeros((k, t))) if kind == SourceKind.DENSITY else value
                continue
            out[key] = self._moments(probe.relation(relation), kind, (k, t))
        return out

    def _probe(self, feats: SceneFeatures, feature: str, states: _States, shape: tuple[int, int]) -> Any:
        if feature in AGENT_FEATURES:
            if not feats.agents.has(feature):
                return None
            agents = feats.agents.at_steps(feature, shape[1], self.config)
            if agents.count == 0:
                return None
            return AgentProbe(agents, states, shape, self.agent_draws(feature, agents.count), self.config)
        mf = feats.map_features[feature]
        if not mf.maybe_present:  # areas: whether the members make any area is learnt when needed
            return None
        return MapProbe(mf, states, self.map_offsets(feature), self.config)

    def _moments(self, samples: np.ndarray, kind: SourceKind, shape: tuple[int, int]) -> Any:
        """Mean (and, for densities, std) over the samples, in one compiled pass (:func:`compiled_moments.sample_moments`)."""
        n = samples.shape[1]
        density = kind == SourceKind.DENSITY
        ddof = self.config.std_ddof if n > self.config.std_ddof else 0
        values = samples if samples.flags.c_contiguous else np.ascontiguousarray(samples)
        if values.dtype != np.float64 and values.dtype != np.bool_:
            values = values.astype(np.float64)
        mean, std = compiled_moments.sample_moments(values, int(ddof), density)
        if density:
            return Normal(mean.reshape(shape), std.reshape(shape))
        return mean.reshape(shape)


def _convert(values: dict[str, Any], torch_ref: Any) -> dict[str, Any]:
    if torch_ref is None:
        return values
    import torch

    dtype = torch_ref.dtype if torch_ref.is_floating_point() else torch.float32

    def t(a: np.ndarray) -> Any:
        return torch.as_tensor(a, dtype=dtype, device=torch_ref.device)

    return {k: Normal(t(v.mean), t(v.std)) if isinstance(v, Normal) else t(v) for k, v in values.items()}
