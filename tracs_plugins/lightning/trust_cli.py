"""``tracs trust fit`` and ``tracs trust evaluate``.

Examples::

    tracs trust fit --val-cache cache/val --test-cache cache/test --data-root data \\
        --config configs/backbone/qcnet.yaml --out runs/trust [--seed 0] [--config my_trust.yaml]
    tracs trust evaluate --checkpoint runs/trust/trust_head.ckpt --cache cache/test \\
        --data-root data --config configs/backbone/qcnet.yaml --out runs/trust_eval

``--config`` takes two kinds of YAML, told apart by their top-level keys: a run config of
``tracs test`` (it has a ``trainer``, ``model`` or ``data`` section; several combine as in
LightningCLI) gives the scoring settings the ``TraCSCallback`` in it scores with, and a
trust config (``TrustConfig``'s keys, at most one) the fit's settings. ``--rules`` still
overrides the run config's rules.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

from tracs_plugins.metrics.change import relative_change_pct
from tracs_plugins.runtime import quiet_libraries

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tracs trust", description="Fit and evaluate the TraCS trust gate.")
    sub = parser.add_subparsers(dest="command", required=True)

    fit = sub.add_parser("fit", help="fit the trust head on val, choose theta, report on test")
    fit.add_argument("--val-cache", required=True, type=Path, help="prediction cache of the val split")
    fit.add_argument("--test-cache", required=True, type=Path, help="prediction cache of the test split")
    fit.add_argument("--out", required=True, type=Path, help="output folder (checkpoint, results, plots)")
    fit.add_argument("--data-root", type=Path, help="AV2-layout data root: <root>/<split>/<scenario_id>/")
    fit.add_argument("--rules", nargs="+", help="Resin rule file(s) or a shipped program's name, e.g. all "
                     "(overrides the run config's)")
    fit.add_argument("--val-split", default=None, help="split folder of the val scenes (default: manifest, else 'val')")
    fit.add_argument("--test-split", default=None, help="split folder of the test scenes (default: manifest, else 'test')")
    fit.add_argument("--symbolic-val", type=Path, help="precomputed TraCS scores of the val cache (.pt)")
    fit.add_argument("--symbolic-test", type=Path, help="precomputed TraCS scores of the test cache (.pt)")
    fit.add_argument("--config", type=Path, action="append", default=[], help=_CONFIG_HELP)
    fit.add_argument("--seed", type=int, default=None, help="overrides the config's seed")
    fit.add_argument("--max-epochs", type=int, default=None, help="overrides the config's max_epochs")
    fit.add_argument("--wandb", action="store_true", help="also log to Weights & Biases (offline by default)")
    fit.add_argument("--scoring-workers", type=int, default=None, help="processes computing TraCS scores")

    ev = sub.add_parser("evaluate", help="apply a fitted gate (saved theta) to a prediction cache")
    ev.add_argument("--checkpoint", required=True, type=Path, help="trust_head.ckpt written by `tracs trust fit`")
    ev.add_argument("--cache", required=True, type=Path, help="prediction cache to evaluate")
    ev.add_argument("--out", required=True, type=Path)
    ev.add_argument("--data-root", type=Path)
    ev.add_argument("--rules", nargs="+", help="Resin rule file(s) or a shipped program's name, e.g. all "
                    "(overrides the run config's)")
    ev.add_argument("--split", default=None)
    ev.add_argument("--symbolic", type=Path, help="precomputed TraCS scores of the cache (.pt)")
    ev.add_argument("--config", type=Path, action="append", default=[], help=_CONFIG_HELP)
    return parser


_CONFIG_HELP = ("a run config of `tracs test` (the TraCSCallback's rules, starmap, eps, agent_selection, "
                "metric_convention under trainer.callbacks, the data's num_history_steps and dt; repeatable, later "
                "files win) and/or one YAML of trust settings (default: the paper's, the shipped "
                "configs/trust/default.yaml); told apart by their top-level keys")


def _split_configs(paths: list[Path]):  # noqa: ANN202
    """(run config files, the trust config file or None) of the ``--config`` files."""
    from tracs_plugins.config_io import ConfigError, read_yaml_mapping
    from tracs_plugins.pipeline.run_config import is_run_config

    runs, trust = [], []
    for path in paths:
        (runs if is_run_config(read_yaml_mapping(path, "config")) else trust).append(path)
    if len(trust) > 1:
        raise ConfigError(f"{', '.join(map(str, trust))}: more than one trust config (files without a trainer, "
                          "model or data section); merge them into one")
    return runs, (trust[0] if trust else None)


def _scoring(runs: list[Path]):  # noqa: ANN202
    from tracs_plugins.pipeline.run_config import read_run_config

    return read_run_config(runs) if runs else None


def _config(path: Path | None, **overrides):  # noqa: ANN202
    from tracs_plugins.trust.config import TrustConfig

    if path is not None:
        return TrustConfig.from_yaml(path, **overrides)
    return TrustConfig.from_dict({k: v for k, v in overrides.items() if v is not None})


def _summary(summary: dict) -> str:
    """A few lines instead of the whole summary.json: the gate, its effect on the test split, the files."""
    test = summary["test"]
    lines = [
        f"trust head: best epoch {summary['best_epoch']} (val BCE {summary['best_val_loss']:.5f}, "
        f"{summary['epochs_run']} epochs), theta = {summary['theta']:.2f} chosen on the internal fold "
        f"({summary['n_internal_fold']:,} of {summary['n_val']:,} val scenarios)",
        f"test split: {summary['n_test']:,} scenarios, gate fired on {100 * summary['gate_rate_test']:.0f}%",
    ]
    gated = test.get(f"gated_{summary['policy']}", {})
    for group in ("overall", "balanced"):
        base, tracs = test["base"].get(f"bMinADE1/{group}"), gated.get(f"bMinADE1/{group}")
        if base is not None and tracs is not None:
            lines.append(f"  bMinADE1 {group:<9} Base {base:.4f} -> +TraCS {tracs:.4f} ({relative_change_pct(base, tracs):+.2f}%)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=os.environ.get("TRACS_LOG_LEVEL", "WARNING"), format="%(levelname)s %(name)s: %(message)s")
    import lightning.pytorch  # noqa: F401  (its import installs a printer of its own: quiet_libraries replaces it)

    quiet_libraries()
    os.environ.setdefault("WANDB_MODE", "offline")
    from tracs_plugins.cache import CacheError
    from tracs_plugins.resin import ResinError
    from tracs_plugins.starmap.errors import StarMapError
    from tracs_plugins.trust.features import TrustInputError

    try:
        if args.data_root is not None and not args.data_root.is_dir():  # before any cached score is reused
            raise FileNotFoundError(f"--data-root {args.data_root} is no folder; give the AV2-layout data root "
                                    "(<root>/<split>/<scenario_id>/) the caches were predicted from")
        runs, trust = _split_configs(args.config)
        if args.command == "fit":
            from tracs_plugins.lightning.trust_fit import run_fit

            config = _config(trust, seed=args.seed, max_epochs=args.max_epochs, wandb=args.wandb or None,
                             scoring_workers=args.scoring_workers)
            summary = run_fit(
                args.val_cache, args.test_cache, args.out, args.data_root, args.rules, config,
                args.val_split, args.test_split, args.symbolic_val, args.symbolic_test, scoring=_scoring(runs),
            )
            print(_summary(summary))
            print(f"results: {args.out / 'test_results.md'} (all numbers: {args.out / 'summary.json'}); "
                  f"checkpoint: {summary['checkpoint']}")
        else:
            from tracs_plugins.jobs.trust_runs import run_evaluate

            evaluation = run_evaluate(args.checkpoint, args.cache, args.out, args.data_root, args.rules,
                                      args.split, args.symbolic, _config(trust), scoring=_scoring(runs))
            base, gated = evaluation.metrics["base"], evaluation.metrics[f"gated_{evaluation.policy}"]
            print(f"theta = {evaluation.theta:.2f}; bMinADE1 overall Base {base['bMinADE1/overall']:.4f} -> "
                  f"+TraCS {gated['bMinADE1/overall']:.4f}")
            print(f"results: {args.out / 'eval_results.md'}")
    except (TrustInputError, CacheError, ResinError, StarMapError, ValueError, FileNotFoundError) as exc:
        print(f"tracs trust {args.command}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    return 0
