"""Every backbone is future-blind: `tracs predict` gives the same caches whatever follows the current step.

For each backbone (the built-in reference model always; QCNet, DeMo, Polaris master and
wo_mamba from their checkouts), the real AV2 scenario and generated ones are predicted three
ways (as recorded and with the other agents' future rows removed, both read as val scenarios; with
every future row removed, read as a test-split folder) and every forecast array of the three caches
must agree to 1e-6. QCNet's val split used to fail this: its ``predict_mask`` reads which agents have
future rows.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest
import yaml
from upstream_helpers import assert_future_blind

REPO = Path(__file__).resolve().parents[2]

_QCNET_BUILT = importlib.util.find_spec("torch_cluster") is not None and importlib.util.find_spec("torch_scatter")
BACKBONES = {
    "reference": ("configs/reference.yaml", None, None),
    "qcnet": ("configs/backbone/qcnet.yaml", "TRACS_QCNET_ROOT",
              None if _QCNET_BUILT else "QCNet needs torch-scatter and torch-cluster (docs/backbones.md, 'QCNet')"),
    "demo": ("configs/backbone/demo.yaml", "TRACS_DEMO_ROOT", None),
    "polaris": ("configs/backbone/polaris.yaml", "TRACS_POLARIS_ROOT", None),
    "polaris_wo_mamba": ("configs/backbone/polaris.yaml", "TRACS_POLARIS_WO_MAMBA_ROOT", None),
}


@pytest.fixture(scope="module")
def sim_scenarios(tmp_path_factory) -> list[Path]:
    from tracs_plugins.sim import SimConfig, generate_dataset

    cfg = SimConfig.from_dict({
        "root": str(tmp_path_factory.mktemp("sim") / "data"), "num_scenarios": 6, "seed": 11,
        "scenarios_per_episode": 6, "splits": {"train": 0.0, "val": 0.5, "test": 0.5}, "workers": 1,
        "demand": {"agents_per_minute": 120, "duration_s": 50, "warmup_s": 20},
    })
    root = generate_dataset(cfg, progress=False)
    return sorted((root / "val").iterdir())[:2]  # val: agents come and go, and the future exists


def _config(name: str, tmp_path: Path) -> Path:
    path, env, missing_build = BACKBONES[name]
    if env and not os.environ.get(env):
        pytest.skip(f"set {env} to enable (docs/backbones.md)")
    if missing_build:
        pytest.skip(missing_build)
    config = yaml.safe_load((REPO / path).read_text())
    config["trainer"] = {"accelerator": "cpu", "devices": 1, "enable_progress_bar": False, "logger": False}
    model = config["model"]
    model.update(allow_random_weights=True, trainable=False)
    init = model["backbone"].setdefault("init_args", {})
    if env:
        init.update(upstream_root=os.environ[env], preprocess_cache_dir=None)
    if name in ("demo", "polaris", "polaris_wo_mamba"):
        init["cpu_kernels"] = True
    config["data"].update(num_workers=0, batch_size=2, cache_dir=None)  # a shared cache would hide a difference
    config["tracking"] = {"save_dir": str(tmp_path / "runs"), "wandb": False}
    config["seed_everything"] = 0
    out = tmp_path / f"{name}.yaml"
    out.write_text(yaml.safe_dump(config))
    return out


@pytest.mark.parametrize("name", list(BACKBONES))
def test_real_scenario_is_predicted_without_its_future(name, real_scenario_dir, tmp_path) -> None:
    assert_future_blind(_config(name, tmp_path), [real_scenario_dir], tmp_path)


@pytest.mark.parametrize("name", list(BACKBONES))
def test_generated_scenarios_are_predicted_without_their_future(name, sim_scenarios, tmp_path) -> None:
    assert_future_blind(_config(name, tmp_path), sim_scenarios, tmp_path)
