"""Expanding a xacro file to plain URDF text with the PyPI ``xacro`` package (no ROS needed).

``$(find pkg)`` is resolved by the caller's package lookup (the same rules as ``package://``,
see :mod:`urdfcal.model.packages`) instead of xacro's own, which needs ``ament_index_python``.

A xacro is a program: its ``${...}`` and ``$(eval ...)`` expressions are Python evaluated by
xacro. Upstream's guard (no top-level name starting with ``__``) is escaped by a comprehension,
whose names live in a nested code object, reaching ``__subclasses__`` and from there ``os``.
While urdfcal expands a xacro, every expression is first checked on its syntax tree and refused
(``RobotError``, nothing evaluated) when it

- names anything starting with ``_`` (a dunder, ``_module``, a private attribute), or has a
  string constant containing ``__`` or ``_module``;
- reaches frame, code or class-hierarchy introspection (``gi_frame``, ``f_globals``, ``mro``, ...);
- in ``$(eval ...)``, calls a builtin outside a small arithmetic set (``$(eval)`` otherwise
  sees all of Python's builtins, ``open`` and ``eval`` included).

And ``**``, ``<<`` and ``*`` are evaluated through guards that refuse a result beyond
:data:`MAX_RESULT_BITS` bits or a sequence repeated beyond :data:`MAX_REPEAT` items (``${9**9**9}``
would otherwise compute for hours); a macro that calls itself ends in one line, not a traceback.

``python.vars`` refuses classes and lists only names without a leading ``_``, and ``xacro.load_yaml`` reads only files
under the xacro's own folder and package, the packages found by ``$(find)`` and the folders given
as ``--package-dir``.
"""

from __future__ import annotations

import ast
import builtins
import contextlib
import xml.parsers.expat
from pathlib import Path
from typing import Callable, Iterable

from ..errors import RobotError

_INTROSPECTION = frozenset({
    "gi_frame", "gi_code", "gi_yieldfrom", "cr_frame", "cr_code", "cr_await", "ag_frame", "ag_code", "ag_await",
    "f_back", "f_globals", "f_locals", "f_builtins", "f_code", "tb_frame", "tb_next", "mro", "func_globals",
    "func_code", "im_func", "im_self", "format_map",
})
"""Attributes that lead from a value to frames, code objects or the class hierarchy."""

_EVAL_BUILTINS = {name: getattr(builtins, name) for name in (
    "abs", "min", "max", "round", "int", "float", "str", "bool", "len", "pow", "True", "False", "None")}
"""The builtins ``$(eval ...)`` may use (roslaunch's own examples need no more)."""


MAX_RESULT_BITS = 4096
"""Bits an integer ``**``, ``<<`` or ``*`` in a xacro expression may produce (no URDF value needs more)."""

MAX_REPEAT = 1_000_000
"""Items a string or list repetition (``'a' * n``) in a xacro expression may produce."""


class _Refused(Exception):
    """An expression urdfcal will not evaluate (message: why)."""


def check_expression(expr: str, eval_builtins: Iterable[str] | None = None) -> None:
    """Refuse a xacro expression that could reach beyond plain values (see the module docstring).

    Args:
        expr: the Python expression text (inside ``${}`` or ``$(eval )``).
        eval_builtins: for ``$(eval)``, the names it may call (None: no call restriction).

    Raises:
        _Refused: naming the offending identifier; nothing of ``expr`` has been evaluated.
    """
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError:
        return  # xacro's own compile reports it
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Name):
            names.append(node.id)
        elif isinstance(node, ast.Attribute):
            names.append(node.attr)
        elif isinstance(node, ast.keyword) and node.arg:
            names.append(node.arg)
        elif isinstance(node, ast.arg):
            names.append(node.arg)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if "__" in node.value or "_module" in node.value:
                raise _Refused(f"the string {node.value[:60]!r} names a dunder or _module")
        for name in names:
            if name.startswith("_") or "_module" in name:
                raise _Refused(f"'{name}' (a name starting with '_', or a dunder/_module, is never needed by a xacro)")
            if name in _INTROSPECTION:
                raise _Refused(f"'{name}' (frame, code or class-hierarchy introspection)")
        if eval_builtins is not None and isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            if node.func.id not in eval_builtins:
                raise _Refused(f"call of '{node.func.id}' (allowed in $(eval): {', '.join(sorted(eval_builtins))})")


def _bits(value) -> int:
    return abs(value).bit_length() if isinstance(value, int) else 0


def _guard_pow(a, b):
    if isinstance(a, int) and isinstance(b, int) and b > 0 and abs(a) > 1 and b * _bits(a) > MAX_RESULT_BITS:
        raise _Refused(f"an integer power of more than {MAX_RESULT_BITS} bits (a URDF value never needs one)")
    return a ** b


