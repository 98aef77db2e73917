"""Locate the Eclipse SUMO binaries and run them with errors that say what to install."""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
from functools import lru_cache
from pathlib import Path

from tracs_plugins.sim.errors import SumoNotFoundError, SumoRunError

__all__ = ["sumo_home", "find_binary", "run_tool"]

logger = logging.getLogger(__name__)

#: Environment variable that overrides where the binaries are looked up (a folder).
BIN_ENV = "TRACS_SUMO_BIN"


@lru_cache(maxsize=1)
def sumo_home() -> Path | None:
    """``SUMO_HOME`` from the PyPI ``eclipse-sumo`` package, else the environment, else None."""
    try:
        import sumo  # type: ignore[import-not-found]

        return Path(sumo.SUMO_HOME)
    except (ImportError, AttributeError):
        env = os.environ.get("SUMO_HOME")
        return Path(env) if env else None


def find_binary(name: str) -> Path:
    """The path of SUMO tool ``name`` (``sumo``, ``netgenerate``, ``netconvert``).

    Lookup order: ``$TRACS_SUMO_BIN/<name>``, ``<SUMO_HOME>/bin/<name>``, ``PATH``.

    Raises:
        SumoNotFoundError: naming the places searched and how to install SUMO.
    """
    searched: list[str] = []
    override = os.environ.get(BIN_ENV)
    if override is not None:
        candidate = Path(override) / name
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
        # An explicit override is authoritative: do not silently fall back.
        raise SumoNotFoundError(
            f"SUMO binary `{name}` not found in ${BIN_ENV}={override}; "
            f"point ${BIN_ENV} at the folder holding `{name}` or unset it"
        )
    home = sumo_home()
    if home is not None:
        candidate = home / "bin" / name
        searched.append(str(candidate))
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    found = shutil.which(name)
    if found:
        return Path(found)
    searched.append("PATH")
    raise SumoNotFoundError(
        f"SUMO binary `{name}` not found (searched {', '.join(searched)}); install Eclipse SUMO with "
        "`pip install eclipse-sumo` (same environment as tracs) or set SUMO_HOME to a SUMO installation"
    )


def run_tool(name: str, args: list[str], cwd: Path | None = None, timeout: float = 600.0) -> str:
    """Run SUMO tool ``name`` with ``args``; return its stdout, raise with stderr on failure."""
    binary = find_binary(name)
    cmd = [str(binary), *args]
    logger.debug("running %s", " ".join(cmd))
    try:
        done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired as exc:
        raise SumoRunError(f"`{name}` did not finish within {timeout:.0f} s: {' '.join(cmd)}") from exc
    if done.returncode != 0:
        tail = "\n".join((done.stderr or done.stdout).strip().splitlines()[-15:])
        raise SumoRunError(f"`{name}` failed (exit {done.returncode}): {' '.join(cmd)}\n{tail}")
    return done.stdout
