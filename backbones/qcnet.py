"""QCNet (Zhou et al., CVPR 2023) from the user's checkout of ZikangZhou/QCNet, hooked, never edited.

What runs is the upstream's code: ``QCNetEncoder`` / ``QCNetDecoder`` built with the
upstream's hyper-parameters, and its ``ArgoverseV2Dataset`` feature code for the input.
What is ours is the glue:

* **No losses, no LightningModule.** ``predictors.QCNet`` imports ``losses``, whose
  focal loss imports torchvision (not importable beside a CPU torch here). The model is
  the encoder and decoder that ``QCNet.__init__`` builds, under the same attribute names
  (``encoder``, ``decoder``), so a ``QCNet`` Lightning checkpoint's ``state_dict`` loads
  unchanged and ``forward`` is ``QCNet.forward`` (encoder, then decoder).
* **Hyper-parameters.** A ``QCNet`` checkpoint carries its own (``save_hyperparameters``):
  where the wrapper's ``checkpoint_path`` holds them, they build the model
  (:meth:`QCNetForecaster.adopt_checkpoint_hyper_parameters`); a value the config also sets
  and that disagrees is an error naming the key and both values. Without them (a plain state
  dict) the model is the upstream's defaults: those of ``QCNet.add_model_specific_args`` (read
  from ``predictors/qcnet.py`` by parsing it, since importing it needs torchvision) and the
  README's Argoverse 2 training command (:data:`AV2_REQUIRED`), with one warning listing them.
* **Input, future-blind.** ``ArgoverseV2Dataset.process`` (the upstream's own preprocessing)
  runs on one scenario folder at a time, always as for the **test** split: for "train"/"val"
  the upstream's ``predict_mask`` depends on which agents have rows after the current step,
  and the decoder's edges with it, so a val scenario would be encoded from its future. Rows
  after step ``H-1`` are then removed from the item (positions, headings, velocities, valid
  flags), so the input is the same whatever the split is called and whether the future
  exists; metrics read the future from the data module. Its ``__init__`` runs too, but not
  PyG's ``Dataset.__init__``, which would download the split or process all of it. Items are
  kept in a :class:`~backbones.preprocess_cache.PreprocessCache` whose key holds the
  checkout's dataset code, the time axis and the mode; batches are ``Batch.from_data_list``
  as PyG's DataLoader makes them. :meth:`QCNetForecaster.training_item` gives the
  upstream's own item of a split, future and targets included, for training.
* **Frames.** ``loc_refine_pos`` ``[N, K, T, 2]`` is in each agent's own frame: origin at
  its position at step ``H-1``, x along its heading there (``TargetBuilder`` maps the
  ground truth into it with ``(p - o) @ R(θ)``). Global = ``local @ R(θ)^T + o``, what
  ``QCNet.test_step`` writes to its AV2 submission (``traj @ [[c, s], [-s, c]] + o``).
* **Latents** (hooks, :data:`HOOKS`): the decoder's refined mode queries as they enter
  ``decoder.to_pi`` (``[N, K, 128]``): the last representation before the mode scores and
  the refinement head, i.e. the penultimate layer. Focal latent = the focal agent's row
  (category 3), mean over its K queries; scene latent = the same, averaged over the
  scene's agents observed at step ``H-1``.
* **Other agents**: QCNet forecasts every agent; their most likely mode, global, for the
  agents observed at step ``H-1`` (the focal left out) is the ``OtherAgentsForecast``.
  "Observed at ``H-1``" is the track having a row at that step (``tracs_observed_now``, added
  to the item), the upstream's ``current_valid_mask``: its ``valid_mask`` at ``H-1`` also
  needs step ``H-2`` (``vector_repr``) and would drop agents that just appeared.
"""

from __future__ import annotations

import ast
import contextlib
import hashlib
import inspect
import pickle
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import torch
from torch import nn

from backbones.preprocess_cache import PreprocessCache
from backbones.upstream import (
    UpstreamError,
    UpstreamRepo,
    import_upstream,
    resolve_root,
    settle_hyper_parameters,
    upstream_context,
)
from tracs_plugins.adapters import BackboneAdapter
from tracs_plugins.constants import AV2_DT, AV2_FUTURE_STEPS, AV2_HISTORY_STEPS
from tracs_plugins.contracts import OtherAgentsForecast
from tracs_plugins.frames import heading_frame_to_global
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["AV2_REQUIRED", "HOOKS", "QCNET_REPO", "QCNetAdapter", "QCNetForecaster", "agent_frame_to_global",
           "upstream_defaults"]

