"""ForecastMetrics: per-class sums, class-balanced means, batching, masking, DDP reduction."""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp
from _scoring_ddp_worker import ddp_worker, random_batch
from hypothesis import given, settings
from hypothesis import strategies as st

from tracs_plugins.contracts import GroundTruth
from tracs_plugins.metrics import METRIC_NAMES, ForecastMetrics, class_summary, forecast_metrics, metric_key
from tracs_plugins.vocabulary import AGENT_CLASSES


def brute_force(traj, prob, gt, cls, ks=(1, 6)) -> dict[str, float]:
    """Loops over groups and scenarios, no shared code with the aggregation."""
    out: dict[str, float] = {}
    for k in ks:
        per = forecast_metrics(traj, prob, gt, k)
        for name in METRIC_NAMES:
            v = per[name].tolist()
            out[metric_key(name, k, "overall")] = sum(v) / len(v)
            means = []
            for j, c in enumerate(AGENT_CLASSES):
                mine = [x for x, cc in zip(v, cls.tolist(), strict=True) if cc == j]
                out[metric_key(name, k, c)] = sum(mine) / len(mine) if mine else math.nan
                if mine:
                    means.append(sum(mine) / len(mine))
            out[metric_key(name, k, "balanced")] = sum(means) / len(means) if means else math.nan
    return out


def assert_same(got: dict[str, torch.Tensor], want: dict[str, float]) -> None:
    assert set(got) == set(want)
    for key, value in want.items():
        np.testing.assert_allclose(float(got[key]), value, rtol=1e-10, atol=1e-12, err_msg=key)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 40), st.integers(0, 10_000), st.integers(1, 4))
def test_class_balanced_is_mean_over_present_classes(b: int, seed: int, chunks: int) -> None:
    traj, prob, gt, cls = random_batch(b, seed)
    metric = ForecastMetrics()
    for idx in torch.arange(b).tensor_split(chunks):
        metric.update(traj[idx], prob[idx], gt[idx], cls[idx])
    got = metric.compute()
    assert list(got) == metric.keys
    assert_same(got, brute_force(traj, prob, gt, cls))
    assert metric.num_scenarios == b


def test_absent_class_is_nan_and_left_out_of_balanced() -> None:
    traj, prob, gt, _ = random_batch(6, 1)
    cls = torch.tensor([0, 0, 0, 4, 4, 4])  # vehicle and pedestrian only
    metric = ForecastMetrics(ks=(6,))
    metric.update(traj, prob, gt, cls)
    out = metric.compute()
    assert math.isnan(float(out["bMinADE6/bus"]))
    expected = (float(out["bMinADE6/vehicle"]) + float(out["bMinADE6/pedestrian"])) / 2
    assert float(out["bMinADE6/balanced"]) == pytest.approx(expected)


def test_names_and_groundtruth_and_mask() -> None:
    traj, prob, gt, cls = random_batch(8, 2)
    names = [AGENT_CLASSES[i] if i >= 0 else "vehicle" for i in cls.tolist()]
    mask = torch.tensor([True, False] * 4)
    a = ForecastMetrics()
    a.update(traj, prob, GroundTruth(gt, torch.ones(8, 12, dtype=torch.bool)), names, mask=mask)
    b = ForecastMetrics()
    b.update(traj[mask], prob[mask], gt[mask], [n for n, m in zip(names, mask.tolist(), strict=True) if m])
    for key, value in a.compute().items():
        torch.testing.assert_close(value, b.compute()[key], equal_nan=True)
    assert a.num_scenarios == 4


def test_subset_of_classes_and_unknown_class() -> None:
    traj, prob, gt, _ = random_batch(4, 3)
    metric = ForecastMetrics(ks=(1,), classes=("bus", "pedestrian"))
    metric.update(traj, prob, gt, torch.tensor([1, 4, 0, -1]))
    out = metric.compute()
    per = forecast_metrics(traj, prob, gt, 1)["minADE"]
    assert float(out["minADE1/overall"]) == pytest.approx(float(per.mean()))
    assert float(out["minADE1/balanced"]) == pytest.approx(float(per[:2].mean()))
    assert "minADE1/vehicle" not in out


def test_functional_summary_equals_class() -> None:
    traj, prob, gt, cls = random_batch(30, 4)
    per = forecast_metrics(traj, prob, gt, 6)
    summary = class_summary({metric_key(n, 6, "").rstrip("/"): v for n, v in per.items()}, cls)
    metric = ForecastMetrics(ks=(6,))
    metric.update(traj, prob, gt, cls)
    for key, value in metric.compute().items():
        torch.testing.assert_close(value, summary[key], equal_nan=True)


def test_reset_and_merge_state() -> None:
    traj, prob, gt, cls = random_batch(20, 5)
    whole = ForecastMetrics()
    whole.update(traj, prob, gt, cls)
    left, right = ForecastMetrics(), ForecastMetrics()
    left.update(traj[:7], prob[:7], gt[:7], cls[:7])
    right.update(traj[7:], prob[7:], gt[7:], cls[7:])
    left.merge_state(right)
    for key, value in whole.compute().items():
        torch.testing.assert_close(left.compute()[key], value, equal_nan=True)
    whole.reset()
    assert whole.num_scenarios == 0 and whole.sums.abs().sum() == 0


def test_ddp_sum_reduction_equals_single_process() -> None:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    with socket.socket() as sock:  # a free port: other test sessions may run DDP too
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    mp.start_processes(ddp_worker, args=(2, port, queue), nprocs=2, start_method="spawn", join=True)
    got = queue.get(timeout=60)
    traj, prob, gt, cls = random_batch(23, 6)
    want = brute_force(traj, prob, gt, cls)
    for key, value in want.items():
        np.testing.assert_allclose(got[key], value, rtol=1e-10, err_msg=key)


def test_reweighting_cannot_move_k6_geometric_metrics() -> None:
    """Fusion only changes probabilities: with k = K the best mode is picked by FDE alone."""
    from tracs_plugins.scoring import fuse

    traj, prob, gt, _ = random_batch(64, 7)
    other = torch.softmax(
        torch.randn(64, 6, generator=torch.Generator().manual_seed(8), dtype=torch.float64), -1
    )
    fused = fuse(prob, other, 1.0)
    base, tracs = forecast_metrics(traj, prob, gt, 6), forecast_metrics(traj, fused, gt, 6)
    for name in ("minADE", "minFDE", "MR"):
        torch.testing.assert_close(base[name], tracs[name], rtol=0, atol=0)
    assert not torch.equal(base["brier_minADE"], tracs["brier_minADE"])
    base1, tracs1 = forecast_metrics(traj, prob, gt, 1), forecast_metrics(traj, fused, gt, 1)
    assert not torch.equal(base1["minADE"], tracs1["minADE"])
