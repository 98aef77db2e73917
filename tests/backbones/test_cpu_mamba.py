"""The CPU stand-in for mamba_ssm against the Mamba paper's recurrence and upstream's names.

References are written out step by step in float64 (h_t = exp(Δ_t A) h_{t-1} + Δ_t B_t x_t,
y_t = C_t h_t + D x_t, gated by SiLU(z_t)); the DeMo / Polaris integration tests run the
upstream ``create_block`` on CPU when a checkout is named by an environment variable.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st
from upstream_helpers import run_python

from backbones.cpu_ops.conv import causal_conv1d_fn, causal_conv1d_update
from backbones.cpu_ops.inner import mamba_inner_fn
from backbones.cpu_ops.mamba import Mamba
from backbones.cpu_ops.norm import RMSNorm, layer_norm_fn, rms_norm_fn
from backbones.cpu_ops.scan import selective_scan_fn

REPO_ROOT = Path(__file__).resolve().parents[2]
FAST = settings(max_examples=30, deadline=None)


# ---------------------------------------------------------------- references (float64, explicit steps)
def _softplus(x: torch.Tensor) -> torch.Tensor:
    return torch.log1p(torch.exp(x))


def _silu(x: torch.Tensor) -> torch.Tensor:
    return x / (1 + torch.exp(-x))


def _b_at(M: torch.Tensor, t: int, batch: int, dim: int) -> torch.Tensor:
    """B or C for step t as (batch, dim, N), for each of selective_scan's layouts."""
    if M.dim() == 2:  # (dim, N)
        return M[None].expand(batch, -1, -1)
    if M.dim() == 3:  # (batch, N, L)
        return M[:, None, :, t].expand(-1, dim, -1)
    per_group = dim // M.shape[1]  # (batch, G, N, L)
    return torch.stack([M[:, c // per_group, :, t] for c in range(dim)], dim=1)


def recurrence(u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False):
    """The paper's discretised SSM, one step at a time; returns (y, last state)."""
    u, delta, A, B, C = (t.double() for t in (u, delta, A, B, C))
    if delta_bias is not None:
        delta = delta + delta_bias.double()[:, None]
    if delta_softplus:
        delta = _softplus(delta)
    batch, dim, length = u.shape
    h = torch.zeros(batch, dim, A.shape[1], dtype=torch.float64)
    ys = []
    for t in range(length):
        dt = delta[:, :, t, None]
        h = torch.exp(dt * A) * h + dt * _b_at(B, t, batch, dim) * u[:, :, t, None]
        y = (h * _b_at(C, t, batch, dim)).sum(-1)
        if D is not None:
            y = y + D.double() * u[:, :, t]
        if z is not None:
            y = y * _silu(z[:, :, t].double())
        ys.append(y)
    return torch.stack(ys, dim=2), h


def conv_loop(x, weight, bias=None, silu=False):
    """out[b, c, t] = bias[c] + sum_k w[c, k] x[b, c, t - (W - 1) + k], zero before the start."""
    batch, dim, length = x.shape
    width = weight.shape[-1]
    out = torch.zeros(batch, dim, length, dtype=torch.float64)
    for t in range(length):
        for k in range(width):
            s = t - (width - 1) + k
            if s >= 0:
                out[:, :, t] += weight[:, k].double() * x[:, :, s].double()
    if bias is not None:
        out += bias.double()[:, None]
    return _silu(out) if silu else out


def _linear(x, w, b=None):
    y = x @ w.double().T
    return y if b is None else y + b.double()


def _branch(x, z, conv, x_proj_w, dt_proj, A_log, D, d_state):
    """One direction of the mixer from the recurrence: conv -> SiLU -> projections -> scan."""
    u = conv_loop(x, conv.weight[:, 0], conv.bias, silu=True)
    x_dbl = _linear(u.transpose(1, 2), x_proj_w)
    rank = dt_proj.weight.shape[1]
    delta = _linear(x_dbl[..., :rank], dt_proj.weight).transpose(1, 2)
    B = x_dbl[..., rank : rank + d_state].transpose(1, 2)
    C = x_dbl[..., rank + d_state :].transpose(1, 2)
    return u, delta, B, C


def mixer_reference(m: Mamba, hidden: torch.Tensor) -> torch.Tensor:
    """Mamba's forward composed from the recurrence (upstream's fused-path semantics)."""
    xz = _linear(hidden.double(), m.in_proj.weight, m.in_proj.bias).transpose(1, 2)
    x, z = xz.chunk(2, dim=1)
    A = -torch.exp(m.A_log.double())
    u, delta, B, C = _branch(x, z, m.conv1d, m.x_proj.weight, m.dt_proj, m.A_log, m.D, m.d_state)
    y, _ = recurrence(u, delta, A, B, C, m.D, z, m.dt_proj.bias, True)
    kind = m.bimamba_type if m.use_fast_path else "none"
    if kind == "v2":
        x_r, z_r = x.flip(-1), z.flip(-1)
        u_b, delta_b, B_b, C_b = _branch(
            x_r, z_r, m.conv1d_b, m.x_proj_b.weight, m.dt_proj_b, m.A_b_log, m.D_b, m.d_state
        )
        y_b, _ = recurrence(
            u_b, delta_b, -torch.exp(m.A_b_log.double()), B_b, C_b, m.D_b, z_r, m.dt_proj_b.bias, True
        )
        y = (y + y_b.flip(-1)) / (2 if m.if_divide_out else 1)
    elif kind == "v1":  # reversed copies of the forward branch's own conv output and projections
        y_b, _ = recurrence(
            u.flip(-1),
            delta.flip(-1),
            -torch.exp(m.A_b_log.double()),
            B.flip(-1),
            C.flip(-1),
            m.D,
            z.flip(-1),
            m.dt_proj.bias,
            True,
        )
        y = y + y_b.flip(-1)
    out = _linear(y.transpose(1, 2), m.out_proj.weight, m.out_proj.bias)
    return out * m.gamma.double() if m.init_layer_scale is not None else out


# ---------------------------------------------------------------- selective scan
def _scan_inputs(seed, batch, dim, length, n_state, layout, groups=2, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)

    def r(*shape):
        return torch.randn(*shape, generator=g, dtype=dtype)

    shape = {
        "const": (dim, n_state),
        "variable": (batch, n_state, length),
        "grouped": (batch, groups, n_state, length),
    }[layout]
    A = -torch.exp(r(dim, n_state))  # negative real, as Mamba's -exp(A_log)
    return dict(
        u=r(batch, dim, length),
        delta=r(batch, dim, length),
        A=A,
        B=r(*shape),
        C=r(*shape),
        D=r(dim),
        z=r(batch, dim, length),
        delta_bias=r(dim),
    )


@FAST
@given(
    seed=st.integers(0, 2**16),
    batch=st.integers(1, 3),
    dim=st.sampled_from([2, 4, 6]),
    length=st.integers(1, 40),
    n_state=st.integers(1, 8),
    layout=st.sampled_from(["const", "variable", "grouped"]),
    use_d=st.booleans(),
    use_z=st.booleans(),
    use_bias=st.booleans(),
    softplus=st.booleans(),
)
def test_selective_scan_equals_the_recurrence(
    seed, batch, dim, length, n_state, layout, use_d, use_z, use_bias, softplus
):
    a = _scan_inputs(seed, batch, dim, length, n_state, layout)
    if not softplus:
        a["delta"] = a["delta"].abs()  # a step size is positive
    kw = dict(
        D=a["D"] if use_d else None,
        z=a["z"] if use_z else None,
        delta_bias=a["delta_bias"] if use_bias else None,
        delta_softplus=softplus,
    )
    if use_bias and not softplus:
        kw["delta_bias"] = kw["delta_bias"].abs()
    out, last = selective_scan_fn(a["u"], a["delta"], a["A"], a["B"], a["C"], return_last_state=True, **kw)
    ref, ref_last = recurrence(a["u"], a["delta"], a["A"], a["B"], a["C"], **kw)
    torch.testing.assert_close(out, ref, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(last, ref_last, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("layout", ["const", "variable", "grouped"])
def test_selective_scan_in_float32_is_within_1e5_of_the_float64_recurrence(layout):
    a = _scan_inputs(7, 3, 8, 110, 16, layout, dtype=torch.float32)
    out = selective_scan_fn(a["u"], a["delta"], a["A"], a["B"], a["C"], a["D"], a["z"], a["delta_bias"], True)
    ref, _ = recurrence(a["u"], a["delta"], a["A"], a["B"], a["C"], a["D"], a["z"], a["delta_bias"], True)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out.double(), ref, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("layout", ["const", "variable", "grouped"])
def test_blocking_over_sequences_and_time_does_not_change_the_scan(monkeypatch, layout):
    import backbones.cpu_ops.scan as scan

    a = _scan_inputs(3, 5, 4, 23, 3, layout, dtype=torch.float64)
    args = (a["u"], a["delta"], a["A"], a["B"], a["C"], a["D"], a["z"], a["delta_bias"], True, True)
    whole, whole_last = selective_scan_fn(*args)
    monkeypatch.setattr(scan, "_BLOCK_ELEMENTS", 2 * 4 * 3)  # blocks of 2 sequences (the last one of 1)
    monkeypatch.setattr(scan, "_CHUNK_ELEMENTS", 2 * 4 * 3 * 5)  # chunks of 5 time steps
    blocked, blocked_last = selective_scan_fn(*args)
    torch.testing.assert_close(blocked, whole, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(blocked_last, whole_last, rtol=1e-12, atol=1e-12)


def test_selective_scan_keeps_a_half_precision_dtype_and_takes_an_empty_batch():
    a = _scan_inputs(3, 2, 4, 23, 3, "variable", dtype=torch.float32)
    half = selective_scan_fn(a["u"].bfloat16(), a["delta"], a["A"], a["B"], a["C"])
    assert half.dtype == torch.bfloat16
    empty, last = selective_scan_fn(
        a["u"][:0], a["delta"][:0], a["A"], a["B"][:0], a["C"][:0], return_last_state=True
    )
    assert empty.shape == (0, 4, 23) and last.shape == (0, 4, 3)


def test_selective_scan_rejects_complex_a():
    a = _scan_inputs(0, 1, 2, 3, 2, "variable")
    with pytest.raises(NotImplementedError, match="complex"):
        selective_scan_fn(a["u"], a["delta"], a["A"].to(torch.complex128), a["B"], a["C"])


# ---------------------------------------------------------------- causal conv1d
@FAST
@given(
    seed=st.integers(0, 2**16),
    batch=st.integers(1, 3),
    dim=st.integers(1, 5),
    length=st.integers(1, 12),
    width=st.integers(1, 5),
    use_bias=st.booleans(),
    activation=st.sampled_from([None, "silu", "swish"]),
)
def test_causal_conv1d_equals_an_explicit_loop(seed, batch, dim, length, width, use_bias, activation):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(batch, dim, length, generator=g, dtype=torch.float64)
    w = torch.randn(dim, width, generator=g, dtype=torch.float64)
    b = torch.randn(dim, generator=g, dtype=torch.float64) if use_bias else None
    out = causal_conv1d_fn(x, w, b, activation)
    torch.testing.assert_close(out, conv_loop(x, w, b, silu=activation is not None), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(causal_conv1d_fn(x, w[:, None], b, activation), out)  # nn.Conv1d layout


def test_causal_conv1d_update_steps_through_the_same_output():
    g = torch.Generator().manual_seed(1)
    x, w, b = torch.randn(2, 3, 9, generator=g), torch.randn(3, 4, generator=g), torch.randn(3, generator=g)
    state = torch.zeros(2, 3, 4)
    steps = torch.stack([causal_conv1d_update(x[:, :, t], state, w, b, "silu") for t in range(9)], dim=-1)
    torch.testing.assert_close(steps, causal_conv1d_fn(x, w, b, "silu"), rtol=1e-5, atol=1e-6)
    with pytest.raises(NotImplementedError, match="activation"):
        causal_conv1d_fn(x, w, b, "relu")


# ---------------------------------------------------------------- norms
@FAST
@given(
    seed=st.integers(0, 2**16),
    rows=st.integers(1, 4),
    width=st.integers(1, 33),
    use_res=st.booleans(),
    prenorm=st.booleans(),
    eps=st.sampled_from([1e-6, 1e-5]),
)
def test_rms_and_layer_norm_fns_equal_the_formulas(seed, rows, width, use_res, prenorm, eps):
    g = torch.Generator().manual_seed(seed)
    x, res = torch.randn(2, rows, width, generator=g), torch.randn(2, rows, width, generator=g)
    w, b = torch.randn(width, generator=g), torch.randn(width, generator=g)
    s = x.double() + (res.double() if use_res else 0)
    rms = s / torch.sqrt(s.square().mean(-1, keepdim=True) + eps) * w.double()
    ln = (s - s.mean(-1, keepdim=True)) / torch.sqrt(
        s.var(-1, unbiased=False, keepdim=True) + eps
    ) * w.double() + b
    residual = res if use_res else None
    got_rms = rms_norm_fn(x, w, None, residual=residual, prenorm=prenorm, eps=eps)
    got_ln = layer_norm_fn(x, w, b, residual=residual, eps=eps, prenorm=prenorm)
    if prenorm:
        (got_rms, sum_rms), (got_ln, sum_ln) = got_rms, got_ln
        torch.testing.assert_close(sum_rms.double(), s, rtol=1e-6, atol=1e-6)
        torch.testing.assert_close(sum_ln, sum_rms)
    torch.testing.assert_close(got_rms.double(), rms, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(got_ln.double(), ln, rtol=1e-5, atol=1e-5)


def test_norm_dtypes_follow_the_triton_kernel():
    x = torch.randn(3, 8).bfloat16()
    w = torch.ones(8)
    y, res = rms_norm_fn(x, w, None, prenorm=True, residual_in_fp32=True)
    assert (y.dtype, res.dtype) == (torch.bfloat16, torch.float32)  # residual kept in float32
    y, res = rms_norm_fn(x, w, None, residual=res, prenorm=True)
    assert (y.dtype, res.dtype) == (torch.bfloat16, torch.float32)  # the residual's own dtype
    assert layer_norm_fn(x, w, None, prenorm=False).dtype == torch.bfloat16
    with pytest.raises(ValueError, match="residual"):
        rms_norm_fn(x, w, None, residual=torch.zeros(2, 8))


def test_rmsnorm_module_has_upstreams_parameters_and_forward():
    norm = RMSNorm(6, eps=1e-5)
    assert [n for n, _ in norm.named_parameters()] == ["weight"] and norm.bias is None and norm.eps == 1e-5
    x, res = torch.randn(2, 6), torch.randn(2, 6)
    torch.testing.assert_close(norm(x), x * torch.rsqrt(x.square().mean(-1, keepdim=True) + 1e-5))
    out, summed = norm(x, residual=res, prenorm=True)
    torch.testing.assert_close(summed, x + res)
    norm2 = RMSNorm(6)
    norm2.load_state_dict(norm.state_dict(), strict=True)


# ---------------------------------------------------------------- the Mamba mixer
def expected_parameters(
    d_model, d_state=16, d_conv=4, expand=2, kind="v2", bias=False, conv_bias=True, layer_scale=False
):
    """Names and shapes upstream's mamba_simple.Mamba creates (VideoMamba, Polaris' vendored copy, Vim)."""
    d_inner, rank = expand * d_model, math.ceil(d_model / 16)
    out = {
        "A_log": (d_inner, d_state),
        "D": (d_inner,),
        "in_proj.weight": (2 * d_inner, d_model),
        "conv1d.weight": (d_inner, 1, d_conv),
        "x_proj.weight": (rank + 2 * d_state, d_inner),
        "dt_proj.weight": (d_inner, rank),
        "dt_proj.bias": (d_inner,),
        "out_proj.weight": (d_model, d_inner),
    }
    if conv_bias:
        out["conv1d.bias"] = (d_inner,)
    if bias:
        out |= {"in_proj.bias": (2 * d_inner,), "out_proj.bias": (d_model,)}
    if kind in ("v1", "v2"):
        out["A_b_log"] = (d_inner, d_state)
    if kind == "v2":
        out |= {
            "D_b": (d_inner,),
            "conv1d_b.weight": (d_inner, 1, d_conv),
            "x_proj_b.weight": (rank + 2 * d_state, d_inner),
            "dt_proj_b.weight": (d_inner, rank),
            "dt_proj_b.bias": (d_inner,),
        }
        if conv_bias:
            out["conv1d_b.bias"] = (d_inner,)
    if layer_scale:
        out["gamma"] = (d_model,)
    return out


VARIANTS = [
    (dict(), "v2"),  # VideoMamba's default: bimamba=True
    (dict(bimamba=False), "none"),
    (dict(bimamba_type="v1"), "v1"),
    (dict(bimamba_type="v2", if_divide_out=True), "v2"),
    (dict(bimamba_type="none", init_layer_scale=0.3), "none"),
    (dict(bias=True, conv_bias=False, d_state=4, d_conv=3, expand=1), "v2"),
]


@pytest.mark.parametrize(("kwargs", "kind"), VARIANTS)
def test_mamba_parameters_are_upstreams(kwargs, kind):
    m = Mamba(40, **kwargs)
    got = {n: tuple(p.shape) for n, p in m.state_dict().items()}
    shape_kw = {k: kwargs[k] for k in ("d_state", "d_conv", "expand", "bias", "conv_bias") if k in kwargs}
    assert got == expected_parameters(40, kind=kind, layer_scale="init_layer_scale" in kwargs, **shape_kw)
    assert m.bimamba_type == kind and m.d_inner == 40 * kwargs.get("expand", 2) and m.dt_rank == 3


@pytest.mark.parametrize(("kwargs", "kind"), VARIANTS + [(dict(use_fast_path=False), "v2")])
def test_mamba_forward_equals_the_reference_built_from_the_recurrence(kwargs, kind):
    torch.manual_seed(0)
    m = Mamba(12, **kwargs).double()
    with torch.no_grad():  # non-trivial values everywhere (upstream zero-inits nothing, but make sure)
        for p in m.parameters():
            p.add_(0.1 * torch.randn_like(p))
    x = torch.randn(3, 17, 12, dtype=torch.float64)
    out = m(x)
    assert out.shape == x.shape
    torch.testing.assert_close(out, mixer_reference(m, x), rtol=1e-9, atol=1e-9)


def test_without_the_fast_path_the_bidirectional_branch_is_skipped_as_upstream():
    torch.manual_seed(0)
    bi = Mamba(8)
    slow = Mamba(8, use_fast_path=False)
    slow.load_state_dict(bi.state_dict(), strict=True)
    uni = Mamba(8, bimamba=False)
    backward_only = {
        "A_b_log",
        "D_b",
        "conv1d_b.weight",
        "conv1d_b.bias",
        "x_proj_b.weight",
        "dt_proj_b.weight",
        "dt_proj_b.bias",
    }
    uni.load_state_dict({k: v for k, v in bi.state_dict().items() if k not in backward_only}, strict=True)
    x = torch.randn(2, 9, 8)
    torch.testing.assert_close(slow(x), uni(x))
    assert not torch.allclose(bi(x), uni(x))


def test_mamba_state_dict_round_trip_is_strict_and_exact():
    torch.manual_seed(0)
    a = Mamba(16, layer_idx=3)
    b = Mamba(16)
    b.load_state_dict(a.state_dict(), strict=True)
    x = torch.randn(2, 11, 16)
    torch.testing.assert_close(a(x), b(x), rtol=0, atol=0)
    with pytest.raises(RuntimeError, match="Unexpected key"):
        Mamba(16, bimamba=False).load_state_dict(a.state_dict(), strict=True)


def test_mamba_initialisation_matches_upstreams_recipe():
    m = Mamba(32, dt_min=0.01, dt_max=0.05)
    torch.testing.assert_close(m.A_log, torch.log(torch.arange(1, 17.0)).repeat(64, 1))
    torch.testing.assert_close(m.A_b_log, m.A_log)
    assert torch.equal(m.D, torch.ones(64)) and torch.equal(m.D_b, torch.ones(64))
    dt = F.softplus(m.dt_proj.bias)
    assert dt.min() >= 0.01 * (1 - 1e-4) and dt.max() <= 0.05 * (1 + 1e-4)
    assert m.dt_proj.weight.abs().max() <= 2**-0.5 * 1.0001  # uniform(+-dt_rank ** -0.5), dt_rank = 2
    assert m.dt_proj.bias._no_reinit and m.A_log._no_weight_decay and m.D._no_weight_decay
    assert m.A_log.dtype == torch.float32 and Mamba(8, dtype=torch.float64).A_log.dtype == torch.float32


def test_mamba_backward_reaches_every_parameter():
    m = Mamba(8)
    m(torch.randn(2, 6, 8)).square().mean().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in m.parameters())


def test_mamba_inner_fn_matches_the_unidirectional_module_and_rejects_decoding():
    torch.manual_seed(0)
    m = Mamba(8, bimamba=False)
    x = torch.randn(2, 5, 8)
    xz = (x @ m.in_proj.weight.T).transpose(1, 2)
    out = mamba_inner_fn(
        xz,
        m.conv1d.weight,
        m.conv1d.bias,
        m.x_proj.weight,
        m.dt_proj.weight,
        m.out_proj.weight,
        None,
        -torch.exp(m.A_log),
        D=m.D,
        delta_bias=m.dt_proj.bias,
    )
    torch.testing.assert_close(out, m(x))
    with pytest.raises(NotImplementedError, match="incremental decoding"):
        m(x, inference_params=object())
    with pytest.raises(ValueError, match="bimamba_type"):
        Mamba(8, bimamba_type="v3")


# ---------------------------------------------------------------- install (subprocesses: clean sys.modules)


UPSTREAM_MAMBA_NAMES = """
    import mamba_ssm, mamba_ssm.ops.selective_scan_interface as ssi
    from mamba_ssm.modules.mamba_simple import Mamba
    from mamba_ssm.utils.generation import GenerationMixin
    from mamba_ssm.utils.hf import load_config_hf, load_state_dict_hf
    from mamba_ssm.ops.triton.layernorm import RMSNorm, layer_norm_fn, rms_norm_fn
    from mamba_ssm.ops.selective_scan_interface import (selective_scan_fn, selective_scan_ref, mamba_inner_fn,
        mamba_inner_ref, bimamba_inner_fn, bimamba_inner_ref, mamba_inner_fn_no_out_proj)
    from causal_conv1d import causal_conv1d_fn, causal_conv1d_update
"""


def test_install_cpu_mamba_registers_marked_idempotent_modules_only_when_called():
    out = run_python(
        """
        import importlib.util, sys
        import backbones.cpu_ops as ops
        assert not any(n.startswith(("mamba_ssm", "causal_conv1d", "natten")) for n in sys.modules)
        assert importlib.util.find_spec("mamba_ssm") is None, "a real mamba_ssm is installed here"
        assert ops.kernel_status()["mamba_ssm"].active == "none"
        assert ops.install_cpu_mamba() == "cpu"
        first = dict((n, m) for n, m in sys.modules.items() if n.startswith(("mamba_ssm", "causal_conv1d")))
        assert ops.install_cpu_mamba() == "cpu"
        assert all(sys.modules[n] is m for n, m in first.items())
        assert all(getattr(m, "__tracs_cpu__", False) for m in first.values()), first
    """,
        UPSTREAM_MAMBA_NAMES,
        """
        import backbones.cpu_ops.mamba as ours
        assert Mamba is ours.Mamba and mamba_ssm.Mamba is ours.Mamba
        assert mamba_ssm.ops.triton.layernorm.RMSNorm is RMSNorm
        status = ops.kernel_status()["mamba_ssm"]
        assert status.active == "cpu" and "not installed" in status.detail, status
        try:
            load_state_dict_hf("state-spaces/mamba-130m")
        except RuntimeError as exc:
            assert "Hugging Face hub" in str(exc)
        else:
            raise AssertionError("load_state_dict_hf should refuse")
        assert "natten" not in sys.modules
        removed = ops.uninstall_cpu_ops()
        assert "mamba_ssm.modules.mamba_simple" in removed and "mamba_ssm" not in sys.modules
        print(sorted(first))
    """,
    )
    assert "mamba_ssm.utils.hf" in out and "causal_conv1d" in out


def _fake_package(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


FAKE_MAMBA = {
    "mamba_ssm/__init__.py": "",
    "mamba_ssm/modules/__init__.py": "",
    "mamba_ssm/modules/mamba_simple.py": "Mamba = 'REAL'\n",
    "mamba_ssm/ops/__init__.py": "",
    "mamba_ssm/ops/triton/__init__.py": "",
    "mamba_ssm/ops/triton/layernorm.py": "RMSNorm = layer_norm_fn = rms_norm_fn = 'REAL'\n",
    "mamba_ssm/utils/__init__.py": "",
    "mamba_ssm/utils/generation.py": "class GenerationMixin: pass\n",
    "mamba_ssm/utils/hf.py": "load_config_hf = load_state_dict_hf = None\n",
}


def test_an_importable_real_mamba_ssm_is_kept(tmp_path):
    site = _fake_package(tmp_path, FAKE_MAMBA)
    run_python(
        """
        import sys
        from backbones.cpu_ops import install_cpu_mamba, kernel_status
        assert install_cpu_mamba() == "real"
        from mamba_ssm.modules.mamba_simple import Mamba
        assert Mamba == "REAL" and not hasattr(sys.modules["mamba_ssm"], "__tracs_cpu__")
        assert "causal_conv1d" not in sys.modules  # nothing of ours next to a real install
        assert kernel_status()["mamba_ssm"].active == "real"
    """,
        extra_path=site,
    )


def test_a_real_mamba_ssm_that_fails_to_import_is_replaced(tmp_path):
    broken = dict(FAKE_MAMBA)
    broken["mamba_ssm/modules/mamba_simple.py"] = "raise ImportError('selective_scan_cuda: no CUDA here')\n"
    site = _fake_package(tmp_path, broken)
    run_python(
        """
        from backbones.cpu_ops import install_cpu_mamba, kernel_status
        assert install_cpu_mamba() == "cpu"
        from mamba_ssm.modules.mamba_simple import Mamba
        import backbones.cpu_ops.mamba as ours
        assert Mamba is ours.Mamba
        detail = kernel_status()["mamba_ssm"].detail
        assert "does not import" in detail and "no CUDA here" in detail, detail
    """,
        extra_path=site,
    )


# ---------------------------------------------------------------- upstream checkouts (opt-in by environment)
TIMM_CHECK = """
    try:
        import timm  # noqa: F401  (upstream imports DropPath etc. from timm)
    except Exception as exc:
        raise SystemExit("timm is a declared dependency of the upstream backbones but does not import: "
                         f"{type(exc).__name__}: {exc} (install it with torch pinned: "
                         "pip install timm 'torch==<installed version>')")
"""


def _checkout(var: str, repo: str) -> Path:
    root = os.environ.get(var)
    if not root:
        pytest.skip(f"set {var} to a {repo} checkout to enable")
    path = Path(root)
    assert (path / "src" / "model").is_dir(), f"{var}={root} does not look like a {repo} checkout"
    return path


BLOCK_RUN = """
    import torch
    from backbones.cpu_ops import install_cpu_mamba
    from backbones.cpu_ops.mamba import Mamba
    from backbones.cpu_ops.norm import RMSNorm
    assert install_cpu_mamba() == "cpu"
    from src.model.layers.mamba.vim_mamba import create_block
    from mamba_ssm.ops.triton.layernorm import rms_norm_fn
    torch.manual_seed(0)
    for bimamba in (False, True):
        blocks = [create_block(d_model=32, layer_idx=i, drop_path=0.1, bimamba=bimamba, rms_norm=True)
                  for i in range(2)]
        assert all(isinstance(b.mixer, Mamba) and isinstance(b.norm, RMSNorm) for b in blocks)
        print("bimamba", bimamba, "->", blocks[0].mixer.bimamba)
        x, residual = torch.randn(5, 50, 32), None
        for blk in blocks:
            x, residual = blk(x, residual)
        out = rms_norm_fn(x, torch.ones(32), None, residual=residual, prenorm=False, residual_in_fp32=True,
                          eps=1e-5)
        assert out.shape == (5, 50, 32) and torch.isfinite(out).all()
        out.sum().backward()
    from src.model.model_forecast import ModelForecast
    model, again = ModelForecast(), ModelForecast()
    again.load_state_dict(model.state_dict(), strict=True)
    mixers = [m for m in model.modules() if isinstance(m, Mamba)]
    print("mixers", len(mixers), "bidirectional", sum(m.bimamba for m in mixers))
"""


def test_demo_create_block_runs_on_cpu_with_the_stand_in():
    root = _checkout("TRACS_DEMO_ROOT", "fudan-zvg/DeMo")
    out = run_python(f"import sys; sys.path.insert(0, {str(root)!r})", TIMM_CHECK, BLOCK_RUN)
    # DeMo passes bimamba through: its agent encoder is unidirectional, the time decoder's blocks are not
    assert "bimamba False -> False" in out and "bimamba True -> True" in out
    assert "mixers" in out


def test_polaris_create_block_runs_on_cpu_with_the_stand_in():
    root = _checkout("TRACS_POLARIS_ROOT", "LogosRoboticsGroup/Polaris (master)")
    out = run_python(f"import sys; sys.path.insert(0, {str(root)!r})", TIMM_CHECK, BLOCK_RUN)
    # Polaris' create_block drops its bimamba argument: every mixer is VideoMamba's default, bidirectional
    assert "bimamba False -> True" in out and "bimamba True -> True" in out
