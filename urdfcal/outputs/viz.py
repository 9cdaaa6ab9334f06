"""Before/after scene in meshcat: calibrated arm, nominal ghost, magnified tip clouds, points.

Scene paths (each toggles in the viewer's controls): ``calibrated`` (solid grey), ``nominal``
(violet semi-transparent ghost, built in the page from the calibrated arm's meshes and posed with
its link-pose errors magnified), ``tips/nominal`` (red: each sample's tip under the nominal model
+ pivot TCP), ``tips/calibrated`` (green), ``points`` (blue: estimated fixed points), ``tcp``
(yellow: the calibrated tool tip at the displayed sample), ``other`` (light neutral grey: links no
chain joint moves, such as a table or a humanoid's other limbs; they get no ghost). Each point's
label is drawn beside its cloud (HTML, kept in place as the view turns). Each point's tips are drawn around it
with their scatter magnified by k (:func:`default_magnification`; a slider in the page changes
it). Positions are in the URDF world frame [m].

:func:`page_html` builds the self-contained page directly (meshcat's viewer bundle inlined, the
scene as msgpack commands, a legend and a small script) without starting a server.
meshcat's own server listens on every interface; :class:`LocalServer` runs the same bridge
bound to 127.0.0.1 only, in a background thread, and serves the page for ``view --serve``.
"""

from __future__ import annotations

import contextlib
import io
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import OutputError
from ..model.robot import Robot

GHOST_RGBA = np.array([0.56, 0.27, 0.68, 0.35])  # visual_geometry(ghost=True): the ghost tint
NOMINAL_TIP = 0xD62728
CALIBRATED_TIP = 0x2CA02C
POINT = 0x1F77B4
TCP = 0xFFBF00
MAX_SPHERES = 400


LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")


def loopback_request(host: str | None, origin: str | None, port: int) -> bool:
    """Whether a request's ``Host`` (and ``Origin``, when sent) name this loopback server.

    A DNS-rebinding page reaches 127.0.0.1 under its own name (``Host: evil.example:PORT``,
    same-origin for the browser, so tornado's own origin check passes): only the loopback
    names with the server's port are served.
    """
    allowed = {f"{name}:{port}" for name in LOOPBACK_NAMES}
    if (host or "").strip().lower() not in allowed:
        return False
    if origin is None:
        return True
    return origin.strip().lower() in {f"http://{a}" for a in allowed}


