"""Opt-in pure-PyTorch stand-ins for the CUDA-only packages DeMo and Polaris import.

``mamba_ssm`` (VideoMamba's fork, with Vision Mamba's ``bimamba_type`` too), ``causal_conv1d``
and ``natten`` (0.17's ``NeighborhoodAttention1D``), with upstream's module and parameter
names so upstream checkpoints load unchanged. Importing this package changes nothing;
:func:`install_cpu_mamba` / :func:`install_cpu_natten` register the stand-ins under the
upstream import names, and only where the real package does not import.
"""

from backbones.cpu_ops.install import (
    KernelStatus,
    install_cpu_mamba,
    install_cpu_natten,
    kernel_status,
    uninstall_cpu_ops,
)

__all__ = ["KernelStatus", "install_cpu_mamba", "install_cpu_natten", "kernel_status", "uninstall_cpu_ops"]
