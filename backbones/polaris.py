"""Polaris (Zhang et al., ICRA 2026) from the user's checkout of LogosRoboticsGroup/Polaris, hooked, never edited.

Either branch of the upstream runs: ``master`` (agent histories through bidirectional
Mamba blocks, ``mamba_ssm`` from its ``third_party/``) or ``wo_mamba`` (natten's
``NeighborhoodAttention1D``, 0.17 API); :func:`detect_branch` tells them apart by their
imports. What runs is the upstream's code; what is ours is the glue:

* **Model.** ``self.net`` is the ``ModelForecast`` that ``Trainer.__init__`` builds
  (``Trainer.get_model(type)(**model)``) with the hyper-parameters of the upstream's
  model yaml (``conf/model/model_forecast.yaml``, read with pyyaml), under the attribute
  name ``net``: a checkpoint of their Lightning ``Trainer`` (keys ``net.*``) loads
  unchanged. Their ``Trainer`` itself is not instantiated: its metrics pass
  ``compute_on_step``, which torchmetrics >= 1.0 rejects (they pin 0.10.2).
* **Call.** ``forward`` is ``Trainer.test_step``'s computation: ``Trainer.relative_embedding``
  (the pairwise polar embedding the encoder reads: ``relative_embed``,
  ``relative_key_valid_mask``), then ``net.forward``. ``relative_embedding`` is called
  unbound (``self`` = None): its body reads only ``data``, which is checked at
  construction, so an upstream change that makes it read the trainer's state fails loudly.
* **Input.** The upstream's preprocessing on one AV2 scenario folder at a time:
  ``Av2Extractor.get_data`` (``src/datamodule/av2_extractor.py``) then
  ``Av2Dataset.process`` (``av2_dataset.py``, the dataset settings of
  ``conf/datamodule/av2.yaml``, processed as the ``test`` split: no targets, the same
  model input as the other splits), kept in a :class:`~backbones.preprocess_cache.PreprocessCache`;
  batches are their ``collate_fn``.
* **Frames.** ``Av2Dataset.process_single_agent`` puts everything in the focal agent's
  frame at step 49: ``local = (g - o) @ R(θ)`` with ``R(θ) = [[c, -s], [s, c]]``,
  ``o`` the focal position (float32 in the extractor, then float64) and ``θ`` its
  heading. The decoders predict polar ``(r, φ)``; ``net.forward`` converts them with
  ``polar_to_cartesian``, so ``y_hat_new_new`` ``[B, 6, 60, 2]`` is Cartesian in that
  frame. Global = ``local @ R(θ)^T + o``: what ``SubmissionAv2.format_data`` writes
  (``traj @ [[c, s], [-s, c]] + o``).
* **Modes.** The final stage (``y_hat_new_new``, ``pi_new_new``: the second
  refinement), as their ``test_step`` picks it. ``pi_new_new`` are logits (a linear
  layer's scores; ``format_data`` applies softmax), so softmax gives the submission's
  probabilities.
* **Other agents.** ``net.dense_predictor``'s ``y_hat_others`` ``[B, N-1, 60, 2]``: one
  trajectory per non-focal agent, Cartesian offsets from the agent's own position at
  step 49 (their targets are ``future - pos_ctr``), axes of the focal frame: global =
  ``(y + ctr) @ R(θ)^T + o`` with ``ctr = polar_to_cartesian(x_centers)``. Valid are the
  agents the loss trains it on (``target_mask``: not of the STATIC/BACKGROUND/
  CONSTRUCTION/RIDERLESS_BICYCLE/UNKNOWN group); padding and those are invalid.
* **Latents** (:data:`HOOKS`): ``net.norm``, the LayerNorm after the relative-embedding
  transformer: the scene tokens ``[B, N + M, 128]`` (agents, then lanes) that the
  decoder cross-attends and whose row 0 (the focal agent: ``Av2Dataset`` puts it first)
  is the decoder's mode query, and whose rows ``1:N`` the dense predictor reads. Focal
  latent = row 0; scene latent = the mean of the valid agent rows (``x_key_valid_mask``).

Batch composition matters upstream: ``SftLayer._mha_block`` drops its key padding mask,
so a scenario's padded agent / lane slots (padding to the batch's largest scenario) enter
its attention. Outputs of a scenario therefore depend on the other scenarios of its batch,
as in the upstream's own evaluation.
"""

