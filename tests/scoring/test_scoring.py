"""Eq. 3 (geometric-mean trajectory scores) and eq. 4 (log-linear pool) invariants."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tracs_plugins.scoring import (
    DEFAULT_EPS,
    fuse,
    fuse_logits,
    scores_one_row,
    trajectory_log_scores,
    trajectory_scores,
)

probs3 = st.tuples(st.integers(1, 4), st.integers(1, 7), st.integers(1, 9)).flatmap(
    lambda s: arrays(np.float64, s, elements=st.sampled_from([0.0, 1.0, 0.5, 1e-9]) | st.floats(0, 1))
)


def simplex(b: int, k: int, seed: int, sharp: float = 2.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.exp(rng.normal(size=(b, k)) * sharp)
    return x / x.sum(-1, keepdims=True)


@settings(max_examples=200, deadline=None)
@given(probs3)
def test_scores_equal_normalised_geometric_mean(p: np.ndarray) -> None:
    got = trajectory_scores(p)
    clamped = np.clip(p, DEFAULT_EPS, 1.0)
    geo = np.prod(clamped ** (1.0 / p.shape[-1]), axis=-1)  # direct geometric mean
    want = geo / geo.sum(-1, keepdims=True)
    np.testing.assert_allclose(got, want, rtol=1e-10)
    assert np.all(np.isfinite(got)) and np.allclose(got.sum(-1), 1.0)
    torch.testing.assert_close(trajectory_scores(torch.from_numpy(p)), torch.from_numpy(got))


def test_eps_is_the_floor_and_one_violation_pulls_hard() -> None:
    p = np.ones((1, 2, 10))
    p[0, 1, 3] = 0.0  # a single fully violated state
    log_s = trajectory_log_scores(p, eps=1e-6)
    assert log_s[0, 0] - log_s[0, 1] == pytest.approx(-np.log(1e-6) / 10)
    with pytest.raises(ValueError, match=r"Expected `eps` to be in \(0, 1\)"):
        trajectory_scores(p, eps=0.0)


def test_valid_mask_averages_only_valid_states() -> None:
    p = np.array([[[0.5, 0.5, 0.0], [0.5, 0.25, 0.0]]])
    valid = np.array([[True, True, False]])
    got = trajectory_scores(p, valid=valid)
    want = trajectory_scores(p[:, :, :2])
    np.testing.assert_allclose(got, want)


def test_large_t_is_stable_in_log_space() -> None:
    p = np.full((1, 3, 100_000), 1e-5)
    p[0, 0] = 1e-4
    got = trajectory_scores(p)
    assert np.all(np.isfinite(got)) and got[0, 0] > got[0, 1] == pytest.approx(got[0, 2])


def test_scores_bad_inputs() -> None:
    with pytest.raises(ValueError, match=r"Expected `point_probability` to be of shape \[B, K, T\]"):
        trajectory_scores(np.ones((2, 3)))
    with pytest.raises(ValueError, match="Expected `point_probability` to be finite"):
        trajectory_scores(np.full((1, 2, 3), np.nan))
    with pytest.raises(ValueError, match=r"Expected `point_probability` to be in \[0, 1\]"):
        trajectory_scores(np.full((1, 2, 3), 1.5))


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 5), st.integers(1, 8), st.integers(0, 10_000), st.floats(-3, 3))
def test_fuse_matches_direct_formula(b: int, k: int, seed: int, w: float) -> None:
    pn, ps = simplex(b, k, seed), simplex(b, k, seed + 1)
    direct = np.exp(np.log(pn) + w * (np.log(ps) - np.log(1.0 / k)))
    np.testing.assert_allclose(fuse(pn, ps, w), direct / direct.sum(-1, keepdims=True), rtol=1e-10)
    np.testing.assert_allclose(fuse_logits(pn, ps, w), np.log(pn) + w * (np.log(ps) + np.log(k)), rtol=1e-10)


def test_fuse_w0_and_uniform_symbolic_return_backbone() -> None:
    pn, ps = simplex(4, 6, 0), simplex(4, 6, 1)
    np.testing.assert_allclose(fuse(pn, ps, 0.0), pn, rtol=1e-12)
    uniform = np.full((4, 6), 1 / 6)
    for w in (0.3, 1.0, 7.0):
        np.testing.assert_allclose(fuse(pn, uniform, w), pn, rtol=1e-12)


def test_fuse_per_scenario_weights() -> None:
    pn, ps = simplex(3, 6, 2), simplex(3, 6, 3)
    w = torch.tensor([0.0, 1.0, 0.5], dtype=torch.float64)
    got = fuse(torch.from_numpy(pn), torch.from_numpy(ps), w)
    for i in range(3):
        torch.testing.assert_close(
            got[i : i + 1], torch.from_numpy(fuse(pn[i : i + 1], ps[i : i + 1], float(w[i])))
        )
    with pytest.raises(ValueError, match=r"Expected `w` to be a scalar or of shape \[B\]=\[3\]"):
        fuse(pn, ps, np.ones(2))
    with pytest.raises(ValueError, match="Expected `w` to be finite"):
        fuse(pn, ps, float("nan"))


def test_fuse_exact_zeros_and_ones_stay_finite() -> None:
    pn = np.array([[1.0, 0.0, 0.0], [0.5, 0.5, 0.0], [1 / 3, 1 / 3, 1 / 3]])
    ps = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    for w in (0.0, 1.0, 50.0):
        out = fuse(pn, ps, w)
        assert np.all(np.isfinite(out)) and np.allclose(out.sum(-1), 1.0)
        assert out[0, 0] == 1.0 and out[1, 2] == 0.0  # a mode the backbone ruled out stays out
    assert fuse(pn, ps, 1.0)[2, 0] == pytest.approx(1.0)


def test_fuse_torch_device_dtype_and_gradient() -> None:
    pn = torch.tensor(simplex(2, 6, 4), dtype=torch.float64)
    ps = torch.tensor(simplex(2, 6, 5), dtype=torch.float64, requires_grad=True)
    w = torch.tensor([0.7, 0.2], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda s, ww: fuse(pn, s, ww, on_unnormalized="renormalize"), (ps, w))
    out = fuse(pn.float(), ps.detach().float(), 1.0)
    assert out.dtype == torch.float32


def test_fuse_bad_inputs() -> None:
    pn, ps = simplex(2, 6, 6), simplex(2, 6, 7)
    with pytest.raises(ValueError, match=r"Expected `p_symbolic` to be of shape \(2, 6\)"):
        fuse(pn, ps[:, :5], 1.0)
    with pytest.raises(ValueError, match="Expected `p_neural` to sum to 1"):
        fuse(pn * 2, ps, 1.0)
    with pytest.warns(UserWarning):
        np.testing.assert_allclose(fuse(pn * 2, ps, 1.0, on_unnormalized="renormalize"), fuse(pn, ps, 1.0))
    with pytest.raises(ValueError, match=r"Expected `p_neural` to be of shape \[B, K\]"):
        fuse(pn[0], ps[0], 1.0)


def test_scores_gradient_flows_to_point_probabilities() -> None:
    p = torch.rand(2, 3, 4, dtype=torch.float64).clamp(0.05, 0.95).requires_grad_()
    assert torch.autograd.gradcheck(lambda x: trajectory_scores(x), (p,))


@settings(max_examples=150, deadline=None)
@given(probs3, st.integers(0, 10_000), st.sampled_from([None, 0.0, 1.0, 2.5]), st.booleans())
def test_one_row_fast_path_equals_the_checked_functions(p: np.ndarray, seed: int, w, zero_mode: bool) -> None:
    """``scores_one_row`` (the stream's per-frame eq. 3/4) gives what the checked functions give."""
    point = p[0]
    pn = simplex(1, point.shape[0], seed)[0]
    if zero_mode and len(pn) > 1:  # a mode the backbone ruled out stays at 0
        pn[0] = 0.0
        pn /= pn.sum()
    symbolic, fused = scores_one_row(point, pn, w, DEFAULT_EPS)
    np.testing.assert_allclose(symbolic.numpy(), trajectory_scores(point[None])[0], rtol=0, atol=1e-14)
    if w is None:
        assert fused is None
    else:
        want = fuse(pn[None], symbolic.numpy()[None], w)[0]
        np.testing.assert_allclose(fused.numpy(), want, rtol=0, atol=1e-14)


def test_one_row_fast_path_keeps_the_checked_errors_and_warnings() -> None:
    with pytest.raises(ValueError, match="point_probability"):
        scores_one_row(np.full((2, 3), 1.5), np.array([0.5, 0.5]), 1.0, DEFAULT_EPS)
    with pytest.warns(UserWarning, match="renormalising"):
        _, fused = scores_one_row(np.full((2, 3), 0.5), np.array([0.2, 0.2]), 1.0, DEFAULT_EPS)
    np.testing.assert_allclose(fused.numpy(), [0.5, 0.5])
    with pytest.raises(ValueError, match="finite"):
        scores_one_row(np.full((2, 3), 0.5), np.array([0.5, 0.5]), float("nan"), DEFAULT_EPS)


def test_trajectory_compliance_is_eq3_before_normalising_over_modes() -> None:
    """The geometric mean of each candidate's own P(C); normalised over modes it is eq. 3; valid states only."""
    from tracs_plugins.scoring import trajectory_compliance, trajectory_scores

    p = np.array([[[0.5, 0.5, 0.5], [1.0, 0.25, 1.0], [0.0, 1.0, 1.0]]])
    c = trajectory_compliance(p, eps=1e-6)
    np.testing.assert_allclose(c, [[0.5, 0.25 ** (1 / 3), 1e-6 ** (1 / 3)]], rtol=1e-12)
    np.testing.assert_allclose(c / c.sum(-1, keepdims=True), trajectory_scores(p, eps=1e-6), rtol=1e-12)
    valid = np.array([[True, False, True]])
    np.testing.assert_allclose(trajectory_compliance(p, valid=valid), [[0.5, 1.0, 1e-3]], rtol=1e-9)
    assert isinstance(trajectory_compliance(torch.from_numpy(p)), torch.Tensor)
