"""``tracs demo``: the whole TraCS pipeline on an embedded default, in one command.

Stages (settings: the shipped ``configs/demo.yaml``, typed as
:class:`~tracs_plugins.lightning.demo_config.DemoConfig`), each recorded in
``<run>/demo_state.json`` when it finishes so that a re-run (after an interruption, or
to look at the results again) skips it:

1. ``data``: generate AV2-format scenarios with Eclipse SUMO (train/val/test);
2. ``fit``: train the reference backbone briefly (``BackboneWrapper``, trainable);
3. ``predict``: the frozen backbone's val and test predictions into the prediction cache;
4. ``trust``: fit the trust head on val and pick its threshold theta (``tracs trust fit``'s API);
5. ``test``: ``trainer.test`` on the test split with :class:`TraCSCallback` (trust gate);
6. ``compare``: the cached test predictions re-scored with a second program (default: rule 6,
   the following distance, guarded by ``is_vehicle``), beside the first: Base, ungated and
   gated fusion per class for both (no backbone run, no refit; the first program's scores
   are the trust stage's, reused).

With ``--repeats N`` the stages run N times, each draw in ``<run>/draw-<i>/`` with the
generator's, the backbone fit's and the trust fit's seeds + i, and the relative changes are
printed with a 95% t interval over the draws and a paired bootstrap interval over each draw's
scenarios (:mod:`tracs_plugins.reports.draws`; ``<run>/draws/``).

Then it prints Table 1 and where the run's files and pictures are. Everything goes
into one run folder, ``runs/demo-<timestamp>/`` by default; without ``--run-dir`` the
newest such folder is resumed (``--new`` starts another).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import sys
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from tracs_plugins.config_io import ConfigError
from tracs_plugins.lightning.demo_compare import stage_compare
from tracs_plugins.lightning.demo_config import STAGES, DemoConfig, load_demo_config, scoring_settings
from tracs_plugins.lightning.demo_report import report, report_draws
from tracs_plugins.lightning.demo_state import DemoError, DemoState
from tracs_plugins.runtime import configure_threads, quiet_libraries

__all__ = ["main", "build_parser", "STAGES"]

logger = logging.getLogger(__name__)



def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tracs demo", description=__doc__.split("\n")[0])
    p.add_argument("--config", type=Path, default=None,
                   help="demo settings laid over the shipped ones (tracs_plugins/resources/configs/demo.yaml)")
    p.add_argument("--run-dir", type=Path, default=None, help="run folder (default: newest runs/demo-*, else a new one)")
    p.add_argument("--runs", type=Path, default=Path("runs"), help="parent of new run folders")
    p.add_argument("--new", action="store_true", help="start a new run folder instead of resuming the newest")
    p.add_argument("--num-scenarios", type=int, default=None, help="override sim.num_scenarios")
    p.add_argument("--max-epochs", type=int, default=None, help="override fit.max_epochs")
    p.add_argument("--no-wandb", action="store_true", help="CSV logs only")
    p.add_argument("--backbone", choices=["reference", "qcnet"], default="reference",
                   help="reference: the built-in model, trained by our wrapper; qcnet: QCNet from $TRACS_QCNET_ROOT, "
                        "trained with its own LightningModule (loss, optimiser, schedule) at a CPU size "
                        "(backbones/qcnet_training.py), everything after from its checkpoint file")
    p.add_argument("--repeats", type=int, default=1,
                   help="independent draws (sim, fit and trust seeds + i), each in <run>/draw-<i>/; then the "
                        "relative changes with 95%% intervals over draws and over each draw's scenarios")
    return p


def choose_run_dir(args: argparse.Namespace) -> Path:
    if args.run_dir is not None:
        return args.run_dir
    existing = sorted(args.runs.glob("demo-*")) if args.runs.is_dir() else []
    if existing and not args.new:
        return existing[-1]
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    return args.runs / f"demo-{stamp}"


# -- stages --------------------------------------------------------------------------------
def _loggers(cfg: DemoConfig, run_dir: Path, name: str) -> list[Any]:
    from tracs_plugins.lightning.loggers import build_loggers

    tracking = {**dataclasses.asdict(cfg.tracking), "save_dir": str(run_dir / "logs"), "version": ""}
    return build_loggers(tracking, name)


def _trainer(**kwargs: Any) -> Any:
    import lightning.pytorch as pl
    from lightning.pytorch.callbacks import RichProgressBar

    callbacks = [*kwargs.pop("callbacks", []), RichProgressBar(leave=True)]
    return pl.Trainer(accelerator="cpu", devices=1, enable_model_summary=False, callbacks=callbacks, **kwargs)


def _completed(trainer: Any, stage: str) -> None:
    """Lightning turns Ctrl-C into a graceful stop and returns: never record such a stage as done."""
    if getattr(trainer, "interrupted", False):
        raise DemoError(f"{stage}: interrupted; run `tracs demo` again to resume from here")


def time_axis(cfg: DemoConfig) -> dict[str, Any]:
    """The data's time axis, from the generator's window: what the data module and every later stage use."""
    w = cfg.sim.window
    return {"num_history_steps": int(w.history_steps), "num_future_steps": int(w.future_steps), "dt": float(w.dt)}


def stage_data(cfg: DemoConfig, run_dir: Path, state: DemoState) -> dict[str, Any]:
    from tracs_plugins.sim import generate_dataset

    root = run_dir / "data"
    generate_dataset(dataclasses.replace(cfg.sim, root=str(root)), progress=True)
    counts = {s.name: sum(1 for _ in s.iterdir()) for s in sorted(root.iterdir()) if s.is_dir() and not s.name.startswith(".")}
    for split in ("train", "val", "test"):
        if not counts.get(split):
            raise DemoError(f"data: the generator wrote no `{split}` scenarios ({counts}); raise sim.num_scenarios")
    return {"root": str(root), "counts": counts}


def _datamodule(cfg: DemoConfig, state: DemoState, run_dir: Path, batch_size: int, num_workers: int = 0,
                **kw: Any) -> Any:
    from tracs_plugins.lightning.datamodule import AV2DataModule

    return AV2DataModule(state.done("data")["root"], batch_size=batch_size, num_workers=num_workers,
                         cache_dir=str(run_dir / "feature_cache"), **time_axis(cfg), **kw)


def backbone_spec(cfg: DemoConfig) -> dict[str, Any]:
    """``cfg.backbone`` with the data's time axis for every argument of that name the class takes."""
    from tracs_plugins.lightning.wrapper import backbone_arguments

    accepted = backbone_arguments(cfg.backbone["class_path"])
    linked = {k: v for k, v in time_axis(cfg).items() if k in accepted}
    return {"class_path": cfg.backbone["class_path"], "init_args": {**cfg.backbone["init_args"], **linked}}


