"""Reading YAML settings files with errors that name the file (shared by every config class)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["read_yaml_mapping"]


def read_yaml_mapping(path: str | Path, what: str, error: type[Exception] = ValueError) -> dict[str, Any]:
    """The top-level mapping of a YAML file; ``what`` names the settings in messages (e.g. "sim config")."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise error(f"{path}: cannot read the {what} ({exc})") from exc
    if not isinstance(data, dict):
        raise error(f"{path}: expected a mapping of {what} settings at the top level but got {type(data).__name__}")
    return data
