"""One episode: network -> demand -> SUMO -> windows -> AV2 folders, plus its statistics record."""

from __future__ import annotations

import logging
import tempfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.sim.checks import check_network
from tracs_plugins.sim.config import VIOLATIONS, SimConfig, WindowConfig
from tracs_plugins.sim.demand import LENGTH_M, plan_demand, write_routes
from tracs_plugins.sim.mapconv import AV2Map
from tracs_plugins.sim.midblock import COMPLIANT_NET
from tracs_plugins.sim.netmodel import read_network
from tracs_plugins.sim.network import build_network
from tracs_plugins.sim.observed import MEASURED, LocationTable, observed_violations
from tracs_plugins.sim.scenario import build_scenario, is_complete, scenario_table, write_scenario
from tracs_plugins.sim.simulate import fronts_to_centres, read_fcd, run_sumo
from tracs_plugins.sim.windows import (
    EGO_TRACK_ID,
    Window,
    candidate_windows,
    choose_ego,
    select_windows,
    track_categories,
)

__all__ = ["EpisodeSpec", "run_episode", "scenario_id"]

logger = logging.getLogger(__name__)

_CATEGORY_NAMES = ("fragment", "unscored", "scored", "focal")


@dataclass(frozen=True)
class EpisodeSpec:
    """What one worker simulates: index, split, how many scenarios, topology and seed."""

    index: int
    split: str
    quota: int
    kind: str
    seed: int


def scenario_id(master_seed: int, episode: int, k: int) -> str:
    """Deterministic, unique within a seed: ``sumo-s<seed>-e<episode>-<k>``."""
    return f"sumo-s{master_seed}-e{episode:05d}-{k:03d}"


def map_bbox(traj: Any, window: Window, kept: np.ndarray, steps: slice, cfg: WindowConfig) -> tuple[float, float, float, float]:
    """The scenario's map crop: the focal (or every kept track's) window positions grown by the margin."""
    rows = np.array([window.focal]) if cfg.map_around == "focal" else kept
    xs, ys = traj.x[rows, steps], traj.y[rows, steps]
    m = cfg.map_margin_m
    return (float(np.nanmin(xs) - m), float(np.nanmin(ys) - m), float(np.nanmax(xs) + m), float(np.nanmax(ys) + m))


