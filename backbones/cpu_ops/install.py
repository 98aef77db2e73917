"""Make ``import mamba_ssm`` / ``import natten`` resolve to the CPU stand-ins, only where the real one can't.

Opt-in: importing this module changes nothing. The upstream loaders call
:func:`install_cpu_mamba` / :func:`install_cpu_natten` when the user sets
``cpu_kernels: true``; each first imports the real package and keeps it if that works
(``"real"``), else registers module objects under the upstream names in ``sys.modules``
(``"cpu"``), each marked ``__tracs_cpu__ = True``. Calling again is a no-op.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import logging
import sys
import types
from collections.abc import Callable, Iterable
from typing import Literal, NamedTuple

__all__ = [
    "KernelStatus",
    "MARK",
    "install_cpu_mamba",
    "install_cpu_natten",
    "kernel_status",
    "set_aside",
    "uninstall_cpu_ops",
]

logger = logging.getLogger(__name__)

MARK = "__tracs_cpu__"
Active = Literal["real", "cpu"]
Layout = dict[str, dict[str, object]]

# what upstream imports from each package: a real install must provide all of it to be used
_MAMBA_PROBES = (
    "mamba_ssm.modules.mamba_simple",
    "mamba_ssm.ops.triton.layernorm",
    "mamba_ssm.utils.generation",
    "mamba_ssm.utils.hf",
)
_CONV_PROBES = ("causal_conv1d",)
_NATTEN_PROBES = ("natten",)
_NATTEN_ATTRS = (("natten", "NeighborhoodAttention1D"),)

_why_cpu: dict[str, str] = {}  # package -> why the real one was not used
_set_aside: dict[str, str] = {}  # package -> why its real install is not used by the upstream (wrong API)


def _mamba_layout() -> Layout:
    from backbones.cpu_ops import conv, inner, mamba, mamba_utils, norm, scan

    interface = {
        "selective_scan_fn": scan.selective_scan_fn,
        "selective_scan_ref": scan.selective_scan_ref,
        "mamba_inner_fn": inner.mamba_inner_fn,
        "mamba_inner_ref": inner.mamba_inner_ref,
        "mamba_inner_fn_no_out_proj": inner.mamba_inner_fn_no_out_proj,
        "bimamba_inner_fn": inner.bimamba_inner_fn,
        "bimamba_inner_ref": inner.bimamba_inner_ref,
    }
    layernorm = {
        "RMSNorm": norm.RMSNorm,
        "layer_norm_fn": norm.layer_norm_fn,
        "rms_norm_fn": norm.rms_norm_fn,
    }
    return {
        "mamba_ssm": {"__version__": "1.0.1+tracs.cpu", "Mamba": mamba.Mamba, **interface},
        "mamba_ssm.modules": {},
        "mamba_ssm.modules.mamba_simple": {
            "Mamba": mamba.Mamba,
            **interface,
            **layernorm,
            "causal_conv1d_fn": conv.causal_conv1d_fn,
            "causal_conv1d_update": conv.causal_conv1d_update,
            "selective_state_update": None,
        },
        "mamba_ssm.ops": {},
        "mamba_ssm.ops.selective_scan_interface": interface,
        "mamba_ssm.ops.triton": {},
        "mamba_ssm.ops.triton.layernorm": layernorm,
        "mamba_ssm.utils": {},
        "mamba_ssm.utils.generation": {
            "GenerationMixin": mamba_utils.GenerationMixin,
            "InferenceParams": mamba_utils.InferenceParams,
        },
        "mamba_ssm.utils.hf": {
            "load_config_hf": mamba_utils.load_config_hf,
            "load_state_dict_hf": mamba_utils.load_state_dict_hf,
        },
    }


def _conv_layout() -> Layout:
    from backbones.cpu_ops import conv

    names = {n: getattr(conv, n) for n in conv.__all__}
    return {
        "causal_conv1d": {"__version__": "1.0.0+tracs.cpu", **names},
        "causal_conv1d.causal_conv1d_interface": names,
    }


def _natten_layout() -> Layout:
    from backbones.cpu_ops import natten

    return {
        "natten": {
            "__version__": "0.17.5+tracs.cpu",
            "NeighborhoodAttention1D": natten.NeighborhoodAttention1D,
        },
        "natten.functional": {"na1d_qk": natten.na1d_qk, "na1d_av": natten.na1d_av},
    }


def _family(top: str) -> list[str]:
    return [n for n in sys.modules if n == top or n.startswith(top + ".")]


def _is_ours(name: str) -> bool:
    return bool(getattr(sys.modules.get(name), MARK, False))


def _real_problem(top: str, probes: Iterable[str], attrs: Iterable[tuple[str, str]] = ()) -> str | None:
    """None if the real ``top`` imports with everything upstream needs, else why not.

    A package that is installed but fails to import (missing CUDA libraries, no triton)
    counts as unusable; its half-imported modules are removed from ``sys.modules``.
    """
    if top not in sys.modules and importlib.util.find_spec(top) is None:
        return f"{top} is not installed"
    try:
        for name in probes:
            importlib.import_module(name)
        for module, attr in attrs:
            getattr(importlib.import_module(module), attr)
    except Exception as exc:  # any import-time failure means: not usable here; reported, not hidden
        for name in _family(top):
            del sys.modules[name]
        return f"{top} is installed but does not import: {type(exc).__name__}: {exc}"
    return None


def _register(layout: Layout) -> None:
    """Module objects for each upstream name (parents first), marked and linked to their parents."""
    for name, attrs in layout.items():
        is_package = any(other.startswith(name + ".") for other in layout)
        module = types.ModuleType(name, f"CPU stand-in registered by {__name__} (pure PyTorch).")
        module.__spec__ = importlib.machinery.ModuleSpec(name, None, is_package=is_package)
        if is_package:
            module.__path__ = []
        module.__dict__.update(attrs)
        module.__all__ = sorted(n for n in attrs if not n.startswith("_"))
        setattr(module, MARK, True)
        sys.modules[name] = module
        parent, _, child = name.rpartition(".")
        if parent:
            setattr(sys.modules[parent], child, module)


def _install(
    top: str, probes: Iterable[str], attrs: Iterable[tuple[str, str]], layout: Callable[[], Layout]
) -> Active:
    if _is_ours(top):
        return "cpu"
    problem = _set_aside.get(top) or _real_problem(top, probes, attrs)
    if problem is None:
        return "real"
    _register(layout())
    _why_cpu[top] = problem
    logger.info("using the pure-PyTorch CPU stand-in for %s (%s)", top, problem)
    return "cpu"


def set_aside(top: str, why: str) -> None:
    """Take a real ``top`` of the wrong API out of ``sys.modules`` so the next install registers ours.

    Its module objects stay alive where they are referenced (a test may hold natten 0.21 as a
    reference); only the names go. The next :func:`install_cpu_mamba` / :func:`install_cpu_natten`
    then finds it unusable for the upstream and registers the stand-in.
    """
    for name in _family(top):
        del sys.modules[name]
    _set_aside[top] = why
    logger.info("%s set aside for the pure-PyTorch CPU stand-in: %s", top, why)


def install_cpu_mamba() -> Active:
    """``mamba_ssm`` (and ``causal_conv1d`` if that is unusable too) from :mod:`backbones.cpu_ops`.

    Returns:
        ``"real"`` if the real ``mamba_ssm`` imports (then nothing is installed), else ``"cpu"``.
    """
    active = _install("mamba_ssm", _MAMBA_PROBES, (), _mamba_layout)
    if active == "cpu":
        _install("causal_conv1d", _CONV_PROBES, (), _conv_layout)
    return active


def install_cpu_natten() -> Active:
    """``natten`` (``NeighborhoodAttention1D``, ``natten.functional.na1d_qk/na1d_av``) likewise."""
    return _install("natten", _NATTEN_PROBES, _NATTEN_ATTRS, _natten_layout)


class KernelStatus(NamedTuple):
    """What ``import <package>`` gives right now: ``"real"``, ``"cpu"`` or ``"none"`` (not imported yet)."""

    package: str
    active: Literal["real", "cpu", "none"]
    detail: str

    def __str__(self) -> str:
        return f"{self.package}: {self.active} ({self.detail})"


def kernel_status() -> dict[str, KernelStatus]:
    """Per package, which implementation is active; imports nothing (safe in error messages)."""
    out = {}
    for top in ("mamba_ssm", "causal_conv1d", "natten"):
        if _is_ours(top):
            status = KernelStatus(
                top,
                "cpu",
                "pure-PyTorch stand-in from backbones.cpu_ops; " + _why_cpu.get(top, "real package not used"),
            )
        elif top in sys.modules:
            status = KernelStatus(top, "real", f"imported from {getattr(sys.modules[top], '__file__', '?')}")
        elif importlib.util.find_spec(top) is not None:
            status = KernelStatus(top, "none", "installed, not imported yet")
        else:
            status = KernelStatus(
                top, "none", "not installed; the install_cpu_*() functions would use the stand-in"
            )
        out[top] = status
    return out


def uninstall_cpu_ops() -> list[str]:
    """Remove every module these functions registered (marked ones only); returns their names."""
    removed = [n for n in list(sys.modules) if _is_ours(n)]
    for name in removed:
        del sys.modules[name]
        _why_cpu.pop(name, None)
        _set_aside.pop(name, None)
    return removed