class LocalServer:
    """meshcat's ZMQ/websocket bridge, bound to 127.0.0.1, running in a daemon thread; with
    ``page``, that HTML is also served at ``/view`` (:attr:`page_url`).

    Every HTTP and websocket request whose ``Host`` / ``Origin`` is not a loopback name with
    this server's port is answered 403 (see :func:`loopback_request`).
    """

    def __init__(self, page: str | None = None, port: int | None = None):
        """``port``: the web server's port on 127.0.0.1 (None: the first free one from meshcat's
        default 7000); a port that is taken raises :class:`urdfcal.errors.OutputError`."""
        import tornado.web
        from meshcat.servers.zmqserver import ZMQWebSocketBridge

        class _PageHandler(tornado.web.RequestHandler):
            def get(self):
                self.set_header("Content-Type", "text/html; charset=utf-8")
                self.set_header("Cache-Control", "no-store")
                self.write(page or "")

        class _LocalApplication(tornado.web.Application):
            def listen(self, port, address="", **kwargs):
                self.http_server = super().listen(port, address="127.0.0.1", **kwargs)
                self.loopback_port = port
                return self.http_server

            def find_handler(self, request, **kwargs):
                port = getattr(self, "loopback_port", None)
                if port is None or not loopback_request(request.headers.get("Host"), request.headers.get("Origin"), port):
                    return self.get_handler_delegate(request, tornado.web.ErrorHandler, {"status_code": 403})
                return super().find_handler(request, **kwargs)

        class _LocalBridge(ZMQWebSocketBridge):
            def make_app(self):
                app = super().make_app()
                if page is not None:
                    app.add_handlers(r".*", [(r"/view", _PageHandler)])
                app.__class__ = _LocalApplication
                return app

        ready = threading.Event()
        self._error: BaseException | None = None

        def run():
            import asyncio

            asyncio.set_event_loop(asyncio.new_event_loop())
            try:
                self.bridge = _LocalBridge(host="127.0.0.1", port=port)
            except OSError as exc:  # a given port that is taken (or not ours to bind)
                self._error = OutputError(f"cannot serve on 127.0.0.1:{port}: {exc.strerror or exc} — "
                                          "give another port, or none to take the first free one")
                ready.set()
                return
            except BaseException as exc:  # reported to the caller below
                self._error = exc
                ready.set()
                return
            ready.set()
            self.bridge.run()

        self._thread = threading.Thread(target=run, name="meshcat-bridge", daemon=True)
        self._thread.start()
        ready.wait(10.0)
        if self._error is not None:
            raise self._error
        self.zmq_url, self.web_url = self.bridge.zmq_url, self.bridge.web_url
        # the urdfcal page (``page``), served by the same loopback-only application
        self.page_url = self.web_url.replace("/static/", "/view")

    def close_zmq(self) -> None:
        """Unbind the ZMQ command port (127.0.0.1:6000 or next), through which any local process
        can change the scene; a page that is already built (``page``) never needs it."""
        done = threading.Event()

        def close():
            try:
                self.bridge.zmq_stream.close()
                self.bridge.zmq_socket.close(linger=0)
            finally:
                done.set()

        self.bridge.ioloop.add_callback(close)
        done.wait(5.0)
        self.zmq_url = None

    def listening_addresses(self) -> list[str]:
        """Host addresses of the web server's listening sockets (all 127.0.0.1)."""
        return [sock.getsockname()[0] for sock in self.bridge.app.http_server._sockets.values()]

    def visualizer(self):
        """A meshcat.Visualizer connected to this server (its URL banner suppressed); only
        before :meth:`close_zmq`."""
        import meshcat

        if self.zmq_url is None:
            raise RuntimeError("the ZMQ port of this server is closed (close_zmq)")
        with contextlib.redirect_stdout(io.StringIO()):
            return meshcat.Visualizer(zmq_url=self.zmq_url)

    def stop(self) -> None:
        loop = self.bridge.ioloop
        loop.add_callback(loop.stop)
        self._thread.join(5.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


MISSING_MESH_RADIUS = 0.03  # m: the sphere drawn for a link whose mesh cannot be shown


@dataclass(frozen=True)
class VisualDescription:
    """The URDF text the viewer loads, and the mesh references it could not use.

    ``xml`` has every usable mesh reference replaced by its absolute path and every other
    ``<mesh>`` by a sphere of radius ``MISSING_MESH_RADIUS``. ``missing`` are references that
    resolve to no file; ``outside`` resolve to files outside the URDF's folder tree, its package
    and the resolved package roots (and ``--allow-mesh-dir``), which a page must not inline.
    """

    xml: str
    missing: tuple[str, ...]
    outside: tuple[str, ...]
    unresolved: tuple[str, ...] = ()
    """The part of ``missing`` whose ``package://`` name no rule found (the rest resolved to a
    path where no file is)."""
    unreadable: tuple[str, ...] = ()  # .stl / .dae files that are not such meshes (corrupt)


def mesh_file_problem(path: Path) -> str | None:
    """Why the mesh file ``path`` cannot be an STL or COLLADA mesh, or None (other formats, and
    files that look right, are left to the loader). Reads the first bytes only (and the size)."""
    suffix = path.suffix.lower()
    if suffix not in (".stl", ".dae"):
        return None
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError as exc:
        return f"unreadable ({exc.strerror})"
    if suffix == ".stl":
        if len(head) >= 84 and size == 84 + 50 * int.from_bytes(head[80:84], "little"):
            return None  # binary STL: header, count, 50 bytes per triangle
        if head.lstrip().lower().startswith(b"solid") and (b"facet" in head.lower() or size < 4096):
            return None  # ASCII STL
        return "not an STL mesh (corrupt?)"
    if b"<collada" not in head.lower():
        return "not a COLLADA (.dae) mesh (corrupt?)"
    return None


def visual_description(robot: Robot) -> VisualDescription:
    """Resolve the visual meshes of ``robot`` (see :class:`VisualDescription`)."""
    from ..model.packages import is_inside

    root = robot.urdf_root()
    meshes = [(geometry, mesh) for visual in root.iter("visual")
              for geometry in visual.findall("geometry") for mesh in geometry.findall("mesh")]
    uris = [mesh.get("filename", "") for _, mesh in meshes]
    roots = robot.packages.mesh_roots(uris)
    missing: list[str] = []
    outside: list[str] = []
    unresolved: list[str] = []
    unreadable: list[str] = []
    for (geometry, mesh), uri in zip(meshes, uris):
        path = robot.packages.resolve(uri) if uri else None
        if path is not None and path.is_file() and is_inside(path, roots):
            if mesh_file_problem(path) is None:
                mesh.set("filename", str(path.resolve()))
                continue
            unreadable.append(uri)  # one corrupt file would make the loader drop every mesh
        else:
            (missing if path is None or not path.is_file() else outside).append(uri)
            if path is None:
                unresolved.append(uri)
        geometry.remove(mesh)
        ET.SubElement(geometry, "sphere", radius=repr(MISSING_MESH_RADIUS))
    xml = ET.tostring(root, encoding="unicode")
    return VisualDescription(xml, tuple(dict.fromkeys(missing)), tuple(dict.fromkeys(outside)),
                             tuple(dict.fromkeys(unresolved)), tuple(dict.fromkeys(unreadable)))


def mesh_notes(robot: Robot) -> list[str]:
    """One line per kind of mesh the view cannot show (for the command to print), or none."""
    desc = visual_description(robot)
    notes = []
    if robot.visuals_note:  # a URDF generated from a profile's table: cylinders (the page says it too)
        notes.append(f"view: {robot.visuals_note}")
    if desc.unresolved:
        names = sorted({uri[len("package://"):].partition("/")[0] for uri in desc.unresolved if uri.startswith("package://")})
        where = ", ".join(f"--package-dir {n}=DIR" for n in names) or "--package-dir NAME=DIR"
        notes.append(f"view: {len(desc.unresolved)} mesh(es) not found (package {', '.join(names) or '?'} unknown), "
                     f"drawn as spheres (give {where}, LoadOptions.package_dirs in Python): {', '.join(desc.unresolved)}")
    absent = [uri for uri in desc.missing if uri not in desc.unresolved]
    if absent:
        shown = ", ".join(f"{uri} ({robot.packages.resolve(uri)})" for uri in absent)
        notes.append(f"view: {len(absent)} mesh file(s) not found, drawn as spheres (the package folder was "
                     f"found; the file is not in it): {shown}")
    if desc.unreadable:
        notes.append(f"view: {len(desc.unreadable)} mesh file(s) corrupt or not the mesh their suffix says, drawn "
                     f"as spheres: {', '.join(desc.unreadable)}")
    if desc.outside:
        notes.append(f"view: {len(desc.outside)} mesh(es) outside the URDF's folder and packages not inlined, "
                     f"drawn as spheres (allow with --allow-mesh-dir DIR, LoadOptions.mesh_dirs in Python): {', '.join(desc.outside)}")
    return notes


def _mesh_loader():
    import coal

    return coal.MeshLoader(coal.NODE_TYPE.BV_OBB)


def visual_geometry(robot: Robot, model: pin.Model, ghost: bool) -> pin.GeometryModel:
    """Visual geometry of ``model`` from the resolved description (:func:`visual_description`);
    with ``ghost``, every object in the ghost colour."""
    desc = visual_description(robot)
    try:
        # OBB trees: the cheapest bounding volumes whose meshes Python can read back (~30% faster)
        geom = pin.buildGeomFromUrdfString(model, desc.xml, pin.GeometryType.VISUAL, None, [], _mesh_loader())
    except (RuntimeError, ValueError):  # a mesh file the loader cannot read: shapes only
        root = ET.fromstring(desc.xml)
        for geometry in root.iter("geometry"):
            for mesh in geometry.findall("mesh"):
                geometry.remove(mesh)
                ET.SubElement(geometry, "sphere", radius=repr(MISSING_MESH_RADIUS))
        geom = pin.buildGeomFromUrdfString(model, ET.tostring(root, encoding="unicode"), pin.GeometryType.VISUAL)
    if ghost:
        # .dae files ignore the colour: send the loaded triangles instead, with the ghost colour
        for obj in geom.geometryObjects:
            obj.meshPath = ""
            obj.meshColor = GHOST_RGBA
    return geom


# --- the meshes, decimated once per file and kept in the user's cache ----------------------------

MESH_CACHE_VERSION = 1
CACHE_CELL_FRACTION = 1.0 / 1500
"""A mesh is kept decimated with cells of this fraction of its own largest extent: at most the
cell the page decimates to (1/1500 of the scene's diagonal, which spans the mesh)."""


def mesh_cache_dir() -> Path:
    """Where decimated meshes are kept between runs: ``$URDFCAL_CACHE_DIR/meshes-v1``, else
    ``$XDG_CACHE_HOME/urdfcal/meshes-v1`` (default ``~/.cache/urdfcal/meshes-v1``); one ``.npz``
    per mesh file and scale, named by the SHA-256 of the file's bytes and the scale (a changed
    file is a new entry). Deleting the folder is always safe."""
    import os

    own = os.environ.get("URDFCAL_CACHE_DIR")
    base = Path(own) if own else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "urdfcal"
    return base / f"meshes-v{MESH_CACHE_VERSION}"


def _mesh_key(path: Path, scale: str) -> str | None:
    import hashlib

    try:
        digest = hashlib.sha256(Path(path).read_bytes())
    except OSError:
        return None
    digest.update(f"\0scale={scale}".encode())
    return digest.hexdigest()


def _cached_mesh(key: str) -> MeshData | None:
    try:
        with np.load(mesh_cache_dir() / f"{key}.npz") as f:
            return MeshData(np.asarray(f["vertices"], dtype=np.float32), np.asarray(f["faces"], dtype=np.int64))
    except (OSError, KeyError, ValueError):  # absent, unreadable or cut short: load the file again
        return None


def _keep_mesh(key: str, mesh: MeshData) -> None:
    """Store ``mesh`` under ``key`` (written to a temporary name, then renamed: a reader never sees
    half a file); a cache that cannot be written is skipped."""
    import os
    import tempfile

    folder = mesh_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, vertices=mesh.vertices, faces=mesh.faces.astype(np.uint32))
            os.replace(tmp, folder / f"{key}.npz")
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass


