"""Benchmark: AV2 metrics, eq. 3 scores and eq. 4 fusion at full AV2-test size.

Baseline (same run): av2's per-mode functions called per scenario in a Python loop,
with the same top-k / best-mode selection, on a subset, extrapolated per scenario.
The last line is the speed-up of ``forecast_metrics`` (k = 1 and 6) over that loop.

    .venv/bin/python tools/bench_scoring.py [--scenarios 24984] [--baseline 2000] [--threads 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from av2.datasets.motion_forecasting.eval import metrics as av2m

from tracs_plugins.metrics import ForecastMetrics, forecast_metrics
from tracs_plugins.scoring import fuse, trajectory_scores


def best_of(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def av2_loop(traj: np.ndarray, prob: np.ndarray, gt: np.ndarray, ks: tuple[int, ...]) -> None:
    for b in range(traj.shape[0]):
        for k in ks:
            order = np.argsort(-prob[b], kind="stable")[:k]
            cand, p = traj[b][order], prob[b][order]
            best = int(np.argmin(av2m.compute_fde(cand, gt[b])))
            av2m.compute_ade(cand, gt[b])[best]
            av2m.compute_is_missed_prediction(cand, gt[b])[best]
            av2m.compute_brier_ade(cand, gt[b], p)[best]
            av2m.compute_brier_fde(cand, gt[b], p)[best]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenarios", type=int, default=24_984, help="AV2 test split size")
    parser.add_argument("--baseline", type=int, default=2_000, help="scenarios for the av2 loop")
    parser.add_argument("--modes", type=int, default=6)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument(
        "--threads", type=int, default=1, help="torch intra-op threads (1: fair vs the numpy loop)"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    b, k, t = args.scenarios, args.modes, args.steps
    traj = torch.randn(b, k, t, 2, generator=g).cumsum(2)
    prob = torch.softmax(torch.randn(b, k, generator=g), -1)
    gt = torch.randn(b, t, 2, generator=g).cumsum(1)
    cls = torch.randint(0, 5, (b,), generator=g)
    point = torch.rand(b, k, t, generator=g, dtype=torch.float64)

    t_metrics = best_of(lambda: [forecast_metrics(traj, prob, gt, kk) for kk in (1, 6)])
    metric = ForecastMetrics()

    def run_class() -> None:
        metric.reset()
        for idx in torch.arange(b).split(256):
            metric.update(traj[idx], prob[idx], gt[idx], cls[idx])
        metric.compute()

    t_class = best_of(run_class, repeat=1)
    t_scores = best_of(lambda: trajectory_scores(point))
    sym = trajectory_scores(point)
    t_fuse = best_of(lambda: fuse(prob.double(), sym, torch.ones(b, dtype=torch.float64)))

    n = min(args.baseline, b)
    tn, pn, gn = traj[:n].double().numpy(), prob[:n].double().numpy(), gt[:n].double().numpy()
    t_loop = best_of(lambda: av2_loop(tn, pn, gn, (1, 6)), repeat=1) * b / n

    print(f"scenarios={b} K={k} T={t} threads={torch.get_num_threads()}")
    print(
        f"forecast_metrics k=1,6 (functional): {t_metrics * 1e3:9.1f} ms  ({t_metrics / b * 1e6:.2f} us/scenario)"
    )
    print(f"ForecastMetrics update+compute, batches of 256: {t_class * 1e3:9.1f} ms")
    print(f"trajectory_scores (eq. 3) [B,K,T]: {t_scores * 1e3:9.1f} ms")
    print(f"fuse (eq. 4) [B,K]: {t_fuse * 1e3:9.1f} ms")
    print(f"av2 per-scenario loop (baseline, from {n} scenarios): {t_loop * 1e3:9.1f} ms")
    print(f"metrics speed-up vs av2 per-scenario loop: {t_loop / t_metrics:.1f}x")


if __name__ == "__main__":
    main()
