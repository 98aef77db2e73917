"""``tracs rules learn --data-root --cache``: the pooled posterior's cross-entropy towards the best mode."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tracs_plugins.cache import chunk_from_forecast, write_chunk, write_manifest
from tracs_plugins.contracts import Forecast, GroundTruth
from tracs_plugins.resin import compile_program, load_rules
from tracs_plugins.resin.parameters import rewrite_probabilities
from tracs_plugins.resources import rules_path
from tracs_plugins.rules.cli import main
from tracs_plugins.rules.trajectories import TrajectorySet, collect_trajectories, pooled_cross_entropy
from tracs_plugins.scoring import fuse, trajectory_scores


@pytest.fixture(scope="module")
def val_cache(synthetic_root: Path, tmp_path_factory) -> Path:
    """The synthetic val scenes with six candidates fanned around the recorded future."""
    from tracs_plugins.scene import load_scene

    cache = tmp_path_factory.mktemp("learn_cache")
    scenes = [load_scene(d) for d in sorted((synthetic_root / "val").iterdir())]
    rng = np.random.default_rng(0)
    trajs, gts = [], []
    for scene in scenes:
        fut = torch.from_numpy(np.nan_to_num(scene.focal_future)).double()
        offsets = torch.from_numpy(rng.normal(0, 1.5, (6, 1, 2))) * torch.linspace(0, 1, fut.shape[0])[None, :, None]
        trajs.append(fut[None] + offsets * 3)
        gts.append(fut)
    b = len(scenes)
    probs = torch.softmax(torch.from_numpy(rng.normal(size=(b, 6))), -1).float()
    fc = Forecast([s.scenario_id for s in scenes], ["focal"] * b, torch.zeros(b, dtype=torch.long),
                  torch.stack(trajs), probs, torch.randn(b, 4), torch.randn(b, 4))
    truth = GroundTruth(torch.stack(gts), torch.ones(b, gts[0].shape[0], dtype=torch.bool))
    write_chunk(cache, 0, chunk_from_forecast(fc, truth))
    write_manifest(cache, {"backbone": "synthetic", "split": "val", "latent_dim": 4})
    return cache


def test_written_weights_give_the_scorers_eq3_and_eq4(synthetic_root: Path, val_cache: Path) -> None:
    """Differential: the objective at the written weights (0: the paper's program) equals the
    cross-entropy computed from TraCSScorer's scores of all.resin (NumPy path, no parameters)."""
    from tracs_plugins.cache import load_cache
    from tracs_plugins.scene import load_scene
    from tracs_plugins.scorer import TraCSScorer

    program = load_rules("all_weighted")
    data, spec = collect_trajectories(program, synthetic_root, val_cache)
    cached = load_cache(val_cache)
    scenes = [load_scene(synthetic_root / "val" / sid) for sid in cached.forecast.scenario_id]
    scores = TraCSScorer(str(rules_path("all")), eps=spec.eps).score(scenes, cached.forecast, w=1.0)
    expected = -np.log(scores.fused.numpy()[np.arange(len(data)), data.best]).mean()
    got = float(pooled_cross_entropy(program, data, w=1.0, eps=spec.eps)(program.parameters))
    assert got == pytest.approx(expected, abs=1e-9)


def _toy(n: int = 300, seed: int = 0) -> tuple[object, TrajectorySet]:
    """Two rules: `good` holds on the best mode's states, `bad` only on the others', so
    excusing `bad` (its weight -> 1) helps the ranking and excusing `good` hurts it."""
    program = compile_program('''
        good if over(crossing).
        bad if over(bike_lane).
        good <- P(0.3).
        bad <- P(0.3).
        landscape if good and bad.
        landscape -> target("/l").''')
    rng = np.random.default_rng(seed)
    k, t = 4, 5
    best = rng.integers(0, k, n)
    is_best = np.zeros((n, k, 1), bool)
    is_best[np.arange(n), best] = True
    over_c = np.where(is_best, 0.95, 0.2) * np.ones((n, k, t))
    over_b = np.where(is_best, 0.1, 0.9) * np.ones((n, k, t))
    p_neural = np.full((n, k), 1 / k)
    return program, TrajectorySet([str(i) for i in range(n)], {"over(crossing)": over_c, "over(bike_lane)": over_b},
                                  p_neural, best, np.zeros(n, int))


def test_objective_matches_a_numpy_recomputation_and_its_gradient() -> None:
    program, data = _toy(50)
    weights = {"good#0": 0.2, "bad#0": 0.7}
    objective = pooled_cross_entropy(program, data, w=0.8, eps=1e-6)
    rewritten = compile_program(rewrite_probabilities(program.checked.program, weights))
    point = rewritten.evaluate(data.sources)
    fused = fuse(data.p_neural, trajectory_scores(point, eps=1e-6), 0.8)
    expected = -np.log(fused[np.arange(50), data.best]).mean()
    params = {k: torch.tensor(v, dtype=torch.float64, requires_grad=True) for k, v in weights.items()}
    loss = objective(params)
    assert float(loss.detach()) == pytest.approx(expected, abs=1e-12)
    loss.backward()
    for name in weights:
        hi, lo = dict(weights), dict(weights)
        hi[name] += 1e-6
        lo[name] -= 1e-6
        fd = (float(objective(hi)) - float(objective(lo))) / 2e-6
        assert float(params[name].grad) == pytest.approx(fd, rel=1e-5, abs=1e-8)


def test_learning_excuses_the_rule_that_ranks_wrong() -> None:
    from tracs_plugins.resin.learn import fit_weights

    program, data = _toy()
    objective = pooled_cross_entropy(program, data)
    result = fit_weights(program, objective)
    assert result.parameters["bad#0"] > 0.95 and result.parameters["good#0"] < 0.05
    assert result.loss < float(objective(program.parameters))


def test_cli_learns_from_a_cache_and_writes_the_program(synthetic_root: Path, val_cache: Path, tmp_path: Path,
                                                        capsys) -> None:
    out = tmp_path / "learned.resin"
    code = main(["learn", "all_weighted", "--data-root", str(synthetic_root), "--cache", str(val_cache),
                 "-o", str(out), "--steps", "5", "--no-progress"])
    assert code == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert "cross-entropy towards the FDE-best mode" in text and "written weights" in text
    learned = load_rules(str(out))
    assert set(learned.parameters) == set(load_rules("all_weighted").parameters)
    assert all(0 <= v <= 1 for v in learned.parameters.values())


def test_cli_trajectory_errors(tmp_path: Path, capsys) -> None:
    assert main(["learn", "all_weighted", "--data-root", str(tmp_path), "-o", "x"]) == 2
    assert "--data-root needs --cache" in capsys.readouterr().err
    assert main(["learn", "all_weighted", "--data-root", str(tmp_path), "--cache", str(tmp_path / "none"),
                 "-o", str(tmp_path / "x")]) == 2
    assert "error" in capsys.readouterr().err


def test_weighted_program_scores_as_the_paper_at_its_written_weights() -> None:
    rng = np.random.default_rng(3)
    weighted, paper = load_rules("all_weighted"), load_rules("all")
    from tracs_plugins.sources import Normal
    from tracs_plugins.vocabulary import SourceKind

    n = 2000
    values = {}
    for key, kind in weighted.required_atoms.items():
        if kind is SourceKind.DENSITY:
            values[key] = Normal(rng.uniform(0, 10, n), rng.uniform(0, 3, n))
        elif kind is SourceKind.NUMBER:
            values[key] = rng.uniform(-2, 60, n)
        elif kind is SourceKind.BOOLEAN:
            values[key] = np.zeros(n)
        else:
            values[key] = rng.random(n)
    cls = rng.integers(0, 6, n)
    for i, key in enumerate(("is_bus", "is_cyclist", "is_motorcyclist", "is_pedestrian")):
        values[key] = (cls == i).astype(float)
    np.testing.assert_allclose(weighted.evaluate(values), paper.evaluate(values), rtol=0, atol=1e-14)
