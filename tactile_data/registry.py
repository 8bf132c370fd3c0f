"""Registries that know their entries by name and import each one when it is first used, so that
the command line lists sources and synthesisers without loading pandas, pyarrow or OpenCV."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, MutableMapping
from importlib import import_module
from typing import Generic, TypeVar, cast

__all__ = ["Lazy", "Registry"]

T = TypeVar("T")


class Lazy:
    """Where a registered object is: ``module`` itself, or its ``attribute``. (A plain class: the
    ``dataclasses`` module alone takes a sixth of the command line's start.)"""

    __slots__ = ("attribute", "module")

    def __init__(self, module: str, attribute: str | None = None) -> None:
        self.module, self.attribute = module, attribute

    def load(self) -> object:
        """Imports the object."""
        module = import_module(self.module)
        return module if self.attribute is None else getattr(module, self.attribute)


class Registry(MutableMapping[str, T], Generic[T]):
    """Objects by name, in insertion order; an entry given as :class:`Lazy` is imported when it is
    first looked up, so names, ``in`` and ``len`` import nothing."""

    def __init__(self, entries: Mapping[str, T | Lazy]) -> None:
        self._entries: dict[str, T | Lazy] = dict(entries)

    def __getitem__(self, name: str) -> T:
        entry = self._entries[name]
        if not isinstance(entry, Lazy):
            return entry
        loaded = self._entries[name] = cast(T, entry.load())
        return loaded

    def __setitem__(self, name: str, value: T) -> None:
        self._entries[name] = value

    def __delitem__(self, name: str) -> None:
        del self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def peek(self, name: str) -> T | Lazy:
        """The entry without importing it: the object once loaded, else its :class:`Lazy`."""
        return self._entries[name]

    def load_all(self) -> None:
        """Imports every entry (in a process that forks workers, so that each starts with them)."""
        for name in self:
            self[name]
