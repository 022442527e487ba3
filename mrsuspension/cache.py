"""The one cache of the library's compiled and built objects: a dict that
keeps its latest entries, the one least recently used leaving first. Compiled blocks,
integrators and graphs are kept for the process so that a second run with
the same structure costs no build; the bound keeps a long session's sweep
(each new structure a new entry) from growing without end."""

from __future__ import annotations

from collections.abc import Callable, Hashable

__all__ = ["BoundedCache"]


class BoundedCache(dict):
    """A dict of at most ``size`` entries: storing one more drops the one
    least recently stored or found by :meth:`get_or_make`.

    Parameters
    ----------
    size : int
        Most entries kept (each one a compiled function or a graph, from
        kilobytes to a few megabytes).
    """

    def __init__(self, size: int):
        super().__init__()
        self.size = int(size)

    def __setitem__(self, key, value) -> None:
        super().__setitem__(key, value)
        while len(self) > self.size:
            del self[next(iter(self))]

    def setdefault(self, key, default=None):
        if key not in self:
            self[key] = default
        return self[key]

    def get_or_make(self, key: Hashable, make: Callable[[], object]):
        """The entry of ``key``, made by ``make()`` and kept when missing."""
        if key in self:
            value = super().pop(key)  # to the end: the most recently used
            super().__setitem__(key, value)
            return value
        value = make()
        self[key] = value
        return value
