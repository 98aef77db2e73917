"""backbones.cpu_ops against the upstream's *own* reference functions, loaded from the user's checkouts.

test_cpu_mamba.py / test_cpu_natten.py check the stand-ins against references written in this
project; here the references are the upstream's:

* Polaris master (``TRACS_POLARIS_ROOT``) vendors VideoMamba's ``mamba_ssm`` and ``causal-conv1d``
  under ``third_party/``. Their modules import the CUDA extensions (``selective_scan_cuda``,
  ``causal_conv1d_cuda``, triton) at top level, so they are not imported: each file is parsed with
  ``ast`` and only the named pure-PyTorch definitions (``selective_scan_ref``, ``mamba_inner_ref``,
  ``bimamba_inner_ref``, ``causal_conv1d_ref``, ``causal_conv1d_update_ref``, ``layer_norm_ref``,
  ``rms_norm_ref``, and the ``Mamba`` / ``RMSNorm`` modules) are compiled from the checkout and run in a
  namespace whose kernel names are bound to those references (``mamba_inner_ref`` calls
  ``selective_scan_fn`` -> ``selective_scan_ref``, ``causal_conv1d_fn`` -> ``causal_conv1d_ref``).
  Nothing of upstream's is copied into this repository. The references use ``einops``.
* natten 0.21 (``pip install "natten==0.21.*"``; pure Python on a machine without CUDA, its
  Flex-Attention backend runs on CPU in float32) is the reference for the neighbourhood attention:
  ``natten.functional.na1d`` and its ``NeighborhoodAttention1D`` module. It is imported only here, as a
  reference op, and removed from ``sys.modules`` again afterwards; it has no relative positional bias,
  so ``rpb`` stays covered by test_cpu_natten.py only. (natten >= 0.20 is not the 0.17 API Polaris
  wo_mamba is written for; how the loaders treat it is docs/backbones.md's matter.)

Skips: no checkout variable (the Mamba references), natten not installed (the attention). Failures: a
checkout without the files or without an importable ``einops``, a natten that is installed but does
not import (never a silent pass on a stand-in).

Tolerances, asserted as ``|ours - ref| <= rtol * (|ref| + max(1, max |ref|))`` (reached over several
hypothesis seeds in brackets): the selective scan, the inner functions, both mixers and the
neighbourhood attention ``rtol = 2e-6`` in float32, and for float64 inputs too, which upstream's
``selective_scan_ref`` computes in float32 (<= 3.1e-7); half-precision scans to their output rounding,
2e-3 float16 / 1.6e-2 bfloat16 (3.7e-4 / 2.4e-3); the causal conv1d and the norms ``1e-6`` float32 /
``1e-13`` float64 (1.5e-7 / 1.4e-16; half types equal, or <= 5e-5 for a float16 norm).
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import inspect
import io
import math
import os
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from backbones.cpu_ops import conv as cpu_conv
from backbones.cpu_ops import inner as cpu_inner
from backbones.cpu_ops import norm as cpu_norm
from backbones.cpu_ops import scan as cpu_scan
from backbones.cpu_ops.mamba import Mamba
from backbones.cpu_ops.natten import NeighborhoodAttention1D, na1d_av, na1d_qk

POLARIS_VAR = "TRACS_POLARIS_ROOT"
NATTEN_HINT = 'pip install "natten==0.21.*" (docs/backbones.md, "Choosing the kernels")'
FAST = settings(max_examples=30, deadline=None)

SCAN_FILE = "third_party/mamba/mamba_ssm/ops/selective_scan_interface.py"
NORM_FILE = "third_party/mamba/mamba_ssm/ops/triton/layernorm.py"
MIXER_FILE = "third_party/mamba/mamba_ssm/modules/mamba_simple.py"
CONV_FILE = "third_party/causal-conv1d/causal_conv1d/causal_conv1d_interface.py"

# relative tolerance per input dtype: float32 compute (upstream's refs upcast float64 to float32 too),
# and the half types' output rounding
RTOL = {torch.float32: 2e-6, torch.float64: 2e-6, torch.float16: 2e-3, torch.bfloat16: 1.6e-2}
# the causal conv1d and the norms have no recurrence: float rounding (half types as above)
ROUNDING = {**RTOL, torch.float32: 1e-6, torch.float64: 1e-13}


@pytest.fixture(scope="module", autouse=True)
def _one_thread(one_torch_thread):  # noqa: ANN001, ANN202  (tests/backbones/conftest.py)
    yield


def assert_close(actual: torch.Tensor, expected: torch.Tensor, rtol: float) -> None:
    """Elementwise ``|a - e| <= rtol * (|e| + max|e|)``: relative to the value and to the tensor's scale."""
    assert actual.shape == expected.shape and actual.dtype == expected.dtype, (actual.shape, expected.shape,
                                                                               actual.dtype, expected.dtype)
    a, e = actual.double(), expected.double()
    scale = max(1.0, e.abs().max().item()) if e.numel() else 1.0
    torch.testing.assert_close(a, e, rtol=rtol, atol=rtol * scale)