QCNET_REPO = UpstreamRepo(
    name="QCNet",
    github="ZikangZhou/QCNet",
    env_var="TRACS_QCNET_ROOT",
    marker="modules/qcnet_encoder.py",
    packages=("datamodules", "datasets", "layers", "losses", "metrics", "modules", "predictors", "transforms",
              "utils"),
)

#: The arguments ``add_model_specific_args`` requires, as the README's Argoverse 2 training command sets them.
AV2_REQUIRED: dict[str, Any] = {
    "dataset": "argoverse_v2", "num_recurrent_steps": 3, "pl2pl_radius": 150.0, "time_span": 10,
    "pl2a_radius": 50.0, "a2a_radius": 50.0, "num_t2m_steps": 30, "pl2m_radius": 150.0, "a2m_radius": 150.0,
}

#: Hook paths (the same module: two captures of the mode queries, reduced differently in ``select``).
HOOKS: dict[str, str] = {"focal_embedding": "decoder.to_pi:input", "scene_embedding": "decoder.to_pi:input"}

_FOCAL_CATEGORY = 3  # FOCAL_TRACK in the upstream's _agent_categories


def upstream_defaults(root: Path) -> dict[str, Any]:
    """The defaults of ``QCNet.add_model_specific_args``, read from the upstream file (not imported)."""
    path = root / "predictors" / "qcnet.py"
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    defaults: dict[str, Any] = {}
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "add_argument" and node.args):
            continue
        flag = node.args[0]
        if not (isinstance(flag, ast.Constant) and str(flag.value).startswith("--")):
            continue
        name = str(flag.value)[2:]
        for kw in node.keywords:
            if kw.arg == "default":
                defaults[name] = ast.literal_eval(kw.value)
            elif kw.arg == "action" and ast.literal_eval(kw.value) == "store_true":
                defaults.setdefault(name, False)
    if "hidden_dim" not in defaults:
        raise UpstreamError(f"QCNet: {path} has no add_model_specific_args defaults (hidden_dim); is it QCNet?")
    return defaults


@contextlib.contextmanager
def _quiet_tqdm(module: ModuleType) -> Iterator[None]:
    """``process`` wraps its one-scenario loop in tqdm; one bar per scenario is noise.

    The module's ``tqdm`` name is swapped for a pass-through while it runs (tqdm reads
    ``TQDM_DISABLE`` only when it is imported); the upstream's code is not touched.
    """
    original = getattr(module, "tqdm", None)
    module.tqdm = lambda iterable, *args, **kwargs: iterable
    try:
        yield
    finally:
        module.tqdm = original


def _feature_class(datasets: ModuleType) -> type:
    """``ArgoverseV2Dataset`` whose ``__init__`` runs, but not PyG's (no download, no whole-split pass)."""
    upstream = datasets.ArgoverseV2Dataset
    pyg_dataset = upstream.__mro__[1]

    class _SkipPygInit(pyg_dataset):  # type: ignore[misc, valid-type]
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            pass

    class ScenarioFeatures(upstream, _SkipPygInit):  # type: ignore[misc, valid-type]
        """The upstream dataset's feature code, for one scenario folder at a time."""

    return ScenarioFeatures


