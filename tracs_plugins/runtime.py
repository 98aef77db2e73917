"""Process-level settings every stage shares: torch's thread count and a quiet terminal.

Threads: torch defaults to one intra-op thread per core. When a stage also runs data
loader workers or scoring processes, or the machine is shared, those threads compete
for the same cores and OpenMP's spin-waiting turns the competition into a slowdown of
up to ~30x per training step (measured on the 2-core development machine with another
job running). Every stage therefore asks :func:`configure_threads` for its count: the
cores this process may use, minus the processes the stage starts beside it, at least 1
and at most 8 (small models gain nothing beyond that on CPU).
"""

from __future__ import annotations

import logging
import os
import warnings

__all__ = ["available_cores", "choose_threads", "configure_threads", "quiet_libraries"]

log = logging.getLogger(__name__)

#: Upper bound of intra-op threads chosen automatically.
MAX_AUTO_THREADS = 8


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity; ``os.cpu_count()`` where that is unknown)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def choose_threads(other_processes: int = 0, requested: int | None = None) -> int:
    """Intra-op threads for a stage that runs ``other_processes`` busy processes beside this one."""
    if requested is not None:
        if int(requested) < 1:
            raise ValueError(f"Expected `torch_threads` >= 1 or None (automatic) but got {requested!r}")
        return int(requested)
    return max(1, min(MAX_AUTO_THREADS, available_cores() - max(0, int(other_processes))))


def configure_threads(other_processes: int = 0, requested: int | None = None) -> int:
    """Set torch's intra-op threads by :func:`choose_threads`; returns the number set."""
    import torch

    n = choose_threads(other_processes, requested)
    if torch.get_num_threads() != n:
        torch.set_num_threads(n)
    log.debug("torch intra-op threads: %d (%d cores, %d other processes)", n, available_cores(), other_processes)
    return n


class _DropTips(logging.Filter):
    """Lightning's advertisements ("💡 Tip: ... try installing litlogger") on every Trainer."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "💡" not in str(record.msg)


def quiet_libraries() -> None:
    """Keep the terminal for progress and results: no library tips, no deprecation noise of ours, and
    each Lightning line once (call it after ``logging.basicConfig``)."""
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero"):
        target = logging.getLogger(name)
        if not any(isinstance(f, _DropTips) for f in target.filters):
            target.addFilter(_DropTips())
    if logging.getLogger().handlers:  # configure logging before calling this
        for name in ("lightning", "pytorch_lightning"):
            own = logging.getLogger(name)
            for handler in list(own.handlers):  # Lightning's own printer: the root's prints each line again
                if type(handler) is logging.StreamHandler:
                    own.removeHandler(handler)
    os.environ.setdefault("WANDB_SILENT", "true")
    warnings.filterwarnings("ignore", category=DeprecationWarning, module="torch_geometric")
    warnings.filterwarnings("ignore", message=r".*does not have many workers.*")
    warnings.filterwarnings("ignore", message=r".*custom batch sampler.*")
    warnings.filterwarnings("ignore", message=r"Experiment logs directory .* exists and is not empty")
    warnings.filterwarnings("ignore", message="LightningCLI's args parameter is intended")
    # other libraries' deprecations about their own internals, not actionable by a user of tracs
    warnings.filterwarnings("ignore", message=r".*LeafSpec.*")  # lightning's pytree use of torch
    warnings.filterwarnings("ignore", message=r".*inplace keyword.*")  # av2's submission writer on pandas 3
    warnings.filterwarnings("ignore", message=r"(?s).*was deprecated in v4\.")  # lightning's use of jsonargparse
