"""Expanding a xacro file to plain URDF text with the PyPI ``xacro`` package (no ROS needed).

``$(find pkg)`` is resolved by the caller's package lookup (the same rules as ``package://``,
see :mod:`urdfcal.packages`) instead of xacro's own, which needs ``ament_index_python``.
"""

from __future__ import annotations

import contextlib
import xml.parsers.expat
from pathlib import Path
from typing import Callable

from ..errors import RobotError


@contextlib.contextmanager
def _find_with(package_root: Callable[[str], Path | None], unfound: list[str]):
    """Route xacro's ``$(find pkg)`` to ``package_root`` while expanding (restored after);
    names of packages not found are appended to ``unfound``.

    xacro evaluates ``$(find)`` through the module function ``substitution_args._eval_find``,
    its only hook for package lookup; it is swapped for the duration of one expansion.
    """
    from xacro import substitution_args

    def find(pkg: str) -> str:
        root = package_root(pkg)
        if root is None:
            unfound.append(pkg)
            raise LookupError(pkg)
        return str(root)

    original = substitution_args._eval_find
    substitution_args._eval_find = find
    try:
        yield
    finally:
        substitution_args._eval_find = original


def expand_xacro(path: Path, args: dict[str, str], package_root: Callable[[str], Path | None]) -> tuple[str, list[Path]]:
    """Plain URDF text of xacro file ``path`` with ``args`` (``name:=value``), and its includes.

    Raises:
        RobotError: one line naming the file when xacro fails (unknown property or macro,
            missing include, missing argument, bad XML).
    """
    import xacro

    xacro.all_includes = []
    unfound: list[str] = []
    try:
        with _find_with(package_root, unfound):
            doc = xacro.process_file(str(path), mappings=dict(args))
    except (LookupError, xacro.XacroException, xacro.substitution_args.ArgException) as exc:
        if unfound:
            raise RobotError(f"{path}: $(find {unfound[0]}): package '{unfound[0]}' not found "
                             f"(give --package-dir {unfound[0]}=DIR, LoadOptions.package_dirs in Python)") from None
        raise RobotError(f"{path}: xacro: {_one_line(exc)}") from None
    except xml.parsers.expat.ExpatError as exc:
        raise RobotError(f"{path}: xacro: malformed XML ({exc})") from None
    except OSError as exc:
        raise RobotError(f"{path}: xacro: cannot read {exc.filename or ''} ({exc.strerror})") from None
    except (NameError, SyntaxError, TypeError, ValueError, ZeroDivisionError) as exc:  # ${...} expressions
        raise RobotError(f"{path}: xacro: {type(exc).__name__}: {_one_line(exc)}") from None
    includes = [Path(f) for f in dict.fromkeys(xacro.all_includes)]
    return doc.toprettyxml(indent="  "), includes


def _one_line(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__
