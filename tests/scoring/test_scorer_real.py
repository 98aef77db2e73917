"""TraCSScorer end to end on the real AV2 scenario: paper rules (all.resin) + StaR Map."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tracs_plugins.contracts import Forecast
from tracs_plugins.scorer import TraCSScorer

RULES = Path(__file__).resolve().parents[2] / "tracs_plugins" / "resources" / "rules" / "all.resin"


@pytest.fixture(scope="module")
def scorer() -> TraCSScorer:
    return TraCSScorer(RULES)


def nearest_vehicle(scene) -> np.ndarray:
    """Position of the other vehicle closest to the focal agent at the last observed step."""
    last_step = scene.num_history_steps - 1
    focal = scene.focal_history[-1]
    best, best_d = None, np.inf
    for track in scene.scenario.tracks:
        if track.track_id == scene.scenario.focal_track_id or track.object_type.value != "vehicle":
            continue
        for state in track.object_states:
            if int(state.timestep) == last_step:
                d = float(np.linalg.norm(np.asarray(state.position) - focal))
                if d < best_d:
                    best, best_d = np.asarray(state.position, dtype=np.float64), d
    assert best is not None, "the shared scenario has other vehicles at the last observed step"
    return best


def real_forecast(scene) -> Forecast:
    t = scene.num_future_steps
    gt = np.asarray(scene.focal_future, dtype=np.float64)
    last = scene.focal_history[-1]
    on_vehicle = np.repeat(nearest_vehicle(scene)[None], t, axis=0)  # sits inside another vehicle
    straight = last + np.arange(1, t + 1)[:, None] * np.array([0.5, 0.0])
    modes = np.stack([gt, gt + [3.0, 0.0], gt + [0.0, 3.0], straight, on_vehicle, gt + [-2.0, 1.0]])
    return Forecast(
        scenario_id=[scene.scenario_id],
        track_id=[scene.scenario.focal_track_id],
        agent_class=torch.tensor([0]),
        trajectories=torch.tensor(modes[None], dtype=torch.float32),
        probabilities=torch.full((1, 6), 1.0 / 6),
        focal_embedding=torch.zeros(1, 4),
        scene_embedding=torch.zeros(1, 4),
    )


def test_real_scene_scores(scorer: TraCSScorer, real_scene) -> None:
    fc = real_forecast(real_scene)
    scores = scorer.score([real_scene], fc, w=1.0)
    t = real_scene.num_future_steps
    assert scores.point_probability.shape == (1, 6, t) and scores.symbolic.shape == (1, 6)
    p = scores.point_probability
    assert bool(((p >= 0) & (p <= 1)).all()) and torch.isfinite(scores.symbolic).all()
    torch.testing.assert_close(scores.symbolic.sum(-1), torch.ones(1, dtype=torch.float64))
    # the paper's safety-distance rule: a mode inside another vehicle is the least compliant
    assert int(scores.symbolic[0].argmin()) == 4
    assert float(p[0, 4].max()) < 0.5
    # uniform backbone and w = 1: the fused distribution is the symbolic one
    torch.testing.assert_close(scores.fused, scores.symbolic)
    # per-scene API and determinism (seeded StaR Map samples)
    torch.testing.assert_close(scorer.point_probability(real_scene, fc.trajectories[0]), p[0])
    torch.testing.assert_close(scorer.score([real_scene], fc).point_probability, p)


def test_several_rule_files_and_batch_rows_are_independent(real_scene) -> None:
    files = [RULES.parent / "vehicles.resin", RULES.parent / "safety_distances.resin"]
    scorer = TraCSScorer(files)
    one = real_forecast(real_scene)
    two = Forecast(
        scenario_id=one.scenario_id * 2,
        track_id=one.track_id * 2,
        agent_class=one.agent_class.repeat(2),
        trajectories=torch.cat([one.trajectories, one.trajectories.flip(1)]),
        probabilities=one.probabilities.repeat(2, 1),
        focal_embedding=one.focal_embedding.repeat(2, 1),
        scene_embedding=one.scene_embedding.repeat(2, 1),
    )
    scores = scorer.score([real_scene, real_scene], two, w=torch.tensor([0.0, 1.0]))
    torch.testing.assert_close(scores.point_probability[1], scores.point_probability[0].flip(0))
    torch.testing.assert_close(scores.fused[0], two.probabilities[0].double())


def test_starmap_settings_as_mapping_and_other_agents(real_scene) -> None:
    from tracs_plugins.contracts import OtherAgentsForecast

    scorer = TraCSScorer(RULES, starmap={"num_samples": 8, "seed": 3})
    assert scorer.starmap_config.num_samples == 8
    with pytest.raises(ValueError, match="unknown key 'num_sample'; did you mean 'num_samples'"):
        TraCSScorer(RULES, starmap={"num_sample": 1})
    with pytest.raises(ValueError, match="'num_samples': expected int, got many"):
        TraCSScorer(RULES, starmap={"num_samples": "many"})
    fc = real_forecast(real_scene)
    t = real_scene.num_future_steps
    # one predicted other vehicle sitting on mode 1's path: mode 1 must lose compliance
    fc.other_agents = OtherAgentsForecast(
        positions=fc.trajectories[:, 1:2].clone(),
        valid=torch.ones(1, 1, dtype=torch.bool),
        agent_class=torch.zeros(1, 1, dtype=torch.long),
    )
    with_agent = scorer.score([real_scene], fc).point_probability
    assert with_agent.shape == (1, 6, t)
    assert float(with_agent[0, 1].mean()) < 0.5
