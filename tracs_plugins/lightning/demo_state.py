"""The demo's record of finished stages (``<run>/demo_state.json``), and its error."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tracs_plugins.errors import TracsError
from tracs_plugins.files import atomic_write_text

__all__ = ["DemoError", "DemoState"]


class DemoError(TracsError, RuntimeError):
    """A demo stage that cannot run; the message names the stage and what to do."""


class DemoState:
    """Finished stages and their outputs, in ``<run>/demo_state.json`` (rewritten atomically)."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / "demo_state.json"
        self.data: dict[str, Any] = {}
        if self.path.exists():
            try:
                self.data = json.loads(self.path.read_text(encoding="utf-8"))
            except json.JSONDecodeError as exc:
                raise DemoError(f"{self.path}: corrupt ({exc}); delete it to redo every stage") from exc

    def done(self, stage: str) -> dict[str, Any] | None:
        return self.data.get("stages", {}).get(stage)

    def finish(self, stage: str, outputs: dict[str, Any], seconds: float) -> None:
        self.data.setdefault("stages", {})[stage] = {**outputs, "seconds": round(seconds, 1)}
        atomic_write_text(self.path, json.dumps(self.data, indent=2, sort_keys=True, default=str) + "\n")
