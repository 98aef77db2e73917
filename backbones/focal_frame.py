"""What DeMo and Polaris share: one checkout layout, one input path, one reading of the output.

Both upstreams (Polaris grew out of DeMo's code) keep their code under ``src/``, read an AV2
scenario with ``Av2Extractor.get_data`` and turn it into the focal agent's frame with
``Av2Dataset.process`` (the ``test`` split: no targets, so the input never depends on the
future), batch with ``collate_fn``, and build a ``ModelForecast`` from the ``target.model``
section of a hydra yaml. Their outputs have the same layout: modes in the focal frame at step
49, the dense predictor's ``y_hat_others`` for the other agents, the scene tokens after
``net.norm``. :class:`FocalFrameForecaster` and :class:`FocalFrameAdapter` hold that once; the
subclasses in ``backbones/demo.py`` and ``backbones/polaris.py`` say only where they differ
(kernels, the call, output key names, how agent centres are stored).

Other agents: valid are the agents the upstream's loss trains the dense predictor on: a
real (non-padding) agent token whose type is not of the STATIC / BACKGROUND / CONSTRUCTION
/ RIDERLESS_BICYCLE / UNKNOWN group (``x_attr[..., 2]``, ``OBJECT_TYPE_MAP_COMBINED``, the
same in both checkouts); their class is the AV2 type's TraCS class.

Hyper-parameters: a checkpoint of their Lightning ``Trainer`` records ``hyper_parameters.model``
(the model arguments); :meth:`FocalFrameForecaster.adopt_checkpoint_hyper_parameters` builds
``net`` from them, and a value that ``model_overrides`` sets differently is an error.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, ClassVar

import torch
import yaml
from torch import nn

from backbones.preprocess_cache import PreprocessCache
from backbones.upstream import (
    UpstreamError,
    UpstreamRepo,
    import_upstream,
    require_timm,
    resolve_root,
    settle_hyper_parameters,
)
from tracs_plugins.adapters import BackboneAdapter
from tracs_plugins.constants import AV2_DT, AV2_FUTURE_STEPS, AV2_HISTORY_STEPS
from tracs_plugins.contracts import OtherAgentsForecast
from tracs_plugins.frames import heading_frame_to_global
from tracs_plugins.vocabulary import AGENT_CLASSES, AV2_OBJECT_TYPE_TO_CLASS

__all__ = ["DEFAULT_MODEL_CONFIG", "FocalFrameAdapter", "FocalFrameForecaster", "read_upstream_config",
           "STATIC_GROUP"]

#: The upstreams' single-frame model config (``stream_model_forecast.yaml`` is +RealMotion).
DEFAULT_MODEL_CONFIG = "conf/model/model_forecast.yaml"
#: ``OBJECT_TYPE_MAP_COMBINED`` group of static, background, construction, riderless bicycle, unknown.
STATIC_GROUP = 3
#: Upstream files whose code decides the preprocessed items (their digest is part of the cache key).
PREPROCESS_SOURCES = ("src/datamodule/av2_extractor.py", "src/datamodule/av2_dataset.py")


def read_upstream_config(repo: UpstreamRepo, root: Path, path: str | os.PathLike[str], section: str) -> dict:
    """``target.<section>`` of one of the upstream's hydra yamls (``path`` absolute or under the checkout)."""
    file = Path(path).expanduser()
    file = file if file.is_absolute() else root / file
    if not file.is_file():
        raise UpstreamError(f"{repo.name}: config {file} not found (give a path under the checkout, e.g. "
                            f"{DEFAULT_MODEL_CONFIG}, or an absolute one)")
    data = yaml.safe_load(file.read_text(encoding="utf-8"))
    target = data.get("target") if isinstance(data, Mapping) else None
    if not isinstance(target, Mapping) or not isinstance(target.get(section, {}), Mapping):
        raise UpstreamError(f"{repo.name}: {file} has no `target.{section}` mapping (not one of the upstream's "
                            f"conf/ files?)")
    return dict(target.get(section) or {})


