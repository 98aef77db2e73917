"""``tracs rules audit``: components against the brute-force engine, scores against the callback's scorer,
the simulator's labels in the confusion table, and the CLI on real AV2 and on generated data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from tracs_plugins.audit.components import audit_program, audit_programs
from tracs_plugins.audit.run import (
    ABSENT_OFFSET_M,
    AuditError,
    compliance_scores,
    find_scenarios,
    label_of,
    run_audit,
    truth_other_agents,
)
from tracs_plugins.audit.tables import class_program_table, component_table, confusion_table, worst_cases
from tracs_plugins.resin.reference import brute_force_probability
from tracs_plugins.resources import locate_rules
from tracs_plugins.scoring import trajectory_scores
from tracs_plugins.sources import Normal


# ---------------------------------------------------------------- components
def test_each_component_is_an_extra_target_of_the_same_program() -> None:
    prog = audit_program(locate_rules("buses"))
    assert prog.name == "buses" and prog.target == "landscape"
    assert prog.components == ("no_sharp_turn", "no_hard_accel", "use_bus_lane", "bus_ok", "landscape")
    assert set(prog.program.targets) == set(prog.components)
    names = [p.name for p in audit_programs("buses, all")]
    assert names == ["buses", "all"]


@settings(max_examples=40, deadline=None)
@given(is_bus=st.booleans(), yaw=st.floats(-1, 1), acc=st.floats(-10, 10), dist=st.floats(0, 20),
       std=st.floats(0.01, 5), over_i=st.floats(0, 1), over_b=st.floats(0, 1))
def test_components_equal_the_brute_force_engine(is_bus, yaw, acc, dist, std, over_i, over_b) -> None:
    """Every component's P from the one compiled circuit = enumeration over all worlds (a second engine)."""
    path = locate_rules("buses")
    prog = audit_program(path)
    values = {"is_bus": float(is_bus), "yaw_rate": yaw, "acceleration": acc,
              "distance(bus_lane)": Normal(dist, std), "over(intersection)": over_i, "over(bus_lane)": over_b}
    text = path.read_text()
    for comp in prog.components:
        ours = prog.program.probability(values, comp)
        assert ours == pytest.approx(brute_force_probability(text, values, comp), abs=1e-9), comp


@settings(max_examples=50, deadline=None)
@given(st.lists(st.lists(st.floats(0, 1), min_size=3, max_size=3), min_size=1, max_size=6),
       st.sampled_from([1e-6, 1e-3]))
def test_compliance_score_is_eq3_before_its_normalisation(rows, eps) -> None:
    point = np.asarray(rows)[None]  # [1, K, T]
    score = compliance_scores(point, eps)
    np.testing.assert_allclose(score / score.sum(-1, keepdims=True), trajectory_scores(point, eps=eps), atol=1e-12)
    np.testing.assert_allclose(compliance_scores(np.full((2, 5), 0.5)), 0.5)


# ---------------------------------------------------------------- labels, folders
def test_labels_count_injected_and_observed_violations() -> None:
    assert label_of(None) == ("unlabelled", [])
    assert label_of({"focal_violation": None, "focal_observed": []}) == ("compliant", [])
    assert label_of({"focal_violation": "speeding", "focal_observed": ["speeding", "red_light"]}) == (
        "violating", ["speeding", "red_light"])
    assert label_of({"focal_violation": None, "focal_observed": ["bus_lane"]}) == ("violating", ["bus_lane"])


def test_missing_root_and_empty_split_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(AuditError, match="no such data root"):
        find_scenarios(tmp_path / "nope")
    (tmp_path / "test").mkdir()
    with pytest.raises(AuditError, match="no scenario folders"):
        find_scenarios(tmp_path, "test")


# ---------------------------------------------------------------- the real AV2 scenario
def test_target_scores_equal_the_callbacks_scorer_on_the_recorded_future(real_scenario_dir: Path) -> None:
    """Differential: the audit's P(C) of ``all`` = TraCSScorer's (the callback's path) for the same candidate."""
    from tracs_plugins.contracts import Forecast
    from tracs_plugins.scene import load_scene
    from tracs_plugins.scorer import TraCSScorer

    result = run_audit("all", real_scenario_dir, split=None)
    scene = load_scene(real_scenario_dir)
    others = truth_other_agents(scene)
    future = torch.from_numpy(np.asarray(scene.focal_future, dtype=np.float64))[None, None]
    forecast = Forecast([scene.scenario_id], ["x"], torch.tensor([0]), future, torch.ones(1, 1),
                        torch.zeros(1, 1), torch.zeros(1, 1), other_agents=others)
    point = TraCSScorer("all").score([scene], forecast).point_probability[0, 0].numpy()
    np.testing.assert_allclose(result.point["all"]["landscape"][0], point, rtol=0, atol=1e-12)
    assert result.labels == ["unlabelled"] and result.agent_class == ["vehicle"]
    assert confusion_table(result) is None
    # other agents: the recorded futures; absent steps far out of reach
    pos = others.positions[0].numpy()
    assert others.valid.all() and np.isfinite(pos).all()
    far = np.linalg.norm(pos - np.asarray(scene.focal_future)[None], axis=-1) > ABSENT_OFFSET_M / 2
    present = ~far
    assert present.any()


