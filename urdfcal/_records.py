"""``@record``: a dataclass that costs little to create.

``@dataclass`` writes each class's ``__init__``, ``__repr__``, ``__eq__`` (and for a frozen one
``__setattr__``, ``__delattr__``, ``__hash__``) as source text and compiles it when the module is
imported: about 0.9 ms a frozen class, ~30 ms of a ``urdfcal calibrate`` process for the ~40
records it loads. ``@record`` / ``@record(frozen=True)`` is ``@dataclass`` / ``@dataclass(frozen=True)``
with those methods shared instead of compiled per class: ``dataclasses.fields``, ``asdict``,
``replace``, ``is_dataclass`` and ``__match_args__`` work as before, and the methods behave as the
generated ones do (the signature, defaults and factories, ``__post_init__``; repr and equality of
the fields that take part; a frozen record refuses assignment and deletion and hashes its
compared fields; a plain one is unhashable). Type checkers read it as a dataclass
(:func:`typing.dataclass_transform`). ``tests/test_records.py`` compares every record of the
package with the dataclass ``@dataclass`` would have made of it.

Differences a user can meet: ``__dataclass_params__`` says ``frozen=False`` (the refusal is the
record's own ``__setattr__``), so a ``@dataclass(frozen=True)`` subclass of a frozen record is
refused by dataclasses; a subclass should use ``@record(frozen=True)``.
"""

from __future__ import annotations

import _thread
import inspect
from dataclasses import MISSING, FrozenInstanceError, dataclass, fields
from typing import Any, Callable, TypeVar, dataclass_transform, overload

T = TypeVar("T", bound=type)

_REPR_RUNNING: set[tuple[int, int]] = set()


def _repr(self: Any) -> str:
    key = id(self), _thread.get_ident()
    if key in _REPR_RUNNING:  # a record inside itself, as dataclasses' recursive_repr
        return "..."
    _REPR_RUNNING.add(key)
    try:
        parts = ", ".join(f"{name}={getattr(self, name)!r}" for name in self.__record_repr__)
    finally:
        _REPR_RUNNING.discard(key)
    return f"{self.__class__.__qualname__}({parts})"


def _eq(self: Any, other: Any) -> bool:
    if other.__class__ is self.__class__:
        names = self.__record_compare__
        return tuple(getattr(self, n) for n in names) == tuple(getattr(other, n) for n in names)
    return NotImplemented


def _frozen_setattr(self: Any, name: str, value: Any) -> None:
    if type(self) is self.__record_class__ or name in self.__record_names__:
        raise FrozenInstanceError(f"cannot assign to field {name!r}")
    super(self.__record_class__, self).__setattr__(name, value)


def _frozen_delattr(self: Any, name: str) -> None:
    if type(self) is self.__record_class__ or name in self.__record_names__:
        raise FrozenInstanceError(f"cannot delete field {name!r}")
    super(self.__record_class__, self).__delattr__(name)


def _hash(self: Any) -> int:
    return hash(tuple(getattr(self, n) for n in self.__record_hash__))


def _init_of(cls: type) -> Callable[..., None]:
    """The ``__init__`` ``@dataclass`` would write for ``cls``, as one shared loop: positional or
    keyword arguments in field order, defaults, factories called per instance, then
    ``__post_init__`` if the class has one."""
    every = fields(cls)
    names = tuple(f.name for f in every)
    defaults = {f.name: f.default for f in every if f.default is not MISSING}
    factories = {f.name: f.default_factory for f in every if f.default_factory is not MISSING}
    post_init = hasattr(cls, "__post_init__")
    count = len(names)
    setter = object.__setattr__
    where = f"{cls.__qualname__}.__init__()"

    required = sum(1 for n in names if n not in defaults and n not in factories)
    position = {name: i for i, name in enumerate(names)}
    if required == count:
        takes = f"{count + 1} positional argument" + ("s" if count else "")
    else:
        takes = f"from {required + 1} to {count + 1} positional arguments"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        given = len(args)
        if given > count:
            raise TypeError(f"{where} takes {takes} but {given + 1} were given")
        for name in kwargs:
            i = position.get(name)
            if i is None:
                raise TypeError(f"{where} got an unexpected keyword argument '{name}'")
            if i < given:
                raise TypeError(f"{where} got multiple values for argument '{name}'")
        missing = []
        for i, name in enumerate(names):
            if i < given:
                value = args[i]
            elif name in kwargs:
                value = kwargs[name]
            elif name in defaults:
                value = defaults[name]
            elif name in factories:
                value = factories[name]()
            else:
                missing.append(name)
                continue
            setter(self, name, value)
        if missing:
            raise TypeError(f"{where} missing {len(missing)} required positional argument"
                            f"{'s' if len(missing) > 1 else ''}: {_listed(missing)}")
        if post_init:
            self.__post_init__()

    __init__.__qualname__ = f"{cls.__qualname__}.__init__"
    __init__.__module__ = cls.__module__
    return __init__


def _listed(names: list[str]) -> str:
    """'a'; 'a' and 'b'; 'a', 'b', and 'c': as Python lists missing arguments."""
    quoted = [f"'{n}'" for n in names]
    if len(quoted) <= 2:
        return " and ".join(quoted)
    return ", ".join(quoted[:-1]) + ", and " + quoted[-1]


class _Signature:
    """The class's call signature for ``inspect.signature`` and ``help``, built on first use: the
    one ``@dataclass`` gives (``<factory>`` for a factory default)."""

    def __get__(self, obj, owner=None):
        cls = owner if owner is not None else type(obj)
        params = []
        for f in fields(cls):
            default = f.default if f.default is not MISSING else (
                _FACTORY if f.default_factory is not MISSING else inspect.Parameter.empty)
            params.append(inspect.Parameter(f.name, inspect.Parameter.POSITIONAL_OR_KEYWORD, default=default,
                                            annotation=f.type))
        return inspect.Signature(params)


class _Factory:
    def __repr__(self) -> str:
        return "<factory>"


_FACTORY = _Factory()


@overload
def record(cls: T, /) -> T: ...
@overload
def record(*, frozen: bool = False) -> Callable[[T], T]: ...


@dataclass_transform()
def record(cls=None, /, *, frozen=False):
    """``@dataclass`` (``frozen=True``: ``@dataclass(frozen=True)``) with shared methods."""

    def wrap(cls):
        cls = dataclass(cls, init=False, repr=False, eq=False)
        every = fields(cls)
        cls.__record_class__ = cls
        cls.__record_names__ = frozenset(f.name for f in every)
        cls.__record_repr__ = tuple(f.name for f in every if f.repr)
        cls.__record_compare__ = tuple(f.name for f in every if f.compare)
        init = _init_of(cls)
        cls.__init__ = init
        cls.__repr__ = _repr
        cls.__eq__ = _eq
        if frozen:
            cls.__record_hash__ = tuple(f.name for f in every if (f.compare if f.hash is None else f.hash))
            cls.__setattr__ = _frozen_setattr
            cls.__delattr__ = _frozen_delattr
            cls.__hash__ = _hash
        else:
            cls.__hash__ = None
        cls.__signature__ = _Signature()
        cls.__record_frozen__ = frozen
        return cls

    return wrap if cls is None else wrap(cls)