# ---------------------------------------------------------------- loading upstream's references
def _polaris_root() -> Path:
    root = os.environ.get(POLARIS_VAR)
    if not root:
        pytest.skip(f"set {POLARIS_VAR} to a LogosRoboticsGroup/Polaris checkout (master) to compare "
                    "backbones.cpu_ops with its vendored mamba_ssm / causal-conv1d reference functions")
    path = Path(root)
    missing = [f for f in (SCAN_FILE, NORM_FILE, MIXER_FILE, CONV_FILE) if not (path / f).is_file()]
    assert not missing, f"{POLARIS_VAR}={root} lacks {missing}: not a Polaris master checkout"
    return path


def load_definitions(path: Path, names: list[str], namespace: dict[str, Any]) -> dict[str, Any]:
    """Compile only the named top-level functions / classes of ``path`` into ``namespace`` (no imports run).

    The code is the checkout's own, compiled under its own file name (tracebacks point there).
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    found = {n.name: n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    missing = [n for n in names if n not in found]
    assert not missing, f"{path} has no top-level {missing}"
    exec(compile(ast.Module(body=[found[n] for n in names], type_ignores=[]), str(path), "exec"), namespace)
    return namespace


def upstream_parameters(path: Path, qualname: str) -> list[tuple[str, Any]]:
    """``[(name, default or inspect.Parameter.empty)]`` of a function or ``Class.method`` in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    scope: list[ast.stmt] = tree.body
    *owners, name = qualname.split(".")
    for owner in owners:
        scope = next(n for n in scope if isinstance(n, ast.ClassDef) and n.name == owner).body
    fn = next(n for n in scope if isinstance(n, ast.FunctionDef) and n.name == name)
    args = fn.args.posonlyargs + fn.args.args
    defaults = [inspect.Parameter.empty] * (len(args) - len(fn.args.defaults)) + [
        ast.literal_eval(d) for d in fn.args.defaults
    ]
    out = [(a.arg, d) for a, d in zip(args, defaults, strict=True)]
    out += [(a.arg, inspect.Parameter.empty if d is None else ast.literal_eval(d))
            for a, d in zip(fn.args.kwonlyargs, fn.args.kw_defaults, strict=True)]
    return [p for p in out if p[0] != "self"]


