"""Dataclasses that cost little to create: the methods ``@dataclass`` would write, written once.

``@dataclass`` writes each class's ``__init__``, ``__repr__``, ``__eq__`` (and for frozen ones
``__setattr__``, ``__delattr__``, ``__hash__``) as source text and compiles it when the module is
imported: about 0.9 ms a frozen class, ~30 ms of a ``urdfcal calibrate`` process for the ~40
records it loads. A record here is still a dataclass (``dataclasses.fields``, ``asdict``,
``replace``, ``is_dataclass`` and ``__match_args__`` work as before), declared as::

    @dataclass(init=False, repr=False, eq=False)
    class Rejection(Frozen):
        line: int
        reason: str = ""

        def __init__(self, line: int, reason: str = "") -> None:
            object.__setattr__(self, "line", line)
            object.__setattr__(self, "reason", reason)

``__init__`` is written out in the class (compiled into its module's bytecode, with the signature
``@dataclass`` would give; a ``default_factory`` default is :data:`FACTORY`, shown as
``<factory>`` as dataclasses show it), and the base gives the rest, behaving as the generated
methods do: :class:`Frozen` for ``frozen=True`` (assignment raises
:class:`dataclasses.FrozenInstanceError`; hash of the compared fields), :class:`Record` for a
plain dataclass (unhashable, as ``eq=True`` makes it). ``tests/test_records.py`` checks each
record against the dataclass ``@dataclass`` would have made of the same fields.
"""

from __future__ import annotations

import _thread
from dataclasses import FrozenInstanceError, fields
from typing import Any


class _Factory:
    """The default of a field with a ``default_factory``: the factory is called in ``__init__``."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "<factory>"


FACTORY: Any = _Factory()
"""A parameter default meaning "call the field's default_factory" (``<factory>`` in signatures)."""

_NAMES: dict[tuple[type, str], tuple[str, ...]] = {}
_REPR_RUNNING: set[tuple[int, int]] = set()


def _names(cls: type, kind: str) -> tuple[str, ...]:
    """The names of ``cls``'s fields (``all``), those shown by repr (``repr``), compared
    (``compare``) or hashed (``hash``), in field order, as ``@dataclass`` picks them."""
    key = (cls, kind)
    names = _NAMES.get(key)
    if names is None:
        every = fields(cls)
        if kind == "hash":
            names = tuple(f.name for f in every if (f.compare if f.hash is None else f.hash))
        elif kind == "all":
            names = tuple(f.name for f in every)
        else:
            names = tuple(f.name for f in every if getattr(f, kind))
        _NAMES[key] = names
    return names


class Record:
    """Base of a plain (mutable) record: ``__repr__`` and ``__eq__`` as ``@dataclass`` writes
    them, unhashable as ``@dataclass(eq=True)`` makes it."""

    __slots__ = ()

    def __repr__(self) -> str:
        key = id(self), _thread.get_ident()
        if key in _REPR_RUNNING:  # a record inside itself, as dataclasses' recursive_repr
            return "..."
        _REPR_RUNNING.add(key)
        try:
            parts = ", ".join(f"{name}={getattr(self, name)!r}" for name in _names(type(self), "repr"))
        finally:
            _REPR_RUNNING.discard(key)
        return f"{self.__class__.__qualname__}({parts})"

    def __eq__(self, other: object) -> bool:
        if other.__class__ is self.__class__:
            names = _names(type(self), "compare")
            return tuple(getattr(self, n) for n in names) == tuple(getattr(other, n) for n in names)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]


class Frozen(Record):
    """Base of a frozen record: fields cannot be assigned or deleted, and it hashes its compared
    fields, as ``@dataclass(frozen=True)`` makes it."""

    __slots__ = ()

    def __setattr__(self, name: str, value: Any) -> None:
        if "__dataclass_fields__" in type(self).__dict__ or name in _names(type(self), "all"):
            raise FrozenInstanceError(f"cannot assign to field {name!r}")
        super().__setattr__(name, value)

    def __delattr__(self, name: str) -> None:
        if "__dataclass_fields__" in type(self).__dict__ or name in _names(type(self), "all"):
            raise FrozenInstanceError(f"cannot delete field {name!r}")
        super().__delattr__(name)

    def __hash__(self) -> int:  # type: ignore[override]
        return hash(tuple(getattr(self, n) for n in _names(type(self), "hash")))
