"""``tracs starmap show SCENARIO_DIR --relation over --feature bike_lane -o out.png``.

Draws the scene's map with one relation's probability (or, for ``distance``, its mean in
metres) on a grid of states around the focal agent.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from tracs_plugins.vocabulary import FEATURE_TYPES, RELATIONS, atom_key

from .config import StarMapConfig
from .errors import StarMapError
from .grid import grid_states
from .plotting import save_field
from .starmap import StarMap

__all__ = ["main", "add_grid_arguments", "load_scene_or_none", "grid_from_args"]


def add_grid_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``starmap show`` and ``rules landscape``."""
    parser.add_argument(
        "scenario_dir", help="AV2 scenario folder (scenario_<id>.parquet + log_map_archive_*.json)"
    )
    parser.add_argument("-o", "--output", required=True, help="PNG file to write")
    parser.add_argument(
        "--extent", type=float, default=50.0, help="half-width of the grid in metres (default 50)"
    )
    parser.add_argument("--resolution", type=float, default=0.5, help="grid spacing in metres (default 0.5)")
    parser.add_argument(
        "--center",
        type=float,
        nargs=2,
        metavar=("X", "Y"),
        help="grid centre (default: focal agent at the last observed step)",
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=None,
        help="speed of every grid state in km/h (default: focal agent's last speed)",
    )
    parser.add_argument(
        "--heading",
        type=float,
        default=None,
        help="heading in degrees (0 = +x); default: along the nearest lane centerline",
    )
    parser.add_argument("--samples", type=int, default=16, help="sampled maps N (default 16)")
    parser.add_argument("--seed", type=int, default=0)


def load_scene_or_none(path: str) -> Any:
    """The scene, or None after a one-line error on stderr (never a traceback for bad input)."""
    from tracs_plugins.scene import SceneError, load_scene

    try:
        return load_scene(path)
    except SceneError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None


def grid_from_args(args: argparse.Namespace, smap: StarMap, scene: Any) -> tuple[Any, Any, float]:
    feats = smap.features(scene)
    hist = feats.history[np.all(np.isfinite(feats.history), axis=1)]
    if args.center is not None:
        center = np.asarray(args.center, dtype=float)
    elif len(hist):
        center = hist[-1]
    else:
        raise StarMapError(
            f"{args.scenario_dir}: the focal agent has no observed position; pass --center X Y"
        )
    speed = args.speed
    if speed is None:
        speed = float(np.linalg.norm(hist[-1] - hist[-2]) / smap.config.dt * 3.6) if len(hist) >= 2 else 0.0
    return feats, grid_states(feats, center, args.extent, args.resolution, speed, args.heading), speed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="tracs starmap", description="Compute and draw Transitional StaR Map relations."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    show = sub.add_parser("show", help="draw one relation's probability over the scene")
    show.add_argument("--relation", required=True, choices=list(RELATIONS))
    show.add_argument("--feature", required=True, choices=list(FEATURE_TYPES))
    add_grid_arguments(show)
    args = parser.parse_args(argv)
    scene = load_scene_or_none(args.scenario_dir)
    if scene is None:
        return 2
    try:
        smap = StarMap(StarMapConfig(num_samples=args.samples, seed=args.seed))
        feats, grid, speed = grid_from_args(args, smap, scene)
        key = atom_key(args.relation, args.feature)
        value = smap.states_sources(feats, grid.positions, grid.velocities, [key])[key]
    except (StarMapError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.relation == "distance":
        image = grid.image(value.mean)
        finite = image[image < smap.config.absent_distance]
        vmax = float(np.percentile(finite, 95)) if finite.size else 1.0
        label, vmin = "mean distance (m)", 0.0
    else:
        image, label, vmin, vmax = grid.image(value), "probability", 0.0, 1.0
    heading = "along lanes" if args.heading is None else f"heading {args.heading:g} deg"
    title = f"{key} | scenario {scene.scenario_id} | {speed:.0f} km/h {heading} | N={args.samples}"
    out = save_field(feats, smap.config, grid, image, args.output, title, label, vmin, max(vmax, vmin + 1e-6))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
