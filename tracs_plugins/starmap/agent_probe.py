"""The ten transitional relations of states (k, t) to the other agents of one class at step t.

The definitions are in :mod:`.relations`; agents are sampled discs that move, so their
pruning (which agents can matter for a state) differs from the static feature types'
(:mod:`.map_probe`).
"""

from __future__ import annotations

import numpy as np

from . import compiled_agents, kernels
from ._lazy import lazy
from .agents import AgentSet
from .config import StarMapConfig
from .probe_states import _States

__all__ = ["AgentProbe"]


_FAR = 1e9  # metres


class AgentProbe:
    """Relations of states (k, t) to the agents of one class at the same future step t.

    Agent a's n-th sample at step t is ``mu[a, t] + std[a, t] * z[n, a]``: one standard-normal
    draw per agent and sample, scaled by the horizon's std, so a sample is a coherent
    trajectory per agent. Agents are discs of the class's radius.

    ``distance`` and ``approaches`` (the distance at x and x') run in
    :func:`compiled_agents.agent_min_distance`, which prunes the agents per step by lower and upper
    distance bounds. The other relations are laid out ``[A, K, T, N]`` (agents first, so
    reductions over agents are element-wise) and only agents that can matter are expanded:
    for ``follows``/``opposes`` those whose lower-bound distance beats the best upper bound
    (:attr:`_nearest`), for the "within the disc" relations those that can come within reach.
    """

    def __init__(
        self,
        agents: AgentSet,
        states: _States,
        shape_kt: tuple[int, int],
        z: np.ndarray,
        config: StarMapConfig,
    ) -> None:
        k, t = shape_kt
        self.k, self.t = k, t
        self.s = states
        self.config = config
        self.r = agents.radius
        self._agents = agents
        valid = agents.valid  # [A, T]
        # invalid agents are parked far away (finite); `_parked`: some agent is, at some step
        self._parked = not np.logical_and.reduce(valid, axis=None)
        self._mu = np.where(valid[..., None], agents.positions, _FAR) if self._parked else agents.positions
        self._std = agents.std
        self._z = z.transpose(1, 0, 2)  # [A, N, 2]
        self._n = z.shape[0]
        self.velocities = agents.velocities  # [A, T, 2]
        self.valid = valid
        self._centres: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    # --- pruning: which agents can matter -------------------------------------------------
    @lazy
    def _spread(self) -> np.ndarray:
        """``[A, 1, T]`` the largest sample displacement of each agent at each step."""
        zx, zy = self._z[..., 0], self._z[..., 1]
        spread = np.maximum.reduce(np.sqrt(zx * zx + zy * zy), axis=1)
        return (self._std * spread[:, None])[:, None, :]

    def _mean_dist(self, pts: np.ndarray) -> np.ndarray:
        """``[A, K, T]`` distances of states ``pts`` to the agents' mean positions."""
        p = pts.reshape(self.k, self.t, 2)
        mu = self._mu
        return np.hypot(p[None, ..., 0] - mu[:, None, :, 0], p[None, ..., 1] - mu[:, None, :, 1])

    @lazy
    def _mean_x(self) -> np.ndarray:
        return self._mean_dist(self.s.x)

    @lazy
    def _mean_next(self) -> np.ndarray:
        return self._mean_dist(self.s.next)

    @lazy
    def _near_step(self) -> np.ndarray:
        """Agents whose disc a sampled position can reach within one step of a state."""
        step = self.s.next - self.s.x
        step_len = np.sqrt(np.add.reduce(step * step, axis=-1)).reshape(self.k, self.t)
        return np.logical_or.reduce(
            self._mean_x - (self.r + self._spread) <= step_len[None], axis=(1, 2)
        ).nonzero()[0]

    @lazy
    def _near_ray(self) -> np.ndarray:
        """Agents whose disc a sampled position can reach along a look-ahead ray."""
        reach = self.r + self._spread
        return np.logical_or.reduce(self._mean_x - reach <= self.config.faces_range, axis=(1, 2)).nonzero()[0]

    @lazy
    def _nearest(self) -> np.ndarray:
        """Agents that can be the nearest one of some sample at x or at x' (lower bound <= best upper bound).

        First for a ball (centroid g, radius rho) holding every state x and x', then (if several
        agents survive) for one per step t holding its K states x and K states x': an agent
        whose ``|mu_t - g| - rho - spread`` exceeds some agent's ``|mu_t - g| + rho + spread`` at
        every step is never the nearest (the agent with the best upper bound of a state passes
        each test, so the survivors hold it); then, if several survive, per state among the
        survivors (the same agents as per state among all: the best upper bound of every state
        is a survivor's).
        """
        spread_all = spread = self._spread[:, 0]  # [A, T]
        # first for one ball holding every state x and x' (those of the map probes)
        (gx, rx), (gn, rn) = self.s.ball_x, self.s.ball_next
        g0, g1 = float(gx[0]), float(gx[1])
        rho0 = max(rx, float(np.hypot(gn[0] - g0, gn[1] - g1)) + rn) + 1e-9
        mu = self._mu
        dg = np.hypot(mu[..., 0] - g0, mu[..., 1] - g1)  # [A, T]
        reach = spread + rho0
        ub = np.minimum.reduce(dg + reach, axis=0) + 1e-9  # [T] (+ rounding: the bounds stay conservative)
        dg -= reach
        first = np.logical_or.reduce(dg <= ub, axis=1).nonzero()[0]
        if len(first) <= 1:
            return first
        spread = spread[first]
        pts = np.concatenate([self.s.x, self.s.next]).reshape(2, self.k, self.t, 2)
        g = np.add.reduce(pts, axis=(0, 1)) / (2 * self.k)  # [T, 2]
        dx, dy = pts[..., 0] - g[:, 0], pts[..., 1] - g[:, 1]
        dx *= dx
        dy *= dy
        dx += dy
        rho = np.sqrt(np.maximum.reduce(dx, axis=(0, 1)))  # [T]
        dx, dy = mu[first, :, 0] - g[:, 0], mu[first, :, 1] - g[:, 1]  # [S, T]
        dx *= dx
        dy *= dy
        dx += dy
        dg = np.sqrt(dx, out=dx)  # [S, T]
        reach = spread + rho
        ub = np.minimum.reduce(dg + reach, axis=0) + 1e-9  # [T] (+ rounding: the bounds stay conservative)
        dg -= reach
        survivors = first[np.logical_or.reduce(dg <= ub, axis=1)]
        if len(survivors) <= 1:
            return survivors
        sub = spread_all[survivors][:, None, :]  # [S, 1, T]
        mu = self._mu[survivors]
        best = []
        for p in (self.s.x, self.s.next):
            q = p.reshape(self.k, self.t, 2)
            d = np.hypot(
                q[None, ..., 0] - mu[:, None, :, 0], q[None, ..., 1] - mu[:, None, :, 1]
            )  # [S, K, T]
            bound = np.minimum.reduce(d + sub, axis=0)
            d -= sub
            best.append(np.logical_or.reduce(d <= bound, axis=(1, 2)))
        return survivors[best[0] | best[1]]

    def _xy(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``[S, T, N]`` sampled centres of agents ``idx`` (made once per subset)."""
        key = idx.tobytes()
        out = self._centres.get(key)
        if out is None:
            mu, std, z = self._mu[idx], self._std[idx, :, None], self._z[idx][:, None]
            out = (mu[:, :, 0, None] + std * z[..., 0], mu[:, :, 1, None] + std * z[..., 1])
            self._centres[key] = out
        return out

    # --- per-subset distances [S, K, T, N] ------------------------------------------------
    def _d2(self, idx: np.ndarray, pts: np.ndarray) -> np.ndarray:
        p = pts.reshape(self.k, self.t, 2)
        cx, cy = self._xy(idx)
        dx = p[None, :, :, 0, None] - cx[:, None]
        dy = p[None, :, :, 1, None] - cy[:, None]
        dx *= dx
        dy *= dy
        dx += dy
        return dx

    def _seg_d2(self, idx: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        pa, pb = a.reshape(self.k, self.t, 2), b.reshape(self.k, self.t, 2)
        seg = tuple(v[None, :, :, None] for v in (pa[..., 0], pa[..., 1], pb[..., 0], pb[..., 1]))
        cx, cy = self._xy(idx)
        return kernels.point_segment_d2(cx[:, None], cy[:, None], seg)

    def _flat(self, v: np.ndarray) -> np.ndarray:
        return v.reshape(self.k * self.t, -1)

    @lazy
    def _compiled_inputs(self) -> tuple[np.ndarray, ...]:
        """The agents' arrays as :func:`compiled_agents.agent_min_distance` takes them (contiguous)."""
        c = np.ascontiguousarray
        return (
            c(self._agents.positions, dtype=np.float64),
            c(self._std, dtype=np.float64),
            c(self._z, dtype=np.float64),
            c(self.valid, dtype=bool),
        )

    def _min_dist(self, pts: np.ndarray) -> np.ndarray:
        """``[K, T, N]`` distance to the nearest disc (0 inside; the absent default where no agent is valid)."""
        return compiled_agents.agent_min_distance(
            np.ascontiguousarray(pts.reshape(self.k, self.t, 2), dtype=np.float64),
            *self._compiled_inputs,
            float(self.r),
            float(self.config.absent_distance),
        )

    @lazy
    def dist_x(self) -> np.ndarray:
        return self._min_dist(self.s.x)

    @lazy
    def dist_next(self) -> np.ndarray:
        return self._min_dist(self.s.next)

    def _any_within(self, idx: np.ndarray, d2: np.ndarray | None) -> np.ndarray:
        if d2 is None or len(idx) == 0:
            return np.zeros((self.k, self.t, self._n), dtype=bool)
        return np.logical_or.reduce(d2 <= self.r * self.r, axis=0)

    def relation(self, name: str) -> np.ndarray:
        if name == "distance":
            return self._flat(self.dist_x)
        if name == "approaches":
            return self._flat(self.dist_next < self.dist_x)
        r = self.r
        step = self._near_step
        ray = self._near_ray if name == "faces" else step
        if name in ("over", "enters", "exits"):
            a = self._any_within(step, self._d2(step, self.s.x) if len(step) else None)
            if name == "over":
                return self._flat(a)
            b = self._any_within(step, self._d2(step, self.s.next) if len(step) else None)
            return self._flat(~a & b if name == "enters" else a & ~b)
        if name == "intersects":
            hit = self._any_within(step, self._seg_d2(step, self.s.x, self.s.next) if len(step) else None)
            return self._flat(hit)
        if name == "crosses":
            if len(step) == 0:
                return np.zeros((self.k * self.t, self._n))
            seg = self._seg_d2(step, self.s.x, self.s.next) < r * r
            ends = np.maximum(self._d2(step, self.s.x), self._d2(step, self.s.next)) > r * r
            return self._flat(np.logical_or.reduce(seg & ends, axis=0))
        if name == "faces":
            hit = self._any_within(ray, self._seg_d2(ray, self.s.x, self.s.ray_end) if len(ray) else None)
            return self._flat(hit & self.s.moving.reshape(self.k, self.t, 1))
        if name in ("follows", "opposes"):
            idx = self._nearest
            nearest = idx[np.argmin(self._d2(idx, self.s.x), axis=0)]  # [K, T, N] agent index
            vt = self.velocities[nearest, np.arange(self.t)[None, :, None]]  # [K, T, N, 2]
            speed = np.linalg.norm(vt, axis=-1, keepdims=True)
            ok = speed >= self.config.heading_min_speed
            unit = np.where(ok, vt / np.where(speed > 0, speed, 1.0), 0.0)
            cos = np.einsum("ktnc,ktc->ktn", unit, self.s.heading.reshape(self.k, self.t, 2))
            return self._flat(np.clip(cos if name == "follows" else -cos, 0.0, 1.0))
        raise KeyError(f"unknown relation {name!r}")
