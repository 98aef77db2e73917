"""``trainer.test`` with ``strategy="ddp"`` on 2 CPU processes gives the metrics of 1 process.

7 test scenarios on 2 ranks: DistributedSampler pads to 8 with a duplicate, which the
callback must drop before reducing (a duplicate with its own metric values would shift
every mean it enters).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
RULES = REPO / "tracs_plugins" / "resources" / "rules" / "all.resin"


def _run(root: Path, out: Path, devices: int, rules: Path) -> dict:
    cmd = [sys.executable, str(HERE / "ddp_tracs_run.py"), str(root), str(out), str(devices), str(rules),
           "--test-subset", "7"]
    env = dict(os.environ, WANDB_MODE="offline", PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1")
    env.pop("LOCAL_RANK", None)
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"devices={devices} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    from tracs_plugins.pipeline.run_result import RunResult

    return RunResult.read(out / "result.json").flat()


@pytest.mark.slow
def test_ddp_two_processes_equal_one_process(tmp_path: Path, synthetic_root: Path) -> None:
    single = _run(synthetic_root, tmp_path / "single", 1, RULES)
    ddp = _run(synthetic_root, tmp_path / "ddp", 2, RULES)
    assert single["count/overall"] == 7 and ddp["count/overall"] == 7
    assert set(single) == set(ddp)
    for key, value in single.items():
        if value != value:  # NaN: a class without scenarios
            assert ddp[key] != ddp[key], key
        else:
            assert ddp[key] == pytest.approx(value, rel=1e-12, abs=1e-12), key
    info = json.loads((tmp_path / "ddp" / "run_info.json").read_text())
    assert info["world_size"] == 2 and info["num_rows_before_dedup"] == 8 and info["num_scenarios"] == 7
    # result files are written once, by rank 0, with every scenario exactly once
    import pandas as pd

    rows = pd.read_parquet(tmp_path / "ddp" / "results.parquet")
    assert len(rows) == 7 and rows["scenario_id"].is_unique
    sub = pd.read_parquet(tmp_path / "ddp" / "submission.parquet")
    assert sub["scenario_id"].nunique() == 7
