"""One ScoringSpec constructor, its record in a gate checkpoint, and the run-config reader (no Lightning)."""

from __future__ import annotations

import ast
import hashlib
import warnings
from pathlib import Path

import pytest
import yaml

from tracs_plugins.config_io import ConfigError
from tracs_plugins.jobs.trust_runs import scoring_settings
from tracs_plugins.other_agents import AgentSelection
from tracs_plugins.pipeline.run_config import is_run_config, read_run_config
from tracs_plugins.pipeline.scoring_spec import (
    ScoringSettings,
    ScoringSpecMismatch,
    UncheckedGateWarning,
    build_scoring_spec,
    check_fitted_spec,
    first_difference,
    spec_record,
)
from tracs_plugins.resources import rules_path
from tracs_plugins.trust.config import TrustConfig

REPO = Path(__file__).resolve().parents[2]
PACKAGE = REPO / "tracs_plugins"


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def test_nothing_in_the_package_but_the_builder_constructs_a_spec() -> None:
    """``ScoringSpec(...)`` is called in exactly one place: build_scoring_spec (tests may build their own)."""
    calls = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call):
                name = getattr(node.func, "id", None) or getattr(node.func, "attr", None)
                if name == "ScoringSpec":
                    calls.append(str(path.relative_to(REPO)))
    assert calls == ["tracs_plugins/pipeline/scoring_spec.py"]


def test_dt_follows_the_data_for_the_starmap_and_the_agent_selection() -> None:
    spec = build_scoring_spec("all", {"num_samples": 8}, 1e-3, {"max_agents": 4}, num_history_steps=30, dt=0.2)
    assert spec.starmap is not None and (spec.starmap.num_samples, spec.starmap.dt) == (8, 0.2)
    assert spec.agent_selection == AgentSelection(max_agents=4, dt=0.2)
    assert (spec.eps, spec.num_history_steps, spec.rules) == (1e-3, 30, (str(rules_path("all").resolve()),))
    assert build_scoring_spec("all").starmap.dt == 0.1  # without the data: AV2's
    with pytest.raises(ConfigError, match=r"starmap.dt = 0.05 s but the data's dt = 0.2 s"):
        build_scoring_spec("all", {"dt": 0.05}, dt=0.2)
    with pytest.raises(ConfigError, match=r"agent_selection.dt = 0.05 s"):
        build_scoring_spec("all", agent_selection={"dt": 0.05}, dt=0.2)
    with pytest.raises(ConfigError, match="eps"):
        build_scoring_spec("all", eps=0.0)
    with pytest.raises(ConfigError, match="unknown key 'starmap.num_sample'"):
        build_scoring_spec("all", {"num_sample": 8})


def test_record_has_the_rules_text_digest_and_names_the_first_difference(tmp_path: Path) -> None:
    text = rules_path("all").read_bytes()
    copy = tmp_path / "elsewhere" / "all.resin"
    copy.parent.mkdir()
    copy.write_bytes(text)
    base = spec_record(build_scoring_spec("all"))
    assert base["rules_digest"] == hashlib.sha256(text + b"\n\x00\n").hexdigest()
    assert first_difference(base, spec_record(build_scoring_spec(str(copy)))) is None  # same text, other path
    copy.write_bytes(text + b"\n% a comment changes the text\n")
    assert first_difference(base, spec_record(build_scoring_spec(str(copy)))) == "rules"
    cases = {
        "starmap.num_samples": build_scoring_spec("all", {"num_samples": 16}),
        "starmap.placement_std.crossing": build_scoring_spec("all", {"placement_std": {"crossing": 1.0}}),
        "starmap.dt": build_scoring_spec("all", dt=0.2),
        "eps": build_scoring_spec("all", eps=1e-3),
        "num_history_steps": build_scoring_spec("all", num_history_steps=20),
        "agent_selection": build_scoring_spec("all", agent_selection={}),
    }
    for key, spec in cases.items():
        assert first_difference(base, spec_record(spec)) == key
        assert first_difference(spec_record(spec), base) == key
    narrower = spec_record(build_scoring_spec("all", agent_selection={"max_agents": 3}))
    assert first_difference(spec_record(cases["agent_selection"]), narrower) == "agent_selection.max_agents"


def test_mismatch_message_names_setting_values_and_fix(tmp_path: Path) -> None:
    fitted = spec_record(build_scoring_spec("all", {"num_samples": 16}))
    with pytest.raises(ScoringSpecMismatch) as err:
        check_fitted_spec(fitted, spec_record(build_scoring_spec("all")), "runs/trust/trust_head.ckpt")
    message = str(err.value)
    assert message.startswith("trust checkpoint runs/trust/trust_head.ckpt was fitted with starmap.num_samples=16 "
                              "but this callback scores with starmap.num_samples=32; ")
    assert "tracs trust fit --config" in message and "\n" not in message and err.value.key == "starmap.num_samples"
    check_fitted_spec(fitted, fitted, "x.ckpt")  # the same settings pass
    pedestrians = spec_record(build_scoring_spec("pedestrians"))
    with pytest.raises(ScoringSpecMismatch, match=r"fitted with rules=\['all.resin'\] \(text sha256 [0-9a-f]{12}\) "
                       r"but this callback scores with rules=\['pedestrians.resin'\]"):
        check_fitted_spec(spec_record(build_scoring_spec("all")), pedestrians, "x.ckpt")


