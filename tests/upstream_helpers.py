"""Helpers shared by the upstream backbone tests (a uniquely named module; tests/ is on sys.path)."""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any


def wrap(backbone: Any, module: str, **kwargs: Any) -> Any:
    """``BackboneWrapper`` with the upstream module's ``HOOKS`` and its adapter (``<Name>Adapter``)."""
    from tracs_plugins.lightning import BackboneWrapper

    mod = importlib.import_module(f"backbones.{module}")
    adapter = next(getattr(mod, n) for n in mod.__all__ if n.endswith("Adapter") and n != "BackboneAdapter")
    return BackboneWrapper(backbone, hooks=mod.HOOKS, adapter=adapter(), **kwargs)


def first_batch(root: Path, n: int, split: str = "test") -> dict[str, Any]:
    """The first batch of ``n`` scenarios of ``split``, as ``AV2DataModule`` serves it."""
    from tracs_plugins.lightning.datamodule import AV2DataModule

    dm = AV2DataModule(root, batch_size=n, **{f"{split}_subset": n})
    dm.setup("test" if split == "test" else "validate")
    return next(iter(dm.test_dataloader() if split == "test" else dm.val_dataloader()))


def run_python(*parts: str, extra_path: Path | None = None) -> str:
    """Run the (each dedented) code ``parts`` in a fresh interpreter with the repository importable.

    A clean ``sys.modules``: the CPU kernel stand-ins register themselves under upstream names.
    """
    import os
    import subprocess
    import sys
    import textwrap

    repo = Path(__file__).resolve().parents[1]
    env = dict(os.environ)
    paths = [str(repo)] + ([str(extra_path)] if extra_path else [])
    env["PYTHONPATH"] = os.pathsep.join(paths + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    code = "\n".join(textwrap.dedent(part) for part in parts)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=repo,
                          timeout=300)
    assert proc.returncode == 0, f"subprocess failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout
