"""Resolving ``package://NAME/...`` (and plain or ``file://``) references the way ROS users expect.

A package NAME is looked for, in this order:

1. ``--package-dir NAME=DIR`` given by the user (DIR is the package's own folder);
2. an ancestor folder of the URDF named NAME, or containing ``NAME/package.xml``, or whose
   ``package.xml`` declares ``<name>NAME</name>``;
3. each folder of ``ROS_PACKAGE_PATH``: the folder itself if it is NAME, ``DIR/NAME``, ``DIR/*/NAME``;
4. each prefix of ``AMENT_PREFIX_PATH``: ``PREFIX/share/NAME``.

The module touches the file system only to test whether folders and files exist (and to read a
``package.xml``'s name); the environment is passed in, not read here.
"""

from __future__ import annotations

import re
from dataclasses import field
from pathlib import Path
from urllib.parse import unquote

from .._records import record
from ..errors import RobotError

_PACKAGE_NAME = re.compile(rb"<name>\s*([^<\s]+)\s*</name>")


def parse_package_dir(text: str) -> tuple[str, Path]:
    """``NAME=DIR`` of ``--package-dir`` as (name, folder); the folder must exist."""
    name, sep, folder = text.partition("=")
    name = name.strip()
    if not sep or not name or not folder or "/" in name:
        raise RobotError(f"--package-dir '{text}': expected NAME=DIR (e.g. my_robot_description=~/ws/src/my_robot_description)")
    path = Path(folder).expanduser()
    if not path.is_dir():
        raise RobotError(f"--package-dir '{text}': {path} is not a folder")
    return name, path


def package_name(uri: str) -> tuple[str, str]:
    """(NAME, rest) of ``package://NAME/rest``. Slashes right after ``package://`` are skipped, as
    Pinocchio and ROS's resource lookup do: ``package:///talos_data/meshes/x.stl`` (three slashes,
    example-robot-data's talos_full) is package ``talos_data``."""
    name, _, rest = uri[len("package://"):].lstrip("/").partition("/")
    return name, rest


def _declared_name(folder: Path) -> str | None:
    try:
        head = (folder / "package.xml").read_bytes()[:20000]
    except OSError:
        return None
    match = _PACKAGE_NAME.search(head)
    return match.group(1).decode("utf-8", "replace") if match else None


@record(frozen=True)
class PackageResolver:
    """Where the files a URDF refers to are (see module docstring).

    Attributes:
        urdf_dir: folder of the URDF (or xacro) file; relative references start here.
        explicit: (name, folder) pairs from ``--package-dir``, tried first.
        ros_package_path, ament_prefix_path: the environment variables' values ("" if unset).
        extra_mesh_dirs: folders (``--allow-mesh-dir``) whose files the viewer may inline.
    """

    urdf_dir: Path
    explicit: tuple[tuple[str, Path], ...] = ()
    ros_package_path: str = ""
    ament_prefix_path: str = ""
    extra_mesh_dirs: tuple[Path, ...] = ()
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_environment(cls, urdf_path: Path, explicit=(), environ=None, extra_mesh_dirs=()) -> "PackageResolver":
        """A resolver for ``urdf_path`` with the ROS variables of ``environ`` (a mapping)."""
        environ = environ or {}
        return cls(Path(urdf_path).resolve().parent, tuple(explicit), environ.get("ROS_PACKAGE_PATH", ""),
                   environ.get("AMENT_PREFIX_PATH", ""), tuple(Path(d) for d in extra_mesh_dirs))

    def package_root(self, name: str) -> Path | None:
        """The folder of package ``name``, or None if no rule finds it."""
        if name not in self._cache:
            self._cache[name] = self._find(name)
        return self._cache[name]

    def _find(self, name: str) -> Path | None:
        for given, folder in self.explicit:
            if given == name:
                return folder.resolve()
        for folder in [self.urdf_dir, *self.urdf_dir.parents]:
            if folder.name == name or _declared_name(folder) == name:
                return folder
            if (folder / name / "package.xml").is_file():
                return folder / name
        for entry in filter(None, self.ros_package_path.split(":")):
            base = Path(entry)
            if base.name == name and base.is_dir():
                return base.resolve()
            if (base / name).is_dir():
                return (base / name).resolve()
            if base.is_dir():
                for sub in sorted(base.glob(f"*/{name}")):
                    if sub.is_dir():
                        return sub.resolve()
        for prefix in filter(None, self.ament_prefix_path.split(":")):
            share = Path(prefix) / "share" / name
            if share.is_dir():
                return share.resolve()
        return None

    def resolve(self, uri: str) -> Path | None:
        """The file a mesh/include reference names, or None when its package is not found.

        ``package://NAME/rest`` (or ``package:///NAME/rest``, see :func:`package_name`) → package
        root / rest; ``file://`` → its path; a plain path is
        taken relative to the URDF's folder. Existence of the file is not checked.
        """
        if uri.startswith("package://"):
            name, rest = package_name(uri)
            root = self.package_root(name) if name else None
            return None if root is None else root / unquote(rest)
        if uri.startswith("file://"):
            return Path(unquote(uri[len("file://"):]))
        path = Path(uri)
        return path if path.is_absolute() else self.urdf_dir / path

    def mesh_roots(self, uris) -> list[Path]:
        """Folders whose files may be inlined in a page: the URDF's folder tree, the package the
        URDF sits in, the packages ``uris`` resolve to, and ``extra_mesh_dirs`` (all resolved)."""
        roots = [self.urdf_dir, *(Path(d).resolve() for d in self.extra_mesh_dirs)]
        enclosing = next((f for f in [self.urdf_dir, *self.urdf_dir.parents] if (f / "package.xml").is_file()), None)
        if enclosing is not None:
            roots.append(enclosing)
        for uri in uris:
            if uri.startswith("package://"):
                name = package_name(uri)[0]
                root = self.package_root(name) if name else None
                if root is not None:
                    roots.append(root.resolve())
        return list(dict.fromkeys(roots))


def is_inside(path: Path, roots) -> bool:
    """Whether ``path`` (symlinks resolved) lies under one of ``roots``."""
    real = Path(path).resolve()
    return any(real == root or root in real.parents for root in roots)
