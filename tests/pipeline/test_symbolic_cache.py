"""TraCS scores for a cache: computed from the scenes once, then reused from symbolic_<key>.pt."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from tracs_plugins.cache import chunk_from_forecast, load_cache, write_chunk
from tracs_plugins.contracts import Forecast, GroundTruth
from tracs_plugins.pipeline import symbolic_cache as symbolic_mod
from tracs_plugins.pipeline.scoring_pool import ScoringPool, ScoringSpec
from tracs_plugins.pipeline.symbolic_cache import cached_symbolic, scene_dir, symbolic_cache_key
from tracs_plugins.trust.features import TrustInputError

RULES = Path(__file__).resolve().parents[2] / "tracs_plugins" / "resources" / "rules" / "all.resin"


def _fan(scene, k=6):
    """K constant-speed candidates fanning out from the focal agent's last observed state."""
    h = scene.focal_history
    v = (h[-1] - h[-2]) / 0.1
    t = np.arange(1, scene.num_future_steps + 1)[:, None] * 0.1
    out = []
    for a in np.linspace(-0.6, 0.6, k):
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        out.append(h[-1] + t * (rot @ v)[None])
    return torch.tensor(np.stack(out))[None].float()


def test_key_changes_with_rules_history_and_scenarios(tmp_path):
    a, b = tmp_path / "a.resin", tmp_path / "b.resin"
    a.write_text("x.\n")
    b.write_text("y.\n")
    spec_a, spec_b = ScoringSpec((str(a),)), ScoringSpec((str(b),))
    assert symbolic_cache_key(spec_a, ["s1"]) == symbolic_cache_key(ScoringSpec((str(a),)), ["s1"])
    assert symbolic_cache_key(spec_a, ["s1"]) != symbolic_cache_key(spec_b, ["s1"])
    assert symbolic_cache_key(spec_a, ["s1"]) != symbolic_cache_key(spec_a, ["s2"])
    assert symbolic_cache_key(spec_a, ["s1"]) != symbolic_cache_key(replace(spec_a, num_history_steps=30), ["s1"])
    with pytest.raises(TrustInputError, match="cannot read"):
        symbolic_cache_key(ScoringSpec((str(tmp_path / "missing.resin"),)), [])


def test_scene_dir_layouts(tmp_path):
    (tmp_path / "val" / "abc").mkdir(parents=True)
    assert scene_dir(tmp_path, "val", "abc") == tmp_path / "val" / "abc"
    assert scene_dir(tmp_path / "val", None, "abc") == tmp_path / "val" / "abc"
    with pytest.raises(TrustInputError, match="--data-root"):
        scene_dir(tmp_path, "test", "abc")


def test_real_scene_scored_once_then_reused(real_scene, real_scenario_dir, tmp_path, monkeypatch):
    traj = _fan(real_scene)
    t = traj.shape[2]
    fc = Forecast([real_scene.scenario_id], ["focal"], torch.tensor([0]), traj, torch.full((1, 6), 1 / 6),
                  torch.randn(1, 4), torch.randn(1, 4))
    future = torch.tensor(real_scene.focal_future, dtype=torch.float32)[None]
    write_chunk(tmp_path / "cache", 0, chunk_from_forecast(fc, GroundTruth(future, torch.ones(1, t, dtype=torch.bool))))
    root = real_scenario_dir.parent  # <root>/<scenario_id> layout
    spec = ScoringSpec((str(RULES),))
    scores, path = cached_symbolic(tmp_path / "cache", root, None, spec)
    assert path.parent == tmp_path / "cache" and path.name.startswith("symbolic_") and path.is_file()
    assert scores.symbolic.shape == (1, 6) and torch.allclose(scores.symbolic.sum(-1), torch.ones(1))
    np.testing.assert_allclose(scores.origin[0].numpy(), real_scene.focal_history[-1])

    def boom(*args, **kwargs):
        raise AssertionError("recomputed although symbolic scores were cached")

    monkeypatch.setattr(symbolic_mod, "compute_symbolic", boom)
    again, path2 = cached_symbolic(tmp_path / "cache", root, None, spec)
    assert path2 == path and torch.equal(again.symbolic, scores.symbolic)
    assert not any(p.name.endswith(".partial") for p in (tmp_path / "cache").iterdir())  # cleaned up

    # an interrupted scoring resumes from its finished chunks
    monkeypatch.undo()
    cached = load_cache(tmp_path / "cache")
    part = tmp_path / "partial"
    first = symbolic_mod.compute_symbolic(cached, root, None, spec, partial_dir=part)
    assert (part / "part_00000.pt").is_file()
    monkeypatch.setattr(ScoringPool, "submit", boom)
    resumed = symbolic_mod.compute_symbolic(cached, root, None, spec, partial_dir=part)
    assert torch.equal(resumed.symbolic, first.symbolic) and torch.equal(resumed.symbolic, scores.symbolic)


