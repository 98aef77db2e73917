"""Small SUMO runs shared by the sim tests (a few seconds each on 2 cores)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from sim_helpers import tiny_config

from tracs_plugins.sim import SimConfig


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tracs_plugins.sim import generate_dataset

    root = tmp_path_factory.mktemp("sim") / "data"
    return generate_dataset(tiny_config(root), progress=False)


@dataclass
class EpisodeData:
    net: object
    agents: dict
    traj: object
    agent_class: np.ndarray
    violation: np.ndarray
    table: object
    cfg: SimConfig


@pytest.fixture(scope="session")
def episode(tmp_path_factory: pytest.TempPathFactory) -> EpisodeData:
    """One grid episode with raised violation rates, for the statistical sanity checks."""
    from tracs_plugins.sim.demand import plan_demand, write_routes
    from tracs_plugins.sim.midblock import COMPLIANT_NET
    from tracs_plugins.sim.netmodel import read_network
    from tracs_plugins.sim.network import build_network
    from tracs_plugins.sim.observed import LocationTable
    from tracs_plugins.sim.simulate import read_fcd, run_sumo

    work = tmp_path_factory.mktemp("episode")
    cfg = SimConfig.from_dict({
        "demand": {"agents_per_minute": 200, "duration_s": 100, "warmup_s": 20},
        "network": {"bus_lane_fraction": 0.7, "bike_lane_fraction": 0.7},
        "violations": {"speeding": 0.2, "bus_lane": 0.2, "red_light": 0.1, "cyclist_off_bike_lane": 0.3,
                       "jaywalking": 0.4, "jaywalking_midblock": 0.25, "pedestrian_speeding": 0.15},
    })
    net = read_network(build_network(cfg.network, "grid", 3, work, midblock=True))
    agents = plan_demand(net, cfg.demand, cfg.violations, np.random.default_rng(3))
    routes = write_routes(work / "routes.rou.xml", agents, cfg.violations, work / COMPLIANT_NET, 3)
    run_sumo(work / "net.net.xml", routes, work / "fcd.parquet", 120.0, 0.1, 3)
    traj = read_fcd(work / "fcd.parquet", 0.1)
    plan = {a.id: a for a in agents}
    agent_class = np.array([plan[i].cls for i in traj.agent_ids], dtype=object)
    violation = np.array([plan[i].violation for i in traj.agent_ids], dtype=object)
    return EpisodeData(net, plan, traj, agent_class, violation, LocationTable.build(net, traj.locations, traj.num_steps, traj.dt), cfg)
