"""Metrics equal a brute-force reference built on av2's own per-mode functions."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from av2.datasets.motion_forecasting.eval import metrics as av2m
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tracs_plugins.metrics import METRIC_NAMES, best_mode, forecast_metrics


def av2_reference(traj: np.ndarray, prob: np.ndarray, gt: np.ndarray, k: int) -> dict[str, np.ndarray]:
    """Top-k by probability (stable), best by FDE (first minimum), values from av2."""
    out: dict[str, list[float]] = {n: [] for n in METRIC_NAMES}
    out["best"] = []
    for b in range(traj.shape[0]):
        order = np.argsort(-prob[b], kind="stable")[:k]
        cand, p = traj[b][order], prob[b][order]
        best = int(np.argmin(av2m.compute_fde(cand, gt[b])))
        out["minADE"].append(av2m.compute_ade(cand, gt[b])[best])
        out["minFDE"].append(av2m.compute_fde(cand, gt[b])[best])
        out["MR"].append(float(av2m.compute_is_missed_prediction(cand, gt[b])[best]))
        out["brier_minADE"].append(av2m.compute_brier_ade(cand, gt[b], p)[best])
        out["brier_minFDE"].append(av2m.compute_brier_fde(cand, gt[b], p)[best])
        out["best"].append(order[best])
    return {n: np.asarray(v) for n, v in out.items()}


@st.composite
def forecasts(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Random batches on a half-metre grid (exact FDE ties) with tied and zero probabilities."""
    b = draw(st.integers(1, 4))
    num_modes = draw(st.integers(1, 7))
    t = draw(st.integers(1, 8))
    grid = arrays(np.int64, (b, num_modes, t, 2), elements=st.integers(-6, 6))
    traj = draw(grid).astype(np.float64) * 0.5
    if num_modes > 1 and draw(st.booleans()):  # duplicate a mode: identical FDE and ADE
        traj[:, -1] = traj[:, 0]
    gt = draw(arrays(np.int64, (b, t, 2), elements=st.integers(-6, 6))).astype(np.float64) * 0.5
    weights = draw(arrays(np.int64, (b, num_modes), elements=st.integers(0, 3))).astype(np.float64)
    weights[weights.sum(axis=1) == 0, 0] = 1.0
    prob = weights / weights.sum(axis=1, keepdims=True)
    k = draw(st.sampled_from(sorted({1, num_modes, draw(st.integers(1, num_modes))})))
    return traj, prob, gt, k


@settings(max_examples=300, deadline=None)
@given(forecasts())
def test_matches_av2_reference(case: tuple[np.ndarray, np.ndarray, np.ndarray, int]) -> None:
    traj, prob, gt, k = case
    ours = forecast_metrics(traj, prob, gt, k)
    ref = av2_reference(traj, prob, gt, k)
    for name in METRIC_NAMES:
        np.testing.assert_allclose(ours[name].numpy(), ref[name], rtol=1e-12, atol=1e-12, err_msg=name)
    np.testing.assert_array_equal(best_mode(traj, prob, gt, k).numpy(), ref["best"])


def test_k1_is_most_probable_mode_even_if_far() -> None:
    traj = torch.zeros(1, 3, 5, 2)
    traj[0, 1] += 10.0  # most probable but far away
    prob = torch.tensor([[0.3, 0.5, 0.2]])
    gt = torch.zeros(1, 5, 2)
    out1 = forecast_metrics(traj, prob, gt, k=1)
    out3 = forecast_metrics(traj, prob, gt, k=3)
    assert out1["minFDE"].item() == pytest.approx(10 * 2**0.5)
    assert out1["MR"].item() == 1.0
    assert out1["brier_minFDE"].item() == pytest.approx(10 * 2**0.5 + 0.25)
    assert out3["minFDE"].item() == 0.0
    assert out3["brier_minADE"].item() == pytest.approx(0.49)


def test_min_ade_is_the_endpoint_best_mode_not_an_independent_min() -> None:
    # mode 0: small ADE but large FDE; mode 1: large ADE, exact endpoint
    traj = torch.zeros(1, 2, 4, 2)
    traj[0, 0, -1] = torch.tensor([3.0, 0.0])
    traj[0, 1, :-1] = torch.tensor([5.0, 0.0])
    out = forecast_metrics(traj, torch.tensor([[0.5, 0.5]]), torch.zeros(1, 4, 2), k=2)
    assert out["minFDE"].item() == 0.0
    assert out["minADE"].item() == pytest.approx(15.0 / 4)  # mode 1's ADE, although mode 0's is 0.75


def test_ties_go_to_the_more_probable_then_lower_index() -> None:
    traj = torch.zeros(1, 4, 3, 2)  # all modes identical: FDE ties everywhere
    prob = torch.tensor([[0.2, 0.3, 0.3, 0.2]])
    assert best_mode(traj, prob, torch.zeros(1, 3, 2), k=4).item() == 1
    out = forecast_metrics(traj, prob, torch.zeros(1, 3, 2), k=4)
    assert out["brier_minFDE"].item() == pytest.approx(0.49)


def test_exact_miss_threshold_is_not_a_miss() -> None:
    traj = torch.zeros(1, 1, 2, 2)
    traj[0, 0, -1, 0] = 2.0
    assert forecast_metrics(traj, torch.ones(1, 1), torch.zeros(1, 2, 2), k=1)["MR"].item() == 0.0
    traj[0, 0, -1, 0] = 2.001
    assert forecast_metrics(traj, torch.ones(1, 1), torch.zeros(1, 2, 2), k=1)["MR"].item() == 1.0


def test_gt_valid_uses_valid_steps_and_last_valid_endpoint() -> None:
    traj = torch.zeros(1, 1, 4, 2)
    gt = torch.tensor([[[1.0, 0.0], [2.0, 0.0], [float("nan"), 0.0], [float("nan"), 0.0]]])
    valid = torch.tensor([[True, True, False, False]])
    out = forecast_metrics(traj, torch.ones(1, 1), gt, k=1, gt_valid=valid)
    assert out["minADE"].item() == pytest.approx(1.5)
    assert out["minFDE"].item() == pytest.approx(2.0)
    full = forecast_metrics(
        traj, torch.ones(1, 1), torch.nan_to_num(gt), k=1, gt_valid=torch.ones(1, 4, dtype=torch.bool)
    )
    ref = forecast_metrics(traj, torch.ones(1, 1), torch.nan_to_num(gt), k=1)
    assert torch.equal(full["minADE"], ref["minADE"])


def test_float32_inputs_give_float32_outputs() -> None:
    traj = torch.randn(3, 6, 10, 2)
    prob = torch.softmax(torch.randn(3, 6), -1)
    out = forecast_metrics(traj, prob, torch.randn(3, 10, 2), k=6)
    assert all(v.dtype == torch.float32 and v.shape == (3,) for v in out.values())
