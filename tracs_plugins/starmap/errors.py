"""The StaR Map's error type."""

from __future__ import annotations

__all__ = ["StarMapError"]


class StarMapError(ValueError):
    """Input the StaR Map cannot use; the message names the field and what to do."""
