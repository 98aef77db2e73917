"""Typed settings from YAML: one validation path for every config class, one-line errors.

Every hand-written config class (``SimConfig``, ``TrustConfig``, ``StarMapConfig``,
``DemoConfig``) is a dataclass. :func:`load_config` checks a mapping against it before
any work starts:

1. unknown keys, at any depth of nested dataclasses, are reported with their full key
   path and the closest valid names (``difflib``);
2. jsonargparse validates and converts every value against the field's type hint
   (``int``, ``tuple[float, ...]``, ``dict[str, float]``, nested dataclasses, ...);
3. the dataclass's own ``__post_init__`` checks ranges and relations.

Whatever fails raises :class:`ConfigError`, whose message is one line naming the file,
the key path and what to do; the CLIs print it and exit with status 2.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import re
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from tracs_plugins.errors import TracsError

__all__ = ["ConfigError", "closest_names", "read_yaml_mapping", "load_config", "load_config_file", "unknown_keys",
           "type_error_reason"]

T = TypeVar("T")


class ConfigError(TracsError, ValueError):
    """A setting that cannot be used: one line with the file, the key path and the fix.

    Attributes:
        key: the dotted key path of the offending setting, when known.
        source: the file (or "command line") it came from, when known.
    """

    def __init__(self, message: str, key: str | None = None, source: str | None = None) -> None:
        super().__init__(message)
        self.key = key
        self.source = source


def closest_names(name: str, candidates: typing.Iterable[str], n: int = 3) -> list[str]:
    """The valid names most like ``name`` (a typo's likely intent): similar spelling, or a prefix of it."""
    pool = sorted(set(candidates))
    close = difflib.get_close_matches(name, pool, n=n, cutoff=0.5)
    prefixed = [c for c in pool if len(c) >= 2 and c not in close and (name.startswith(c) or c.startswith(name))]
    return (close + prefixed)[:n]


def read_yaml_mapping(path: str | Path, what: str, error: type[Exception] = ConfigError) -> dict[str, Any]:
    """The top-level mapping of a YAML file; ``what`` names the settings in messages (e.g. "sim config")."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise error(f"{path}: cannot read the {what} ({' '.join(str(exc).split())})") from exc
    if not isinstance(data, dict):
        raise error(f"{path}: expected a mapping of {what} settings at the top level but got {type(data).__name__}")
    return data


def _dataclass_of(hint: Any) -> type | None:
    """The dataclass a field's type hint names (``X`` or ``X | None``), else None."""
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return hint
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        found = [a for a in typing.get_args(hint) if dataclasses.is_dataclass(a) and isinstance(a, type)]
        return found[0] if len(found) == 1 else None
    return None


@functools.cache
def _field_hints(cls: type) -> dict[str, Any]:
    return {f.name: typing.get_type_hints(cls)[f.name] for f in dataclasses.fields(cls) if f.init}


def unknown_keys(cls: type, data: Mapping[str, Any], prefix: str = "") -> list[tuple[str, list[str]]]:
    """``(key path, closest valid names)`` of every key of ``data`` that ``cls`` (recursively) lacks."""
    hints = _field_hints(cls)
    out: list[tuple[str, list[str]]] = []
    for key, value in data.items():
        path = f"{prefix}{key}"
        if key not in hints:
            out.append((path, closest_names(str(key), hints)))
            continue
        sub = _dataclass_of(hints[key])
        if sub is not None and isinstance(value, Mapping):
            out += unknown_keys(sub, value, prefix=f"{path}.")
    return out


@functools.cache
def _parser(cls: type) -> Any:
    from jsonargparse import ArgumentParser

    parser = ArgumentParser(exit_on_error=False, default_env=False)
    parser.add_class_arguments(cls, "config", fail_untyped=False)
    return parser


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def type_error_reason(text: str) -> str:
    """jsonargparse's "Expected a <class 'int'>. Got value: abc" as "expected int, got abc" (one line)."""
    reason = re.sub(r"<class '([\w.]+)'>", r"\1", _one_line(text))
    return reason.replace("Expected a ", "expected ").replace(". Got value: ", ", got ")


def _type_error(message: str, prefix: str) -> tuple[str | None, str]:
    """jsonargparse's 'Parser key "config.x": Expected ...' as (key path, reason)."""
    m = re.search(r'Parser key "config\.([^"]+)":\s*(.*)', message, flags=re.S)
    if m is None:
        return None, _one_line(message)
    return prefix + m.group(1), type_error_reason(m.group(2))


def load_config(
    cls: type[T],
    data: Mapping[str, Any] | None,
    source: str = "config",
    prefix: str = "",
    error: type[ConfigError] = ConfigError,
) -> T:
    """An instance of the dataclass ``cls`` from ``data``, validated as the module docstring says.

    Args:
        cls: the config dataclass.
        data: the settings (missing keys take the dataclass defaults).
        source: where ``data`` came from (a file path), named in every error.
        prefix: key path of ``data`` inside the file (``"sim."`` for a section), for messages.
        error: the :class:`ConfigError` subclass to raise (a package's own, e.g. ``SimConfigError``).

    Raises:
        ConfigError: the first problem, in one line.
    """
    data = dict(data or {})
    unknown = unknown_keys(cls, data)
    if unknown:
        key, close = unknown[0]
        parent = key.rsplit(".", 1)[0] if "." in key else ""
        scope = f"{prefix}{parent}." if parent else prefix
        hint = f"; did you mean {' or '.join(repr(scope + c) for c in close)}?" if close else ""
        valid = ", ".join(sorted(_field_hints(_dataclass_at(cls, parent))))
        raise error(
            f"{source}: unknown key '{prefix}{key}'{hint} (valid keys{' of ' + scope.rstrip('.') if scope else ''}: "
            f"{valid})",
            key=prefix + key,
            source=source,
        )
    parser = _parser(cls)
    try:
        namespace = parser.parse_object({"config": data})
    except Exception as exc:  # jsonargparse's ArgumentError: a value of the wrong type
        key, reason = _type_error(str(exc), prefix)
        where = f"'{key}': " if key else ""
        raise error(f"{source}: {where}{reason}", key=key, source=source) from None
    try:
        instantiate = getattr(parser, "instantiate", None) or parser.instantiate_classes
        return instantiate(namespace).config
    except (ValueError, TypeError) as exc:  # the dataclass's own range checks
        raise error(f"{source}: {_one_line(str(exc))}", source=source) from None


def _dataclass_at(cls: type, path: str) -> type:
    for part in [p for p in path.split(".") if p]:
        cls = _dataclass_of(_field_hints(cls)[part]) or cls
    return cls


def load_config_file(
    cls: type[T], path: str | Path, what: str, error: type[ConfigError] = ConfigError, **overrides: Any
) -> T:
    """:func:`load_config` of a YAML file, with top-level ``overrides`` (None values ignored) laid over it."""
    data = read_yaml_mapping(path, what, error)
    data.update({k: v for k, v in overrides.items() if v is not None})
    return load_config(cls, data, source=str(path), error=error)
