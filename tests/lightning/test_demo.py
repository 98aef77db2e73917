"""``tracs demo``: stage bookkeeping and resume (fast, stages replaced) and one tiny real run (slow)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tracs_plugins.config_io import ConfigError
from tracs_plugins.lightning import demo
from tracs_plugins.lightning.demo_config import load_demo_config
from tracs_plugins.pipeline.run_result import RunResult
from tracs_plugins.trust.config import TrustConfig


def _fake_stages(monkeypatch: pytest.MonkeyPatch, calls: list[str], fail: str | None = None) -> None:
    def make(name: str):  # noqa: ANN202
        def stage(cfg, run_dir, state=None):  # noqa: ANN001, ANN202
            calls.append(name)
            if name == fail:
                raise RuntimeError(f"{name} broke")
            if name == "test":
                out = run_dir / "test" / "tracs"
                RunResult.from_group_means({"bMinADE1/overall": 2.0}, {"bMinADE1/overall": 1.5}, "toy",
                                           counts={"overall": 3.0}).write(out / "result.json")
                return {"output_dir": str(out), "num_scenarios": 3}
            if name == "trust":
                return {"checkpoint": "x.ckpt", "theta": 0.5}
            return {}

        return stage

    for name in demo.STAGES:
        monkeypatch.setattr(demo, f"stage_{name}", make(name))


def test_rerun_skips_finished_stages(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    calls: list[str] = []
    _fake_stages(monkeypatch, calls, fail="trust")
    run = tmp_path / "run"
    with pytest.raises(RuntimeError, match="trust broke"):
        demo.main(["--run-dir", str(run), "--no-wandb"])
    assert calls == ["data", "fit", "predict", "trust"]
    state = json.loads((run / "demo_state.json").read_text())
    assert sorted(state["stages"]) == ["data", "fit", "predict"]

    calls.clear()
    _fake_stages(monkeypatch, calls)
    assert demo.main(["--run-dir", str(run), "--no-wandb"]) == 0
    assert calls == ["trust", "test", "compare"]  # the interrupted stage and the rest, nothing twice
    out = capsys.readouterr().out
    assert "data: done earlier, skipped" in out and "run folder:" in out and "theta = 0.5" in out

    calls.clear()
    assert demo.main(["--run-dir", str(run), "--no-wandb"]) == 0
    assert calls == []  # a finished run only prints its table again


def test_newest_run_folder_is_resumed(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    (runs / "demo-20260101-000000").mkdir(parents=True)
    (runs / "demo-20260102-000000").mkdir()
    args = demo.build_parser().parse_args(["--runs", str(runs)])
    assert demo.choose_run_dir(args).name == "demo-20260102-000000"
    args = demo.build_parser().parse_args(["--runs", str(runs), "--new"])
    assert demo.choose_run_dir(args).name not in {"demo-20260101-000000", "demo-20260102-000000"}


def test_bad_config_is_reported(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "demo.yaml"
    bad.write_text("simulation: {num_scenarios: 3}\n")
    assert demo.main(["--config", str(bad), "--run-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(bad) in err and "unknown key 'simulation'; did you mean 'sim'?" in err
    bad.write_text("sim: {demand: {agents_per_minut: 3}}\nfit: {max_epochs: many}\n")
    assert demo.main(["--config", str(bad), "--run-dir", str(tmp_path / "r")]) == 2
    assert "'sim.demand.agents_per_minute'?" in capsys.readouterr().err
    bad.write_text("fit: {max_epochs: many}\n")
    assert demo.main(["--config", str(bad), "--run-dir", str(tmp_path / "r")]) == 2
    assert "'fit.max_epochs': expected int, got many" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()  # reported before any stage started


def test_a_missing_qcnet_checkout_is_reported_before_any_stage(tmp_path: Path, monkeypatch, capsys) -> None:
    """``--backbone qcnet`` checks the checkout (and its builds) first, not after minutes of data generation."""
    from tracs_plugins.cli import main as tracs

    monkeypatch.delenv("TRACS_QCNET_ROOT", raising=False)
    monkeypatch.delenv("TRACS_DEBUG", raising=False)
    assert tracs(["demo", "--backbone", "qcnet", "--run-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "TRACS_QCNET_ROOT" in err and "no checkout given" in err
    monkeypatch.setenv("TRACS_QCNET_ROOT", str(tmp_path))  # a folder, but no QCNet checkout
    assert tracs(["demo", "--backbone", "qcnet", "--run-dir", str(tmp_path / "r")]) == 2
    assert "is not a ZikangZhou/QCNet checkout" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_shipped_config_is_valid_and_names_shipped_rules() -> None:
    from tracs_plugins.resources import resolve_rules

    cfg = load_demo_config()
    assert all(Path(p).is_file() for p in resolve_rules(cfg.test.callback.rules))
    assert cfg.trust == TrustConfig(scoring_workers=2)  # the paper's appendix-B schedule
    assert demo.time_axis(cfg) == {"num_history_steps": 50, "num_future_steps": 60, "dt": 0.1}
    spec = demo.backbone_spec(cfg)  # the data's time axis reaches the backbone's arguments
    assert spec["init_args"]["num_history_steps"] == 50 and spec["init_args"]["num_future_steps"] == 60
    # the compare stage re-scores with the class-guarded program; both conventions are selectable
    assert "vehicles_guarded" in cfg.compare.rules and "vehicles" not in cfg.compare.rules
    assert all(Path(p).is_file() for p in resolve_rules(cfg.compare.rules))
    assert cfg.test.callback.metric_convention == cfg.compare.metric_convention == "av2"
    with pytest.raises(ConfigError, match="compare.metric_convention"):
        load_demo_config(overrides={"compare": {"metric_convention": "official"}})


@pytest.mark.slow
def test_tiny_demo_end_to_end(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    """Generated data -> fit -> predict -> trust -> trainer.test with the callback, wandb offline."""
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(
        "sim: {num_scenarios: 120, scenarios_per_episode: 20, splits: {train: 0.5, val: 0.25, test: 0.25},\n"
        "      demand: {agents_per_minute: 120, duration_s: 90, warmup_s: 20}}\n"
        "fit: {max_epochs: 1, batch_size: 16, num_workers: 0}\n"
        "trust: {max_epochs: 5, early_stop_patience: 15, plateau_patience: 8, batch_size: 64}\n"
        "test: {batch_size: 16, callback: {rules: [all], scoring_workers: 0}}\n"
    )
    run = tmp_path / "run"
    assert demo.main(["--config", str(cfg), "--run-dir", str(run)]) == 0
    out = run / "test" / "tracs"
    for name in ("results.parquet", "result.json", "metrics.csv", "table1.md", "submission.parquet"):
        assert (out / name).is_file(), name
    assert RunResult.read(out / "result.json").count("overall") > 0
    assert list((run / "logs").rglob("offline-run-*")), "no wandb offline run"
    printed = capsys.readouterr().out
    assert "Overall" in printed and str(out / "result.json") in printed
    compare = json.loads((run / "compare" / "compare.json").read_text())  # both programs, re-scored only
    assert sorted(compare["metrics"]) == ["guarded", "paper"] and compare["metric_convention"] == "av2"
    assert compare["metrics"]["paper"]["base"] == compare["metrics"]["guarded"]["base"]
    assert "Second program on the same cached test predictions" in printed and "guarded ungated" in printed
    _moved_run_reports_every_figure(run, tmp_path)


def _moved_run_reports_every_figure(run: Path, tmp_path: Path) -> None:
    """The run records its paths relative to itself; moved, it still builds Fig. 4 from elsewhere."""
    import os
    import shutil

    from tracs_plugins.reports.build import build_report
    from tracs_plugins.reports.run_data import load_run

    stages = json.loads((run / "demo_state.json").read_text())["stages"]
    assert stages["data"]["root"] == "data" and stages["trust"]["checkpoint"] == "trust/trust_head.ckpt"
    assert stages["predict"]["test_cache"] == "cache/test"
    moved = tmp_path / "archive" / "renamed-run"
    moved.parent.mkdir()
    shutil.move(run, moved)
    (tmp_path / "elsewhere").mkdir()
    os.chdir(tmp_path / "elsewhere")  # the test's monkeypatch.chdir restores the cwd
    loaded = load_run(moved)
    assert loaded.data_root.resolve() == (moved / "data").resolve() and loaded.trust_dir == moved / "trust"
    report = build_report([loaded], Path("report"), n_boot=20)
    keys = {f["key"] for f in report.figures}
    for figure in ("fig3_", "fig4_case_", "fig5_", "fig6_", "fig7_"):  # Figs. 6-7 from the trust fit, 4 from the data
        assert any(k.startswith(figure) for k in keys), (figure, keys)


def test_repeats_run_independent_draws_and_print_intervals(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                            capsys) -> None:
    """``--repeats 3``: three draws with shifted seeds in draw-<i>/, then the changes with intervals."""
    import numpy as np

    from tracs_plugins.pipeline.results import ScenarioResults

    seeds: list[tuple[int, int, int]] = []
    calls: list[str] = []
    _fake_stages(monkeypatch, calls)

    def test_stage(cfg, run_dir, state=None):  # noqa: ANN001, ANN202
        seeds.append((cfg.seed, cfg.sim.seed, cfg.trust.seed))
        rng = np.random.default_rng(cfg.seed)
        n = 30
        classes = np.repeat(["vehicle", "bus"], n).astype(object)
        base = rng.gamma(2.0, 1.0, 2 * n)
        out = run_dir / "test" / "tracs"
        out.mkdir(parents=True, exist_ok=True)
        ScenarioResults({"scenario_id": np.array([f"s{i}" for i in range(2 * n)], dtype=object),
                         "track_id": np.array(["f"] * 2 * n, dtype=object), "agent_class": classes,
                         "p_base": np.full((2 * n, 6), 1 / 6), "p_symbolic": np.full((2 * n, 6), 1 / 6),
                         "p_fused": np.full((2 * n, 6), 1 / 6), "min_point_probability": np.ones((2 * n, 6)),
                         "trust": np.zeros(2 * n), "gate": np.ones(2 * n), "base_bMinADE1": base,
                         "tracs_bMinADE1": base * 0.95}).write_parquet(out / "results.parquet")
        return {"output_dir": str(out), "num_scenarios": 2 * n}

    monkeypatch.setattr(demo, "stage_test", test_stage)
    run = tmp_path / "run"
    assert demo.main(["--run-dir", str(run), "--no-wandb", "--repeats", "3"]) == 0
    assert seeds == [(0, 0, 0), (1, 1, 1), (2, 2, 2)]
    assert calls.count("data") == 3 and all((run / f"draw-{i}" / "demo_state.json").is_file() for i in range(3))
    printed = capsys.readouterr().out
    assert "over 3 draws" in printed and "| vehicle | -5.0% [-5.0%, -5.0%]" in printed
    combined = json.loads((run / "draws" / "draws.json").read_text())["combined"]
    assert combined["bMinADE1"]["bus"]["n_draws"] == 3
    assert (run / "draws" / "draws_bMinADE1.png").is_file()
    calls.clear()
    assert demo.main(["--run-dir", str(run), "--no-wandb", "--repeats", "3"]) == 0
    assert calls == []  # every draw finished: nothing runs again
    assert demo.main(["--run-dir", str(run), "--repeats", "0"]) == 2


def test_qcnet_is_named_by_class_path_with_its_own_hooks() -> None:
    """The demo names QCNet as a config would (the library never imports backbones/); its hooks are the adapter's."""
    from backbones.qcnet import HOOKS, QCNetAdapter, QCNetForecaster
    from tracs_plugins.lightning.demo import QCNET_ADAPTER, QCNET_CLASS, QCNET_HOOKS, with_qcnet
    from tracs_plugins.lightning.demo_config import load_demo_config
    from tracs_plugins.lightning.wrapper import backbone_class

    assert QCNET_HOOKS == HOOKS
    assert backbone_class(QCNET_CLASS) is QCNetForecaster and backbone_class(QCNET_ADAPTER) is QCNetAdapter
    assert callable(QCNetForecaster.train_upstream)
    cfg = with_qcnet(load_demo_config(None, {}))
    assert cfg.backbone == {"class_path": QCNET_CLASS, "init_args": {}} and cfg.fit.batch_size <= 4
