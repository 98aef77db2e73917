"""Benchmark: CPU forward time of each upstream backbone and what the latent hooks add to it.

For every backbone whose checkout is configured (``TRACS_QCNET_ROOT``, ``TRACS_DEMO_ROOT``,
``TRACS_POLARIS_ROOT``, ``TRACS_POLARIS_WO_MAMBA_ROOT``): random weights (seeded), the
real AV2 scenario of ``../shared/data/av2``, batch 1, eval mode, ``torch.no_grad``. The
timed call is the adapter's (collate of the cached upstream input + the model's forward
+ picking the focal rows); preprocessing is done once before timing. With and without
the hooks alternate in ABBA order in the same process, both warm; each figure is the
minimum over the rounds of the process's CPU time (with one torch thread, what other
jobs on a shared machine do does not enter it; the minimum is the least disturbed run). The baseline of the hook overhead is the same call without hooks.

    .venv/bin/python tools/bench_backbones.py [--rounds 15] [--threads 1]

The hooks' cost is also measured on the hooked modules alone (``direct_hook_cost``), since
the end-to-end difference is below the noise of a shared machine. The last line is the
largest of those over the backbones, in percent of the forward.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import torch

warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", category=UserWarning)

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("TRACS_SHARED_AV2", REPO.parent / "shared" / "data" / "av2"))


def _qcnet(root: str):
    from backbones.qcnet import HOOKS, QCNetAdapter, QCNetForecaster

    return QCNetForecaster(upstream_root=root), QCNetAdapter(), HOOKS


def _demo(root: str):
    from backbones.demo import HOOKS, DeMoAdapter, DeMoForecaster

    return DeMoForecaster(upstream_root=root, cpu_kernels=True), DeMoAdapter(), HOOKS


def _polaris(root: str):
    from backbones.polaris import HOOKS, PolarisAdapter, PolarisForecaster

    return PolarisForecaster(upstream_root=root, cpu_kernels=True), PolarisAdapter(), HOOKS


BACKBONES: dict[str, tuple[str, Callable]] = {
    "QCNet": ("TRACS_QCNET_ROOT", _qcnet),
    "DeMo": ("TRACS_DEMO_ROOT", _demo),
    "Polaris (master, CPU Mamba)": ("TRACS_POLARIS_ROOT", _polaris),
    "Polaris (wo_mamba, CPU NATTEN)": ("TRACS_POLARIS_WO_MAMBA_ROOT", _polaris),
}


def _batch(scenario: Path) -> dict:
    from tracs_plugins.pipeline.dataset import AV2ScenarioDataset, collate_scenarios

    dataset = AV2ScenarioDataset(scenario.parent, [scenario.name], split="test")
    return collate_scenarios([dataset[0]])


def _time(fn: Callable[[], object]) -> float:
    """CPU time of this process: on a shared machine, other jobs' load does not enter it (1 torch thread)."""
    start = time.process_time()
    fn()
    return time.process_time() - start


def measure(name: str, factory: Callable, root: str, batch: dict, rounds: int) -> tuple[float, float, float]:
    from tracs_plugins.adapters import LatentHooks

    torch.manual_seed(0)
    backbone, adapter, hooks = factory(root)
    backbone.eval().requires_grad_(False)
    with torch.no_grad():
        for _ in range(2):  # preprocessing (cached after the first call) and warm-up
            adapter(backbone, batch)
        plain, hooked = [], []
        for i in range(rounds):
            for with_hooks in ((False, True) if i % 2 == 0 else (True, False)):  # ABBA: no order bias
                capture = LatentHooks(backbone, hooks) if with_hooks else None
                (hooked if with_hooks else plain).append(_time(lambda: adapter(backbone, batch)))
                if capture is not None:
                    capture.remove()
    return min(plain), min(hooked), direct_hook_cost(backbone, adapter, hooks, batch)


def direct_hook_cost(backbone, adapter, hooks: dict[str, str], batch: dict, calls: int = 300) -> float:
    """Seconds the hooks add to one forward, measured on the hooked modules alone.

    The end-to-end difference (``measure``) is a few milliseconds out of hundreds and drowns
    in the noise of a shared machine; what hooks add is confined to the hooked modules'
    calls, so those are timed alone: each hooked module on the inputs it got in a real
    forward, ``calls`` times with and without the hooks, best of 5, times how often the
    forward calls it.
    """
    from tracs_plugins.adapters import LatentHooks
    from tracs_plugins.adapters.hooks import INPUT_SUFFIX

    by_path: dict[str, dict[str, str]] = {}
    for name, path in hooks.items():
        by_path.setdefault(path.removesuffix(INPUT_SUFFIX), {})[name] = path
    total = 0.0
    with torch.no_grad():
        for path, named in by_path.items():
            module = backbone.get_submodule(path)
            seen: list[tuple] = []
            handle = module.register_forward_pre_hook(lambda m, args, seen=seen: seen.append(args))
            adapter(backbone, batch)
            handle.remove()
            args = seen[-1]

            def run(args=args, module=module) -> None:
                for _ in range(calls):
                    module(*args)

            plain = min(_time(run) for _ in range(5))
            capture = LatentHooks(backbone, named)
            hooked = min(_time(run) for _ in range(5))
            capture.remove()
            total += max(0.0, hooked - plain) / calls * len(seen)
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    scenarios = sorted((SHARED / "forecasting_scenarios").iterdir()) if SHARED.is_dir() else []
    if not scenarios:
        raise SystemExit(f"no AV2 scenario under {SHARED}/forecasting_scenarios")
    batch = _batch(scenarios[0])
    overheads = []
    print(f"real AV2 scenario {scenarios[0].name}, batch 1, {args.threads} thread(s), "
          f"CPU time, min of {args.rounds} ABBA rounds")
    for name, (env, factory) in BACKBONES.items():
        root = os.environ.get(env)
        if not root:
            print(f"{name:32s} skipped: set {env} to its checkout")
            continue
        plain, hooked, direct = measure(name, factory, root, batch, args.rounds)
        overhead = 100.0 * direct / plain
        overheads.append(overhead)
        print(f"{name:32s} forward {plain * 1e3:8.1f} ms   with hooks {hooked * 1e3:8.1f} ms "
              f"(end to end {100.0 * (hooked - plain) / plain:+.2f} %, noise)   hooks alone "
              f"{direct * 1e6:7.1f} us = {overhead:.4f} % of the forward")
    if not overheads:
        raise SystemExit("no backbone configured: set TRACS_QCNET_ROOT / TRACS_DEMO_ROOT / TRACS_POLARIS_ROOT")
    print(f"largest hook overhead: {max(overheads):.4f} % of the forward (bar < 2 %)")


if __name__ == "__main__":
    main()
