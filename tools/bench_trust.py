"""Benchmark: trust features + w* targets for a full AV2 val split, vectorised vs per-scenario NumPy.

Both sides compute, for every scenario, the 43 hand-crafted trust features (Table 3) and
the supervision target w* (the fusion weight of a 1,000-point grid minimising expected ADE):

- vectorised: the library, :func:`tracs_plugins.trust.features.trust_features` and
  :func:`tracs_plugins.trust.targets.optimal_weights`, on all scenarios at once (torch);
- baseline: what a user would write instead, a Python loop over scenarios with NumPy array
  operations within a scenario (:func:`per_scenario`): the features with NumPy calls, and
  w* by evaluating all 1,000 grid weights at once as a ``[1000, K]`` array.

Protocol, both sides alike: the same scenarios (``--scenarios``, default the 24,988 of the
AV2 val split; ``--baseline N`` restricts BOTH sides to the first N), the same inputs (the
baseline gets zero-copy NumPy views of the same float32 tensors; like the library it computes
the features at the inputs' precision and w* in float64), one untimed warm-up on a small
slice, then ``--repeats`` timed runs each (best taken, interleaved so background load hits
both alike); nothing but the computation inside the timed windows. Results are compared
after timing: features with ``allclose``, w* to the grid point. Threads: torch uses
``--threads`` intra-op threads (default 1); NumPy's BLAS/OpenMP pools are pinned to 1
thread before NumPy is imported (the baseline's only BLAS call is a [1000, 6] x [6] product,
far below any threading threshold). The last line is the speed-up.

    .venv/bin/python tools/bench_trust.py [--scenarios 24988] [--baseline N] [--repeats 3] [--threads 1]
"""

from __future__ import annotations

import os

# thread pools are sized when numpy/torch load: pin them first (same settings for both sides)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from tracs_plugins.trust.features import PROB_FLOOR, trust_features  # noqa: E402
from tracs_plugins.trust.targets import TIE_TOLERANCE, optimal_weights  # noqa: E402

FUSE_FLOOR = 1e-30  # the pool's floor on TraCS scores (tracs_plugins.scoring.fuse_logits)
NUM_CLASSES = 5


def per_scenario(p_bb: np.ndarray, p_tr: np.ndarray, traj: np.ndarray, gt: np.ndarray, cls: int,
                 origin: np.ndarray, grid: np.ndarray) -> tuple[np.ndarray, float]:
    """Features [4K + 19] and w* of one scenario with NumPy ([K] scores, [K, T, 2] candidates)."""
    k = p_bb.shape[0]

    def entropy(p):
        return -np.sum(np.where(p > 0, p * np.log2(np.maximum(p, PROB_FLOOR)), 0.0))

    def kl(p, q):
        return np.sum(np.where(p > 0, p * (np.log2(np.maximum(p, PROB_FLOOR)) - np.log2(np.maximum(q, PROB_FLOOR))), 0.0))

    def ranks(x):  # average ranks, ties share
        return (x[:, None] > x[None, :]).sum(1) + ((x[:, None] == x[None, :]).sum(1) + 1) / 2

    rb, rt = ranks(p_bb), ranks(p_tr)
    rb, rt = rb - rb.mean(), rt - rt.mean()
    denom = np.sqrt((rb * rb).sum() * (rt * rt).sum())
    rho = (rb * rt).sum() / denom if denom > 0 else 0.0
    sb, st = np.sort(p_bb)[::-1], np.sort(p_tr)[::-1]
    ib, it = np.argmax(p_bb), np.argmax(p_tr)
    h_bb, h_tr = entropy(p_bb), entropy(p_tr)
    disp = np.linalg.norm(traj[:, -1] - origin, axis=-1)
    scalars = [h_tr, rho, kl(p_bb, p_tr), kl(p_tr, p_bb), h_tr - h_bb, sb[0] - sb[1], st[0] - st[1],
               p_tr[ib], p_bb[it], 1 + np.sum(p_tr > p_tr[ib]), 1 + np.sum(p_bb > p_bb[it]), disp.mean(), disp.std()]
    feats = np.concatenate([p_bb, sb, [h_bb], p_tr, st, scalars, np.eye(NUM_CLASSES)[cls]])

    # w*: expected ADE of all grid weights at once, [G, K], in float64 (as the library)
    ade = np.linalg.norm(traj.astype(np.float64) - gt.astype(np.float64), axis=-1).mean(-1)
    a = np.log(p_bb.astype(np.float64))
    c = np.log(np.maximum(p_tr.astype(np.float64), FUSE_FLOOR)) + np.log(k)
    logits = a + grid[:, None] * c
    weight = np.exp(logits - logits.max(1, keepdims=True))
    cost = weight @ ade / weight.sum(1)
    best = cost.min()
    w = grid[np.argmax(cost <= best + TIE_TOLERANCE * max(abs(best), 1.0))]  # ties: smallest w
    return feats, float(w)


