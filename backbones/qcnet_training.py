"""QCNet trained with its own training code on AV2-layout folders (``tracs demo --backbone qcnet``).

It lives beside the rest of the QCNet glue (``backbones/qcnet.py``), not in the library: the
library reaches it only through the backbone class (:meth:`QCNetForecaster.train_upstream`),
and it uses ``pytorch_lightning`` because the upstream's LightningModule does.

What runs is the upstream's: the ``predictors.QCNet`` LightningModule of the user's checkout
(its losses, ``configure_optimizers``: AdamW with its decay groups and a cosine schedule over
``T_max`` epochs, its ``training_step`` / ``validation_step`` and their metrics), its
``ArgoverseV2Dataset.process`` and ``get`` for the items and its ``TargetBuilder`` for the
targets, trained by ``pytorch_lightning`` (the package QCNet imports), writing
``pytorch_lightning`` checkpoints that hold QCNet's ``hyper_parameters``.

What is ours is two lines of glue that the upstream hard-codes for the official data:
``ArgoverseV2Dataset.len`` returns the official split sizes (199,908 for train), and its list
of processed files is read once before processing, so a first run would index an empty list.
:func:`scenario_folder_dataset` overrides exactly those two (``len`` and
``processed_file_names``, both from the split folder's scenario folders). And
``TargetBuilder`` gets the ``forward`` PyG >= 2.5 requires (it calls the upstream ``__call__``).

Training resumes from ``<out>/checkpoints/last.ckpt`` when it exists (``ckpt_path``): a run
cut off resumes at its last finished epoch.

The size (:data:`CPU_SIZE`): the README's QCNet (7.7 M parameters) takes ~6.5 s per SUMO
scenario for forward + backward + AdamW on 2 CPU cores; hidden 64 with one map, agent and
decoder layer ~1.1 s; the same with radii 25-50 m and a time span of 5 ~0.5 s. The demo trains
the last: one epoch of its 1,200 training scenarios and 400 validation ones took 919 s here.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

__all__ = ["CPU_SIZE", "qcnet_hyper_parameters", "scenario_folder_dataset", "train_qcnet"]

logger = logging.getLogger(__name__)

#: QCNet arguments for a CPU-sized model (the rest: the upstream defaults and the README's AV2 command).
CPU_SIZE: dict[str, Any] = {
    "hidden_dim": 64, "num_map_layers": 1, "num_agent_layers": 1, "num_dec_layers": 1, "num_heads": 4,
    "head_dim": 16, "pl2pl_radius": 50.0, "time_span": 5, "pl2a_radius": 25.0, "a2a_radius": 25.0,
    "num_t2m_steps": 30, "pl2m_radius": 50.0, "a2m_radius": 50.0,
}


def qcnet_hyper_parameters(root: Path, out_dir: Path, max_epochs: int, num_history_steps: int = 50,
                           num_future_steps: int = 60, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """``QCNet.__init__``'s arguments: upstream defaults, the README's AV2 command, the CPU size, ``overrides``.

    ``T_max`` (the cosine schedule's period) is the number of epochs, as in the README's command
    (64 epochs, ``--T_max 64``).
    """
    from backbones.qcnet import AV2_REQUIRED, upstream_defaults

    return {**upstream_defaults(root), **AV2_REQUIRED, **CPU_SIZE, "num_historical_steps": int(num_history_steps),
            "num_future_steps": int(num_future_steps), "lr": 5e-4, "weight_decay": 1e-4, "T_max": int(max_epochs),
            "submission_dir": str(out_dir), "submission_file_name": "submission", **dict(overrides or {})}


def scenario_folder_dataset(upstream: Any) -> type:
    """The upstream ``ArgoverseV2Dataset`` sized by its scenario folders (see the module doc)."""
    base = upstream.ArgoverseV2Dataset

    class ScenarioFolderDataset(base):  # type: ignore[misc, valid-type]
        @property
        def processed_file_names(self) -> list[str]:
            return [f"{name}.pkl" for name in self.raw_file_names]  # what its process() writes

        def len(self) -> int:
            return len(self.raw_file_names)

    return ScenarioFolderDataset


def _target_builder(transforms: Any, num_history_steps: int, num_future_steps: int) -> Any:
    class TargetBuilder(transforms.TargetBuilder):  # PyG >= 2.5 makes `forward` abstract; QCNet defines __call__
        def forward(self, data: Any) -> Any:
            return transforms.TargetBuilder.__call__(self, data)

    return TargetBuilder(num_history_steps, num_future_steps)


def check_training(upstream_root: str | None = None) -> None:
    """What :func:`train_qcnet` needs, checked before long work: the checkout, and the packages its
    LightningModule, dataset and transforms import (raises ``UpstreamError`` naming the first missing)."""
    from backbones.qcnet import QCNET_REPO
    from backbones.upstream import import_upstream, resolve_root

    import_upstream(QCNET_REPO, resolve_root(QCNET_REPO, upstream_root), ["predictors", "datasets", "transforms"])


def train_qcnet(data_root: str | Path, out_dir: str | Path, max_epochs: int, batch_size: int = 4, seed: int = 0,
                upstream_root: str | None = None, overrides: dict[str, Any] | None = None,
                num_history_steps: int = 50, num_future_steps: int = 60,
                limit_train_batches: int | float | None = None) -> dict[str, Any]:
    """Train QCNet on ``<data_root>/train`` (validating on ``val``) with its own code; the checkpoint paths.

    Returns ``{"checkpoint": best (by val_minFDE), "last": last.ckpt, "hyper_parameters": ..., "metrics_csv": ...}``.
    """
    import pytorch_lightning as upl
    from pytorch_lightning.callbacks import LearningRateMonitor, ModelCheckpoint
    from pytorch_lightning.loggers import CSVLogger
    from torch_geometric.loader import DataLoader

    from backbones.qcnet import QCNET_REPO
    from backbones.upstream import import_upstream, resolve_root, upstream_context

    # absolute: the upstream joins raw_dir with the map path its glob returns (a relative root doubles)
    data_root, out = Path(data_root).resolve(), Path(out_dir).resolve()
    for split in ("train", "val"):
        if not (data_root / split).is_dir() or not any((data_root / split).iterdir()):
            raise FileNotFoundError(f"QCNet training: {data_root / split} has no scenario folders; generate the data "
                                    "first (tracs sim generate) or give the data root holding train/ and val/")
    root = resolve_root(QCNET_REPO, upstream_root)
    mods = import_upstream(QCNET_REPO, root, ["predictors", "datasets", "transforms"])
    hp = qcnet_hyper_parameters(root, out, max_epochs, num_history_steps, num_future_steps, overrides)
    upl.seed_everything(seed, workers=True, verbose=False)
    dataset_cls = scenario_folder_dataset(mods["datasets"])
    target = _target_builder(mods["transforms"], num_history_steps, num_future_steps)
    with upstream_context(QCNET_REPO, root):  # PyG looks the layers' modules up by name
        model = mods["predictors"].QCNet(**hp)
        sets = {split: dataset_cls(str(out / "upstream_root"), split, raw_dir=str(data_root / split),
                                   processed_dir=str(out / "processed" / split), transform=target,
                                   num_historical_steps=num_history_steps, num_future_steps=num_future_steps)
                for split in ("train", "val")}
    train = DataLoader(sets["train"], batch_size=batch_size, shuffle=True, num_workers=0)
    val = DataLoader(sets["val"], batch_size=batch_size, shuffle=False, num_workers=0)
    ckpt_dir = out / "checkpoints"
    best = ModelCheckpoint(dirpath=ckpt_dir, filename="best", monitor="val_minFDE", mode="min", save_last=True)
    csv = CSVLogger(str(out), name="qcnet")
    trainer = upl.Trainer(accelerator="cpu", devices=1, max_epochs=int(max_epochs), logger=csv,
                          callbacks=[best, LearningRateMonitor(logging_interval="epoch")], log_every_n_steps=5,
                          default_root_dir=str(out), limit_train_batches=limit_train_batches)
    last = ckpt_dir / "last.ckpt"
    with upstream_context(QCNET_REPO, root):
        trainer.fit(model, train, val, ckpt_path=str(last) if last.exists() else None)  # resumes a cut-off run
    chosen = best.best_model_path or (str(last) if last.exists() else "")
    if not chosen:
        raise RuntimeError(f"QCNet training wrote no checkpoint under {ckpt_dir}; check the log above")
    return {"checkpoint": chosen, "last": str(last), "hyper_parameters": hp,
            "metrics_csv": str(Path(csv.log_dir) / "metrics.csv"), "num_parameters": sum(p.numel() for p in
                                                                                          model.parameters())}
