"""Benchmark: StaR Map atoms of the seven paper rules for 6 x 60 states of the real AV2 scenario.

Prints the median milliseconds per scenario of the fast path (warm: scene features cached,
as when the six candidates of a scene are scored; cold: including feature extraction from
the loaded av2 map), and the speed-up over the slow shapely reference of
``tests/starmap/reference.py`` measured in the same run. The reference is timed on a subset
of states (all N samples, every atom) and extrapolated linearly to 6 x 60 states; building
its N translated maps is timed once and added in full. The last line is the speed-up.

    .venv/bin/python tools/bench_starmap.py [--scenario DIR] [--samples 32] [--repeats 30]
"""

from __future__ import annotations

import argparse
import glob
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.starmap import reference as ref  # noqa: E402
from tracs_plugins.scene import load_scene  # noqa: E402
from tracs_plugins.starmap import StarMap, StarMapConfig  # noqa: E402
from tracs_plugins.starmap.features import clear_map_cache  # noqa: E402
from tracs_plugins.vocabulary import atom_key, lookup  # noqa: E402

# Used only when tracs_plugins.resin cannot be imported: the atoms of appendix A.2's listings.
FALLBACK_ATOMS = [
    "distance(crossing)", "over(drivable_area)", "speed", "distance(bike_lane)", "over(bike_lane)",
    "over(intersection)", "distance(bus_lane)", "over(bus_lane)", "acceleration", "yaw_rate",
    "approaches(vehicle)", "distance(vehicle)", "distance(bus)", "distance(motorcyclist)",
    "is_pedestrian", "is_cyclist", "is_motorcyclist", "is_bus",
]  # fmt: skip

RULE_FILES = ["pedestrians", "cyclists", "motorcyclists", "buses", "lanes", "vehicles", "safety_distances"]


def rule_atoms() -> tuple[dict, str]:
    """Union of the atoms the seven rule files need, and where the list came from."""
    try:
        from tracs_plugins.resin import load_rules, parse_program
    except ImportError as exc:
        return {a: None for a in FALLBACK_ATOMS}, f"literal list (tracs_plugins.resin not importable: {exc})"
    atoms: dict = {}
    paths = [ROOT / "configs" / "rules" / f"{name}.resin" for name in RULE_FILES]
    for p in paths:
        atoms.update(load_rules(p).required_atoms)
        # atoms the listings declare but the compiler proved redundant (e.g. approaches(vehicle)
        # in rule 6) still count: the paper's pipeline computes every declared source
        for src in parse_program(p.read_text(), path=p).sources:
            arg = src.atom.args[0].text if src.atom.args else None
            atoms.setdefault(atom_key(src.atom.name, arg), src.kind)
    return atoms, f"load_rules(...).required_atoms + declared sources of {len(paths)} files in configs/rules"


def candidates(scene, k: int = 6) -> np.ndarray:
    """Six plausible modes: the observed future turned and stretched about the last observed point."""
    origin = scene.focal_history[-1]
    future = scene.focal_future - origin
    out = []
    for angle, scale in zip(np.linspace(-0.35, 0.35, k), np.linspace(0.7, 1.3, k)[::-1], strict=True):
        c, s = np.cos(angle), np.sin(angle)
        out.append(origin + scale * future @ np.array([[c, s], [-s, c]]))
    return np.stack(out)


def median_ms(fn, repeats: int) -> tuple[float, float]:
    """Median wall and CPU (this process) milliseconds; CPU time is the fairer figure on a shared machine."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1e3 * statistics.median(wall), 1e3 * statistics.median(cpu)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    default = sorted(glob.glob(str(ROOT.parent / "shared" / "data" / "av2" / "forecasting_scenarios" / "*")))
    parser.add_argument("--scenario", default=default[0] if default else None)
    parser.add_argument("--samples", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument(
        "--reference-steps", type=int, default=2, help="steps (of all K modes) the reference is timed on"
    )
    args = parser.parse_args(argv)
    if args.scenario is None:
        print("no scenario: pass --scenario DIR (an AV2 scenario folder)", file=sys.stderr)
        return 2
    scene = load_scene(args.scenario)
    atoms, source = rule_atoms()
    config = StarMapConfig(num_samples=args.samples, seed=0)
    smap = StarMap(config)
    traj = candidates(scene)
    k, t = traj.shape[:2]
    print(f"scenario {scene.scenario_id}: {k} x {t} states, N = {args.samples} samples")
    print(f"atoms ({len(atoms)}) from {source}: {', '.join(sorted(atoms))}")

    feats = smap.features(scene)
    smap.sources(feats, traj, atoms)  # warm-up
    warm, warm_cpu = median_ms(lambda: smap.sources(feats, traj, atoms), args.repeats)

    def cold() -> None:
        scene._cache.clear()
        clear_map_cache()  # else the map-digest LRU hands back this very map's features
        smap.sources(scene, traj, atoms)

    cold_ms, cold_cpu = median_ms(cold, max(3, args.repeats // 3))
    print(
        f"fast path, warm (scene features cached): median {warm:.2f} ms per scenario (CPU {warm_cpu:.2f} ms)"
    )
    print(
        f"fast path, cold (incl. feature extraction from the av2 map): median {cold_ms:.2f} ms per scenario "
        f"(CPU {cold_cpu:.2f} ms)"
    )

    # reference: one point and one sampled map at a time
    relation_atoms = [a for a in atoms if lookup(a) is not None and lookup(a).argument is not None]
    sub_k, sub_t = k, max(1, min(args.reference_steps, t))  # all modes: per-step agent work is shared by them
    sub = traj[:, :sub_t]
    hist = scene.focal_history[-2:]
    ref._MAPS.clear()
    t0 = time.process_time()
    for a in relation_atoms:  # building the N translated maps is paid once per scene
        feature = lookup(a).argument
        if feature in feats.map_features and feats.map_features[feature].present:
            for off in smap.map_offsets(feature):
                ref._sampled_map(feats.map_features[feature], off)
    build_s = time.process_time() - t0
    t0 = time.process_time()
    for a in relation_atoms:
        ref.reference_relation_samples(smap, feats, a, sub, hist)
    ref.reference_kinematics(sub, hist, config.dt, config.heading_min_speed)
    query_s = time.process_time() - t0
    scale = (k * t) / (sub_k * sub_t)
    ref_ms = 1e3 * (build_s + query_s * scale)
    print(
        f"reference: {1e3 * query_s:.1f} ms for {sub_k * sub_t} states x {args.samples} samples x {len(relation_atoms)} "
        f"relation atoms, extrapolated x{scale:.0f} to {k * t} states, + {1e3 * build_s:.1f} ms building the sampled "
        f"maps = {ref_ms:.0f} ms CPU per scenario"
    )
    ratio = ref_ms / warm_cpu
    print(
        f"bar: warm <= 20 ms per scenario: wall {'PASS' if warm <= 20 else 'FAIL'}, CPU {'PASS' if warm_cpu <= 20 else 'FAIL'}; "
        f"speed-up >= 100x: {'PASS' if ratio >= 100 else 'FAIL'}  (CPU-time ratio; wall times on a shared CPU are noisy)"
    )
    print(f"speed-up vs reference (warm, CPU time): {ratio:.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
