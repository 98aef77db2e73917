"""Benchmark: TraCS post-processing throughput with distinct maps and cold caches; the AV2 test-split projection.

What is timed is exactly what ``TraCSCallback`` runs per test batch, through the same
objects (:class:`~tracs_plugins.pipeline.scoring_pool.ScoringPool` and
:class:`~tracs_plugins.pipeline.postprocess.TraCSPostProcessor`): scene loading, StaR Map,
the compiled rules (the shipped ``all.resin``), trajectory scores (eq. 3), trust features and
gate (a 43+256-input trust head), fusion (eq. 4), Base and +TraCS metrics, and the final
aggregation. Forecasts (K constant-velocity candidates with different speeds and turn
rates, random logits and latents) are made before the timed window.

Protocol (the same for the inline baseline and for the scoring processes):

- Every scenario has its own map, as in AV2: each map JSON is rewritten with a distinct
  extra key, so its digest is unique and the per-process map cache never hits (the
  geometry is unchanged). Two data sets: generated scenarios (``tracs_plugins.sim``, maps
  cropped around the focal agent like AV2's local maps) and the real AV2 scenario of
  ``../shared`` (its AV2 map) replicated.
- One-off start-up (spawning the processes, imports, compiling the rules, first use of
  each code path) is timed separately, on warm-up scenarios that are not among the timed
  ones; the timed scenarios are cold.
- Inline (one process, what runs without ``scoring_workers``) is the baseline, measured in
  the same run on the same scenarios.

The projection for the AV2 test split is one-off start-up + 24,984 x the measured wall
time per scenario; the last line is the projection with scoring processes and its ratio
against inline.

    .venv/bin/python tools/bench_callback.py [--num-scenarios 200] [--workers 2] [--batch-size 32]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
warnings.filterwarnings("ignore", category=DeprecationWarning)

from tracs_plugins.constants import AV2_TEST_SCENARIOS  # noqa: E402
from tracs_plugins.contracts import Forecast, GroundTruth  # noqa: E402
from tracs_plugins.pipeline.postprocess import TraCSPostProcessor  # noqa: E402
from tracs_plugins.pipeline.results import ScenarioResults  # noqa: E402
from tracs_plugins.pipeline.run_result import RunResult  # noqa: E402
from tracs_plugins.pipeline.scoring_pool import ScoringPool  # noqa: E402
from tracs_plugins.pipeline.scoring_spec import build_scoring_spec  # noqa: E402
from tracs_plugins.scene import find_scenario_files, load_scene  # noqa: E402
from tracs_plugins.vocabulary import AGENT_CLASSES  # noqa: E402


def generated_root(n: int) -> Path:
    """A root with a ``test/`` split of at least ``n`` generated scenarios (made once, cached under runs/)."""
    from tracs_plugins.sim import SimConfig, generate_dataset

    root = REPO / "runs" / "bench_callback_data" / f"n{n}-focal"
    if not ((root / "test").is_dir() and len(list((root / "test").iterdir())) >= n):
        generate_dataset(SimConfig(root=str(root), num_scenarios=n, seed=0, splits={"test": 1.0}), progress=True)
    return root


def distinct_maps(sources: list[Path], out: Path, copies: int | None = None) -> list[Path]:
    """Scenario folders under ``out`` whose map JSONs all differ (a ``bench_copy`` key); parquets linked.

    With ``copies``, the first source is replicated that many times under new scenario ids
    (the real AV2 scenario); otherwise every source is taken once.
    """
    import pandas as pd

    dirs = []
    items = [(sources[0], i) for i in range(copies)] if copies else [(s, i) for i, s in enumerate(sources)]
    for src, i in items:
        parquet, map_path = find_scenario_files(src)
        sid = f"{src.name[:-8]}{i:08d}" if copies else src.name
        d = out / sid
        d.mkdir(parents=True)
        if copies:
            pd.read_parquet(parquet).assign(scenario_id=sid).to_parquet(d / f"scenario_{sid}.parquet")
        else:
            (d / parquet.name).symlink_to(parquet.resolve())
        map_json = json.loads(map_path.read_text())
        (d / map_path.name).write_text(json.dumps({**map_json, "bench_copy": f"{out.name}-{i}"}))
        dirs.append(d)
    return dirs


def make_forecasts(dirs: list[Path], batch_size: int, seed: int = 0) -> list[tuple[Forecast, GroundTruth]]:
    """K = 6 candidates per scenario: speed factors x turn rates around constant velocity (untimed)."""
    rng = np.random.default_rng(seed)
    factors = np.array([0.6, 0.9, 1.0, 1.0, 1.1, 1.4])
    turns = np.array([0.0, 0.0, -0.02, 0.02, 0.0, 0.0])  # rad per step
    rows = []
    for d in dirs:
        scene = load_scene(d)
        hist, fut = scene.focal_history, scene.focal_future
        v = hist[-1] - hist[-2]
        speed, heading = np.linalg.norm(v), np.arctan2(v[1], v[0])
        t = np.arange(1, fut.shape[0] + 1)
        ang = heading + turns[:, None] * t[None, :]
        step = speed * factors[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
        cls = scene.focal_class
        rows.append((scene.scenario_id, str(scene.focal_track.track_id),
                     AGENT_CLASSES.index(cls) if cls in AGENT_CLASSES else 0, hist[-1] + np.cumsum(step, axis=1),
                     np.nan_to_num(fut)))
    out = []
    for i in range(0, len(rows), batch_size):
        chunk = rows[i : i + batch_size]
        b = len(chunk)
        forecast = Forecast(
            scenario_id=[r[0] for r in chunk],
            track_id=[r[1] for r in chunk],
            agent_class=torch.tensor([r[2] for r in chunk]),
            trajectories=torch.from_numpy(np.stack([r[3] for r in chunk])).float(),
            probabilities=torch.softmax(torch.from_numpy(rng.normal(size=(b, 6))), -1).float(),
            focal_embedding=torch.from_numpy(rng.normal(size=(b, 128))).float(),
            scene_embedding=torch.from_numpy(rng.normal(size=(b, 128))).float(),
        )
        gt = torch.from_numpy(np.stack([r[4] for r in chunk])).float()
        out.append((forecast, GroundTruth(gt, torch.ones(gt.shape[:2], dtype=torch.bool))))
    return out


def trust_gate():  # noqa: ANN201 - TrustGate
    from tracs_plugins.trust.gate import TrustGate
    from tracs_plugins.trust.network import TrustHead

    torch.manual_seed(0)
    return TrustGate(TrustHead(latent_dim=128), theta=0.5)


def _stream(pool: ScoringPool, post: TraCSPostProcessor, batches: list, max_pending: int,
            finish_cpu: list[float]) -> list[ScenarioResults]:
    """The callback's loop: submit each batch, finish them in submission order, at most ``max_pending`` in flight.

    ``finish_cpu`` accumulates the CPU seconds of the cheap stage (gate, fusion, metrics) in this process.
    """
    pending, parts = [], []

    def finish(fut, f, t) -> None:  # noqa: ANN001
        symbolic = fut.result()
        c = time.process_time()
        parts.append(post.finish(f, t, symbolic))
        finish_cpu[0] += time.process_time() - c

    for dirs, (forecast, truth) in batches:
        pending.append((pool.submit(forecast, scenario_dirs=dirs), forecast, truth))
        while len(pending) > max_pending or (pending and pending[0][0].done()):
            finish(*pending.pop(0))
    for item in pending:
        finish(*item)
    return parts


def run(warm: list, timed: list, workers: int) -> dict[str, float]:
    """One configuration: one-off start-up (on ``warm``), then the cold ``timed`` batches."""
    spec = build_scoring_spec("all")  # the callback's defaults, built as the callback builds them
    t0 = time.perf_counter()
    post = TraCSPostProcessor(gate=trust_gate(), ks=(1, 6))
    with ScoringPool(spec, workers) as pool:
        _stream(pool, post, warm, max(1, 2 * workers), [0.0])  # processes up, rules compiled, code paths warm
        startup = time.perf_counter() - t0
        finish_cpu = [0.0]
        start, cpu_start = time.perf_counter(), time.process_time()
        parts = _stream(pool, post, timed, max(1, 2 * workers), finish_cpu)
        result = RunResult.from_rows(ScenarioResults.concat(parts).deduplicated(), "bench")
        elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    n = sum(f.batch_size for _, (f, _) in timed)
    return {"startup_s": startup, "wall_s": elapsed, "cpu_s": cpu, "finish_cpu_s": finish_cpu[0], "n": n,
            "bMinADE1": result.value("tracs", "bMinADE1", "overall")}


def bench(label: str, dirs: list[Path], args: argparse.Namespace) -> dict[int, dict[str, float]]:
    """Inline and pooled runs on the same scenarios: warm-up on the first ``--warmup``, timing on the rest."""
    w = args.warmup
    forecasts = make_forecasts(dirs, args.batch_size)
    batches = [(dirs[i : i + args.batch_size], forecasts[i // args.batch_size])
               for i in range(0, len(dirs), args.batch_size)]
    warm_batches = max(1, w // args.batch_size)
    warm, timed = batches[:warm_batches], batches[warm_batches:]
    n = sum(f.batch_size for _, (f, _) in timed)
    print(f"[{label}] {n} timed scenarios (distinct maps, cold caches) + {len(dirs) - n} warm-up scenarios")
    out = {}
    for workers in sorted({0, args.workers}):
        r = run(warm, timed, workers)
        out[workers] = r
        per = r["wall_s"] / r["n"]
        what = "inline (1 process)" if workers == 0 else f"{workers} scoring processes"
        extra = (f"; {1000 * r['cpu_s'] / r['n']:.1f} ms CPU per scenario, of which gate + fusion + metrics "
                 f"{1000 * r['finish_cpu_s'] / r['n']:.1f} ms" if workers == 0 else
                 f"; the parent process spends {1000 * r['finish_cpu_s'] / r['n']:.1f} ms CPU per scenario on gate + "
                 "fusion + metrics while the processes score")
        print(f"[{label}] {what}: one-off start-up {r['startup_s']:.1f} s; {1000 * per:.1f} ms wall per scenario, "
              f"{1 / per:.1f} scenarios/s{extra}")
    if args.workers and not np.isclose(out[0]["bMinADE1"], out[args.workers]["bMinADE1"]):
        raise SystemExit(f"[{label}] pooled and inline results differ: {out[0]['bMinADE1']} vs "
                         f"{out[args.workers]['bMinADE1']}")
    return out


def projection(r: dict[str, float]) -> float:
    """Minutes for the AV2 test split: one-off start-up + every scenario at the measured rate."""
    return (r["startup_s"] + AV2_TEST_SCENARIOS * r["wall_s"] / r["n"]) / 60


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--num-scenarios", type=int, default=200, help="timed scenarios per data set")
    parser.add_argument("--warmup", type=int, default=32, help="warm-up scenarios (not timed, not reused)")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)), help="scoring processes")
    parser.add_argument("--data-root", type=Path, default=None, help="AV2-layout root with a test/ split instead")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(1)
    print(f"machine: {len(os.sched_getaffinity(0))} CPU cores, load average {os.getloadavg()[0]:.1f} at the start")
    total = args.num_scenarios + args.warmup
    tmp = Path(tempfile.mkdtemp(prefix="bench_callback_"))
    try:
        if args.data_root is not None:
            sources = sorted(p for p in (args.data_root / "test").iterdir() if p.is_dir())[:total]
            label, note = "data-root", f"{args.data_root}"
        else:
            root = generated_root(total)
            sources = sorted(p for p in (root / "test").iterdir() if p.is_dir())[:total]
            label, note = "generated", f"generated scenarios (tracs sim, seed 0, {root})"
        print(f"data 1: {note}, each map given its own digest")
        first = bench(label, distinct_maps(sources, tmp / "d1"), args)
        shared = Path(os.environ.get("TRACS_SHARED_AV2", REPO.parent / "shared" / "data" / "av2"))
        real_src = sorted((shared / "forecasting_scenarios").iterdir())[:1] if shared.is_dir() else []
        if not real_src:
            print(f"no real AV2 scenario under {shared}: projection from data 1")
            best = first
        else:
            print("data 2: the real AV2 scenario (its AV2 local map) replicated, each copy's map its own digest")
            best = bench("real AV2 map", distinct_maps(real_src, tmp / "d2", copies=total), args)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    inline, pooled = best[0], best[args.workers]
    print(f"projected {AV2_TEST_SCENARIOS:,} scenarios inline: {projection(inline):.1f} min "
          f"({inline['startup_s']:.1f} s one-off start-up); CPU time {AV2_TEST_SCENARIOS * inline['cpu_s'] / inline['n'] / 60:.1f} "
          "min on one core")
    print(f"projected AV2 test split ({AV2_TEST_SCENARIOS:,} scenarios, {args.workers} scoring processes, "
          f"AV2-sized maps, distinct maps, cold caches): {projection(pooled):.1f} min incl. "
          f"{pooled['startup_s']:.1f} s one-off start-up; x{projection(inline) / projection(pooled):.2f} vs inline "
          "(bar: < 10 min)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