def _guard_shift(a, b):
    if isinstance(a, int) and isinstance(b, int) and b > 0 and b + _bits(a) > MAX_RESULT_BITS:
        raise _Refused(f"a shift to more than {MAX_RESULT_BITS} bits (a URDF value never needs one)")
    return a << b


def _guard_mul(a, b):
    if isinstance(a, int) and isinstance(b, int) and _bits(a) + _bits(b) > MAX_RESULT_BITS:
        raise _Refused(f"an integer product of more than {MAX_RESULT_BITS} bits (a URDF value never needs one)")
    for seq, n in ((a, b), (b, a)):
        if isinstance(seq, (str, bytes, list, tuple)) and isinstance(n, int) and len(seq) * n > MAX_REPEAT:
            raise _Refused(f"a repetition of more than {MAX_REPEAT} items")
    return a * b


_GUARDS = {ast.Pow: "urdfcal_guard_pow", ast.LShift: "urdfcal_guard_shift", ast.Mult: "urdfcal_guard_mul"}
_GUARD_FUNCTIONS = {"urdfcal_guard_pow": _guard_pow, "urdfcal_guard_shift": _guard_shift,
                    "urdfcal_guard_mul": _guard_mul}


class _GuardArithmetic(ast.NodeTransformer):
    """``a ** b`` → ``urdfcal_guard_pow(a, b)`` (and ``<<``, ``*``): the guards bound the result."""

    def visit_BinOp(self, node: ast.BinOp):
        self.generic_visit(node)
        name = _GUARDS.get(type(node.op))
        if name is None:
            return node
        return ast.copy_location(ast.Call(ast.Name(name, ast.Load()), [node.left, node.right], []), node)


def guarded_code(expr: str):
    """The compiled expression with ``**``, ``<<`` and ``*`` through the guards (None on a syntax
    error: xacro's own compile reports it)."""
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError:
        return None
    tree = ast.fix_missing_locations(_GuardArithmetic().visit(tree))
    return compile(tree, "<expression>", "eval")


def _inside(path: Path, roots: list[Path]) -> bool:
    real = path.resolve()
    return any(real == root or root in real.parents for root in roots)


def _enclosing_package(folder: Path) -> Path | None:
    return next((f for f in [folder, *folder.parents] if (f / "package.xml").is_file()), None)


@contextlib.contextmanager
def _guarded(path: Path, package_root: Callable[[str], Path | None], unfound: list[str], refused: list[str],
             extra_dirs: Iterable[Path]):
    """Route ``$(find pkg)`` to ``package_root`` and guard expressions and ``load_yaml`` while
    expanding ``path`` (xacro's module state restored after); names of packages not found are
    appended to ``unfound``, refusals (one line each) to ``refused``.

    xacro evaluates ``${}`` through its module function ``safe_eval``, ``$(eval)`` through
    ``substitution_args._eval`` and ``$(find)`` through ``substitution_args._eval_find``: those
    are swapped for the duration of one expansion, and ``load_yaml``/``vars`` in its symbol table.
    """
    import xacro
    from xacro import substitution_args

    folder = path.resolve().parent
    roots = [folder, *(Path(d).resolve() for d in extra_dirs)]
    enclosing = _enclosing_package(folder)
    if enclosing is not None:
        roots.append(enclosing.resolve())

    def find(pkg: str) -> str:
        root = package_root(pkg)
        if root is None:
            unfound.append(pkg)
            raise LookupError(pkg)
        roots.append(Path(root).resolve())
        return str(root)

    def refuse(why: str) -> _Refused:
        refused.append(why)
        return _Refused(why)

    original_safe_eval = xacro.safe_eval

    def safe_eval(expr, globals, locals=None):
        try:
            check_expression(expr)
            code = guarded_code(expr)
            if code is None:
                return original_safe_eval(expr, globals, locals)
            for name, guard in _GUARD_FUNCTIONS.items():  # xacro's symbol table (restored after)
                dict.__setitem__(globals, name, guard)
            globals.update(__builtins__={})  # disable default builtins, as xacro does
            return eval(code, globals, locals)
        except _Refused as exc:
            raise refuse(f"expression '${{{_shown(expr)}}}' refused: {exc}") from None

    original_eval = substitution_args._eval

    def eval_(s, context):
        try:
            check_expression(s, _EVAL_BUILTINS)
        except _Refused as exc:
            raise refuse(f"expression '$(eval {_shown(s)})' refused: {exc}") from None
        context.setdefault("arg", {})
        def arg(name):
            return substitution_args.convert_value(substitution_args._eval_arg(name, args=context["arg"]), "auto")

        functions = {"arg": arg,
                     "dirname": lambda: substitution_args._eval_dirname(context["filename"])}
        functions.update(substitution_args._eval_dict)
        code = guarded_code(s)
        scope = {"__builtins__": dict(_EVAL_BUILTINS), **_GUARD_FUNCTIONS}
        try:
            return str(eval(code if code is not None else s, scope, substitution_args._DictWrapper(context["arg"], functions)))
        except _Refused as exc:
            raise refuse(f"expression '$(eval {_shown(s)})' refused: {exc}") from None

    original_load_yaml = xacro.load_yaml

    def load_yaml(filename):
        target = Path(xacro.abs_filename_spec(str(filename)))
        if not _inside(target, roots):
            raise refuse(f"load_yaml('{filename}') refused: the file is outside the xacro's folders and packages "
                         "(give its package with --package-dir NAME=DIR, LoadOptions.package_dirs in Python)")
        from ..files import check_yaml, read_input_text  # a regular file, size-limited, no aliases

        try:
            check_yaml(read_input_text(target, "YAML", _Refused), f"load_yaml('{filename}')", _Refused)
        except _Refused as exc:
            raise refuse(f"load_yaml('{filename}') refused: {exc}") from None
        return original_load_yaml(filename)

    def public_vars(*args):
        if args and isinstance(args[0], type):
            raise refuse(f"python.vars() of the class '{args[0].__name__}' refused (class-hierarchy introspection)")
        return {k: v for k, v in vars(*args).items() if not str(k).startswith("_")}

    table = xacro._global_symbols
    saved = {"load_yaml": table.get("load_yaml"), "xacro.load_yaml": table["xacro"].get("load_yaml"),
             "python.vars": table["python"].get("vars")}
    xacro.safe_eval, substitution_args._eval = safe_eval, eval_
    original_find, substitution_args._eval_find = substitution_args._eval_find, find
    dict.__setitem__(table, "load_yaml", load_yaml)
    dict.__setitem__(table["xacro"], "load_yaml", load_yaml)
    dict.__setitem__(table["python"], "vars", public_vars)
    try:
        yield
    finally:
        for name in _GUARD_FUNCTIONS:
            dict.pop(table, name, None)
        xacro.safe_eval, substitution_args._eval, substitution_args._eval_find = original_safe_eval, original_eval, original_find
        dict.__setitem__(table, "load_yaml", saved["load_yaml"])
        dict.__setitem__(table["xacro"], "load_yaml", saved["xacro.load_yaml"])
        dict.__setitem__(table["python"], "vars", saved["python.vars"])


