"""SimConfig: YAML loading, defaults, and errors that name the field to change."""

from __future__ import annotations

from pathlib import Path

import pytest

from tracs_plugins.sim import DemandError, SimConfig, SimConfigError
from tracs_plugins.sim.checks import check_config
from tracs_plugins.sim.dataset import config_hash, plan_episodes

REPO = Path(__file__).resolve().parents[2]


def test_default_yaml_equals_library_defaults() -> None:
    cfg = SimConfig.from_yaml(REPO / "tracs_plugins/resources/configs/sim/default.yaml")
    assert config_hash(cfg) == config_hash(SimConfig(num_scenarios=1000))
    assert cfg.window.num_steps == 110


def test_yaml_overrides_and_small_config(tmp_path: Path) -> None:
    cfg = SimConfig.from_yaml(REPO / "tracs_plugins/resources/configs/sim/small.yaml", root=str(tmp_path), num_scenarios=7)
    assert cfg.root == str(tmp_path) and cfg.num_scenarios == 7
    assert abs(sum(cfg.demand.mix.values()) - 1) < 1e-12


def test_unknown_key_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("demand: {agents_per_minit: 3}\n")
    with pytest.raises(SimConfigError, match=r"agents_per_minit"):
        SimConfig.from_yaml(path)


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"violations": {"speeding": 1.5}}, "violations.speeding"),
        ({"network": {"kinds": ["hexagon"]}}, "network.kinds"),
        ({"window": {"focal_mix": {"tram": 1}}}, "window.focal_mix"),
        ({"demand": {"mix": {"vehicle": 0}}}, "demand.mix"),
        ({"demand": {"mix": {"vehicle": 1}}}, None),
        ({"splits": {"train": 0}}, "splits"),
        ({"writer": "csv"}, "writer"),
        ({"network": {"net_file": "/nonexistent.net.xml"}}, "network.net_file"),
    ],
)
def test_bad_values_name_the_field(data: dict, field: str | None) -> None:
    if field is None:  # a mix with some zeros is fine as long as one class remains
        SimConfig.from_dict(data)
        return
    with pytest.raises(SimConfigError, match=field.replace(".", r"\.")):
        SimConfig.from_dict(data)


def test_impossible_demands() -> None:
    with pytest.raises(DemandError, match=r"violations\.speeding=0\.6.*violations\.bus_lane=0\.6"):
        check_config(SimConfig.from_dict({"violations": {"speeding": 0.6, "bus_lane": 0.6}}))
    with pytest.raises(DemandError, match=r"demand\.mix\.bus"):
        check_config(SimConfig.from_dict({"demand": {"mix": {"vehicle": 1, "bus": 0, "cyclist": 1,
                                                             "motorcyclist": 1, "pedestrian": 1}}}))
    with pytest.raises(DemandError, match=r"demand\.duration_s"):
        check_config(SimConfig.from_dict({"demand": {"duration_s": 5}}))


def test_episode_plan_covers_splits_exactly() -> None:
    cfg = SimConfig(num_scenarios=1001, scenarios_per_episode=100)
    specs = plan_episodes(cfg)
    per_split: dict[str, int] = {}
    for s in specs:
        per_split[s.split] = per_split.get(s.split, 0) + s.quota
    assert per_split == {"train": 801, "val": 100, "test": 100}
    assert len({s.seed for s in specs}) == len(specs)
    assert [s.index for s in specs] == list(range(len(specs)))
    assert specs == plan_episodes(cfg)  # deterministic
