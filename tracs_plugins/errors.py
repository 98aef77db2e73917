"""The one root of the errors the project raises for a user's input or set-up.

Every such error derives from :class:`TracsError` (besides the builtin it has always been,
``ValueError``, ``FileNotFoundError``, ..., so existing ``except`` clauses keep working). The
``tracs`` console script prints one as a single line, ``tracs <command>: error: <message>``,
and exits 2; the traceback only with ``tracs --debug ...`` or ``TRACS_DEBUG=1``. A traceback
without either is a bug of ours, not a mistake of the user's.
"""

from __future__ import annotations

import os

__all__ = ["TracsError", "debug_enabled", "one_line"]


class TracsError(Exception):
    """A mistake in what the user gave (a file, a field, a folder) or in the set-up, named in the message."""


def debug_enabled() -> bool:
    """``TRACS_DEBUG`` set to anything but ``""`` / ``0``: show tracebacks instead of one line."""
    return os.environ.get("TRACS_DEBUG", "") not in ("", "0")


def one_line(exc: BaseException) -> str:
    """The message on one line (multi-line messages, e.g. a Resin error's caret line, joined)."""
    return " ".join(str(exc).split()) or type(exc).__name__