def _with_other_agents(synthetic_root: Path, cache: Path):
    """Three synthetic test scenes cached in two chunks (3 and 2 other agents) with predicted
    other agents far from constant velocity: one moving 3 m beside the focal agent's future,
    one standing 2.5 m from its start (dropped by the authors' selection), one 60 m away."""
    from tracs_plugins.contracts import OtherAgentsForecast
    from tracs_plugins.scene import load_scene

    scenes = [load_scene(d) for d in sorted((synthetic_root / "test").iterdir())][:3]
    parts = []
    for scene in scenes:
        fut = torch.from_numpy(np.nan_to_num(scene.focal_future)).float()
        t = fut.shape[0]
        traj = torch.stack([fut + 0.3 * k for k in range(6)])[None]
        near = fut + torch.tensor([0.0, 3.0])
        standing = fut[:1].expand(t, 2) + torch.tensor([0.0, 2.5])
        far = fut + torch.tensor([0.0, 60.0])
        parts.append((scene, traj, torch.stack([near, standing, far])))
    for i, rows in enumerate((parts[:2], parts[2:])):
        a = 3 if i == 0 else 2  # the second chunk: fewer agent slots (padded when loaded)
        b = len(rows)
        others = OtherAgentsForecast(torch.stack([p[2][:a] for p in rows]), torch.ones(b, a, dtype=torch.bool),
                                     torch.zeros(b, a, dtype=torch.long))
        fc = Forecast([p[0].scenario_id for p in rows], ["focal"] * b, torch.zeros(b, dtype=torch.long),
                      torch.cat([p[1] for p in rows]), torch.full((b, 6), 1 / 6), torch.randn(b, 4),
                      torch.randn(b, 4), other_agents=others)
        truth = GroundTruth(torch.stack([p[1][0, 0] for p in rows]), torch.ones(b, parts[0][1].shape[2],
                                                                              dtype=torch.bool))
        write_chunk(cache, i, chunk_from_forecast(fc, truth))
    return scenes, load_cache(cache)


