"""``tracs rules explain`` on the real AV2 scenario: the scores it explains are the pipeline's own."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from tracs_plugins.cache import chunk_from_forecast, write_chunk
from tracs_plugins.contracts import Forecast, GroundTruth, OtherAgentsForecast
from tracs_plugins.other_agents import AUTHORS_SELECTION


@pytest.fixture(scope="module")
def scene(real_scenario_dir: Path):
    from tracs_plugins.scene import load_scene

    return load_scene(real_scenario_dir)


def _candidates(scene) -> np.ndarray:
    """[3, T, 2]: the recorded future, the same path 2.5 m to the left, and a stop at the last observed position."""
    future = np.asarray(scene.focal_future, dtype=np.float64)
    heading = future[-1] - future[0]
    normal = np.array([-heading[1], heading[0]]) / max(np.linalg.norm(heading), 1e-9)
    stop = np.repeat(np.asarray(scene.focal_history, dtype=np.float64)[-1:], len(future), axis=0)
    return np.stack([future, future + 2.5 * normal, stop])


@pytest.fixture(scope="module")
def cache(scene, tmp_path_factory) -> tuple[Path, Forecast]:
    traj = torch.from_numpy(_candidates(scene))[None]
    k, t = traj.shape[1:3]
    others = OtherAgentsForecast(torch.zeros(1, 1, t, 2, dtype=torch.float64) + 1e6, torch.zeros(1, 1, dtype=torch.bool),
                                 torch.full((1, 1), -1))
    forecast = Forecast([str(scene.scenario_id)], [str(scene.scenario.focal_track_id)], torch.tensor([0]), traj,
                        torch.tensor([[0.5, 0.3, 0.2]]), torch.zeros(1, 2), torch.zeros(1, 2), other_agents=others)
    folder = tmp_path_factory.mktemp("cache")
    truth = GroundTruth(traj[:, 0].float(), torch.ones(1, t, dtype=torch.bool))
    write_chunk(folder, 0, chunk_from_forecast(forecast, truth))
    return folder, forecast


def test_recorded_future_is_scored_as_the_audit_scores_it(real_scenario_dir: Path) -> None:
    from tracs_plugins.audit.run import run_audit
    from tracs_plugins.explain import explain_scenario

    e = explain_scenario("all", real_scenario_dir, agent_selection=AUTHORS_SELECTION, states=2)
    audit = run_audit("all", real_scenario_dir, agent_selection=AUTHORS_SELECTION)
    point = audit.point["all"][audit.program("all").target][0]
    (mode,) = e.modes
    assert mode.label == "recorded future"
    assert mode.compliance == pytest.approx(float(audit.scores("all")[0]), abs=1e-12)
    assert mode.states[0].step == int(point.argmin()) + 1 and mode.states[0].p == pytest.approx(point.min(), abs=1e-12)
    assert mode.states[0].p <= mode.states[1].p
    # the decisive state names atoms: the facts that separate the most probable violation from compliance
    assert mode.states[0].violation and mode.states[0].atoms


def test_cached_modes_are_scored_as_the_scorer_scores_them(real_scenario_dir: Path, scene, cache) -> None:
    from tracs_plugins.explain import explain_scenario
    from tracs_plugins.scorer import TraCSScorer

    folder, forecast = cache
    e = explain_scenario("all", real_scenario_dir, cache=folder, agent_selection=AUTHORS_SELECTION, states=3)
    assert [m.mode for m in e.modes] == [0, 1, 2, 3]
    scores = TraCSScorer("all", agent_selection=AUTHORS_SELECTION).score([scene], forecast)
    point = scores.point_probability[0].numpy()
    np.testing.assert_allclose([m.score for m in e.modes[1:]], scores.symbolic[0].numpy(), atol=1e-12)
    np.testing.assert_allclose([m.min_p for m in e.modes[1:]], point.min(axis=1), atol=1e-12)
    np.testing.assert_allclose([m.p_base for m in e.modes[1:]], [0.5, 0.3, 0.2], atol=1e-6)
    for m, row in zip(e.modes[1:], point, strict=True):
        assert [s.step for s in m.states] == (np.argsort(row, kind="stable")[:3] + 1).tolist()
        shares = -np.log(np.clip(row, 1e-6, 1))
        assert m.states[0].share == pytest.approx(shares.max() / shares.sum() if shares.sum() else 0.0)
        for st in m.states:  # every critical change is a flip of the verdict P(C) >= 0.5
            assert all((after >= 0.5) != (st.p >= 0.5) for _, after, _ in st.critical)
            assert st.violation or st.critical or st.compliant_p == 0.0


def test_cli_text_and_json(real_scenario_dir: Path, cache, capsys) -> None:
    from tracs_plugins.cli import main

    folder, _ = cache
    assert main(["rules", "explain", "all", str(real_scenario_dir), "--cache", str(folder), "--agent-selection",
                 "authors", "--format", "json", "--states", "1"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [m["label"] for m in data["modes"]] == ["recorded future", "mode 1", "mode 2", "mode 3"]
    assert all(len(m["states"]) == 1 and m["states"][0]["atoms"] for m in data["modes"])
    assert data["settings"]["verdict"] == "P(C) >= 0.5"
    assert main(["rules", "explain", "all", str(real_scenario_dir), "--cache", str(folder), "--states", "2"]) == 0
    text = capsys.readouterr().out
    assert "recorded future" in text and "mode 3" in text and "most probable violation" in text


def test_cli_errors_are_one_line(real_scenario_dir: Path, tmp_path: Path, capsys) -> None:
    from tracs_plugins.cli import main

    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["rules", "explain", "all", str(real_scenario_dir), "--cache", str(empty)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no chunks" in err[0]
    assert main(["rules", "explain", "all", str(tmp_path / "nowhere")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert main(["rules", "explain", "all", str(real_scenario_dir), "--target", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]


def test_explain_trajectories_on_a_toy_program() -> None:
    """No scene needed: decisive states, shares, the separating facts and the impossible-compliance case."""
    from tracs_plugins.explain import explain_trajectories, explanation_frame, summary_lines
    from tracs_plugins.resin import compile_program
    from tracs_plugins.sources import Normal

    program = compile_program("""
    ok if over(drivable_area) and distance(crossing) >= 5.
    ok if over(drivable_area) and speed <= 5.
    landscape if ok.
    landscape -> target("/landscape").""")
    over = np.array([[0.9, 0.9, 0.2, 0.9], [0.9, 0.9, 0.9, 0.9]])
    dist = Normal(np.array([[9.0, 4.0, 9.0, 9.0], [1.0, 1.0, 1.0, 1.0]]), np.array([[0.5] * 4, [0.0] * 4]))
    speed = np.array([[10.0, 10.0, 10.0, 3.0], [10.0, 10.0, 10.0, 10.0]])
    sources = {"over(drivable_area)": over, "distance(crossing)": dist, "speed": speed}
    point = np.asarray(program.evaluate(sources))
    modes = explain_trajectories(program, sources, point, states=2, critical=2, dt=0.1, scores=[0.7, 0.3])
    first, second = modes
    assert [s.step for s in first.states] == [2, 3]  # P = 0.9 * P(d >= 5 | N(4, .5)) ~ 0.02, then 0.2
    shares = -np.log(np.clip(point[0], 1e-6, 1))
    assert first.states[0].share == pytest.approx(shares[1] / shares.sum())
    # step 2: the violation and the compliant world differ only in the distance interval
    assert first.states[0].violation == ["distance(crossing) < 5 [N(4, 0.5)]"]
    assert first.states[0].compliant == ["distance(crossing) >= 5 [N(4, 0.5)]"]
    assert first.states[0].critical[0][0] == "distance(crossing) >= 5"
    # step 3: off the drivable area is the violation
    assert first.states[1].violation == ["not over(drivable_area) [0.2]"]
    # mode 2: the crossing is certainly near and the speed certainly high: no world complies,
    # the facts named are those whose change would flip the verdict
    st = second.states[0]
    assert st.compliant_p == 0.0 and st.compliant == []
    assert set(st.violation) == {"distance(crossing) < 5 [N(1, 0)]", "speed > 5 [10]"}
    assert {fact for fact, _, _ in st.critical} <= {"distance(crossing) >= 5", "speed <= 5"}
    frame = explanation_frame(modes)
    assert len(frame) == 4 and list(frame["mode"]) == [1, 1, 2, 2]
    lines = summary_lines(modes)
    assert lines[0].startswith("τ1: TraCS score 0.700") and "step 2 (0.2 s)" in lines[0]
