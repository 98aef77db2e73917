"""The CPU NeighborhoodAttention1D against a full masked softmax built from natten 0.17's kernel rules.

The reference transcribes natten's CPU kernel helpers (``get_window_start``,
``get_window_end``, ``get_pb_start`` in ``natten_cpu_commons.h``) one query at a time, so
the vectorised index table of the implementation is checked against a separate derivation.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from upstream_helpers import run_python

from backbones.cpu_ops.natten import NeighborhoodAttention1D, na1d_av, na1d_qk, neighborhood_indices

REPO_ROOT = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------- natten 0.17's scalar rules
def window_start(index, length, kernel_size, nb, dilation, causal):
    dilation_idx, index_pdp = index % dilation, index // dilation
    length_pdp = (length + dilation - 1) // dilation
    num_padded = length_pdp * dilation - length
    length_pdp -= 1 if dilation_idx >= dilation - num_padded else 0
    if causal:
        start = max(index_pdp - kernel_size + 1, 0)
    else:
        start = max(index_pdp - nb, 0) + (index_pdp + nb >= length_pdp) * (length_pdp - index_pdp - nb - 1)
    return start * dilation + dilation_idx


def window_end(index, start, length, kernel_size, dilation, causal):
    return min(length, index + dilation) if causal else min(length, start + kernel_size * dilation)


def pb_start(index, length, kernel_size, nb, dilation):
    if dilation <= 1:
        return nb + (index < nb) * (nb - index) + (index + nb >= length) * (length - index - 1 - nb)
    if index - nb * dilation < 0:
        return kernel_size - 1 - index // dilation
    if index + nb * dilation >= length:
        return (length - index - 1) // dilation
    return nb


def reference_attention(q, k, v, kernel_size, dilation, rpb=None, causal=False):
    """softmax over the full L x L logits (q already scaled) + bias, masked to each query's window."""
    q, k, v = q.double(), k.double(), v.double()
    heads, length = q.shape[1], q.shape[2]
    nb = kernel_size // 2
    logits = q @ k.transpose(-1, -2)
    bias = torch.zeros(heads, length, length, dtype=torch.float64)
    inside = torch.zeros(length, length, dtype=torch.bool)
    for i in range(length):
        start = window_start(i, length, kernel_size, nb, dilation, causal)
        end = window_end(i, start, length, kernel_size, dilation, causal)
        for ki in range(kernel_size):
            j = start + ki * dilation
            if j < end:
                inside[i, j] = True
                if rpb is not None:
                    bias[:, i, j] = rpb[:, pb_start(i, length, kernel_size, nb, dilation) + ki].double()
    attn = (logits + bias).masked_fill(~inside, float("-inf")).softmax(dim=-1)
    return attn @ v, inside


def module_reference(na: NeighborhoodAttention1D, x: torch.Tensor) -> torch.Tensor:
    B, L, C = x.shape
    qkv = x.double() @ na.qkv.weight.double().T + (na.qkv.bias.double() if na.qkv.bias is not None else 0)
    qkv = qkv.reshape(B, L, 3, na.num_heads, na.head_dim).permute(2, 0, 3, 1, 4)
    out, _ = reference_attention(
        qkv[0] * na.scale, qkv[1], qkv[2], na.kernel_size[0], na.dilation[0], na.rpb, na.is_causal[0]
    )
    out = out.permute(0, 2, 1, 3).reshape(B, L, C)
    return out @ na.proj.weight.double().T + na.proj.bias.double()


