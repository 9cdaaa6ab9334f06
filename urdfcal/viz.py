"""Before/after scene in meshcat: nominal ghost, calibrated robot, tip clouds, fixed points.

Scene paths (each toggles in the viewer): ``nominal`` (semi-transparent ghost), ``calibrated``
(solid), ``tips/nominal`` (red: each sample's tip under the nominal model + pivot TCP),
``tips/calibrated`` (green), ``points`` (blue: estimated fixed points), ``tcp`` (yellow: the
calibrated tool tip at the displayed sample). Positions are in the URDF world frame [m].

meshcat's own server listens on every interface; :class:`LocalServer` runs the same bridge
bound to 127.0.0.1 only, in a background thread, for both the live viewer and the offline page
(``static_html``, which inlines three.js and the viewer: no network needed).
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .robot import Robot

GHOST_RGBA = np.array([0.55, 0.6, 0.7, 0.35])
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
    """meshcat's ZMQ/websocket bridge, bound to 127.0.0.1, running in a daemon thread.

    Every HTTP and websocket request whose ``Host`` / ``Origin`` is not a loopback name with
    this server's port is answered 403 (see :func:`loopback_request`).
    """

    def __init__(self):
        import tornado.web
        from meshcat.servers.zmqserver import ZMQWebSocketBridge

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
                app.__class__ = _LocalApplication
                return app

        ready = threading.Event()
        self._error: BaseException | None = None

        def run():
            asyncio.set_event_loop(asyncio.new_event_loop())
            try:
                self.bridge = _LocalBridge(host="127.0.0.1")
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

    def listening_addresses(self) -> list[str]:
        """Host addresses of the web server's listening sockets (all 127.0.0.1)."""
        return [sock.getsockname()[0] for sock in self.bridge.app.http_server._sockets.values()]

    def visualizer(self):
        """A meshcat.Visualizer connected to this server (its URL banner suppressed)."""
        import meshcat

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


@dataclass
class SceneData:
    """What the scene shows, in the URDF world frame [m]."""

    q: np.ndarray  # Pinocchio configuration displayed
    tips_nominal: np.ndarray  # (N, 3)
    tips_calibrated: np.ndarray  # (N, 3)
    points: np.ndarray  # (G, 3) estimated fixed points
    tcp: np.ndarray  # (3,) calibrated tool tip at the displayed configuration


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


def visual_description(robot: Robot) -> VisualDescription:
    """Resolve the visual meshes of ``robot`` (see :class:`VisualDescription`)."""
    from .packages import is_inside

    tree = robot.urdf_tree()
    meshes = [(geometry, mesh) for visual in tree.getroot().iter("visual")
              for geometry in visual.findall("geometry") for mesh in geometry.findall("mesh")]
    uris = [mesh.get("filename", "") for _, mesh in meshes]
    roots = robot.packages.mesh_roots(uris)
    missing, outside = [], []
    for (geometry, mesh), uri in zip(meshes, uris):
        path = robot.packages.resolve(uri) if uri else None
        if path is not None and path.is_file() and is_inside(path, roots):
            mesh.set("filename", str(path.resolve()))
            continue
        (missing if path is None or not path.is_file() else outside).append(uri)
        geometry.remove(mesh)
        ET.SubElement(geometry, "sphere", radius=repr(MISSING_MESH_RADIUS))
    xml = ET.tostring(tree.getroot(), encoding="unicode")
    return VisualDescription(xml, tuple(dict.fromkeys(missing)), tuple(dict.fromkeys(outside)))


def mesh_notes(robot: Robot) -> list[str]:
    """One line per kind of mesh the view cannot show (for the command to print), or none."""
    desc = visual_description(robot)
    notes = []
    if desc.missing:
        notes.append(f"view: {len(desc.missing)} mesh(es) not found, drawn as spheres "
                     f"(give --package-dir NAME=DIR): {', '.join(desc.missing)}")
    if desc.outside:
        notes.append(f"view: {len(desc.outside)} mesh(es) outside the URDF's folder and packages not inlined, "
                     f"drawn as spheres (allow with --allow-mesh-dir DIR): {', '.join(desc.outside)}")
    return notes


