"""The benchmark script runs and ends with its figure (no timing is asserted)."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "tools" / "bench_starmap.py"


def test_bench_runs_and_prints_the_cold_ratio_last(real_scenario_dir: Path, capsys) -> None:
    spec = importlib.util.spec_from_file_location("bench_starmap", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    code = module.main(
        ["--scenario", str(real_scenario_dir), "--samples", "4", "--repeats", "2", "--reference-steps", "1"]
    )
    assert code == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert re.fullmatch(
        r"speed-up vs vectorised shapely 2 \(cold vs cold, same 360 states, N=4\): \d+x", lines[-1]
    ), lines[-1]
    assert re.fullmatch(
        r"speed-up vs vectorised shapely 2 \(warm vs warm, same 360 states, N=4\): \d+x", lines[-2]
    ), lines[-2]
    assert any("approaches(vehicle)" in line for line in lines)  # declared sources count too
    assert any(line.startswith("agreement: max |ours - baseline|") for line in lines)
    assert any(line.startswith("secondary, per-point shapely oracle") for line in lines)
