"""A human's verdict on each iteration's program: y (correct), n (wrong), skip.

Answers are read line by line from a text stream (the terminal, or a file / pipe in
tests) and stored beside the trace as ``<name>.annotations.json``, atomically after every
answer, so an interrupted session loses nothing. Iterations already answered (skips
included) are not asked again unless ``redo``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TextIO

from tracs_plugins.files import atomic_write_text

from .trace import annotations_path, load_annotations, load_trace, trace_files

__all__ = ["annotate"]

_ANSWERS = {"y": True, "yes": True, "n": False, "no": False, "s": None, "skip": None}


def _save(trace_path: Path, answers: dict[int, bool | None]) -> None:
    payload = {"trace": trace_path.name, "iterations": {str(k): v for k, v in sorted(answers.items())}}
    atomic_write_text(annotations_path(trace_path), json.dumps(payload, indent=2) + "\n")


def annotate(folder: str | Path, answers_in: TextIO, out: TextIO, redo: bool = False) -> int:
    """Ask about every unanswered iteration of every trace under ``folder``; the number of answers stored.

    Stops cleanly at the end of the input (what was answered is kept).
    """
    stored = 0
    for path in trace_files(folder):
        trace = load_trace(path)
        answers = {} if redo else load_annotations(path)
        pending = [it for it in trace["iterations"] if it["iteration"] not in answers]
        if not pending:
            continue
        out.write(
            f"\n=== {path}\nregulation ({trace['regulation'].get('name')}):\n{trace['regulation']['text']}\n"
        )
        for it in pending:
            judge = it.get("judge") or {}
            out.write(
                f"\n--- iteration {it['iteration']} (compiled: {it['verifier']['compiled']}, "
                f"judge: {'PASS' if judge.get('verdict') else 'FAIL'})\n{it['program'] or '(empty)'}\n"
            )
            while True:
                out.write("Does this program encode the regulation correctly? [y/n/skip] ")
                out.flush()
                line = answers_in.readline()
                if not line:
                    out.write("\n(end of input: answers so far are saved)\n")
                    return stored
                key = line.strip().lower()
                if key in _ANSWERS:
                    break
                out.write(f"please answer y, n or skip (got {line.strip()!r})\n")
            answers[it["iteration"]] = _ANSWERS[key]
            _save(path, answers)
            stored += 1
    return stored
