"""Benchmark: trust features + w* targets for a full AV2 val split, vectorised vs per scenario.

The baseline is the obvious per-scenario implementation (a Python loop over scenarios,
numpy per scenario: features, then a loop over the 1000 grid weights), timed on a
subset and scaled to the full split. Prints the speed-up as the last line.

    .venv/bin/python tools/bench_trust.py [--scenarios 24988] [--baseline 300] [--threads 1]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from tracs_plugins.trust.features import trust_features
from tracs_plugins.trust.targets import optimal_weights


def per_scenario(p_bb: np.ndarray, p_tr: np.ndarray, traj: np.ndarray, gt: np.ndarray, cls: int,
                 origin: np.ndarray, grid: np.ndarray) -> tuple[list[float], float]:
    """Features and w* of one scenario, loop style."""
    def h(p):
        return -sum(x * math.log2(x) for x in p if x > 0)

    def kl(p, q):
        return sum(a * math.log2(a / b) for a, b in zip(p, q, strict=True) if a > 0)

    def ranks(x):
        return np.array([sum(1 for y in x if y < v) + (sum(1 for y in x if y == v) + 1) / 2 for v in x])

    sb, st = sorted(p_bb, reverse=True), sorted(p_tr, reverse=True)
    ib, it = int(np.argmax(p_bb)), int(np.argmax(p_tr))
    rb, rt = ranks(p_bb), ranks(p_tr)
    rho = float(np.corrcoef(rb, rt)[0, 1]) if rb.std() > 0 and rt.std() > 0 else 0.0
    disp = [float(np.hypot(*(traj[k, -1] - origin))) for k in range(len(p_bb))]
    feats = [*p_bb, *sb, h(p_bb), *p_tr, *st, h(p_tr), rho, kl(p_bb, p_tr), kl(p_tr, p_bb), h(p_tr) - h(p_bb),
             sb[0] - sb[1], st[0] - st[1], p_tr[ib], p_bb[it], 1 + sum(p_tr > p_tr[ib]), 1 + sum(p_bb > p_bb[it]),
             float(np.mean(disp)), float(np.std(disp)), *[float(c == cls) for c in range(5)]]
    ade = np.linalg.norm(traj - gt[None], axis=-1).mean(-1)
    k = len(p_bb)
    best, best_w = math.inf, 0.0
    for w in grid:
        logits = np.log(p_bb) + w * (np.log(p_tr) - math.log(1 / k))
        p = np.exp(logits - logits.max())
        cost = float((p / p.sum() * ade).sum())
        if cost < best:
            best, best_w = cost, float(w)
    return feats, best_w


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", type=int, default=24_988, help="AV2 val split size")
    ap.add_argument("--baseline", type=int, default=300, help="scenarios timed for the loop baseline")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch intra-op threads (1: same as the single-threaded baseline)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    import tracs_plugins.scoring  # noqa: F401  (import time is not part of the measurement)
    g = torch.Generator().manual_seed(0)
    b, k, t = args.scenarios, 6, 60
    traj = torch.cumsum(torch.randn(b, k, t, 2, generator=g), 2) + 1000.0
    gt = traj[:, 0] + torch.randn(b, t, 2, generator=g)
    p_bb = torch.softmax(torch.randn(b, k, generator=g) * 2, -1)
    p_tr = torch.softmax(torch.randn(b, k, generator=g) * 2, -1)
    cls = torch.randint(0, 5, (b,), generator=g)
    origin = traj[:, 0, 0] - 0.5

    start = time.perf_counter()
    feats = trust_features(p_bb, p_tr, traj, cls, origin)
    w_star = optimal_weights(p_bb, p_tr, traj, gt)
    vec = time.perf_counter() - start

    n = min(args.baseline, b)
    grid = np.linspace(0.0, 1.0, 1000)
    start = time.perf_counter()
    for i in range(n):
        f_i, w_i = per_scenario(p_bb[i].double().numpy(), p_tr[i].double().numpy(), traj[i].double().numpy(),
                                gt[i].double().numpy(), int(cls[i]), origin[i].double().numpy(), grid)
        assert np.allclose(f_i, feats[i].double().numpy(), atol=1e-4), i
        assert abs(w_i - float(w_star[i])) < 2e-3, (i, w_i, float(w_star[i]))
    loop = (time.perf_counter() - start) / n * b
    print(f"scenarios: {b}, K={k}, T={t}, grid=1000, torch threads: {args.threads}")
    print(f"vectorised features + w*: {vec:.2f} s ({1e6 * vec / b:.1f} us/scenario)")
    print(f"per-scenario loop (timed on {n}, scaled): {loop:.1f} s")
    print(f"speed-up (loop / vectorised): {loop / vec:.1f}x")


if __name__ == "__main__":
    main()
