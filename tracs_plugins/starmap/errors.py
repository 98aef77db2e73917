"""The StaR Map's error type."""

from __future__ import annotations

from tracs_plugins.errors import TracsError

__all__ = ["StarMapError"]


class StarMapError(TracsError, ValueError):
    """Input the StaR Map cannot use; the message names the field and what to do."""
