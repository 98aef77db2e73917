"""Gate policies and the theta sweep."""

from __future__ import annotations

import torch

from tracs_plugins.trust.config import DEFAULT_THRESHOLDS
from tracs_plugins.trust.sweep import (
    apply_policy,
    bminade1,
    class_balanced,
    fused_probabilities,
    threshold_sweep,
)


def test_thresholds_are_the_papers():
    assert DEFAULT_THRESHOLDS == tuple(round(0.05 * i, 2) for i in range(20))
    assert DEFAULT_THRESHOLDS[0] == 0.0 and DEFAULT_THRESHOLDS[-1] == 0.95


def test_policies():
    w_hat = torch.tensor([0.1, 0.5, 0.9], dtype=torch.float64)
    assert apply_policy(w_hat, 0.5, "binary").tolist() == [0.0, 1.0, 1.0]
    assert apply_policy(w_hat, 0.5, "continuous").tolist() == [0.0, 0.5, 0.9]
    assert apply_policy(w_hat, 0.0, "binary").tolist() == [1.0, 1.0, 1.0]  # theta = 0: ungated fusion


def test_class_balanced_weighs_classes_equally():
    values = torch.tensor([1.0, 1.0, 1.0, 4.0])
    cls = torch.tensor([0, 0, 0, 1])
    assert class_balanced(values, cls) == 2.5


def test_sweep_picks_the_minimum_and_reports_deltas(make_split):
    d = make_split(200, seed=3)
    p_bb, p_tr, traj, gt, cls = d["probabilities"], d["symbolic"], d["trajectories"], d["gt_positions"], d["agent_class"]
    informative = ((cls == 1) | (cls == 4)).float()
    w_hat = 0.2 + 0.7 * informative  # an oracle-like gate: trusts exactly the informative classes
    sweep = threshold_sweep(p_bb, p_tr, traj, gt, cls, w_hat)
    rows = sweep.table("binary")
    assert [r["theta"] for r in rows] == list(DEFAULT_THRESHOLDS)
    best = min(r["overall"] for r in rows)
    assert sweep.best("binary", "overall")["overall"] == best
    assert sweep.theta == min(r["theta"] for r in rows if r["overall"] == best)
    # the oracle gate (theta in (0.2, 0.9]) beats always-fusing and never-fusing
    ungated = bminade1(traj, fused_probabilities(p_bb, p_tr, 1.0), gt).mean()
    assert best < float(ungated) and best < sweep.base_overall
    assert 0.2 < sweep.theta <= 0.9
    r0 = rows[0]
    assert abs(r0["overall"] - float(ungated)) < 1e-9 and r0["gated_fraction"] == 1.0
    assert abs(r0["delta_overall"] - (r0["overall"] - sweep.base_overall)) < 1e-12
