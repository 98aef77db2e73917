"""Why a trajectory scored as it did: the states and atoms that decided its TraCS score.

A mode's score is eq. 3 over its states, ``exp(mean_t log max(P(C | x_t), eps))`` before the
normalisation over modes, so it is decided by its least compliant states: each state takes a
share ``log max(P_t, eps) / sum_t log max(P_t, eps)`` of the log deficit. For the
``states`` lowest-P states this module reports, from the very source values the pipeline
scored (:meth:`TraCSScorer.forecast_sources`, checked against :meth:`TraCSScorer.score`'s P):

* the **most probable violation**: the most probable assignment of the target's uncertain
  atoms that makes the target false (:func:`~tracs_plugins.resin.semirings.most_probable`),
  reported where it differs from the most probable compliant assignment (the facts that
  separate the two worlds; ``violation`` / ``compliant``), each with its StaR Map value;
* the **critical changes**: the single facts that, if certain, flip the verdict
  ``P(C) >= 0.5`` (:func:`~tracs_plugins.resin.semirings.critical_atoms`), as
  ``(fact, P(C) if it were certain, P(fact) now)``, the most probable facts first.

Subjects: the focal agent's recorded future (K = 1; other agents' recorded futures with the
audit's agent selection, as ``tracs rules audit`` scores it) and, with a prediction cache,
each of the backbone's K modes (the cache's other-agent predictions where it has them).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.errors import TracsError
from tracs_plugins.scoring import DEFAULT_EPS, trajectory_compliance
from tracs_plugins.sources import Normal

__all__ = ["ExplainError", "StateExplanation", "ModeExplanation", "ScenarioExplanation", "explain_trajectories",
           "explain_scenario", "VERDICT_FROM"]

#: The verdict whose flips are reported: a state is judged compliant when P(C) >= this.
VERDICT_FROM = 0.5


class ExplainError(TracsError, ValueError):
    """A scenario without a recorded future or not in the cache, or a cache that does not fit."""


@dataclass
class StateExplanation:
    """One decisive state of a mode (``step`` 1-based, as the case study counts them)."""

    step: int
    time_s: float
    p: float
    share: float
    atoms: dict[str, str]
    violation_p: float
    violation: list[str]
    compliant_p: float
    compliant: list[str]
    critical: list[tuple[str, float, float]]


@dataclass
class ModeExplanation:
    """One scored trajectory: the recorded future (``mode`` 0) or a backbone mode (1..K)."""

    mode: int
    label: str
    compliance: float
    min_p: float
    score: float | None = None
    p_base: float | None = None
    states: list[StateExplanation] = field(default_factory=list)


@dataclass
class ScenarioExplanation:
    scenario_id: str
    agent_class: str
    target: str
    settings: dict[str, Any]
    modes: list[ModeExplanation]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _value_text(value: Any, index: tuple[int, ...]) -> str:
    """The StaR Map's value of an atom at one state (``value`` already of the states' shape)."""
    if isinstance(value, Normal):
        return f"N({float(value.mean[index]):.3g}, {float(value.std[index]):.3g})"
    return f"{float(value[index]):.3g}"


def explain_trajectories(program: Any, sources: Mapping[str, Any], point: np.ndarray, eps: float = DEFAULT_EPS,
                         target: str | None = None, states: int = 3, critical: int = 5, dt: float = 0.1,
                         labels: Sequence[str] | None = None, scores: Sequence[float] | None = None,
                         p_base: Sequence[float] | None = None, first_mode: int = 1) -> list[ModeExplanation]:
    """Explanations of ``K`` trajectories from their ``[K, T]`` sources and P(C) ``point``.

    All ``K x T`` states go through the max-product and critical passes at once (array
    operations over the states); only the reporting picks the decisive ones.
    """
    from tracs_plugins.resin.semirings import critical_atoms, describe_value, most_probable

    point = np.asarray(point, dtype=np.float64)
    k, t = point.shape
    shaped = {key: (Normal(np.broadcast_to(np.asarray(v.mean, dtype=np.float64), (k, t)),
                           np.broadcast_to(np.asarray(v.std, dtype=np.float64), (k, t)))
                    if isinstance(v, Normal) else np.broadcast_to(np.asarray(v, dtype=np.float64), (k, t)))
              for key, v in sources.items()}
    violation = most_probable(program, shaped, target, value=False)
    compliant = most_probable(program, shaped, target, value=True)
    flips = critical_atoms(program, shaped, target, threshold=VERDICT_FROM)
    compliance = trajectory_compliance(point[None], eps)[0]
    deficit = -np.log(np.clip(point, eps, 1.0))

    flip_keys = [var.key for var in flips.variables]

    def facts(mpe: Any, other: Any, idx: tuple[int, int]) -> list[str]:
        """``mpe``'s facts at one state that ``other`` (same support) assigns differently, with their values;
        where ``other`` is impossible, the facts of the atoms whose change would flip the verdict."""
        out = []
        impossible = other.probability[idx] <= 0.0
        for j, var in enumerate(mpe.variables):
            value = int(mpe.assignment[(j, *idx)])
            if value < 0:
                continue
            if impossible:
                k = flip_keys.index(var.key) if var.key in flip_keys else -1
                if k < 0 or not flips.flips[(k, slice(None), *idx)].any():
                    continue
            elif value == int(other.assignment[(j, *idx)]):
                continue
            text = describe_value(program, var, value)
            if var.role != "clause" and var.key in shaped:
                text += f" [{_value_text(shaped[var.key], idx)}]"
            out.append(text)
        return out

    out = []
    for m in range(k):
        total = float(deficit[m].sum())
        order = np.argsort(point[m], kind="stable")[:states]
        rows = []
        for s in order.tolist():
            idx = (m, s)
            atoms = {var.key: _value_text(shaped[var.key], idx) for var in violation.variables
                     if var.role != "clause" and var.key in shaped}
            rows.append(StateExplanation(
                step=s + 1, time_s=round((s + 1) * dt, 6), p=float(point[idx]),
                share=float(deficit[idx] / total) if total > 0 else 0.0, atoms=atoms,
                violation_p=float(violation.probability[idx]), violation=facts(violation, compliant, idx),
                compliant_p=float(compliant.probability[idx]), compliant=facts(compliant, violation, idx),
                critical=flips.describe(program, idx)[:critical]))
        out.append(ModeExplanation(
            mode=first_mode + m, label=labels[m] if labels else f"mode {first_mode + m}",
            compliance=float(compliance[m]), min_p=float(point[m].min()),
            score=None if scores is None else float(scores[m]), p_base=None if p_base is None else float(p_base[m]),
            states=rows))
    return out


def _score(scorer: Any, scene: Any, forecast: Any) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """(sources [K, T], P(C) [K, T], eq. 3 scores [K]) of one scene, by :meth:`TraCSScorer.score`'s own steps
    (its sources, its evaluation, eq. 3 on the result)."""
    from tracs_plugins.scoring import trajectory_scores

    sources = scorer.forecast_sources([scene], forecast)[0]
    k, t = forecast.trajectories.shape[1:3]
    point = scorer._evaluate(sources, (k, t)).double().numpy()
    return sources, point, np.asarray(trajectory_scores(point[None], eps=scorer.eps))[0]


def _forecast(scene: Any, trajectories: np.ndarray, probabilities: np.ndarray, other: Any = None) -> Any:
    import torch

    from tracs_plugins.contracts import Forecast

    traj = torch.from_numpy(np.asarray(trajectories, dtype=np.float64))[None]
    p = torch.from_numpy(np.asarray(probabilities, dtype=np.float64))[None]
    return Forecast([str(scene.scenario_id)], [str(scene.scenario.focal_track_id)], torch.tensor([-1]), traj, p,
                    torch.zeros(1, 1), torch.zeros(1, 1), other_agents=other)


def _cache_row(cache: str | Path, scenario_id: str) -> Any:
    from tracs_plugins.cache import load_cache

    cached = load_cache(cache)
    ids = [str(s) for s in cached.forecast.scenario_id]
    if scenario_id not in ids:
        raise ExplainError(f"{cache}: the prediction cache has no scenario {scenario_id!r} "
                           f"({len(ids)} scenarios, e.g. {', '.join(ids[:3])}); give the cache of this scenario's split")
    i = ids.index(scenario_id)
    return cached.forecast.rows(i, i + 1)


def explain_scenario(rules: str | Sequence[str], scenario_dir: str | Path, cache: str | Path | None = None,
                     starmap: Any = None, eps: float = DEFAULT_EPS, agent_selection: Any = None,
                     num_history_steps: int | None = None, others: str = "truth", states: int = 3,
                     critical: int = 5, recorded: bool = True, target: str | None = None) -> ScenarioExplanation:
    """Explain the recorded future of ``scenario_dir``'s focal agent and, with ``cache``, each of its K modes.

    Settings as :class:`~tracs_plugins.scorer.TraCSScorer`'s (give the run's to explain the run's scores).
    ``others``: the other agents of the recorded future, ``"truth"`` (recorded) or ``"extrapolate"``.
    """
    from tracs_plugins.cache import read_manifest
    from tracs_plugins.constants import AV2_DT, AV2_HISTORY_STEPS
    from tracs_plugins.recorded_agents import truth_other_agents
    from tracs_plugins.scene import load_scene
    from tracs_plugins.scorer import TraCSScorer

    folder = Path(scenario_dir)
    cache_history = 0 if cache is None else int(read_manifest(cache).get("num_history_steps") or 0)
    history = int(num_history_steps or cache_history or AV2_HISTORY_STEPS)
    scene = load_scene(folder, history)
    row = None if cache is None else _cache_row(cache, str(scene.scenario_id))
    rules_list = [r.strip() for r in rules.split(",")] if isinstance(rules, str) else list(rules)
    scorer = TraCSScorer(rules_list, starmap=starmap, eps=eps, agent_selection=agent_selection, target=target)
    target = scorer.program._target(scorer.target) if hasattr(scorer.program, "_target") else \
        (scorer.target or scorer.program.targets[0])
    dt = float(getattr(scorer.starmap_config, "dt", AV2_DT) or AV2_DT)
    modes: list[ModeExplanation] = []
    future = np.asarray(scene.focal_future, dtype=np.float64)
    if recorded and future.size and np.isfinite(future).all():
        other = truth_other_agents(scene) if others == "truth" else None
        sources, point, _ = _score(scorer, scene, _forecast(scene, future[None], np.ones(1), other))
        modes += explain_trajectories(scorer.program, sources, point, scorer.eps, scorer.target, states, critical, dt,
                                      labels=["recorded future"], first_mode=0)
    elif recorded and row is None:
        raise ExplainError(f"{folder}: the focal track has no complete recorded future (a test-split scenario?); "
                           "give a train/val scenario, or --cache DIR to explain the backbone's modes")
    if row is not None:
        trajectories = row.trajectories[0].detach().cpu().double().numpy()
        probabilities = row.probabilities[0].detach().cpu().double().numpy()
        other = None
        if row.other_agents is not None:
            from tracs_plugins.contracts import OtherAgentsForecast

            o = row.other_agents
            other = OtherAgentsForecast(o.positions.double(), o.valid, o.agent_class)
        forecast = _forecast(scene, trajectories, probabilities / probabilities.sum(), other)
        sources, point, symbolic = _score(scorer, scene, forecast)
        modes += explain_trajectories(scorer.program, sources, point, scorer.eps, scorer.target, states, critical, dt,
                                      scores=symbolic, p_base=probabilities)
    settings = {"rules": [str(r) for r in rules_list], "eps": scorer.eps, "others": others,
                "starmap": None if scorer.starmap_config is None else scorer.starmap_config.to_dict(),
                "agent_selection": None if agent_selection is None else asdict(agent_selection),
                "cache": None if cache is None else str(cache), "num_history_steps": history,
                "verdict": f"P(C) >= {VERDICT_FROM}"}
    return ScenarioExplanation(str(scene.scenario_id), str(scene.focal_class or "other"), target, settings, modes)


def explanation_frame(modes: Sequence[ModeExplanation]) -> Any:
    """One row per (mode, decisive state): the table the report's case study writes (``*_explain.csv``)."""
    import pandas as pd

    rows = [{"mode": m.mode, "label": m.label, "score": m.score, "compliance": m.compliance, "step": st.step,
             "time_s": st.time_s, "p": st.p, "share": st.share, "violation_p": st.violation_p,
             "violation": "; ".join(st.violation), "compliant_p": st.compliant_p, "compliant": "; ".join(st.compliant),
             "critical": "; ".join(f"{fact} ({p_fact:.2g}) -> {after:.3f}" for fact, after, p_fact in st.critical)}
            for m in modes for st in m.states]
    return pd.DataFrame(rows, columns=["mode", "label", "score", "compliance", "step", "time_s", "p", "share",
                                       "violation_p", "violation", "compliant_p", "compliant", "critical"])


def summary_lines(modes: Sequence[ModeExplanation], name: str = "τ") -> list[str]:
    """One sentence per mode: its least compliant state, what violates there and the change that would flip it."""
    out = []
    for m in modes:
        head = f"{name}{m.mode}" if m.mode else m.label
        score = f"TraCS score {m.score:.3f}, " if m.score is not None else ""
        if not m.states:
            out.append(f"{head}: {score}compliance {m.compliance:.3f}")
            continue
        st = m.states[0]
        line = f"{head}: {score}compliance {m.compliance:.3f}; least compliant at step {st.step} ({st.time_s:g} s), " \
               f"P(C) {st.p:.3f}"
        if st.violation:
            line += f"; most probable violation (P {st.violation_p:.3g}): {'; '.join(st.violation)}"
        if st.critical:
            fact, after, p_fact = st.critical[0]
            line += f"; if {fact} (now P {p_fact:.2g}): P(C) {after:.3f}"
        out.append(line)
    return out
