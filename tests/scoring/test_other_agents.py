"""The authors' selection of other agents' predicted futures (moving, within 25 m, at most 15)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tracs_plugins.contracts import Forecast, OtherAgentsForecast
from tracs_plugins.other_agents import AgentSelection, most_probable_others, select_other_agents
from tracs_plugins.scene import load_scene
from tracs_plugins.scorer import TraCSScorer

T = 60


def _line(start: tuple[float, float], speed: float, heading: float = 0.0) -> np.ndarray:
    s = np.arange(1, T + 1) * 0.1 * speed
    return np.asarray(start) + s[:, None] * np.array([np.cos(heading), np.sin(heading)])


def _authors_numpy(pos: np.ndarray, valid: np.ndarray, focal: np.ndarray, min_speed=0.25, max_dist=25.0,
                   top=15) -> np.ndarray:
    """The selection written out per agent, as the authors' loader describes it."""
    keep = np.zeros(valid.shape, dtype=bool)
    for b in range(pos.shape[0]):
        dists = {}
        for a in range(pos.shape[1]):
            if not valid[b, a]:
                continue
            path = pos[b, a]
            speed = np.sqrt((np.diff(path, axis=0) ** 2).sum(-1)).sum() / (len(path) * 0.1)
            d = float(np.sqrt(((path - focal[b]) ** 2).sum(-1)).min())
            if speed > min_speed and d <= max_dist:
                dists[a] = d
        for a in sorted(dists, key=lambda i: dists[i])[:top]:
            keep[b, a] = True
    return keep


def test_hand_cases() -> None:
    focal = _line((0.0, 0.0), 10.0)
    agents = [
        _line((0.0, 5.0), 10.0),          # 0 moving, 5 m away: kept
        _line((0.0, 5.0), 0.0),           # 1 standing: dropped
        _line((0.0, 30.0), 10.0),         # 2 moving, 30 m away: dropped
        _line((0.0, 25.0), 10.0),         # 3 exactly 25 m: kept (inclusive)
        _line((0.0, -3.0), 0.25 * T / (T - 1)),  # 4 path length / (T dt) == 0.25 exactly: dropped (strict)
        _line((0.0, -3.0), 10.0),         # 5 moving but marked invalid: stays dropped
    ]
    pos = torch.from_numpy(np.stack(agents))[None]
    valid = torch.tensor([[True] * 5 + [False]])
    others = OtherAgentsForecast(pos, valid, torch.zeros(1, 6, dtype=torch.long))
    traj = torch.from_numpy(np.stack([focal] * 6))[None]
    prob = torch.full((1, 6), 1 / 6)
    got = select_other_agents(others, traj, prob)
    assert got.valid.tolist() == [[True, False, False, True, False, False]]
    assert got.positions is others.positions and others.valid.tolist() == valid.tolist()  # input untouched
    np.testing.assert_array_equal(got.valid.numpy(), _authors_numpy(pos.numpy(), valid.numpy(), focal[None]))


def test_at_most_fifteen_nearest_and_focal_mode() -> None:
    focal = _line((0.0, 0.0), 8.0)
    agents = [_line((0.0, 1.0 + i), 8.0) for i in range(20)][::-1]  # farthest first
    pos = torch.from_numpy(np.stack(agents))[None]
    others = OtherAgentsForecast(pos, torch.ones(1, 20, dtype=torch.bool), torch.zeros(1, 20, dtype=torch.long))
    traj = torch.from_numpy(np.stack([focal] * 6))[None].clone()
    prob = torch.tensor([[0.5, 0.1, 0.1, 0.1, 0.1, 0.1]])
    got = select_other_agents(others, traj, prob)
    assert got.valid.sum() == 15 and got.valid[0, 5:].all()  # the 15 nearest (the last 15 slots)
    assert select_other_agents(others, traj, prob, AgentSelection(max_agents=None)).valid.all()
    # the reference path: most probable mode (0) vs the last mode (moved 100 m away)
    traj[0, 5] += 100.0
    assert select_other_agents(others, traj, prob).valid.sum() == 15
    assert select_other_agents(others, traj, prob, AgentSelection(focal_mode="last")).valid.sum() == 0
    with pytest.raises(ValueError, match="focal_mode"):
        AgentSelection(focal_mode="first")


