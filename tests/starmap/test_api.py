"""Public API: source forms, torch in/out, batching, seeding, caching, forecasts of other agents, CLIs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tracs_plugins.contracts import OtherAgentsForecast
from tracs_plugins.sources import Normal
from tracs_plugins.starmap import SceneFeatures, StarMap, StarMapConfig, landscape_cli, mark_category
from tracs_plugins.starmap import cli as starmap_cli
from tracs_plugins.starmap.grid import grid_states
from tracs_plugins.vocabulary import AGENT_CLASSES, SourceKind

RULE_ATOMS = [
    "over(drivable_area)",
    "distance(crossing)",
    "approaches(vehicle)",
    "speed",
    "is_vehicle",
    "is_bus",
]


def _modes(scene, k: int = 6) -> np.ndarray:
    rng = np.random.default_rng(0)
    fut = scene.focal_future
    return fut[None] + np.cumsum(rng.normal(0, 0.05, (k, len(fut), 2)), axis=1)


def test_source_forms_follow_the_vocabulary(real_scene) -> None:
    values = StarMap(StarMapConfig(num_samples=8)).sources(real_scene, _modes(real_scene), RULE_ATOMS)
    assert isinstance(values["distance(crossing)"], Normal)
    assert values["distance(crossing)"].mean.shape == (6, 60) and values["distance(crossing)"].std.shape == (
        6,
        60,
    )
    for key in ("over(drivable_area)", "approaches(vehicle)", "speed", "is_vehicle", "is_bus"):
        assert values[key].shape == (6, 60)
    assert np.all(values["is_vehicle"] == 1.0) and np.all(
        values["is_bus"] == 0.0
    )  # the focal agent is a vehicle
    # the observed future drives on the road
    assert values["over(drivable_area)"].mean() > 0.9


def test_kinds_from_required_atoms_mapping(real_scene) -> None:
    values = StarMap(StarMapConfig(num_samples=4)).sources(
        real_scene,
        _modes(real_scene, 2),
        {"speed": SourceKind.DENSITY, "distance(crossing)": SourceKind.NUMBER},
    )
    assert isinstance(values["speed"], Normal) and np.all(values["speed"].std == 0)
    assert isinstance(values["distance(crossing)"], np.ndarray)


def test_torch_in_torch_out_same_values(real_scene) -> None:
    smap = StarMap(StarMapConfig(num_samples=8))
    traj = _modes(real_scene)
    ref = smap.sources(real_scene, traj, RULE_ATOMS)
    got = smap.sources(real_scene, torch.tensor(traj, dtype=torch.float64), RULE_ATOMS)
    assert isinstance(got["speed"], torch.Tensor) and got["speed"].dtype == torch.float64
    np.testing.assert_allclose(got["distance(crossing)"].mean.numpy(), ref["distance(crossing)"].mean)
    np.testing.assert_allclose(got["over(drivable_area)"].numpy(), ref["over(drivable_area)"])


def test_batch_equals_per_scene(real_scene) -> None:
    smap = StarMap(StarMapConfig(num_samples=8))
    a, b = _modes(real_scene), _modes(real_scene)[::-1].copy()
    batch = smap.sources_batch([real_scene, real_scene], np.stack([a, b]), RULE_ATOMS)
    assert batch["speed"].shape == (2, 6, 60)
    np.testing.assert_allclose(
        batch["distance(crossing)"].std[1], smap.sources(real_scene, b, RULE_ATOMS)["distance(crossing)"].std
    )


def test_seeded_and_independent_of_the_atom_set(real_scene) -> None:
    traj = _modes(real_scene)
    one = StarMap(StarMapConfig(num_samples=8, seed=5)).sources(real_scene, traj, ["distance(crossing)"])
    many = StarMap(StarMapConfig(num_samples=8, seed=5)).sources(real_scene, traj, RULE_ATOMS)
    np.testing.assert_array_equal(one["distance(crossing)"].std, many["distance(crossing)"].std)
    other = StarMap(StarMapConfig(num_samples=8, seed=6)).sources(real_scene, traj, ["distance(crossing)"])
    assert not np.array_equal(one["distance(crossing)"].std, other["distance(crossing)"].std)


def test_static_features_cached_per_scene_and_config(real_scene) -> None:
    smap = StarMap(StarMapConfig(num_samples=8))
    f1, f2 = smap.features(real_scene), smap.features(real_scene)
    assert f1.map_features is f2.map_features
    f3 = StarMap(StarMapConfig(num_samples=8, mixed_marks="solid")).features(real_scene)
    assert f3.map_features is not f1.map_features


def test_focal_lane_contains_the_focal_agent(real_scene) -> None:
    feats = StarMap().features(real_scene)
    assert feats.focal_lane_id is not None
    lane = real_scene.static_map.vector_lane_segments[feats.focal_lane_id]
    import shapely

    assert (
        shapely.Polygon(lane.polygon_boundary[:, :2]).distance(shapely.Point(real_scene.focal_history[-1]))
        < 0.5
    )
    d = StarMap().sources(feats, real_scene.focal_future[None, :5], ["distance(focal_lane)"])[
        "distance(focal_lane)"
    ]
    assert np.all(d.mean < 2.0)


def test_other_agents_forecast_replaces_extrapolation(real_scene) -> None:
    traj = real_scene.focal_future[None, :20]
    pos = torch.tensor(traj[:, :, :] + np.array([3.0, 0.0]), dtype=torch.float32)[None]  # [B=1, A=1, T, 2]
    forecast = OtherAgentsForecast(
        pos, torch.ones(1, 1, dtype=torch.bool), torch.tensor([[AGENT_CLASSES.index("bus")]])
    )
    cfg = StarMapConfig(num_samples=4, agent_std=0.0, agent_std_growth=0.0)
    smap = StarMap(cfg)
    feats = SceneFeatures.from_scene(real_scene, cfg, other_agents=forecast)
    d = smap.sources(feats, traj, ["distance(bus)", "distance(vehicle)"])
    np.testing.assert_allclose(
        d["distance(bus)"].mean, 3.0 - cfg.agent_radius["bus"], atol=1e-4
    )  # float32 city coords
    np.testing.assert_allclose(d["distance(vehicle)"].mean, cfg.absent_distance)


@pytest.mark.parametrize(
    "mark, expected",
    [
        ("SOLID_WHITE", ("solid_line",)),
        ("DOUBLE_SOLID_YELLOW", ("solid_line",)),
        ("DASHED_YELLOW", ("dashed_line",)),
        ("DOUBLE_DASH_WHITE", ("dashed_line",)),
        ("SOLID_DASH_WHITE", ("solid_line", "dashed_line")),
        ("DASH_SOLID_YELLOW", ("solid_line", "dashed_line")),
        ("NONE", ()),
        ("UNKNOWN", ()),
    ],
)
def test_mark_categories(mark: str, expected: tuple) -> None:
    assert mark_category(mark) == expected
    if len(expected) == 2:
        assert mark_category(mark, "solid") == ("solid_line",)


def test_starmap_show_writes_png(real_scenario_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "over.png"
    code = starmap_cli.main(
        [
            "show",
            str(real_scenario_dir),
            "--relation",
            "over",
            "--feature",
            "bike_lane",
            "-o",
            str(out),
            "--extent",
            "20",
            "--resolution",
            "2",
            "--samples",
            "4",
        ]
    )
    assert code == 0 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


class _StandInProgram:
    """Stand-in for a compiled Resin program: landscape = over(bike_lane) or not is_cyclist."""

    required_atoms = {"over(bike_lane)": SourceKind.PROBABILITY, "is_cyclist": SourceKind.BOOLEAN}
    targets = ["landscape"]

    def evaluate(self, sources, target=None):
        return 1.0 - sources["is_cyclist"] * (1.0 - sources["over(bike_lane)"])


def test_landscape_depends_on_agent_class(real_scene) -> None:
    smap = StarMap(StarMapConfig(num_samples=4))
    feats = smap.features(real_scene)
    grid = grid_states(feats, real_scene.focal_history[-1], 30.0, 2.0, 20.0)
    cyc = landscape_cli.landscape(_StandInProgram(), smap, feats, grid, "cyclist")
    car = landscape_cli.landscape(_StandInProgram(), smap, feats, grid, "vehicle")
    assert np.all(car == 1.0)
    assert 0 < cyc.mean() < 1  # only the bike lane is compliant for a cyclist


def test_rules_landscape_cli_with_paper_rules(real_scenario_dir: Path, tmp_path: Path) -> None:
    rules = Path(__file__).resolve().parents[2] / "tracs_plugins" / "resources" / "rules" / "cyclists.resin"
    out = tmp_path / "land.png"
    code = landscape_cli.main(
        [
            str(rules),
            str(real_scenario_dir),
            "--agent-class",
            "cyclist",
            "--speed",
            "20",
            "-o",
            str(out),
            "--extent",
            "20",
            "--resolution",
            "2",
            "--samples",
            "4",
        ]
    )
    assert code == 0 and out.stat().st_size > 1000


def test_chunked_evaluation_equals_one_pass(real_scene, monkeypatch) -> None:
    import tracs_plugins.starmap.starmap as starmap_module

    smap = StarMap(StarMapConfig(num_samples=4))
    traj = _modes(real_scene)
    keys = ["over(drivable_area)", "distance(vehicle)", "faces(crossing)", "speed"]
    whole = smap.sources(real_scene, traj, keys)
    monkeypatch.setattr(starmap_module, "_MAX_STATES", 100)  # 6 modes x 60 steps -> chunks of one mode
    chunked = smap.sources(real_scene, traj, keys)
    for key in keys:
        a, b = whole[key], chunked[key]
        np.testing.assert_array_equal(
            a.mean if isinstance(a, Normal) else a, b.mean if isinstance(b, Normal) else b
        )