def baseline(p_bb, p_tr, traj, gt, cls, origin, grid, rows: range) -> tuple[np.ndarray, np.ndarray]:
    feats = np.empty((len(rows), 4 * p_bb.shape[1] + 19), dtype=p_bb.dtype)
    w_star = np.empty(len(rows))
    for j, i in enumerate(rows):
        feats[j], w_star[j] = per_scenario(p_bb[i], p_tr[i], traj[i], gt[i], int(cls[i]), origin[i], grid)
    return feats, w_star


def vectorised(p_bb, p_tr, traj, gt, cls, origin) -> tuple[torch.Tensor, torch.Tensor]:
    return trust_features(p_bb, p_tr, traj, cls, origin), optimal_weights(p_bb, p_tr, traj, gt)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", type=int, default=24_988, help="AV2 val split size")
    ap.add_argument("--baseline", type=int, default=None,
                    help="time BOTH sides on the first N scenarios only (default: all)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per side (best taken), same for both")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (1: as the NumPy side)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    import tracs_plugins.scoring  # noqa: F401  (import time is not part of the measurement)

    g = torch.Generator().manual_seed(0)
    b, k, t = args.scenarios, 6, 60
    traj = torch.cumsum(torch.randn(b, k, t, 2, generator=g), 2) + 1000.0
    gt = traj[:, 0] + torch.randn(b, t, 2, generator=g)
    p_bb = torch.softmax(torch.randn(b, k, generator=g) * 2, -1)
    p_tr = torch.softmax(torch.randn(b, k, generator=g) * 2, -1)
    cls = torch.randint(0, NUM_CLASSES, (b,), generator=g)
    origin = traj[:, 0, 0] - 0.5
    n = min(args.baseline or b, b)
    torch_in = [x[:n] for x in (p_bb, p_tr, traj, gt, cls, origin)]
    numpy_in = [x.numpy() for x in torch_in]  # zero-copy views of the same data
    grid = np.linspace(0.0, 1.0, 1000)
    load = os.getloadavg()

    warm = min(256, n)  # untimed warm-up on a small slice, both sides
    vectorised(*[x[:warm] for x in torch_in])
    baseline(*numpy_in, grid, range(warm))
    vec = loop = float("inf")
    for _ in range(args.repeats):
        start = time.perf_counter()
        feats, w_star = vectorised(*torch_in)
        vec = min(vec, time.perf_counter() - start)
        start = time.perf_counter()
        feats_np, w_np = baseline(*numpy_in, grid, range(n))
        loop = min(loop, time.perf_counter() - start)

    # comparison, outside the timed windows
    load_end = os.getloadavg()
    f_diff = np.abs(feats.double().numpy() - feats_np.astype(np.float64))
    feats_ok = np.allclose(feats.numpy(), feats_np, rtol=1e-5, atol=1e-5)
    w_diff = np.abs(w_star.double().numpy() - w_np)
    step = float(grid[1] - grid[0])
    same = int((w_diff < step / 2).sum())
    subset = "" if n == b else f" (--baseline: both sides on the first {n:,} of {b:,})"
    print(f"scenarios: {n:,}{subset}, K={k}, T={t}, grid=1000; torch threads: {args.threads}, numpy BLAS/OpenMP "
          f"threads: {os.environ['OPENBLAS_NUM_THREADS']}/{os.environ['OMP_NUM_THREADS']}")
    print(f"load average: {load[0]:.2f} at start, {load_end[0]:.2f} at end (1 min) on "
          f"{len(os.sched_getaffinity(0))} cores")
    print(f"protocol: both warm (untimed warm-up on {warm} scenarios), best of {args.repeats} interleaved runs, "
          f"same scenarios, no checks inside the timed windows")
    print(f"vectorised features + w* (torch): {vec:.3f} s ({1e6 * vec / n:.1f} us/scenario)")
    print(f"per-scenario NumPy features + w* ([1000, K] grid per scenario): {loop:.3f} s "
          f"({1e6 * loop / n:.1f} us/scenario)")
    print(f"agreement: features allclose(rtol=1e-5, atol=1e-5) {'yes' if feats_ok else 'NO'} "
          f"(max |diff| {f_diff.max():.1e}); w* on the same grid point in {same:,}/{n:,} scenarios "
          f"(max |diff| {w_diff.max():.1e}, grid step {step:.1e}) -> {'agree' if feats_ok and same == n else 'DISAGREE'}")
    print(f"speed-up vs per-scenario NumPy: {loop / vec:.1f}x")


if __name__ == "__main__":
    main()
