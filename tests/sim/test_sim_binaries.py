"""A missing SUMO binary fails with a message that says how to install it."""

from __future__ import annotations

from pathlib import Path

import pytest

from tracs_plugins.sim import SumoNotFoundError, generate_dataset
from tracs_plugins.sim.binaries import find_binary, sumo_home


def test_finds_the_pypi_binaries() -> None:
    assert sumo_home() is not None
    for name in ("sumo", "netgenerate", "netconvert"):
        assert find_binary(name).is_file()


def test_override_folder_without_binary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TRACS_SUMO_BIN", str(tmp_path))
    with pytest.raises(SumoNotFoundError, match=r"`netgenerate` not found in \$TRACS_SUMO_BIN"):
        find_binary("netgenerate")


def test_no_sumo_anywhere(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import tracs_plugins.sim.binaries as binaries

    monkeypatch.delenv("TRACS_SUMO_BIN", raising=False)
    monkeypatch.setattr(binaries, "sumo_home", lambda: None)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(SumoNotFoundError, match=r"pip install eclipse-sumo"):
        find_binary("sumo")


def test_generate_fails_before_simulating(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from sim_helpers import tiny_config

    monkeypatch.setenv("TRACS_SUMO_BIN", str(tmp_path))
    with pytest.raises(SumoNotFoundError, match="sumo"):
        generate_dataset(tiny_config(tmp_path / "out"), progress=False)
    assert not (tmp_path / "out").exists()