def _for_cache(mesh: MeshData) -> MeshData:
    extent = float(np.ptp(mesh.vertices, axis=0).max()) if len(mesh.vertices) else 0.0
    return decimate(mesh, CACHE_CELL_FRACTION * extent) if extent > 0 else mesh


def visual_parts(robot: Robot, model: pin.Model, use_cache: bool = True) -> list[tuple[pin.GeometryObject, MeshData | None]]:
    """The visual geometry objects of ``model`` (as :func:`visual_geometry`, same order and names)
    with each mesh's vertices and triangles in its link's frame [m] (None for a primitive shape).

    Meshes come from the user's cache (:func:`mesh_cache_dir`) when every one is there, decimated
    once (cells of :data:`CACHE_CELL_FRACTION` of the mesh's size): then the URDF is read with
    placeholder shapes and no mesh file is parsed. Otherwise (or with ``use_cache=False``) the
    files are loaded and the cache filled. A geometry object is matched to its ``<visual>`` by
    link and order within the link, as Pinocchio reads them; a file load checks the match by the
    mesh's path, and a cached read falls back to loading the files unless every mesh is matched
    once."""
    desc = visual_description(robot)
    root = ET.fromstring(desc.xml)
    keys: dict[tuple[str, int], tuple[str | None, str]] = {}  # (link, visual) -> (cache key, mesh file)
    for link in root.iter("link"):
        for k, visual in enumerate(link.findall("visual")):
            mesh = visual.find("geometry/mesh")
            if mesh is not None:
                filename = mesh.get("filename", "")
                keys[(link.get("name", ""), k)] = (_mesh_key(Path(filename), mesh.get("scale", "1 1 1")), filename)
    cached = {key: _cached_mesh(key) for key, _ in keys.values() if key is not None} if use_cache else {}
    hit = use_cache and bool(keys) and all(key is not None and cached[key] is not None for key, _ in keys.values())
    if hit:
        for geometry in root.iter("geometry"):
            for mesh in geometry.findall("mesh"):
                geometry.remove(mesh)
                ET.SubElement(geometry, "sphere", radius=repr(MISSING_MESH_RADIUS))
        geom = pin.buildGeomFromUrdfString(model, ET.tostring(root, encoding="unicode"), pin.GeometryType.VISUAL)
    else:
        geom = visual_geometry(robot, model, ghost=False)
    parts: list[tuple[pin.GeometryObject, MeshData | None]] = []
    seen: dict[int, int] = {}
    matched = 0
    for obj in geom.geometryObjects:
        k = seen.get(obj.parentFrame, 0)
        seen[obj.parentFrame] = k + 1
        key, filename = keys.get((model.frames[obj.parentFrame].name, k), (None, ""))
        if hit:
            matched += key is not None
            parts.append((obj, cached[key] if key is not None else None))
            continue
        data = _mesh_of(obj.geometry)
        if data is not None and key is not None and obj.meshPath == filename:
            data = _for_cache(data)
            _keep_mesh(key, data)
        parts.append((obj, data))
    if hit and matched != len(keys):  # the visuals did not pair up as expected: read the files
        return visual_parts(robot, model, use_cache=False)
    return parts


# --- the scene -------------------------------------------------------------------------------------


@dataclass
class SceneData:
    """What the scene shows, in the URDF world frame [m].

    ``tips_*`` are each sample's tool tip under the nominal model (URDF + pivot TCP) and the
    calibrated one; ``group[i]`` is sample i's point index into ``labels`` / ``points``.
    """

    q: np.ndarray  # Pinocchio configuration displayed
    tips_nominal: np.ndarray  # (N, 3)
    tips_calibrated: np.ndarray  # (N, 3)
    points: np.ndarray  # (G, 3) estimated fixed points (calibrated model)
    tcp: np.ndarray  # (3,) calibrated tool tip at the displayed configuration
    group: np.ndarray  # (N,) int, point index of each sample
    labels: tuple[str, ...]  # (G,)


def cloud_rms(tips: np.ndarray, group: np.ndarray, n_points: int) -> np.ndarray:
    """(G,) RMS distance [m] of each point's tips (N, 3) to their own mean."""
    out = np.zeros(n_points)
    for g in range(n_points):
        cloud = tips[group == g]
        if len(cloud):
            out[g] = np.sqrt(np.mean(np.sum((cloud - cloud.mean(axis=0)) ** 2, axis=1)))
    return out


