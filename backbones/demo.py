"""DeMo (fudan-zvg/DeMo, NeurIPS 2024) from the user's own checkout, as a TraCS backbone.

What DeMo shares with Polaris (the ``src/`` layout, ``Av2Extractor`` + ``Av2Dataset.process``
as the test split + ``collate_fn``, the hydra model yaml, the frame, other agents, latents,
hyper-parameters from a checkpoint) is :mod:`backbones.focal_frame`; this module says only
where DeMo differs:

* **Model.** ``ModelForecast`` (``src/model/model_forecast.py``) as ``self.net``, so a
  checkpoint of their Lightning ``Trainer`` (keys ``net.*``) loads through the wrapper's
  ``checkpoint_path`` unchanged.
* **Outputs.** ``new_y_hat`` ``[B, 6, 60, 2]`` and ``new_pi`` ``[B, 6]`` are the final,
  refined outputs (what their ``test_step`` submits; ``y_hat`` / ``pi`` where there is no
  refinement); ``new_pi`` are logits (their loss is a cross-entropy on them and their
  submission code applies the softmax). ``y_hat_others`` ``[B, N-1, 60, 2]`` is the dense
  predictor's trajectory of every other agent token, relative to each agent's own position at
  step 49 (``x_centers``, Cartesian), in the focal agent's axes.
* **Frame.** The focal agent's at step 49: origin ``o`` = its position (float32 in their
  extractor, then float64), angle ``theta`` its AV2 heading; global = ``l @ R(theta)^T + o``,
  what ``SubmissionAv2.format_data`` writes. The conversion runs in float64 from DeMo's own
  ``origin`` / ``theta`` (not the batch's float64 origin, which differs from their
  float32-rounded one by up to ~1e-4 m on AV2's city coordinates).
* **Latents** (:data:`HOOKS`): ``net.norm``, the LayerNorm after the scene-context
  Transformer, ``[B, N + M, 128]`` (N agent tokens, agent 0 = the focal, then M lane tokens):
  what every decoder head reads. Focal latent = row 0; scene latent = the masked mean over the
  valid agent tokens.
* **Kernels.** The upstream imports ``mamba_ssm`` (VideoMamba's fork, CUDA / Triton);
  ``cpu_kernels=True`` installs the pure-PyTorch stand-in of :mod:`backbones.cpu_ops` where
  the real one is absent (:func:`backbones.kernels.require_kernels`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from backbones.focal_frame import FocalFrameAdapter, FocalFrameForecaster
from backbones.kernels import require_kernels
from backbones.upstream import UpstreamRepo
from tracs_plugins.constants import AV2_HISTORY_STEPS

__all__ = ["DEMO_REPO", "HOOKS", "DeMoAdapter", "DeMoForecaster"]

DEMO_REPO = UpstreamRepo(name="DeMo", github="fudan-zvg/DeMo", env_var="TRACS_DEMO_ROOT",
                         marker="src/model/trainer_forecast.py", packages=("src",))

#: Hook paths (Forecast contract name -> module path in DeMoForecaster); see the module docstring.
HOOKS: dict[str, str] = {"focal_embedding": "net.norm", "scene_embedding": "net.norm"}


class DeMoForecaster(FocalFrameForecaster):
    """The upstream DeMo ``ModelForecast`` (``self.net``) with its own AV2 preprocessing.

    Arguments and attributes: :class:`~backbones.focal_frame.FocalFrameForecaster`
    (``upstream_root`` default ``$TRACS_DEMO_ROOT``).
    """

    REPO = DEMO_REPO

    def _check_kernels(self, cpu_kernels: bool) -> str:
        return require_kernels("DeMo", "mamba", cpu_kernels)

    def _dataset_arguments(self, root: Path) -> dict[str, Any]:
        return {"data_root": root / ".tracs-unused", "num_historical_steps": AV2_HISTORY_STEPS}


class DeMoAdapter(FocalFrameAdapter):
    """Run :class:`DeMoForecaster` on a TraCS batch (see :class:`~backbones.focal_frame.FocalFrameAdapter`)."""

    FORECASTER = DeMoForecaster
    TRAJECTORY_KEYS = ("new_y_hat", "y_hat")
    LOGIT_KEYS = ("new_pi", "pi")
