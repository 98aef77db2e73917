"""Bad input fails early with a message naming what to change."""

from __future__ import annotations

from pathlib import Path

import pytest
from sim_helpers import tiny_config

from tracs_plugins.sim import DemandError, NetworkError, generate_dataset
from tracs_plugins.sim.binaries import run_tool
from tracs_plugins.sim.cli import main


def test_network_without_bus_lanes_for_bus_lane_violations(tmp_path: Path) -> None:
    cfg = tiny_config(tmp_path / "out", network={"bus_lane_fraction": 0.0}, violations={"bus_lane": 0.1})
    with pytest.raises(NetworkError, match=r"no bus-only lanes.*network\.bus_lane_fraction > 0.*violations\.bus_lane: 0"):
        generate_dataset(cfg, progress=False)


def test_network_without_sidewalks_for_pedestrians(tmp_path: Path) -> None:
    cfg = tiny_config(tmp_path / "out", network={"sidewalk_fraction": 0.0}, violations={"jaywalking": 0.0})
    with pytest.raises(NetworkError, match=r"no lanes for pedestrian agents.*demand\.mix\.pedestrian: 0"):
        generate_dataset(cfg, progress=False)


def test_user_network_lacking_lanes_is_named(tmp_path: Path) -> None:
    (tmp_path / "n.nod.xml").write_text('<nodes><node id="a" x="0" y="0"/><node id="b" x="200" y="0"/></nodes>')
    (tmp_path / "e.edg.xml").write_text(
        '<edges><edge id="ab" from="a" to="b" numLanes="1" speed="13.9"/>'
        '<edge id="ba" from="b" to="a" numLanes="1" speed="13.9"/></edges>'
    )
    net = tmp_path / "road.net.xml"
    run_tool("netconvert", ["-n", str(tmp_path / "n.nod.xml"), "-e", str(tmp_path / "e.edg.xml"), "-o", str(net),
                            "--no-warnings"])
    cfg = tiny_config(tmp_path / "out", network={"net_file": str(net)})
    with pytest.raises(NetworkError, match=r"road\.net\.xml"):  # the lanes are open to all, but no bus lanes
        generate_dataset(cfg, progress=False)
    assert not (tmp_path / "out" / "train").exists()  # failed before simulating


def test_focal_class_nobody_simulates(tmp_path: Path) -> None:
    mix = {"vehicle": 1, "bus": 0, "cyclist": 1, "motorcyclist": 1, "pedestrian": 1}
    with pytest.raises(DemandError, match=r"window\.focal_mix\.bus"):
        generate_dataset(tiny_config(tmp_path / "out", demand={"mix": mix}), progress=False)


def test_too_little_demand_for_the_requested_scenarios(tmp_path: Path) -> None:
    cfg = tiny_config(tmp_path / "out", num_scenarios=4, scenarios_per_episode=4, splits={"train": 1},
                      demand={"agents_per_minute": 6, "duration_s": 15, "warmup_s": 0})
    with pytest.raises(DemandError, match=r"demand\.agents_per_minute"):
        generate_dataset(cfg, progress=False)


def test_cli_generate_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    yaml_path = tmp_path / "c.yaml"
    yaml_path.write_text(
        "scenarios_per_episode: 5\nsplits: {train: 1}\nworkers: 1\n"
        "demand: {agents_per_minute: 160, duration_s: 40, warmup_s: 15}\n"
    )
    rc = main(["generate", "--out", str(tmp_path / "out"), "--num-scenarios", "5", "--seed", "1",
               "--config", str(yaml_path), "--no-progress"])
    assert rc == 0
    assert "wrote 5 scenarios" in capsys.readouterr().out
    assert len(list((tmp_path / "out" / "train").iterdir())) == 5
    yaml_path.write_text("violations: {speeding: 2}\n")
    rc = main(["generate", "--out", str(tmp_path / "bad"), "--config", str(yaml_path), "--no-progress"])
    assert rc == 2
    assert "violations.speeding" in capsys.readouterr().err


def test_cli_render(sim_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = next((sim_root / "train").iterdir())
    assert main(["render", str(folder), "--out", str(tmp_path / "f.png"), "--annotate"]) == 0
    assert (tmp_path / "f.png").stat().st_size > 5000
    assert main(["render", str(tmp_path), "--out", str(tmp_path / "g.png")]) == 2
    assert "no `scenario_<id>.parquet`" in capsys.readouterr().err
