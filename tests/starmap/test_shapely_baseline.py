"""The vectorised shapely 2 baseline of ``tools/bench_starmap.py`` computes what StarMap computes.

``tools/starmap_shapely_baseline.py`` is an independent implementation of the atoms the
seven paper rules read (over / distance / approaches of map areas and agents, kinematics,
context), with the same samples; the benchmark's speed-up is only meaningful if it agrees
with the fast path, which these tests check on the real AV2 scenario.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from tracs_plugins.sources import Normal
from tracs_plugins.starmap import StarMap, StarMapConfig
from tracs_plugins.vocabulary import AGENT_CLASSES, CONTEXT_ATOMS, KINEMATICS, atom_key

from .helpers import probe_trajectories

TOOLS = Path(__file__).resolve().parents[2] / "tools"


def _module(name: str):  # noqa: ANN202
    """``tools/<name>.py`` as module ``name`` (registered: its dataclasses need ``sys.modules``)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


baseline_module = _module("starmap_shapely_baseline")
ALL_ATOMS = (
    [atom_key(r, f) for r in baseline_module.RELATIONS for f in baseline_module.AREA_FEATURES + AGENT_CLASSES]
    + list(KINEMATICS)
    + list(CONTEXT_ATOMS)
)
# wide placement noise so that states near boundaries get fractional probabilities
WIDE = StarMapConfig(
    num_samples=6, seed=3, placement_std={f: 0.6 for f in StarMapConfig().placement_std}, agent_std=0.5
)


def _assert_agree(ours: dict, theirs: dict, atol: float = 1e-9) -> None:
    assert ours.keys() == theirs.keys()
    for key, a in ours.items():
        b = theirs[key]
        if isinstance(a, Normal):
            assert isinstance(b, Normal), key
            np.testing.assert_allclose(b.mean, a.mean, rtol=0, atol=atol, err_msg=key)
            np.testing.assert_allclose(b.std, a.std, rtol=0, atol=atol, err_msg=key)
        else:
            np.testing.assert_allclose(b, a, rtol=0, atol=atol, err_msg=key)


def test_agrees_on_the_benchmark_states(real_scene) -> None:
    """The benchmark's own workload: 6 x 60 states, N = 32, the seven rules' atoms."""
    bench = _module("bench_starmap")
    atoms, _ = bench.rule_atoms()
    traj = bench.candidates(real_scene)
    config = StarMapConfig(num_samples=32, seed=0)
    ours = StarMap(config).sources(real_scene, traj, atoms)
    shapely_map = baseline_module.ShapelyStarMap(config)
    theirs = shapely_map.sources(shapely_map.build(real_scene, atoms), traj, atoms)
    _assert_agree(ours, theirs)


@pytest.fixture(scope="module")
def probes(real_scene):
    """Probe trajectories at the boundaries of every area type and around agents."""
    feats = StarMap(WIDE).features(real_scene)
    rng = np.random.default_rng(0)
    starts = [real_scene.focal_history[-1]]
    for name in ("drivable_area", "vehicle_lane", "bike_lane", "intersection", "crossing"):
        edges = feats.map_features[name].edges
        pick = edges[rng.integers(len(edges), size=3)]
        starts += list(pick[:, :2] + rng.normal(0, 0.7, (3, 2)))
    for cls in ("vehicle", "pedestrian"):
        pos = feats.agents.last_position[cls]
        starts += list(pos[rng.integers(len(pos), size=2)] + rng.normal(0, 1.5, (2, 2)))
    return probe_trajectories(np.asarray(starts), seed=1, steps=8)


def test_agrees_on_every_supported_atom_near_boundaries(real_scene, probes) -> None:
    traj, hist = probes
    smap = StarMap(WIDE)
    feats = smap.features(real_scene)
    shapely_map = baseline_module.ShapelyStarMap(WIDE)
    built = shapely_map.build(real_scene, ALL_ATOMS)
    fractional: set[str] = set()
    for k in range(len(traj)):
        ours = smap.sources(feats, traj[k : k + 1], ALL_ATOMS, history=hist[k])
        theirs = shapely_map.sources(built, traj[k : k + 1], ALL_ATOMS, history=hist[k])
        _assert_agree(ours, theirs)
        for key, v in ours.items():
            arr = v.std if isinstance(v, Normal) else v
            if key.startswith(("over", "approaches")) and np.any((arr > 0) & (arr < 1)):
                fractional.add(key)
            if key.startswith("distance") and np.any(arr > 0):
                fractional.add(key)
    # guard: the probes exercise the uncertain cases, not only 0/1 answers
    for key in ("over(drivable_area)", "over(bike_lane)", "over(intersection)", "over(crossing)",
                "approaches(vehicle)", "distance(crossing)", "distance(vehicle)"):  # fmt: skip
        assert key in fractional, key


def test_builds_only_what_the_atoms_need_and_rejects_the_rest(real_scene) -> None:
    shapely_map = baseline_module.ShapelyStarMap(StarMapConfig(num_samples=2))
    built = shapely_map.build(real_scene, ["over(crossing)", "speed"])
    assert set(built.areas) == {"crossing"} and built.agents == {}
    with pytest.raises(ValueError, match="baseline covers"):
        shapely_map.parse(["follows(vehicle_lane)"])
