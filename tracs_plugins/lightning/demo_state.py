"""The demo's record of finished stages (``<run>/demo_state.json``), and its error."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tracs_plugins.errors import TracsError
from tracs_plugins.files import atomic_write_text, recorded_path, resolve_recorded

__all__ = ["DemoError", "DemoState"]


class DemoError(TracsError, RuntimeError):
    """A demo stage that cannot run; the message names the stage and what to do."""


class DemoState:
    """Finished stages and their outputs, in ``<run>/demo_state.json`` (rewritten atomically).

    Outputs that are files or folders are recorded relative to the run folder (absolute where
    outside it), their keys listed under the stage's ``paths``; :meth:`done` gives them back as
    paths under the run folder as it is now, so a moved run resumes and reports from anywhere.
    """

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.path = run_dir / "demo_state.json"
        self.data: dict[str, Any] = {}
        if self.path.exists():
            try:
                self.data = json.loads(self.path.read_text(encoding="utf-8"))
            except json.JSONDecodeError as exc:
                raise DemoError(f"{self.path}: corrupt ({exc}); delete it to redo every stage") from exc

    def done(self, stage: str) -> dict[str, Any] | None:
        record = self.data.get("stages", {}).get(stage)
        if record is None:
            return None
        paths = record.get("paths", [])  # absent in runs recorded before paths were relative: as recorded
        return {k: str(resolve_recorded(v, self.run_dir)) if k in paths else v for k, v in record.items()
                if k != "paths"}

    def finish(self, stage: str, outputs: dict[str, Any], seconds: float) -> None:
        paths = sorted(k for k, v in outputs.items() if isinstance(v, Path) or (isinstance(v, str) and v
                                                                                 and Path(v).exists()))
        record = {k: recorded_path(v, self.run_dir) if k in paths else v for k, v in outputs.items()}
        self.data.setdefault("stages", {})[stage] = {**record, "paths": paths, "seconds": round(seconds, 1)}
        atomic_write_text(self.path, json.dumps(self.data, indent=2, sort_keys=True, default=str) + "\n")
