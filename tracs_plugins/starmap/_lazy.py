"""A lock-free ``functools.cached_property`` for the per-query objects of the fast path."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Generic, TypeVar

__all__ = ["lazy"]

T = TypeVar("T")


class lazy(Generic[T]):  # noqa: N801 (used like a decorator, as cached_property)
    """Computes the attribute on first access and stores it in the instance ``__dict__``.

    What ``functools.cached_property`` does, without the per-access lock it takes in Python
    3.11 (the probes and states of one query are used by one thread, and a query makes a few
    dozen of these attributes, so the lock was a measurable share of a cold scene).
    """

    def __init__(self, func: Callable[[Any], T]) -> None:
        self.func = func
        self.name = func.__name__
        self.__doc__ = func.__doc__

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: Any, owner: type | None = None) -> T:
        if obj is None:
            return self  # type: ignore[return-value]
        value = obj.__dict__[self.name] = self.func(obj)
        return value
