"""Settings of a trust-head fit; the defaults are the paper's appendix B values."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tracs_plugins.config_io import load_config, load_config_file
from tracs_plugins.other_agents import AgentSelection, agent_selection_from

__all__ = ["TrustConfig", "DEFAULT_THRESHOLDS", "POLICIES", "SELECT_BY", "agent_selection_from"]

#: theta in {0.00, 0.05, ..., 0.95} (appendix B.6).
DEFAULT_THRESHOLDS: tuple[float, ...] = tuple(round(0.05 * i, 2) for i in range(20))
#: Gate policies: binary w = 1[w_hat >= theta]; continuous w = w_hat * 1[w_hat >= theta].
POLICIES: tuple[str, ...] = ("binary", "continuous")
#: Which bMinADE1 the threshold minimises on the internal fold (paper: overall).
SELECT_BY: tuple[str, ...] = ("overall", "balanced")


@dataclass
class TrustConfig:
    """Everything that changes a trust-head fit. Load overrides with :meth:`from_yaml`.

    Attributes:
        seed: seeds the 90/10 split, initialisation, dropout and batch order.
        val_fraction: share of the val split held out as the internal validation fold
            (``floor(n * val_fraction)`` scenarios; 24,988 -> 2,498 as in the paper).
        grid_size: points of the w* grid over [0, 1].
        lr, weight_decay, batch_size, max_epochs: Adam and loop settings.
        plateau_factor, plateau_patience, min_lr: ReduceLROnPlateau on val loss.
        early_stop_patience, early_stop_min_delta: EarlyStopping on val loss.
        embedding_dim, hidden, embedding_dropout, trunk_dropout: network shape.
        thresholds: the theta sweep.
        select_by: bMinADE1 variant theta minimises ("overall" or "balanced").
        policy: the policy the saved gate applies by default ("binary", as the paper).
        accelerator: Lightning accelerator for the fit ("cpu" keeps runs bit-identical).
        wandb: also log to Weights & Biases (offline unless WANDB_MODE says otherwise).
        wandb_project: W&B project name.
        num_workers: DataLoader workers (features are in memory; 0 is fastest).
        scoring_batch_size: scenes per TraCS scorer call when computing symbolic scores.
        scoring_workers: processes computing TraCS scores in parallel (0: in-process).
        agent_selection: which of the backbone's other-agent predictions (``Forecast.other_agents``,
            kept in the prediction cache) the StaR Map sees when the TraCS scores the head is
            trained on are computed: None keeps every valid one, a mapping of
            :class:`~tracs_plugins.other_agents.AgentSelection`'s fields (``{}``: the TraCS
            authors' filter) selects as it does. Used when no run config is given: with one
            (``tracs trust fit --config <run config>``) the selection is its ``TraCSCallback``'s,
            and a different non-null value here is an error, so the head is never trained on
            other scores than the ones it gates at test time. Caches without other agents
            (constant-velocity extrapolation) score the same either way. Stored as the full
            mapping of the selection's fields (or None); :attr:`selection` gives the object.
        torch_threads: intra-op threads during the fit. The head has ~27k parameters and
            batches of 256 rows: one thread is the fastest on any CPU (more threads only add
            synchronisation, and on a shared machine OpenMP spin-waits cost up to ~30x).
            None: the cores this process may use (:func:`tracs_plugins.runtime.choose_threads`).
    """

    seed: int = 0
    val_fraction: float = 0.1
    grid_size: int = 1000
    lr: float = 1e-3
    weight_decay: float = 1e-4
    batch_size: int = 256
    max_epochs: int = 500
    plateau_factor: float = 0.5
    plateau_patience: int = 15
    min_lr: float = 1e-6
    early_stop_patience: int = 30
    early_stop_min_delta: float = 1e-5
    embedding_dim: int = 32
    hidden: tuple[int, ...] = (128, 64)
    embedding_dropout: float = 0.5
    trunk_dropout: tuple[float, ...] = (0.3, 0.2)
    thresholds: tuple[float, ...] = field(default_factory=lambda: DEFAULT_THRESHOLDS)
    select_by: str = "overall"
    policy: str = "binary"
    accelerator: str = "cpu"
    wandb: bool = False
    wandb_project: str = "tracs-trust"
    num_workers: int = 0
    scoring_batch_size: int = 32
    scoring_workers: int = 0
    torch_threads: int | None = 1
    agent_selection: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        selection = agent_selection_from(self.agent_selection)
        self.agent_selection = None if selection is None else asdict(selection)
        self.hidden = tuple(int(h) for h in self.hidden)
        self.trunk_dropout = tuple(float(p) for p in self.trunk_dropout)
        self.thresholds = tuple(float(t) for t in self.thresholds)
        if self.select_by not in SELECT_BY:
            raise ValueError(f"Expected `select_by` to be one of {list(SELECT_BY)} but got {self.select_by!r}")
        if self.policy not in POLICIES:
            raise ValueError(f"Expected `policy` to be one of {list(POLICIES)} but got {self.policy!r}")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"Expected `val_fraction` in (0, 1) but got {self.val_fraction}")
        if not self.thresholds or any(not 0.0 <= t <= 1.0 for t in self.thresholds):
            raise ValueError(f"Expected `thresholds` to be a non-empty list in [0, 1] but got {list(self.thresholds)}")
        for name in ("batch_size", "max_epochs", "grid_size", "scoring_batch_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"Expected `{name}` >= 1 but got {getattr(self, name)}")

    @property
    def selection(self) -> AgentSelection | None:
        """:attr:`agent_selection` as the :class:`AgentSelection` the scoring uses (None: every valid agent)."""
        return agent_selection_from(self.agent_selection)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("hidden", "trunk_dropout", "thresholds"):
            d[key] = list(d[key])
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> TrustConfig:
        """Validated settings from a mapping (:func:`tracs_plugins.config_io.load_config`)."""
        return load_config(cls, data, source=source)

    @classmethod
    def from_yaml(cls, path: str | Path, **overrides: Any) -> TrustConfig:
        """Settings from a YAML mapping (the shipped ``configs/trust/*.yaml``), then ``overrides``."""
        return load_config_file(cls, path, "trust config", **overrides)