@pytest.fixture(scope="module")
def up() -> SimpleNamespace:
    """Upstream's reference functions and modules, compiled from the Polaris checkout."""
    root = _polaris_root()
    try:
        import einops
    except Exception as exc:  # the checkout is there: the references' own dependency must import
        pytest.fail(f"mamba_ssm's reference functions use einops, which does not import here "
                    f"({type(exc).__name__}: {exc}): pip install einops")
    conv = load_definitions(root / CONV_FILE, ["causal_conv1d_ref", "causal_conv1d_update_ref"],
                            {"torch": torch, "F": F})
    interface = load_definitions(
        root / SCAN_FILE, ["selective_scan_ref", "mamba_inner_ref", "bimamba_inner_ref"],
        {"torch": torch, "F": F, "rearrange": einops.rearrange, "repeat": einops.repeat,
         "causal_conv1d_fn": conv["causal_conv1d_ref"]})
    interface["selective_scan_fn"] = interface["selective_scan_ref"]  # the references call the reference scan
    norms = load_definitions(root / NORM_FILE, ["layer_norm_ref", "rms_norm_ref", "RMSNorm"],
                             {"torch": torch, "F": F, "rms_norm_fn": None})  # RMSNorm: constructed, not run

    def mamba_inner_no_out_proj_ref(xz, conv1d_weight, conv1d_bias, x_proj_weight, delta_proj_weight, A,
                                    B=None, C=None, D=None, delta_bias=None, B_proj_bias=None,
                                    C_proj_bias=None, delta_softplus=True):
        """Upstream has no reference for it: ``mamba_inner_ref`` with an identity ``out_proj`` (exact)."""
        eye = torch.eye(xz.shape[1] // 2, dtype=xz.dtype)
        y = interface["mamba_inner_ref"](xz, conv1d_weight, conv1d_bias, x_proj_weight, delta_proj_weight, eye,
                                         None, A, B, C, D, delta_bias, B_proj_bias, C_proj_bias, delta_softplus)
        return y.transpose(1, 2)

    mixer = load_definitions(root / MIXER_FILE, ["Mamba"], {
        "math": math, "Optional": Any, "torch": torch, "nn": nn, "F": F, "Tensor": torch.Tensor,
        "rearrange": einops.rearrange, "repeat": einops.repeat,
        "causal_conv1d_fn": conv["causal_conv1d_ref"], "causal_conv1d_update": conv["causal_conv1d_update_ref"],
        "selective_scan_fn": interface["selective_scan_ref"], "mamba_inner_fn": interface["mamba_inner_ref"],
        "bimamba_inner_fn": interface["bimamba_inner_ref"],
        "mamba_inner_fn_no_out_proj": mamba_inner_no_out_proj_ref, "selective_state_update": None})
    return SimpleNamespace(root=root, **conv, **{k: v for k, v in interface.items() if k.endswith("_ref")},
                           layer_norm_ref=norms["layer_norm_ref"], rms_norm_ref=norms["rms_norm_ref"],
                           RMSNorm=norms["RMSNorm"], Mamba=mixer["Mamba"],
                           mamba_inner_no_out_proj_ref=mamba_inner_no_out_proj_ref)


# ---------------------------------------------------------------- the upstream names' signatures
SIGNATURES = [
    (SCAN_FILE, "selective_scan_fn", cpu_scan.selective_scan_fn),
    (SCAN_FILE, "selective_scan_ref", cpu_scan.selective_scan_ref),
    (SCAN_FILE, "mamba_inner_fn", cpu_inner.mamba_inner_fn),
    (SCAN_FILE, "mamba_inner_ref", cpu_inner.mamba_inner_ref),
    (SCAN_FILE, "bimamba_inner_fn", cpu_inner.bimamba_inner_fn),
    (SCAN_FILE, "bimamba_inner_ref", cpu_inner.bimamba_inner_ref),
    (SCAN_FILE, "mamba_inner_fn_no_out_proj", cpu_inner.mamba_inner_fn_no_out_proj),
    (CONV_FILE, "causal_conv1d_fn", cpu_conv.causal_conv1d_fn),
    (CONV_FILE, "causal_conv1d_ref", cpu_conv.causal_conv1d_ref),
    (CONV_FILE, "causal_conv1d_update", cpu_conv.causal_conv1d_update),
    (CONV_FILE, "causal_conv1d_update_ref", cpu_conv.causal_conv1d_update_ref),
    (NORM_FILE, "layer_norm_fn", cpu_norm.layer_norm_fn),
    (NORM_FILE, "rms_norm_fn", cpu_norm.rms_norm_fn),
    (NORM_FILE, "RMSNorm.__init__", cpu_norm.RMSNorm.__init__),
    (NORM_FILE, "RMSNorm.forward", cpu_norm.RMSNorm.forward),
    (MIXER_FILE, "Mamba.__init__", Mamba.__init__),
    (MIXER_FILE, "Mamba.forward", Mamba.forward),
]


@pytest.mark.parametrize(("file", "qualname", "ours"), SIGNATURES, ids=[s[1] for s in SIGNATURES])
def test_signatures_start_with_upstreams(up, file, qualname, ours) -> None:
    """Same parameter names, order and defaults as upstream (ours may add trailing ones, e.g. Vim's)."""
    theirs = upstream_parameters(up.root / file, qualname)
    mine = [(p.name, p.default) for p in inspect.signature(ours).parameters.values() if p.name != "self"]
    assert mine[: len(theirs)] == theirs


# ---------------------------------------------------------------- selective scan
def _randn(gen: torch.Generator, *shape: int, scale: float = 1.0) -> torch.Tensor:
    return torch.randn(*shape, generator=gen) * scale


@st.composite
def scan_cases(draw):
    dim = draw(st.integers(1, 8))
    layout = draw(st.sampled_from(["invariant", "shared", "grouped"]))
    return dict(
        batch=draw(st.integers(1, 3)), dim=dim, n=draw(st.integers(1, 8)), length=draw(st.integers(1, 40)),
        layout_B=layout, layout_C=draw(st.sampled_from([layout, "shared"])),
        groups=draw(st.sampled_from([g for g in (1, 2, 4) if dim % g == 0])),
        with_D=draw(st.booleans()), with_z=draw(st.booleans()), with_bias=draw(st.booleans()),
        softplus=draw(st.booleans()), last_state=draw(st.booleans()),
        dtype=draw(st.sampled_from([torch.float32, torch.float64, torch.float16, torch.bfloat16])),
        seed=draw(st.integers(0, 2**31 - 1)),
    )


def _scan_inputs(case: dict) -> dict[str, Any]:
    """Inputs in ``case["dtype"]``; A stays float32 as every mixer passes it (``-exp(A_log.float())``)."""
    g = torch.Generator().manual_seed(case["seed"])
    b, d, n, L, dt = case["batch"], case["dim"], case["n"], case["length"], case["dtype"]

    def bc(layout: str) -> torch.Tensor:
        shape = {"invariant": (d, n), "shared": (b, n, L), "grouped": (b, case["groups"], n, L)}[layout]
        return _randn(g, *shape).to(dt)

    delta = _randn(g, b, d, L, scale=0.5) if case["softplus"] else torch.rand(b, d, L, generator=g) * 0.5
    return dict(
        u=_randn(g, b, d, L).to(dt), delta=delta.to(dt), A=-torch.exp(_randn(g, d, n, scale=0.5)),
        B=bc(case["layout_B"]), C=bc(case["layout_C"]),
        D=_randn(g, d).to(dt) if case["with_D"] else None, z=_randn(g, b, d, L).to(dt) if case["with_z"] else None,
        delta_bias=_randn(g, d, scale=0.5).to(dt) if case["with_bias"] else None,
        delta_softplus=case["softplus"], return_last_state=case["last_state"],
    )


@FAST
@given(case=scan_cases())
def test_selective_scan_matches_selective_scan_ref(up, case) -> None:
    kwargs = _scan_inputs(case)
    ours, ref = cpu_scan.selective_scan_fn(**kwargs), up.selective_scan_ref(**kwargs)
    if case["last_state"]:
        (ours, ours_h), (ref, ref_h) = ours, ref
        assert_close(ours_h.float(), ref_h, RTOL[torch.float32])  # the state: float32 upstream
    assert_close(ours, ref, RTOL[case["dtype"]])


def test_selective_scan_keeps_float64_where_upstream_computes_in_float32(up) -> None:
    """A deliberate difference: upstream's reference runs a float64 scan in float32 (``u.float()``; its
    einsum rejects a float64 ``A``, so every mixer passes a float32 one); ours computes float64 in
    float64. Both agree to float32 precision, and ours is the float64 result of float64 inputs."""
    case = dict(batch=2, dim=4, n=3, length=30, layout_B="shared", layout_C="shared", groups=1, with_D=True,
                with_z=True, with_bias=True, softplus=True, last_state=True, dtype=torch.float64, seed=3)
    kwargs = _scan_inputs(case)
    (ref, ref_h), (ours, ours_h) = up.selective_scan_ref(**kwargs), cpu_scan.selective_scan_fn(**kwargs)
    assert ref.dtype == ours.dtype == torch.float64 and ref_h.dtype == torch.float32 and ours_h.dtype == torch.float64
    assert_close(ours, ref, RTOL[torch.float64])
    exact, _ = cpu_scan.selective_scan_fn(**{**kwargs, "A": kwargs["A"].double()})
    assert torch.equal(exact, ours)  # a float32 A does not lower the compute dtype
    assert (ours - ref).abs().max() > 1e-12  # upstream's float64 result carries float32 rounding


# ---------------------------------------------------------------- the fused inner functions
@st.composite
def inner_cases(draw):
    return dict(
        batch=draw(st.integers(1, 3)), length=draw(st.integers(1, 30)), d_inner=draw(st.integers(1, 12)),
        d_state=draw(st.integers(1, 8)), rank=draw(st.integers(1, 4)), width=draw(st.integers(2, 4)),
        d_model=draw(st.integers(1, 8)), conv_bias=draw(st.booleans()), out_bias=draw(st.booleans()),
        given_BC=draw(st.sampled_from(["none", "B", "C", "BC"])), proj_bias=draw(st.booleans()),
        with_D=draw(st.booleans()), with_bias=draw(st.booleans()),
        dtype=draw(st.sampled_from([torch.float32, torch.float64])), seed=draw(st.integers(0, 2**31 - 1)),
    )


def _inner_args(case: dict, bidirectional: bool = False) -> tuple[list[Any], dict[str, Any]]:
    """Positional ``(xz, conv w/b, x_proj, dt_proj, out_proj w/b, A[, A_b])`` and keyword B/C/D/biases."""
    g = torch.Generator().manual_seed(case["seed"])
    b, L, d, n, r, w, dt = (case[k] for k in ("batch", "length", "d_inner", "d_state", "rank", "width", "dtype"))
    pos = [
        _randn(g, b, 2 * d, L).to(dt),
        _randn(g, d, 1, w, scale=0.5).to(dt),
        _randn(g, d, scale=0.5).to(dt) if case["conv_bias"] else None,
        _randn(g, r + 2 * n, d, scale=d**-0.5).to(dt),
        _randn(g, d, r, scale=r**-0.5).to(dt),
        _randn(g, case["d_model"], d, scale=d**-0.5).to(dt),
        _randn(g, case["d_model"], scale=0.1).to(dt) if case["out_bias"] else None,
        -torch.exp(_randn(g, d, n, scale=0.5)),
    ]
    if bidirectional:
        pos.append(-torch.exp(_randn(g, d, n, scale=0.5)))
    kw = dict(
        B=_randn(g, d, n).to(dt) if "B" in case["given_BC"] else None,
        C=_randn(g, d, n).to(dt) if "C" in case["given_BC"] else None,
        D=_randn(g, d) if case["with_D"] else None,
        delta_bias=_randn(g, d, scale=0.5) - 2 if case["with_bias"] else None,
        B_proj_bias=_randn(g, n, scale=0.1).to(dt) if case["proj_bias"] else None,
        C_proj_bias=_randn(g, n, scale=0.1).to(dt) if case["proj_bias"] else None,
    )
    return pos, kw


@FAST
@given(case=inner_cases())
def test_mamba_inner_matches_mamba_inner_ref(up, case) -> None:
    pos, kw = _inner_args(case)
    assert_close(cpu_inner.mamba_inner_fn(*pos, **kw), up.mamba_inner_ref(*pos, **kw), RTOL[case["dtype"]])


@FAST
@given(case=inner_cases())
def test_mamba_inner_no_out_proj_matches_mamba_inner_ref(up, case) -> None:
    pos, kw = _inner_args(case)
    pos = pos[:5] + pos[7:]  # no out_proj weight / bias
    assert_close(cpu_inner.mamba_inner_fn_no_out_proj(*pos, **kw), up.mamba_inner_no_out_proj_ref(*pos, **kw),
                 RTOL[case["dtype"]])


@FAST
@given(case=inner_cases())
def test_bimamba_inner_matches_bimamba_inner_ref(up, case) -> None:
    """Vim's "v1" (shared conv / projections, own ``A_b``). A given time-invariant ``(d_inner, d_state)``
    B or C is flipped along its state axis by upstream's reference and CUDA function alike; the
    stand-in kept it until this comparison, and now does the same (no mixer passes one)."""
    pos, kw = _inner_args(case, bidirectional=True)
    assert_close(cpu_inner.bimamba_inner_fn(*pos, **kw), up.bimamba_inner_ref(*pos, **kw), RTOL[case["dtype"]])


# ---------------------------------------------------------------- causal conv1d
@FAST
@given(batch=st.integers(1, 3), dim=st.integers(1, 8), length=st.integers(1, 30), width=st.integers(2, 5),
       bias=st.booleans(), activation=st.sampled_from([None, "silu", "swish"]),
       dtypes=st.sampled_from([(torch.float32,) * 2, (torch.float64,) * 2, (torch.bfloat16, torch.float32),
                               (torch.float16, torch.float32)]),
       seed=st.integers(0, 2**31 - 1))
def test_causal_conv1d_matches_causal_conv1d_ref(up, batch, dim, length, width, bias, activation, dtypes,
                                                 seed) -> None:
    g = torch.Generator().manual_seed(seed)
    x_dtype, w_dtype = dtypes
    x = _randn(g, batch, dim, length).to(x_dtype)
    weight, b = _randn(g, dim, width).to(w_dtype), _randn(g, dim).to(w_dtype) if bias else None
    rtol = ROUNDING[x_dtype]
    ref = up.causal_conv1d_ref(x, weight, b, activation)
    assert_close(cpu_conv.causal_conv1d_fn(x, weight, b, activation), ref, rtol)
    assert_close(cpu_conv.causal_conv1d_fn(x, weight[:, None], b, activation), ref, rtol)  # nn.Conv1d layout
    # decoding step by step from a zero state reproduces the same output, on both sides
    state_ours = torch.zeros(batch, dim, width, dtype=x_dtype)
    state_ref = state_ours.clone()
    for t in range(length):
        step_ours = cpu_conv.causal_conv1d_update(x[:, :, t], state_ours, weight, b, activation)
        step_ref = up.causal_conv1d_update_ref(x[:, :, t], state_ref, weight, b, activation)
        assert_close(step_ours, step_ref, rtol)
        assert torch.equal(state_ours, state_ref)
        assert_close(step_ref, ref[:, :, t], max(rtol, 1e-6))


# ---------------------------------------------------------------- RMSNorm / layer norm
@FAST
@given(rows=st.integers(1, 6), hidden=st.integers(1, 48), rms=st.booleans(), bias=st.booleans(),
       residual=st.booleans(), prenorm=st.booleans(), eps=st.sampled_from([1e-5, 1e-6, 1e-2]),
       dtype=st.sampled_from([torch.float32, torch.float64, torch.float16, torch.bfloat16]),
       seed=st.integers(0, 2**31 - 1))
def test_norms_match_layer_norm_ref_and_rms_norm_ref(up, rows, hidden, rms, bias, residual, prenorm, eps, dtype,
                                                     seed) -> None:
    """Same dtypes: ``upcast=False``. Half types: ``upcast=True``, the semantics of the Triton kernel
    (upstream's own tests compare it so); the prenorm sum is then float32 (``residual_in_fp32``)."""
    g = torch.Generator().manual_seed(seed)
    x = (_randn(g, rows, hidden, scale=2) + 1).to(dtype)
    r = _randn(g, rows, hidden).to(dtype) if residual else None
    w, b = (1 + _randn(g, hidden, scale=0.3)).to(dtype), _randn(g, hidden, scale=0.3).to(dtype) if bias else None
    half = dtype in (torch.float16, torch.bfloat16)
    ref_fn = up.rms_norm_ref if rms else up.layer_norm_ref
    ref = ref_fn(x, w, b, residual=r.float() if half and r is not None else r, eps=eps, prenorm=prenorm,
                 upcast=half)
    ours = cpu_norm.layer_norm_fn(x, w, b, residual=r.float() if half and r is not None else r, eps=eps,
                                  prenorm=prenorm, residual_in_fp32=half, is_rms_norm=rms)
    if rms:
        kw = dict(residual=r.float() if half and r is not None else r, prenorm=prenorm, residual_in_fp32=half)
        again = cpu_norm.rms_norm_fn(x, w, b, eps=eps, **kw)
        for a, o in zip(again if prenorm else [again], ours if prenorm else [ours], strict=True):
            assert torch.equal(a, o)
    rtol = ROUNDING[dtype]
    if prenorm:
        (ours, ours_sum), (ref, ref_sum) = ours, ref
        assert_close(ours_sum, ref_sum, rtol)
    assert_close(ours, ref, rtol)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_rms_norm_module_from_upstreams_state_dict(up, dtype) -> None:
    theirs = up.RMSNorm(48, eps=1e-5, dtype=dtype)
    with torch.no_grad():
        theirs.weight.add_(torch.randn(48, dtype=dtype) * 0.3)
    ours = cpu_norm.RMSNorm(48, dtype=dtype)
    ours.load_state_dict(theirs.state_dict(), strict=True)
    assert ours.eps == theirs.eps and ours.bias is None and theirs.bias is None
    x, res = torch.randn(4, 7, 48, dtype=dtype), torch.randn(4, 7, 48, dtype=dtype)
    rtol = ROUNDING[dtype]
    assert_close(ours(x), up.rms_norm_ref(x, theirs.weight, None, eps=theirs.eps), rtol)
    (out, summed), (ref, ref_sum) = ours(x, res, prenorm=True), up.rms_norm_ref(x, theirs.weight, None, res,
                                                                                 eps=theirs.eps, prenorm=True)
    assert_close(out, ref, rtol)
    assert_close(summed, ref_sum, rtol)


# ---------------------------------------------------------------- the Mamba mixer: a checkpoint's weights
def _perturbed(module: nn.Module, seed: int) -> dict[str, torch.Tensor]:
    """The module's state dict, every tensor moved off its initialisation, saved and loaded as a checkpoint."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn(p.shape, generator=g).to(p.dtype) * 0.2)
    buffer = io.BytesIO()
    torch.save(module.state_dict(), buffer)
    buffer.seek(0)
    return torch.load(buffer, weights_only=True)


MIXERS = [dict(bimamba=b, use_fast_path=f) for b in (True, False) for f in (True, False)]


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("kwargs", MIXERS, ids=[f"bimamba={m['bimamba']}-fast={m['use_fast_path']}" for m in MIXERS])
def test_mixer_checkpoint_runs_as_upstreams_mamba_on_its_reference_functions(up, kwargs, dtype) -> None:
    """Upstream's own ``Mamba`` (VideoMamba's fork, built by its ``__init__``, run by its ``forward`` on
    ``mamba_inner_ref`` / ``selective_scan_ref`` / ``causal_conv1d_ref``) vs the stand-in loaded from its
    state dict with ``strict=True``. Polaris builds every mixer as ``bimamba=True``."""
    torch.manual_seed(0)
    theirs = up.Mamba(d_model=32, d_state=8, d_conv=4, expand=2, dtype=dtype, **kwargs)
    checkpoint = _perturbed(theirs, seed=1)
    ours = Mamba(d_model=32, d_state=8, d_conv=4, expand=2, dtype=dtype, **kwargs)
    ours.load_state_dict(checkpoint, strict=True)
    x = torch.randn(3, 50, 32, dtype=dtype)
    with torch.no_grad():
        assert_close(ours(x), theirs(x), RTOL[dtype])


@pytest.mark.parametrize("bimamba", [True, False])
def test_mixer_weights_through_mamba_inner_ref(up, bimamba) -> None:
    """The stand-in's weights through ``mamba_inner_ref`` directly: for ``bimamba`` both directions as
    VideoMamba's forward combines them, ``out_proj(y + flip(y_b))`` = ``mamba_inner_ref(fwd) +
    flip(mamba_inner_ref(flipped xz, backward branch, no out_proj bias))`` (out_proj is linear)."""
    torch.manual_seed(2)
    ours = Mamba(d_model=24, d_state=16, bimamba=bimamba)
    _perturbed(ours, seed=3)
    x = torch.randn(2, 37, 24)
    with torch.no_grad():
        xz = F.linear(x, ours.in_proj.weight, ours.in_proj.bias).transpose(1, 2)
        ref = up.mamba_inner_ref(xz, ours.conv1d.weight, ours.conv1d.bias, ours.x_proj.weight, ours.dt_proj.weight,
                                 ours.out_proj.weight, ours.out_proj.bias, -torch.exp(ours.A_log.float()), None,
                                 None, ours.D.float(), delta_bias=ours.dt_proj.bias.float(), delta_softplus=True)
        if bimamba:
            ref = ref + up.mamba_inner_ref(
                xz.flip([-1]), ours.conv1d_b.weight, ours.conv1d_b.bias, ours.x_proj_b.weight,
                ours.dt_proj_b.weight, ours.out_proj.weight, None, -torch.exp(ours.A_b_log.float()), None, None,
                ours.D_b.float(), delta_bias=ours.dt_proj_b.bias.float(), delta_softplus=True).flip([1])
        assert_close(ours(x), ref, RTOL[torch.float32])


# ---------------------------------------------------------------- natten 0.21's 1-D neighbourhood attention
@pytest.fixture(scope="module")
def natten():
    """The real natten (>= 0.20), imported only for this module: any ``natten`` in ``sys.modules`` (e.g.
    the stand-in registered by another test) is set aside and put back afterwards."""
    family = [n for n in sys.modules if n == "natten" or n.startswith("natten.")]
    saved = {n: sys.modules.pop(n) for n in family}
    try:
        if importlib.util.find_spec("natten") is None:
            pytest.skip(f"natten is not installed: {NATTEN_HINT}")
        try:
            module = importlib.import_module("natten")
            functional = importlib.import_module("natten.functional")
        except Exception as exc:  # installed but broken: a failure, never a pass on the stand-in
            pytest.fail(f"natten is installed but does not import ({type(exc).__name__}: {exc}); {NATTEN_HINT}")
        assert not getattr(module, "__tracs_cpu__", False), "the stand-in, not the real natten, was imported"
        version = tuple(int(p) for p in module.__version__.split("+")[0].split(".")[:2])
        if version < (0, 20):
            pytest.skip(f"natten {module.__version__} is installed; this comparison uses natten >= 0.20's "
                        f"na1d: {NATTEN_HINT}")
        yield SimpleNamespace(na1d=functional.na1d, NeighborhoodAttention1D=module.NeighborhoodAttention1D,
                              version=module.__version__)
    finally:
        for n in [n for n in sys.modules if n == "natten" or n.startswith("natten.")]:
            del sys.modules[n]
        sys.modules.update(saved)


@st.composite
def window_cases(draw):
    kernel_size = draw(st.sampled_from([3, 5, 7, 9]))
    dilation = draw(st.integers(1, 4))
    causal = draw(st.booleans())
    # natten 0.21 on CPU (Flex Attention): head_dim a power of two in [8, 512]; a full-length window runs
    # as plain self attention, which has no causal CPU backend
    length = draw(st.integers(kernel_size * dilation + (1 if causal and dilation == 1 else 0),
                              kernel_size * dilation + 12))
    return dict(kernel_size=kernel_size, dilation=dilation, causal=causal, length=length,
                batch=draw(st.integers(1, 2)), heads=draw(st.integers(1, 3)),
                head_dim=draw(st.sampled_from([8, 16, 32])), seed=draw(st.integers(0, 2**31 - 1)))


def _ours_core(q, k, v, kernel_size, dilation, causal, scale):
    """The stand-in module's attention core on heads-last ``(B, L, H, D)`` tensors, as natten's na1d takes."""
    q, k, v = (t.transpose(1, 2) for t in (q, k, v))
    attn = na1d_qk(q * scale, k, kernel_size, dilation, is_causal=causal).softmax(dim=-1)
    return na1d_av(attn, v, kernel_size, dilation, is_causal=causal).transpose(1, 2)


@settings(max_examples=25, deadline=None)
@given(case=window_cases())
def test_neighborhood_attention_core_matches_natten_na1d(natten, case) -> None:
    """Windows at the borders (shifted inwards), dilation groups of unequal length, causal windows."""
    g = torch.Generator().manual_seed(case["seed"])
    q, k, v = (_randn(g, case["batch"], case["length"], case["heads"], case["head_dim"]) for _ in range(3))
    scale = case["head_dim"] ** -0.5
    ref = natten.na1d(q, k, v, kernel_size=case["kernel_size"], dilation=case["dilation"],
                      is_causal=case["causal"], scale=scale)
    ours = _ours_core(q, k, v, case["kernel_size"], case["dilation"], case["causal"], scale)
    assert_close(ours, ref, RTOL[torch.float32])


# Polaris wo_mamba's AgentEmbeddingLayer: (dim, heads, kernel) per level over 50 -> 25 -> 13 steps,
# dilation None; then dilated / causal variants
NA_MODULES = [(32, 2, 3, 1, False, 50), (64, 4, 3, 1, False, 25), (128, 8, 5, 1, False, 13),
              (32, 4, 5, 3, False, 23), (16, 2, 3, 2, True, 11)]


@pytest.mark.parametrize(("dim", "heads", "kernel_size", "dilation", "causal", "length"), NA_MODULES)
def test_neighborhood_attention_weights_through_natten(natten, dim, heads, kernel_size, dilation, causal,
                                                       length) -> None:
    """A wo_mamba checkpoint's ``qkv`` / ``proj`` weights: the stand-in vs natten's ``na1d`` between the
    same projections, and vs natten's own ``NeighborhoodAttention1D`` loading them with ``strict=True``."""
    torch.manual_seed(length)
    ours = NeighborhoodAttention1D(dim, num_heads=heads, kernel_size=kernel_size,
                                   dilation=None if dilation == 1 else dilation, is_causal=causal, qkv_bias=True,
                                   qk_scale=None, attn_drop=0.2, proj_drop=0.2).eval()
    checkpoint = _perturbed(ours, seed=length)
    assert sorted(checkpoint) == ["proj.bias", "proj.weight", "qkv.bias", "qkv.weight"]  # natten 0.17: no rpb
    x = torch.randn(3, length, dim)
    with torch.no_grad():
        out = ours(x)
        qkv = F.linear(x, checkpoint["qkv.weight"], checkpoint["qkv.bias"]).reshape(3, length, 3, heads, -1)
        attended = natten.na1d(qkv[:, :, 0], qkv[:, :, 1], qkv[:, :, 2], kernel_size=kernel_size, dilation=dilation,
                               is_causal=causal, scale=ours.scale)
        ref = F.linear(attended.reshape(3, length, dim), checkpoint["proj.weight"], checkpoint["proj.bias"])
        assert_close(out, ref, RTOL[torch.float32])
        theirs = natten.NeighborhoodAttention1D(dim, heads, kernel_size, dilation=dilation, is_causal=causal,
                                                qkv_bias=True, qk_scale=None).eval()
        theirs.load_state_dict(checkpoint, strict=True)
        assert_close(out, theirs(x), RTOL[torch.float32])
