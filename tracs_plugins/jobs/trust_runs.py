"""A split's trust inputs from its prediction cache, and ``tracs trust evaluate`` end to end.

The fit itself trains with Lightning and lives in :mod:`tracs_plugins.lightning.trust_fit`;
everything here runs without it.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

from tracs_plugins.adapters import RANDOM_WEIGHTS
from tracs_plugins.cache import load_cache, read_manifest
from tracs_plugins.config_io import ConfigError
from tracs_plugins.metrics.functional import check_convention
from tracs_plugins.pipeline.run_result import RESULT_FILE, RunResult
from tracs_plugins.pipeline.scoring_spec import (
    ScoringSettings,
    check_fitted_convention,
    check_fitted_spec,
    first_difference,
    spec_record,
)
from tracs_plugins.pipeline.symbolic_cache import cached_symbolic
from tracs_plugins.reports.table1 import DEFAULT_METRICS, POINT_METRICS, write_table1
from tracs_plugins.reports.trust_plots import plot_threshold_sweep
from tracs_plugins.trust.config import TrustConfig
from tracs_plugins.trust.evaluate import TrustEvaluation, evaluate_gate, write_evaluation
from tracs_plugins.trust.features import TrustInputError
from tracs_plugins.trust.gate import TrustGate
from tracs_plugins.trust.inputs import TrustInputs, join_inputs, load_symbolic_file
from tracs_plugins.trust.sweep import SweepResult

__all__ = ["load_split", "scoring_settings", "check_same_scoring", "run_evaluate", "write_sweep_plots",
           "write_table1_files", "evaluation_result"]

log = logging.getLogger(__name__)

Rules = str | Path | Sequence[str | Path]


def scoring_settings(rules: Rules | None, scoring: ScoringSettings | None, config: TrustConfig) -> ScoringSettings | None:
    """What a split is scored with: the run config's settings (``rules`` overriding its rules), else ``rules``
    with the trust config's ``agent_selection`` and the callback's other defaults; None when neither is given.

    Raises:
        ConfigError: the trust config sets an ``agent_selection`` other than the run config's callback.
    """
    if scoring is None:
        if rules is None:
            return None
        return ScoringSettings(rules, agent_selection=config.selection, source="--rules and the trust config")
    if config.agent_selection is not None and config.selection != scoring.agent_selection:
        mine = None if scoring.agent_selection is None else asdict(scoring.agent_selection)
        raise ConfigError(
            f"the trust config's agent_selection {config.agent_selection} differs from the TraCSCallback's "
            f"({mine}) in {scoring.source}; remove agent_selection from the trust config (the run config is the one "
            "source of the scoring settings)",
            key="agent_selection",
        )
    return scoring if rules is None else replace(scoring, rules=rules)


def _time_axis(settings: ScoringSettings, manifest: dict, cache_dir: str | Path) -> tuple[int | None, float | None]:
    """The data's history length and dt: the run config's where it states them, else the cache manifest's."""
    values = []
    for name in ("num_history_steps", "dt"):
        stated, recorded = getattr(settings, name), manifest.get(name)
        if stated is not None and recorded is not None and float(stated) != float(recorded):
            raise TrustInputError(
                f"{cache_dir}: the prediction cache was filled with data {name}={recorded} (its manifest.json) but "
                f"the run config ({settings.source}) sets data.{name}={stated}; score with the config the cache was "
                "made with, or re-run `tracs predict` with this one"
            )
        values.append(stated if stated is not None else recorded)
    steps, dt = values
    return (None if steps is None else int(steps)), (None if dt is None else float(dt))