def check_av2_time_axis(name: str, num_history_steps: int, num_future_steps: int, dt: float) -> None:
    """Both upstreams read 110 steps with 'now' at index 49 and decode 60 steps at 0.1 s."""
    given = {"num_history_steps": num_history_steps, "num_future_steps": num_future_steps, "dt": dt}
    fixed = {"num_history_steps": AV2_HISTORY_STEPS, "num_future_steps": AV2_FUTURE_STEPS, "dt": AV2_DT}
    wrong = {k: v for k, v in given.items() if not math.isclose(float(v), fixed[k], rel_tol=1e-9)}
    if wrong:
        raise ValueError(f"Expected the data's time axis to be {name}'s {fixed} (fixed in its extractor, dataset and "
                         f"decoder) but got {wrong}; set data.num_history_steps / num_future_steps / dt accordingly")


class FocalFrameForecaster(nn.Module):
    """An upstream ``ModelForecast`` (``self.net``) with the upstream's own AV2 preprocessing.

    Args:
        upstream_root: the checkout (default ``$<REPO.env_var>``).
        model_config: their hydra model yaml (under the checkout, or absolute); default
            ``conf/model/model_forecast.yaml``. Only ``ModelForecast`` (single frame) runs here.
        model_overrides: model arguments the config sets; they replace the yaml's, and a
            checkpoint's ``hyper_parameters`` must agree with them.
        cpu_kernels: where the CUDA kernels the model imports are missing, use the
            pure-PyTorch ones of :mod:`backbones.cpu_ops`; without it a missing kernel
            package raises :class:`~backbones.upstream.UpstreamError` saying what to install.
        preprocess_cache_dir: keep the preprocessed scenarios on disk too (one file each).
        num_history_steps, num_future_steps, dt: the data's time axis (linked from the data
            module); fixed to AV2's 50 / 60 steps at 10 Hz by the upstream code.

    Attributes:
        kernels: ``"real"`` or ``"cpu"``, which kernels the model runs on.
        net: the upstream model (``Trainer.net``); model_args: the arguments it was built with.
        extractor, upstream_dataset: the upstream's ``Av2Extractor`` and ``Av2Dataset``.
        preprocess_cache: the :class:`PreprocessCache` of upstream inputs (``misses`` = scenarios built).
    """

    frame = "global"
    REPO: ClassVar[UpstreamRepo]
    MODULES: ClassVar[tuple[str, ...]] = ("src.model.model_forecast", "src.datamodule.av2_extractor",
                                          "src.datamodule.av2_dataset", "src.datamodule.av2_data_utils")

    def __init__(self, upstream_root: str | None = None, model_config: str | None = None,
                 model_overrides: dict[str, Any] | None = None, cpu_kernels: bool = False,
                 preprocess_cache_dir: str | None = None, num_history_steps: int = AV2_HISTORY_STEPS,
                 num_future_steps: int = AV2_FUTURE_STEPS, dt: float = AV2_DT) -> None:
        super().__init__()
        name = self.REPO.name
        check_av2_time_axis(name, num_history_steps, num_future_steps, dt)
        self.num_history_steps, self.num_future_steps, self.dt = AV2_HISTORY_STEPS, AV2_FUTURE_STEPS, AV2_DT
        self.root = resolve_root(self.REPO, upstream_root)
        self.kernels = self._check_kernels(cpu_kernels)
        require_timm(self.REPO)
        mods = import_upstream(self.REPO, self.root, self.MODULES)
        self._model_cls = self._model_class(mods)

        self.model_config = str(model_config or DEFAULT_MODEL_CONFIG)
        from_file = read_upstream_config(self.REPO, self.root, self.model_config, "model")
        model_type = from_file.pop("type", "ModelForecast")
        if model_type != "ModelForecast":
            raise ValueError(f"Expected the {name} model type 'ModelForecast' ({DEFAULT_MODEL_CONFIG}) but got "
                             f"{model_type!r} from {self.model_config}: StreamModelForecast (+RealMotion) runs on "
                             "sequences of frames, which this adapter does not build")
        self._accepted = sorted(set(inspect.signature(self._model_cls).parameters) - {"self", "args", "kwargs"})
        overrides = dict(model_overrides or {})
        self._check_model_args({**from_file, **overrides}, f"{self.model_config} and model_overrides")
        # the upstream file's values are defaults; what the user's config states must match a checkpoint
        self.default_model_args = from_file if model_config is None else {}
        self.explicit_model_args = overrides if model_config is None else {**from_file, **overrides}
        self.model_args: dict[str, Any] = {}
        self._build_net({**self.default_model_args, **self.explicit_model_args})

        dataset_mod = mods["src.datamodule.av2_dataset"]
        self._collate = dataset_mod.collate_fn
        with contextlib.redirect_stdout(io.StringIO()):  # it prints its (here unused) file count
            # split "test": the model's inputs are the same for every split; "test" builds no
            # targets, so nothing after the current step reaches them
            self.upstream_dataset = dataset_mod.Av2Dataset(split="test", **self._dataset_arguments(self.root))
        self.extractor = mods["src.datamodule.av2_extractor"].Av2Extractor(mode="test")
        self.register_buffer("_class_of_type", _class_lookup(mods["src.datamodule.av2_data_utils"]),
                             persistent=False)
        sources = hashlib.sha1(b"".join((self.root / p).read_bytes() for p in PREPROCESS_SOURCES)).hexdigest()
        self.preprocess_cache = PreprocessCache(
            {"upstream": name, "root": str(self.root), "sources": sources[:16], "split": "test",
             "dataset": self._dataset_settings(), "extractor_radius": getattr(self.extractor, "radius", None),
             "format": 2}, cache_dir=preprocess_cache_dir)

    # ---- what a subclass says ---------------------------------------------------------------
    def _check_kernels(self, cpu_kernels: bool) -> str:
        """Make the model's kernel package importable (:func:`backbones.kernels.require_kernels`); per upstream."""
        raise NotImplementedError(f"{type(self).__name__} must say which kernels its model imports")

    def _model_class(self, mods: Mapping[str, ModuleType]) -> type:
        return mods["src.model.model_forecast"].ModelForecast

    def _dataset_arguments(self, root: Path) -> dict[str, Any]:
        """``Av2Dataset``'s arguments besides ``split``; per upstream (their dataset signatures differ)."""
        raise NotImplementedError(f"{type(self).__name__} must give its upstream's Av2Dataset arguments")

    def _dataset_settings(self) -> dict[str, Any]:
        """What of the dataset changes the items (part of the cache key)."""
        return {"num_historical_steps": AV2_HISTORY_STEPS}

    def agent_centers(self, data: Mapping[str, Any]) -> torch.Tensor:
        """``[B, N, 2]`` Cartesian agent positions at step 49, focal frame."""
        return data["x_centers"]

    # ---- the model ------------------------------------------------------------------------
    def _check_model_args(self, args: Mapping[str, Any], where: str) -> None:
        unknown = sorted(set(args) - set(self._accepted))
        if unknown:
            raise ValueError(f"Expected {self.REPO.name} model arguments among {self._accepted} but got {unknown} "
                             f"(from {where})")
        if int(args.get("future_steps", AV2_FUTURE_STEPS)) != AV2_FUTURE_STEPS:
            raise ValueError(f"Expected {self.REPO.name}'s `future_steps` to be {AV2_FUTURE_STEPS} (its decoder is "
                             f"fixed to it) but got {args['future_steps']} from {where}")

    def _build_net(self, args: Mapping[str, Any]) -> None:
        try:
            self.net = self._model_cls(**args)
        except TypeError as exc:
            if "bimamba" not in str(exc):
                raise
            raise UpstreamError(f"{self.REPO.name} builds Mamba(..., bimamba=...), which the installed mamba_ssm "
                                f"does not take ({exc}): install VideoMamba's fork (docs/backbones.md)") from exc
        self.model_args = dict(args)

    def adopt_checkpoint_hyper_parameters(self, hparams: Mapping[str, Any] | None, source: str) -> None:
        """Rebuild ``net`` with the model arguments their ``Trainer`` checkpoint records (``hyper_parameters.model``)."""
        record = hparams.get("model") if hparams else None
        if record is not None and not isinstance(record, Mapping):
            record = None
        if record is not None:
            record = dict(record)
            model_type = record.pop("type", "ModelForecast")  # their Trainer pops it from the recorded dict
            if model_type != "ModelForecast":
                raise UpstreamError(f"{self.REPO.name}: {source} holds a {model_type!r}; only ModelForecast runs here")
            self._check_model_args(record, f"{source}'s hyper_parameters.model")
        args = settle_hyper_parameters(self.REPO.name, source, self.default_model_args, self.explicit_model_args,
                                       record, self._accepted,
                                       where="the config (model_overrides / model_config)")
        if args != self.model_args:
            device = next(self.net.parameters()).device
            self._build_net(args)
            self.net.to(device)

    # ---- the input ------------------------------------------------------------------------
    def preprocess(self, scenario_dir: str | os.PathLike[str]) -> dict[str, Any]:
        """The upstream's focal-centred item of one AV2 scenario folder (cached)."""
        return self.preprocess_cache.get(Path(scenario_dir), self._process)

    def _process(self, folder: Path) -> dict[str, Any]:
        parquet = folder / f"scenario_{folder.name}.parquet"
        if not parquet.is_file() or not (folder / f"log_map_archive_{folder.name}.json").is_file():
            raise FileNotFoundError(f"{self.REPO.name}: {folder} is not an AV2 scenario folder ({parquet.name} and "
                                    f"log_map_archive_{folder.name}.json expected)")
        try:
            raw = self.extractor.get_data(parquet)
        except UnboundLocalError as exc:  # `focal_idx` is only set by a track of category 3
            raise ValueError(f"{self.REPO.name}: {parquet} has no focal track (object_category 3) ({exc})") from None
        return self.upstream_dataset.process(raw)[-1]

    def make_batch(self, scenario_dirs: Sequence[str | os.PathLike[str]], track_ids: Sequence[str] | None = None,
                   scenario_ids: Sequence[str] | None = None) -> dict[str, Any]:
        """Their collated batch of the scenario folders, on the model's device.

        ``track_ids`` / ``scenario_ids`` (the TraCS batch's) are checked against the
        upstream's focal agent (its agent 0); a mismatch raises ``ValueError``.
        """
        items = [self.preprocess(d) for d in scenario_dirs]
        for row, item in enumerate(items):
            for key, ours in (("scenario_id", scenario_ids), ("track_id", track_ids)):
                if ours is not None and str(item[key]) != str(ours[row]):
                    raise ValueError(f"{scenario_dirs[row]}: {self.REPO.name}'s focal agent (agent 0) has {key} "
                                     f"{str(item[key])!r} but the batch row {row} has {str(ours[row])!r}; the data "
                                     "module and the upstream disagree about the focal track")
        data = self._collate([[item] for item in items])[-1]
        device = next(self.net.parameters()).device
        return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in data.items()}

    # ---- the output -----------------------------------------------------------------------
    def to_global(self, local: torch.Tensor, data: Mapping[str, Any]) -> torch.Tensor:
        """``[B, ..., 2]`` in their focal frame -> global, float64 (their own float32-rounded origin)."""
        return heading_frame_to_global(local[..., :2], data["origin"], data["theta"])

    def other_agents(self, out: Mapping[str, Any], data: Mapping[str, Any]) -> OtherAgentsForecast:
        """``y_hat_others`` of the dense predictor, global (see the module doc for which are valid)."""
        others = out["y_hat_others"]  # [B, N-1, T, 2], offsets from each agent's own position
        b, n, t = others.shape[0], others.shape[1], others.shape[2]
        width = max(1, n)
        positions = torch.zeros((b, width, t, 2), dtype=torch.float64, device=others.device)
        valid = torch.zeros((b, width), dtype=torch.bool, device=others.device)
        classes = torch.full((b, width), -1, dtype=torch.long, device=others.device)
        if n:
            centers = self.agent_centers(data)[:, 1:].double()
            positions[:, :n] = self.to_global(others.double() + centers[:, :, None], data)
            attr = data["x_attr"][:, 1:].long()
            valid[:, :n] = data["x_key_valid_mask"][:, 1:] & (attr[..., 2] != STATIC_GROUP)
            classes[:, :n] = torch.where(valid[:, :n], self._class_of_type[attr[..., 0]], -1)
        return OtherAgentsForecast(positions, valid, classes)

    def forward(self, data: dict[str, Any]) -> dict[str, Any]:
        """Their forward on a batch of :meth:`make_batch`; their output dict."""
        return self.net(data)


