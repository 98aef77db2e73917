"""``TraCSScorer``: compiled rules + StaR Map settings + scoring, one object per run.

For each scene of a batch the StaR Map turns the K candidate trajectories into
source values for every atom the program needs; the compiled program gives
P(C | x_t) per state (eq. 2); :func:`~tracs_plugins.scoring.trajectory_scores` gives
the per-mode scores (eq. 3) and, with a weight, :func:`~tracs_plugins.scoring.fuse`
the fused probabilities (eq. 4).

Example (needs the rule files and a loaded scene)::

    scorer = TraCSScorer("all")  # the shipped conjunction of the seven programs
    scores = scorer.score([scene], forecast, w=1.0)
    scores.symbolic      # [B, K]
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from tracs_plugins.config_io import load_config
from tracs_plugins.contracts import Forecast
from tracs_plugins.errors import TracsError
from tracs_plugins.other_agents import AgentSelection, select_other_agents
from tracs_plugins.resin import CompiledProgram, load_rules
from tracs_plugins.scoring import DEFAULT_EPS, fuse, trajectory_scores
from tracs_plugins.sources import Normal
from tracs_plugins.starmap import SceneFeatures, StarMap, StarMapConfig

__all__ = ["Scores", "TraCSScorer", "ScorerError"]

log = logging.getLogger(__name__)


class ScorerError(TracsError, ValueError):
    """Scenes and forecast that do not fit together, or a program/StaR Map that misbehaves."""


@runtime_checkable
class _Program(Protocol):
    required_atoms: Mapping[str, Any]
    targets: list[str]

    def evaluate(self, sources: Mapping[str, Any], target: str | None = None) -> Any: ...


@runtime_checkable
class _SourceProvider(Protocol):
    def sources(
        self, scene_or_features: Any, trajectories: Any, atoms: Any, history: Any = None
    ) -> dict[str, Any]: ...


@dataclass
class Scores:
    """TraCS outputs for a batch (float64, on the forecast's device).

    Attributes:
        point_probability: ``[B, K, T]`` P(C | x_t) per state.
        symbolic: ``[B, K]`` eq. 3 scores, rows summing to 1.
        fused: ``[B, K]`` eq. 4 probabilities, or None when no weight was given.
        weight: ``[B]`` the weight used for ``fused`` (None without one).
    """

    point_probability: torch.Tensor
    symbolic: torch.Tensor
    fused: torch.Tensor | None = None
    weight: torch.Tensor | None = None


#: What ``rules`` may be: a compiled program, or rule file path(s) / shipped program name(s).
Rules = CompiledProgram | str | Path | Sequence[str | Path]
#: What ``starmap`` may be: settings (or a mapping of them, validated), a ready source provider, or None.
StarMapSettings = StarMapConfig | Mapping[str, Any] | StarMap | None


def _load_program(rules: Rules) -> _Program:
    if isinstance(rules, _Program):
        return rules
    if isinstance(rules, str | Path) or (
        isinstance(rules, Sequence) and all(isinstance(r, str | Path) for r in rules)
    ):
        return load_rules(rules)
    raise TypeError(
        f"Expected `rules` to be a CompiledProgram or rule file path(s) but got {type(rules).__name__}"
    )


def _make_starmap(starmap: StarMapSettings) -> tuple[_SourceProvider, StarMapConfig | None]:
    """A StarMap and its config from settings (a config or a mapping of its fields), a ready provider, or None."""
    if isinstance(starmap, _SourceProvider):
        return starmap, getattr(starmap, "config", None)
    if isinstance(starmap, Mapping):  # YAML / JSON settings: keys and types checked, one-line errors
        starmap = load_config(StarMapConfig, starmap, source="starmap settings")
    config = StarMapConfig() if starmap is None else starmap
    if not isinstance(config, StarMapConfig):
        raise TypeError(
            f"Expected `starmap` to be a StarMapConfig, a mapping of its fields, a StarMap or None but got "
            f"{type(starmap).__name__}"
        )
    return StarMap(config), config


class TraCSScorer:
    """Scores a backbone's K candidates per scenario with compiled Resin rules.

    Args:
        rules: a compiled program (``tracs_plugins.resin.CompiledProgram``) or rule
            file path(s) / shipped program names for :func:`tracs_plugins.resin.load_rules`
            (several files are combined by conjunction of their targets).
        starmap: StaR Map settings (a ``StarMapConfig`` or a mapping of its fields;
            defaults if None), or a ready ``StarMap``.
        eps: clamp of P(C) before the log of eq. 3 (see ``docs/scoring.md``).
        target: the program target to score (None: the program's default, e.g. the
            conjunction of all targets of ``all.resin``).
        agent_selection: which of the forecast's ``other_agents`` the StaR Map sees when the
            backbone predicts them (:class:`~tracs_plugins.other_agents.AgentSelection`;
            ``AgentSelection()`` is the TraCS authors' filter); None keeps every valid one.
            Forecasts without ``other_agents`` use constant-velocity extrapolation either way.
    """

    def __init__(
        self,
        rules: Rules,
        starmap: StarMapSettings = None,
        eps: float = DEFAULT_EPS,
        target: str | None = None,
        agent_selection: AgentSelection | None = None,
    ) -> None:
        if not 0.0 < eps < 1.0:
            raise ValueError(f"Expected `eps` to be in (0, 1) but got {eps}")
        self.program = _load_program(rules)
        known = [*self.program.targets, *getattr(self.program, "topics", {}).values()]
        if target is not None and target not in known:
            raise ValueError(
                f"Expected `target` to be one of {list(self.program.targets)} but got {target!r}"
            )
        self.starmap, self.starmap_config = _make_starmap(starmap)
        self.eps = float(eps)
        self.target = target
        if agent_selection is not None and not isinstance(agent_selection, AgentSelection):
            raise TypeError(
                f"Expected `agent_selection` to be an AgentSelection or None but got {type(agent_selection).__name__}"
            )
        self.agent_selection = agent_selection

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(targets={list(self.program.targets)}, atoms={len(self.program.required_atoms)}, "
            f"eps={self.eps}, starmap={self.starmap_config!r})"
        )

    @property
    def required_atoms(self) -> Mapping[str, Any]:
        """Atom keys the program needs (what the StaR Map computes for every point)."""
        return self.program.required_atoms

    def scene_features(self, scene: Any, forecast: Forecast | None = None, batch_index: int = 0) -> Any:
        """StaR Map features of one scene (other agents from the forecast when it has them)."""
        other = None if forecast is None else forecast.other_agents
        return SceneFeatures.from_scene(
            scene, self.starmap_config, other_agents=other, batch_index=batch_index
        )

    def _sources(self, scene_or_features: Any, trajectories: Any, history: Any = None) -> dict[str, Any]:
        """Source values ``[K, T]`` of every required atom for one scene's candidates."""
        traj = _as_numpy(trajectories)
        if traj.ndim != 3 or traj.shape[-1] != 2:
            raise ScorerError(f"Expected `trajectories` of shape [K, T, 2] but got {tuple(traj.shape)}")
        sources = self.starmap.sources(scene_or_features, traj, self.program.required_atoms, history=history)
        missing = [a for a in self.program.required_atoms if a not in sources]
        if missing:
            raise ScorerError(f"the StaR Map returned no values for atoms {missing}; the program needs them")
        return sources

    def _evaluate(self, sources: Mapping[str, Any], shape: tuple[int, ...]) -> torch.Tensor:
        """P(C) of the program's target as a float64 CPU tensor of ``shape``."""
        p = torch.as_tensor(_as_numpy(self.program.evaluate(sources, self.target)), dtype=torch.float64)
        if p.ndim == 0:  # a program whose target does not depend on any atom
            p = p.expand(shape)
        if tuple(p.shape) != shape:
            raise ScorerError(
                f"Expected the program to give P(C) of shape {list(shape)} but got {tuple(p.shape)}"
            )
        return p

    def point_probability(
        self, scene_or_features: Any, trajectories: Any, history: Any = None
    ) -> torch.Tensor:
        """P(C | x_t) ``[K, T]`` (float64, CPU) for one scene's candidates ``[K, T, 2]``."""
        sources = self._sources(scene_or_features, trajectories, history)
        return self._evaluate(sources, tuple(trajectories.shape[:2]))

    def forecast_sources(self, scenes: Sequence[Any], forecast: Forecast) -> list[dict[str, Any]]:
        """Per scene, the source values ``[K, T]`` :meth:`score` evaluates the program on (the agent
        selection applied to the forecast's other agents, the StaR Map run on each scene)."""
        if len(scenes) != forecast.batch_size:
            raise ScorerError(
                f"Expected one scene per forecast row ({forecast.batch_size}) but got {len(scenes)} scenes"
            )
        if forecast.other_agents is not None and self.agent_selection is not None:
            forecast = replace(forecast, other_agents=select_other_agents(
                forecast.other_agents, forecast.trajectories, forecast.probabilities, self.agent_selection))
        per_scene = []
        for b, scene in enumerate(scenes):
            sid = str(getattr(scene, "scenario_id", forecast.scenario_id[b]))
            if sid != str(forecast.scenario_id[b]):
                raise ScorerError(
                    f"scene {b} is scenario {sid!r} but forecast row {b} is {forecast.scenario_id[b]!r}"
                )
            features = scene
            if forecast.other_agents is not None and hasattr(scene, "static_map"):
                features = self.scene_features(scene, forecast, b)
            per_scene.append(self._sources(features, forecast.trajectories[b]))
        return per_scene

    def score(self, scenes: Sequence[Any], forecast: Forecast, w: Any = None) -> Scores:
        """TraCS scores for a batch; ``scenes[b]`` must be the scene of ``forecast.scenario_id[b]``.

        The StaR Map runs per scene (each has its own map); the compiled program is
        evaluated once for all ``B x K x T`` states of the batch.

        Args:
            scenes: one loaded scene (or ``SceneFeatures``) per forecast row.
            forecast: the backbone's batch (trajectories in the global frame).
            w: fusion weight, scalar or ``[B]``; None skips the fusion.
        """
        per_scene = self.forecast_sources(scenes, forecast)
        b, k, t = forecast.trajectories.shape[:3]
        point = self._evaluate(_stack_sources(per_scene), (b, k, t)).to(forecast.trajectories.device)
        symbolic = trajectory_scores(point, eps=self.eps)
        if w is None:
            return Scores(point, symbolic)
        p_neural = forecast.probabilities.detach().to(torch.float64)
        weight = torch.as_tensor(w, dtype=torch.float64, device=point.device)
        weight = weight.expand(forecast.batch_size) if weight.ndim == 0 else weight.reshape(-1)
        fused = fuse(p_neural, symbolic, weight, on_unnormalized="renormalize")
        return Scores(point, symbolic, fused, weight)


def _as_numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def _stack_sources(per_scene: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per-scene ``[K, T]`` source values stacked to ``[B, K, T]`` (Normal: mean and std)."""
    out: dict[str, Any] = {}
    for key, first in per_scene[0].items():
        if isinstance(first, Normal):
            out[key] = Normal(
                np.stack([_as_numpy(s[key].mean) for s in per_scene]),
                np.stack([_as_numpy(s[key].std) for s in per_scene]),
            )
        else:
            out[key] = np.stack([_as_numpy(s[key]) for s in per_scene])
    return out