def run_episode(cfg: SimConfig, spec: EpisodeSpec, work_parent: Path | None = None) -> dict[str, Any]:
    """Simulate one episode and write its scenarios (skipping finished ones); return its record."""
    root = Path(cfg.root)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, spec.index, 1]))
    with tempfile.TemporaryDirectory(prefix=f"episode{spec.index:05d}_", dir=work_parent) as tmp:
        work = Path(tmp)
        midblock = cfg.violations.jaywalking_midblock > 0
        net = read_network(build_network(cfg.network, spec.kind, spec.seed, work, midblock=midblock))
        check_network(net, cfg)
        av2_map = AV2Map(net)
        agents = plan_demand(net, cfg.demand, cfg.violations, rng)
        compliant = work / COMPLIANT_NET
        routes = write_routes(work / "routes.rou.xml", agents, cfg.violations,
                              compliant if compliant.is_file() else None, spec.seed)
        end_s = cfg.demand.warmup_s + cfg.demand.duration_s
        run_sumo(work / "net.net.xml", routes, work / "fcd.parquet", end_s, cfg.window.dt, spec.seed,
                 cfg.demand.lane_change_duration_s)
        traj = read_fcd(work / "fcd.parquet", cfg.window.dt)
    plan = {a.id: a for a in agents}
    agent_class = np.array([plan[i].cls for i in traj.agent_ids], dtype=object)
    traj = fronts_to_centres(traj, np.array([0.5 * LENGTH_M[c] for c in agent_class]))
    violation = np.array([plan[i].violation for i in traj.agent_ids], dtype=object)
    table = LocationTable.build(net, traj.locations, traj.num_steps, traj.dt)
    first_step = int(round(cfg.demand.warmup_s / cfg.window.dt))
    candidates = candidate_windows(traj, agent_class, cfg.window, first_step)
    windows = select_windows(candidates, spec.quota, cfg.window, rng)
    split_dir = root / spec.split
    scenarios: dict[str, dict[str, Any]] = {}
    without_ego = 0
    for k, window in enumerate(windows):
        sid = scenario_id(cfg.seed, spec.index, k)
        kept, cats = track_categories(traj, window, cfg.window)
        track_ids = np.array([str(traj.agent_ids[a]) for a in kept.tolist()], dtype=object)
        ego = choose_ego(traj, window, kept, agent_class, cfg.window)
        if ego < 0:  # every AV2 scenario holds its recording vehicle; upstream code indexes "AV"
            without_ego += 1
            continue
        track_ids[ego], cats[ego] = EGO_TRACK_ID, 1  # AV2's ego vehicle: always "AV", unscored
        steps = slice(window.start, window.start + cfg.window.num_steps)
        directory = split_dir / sid
        if not is_complete(directory, sid):
            make = scenario_table if cfg.writer == "fast" else build_scenario
            payload = make(traj, window, kept, cats, agent_class, cfg.window, sid, cfg.city_name, track_ids)
            write_scenario(directory, sid, payload, av2_map, map_bbox(traj, window, kept, steps, cfg.window))
        observed = observed_violations(traj, table, kept, agent_class, steps)
        future = slice(window.start + cfg.window.history_steps, window.start + cfg.window.num_steps)
        in_future = observed_violations(traj, table, np.array([window.focal]), agent_class, future)
        ids = np.array([str(i) for i in traj.agent_ids], dtype=object)
        ids[kept] = track_ids
        scenarios[sid] = {
            "split": spec.split,
            "episode": spec.index,
            "network": spec.kind if cfg.network.net_file is None else "user",
            "focal_track_id": str(ids[window.focal]),
            "focal_class": window.cls,
            "focal_violation": violation[window.focal] or None,
            "focal_observed": observed.get(window.focal, []),
            "focal_observed_future": in_future.get(window.focal, []),  # within the scored future only
            "start_time_s": round(window.start * cfg.window.dt, 1),
            "tracks_by_type": dict(Counter(agent_class[kept].tolist())),
            "tracks_by_category": {
                _CATEGORY_NAMES[c]: n for c, n in sorted(Counter(cats.tolist()).items())
            },
            "injected": {str(ids[a]): violation[a] for a in kept.tolist() if violation[a]},
            "observed": {str(ids[a]): v for a, v in observed.items()},
        }
    # episode-level rates over every simulated agent (injected vs measured over its whole life)
    everyone = np.arange(len(traj.agent_ids))
    measured = observed_violations(traj, table, everyone, agent_class, slice(None))
    rates: dict[str, dict[str, int]] = {}
    for name, classes in VIOLATIONS.items():
        applicable = np.isin(agent_class, classes)
        injected = applicable & (violation == name)
        entry = {"applicable": int(applicable.sum()), "injected": int(injected.sum())}
        if name in MEASURED:
            hit = np.array([name in measured.get(a, ()) for a in everyone], dtype=bool)
            entry["injected_observed"] = int((injected & hit).sum())
            entry["compliant_observed"] = int((applicable & ~injected & hit).sum())
        rates[name] = entry
    if without_ego:
        logger.warning("episode %d (%s): %d scenario(s) skipped: no vehicle observed at the last history step "
                       "near the focal agent to be the ego track 'AV' that AV2 scenarios always hold",
                       spec.index, spec.kind, without_ego)
    if len(windows) < spec.quota:
        logger.warning("episode %d (%s): %d of %d scenarios (too few fully observed focal candidates)",
                       spec.index, spec.kind, len(windows), spec.quota)
    return {
        "index": spec.index, "split": spec.split, "quota": spec.quota, "kind": spec.kind, "seed": spec.seed,
        "agents_planned": len(agents), "agents_simulated": int(len(traj.agent_ids)),
        "agents_by_class": dict(Counter(agent_class.tolist())),
        "candidates_by_class": {c: len(v) for c, v in candidates.items()},
        "violations": rates, "scenarios": scenarios,
    }
