"""Errors of the SUMO bridge: each message names the input to change and how."""

from __future__ import annotations

from tracs_plugins.config_io import ConfigError
from tracs_plugins.errors import TracsError

__all__ = ["SimError", "SumoNotFoundError", "NetworkError", "DemandError", "SimConfigError", "SumoRunError"]


class SimError(TracsError, ValueError):
    """Base class of every error raised by :mod:`tracs_plugins.sim`."""


class SimConfigError(SimError, ConfigError):
    """A configuration value out of range or of the wrong type (the message names the field)."""


class SumoNotFoundError(SimError, FileNotFoundError):
    """A SUMO binary (sumo, netgenerate, netconvert) cannot be found."""


class NetworkError(SimError):
    """A road network that cannot carry the configured demand (e.g. buses but no bus lanes)."""


class DemandError(SimError):
    """A demand that cannot be realised (e.g. a focal class nobody simulates)."""


class SumoRunError(SimError, RuntimeError):
    """A SUMO tool exited with an error; the message carries its command line and stderr tail."""
