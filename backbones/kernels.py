"""One check of the CUDA-kernel packages DeMo and Polaris import: usable, the right fork, or the CPU stand-in.

DeMo and Polaris master import ``mamba_ssm`` (VideoMamba's fork: ``Mamba(..., bimamba=...)``)
and its Triton ``RMSNorm``; Polaris wo_mamba imports natten's ``NeighborhoodAttention1D`` with
the 0.17 constructor (``attn_drop``, ``rel_pos_bias``). :func:`require_kernels` makes the one a
model needs importable, or says what to install:

* ``cpu_kernels=False``: the real package must import and be the right API; else
  :class:`~backbones.upstream.UpstreamError` with the install hint or ``cpu_kernels: true``.
* ``cpu_kernels=True``: a real package that imports *and* has the right API is kept (on a GPU
  machine the stand-in is never used); otherwise the pure-PyTorch stand-ins of
  :mod:`backbones.cpu_ops` are registered under the upstream names. A natten of another API
  (>= 0.20, which has no ``attn_drop``) is set aside for the stand-in, with a log line.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from typing import Literal

from backbones.upstream import UpstreamError

__all__ = ["MAMBA_HINT", "NATTEN_HINT", "require_kernels"]

Kernel = Literal["mamba", "natten"]

MAMBA_HINT = ("build VideoMamba's mamba_ssm fork (CUDA; Polaris vendors it: `pip install ./third_party/causal-conv1d "
              "--no-build-isolation && pip install ./third_party/mamba --no-build-isolation` in a Polaris checkout), "
              "or pass cpu_kernels: true (--model.backbone.init_args.cpu_kernels true) for the pure-PyTorch kernels "
              "of backbones/cpu_ops")
NATTEN_HINT = ("install natten 0.17.x (the Polaris README's `pip3 install natten==0.17.3+torch210cu118` from natten's "
               "wheel index; later natten lacks attn_drop and rpb, so checkpoints would not load), or pass "
               "cpu_kernels: true (a natten-0.17-compatible NeighborhoodAttention1D in backbones/cpu_ops)")


def _api_problem(kernel: Kernel) -> str | None:
    """None if the imported package is the API the upstream is written for, else what is wrong."""
    if kernel == "mamba":
        mamba = importlib.import_module("mamba_ssm.modules.mamba_simple").Mamba
        importlib.import_module("mamba_ssm.ops.triton.layernorm").RMSNorm  # noqa: B018
        if "bimamba" not in inspect.signature(mamba.__init__).parameters:
            return (f"the mamba_ssm here ({inspect.getsourcefile(mamba)}) has no `bimamba` argument: it is not "
                    "VideoMamba's fork, whose Mamba is bidirectional (parameters A_b_log, conv1d_b, x_proj_b, "
                    "dt_proj_b, D_b), so upstream checkpoints would not load")
        return None
    attention = importlib.import_module("natten").NeighborhoodAttention1D
    if "attn_drop" not in inspect.signature(attention.__init__).parameters:
        version = getattr(sys.modules.get("natten"), "__version__", "?")
        return f"the installed natten {version}'s NeighborhoodAttention1D takes no attn_drop: not the 0.17 API"
    return None


def require_kernels(who: str, kernel: Kernel, cpu_kernels: bool) -> str:
    """Make ``kernel`` importable for ``who``'s model: ``"real"`` or ``"cpu"``, or raise saying what to do."""
    from backbones.cpu_ops.install import MARK, install_cpu_mamba, install_cpu_natten, set_aside

    top, hint = ("mamba_ssm", MAMBA_HINT) if kernel == "mamba" else ("natten", NATTEN_HINT)
    if cpu_kernels:
        kind = install_cpu_mamba() if kernel == "mamba" else install_cpu_natten()
        if kind == "real":
            try:
                problem = _api_problem(kernel)
            except Exception as exc:  # installed but unusable here
                problem = f"{type(exc).__name__}: {exc}"
            if problem is None:
                return "real"
            set_aside(top, problem)  # the real package stays importable by module object, not by name
            kind = install_cpu_mamba() if kernel == "mamba" else install_cpu_natten()
        return kind
    if getattr(sys.modules.get(top), MARK, False):
        raise UpstreamError(f"{who} needs {top}, which is the CPU stand-in in this process (an earlier cpu_kernels: "
                            f"true installed it) but this model did not ask for it; pass cpu_kernels: true, or run "
                            f"in a fresh process with {top} installed")
    try:
        problem = _api_problem(kernel)
    except Exception as exc:  # not installed, or installed without its CUDA libraries / triton
        raise UpstreamError(f"{who} needs {top}, which does not import here ({type(exc).__name__}: {exc}): "
                            f"{hint}") from exc
    if problem:
        raise UpstreamError(f"{who}: {problem}; {hint}")
    return "real"
