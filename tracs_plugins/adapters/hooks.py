"""Forward hooks on configured module paths: capture latents without editing a backbone.

``LatentHooks(backbone, {"focal_embedding": "decoder.focal_proj"})`` checks every path
at construction (an unknown path raises :class:`HookPathError` with the closest module
names, before any data is loaded) and records each module's output on every forward.
A path ending in ``:input`` records the module's first positional *input* instead (a
forward pre-hook): QCNet's mode queries are what enters ``decoder.to_pi``, not what
leaves it.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn
from torch.utils.hooks import RemovableHandle

from tracs_plugins.errors import TracsError

__all__ = ["INPUT_SUFFIX", "HookPathError", "LatentHooks", "resolve_module"]


class HookPathError(TracsError, AttributeError):
    """A hook path that names no submodule of the backbone; lists the closest names.

    Attributes:
        path: the dotted module path that was asked for.
    """

    def __init__(self, message: str, path: str = "") -> None:
        super().__init__(message)
        self.path = path


def resolve_module(root: nn.Module, path: str, what: str = "hook") -> nn.Module:
    """The submodule at dotted ``path`` of ``root`` (``""`` is ``root`` itself)."""
    if path == "":
        return root
    try:
        return root.get_submodule(path)
    except AttributeError:
        names = [n for n, _ in root.named_modules() if n]
        close = difflib.get_close_matches(path, names, n=5, cutoff=0.4)
        prefix = path.rsplit(".", 1)[0] if "." in path else ""
        siblings = [n for n in names if n.startswith(prefix + ".") and n.count(".") == path.count(".")] if prefix else \
            [n for n in names if "." not in n]
        hint = close or siblings[:10]
        raise HookPathError(
            f"{what} path {path!r} is not a submodule of {type(root).__name__}; "
            f"closest module names: {hint}. List them all with "
            f"`[n for n, _ in backbone.named_modules()]`",
            path=path,
        ) from None


def _first_tensor(value: Any, name: str, path: str) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        return value
    if isinstance(value, (tuple, list)) and value and isinstance(value[0], torch.Tensor):
        return value[0]
    raise TypeError(
        f"hook {name!r} on {path!r}: the module returned {type(value).__name__}, expected a tensor "
        "(or a tuple whose first element is one); hook a submodule that outputs the tensor itself"
    )


class _Capture:
    """The hook itself: a picklable callable (closures are not) writing into a shared dict."""

    def __init__(self, store: dict[str, torch.Tensor], name: str, path: str) -> None:
        self.store, self.name, self.path = store, name, path

    def __call__(self, module: nn.Module, args: Any, output: Any) -> None:
        self.store[self.name] = _first_tensor(output, self.name, self.path)


class _CaptureInput(_Capture):
    """Pre-hook variant: records the first positional argument of the call."""

    def __call__(self, module: nn.Module, args: Any) -> None:  # type: ignore[override]
        self.store[self.name] = _first_tensor(args, self.name, self.path)


#: Suffix of a hook path that captures the module's input rather than its output.
INPUT_SUFFIX = ":input"


class LatentHooks:
    """Capture the outputs of named submodules on every forward.

    Args:
        root: the backbone.
        paths: capture name -> dotted module path, e.g. ``{"focal_embedding": "focal_head_in"}``;
            ``"decoder.to_pi:input"`` captures that module's first input instead of its output.

    The last output of each module is in :attr:`outputs` (cleared by :meth:`clear`).
    A module called several times in one forward keeps its last output.
    """

    def __init__(self, root: nn.Module, paths: Mapping[str, str]) -> None:
        self.paths = dict(paths)
        self.modules = {name: resolve_module(root, path.removesuffix(INPUT_SUFFIX))
                        for name, path in self.paths.items()}
        self.outputs: dict[str, torch.Tensor] = {}
        self._handles: list[RemovableHandle] = []
        for name, module in self.modules.items():
            path = self.paths[name]
            if path.endswith(INPUT_SUFFIX):
                handle = module.register_forward_pre_hook(_CaptureInput(self.outputs, name, path))
            else:
                handle = module.register_forward_hook(_Capture(self.outputs, name, path))
            self._handles.append(handle)

    def clear(self) -> None:
        self.outputs.clear()  # in place: the hooks hold this dict

    def remove(self) -> None:
        for handle in self._handles:
            handle.remove()
        self._handles = []
