"""One JSON trace per run, rewritten atomically after every iteration.

A reader (``tracs agent show``, ``table``, a killed benchmark's re-run) always sees a whole
file: the previous iteration's or this one's. ``status`` says whether the run finished
(``finished``), broke off on an endpoint that could not be reached (``error``) or is still
going / was killed (``running``). The field meanings are documented in docs/agentic.md.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tracs_plugins.errors import TracsError
from tracs_plugins.files import atomic_write_text

__all__ = [
    "TRACE_FORMAT",
    "TraceError",
    "annotations_path",
    "load_annotations",
    "load_trace",
    "save_trace",
    "trace_files",
]

TRACE_FORMAT = "tracs-agent-trace/1"


class TraceError(TracsError, ValueError):
    """A trace file that cannot be read."""


def save_trace(path: str | Path, trace: dict[str, Any]) -> None:
    """Write ``trace`` to ``path`` atomically (readers never see half a file)."""
    atomic_write_text(path, json.dumps(trace, indent=2, sort_keys=False) + "\n")


def load_trace(path: str | Path) -> dict[str, Any]:
    """Read a trace; the error names the file and what is wrong with it."""
    path = Path(path)
    try:
        trace = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TraceError(f"{path}: cannot read the trace ({exc})") from None
    if not isinstance(trace, dict) or trace.get("format") != TRACE_FORMAT:
        found = trace.get("format") if isinstance(trace, dict) else type(trace).__name__
        raise TraceError(
            f"{path}: not a tracs agent trace (field 'format' is {found!r}, expected {TRACE_FORMAT!r})"
        )
    return trace


def trace_files(folder: str | Path) -> list[Path]:
    """Every trace under ``folder`` (recursively), sorted; annotation files are not traces."""
    folder = Path(folder)
    if not folder.is_dir():
        raise TraceError(f"{folder}: no such folder (expected a folder of *.trace.json files)")
    return sorted(p for p in folder.rglob("*.trace.json") if not p.name.startswith("."))


def annotations_path(trace_path: str | Path) -> Path:
    """Where a human's annotations of a trace live: beside it, ``<name>.annotations.json``."""
    trace_path = Path(trace_path)
    return trace_path.with_name(trace_path.name.removesuffix(".trace.json") + ".annotations.json")


def load_annotations(trace_path: str | Path) -> dict[int, bool | None]:
    """Iteration number -> True (correct) / False (wrong) / None (skipped); {} if not annotated."""
    path = annotations_path(trace_path)
    if not path.is_file():
        return {}
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
        return {int(k): (None if v is None else bool(v)) for k, v in raw["iterations"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise TraceError(f"{path}: cannot read the annotations ({exc}); fix or delete the file") from None
