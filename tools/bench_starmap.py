"""Benchmark: the StaR Map fast path vs a vectorised shapely 2 implementation of the same atoms.

Both sides compute the atoms of the seven paper rules (the shipped programs: over/distance/
approaches of map areas and other agents, speed/acceleration/yaw_rate, is_<class>) for the
same states - 6 candidates x 60 steps of the real AV2 scenario - with the same N placement
samples (``StarMap.map_offsets`` / ``StarMap.agent_draws``), and return the same moments.
The baseline is ``tools/starmap_shapely_baseline.py`` (prepared unions, ``shapely.contains_xy``
and ``shapely.distance`` over all K x T x N translated query points, NumPy for agents and
moments); the two are checked to agree before timing, and
``tests/starmap/test_shapely_baseline.py`` checks it on probe states.

Protocol: each timed window holds one call and nothing else; the repeats run in two passes,
ours then the baseline and then the reverse, half the repeats each (so slow load changes hit
both sides alike), and the figures are medians over ``--repeats`` of wall time and of this process's CPU time
(``time.process_time``; the fairer figure on a shared machine). Ratios are CPU-time ratios.

- COLD vs COLD: both start from the loaded ``Scene`` (av2 map objects and tracks) and build
  everything inside the window. Ours: ``StarMap(config).sources(scene, ...)`` after
  ``scene._cache.clear()`` and ``clear_map_cache()`` (outside the window), i.e. feature
  extraction, the query-local geometry (member selection, polygons, validity checks, local
  unions, edge arrays), agents, samples and kernels. Baseline:
  ``ShapelyStarMap(config)``, ``build(scene, atoms)`` (polygons, ``make_valid``,
  ``union_all``, ``prepare``, agents) and ``sources``.
- WARM vs WARM: ours with the scene's ``SceneFeatures`` cached (as when a scene's candidates
  are scored again; its local geometry is cached per member set too); the baseline with its
  prepared geometries and agents already built.
- Secondary (``--reference-steps``, 0 to skip): the old per-point oracle of
  ``tests/starmap/reference.py`` (one point and one translated map at a time), timed on a
  few steps and extrapolated linearly, against our cold path. Not a fair baseline.

The last line is the cold-vs-cold speed-up.

    .venv/bin/python tools/bench_starmap.py [--scenario DIR] [--samples 32] [--repeats 30] [--reference-steps 2]
"""

from __future__ import annotations

import argparse
import glob
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from starmap_shapely_baseline import ShapelyStarMap  # noqa: E402

from tracs_plugins.scene import load_scene  # noqa: E402
from tracs_plugins.sources import Normal  # noqa: E402
from tracs_plugins.starmap import StarMap, StarMapConfig  # noqa: E402
from tracs_plugins.starmap.features import clear_map_cache  # noqa: E402
from tracs_plugins.vocabulary import atom_key, lookup  # noqa: E402

RULE_FILES = ["pedestrians", "cyclists", "motorcyclists", "buses", "lanes", "vehicles", "safety_distances"]
BAR = 20.0  # required cold-vs-cold speed-up
WARM_BAR_MS = 20.0


def rule_paths() -> list[Path]:
    """The seven rule files: the package's shipped programs."""
    from tracs_plugins.resources import rules_path

    return [rules_path(name) for name in RULE_FILES]


def rule_atoms() -> tuple[dict, str]:
    """Union of the atoms the seven rule files need, and where the list came from."""
    from tracs_plugins.resin import load_rules, parse_program

    atoms: dict = {}
    paths = rule_paths()
    for p in paths:
        atoms.update(load_rules(p).required_atoms)
        # atoms the listings declare but the compiler proved redundant (e.g. approaches(vehicle)
        # in rule 6) still count: the paper's pipeline computes every declared source
        for src in parse_program(p.read_text(), path=p).sources:
            arg = src.atom.args[0].text if src.atom.args else None
            atoms.setdefault(atom_key(src.atom.name, arg), src.kind)
    where = paths[0].parent
    return atoms, f"load_rules(...).required_atoms + declared sources of {len(paths)} files in {where}"