def test_extrapolated_others_leave_rules_without_interactions_unchanged(real_scenario_dir: Path) -> None:
    truth = run_audit("buses,safety_distances", real_scenario_dir, split=None)
    cv = run_audit("buses,safety_distances", real_scenario_dir, split=None, others="extrapolate")
    np.testing.assert_array_equal(truth.point["buses"]["landscape"], cv.point["buses"]["landscape"])
    assert cv.settings["others"] == "extrapolate"


def test_a_scenario_without_a_future_is_refused(real_scenario_dir: Path, tmp_path: Path) -> None:
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    folder = tmp_path / "test" / real_scenario_dir.name
    folder.mkdir(parents=True)
    for f in real_scenario_dir.glob("*.json"):
        (folder / f.name).symlink_to(f)
    table = pq.read_table(real_scenario_dir / f"scenario_{real_scenario_dir.name}.parquet")
    pq.write_table(table.filter(pc.less(table.column("timestep"), 50)), folder / f"scenario_{folder.name}.parquet")
    with pytest.raises(AuditError, match="no complete recorded future"):
        run_audit("buses", tmp_path, split="test")


# ---------------------------------------------------------------- generated data, with labels
@pytest.fixture(scope="module")
def sim_root(tmp_path_factory) -> Path:
    from tracs_plugins.sim import SimConfig, generate_dataset

    cfg = SimConfig.from_dict({
        "root": str(tmp_path_factory.mktemp("sim") / "data"), "num_scenarios": 24, "seed": 4,
        "scenarios_per_episode": 12, "splits": {"train": 0.0, "val": 0.0, "test": 1.0}, "workers": 1,
        "demand": {"agents_per_minute": 120, "duration_s": 60, "warmup_s": 20},
    })
    return generate_dataset(cfg, progress=False)


def test_labelled_data_gives_the_confusion_table(sim_root: Path) -> None:
    result = run_audit("all,buses", sim_root, split="test")
    manifest = json.loads((sim_root / "manifest.json").read_text())["scenarios"]
    assert result.settings["labelled"] and len(result.scenario_ids) == 24
    assert result.labels == [label_of(manifest[s])[0] for s in result.scenario_ids]
    confusion = confusion_table(result)
    compliant = confusion[(confusion["program"] == "all") & (confusion["label"] == "compliant")].iloc[0]
    fails = result.scores("all") < 0.5
    ok = np.asarray(result.labels) == "compliant"
    assert compliant["n"] == ok.sum() and compliant["judged non-compliant"] == (fails & ok).sum()
    table = class_program_table(result)
    for cls in table.columns:
        rows = np.asarray(result.agent_class) == cls
        assert table.loc["all", cls] == pytest.approx(fails[rows].mean())
        assert table.loc["n", cls] == rows.sum()
    comps = component_table(result, "buses")
    assert list(comps.index) == list(result.program("buses").components)
    # a conjunction fails at least where one of its conjuncts fails (same states, same clamp)
    bus = np.asarray(result.agent_class) == "bus"
    for comp in ("no_sharp_turn", "no_hard_accel", "use_bus_lane"):
        assert (result.scores("buses", comp)[bus] >= result.scores("buses")[bus] - 1e-12).all()
    cases = worst_cases(result, "all", 3)
    assert [c["score"] for c in cases] == sorted(c["score"] for c in cases)
    assert all(c["label"] == "compliant" for c in cases)


