"""Synthetic prediction caches and TraCS scores for the trust tests (no backbone, no scenes).

The TraCS scores carry a learnable signal: for buses and pedestrians they peak on the
candidate closest to the ground truth, for the other classes they are noise. So a
fitted gate can beat "always fuse" and "never fuse", as in the paper.
"""

from __future__ import annotations

import io
from pathlib import Path

import pytest
import torch

from tracs_plugins.cache import write_chunk, write_manifest
from tracs_plugins.files import atomic_write_bytes


def synthetic_split(n: int, seed: int, k: int = 6, t: int = 12, d: int = 8) -> dict:
    g = torch.Generator().manual_seed(seed)
    agent_class = torch.randint(0, 5, (n,), generator=g)
    origin = torch.randn(n, 2, generator=g, dtype=torch.float64) * 100.0
    steps = torch.arange(1, t + 1, dtype=torch.float64)
    heading = torch.rand(n, k, generator=g, dtype=torch.float64) * 6.283
    speed = 0.5 + 2.0 * torch.rand(n, k, generator=g, dtype=torch.float64)
    vel = torch.stack([heading.cos(), heading.sin()], -1) * speed[..., None]  # [n, k, 2]
    traj = origin[:, None, None, :] + steps[None, None, :, None] * vel[:, :, None, :]
    true_mode = torch.randint(0, k, (n,), generator=g)
    gt = traj[torch.arange(n), true_mode] + 0.3 * torch.randn(n, t, 2, generator=g, dtype=torch.float64)
    logits = torch.randn(n, k, generator=g)
    p_bb = torch.softmax(logits, -1)
    ade = torch.linalg.vector_norm(traj - gt[:, None], dim=-1).mean(-1)
    informative = (agent_class == 1) | (agent_class == 4)
    sym_logits = torch.where(informative[:, None], -ade.float(), torch.randn(n, k, generator=g))
    p_tr = torch.softmax(sym_logits, -1)
    focal = torch.randn(n, d, generator=g) + informative[:, None].float()
    scene = torch.randn(n, d, generator=g)
    ids = [f"s{seed}_{i:05d}" for i in range(n)]
    return {
        "scenario_id": ids,
        "track_id": [f"focal_{i}" for i in range(n)],
        "agent_class": agent_class.long(),
        "trajectories": traj.float(),
        "probabilities": p_bb.float(),
        "focal_embedding": focal.float(),
        "scene_embedding": scene.float(),
        "gt_positions": gt.float(),
        "gt_valid": torch.ones(n, t, dtype=torch.bool),
        "symbolic": p_tr.float(),
        "origin": origin,
    }


def write_cache(cache_dir: Path, data: dict, chunk: int = 64, drop: tuple[str, ...] = ()) -> Path:
    """Write ``data`` as cache chunks of ``chunk`` rows (keys in ``drop`` left out)."""
    n = len(data["scenario_id"])
    keys = [k for k in data if k not in ("symbolic", "origin")]
    for i, start in enumerate(range(0, n, chunk)):
        sl = slice(start, start + chunk)
        write_chunk(cache_dir, i, {k: data[k][sl] for k in keys if k not in drop})
    write_manifest(cache_dir, {"backbone": "synthetic", "latent_dim": int(data["focal_embedding"].shape[1])})
    return cache_dir


def write_symbolic(path: Path, data: dict) -> Path:
    buffer = io.BytesIO()
    torch.save({"scenario_id": data["scenario_id"], "symbolic": data["symbolic"], "origin": data["origin"]}, buffer)
    atomic_write_bytes(path, buffer.getvalue())
    return path



@pytest.fixture
def make_split():
    return synthetic_split


@pytest.fixture(scope="session")
def synth():
    """The helpers of this module (tests may not import conftest)."""
    import types

    return types.SimpleNamespace(split=synthetic_split, write_cache=write_cache, write_symbolic=write_symbolic)


@pytest.fixture
def fast_config():
    """Paper settings except a short schedule (the defaults stay the paper's)."""
    from tracs_plugins.trust.config import TrustConfig

    return TrustConfig(max_epochs=6, batch_size=64, early_stop_patience=3, plateau_patience=1, grid_size=200)


@pytest.fixture
def synthetic_caches(tmp_path):
    """val (400 scenarios) and test (300) caches with symbolic-score files."""
    val, test = synthetic_split(400, seed=1), synthetic_split(300, seed=2)
    out = {}
    for name, data in (("val", val), ("test", test)):
        cache = write_cache(tmp_path / f"cache_{name}", data)
        out[name] = (cache, write_symbolic(tmp_path / f"symbolic_{name}.pt", data), data)
    return out


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """The trust tests use tiny tensors: one intra-op thread avoids contention on shared CPUs."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
