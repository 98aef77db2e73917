"""Batched evaluation: shapes, backends, gradients, agent-class specialisation, input errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tracs_plugins.resin import (
    GroundingLimits,
    ResinEvaluationError,
    ResinGroundingError,
    compile_program,
    load_rules,
)
from tracs_plugins.sources import Normal
from tracs_plugins.vocabulary import AGENT_CLASSES, SourceKind

RULES = Path(__file__).resolve().parents[2] / "tracs_plugins" / "resources" / "rules"
PED = RULES / "pedestrians.resin"


def _random_sources(atoms: dict[str, SourceKind], n: int, rng: np.random.Generator, classes: np.ndarray) -> dict:
    out: dict = {}
    for key, kind in atoms.items():
        if key.startswith("is_"):
            out[key] = (classes == AGENT_CLASSES.index(key[3:])).astype(np.float64)
        elif kind is SourceKind.DENSITY:
            out[key] = Normal(rng.uniform(0, 10, n), rng.choice([0.0, 0.5, 2.0], n))
        elif kind is SourceKind.NUMBER:
            out[key] = rng.choice([0.4, 5.0, 25.0, 50.0, 7.3, -1.0], n)
        else:
            out[key] = rng.random(n)
    return out


def _point(sources: dict, i: int) -> dict:
    return {k: Normal(float(v.mean[i]), float(v.std[i])) if isinstance(v, Normal) else float(v[i])
            for k, v in sources.items()}


def test_mixed_classes_chunked_and_threaded_match_pointwise() -> None:
    prog = load_rules(RULES / "all.resin")
    rng = np.random.default_rng(0)
    n = 1000
    classes = rng.integers(0, 5, n)
    src = _random_sources(prog.required_atoms, n, rng, classes)
    batched = prog.evaluate(src, chunk_size=96, threads=2)  # many chunks, ragged last one
    one_chunk = prog.evaluate(src, threads=1)
    pointwise = np.array([prog.probability(_point(src, i)) for i in range(0, n, 37)])
    np.testing.assert_allclose(batched, one_chunk, atol=1e-15)
    np.testing.assert_allclose(batched[::37], pointwise, atol=1e-12)


def test_fractional_context_uses_general_circuit() -> None:
    prog = load_rules(PED)
    base = {"over(drivable_area)": 0.7, "distance(crossing)": Normal(6.0, 2.0), "speed": 3.0}
    p1 = prog.probability(base | {"is_pedestrian": 1.0})
    p0 = prog.probability(base | {"is_pedestrian": 0.0})
    half = prog.probability(base | {"is_pedestrian": 0.25})
    assert p0 == 1.0
    assert half == pytest.approx(0.25 * p1 + 0.75 * p0, abs=1e-12)
    arr = prog.evaluate({k: np.full(3, v) if not isinstance(v, Normal) else Normal(np.full(3, 6.0), np.full(3, 2.0))
                         for k, v in base.items()} | {"is_pedestrian": np.array([1.0, 0.25, 0.0])})
    np.testing.assert_allclose(arr, [p1, half, p0], atol=1e-12)


def test_broadcasting_shapes_and_dtype() -> None:
    prog = load_rules(PED)
    k, t = 6, 60
    src = {"over(drivable_area)": np.random.default_rng(1).random((k, t)).astype(np.float32),
           "distance(crossing)": Normal(np.full((k, 1), 4.0, np.float32), np.float32(1.0)),
           "speed": np.float32(3.0), "is_pedestrian": 1.0}
    out = prog.evaluate(src)
    assert out.shape == (k, t) and out.dtype == np.float32
    assert prog.evaluate({k_: np.asarray(v) if not isinstance(v, Normal) else v for k_, v in src.items()}).shape == (k, t)


def test_torch_matches_numpy_and_is_differentiable() -> None:
    prog = load_rules(RULES / "all.resin")
    rng = np.random.default_rng(3)
    n = 64
    classes = rng.integers(0, 5, n)
    src = _random_sources(prog.required_atoms, n, rng, classes)
    for key, v in src.items():  # std > 0 everywhere so every Normal parameter has a gradient
        if isinstance(v, Normal):
            src[key] = Normal(v.mean, np.maximum(v.std, 0.3))
    want = prog.evaluate(src)
    leaves: list[torch.Tensor] = []

    def tensor(x: np.ndarray, grad: bool) -> torch.Tensor:
        t = torch.tensor(x, dtype=torch.float64, requires_grad=grad)
        if grad:
            leaves.append(t)
        return t

    tsrc = {k: Normal(tensor(v.mean, True), tensor(v.std, True)) if isinstance(v, Normal)
            else tensor(v, prog.required_atoms[k] is SourceKind.PROBABILITY) for k, v in src.items()}
    got = prog.evaluate(tsrc)
    assert isinstance(got, torch.Tensor) and got.dtype == torch.float64
    np.testing.assert_allclose(got.detach().numpy(), want, atol=1e-12)
    got.sum().backward()
    assert all(leaf.grad is not None and torch.isfinite(leaf.grad).all() for leaf in leaves)
    # gradient against finite differences on one probability source
    key = "over(bike_lane)"
    eps = 1e-6
    up = dict(src) | {key: src[key] + eps}
    down = dict(src) | {key: src[key] - eps}
    fd = (prog.evaluate(up) - prog.evaluate(down)) / (2 * eps)
    np.testing.assert_allclose(tsrc[key].grad.numpy(), fd, atol=1e-6)


def test_torch_cpu_no_grad_path_and_point_mass_gradients() -> None:
    prog = load_rules(PED)
    mean = torch.tensor([4.0, 5.0, 6.0], dtype=torch.float64, requires_grad=True)
    std = torch.tensor([1.0, 0.0, 2.0], dtype=torch.float64, requires_grad=True)
    src = {"over(drivable_area)": torch.tensor([0.7, 0.7, 0.7], dtype=torch.float64),
           "distance(crossing)": Normal(mean, std), "speed": torch.tensor(3.0), "is_pedestrian": torch.tensor(1.0)}
    out = prog.evaluate(src)
    out.sum().backward()
    assert torch.isfinite(mean.grad).all() and torch.isfinite(std.grad).all()
    with torch.no_grad():
        plain = prog.evaluate({k: (Normal(v.mean.detach(), v.std.detach()) if isinstance(v, Normal) else v)
                               for k, v in src.items()})
    torch.testing.assert_close(plain, out.detach())


def test_missing_atoms_are_all_listed() -> None:
    prog = load_rules(PED)
    with pytest.raises(ResinEvaluationError) as info:
        prog.evaluate({"speed": np.zeros(3)})
    msg = str(info.value)
    for key in ("is_pedestrian", "over(drivable_area)", "distance(crossing)"):
        assert f"'{key}'" in msg
    assert "Normal(mean, std)" in msg and str(PED) in msg


@pytest.mark.parametrize(("patch", "needle"), [
    ({"distance(crossing)": np.zeros(2)}, "needs Normal(mean, std)"),
    ({"speed": Normal(np.zeros(2), np.ones(2))}, "needs an array"),
    ({"over(drivable_area)": np.array([0.5, 1.5])}, "must lie in [0, 1]"),
    ({"distance(crossing)": Normal(np.zeros(2), -np.ones(2))}, "std >= 0"),
    ({"over(drivable_area)": np.zeros(3)}, "do not broadcast"),
])
def test_bad_inputs(patch: dict, needle: str) -> None:
    prog = load_rules(PED)
    src = {"over(drivable_area)": np.full(2, 0.5), "distance(crossing)": Normal(np.zeros(2), np.ones(2)),
           "speed": np.zeros(2), "is_pedestrian": np.ones(2)} | patch
    with pytest.raises(ResinEvaluationError, match=None) as info:
        prog.evaluate(src)
    assert needle in str(info.value)


def test_unknown_target_and_topic_lookup() -> None:
    prog = compile_program('a if over(crossing).\nb if not a.\na -> target("/a").\nb -> target("/b").')
    assert prog.targets == ["a", "b"]
    assert prog.probability({"over(crossing)": 0.3}, "/b") == pytest.approx(0.7)
    with pytest.raises(ResinEvaluationError, match="targets are a, b"):
        prog.evaluate({"over(crossing)": 0.3}, "c")


def test_grounding_limit_stops_explosion() -> None:
    facts = " ".join(f"n({i})." for i in range(60))
    text = facts + "\ntriple(X, Y, Z) if n(X) and n(Y) and n(Z).\nlandscape if triple(1, 2, 3)."
    with pytest.raises(ResinGroundingError) as info:
        compile_program(text, limits=GroundingLimits(max_ground_rules=20_000))
    assert "max_ground_rules" in str(info.value)


def test_decision_diagram_limit() -> None:
    # 20 interacting pairs: a few hundred nodes, over a deliberately tiny limit
    lines = [f"x{i} <- source(\"/x/{i}\", Probability)." for i in range(40)]
    lines += [f"pair{i} if x{i} and x{i + 20}." for i in range(20)]
    lines += [f"landscape if pair{i}." for i in range(20)]
    with pytest.raises(ResinGroundingError, match="max_nodes") as info:
        compile_program("\n".join(lines), "pairs.resin", limits=GroundingLimits(max_nodes=100))
    assert str(info.value).startswith("pairs.resin: error: the compiled decision diagram exceeds 100 nodes")


def test_import_does_not_pull_in_torch() -> None:
    code = "import sys, tracs_plugins.resin as r; r.load_rules(sys.argv[1]); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code, str(PED)], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_pickle_roundtrip_and_concurrent_plans() -> None:
    import pickle

    prog = load_rules(RULES / "all.resin")
    rng = np.random.default_rng(5)
    n = 4000
    src = _random_sources(prog.required_atoms, n, rng, rng.integers(0, 5, n))
    fresh = pickle.loads(pickle.dumps(load_rules(RULES / "all.resin")))
    # a fresh program builds its plans inside the worker threads, concurrently
    np.testing.assert_allclose(fresh.evaluate(src, chunk_size=64, threads=4), prog.evaluate(src, threads=1),
                               atol=1e-15)


def test_constant_targets_keep_the_shape_of_the_inputs() -> None:
    prog = compile_program("x.\nlandscape if x.")
    assert prog.required_atoms == {}
    out = prog.evaluate({"speed": np.zeros((6, 60))})
    assert out.shape == (6, 60) and np.all(out == 1.0)
    tout = prog.evaluate({"speed": torch.zeros(2, 3)})
    assert isinstance(tout, torch.Tensor) and tout.shape == (2, 3)
