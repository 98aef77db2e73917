"""Labelled source tables (CSV) for ``tracs rules learn --table``.

One header row, then one row per labelled point. Columns, by header (spaces ignored):

- one per atom the target needs, named by its key: ``over(crossing)``, ``speed``, ``is_bus``;
  Probability/Boolean values in [0, 1], Number values any real;
- a Density atom ``distance(crossing)`` is its mean; ``distance(crossing).std`` its standard
  deviation (optional: without it the value is exact, std 0);
- one named after the target (``landscape``, or the ``--target``): the observed outcome,
  0/1 or a probability in [0, 1] (a soft label).

Other columns are ignored (and reported). Every error names the file, the line and the
column (its 1-based position in the header).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.sources import Normal
from tracs_plugins.vocabulary import SourceKind

from .errors import Diagnostic
from .learn import ResinLearnError
from .program import CompiledProgram

__all__ = ["LabelledTable", "read_table", "STD_SUFFIX"]

STD_SUFFIX = ".std"


@dataclass
class LabelledTable:
    """Source values per atom (one entry per row), the labels, and the columns not used."""

    sources: dict[str, Any]
    labels: np.ndarray
    rows: int
    ignored: list[str] = field(default_factory=list)


def _error(path: str, message: str, hint: str, line: int | None = None, column: int | None = None,
           code: str = "table") -> ResinLearnError:
    return ResinLearnError(Diagnostic(message, line=line, column=column, hint=hint, path=path, code=code))


def read_table(path: str | Path, program: CompiledProgram, target: str | None = None) -> LabelledTable:
    """Read and check a labelled CSV table for ``program``'s ``target`` (default: its first)."""
    path = str(path)
    target_key = program._target(target)
    needed = program.target_atoms(target_key)
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError) as exc:
        raise _error(path, f"cannot read the table: {getattr(exc, 'strerror', None) or exc}",
                     "give a CSV file with a header row", code="io") from exc
    rows = [r for r in rows if any(cell.strip() for cell in r)]
    if not rows:
        raise _error(path, "the table is empty", "the first row names the columns: one per source atom and one "
                     f"named '{target_key}'", line=1)
    header = [re.sub(r"\s+", "", h) for h in rows[0]]
    body = rows[1:]
    if not body:
        raise _error(path, "the table has a header but no rows", "add one row per labelled point", line=2)
    column = {}
    for i, name in enumerate(header):
        if name in column:
            raise _error(path, f"column '{name}' appears twice", "name each column once", line=1, column=i + 1)
        column[name] = i
    missing = [k for k in needed if k not in column]
    if target_key not in column:
        missing.append(target_key)
    if missing:
        forms = {k: f"{needed[k].value}{' mean, optional ' + k + STD_SUFFIX if needed[k] is SourceKind.DENSITY else ''}"
                 for k in missing if k in needed}
        listed = ", ".join(f"'{k}'" + (f" ({forms[k]})" if k in forms else " (the observed target, 0/1)")
                           for k in missing)
        raise _error(path, f"missing column(s) {listed}", "the header has " + ", ".join(header), line=1,
                     code="missing-columns")
    width = len(header)
    for r, row in enumerate(body):
        if len(row) != width:
            raise _error(path, f"row has {len(row)} fields, the header {width}", "one value per column",
                         line=r + 2)

    def numbers(name: str, lo: float | None = None, hi: float | None = None) -> np.ndarray:
        j = column[name]
        cells = [row[j].strip() for row in body]
        try:
            values = np.array(cells, dtype=np.float64)
        except ValueError:
            r = next(i for i, c in enumerate(cells) if not _is_float(c))
            raise _error(path, f"column '{name}': {cells[r]!r} is not a number", "every cell is a number",
                         line=r + 2, column=j + 1, code="bad-value") from None
        bad = ~np.isfinite(values)
        if lo is not None:
            bad |= values < lo
        if hi is not None:
            bad |= values > hi
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            want = f"in [{lo:g}, {hi:g}]" if hi is not None else (f">= {lo:g}" if lo is not None else "finite")
            raise _error(path, f"column '{name}': {cells[r]} is not {want}", f"values of '{name}' must be {want}",
                         line=r + 2, column=j + 1, code="bad-value")
        return values

    sources: dict[str, Any] = {}
    for key, kind in needed.items():
        if kind is SourceKind.DENSITY:
            std_name = key + STD_SUFFIX
            std = numbers(std_name, 0.0) if std_name in column else np.zeros(len(body))
            sources[key] = Normal(numbers(key), std)
        elif kind is SourceKind.NUMBER:
            sources[key] = numbers(key)
        else:
            sources[key] = numbers(key, 0.0, 1.0)
    labels = numbers(target_key, 0.0, 1.0)
    used = set(needed) | {k + STD_SUFFIX for k in needed} | {target_key}
    return LabelledTable(sources, labels, len(body), [h for h in header if h not in used])


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
