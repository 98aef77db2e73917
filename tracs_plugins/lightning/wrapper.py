"""``BackboneWrapper``: any forecasting backbone as a LightningModule that emits Forecasts.

For ``test``/``predict`` the backbone is frozen (eval mode, ``requires_grad=False``),
its latents and mode scores are captured by forward hooks on module paths from config
(the backbone is never edited), and each step returns ``{"forecast": Forecast,
"truth": GroundTruth | None, "batch": batch}`` with trajectories in the global frame
and probabilities = softmax(mode logits). With ``trainable=True`` the same module
trains a backbone that has a ``loss(output, batch)`` method (the reference model).

A backbone with parameters is never tested or predicted on its random initial
weights by accident: without a ``checkpoint_path``, weights restored from a Lightning
checkpoint, or a fit in the same run, ``test``/``predict`` stop with
:class:`~tracs_plugins.adapters.MissingWeightsError` unless ``allow_random_weights``.
"""

from __future__ import annotations

import importlib
import inspect
import logging
from collections.abc import Mapping, Sequence
from typing import Any

import lightning.pytorch as pl
import torch
from torch import nn
from typing_extensions import override

from tracs_plugins.adapters import (
    RANDOM_WEIGHTS,
    AdapterOutput,
    BackboneAdapter,
    LatentHooks,
    MissingWeightsError,
    adopt_checkpoint_settings,
    load_backbone_weights,
    read_checkpoint,
)
from tracs_plugins.config_io import ConfigError, closest_names
from tracs_plugins.contracts import Forecast, GroundTruth
from tracs_plugins.metrics import ForecastMetrics

__all__ = ["BackboneWrapper", "backbone_arguments", "instantiate_backbone"]

logger = logging.getLogger(__name__)

#: Capture names the wrapper understands (hook names map to these Forecast fields).
HOOK_NAMES: tuple[str, ...] = ("focal_embedding", "scene_embedding", "mode_logits")
#: Metrics logged at the end of validation / test (keys of ForecastMetrics).
_LOGGED_GROUPS = ("overall", "balanced")


