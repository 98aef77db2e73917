"""w* against a scenario-by-scenario, weight-by-weight reference."""

from __future__ import annotations

import math

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from tracs_plugins.trust.targets import TIE_TOLERANCE, candidate_ade, optimal_weights, weight_grid


def reference_w_star(p_bb, p_tr, ade, grid):
    k = len(p_bb)
    costs = []
    for w in grid:
        logits = [math.log(a) + w * (math.log(b) - math.log(1 / k)) for a, b in zip(p_bb, p_tr, strict=True)]
        m = max(logits)
        z = [math.exp(x - m) for x in logits]
        costs.append(sum(zi / sum(z) * e for zi, e in zip(z, ade, strict=True)))
    best = min(costs)
    # the first weight within the tie tolerance of the minimum
    return next(w for w, c in zip(grid, costs, strict=True) if c <= best + TIE_TOLERANCE * max(1.0, abs(best)))


def test_grid_is_uniform_with_both_ends():
    g = weight_grid(1000)
    assert g.shape == (1000,) and g[0] == 0 and g[-1] == 1
    assert torch.allclose(g.diff(), torch.full((999,), 1 / 999, dtype=g.dtype))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), b=st.integers(1, 5), sharp=st.floats(0.1, 8.0))
def test_matches_reference(seed, b, sharp):
    g = torch.Generator().manual_seed(seed)
    traj = torch.randn(b, 6, 7, 2, generator=g, dtype=torch.float64) * 5
    gt = torch.randn(b, 7, 2, generator=g, dtype=torch.float64) * 5
    p_bb = torch.softmax(torch.randn(b, 6, generator=g, dtype=torch.float64) * sharp, -1)
    p_tr = torch.softmax(torch.randn(b, 6, generator=g, dtype=torch.float64) * sharp, -1)
    got = optimal_weights(p_bb, p_tr, traj, gt, grid_size=101, chunk_size=2)
    ade = candidate_ade(traj, gt)
    grid = weight_grid(101).tolist()
    want = [reference_w_star(p_bb[i].tolist(), p_tr[i].tolist(), ade[i].tolist(), grid) for i in range(b)]
    np.testing.assert_allclose(got.numpy(), want, atol=1e-6)


def test_extremes():
    traj = torch.zeros(2, 6, 3, 2)
    traj[:, :, :, 0] = torch.arange(6.0)[:, None]  # candidate j is j metres off
    gt = torch.zeros(2, 3, 2)
    p_bb = torch.full((2, 6), 1 / 6)
    good = torch.softmax(-torch.arange(6.0), -1)  # TraCS prefers the right candidate
    bad = torch.softmax(torch.arange(6.0), -1)  # TraCS prefers the worst one
    w = optimal_weights(p_bb, torch.stack([good, bad]), traj, gt)
    assert w.tolist() == [1.0, 0.0]
    uniform = torch.full((2, 6), 1 / 6)
    assert optimal_weights(p_bb, uniform, traj, gt).tolist() == [0.0, 0.0]  # ties -> no fusion


def test_valid_mask_averages_valid_steps_only():
    traj = torch.zeros(1, 6, 4, 2)
    gt = torch.zeros(1, 4, 2)
    gt[0, 3] = 100.0
    valid = torch.tensor([[True, True, True, False]])
    assert torch.all(candidate_ade(traj, gt, valid) == 0)
