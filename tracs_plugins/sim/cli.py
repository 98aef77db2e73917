"""``tracs sim generate``: write AV2-format scenarios simulated with Eclipse SUMO.

Example::

    tracs sim generate --out data/sim --num-scenarios 1000 --seed 0 [--config my_sim.yaml]
    tracs sim render data/sim/train/<scenario_id> --out scene.png [--annotate] [--video]
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tracs sim", description="AV2-format scenarios from Eclipse SUMO")
    sub = p.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", help="simulate and write <out>/<split>/<scenario_id>/ folders + manifest.json")
    g.add_argument("--out", required=True, type=Path, help="output root folder")
    g.add_argument("--num-scenarios", type=int, default=None, help="scenarios over all splits (default: config)")
    g.add_argument("--seed", type=int, default=None, help="master seed (default: config, else 0)")
    g.add_argument("--config", type=Path, default=None, help="YAML SimConfig (every key: the shipped tracs_plugins/resources/configs/sim/default.yaml)")
    g.add_argument("--workers", type=int, default=None, help="parallel episodes (0: one per CPU core)")
    g.add_argument("--net-file", type=Path, default=None, help="simulate on this SUMO .net.xml instead")
    g.add_argument("--writer", choices=("fast", "av2"), default=None, help="parquet writer (same table)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.add_argument("-v", "--verbose", action="store_true")
    r = sub.add_parser("render", help="draw one scenario folder with av2's visualisation (PNG frame or MP4)")
    r.add_argument("scenario_dir", type=Path)
    r.add_argument("--out", required=True, type=Path, help="output .png (or .mp4 with --video)")
    r.add_argument("--timestep", type=int, default=None, help="frame to draw (default: the last)")
    r.add_argument("--annotate", action="store_true", help="tint bus/bike lanes, crossings and solid marks")
    r.add_argument("--video", action="store_true", help="av2's visualize_scenario: an MP4 of every step (slow)")
    return p


def _render(args: argparse.Namespace) -> int:
    from tracs_plugins.scene import SceneError
    from tracs_plugins.sim.viz import render_frame, render_video

    try:
        if args.video:
            out = render_video(args.scenario_dir, args.out)
        else:
            out = render_frame(args.scenario_dir, args.out, timestep=args.timestep, annotate=args.annotate)
    except SceneError as exc:
        print(f"tracs sim render: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if args.command == "render":
        return _render(args)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    from tracs_plugins.sim.config import SimConfig
    from tracs_plugins.sim.dataset import MANIFEST_NAME, generate_dataset
    from tracs_plugins.sim.errors import SimError

    overrides = {"root": str(args.out), "num_scenarios": args.num_scenarios, "seed": args.seed,
                 "workers": args.workers, "writer": args.writer}
    try:
        if args.config is not None:
            cfg = SimConfig.from_yaml(args.config, **overrides)
        else:
            cfg = SimConfig.from_dict({k: v for k, v in overrides.items() if v is not None}, source="command line")
        if args.net_file is not None:
            cfg.network.net_file = str(args.net_file)
            cfg = SimConfig.from_dict(cfg.to_dict(), source="--net-file")
        root = generate_dataset(cfg, progress=not args.no_progress)
    except SimError as exc:
        print(f"tracs sim: error: {exc}", file=sys.stderr)
        return 2
    manifest = json.loads((root / MANIFEST_NAME).read_text(encoding="utf-8"))
    print(f"wrote {manifest['num_scenarios']} scenarios under {root}: {manifest['splits']}")
    print("focal classes:", json.dumps(manifest["focal_class_counts"]))
    return 0
