"""Benchmark: TraCS post-processing alone (no backbone), scenarios per second.

Times exactly what ``TraCSCallback`` runs per test batch: scene loading, StaR Map,
compiled rules (``configs/rules/all.resin``), trajectory scores (eq. 3), trust features
and gate (a 43+256-input trust head), fusion (eq. 4), Base and +TraCS metrics, and the
final aggregation. Forecasts are made up front (K constant-velocity candidates with
different speeds and turn rates, random logits and latents) and are not timed.

Data: generated scenarios (``tracs_plugins.sim``; written once under
``runs/bench_callback_data`` and reused), or ``--data-root`` (an AV2-layout root with a
``test/`` split). Without SUMO, the real AV2 scenario of ``../shared`` is replicated
under new ids, and the output says so.

Runs inline (one process) as the baseline, then with ``--workers`` scoring processes,
on the generated data and on the real AV2 scenario replicated (its AV2 local map; generated
maps are cropped around the focal agent's window like AV2's, ``window.map_around: focal``).
Each copy's map JSON gets a distinct ``bench_copy`` key, so the StaR Map's map-digest
cache never hits between copies (as with real AV2, where no two scenarios share a map
file); generated scenarios do share some map files, and that reuse is measured.
Prints the projected time for the AV2 test split (24,984 scenarios) as the last line.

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

from tracs_plugins.contracts import Forecast, GroundTruth  # noqa: E402
from tracs_plugins.lightning.postprocess import ScoringPool, ScoringSpec, TraCSPostProcessor  # noqa: E402
from tracs_plugins.lightning.results import ScenarioResults, aggregate_metrics  # noqa: E402
from tracs_plugins.scene import load_scene  # noqa: E402
from tracs_plugins.vocabulary import AGENT_CLASSES  # noqa: E402

AV2_TEST = 24_984
RULES = REPO / "configs" / "rules" / "all.resin"


def generated_root(n: int) -> tuple[Path, str]:
    """A root with a ``test/`` split of ``n`` generated scenarios (cached), and where it came from."""
    root = REPO / "runs" / "bench_callback_data" / f"n{n}-focal"  # maps cropped around the focal agent
    if (root / "test").is_dir() and len(list((root / "test").iterdir())) >= n:
        return root, f"generated scenarios (tracs sim, cached in {root})"
    try:
        from tracs_plugins.sim import SimConfig, generate_dataset
        from tracs_plugins.sim.errors import SimError

        generate_dataset(SimConfig(root=str(root), num_scenarios=n, seed=0, splits={"test": 1.0}), progress=True)
        return root, f"generated scenarios (tracs sim, seed 0, cached in {root})"
    except (ImportError, SimError) as exc:
        return replicated_root(n), f"the real AV2 scenario replicated {n}x (generator unavailable: {exc})"


def replicated_root(n: int) -> Path:
    """The shared real scenario copied ``n`` times under new scenario ids (tmp folder)."""
    import pandas as pd

    shared = Path(os.environ.get("TRACS_SHARED_AV2", REPO.parent / "shared" / "data" / "av2"))
    src = sorted((shared / "forecasting_scenarios").iterdir())[0]
    parquet = next(src.glob("scenario_*.parquet"))
    map_json = json.loads(next(src.glob("log_map_archive_*.json")).read_text())
    df = pd.read_parquet(parquet)
    root = Path(tempfile.mkdtemp(prefix="bench_callback_")) / "root"
    for i in range(n):
        sid = f"{src.name[:-6]}{i:06d}"
        d = root / "test" / sid
        d.mkdir(parents=True)
        df.assign(scenario_id=sid).to_parquet(d / f"scenario_{sid}.parquet")
        # a distinct extra key per copy: real AV2 scenarios never share a map file, so the
        # StaR Map's map-digest cache must not hit between the copies either
        (d / f"log_map_archive_{sid}.json").write_text(json.dumps({**map_json, "bench_copy": i}))
    return root


def make_forecasts(dirs: list[Path], batch_size: int, seed: int = 0) -> list[tuple[Forecast, GroundTruth]]:
    """K = 6 candidates per scenario: speed factors x turn rates around constant velocity (untimed)."""
    rng = np.random.default_rng(seed)
    factors = np.array([0.6, 0.9, 1.0, 1.0, 1.1, 1.4])
    turns = np.array([0.0, 0.0, -0.02, 0.02, 0.0, 0.0])  # rad per step
    rows = []
    for d in dirs:
        scene = load_scene(d)
        hist = scene.focal_history
        fut = scene.focal_future
        v = hist[-1] - hist[-2]
        speed, heading = np.linalg.norm(v), np.arctan2(v[1], v[0])
        t = np.arange(1, fut.shape[0] + 1)
        ang = heading + turns[:, None] * t[None, :]
        step = speed * factors[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
        traj = hist[-1] + np.cumsum(step, axis=1)
        cls = scene.focal_class
        rows.append((scene.scenario_id, str(scene.focal_track.track_id),
                     AGENT_CLASSES.index(cls) if cls in AGENT_CLASSES else -1, traj, np.nan_to_num(fut)))
    out = []
    for i in range(0, len(rows), batch_size):
        chunk = rows[i : i + batch_size]
        b = len(chunk)
        logits = torch.from_numpy(rng.normal(size=(b, 6)))
        forecast = Forecast(
            scenario_id=[r[0] for r in chunk],
            track_id=[r[1] for r in chunk],
            agent_class=torch.tensor([max(r[2], 0) for r in chunk]),
            trajectories=torch.from_numpy(np.stack([r[3] for r in chunk])).float(),
            probabilities=torch.softmax(logits, -1).float(),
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


def run(dirs_by_batch: list[list[Path]], forecasts: list, workers: int, max_pending: int) -> tuple[float, dict]:
    """Seconds for the whole pipeline over all batches (pool start-up excluded, as in a long test).

    Inline runs also record this process's CPU seconds in ``metrics["_cpu_s"]``: on a shared
    machine wall time counts the other jobs too, CPU time (nearly) does not."""
    spec = ScoringSpec((str(RULES),))
    post = TraCSPostProcessor(gate=trust_gate(), ks=(1, 6))
    with ScoringPool(spec, workers) as pool:
        if workers:  # warm the workers (imports, rule compilation): a one-off cost per run
            list(pool._executor.map(_noop, range(workers)))  # type: ignore[union-attr]
            pool.submit(forecasts[0][0], scenario_dirs=dirs_by_batch[0]).result()
        start, cpu_start = time.perf_counter(), time.process_time()
        pending, parts = [], []
        for dirs, (forecast, truth) in zip(dirs_by_batch, forecasts, strict=True):
            pending.append((pool.submit(forecast, scenario_dirs=dirs), forecast, truth))
            while len(pending) > max_pending or (pending and pending[0][0].done()):
                fut, f, t = pending.pop(0)
                parts.append(post.finish(f, t, fut.result()))
        for fut, f, t in pending:
            parts.append(post.finish(f, t, fut.result()))
        metrics = aggregate_metrics(ScenarioResults.concat(parts).deduplicated())
        elapsed = time.perf_counter() - start
        if workers == 0:
            metrics["_cpu_s"] = time.process_time() - cpu_start
        return elapsed, metrics


def _noop(_: int) -> None:
    return None


def bench(root: Path, label: str, args: argparse.Namespace) -> tuple[float, int, float]:
    """Inline and pooled runs on one data root: (best wall s/scenario, its workers, inline CPU s/scenario)."""
    dirs = sorted(p for p in (root / "test").iterdir() if p.is_dir())[: args.num_scenarios]
    n = len(dirs)
    print(f"[{label}] {n} scenarios from {root}")
    forecasts = make_forecasts(dirs, args.batch_size)
    dirs_by_batch = [dirs[i : i + args.batch_size] for i in range(0, n, args.batch_size)]
    t_inline, m_inline = run(dirs_by_batch, forecasts, workers=0, max_pending=1)
    cpu = m_inline.pop("_cpu_s")
    print(f"[{label}] inline (1 process): {t_inline:.2f} s wall, {n / t_inline:.1f} scenarios/s; "
          f"{1000 * cpu / n:.1f} ms CPU per scenario")
    best, best_workers = t_inline, 0
    if args.workers > 0:
        t_pool, m_pool = run(dirs_by_batch, forecasts, workers=args.workers, max_pending=2 * args.workers)
        same = all(np.isclose(m_inline[k], m_pool[k], equal_nan=True) for k in m_inline)  # pool: no _cpu_s
        print(f"[{label}] {args.workers} scoring processes: {t_pool:.2f} s, {n / t_pool:.1f} scenarios/s "
              f"(x{t_inline / t_pool:.2f} vs inline; metrics identical: {same})")
        if t_pool < best:
            best, best_workers = t_pool, args.workers
    print(f"[{label}] bMinADE1 overall: base {m_inline['base/bMinADE1/overall']:.4f}, "
          f"+TraCS {m_inline['tracs/bMinADE1/overall']:.4f} (gate rate {m_inline['gate_rate/overall']:.2f})")
    print(f"[{label}] projected {AV2_TEST:,} scenarios: {AV2_TEST * best / n / 60:.1f} min "
          f"(x{t_inline / best:.2f} vs the inline baseline)")
    return best / n, best_workers, cpu / n


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data-root", type=Path, default=None, help="AV2-layout root with a test/ split")
    parser.add_argument("--num-scenarios", type=int, default=64, help="scenarios per data set")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 2, help="scoring processes")
    parser.add_argument("--skip-real", action="store_true", help="only the generated (or --data-root) data")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(1)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {os.cpu_count()} CPU cores, load average {load:.1f} when starting "
          "(other jobs on the machine slow every figure down)")
    if args.data_root is not None:
        root, source = args.data_root, f"--data-root {args.data_root}"
    else:
        root, source = generated_root(args.num_scenarios)
    print(f"data 1: {source}")
    per_gen, _, cpu_gen = bench(root, "generated", args)
    if args.skip_real:
        print(f"projected time for {AV2_TEST:,} scenarios: {AV2_TEST * per_gen / 60:.1f} min measured wall "
              f"({AV2_TEST * cpu_gen / 60:.1f} min from CPU time on 1 core; bar 10 min)")
        return 0
    real = replicated_root(args.num_scenarios)
    print("data 2: the real AV2 scenario (its local AV2 map) replicated under new ids")
    per_real, workers, cpu_real = bench(real, "real AV2 map", args)
    shutil.rmtree(real.parent, ignore_errors=True)
    cores = max(1, min(args.workers, os.cpu_count() or 1))
    print(f"CPU-time view (what an idle machine would take): {AV2_TEST * cpu_real / 60:.1f} min on 1 core, "
          f"{AV2_TEST * cpu_real / 60 / cores:.1f} min on {cores} scoring processes (AV2-sized maps); "
          f"generated maps {AV2_TEST * cpu_gen / 60:.1f} min on 1 core")
    print(f"projected time for {AV2_TEST:,} AV2 test scenarios: {AV2_TEST * per_real / 60:.1f} min measured wall "
          f"with AV2-sized maps ({1 / per_real:.1f} scenarios/s, {workers} scoring processes, this load; bar 10 min; "
          f"{AV2_TEST * cpu_real / 60 / cores:.1f} min from CPU time on {cores} processes); "
          f"{AV2_TEST * per_gen / 60:.1f} min at the generated scenarios' rate")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
