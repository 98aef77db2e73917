"""``DemoConfig``: the typed settings of ``tracs demo``, one dataclass per stage.

The shipped ``configs/demo.yaml`` (package data) holds the demo's values; a user's
``--config`` file is laid over it key by key, and the result is validated as one
:class:`DemoConfig` (unknown keys with their path and closest names, types, ranges)
before any stage starts. The data's time axis comes from ``sim.window`` and is passed
from the data module to every later stage; nothing downstream restates it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tracs_plugins.config_io import ConfigError, load_config, read_yaml_mapping
from tracs_plugins.resources import DEFAULT_RULES, config_path
from tracs_plugins.sim.config import SimConfig
from tracs_plugins.starmap import StarMapConfig
from tracs_plugins.trust.config import TrustConfig

__all__ = ["FitStage", "CallbackSettings", "TestStage", "CompareStage", "TrackingSettings", "DemoConfig",
           "load_demo_config", "DEFAULT_CONFIG", "GUARDED_RULES", "STAGES"]

#: The demo's stages in the order they run (each recorded in ``demo_state.json`` when done).
STAGES: tuple[str, ...] = ("data", "fit", "predict", "trust", "test", "compare")

#: The demo's shipped settings.
DEFAULT_CONFIG = "demo.yaml"


@dataclass
class FitStage:
    """The brief training of the reference backbone.

    Attributes:
        max_epochs, batch_size, learning_rate, weight_decay: the training loop (AdamW, cosine).
        num_workers: DataLoader worker processes.
        torch_threads: intra-op threads (None: the cores the loader workers leave).
    """

    max_epochs: int = 8
    batch_size: int = 32
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    num_workers: int = 1
    torch_threads: int | None = None

    def __post_init__(self) -> None:
        for name in ("max_epochs", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"Expected `fit.{name}` >= 1 but got {getattr(self, name)!r}")


@dataclass
class CallbackSettings:
    """The ``TraCSCallback`` arguments of the test stage (its trust checkpoint comes from the trust stage)."""

    rules: list[str] = field(default_factory=lambda: [DEFAULT_RULES])
    starmap: StarMapConfig | None = None
    scoring_workers: int = 2
    write_submission: bool = True
    metric_convention: str = "av2"

    def __post_init__(self) -> None:
        if self.metric_convention not in ("av2", "paper"):
            raise ValueError(
                f"Expected `test.callback.metric_convention` to be one of ['av2', 'paper'] but got "
                f"{self.metric_convention!r}"
            )


#: The paper's seven programs with rule 6 (following distance) guarded by `is_vehicle`, as the authors'
#: own program (logic_programs/complete2.resin) has it; combined by conjunction like `all`.
GUARDED_RULES: tuple[str, ...] = (
    "pedestrians", "cyclists", "motorcyclists", "buses", "lanes", "vehicles_guarded", "safety_distances",
)


@dataclass
class CompareStage:
    """Re-scoring of the cached test predictions with a second program (no backbone run, no refit).

    Attributes:
        enabled: run the stage.
        rules: the second program (default: the class-guarded following-distance variant).
        label: its name in the printed table.
        metric_convention: ``"av2"`` (official) or ``"paper"`` (the authors' evaluation script).
    """

    enabled: bool = True
    rules: list[str] = field(default_factory=lambda: list(GUARDED_RULES))
    label: str = "guarded"
    metric_convention: str = "av2"

    def __post_init__(self) -> None:
        if self.metric_convention not in ("av2", "paper"):
            raise ValueError(
                f"Expected `compare.metric_convention` to be one of ['av2', 'paper'] but got {self.metric_convention!r}"
            )


@dataclass
class TestStage:
    """``trainer.test`` with the TraCS callback (and the predict stage's batch size)."""

    batch_size: int = 32
    torch_threads: int | None = None
    callback: CallbackSettings = field(default_factory=CallbackSettings)


@dataclass
class TrackingSettings:
    """Experiment tracking: CSV always; W&B offline unless ``WANDB_MODE`` says otherwise."""

    project: str = "tracs-demo"
    wandb: bool = True
    tensorboard: bool = False


@dataclass
class DemoConfig:
    """Every setting of ``tracs demo`` (sections as in ``configs/demo.yaml``).

    Attributes:
        seed: seeds the backbone's initialisation, dropout and batch order in the fit stage
            (the generator and the trust fit have their own seeds, ``sim.seed`` and ``trust.seed``),
            so the same settings give the same Table 1.
    """

    seed: int = 0
    sim: SimConfig = field(default_factory=SimConfig)
    backbone: dict[str, Any] = field(
        default_factory=lambda: {"class_path": "backbones.reference.ReferenceForecaster", "init_args": {}}
    )
    hooks: dict[str, str] = field(default_factory=dict)
    fit: FitStage = field(default_factory=FitStage)
    trust: TrustConfig = field(default_factory=TrustConfig)
    test: TestStage = field(default_factory=TestStage)
    compare: CompareStage = field(default_factory=CompareStage)
    tracking: TrackingSettings = field(default_factory=TrackingSettings)

    def __post_init__(self) -> None:
        """``backbone`` is ``model.backbone`` of the LightningCLI: a class path and its arguments.

        The data's time axis (``num_history_steps``, ``num_future_steps``, ``dt``) is added
        to ``init_args`` from the data module for every backbone argument of that name.
        """
        unknown = sorted(set(self.backbone) - {"class_path", "init_args"})
        if unknown or not isinstance(self.backbone.get("class_path"), str):
            raise ConfigError(
                f"Expected `backbone` to hold `class_path` (a string) and optionally `init_args` but got "
                f"keys {sorted(self.backbone)}",
                key="backbone",
            )
        self.backbone = {"class_path": self.backbone["class_path"], "init_args": dict(self.backbone.get("init_args") or {})}


def _deep_update(base: dict[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _deep_update(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def load_demo_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> DemoConfig:
    """The shipped demo settings, the user's file (if any) laid over them, then ``overrides``.

    Raises:
        ConfigError: one line naming the file and the key path of the first problem.
    """
    shipped = config_path(DEFAULT_CONFIG)
    data = read_yaml_mapping(shipped, "demo config")
    source = str(shipped)
    if path is not None and Path(path).resolve() != shipped.resolve():
        data = _deep_update(data, read_yaml_mapping(path, "demo config"))
        source = str(path)
    data = _deep_update(data, overrides or {})
    try:
        return load_config(DemoConfig, data, source=source)
    except ConfigError:
        raise
    except ValueError as exc:  # a section's own check, e.g. SimConfigError
        raise ConfigError(f"{source}: {' '.join(str(exc).split())}") from None


def scoring_settings(cfg: DemoConfig, rules: list[str] | None = None) -> Any:
    """The test stage's callback settings (``rules`` overriding its program): the trust stage fits on
    scores made exactly as the test stage's ``TraCSCallback`` makes them."""
    from tracs_plugins.pipeline.scoring_spec import ScoringSettings

    settings = cfg.test.callback
    return ScoringSettings(list(rules or settings.rules), settings.starmap, agent_selection=cfg.trust.selection,
                           metric_convention=settings.metric_convention, source="demo config test.callback")
