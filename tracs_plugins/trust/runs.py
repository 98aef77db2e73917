"""A split's trust inputs from its prediction cache, and ``tracs trust evaluate`` end to end.

The fit itself trains with Lightning and lives in :mod:`tracs_plugins.lightning.trust_fit`;
everything here runs without it.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from tracs_plugins.adapters import RANDOM_WEIGHTS
from tracs_plugins.cache import load_cache, read_manifest
from tracs_plugins.constants import AV2_HISTORY_STEPS
from tracs_plugins.pipeline.scoring_pool import ScoringSpec
from tracs_plugins.reports.table1 import DEFAULT_METRICS, POINT_METRICS, write_table1
from tracs_plugins.reports.trust_plots import plot_threshold_sweep
from tracs_plugins.resources import resolve_rules
from tracs_plugins.trust.config import TrustConfig
from tracs_plugins.trust.evaluate import TrustEvaluation, evaluate_gate, write_evaluation
from tracs_plugins.trust.features import TrustInputError
from tracs_plugins.trust.gate import TrustGate
from tracs_plugins.trust.inputs import TrustInputs, join_inputs, load_symbolic_file
from tracs_plugins.trust.sweep import SweepResult
from tracs_plugins.trust.symbolic import cached_symbolic

__all__ = ["load_split", "run_evaluate", "write_sweep_plots", "write_table1_files"]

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
    The split name and the scenes' history length default to the cache manifest's
    ``split`` and ``num_history_steps`` (what the data module that filled it used). A cache
    with other agents' predictions is scored with them, filtered by ``config.agent_selection``
    (which must match the ``TraCSCallback``'s).
    """
    cached = load_cache(cache_dir)
    if symbolic_file is not None:
        scores = load_symbolic_file(symbolic_file)
    else:
        if data_root is None or rules is None:
            raise TrustInputError(
                f"{cache_dir}: TraCS scores need --data-root and --rules (or pass precomputed --symbolic-* files)"
            )
        manifest = read_manifest(cache_dir)
        if manifest.get("weights") == RANDOM_WEIGHTS:
            log.warning("%s was filled by a backbone on random weights (--model.allow_random_weights)", cache_dir)
        split = split or manifest.get("split") or default_split
        spec = ScoringSpec(resolve_rules(rules),
                           num_history_steps=int(manifest.get("num_history_steps") or AV2_HISTORY_STEPS),
                           agent_selection=config.selection)
        if cached.forecast.other_agents is not None:
            log.info("%s holds the backbone's other-agent predictions: scoring with them (agent_selection=%s; "
                     "set it as the callback's)", cache_dir, config.agent_selection)
        scores, path = cached_symbolic(cache_dir, data_root, split, spec, config.scoring_batch_size, cached,
                                       config.scoring_workers)
        log.info("TraCS scores of %s: %s", cache_dir, path)
    return join_inputs(cached, scores, source=str(cache_dir))


def write_sweep_plots(evaluation: TrustEvaluation, out: Path, gate: TrustGate) -> list[Path]:
    """The internal-fold sweep stored in the gate's checkpoint, and the sweep on the evaluated split."""
    paths = []
    if "sweep" in gate.info:
        sweep = SweepResult(**dict(gate.info["sweep"].items()))
        paths.append(plot_threshold_sweep(sweep, out / "sweep_internal.png",
                                          "Threshold sweep (internal validation fold)"))
    paths.append(plot_threshold_sweep(evaluation.sweep, out / "sweep_test.png",
                                      "Threshold sweep (test split; theta chosen on validation)", gate.theta))
    return paths


def write_table1_files(evaluation: TrustEvaluation, out: Path, backbone: str) -> list[Path]:
    """The project's Table 1 files (Base vs gated fusion with the saved policy)."""
    arms = {"base": evaluation.metrics["base"], "tracs": evaluation.metrics["gated_" + evaluation.policy]}
    written = write_table1({backbone: arms}, out / "table1", metrics=tuple(DEFAULT_METRICS) + tuple(POINT_METRICS),
                           convention="av2")  # evaluate_gate's ForecastMetrics()
    return [Path(p) for p in written.values()]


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
        raise TrustInputError(
            f"{cache}: backbone latents of size {inputs.latent_dim} do not fit the gate in {checkpoint} "
            f"(fitted on {gate.latent_dim}); fit a trust head for this backbone"
        )
    evaluation = evaluate_gate(gate, inputs, config.thresholds)
    write_evaluation(evaluation, out, stem="eval", title=f"Trust gate on {cache}")
    plot_threshold_sweep(evaluation.sweep, out / "sweep_eval.png", f"Threshold sweep ({Path(cache).name})", gate.theta)
    return evaluation
