"""TraCSScorer wiring with stand-in program and StaR Map (the real ones: test_scorer_real.py)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch

from tracs_plugins.contracts import Forecast
from tracs_plugins.scorer import ScorerError, TraCSScorer
from tracs_plugins.scoring import fuse, trajectory_scores
from tracs_plugins.sources import Normal
from tracs_plugins.vocabulary import SourceKind


class StandInProgram:
    """P(C) = P(over road) * P(distance(crossing) > 2) * [speed < 50]."""

    required_atoms = {
        "over(drivable_area)": SourceKind.PROBABILITY,
        "distance(crossing)": SourceKind.DENSITY,
        "speed": SourceKind.NUMBER,
    }
    targets = ["ok"]

    def evaluate(self, sources, target=None):
        from scipy.stats import norm

        d = sources["distance(crossing)"]
        far = 1.0 - norm.cdf(2.0, loc=d.mean, scale=d.std)
        return sources["over(drivable_area)"] * far * (sources["speed"] < 50.0)


class StandInStarMap:
    """Relations as closed-form functions of the points (y: lateral offset from a road along x)."""

    config = None

    def __init__(self) -> None:
        self.calls = 0

    def sources(self, scene, trajectories, atoms, history=None):
        self.calls += 1
        xy = np.asarray(trajectories, dtype=np.float64)
        speed = np.linalg.norm(np.diff(xy, axis=1, prepend=xy[:, :1]), axis=-1) / 0.1 * 3.6
        return {
            "over(drivable_area)": 1.0 / (1.0 + np.exp(np.abs(xy[..., 1]) - 3.0)),
            "distance(crossing)": Normal(np.abs(xy[..., 0] - 20.0), np.full(xy.shape[:2], 0.5)),
            "speed": speed,
        }


@dataclass
class FakeScene:
    scenario_id: str


def make_forecast(b: int = 3, k: int = 6, t: int = 20) -> Forecast:
    g = torch.Generator().manual_seed(0)
    lateral = torch.linspace(-6, 6, k).view(1, k, 1).expand(b, k, t)
    along = torch.linspace(0, 30, t).view(1, 1, t).expand(b, k, t)
    traj = torch.stack([along, lateral + 0.1 * torch.randn(b, k, t, generator=g)], dim=-1)
    return Forecast(
        scenario_id=[f"s{i}" for i in range(b)],
        track_id=["focal"] * b,
        agent_class=torch.zeros(b, dtype=torch.long),
        trajectories=traj,
        probabilities=torch.softmax(torch.randn(b, k, generator=g), -1),
        focal_embedding=torch.zeros(b, 4),
        scene_embedding=torch.zeros(b, 4),
    )


def test_score_shapes_and_values() -> None:
    starmap = StandInStarMap()
    scorer = TraCSScorer(StandInProgram(), starmap=starmap, eps=1e-6)
    fc = make_forecast()
    scenes = [FakeScene(s) for s in fc.scenario_id]
    scores = scorer.score(scenes, fc)
    assert scores.point_probability.shape == (3, 6, 20) and scores.fused is None
    assert starmap.calls == 3
    want = np.stack(
        [StandInProgram().evaluate(starmap.sources(None, fc.trajectories[b].numpy(), None)) for b in range(3)]
    )
    np.testing.assert_allclose(scores.point_probability.numpy(), want, rtol=1e-12)
    torch.testing.assert_close(scores.symbolic, trajectory_scores(torch.from_numpy(want)))
    # modes near the road centre (|y| small) must score higher than the outermost ones
    assert bool((scores.symbolic[:, 2:4].min(-1).values > scores.symbolic[:, [0, 5]].max(-1).values).all())


def test_score_with_weight_fuses() -> None:
    scorer = TraCSScorer(StandInProgram(), starmap=StandInStarMap())
    fc = make_forecast()
    scenes = [FakeScene(s) for s in fc.scenario_id]
    w = torch.tensor([0.0, 1.0, 0.5])
    scores = scorer.score(scenes, fc, w=w)
    torch.testing.assert_close(scores.fused, fuse(fc.probabilities.double(), scores.symbolic, w.double()))
    torch.testing.assert_close(scores.fused[0], fc.probabilities[0].double())
    assert scorer.score(scenes, fc, w=1.0).weight.tolist() == [1.0, 1.0, 1.0]


def test_score_errors() -> None:
    fc = make_forecast()
    scorer = TraCSScorer(StandInProgram(), starmap=StandInStarMap())
    with pytest.raises(ScorerError, match="one scene per forecast row"):
        scorer.score([FakeScene("s0")], fc)
    with pytest.raises(ScorerError, match="scene 1 is scenario 'x'"):
        scorer.score([FakeScene("s0"), FakeScene("x"), FakeScene("s2")], fc)

    class Lossy(StandInStarMap):
        def sources(self, scene, trajectories, atoms, history=None):
            out = super().sources(scene, trajectories, atoms, history)
            del out["speed"]
            return out

    with pytest.raises(ScorerError, match=r"no values for atoms \['speed'\]"):
        TraCSScorer(StandInProgram(), starmap=Lossy()).score([FakeScene(s) for s in fc.scenario_id], fc)
    with pytest.raises(ValueError, match="Expected `target` to be one of"):
        TraCSScorer(StandInProgram(), starmap=StandInStarMap(), target="nope")
    with pytest.raises(TypeError, match="Expected `rules`"):
        TraCSScorer(42, starmap=StandInStarMap())
    with pytest.raises(ValueError, match="Expected `eps`"):
        TraCSScorer(StandInProgram(), starmap=StandInStarMap(), eps=0)
