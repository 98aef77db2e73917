"""One error root: every error the project raises for a user's input derives from TracsError, and the
console script prints it as one line (exit 2), with the traceback only under --debug / TRACS_DEBUG=1."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

from tracs_plugins.errors import TracsError

PACKAGE = Path(__file__).resolve().parents[1] / "tracs_plugins"


def _error_classes() -> list[tuple[str, str]]:
    found = []
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, ast.ClassDef) and node.name.endswith("Error") and node.bases:
                module = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
                found.append((module, node.name))
    return found


def test_every_error_class_of_the_project_derives_from_the_root() -> None:
    classes = _error_classes()
    assert len(classes) >= 25
    for module, name in classes:
        if module.startswith("tracs_plugins.lightning") or module.startswith("tracs_plugins.stream"):
            pytest.importorskip("lightning")
        cls = getattr(importlib.import_module(module), name)
        assert issubclass(cls, TracsError), f"{module}.{name} does not derive from TracsError"


def test_a_broken_rule_file_is_one_line_and_debug_shows_the_traceback(real_scenario_dir: Path, tmp_path: Path,
                                                                      capsys, monkeypatch) -> None:
    from tracs_plugins.cli import main

    broken = tmp_path / "broken.resin"
    broken.write_text("landscape if speed <= .\n")
    assert main(["stream", "replay", str(real_scenario_dir), "--rules", str(broken)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{broken}:1:23" in err[0] and err[0].startswith("tracs stream")
    assert main(["rules", "audit", str(broken), str(real_scenario_dir)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    monkeypatch.setenv("TRACS_DEBUG", "0")  # restored (unset) after the test; --debug sets it to 1
    from tracs_plugins.resin import ResinError

    with pytest.raises(ResinError):
        main(["--debug", "stream", "replay", str(real_scenario_dir), "--rules", str(broken)])
