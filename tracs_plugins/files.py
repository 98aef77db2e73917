"""Writing files so that nothing already written is lost: atomically, with the umask's mode.

A reader sees the old file or the new one, never half of one: the bytes go to a
temporary file in the same folder, are flushed to disk, and replace the target with
one ``os.replace``. The temporary file is created with mode ``0o666`` filtered by the
process umask (what ``open()`` gives), not ``mkstemp``'s private ``0o600``, so result
files, tables, pictures and caches are readable by whoever the user's umask allows.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
from collections.abc import Callable
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_replace_from", "folder_fingerprint", "recorded_path",
           "resolve_recorded"]

_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)


def _temporary(path: Path) -> tuple[int, Path]:
    """A new, exclusive temporary file beside ``path`` (mode 0o666 & ~umask)."""
    for _ in range(100):
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
        try:
            return os.open(tmp, _FLAGS, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"{path.parent}: cannot create a temporary file for {path.name}")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _temporary(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_replace_from(path: str | Path, write: Callable[[Path], object]) -> None:
    """Let ``write(tmp_path)`` produce the file (a library that only writes to paths), then replace.

    ``write`` is called with the temporary path; the result gets the umask's mode like
    every other file this project writes.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _temporary(path)
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def folder_fingerprint(folder: str | Path) -> str:
    """Names, sizes and mtimes of a folder's files (cheap: no file is read).

    Part of every per-scenario cache key, so an edited or replaced scenario folder (another
    data root with the same ids, a parquet without its future rows) never hits a stale item.
    """
    with os.scandir(folder) as it:  # one stat per file (this runs for every scenario of every batch)
        stats = [(e.name, e.stat()) for e in it if e.is_file()]
    entries = sorted((name, st.st_size, st.st_mtime_ns) for name, st in stats)
    return hashlib.sha1(json.dumps(entries).encode()).hexdigest()[:16]


def recorded_path(path: str | Path, folder: str | Path) -> str:
    """How a run file in ``folder`` records ``path``: relative to ``folder`` where inside it, else absolute.

    So a run folder can be moved, and read from any working directory (:func:`resolve_recorded`).
    """
    target, base = Path(path).resolve(), Path(folder).resolve()
    return target.relative_to(base).as_posix() if target.is_relative_to(base) else str(target)


def resolve_recorded(recorded: str | Path, folder: str | Path) -> Path:
    """The path a run file in ``folder`` recorded with :func:`recorded_path`."""
    path = Path(recorded)
    return path if path.is_absolute() else Path(folder) / path