from __future__ import annotations

import ast
import contextlib
import importlib
import inspect
import io
import sys
import textwrap
import warnings
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

import torch
import yaml
from torch import nn

from backbones.preprocess_cache import PreprocessCache
from backbones.upstream import UpstreamError, UpstreamRepo, import_upstream, require_timm, resolve_root
from tracs_plugins.adapters import BackboneAdapter
from tracs_plugins.constants import AV2_DT, AV2_FUTURE_STEPS, AV2_HISTORY_STEPS
from tracs_plugins.contracts import OtherAgentsForecast
from tracs_plugins.frames import to_global
from tracs_plugins.vocabulary import AGENT_CLASSES, AV2_OBJECT_TYPE_TO_CLASS

__all__ = ["DEFAULT_MODEL_CONFIG", "HOOKS", "POLARIS_REPO", "PolarisAdapter", "PolarisForecaster", "detect_branch",
           "polaris_to_global"]

POLARIS_REPO = UpstreamRepo(
    name="Polaris",
    github="LogosRoboticsGroup/Polaris",
    env_var="TRACS_POLARIS_ROOT",
    marker="src/model/trainer_forecast.py",
    packages=("src",),
)

#: Hook paths: two captures of the scene tokens, reduced differently in ``PolarisAdapter.select``.
HOOKS: dict[str, str] = {"focal_embedding": "net.norm", "scene_embedding": "net.norm"}

#: The upstream's single-frame model (``conf/model/stream_model_forecast.yaml`` is Polaris+RealMotion).
DEFAULT_MODEL_CONFIG = "conf/model/model_forecast.yaml"
_DATASET_CONFIG = "conf/datamodule/av2.yaml"
_MODULES = ("src.model.trainer_forecast", "src.datamodule.av2_extractor", "src.datamodule.av2_dataset",
            "src.datamodule.av2_data_utils")
_STATIC_GROUP = 3  # OBJECT_TYPE_MAP_COMBINED: static, background, construction, riderless bicycle, unknown


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def detect_branch(root: Path) -> str:
    """``"mamba"`` (master: ``model_forecast.py`` imports mamba_ssm) or ``"wo_mamba"`` (natten)."""
    model = root / "src" / "model" / "model_forecast.py"
    agent_embedding = root / "src" / "model" / "layers" / "agent_embedding.py"
    if model.is_file() and any(n.split(".")[0] == "mamba_ssm" for n in _imports(model)):
        return "mamba"
    if agent_embedding.is_file() and "natten" in {n.split(".")[0] for n in _imports(agent_embedding)}:
        return "wo_mamba"
    raise UpstreamError(f"Polaris: {root} is neither branch: {model} imports no mamba_ssm and {agent_embedding} "
                        "imports no natten")


def _mamba_hint() -> str:
    return ("build the VideoMamba fork that Polaris vendors (CUDA): `pip install ./third_party/causal-conv1d "
            "--no-build-isolation && pip install ./third_party/mamba --no-build-isolation` in the checkout, "
            "or pass cpu_kernels: true (pure-PyTorch kernels, backbones/cpu_ops)")


def _natten_hint() -> str:
    return ("install natten 0.17.x (the upstream README's `pip3 install natten==0.17.3+torch210cu118` from "
            "natten's wheel index; later natten lacks attn_drop and rpb, so checkpoints would not load), or pass "
            "cpu_kernels: true (a natten-0.17-compatible NeighborhoodAttention1D in backbones/cpu_ops)")


