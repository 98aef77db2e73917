"""``TraCSCallback``: TraCS scoring, gating, fusion and Base vs +TraCS metrics in ``trainer.test``.

Add it to any ``Trainer`` whose LightningModule returns ``{"forecast": Forecast,
"truth": GroundTruth | None, "batch": dict}`` from ``test_step`` (``BackboneWrapper``
does). Per test batch it scores the K candidates with the compiled rules over the
Transitional StaR Map, gates with the trust head (or a fixed ``w``) and fuses; at the
end of the epoch it gathers the per-scenario rows of all ranks, drops the duplicates
``DistributedSampler`` pads with, logs the metrics to every attached logger and (on
rank 0) writes the results parquet, metrics JSON/CSV, Table 1, plots and optionally an
AV2 submission.

The per-batch work is the Lightning-free pipeline (:mod:`tracs_plugins.pipeline`): the
scoring pool, then gate, fusion and metrics; this class only connects it to the
Trainer's hooks, ranks and loggers.

Example:
    >>> from lightning.pytorch import Trainer
    >>> cb = TraCSCallback(w=1.0)  # the shipped all.resin, ungated fusion
    >>> cb.rules[0].endswith("all.resin")
    True
    >>> Trainer(callbacks=[cb]).test(model, datamodule=dm)  # doctest: +SKIP
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future
from dataclasses import asdict
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
from lightning.pytorch.callbacks import Callback
from typing_extensions import override

from tracs_plugins.contracts import Forecast, GroundTruth
from tracs_plugins.jobs.run_outputs import Predictions, write_run_outputs
from tracs_plugins.lightning.gather import all_gather, gather_predictions
from tracs_plugins.lightning.loggers import log_images, log_run
from tracs_plugins.lightning.test_output import unpack_test_output
from tracs_plugins.metrics.functional import check_convention
from tracs_plugins.other_agents import AgentSelection, agent_selection_from
from tracs_plugins.pipeline.postprocess import TraCSPostProcessor
from tracs_plugins.pipeline.results import ScenarioResults
from tracs_plugins.pipeline.run_result import RunResult
from tracs_plugins.pipeline.scoring_pool import ScoringPool, ScoringSpec, SymbolicBatch
from tracs_plugins.pipeline.scoring_spec import (
    build_scoring_spec,
    check_fitted_convention,
    check_fitted_spec,
    spec_record,
    starmap_from,
)
from tracs_plugins.resources import DEFAULT_RULES, resolve_rules
from tracs_plugins.scoring import DEFAULT_EPS
from tracs_plugins.starmap import StarMapConfig
from tracs_plugins.trust.gate import TrustGate

__all__ = ["TraCSCallback"]

logger = logging.getLogger(__name__)


class TraCSCallback(Callback):
    """TraCS post-processing of a frozen backbone's test predictions.

    Args:
        rules: one .resin file or several (combined by conjunction of their targets); a
            bare name such as "all" (the default, the paper's program) is a shipped program.
        starmap: StaR Map settings (None: the defaults). Its `dt` must match the data
            module's (it follows the data module when left at the AV2 default).
        trust_checkpoint: a trust_head.ckpt from `tracs trust fit`; its threshold theta
            gates the fusion (binary, as in the paper). A gate fitted on scores made with
            other settings (rules text, StaR Map, dt, eps, history steps, agent selection)
            is refused in ``setup``, naming the first setting that differs.
        theta: overrides the checkpoint's threshold.
        w: fixed fusion weight for every scenario instead of a trust gate (default 1.0
            when no checkpoint is given: ungated fusion, which the paper finds harmful
            on average; use it for rule development, not for reported numbers).
        output_dir: where the result files go (default: <trainer.log_dir>/tracs).
        data_root: AV2-layout root to load scenes from (default: the data module's).
        split: split folder when the batch does not say (default "test").
        write_submission: also write submission.parquet (AV2 challenge format) of the
            fused predictions.
        ks: metrics at these k.
        scoring_workers: processes for the heavy scoring stage (0: inline). With workers
            the scoring of batch i overlaps the backbone's forward pass of batch i+1.
        max_pending: batches in flight before the loop waits (bounds memory); default
            2 * scoring_workers.
        eps: clamp of P(C) before the log in eq. 3.
        backbone_name: label of the backbone in Table 1 (default: the module's class).
        plots: write (and log to the loggers) the per-class change and tail-risk pictures.
        metric_convention: ``"av2"`` (official AV2 definitions, the default) or ``"paper"`` (the
            TraCS authors' evaluation script: independent minADE/minFDE minima, brier terms at the
            ADE-/FDE-best mode); recorded as ``metric_convention`` in ``run_info.json``.
        agent_selection: which of the backbone's other-agent predictions (``Forecast.other_agents``)
            the StaR Map sees (``AgentSelection()``: the TraCS authors' filter; a mapping of its
            fields works too); None keeps every valid one. Without ``other_agents`` the other
            agents are extrapolated at constant velocity either way.
        report: at test end also build the paper's report (Figs. 3-5, Table 1, index.html; see
            docs/report.md) into ``<output_dir>/report`` and log its figures to every logger.
    """

    def __init__(
        self,
        rules: str | list[str] = DEFAULT_RULES,
        starmap: StarMapConfig | None = None,
        trust_checkpoint: str | None = None,
        theta: float | None = None,
        w: float | None = None,
        output_dir: str | None = None,
        data_root: str | None = None,
        split: str = "test",
        write_submission: bool = False,
        ks: Sequence[int] = (1, 6),
        scoring_workers: int = 0,
        max_pending: int | None = None,
        eps: float = DEFAULT_EPS,
        backbone_name: str | None = None,
        plots: bool = True,
        metric_convention: str = "av2",
        agent_selection: AgentSelection | None = None,
        report: bool = False,
    ) -> None:
        super().__init__()
        self.metric_convention = check_convention(metric_convention)
        self.agent_selection = agent_selection_from(agent_selection)
        self._saw_other_agents = False  # some test batch carried the backbone's other-agent predictions
        if trust_checkpoint is not None and w is not None:
            raise ValueError("Expected either `trust_checkpoint` or a fixed `w`, not both")
        if trust_checkpoint is not None and not Path(trust_checkpoint).is_file():
            raise FileNotFoundError(
                f"trust_checkpoint {trust_checkpoint!r} does not exist; run `tracs trust fit` or pass a fixed `w`"
            )
        if theta is not None and not 0.0 <= float(theta) <= 1.0:
            raise ValueError(f"Expected `theta` to be in [0, 1] but got {theta!r}")
        if theta is not None and trust_checkpoint is None:
            raise ValueError("Expected `theta` only together with a `trust_checkpoint` (it thresholds the trust head)")
        if w is not None and float(w) < 0:
            raise ValueError(f"Expected `w` to be >= 0 but got {w!r}")
        if not isinstance(scoring_workers, int) or scoring_workers < 0:
            raise ValueError(f"Expected `scoring_workers` to be an int >= 0 but got {scoring_workers!r}")
        if data_root is not None and not Path(data_root).is_dir():
            raise FileNotFoundError(f"data_root {data_root!r} is not a directory; expected an AV2-layout root")
        ks = tuple(int(k) for k in ks)
        if not ks or min(ks) < 1:
            raise ValueError(f"Expected `ks` to be positive ints but got {ks}")
        self.rules = resolve_rules(rules)
        # Python callers may pass the fields; YAML gets them typed already
        self.starmap: StarMapConfig | None = starmap_from(starmap, source="TraCSCallback")
        self.trust_checkpoint = trust_checkpoint
        self.theta = None if theta is None else float(theta)
        self.w = None if w is None else float(w)
        self.output_dir = output_dir
        self.data_root = data_root
        self.split = split
        self.write_submission = write_submission
        self.ks = ks
        self.scoring_workers = scoring_workers
        self.max_pending = max(1, 2 * scoring_workers) if max_pending is None else int(max_pending)
        self.eps = float(eps)
        build_scoring_spec(self.rules, self.starmap, self.eps, self.agent_selection, source="TraCSCallback")  # checks
        self.backbone_name = backbone_name
        self.plots = plots
        self.report = report
        self._pool: ScoringPool | None = None
        self._spec: ScoringSpec | None = None
        self._post: TraCSPostProcessor | None = None
        self._pending: deque[tuple[Future[SymbolicBatch], Forecast, GroundTruth | None]] = deque()
        self._parts: list[ScenarioResults] = []
        self._predictions: list[Predictions] = []
        self.metrics: dict[str, float] = {}
        self.result: RunResult | None = None  # the typed result of the last test epoch
        self.results: ScenarioResults | None = None
        self.output_path: Path | None = None

    # -- identity and resume -----------------------------------------------------------
    @property
    @override
    def state_key(self) -> str:
        return self._generate_state_key(
            rules=[Path(r).name for r in self.rules],
            trust_checkpoint=self.trust_checkpoint,
            theta=self.theta,
            w=self.w,
            split=self.split,
        )

    @override
    def state_dict(self) -> dict[str, Any]:
        """Rows scored so far (plain numpy), so an interrupted test can resume from a checkpoint."""
        self._drain(wait_until=0)
        rows = ScenarioResults.concat(self._parts)
        return {"columns": dict(rows.columns), "ks": list(self.ks)}

    @override
    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        columns = state_dict.get("columns") or {}
        if list(state_dict.get("ks", self.ks)) != list(self.ks):
            logger.warning("TraCSCallback state has ks=%s, this callback ks=%s: ignoring it", state_dict.get("ks"), self.ks)
            return
        self._parts = [ScenarioResults(dict(columns))] if columns else []

    # -- lifecycle ------------------------------------------------------------------------
    @override
    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        if stage != "test":
            return
        self._saw_other_agents = False
        spec = self._scoring_spec(trainer)
        gate = None
        if self.trust_checkpoint is not None:
            gate = TrustGate.from_checkpoint(self.trust_checkpoint)
            # the gate is only valid on the scores it was fitted on: refuse other settings before any work
            check_fitted_spec(gate.info.get("scoring_spec"), spec_record(spec), self.trust_checkpoint)
            check_fitted_convention(gate.info.get("metric_convention"), self.metric_convention, self.trust_checkpoint)
            if self.theta is not None:
                gate.theta = self.theta
        elif self.w is None:
            logger.warning(
                "TraCSCallback: no trust_checkpoint and no w given, fusing every scenario with w=1 (ungated); "
                "fit a gate with `tracs trust fit` for reportable numbers"
            )
        # trust features measured as the head was fitted (`tracs trust fit`: from the last observed position)
        use_origin = True if gate is None else bool(getattr(gate, "use_focal_origin", True))
        self._post = TraCSPostProcessor(gate=gate, w=1.0 if self.w is None else self.w, ks=self.ks,
                                        use_focal_origin=use_origin, convention=self.metric_convention)
        self._spec = spec
        self._pool = ScoringPool(spec, self.scoring_workers)
        self._pending.clear()
        self._predictions = []

    @override
    def teardown(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    @override
    def on_exception(self, trainer: pl.Trainer, pl_module: pl.LightningModule, exception: BaseException) -> None:
        """Stop the scoring processes (queued batches are cancelled) so an interrupted run exits promptly."""
        self._pending.clear()
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    @override
    def on_test_epoch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if self._pool is None:
            raise RuntimeError("TraCSCallback.setup did not run for stage 'test'; use it with `trainer.test`")

    @override
    def on_test_batch_end(
        self,
        trainer: pl.Trainer,
        pl_module: pl.LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        forecast, truth, batch_info = unpack_test_output(outputs, batch_idx)
        assert self._pool is not None
        split = self._batch_split(batch_info if batch_info is not None else batch)
        forecast = forecast.to("cpu")
        self._saw_other_agents = self._saw_other_agents or forecast.other_agents is not None
        truth = None if truth is None else GroundTruth(truth.positions.detach().cpu(), truth.valid.detach().cpu())
        dirs = self._scenario_dirs(trainer, forecast.scenario_id, split)
        if dirs is None:  # a datamodule that only hands out scenes (inline scoring only)
            dm = trainer.datamodule
            future = self._pool.submit(forecast, scene_loader=lambda sid: dm.scene(sid, split))
        else:
            future = self._pool.submit(forecast, scenario_dirs=dirs)
        self._pending.append((future, forecast, truth))
        self._drain(wait_until=self.max_pending)

    @override
    def on_test_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._drain(wait_until=0)
        local = ScenarioResults.concat(self._parts)
        gathered = all_gather(trainer, local)
        results = ScenarioResults.concat(gathered).deduplicated().sorted()
        n_rows = sum(len(p) for p in gathered)
        self.results = results
        spec = self._spec if self._spec is not None else self._scoring_spec(trainer)
        backbone = self.backbone_name or type(pl_module).__name__
        theta = None if self._post is None or self._post.gate is None else self._post.gate.theta
        self.result = (RunResult.from_rows(results, backbone, convention=self.metric_convention,
                                           scoring=spec_record(spec), theta=theta, w=self.w, split=self.split)
                       if len(results) else None)
        self.metrics = self.result.flat() if self.result is not None else {}
        logger.info(
            "TraCS scored %d scenarios (%d rows over %d ranks; %d duplicates from sampler padding dropped)",
            len(results), n_rows, len(gathered), n_rows - len(results),
        )
        if self.metrics:
            log_dict = {f"tracs/{k}": v for k, v in self.metrics.items() if np.isfinite(v)}
            pl_module.log_dict(log_dict, sync_dist=trainer.world_size > 1)
        predictions = gather_predictions(trainer, self._predictions) if self.write_submission or self.report else None
        if trainer.is_global_zero:
            out = self._output_dir(trainer)
            self.output_path = out
            info = {
                "rules": list(self.rules),
                "trust_checkpoint": self.trust_checkpoint, "data_root": self._root(trainer),
                "theta": theta,
                "w": self.w,
                "num_scenarios": len(results),
                "num_rows_before_dedup": n_rows,
                "world_size": trainer.world_size,
                "split": self.split,
                "metric_convention": self.metric_convention,
                # what the scores were made with, so a report can recompute them exactly (Fig. 4)
                "starmap": asdict(spec.starmap or StarMapConfig()),
                "eps": spec.eps,
                "agent_selection": None if spec.agent_selection is None else asdict(spec.agent_selection),
                "other_agents": self._saw_other_agents,
            }
            written = write_run_outputs(out, results, self.result, info, plots=self.plots,
                                        predictions=predictions if self.write_submission else None)
            log_images(trainer.loggers, written.get("plots", []))
            log_run(trainer.loggers, {"backbone": backbone, "backbone_hparams": dict(getattr(pl_module, "hparams", {})
                                                                                     or {}), **info}, self.result)
            if self.report and self.result is not None and self.result.metrics:
                from tracs_plugins.reports.build import report_from_callback

                report_from_callback(out, results, self.result, info, self._root(trainer), predictions,
                                     trainer.loggers, trainer.global_step, num_history_steps=spec.num_history_steps)
        self._parts = []
        self._predictions = []

    # -- helpers -----------------------------------------------------------------------------
    def _batch_split(self, batch: Any) -> str:
        split = batch.get("split") if isinstance(batch, dict) else None
        if isinstance(split, list | tuple) and split:
            split = split[0]
        return str(split) if split else self.split

    def _scenario_dirs(self, trainer: pl.Trainer, scenario_ids: Sequence[str], split: str) -> list[Path] | None:
        """Scenario folders of a batch (scenes are loaded where the scoring runs)."""
        if self.data_root is not None:
            return [Path(self.data_root) / split / sid for sid in scenario_ids]
        dm = getattr(trainer, "datamodule", None)
        if dm is not None and hasattr(dm, "scenario_dir"):
            return [Path(dm.scenario_dir(sid, split)) for sid in scenario_ids]
        if dm is not None and hasattr(dm, "root"):
            return [Path(dm.root) / split / sid for sid in scenario_ids]
        if dm is not None and hasattr(dm, "scene") and self.scoring_workers == 0:
            return None
        raise ValueError(
            "TraCSCallback needs the scenario folders: pass `data_root` or use a datamodule with "
            "`scenario_dir(scenario_id, split)` (AV2DataModule)"
        )

    def _root(self, trainer: pl.Trainer) -> str | None:
        """The AV2-layout root of the scenes (the report's case studies read them)."""
        root = self.data_root or getattr(getattr(trainer, "datamodule", None), "root", None)
        return None if root is None else str(root)

    def _scoring_spec(self, trainer: pl.Trainer) -> ScoringSpec:
        """The spec of this run: the callback's settings with the data module's history length and dt
        (the same function ``tracs trust fit`` builds the gate's scores with)."""
        dm = getattr(trainer, "datamodule", None)
        steps, dt = getattr(dm, "num_history_steps", None), getattr(dm, "dt", None)
        return build_scoring_spec(self.rules, self.starmap, self.eps, self.agent_selection,
                                  num_history_steps=None if steps is None else int(steps),
                                  dt=None if dt is None else float(dt), source="TraCSCallback")

    def _drain(self, wait_until: int | None) -> None:
        """Finish completed batches in submission order. With ``wait_until`` block until at
        most that many batches are still in flight (0 at epoch end); None never blocks."""
        while self._pending:
            future, forecast, truth = self._pending[0]
            if not future.done() and (wait_until is None or len(self._pending) <= wait_until):
                return
            try:
                symbolic = future.result()
            except Exception as exc:
                more = " ..." if forecast.batch_size > 5 else ""
                raise RuntimeError(
                    f"TraCS scoring failed for scenarios {forecast.scenario_id[:5]}{more}: {type(exc).__name__}: {exc}"
                ) from exc
            self._pending.popleft()
            assert self._post is not None
            rows = self._post.finish(forecast, truth, symbolic)
            self._parts.append(rows)
            if self.write_submission:
                self._predictions.append(
                    (list(forecast.scenario_id), [str(t) for t in forecast.track_id],
                     forecast.trajectories.detach().cpu().numpy(), rows["p_fused"])
                )

    def _output_dir(self, trainer: pl.Trainer) -> Path:
        if self.output_dir is not None:
            return Path(self.output_dir)
        base = trainer.log_dir or trainer.default_root_dir
        return Path(base) / "tracs"