def _wrapper(cfg: DemoConfig, **kw: Any) -> Any:
    from tracs_plugins.lightning.wrapper import BackboneWrapper

    if cfg.backbone["class_path"] == QCNET_CLASS:
        from tracs_plugins.lightning.wrapper import backbone_class

        kw.setdefault("adapter", backbone_class(QCNET_ADAPTER)())  # by class path, as a config names it
    return BackboneWrapper(backbone=backbone_spec(cfg), hooks=dict(cfg.hooks), **kw)


#: QCNet, named by class path as a config names it (the library never imports ``backbones/``).
QCNET_CLASS = "backbones.qcnet.QCNetForecaster"
QCNET_ADAPTER = "backbones.qcnet.QCNetAdapter"
#: ``backbones.qcnet.HOOKS`` (tests/lightning/test_demo.py checks they are the same).
QCNET_HOOKS = {"focal_embedding": "decoder.to_pi:input", "scene_embedding": "decoder.to_pi:input"}


def with_qcnet(cfg: DemoConfig) -> DemoConfig:
    """``cfg`` with QCNet (from ``$TRACS_QCNET_ROOT``) as the backbone, its hooks, and a batch of 4 scenes."""
    return dataclasses.replace(cfg, backbone={"class_path": QCNET_CLASS, "init_args": {}}, hooks=dict(QCNET_HOOKS),
                               fit=dataclasses.replace(cfg.fit, batch_size=min(cfg.fit.batch_size, 4)))


def backbone_name(cfg: DemoConfig) -> str:
    return "QCNet" if cfg.backbone["class_path"] == QCNET_CLASS else "Reference"


def check_backbone(cfg: DemoConfig) -> None:
    """Before any stage: a backbone that trains with its upstream's code checks that code can run here
    (its class's ``check_upstream``: QCNet's checkout and builds), so a missing one is not found after the data."""
    from tracs_plugins.lightning.wrapper import backbone_class

    check = getattr(backbone_class(cfg.backbone["class_path"]), "check_upstream", None)
    if check is not None:
        check(cfg.backbone.get("init_args", {}).get("upstream_root"))