def _check_kernels(branch: str, cpu_kernels: bool) -> str:
    """Make the branch's kernels importable (``"real"`` or ``"cpu"``) or raise saying what to install."""
    if cpu_kernels:
        try:
            install = importlib.import_module("backbones.cpu_ops.install")
        except ImportError as exc:
            raise UpstreamError(f"Polaris: cpu_kernels: true needs backbones.cpu_ops ({exc})") from exc
        kind = install.install_cpu_mamba() if branch == "mamba" else install.install_cpu_natten()
    else:
        kind = "real"
        top = "mamba_ssm" if branch == "mamba" else "natten"
        if getattr(sys.modules.get(top), "__tracs_cpu__", False):  # the stand-in, registered earlier
            raise UpstreamError(f"Polaris ({branch} branch) needs {top}, which is not installed here (the CPU "
                                f"stand-in in this process is used only with cpu_kernels: true): "
                                f"{_mamba_hint() if branch == 'mamba' else _natten_hint()}")
    try:
        if branch == "mamba":
            mamba = importlib.import_module("mamba_ssm.modules.mamba_simple").Mamba
            importlib.import_module("mamba_ssm.ops.triton.layernorm").RMSNorm  # noqa: B018
        else:
            attention = importlib.import_module("natten").NeighborhoodAttention1D
    except Exception as exc:  # installed but unusable here (no CUDA libraries, no triton) counts as missing
        hint = _mamba_hint() if branch == "mamba" else _natten_hint()
        raise UpstreamError(f"Polaris ({branch} branch) needs {'mamba_ssm' if branch == 'mamba' else 'natten'}, "
                            f"which is not importable here ({exc}): {hint}") from exc
    if branch == "mamba" and "bimamba" not in inspect.signature(mamba.__init__).parameters:
        raise UpstreamError(
            f"Polaris: the mamba_ssm here ({kind}: {inspect.getsourcefile(mamba)}) has no `bimamba` argument: it "
            "is not the VideoMamba fork in Polaris' third_party/mamba, whose Mamba is bidirectional by default "
            "(parameters A_b_log, conv1d_b, x_proj_b, dt_proj_b, D_b), so Polaris checkpoints would not load; "
            + _mamba_hint())
    if branch == "wo_mamba" and "attn_drop" not in inspect.signature(attention.__init__).parameters:
        version = getattr(sys.modules.get("natten"), "__version__", "?")
        shadow = (" (cpu_kernels: true replaces only a natten that does not import, so uninstall this one to use "
                  "the stand-in)" if cpu_kernels else "")
        raise UpstreamError(f"Polaris (wo_mamba): the installed natten {version}'s NeighborhoodAttention1D takes no "
                            f"attn_drop: not the 0.17 API the branch is written for{shadow}; {_natten_hint()}")
    return kind



def _reads_only_data(function: Any) -> bool:
    """Whether ``function(self, data)`` leaves ``self`` unused (so it can run unbound)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    fn = tree.body[0]
    if not isinstance(fn, ast.FunctionDef) or not fn.args.args:
        return False
    self_name = fn.args.args[0].arg
    return not any(isinstance(n, ast.Name) and n.id == self_name for stmt in fn.body for n in ast.walk(stmt))


def _read_yaml(root: Path, path: str) -> dict[str, Any]:
    file = Path(path) if Path(path).is_absolute() else root / path
    if not file.is_file():
        raise UpstreamError(f"Polaris: config {file} not found (give a path under the checkout, e.g. "
                            f"{DEFAULT_MODEL_CONFIG})")
    with open(file, encoding="utf-8") as handle:
        data = yaml.safe_load(handle)
    if not isinstance(data, dict) or not isinstance(data.get("target"), dict):
        raise UpstreamError(f"Polaris: {file} has no `target:` section (not one of the upstream's conf/ files)")
    return data["target"]


def polaris_to_global(local: torch.Tensor, origin: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """``[B, ..., 2]`` in the upstream's focal frame -> global, in float64: ``l @ R(θ)^T + o``."""
    theta = theta.double().reshape(-1)
    cos, sin = theta.cos(), theta.sin()
    rotation = torch.stack([torch.stack([cos, -sin], -1), torch.stack([sin, cos], -1)], -2)
    return to_global(local.double(), origin.double().reshape(-1, 2), rotation)


