"""TraCS scores for a cache: computed from the scenes once, then reused from symbolic_<key>.pt."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from tracs_plugins.cache import chunk_from_forecast, load_cache, write_chunk
from tracs_plugins.contracts import Forecast, GroundTruth
from tracs_plugins.pipeline.scoring_pool import ScoringPool, ScoringSpec
from tracs_plugins.trust import symbolic as symbolic_mod
from tracs_plugins.trust.features import TrustInputError
from tracs_plugins.trust.symbolic import cached_symbolic, scene_dir, symbolic_cache_key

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