def stage_fit_upstream(cfg: DemoConfig, run_dir: Path, state: DemoState) -> dict[str, Any]:
    """The backbone's own upstream training code (its class's ``train_upstream``) on the generated
    train/val splits; the upstream-format checkpoint file."""
    from tracs_plugins.lightning.wrapper import backbone_class

    configure_threads(0, cfg.fit.torch_threads)
    axis = time_axis(cfg)
    train = backbone_class(cfg.backbone["class_path"]).train_upstream
    out = train(state.done("data")["root"], run_dir / "fit", max_epochs=cfg.fit.max_epochs,
                batch_size=cfg.fit.batch_size, seed=cfg.seed, num_history_steps=axis["num_history_steps"],
                num_future_steps=axis["num_future_steps"])
    return {"checkpoint": out["checkpoint"], "last": out["last"], "metrics_csv": out["metrics_csv"],
            "num_parameters": out["num_parameters"]}


def stage_fit(cfg: DemoConfig, run_dir: Path, state: DemoState) -> dict[str, Any]:
    """The backbone's fit (QCNet: its own training code), then its training curve ``fit/training_curve.png``."""
    out = stage_fit_upstream(cfg, run_dir, state) if cfg.backbone["class_path"] == QCNET_CLASS else \
        stage_fit_reference(cfg, run_dir, state)
    log = Path(out.get("metrics_csv") or run_dir / "logs" / "fit" / "metrics.csv")
    if log.is_file():
        from tracs_plugins.reports.training_curve import plot_training_curve

        out["training_curve"] = str(plot_training_curve(log, run_dir / "fit" / "training_curve.png",
                                                        f"{backbone_name(cfg)}: training curve"))
    return out


def stage_fit_reference(cfg: DemoConfig, run_dir: Path, state: DemoState) -> dict[str, Any]:
    import lightning.pytorch as pl
    from lightning.pytorch.callbacks import ModelCheckpoint

    fit = cfg.fit
    configure_threads(fit.num_workers, fit.torch_threads)
    pl.seed_everything(cfg.seed, workers=True, verbose=False)  # initialisation, dropout, batch order
    ckpt_dir = run_dir / "fit" / "checkpoints"
    checkpoint = ModelCheckpoint(dirpath=ckpt_dir, filename="best", monitor="val/bMinFDE6/overall", mode="min",
                                 save_last=True)
    model = _wrapper(cfg, trainable=True, learning_rate=fit.learning_rate, weight_decay=fit.weight_decay)
    dm = _datamodule(cfg, state, run_dir, fit.batch_size, fit.num_workers)
    trainer = _trainer(max_epochs=fit.max_epochs, logger=_loggers(cfg, run_dir, "fit"),
                       callbacks=[checkpoint], log_every_n_steps=5, gradient_clip_val=5.0,
                       default_root_dir=str(run_dir / "fit"))
    last = ckpt_dir / "last.ckpt"
    trainer.fit(model, datamodule=dm, ckpt_path=str(last) if last.exists() else None)  # resumes an interrupted fit
    _completed(trainer, "fit")
    best = checkpoint.best_model_path or str(last)
    if not best or not Path(best).exists():
        raise DemoError(f"fit: no checkpoint was written under {ckpt_dir}; check the training log above")
    return {"checkpoint": best, "best_score": None if checkpoint.best_model_score is None
            else float(checkpoint.best_model_score)}


def stage_predict(cfg: DemoConfig, run_dir: Path, state: DemoState) -> dict[str, Any]:
    from tracs_plugins.lightning.cache_writer import PredictionCacheWriter

    configure_threads(0, cfg.test.torch_threads)
    out: dict[str, Any] = {}
    for split in ("val", "test"):
        cache = run_dir / "cache" / split
        model = _wrapper(cfg, checkpoint_path=state.done("fit")["checkpoint"])
        dm = _datamodule(cfg, state, run_dir, cfg.test.batch_size, predict_split=split)
        trainer = _trainer(logger=False, callbacks=[PredictionCacheWriter(cache)],
                           default_root_dir=str(run_dir / "predict"))
        trainer.predict(model, datamodule=dm, return_predictions=False)
        _completed(trainer, "predict")
        out[f"{split}_cache"] = str(cache)
    return out


def stage_trust(cfg: DemoConfig, run_dir: Path, state: DemoState) -> dict[str, Any]:
    from tracs_plugins.lightning.trust_fit import run_fit

    pred = state.done("predict")
    summary = run_fit(pred["val_cache"], pred["test_cache"], run_dir / "trust", state.done("data")["root"],
                      None, cfg.trust, scoring=scoring_settings(cfg))
    return {"checkpoint": str(summary["checkpoint"]), "theta": summary.get("theta")}


