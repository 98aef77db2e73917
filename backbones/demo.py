"""DeMo (fudan-zvg/DeMo, NeurIPS 2024) from the user's own checkout, as a TraCS backbone.

:class:`DeMoForecaster` builds the upstream ``ModelForecast`` with the upstream's own
hyper-parameters (their hydra model yaml, read with pyyaml) as ``self.net``, so a
checkpoint of their Lightning ``Trainer`` (keys ``net.*``) loads through the wrapper's
``checkpoint_path`` unchanged. Its input is the upstream's own preprocessing of the AV2
scenario folder: ``Av2Extractor.get_data`` (parquet + map JSON -> their scenario dict),
``Av2Dataset.process`` (focal-centred agent dict) and ``collate_fn``, cached per
scenario with :class:`~backbones.preprocess_cache.PreprocessCache`.
:class:`DeMoAdapter` runs it on ``batch["scenario_dir"]`` and returns global-frame outputs.

Outputs (``ModelForecast.forward``): ``new_y_hat`` ``[B, 6, 60, 2]`` and ``new_pi``
``[B, 6]`` are the final, refined outputs (what their ``test_step`` submits);
``new_pi`` are logits (their loss is a cross-entropy on them and their submission code
applies the softmax), passed on as they are. ``y_hat_others`` ``[B, N-1, 60, 2]`` is
the dense predictor's single trajectory of every other agent token.

Frame maths. DeMo's frame is the focal agent's at the last observed step (index 49):
origin ``o`` = its position there (float32 in their extractor, then float64), angle
``theta`` = its AV2 ``heading`` there, ``R = [[cos, -sin], [sin, cos]]``; a global point
``g`` is ``l = (g - o) @ R``, so ``g = l @ R.T + o`` (their ``SubmissionAv2.format_data``
multiplies by ``[[cos, sin], [-sin, cos]]``, which is ``R.T``). ``new_y_hat`` is in
that frame relative to the focal's position (0), so it maps with ``g = y @ R.T + o``.
``y_hat_others`` is relative to each agent's own position at step 49 (``x_centers``,
their target is ``future - x_centers``) but in the focal's axes: ``g = (y + c) @ R.T + o``.
The conversion runs in float64 from DeMo's own ``origin``/``theta`` (not the batch's
float64 ``origin``, which differs from DeMo's float32-rounded one by up to ~1e-4 m on
AV2's city coordinates), so it equals their submission's conversion. Both frames agree
otherwise: the batch's ``rotation`` is ``R`` of the same AV2 heading.

Hooks (:data:`HOOKS`): the focal and scene latents are both read from ``net.norm``,
the LayerNorm after the scene-context Transformer, output ``[B, N + M, 128]`` (N agent
tokens, agent 0 = the focal, then M lane tokens). It is what every decoder head reads:
the mode queries start from its row 0, the time decoder cross-attends to all of it,
and the dense predictor reads rows 1..N-1. Focal latent = row 0; scene latent = masked
mean over the valid agent tokens (lane tokens excluded), in :meth:`DeMoAdapter.select`.

Fixed by the upstream code: 50 observed + 60 future steps at 0.1 s (``Av2Extractor``
keeps 110 steps and "now" = index 49, ``Av2Dataset`` asserts 50, ``ModelForecast`` and
``TimeDecoder`` build 60 time queries at ``0.1 * t + 0.1`` s). Mamba: the upstream
imports ``mamba_ssm`` (VideoMamba's fork, CUDA/Triton); ``cpu_kernels=True`` installs
the pure-PyTorch stand-in of :mod:`backbones.cpu_ops` when the real one is absent.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import inspect
import io
import logging
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
import yaml
from torch import nn

from backbones.preprocess_cache import PreprocessCache
from backbones.upstream import UpstreamError, UpstreamRepo, import_upstream, require_timm, resolve_root
from tracs_plugins.adapters import BackboneAdapter
from tracs_plugins.av2io import find_scenario_files
from tracs_plugins.contracts import OtherAgentsForecast
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["DEMO_REPO", "HOOKS", "DeMoAdapter", "DeMoForecaster", "local_to_global"]

logger = logging.getLogger(__name__)

DEMO_REPO = UpstreamRepo(name="DeMo", github="fudan-zvg/DeMo", env_var="TRACS_DEMO_ROOT",
                         marker="src/model/trainer_forecast.py", packages=("src",))

#: Hook paths (Forecast contract name -> module path in DeMoForecaster); see the module docstring.
HOOKS: dict[str, str] = {"focal_embedding": "net.norm", "scene_embedding": "net.norm"}

#: The time axis DeMo's code is written for (see the module docstring for where).
DEMO_HISTORY_STEPS, DEMO_FUTURE_STEPS, DEMO_DT = 50, 60, 0.1

_MODULES = ("src.model.model_forecast", "src.datamodule.av2_extractor", "src.datamodule.av2_dataset",
            "src.datamodule.av2_data_utils")
#: Upstream files whose code decides the preprocessed items (part of the cache key).
_PREPROCESS_SOURCES = ("src/datamodule/av2_extractor.py", "src/datamodule/av2_dataset.py")


def local_to_global(points: torch.Tensor, origin: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """DeMo focal frame -> global, float64: ``g = l @ R(theta).T + o`` for ``points`` ``[B, ..., 2]``."""
    b = points.shape[0]
    c, s = torch.cos(theta.double()).reshape(b), torch.sin(theta.double()).reshape(b)
    rotation_t = torch.stack([c, s, -s, c], dim=-1).reshape(b, 2, 2)  # R.T, as in their submission code
    flat = points.double().reshape(b, -1, 2)
    return (flat @ rotation_t + origin.double().reshape(b, 1, 2)).reshape(points.shape)



def _mamba_kernels(cpu_kernels: bool) -> str:
    """``"real"`` (mamba_ssm imports) or ``"cpu"`` (the stand-in of backbones.cpu_ops, only when asked for)."""
    from backbones.cpu_ops.install import MARK, install_cpu_mamba

    if cpu_kernels:
        return install_cpu_mamba()
    hint = ("install it for a GPU run (docs/backbones.md, 'DeMo'), or pass cpu_kernels: true "
            "(--model.backbone.init_args.cpu_kernels true) to run on the pure-PyTorch kernels of backbones.cpu_ops")
    if getattr(sys.modules.get("mamba_ssm"), MARK, False):
        raise UpstreamError("DeMo: mamba_ssm is the CPU stand-in in this process (an earlier cpu_kernels: true "
                            "installed it) but this model did not ask for it; pass cpu_kernels: true, or run in a "
                            "fresh process with mamba_ssm installed")
    try:  # both: DeMo falls back to RMSNorm = None, silently, without the Triton layernorm
        for name in ("mamba_ssm.modules.mamba_simple", "mamba_ssm.ops.triton.layernorm"):
            importlib.import_module(name)
    except Exception as exc:  # not installed, or installed without its CUDA libraries
        raise UpstreamError(f"DeMo needs mamba_ssm (VideoMamba's fork, with `bimamba`; CUDA), which does not "
                            f"import here ({type(exc).__name__}: {exc}): {hint}") from exc
    return "real"


def _read_model_config(path: Path, overrides: Mapping[str, Any] | None, signature: inspect.Signature) -> dict:
    if not path.is_file():
        raise UpstreamError(f"DeMo model config {path} not found (expected their hydra yaml, e.g. "
                            "conf/model/model_forecast.yaml)")
    spec = (yaml.safe_load(path.read_text(encoding="utf-8")) or {}).get("target", {}).get("model")
    if not isinstance(spec, Mapping):
        raise UpstreamError(f"{path}: no `target.model` mapping (expected DeMo's conf/model/*.yaml layout)")
    spec = dict(spec)
    model_type = spec.pop("type", "ModelForecast")
    if model_type != "ModelForecast":
        raise UpstreamError(f"{path}: model type {model_type!r} is not supported; only 'ModelForecast' (DeMo) is "
                            "(StreamModelForecast, DeMo+RealMotion, needs several frames per scenario)")
    spec.update(overrides or {})
    allowed = sorted(set(signature.parameters) - {"self"})
    unknown = sorted(set(spec) - set(allowed))
    if unknown:
        raise ValueError(f"Expected DeMo model arguments among {allowed} but got {unknown} (from {path} and "
                         "model_overrides)")
    return spec


class DeMoForecaster(nn.Module):
    """The upstream DeMo ``ModelForecast`` (``self.net``) with its own AV2 preprocessing.

    Args:
        upstream_root: a fudan-zvg/DeMo checkout (default: ``$TRACS_DEMO_ROOT``).
        model_config: their hydra model yaml (default ``<root>/conf/model/model_forecast.yaml``);
            ``target.model`` gives the model's arguments.
        model_overrides: arguments to change after reading ``model_config``.
        cpu_kernels: where mamba_ssm is not installed, run the pure-PyTorch Mamba of
            :mod:`backbones.cpu_ops` (slow, for CPU machines and tests); without it a
            missing mamba_ssm raises :class:`UpstreamError`.
        preprocess_cache_dir: folder for preprocessed scenarios on disk (memory only if None).
        num_history_steps, num_future_steps, dt: the data's time axis (linked from ``data.*``);
            DeMo's code only supports 50, 60 and 0.1.

    Attributes:
        mamba_kernels: ``"real"`` or ``"cpu"``.
        cache: the :class:`PreprocessCache` (``cache.misses`` counts preprocessed scenarios).
        extractor: the upstream ``Av2Extractor`` (parquet + map -> their scenario dict).
    """

    def __init__(
        self,
        upstream_root: str | None = None,
        model_config: str | None = None,
        model_overrides: dict[str, Any] | None = None,
        cpu_kernels: bool = False,
        preprocess_cache_dir: str | None = None,
        num_history_steps: int = DEMO_HISTORY_STEPS,
        num_future_steps: int = DEMO_FUTURE_STEPS,
        dt: float = DEMO_DT,
    ) -> None:
        super().__init__()
        given = {"num_history_steps": num_history_steps, "num_future_steps": num_future_steps, "dt": dt}
        fixed = {"num_history_steps": DEMO_HISTORY_STEPS, "num_future_steps": DEMO_FUTURE_STEPS, "dt": DEMO_DT}
        wrong = {k: v for k, v in given.items() if not math.isclose(float(v), fixed[k], rel_tol=1e-9)}
        if wrong:
            raise ValueError(
                f"Expected the data's time axis to be DeMo's {fixed} (fixed in its extractor, dataset and time "
                f"decoder) but got {wrong}; set data.num_history_steps / num_future_steps / dt accordingly"
            )
        self.num_history_steps, self.num_future_steps, self.dt = DEMO_HISTORY_STEPS, DEMO_FUTURE_STEPS, DEMO_DT
        self.root = resolve_root(DEMO_REPO, upstream_root)
        require_timm(DEMO_REPO)
        self.mamba_kernels = _mamba_kernels(cpu_kernels)
        modules = import_upstream(DEMO_REPO, self.root, _MODULES)
        model_cls = modules["src.model.model_forecast"].ModelForecast
        config_path = Path(model_config).expanduser() if model_config else self.root / "conf/model/model_forecast.yaml"
        self.model_args = _read_model_config(config_path, model_overrides, inspect.signature(model_cls.__init__))
        if int(self.model_args.get("future_steps", DEMO_FUTURE_STEPS)) != DEMO_FUTURE_STEPS:
            raise ValueError(f"Expected DeMo's `future_steps` to be {DEMO_FUTURE_STEPS} (its time decoder is fixed "
                             f"to it) but got {self.model_args['future_steps']} from {config_path}")
        try:
            self.net = model_cls(**self.model_args)
        except TypeError as exc:
            if "bimamba" not in str(exc):
                raise
            raise UpstreamError(f"DeMo builds Mamba(..., bimamba=...), which the installed mamba_ssm does not take "
                                f"({exc}): install VideoMamba's fork (docs/backbones.md, 'DeMo')") from exc
        logger.info("DeMo from %s (%s Mamba kernels), model %s", self.root, self.mamba_kernels, self.model_args)
        self.extractor = modules["src.datamodule.av2_extractor"].Av2Extractor(mode="test")
        dataset_cls = modules["src.datamodule.av2_dataset"].Av2Dataset
        with contextlib.redirect_stdout(io.StringIO()):  # it prints its (here unused) file count
            # split "test": the model's inputs are the same for every split; "test" skips the
            # training targets, which need the future a test scenario does not have
            self._dataset = dataset_cls(data_root=self.root / ".tracs-unused", split="test",
                                        num_historical_steps=DEMO_HISTORY_STEPS)
        self._collate = modules["src.datamodule.av2_dataset"].collate_fn
        type_map = modules["src.datamodule.av2_data_utils"].OBJECT_TYPE_MAP
        table = torch.full((max(type_map.values()) + 1,), -1, dtype=torch.long)
        for name, index in type_map.items():
            if name in AGENT_CLASSES:
                table[index] = AGENT_CLASSES.index(name)
        self.register_buffer("_agent_class_table", table, persistent=False)
        sources = hashlib.sha1(b"".join((self.root / p).read_bytes() for p in _PREPROCESS_SOURCES)).hexdigest()
        settings = {"upstream": DEMO_REPO.name, "root": str(self.root), "sources": sources[:16],
                    "num_history_steps": DEMO_HISTORY_STEPS, "split_mode": "test", "format": 1}
        self.cache = PreprocessCache(settings, preprocess_cache_dir)

    # ---- input ---------------------------------------------------------------------------
    def _build_item(self, folder: Path) -> dict[str, Any]:
        parquet, _ = find_scenario_files(folder)
        expected_map = folder / f"log_map_archive_{parquet.stem.split('_')[-1]}.json"
        if not expected_map.is_file():
            raise UpstreamError(f"{folder}: DeMo's extractor reads the map from {expected_map.name}, which is missing")
        raw = self.extractor.get_data(parquet)
        return self._dataset.process(raw)[-1]

    def preprocess(self, scenario_dir: str | os.PathLike[str]) -> dict[str, Any]:
        """The upstream's focal-centred item of one AV2 scenario folder (cached)."""
        return self.cache.get(Path(scenario_dir), self._build_item)

    def upstream_batch(self, scenario_dirs: Sequence[str], track_ids: Sequence[str] | None = None,
                       scenario_ids: Sequence[str] | None = None) -> dict[str, Any]:
        """Their collated batch of these scenario folders, on this module's device.

        ``track_ids`` / ``scenario_ids`` (the TraCS batch's) are checked against the
        upstream's focal agent (its agent 0); a mismatch raises ``ValueError``.
        """
        items = [self.preprocess(d) for d in scenario_dirs]
        for i, item in enumerate(items):
            for key, ours in (("scenario_id", scenario_ids), ("track_id", track_ids)):
                if ours is not None and str(item[key]) != str(ours[i]):
                    raise ValueError(
                        f"{scenario_dirs[i]}: DeMo's focal agent (agent 0) has {key} {item[key]!r} but the batch "
                        f"row {i} has {ours[i]!r}; the data module and the upstream disagree about the focal track"
                    )
        data = self._collate([[item] for item in items])[-1]
        device = self._agent_class_table.device
        return {k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in data.items()}

    def agent_classes(self, x_attr: torch.Tensor) -> torch.Tensor:
        """Their object-type column (``x_attr[..., 0]``) -> index into ``AGENT_CLASSES`` (-1: other types)."""
        return self._agent_class_table[x_attr[..., 0].long()]

    def forward(self, data: Mapping[str, Any]) -> dict[str, Any]:
        """The upstream forward on their batch (see :meth:`upstream_batch`); their output dict."""
        return self.net(data)


