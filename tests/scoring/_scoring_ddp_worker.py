"""Worker of the DDP metric test (own module: spawned processes import only this)."""

from __future__ import annotations

import os

import torch
import torch.distributed as dist

from tracs_plugins.metrics import ForecastMetrics
from tracs_plugins.vocabulary import AGENT_CLASSES


def random_batch(b: int, seed: int, k: int = 6, t: int = 12) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    traj = torch.randn(b, k, t, 2, generator=g, dtype=torch.float64).cumsum(2)
    prob = torch.softmax(torch.randn(b, k, generator=g, dtype=torch.float64) * 2, -1)
    gt = torch.randn(b, t, 2, generator=g, dtype=torch.float64).cumsum(1)
    cls = torch.randint(-1, len(AGENT_CLASSES), (b,), generator=g)
    return traj, prob, gt, cls


def ddp_worker(rank: int, world: int, port: int, queue) -> None:  # pragma: no cover - subprocess
    """Each rank scores every world-th scenario; rank 0 reports the synced result."""
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=world)
    torch.set_num_threads(1)
    traj, prob, gt, cls = random_batch(23, 6)
    idx = torch.arange(23)[rank::world]
    metric = ForecastMetrics()
    metric.update(traj[idx], prob[idx], gt[idx], cls[idx])
    out = {k: float(v) for k, v in metric.compute().items()}
    if rank == 0:
        queue.put(out)
    dist.barrier()
    dist.destroy_process_group()