@pytest.mark.parametrize("seed", range(4))
def test_random_against_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b, a = 3, 25
    start = rng.uniform(-40, 40, size=(b, a, 1, 2))
    vel = rng.normal(size=(b, a, 1, 2)) * rng.choice([0.0, 0.1, 3.0], size=(b, a, 1, 1))
    pos = start + vel * np.arange(1, T + 1)[None, None, :, None] * 0.1
    valid = rng.random((b, a)) > 0.1
    focal = rng.normal(size=(b, 6, T, 2)).cumsum(axis=2)
    prob = rng.dirichlet(np.ones(6), size=b)
    others = OtherAgentsForecast(torch.from_numpy(pos), torch.from_numpy(valid), torch.zeros(b, a, dtype=torch.long))
    got = select_other_agents(others, torch.from_numpy(focal), torch.from_numpy(prob))
    ref_path = focal[np.arange(b), prob.argmax(-1)]
    np.testing.assert_array_equal(got.valid.numpy(), _authors_numpy(pos, valid, ref_path))


def test_most_probable_mode_per_agent() -> None:
    pos = torch.arange(2 * 3 * 4 * 5 * 2, dtype=torch.float64).reshape(2, 3, 4, 5, 2)
    prob = torch.rand(2, 3, 4)
    out = most_probable_others(pos, prob, torch.ones(2, 3, dtype=torch.bool), torch.zeros(2, 3, dtype=torch.long))
    best = prob.argmax(-1)
    for i in range(2):
        for j in range(3):
            torch.testing.assert_close(out.positions[i, j], pos[i, j, best[i, j]])
    with pytest.raises(ValueError, match="positions"):
        most_probable_others(pos[0], prob, torch.ones(2, 3), torch.zeros(2, 3))


def test_scorer_option_equals_scoring_the_selected_agents(synthetic_root: Path) -> None:
    scenes = [load_scene(d) for d in sorted((synthetic_root / "test").iterdir())]
    scene = next(sc for sc in scenes if sc.focal_class == "vehicle")
    fut = torch.from_numpy(np.nan_to_num(scene.focal_future))
    traj = torch.stack([fut + 0.3 * k for k in range(6)])[None]
    prob = torch.full((1, 6), 1 / 6)
    near = fut + torch.tensor([0.0, 9.0])  # a moving vehicle 9 m beside the focal agent
    standing = fut[:1].expand(T, 2) + torch.tensor([0.0, 2.5])  # a standing one, 2.5 m away at first
    far = fut + torch.tensor([0.0, 60.0])
    pos = torch.stack([near, standing, far])[None]
    others = OtherAgentsForecast(pos, torch.ones(1, 3, dtype=torch.bool), torch.zeros(1, 3, dtype=torch.long))

    def forecast(oa: OtherAgentsForecast) -> Forecast:
        return Forecast([scene.scenario_id], ["focal"], torch.tensor([0]), traj, prob, torch.zeros(1, 1),
                        torch.zeros(1, 1), other_agents=oa)

    chosen = AgentSelection()
    with_sel = TraCSScorer("all", agent_selection=chosen).score([scene], forecast(others), w=1.0)
    kept = OtherAgentsForecast(pos, torch.tensor([[True, False, False]]), others.agent_class)
    manual = TraCSScorer("all").score([scene], forecast(kept), w=1.0)
    every = TraCSScorer("all").score([scene], forecast(others), w=1.0)
    torch.testing.assert_close(with_sel.point_probability, manual.point_probability, atol=1e-12, rtol=0)
    assert not torch.allclose(with_sel.point_probability, every.point_probability)  # the standing one counted
    with pytest.raises(TypeError, match="agent_selection"):
        TraCSScorer("all", agent_selection={"min_speed": 1})  # type: ignore[arg-type]


def test_the_option_reaches_the_scoring_pool_and_the_callback() -> None:
    from tracs_plugins.lightning.callback import TraCSCallback
    from tracs_plugins.pipeline.scoring_pool import ScoringSpec, _make_scorer
    from tracs_plugins.resources import resolve_rules

    spec = ScoringSpec(resolve_rules("all"), agent_selection=AgentSelection(max_agents=5))
    assert _make_scorer(spec).agent_selection == AgentSelection(max_agents=5)
    assert _make_scorer(ScoringSpec(resolve_rules("all"))).agent_selection is None
    cb = TraCSCallback(rules="all", w=1.0, agent_selection={"max_distance": 10.0})
    assert cb.agent_selection == AgentSelection(max_distance=10.0)
    with pytest.raises(TypeError, match="agent_selection"):
        TraCSCallback(rules="all", w=1.0, agent_selection=3)  # type: ignore[arg-type]