def visual_geometry(robot: Robot, model: pin.Model, ghost: bool) -> pin.GeometryModel:
    """Visual geometry of ``model`` from the resolved description (:func:`visual_description`);
    with ``ghost``, every object in the ghost colour."""
    desc = visual_description(robot)
    try:
        geom = pin.buildGeomFromUrdfString(model, desc.xml, pin.GeometryType.VISUAL)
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


def _points(vis_node, positions: np.ndarray, color: int, radius: float) -> None:
    import meshcat.geometry as mg

    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    if len(positions) > MAX_SPHERES:
        colors = np.tile(np.array([[(color >> 16) & 255, (color >> 8) & 255, color & 255]]).T / 255.0, len(positions))
        vis_node.set_object(mg.PointCloud(positions.T, colors, size=radius * 2))
        return
    sphere = mg.Sphere(radius)
    material = mg.MeshLambertMaterial(color=color)
    for i, p in enumerate(positions):
        vis_node[f"{i}"].set_object(sphere, material)
        vis_node[f"{i}"].set_transform(pin.SE3(np.eye(3), p).homogeneous)


def build_scene(vis, robot: Robot, calibrated_model: pin.Model, scene: SceneData) -> None:
    """Fill a meshcat Visualizer with the before/after scene and frame the camera on it."""
    from pinocchio.visualize import MeshcatVisualizer

    models = {"nominal": (robot.model, True), "calibrated": (calibrated_model, False)}
    bodies = []
    for name, (model, ghost) in models.items():
        viz = MeshcatVisualizer(model, None, visual_geometry(robot, model, ghost))
        viz.initViewer(viewer=vis)
        viz.loadViewerModel(rootNodeName=name)
        viz.display(scene.q)
        bodies.append(np.array([viz.data.oMi[j].translation for j in range(1, model.njoints)]))
    radius = 0.003
    _points(vis["tips/nominal"], scene.tips_nominal, NOMINAL_TIP, radius)
    _points(vis["tips/calibrated"], scene.tips_calibrated, CALIBRATED_TIP, radius)
    _points(vis["points"], scene.points, POINT, 2.5 * radius)
    _points(vis["tcp"], scene.tcp[None], TCP, 3 * radius)
    frame_camera(vis, np.vstack([*bodies, scene.tcp[None]]))


def frame_camera(vis, world_points: np.ndarray) -> None:
    """Frame the points' bounding box from a three-quarter angle.

    The viewer's orbit controls look at the scene origin, so the scene (``/meshcat``) is shifted
    to put the box centre there, and the camera set back in proportion to the box size.
    """
    lo, hi = world_points.min(axis=0), world_points.max(axis=0)
    centre, radius = 0.5 * (lo + hi), max(0.5 * float(np.linalg.norm(hi - lo)), 0.1)
    vis.set_transform(pin.SE3(np.eye(3), -centre).homogeneous)
    direction = np.array([1.0, -1.1, 0.75])
    offset = direction / np.linalg.norm(direction) * radius * 1.9  # world (z up)
    # the camera node is y-up: world (x, y, z) → (x, z, −y)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [offset[0], offset[2], -offset[1]])


def scene_data(robot: Robot, dataset, result=None, calibrated=None, sample: int = 0) -> tuple[SceneData, pin.Model]:
    """Scene contents from a calibration result (or a calibrated Robot loaded from its URDF)."""
    from . import dh
    from .cost import ChainKinematics, PivotProblem
    from .pivot import pivot_tcp
    from .urdf_writer import calibrated_model

    if not 0 <= sample < dataset.n_samples:
        from .errors import DataError

        raise DataError(f"--sample {sample}: the data has {dataset.n_samples} samples")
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
    return SceneData(q, to_world(x_nom), to_world(x_cal), to_world(points), to_world(x_cal[sample])), model


def static_page(robot: Robot, calibrated_model: pin.Model, scene: SceneData) -> str:
    """Self-contained HTML of the scene (three.js and the viewer inlined)."""
    with LocalServer() as server:
        vis = server.visualizer()
        build_scene(vis, robot, calibrated_model, scene)
        html = vis.static_html()
    return html


def serve(robot: Robot, calibrated_model: pin.Model, scene: SceneData, on_ready) -> None:
    """Serve the live viewer on 127.0.0.1 until interrupted; ``on_ready(url)`` is called once."""
    import time

    with LocalServer() as server:
        vis = server.visualizer()
        build_scene(vis, robot, calibrated_model, scene)
        on_ready(server.web_url)
        try:
            while True:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
