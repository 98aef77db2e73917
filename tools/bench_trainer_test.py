"""Benchmark: what ``TraCSCallback`` costs inside ``trainer.test`` on QCNet.

The same ``trainer.test`` run twice in one process, on the same test scenarios, with the same
model object (QCNet built from a ``tracs demo --backbone qcnet`` run's checkpoint file, as a
user's own checkpoint would be) and data module: once without callbacks (what a user runs to
evaluate the backbone alone), once with the callback of that run's test stage (rules, StaR Map
settings, its trust gate, ``scoring_workers``). A first pass without callbacks warms both
(QCNet's preprocessing cache, the data module's feature cache, first use of every code path),
so the two timed passes differ only by the callback; the callback itself starts cold in its
pass (map caches, compiled rules, scoring processes), as it does for a user. Each pass has
the threads a user's run would have: without the callback torch takes every core; with it,
the cores the scoring processes leave (``runtime.configure_threads``, as the demo's test stage).

    .venv-upstream/bin/python tools/bench_trainer_test.py --run-dir runs/demo-<timestamp> [--workers 0]

Prints ms per scenario for both passes and the scoring workers used; the last line is the
ratio (with / without).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path


def _trainer(callbacks: list) -> object:
    import lightning.pytorch as pl

    return pl.Trainer(accelerator="cpu", devices=1, logger=False, enable_progress_bar=False,
                      enable_model_summary=False, callbacks=callbacks)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run-dir", type=Path, required=True, help="a finished `tracs demo --backbone qcnet` run folder")
    p.add_argument("--workers", type=int, default=None, help="scoring workers (default: the run's test stage's)")
    p.add_argument("--batch-size", type=int, default=4)
    args = p.parse_args(argv)
    warnings.filterwarnings("ignore")
    os.environ.setdefault("WANDB_MODE", "offline")

    from tracs_plugins.lightning.callback import TraCSCallback
    from tracs_plugins.lightning.demo import DemoState, _datamodule, _wrapper, with_qcnet
    from tracs_plugins.lightning.demo_config import load_demo_config
    from tracs_plugins.runtime import configure_threads, quiet_libraries

    quiet_libraries()
    state = DemoState(args.run_dir)
    if not all(state.done(s) for s in ("data", "fit", "trust")):
        print(f"{args.run_dir}: not a finished `tracs demo --backbone qcnet` run (data, fit, trust)", file=sys.stderr)
        return 2
    cfg = with_qcnet(load_demo_config(None, {}))
    settings = cfg.test.callback
    workers = settings.scoring_workers if args.workers is None else args.workers
    model = _wrapper(cfg, checkpoint_path=state.done("fit")["checkpoint"])
    dm = _datamodule(cfg, state, args.run_dir, args.batch_size)
    dm.setup("test")
    n = len(dm.test_dataloader().dataset)

    # without the callback a user's torch takes every core; with it, what the demo's test stage sets
    # beside its scoring processes (runtime.configure_threads): each pass as a user would run it
    threads_without = configure_threads(0, None)
    _trainer([]).test(model, datamodule=dm, verbose=False)  # warm-up: preprocessing, features, code paths
    t0 = time.perf_counter()
    _trainer([]).test(model, datamodule=dm, verbose=False)
    without = time.perf_counter() - t0
    threads_with = configure_threads(workers, cfg.test.torch_threads)
    with tempfile.TemporaryDirectory() as out:
        callback = TraCSCallback(rules=list(settings.rules), starmap=settings.starmap,
                                 trust_checkpoint=state.done("trust")["checkpoint"], output_dir=out,
                                 backbone_name="QCNet", scoring_workers=workers, write_submission=False,
                                 metric_convention=settings.metric_convention, agent_selection=cfg.trust.selection)
        t0 = time.perf_counter()
        _trainer([callback]).test(model, datamodule=dm, verbose=False)
        with_cb = time.perf_counter() - t0
        scored = int(callback.metrics.get("count/overall", 0))
    print(json.dumps({"scenarios": n, "scored": scored, "scoring_workers": workers, "batch_size": args.batch_size,
                      "torch_threads_without": threads_without, "torch_threads_with": threads_with,
                      "without_callback_ms_per_scenario": round(1000 * without / n, 1),
                      "with_callback_ms_per_scenario": round(1000 * with_cb / n, 1)}))
    print(f"trainer.test on QCNet, {n} test scenarios: without callback ({threads_without} torch threads) "
          f"{1000 * without / n:.1f} ms/scenario, with TraCSCallback ({workers} scoring workers, {threads_with} "
          f"torch threads) {1000 * with_cb / n:.1f} ms/scenario")
    print(f"ratio (with / without): {with_cb / without:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