def test_other_agents_scored_as_the_callback_scores_them(synthetic_root: Path, tmp_path: Path) -> None:
    from tracs_plugins.other_agents import AgentSelection
    from tracs_plugins.scorer import TraCSScorer

    scenes, cached = _with_other_agents(synthetic_root, tmp_path / "cache")
    fc = cached.forecast
    assert fc.other_agents is not None and tuple(fc.other_agents.valid.shape) == (3, 3)
    assert not fc.other_agents.valid[2, 2]  # the padding slot of the second chunk
    authors = AgentSelection()
    ids = fc.scenario_id
    results = {}
    for name, selection in (("authors", authors), ("every", None)):
        spec = ScoringSpec((str(RULES),), agent_selection=selection)
        got = symbolic_mod.compute_symbolic(cached, synthetic_root, "test", spec, batch_size=2)
        assert got.scenario_id == ids
        want = TraCSScorer(str(RULES), agent_selection=selection).score(scenes, fc).symbolic
        assert torch.equal(got.symbolic, torch.as_tensor(want).float())  # what TraCSCallback computes
        results[name] = got.symbolic
    constant_velocity = symbolic_mod.compute_symbolic(
        replace(cached, forecast=replace(fc, other_agents=None)), synthetic_root, "test",
        ScoringSpec((str(RULES),), agent_selection=authors), batch_size=2).symbolic
    assert not torch.allclose(results["authors"], constant_velocity)  # the predicted agents count
    assert not torch.allclose(results["every"], results["authors"])  # the standing one counts without selection

    base = ScoringSpec((str(RULES),))
    keys = {
        symbolic_cache_key(base, ids, True),
        symbolic_cache_key(replace(base, agent_selection=authors), ids, True),
        symbolic_cache_key(replace(base, agent_selection=AgentSelection(max_agents=1)), ids, True),
        symbolic_cache_key(base, ids, False),
        symbolic_cache_key(replace(base, agent_selection=authors), ids, False),
    }
    assert len(keys) == 5
    assert symbolic_cache_key(replace(base, agent_selection=AgentSelection()), ids, True) == symbolic_cache_key(
        replace(base, agent_selection=authors), ids, True)


def test_trust_config_selection_reaches_the_scores(synthetic_root: Path, tmp_path: Path) -> None:
    from tracs_plugins.jobs.trust_runs import load_split
    from tracs_plugins.other_agents import AgentSelection
    from tracs_plugins.trust.config import TrustConfig

    cache = tmp_path / "cache"
    _, cached = _with_other_agents(synthetic_root, cache)
    config = TrustConfig.from_dict({"agent_selection": {"max_distance": 10.0}})
    assert config.selection == AgentSelection(max_distance=10.0)
    inputs = load_split(cache, synthetic_root, "test", str(RULES), config)
    spec = ScoringSpec((str(RULES),), agent_selection=AgentSelection(max_distance=10.0))
    key = symbolic_cache_key(spec, cached.forecast.scenario_id, True)
    assert [p.name for p in cache.glob("symbolic_*.pt")] == [f"symbolic_{key}.pt"]
    want = symbolic_mod.compute_symbolic(cached, synthetic_root, "test", spec)
    assert torch.equal(inputs.p_tracs, want.symbolic.to(inputs.p_tracs.dtype))


def test_trust_config_agent_selection_is_validated(tmp_path: Path) -> None:
    from tracs_plugins.config_io import ConfigError
    from tracs_plugins.other_agents import AgentSelection
    from tracs_plugins.trust.config import TrustConfig

    assert TrustConfig().agent_selection is None and TrustConfig().selection is None
    authors = TrustConfig.from_dict({"agent_selection": {}})
    assert authors.selection == AgentSelection() and authors.agent_selection["max_agents"] == 15
    assert TrustConfig.from_dict(authors.to_dict()) == authors  # the checkpoint's config round-trips
    assert TrustConfig(agent_selection=AgentSelection(max_agents=None)).selection == AgentSelection(max_agents=None)
    path = tmp_path / "trust.yaml"
    path.write_text("agent_selection:\n  max_distance: 10\n  focal_mode: last\n")
    assert TrustConfig.from_yaml(path).selection == AgentSelection(max_distance=10.0, focal_mode="last")
    for bad, match in (({"max_distnce": 1.0}, "agent_selection.max_distnce.*did you mean 'agent_selection.max_distance'"),
                       ({"max_distance": "far"}, "agent_selection.max_distance"),
                       ({"max_agents": 2.5}, "agent_selection.max_agents"),
                       ({"focal_mode": "first"}, "agent_selection.*focal_mode"),
                       (3, "agent_selection")):
        with pytest.raises(ConfigError, match=match):
            TrustConfig.from_dict({"agent_selection": bad}, source="trust.yaml")
