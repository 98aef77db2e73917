"""``tracs rules landscape RULES SCENARIO_DIR --agent-class cyclist --speed 20 -o out.png``.

A compliance landscape: P(target) of a Resin program at every grid state of the scene, as
if an agent of the given class stood there moving at the given speed (along the lanes
unless ``--heading`` is given). Other agents are placed at the first future step.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Any

import numpy as np

from tracs_plugins.vocabulary import AGENT_CLASSES

from .cli import add_grid_arguments, grid_from_args, load_scene_or_none
from .config import StarMapConfig
from .errors import StarMapError
from .plotting import save_field
from .starmap import StarMap

__all__ = ["main", "landscape"]


def landscape(
    program: Any, smap: StarMap, features: Any, grid: Any, agent_class: str, target: str | None = None
) -> np.ndarray:
    """``[ny, nx]`` P(target) of a compiled program over the grid for a focal agent of ``agent_class``."""
    feats = dataclasses.replace(features, focal_class=agent_class)
    sources = smap.states_sources(feats, grid.positions, grid.velocities, program.required_atoms)
    return grid.image(np.asarray(program.evaluate(sources, target=target)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="tracs rules landscape",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "rules", nargs="+", help="one or more .resin files (several: conjunction of their targets)"
    )
    add_grid_arguments(parser)
    parser.add_argument("--agent-class", required=True, choices=list(AGENT_CLASSES))
    parser.add_argument("--target", default=None, help="target atom (default: the program's first target)")
    # the scenario folder is the last positional: split it off the rule files
    args = parser.parse_args(argv)
    if args.rules and args.scenario_dir.endswith(".resin"):
        parser.error(
            "expected RULES... SCENARIO_DIR: the last positional argument must be the scenario folder"
        )
    from tracs_plugins.resin import ResinError, load_rules

    try:
        program = load_rules(args.rules if len(args.rules) > 1 else args.rules[0])
    except (ResinError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    scene = load_scene_or_none(args.scenario_dir)
    if scene is None:
        return 2
    try:
        smap = StarMap(StarMapConfig(num_samples=args.samples, seed=args.seed))
        feats, grid, speed = grid_from_args(args, smap, scene)
        image = landscape(program, smap, feats, grid, args.agent_class, args.target)
    except (StarMapError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    target = args.target or program.targets[0]
    heading = "along lanes" if args.heading is None else f"heading {args.heading:g} deg"
    title = (
        f"P({target}) for a {args.agent_class} at {speed:.0f} km/h {heading} | scenario {scene.scenario_id}"
    )
    out = save_field(
        feats, smap.config, grid, image, args.output, title, f"P({target})", 0.0, 1.0, cmap="RdYlGn"
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