class QCNetForecaster(nn.Module):
    """QCNet's encoder and decoder from a checkout, with its own preprocessing of AV2 scenario folders.

    Args:
        upstream_root: the ZikangZhou/QCNet checkout (default ``$TRACS_QCNET_ROOT``).
        num_history_steps, num_future_steps, dt: the data's time axis (linked from the data
            module); QCNet's AV2 setting is 50 / 60 at 10 Hz.
        hyper_parameters: upstream arguments the config sets (``hidden_dim``, radii, ...). A
            checkpoint's own ``hyper_parameters`` fill in the rest; one that disagrees with a
            value set here is an error (:meth:`adopt_checkpoint_hyper_parameters`).
        preprocess_cache_dir: keep the preprocessed scenarios on disk too (one file each).
    """

    frame = "global"

    def __init__(self, upstream_root: str | None = None, num_history_steps: int = AV2_HISTORY_STEPS,
                 num_future_steps: int = AV2_FUTURE_STEPS, dt: float = AV2_DT,
                 hyper_parameters: Mapping[str, Any] | None = None, preprocess_cache_dir: str | None = None) -> None:
        super().__init__()
        if abs(dt - AV2_DT) > 1e-9:
            raise ValueError(f"QCNet: dt={dt} s, but QCNet's radii, time span and Fourier features are for AV2's "
                             f"{AV2_DT} s steps; resample the data to 10 Hz")
        self.root = resolve_root(QCNET_REPO, upstream_root)
        mods = import_upstream(QCNET_REPO, self.root, ["modules", "datasets", "datasets.argoverse_v2_dataset"])
        self._dataset_module = mods["datasets.argoverse_v2_dataset"]
        self._module_classes = (mods["modules"].QCNetEncoder, mods["modules"].QCNetDecoder)
        self.num_history_steps, self.num_future_steps = int(num_history_steps), int(num_future_steps)
        #: what the config states (the data's time axis included); a checkpoint must agree with it
        self.explicit_hyper_parameters = {"num_historical_steps": self.num_history_steps,
                                          "num_future_steps": self.num_future_steps, **dict(hyper_parameters or {})}
        self.upstream_defaults = {**upstream_defaults(self.root), **AV2_REQUIRED}
        self.hyper_parameters: dict[str, Any] = {}
        self._build({**self.upstream_defaults, **self.explicit_hyper_parameters})
        self._features_cls = _feature_class(mods["datasets"])
        self._extractors: dict[str, Any] = {}
        dataset_code = hashlib.sha1(Path(self._dataset_module.__file__).read_bytes()).hexdigest()[:16]
        settings = {"upstream": "QCNet", "root": str(self.root), "dataset_code": dataset_code, "dim": 3,
                    "H": self.num_history_steps, "T": self.num_future_steps}
        #: future-blind inference items (test-split masks, rows after H-1 removed)
        self.preprocess_cache = PreprocessCache({**settings, "mode": "inference-v2"}, cache_dir=preprocess_cache_dir)
        self._training_caches = {split: PreprocessCache({**settings, "mode": f"upstream-{split}"},
                                                        cache_dir=preprocess_cache_dir) for split in ("train", "val")}

    def _build(self, hp: Mapping[str, Any]) -> None:
        encoder_cls, decoder_cls = self._module_classes
        with upstream_context(QCNET_REPO, self.root):  # PyG looks its layers' modules up by name
            self.encoder = encoder_cls(**_arguments_of(encoder_cls, hp, {"num_layers": None}))
            self.decoder = decoder_cls(**_arguments_of(decoder_cls, hp, {"num_layers": "num_dec_layers"}))
        self.hyper_parameters = dict(hp)

    def adopt_checkpoint_hyper_parameters(self, hparams: Mapping[str, Any] | None, source: str) -> None:
        """Rebuild the model with the hyper-parameters a ``QCNet`` checkpoint was trained with.

        Called by the wrapper before the weights load. A checkpoint that records none (a plain
        state dict, or one of another module) keeps the upstream defaults, with one warning.
        """
        model_keys = sorted({*_arguments_of(self._module_classes[0], self.upstream_defaults, {"num_layers": None}),
                             *_arguments_of(self._module_classes[1], self.upstream_defaults,
                                            {"num_layers": "num_dec_layers"}), "num_dec_layers"})
        record = dict(hparams) if hparams and "hidden_dim" in hparams and "num_modes" in hparams else None
        hp = settle_hyper_parameters("QCNet", source, self.upstream_defaults, self.explicit_hyper_parameters, record,
                                     model_keys, where="the config (model.backbone.init_args)")
        if hp != self.hyper_parameters:
            self._build(hp)

    @staticmethod
    def check_upstream(upstream_root: str | None = None) -> None:
        """What :meth:`train_upstream` needs (checkout, torch-scatter, ...), checked before ``tracs demo`` starts."""
        from backbones.qcnet_training import check_training

        check_training(upstream_root)

    @staticmethod
    def train_upstream(data_root: str | Path, out_dir: str | Path, max_epochs: int, batch_size: int = 4,
                       seed: int = 0, num_history_steps: int = AV2_HISTORY_STEPS,
                       num_future_steps: int = AV2_FUTURE_STEPS) -> dict[str, Any]:
        """Train QCNet with the checkout's own LightningModule; the checkpoint files (``backbones.qcnet_training``).

        The hook ``tracs demo`` calls for a backbone that trains with its upstream's code.
        """
        from backbones.qcnet_training import train_qcnet

        return train_qcnet(data_root, out_dir, max_epochs, batch_size=batch_size, seed=seed,
                           num_history_steps=num_history_steps, num_future_steps=num_future_steps)

    # ---- the model -----------------------------------------------------------------------
    def forward(self, data: Any) -> dict[str, torch.Tensor]:
        """``QCNet.forward``: the decoder reads the encoder's map and agent encodings."""
        with upstream_context(QCNET_REPO, self.root):
            return self.decoder(data, self.encoder(data))

    @property
    def agent_type_names(self) -> list[str]:
        """The upstream's agent type names; its ``type`` feature indexes them."""
        return list(self._extractor("test")._agent_types)

    # ---- the input ------------------------------------------------------------------------
    def _extractor(self, split: str) -> Any:
        if split not in self._extractors:
            with tempfile.TemporaryDirectory() as empty:
                self._extractors[split] = self._features_cls(
                    root=empty, split=split, raw_dir=empty, processed_dir=empty, dim=3,
                    num_historical_steps=self.num_history_steps, num_future_steps=self.num_future_steps)
        return self._extractors[split]

    def preprocess(self, scenario_dir: str | Path) -> dict[str, Any]:
        """The model's input for one scenario folder, future-blind (see the module doc; cached)."""
        return self.preprocess_cache.get(Path(scenario_dir), self._inference_item)

    def training_item(self, scenario_dir: str | Path, split: str) -> dict[str, Any]:
        """The upstream's own item of a ``train`` / ``val`` scenario, future and masks as its split makes them."""
        if split not in self._training_caches:
            raise ValueError(f"QCNet: training items are for the 'train' and 'val' splits, not {split!r}; inference "
                             "input is preprocess(), the same for every split")
        return self._training_caches[split].get(Path(scenario_dir), lambda f: self._process(f, split))

    def _inference_item(self, folder: Path) -> dict[str, Any]:
        item = self._process(folder, "test")
        agent = item["agent"]
        h = self.num_history_steps
        for key in ("position", "heading", "velocity"):
            agent[key][:, h:] = 0
        agent["valid_mask"][:, h:] = False
        agent["tracs_observed_now"] = _observed_at(folder, agent["id"], h - 1)
        return item

    def _process(self, folder: Path, split: str) -> dict[str, Any]:
        folder = Path(folder).resolve()  # the upstream joins raw_dir with the map path its glob returns
        if not any(folder.glob("log_map_archive_*.json")) or not (folder / f"scenario_{folder.name}.parquet").exists():
            raise FileNotFoundError(f"QCNet: {folder} is not an AV2 scenario folder (scenario_{folder.name}.parquet "
                                    "and log_map_archive_*.json expected)")
        features = self._extractor(split)
        with tempfile.TemporaryDirectory() as staging, _quiet_tqdm(self._dataset_module):
            features._raw_dir = str(folder.parent)
            features._raw_file_names = [folder.name]
            features._processed_dir = staging
            features.process()
            with open(Path(staging) / f"{folder.name}.pkl", "rb") as handle:
                return pickle.load(handle)

    def make_batch(self, scenario_dirs: Sequence[str | Path]) -> Any:
        """A PyG ``Batch`` of the scenarios' inference input, as the upstream's DataLoader collates them."""
        from torch_geometric.data import Batch, HeteroData

        return Batch.from_data_list([HeteroData(self.preprocess(d)) for d in scenario_dirs])