def _backbone_class(class_path: str) -> type:
    module_name, _, cls_name = str(class_path).rpartition(".")
    try:
        return getattr(importlib.import_module(module_name), cls_name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ImportError(f"backbone class {class_path!r} cannot be imported ({exc})") from exc


def backbone_class(class_path: str) -> type:
    """The class a config's ``class_path`` names (a backbone, its adapter), imported on demand."""
    return _backbone_class(class_path)


def backbone_arguments(class_path: str) -> set[str]:
    """Names of the arguments the backbone class takes (to pass the data's time axis on)."""
    return set(inspect.signature(_backbone_class(class_path)).parameters) - {"self", "args", "kwargs"}


def instantiate_backbone(spec: nn.Module | Mapping[str, Any] | str) -> nn.Module:
    """An ``nn.Module``, a ``{"class_path": ..., "init_args": {...}}`` dict, or a class path."""
    if isinstance(spec, nn.Module):
        return spec
    if isinstance(spec, str):
        spec = {"class_path": spec}
    if not isinstance(spec, Mapping) or "class_path" not in spec:
        raise TypeError(f"Expected `backbone` to be an nn.Module, a class path or a class_path dict but got {spec!r}")
    cls = _backbone_class(spec["class_path"])
    module = cls(**dict(spec.get("init_args", {})))
    if not isinstance(module, nn.Module):
        raise TypeError(f"{spec['class_path']} built a {type(module).__name__}, expected an nn.Module")
    return module


def _positions(points: torch.Tensor) -> torch.Tensor:
    """Global positions as float64 (~1e-3 m float32 steps at city coordinates); float32 or bfloat16 widened."""
    return points.double()


class BackboneWrapper(pl.LightningModule):
    """Wrap a backbone for ``trainer.test`` / ``trainer.predict`` (frozen) or ``fit`` (trainable).

    Args:
        backbone: the model: an nn.Module or upstream LightningModule (in YAML: class_path
            and init_args; a dict or class path string also works in Python).
        hooks: capture name (focal_embedding, scene_embedding, mode_logits) -> dotted
            module path in the backbone; checked now, before any data is loaded.
        adapter: how to call the backbone and read its output (default: the backbone
            returns a mapping with trajectories and logits, frame from its `frame` attribute).
        checkpoint_path: backbone weights (state dict or Lightning checkpoint); a
            checkpoint of another backbone raises with a key/shape summary.
        allow_random_weights: test or predict without trained weights on purpose (a
            backbone with parameters, no checkpoint_path and no fit in this run is an
            error otherwise).
        trainable: train the backbone (needs a `loss(output, batch)` method); otherwise
            it is frozen and `fit` refuses to run.
        learning_rate: AdamW learning rate, cosine-annealed over max_epochs.
        weight_decay: AdamW weight decay.
        metric_ks: k values of the Base metrics logged in validation and test.
        log_test_metrics: log Base metrics (minADE/minFDE/MR/brier at metric_ks) in test.

    Example:
        >>> from backbones.reference import ReferenceForecaster, HOOKS
        >>> wrapper = BackboneWrapper(ReferenceForecaster(), hooks=HOOKS)
        >>> any(p.requires_grad for p in wrapper.backbone.parameters())
        False
    """

    def __init__(
        self,
        backbone: nn.Module,
        hooks: dict[str, str] | None = None,
        adapter: BackboneAdapter | None = None,
        checkpoint_path: str | None = None,
        allow_random_weights: bool = False,
        trainable: bool = False,
        learning_rate: float = 1e-3,
        weight_decay: float = 1e-4,
        metric_ks: Sequence[int] = (1, 6),
        log_test_metrics: bool = True,
    ) -> None:
        super().__init__()
        hooks = dict(hooks or {})
        unknown = sorted(set(hooks) - set(HOOK_NAMES))
        if unknown:
            close = closest_names(unknown[0], HOOK_NAMES)
            raise ConfigError(
                f"unknown hook name {unknown[0]!r}{'; did you mean ' + repr(close[0]) + '?' if close else ''} "
                f"(hook names: {', '.join(HOOK_NAMES)})",
                key=f"hooks.{unknown[0]}",
            )
        self.backbone = instantiate_backbone(backbone)
        self.backbone_class = f"{type(self.backbone).__module__}.{type(self.backbone).__qualname__}"
        self.save_hyperparameters(ignore=["backbone", "adapter"])
        self.hparams["backbone_class"] = self.backbone_class
        self.adapter = adapter or BackboneAdapter()
        self.hook_paths = hooks
        checkpoint = read_checkpoint(checkpoint_path) if checkpoint_path else None
        if checkpoint_path:  # before the hooks: an upstream backbone may rebuild itself from its hyper-parameters
            adopt_checkpoint_settings(self.backbone, checkpoint, checkpoint_path)
        self._hooks = LatentHooks(self.backbone, hooks)  # unknown path -> HookPathError, now
        if checkpoint_path:
            load_backbone_weights(self.backbone, checkpoint_path, checkpoint)
        self.checkpoint_path = checkpoint_path
        self.allow_random_weights = allow_random_weights
        self._weights_restored = False  # by a Lightning checkpoint or a fit in this run
        self.trainable = trainable
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.log_test_metrics = log_test_metrics
        self.metric_ks = tuple(int(k) for k in metric_ks)
        self.val_metrics = ForecastMetrics(ks=self.metric_ks, on_unnormalized="renormalize")
        self.test_metrics = ForecastMetrics(ks=self.metric_ks, on_unnormalized="renormalize")
        if not trainable:
            self.freeze_backbone()

    # ---- freezing ----------------------------------------------------------------------
    def freeze_backbone(self) -> None:
        """Eval mode and no gradients for every backbone parameter (idempotent)."""
        self.trainable = False
        self.backbone.eval()
        self.backbone.requires_grad_(False)

    @override
    def train(self, mode: bool = True) -> BackboneWrapper:
        super().train(mode)
        if not self.trainable:
            self.backbone.eval()  # Lightning calls train() around fit/validate loops
        return self

    # ---- the forecast ------------------------------------------------------------------
    def _latent(self, name: str, out: AdapterOutput, batch: Mapping[str, Any]) -> torch.Tensor:
        if name in self._hooks.outputs:
            return self.adapter.select(name, self._hooks.outputs[name], batch)
        if name in out.latents:
            return out.latents[name]
        raise KeyError(
            f"{self.backbone_class}: no {name!r}: add `hooks: {{{name}: <module path>}}` to the model config "
            f"(the module whose output is the latent), or return it from the adapter"
        )

    def forecast(self, batch: Mapping[str, Any]) -> tuple[Forecast, GroundTruth | None, AdapterOutput]:
        """Run the backbone on ``batch``: the Forecast, its ground truth (None without GT) and the raw output."""
        self._hooks.clear()
        out = self.adapter(self.backbone, batch)
        if "mode_logits" in self.hook_paths:
            logits = self._latent("mode_logits", out, batch)
        elif out.logits is not None:
            logits = out.logits
        else:
            raise KeyError(f"{self.backbone_class}: no mode logits: add `hooks: {{mode_logits: <module path>}}`")
        b, k = out.trajectories.shape[:2]
        if tuple(logits.shape) != (b, k):
            raise ValueError(
                f"mode logits of shape {tuple(logits.shape)} do not match the trajectories' [B, K] = [{b}, {k}]; "
                "check the `mode_logits` hook path or the adapter's `select`"
            )
        latents = {n: self._latent(n, out, batch) for n in ("focal_embedding", "scene_embedding")}
        for name, value in latents.items():
            if value.ndim != 2 or value.shape[0] != b:
                raise ValueError(f"{name} has shape {tuple(value.shape)}, expected [B={b}, D]; reduce it in adapter.select")
        forecast = Forecast(
            scenario_id=list(batch["scenario_id"]),
            track_id=[str(t) for t in batch["track_id"]],
            agent_class=batch["agent_class"].long(),
            trajectories=_positions(out.trajectories),
            probabilities=torch.softmax(logits.float(), dim=-1),
            focal_embedding=latents["focal_embedding"].float(),
            scene_embedding=latents["scene_embedding"].float(),
            other_agents=out.other_agents,
        )
        truth = None
        if "future" in batch and bool(batch["future_valid"].any()):
            truth = GroundTruth(_positions(batch["future"]), batch["future_valid"].bool())
        return forecast, truth, out

    @override
    def forward(self, batch: Mapping[str, Any]) -> Forecast:
        return self.forecast(batch)[0]

    # ---- steps -------------------------------------------------------------------------
    def _update(self, metrics: ForecastMetrics, forecast: Forecast, truth: GroundTruth | None) -> None:
        if truth is None:
            return
        metrics.update(forecast.trajectories, forecast.probabilities, truth.positions, forecast.agent_class,
                       mask=truth.valid.any(-1), gt_valid=truth.valid)

    def _log_metrics(self, metrics: ForecastMetrics, prefix: str) -> None:
        if metrics.num_scenarios == 0:
            metrics.reset()
            return
        values = metrics.compute()
        logged = {f"{prefix}/{k}": v.float() for k, v in values.items() if k.split("/")[1] in _LOGGED_GROUPS}
        self.log_dict(logged, sync_dist=False)  # ForecastMetrics already reduced across ranks
        metrics.reset()

    @override
    def on_fit_start(self) -> None:
        if not self.trainable:
            raise RuntimeError(
                f"{self.backbone_class} is frozen (model.trainable: false); set `model.trainable: true` "
                "to train it, or use `tracs test` / `tracs predict`"
            )
        if not callable(getattr(self.backbone, "loss", None)):
            raise TypeError(f"{self.backbone_class} has no `loss(output, batch)` method; it cannot be trained here")

    @override
    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> torch.Tensor:
        out = self.adapter(self.backbone, batch)
        losses = self.backbone.loss(out.raw, batch)
        n = len(batch["scenario_id"])
        self.log("train/loss", losses["loss"], prog_bar=True, batch_size=n)
        for key in ("regression", "classification"):
            if key in losses:
                self.log(f"train/{key}", losses[key], batch_size=n)
        return losses["loss"]

    @override
    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        forecast, truth, out = self.forecast(batch)
        if self.trainable and callable(getattr(self.backbone, "loss", None)):
            losses = self.backbone.loss(out.raw, batch)
            self.log("val/loss", losses["loss"], prog_bar=True, batch_size=forecast.batch_size, sync_dist=True)
        self._update(self.val_metrics, forecast, truth)

    @override
    def on_validation_epoch_end(self) -> None:
        self._log_metrics(self.val_metrics, "val")

    @property
    def weights_source(self) -> str:
        """Where the backbone's weights come from (recorded in prediction caches and results)."""
        if self.checkpoint_path:
            return str(self.checkpoint_path)
        if self._weights_restored:
            return "restored by Lightning (fit in this run, or ckpt_path)"
        if not any(True for _ in self.backbone.parameters()):
            return "none needed (no parameters)"
        return RANDOM_WEIGHTS

    def _require_weights(self, stage: str) -> None:
        if self.weights_source == RANDOM_WEIGHTS and not self.allow_random_weights:
            raise MissingWeightsError(
                f"{stage}: {self.backbone_class} has no trained weights (no checkpoint_path, and it was not fitted "
                "in this run); pass --model.checkpoint_path <checkpoint> (an upstream checkpoint, or the best.ckpt "
                "of `tracs fit`), or --model.allow_random_weights true to run on random weights on purpose"
            )

    @override
    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        self._weights_restored = True

    @override
    def on_fit_end(self) -> None:
        self._weights_restored = True

    @override
    def on_test_start(self) -> None:
        self._require_weights("test")
        self.freeze_backbone()  # test and predict always see the frozen backbone

    @override
    def on_predict_start(self) -> None:
        self._require_weights("predict")
        self.freeze_backbone()

    @override
    def test_step(self, batch: Mapping[str, Any], batch_idx: int, dataloader_idx: int = 0) -> dict[str, Any]:
        forecast, truth, _ = self.forecast(batch)
        if self.log_test_metrics:
            self._update(self.test_metrics, forecast, truth)
        return {"forecast": forecast, "truth": truth, "batch": batch}

    @override
    def on_test_epoch_end(self) -> None:
        if self.log_test_metrics:
            self._log_metrics(self.test_metrics, "test")

    @override
    def predict_step(self, batch: Mapping[str, Any], batch_idx: int, dataloader_idx: int = 0) -> dict[str, Any]:
        forecast, truth, _ = self.forecast(batch)
        return {"forecast": forecast, "truth": truth, "batch": batch}

    @override
    def configure_optimizers(self) -> Any:
        params = [p for p in self.backbone.parameters() if p.requires_grad]
        if not params:
            return None
        optimizer = torch.optim.AdamW(params, lr=self.learning_rate, weight_decay=self.weight_decay)
        epochs = self.trainer.max_epochs if self._trainer is not None else None
        if not epochs or epochs < 1:
            return optimizer
        scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=epochs, eta_min=self.learning_rate * 0.01)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "epoch"}}
