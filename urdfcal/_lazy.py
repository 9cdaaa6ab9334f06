"""Lazy re-exports for package ``__init__`` modules: names load from their module on first use.

A package's ``__init__`` states ``{name: "module"}`` and gets ``__getattr__``/``__dir__`` from
:func:`lazy_exports`, so importing the package (or any module in it) loads nothing heavy.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable


def lazy_exports(package: str, exports: dict[str, str], renamed: dict[str, str] | None = None
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` whose public ``name`` lives in ``exports[name]``.

    ``exports`` maps a public name to its module, relative to ``package`` (``"robot"``,
    ``"model.robot"``); ``renamed`` maps a public name to the module's own name for it.
    """
    renamed = renamed or {}

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module '{package}' has no attribute '{name}'")
        value = getattr(importlib.import_module(f".{module}", package), renamed.get(name, name))
        vars(importlib.import_module(package))[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(importlib.import_module(package))) | set(exports))

    return __getattr__, __dir__
