"""urdfcal._records: every record behaves as the dataclass ``@dataclass`` would have made of it.

A record shares ``__init__``, ``__repr__``, ``__eq__``, ``__hash__`` and the frozen
``__setattr__``/``__delattr__`` (a dataclass compiles them per class at import). Each record of the
package is compared with ``dataclasses.make_dataclass`` of the same fields: the same signature
(names, order, defaults, annotations), every field set from its argument or factory, the same
errors for wrong arguments, the same repr, equality and hash, and a frozen record refuses
assignment and deletion.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil

import pytest

import urdfcal
from urdfcal._records import record


def _records() -> list[type]:
    found = {}
    for info in pkgutil.walk_packages(urdfcal.__path__, "urdfcal."):
        if info.name.startswith("urdfcal.cli") or info.name.startswith("urdfcal.outputs") or info.name.endswith("__main__"):
            continue
        module = importlib.import_module(info.name)
        for value in vars(module).values():
            if isinstance(value, type) and value.__module__ == module.__name__ and "__record_frozen__" in value.__dict__:
                found[f"{value.__module__}.{value.__qualname__}"] = value
    return [found[k] for k in sorted(found)]


RECORDS = _records()


def _reference(cls: type) -> type:
    """The dataclass ``@dataclass(frozen=...)`` makes of ``cls``'s fields."""
    spec = []
    for f in dataclasses.fields(cls):
        kw = dict(repr=f.repr, compare=f.compare, hash=f.hash)
        if f.default is not dataclasses.MISSING:
            kw["default"] = f.default
        if f.default_factory is not dataclasses.MISSING:
            kw["default_factory"] = f.default_factory
        spec.append((f.name, f.type, dataclasses.field(**kw)))
    return dataclasses.make_dataclass(cls.__name__, spec, frozen=cls.__record_frozen__)


def test_the_package_has_records():
    names = {c.__qualname__ for c in RECORDS}
    assert {"CalibrationResult", "Quality", "Dataset", "Distance", "Robot", "Objective", "Prior"} <= names


@pytest.mark.parametrize("cls", RECORDS, ids=lambda c: f"{c.__module__}.{c.__qualname__}")
def test_record_is_the_dataclass_it_declares(cls, monkeypatch):
    ref = _reference(cls)
    assert dataclasses.is_dataclass(cls)
    # without a docstring @dataclass writes one from inspect.signature at import (~3 ms the first time)
    assert not (cls.__doc__ or "").startswith(cls.__name__ + "("), f"{cls.__qualname__} needs a docstring"
    mine, theirs = inspect.signature(cls), inspect.signature(ref)
    assert [(p.name, p.kind, p.annotation) for p in mine.parameters.values()] == \
        [(p.name, p.kind, p.annotation) for p in theirs.parameters.values()]
    for p, q in zip(mine.parameters.values(), theirs.parameters.values()):
        if repr(q.default) == "<factory>":
            assert repr(p.default) == "<factory>"
        else:
            assert p.default is q.default or p.default == q.default, p.name
    assert cls.__match_args__ == ref.__match_args__

    # every field from its argument (a validating __post_init__ left out: the values are tokens)
    if hasattr(cls, "__post_init__"):
        monkeypatch.setattr(cls, "__post_init__", lambda self: None)
    names = [f.name for f in dataclasses.fields(cls)]
    tokens = [object() for _ in names]
    a, b = cls(*tokens), ref(*tokens)
    assert [getattr(a, n) for n in names] == tokens
    required = [f.name for f in dataclasses.fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    bare = cls(*tokens[: len(required)])
    for args, kwargs in (((), {}), (tokens + [0], {}), (tokens[:1], {names[0]: 0} if names else {}),
                         (tokens, {"no_such_field": 0})):
        if len(args) >= len(required) and not kwargs and len(args) <= len(names):
            continue  # a valid call
        with pytest.raises(TypeError) as mine_error:
            cls(*args, **kwargs)
        with pytest.raises(TypeError) as their_error:
            ref(*args, **kwargs)
        assert str(mine_error.value).replace(cls.__qualname__, "X") == str(their_error.value).replace(ref.__qualname__, "X")
    for f in dataclasses.fields(cls):
        if f.default_factory is not dataclasses.MISSING:
            assert getattr(bare, f.name) == f.default_factory()
            assert getattr(bare, f.name) is not getattr(cls(*tokens[: len(required)]), f.name)  # a fresh one each
        elif f.default is not dataclasses.MISSING:
            assert getattr(bare, f.name) == f.default

    assert repr(a).replace(cls.__qualname__, "X", 1) == repr(b).replace(ref.__qualname__, "X", 1)
    assert a == cls(*tokens) and (a == b) is False and a != object()
    changed = [tokens[0] if k else object() for k in range(len(tokens))] if tokens else []
    if tokens and dataclasses.fields(cls)[0].compare:
        assert (a == cls(*changed)) == (b == ref(*changed))
    if cls.__record_frozen__:
        if cls.__dict__.get("__hash__") is None:
            assert hash(a) == hash(b)
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(a, names[0] if names else "x", 1)
        with pytest.raises(dataclasses.FrozenInstanceError):
            delattr(a, names[0] if names else "x")
    else:
        with pytest.raises(TypeError):
            hash(a)
        if names:
            setattr(a, names[0], 1)
            assert getattr(a, names[0]) == 1
    if names:  # replace() builds through __init__
        assert getattr(dataclasses.replace(a, **{names[0]: tokens[-1]}), names[0]) is tokens[-1]


def test_a_subclass_record_and_a_plain_subclass():
    """Inheritance as dataclasses do it: a record subclass adds its fields after its base's; a
    plain (undecorated) subclass of a frozen record may set its own attributes, not the fields."""

    @record(frozen=True)
    class Base:
        a: int
        b: str = "x"

    @record(frozen=True)
    class Child(Base):
        c: float = 1.0

    class Plain(Base):
        pass

    child = Child(1, "y", 2.0)
    assert dataclasses.astuple(child) == (1, "y", 2.0) and child == Child(1, "y", 2.0) != Base(1, "y")
    assert repr(child) == "test_a_subclass_record_and_a_plain_subclass.<locals>.Child(a=1, b='y', c=2.0)"
    with pytest.raises(dataclasses.FrozenInstanceError):
        child.c = 3.0
    plain = Plain(1)
    plain.other = 2
    assert plain.other == 2
    with pytest.raises(dataclasses.FrozenInstanceError):
        plain.a = 3