class PolarisForecaster(nn.Module):
    """Polaris' ``ModelForecast`` from a checkout, with its own preprocessing of AV2 scenario folders.

    Args:
        upstream_root: the LogosRoboticsGroup/Polaris checkout, either branch (default
            ``$TRACS_POLARIS_ROOT``).
        model_config: the upstream's model yaml (under the checkout, or absolute); default
            ``conf/model/model_forecast.yaml``. Only ``ModelForecast`` (single frame) runs here.
        model_overrides: entries replacing those of the yaml's ``target.model``.
        cpu_kernels: where mamba_ssm (master) / natten 0.17 (wo_mamba) is not importable, use
            the pure-PyTorch kernels of ``backbones.cpu_ops``; without it a missing kernel
            package raises :class:`~backbones.upstream.UpstreamError` saying what to install.
        preprocess_cache_dir: keep the preprocessed scenarios on disk too (one file each).
        num_history_steps, num_future_steps, dt: the data's time axis (linked from the data
            module); Polaris' extractor and decoder are fixed to AV2's 50 / 60 steps at 10 Hz.

    Attributes:
        branch: ``"mamba"`` or ``"wo_mamba"``.
        kernels: ``"real"`` or ``"cpu"``, which kernels the branch runs on.
        net: the upstream model (``Trainer.net``).
        extractor, upstream_dataset: the upstream's ``Av2Extractor`` and ``Av2Dataset`` (its ``process``).
        preprocess_cache: the :class:`PreprocessCache` of upstream inputs (``misses`` = scenarios built).
    """

    frame = "global"

    def __init__(self, upstream_root: str | None = None, model_config: str | None = None,
                 model_overrides: dict[str, Any] | None = None, cpu_kernels: bool = False,
                 preprocess_cache_dir: str | None = None, num_history_steps: int = AV2_HISTORY_STEPS,
                 num_future_steps: int = AV2_FUTURE_STEPS, dt: float = AV2_DT) -> None:
        super().__init__()
        if (int(num_history_steps), int(num_future_steps)) != (AV2_HISTORY_STEPS, AV2_FUTURE_STEPS) or \
                abs(float(dt) - AV2_DT) > 1e-9:
            raise ValueError(
                f"Polaris runs on AV2's time axis only ({AV2_HISTORY_STEPS} history / {AV2_FUTURE_STEPS} future steps "
                f"at {AV2_DT} s) but got num_history_steps={num_history_steps}, num_future_steps={num_future_steps}, "
                f"dt={dt}: its extractor reads 110 steps with 'now' at index 49 and its decoder's refinement "
                f"layers take 6 x {AV2_FUTURE_STEPS} values")
        self.root = resolve_root(POLARIS_REPO, upstream_root)
        self.branch = detect_branch(self.root)
        self.kernels = _check_kernels(self.branch, cpu_kernels)
        require_timm(POLARIS_REPO)
        mods = import_upstream(POLARIS_REPO, self.root, _MODULES)
        trainer_cls = mods["src.model.trainer_forecast"].Trainer
        for name in ("get_model", "relative_embedding"):
            if not _reads_only_data(getattr(trainer_cls, name)):
                raise UpstreamError(f"Polaris: Trainer.{name} in {self.root} now uses the trainer's state; it "
                                    "cannot be called unbound (backbones/polaris.py needs updating)")
        self._relative_embedding = trainer_cls.relative_embedding

        self.model_config = model_config or DEFAULT_MODEL_CONFIG
        model = dict(_read_yaml(self.root, self.model_config).get("model") or {})
        model.update(model_overrides or {})
        model_type = model.pop("type", None)
        if model_type != "ModelForecast":
            raise ValueError(f"Expected the Polaris model type 'ModelForecast' ({DEFAULT_MODEL_CONFIG}) but got "
                             f"{model_type!r} from {self.model_config}: StreamModelForecast (Polaris+RealMotion) "
                             "runs on sequences of frames, which this adapter does not build")
        if int(model.get("future_steps", AV2_FUTURE_STEPS)) != AV2_FUTURE_STEPS:
            raise ValueError(f"Polaris' decoder predicts {AV2_FUTURE_STEPS} steps; got future_steps="
                             f"{model['future_steps']} from {self.model_config}")
        model_cls = trainer_cls.get_model(None, model_type)
        accepted = set(inspect.signature(model_cls).parameters) - {"self", "args", "kwargs"}
        unknown = sorted(set(model) - accepted)
        if unknown:
            raise ValueError(f"Expected {model_type} model arguments among {sorted(accepted)} but got {unknown} "
                             f"(from {self.model_config} and model_overrides)")
        self.model_hparams = dict(model, type=model_type)
        self.net = model_cls(**model)

        dataset_cfg = dict(_read_yaml(self.root, _DATASET_CONFIG).get("dataset") or {})
        dataset_cfg["num_historical_steps"] = AV2_HISTORY_STEPS
        dataset_mod = mods["src.datamodule.av2_dataset"]
        self._polar_to_cartesian = dataset_mod.polar_to_cartesian
        self._collate = dataset_mod.collate_fn
        with contextlib.redirect_stdout(io.StringIO()):  # it prints its (unused) file count
            # only its per-agent transform `process` is used; its file list (<checkout>/test/*.pt) is not
            self.upstream_dataset = dataset_mod.Av2Dataset(data_root=self.root, split="test", **dataset_cfg)
        self.extractor = mods["src.datamodule.av2_extractor"].Av2Extractor(mode="test")
        self._class_of_type = self._class_lookup(mods["src.datamodule.av2_data_utils"])
        self.num_history_steps, self.num_future_steps, self.dt = AV2_HISTORY_STEPS, AV2_FUTURE_STEPS, AV2_DT
        self.preprocess_cache = PreprocessCache(
            {"upstream": "Polaris", "root": str(self.root), "branch": self.branch, "dataset": dataset_cfg,
             "extractor_radius": self.extractor.radius}, cache_dir=preprocess_cache_dir)

    @staticmethod
    def _class_lookup(utils: ModuleType) -> torch.Tensor:
        """``x_attr[..., 0]`` (``OBJECT_TYPE_MAP`` index) -> index into AGENT_CLASSES, -1 for other types."""
        lookup = torch.full((max(utils.OBJECT_TYPE_MAP.values()) + 1,), -1, dtype=torch.long)
        for type_name, index in utils.OBJECT_TYPE_MAP.items():
            name = AV2_OBJECT_TYPE_TO_CLASS.get(type_name)
            if name is not None:
                lookup[index] = AGENT_CLASSES.index(name)
        return lookup

    # ---- the model -----------------------------------------------------------------------
    def forward(self, data: dict[str, Any]) -> dict[str, Any]:
        """``Trainer.test_step``'s computation: ``relative_embedding(data)``, then ``net(data)``.

        As upstream, ``data`` (a batch of :meth:`make_batch`) gains ``relative_embed`` and
        ``relative_key_valid_mask``.
        """
        return self.net(self._relative_embedding(None, data))

    # ---- the input ------------------------------------------------------------------------
    def preprocess(self, scenario_dir: str | Path) -> dict[str, Any]:
        """The upstream's processed focal-agent dict of one scenario folder (cached)."""
        return self.preprocess_cache.get(Path(scenario_dir), self._process)

    def _process(self, folder: Path) -> dict[str, Any]:
        parquet = folder / f"scenario_{folder.name}.parquet"
        if not parquet.is_file() or not any(folder.glob(f"log_map_archive_{folder.name}.json")):
            raise FileNotFoundError(f"Polaris: {folder} is not an AV2 scenario folder ({parquet.name} and "
                                    f"log_map_archive_{folder.name}.json expected)")
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*NumPy array is not writable.*")
            try:
                raw = self.extractor.get_data(parquet)
            except UnboundLocalError as exc:  # `focal_idx` is only set by a track of category 3
                raise ValueError(f"Polaris: {parquet} has no focal track (object_category 3) ({exc})") from None
            return self.upstream_dataset.process(raw)[-1]

    def make_batch(self, scenario_dirs: list[str]) -> dict[str, Any]:
        """The upstream batch of the scenarios (their ``collate_fn``), on the model's device."""
        items = [[self.preprocess(d)] for d in scenario_dirs]
        data = self._collate(items)[-1]
        device = next(self.net.parameters()).device
        return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in data.items()}

    def other_agents(self, out: Mapping[str, Any], data: Mapping[str, Any]) -> OtherAgentsForecast:
        """``y_hat_others`` of the dense predictor, global (see the module doc)."""
        others = out["y_hat_others"]  # [B, N-1, T, 2]
        b, n, t = others.shape[0], others.shape[1], others.shape[2]
        width = max(1, n)
        positions = torch.zeros((b, width, t, 2), dtype=torch.float64, device=others.device)
        valid = torch.zeros((b, width), dtype=torch.bool, device=others.device)
        classes = torch.full((b, width), -1, dtype=torch.long, device=others.device)
        if n:
            centers = self._polar_to_cartesian(data["x_centers"][:, 1:]).double()  # [B, N-1, 2]
            positions[:, :n] = polaris_to_global(others.double() + centers[:, :, None], data["origin"], data["theta"])
            attr = data["x_attr"][:, 1:].long()
            valid[:, :n] = data["x_key_valid_mask"][:, 1:] & (attr[..., 2] != _STATIC_GROUP)
            classes[:, :n] = torch.where(valid[:, :n], self._class_of_type.to(others.device)[attr[..., 0]], -1)
        return OtherAgentsForecast(positions.float(), valid, classes)  # float32, as the Forecast's trajectories