def candidates(scene, k: int = 6) -> np.ndarray:
    """Six plausible modes: the observed future turned and stretched about the last observed point."""
    origin = scene.focal_history[-1]
    future = scene.focal_future - origin
    out = []
    for angle, scale in zip(np.linspace(-0.35, 0.35, k), np.linspace(0.7, 1.3, k)[::-1], strict=True):
        c, s = np.cos(angle), np.sin(angle)
        out.append(origin + scale * future @ np.array([[c, s], [-s, c]]))
    return np.stack(out)


def timed(fn, setup=None) -> tuple[float, float]:
    """Wall and CPU seconds of one ``fn()`` call; ``setup()`` runs before it, untimed."""
    if setup is not None:
        setup()
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def compare(pairs: dict[str, tuple], repeats: int) -> dict[str, tuple[float, float]]:
    """Median (wall ms, CPU ms) per name of the named ``(fn, setup)`` pairs.

    Two passes, the second in reverse order (A then B, then B then A), each running half
    the repeats of one side back to back: slow load drifts hit both sides alike, and
    neither side's calls run right after the other's (whose allocations would evict the
    CPU caches of a ms-sized workload).
    """
    names = list(pairs)
    samples: dict[str, list] = {n: [] for n in names}
    half = max(1, repeats // 2)
    for order in (names, names[::-1]):
        for n in order:
            samples[n].extend(timed(*pairs[n]) for _ in range(half))
    return {
        n: (1e3 * statistics.median(w for w, _ in s), 1e3 * statistics.median(c for _, c in s))
        for n, s in samples.items()
    }


def max_difference(a: dict, b: dict) -> tuple[float, str]:
    """Largest absolute difference over every atom's arrays (mean and std of Normals)."""
    worst, where = 0.0, "-"
    for key in a:
        x, y = a[key], b[key]
        arrays = [(x.mean, y.mean), (x.std, y.std)] if isinstance(x, Normal) else [(x, y)]
        for u, v in arrays:
            d = float(np.max(np.abs(np.asarray(u) - np.asarray(v))))
            if d > worst:
                worst, where = d, key
    return worst, where


def reference_ms(smap: StarMap, scene, traj: np.ndarray, atoms: dict, steps: int) -> tuple[float, str]:
    """CPU ms of the per-point oracle for all states, extrapolated from ``steps`` steps (secondary)."""
    from tests.starmap import reference as ref

    feats = smap.features(scene)
    k, t = traj.shape[:2]
    relation_atoms = [a for a in atoms if lookup(a) is not None and lookup(a).argument is not None]
    sub_t = max(1, min(steps, t))  # all modes: per-step agent work is shared by them
    ref._MAPS.clear()
    c0 = time.process_time()
    for a in relation_atoms:  # building the N translated maps is paid once per scene
        feature = lookup(a).argument
        if feature in feats.map_features and feats.map_features[feature].present:
            for off in smap.map_offsets(feature):
                ref._sampled_map(feats.map_features[feature], off)
    build_s = time.process_time() - c0
    c0 = time.process_time()
    for a in relation_atoms:
        ref.reference_relation_samples(smap, feats, a, traj[:, :sub_t], scene.focal_history[-2:])
    ref.reference_kinematics(
        traj[:, :sub_t], scene.focal_history[-2:], smap.config.dt, smap.config.heading_min_speed
    )
    query_s = time.process_time() - c0
    scale = t / sub_t
    total = 1e3 * (build_s + query_s * scale)
    how = (
        f"{1e3 * query_s:.0f} ms for {k * sub_t} states, extrapolated x{scale:.0f}, "
        f"+ {1e3 * build_s:.0f} ms building the translated maps"
    )
    return total, how


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    default = sorted(glob.glob(str(ROOT.parent / "shared" / "data" / "av2" / "forecasting_scenarios" / "*")))
    parser.add_argument("--scenario", default=default[0] if default else None)
    parser.add_argument("--samples", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument(
        "--reference-steps",
        type=int,
        default=2,
        help="steps (of all K modes) the secondary per-point oracle is timed on; 0 skips it",
    )
    args = parser.parse_args(argv)
    if args.scenario is None:
        print("no scenario: pass --scenario DIR (an AV2 scenario folder)", file=sys.stderr)
        return 2
    scene = load_scene(args.scenario)
    atoms, source = rule_atoms()
    config = StarMapConfig(num_samples=args.samples, seed=0)
    traj = candidates(scene)
    k, t = traj.shape[:2]
    states = k * t
    load = os.getloadavg()
    print(f"scenario {scene.scenario_id}: {k} x {t} = {states} states, N = {args.samples} samples")
    print(f"atoms ({len(atoms)}) from {source}: {', '.join(sorted(atoms))}")
    print(
        f"machine: {os.cpu_count()} CPUs, load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1/5/15 min); "
        f"median of {2 * max(1, args.repeats // 2)} repeats in two passes (ours/baseline, baseline/ours); ratios use CPU time"
    )

    # warm state of both sides (and a check that they compute the same thing)
    smap = StarMap(config)
    feats = smap.features(scene)
    baseline = ShapelyStarMap(config)
    built = baseline.build(scene, atoms)
    diff, where = max_difference(smap.sources(feats, traj, atoms), baseline.sources(built, traj, atoms))
    print(f"agreement: max |ours - baseline| over all atoms = {diff:.1e} ({where})")

    def clear_ours() -> None:
        scene._cache.clear()
        clear_map_cache()  # else the map-digest LRU hands back this very map's features

    def ours_cold() -> None:
        StarMap(config).sources(scene, traj, atoms)

    def baseline_cold() -> None:
        b = ShapelyStarMap(config)
        b.sources(b.build(scene, atoms), traj, atoms)

    clear_ours()
    ours_cold()
    baseline_cold()  # warm-up (imports, lazy initialisation)
    cold = compare({"ours": (ours_cold, clear_ours), "baseline": (baseline_cold, None)}, args.repeats)
    feats = smap.features(scene)
    warm = compare(
        {
            "ours": (lambda: smap.sources(feats, traj, atoms), None),
            "baseline": (lambda: baseline.sources(built, traj, atoms), None),
        },
        args.repeats,
    )

    def line(label: str, wall_cpu: tuple[float, float]) -> str:
        return f"{label}: median {wall_cpu[0]:.2f} ms wall, {wall_cpu[1]:.2f} ms CPU per scenario"

    print(line("fast path, cold (StarMap.sources from the loaded Scene, caches cleared)", cold["ours"]))
    print(line("shapely 2 baseline, cold (build geometries + prepare + agents + query)", cold["baseline"]))
    print(line("fast path, warm (SceneFeatures cached)", warm["ours"]))
    print(line("shapely 2 baseline, warm (prepared geometries built)", warm["baseline"]))
    cold_ratio = cold["baseline"][1] / cold["ours"][1]
    warm_ratio = warm["baseline"][1] / warm["ours"][1]
    print(
        f"wall-time ratios (noisier): cold {cold['baseline'][0] / cold['ours'][0]:.1f}x, "
        f"warm {warm['baseline'][0] / warm['ours'][0]:.1f}x"
    )
    if args.reference_steps > 0:
        ref_ms, how = reference_ms(smap, scene, traj, atoms, args.reference_steps)
        print(
            f"secondary, per-point shapely oracle (tests/starmap/reference.py, one point and one translated map "
            f"at a time): {how} = {ref_ms:.0f} ms CPU; vs our cold path {ref_ms / cold['ours'][1]:.0f}x"
        )
    warm_ok = warm["ours"][1] <= WARM_BAR_MS
    print(
        f"bar: warm <= {WARM_BAR_MS:.0f} ms per scenario: {'PASS' if warm_ok else 'FAIL'} "
        f"(CPU {warm['ours'][1]:.2f} ms); cold vs cold >= {BAR:.0f}x: {'PASS' if cold_ratio >= BAR else 'FAIL'} "
        f"({cold_ratio:.1f}x)"
    )
    print(
        f"speed-up vs vectorised shapely 2 (warm vs warm, same {states} states, N={args.samples}): {warm_ratio:.0f}x"
    )
    print(
        f"speed-up vs vectorised shapely 2 (cold vs cold, same {states} states, N={args.samples}): {cold_ratio:.0f}x"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