def overall_rms(tips: np.ndarray, group: np.ndarray, n_points: int) -> float:
    """RMS distance [m] of all tips (N, 3) to their own point's mean (sample-weighted)."""
    counts = np.bincount(group, minlength=n_points)
    per = cloud_rms(tips, group, n_points)
    return float(np.sqrt(np.sum(counts * per**2) / max(counts.sum(), 1)))


CLOUD_FRACTION = 0.1  # magnified nominal RMS scatter / scene radius, by default
MARKER_FRACTION = 0.5  # tip marker radius / magnified nominal RMS scatter


def default_magnification(spread: float, scene_radius: float) -> float:
    """The 1-2-5 factor k nearest (in log) to ``CLOUD_FRACTION * scene_radius / spread``
    (both in m): the magnified nominal scatter then spans about a tenth of the scene."""
    if not spread > 0:
        return 1.0
    target = CLOUD_FRACTION * scene_radius / spread
    candidates = np.array([m * 10.0**e for e in range(-1, 7) for m in (1, 2, 5)])
    return float(max(1.0, candidates[np.argmin(np.abs(np.log(candidates / target)))]))


@dataclass(frozen=True)
class MeshData:
    """One link's visual mesh in its own frame [m]: (V, 3) float32 vertices, (F, 3) faces."""

    vertices: np.ndarray
    faces: np.ndarray