def _final(out: Mapping[str, Any], *keys: str) -> torch.Tensor:
    """The last refinement stage present, as ``Trainer.test_step`` picks it."""
    for key in keys:
        if out.get(key) is not None:
            return out[key]
    raise KeyError(f"Polaris output has none of {keys}")


class PolarisAdapter(BackboneAdapter):
    """Builds Polaris' input from ``batch["scenario_dir"]`` and reads its final stage (see the module doc)."""

    def __init__(self) -> None:
        super().__init__(frame="global")
        self._agent_mask: torch.Tensor | None = None

    def run(self, backbone: nn.Module, batch: Mapping[str, Any]) -> dict[str, Any]:
        if not isinstance(backbone, PolarisForecaster):
            raise TypeError(f"PolarisAdapter needs a backbones.polaris.PolarisForecaster, got {type(backbone).__name__}")
        if "scenario_dir" not in batch:
            raise KeyError("PolarisAdapter: the batch has no 'scenario_dir' (use tracs_plugins' AV2DataModule)")
        dirs = [str(d) for d in batch["scenario_dir"]]
        data = backbone.make_batch(dirs)
        for key in ("scenario_id", "track_id"):
            for row, (theirs, ours) in enumerate(zip(data[key], batch.get(key, data[key]), strict=True)):
                if str(theirs) != str(ours):
                    raise ValueError(f"Polaris' focal agent of {dirs[row]} has {key} {str(theirs)!r} but the batch "
                                     f"row {row} has {str(ours)!r}")
        out = backbone(data)
        local = _final(out, "y_hat_new_new", "y_hat_new", "y_hat")
        logits = _final(out, "pi_new_new", "pi_new", "pi")
        self._agent_mask = data["x_key_valid_mask"]
        return {
            "trajectories": polaris_to_global(local[..., :2], data["origin"], data["theta"]),
            "logits": logits,
            "other_agents": backbone.other_agents(out, data),
            "polaris": out,
            "polaris_input": data,
        }

    def select(self, name: str, value: torch.Tensor, batch: Mapping[str, Any]) -> torch.Tensor:
        """``net.norm``'s tokens ``[B, N + M, D]``: row 0 (focal), or the mean of the valid agent rows."""
        if name == "focal_embedding":
            return value[:, 0]
        if name == "scene_embedding":
            if self._agent_mask is None:
                raise RuntimeError("PolarisAdapter.select before run: no agent mask")
            mask = self._agent_mask.to(value.dtype)
            agents = value[:, : mask.shape[1]]
            return (agents * mask[..., None]).sum(1) / mask.sum(1, keepdim=True).clamp_min(1.0)
        return value
