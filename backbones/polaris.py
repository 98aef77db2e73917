"""Polaris (Zhang et al., ICRA 2026) from the user's checkout of LogosRoboticsGroup/Polaris, hooked, never edited.

Either branch of the upstream runs: ``master`` (agent histories through bidirectional
Mamba blocks, ``mamba_ssm`` from its ``third_party/``) or ``wo_mamba`` (natten's
``NeighborhoodAttention1D``, 0.17 API); :func:`detect_branch` tells them apart by their
imports. What runs is the upstream's code; what Polaris shares with DeMo (input path,
frame, other agents, latents, hyper-parameters from a checkpoint) is
:mod:`backbones.focal_frame`; this module says where Polaris differs:

* **Model.** ``self.net`` is the ``ModelForecast`` that ``Trainer.__init__`` builds
  (``Trainer.get_model(type)(**model)``) with the hyper-parameters of the upstream's
  model yaml (``conf/model/model_forecast.yaml``, read with pyyaml), under the attribute
  name ``net``: a checkpoint of their Lightning ``Trainer`` (keys ``net.*``) loads
  unchanged, and its ``hyper_parameters.model`` builds the model. Their ``Trainer`` itself is not instantiated: its metrics pass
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
  ``(y + ctr) @ R(θ)^T + o`` with ``ctr = polar_to_cartesian(x_centers)`` (Polaris keeps
  the centres in polar form; DeMo in Cartesian). Valid are the agents the loss trains it on,
  as for DeMo (:mod:`backbones.focal_frame`).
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
import inspect
import textwrap
import warnings
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

import torch

from backbones.focal_frame import (
    DEFAULT_MODEL_CONFIG,
    FocalFrameAdapter,
    FocalFrameForecaster,
    read_upstream_config,
)
from backbones.kernels import require_kernels
from backbones.upstream import UpstreamError, UpstreamRepo
from tracs_plugins.constants import AV2_HISTORY_STEPS

__all__ = ["DEFAULT_MODEL_CONFIG", "HOOKS", "POLARIS_REPO", "PolarisAdapter", "PolarisForecaster", "detect_branch"]

POLARIS_REPO = UpstreamRepo(
    name="Polaris",
    github="LogosRoboticsGroup/Polaris",
    env_var="TRACS_POLARIS_ROOT",
    marker="src/model/trainer_forecast.py",
    packages=("src",),
)

#: Hook paths: two captures of the scene tokens, reduced differently in ``PolarisAdapter.select``.
HOOKS: dict[str, str] = {"focal_embedding": "net.norm", "scene_embedding": "net.norm"}

_DATASET_CONFIG = "conf/datamodule/av2.yaml"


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


def _reads_only_data(function: Any) -> bool:
    """Whether ``function(self, data)`` leaves ``self`` unused (so it can run unbound)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    fn = tree.body[0]
    if not isinstance(fn, ast.FunctionDef) or not fn.args.args:
        return False
    self_name = fn.args.args[0].arg
    return not any(isinstance(n, ast.Name) and n.id == self_name for stmt in fn.body for n in ast.walk(stmt))


class PolarisForecaster(FocalFrameForecaster):
    """Polaris' ``ModelForecast`` from a checkout (either branch), with its own preprocessing.

    Arguments and attributes: :class:`~backbones.focal_frame.FocalFrameForecaster`
    (``upstream_root`` default ``$TRACS_POLARIS_ROOT``); besides, ``branch``: ``"mamba"`` or
    ``"wo_mamba"``.
    """

    REPO = POLARIS_REPO
    MODULES = ("src.model.trainer_forecast", "src.datamodule.av2_extractor", "src.datamodule.av2_dataset",
               "src.datamodule.av2_data_utils")

    def _check_kernels(self, cpu_kernels: bool) -> str:
        self.branch = detect_branch(self.root)
        who = f"Polaris ({self.branch} branch)"
        return require_kernels(who, "mamba" if self.branch == "mamba" else "natten", cpu_kernels)

    def _model_class(self, mods: Mapping[str, ModuleType]) -> type:
        trainer_cls = mods["src.model.trainer_forecast"].Trainer
        for name in ("get_model", "relative_embedding"):
            if not _reads_only_data(getattr(trainer_cls, name)):
                raise UpstreamError(f"Polaris: Trainer.{name} in {self.root} now uses the trainer's state; it "
                                    "cannot be called unbound (backbones/polaris.py needs updating)")
        self._relative_embedding = trainer_cls.relative_embedding
        self._polar_to_cartesian = mods["src.datamodule.av2_dataset"].polar_to_cartesian
        return trainer_cls.get_model(None, "ModelForecast")

    def _dataset_arguments(self, root: Path) -> dict[str, Any]:
        # only its per-agent transform `process` is used; its file list (<checkout>/test/*.pt) is not
        self._dataset_cfg = {**read_upstream_config(self.REPO, root, _DATASET_CONFIG, "dataset"),
                             "num_historical_steps": AV2_HISTORY_STEPS}
        return {"data_root": root, **self._dataset_cfg}

    def _dataset_settings(self) -> dict[str, Any]:
        return {"branch": self.branch, **self._dataset_cfg}

    def agent_centers(self, data: Mapping[str, Any]) -> torch.Tensor:
        return self._polar_to_cartesian(data["x_centers"])

    def _process(self, folder: Path) -> dict[str, Any]:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*NumPy array is not writable.*")
            return super()._process(folder)

    def forward(self, data: dict[str, Any]) -> dict[str, Any]:
        """``Trainer.test_step``'s computation: ``relative_embedding(data)``, then ``net(data)``.

        As upstream, ``data`` (a batch of :meth:`make_batch`) gains ``relative_embed`` and
        ``relative_key_valid_mask``.
        """
        return self.net(self._relative_embedding(None, data))


class PolarisAdapter(FocalFrameAdapter):
    """Builds Polaris' input from ``batch["scenario_dir"]`` and reads its final stage (see the module doc)."""

    FORECASTER = PolarisForecaster
    TRAJECTORY_KEYS = ("y_hat_new_new", "y_hat_new", "y_hat")
    LOGIT_KEYS = ("pi_new_new", "pi_new", "pi")
