"""``tracs stream replay SCENARIO_DIR``: replay a recorded scenario through a ComplianceStream.

Every timestep at which the focal agent is observed becomes a frame (all agents' states
at that step, the history window sliding); the K candidates come from a stand-in
backbone (``--candidates recorded``: the recorded path spread into K modes; ``fan``: a
constant-turn-rate fan from the last observed motion). Prints the per-frame latency
distribution; ``--check`` also scores every frame from scratch with ``TraCSScorer`` and
prints the largest difference.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence

import numpy as np

from tracs_plugins.constants import AV2_DT, AV2_FUTURE_STEPS, AV2_HISTORY_STEPS

__all__ = ["main", "latency_summary"]


def latency_summary(seconds: Sequence[float]) -> dict[str, float]:
    """p50 / p90 / p99 / max / mean of per-frame latencies, in milliseconds."""
    ms = np.asarray(seconds, dtype=np.float64) * 1e3
    if not len(ms):
        return {"frames": 0}
    return {
        "frames": int(len(ms)),
        "p50_ms": float(np.percentile(ms, 50)),
        "p90_ms": float(np.percentile(ms, 90)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "mean_ms": float(ms.mean()),
    }


def _replay(args: argparse.Namespace) -> int:
    import torch

    from tracs_plugins.scene import SceneError, load_scene
    from tracs_plugins.stream import (
        ComplianceStream,
        fan_candidates,
        frames_from_scene,
        recorded_candidates,
        score_from_scratch,
    )

    torch.set_num_threads(max(1, args.threads))
    try:
        scene = load_scene(args.scenario_dir)
    except SceneError as exc:
        print(f"tracs stream replay: error: {exc}", file=sys.stderr)
        return 2
    if args.candidates == "fan":
        def make(t: int, history: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return fan_candidates(history, args.num_modes, args.horizon, AV2_DT)
    else:
        make = recorded_candidates(scene, args.num_modes, args.horizon, AV2_DT)
    frames = list(frames_from_scene(scene, make, args.history_steps))
    t0 = time.perf_counter()
    stream = ComplianceStream(args.rules, scene, args.history_steps, w=args.w)
    setup = time.perf_counter() - t0
    latencies, worst = [], 0.0
    for i, frame in enumerate(frames):
        scores = stream.update(frame)
        latencies.append(scores.seconds)
        if args.check:
            ref = score_from_scratch(args.rules, frames[: i + 1], scene, stream.focal_track_id,
                                     args.history_steps, w=args.w)
            diff = float((ref.point_probability[0] - scores.point_probability).abs().max())
            diff = max(diff, float((ref.symbolic[0] - scores.symbolic).abs().max()))
            if scores.fused is not None:
                diff = max(diff, float((ref.fused[0] - scores.fused).abs().max()))
            worst = max(worst, diff)
    summary = {"scenario": scene.scenario_id, "setup_ms": setup * 1e3, **latency_summary(latencies),
               "num_modes": args.num_modes, "horizon": args.horizon, "history_steps": args.history_steps}
    if args.check:
        summary["max_abs_diff_vs_scorer"] = worst
    if args.format == "json":
        print(json.dumps(summary, indent=2))
    else:
        print(f"scenario {scene.scenario_id}: {summary['frames']} frames, K={args.num_modes}, T={args.horizon}, "
              f"H={args.history_steps}, rules {args.rules}; setup (compile + map) {setup * 1e3:.1f} ms")
        print("per-frame latency: " + ", ".join(
            f"{k[:-3]} {summary[k]:.2f} ms" for k in ("p50_ms", "p90_ms", "p99_ms", "max_ms", "mean_ms")))
        if args.check:
            print(f"largest difference against TraCSScorer from scratch, over every frame: {worst:.3g}")
    if args.check and worst > 1e-9:
        return 1
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tracs stream", description="reactive TraCS scoring, frame by frame")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("replay", help="replay a scenario folder frame by frame; print the latency distribution")
    p.add_argument("scenario_dir", help="an AV2-layout scenario folder")
    p.add_argument("--rules", default="all", help="a .resin file or a shipped program's name (default: all)")
    p.add_argument("--history-steps", type=int, default=AV2_HISTORY_STEPS, help="sliding window, timesteps")
    p.add_argument("--num-modes", type=int, default=6, help="K candidates per frame")
    p.add_argument("--horizon", type=int, default=AV2_FUTURE_STEPS, help="T steps per candidate")
    p.add_argument("--candidates", choices=("recorded", "fan"), default="recorded",
                   help="stand-in backbone (recorded path spread into K modes, or a constant-turn fan)")
    p.add_argument("--w", type=float, default=1.0, help="fusion weight per frame")
    p.add_argument("--check", action="store_true", help="compare every frame with TraCSScorer from scratch")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--format", choices=("text", "json"), default="text")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.history_steps < 1 or args.num_modes < 1 or args.horizon < 2:
        parser.error("--history-steps and --num-modes must be >= 1, --horizon >= 2")
    return {"replay": _replay}[args.command](args)