def expand_xacro(path: Path, args: dict[str, str], package_root: Callable[[str], Path | None],
                 package_dirs: Iterable[Path] = ()) -> tuple[str, list[Path]]:
    """Plain URDF text of xacro file ``path`` with ``args`` (``name:=value``), and its includes.

    ``package_dirs`` (the ``--package-dir`` folders) are where ``load_yaml`` may read besides
    the xacro's folder, its package and the packages ``$(find)`` resolved.

    Raises:
        RobotError: one line naming the file when xacro fails (unknown property or macro,
            missing include, missing argument, bad XML), or when an expression or a
            ``load_yaml`` is refused (see the module docstring).
    """
    import xacro

    xacro.all_includes = []
    unfound: list[str] = []
    refused: list[str] = []
    try:
        with _guarded(Path(path), package_root, unfound, refused, package_dirs):
            doc = xacro.process_file(str(path), mappings=dict(args))
    except (LookupError, xacro.XacroException, xacro.substitution_args.ArgException, _Refused) as exc:
        if refused:
            raise RobotError(f"{path}: xacro: {refused[0]} (expanding a xacro runs its expressions)") from None
        if unfound:
            raise RobotError(f"{path}: $(find {unfound[0]}): package '{unfound[0]}' not found "
                             f"(give --package-dir {unfound[0]}=DIR, LoadOptions.package_dirs in Python)") from None
        raise RobotError(f"{path}: xacro: {_one_line(exc)}") from None
    except xml.parsers.expat.ExpatError as exc:
        raise RobotError(f"{path}: xacro: malformed XML ({exc})") from None
    except OSError as exc:
        raise RobotError(f"{path}: xacro: cannot read {exc.filename or ''} ({exc.strerror})") from None
    except RecursionError:
        raise RobotError(f"{path}: xacro: macros or includes nested too deep (a macro that calls itself, or a file "
                         "that includes itself?)") from None
    except (NameError, SyntaxError, TypeError, ValueError, ArithmeticError, AttributeError, KeyError, IndexError) as exc:
        if refused:
            raise RobotError(f"{path}: xacro: {refused[0]} (expanding a xacro runs its expressions)") from None
        raise RobotError(f"{path}: xacro: {type(exc).__name__}: {_one_line(exc)}") from None
    includes = [Path(f) for f in dict.fromkeys(xacro.all_includes)]
    return doc.toprettyxml(indent="  "), includes


def _shown(expr) -> str:
    text = " ".join(str(expr).split())
    return text if len(text) <= 60 else text[:57] + "..."


def _one_line(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