def decimate(mesh: MeshData, cell: float) -> MeshData:
    """Vertex clustering: vertices in one cubic cell of edge ``cell`` [m] merge to their mean;
    triangles that collapse or repeat are dropped. Below a pixel at viewing distance, it does not
    change the look."""
    v = np.asarray(mesh.vertices, dtype=float)
    if len(v) == 0 or cell <= 0:
        return mesh
    cells = np.floor(v / cell).astype(np.int64)
    cells -= cells.min(axis=0)
    keys = np.ravel_multi_index(cells.T, cells.max(axis=0) + 1)  # one integer per cell
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, inverse, v)
    merged /= counts[:, None]
    f = inverse[np.asarray(mesh.faces, dtype=np.int64)]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    fs = np.sort(f, axis=1)
    _, first = np.unique((fs[:, 0] * len(merged) + fs[:, 1]) * len(merged) + fs[:, 2], return_index=True)
    f = f[np.sort(first)]
    used = np.unique(f)
    remap = np.full(len(merged), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return MeshData(merged[used].astype(np.float32), remap[f])


def _mesh_of(geometry) -> MeshData | None:
    """Vertices and triangles of a coal BVH model (None for other geometry)."""
    if not (hasattr(geometry, "num_tris") and hasattr(geometry, "vertices")):
        return None
    tri = geometry.tri_indices
    faces = np.array([[t[0], t[1], t[2]] for t in (tri(k) for k in range(geometry.num_tris))], dtype=np.int64).reshape(-1, 3)
    return MeshData(np.asarray(geometry.vertices(), dtype=np.float32).reshape(-1, 3), faces)


def _packed(x: np.ndarray) -> dict:
    """A numpy array as three.js BufferAttribute JSON (msgpack typed-array extension)."""
    import umsgpack

    codes = {np.dtype(np.float32): ("Float32Array", 0x17), np.dtype(np.uint16): ("Uint16Array", 0x14),
             np.dtype(np.uint32): ("Uint32Array", 0x16)}
    name, code = codes[x.dtype]
    return {"itemSize": int(x.shape[1]), "type": name, "array": umsgpack.Ext(code, np.ascontiguousarray(x).tobytes()),
            "normalized": False}


def mesh_object(mesh: MeshData, color: int, name: str) -> dict:
    """three.js JSON of one indexed mesh (normals are computed by the viewer)."""
    index = mesh.faces.astype(np.uint16 if len(mesh.vertices) < 65536 else np.uint32)
    geometry = {"uuid": f"{name}-geometry", "type": "BufferGeometry",
                "data": {"attributes": {"position": _packed(mesh.vertices.astype(np.float32))}, "index": _packed(index)}}
    material = {"uuid": f"{name}-material", "type": "MeshLambertMaterial", "color": color}
    return {"metadata": {"version": 4.5, "type": "Object"}, "geometries": [geometry], "materials": [material],
            "object": {"uuid": name, "type": "Mesh", "geometry": geometry["uuid"], "material": material["uuid"],
                       "matrix": list(np.eye(4).ravel())}}


_Y_TO_Z = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
"""three.js cylinders run along y, URDF ones along z: a quarter turn about x."""


def primitive_object(geometry_object, color: int) -> dict | None:
    """three.js JSON of a primitive shape (box, sphere, cylinder; a cone, and a capsule as its
    cylinder, as Pinocchio's meshcat viewer draws them), or None for another kind of geometry.
    Written here: Pinocchio's viewer module imports trimesh and viser (over a second)."""
    import coal

    g = geometry_object.geometry
    name = f"shape-{geometry_object.name}"
    matrix = np.eye(4)
    if isinstance(g, coal.Box):
        w, h, d = (2.0 * np.asarray(g.halfSide, dtype=float)).tolist()
        geometry = {"type": "BoxGeometry", "width": w, "height": h, "depth": d}
    elif isinstance(g, coal.Sphere):
        geometry = {"type": "SphereGeometry", "radius": float(g.radius), "widthSegments": 20, "heightSegments": 20}
    elif isinstance(g, (coal.Cylinder, coal.Capsule, coal.Cone)):
        bottom = 0.0 if isinstance(g, coal.Cone) else float(g.radius)  # (a cone: as Pinocchio's viewer draws it)
        geometry = {"type": "CylinderGeometry", "radiusTop": float(g.radius), "radiusBottom": bottom,
                    "height": 2.0 * float(g.halfLength), "radialSegments": 50}
        matrix = _Y_TO_Z
    else:
        return None
    geometry["uuid"] = name + "-geometry"
    material = {"uuid": name + "-material", "type": "MeshLambertMaterial", "color": color}
    return {"metadata": {"version": 4.5, "type": "Object"}, "geometries": [geometry], "materials": [material],
            "object": {"uuid": name, "type": "Mesh", "geometry": geometry["uuid"], "material": material["uuid"],
                       "matrix": matrix.ravel().tolist()}}  # as meshcat lowers it (a cylinder is symmetric)


def sphere_object(color: int, opacity: float = 1.0) -> dict:
    """three.js JSON of a unit sphere (scaled by its node's transform)."""
    name = f"sphere-{color:06x}-{opacity:g}"
    geometry = {"uuid": name + "-geometry", "type": "SphereGeometry", "radius": 1.0, "widthSegments": 20, "heightSegments": 14}
    material = {"uuid": name + "-material", "type": "MeshLambertMaterial", "color": color,
                "transparent": opacity < 1, "opacity": opacity}
    return {"metadata": {"version": 4.5, "type": "Object"}, "geometries": [geometry], "materials": [material],
            "object": {"uuid": name, "type": "Mesh", "geometry": geometry["uuid"], "material": material["uuid"],
                       "matrix": list(np.eye(4).ravel())}}


CALIBRATED_COLOR = 0x8C959E  # solid grey
OTHER_COLOR = 0xD5D8DC  # links the chain does not move (a table, the rest of a humanoid): light neutral grey
GHOST_COLOR = 0x8E44AD  # violet, semi-transparent
GHOST_OPACITY = 0.35
NOMINAL_OPACITY = 0.6  # the red cloud lets the green one inside it show through


@dataclass(frozen=True)
class ScenePage:
    """The scene as meshcat commands plus the data the page's script needs (JSON-ready)."""

    commands: list  # lowered meshcat commands (dicts)
    data: dict  # what the page's script reads (see PAGE_JS)
    magnification: float  # k of the tip clouds
    ghost_magnification: float  # factor of the ghost's pose error (scaled with k by the slider)


def _pose(M: pin.SE3) -> list:
    q = pin.Quaternion(M.rotation)
    return [*M.translation.tolist(), q.x, q.y, q.z, q.w]


def build_scene(robot: Robot, calibrated_model: pin.Model, scene: SceneData, magnification: float | None = None) -> ScenePage:
    """The before/after scene: calibrated arm (solid), nominal ghost (one copy of each mesh,
    cloned by the page), magnified tip clouds, points, TCP, grid at the base plane."""
    meshes = visual_parts(robot, robot.model)
    nominal_data, calibrated_data = robot.model.createData(), calibrated_model.createData()
    pin.forwardKinematics(robot.model, nominal_data, scene.q)
    pin.forwardKinematics(calibrated_model, calibrated_data, scene.q)
    boxes = []  # world-frame vertex boxes of the calibrated arm, for framing and decimation
    for obj, mesh in meshes:
        M = calibrated_data.oMi[obj.parentJoint] * obj.placement
        local = mesh.vertices if mesh is not None and len(mesh.vertices) else np.zeros((1, 3))
        lo, hi = local.min(axis=0), local.max(axis=0)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        boxes.append(corners @ M.rotation.T + M.translation)
    world = np.vstack([*boxes, scene.points, scene.tcp[None]])
    lo, hi = world.min(axis=0), world.max(axis=0)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.05)
    cell = 2 * radius / 1500  # ~0.8 mm on a UR5: well below a pixel of the framed view

    G = len(scene.labels)
    spread = overall_rms(scene.tips_nominal, scene.group, G)
    k = float(magnification) if magnification else default_magnification(spread, radius)
    commands = []

    def add(kind, path, **fields):
        commands.append({"type": kind, "path": path, **fields})

    ghost = []
    moved = moved_by_chain(robot)
    n_other = 0
    for i, (obj, mesh) in enumerate(meshes):
        name = f"{i:02d}_{obj.name}".replace("/", "_")
        color = CALIBRATED_COLOR if moved[obj.parentJoint] else OTHER_COLOR
        lowered = (mesh_object(decimate(mesh, cell), color, f"mesh-{i}") if mesh is not None
                   else primitive_object(obj, color))
        if lowered is None:
            continue
        M_cal = calibrated_data.oMi[obj.parentJoint] * obj.placement
        M_nom = nominal_data.oMi[obj.parentJoint] * obj.placement
        if not moved[obj.parentJoint]:  # not calibrated, no nominal ghost: drawn once, neutral
            add("set_object", f"/meshcat/other/{name}", object=lowered)
            add("set_transform", f"/meshcat/other/{name}", matrix=M_cal.homogeneous.T.ravel().tolist())
            n_other += 1
            continue
        add("set_object", f"/meshcat/calibrated/{name}", object=lowered)
        add("set_transform", f"/meshcat/calibrated/{name}", matrix=M_cal.homogeneous.T.ravel().tolist())
        ghost.append({"name": name, "calibrated": _pose(M_cal), "nominal": _pose(M_nom)})

    # the ghost's own factor: its largest link displacement about an eighth of the scene radius
    # (rotation errors magnified by the tips' k would fling it out of view); the slider scales both
    displacements = [float(np.linalg.norm(np.subtract(g["nominal"][:3], g["calibrated"][:3]))) for g in ghost]
    ghost_k = min(k, default_magnification(max(displacements), 1.25 * radius)) if displacements else 1.0
    n = len(scene.group)
    shown = np.arange(0, n, int(np.ceil(n / MAX_SPHERES)))  # every m-th sample past MAX_SPHERES
    clouds = {}
    for model, tips, color in (("nominal", scene.tips_nominal, NOMINAL_TIP), ("calibrated", scene.tips_calibrated, CALIBRATED_TIP)):
        means = np.array([tips[scene.group == g].mean(axis=0) for g in range(G)])
        offsets = tips - means[scene.group]  # each model around its own point estimate
        for i in map(int, shown):
            add("set_object", f"/meshcat/tips/{model}/{i}",
                object=sphere_object(color, NOMINAL_OPACITY if model == "nominal" else 1.0))
        clouds[model] = {"index": shown.tolist(), "offset": offsets[shown].tolist()}
    for g, p in enumerate(scene.points):
        add("set_object", f"/meshcat/points/{g}", object=sphere_object(POINT))
        add("set_transform", f"/meshcat/points/{g}", matrix=_scaled(p, 0.25 * MARKER_FRACTION * k * spread))
    add("set_object", "/meshcat/tcp", object=sphere_object(TCP))
    add("set_transform", "/meshcat/tcp", matrix=_scaled(scene.tcp, max(0.004, 0.01 * radius)))

    # the grid: at the base plane, cells about a fifth of the scene radius (meshcat's: 0.5 m)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, scene.q)
    base = data.oMf[robot.base_frame_id].translation
    cell_size = float(10.0 ** np.round(np.log10(radius / 5)))
    grid = np.diag([cell_size / 0.5] * 3 + [1.0])
    grid[:3, 3] = [0.0, 0.0, base[2]]
    add("set_transform", "/Grid", matrix=grid.T.ravel().tolist())
    add("set_property", "/Axes", property="visible", value=False)
    add("set_property", "/Background", property="top_color", value=[0.97, 0.97, 0.98])
    add("set_property", "/Background", property="bottom_color", value=[0.80, 0.83, 0.87])

    centre = 0.5 * (lo + hi)
    toward = np.mean(scene.points, axis=0)[:2] - base[:2]
    azimuth = np.arctan2(toward[1], toward[0]) - np.deg2rad(35) if np.linalg.norm(toward) > 1e-6 else -np.pi / 4
    elevation = np.deg2rad(28)
    direction = [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    page_data = {
        "k": k, "ghost_k": ghost_k, "spread": spread, "marker": MARKER_FRACTION,
        "points": scene.points.tolist(), "group": scene.group.tolist(), "clouds": clouds, "ghost": ghost,
        "ghost_color": GHOST_COLOR, "ghost_opacity": GHOST_OPACITY, "labels": list(scene.labels), "n_other": n_other,
        "camera": {"target": centre.tolist(), "direction": direction, "frame": world.tolist()},
    }
    return ScenePage(commands, page_data, k, ghost_k)


def moved_by_chain(robot: Robot) -> np.ndarray:
    """(njoints,) bool: True for the Pinocchio joints a chain joint moves (the chain and everything
    below it, e.g. a gripper); False for the rest (the base, a table, a humanoid's other limbs)."""
    model = robot.model
    chain = set(robot.joint_ids)
    out = np.zeros(model.njoints, dtype=bool)
    for j in range(1, model.njoints):
        out[j] = j in chain or bool(out[model.parents[j]])
    return out


def _scaled(p: np.ndarray, r: float) -> list:
    T = np.diag([r, r, r, 1.0])
    T[:3, 3] = p
    return T.T.ravel().tolist()


def scene_data(robot: Robot, dataset, result=None, calibrated=None, sample: int = 0) -> tuple[SceneData, pin.Model]:
    """Scene contents from a calibration result (or a calibrated Robot loaded from its URDF)."""
    from ..fit.cost import ChainKinematics, PivotProblem
    from ..fit.pivot import pivot_tcp
    from ..model import dh
    from ..model.urdf_writer import calibrated_model

    if not 0 <= sample < dataset.n_samples:
        from ..errors import DataError

        raise DataError(f"sample {sample} (--sample): the data has {dataset.n_samples} samples")
    chain = dh.chain_from_robot(robot)
    kin = ChainKinematics(robot, chain, dataset.angles)
    if result is not None:
        model, _ = calibrated_model(robot, result.model.chain, result.model.params)
        tcp_nominal = result.model.tcp_nominal
        cal_chain, cal_params, cal_tcp = result.model.chain, result.model.params, result.model.tcp
        cal_kin = kin
    else:
        model = calibrated.model
        tcp_nominal, _, _ = pivot_tcp(kin.tool_poses(chain.params), dataset.group, dataset.n_points)
        cal_chain = dh.chain_from_robot(calibrated)
        cal_params, cal_tcp = cal_chain.params, np.zeros(3)
        cal_kin = ChainKinematics(calibrated, cal_chain, dataset.angles)
    x_nom, _ = kin.tips(chain.params, tcp_nominal, jacobian=False)
    x_cal, _ = cal_kin.tips(cal_params, cal_tcp, jacobian=False)
    data = robot.model.createData()
    q = robot.configurations(dataset.angles[sample])[0]
    pin.framesForwardKinematics(robot.model, data, q)
    T_world_base = data.oMf[robot.base_frame_id].homogeneous
    to_world = lambda x: x @ T_world_base[:3, :3].T + T_world_base[:3, 3]  # noqa: E731
    points = PivotProblem.from_dataset(dataset).means(x_cal)
    return SceneData(q, to_world(x_nom), to_world(x_cal), to_world(points), to_world(x_cal[sample]),
                     np.asarray(dataset.group, dtype=int), tuple(str(lab) for lab in dataset.labels)), model


# --- the page --------------------------------------------------------------------------------------


def _legend(scene: SceneData, k: float, title: str, step: int, n_other: int = 0, visuals_note: str = "") -> str:
    import html

    G = len(scene.labels)
    before, after = cloud_rms(scene.tips_nominal, scene.group, G), cloud_rms(scene.tips_calibrated, scene.group, G)
    rows = "".join(f"<tr><td>{html.escape(lab)}</td><td>{b * 1e3:.3f}</td><td>&rarr;</td><td>{a * 1e3:.3f}</td></tr>"
                   for lab, b, a in zip(scene.labels, before, after))
    total_b = overall_rms(scene.tips_nominal, scene.group, G) * 1e3
    total_a = overall_rms(scene.tips_calibrated, scene.group, G) * 1e3
    swatch = lambda c, text, extra="": (f'<div><span class="sw" style="background:#{c:06x};{extra}"></span>{text}</div>')  # noqa: E731
    note = f"<div class='small'>(one sample in {step} drawn)</div>" if step > 1 else ""
    other = swatch(OTHER_COLOR, "other links (not in the chain)") if n_other else ""
    if visuals_note:  # stand-in visuals (cylinders), and how to get the meshes
        note += f"<div class='small' id='urdfcal-visuals'>{html.escape(visuals_note)}</div>"
    return f"""<div id="urdfcal-legend">
<div class="title">{html.escape(title)}</div>
<div class="k">errors &times;<span id="urdfcal-k">{k:g}</span>
<input id="urdfcal-slider" type="range" min="0" max="1000" step="1" aria-label="magnification"></div>
{swatch(NOMINAL_TIP, "nominal tips (URDF + pivot TCP)")}
{swatch(CALIBRATED_TIP, "calibrated tips (drawn on top)")}
{swatch(GHOST_COLOR, "nominal arm (ghost), pose error &times;<span id='urdfcal-kg'>?</span>", "opacity:0.55")}
{swatch(CALIBRATED_COLOR, "calibrated arm")}{other}
<div class="small">each point's tips drawn around it, their scatter magnified &times;k; marker radius
{MARKER_FRACTION:g} &times; the magnified nominal RMS</div>{note}
<div class="rows"><table><tr><th>point</th><th colspan="3">RMS scatter [mm] before &rarr; after</th></tr>{rows}
<tr class="all"><td>all</td><td>{total_b:.3f}</td><td>&rarr;</td><td>{total_a:.3f}</td></tr></table></div>
</div>"""


PAGE_CSS = """
body { margin: 0; font-family: sans-serif; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
#urdfcal-legend { position: absolute; left: 8px; top: 8px; background: rgba(255,255,255,0.88); padding: 8px 10px;
  border-radius: 6px; font-size: 13px; max-width: 270px; box-shadow: 0 1px 4px rgba(0,0,0,0.25); }
#urdfcal-legend .title { font-weight: bold; margin-bottom: 4px; }
#urdfcal-legend .k { font-size: 16px; font-weight: bold; margin: 4px 0; }
#urdfcal-legend input { width: 130px; vertical-align: middle; }
#urdfcal-legend .sw { display: inline-block; width: 12px; height: 12px; border-radius: 6px; margin-right: 6px; vertical-align: middle; }
#urdfcal-legend .small { font-size: 11px; color: #444; margin: 3px 0; }
#urdfcal-legend .rows { max-height: 40vh; overflow-y: auto; }
#urdfcal-legend table { border-collapse: collapse; font-size: 12px; margin-top: 4px; }
#urdfcal-legend td, #urdfcal-legend th { padding: 0 4px; text-align: right; }
#urdfcal-legend td:first-child { text-align: left; max-width: 120px; overflow: hidden; text-overflow: ellipsis; white-space: nowrap; }
#urdfcal-legend tr.all td { font-weight: bold; border-top: 1px solid #999; }
.urdfcal-label { position: absolute; pointer-events: none; font-size: 13px; font-weight: bold; color: #1f3b57;
  background: rgba(255,255,255,0.8); padding: 0 4px; border-radius: 3px; white-space: nowrap; transform: translateY(-50%); }
"""

CAMERA_FIT_JS = r"""
function urdfcalFitCamera(viewer, target, direction, points, pads, left, right, fill) {
  // fit every point (THREE.Vector3, world frame; each with its radius in pads) into the view
  // between a left and a right margin (fractions of the width), filling ``fill`` of its height:
  // for each sideways shift s of the target, the nearest camera distance that fits is
  // closed-form; keep the best. The camera looks along -direction at target [m, world z up].
  const THREE = MeshCat.THREE;
  const cam = viewer.camera;
  cam.fov = 40; cam.updateProjectionMatrix();
  const t0 = new THREE.Vector3(target[0], target[1], target[2]);
  const back = new THREE.Vector3(direction[0], direction[1], direction[2]).normalize();
  const side = new THREE.Vector3().crossVectors(back.clone().negate(), new THREE.Vector3(0, 0, 1)).normalize();
  const up = new THREE.Vector3().crossVectors(side, back.clone().negate());
  const tanV = Math.tan(cam.fov * Math.PI / 360) * fill, tanH = tanV * cam.aspect;
  const rel = points.map((p) => p.clone().sub(t0));
  const X = rel.map((r) => r.dot(side)), Y = rel.map((r) => r.dot(up)), Z = rel.map((r) => r.dot(back));
  const span = Math.max(...X.map(Math.abs), ...Y.map(Math.abs), 1e-3);
  let best = [Infinity, 0];
  for (let i = 0; i <= 200; i++) {
    const s = span * (i / 100 - 1);
    let dist = 0;
    for (let j = 0; j < rel.length; j++) {
      const x = X[j] - s;  // screen x in [-(1 - 2 left), 1 - 2 right] * tanH * depth
      dist = Math.max(dist, Z[j] + Math.max((x + pads[j]) / (tanH * (1 - 2 * right)), (pads[j] - x) / (tanH * (1 - 2 * left)),
                                            (Math.abs(Y[j]) + pads[j]) / tanV));
    }
    if (dist < best[0]) best = [dist, s];
  }
  const t = t0.clone().add(side.clone().multiplyScalar(best[1]));
  const c = t.clone().add(back.multiplyScalar(best[0]));
  cam.position.set(c.x, c.z, -c.y);  // the camera's parent is y-up: world (x, y, z) -> (x, z, -y)
  viewer.controls.target.set(t.x, t.z, -t.y);
  viewer.controls.update();
  viewer.set_dirty();
}
"""
"""The camera fit both pages (the before/after page, the live page) frame their scene with."""

PAGE_JS = r"""
(function () {
  const THREE = MeshCat.THREE;
  const D = JSON.parse(document.getElementById("urdfcal-data").textContent);
  const bytes = (b64) => { const s = atob(b64); const a = new Uint8Array(s.length); for (let i = 0; i < s.length; i++) a[i] = s.charCodeAt(i); return a; };
  for (const c of D.commands) viewer.handle_command_bytearray(bytes(c));
  const node = (path) => viewer.scene_tree.find(path);
  // the ghost: the calibrated arm's meshes (shared geometry), tinted and transparent
  const ghostMaterial = new THREE.MeshLambertMaterial({color: D.ghost_color, transparent: true, opacity: D.ghost_opacity, depthWrite: false});
  for (const g of D.ghost) {
    const src = node(["meshcat", "calibrated", g.name, "<object>"]).object;
    const m = new THREE.Mesh(src.geometry, ghostMaterial);
    m.position.copy(src.position); m.quaternion.copy(src.quaternion); m.scale.copy(src.scale);
    m.renderOrder = 1;
    viewer.set_object(["meshcat", "nominal", g.name], m);
  }
  // the green cloud sits inside the red one: drawn last and on top, so it is never hidden
  for (const i of D.clouds.calibrated.index) {
    const o = node(["meshcat", "tips", "calibrated", String(i), "<object>"]).object;
    o.material.depthTest = false; o.material.transparent = true; o.renderOrder = 3;
  }
  const v3 = (a) => new THREE.Vector3(a[0], a[1], a[2]);
  function magnifiedPose(cal, nom, k) {
    const p = v3(cal).add(v3(nom).sub(v3(cal)).multiplyScalar(k));
    const qc = new THREE.Quaternion(cal[3], cal[4], cal[5], cal[6]);
    const dq = qc.clone().invert().multiply(new THREE.Quaternion(nom[3], nom[4], nom[5], nom[6]));
    if (dq.w < 0) dq.set(-dq.x, -dq.y, -dq.z, -dq.w);
    const s = Math.sqrt(Math.max(0, 1 - dq.w * dq.w));
    const q = qc.clone();
    if (s > 1e-12) q.multiply(new THREE.Quaternion().setFromAxisAngle(new THREE.Vector3(dq.x / s, dq.y / s, dq.z / s), 2 * Math.acos(Math.min(1, dq.w)) * k));
    return [p, q];
  }
  function tipPositions(model, k) {
    const c = D.clouds[model];
    return c.index.map((i, j) => v3(D.points[D.group[i]]).add(v3(c.offset[j]).multiplyScalar(k)));
  }
  function apply(k) {
    const r = D.marker * k * D.spread;
    for (const model of ["nominal", "calibrated"]) {
      const pos = tipPositions(model, k);
      D.clouds[model].index.forEach((i, j) => {
        const o = node(["meshcat", "tips", model, String(i)]).object;
        o.position.copy(pos[j]); o.scale.setScalar(Math.max(r, 1e-6));
      });
    }
    const kg = D.ghost_k * k / D.k;
    for (const g of D.ghost) {
      const [p, q] = magnifiedPose(g.calibrated, g.nominal, kg);
      const o = node(["meshcat", "nominal", g.name]).object;
      o.position.copy(p); o.quaternion.copy(q);
    }
    const fmt = (x) => (x >= 10 ? Math.round(x) : x.toPrecision(2)).toString();
    document.getElementById("urdfcal-k").textContent = fmt(k);
    document.getElementById("urdfcal-kg").textContent = fmt(kg);
    viewer.set_dirty();
  }
  function frame(k) {
    // the framing points and the tips' markers, right of the legend (room for the labels on the right)
    const legend = document.getElementById("urdfcal-legend");
    const left = Math.min(0.45, (legend.offsetLeft + legend.offsetWidth + 8) / Math.max(1, window.innerWidth));
    const right = Math.min(0.1, 40 / Math.max(1, window.innerWidth));
    const tips = tipPositions("nominal", k), r = D.marker * k * D.spread;
    const points = D.camera.frame.map(v3).concat(tips);
    urdfcalFitCamera(viewer, D.camera.target, D.camera.direction, points,
                     points.map((_, j) => (j < D.camera.frame.length ? 0 : r)), left, right, 0.92);
  }
  // each point's label, on screen just right of its (magnified) cloud: the legend's rows by name
  const labelEls = D.labels.map((text) => {
    const el = document.createElement("div"); el.className = "urdfcal-label"; el.textContent = text;
    document.body.appendChild(el); return el;
  });
  let labelK = D.k;
  function placeLabels() {
    const canvas = viewer.renderer.domElement, rect = canvas.getBoundingClientRect();
    const toScreen = (p) => {
      const w = p.clone(); node(["meshcat"]).object.localToWorld(w); w.project(viewer.camera);
      return [rect.left + (w.x + 1) / 2 * rect.width, rect.top + (1 - w.y) / 2 * rect.height, w.z];
    };
    const tips = tipPositions("nominal", labelK), r = D.marker * labelK * D.spread;
    D.points.forEach((p, g) => {
      const c = toScreen(v3(p));
      let right = c[0];
      D.clouds.nominal.index.forEach((i, j) => {
        if (D.group[i] !== g) return;
        const q = toScreen(tips[j].clone().add(new THREE.Vector3(r, 0, 0)));
        const q2 = toScreen(tips[j].clone().add(new THREE.Vector3(0, r, 0)));
        right = Math.max(right, q[0], q2[0], 2 * toScreen(tips[j])[0] - q[0], 2 * toScreen(tips[j])[0] - q2[0]);
      });
      const el = labelEls[g];
      el.style.display = c[2] < 1 ? "block" : "none";
      el.style.left = `${Math.round(right + 4)}px`; el.style.top = `${Math.round(c[1])}px`;
    });
  }
  (function loop() { placeLabels(); requestAnimationFrame(loop); })();
  const slider = document.getElementById("urdfcal-slider");
  const lo = Math.log(1), hi = Math.log(Math.max(10, D.k * 10));
  slider.value = String(Math.round(1000 * (Math.log(D.k) - lo) / (hi - lo)));
  slider.addEventListener("input", () => { labelK = Math.exp(lo + (hi - lo) * Number(slider.value) / 1000); apply(labelK); });
  apply(D.k);
  viewer.set_3d_pane_size();
  frame(D.k);
  placeLabels();
  window.urdfcal = {apply: apply, frame: frame, k: D.k, labels: labelEls};
})();
"""


def script_json(doc) -> str:
    """JSON safe inside <script> (no "</" can close it)."""
    import json

    return json.dumps(doc, separators=(",", ":")).replace("</", "<\\/")


def page_html(robot: Robot, calibrated_model: pin.Model, scene: SceneData, title: str,
              magnification: float | None = None) -> str:
    """The self-contained page: meshcat's viewer (three.js) inlined, the scene, the legend and
    the magnification slider; no network needed or requested."""
    import base64
    import html

    import umsgpack

    built = build_scene(robot, calibrated_model, scene, magnification)
    viewer = viewer_js()
    data = dict(built.data, commands=[base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in built.commands])
    shown = built.data["clouds"]["nominal"]["index"]
    legend = _legend(scene, built.magnification, title, shown[1] - shown[0] if len(shown) > 1 else 1, built.data["n_other"],
                     robot.visuals_note)
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{html.escape(title)}</title><style>{PAGE_CSS}</style></head>
<body><div id="meshcat-pane"></div>
{legend}
<script>{viewer}</script>
<script>var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));</script>
<script type="application/json" id="urdfcal-data">{script_json(data)}</script>
<script>{CAMERA_FIT_JS}</script>
<script>{PAGE_JS}</script>
</body></html>
"""


def viewer_js() -> str:
    """meshcat's viewer bundle (three.js included), found without importing meshcat (IPython)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.find_spec("meshcat")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("meshcat is not installed")
    folder = Path(next(iter(spec.submodule_search_locations)))
    return (folder / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")


def page_title(robot: Robot, data_name: str) -> str:
    """The page title: robot and data file."""
    return f"urdfcal: {robot.name} calibrated on {data_name}"


def static_page(robot: Robot, calibrated_model: pin.Model, scene: SceneData, title: str | None = None) -> str:
    """Self-contained HTML of the scene (see :func:`page_html`)."""
    return page_html(robot, calibrated_model, scene, title or f"urdfcal: {robot.name}")


def serve(robot: Robot, calibrated_model: pin.Model, scene: SceneData, on_ready, title: str | None = None) -> None:
    """Serve the same page on 127.0.0.1 until interrupted; ``on_ready(url)`` is called once."""
    import time

    page = static_page(robot, calibrated_model, scene, title)
    with LocalServer(page) as server:
        server.close_zmq()  # the page is complete: no local process may send the viewer commands
        on_ready(server.page_url)
        try:
            while True:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
