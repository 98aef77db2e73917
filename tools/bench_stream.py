"""Benchmark: per-frame latency of ComplianceStream against rebuilding a TraCSScorer per frame.

Same run, same frames, both warm: a replay of one scenario (the real AV2 scenario in
../shared by default), K candidates of T steps per frame from the stand-in backbone
(``recorded``: the recorded path spread into K modes), a history window of H steps.
Baseline per frame: what a caller without the stream does, i.e. ``TraCSScorer(rules)``,
the window's ``Scene`` (av2 objects) and ``score`` (``score_from_scratch``). Both paths run
one warm-up replay first. Two timing protocols, both in this run, every frame's results
compared: ``loop`` (each path replays the scenario in a loop of its own, as it runs in
use; the replays alternate A B A B so load drifts hit both alike) and ``interleaved``
(frame by frame, stream then from scratch: each stream frame then starts on caches the
from-scratch path just filled). Pinned to one core, one torch thread. Wall time
(``perf_counter``) and the thread's CPU time (``thread_time``: without the waits for a busy
core) are both reported. The last line is the speed-up of the ``loop`` protocol (ratio of
the median wall per-frame latencies, from scratch / stream); the line before it, the
``interleaved`` one. With several ``--scenario`` folders (a sweep, e.g. generated scenes) each
is reported as above, then a summary; the last two lines are then the worst scenario's ratios.

    .venv/bin/python tools/bench_stream.py [--scenario DIR [DIR ...]] [--rules all] [--modes 6]
        [--steps 60] [--history 50] [--passes 3]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from tracs_plugins.av2io import SceneError, find_scenario_files  # noqa: E402
from tracs_plugins.scene import load_scene  # noqa: E402
from tracs_plugins.stream import (  # noqa: E402
    ComplianceStream,
    fan_candidates,
    frames_from_scene,
    recorded_candidates,
    score_from_scratch,
)
from tracs_plugins.stream.cli import latency_summary  # noqa: E402

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "av2" / "forecasting_scenarios"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", type=Path, nargs="+", default=None,
                        help="scenario folder(s) (default: the shared real one); several: a sweep, one summary")
    parser.add_argument("--rules", default="all")
    parser.add_argument("--modes", type=int, default=6)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--history", type=int, default=50)
    parser.add_argument("--passes", type=int, default=3, help="timed replays (after one warm-up)")
    parser.add_argument("--candidates", choices=("recorded", "fan"), default="recorded")
    parser.add_argument("--no-pin", action="store_true", help="do not pin the process to one core")
    args = parser.parse_args()
    if not args.no_pin and hasattr(os, "sched_setaffinity"):
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
    torch.set_num_threads(1)
    scenarios = args.scenario
    if scenarios is None:
        dirs = sorted(SHARED.iterdir()) if SHARED.is_dir() else []
        if not dirs:
            print(f"no scenario given and none found under {SHARED}; pass --scenario DIR", file=sys.stderr)
            return 2
        scenarios = dirs[:1]
    for scenario in scenarios:  # every folder checked before minutes go into the first ones
        try:
            find_scenario_files(scenario)
        except SceneError as exc:
            print(f"bench_stream: {exc}", file=sys.stderr)
            return 2
    results = [bench_one(scenario, args) for scenario in scenarios]
    if len(results) > 1:
        print(f"sweep over {len(results)} scenarios (median per-frame latencies; ratio = from scratch / stream):")
        for r in results:
            print(f"  {r['scenario']}: stream p50 {r['loop_p50_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms; "
                  f"loop {r['loop']:.2f}x, interleaved {r['interleaved']:.2f}x")
        loops = np.array([r["loop"] for r in results])
        inter = np.array([r["interleaved"] for r in results])
        print(f"  loop: min {loops.min():.2f}x, median {np.median(loops):.2f}x; interleaved: min {inter.min():.2f}x, "
              f"median {np.median(inter):.2f}x; worst stream p99 {max(r['p99_ms'] for r in results):.2f} ms; "
              f"largest difference {max(r['worst'] for r in results):.3g}")
        print(f"speed-up interleaved, worst of {len(results)} scenarios: {inter.min():.2f}x")
        print(f"speed-up (median per-frame latency, from scratch / stream, each in its own loop), "
              f"worst of {len(results)} scenarios: {loops.min():.2f}x")
    return 0


def bench_one(scenario: Path, args: argparse.Namespace) -> dict:
    """Both protocols on one scenario; prints its report, returns its key figures."""
    scene = load_scene(scenario)
    if args.candidates == "fan":
        def make(t: int, history: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return fan_candidates(history, args.modes, args.steps)
    else:
        make = recorded_candidates(scene, args.modes, args.steps)
    frames = list(frames_from_scene(scene, make, args.history))
    print(f"scenario {scene.scenario_id}: {len(frames)} frames, {len(scene.scenario.tracks)} tracks, "
          f"K={args.modes}, T={args.steps}, H={args.history}, rules {args.rules}, one core, one torch thread")

    stream = ComplianceStream(args.rules, scene, args.history, w=1.0)
    focal = stream.focal_track_id
    for f in frames:  # warm-up: both paths once over every frame
        stream.update(f)
    for i in range(len(frames)):
        score_from_scratch(args.rules, frames[: i + 1], scene, focal, args.history, w=1.0)

    # protocol 1 ("loop", the key figure): each path replays the whole scenario in a loop of its
    # own, as it runs in use; replays alternate A B A B so load drifts hit both alike
    loop_s: dict[str, list[float]] = {"stream": [], "scratch": [], "stream_cpu": [], "scratch_cpu": []}
    got_stream, got_ref = [], []
    for _ in range(args.passes):
        stream.reset()
        out = []
        for frame in frames:
            start, cpu = time.perf_counter(), time.thread_time()
            out.append(stream.update(frame))
            loop_s["stream"].append(time.perf_counter() - start)
            loop_s["stream_cpu"].append(time.thread_time() - cpu)
        got_stream = out
        out = []
        for i in range(len(frames)):
            start, cpu = time.perf_counter(), time.thread_time()
            out.append(score_from_scratch(args.rules, frames[: i + 1], scene, focal, args.history, w=1.0))
            loop_s["scratch"].append(time.perf_counter() - start)
            loop_s["scratch_cpu"].append(time.thread_time() - cpu)
        got_ref = out
    worst = max(max(float((r.point_probability[0] - s.point_probability).abs().max()),
                    float((r.fused[0] - s.fused).abs().max())) for s, r in zip(got_stream, got_ref, strict=True))
    # protocol 2 ("interleaved"): frame by frame, stream then from scratch: each stream frame
    # starts on the caches the from-scratch path just filled with its own data
    inter: dict[str, list[float]] = {"stream": [], "scratch": [], "stream_cpu": [], "scratch_cpu": []}
    for _ in range(args.passes):
        stream.reset()
        for i, frame in enumerate(frames):
            start, cpu = time.perf_counter(), time.thread_time()
            s = stream.update(frame)
            inter["stream"].append(time.perf_counter() - start)
            inter["stream_cpu"].append(time.thread_time() - cpu)
            start, cpu = time.perf_counter(), time.thread_time()
            ref = score_from_scratch(args.rules, frames[: i + 1], scene, focal, args.history, w=1.0)
            inter["scratch"].append(time.perf_counter() - start)
            inter["scratch_cpu"].append(time.thread_time() - cpu)
            worst = max(worst, float((ref.point_probability[0] - s.point_probability).abs().max()),
                        float((ref.fused[0] - s.fused).abs().max()))
    print(f"load average at the end: {os.getloadavg()[0]:.1f} (wall time includes waiting for the core)")
    ratios = {}
    for label, times in (("loop", loop_s), ("interleaved", inter)):
        m = {k: latency_summary(v) for k, v in times.items()}
        print(f"protocol {label}:")
        for key, name in (("stream", "stream wall"), ("scratch", "scratch wall"), ("stream_cpu", "stream CPU"),
                          ("scratch_cpu", "scratch CPU")):
            x = m[key]
            print(f"  {name:>13}: p50 {x['p50_ms']:.2f} ms, p90 {x['p90_ms']:.2f} ms, p99 {x['p99_ms']:.2f} ms, "
                  f"max {x['max_ms']:.2f} ms, mean {x['mean_ms']:.2f} ms over {x['frames']} frames")
        ratios[label] = m["scratch"]["p50_ms"] / m["stream"]["p50_ms"]
        print(f"  bar: stream p99 < 10 ms: wall {'yes' if m['stream']['p99_ms'] < 10 else 'NO'}, "
              f"CPU {'yes' if m['stream_cpu']['p99_ms'] < 10 else 'NO'}; median ratio {ratios[label]:.2f}x (wall), "
              f"{m['scratch_cpu']['p50_ms'] / m['stream_cpu']['p50_ms']:.2f}x (CPU); mean ratio "
              f"{m['scratch']['mean_ms'] / m['stream']['mean_ms']:.2f}x (wall)")
    print(f"largest difference stream vs from scratch (P(C), fused), every frame of both protocols: {worst:.3g}")
    print(f"speed-up interleaved (median per-frame latency, from scratch / stream): {ratios['interleaved']:.2f}x")
    print(f"speed-up (median per-frame latency, from scratch / stream, each in its own loop): {ratios['loop']:.2f}x")
    loop_stream = latency_summary(loop_s["stream"])
    inter_stream = latency_summary(inter["stream"])
    return {
        "scenario": scene.scenario_id,
        "loop": ratios["loop"],
        "interleaved": ratios["interleaved"],
        "loop_p50_ms": loop_stream["p50_ms"],
        "p99_ms": max(loop_stream["p99_ms"], inter_stream["p99_ms"]),
        "worst": worst,
    }


if __name__ == "__main__":
    raise SystemExit(main())