def _class_lookup(utils: ModuleType) -> torch.Tensor:
    """``x_attr[..., 0]`` (``OBJECT_TYPE_MAP`` index) -> index into AGENT_CLASSES, -1 for other types."""
    lookup = torch.full((max(utils.OBJECT_TYPE_MAP.values()) + 1,), -1, dtype=torch.long)
    for type_name, index in utils.OBJECT_TYPE_MAP.items():
        name = AV2_OBJECT_TYPE_TO_CLASS.get(type_name)
        if name is not None:
            lookup[index] = AGENT_CLASSES.index(name)
    return lookup


class FocalFrameAdapter(BackboneAdapter):
    """Runs a :class:`FocalFrameForecaster` on a TraCS batch: global-frame focal and other-agent outputs.

    ``run`` returns ``trajectories`` ``[B, 6, 60, 2]`` (global, float64), ``logits`` ``[B, 6]``
    (the final stage, as their ``test_step`` picks it), ``other_agents`` (global, float64) and,
    for inspection, ``upstream`` (their output) and ``upstream_batch`` (their input).
    ``select`` reduces the ``net.norm`` tokens to the focal row and the mean valid agent token.
    """

    FORECASTER: ClassVar[type[FocalFrameForecaster]] = FocalFrameForecaster
    #: the output stages, last refinement first
    TRAJECTORY_KEYS: ClassVar[tuple[str, ...]] = ("y_hat",)
    LOGIT_KEYS: ClassVar[tuple[str, ...]] = ("pi",)

    def __init__(self) -> None:
        super().__init__(frame="global")
        self._agent_mask: torch.Tensor | None = None  # of the last run, for select

    def run(self, backbone: nn.Module, batch: Mapping[str, Any]) -> dict[str, Any]:
        expected = self.FORECASTER
        if not isinstance(backbone, expected):
            raise TypeError(f"{type(self).__name__} needs a {expected.__module__}.{expected.__name__}, got "
                            f"{type(backbone).__name__}")
        if "scenario_dir" not in batch:
            raise KeyError(f"{type(self).__name__}: the batch has no 'scenario_dir' (use tracs_plugins' "
                           "AV2DataModule)")
        data = backbone.make_batch([str(d) for d in batch["scenario_dir"]], batch.get("track_id"),
                                   batch.get("scenario_id"))
        out = backbone(data)
        self._agent_mask = data["x_key_valid_mask"]
        return {
            "trajectories": backbone.to_global(_final(out, self.TRAJECTORY_KEYS), data),
            "logits": _final(out, self.LOGIT_KEYS),
            "other_agents": backbone.other_agents(out, data),
            "upstream": out,
            "upstream_batch": data,
        }

    def select(self, name: str, value: torch.Tensor, batch: Mapping[str, Any]) -> torch.Tensor:
        """``net.norm``'s tokens ``[B, N + M, D]``: row 0 (focal), or the mean of the valid agent rows."""
        if value.ndim != 3:
            return value
        mask = self._agent_mask
        if mask is None or value.shape[0] != mask.shape[0] or value.shape[1] < mask.shape[1]:
            raise ValueError(f"hook {name!r}: expected scene tokens [B, N + M, D] of the last run (agent mask "
                             f"{None if mask is None else tuple(mask.shape)}) but got {tuple(value.shape)}; hook "
                             "`net.norm`")
        if name == "focal_embedding":
            return value[:, 0]
        weights = mask.to(value.dtype)[..., None]
        return (value[:, : mask.shape[1]] * weights).sum(1) / weights.sum(1).clamp_min(1.0)


def _final(out: Mapping[str, Any], keys: Sequence[str]) -> torch.Tensor:
    """The last refinement stage present, as their ``test_step`` picks it."""
    for key in keys:
        if out.get(key) is not None:
            return out[key]
    raise KeyError(f"the upstream output has none of {list(keys)}")
