"""All-or-nothing output files: declare every output and input, validate, stage, publish.

A command builds an :class:`OutputPlan` before any computation:

- ``plan.file(path, what)`` declares an output file and checks it at once: its folder exists
  (or is declared with ``plan.folder``), an existing target is a regular file (never a FIFO,
  device, socket, directory or symbolic link, even with ``force``), it is not one of the
  command's inputs (compared by real path and by inode, so symlinks, ``..`` and hard links do
  not get through), no two outputs are the same file, and an existing file needs ``force``.
- ``plan.stage(path, data)`` writes the content to a temporary file in the target's folder
  (``plan.stage_with`` lets a writer fill the temporary path itself).
- ``plan.publish()`` moves every staged file into place. Without ``force`` a target is created
  with ``os.link``, which fails if another process created the name in the meantime; with
  ``force`` the target is re-checked and replaced with ``os.replace``. If any step fails, the
  targets already published are rolled back (replaced files restored).
- Leaving the ``with plan:`` block (normally, or by an exception such as KeyboardInterrupt or
  the CLI's SIGTERM/SIGHUP exception) removes every temporary file left and, unless something
  was published, the empty folders the plan created. SIGINT, SIGTERM, SIGHUP and SIGQUIT are
  held while a folder or temporary file is created and recorded, so none falls between the two.

The only error raised is :class:`~urdfcal.errors.OutputError`, one line naming the path.
"""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from .errors import OutputError

HELD_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT")
                     if hasattr(signal, name))
"""Signals held while a folder or temporary file is created and recorded, or files are moved
into place: acted on right after, when the plan knows what to clean up."""


def _blocked_signals():
    """Hold :data:`HELD_SIGNALS` while a folder or temporary file is created and recorded.

    A thread mask (``pthread_sigmask``) is not enough: a signal sent to the process is delivered
    to any thread that does not block it (numerical libraries start some), and Python then runs
    the handler in the main thread at once. So for the duration, each held signal's handler is
    one that only notes it; on leaving, the previous handlers are back and each noted signal is
    raised again, to act as it would have (the CLI's: an exception that unwinds the plan).
    Outside the main thread (where handlers cannot be set) nothing is held.
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        return contextlib.nullcontext()

    @contextlib.contextmanager
    def hold():
        pending: list[int] = []

        def note(signum, _frame):
            pending.append(signum)

        previous = {}
        try:
            for signum in HELD_SIGNALS:
                try:
                    previous[signum] = signal.signal(signum, note)
                except (OSError, ValueError):
                    continue
            yield
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, signal.SIG_DFL if handler is None else handler)
            for signum in dict.fromkeys(pending):
                signal.raise_signal(signum)

    return hold()


def _identity(path: Path) -> tuple[int, int] | None:
    """(device, inode) of the file ``path`` names (following links), or None if absent."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return name
    return "not a regular file"


@dataclass
class _Target:
    path: Path  # as the user gave it (for messages)
    real: Path  # real folder / name
    what: str
    tmp: Path | None = None
    backup: Path | None = None
    published: bool = False