# ---------------------------------------------------------------- the attention itself
@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    kernel_size=st.sampled_from([3, 5, 7]),
    dilation=st.integers(1, 4),
    extra=st.integers(0, 9),
    heads=st.sampled_from([1, 2, 4]),
    rel_pos_bias=st.booleans(),
    causal=st.booleans(),
    qk_scale=st.sampled_from([None, 0.3]),
)
def test_module_equals_a_masked_softmax_over_natten_windows(
    seed, kernel_size, dilation, extra, heads, rel_pos_bias, causal, qk_scale
):
    assume(not (causal and rel_pos_bias))  # natten has no bias for causal windows
    torch.manual_seed(seed)
    length, dim = kernel_size * dilation + extra, 4 * heads  # from L == kernel_size * dilation upwards
    na = NeighborhoodAttention1D(
        dim,
        heads,
        kernel_size,
        dilation=dilation,
        is_causal=causal,
        rel_pos_bias=rel_pos_bias,
        qk_scale=qk_scale,
    ).double()
    if na.rpb is not None:
        with torch.no_grad():
            na.rpb.normal_()  # visible biases (the init is std 0.02)
    x = torch.randn(2, length, dim, dtype=torch.float64)
    torch.testing.assert_close(na(x), module_reference(na, x), rtol=1e-10, atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(kernel_size=st.sampled_from([3, 5, 7, 9]), dilation=st.integers(1, 5), extra=st.integers(0, 12))
def test_every_query_sees_kernel_size_keys_of_its_dilation_group(kernel_size, dilation, extra):
    length = kernel_size * dilation + extra
    keys, rpb_index, valid = neighborhood_indices(length, kernel_size, dilation)
    _, inside = reference_attention(
        torch.zeros(1, 1, length, 1),
        torch.zeros(1, 1, length, 1),
        torch.zeros(1, 1, length, 1),
        kernel_size,
        dilation,
    )
    got = torch.zeros(length, length, dtype=torch.bool)
    got[torch.arange(length)[:, None], keys] = True
    assert torch.equal(got, inside) and bool(valid.all())
    assert bool(((keys - torch.arange(length)[:, None]) % dilation == 0).all())
    assert rpb_index.min() >= 0 and rpb_index.max() <= 2 * kernel_size - 2


def test_float32_module_is_within_1e5_of_the_float64_reference():
    torch.manual_seed(0)
    na = NeighborhoodAttention1D(32, 4, 5, dilation=2, rel_pos_bias=True)
    x = torch.randn(3, 13, 32)
    torch.testing.assert_close(na(x).double(), module_reference(na, x), rtol=1e-5, atol=1e-5)


def test_functional_ops_compose_to_the_module():
    torch.manual_seed(0)
    q, k, v = torch.randn(3, 2, 4, 11, 8).unbind(0)
    rpb = torch.randn(4, 5)
    attn = na1d_qk(q, k, kernel_size=3, dilation=(2,), rpb=rpb)
    assert attn.shape == (2, 4, 11, 3)
    out = na1d_av(attn.softmax(-1), v, (3,), 2)
    ref, _ = reference_attention(q, k, v, 3, 2, rpb)
    torch.testing.assert_close(out.double(), ref, rtol=1e-5, atol=1e-5)
    causal = na1d_qk(q, k, 3, is_causal=True)
    assert torch.isinf(causal[:, :, 0, 1:]).all() and torch.isfinite(causal[:, :, 2:]).all()


def test_too_short_inputs_and_unsupported_arguments_fail_as_natten_does():
    na = NeighborhoodAttention1D(8, 2, kernel_size=5, dilation=2)
    na(torch.zeros(1, 10, 8))
    with pytest.raises(ValueError, match="greater than or equal to the product of kernel size and dilation"):
        na(torch.zeros(1, 9, 8))
    with pytest.raises(ValueError, match="rank-3"):
        na(torch.zeros(10, 8))
    with pytest.raises(NotImplementedError, match="odd kernel sizes"):
        NeighborhoodAttention1D(8, 2, kernel_size=4)
    with pytest.raises(ValueError, match="greater than 1"):
        NeighborhoodAttention1D(8, 2, kernel_size=1)
    with pytest.raises(NotImplementedError, match="positional biases"):
        NeighborhoodAttention1D(8, 2, kernel_size=3, is_causal=True, rel_pos_bias=True)


# ---------------------------------------------------------------- names as natten 0.17 (and <= 0.15's bias)
@pytest.mark.parametrize(
    ("kwargs", "extra"),
    [
        (dict(), {}),
        (dict(rel_pos_bias=True), {"rpb": (4, 9)}),
        (dict(bias=True), {"rpb": (4, 9)}),
        (dict(qkv_bias=False), {"-qkv.bias": None}),
    ],
)
def test_parameter_names_and_shapes_are_nattens(kwargs, extra):
    na = NeighborhoodAttention1D(16, num_heads=4, kernel_size=5, **kwargs)
    expected = {"qkv.weight": (48, 16), "qkv.bias": (48,), "proj.weight": (16, 16), "proj.bias": (16,)}
    for name, shape in extra.items():
        if name.startswith("-"):
            expected.pop(name[1:])
        else:
            expected[name] = shape
    assert {n: tuple(p.shape) for n, p in na.state_dict().items()} == expected
    again = NeighborhoodAttention1D(16, num_heads=4, kernel_size=5, **kwargs)
    again.load_state_dict(na.state_dict(), strict=True)
    x = torch.randn(2, 7, 16)
    torch.testing.assert_close(again(x), na(x), rtol=0, atol=0)


def test_attributes_follow_natten_017():
    na = NeighborhoodAttention1D(12, num_heads=3, kernel_size=[7], dilation=None, qk_scale=None)
    assert (na.kernel_size, na.dilation, na.is_causal) == (
        (7,),
        (1,),
        (False,),
    )  # Polaris passes dilation=None
    assert na.head_dim == 4 and na.scale == 4**-0.5 and na.rpb is None
    assert "has_bias=False" in repr(na)


# ---------------------------------------------------------------- install (subprocesses: clean sys.modules)


def test_install_cpu_natten_registers_a_marked_idempotent_natten():
    run_python("""
        import importlib.util, sys
        from backbones.cpu_ops import install_cpu_natten, kernel_status, uninstall_cpu_ops
        assert "natten" not in sys.modules
        if importlib.util.find_spec("natten") is not None:  # e.g. natten 0.21, the reference of
            from backbones.cpu_ops.install import set_aside  # test_cpu_ops_upstream_refs.py: set it
            set_aside("natten", "another API is installed")  # aside, as require_kernels does
        assert install_cpu_natten() == "cpu"
        module = sys.modules["natten"]
        assert install_cpu_natten() == "cpu" and sys.modules["natten"] is module
        from natten import NeighborhoodAttention1D
        from natten.functional import na1d_qk, na1d_av
        import backbones.cpu_ops.natten as ours
        assert NeighborhoodAttention1D is ours.NeighborhoodAttention1D and module.__tracs_cpu__
        assert sys.modules["natten.functional"].__tracs_cpu__
        assert not any(n.startswith("mamba_ssm") for n in sys.modules)
        assert kernel_status()["natten"].active == "cpu"
        assert uninstall_cpu_ops() and "natten" not in sys.modules
    """)


@pytest.mark.parametrize(
    ("init", "expected"), [("class NeighborhoodAttention1D: pass\n", "real"), ("", "cpu")]
)
def test_a_real_natten_is_kept_only_if_it_has_the_module(tmp_path, init, expected):
    (tmp_path / "natten").mkdir()
    (tmp_path / "natten" / "__init__.py").write_text(init)
    run_python(
        f"""
        import sys
        from backbones.cpu_ops import install_cpu_natten
        assert install_cpu_natten() == {expected!r}
        from natten import NeighborhoodAttention1D
        assert getattr(sys.modules["natten"], "__tracs_cpu__", False) == ({expected!r} == "cpu")
    """,
        extra_path=tmp_path,
    )


# ---------------------------------------------------------------- Polaris (wo_mamba) checkout, opt-in
def test_polaris_wo_mamba_agent_embedding_runs_on_cpu_with_the_stand_in():
    root = os.environ.get("TRACS_POLARIS_WO_MAMBA_ROOT")
    if not root:
        pytest.skip(
            "set TRACS_POLARIS_WO_MAMBA_ROOT to a LogosRoboticsGroup/Polaris (branch wo_mamba) checkout "
            "to enable"
        )
    assert (Path(root) / "src" / "model" / "layers" / "agent_embedding.py").is_file(), root
    out = run_python(
        f"import sys; sys.path.insert(0, {root!r})",
        """
        try:
            import timm  # noqa: F401  (upstream imports DropPath from timm)
        except Exception as exc:
            raise SystemExit("timm is a declared dependency of the upstream backbones but does not import: "
                             f"{type(exc).__name__}: {exc} "
                             "(timm needs a torchvision matching the installed torch)")
        import torch
        from backbones.cpu_ops.natten import NeighborhoodAttention1D
        from backbones.kernels import require_kernels
        # as the forecaster does: a natten of another API (e.g. 0.21, installed as a test reference) is set aside
        assert require_kernels("Polaris wo_mamba", "natten", cpu_kernels=True) == "cpu"
        from src.model.layers.agent_embedding import AgentEmbeddingLayer
        torch.manual_seed(0)
        layer = AgentEmbeddingLayer(10, 32, drop_path_rate=0.2)  # as Polaris' ModelForecast builds it
        attn = [m for m in layer.modules() if isinstance(m, NeighborhoodAttention1D)]
        assert len(attn) == 6 and all(m.rpb is None for m in attn)  # natten 0.17's default: no rpb
        again = AgentEmbeddingLayer(10, 32, drop_path_rate=0.2)
        again.load_state_dict(layer.state_dict(), strict=True)
        out = layer(torch.randn(4, 10, 50))
        assert out.shape == (4, 128) and torch.isfinite(out).all()
        out.sum().backward()
        layer.eval()
        names = {".".join(n.split(".")[-2:]) for n in layer.state_dict() if ".attn." in n}
        print("ok", sorted(names))
    """,
    )
    assert "ok" in out and "qkv.weight" in out
