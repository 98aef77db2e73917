"""End-to-end runs behind ``tracs trust fit`` and ``tracs trust evaluate``.

fit: val cache + scenes -> TraCS scores -> features, w* -> 90/10 -> Trainer.fit ->
theta on the internal fold -> checkpoint; then the test cache is evaluated with that
fixed theta (Base, ungated fusion, gated fusion with both policies) and every number
and figure is written under ``out``.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tracs_plugins.cache import atomic_write_text, load_cache, read_manifest
from tracs_plugins.trust.config import TrustConfig
from tracs_plugins.trust.evaluate import TrustEvaluation, evaluate_gate, write_evaluation
from tracs_plugins.trust.fit import TrustFit, fit_trust
from tracs_plugins.trust.gate import TrustGate
from tracs_plugins.trust.inputs import TrustInputs, join_inputs, load_symbolic_file
from tracs_plugins.trust.symbolic import cached_symbolic

__all__ = ["load_split", "run_fit", "run_evaluate"]

log = logging.getLogger(__name__)


def load_split(
    cache_dir: str | Path,
    data_root: str | Path | None,
    split: str | None,
    rules: str | Path | Sequence[str | Path] | None,
    config: TrustConfig,
    symbolic_file: str | Path | None = None,
    default_split: str | None = None,
) -> TrustInputs:
    """A split's :class:`TrustInputs` from its prediction cache and TraCS scores.

    ``symbolic_file`` (precomputed scores) wins; otherwise the scores are computed from
    the scenes under ``data_root`` with ``rules`` and cached beside the prediction cache.
    The split name defaults to the cache manifest's ``split`` entry.
    """
    cached = load_cache(cache_dir)
    if symbolic_file is not None:
        scores = load_symbolic_file(symbolic_file)
    else:
        if data_root is None or rules is None:
            raise ValueError(
                f"{cache_dir}: TraCS scores need --data-root and --rules (or pass precomputed --symbolic-* files)"
            )
        split = split or read_manifest(cache_dir).get("split") or default_split
        scores, path = cached_symbolic(cache_dir, data_root, split, rules, None, config.scoring_batch_size, cached,
                                       config.scoring_workers)
        log.info("TraCS scores of %s: %s", cache_dir, path)
    return join_inputs(cached, scores, source=str(cache_dir))


def _plots(fit: TrustFit | None, evaluation: TrustEvaluation, out: Path, gate: TrustGate) -> list[Path]:
    from tracs_plugins.reports.trust_plots import plot_learning_curves, plot_threshold_sweep
    from tracs_plugins.trust.sweep import SweepResult

    paths = []
    if fit is not None:
        paths.append(plot_learning_curves(fit.curves, fit.best_epoch, out / "learning_curves.png"))
        paths.append(plot_threshold_sweep(fit.sweep, out / "sweep_internal.png",
                                          "Threshold sweep (internal validation fold)"))
    elif "sweep" in gate.info:
        sweep = SweepResult(**{k: v for k, v in gate.info["sweep"].items()})
        paths.append(plot_threshold_sweep(sweep, out / "sweep_internal.png",
                                          "Threshold sweep (internal validation fold)"))
    paths.append(plot_threshold_sweep(evaluation.sweep, out / "sweep_test.png",
                                      "Threshold sweep (test split; theta chosen on validation)", gate.theta))
    return paths


def _table1(evaluation: TrustEvaluation, out: Path, backbone: str) -> list[Path]:
    """The project's Table 1 files (Base vs gated fusion with the saved policy)."""
    from tracs_plugins.reports.table1 import DEFAULT_METRICS, POINT_METRICS, write_table1

    arms = {"base": evaluation.metrics["base"], "tracs": evaluation.metrics["gated_" + evaluation.policy]}
    written = write_table1({backbone: arms}, out / "table1", metrics=tuple(DEFAULT_METRICS) + tuple(POINT_METRICS))
    return [Path(p) for p in written.values()]


def run_fit(
    val_cache: str | Path,
    test_cache: str | Path,
    out: str | Path,
    data_root: str | Path | None = None,
    rules: str | Path | Sequence[str | Path] | None = None,
    config: TrustConfig | None = None,
    val_split: str | None = None,
    test_split: str | None = None,
    symbolic_val: str | Path | None = None,
    symbolic_test: str | Path | None = None,
) -> dict[str, Any]:
    """Fit on the val cache, report on the test cache; returns the summary also written to ``summary.json``."""
    config = config or TrustConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    val = load_split(val_cache, data_root, val_split, rules, config, symbolic_val, default_split="val")
    test = load_split(test_cache, data_root, test_split, rules, config, symbolic_test, default_split="test")
    if test.latent_dim != val.latent_dim:
        raise ValueError(
            f"{test_cache}: latent size {test.latent_dim} differs from the val cache's {val.latent_dim} "
            f"({val_cache}); both caches must come from the same backbone"
        )
    fit = fit_trust(val, config, out)
    evaluation = evaluate_gate(fit.gate, test, config.thresholds)
    files = write_evaluation(evaluation, out)
    files += _plots(fit, evaluation, out, fit.gate)
    files += _table1(evaluation, out, str(read_manifest(test_cache).get("backbone") or "backbone"))
    summary = {
        "checkpoint": str(fit.checkpoint),
        "theta": fit.gate.theta,
        "policy": fit.gate.policy,
        "best_epoch": fit.best_epoch,
        "best_val_loss": fit.best_val_loss,
        "epochs_run": fit.epochs_run,
        "n_val": len(val),
        "n_train_fold": len(fit.train_index),
        "n_internal_fold": len(fit.val_index),
        "n_test": len(test),
        "w_star_at_0": float((fit.targets == 0).float().mean()),
        "w_star_at_1": float((fit.targets == 1).float().mean()),
        "internal_sweep_best": fit.sweep.best(config.policy, config.select_by),
        "gate_rate_test": float(sum(r["w_binary"] > 0 for r in evaluation.scenarios) / max(1, len(test))),
        "test": {m: {k: v for k, v in evaluation.metrics[m].items() if k.startswith(("bMinADE", "bMinFDE"))}
                 for m in evaluation.metrics},
        "files": sorted(str(p) for p in files),
        "config": config.to_dict(),
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, sort_keys=True))
    return summary


def run_evaluate(
    checkpoint: str | Path,
    cache: str | Path,
    out: str | Path,
    data_root: str | Path | None = None,
    rules: str | Path | Sequence[str | Path] | None = None,
    split: str | None = None,
    symbolic: str | Path | None = None,
    config: TrustConfig | None = None,
) -> TrustEvaluation:
    """Apply a fitted gate (its saved theta) to another cache and write the same result files."""
    config = config or TrustConfig()
    out = Path(out)
    gate = TrustGate.from_checkpoint(checkpoint)
    inputs = load_split(cache, data_root, split, rules, config, symbolic)
    if inputs.latent_dim != gate.latent_dim:
        raise ValueError(
            f"{cache}: backbone latents of size {inputs.latent_dim} do not fit the gate in {checkpoint} "
            f"(fitted on {gate.latent_dim}); fit a trust head for this backbone"
        )
    evaluation = evaluate_gate(gate, inputs, config.thresholds)
    write_evaluation(evaluation, out, stem="eval", title=f"Trust gate on {cache}")
    from tracs_plugins.reports.trust_plots import plot_threshold_sweep

    plot_threshold_sweep(evaluation.sweep, out / "sweep_eval.png", f"Threshold sweep ({Path(cache).name})", gate.theta)
    return evaluation