def load_split(
    cache_dir: str | Path,
    data_root: str | Path | None,
    split: str | None,
    rules: Rules | None,
    config: TrustConfig,
    symbolic_file: str | Path | None = None,
    default_split: str | None = None,
    scoring: ScoringSettings | None = None,
) -> TrustInputs:
    """A split's :class:`TrustInputs` from its prediction cache and TraCS scores.

    ``symbolic_file`` (precomputed scores) wins; otherwise the scores are computed from
    the scenes under ``data_root`` with the spec :func:`scoring_settings` gives (the run
    config's callback settings, ``rules`` overriding its rules), built by
    :func:`~tracs_plugins.pipeline.scoring_spec.build_scoring_spec` as the callback builds
    its own, and cached beside the prediction cache. The scenes' history length and dt are
    the run config's ``data`` values, else the cache manifest's (what the data module that
    filled it used); the split name defaults to the manifest's. The inputs carry the
    spec's record (``inputs.scoring``; None for precomputed scores).
    """
    cached = load_cache(cache_dir)
    if symbolic_file is not None:
        return join_inputs(cached, load_symbolic_file(symbolic_file), source=str(cache_dir))
    settings = scoring_settings(rules, scoring, config)
    if data_root is None or settings is None:
        raise TrustInputError(
            f"{cache_dir}: TraCS scores need --data-root and the scoring settings: --config <the run config of "
            "`tracs test`> or --rules (or pass precomputed --symbolic-* files)"
        )
    manifest = read_manifest(cache_dir)
    if manifest.get("weights") == RANDOM_WEIGHTS:
        log.warning("%s was filled by a backbone on random weights (--model.allow_random_weights)", cache_dir)
    split = split or manifest.get("split") or default_split
    steps, dt = _time_axis(settings, manifest, cache_dir)
    spec = settings.spec(num_history_steps=steps, dt=dt)
    if cached.forecast.other_agents is not None:
        log.info("%s holds the backbone's other-agent predictions: scoring with them (agent_selection=%s)",
                 cache_dir, spec.agent_selection)
    scores, path = cached_symbolic(cache_dir, data_root, split, spec, config.scoring_batch_size, cached,
                                   config.scoring_workers)
    log.info("TraCS scores of %s: %s", cache_dir, path)
    inputs = join_inputs(cached, scores, source=str(cache_dir))
    inputs.scoring = spec_record(spec)
    return inputs


def check_same_scoring(first: TrustInputs, second: TrustInputs) -> None:
    """Two splits of one fit must be scored alike (e.g. caches filled with different data settings are not)."""
    if first.scoring is None or second.scoring is None:
        return
    key = first_difference(first.scoring, second.scoring)
    if key is not None:
        raise TrustInputError(
            f"{second.source}: scored with other settings than {first.source} (first difference: {key}); "
            "both caches must come from the same data settings (re-run `tracs predict` with one config)"
        )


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


def evaluation_result(evaluation: TrustEvaluation, backbone: str, split: str | None = None) -> RunResult:
    """The evaluation as a run result: Base vs the gated fusion with the saved policy."""
    return RunResult.from_group_means(
        evaluation.metrics["base"], evaluation.metrics["gated_" + evaluation.policy], backbone,
        counts={"overall": float(len(evaluation.scenarios)), **evaluation.counts},
        convention=check_convention(evaluation.convention), theta=evaluation.theta, split=split)


def write_table1_files(evaluation: TrustEvaluation, out: Path, backbone: str) -> list[Path]:
    """The project's Table 1 files (Base vs gated fusion with the saved policy) and their ``result.json``."""
    result = evaluation_result(evaluation, backbone)
    written = write_table1(result, out / "table1", metrics=tuple(DEFAULT_METRICS) + tuple(POINT_METRICS))
    return [Path(p) for p in written.values()] + [result.write(out / "table1" / RESULT_FILE)]


def run_evaluate(
    checkpoint: str | Path,
    cache: str | Path,
    out: str | Path,
    data_root: str | Path | None = None,
    rules: str | Path | Sequence[str | Path] | None = None,
    split: str | None = None,
    symbolic: str | Path | None = None,
    config: TrustConfig | None = None,
    scoring: ScoringSettings | None = None,
) -> TrustEvaluation:
    """Apply a fitted gate (its saved theta) to another cache and write the same result files.

    The cache is scored as :func:`load_split` says, and a gate fitted on scores made with
    other settings is refused as ``TraCSCallback`` refuses it (precomputed ``symbolic``
    scores cannot be checked). Metrics use the run config's metric convention, else the
    one the gate was fitted under.
    """
    config = config or TrustConfig()
    out = Path(out)
    gate = TrustGate.from_checkpoint(checkpoint)
    inputs = load_split(cache, data_root, split, rules, config, symbolic, scoring=scoring)
    if inputs.scoring is not None:
        check_fitted_spec(gate.info.get("scoring_spec"), inputs.scoring, checkpoint, consumer="`tracs trust evaluate`")
    convention = scoring.metric_convention if scoring is not None else str(gate.info.get("metric_convention", "av2"))
    check_fitted_convention(gate.info.get("metric_convention"), convention, checkpoint)
    if inputs.latent_dim != gate.latent_dim:
        raise TrustInputError(
            f"{cache}: backbone latents of size {inputs.latent_dim} do not fit the gate in {checkpoint} "
            f"(fitted on {gate.latent_dim}); fit a trust head for this backbone"
        )
    evaluation = evaluate_gate(gate, inputs, config.thresholds, convention)
    write_evaluation(evaluation, out, stem="eval", title=f"Trust gate on {cache}")
    plot_threshold_sweep(evaluation.sweep, out / "sweep_eval.png", f"Threshold sweep ({Path(cache).name})", gate.theta)
    return evaluation
