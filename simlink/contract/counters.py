"""Named event counts of a link or a run (datagrams sent, frames rejected, ...): what every
link's ``counters`` object is, on both ends of the sim link and on the GCS links.

A subclass lists its counts in ``__slots__``; each starts at 0. ``as_dict()`` is what the
stats and result JSON files record. Slots, not a dataclass: the lockstep increments some of
these every step.
"""

from __future__ import annotations


class Counters:
    __slots__ = ()

    def __init__(self, **counts: int) -> None:
        for name in self.__slots__:
            setattr(self, name, 0)
        for name, value in counts.items():
            setattr(self, name, value)

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}

    def reset(self) -> None:
        self.__init__()

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and other.as_dict() == self.as_dict()

    __hash__ = None

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in self.as_dict().items())})"
