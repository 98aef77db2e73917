"""Cut an episode into AV2 windows: focal candidates, class-balanced selection, track categories."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracs_plugins.sim.config import WindowConfig
from tracs_plugins.sim.simulate import Trajectories
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["Window", "candidate_windows", "choose_ego", "select_windows", "track_categories", "quotas"]

#: Candidate window starts are tried on this step grid (1 s at 10 Hz) to keep the search small.
START_STRIDE = 10


@dataclass(frozen=True)
class Window:
    """A scenario to write: focal agent index and first step in the episode."""

    focal: int
    start: int
    cls: str


def candidate_windows(
    traj: Trajectories, agent_class: np.ndarray, cfg: WindowConfig, first_step: int
) -> dict[str, list[tuple[int, int]]]:
    """Per class, every (agent, start) whose window is fully observed and long enough a path.

    Vectorised over agents and starts with cumulative sums of presence and step length.
    """
    n = cfg.num_steps
    valid = traj.valid
    a_count, s_count = valid.shape
    if s_count < first_step + n:
        return {c: [] for c in AGENT_CLASSES}
    cs = np.concatenate([np.zeros((a_count, 1), dtype=np.int64), np.cumsum(valid, axis=1)], axis=1)
    step_len = np.hypot(np.diff(traj.x, axis=1), np.diff(traj.y, axis=1))
    step_len = np.nan_to_num(step_len, nan=0.0)
    cl = np.concatenate([np.zeros((a_count, 1)), np.cumsum(step_len, axis=1)], axis=1)
    starts = np.arange(first_step, s_count - n + 1, START_STRIDE)
    full = (cs[:, starts + n] - cs[:, starts]) == n  # [A, S']
    path = cl[:, starts + n - 1] - cl[:, starts]
    ok = full & (path >= cfg.min_focal_path_m)
    out: dict[str, list[tuple[int, int]]] = {c: [] for c in AGENT_CLASSES}
    agents, idx = np.nonzero(ok)
    for a, s in zip(agents.tolist(), starts[idx].tolist(), strict=True):
        out[str(agent_class[a])].append((a, s))
    return out


def quotas(total: int, mix: dict[str, float], tie_order: tuple[str, ...] = AGENT_CLASSES) -> dict[str, int]:
    """Integer per-class quotas summing to ``total`` (largest remainder on ``total * mix``).

    Equal remainders go to classes in ``tie_order`` (episodes pass a shuffled order, so
    small episodes do not always shortchange the same class).
    """
    raw = {c: total * mix.get(c, 0.0) for c in AGENT_CLASSES}
    q = {c: int(np.floor(v)) for c, v in raw.items()}
    rest = total - sum(q.values())
    for c in sorted(AGENT_CLASSES, key=lambda c: (-round(raw[c] - q[c], 9), tie_order.index(c)))[:rest]:
        q[c] += 1
    return q


def select_windows(
    candidates: dict[str, list[tuple[int, int]]], wanted: int, cfg: WindowConfig, rng: np.random.Generator
) -> list[Window]:
    """Pick ``wanted`` windows, balanced by ``cfg.focal_mix``; shortfalls go to classes with spare.

    One agent is focal at most ``max_windows_per_agent`` times, in non-overlapping windows.
    """
    n = cfg.num_steps
    order = {c: rng.permutation(len(v)) for c, v in candidates.items()}
    cursor = dict.fromkeys(candidates, 0)
    used: dict[int, list[int]] = {}
    chosen: list[Window] = []

    def take(cls: str, k: int) -> int:
        got = 0
        pool, perm = candidates[cls], order[cls]
        while got < k and cursor[cls] < len(perm):
            a, s = pool[perm[cursor[cls]]]
            cursor[cls] += 1
            starts = used.setdefault(a, [])
            if len(starts) >= cfg.max_windows_per_agent or any(abs(s - o) < n for o in starts):
                continue
            starts.append(s)
            chosen.append(Window(a, s, cls))
            got += 1
        return got

    q = quotas(wanted, cfg.focal_mix, tuple(AGENT_CLASSES[i] for i in rng.permutation(len(AGENT_CLASSES))))
    missing = sum(k - take(c, k) for c, k in q.items() if k > 0)
    # fill shortfalls with the classes the mix wants, most wanted first, then any class left
    fill_order = sorted(AGENT_CLASSES, key=lambda c: -cfg.focal_mix.get(c, 0.0))
    for c in fill_order:
        if missing <= 0:
            break
        if cfg.focal_mix.get(c, 0.0) > 0:
            missing -= take(c, missing)
    chosen.sort(key=lambda w: (w.start, w.focal))
    return chosen


def track_categories(
    traj: Trajectories, window: Window, cfg: WindowConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Agents kept as tracks and their AV2 ``TrackCategory`` values (0 fragment .. 3 focal).

    Kept: present in the window and within ``track_radius_m`` of the focal agent at some
    common step. Focal: 3. Scored (2): present at every step and within
    ``scored_radius_m`` at the last observed step. Fragment (0): present for fewer than
    ``fragment_max_steps`` steps. Unscored (1): the rest.
    """
    sl = slice(window.start, window.start + cfg.num_steps)
    valid = traj.valid[:, sl]
    fx, fy = traj.x[window.focal, sl], traj.y[window.focal, sl]
    dist = np.hypot(traj.x[:, sl] - fx, traj.y[:, sl] - fy)
    near = np.where(valid, dist, np.inf).min(axis=1) <= cfg.track_radius_m
    kept = np.flatnonzero(near & valid.any(axis=1))
    present = valid[kept].sum(axis=1)
    last_obs = cfg.history_steps - 1
    d_last = dist[kept, last_obs]
    cat = np.ones(len(kept), dtype=np.int64)
    cat[present < cfg.fragment_max_steps] = 0
    cat[(present == cfg.num_steps) & (np.nan_to_num(d_last, nan=np.inf) <= cfg.scored_radius_m)] = 2
    cat[kept == window.focal] = 3
    return kept, cat


#: AV2's track id of the ego vehicle (every real scenario has one; QCNet and DeMo index it).
EGO_TRACK_ID = "AV"


def choose_ego(traj: Trajectories, window: Window, kept: np.ndarray, agent_class: np.ndarray,
               cfg: WindowConfig) -> int:
    """Row of ``kept`` that plays AV2's ego vehicle ``"AV"``, or -1 where no vehicle can.

    Real AV2 scenarios always hold the recording vehicle, observed at every step; upstream
    preprocessing (QCNet's ``agent_ids.index('AV')``) relies on it. The stand-in is the
    non-focal vehicle observed at the last history step for the most steps of the window,
    the nearest to the focal agent there among equals.
    """
    sl = slice(window.start, window.start + cfg.num_steps)
    valid = traj.valid[kept, sl]
    last = cfg.history_steps - 1
    candidate = (np.asarray(agent_class[kept], dtype=object) == "vehicle") & (kept != window.focal) & valid[:, last]
    if not candidate.any():
        return -1
    dist = np.hypot(traj.x[kept, window.start + last] - traj.x[window.focal, window.start + last],
                    traj.y[kept, window.start + last] - traj.y[window.focal, window.start + last])
    order = np.lexsort((np.nan_to_num(dist, nan=np.inf), -valid.sum(axis=1)))  # most steps, then nearest
    return int(next(i for i in order if candidate[i]))
