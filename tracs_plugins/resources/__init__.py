"""Files shipped inside the package: the paper's rule programs and the default configs.

They are package data, found with :mod:`importlib.resources`, so a wheel installed
anywhere finds them (nothing here depends on the current directory or a checkout):

- ``rules/*.resin``: the seven appendix listings and ``all.resin``, their conjunction
  (the program of the paper's experiments), and ``vehicles_guarded.resin``, rule 6 with the
  ``is_vehicle`` guard of the authors' own program;
- ``configs/demo.yaml``, ``configs/trust/*.yaml``, ``configs/sim/*.yaml``: the defaults
  of ``tracs demo``, the trust-head fit and the SUMO generator.

Wherever a rules argument is accepted, a shipped program can be named by its stem
(``"all"``, ``"pedestrians"``) instead of a path:

>>> rules_path("all").name
'all.resin'
>>> sorted(shipped_rules())[:3]
['all', 'all_weighted', 'buses']
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib.resources import files
from pathlib import Path

__all__ = ["DEFAULT_RULES", "shipped_rules", "rules_path", "config_path", "locate_rules", "resolve_rules"]

#: The rules the paper's experiments use: the conjunction of all seven programs.
DEFAULT_RULES = "all"


def _data_dir(name: str) -> Path:
    path = Path(str(files(__name__) / name))
    if not path.is_dir():  # a zipped install: importlib would need as_file(); tracs is installed unzipped
        raise FileNotFoundError(f"tracs_plugins/resources/{name} is missing from this installation ({path})")
    return path


def shipped_rules() -> dict[str, Path]:
    """Shipped rule programs by name (file stem)."""
    return {p.stem: p for p in sorted(_data_dir("rules").glob("*.resin"))}


def rules_path(name: str) -> Path:
    """The shipped rule program ``name`` (``"all"`` or ``"all.resin"``)."""
    stem = name[: -len(".resin")] if name.endswith(".resin") else name
    shipped = shipped_rules()
    if stem not in shipped:
        raise FileNotFoundError(f"no shipped rule program {name!r}; shipped: {sorted(shipped)}")
    return shipped[stem]


def config_path(relative: str) -> Path:
    """A shipped config file, e.g. ``"demo.yaml"`` or ``"trust/default.yaml"``."""
    path = _data_dir("configs") / relative
    if not path.is_file():
        shipped = sorted(str(p.relative_to(_data_dir("configs"))) for p in _data_dir("configs").rglob("*.yaml"))
        raise FileNotFoundError(f"no shipped config {relative!r}; shipped: {shipped}")
    return path


def locate_rules(item: str | Path) -> Path:
    """Where a rules argument points: the file itself, else the shipped program of that bare name.

    A bare name (no folder, no suffix other than ``.resin``) that is not an existing file
    names a shipped program when one has that stem; anything else is returned as the
    path it is, for the caller's reader to report.
    """
    path = Path(item).expanduser()
    if path.is_file():
        return path
    text = str(item)
    if "/" not in text and "\\" not in text and path.suffix in ("", ".resin"):
        shipped = shipped_rules().get(path.stem)
        if shipped is not None:
            return shipped
    return path


def resolve_rules(rules: str | Path | Sequence[str | Path]) -> tuple[str, ...]:
    """Rule files as absolute paths, checked to exist before any long work starts.

    Each item is a path, or the name of a shipped program (a bare name such as ``"all"``
    that is not an existing file).
    """
    items = [rules] if isinstance(rules, str | Path) else list(rules)
    if not items:
        raise ValueError("Expected `rules` to name at least one .resin file but got an empty list")
    out = []
    for item in items:
        path = locate_rules(item)
        if not path.is_file():
            raise FileNotFoundError(
                f"rules file {str(item)!r} does not exist (resolved to {path.resolve()}); pass an existing .resin "
                f"file or the name of a shipped program: {sorted(shipped_rules())}"
            )
        out.append(str(path.resolve()))
    return tuple(out)