class DeMoAdapter(BackboneAdapter):
    """Run :class:`DeMoForecaster` on a TraCS batch; global-frame focal and other-agent outputs.

    ``run`` returns ``trajectories`` ``[B, 6, 60, 2]`` (global, float64), ``logits``
    ``[B, 6]`` (``new_pi``), ``other_agents`` (global, float32) and, for inspection,
    ``upstream`` (their output) and ``upstream_batch``. ``select`` reduces the
    ``net.norm`` tokens to the focal row and the scene's mean agent token.
    """

    def __init__(self) -> None:
        super().__init__(frame="global")
        self._agent_mask: torch.Tensor | None = None  # of the last run, for select

    def run(self, backbone: nn.Module, batch: Mapping[str, Any]) -> dict[str, Any]:
        if not isinstance(backbone, DeMoForecaster):
            raise TypeError(f"Expected a backbones.demo.DeMoForecaster but got {type(backbone).__name__}")
        if "scenario_dir" not in batch:
            raise KeyError("DeMoAdapter needs batch['scenario_dir'] (AV2ScenarioDataset items carry it)")
        data = backbone.upstream_batch(batch["scenario_dir"], batch.get("track_id"), batch.get("scenario_id"))
        out = backbone(data)
        refined = out.get("new_y_hat") is not None
        traj = out["new_y_hat"] if refined else out["y_hat"]  # as their test_step picks
        logits = out["new_pi"] if refined else out["pi"]
        self._agent_mask = data["x_key_valid_mask"]
        valid = data["x_key_valid_mask"][:, 1:]
        others = local_to_global(out["y_hat_others"] + data["x_centers"][:, 1:, None, :], data["origin"],
                                 data["theta"])
        agent_class = torch.where(valid, backbone.agent_classes(data["x_attr"][:, 1:]), -1)
        return {
            "trajectories": local_to_global(traj[..., :2], data["origin"], data["theta"]),
            "logits": logits,
            "other_agents": OtherAgentsForecast(others.float(), valid, agent_class),
            "upstream": out,
            "upstream_batch": data,
        }

    def select(self, name: str, value: torch.Tensor, batch: Mapping[str, Any]) -> torch.Tensor:
        if value.ndim != 3:
            return value
        mask = self._agent_mask
        if mask is None or value.shape[0] != mask.shape[0] or value.shape[1] < mask.shape[1]:
            raise ValueError(
                f"hook {name!r}: expected DeMo scene tokens [B, N + M, D] of the last run (agent mask "
                f"{None if mask is None else tuple(mask.shape)}) but got {tuple(value.shape)}; hook `net.norm`"
            )
        if name == "focal_embedding":
            return value[:, 0]
        weights = mask.to(value.dtype)[..., None]
        return (value[:, : mask.shape[1]] * weights).sum(1) / weights.sum(1).clamp_min(1.0)
