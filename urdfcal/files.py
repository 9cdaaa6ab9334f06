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
from pathlib import Path
from typing import Callable, Iterable

from .errors import OutputError, UrdfcalError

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
    Outside the main thread (where handlers cannot be set: ``signal.signal`` raises ValueError)
    nothing is held.
    """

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


class _Target:
    """One output of the plan: its path, temporary file, backup and state."""

    __slots__ = ("path", "real", "what", "tmp", "backup", "published")

    def __init__(self, path: Path, real: Path, what: str, tmp: Path | None = None, backup: Path | None = None,
                 published: bool = False) -> None:
        self.path = path  # as the user gave it (for messages)
        self.real = real  # real folder / name
        self.what = what
        self.tmp = tmp
        self.backup = backup
        self.published = published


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
        """Stage ``data`` (str is written as UTF-8; a character UTF-8 cannot hold, such as an
        undecodable file name's escape, becomes '?') for the output ``path``."""
        raw = data.encode("utf-8", "replace") if isinstance(data, str) else data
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


# --- the input layer ------------------------------------------------------------------------------
#
# Every file a command reads goes through :func:`read_input` (bytes) or :func:`read_input_text`
# (UTF-8 text), and every YAML document through :func:`load_yaml`: one code path, so a new command
# cannot forget a check. The rules: the path names a regular file (following a symbolic link is
# fine, the file it reaches must be regular: a FIFO would block, ``/dev/zero`` never ends), opened
# without blocking and checked on the open descriptor (no race between the check and the read);
# at most ``limit`` bytes (refused beyond, with the size in the message); YAML without anchors or
# aliases (the "billion laughs" expansion) and nested at most :data:`YAML_MAX_DEPTH` deep. Messages
# quote at most :data:`QUOTE_LIMIT` characters of any input value (:func:`quoted`).

INPUT_LIMIT = 512 * 1024 * 1024
"""Bytes: the largest input file read (data CSV, streams, URDF, plans): a 7-joint stream at 1 kHz
for an hour is ~300 MB; beyond is a mistake (a disk image, a video) and reading it would exhaust
memory."""

SMALL_INPUT_LIMIT = 1024 * 1024
"""Bytes: the largest configuration file read (profiles, UR kinematics YAML: a few KB)."""

YAML_MAX_DEPTH = 32
"""Nesting levels a YAML document may have (a UR kinematics file has 3)."""

QUOTE_LIMIT = 80
"""Characters of an input value quoted in an error message."""


def quoted(value: object, limit: int = QUOTE_LIMIT) -> str:
    """``repr``-like quote of an input value for an error message, cut to ``limit`` characters
    (never an unbounded value: a YAML alias bomb or a 1 GB line must not become the message)."""
    if isinstance(value, (list, tuple, dict, set)):
        text = f"a {type(value).__name__} of {len(value)} item(s)"
        return text
    text = str(value) if not isinstance(value, float) else repr(float(value))
    text = " ".join(text[: limit * 4].split())
    return repr(text if len(text) <= limit else text[: limit - 3] + "...")


def _size_text(n: int) -> str:
    for unit, scale in (("GB", 1 << 30), ("MB", 1 << 20), ("KB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} bytes"


def read_input(path: Path | str, what: str, error: type[Exception] = UrdfcalError, limit: int = INPUT_LIMIT) -> bytes:
    """The bytes of the input file ``path`` under the rules above.

    Args:
        path: the file (a symbolic link to a regular file is followed).
        what: what it is, for messages (``data``, ``--kinematics``, ``URDF``).
        error: the exception class raised (one line naming the file), e.g. ``DataError``.
        limit: most bytes read.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise error(f"{path}: no such {what} file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder; give a {what} file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} file ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{path}: is {_kind(st.st_mode)}; give a regular {what} file")
        if st.st_size > limit:
            raise error(f"{path}: {_size_text(st.st_size)}, more than the {_size_text(limit)} urdfcal reads as "
                        f"a {what} file (the wrong file?)")
        chunks = []
        size = 0
        while True:
            chunk = os.read(fd, min(1 << 20, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
            if size > limit:  # the file grew while read
                raise error(f"{path}: more than the {_size_text(limit)} urdfcal reads as a {what} file")
        return b"".join(chunks)
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} file ({exc.strerror})") from None
    finally:
        os.close(fd)


def read_input_text(path: Path | str, what: str, error: type[Exception] = UrdfcalError,
                    limit: int = INPUT_LIMIT) -> str:
    """:func:`read_input` decoded as UTF-8 (a byte-order mark dropped)."""
    data = read_input(path, what, error, limit)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start}); save the {what} file as UTF-8") from None


def load_yaml(text: str, where: str, error: type[Exception] = UrdfcalError, max_depth: int = YAML_MAX_DEPTH):
    """A YAML document of plain values (PyYAML's safe loader), refusing anchors and aliases
    and nesting deeper than ``max_depth``; ``where`` names the file in the one-line errors.

    The events are scanned first (:func:`check_yaml`; PyYAML's parser keeps a stack, it does
    not recurse), so nothing is composed (recursively) or expanded before the checks pass.
    """
    import yaml

    check_yaml(text, where, error, max_depth)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        m = getattr(exc, "problem_mark", None)
        line = f":{m.line + 1}" if m is not None else ""
        problem = getattr(exc, "problem", None) or "syntax error"
        raise error(f"{where}{line}: is not valid YAML ({' '.join(str(problem).split())[:QUOTE_LIMIT]})") from None


def check_yaml(text: str, where: str, error: type[Exception] = UrdfcalError, max_depth: int = YAML_MAX_DEPTH) -> None:
    """Refuse YAML text with anchors or aliases, or nested deeper than ``max_depth`` (see
    :func:`load_yaml`), before any loader composes it (xacro's ``load_yaml`` included)."""
    import yaml

    def mark(event) -> str:
        m = getattr(event, "start_mark", None)
        return f":{m.line + 1}" if m is not None else ""

    try:
        depth = 0
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
                raise error(f"{where}{mark(event)}: YAML anchors and aliases (& and *) are refused: a "
                            "configuration file does not need them, and they can expand without limit")
            if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                depth += 1
                if depth > max_depth:
                    raise error(f"{where}{mark(event)}: YAML nested more than {max_depth} levels deep; refused")
            elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                depth -= 1
    except yaml.YAMLError as exc:
        m = getattr(exc, "problem_mark", None)
        line = f":{m.line + 1}" if m is not None else ""
        problem = getattr(exc, "problem", None) or "syntax error"
        raise error(f"{where}{line}: is not valid YAML ({' '.join(str(problem).split())[:QUOTE_LIMIT]})") from None


# --- a file that grows while the command runs -------------------------------------------------------

def _lock(fd: int) -> bool:
    """An exclusive advisory lock on the open file ``fd`` without waiting; False when another
    process holds one (True where locks are not supported: nothing to coordinate with)."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError:
        return True  # a file system without locks
    return True


class GrowingFile:
    """An output file written line by line while a command runs (``record``'s CSV), under the
    rules of :class:`OutputPlan` and with ``calibrate``'s ``--force`` / ``--resume`` meaning.

    - New (no ``force``, no ``resume``; or a target that does not exist): the target is created
      at :meth:`open` with ``O_EXCL | O_NOFOLLOW`` (a name someone created or planted as a
      symbolic link in the meantime is refused, never written through) and locked; if nothing is
      appended, :meth:`close` removes it again (a run that captured nothing leaves no file).
    - ``force``: the existing target (a regular file, not an input, not locked by another
      process) stays as it is until the first :meth:`append`, which writes a new file (created
      exclusively beside it, locked) and moves it into place with ``os.replace``: a hard link's
      other name and a run that captured nothing keep the old content.
    - ``resume``: the existing target is opened without following links, locked, read back
      (:attr:`old_text`, with a partial last line cut off: :attr:`dropped` bytes) and appended to.

    The lock (``flock``, held from :meth:`open` to :meth:`close`) makes a second writer on the
    same file fail at once, in one line, whichever mode it uses. Each :meth:`append` is one
    ``os.write`` and an ``fsync``: a kill loses no appended line and leaves no half line.
    Errors are :class:`~urdfcal.errors.OutputError`, one line naming the path.
    """

    BUSY = "another process (a second urdfcal record?) is writing it; give another --out or stop that one"

    def __init__(self, path: Path | str, header: list[str], inputs: Iterable[Path | str | None] = (),
                 force: bool = False, resume: bool = False, what: str = "--out"):
        if force and resume:
            raise OutputError(f"{what} {path}: --resume and --force: give one (continue the file, or replace it)")
        self.path, self.header, self.what = Path(path), list(header), what
        self._inputs = list(inputs)
        self.force, self.resume = force, resume
        self._fd: int | None = None
        self._old_fd: int | None = None  # force: the file being replaced, locked until then
        self._tmp: Path | None = None  # force: the new file until the first append
        self._created = False  # this object created the target (new mode)
        self._written = False  # something was appended
        self._identity: tuple[int, int] | None = None
        self._notes: list[str] = []  # comment lines waiting for the first row (:meth:`note`)
        self.resumed = False
        self.old_text = ""
        self.dropped = 0

    def _busy_check(self) -> None:
        """Refuse an existing target another process holds locked (whatever our mode)."""
        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0))
        except OSError:
            return  # absent, a link, unreadable: the plan's checks say what is wrong
        try:
            if stat.S_ISREG(os.fstat(fd).st_mode) and not _lock(fd):
                raise OutputError(f"{self.what} {self.path}: {self.BUSY}")
        finally:
            os.close(fd)  # closing drops a lock we took just to test

    def open(self) -> "GrowingFile":
        """Check the target and take it (see the class docstring); returns self."""
        exists = os.path.lexists(self.path)
        self._busy_check()
        if exists and not (self.force or self.resume):
            raise OutputError(f"{self.what} {self.path} exists: --resume to continue it, --force to replace it")
        plan = OutputPlan(self._inputs, force=True)
        plan.file(self.path, self.what)  # folder exists, not an input, a regular file if it exists
        plan.discard()
        flags = os.O_WRONLY | os.O_APPEND | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
        if exists and self.resume:
            self._open_resumed(flags)
        elif exists:  # force: replaced at the first append; the old file locked until then
            try:
                self._old_fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0))
            except OSError as exc:
                raise OutputError(f"{self.what} {self.path}: cannot open it ({exc.strerror})") from None
            if not _lock(self._old_fd):
                self.close()
                raise OutputError(f"{self.what} {self.path}: {self.BUSY}")
            with _blocked_signals():
                try:
                    fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name[:80]}.", suffix=".urdfcal-tmp",
                                               dir=self.path.parent)
                except OSError as exc:
                    raise OutputError(f"{self.what} {self.path}: cannot write in {self.path.parent} "
                                      f"({exc.strerror})") from None
                self._fd, self._tmp = fd, Path(tmp)
            _lock(fd)
            umask = os.umask(0)
            os.umask(umask)
            os.fchmod(fd, 0o666 & ~umask)
        else:
            with _blocked_signals():
                try:
                    fd = os.open(self.path, flags | os.O_CREAT | os.O_EXCL, 0o666)
                except FileExistsError:
                    raise OutputError(f"{self.what} {self.path}: was created by someone else meanwhile (another "
                                      "urdfcal record?); not written") from None
                except OSError as exc:
                    raise OutputError(f"{self.what} {self.path}: cannot create it ({exc.strerror})") from None
                self._fd, self._created = fd, True
            if not _lock(fd):
                self.close()
                raise OutputError(f"{self.what} {self.path}: {self.BUSY}")
            st = os.fstat(fd)
            self._identity = (st.st_dev, st.st_ino)
        return self

    def _open_resumed(self, flags: int) -> None:
        try:
            fd = os.open(self.path, (flags & ~os.O_WRONLY) | os.O_RDWR | os.O_NONBLOCK)
        except OSError as exc:
            raise OutputError(f"{self.what} {self.path}: cannot open it to continue ({exc.strerror})") from None
        self._fd = fd
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            self.close()
            raise OutputError(f"{self.what} {self.path}: is {_kind(st.st_mode)}; only a regular file can be continued")
        if not _lock(fd):
            self.close()
            raise OutputError(f"{self.what} {self.path}: {self.BUSY}")
        if st.st_size > INPUT_LIMIT:
            self.close()
            raise OutputError(f"{self.what} {self.path}: {_size_text(st.st_size)}; not a file urdfcal record wrote")
        data = b""
        while True:
            chunk = os.pread(fd, 1 << 20, len(data))
            if not chunk:
                break
            data += chunk
        end = data.rfind(b"\n") + 1
        try:
            self.old_text = data[:end].decode("utf-8")
        except UnicodeDecodeError:
            self.close()
            raise OutputError(f"{self.what} {self.path}: not UTF-8 text (not a file urdfcal record wrote?)") from None
        self.dropped = len(data) - end
        self.resumed = True
        self._written = True
        self._identity = (st.st_dev, st.st_ino)

    def cut_partial_line(self) -> None:
        """Drop the partial last line :meth:`open` found when resuming (``dropped`` bytes)."""
        if self._fd is not None and self.dropped:
            os.ftruncate(self._fd, os.fstat(self._fd).st_size - self.dropped)

    def note(self, lines: list[str]) -> None:
        """Lines (comments) that belong in the file only beside rows: appended at once to a file
        that holds rows, else kept until the next :meth:`append` (dropped if none comes)."""
        if self._written:
            self.append(lines)
        else:
            self._notes.extend(lines)

    def append(self, lines: list[str]) -> None:
        """Append ``lines`` (the header first, on the first append of a new file)."""
        if self._fd is None:
            raise OutputError(f"{self.what} {self.path}: internal error, appended before open() or after close()")
        lines = self._notes + list(lines)
        self._notes = []
        if not self._written:
            lines = self.header + lines
        data = "".join(line.rstrip("\n") + "\n" for line in lines).encode("utf-8", "replace")
        os.write(self._fd, data)
        os.fsync(self._fd)
        if self._tmp is not None:  # force: the new file takes the target's place now
            try:
                st = os.lstat(self.path)
            except FileNotFoundError:
                st = None
            if st is not None and not stat.S_ISREG(st.st_mode):
                raise OutputError(f"{self.what} {self.path}: became {_kind(st.st_mode)} meanwhile; not replaced "
                                  f"(the rows so far are in {self._tmp})")
            with _blocked_signals():
                os.replace(self._tmp, self.path)
                self._tmp = None
            self._release_old()
        self._written = True

    def replace_all(self, lines: list[str]) -> None:
        """Rewrite the whole file (header first) atomically; later appends go to the new file."""
        with _blocked_signals():
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name[:80]}.", suffix=".urdfcal-tmp", dir=self.path.parent)
        try:
            umask = os.umask(0)
            os.umask(umask)
            os.fchmod(fd, 0o666 & ~umask)
            _lock(fd)
            os.write(fd, "".join(line.rstrip("\n") + "\n" for line in self.header + lines).encode("utf-8", "replace"))
            os.fsync(fd)
            os.replace(tmp, self.path)
        except BaseException:
            os.close(fd)
            _unlink(Path(tmp))
            raise
        old, self._fd = self._fd, fd
        if old is not None:
            os.close(old)
        st = os.fstat(fd)
        self._identity, self._created, self._written = (st.st_dev, st.st_ino), False, True

    @property
    def written(self) -> bool:
        """Whether the target holds what this run (or the run it resumed) wrote."""
        return self._written

    def close(self) -> None:
        """Release the file; a new target nothing was appended to is removed, a forced run's
        unused new file too (the old target unchanged)."""
        with _blocked_signals():
            if self._tmp is not None:
                _unlink(self._tmp)
                self._tmp = None
            if self._created and not self._written and self._identity is not None:
                if _identity_nofollow(self.path) == self._identity:
                    _unlink(self.path)
                self._created = False
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None
            self._release_old()

    def _release_old(self) -> None:
        if self._old_fd is not None:
            os.close(self._old_fd)
            self._old_fd = None

    def __enter__(self) -> "GrowingFile":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


def _identity_nofollow(path: Path) -> tuple[int, int] | None:
    try:
        st = os.lstat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino
