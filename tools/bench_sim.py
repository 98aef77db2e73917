"""Benchmark ``tracs sim generate``: scenarios per minute for a 1,000-scenario dataset.

Bar (issue #4): at least 1,000 scenarios in at most 5 minutes (>= 200 scenarios/min).

    .venv/bin/python tools/bench_sim.py [--num-scenarios 1000] [--workers 0] [--config my_sim.yaml]

The last line is the key figure: ``scenarios/min: <rate>``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import tempfile
import time
from pathlib import Path

from tracs_plugins.sim import SimConfig, generate_dataset

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--num-scenarios", type=int, default=1000)
    p.add_argument("--workers", type=int, default=0, help="0: one per CPU core")
    p.add_argument("--config", type=Path, default=REPO / "tracs_plugins/resources/configs/sim/default.yaml")
    p.add_argument("--out", type=Path, default=None, help="keep the dataset here (default: a temp folder, deleted)")
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING)
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_sim_"))
    try:
        cfg = SimConfig.from_yaml(args.config, root=str(out), num_scenarios=args.num_scenarios, workers=args.workers)
        start = time.perf_counter()
        generate_dataset(cfg, progress=False)
        elapsed = time.perf_counter() - start
        manifest = json.loads((out / "manifest.json").read_text())
        n = manifest["num_scenarios"]
        load = os.getloadavg()[0]
        print(f"episodes: {len(manifest['episodes'])}, splits: {manifest['splits']}")
        print(f"focal classes (train): {manifest['focal_class_counts'].get('train')}")
        print(f"{n} scenarios in {elapsed:.1f} s on {os.cpu_count()} cores (load average {load:.1f}); "
              f"bar: 1000 in <= 300 s ({'met' if n >= 1000 and elapsed <= 300 else 'NOT met'})")
        print(f"scenarios/min: {60.0 * n / elapsed:.0f}")
    finally:
        if args.out is None:
            shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
