"""The wheel works outside the checkout: shipped rules and default configs are package data.

Builds the wheel from the project's sources, installs it (without dependencies) into a
fresh virtual environment in a temporary folder, and runs the console script and the
library from a working directory that is not the checkout. The new environment sees
the already installed dependencies (torch, av2, lightning, ...) through a ``.pth`` line
pointing at this interpreter's site-packages; ``.pth`` files there (the checkout's
editable install) are not processed, so ``tracs_plugins`` can only come from the wheel.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], cwd: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(WANDB_MODE="offline", PYTHONNOUSERSITE="1")
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv (outside the checkout) with the project's wheel installed; returns its bin/ folder."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"  # a clean copy: no stale build/ folder of the checkout can leak into the wheel
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for package in ("tracs_plugins", "backbones"):
        shutil.copytree(REPO / package, src / package, ignore=ignore)
    dist = base / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
          "-w", str(dist), str(src)], cwd=base)
    wheels = sorted(dist.glob("tracs_plugins-*.whl"))
    assert len(wheels) == 1, wheels
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], base).stdout.strip())
    deps = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    (site / "_tracs_test_dependencies.pth").write_text("\n".join(sorted(deps)) + "\n")
    # the new interpreter runs pip (importable through the .pth); --ignore-installed: never touch the
    # checkout's editable install that the dependency folder also holds
    _run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", "-q",
          "--disable-pip-version-check", str(wheels[0])], cwd=base)
    return env_dir / "bin"


def test_wheel_ships_rules_and_configs_and_runs_outside_the_checkout(installed: Path, tmp_path: Path) -> None:
    python, tracs = installed / "python", installed / "tracs"
    assert tracs.is_file(), "the wheel installs the `tracs` console script"
    listing = _run([str(tracs), "rules", "list"], cwd=tmp_path).stdout
    assert "all " in listing and str(REPO) not in listing
    shipped = [line.split()[1] for line in listing.splitlines()]
    assert all(Path(p).is_file() and str(installed.parent) in p for p in shipped)
    out = _run([str(tracs), "rules", "check", "all", *shipped], cwd=tmp_path).stdout
    assert out.count(": ok: targets") == len(shipped) + 1
    code = (
        "import tracs_plugins, pathlib\n"
        f"assert pathlib.Path(tracs_plugins.__file__).is_relative_to({str(installed.parent)!r}), tracs_plugins.__file__\n"
        "from tracs_plugins.lightning import TraCSCallback\n"
        "cb = TraCSCallback()\n"
        "assert pathlib.Path(cb.rules[0]).name == 'all.resin' and pathlib.Path(cb.rules[0]).is_file()\n"
        "from tracs_plugins.lightning.demo_config import load_demo_config\n"
        "cfg = load_demo_config()\n"
        "assert cfg.sim.num_scenarios > 0 and cfg.test.callback.rules == ['all']\n"
        "from tracs_plugins.resources import config_path\n"
        "from tracs_plugins.sim import SimConfig\n"
        "from tracs_plugins.trust.config import TrustConfig\n"
        "SimConfig.from_yaml(config_path('sim/default.yaml')); TrustConfig.from_yaml(config_path('trust/default.yaml'))\n"
        "print('ok')\n"
    )
    assert _run([str(python), "-c", code], cwd=tmp_path).stdout.strip().endswith("ok")
    assert "usage: tracs demo" in _run([str(tracs), "demo", "--help"], cwd=tmp_path).stdout