def _observed_at(folder: Path, agent_ids: Sequence[str], step: int) -> torch.Tensor:
    """Which of ``agent_ids`` have a row at ``step`` in the scenario's parquet (the upstream's current_valid_mask)."""
    import numpy as np
    import pyarrow.parquet as pq

    table = pq.read_table(folder / f"scenario_{folder.name}.parquet", columns=["track_id", "timestep"])
    at_step = table.column("timestep").to_numpy() == step
    tracks = np.asarray(table.column("track_id").to_pylist(), dtype=str)[at_step]
    return torch.from_numpy(np.isin(np.asarray(agent_ids, dtype=str), tracks))


def agent_frame_to_global(local: torch.Tensor, position: torch.Tensor, heading: torch.Tensor,
                          num_history_steps: int) -> torch.Tensor:
    """``[N, K, T, 2]`` in each agent's frame at step ``H-1`` -> global (float64): ``l @ R(θ)^T + o``."""
    return heading_frame_to_global(local, position[:, num_history_steps - 1, :2], heading[:, num_history_steps - 1])


def _arguments_of(cls: type, hp: Mapping[str, Any], renamed: Mapping[str, str | None]) -> dict[str, Any]:
    """The hyper-parameters ``cls`` takes, by name (``renamed``: its argument -> our key, None = leave out)."""
    out = {}
    for name in inspect.signature(cls).parameters:
        key = renamed.get(name, name)
        if key is not None and key in hp:
            out[name] = hp[key]
    return out