def test_a_checkpoint_without_a_record_warns_once(tmp_path: Path) -> None:
    current = spec_record(build_scoring_spec("all"))
    with pytest.warns(UncheckedGateWarning, match="records no scoring spec.*cannot check"):
        check_fitted_spec(None, current, tmp_path / "old.ckpt")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a second warning for the same checkpoint would raise here
        check_fitted_spec(None, current, tmp_path / "old.ckpt")


def test_run_config_gives_the_callbacks_settings_and_the_datas_time_axis(tmp_path: Path) -> None:
    qcnet = read_run_config([REPO / "configs" / "backbone" / "qcnet.yaml"])
    assert (qcnet.rules, qcnet.starmap, qcnet.eps, qcnet.metric_convention) == ("all", None, 1e-6, "av2")
    assert (qcnet.num_history_steps, qcnet.dt) == (50, 0.1)
    callback = {"class_path": "tracs_plugins.lightning.callback.TraCSCallback",
                "init_args": {"rules": ["pedestrians", "cyclists"], "starmap": {"num_samples": 8}, "eps": 1e-3,
                              "agent_selection": {"max_agents": 5}, "metric_convention": "paper",
                              "scoring_workers": 2}}
    first = _write(tmp_path / "base.yaml", {"trainer": {"callbacks": [{"class_path": "x.Other"}]},
                                            "data": {"root": "d", "dt": 0.2, "num_history_steps": 30}})
    second = _write(tmp_path / "test.yaml", {"trainer": {"callbacks": [callback]}, "data": {"dt": 0.25}})
    settings = read_run_config([first, second])  # LightningCLI order: later files win
    assert settings.rules == ["pedestrians", "cyclists"] and settings.starmap.num_samples == 8
    assert (settings.eps, settings.agent_selection, settings.metric_convention) == (
        1e-3, AgentSelection(max_agents=5), "paper")
    assert (settings.num_history_steps, settings.dt) == (30, 0.25)
    assert settings.spec().starmap.dt == 0.25 and settings.spec().agent_selection.dt == 0.25
    assert is_run_config({"data": {}}) and not is_run_config({"seed": 0, "max_epochs": 3})
    defaults = read_run_config([_write(tmp_path / "none.yaml", {"data": {"root": "d"}})])
    assert defaults.rules == "all" and defaults.dt is None  # no callback: its defaults; no dt: the cache's


def test_run_config_errors_name_the_file_and_key(tmp_path: Path) -> None:
    def config(init_args: dict, n: int = 1) -> Path:
        entry = {"class_path": "TraCSCallback", "init_args": init_args}
        return _write(tmp_path / "c.yaml", {"trainer": {"callbacks": [entry] * n}})

    with pytest.raises(ConfigError, match=r"c.yaml: trainer.callbacks\[0\].init_args: unknown TraCSCallback argument "
                       r"'starmaps'; did you mean 'starmap'"):
        read_run_config([config({"starmaps": {}})])
    with pytest.raises(ConfigError, match="unknown key 'starmap.num_sample'"):
        read_run_config([config({"starmap": {"num_sample": 8}})])
    with pytest.raises(ConfigError, match="2 TraCSCallback entries"):
        read_run_config([config({}, n=2)])
    with pytest.raises(ConfigError, match=r"'rules': rules file 'nope.resin' does not exist"):
        read_run_config([config({"rules": "nope.resin"})])
    with pytest.raises(ConfigError, match="agent_selection.max_agent"):
        read_run_config([config({"agent_selection": {"max_agent": 3}})])
    with pytest.raises(ConfigError, match=r"'data.dt': expected a number > 0"):
        read_run_config([_write(tmp_path / "d.yaml", {"data": {"dt": "fast"}})])


def test_the_trust_configs_agent_selection_may_not_contradict_the_run_config() -> None:
    from_run = ScoringSettings("all", agent_selection=AgentSelection(), source="run.yaml")
    assert scoring_settings(None, from_run, TrustConfig()) is from_run
    assert scoring_settings("pedestrians", from_run, TrustConfig()).rules == "pedestrians"  # --rules overrides
    assert scoring_settings(None, from_run, TrustConfig(agent_selection={})) is from_run  # the same: fine
    with pytest.raises(ConfigError, match="trust config's agent_selection .* differs from the TraCSCallback's"):
        scoring_settings(None, from_run, TrustConfig(agent_selection={"max_agents": 2}))
    legacy = scoring_settings("all", None, TrustConfig(agent_selection={"max_agents": 2}))
    assert legacy is not None and legacy.agent_selection == AgentSelection(max_agents=2)
    assert scoring_settings(None, None, TrustConfig()) is None