def test_cli_prints_the_tables_and_writes_the_files(sim_root: Path, real_scenario_dir: Path, tmp_path: Path,
                                                    capsys) -> None:
    from tracs_plugins.cli import main

    assert main(["rules", "audit", "buses,all", str(sim_root), "--out", str(tmp_path / "a"), "--pictures", "1"]) == 0
    out = capsys.readouterr().out
    assert "The simulator's labels vs the rules' verdicts" in out and "## buses: components" in out
    files = {p.name for p in (tmp_path / "a").iterdir()}
    assert {"audit_rows.csv", "audit.json", "audit.md", "worst_buses_1.png", "worst_all_1.png"} <= files
    summary = json.loads((tmp_path / "a" / "audit.json").read_text())
    assert summary["num_scenarios"] == 24 and summary["confusion"] is not None
    # real AV2: no labels, still every table
    assert main(["rules", "audit", "all", str(real_scenario_dir.parent), "--split", "val"]) == 0
    out = capsys.readouterr().out
    assert "no simulator labels" in out and "## all: components" in out
    assert main(["rules", "audit", "all", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such data root" in err[0]
    assert main(["rules", "audit", "nope.resin", str(sim_root)]) == 2
    assert "rules file 'nope.resin' does not exist" in capsys.readouterr().err


def test_cli_scores_with_the_run_configs_settings(real_scenario_dir: Path, tmp_path: Path) -> None:
    """``--config``: the callback's StaR Map settings, eps and the data's dt, read as ``tracs trust fit`` reads them."""
    import yaml

    from tracs_plugins.cli import main

    run_config = tmp_path / "run.yaml"
    run_config.write_text(yaml.safe_dump({
        "trainer": {"callbacks": [{"class_path": "tracs_plugins.lightning.callback.TraCSCallback",
                                   "init_args": {"rules": "all", "starmap": {"num_samples": 8}, "eps": 1e-3}}]},
        "data": {"dt": 0.1}}))
    assert main(["rules", "audit", "all", str(real_scenario_dir), "--config", str(run_config),
                 "--out", str(tmp_path / "a"), "--pictures", "0"]) == 0
    settings = json.loads((tmp_path / "a" / "audit.json").read_text())["settings"]
    assert settings["eps"] == 1e-3 and settings["starmap"]["num_samples"] == 8
    assert main(["rules", "audit", "all", str(real_scenario_dir), "--config", str(tmp_path / "none.yaml")]) == 2


def test_known_disagreements_are_named_with_the_measured_share() -> None:
    """The audit's output says which shipped clause fails compliant agents for a measured cause, with its share."""
    from tracs_plugins.audit.report import _known, render
    from tracs_plugins.audit.run import AuditResult

    programs = audit_programs("vehicles")
    n, t = 10, 60
    point = {"vehicles": {c: np.ones((n, t)) for c in programs[0].components}}
    point["vehicles"]["safe_distance"][:3] = 0.0  # 3 of the 8 compliant vehicles fail
    labels = ["compliant"] * 8 + ["violating"] * 2
    result = AuditResult([f"s{i}" for i in range(n)], [f"/d/s{i}" for i in range(n)], ["vehicle"] * n, labels,
                         [[]] * 8 + [["speeding"]] * 2, programs, point, {},
                         {"labelled": True, "eps": 1e-6, "root": "/d", "split": "test", "others": "truth"})
    lines = _known(result)
    assert len(lines) == 1 and "vehicles/safe_distance" in lines[0] and "vehicle 38%" in lines[0]
    assert "Known disagreements" in render(result, worst=0)
    result.settings["labelled"] = False
    assert _known(result) == []  # real AV2: no labels, nothing to reconcile against


def test_agent_selection_filters_the_recorded_others(sim_root: Path, capsys) -> None:
    """Truth others pass through the callback's AgentSelection; the CLI's default is the authors' filter."""
    from tracs_plugins.cli import main
    from tracs_plugins.other_agents import AUTHORS_SELECTION, AgentSelection

    every = run_audit("vehicles", sim_root, split="test", limit=8)
    nobody = run_audit("vehicles", sim_root, split="test", limit=8, agent_selection=AgentSelection(max_distance=0.0))
    authors = run_audit("vehicles", sim_root, split="test", limit=8, agent_selection=AUTHORS_SELECTION)
    far = nobody.sources["distance(vehicle)"]
    assert (far > 100).all()  # nobody selected: no vehicle anywhere near
    assert authors.settings["agent_selection"]["min_speed"] == 0.25 and every.settings["agent_selection"] is None
    assert main(["rules", "audit", "vehicles", str(sim_root), "--limit", "2"]) == 0
    assert "(moving > 0.25 m/s, within 25 m, at most 15)" in capsys.readouterr().out
    assert main(["rules", "audit", "vehicles", str(sim_root), "--limit", "2", "--agent-selection", "all"]) == 0
    assert "truth (every agent)" in capsys.readouterr().out


def test_violations_seen_in_the_scored_future_get_rows_of_their_own(sim_root: Path) -> None:
    manifest = json.loads((sim_root / "manifest.json").read_text())["scenarios"]
    result = run_audit("all", sim_root, split="test")
    assert result.future_kinds == [manifest[s]["focal_observed_future"] for s in result.scenario_ids]
    for s in result.scenario_ids:  # the future is part of the window the label covers
        assert set(manifest[s]["focal_observed_future"]) <= set(manifest[s]["focal_observed"])
    confusion = confusion_table(result)
    for kind in {k for ks in result.future_kinds for k in ks}:
        row = confusion[(confusion["program"] == "all") & (confusion["label"] == f"{kind} in the future")].iloc[0]
        assert row["n"] == sum(kind in ks for ks in result.future_kinds)