class QCNetAdapter(BackboneAdapter):
    """Builds QCNet's input from ``batch["scenario_dir"]`` and reads its focal rows (see the module doc)."""

    def __init__(self) -> None:
        super().__init__(frame="global")
        self._last: dict[str, torch.Tensor] = {}

    def run(self, backbone: nn.Module, batch: Mapping[str, Any]) -> dict[str, Any]:
        if not isinstance(backbone, QCNetForecaster):
            raise TypeError(f"QCNetAdapter needs a backbones.qcnet.QCNetForecaster, got {type(backbone).__name__}")
        if "scenario_dir" not in batch:
            raise KeyError("QCNetAdapter: the batch has no 'scenario_dir' (use tracs_plugins' AV2DataModule)")
        dirs = list(batch["scenario_dir"])
        device = next(backbone.parameters()).device
        data = backbone.make_batch(dirs).to(device)  # the same input for every split (future-blind)
        pred = backbone(data)
        agent = data["agent"]
        h = backbone.num_history_steps
        focal = torch.nonzero(agent["category"] == _FOCAL_CATEGORY).squeeze(-1)
        if focal.numel() != len(dirs) or not torch.equal(agent["batch"][focal], torch.arange(len(dirs), device=device)):
            raise ValueError(f"QCNet: expected one focal track (category {_FOCAL_CATEGORY}) per scenario of {dirs}")
        ids = [i for graph_ids in agent["id"] for i in graph_ids] if isinstance(agent["id"][0], list) else agent["id"]
        focal_ids = [str(ids[int(i)]) for i in focal]
        if "track_id" in batch and focal_ids != [str(t) for t in batch["track_id"]]:
            raise ValueError(f"QCNet's focal tracks {focal_ids} are not the batch's {list(batch['track_id'])}")
        everyone = agent_frame_to_global(pred["loc_refine_pos"][..., :2], agent["position"], agent["heading"], h)
        current = agent["tracs_observed_now"]  # a row at step H-1 (valid_mask there also needs step H-2)
        self._last = {"focal": focal, "graph": agent["batch"], "current": current, "num_graphs": torch.tensor(len(dirs))}
        return {
            "trajectories": everyone[focal],
            "logits": pred["pi"][focal],
            "other_agents": self._other_agents(everyone, pred["pi"], agent, focal, current, len(dirs),
                                               backbone.agent_type_names),
            "qcnet": pred,
        }

    @staticmethod
    def _other_agents(everyone: torch.Tensor, pi: torch.Tensor, agent: Any, focal: torch.Tensor,
                      current: torch.Tensor, num_graphs: int, type_names: list[str]) -> OtherAgentsForecast:
        keep = current.clone()
        keep[focal] = False
        graph = agent["batch"]
        rows = [torch.nonzero(keep & (graph == g)).squeeze(-1) for g in range(num_graphs)]
        width = max(1, max(len(r) for r in rows))
        t = everyone.shape[2]
        positions = everyone.new_zeros((num_graphs, width, t, 2))
        valid = torch.zeros((num_graphs, width), dtype=torch.bool, device=everyone.device)
        classes = torch.full((num_graphs, width), -1, dtype=torch.long, device=everyone.device)
        best = pi.argmax(-1)
        lookup = torch.tensor([AGENT_CLASSES.index(n) if n in AGENT_CLASSES else -1 for n in type_names],
                              device=everyone.device)
        for g, r in enumerate(rows):
            positions[g, : len(r)] = everyone[r, best[r]]
            valid[g, : len(r)] = True
            classes[g, : len(r)] = lookup[agent["type"][r].long()]
        return OtherAgentsForecast(positions, valid, classes)

    def select(self, name: str, value: torch.Tensor, batch: Mapping[str, Any]) -> torch.Tensor:
        queries = value.mean(dim=1) if value.ndim == 3 else value  # [N, K, D] -> [N, D]
        if name == "focal_embedding":
            return queries[self._last["focal"]]
        if name == "scene_embedding":
            graph, current = self._last["graph"], self._last["current"].to(queries.dtype)
            n = int(self._last["num_graphs"])
            total = queries.new_zeros((n, queries.shape[-1])).index_add_(0, graph, queries * current[:, None])
            count = queries.new_zeros(n).index_add_(0, graph, current).clamp_min(1.0)
            return total / count[:, None]
        return value

