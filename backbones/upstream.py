"""Importing an upstream model (QCNet, DeMo, Polaris) from the user's own checkout.

Upstream repositories are not packages: they import their own top-level names
(QCNet: ``utils``, ``layers``, ``modules``, ``datasets`` ...; DeMo and Polaris both:
``src``). Those names collide with installed packages (HuggingFace ``datasets``) and
with each other (DeMo's and Polaris' ``src``), so an upstream is imported with its root
first on ``sys.path`` and every module it brings is then taken *out* of ``sys.modules``
again, with whatever was there before put back. The imported module objects stay alive
(they are kept here, per checkout), so DeMo and Polaris can run in one process and a
user's own ``utils`` package is untouched. None of the upstream model code imports
lazily inside functions (checked for all three), which is what makes this safe; where a
library looks a module up by name at run time (PyG), :func:`upstream_context` puts the
checkout's modules back for the duration.

The code is never copied or edited: the checkout is read where the user keeps it.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import math
import os
import sys
import threading
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from tracs_plugins.adapters import BackboneCheckpointError, BackboneSetupError

__all__ = ["UpstreamError", "UpstreamRepo", "import_upstream", "require_timm", "resolve_root", "settle_hyper_parameters",
           "upstream_context"]

logger = logging.getLogger(__name__)

_LOCK = threading.RLock()
#: checkout root -> its modules by name (out of sys.modules except inside upstream_context)
_OWNED: dict[str, dict[str, ModuleType]] = {}


class UpstreamError(BackboneSetupError):
    """An upstream checkout or one of its requirements is missing; says how to get it."""


@dataclass(frozen=True)
class UpstreamRepo:
    """What identifies one upstream project: for messages and for checking a checkout."""

    name: str            # "QCNet"
    github: str          # "ZikangZhou/QCNet"
    env_var: str         # "TRACS_QCNET_ROOT"
    marker: str          # a file every checkout has, relative to its root
    packages: tuple[str, ...]  # its top-level import names

    @property
    def clone_hint(self) -> str:
        return f"git clone https://github.com/{self.github} && export {self.env_var}=$PWD/{self.github.split('/')[1]}"


def resolve_root(repo: UpstreamRepo, upstream_root: str | os.PathLike[str] | None) -> Path:
    """The checkout folder: the argument, else ``$<env_var>``; checked to be that project."""
    given = upstream_root if upstream_root not in (None, "") else os.environ.get(repo.env_var)
    if not given:
        raise UpstreamError(
            f"{repo.name}: no checkout given; pass upstream_root (--model.backbone.init_args.upstream_root) "
            f"or set {repo.env_var} ({repo.clone_hint})"
        )
    root = Path(given).expanduser().resolve()
    if not (root / repo.marker).is_file():
        source = "upstream_root" if upstream_root not in (None, "") else repo.env_var
        raise UpstreamError(
            f"{repo.name}: {root} (from {source}) is not a {repo.github} checkout: it has no {repo.marker}"
        )
    return root


def _owned_by(module: ModuleType, root: Path) -> bool:
    path = getattr(module, "__file__", None) or ""
    if not path:
        locations = getattr(getattr(module, "__spec__", None), "submodule_search_locations", None) or []
        path = next(iter(locations), "")
    try:
        return bool(path) and Path(path).resolve().is_relative_to(root)
    except (OSError, ValueError):
        return False


def import_upstream(repo: UpstreamRepo, root: Path, modules: Sequence[str]) -> dict[str, ModuleType]:
    """Import ``modules`` (dotted names inside the checkout) and return them by name.

    Third-party imports the upstream makes (torch_geometric, av2, timm, mamba_ssm ...)
    stay in ``sys.modules`` as usual; only the checkout's own modules are isolated.
    A missing third-party package raises :class:`UpstreamError` naming it.
    """
    root = root.resolve()
    with _LOCK:
        wanted = [m for m in modules if m not in _OWNED.get(str(root), {})]
        if wanted:
            with _active(repo, root, importing=True):
                for name in wanted:
                    _import_one(repo, root, name)
        return {m: _OWNED[str(root)][m] for m in modules}


@contextlib.contextmanager
def upstream_context(repo: UpstreamRepo, root: Path) -> Iterator[None]:
    """The checkout's modules back in ``sys.modules`` for the duration (others of the same names out).

    Some libraries look a class's module up by name at run time: PyG's ``MessagePassing``
    reads ``sys.modules[cls.__module__]`` when a layer is built, so QCNet's model is
    built (and run) inside this context.
    """
    with _LOCK, _active(repo, root.resolve(), importing=False):
        yield


@contextlib.contextmanager
def _active(repo: UpstreamRepo, root: Path, importing: bool) -> Iterator[None]:
    shadowed = {name: mod for name, mod in sys.modules.items() if name.split(".")[0] in repo.packages}
    for name in shadowed:
        del sys.modules[name]
    sys.modules.update(_OWNED.get(str(root), {}))
    if importing:
        sys.path.insert(0, str(root))
        importlib.invalidate_caches()
    try:
        yield
    finally:
        if importing:
            sys.path.remove(str(root))
        owned = _OWNED.setdefault(str(root), {})
        # after an import, find what it brought (a full scan); otherwise just what was put in
        names = [n for n, m in sys.modules.items() if _owned_by(m, root)] if importing else list(owned)
        for name in names:
            if name in sys.modules:
                owned[name] = sys.modules.pop(name)
        sys.modules.update(shadowed)
        if importing:
            importlib.invalidate_caches()


def _import_one(repo: UpstreamRepo, root: Path, name: str) -> None:
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as exc:
        missing = exc.name or str(exc)
        raise UpstreamError(
            f"{repo.name} ({root}): importing {name} needs the package {missing!r}, which is not "
            f"importable here; see docs/backbones.md, '{repo.name}', for what to install"
        ) from exc


def require_timm(repo: UpstreamRepo) -> None:
    """DeMo's and Polaris' layers import timm, and timm imports torchvision at import time.

    Say which of the two is missing or unusable: a CUDA torchvision wheel beside a CPU torch
    fails with ``operator torchvision::nms does not exist``.
    """
    try:
        importlib.import_module("timm.models.layers")
    except ModuleNotFoundError as exc:
        what = "is missing" if (exc.name or "").split(".")[0] == "timm" else f"is installed but needs {exc.name!r}"
        raise UpstreamError(f"{repo.name}'s layers import timm, which {what} ({exc}): `pip install timm` with a "
                            f"torchvision built for this torch (docs/backbones.md, '{repo.name}')") from exc
    except Exception as exc:  # a torchvision built for another torch fails with a RuntimeError
        raise UpstreamError(
            f"{repo.name}'s layers import timm, which is installed but cannot be imported "
            f"({type(exc).__name__}: {exc}). timm imports torchvision: install the torchvision build made for this "
            "torch (a CUDA torchvision wheel with a CPU torch fails with 'operator torchvision::nms does not exist')"
        ) from exc


def _same_value(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b or a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def settle_hyper_parameters(name: str, source: str, defaults: Mapping[str, Any], explicit: Mapping[str, Any],
                            checkpoint: Mapping[str, Any] | None, keys: Iterable[str],
                            where: str = "the config") -> dict[str, Any]:
    """The model's arguments: the checkpoint's own where it records them, else the upstream defaults.

    ``explicit`` are the values the user's config sets; one that the checkpoint records
    differently is an error naming the key and both values (a radius or time span changes
    no parameter shape, so a wrong one would load without a word). Without a checkpoint
    record, the defaults of ``keys`` not set explicitly are listed in one warning.
    """
    keys = list(keys)
    if checkpoint is None:
        assumed = {k: defaults[k] for k in keys if k in defaults and k not in explicit}
        if assumed:
            logger.warning("%s: %s records no hyper-parameters; assuming the upstream defaults %s", name, source,
                           ", ".join(f"{k}={v!r}" for k, v in assumed.items()))
        return {**defaults, **explicit}
    for key, value in explicit.items():
        if key in checkpoint and not _same_value(value, checkpoint[key]):
            raise BackboneCheckpointError(
                f"{name}: {source} was trained with {key}={checkpoint[key]!r} but {where} sets {key}={value!r}; "
                f"remove {key} from {where} (the checkpoint's value is then used) or use a checkpoint trained "
                f"with {key}={value!r}")
    recorded = {k: checkpoint[k] for k in keys if k in checkpoint}
    return {**defaults, **recorded, **explicit}