def stage_test(cfg: DemoConfig, run_dir: Path, state: DemoState) -> dict[str, Any]:
    from tracs_plugins.lightning.callback import TraCSCallback

    settings = cfg.test.callback
    configure_threads(settings.scoring_workers, cfg.test.torch_threads)
    out_dir = run_dir / "test" / "tracs"
    callback = TraCSCallback(rules=list(settings.rules), starmap=settings.starmap,
                             trust_checkpoint=state.done("trust")["checkpoint"], output_dir=str(out_dir),
                             backbone_name=backbone_name(cfg), scoring_workers=settings.scoring_workers,
                             write_submission=settings.write_submission,
                             metric_convention=settings.metric_convention, agent_selection=cfg.trust.selection)
    model = _wrapper(cfg, checkpoint_path=state.done("fit")["checkpoint"])
    dm = _datamodule(cfg, state, run_dir, cfg.test.batch_size)
    trainer = _trainer(logger=_loggers(cfg, run_dir, "test"), callbacks=[callback],
                       default_root_dir=str(run_dir / "test"))
    trainer.test(model, datamodule=dm, verbose=False)
    _completed(trainer, "test")
    return {"output_dir": str(out_dir), "num_scenarios": int(callback.metrics.get("count/overall", 0))}


def _finish_wandb() -> None:
    wandb = sys.modules.get("wandb")
    if wandb is not None and getattr(wandb, "run", None) is not None:
        wandb.finish()


def _quiet() -> None:
    """Progress bars and the stage lines are the demo's output; library chatter goes to the logs."""
    level = os.environ.get("TRACS_LOG_LEVEL", "WARNING")
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    import lightning.pytorch  # noqa: F401  (it sets its loggers to INFO on import: import first, then lower)

    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        logging.getLogger(name).setLevel(level)
    quiet_libraries()


def run_stages(cfg: DemoConfig, run_dir: Path, prefix: str = "") -> DemoState:
    """Every stage not yet finished in ``run_dir`` (a re-run resumes where it stopped)."""
    functions: dict[str, Callable[[DemoConfig, Path, DemoState], dict[str, Any]]] = {
        "data": stage_data, "fit": stage_fit, "predict": stage_predict, "trust": stage_trust, "test": stage_test,
        "compare": stage_compare,
    }
    state = DemoState(run_dir)
    for i, stage in enumerate(STAGES, start=1):
        if state.done(stage):
            print(f"{prefix}[{i}/{len(STAGES)}] {stage}: done earlier, skipped")
            continue
        print(f"{prefix}[{i}/{len(STAGES)}] {stage} ...", flush=True)
        t0 = time.time()
        try:
            outputs = functions[stage](cfg, run_dir, state)
        finally:
            _finish_wandb()  # one wandb run per stage, not the fit's run reused by test
        state.finish(stage, outputs, time.time() - t0)
        print(f"{prefix}[{i}/{len(STAGES)}] {stage}: finished in {time.time() - t0:.0f}s", flush=True)
    return state


def draw_config(cfg: DemoConfig, index: int) -> DemoConfig:
    """Draw ``index`` of ``--repeats``: the generator's, the backbone fit's and the trust fit's seeds + index."""
    return dataclasses.replace(cfg, seed=cfg.seed + index, sim=dataclasses.replace(cfg.sim, seed=cfg.sim.seed + index),
                               trust=dataclasses.replace(cfg.trust, seed=cfg.trust.seed + index))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _quiet()
    os.environ.setdefault("WANDB_MODE", "offline")
    started = time.time()
    overrides: dict[str, Any] = {}
    if args.num_scenarios is not None:
        overrides["sim"] = {"num_scenarios": args.num_scenarios}
    if args.max_epochs is not None:
        overrides["fit"] = {"max_epochs": args.max_epochs}
    if args.no_wandb:
        overrides["tracking"] = {"wandb": False}
    try:
        if args.repeats < 1:
            raise DemoError(f"--repeats must be at least 1, got {args.repeats}")
        cfg = load_demo_config(args.config, overrides)
        if args.backbone == "qcnet":
            cfg = with_qcnet(cfg)
        check_backbone(cfg)
        run_dir = choose_run_dir(args)
        run_dir.mkdir(parents=True, exist_ok=True)
        print(f"tracs demo: run folder {run_dir}")
        if args.repeats == 1:
            state = run_stages(cfg, run_dir)
            print(report(run_dir, state, started))
            return 0
        draws = []
        for i in range(args.repeats):
            draw_dir = run_dir / f"draw-{i}"
            draw_dir.mkdir(parents=True, exist_ok=True)
            print(f"tracs demo: draw {i + 1}/{args.repeats} in {draw_dir}", flush=True)
            draws.append((draw_dir, run_stages(draw_config(cfg, i), draw_dir, prefix=f"draw {i + 1}/{args.repeats} ")))
        print(report_draws(run_dir, draws, started))
    except (DemoError, ConfigError) as exc:
        print(f"tracs demo: error: {exc}", file=sys.stderr)
        return 2
    return 0
