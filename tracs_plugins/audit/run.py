"""Score every focal agent's recorded future with rule programs: is the benchmark's behaviour compliant?

TraCS only measures what it claims if compliant agents are judged compliant by the rule
programs. The audit takes the ground-truth future of each focal agent as the one candidate
(K = 1), runs it through the StaR Map as the callback would (same settings, same eps), and
evaluates each program's target and every intermediate atom (:mod:`.components`) at every
future state. Per (scenario, program, component) it keeps the eq. 3 score before the
normalisation over modes, i.e. the geometric mean of the clamped P(C) over the states (a
trajectory whose states all have P = 0.5 scores 0.5), the least compliant state and its step.

Other agents: by default their **recorded** futures (the audit checks recorded behaviour,
so interaction relations read where the others really were); ``others="extrapolate"`` uses
the StaR Map's constant-velocity extrapolation, as scoring a backbone without other-agent
predictions does (:mod:`tracs_plugins.recorded_agents`).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from tracs_plugins.audit.components import AuditProgram, audit_programs
from tracs_plugins.constants import AV2_HISTORY_STEPS
from tracs_plugins.errors import TracsError
from tracs_plugins.recorded_agents import ABSENT_OFFSET_M, truth_other_agents
from tracs_plugins.scoring import DEFAULT_EPS, trajectory_compliance
from tracs_plugins.sources import Normal

__all__ = ["ABSENT_OFFSET_M", "AuditError", "AuditResult", "COMPLIANT_FROM", "find_scenarios", "load_labels",
           "truth_other_agents",
           "run_audit", "compliance_scores"]

logger = logging.getLogger(__name__)

#: A ground-truth trajectory counts as judged compliant when its score is at least this.
COMPLIANT_FROM = 0.5
Others = Literal["truth", "extrapolate"]


class AuditError(TracsError, ValueError):
    """A data root without scenarios, a split that is not there, a scenario without a future."""


def compliance_scores(point_probability: np.ndarray, eps: float = DEFAULT_EPS) -> np.ndarray:
    """``[S, T]`` P(C) of one candidate per scenario -> ``[S]`` eq. 3's score before the normalisation over
    modes (:func:`tracs_plugins.scoring.trajectory_compliance`, the callback's eq. 3 code path)."""
    point = np.asarray(point_probability, dtype=np.float64)
    return trajectory_compliance(point.reshape(-1, 1, point.shape[-1]), eps).reshape(point.shape[:-1])


# ---------------------------------------------------------------- the data
def _is_scenario(folder: Path) -> bool:
    return (folder / f"scenario_{folder.name}.parquet").is_file()


def find_scenarios(root: str | Path, split: str | None = "test") -> list[Path]:
    """Scenario folders of ``root``: itself, ``root/<split>/*``, or ``root/*`` (a folder of scenarios)."""
    root = Path(root)
    if not root.is_dir():
        raise AuditError(f"{root}: no such data root (give an AV2-layout folder: <root>/<split>/<scenario_id>/)")
    if _is_scenario(root):
        return [root]
    candidates = [root / split] if split else []
    candidates.append(root)
    for base in candidates:
        if base.is_dir():
            found = sorted(d for d in base.iterdir() if d.is_dir() and _is_scenario(d))
            if found:
                return found
    where = f"{root / split} or {root}" if split else str(root)
    raise AuditError(f"no scenario folders (<id>/scenario_<id>.parquet) under {where}; pass the data root and "
                     "--split, or a folder of scenario folders")


def load_labels(root: str | Path) -> dict[str, dict[str, Any]] | None:
    """The simulator's per-scenario labels (``manifest.json`` of ``tracs sim generate``), or None."""
    from tracs_plugins.sim.dataset import MANIFEST_NAME

    for base in (Path(root), Path(root).parent):
        path = base / MANIFEST_NAME
        if path.is_file():
            try:
                scenarios = json.loads(path.read_text(encoding="utf-8")).get("scenarios")
            except json.JSONDecodeError as exc:
                raise AuditError(f"{path}: not JSON ({exc}); regenerate it with `tracs sim generate`") from None
            if isinstance(scenarios, Mapping):
                return {str(k): dict(v) for k, v in scenarios.items()}
    return None


def label_of(entry: Mapping[str, Any] | None) -> tuple[str, list[str]]:
    """(``"compliant"`` / ``"violating"`` / ``"unlabelled"``, the kinds) of one manifest entry.

    Violating: an injected focal violation or one the simulator's own checker observed.
    """
    if entry is None:
        return "unlabelled", []
    kinds = [str(entry["focal_violation"])] if entry.get("focal_violation") else []
    kinds += [str(k) for k in entry.get("focal_observed") or [] if str(k) not in kinds]
    return ("violating" if kinds else "compliant"), kinds


# ---------------------------------------------------------------- the result
@dataclass
class AuditResult:
    """Everything one audit computed (arrays over scenarios S, future steps T).

    Attributes:
        scenario_ids, scenario_dirs, agent_class: per scenario.
        labels, kinds: the simulator's label per scenario and its violation kinds.
        future_kinds: the kinds the simulator's checker observed within the scored future
            (``focal_observed_future``; empty lists for data sets written before it).
        programs: the audited programs, in order.
        point: ``{program: {component: [S, T] P(C)}}``.
        sources: atom key -> ``[S, T]`` values the StaR Map gave (Density: its mean).
        settings: rules, StaR Map settings, eps, history steps, other agents, split, root.
    """

    scenario_ids: list[str]
    scenario_dirs: list[str]
    agent_class: list[str]
    labels: list[str]
    kinds: list[list[str]]
    programs: list[AuditProgram]
    point: dict[str, dict[str, np.ndarray]]
    sources: dict[str, np.ndarray]
    settings: dict[str, Any] = field(default_factory=dict)
    future_kinds: list[list[str]] = field(default_factory=list)

    @property
    def eps(self) -> float:
        return float(self.settings.get("eps", DEFAULT_EPS))

    def scores(self, program: str, component: str | None = None) -> np.ndarray:
        """``[S]`` compliance scores of a program's target (or one component)."""
        prog = self.program(program)
        return compliance_scores(self.point[program][component or prog.target], self.eps)

    def program(self, name: str) -> AuditProgram:
        for p in self.programs:
            if p.name == name:
                return p
        raise KeyError(f"no audited program {name!r}; audited: {[p.name for p in self.programs]}")

    def rows(self) -> Iterator[dict[str, Any]]:
        """One record per (scenario, program, component): score, least P(C), its step, judged."""
        for prog in self.programs:
            for comp in prog.components:
                point = self.point[prog.name][comp]
                score = compliance_scores(point, self.eps)
                worst = point.argmin(axis=1)
                for s, sid in enumerate(self.scenario_ids):
                    yield {"scenario_id": sid, "agent_class": self.agent_class[s], "label": self.labels[s],
                           "kinds": ";".join(self.kinds[s]), "program": prog.name, "component": comp,
                           "is_target": comp == prog.target, "score": float(score[s]),
                           "min_p": float(point[s, worst[s]]), "worst_step": int(worst[s]),
                           "judged": "compliant" if score[s] >= COMPLIANT_FROM else "non-compliant"}


# ---------------------------------------------------------------- the run
def _stack(per_scene: Sequence[Mapping[str, Any]], steps: int) -> dict[str, Any]:
    """Per-scene ``[1, T]`` source values (scalars broadcast) -> ``[S, 1, T]`` (Normal: mean and std)."""
    def rows(values: list[Any]) -> np.ndarray:
        return np.stack([np.broadcast_to(np.asarray(v, dtype=np.float64), (1, steps)) for v in values])

    out: dict[str, Any] = {}
    for key, first in per_scene[0].items():
        if isinstance(first, Normal):
            out[key] = Normal(rows([s[key].mean for s in per_scene]), rows([s[key].std for s in per_scene]))
        else:
            out[key] = rows([s[key] for s in per_scene])
    return out


def run_audit(rules: str | Sequence[str], root: str | Path, split: str | None = "test",
              starmap: Any = None, eps: float = DEFAULT_EPS, num_history_steps: int = AV2_HISTORY_STEPS,
              others: Others = "truth", limit: int | None = None, agent_selection: Any = None,
              progress: Callable[[Iterator[Any], int], Iterator[Any]] | None = None) -> AuditResult:
    """Audit ``rules`` on the recorded futures of ``root``'s scenarios (see the module doc).

    Args:
        rules: rule files / shipped names (a comma-separated string or a list).
        root: a data root (``<root>/<split>/<id>/``), a folder of scenario folders, or one.
        starmap: StaR Map settings (a ``StarMapConfig`` or a mapping; None: the defaults).
        eps: eq. 3's clamp, as the callback's.
        others: ``"truth"`` (recorded futures) or ``"extrapolate"`` (constant velocity).
        agent_selection: an :class:`~tracs_plugins.other_agents.AgentSelection` applied to the
            recorded futures (``others="truth"``) as the callback applies it to a backbone's
            other-agent predictions (e.g. the authors' filter: only agents moving faster than
            0.25 m/s, within 25 m of the focal future, at most 15); None: every agent.
        limit: audit only the first ``limit`` scenarios.
        progress: wraps the scenario iterator (e.g. rich's ``track``).
    """
    from tracs_plugins.scene import load_scene
    from tracs_plugins.scorer import TraCSScorer

    if others not in ("truth", "extrapolate"):
        raise AuditError(f"Expected `others` to be 'truth' or 'extrapolate' but got {others!r}")
    programs = audit_programs(rules if isinstance(rules, str) else list(rules))
    folders = find_scenarios(root, split)[: limit or None]
    labels = load_labels(root) or {}
    atoms: dict[str, Any] = {}
    for prog in programs:
        atoms.update(prog.program.required_atoms)
    scorer = TraCSScorer(programs[0].program, starmap=starmap, eps=eps)
    per_scene, ids, dirs, classes, label, kinds = [], [], [], [], [], []
    future_kinds: list[list[str]] = []
    first_future = np.zeros((0, 2))
    iterator: Iterator[Path] = iter(folders)
    if progress is not None:
        iterator = progress(iterator, len(folders))
    for folder in iterator:
        scene = load_scene(folder, num_history_steps)
        future = np.asarray(scene.focal_future, dtype=np.float64)
        if future.size == 0 or not np.isfinite(future).all():
            raise AuditError(f"{folder}: the focal track has no complete recorded future (a test-split scenario?); "
                             "the audit scores recorded futures: use a train or val split")
        if per_scene and len(future) != len(first_future):
            raise AuditError(f"{folder}: the focal future has {len(future)} steps but {dirs[0]} has "
                             f"{len(first_future)}; audit one data set (one time axis) at a time")
        first_future = future if not per_scene else first_future
        other = truth_other_agents(scene) if others == "truth" else None
        if other is not None and agent_selection is not None:
            other = _selected(other, future, agent_selection)
        features = scorer.scene_features(scene) if other is None else _features_with(scorer, scene, other)
        per_scene.append(scorer.starmap.sources(features, future[None], atoms))
        ids.append(str(scene.scenario_id))
        dirs.append(str(folder))
        classes.append(scene.focal_class or "other")
        entry = labels.get(str(scene.scenario_id)) if labels else None
        lab, kind = label_of(entry) if labels else ("unlabelled", [])
        label.append(lab)
        kinds.append(kind)
        future_kinds.append([str(k) for k in (entry or {}).get("focal_observed_future") or []])
    if not per_scene:
        raise AuditError(f"no scenarios to audit under {root}")
    sources = _stack(per_scene, len(first_future))
    point = {prog.name: {comp: np.asarray(prog.program.evaluate(sources, comp), dtype=np.float64)[:, 0]
                         for comp in prog.components} for prog in programs}
    flat = {k: (np.asarray(v.mean)[:, 0] if isinstance(v, Normal) else np.asarray(v)[:, 0]) for k, v in sources.items()}
    settings = {"rules": [p.path for p in programs], "root": str(root), "split": split, "eps": float(eps),
                "starmap": None if scorer.starmap_config is None else scorer.starmap_config.to_dict(),
                "num_history_steps": int(num_history_steps), "others": others, "labelled": bool(labels),
                "agent_selection": None if agent_selection is None else asdict(agent_selection)}
    return AuditResult(ids, dirs, classes, label, kinds, programs, point, flat, settings, future_kinds)


def _selected(other: Any, future: np.ndarray, selection: Any) -> Any:
    """``other`` filtered by ``selection`` against the recorded focal future (the one candidate)."""
    import torch

    from tracs_plugins.other_agents import select_other_agents

    candidate = torch.from_numpy(np.asarray(future, dtype=np.float64)[None, None])
    return select_other_agents(other, candidate, torch.ones((1, 1), dtype=torch.float64), selection)


def _features_with(scorer: Any, scene: Any, other: Any) -> Any:
    from tracs_plugins.starmap import SceneFeatures

    return SceneFeatures.from_scene(scene, scorer.starmap_config, other_agents=other, batch_index=0)