class OutputPlan:
    """The outputs of one command run; see the module docstring.

    Args:
        inputs: every file the command reads (missing ones are ignored here; an existing one
            must be a regular file: reading a FIFO or device would block or never end).
        force: replace existing regular files that are not inputs.
    """

    def __init__(self, inputs: Iterable[Path | str | None], force: bool = False):
        self.force = force
        self._inputs: list[tuple[Path, str]] = []  # (real path, as given)
        self._input_ids: dict[tuple[int, int], str] = {}
        for p in inputs:
            if p is None:
                continue
            self._inputs.append((Path(os.path.realpath(p)), str(p)))
            try:
                st = os.stat(p)
            except OSError:
                continue
            if not stat.S_ISREG(st.st_mode):
                raise OutputError(f"{p}: is {_kind(st.st_mode)}; give a regular file as input")
            self._input_ids[(st.st_dev, st.st_ino)] = str(p)
        self._targets: dict[Path, _Target] = {}
        self._folders: list[Path] = []  # declared folders to create, parents first
        self._created: list[Path] = []  # folders this plan made

    # -- declaring -------------------------------------------------------------------------
    def folder(self, path: Path | str, what: str = "--out") -> Path:
        """Declare a folder for outputs; it is created (with missing parents) when first needed."""
        path = Path(path)
        missing = []
        p = path
        while not os.path.lexists(p):
            missing.append(p)
            if p.parent == p:
                break
            p = p.parent
        if os.path.lexists(p) and not p.is_dir():
            raise OutputError(f"{what} {path}: {p} is not a folder")
        for m in reversed(missing):
            if m not in self._folders:
                self._folders.append(m)
        return path

    def file(self, path: Path | str, what: str = "--out") -> Path:
        """Declare and check one output file; returns it as a Path."""
        if isinstance(path, str) and path.endswith(("/", os.sep)):
            raise OutputError(f"{what} {path}: ends with '/', which names a folder; give a file name")
        path = Path(path)
        if path.name in ("", ".", ".."):
            raise OutputError(f"{what} {path}: names a folder, not a file")
        parent = path.parent
        if not parent.is_dir() and parent not in self._folders:
            if os.path.lexists(parent):
                raise OutputError(f"{what} {path}: {parent} is not a folder")
            raise OutputError(f"{what} {path}: folder {parent} does not exist (create it first)")
        real = Path(os.path.realpath(parent)) / path.name if parent.is_dir() else Path(os.path.abspath(path))
        self._check_target(path, real, what)
        if real in self._targets:
            other = self._targets[real]
            raise OutputError(f"{what} {path}: the same file as {other.what} {other.path}; give different files")
        ident = _identity(path)
        for t in self._targets.values():
            if ident is not None and _identity(t.path) == ident:
                raise OutputError(f"{what} {path}: the same file as {t.what} {t.path}; give different files")
        self._targets[real] = _Target(path, real, what)
        return path

    def _check_target(self, path: Path, real: Path, what: str) -> None:
        for inp, given in self._inputs:
            if inp == real:
                raise OutputError(f"{what} {path}: refusing to overwrite an input file ({given})")
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            return
        except OSError as exc:
            raise OutputError(f"{what} {path}: cannot check it ({exc.strerror})") from None
        if stat.S_ISLNK(st.st_mode):
            raise OutputError(f"{what} {path}: is a symbolic link; refusing to write through or replace it "
                              "(name the file itself)")
        if not stat.S_ISREG(st.st_mode):
            raise OutputError(f"{what} {path}: is {_kind(st.st_mode)}; only a regular file can be replaced")
        same = self._input_ids.get((st.st_dev, st.st_ino))
        if same is not None:
            raise OutputError(f"{what} {path}: refusing to overwrite an input file ({same}, same file)")
        if not self.force:
            raise OutputError(f"{what} {path}: exists (use --force to replace it; force=True in Python)")

    @property
    def paths(self) -> list[Path]:
        """The declared output files, in declaration order."""
        return [t.path for t in self._targets.values()]

    # -- staging ---------------------------------------------------------------------------
    def _target(self, path: Path | str) -> _Target:
        path = Path(path)
        for t in self._targets.values():
            if t.path == path:
                return t
        raise KeyError(f"{path} was not declared as an output")

    def _make_folders(self, upto: Path) -> None:
        for f in self._folders:
            if f in (upto, *upto.parents) and not f.exists():
                with _blocked_signals():  # a signal between mkdir and the record would leave it behind
                    try:
                        f.mkdir()
                    except OSError as exc:
                        raise OutputError(f"{f}: cannot create the folder ({exc.strerror})") from None
                    self._created.append(f)

    def stage_with(self, path: Path | str, fill: Callable[[Path], None]) -> Path:
        """Create the target's temporary file and let ``fill(tmp_path)`` write it; returns ``path``."""
        t = self._target(path)
        self._make_folders(t.path.parent)
        with _blocked_signals():
            try:
                fd, tmp = tempfile.mkstemp(prefix=f".{t.path.name[:80]}.", suffix=".urdfcal-tmp", dir=t.path.parent)
            except OSError as exc:
                raise OutputError(f"{t.what} {t.path}: cannot write in {t.path.parent} ({exc.strerror})") from None
            os.close(fd)
            self._discard_tmp(t)
            t.tmp = Path(tmp)
        try:
            fill(t.tmp)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(t.tmp, 0o666 & ~umask)  # mkstemp makes 0600: give the file ordinary permissions
        except OSError as exc:
            raise OutputError(f"{t.what} {t.path}: cannot write ({exc.strerror})") from None
        return t.path

    def stage(self, path: Path | str, data: bytes | str) -> Path:
        """Stage ``data`` (str is written as UTF-8) for the output ``path``."""
        raw = data.encode("utf-8") if isinstance(data, str) else data
        def fill(tmp: Path) -> None:
            tmp.write_bytes(raw)

        return self.stage_with(path, fill)

    # -- publishing ------------------------------------------------------------------------
    def publish(self) -> list[Path]:
        """Move every staged file into place, all or none; returns the published paths."""
        unstaged = [t.path for t in self._targets.values() if t.tmp is None]
        if unstaged:
            raise OutputError(f"{unstaged[0]}: internal error, output declared but never built")
        with _blocked_signals():
            try:
                for t in self._targets.values():
                    self._publish_one(t)
            except BaseException:
                self._roll_back()
                raise
            for t in self._targets.values():
                if t.backup is not None:
                    _unlink(t.backup)
                    t.backup = None
        return self.paths

    def _publish_one(self, t: _Target) -> None:
        assert t.tmp is not None, "published before it was staged"
        try:
            st = os.lstat(t.path)
        except FileNotFoundError:
            st = None
        if st is None or not self.force:
            try:
                os.link(t.tmp, t.path)
            except FileExistsError:
                raise OutputError(f"{t.what} {t.path}: was created by someone else meanwhile; not replaced "
                                  "(use --force to replace it; force=True in Python)") from None
            except OSError as exc:
                if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
                    raise OutputError(f"{t.what} {t.path}: cannot write ({exc.strerror})") from None
                self._publish_exclusive(t)
            _unlink(t.tmp)
        else:
            self._check_target(t.path, t.real, t.what)  # still a regular file, not an input
            fd, backup = tempfile.mkstemp(prefix=f".{t.path.name[:80]}.", suffix=".urdfcal-old", dir=t.path.parent)
            os.close(fd)
            os.unlink(backup)
            try:
                os.link(t.path, backup)
                t.backup = Path(backup)
            except OSError:
                t.backup = None  # no hard links here: the old file cannot be restored on failure
            try:
                os.replace(t.tmp, t.path)
            except OSError as exc:
                raise OutputError(f"{t.what} {t.path}: cannot replace it ({exc.strerror})") from None
        t.tmp = None
        t.published = True

    def _publish_exclusive(self, t: _Target) -> None:
        """Fallback where hard links are unsupported: create the target exclusively and copy."""
        assert t.tmp is not None, "published before it was staged"
        try:
            fd = os.open(t.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o666)
        except FileExistsError:
            raise OutputError(f"{t.what} {t.path}: was created by someone else meanwhile; not replaced") from None
        except OSError as exc:
            raise OutputError(f"{t.what} {t.path}: cannot write ({exc.strerror})") from None
        with os.fdopen(fd, "wb") as f:
            f.write(t.tmp.read_bytes())

    def _roll_back(self) -> None:
        for t in self._targets.values():
            if not t.published:
                continue
            if t.backup is not None:
                os.replace(t.backup, t.path)
                t.backup = None
            else:
                _unlink(t.path)
            t.published = False

    # -- clean-up --------------------------------------------------------------------------
    def _discard_tmp(self, t: _Target) -> None:
        if t.tmp is not None:
            _unlink(t.tmp)
            t.tmp = None

    def discard(self) -> None:
        """Remove every temporary file and the folders this plan created (if empty)."""
        with _blocked_signals():
            for t in self._targets.values():
                self._discard_tmp(t)
                if t.backup is not None:
                    _unlink(t.backup)
                    t.backup = None
            if not any(t.published for t in self._targets.values()):
                for f in reversed(self._created):
                    with contextlib.suppress(OSError):
                        f.rmdir()
            self._created.clear()

    def __enter__(self) -> "OutputPlan":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.discard()  # published files stay; a failed publish has rolled itself back


def _unlink(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)


def write_atomically(path: Path | str, data: bytes | str, inputs: Iterable[Path] = (), force: bool = True) -> Path:
    """Write one file all-or-nothing under the same rules (a one-output plan)."""
    with OutputPlan(inputs, force=force) as plan:
        plan.file(path)
        plan.stage(path, data)
        plan.publish()
    return Path(path)
