"""The live page of ``urdfcal record --serve``: the arm as it moves, the next planned pose as a
ghost, the captured tips per point, the progress (k of N), the current ``assess`` verdict and a
plot of the predicted workspace error against rows captured.

It is served by :class:`urdfcal.outputs.viz.LocalServer` (127.0.0.1 only, every request's
``Host`` / ``Origin`` checked) at ``/view``, built from viz.py's scene pieces (visual geometry,
decimated meshes, meshcat's viewer bundle); the page polls ``/status`` (JSON, same server and
checks) a few times a second. Positions in the URDF world frame [m].

:class:`LivePage` is fed by the record loop (one thread) and read by the server thread; each
update rebuilds the status document under a lock.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pinocchio as pin

from ..model.robot import Robot
from . import viz

POINT_COLOURS = (0x1F77B4, 0xFF7F0E, 0x2CA02C, 0xD62728, 0x9467BD, 0x8C564B, 0xE377C2, 0x17BECF)
TIP_MAGNIFICATION = 10.0
"""Each point's captured tips are drawn around their mean with their scatter magnified this much."""
TIP_RADIUS = 0.006  # m
LIVE_PERIOD = 0.1  # s: the live arm's pose is refreshed at most this often
EVENTS_SHOWN = 8
FRAME_POSES = 24
"""Planned rows (at most, evenly picked) whose link origins the camera keeps in view."""
FRAME_PAD = 0.08
"""[m] margin around each framing point (a link's half-width)."""

PAGE_CSS = """
body { margin: 0; font-family: sans-serif; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
#urdfcal-live { position: absolute; left: 8px; top: 8px; background: rgba(255,255,255,0.9); padding: 8px 10px;
  border-radius: 6px; font-size: 13px; width: 330px; box-shadow: 0 1px 4px rgba(0,0,0,0.25); }
#urdfcal-live .title { font-weight: bold; margin-bottom: 4px; }
#urdfcal-progress { font-size: 18px; font-weight: bold; margin: 4px 0; }
#urdfcal-verdict { margin: 4px 0; padding: 3px; border-radius: 3px; background: #eee; }
#urdfcal-verdict.good { background: #c8efc8; font-weight: bold; }
#urdfcal-verdict.weak { background: #f8e3b8; }
#urdfcal-next { margin: 4px 0; color: #5b2c7a; }
#urdfcal-events { font-family: monospace; font-size: 11px; color: #333; white-space: pre-wrap; max-height: 22vh;
  overflow-y: auto; }
#urdfcal-points span { display: inline-block; margin-right: 8px; }
#urdfcal-points .sw { display: inline-block; width: 10px; height: 10px; border-radius: 5px; margin-right: 3px; }
"""

PAGE_JS = r"""
(function () {
  const THREE = MeshCat.THREE;
  const D = JSON.parse(document.getElementById("urdfcal-data").textContent);
  const bytes = (b64) => {
    const s = atob(b64); const a = new Uint8Array(s.length);
    for (let i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
    return a;
  };
  for (const c of D.commands) viewer.handle_command_bytearray(bytes(c));
  const node = (path) => viewer.scene_tree.find(path);
  const ghostMaterial = new THREE.MeshLambertMaterial({color: D.ghost_color, transparent: true, opacity: 0.35,
                                                       depthWrite: false});
  for (const name of D.links) {
    const src = node(["meshcat", "live", name, "<object>"]).object;
    const m = new THREE.Mesh(src.geometry, ghostMaterial);
    m.renderOrder = 1;
    viewer.set_object(["meshcat", "ghost", name], m);
  }
  const state = {version: -1, tips: {}, status: null};
  function place(root, poses) {
    for (const name in poses) node(["meshcat", root, name]).set_transform(poses[name]);
  }
  function plot(history, nominal) {
    const svg = document.getElementById("urdfcal-plot");
    if (!history.length) { svg.innerHTML = ""; return; }
    const W = 310, H = 110, L = 34, B = 18;
    const xmax = Math.max(D.total || 0, ...history.map(h => h[0]), 2);
    // the first rows' predictions are huge (parameters undetermined): the axis stops at 1.5x nominal
    const top = Math.max(...history.map(h => h[1]));
    const ymax = nominal ? Math.min(top, 1.5 * nominal) * 1.1 : top * 1.1;
    const X = (x) => L + (W - L - 4) * x / xmax, Y = (y) => (H - B) * (1 - Math.min(y, ymax) / ymax) + 2;
    const pts = history.map(h => `${X(h[0]).toFixed(1)},${Y(h[1]).toFixed(1)}`).join(" ");
    let s = `<line x1="${L}" y1="${H - B + 2}" x2="${W}" y2="${H - B + 2}" stroke="#888"/>`;
    s += `<line x1="${L}" y1="2" x2="${L}" y2="${H - B + 2}" stroke="#888"/>`;
    if (nominal) {
      s += `<line x1="${L}" y1="${Y(nominal)}" x2="${W}" y2="${Y(nominal)}" stroke="#c66" stroke-dasharray="4 3"/>`;
      s += `<text x="${W - 2}" y="${Y(nominal) - 3}" font-size="10" text-anchor="end" fill="#c66">nominal</text>`;
    }
    s += `<polyline points="${pts}" fill="none" stroke="#1f77b4" stroke-width="2"/>`;
    for (const h of history) s += `<circle class="urdfcal-dot" cx="${X(h[0])}" cy="${Y(h[1])}" r="2.5" fill="#1f77b4"/>`;
    s += `<text x="2" y="10" font-size="10">${ymax.toFixed(2)} mm</text><text x="2" y="${H - B}" font-size="10">0</text>`;
    s += `<text x="${W}" y="${H - 2}" font-size="10" text-anchor="end">rows captured (of ${xmax})</text>`;
    svg.innerHTML = s;
  }
  function apply(st) {
    state.status = st;
    if (st.live) place("live", st.live);
    const ghost = node(["meshcat", "ghost"]).object;
    ghost.visible = !!st.ghost;
    if (st.ghost) place("ghost", st.ghost);
    for (const label in st.tips) {
      const tips = st.tips[label];
      const have = state.tips[label] || 0;
      for (let k = have; k < tips.length; k++) {
        viewer.handle_command({type: "set_object", path: `/meshcat/tips/${label}/${k}`, object: D.spheres[st.colour[label]]});
      }
      for (let k = 0; k < tips.length; k++) node(["meshcat", "tips", label, String(k)]).set_transform(tips[k]);
      state.tips[label] = tips.length;
    }
    document.getElementById("urdfcal-progress").textContent = st.progress;
    const v = document.getElementById("urdfcal-verdict");
    v.textContent = st.verdict;
    const weak = st.verdict.startsWith("WEAK") || st.verdict.startsWith("INSUFF");
    v.className = st.verdict.startsWith("GOOD") ? "good" : (weak ? "weak" : "");
    document.getElementById("urdfcal-next").textContent = st.next ? "next: " + st.next : "";
    document.getElementById("urdfcal-events").textContent = st.events.join("\n");
    document.getElementById("urdfcal-points").innerHTML = Object.keys(st.tips).map(l =>
      `<span><span class="sw" style="background:#${st.colour_hex[l]}"></span>${l}: ${st.tips[l].length}</span>`).join("");
    plot(st.history, st.nominal);
    viewer.set_dirty();
  }
  async function poll() {
    try {
      const r = await fetch("/status?since=" + state.version, {cache: "no-store"});
      if (r.ok) {
        const st = await r.json();
        if (st.version !== state.version) { state.version = st.version; apply(st); }
      }
    } catch (e) { /* the recording ended: keep the last state */ }
    setTimeout(poll, 200);
  }
  function frame() {
    // the arm over the planned poses and the fixture points, right of the panel
    viewer.set_3d_pane_size();
    const panel = document.getElementById("urdfcal-live");
    const left = Math.min(0.45, (panel.offsetLeft + panel.offsetWidth + 8) / Math.max(1, window.innerWidth));
    const points = D.camera.frame.map((p) => new THREE.Vector3(p[0], p[1], p[2]));
    urdfcalFitCamera(viewer, D.camera.target, D.camera.direction, points, points.map(() => D.camera.pad), left, 0.03,
                     0.9);
  }
  frame();
  window.addEventListener("resize", frame);
  window.urdfcal = {state: state, apply: apply, frame: frame};
  poll();
})();
"""


def _matrix(M: np.ndarray) -> list:
    """A 4x4 transform as meshcat's column-major list."""
    return np.asarray(M, dtype=float).T.ravel().tolist()


def _sphere_matrix(centre: np.ndarray, radius: float) -> list:
    """meshcat transform of a unit sphere scaled to ``radius`` [m] at ``centre`` (3,) [m]."""
    M = np.diag([radius, radius, radius, 1.0])
    M[:3, 3] = centre
    return _matrix(M)


class LivePage:
    """The live page's state and its server (see the module docstring)."""

    def __init__(self, robot: Robot, targets=None, title: str | None = None):
        self.robot, self.targets = robot, targets
        self.title = title or f"urdfcal record: {robot.name}"
        self._lock = threading.Lock()
        self._parts = viz.visual_parts(robot, robot.model)  # (geometry object, mesh or None) per visual
        self._data = robot.model.createData()
        self._names = [f"{i:02d}_{obj.name}".replace("/", "_") for i, (obj, _) in enumerate(self._parts)]
        pin.framesForwardKinematics(robot.model, self._data, robot.q_reference)  # the base's place: no chain joint
        self._T_world_base = self._data.oMf[robot.base_frame_id].homogeneous.copy()
        self._version = 0
        self._live: dict | None = None
        self._live_at = 0.0
        self._ghost: dict | None = None
        self._next = ""
        self._tips: dict[str, list[np.ndarray]] = {}
        self._progress = "0 rows"
        self._verdict = "not yet"
        self._history: list = []
        self._nominal: float | None = None
        self._events: list[str] = []
        self._doc = "{}"
        self.server: viz.LocalServer | None = None
        self.url = ""
        self._rebuild()

    # --- state (record loop) ---------------------------------------------------------------

    def _link_poses(self, angles: np.ndarray) -> dict:
        q = self.robot.configurations(np.asarray(angles, dtype=float))[0]
        pin.forwardKinematics(self.robot.model, self._data, q)
        return {name: _matrix((self._data.oMi[obj.parentJoint] * obj.placement).homogeneous)
                for name, (obj, _) in zip(self._names, self._parts)}

    def live(self, angles: np.ndarray) -> None:
        now = time.perf_counter()
        if now - self._live_at < LIVE_PERIOD:
            return
        self._live_at = now
        poses = self._link_poses(angles)
        with self._lock:
            self._live = poses
            self._rebuild()

    def next_pose(self, row: int | None) -> None:
        poses = self._link_poses(self.targets.angles[row]) if row is not None and self.targets is not None else None
        with self._lock:
            self._ghost = poses
            self._next = self.targets.describe(row) if poses is not None else ""
            self._rebuild()

    def captured(self, label: str, angles: np.ndarray) -> None:
        T = self.robot.frame_poses(np.asarray(angles, dtype=float)[None])[0]
        tcp = self.targets.tcp if self.targets is not None else np.zeros(3)
        tip = T[:3, :3] @ tcp + T[:3, 3]
        world = self._T_world_base[:3, :3] @ tip + self._T_world_base[:3, 3]
        with self._lock:
            self._tips.setdefault(label, []).append(world)
            self._rebuild()

    def progress(self, done: int, total: int | None, verdict: str, history: list, nominal: float | None = None) -> None:
        with self._lock:
            self._progress = f"{done} of {total} planned rows" if total else f"{done} rows"
            if total and done >= total:
                self._ghost, self._next = None, ""
            self._verdict = verdict
            self._history = [(k, v * 1e3) for k, v in history]
            self._nominal = nominal * 1e3 if nominal else None
            self._rebuild()

    def event(self, line: str) -> None:
        with self._lock:
            self._events = (self._events + [line])[-EVENTS_SHOWN:]
            self._rebuild()

    def _rebuild(self) -> None:
        """The status document (under the lock)."""
        tips, colours, hexes = {}, {}, {}
        for i, (label, xs) in enumerate(self._tips.items()):
            X = np.array(xs)
            centre = X.mean(axis=0)
            shown = centre + TIP_MAGNIFICATION * (X - centre)
            tips[label] = [_sphere_matrix(p, TIP_RADIUS) for p in shown]
            colours[label] = str(POINT_COLOURS[i % len(POINT_COLOURS)])
            hexes[label] = f"{POINT_COLOURS[i % len(POINT_COLOURS)]:06x}"
        self._version += 1
        self._doc = json.dumps({
            "version": self._version, "live": self._live, "ghost": self._ghost, "next": self._next, "tips": tips,
            "colour": colours, "colour_hex": hexes, "progress": self._progress, "verdict": self._verdict,
            "history": self._history, "nominal": self._nominal, "events": self._events,
        }, separators=(",", ":"))

    def status(self) -> str:
        with self._lock:
            return self._doc

    # --- the page and its server ---------------------------------------------------------------

    def html(self) -> str:
        import base64
        import html

        import umsgpack

        data = self.robot.model.createData()
        q = self.robot.configurations(self.targets.angles[0] if self.targets is not None else np.zeros(self.robot.n_joints))[0]
        pin.forwardKinematics(self.robot.model, data, q)
        commands: list[dict] = []
        boxes = []
        links = []
        for name, (obj, mesh) in zip(self._names, self._parts):
            lowered = (viz.mesh_object(viz.decimate(mesh, 1e-3), viz.CALIBRATED_COLOR, f"mesh-{name}") if mesh is not None
                       else viz.primitive_object(obj, viz.CALIBRATED_COLOR))
            if lowered is None:
                continue
            M = data.oMi[obj.parentJoint] * obj.placement
            commands.append({"type": "set_object", "path": f"/meshcat/live/{name}", "object": lowered})
            commands.append({"type": "set_transform", "path": f"/meshcat/live/{name}", "matrix": _matrix(M.homogeneous)})
            links.append(name)
            boxes.append(M.translation)
        commands.append({"type": "set_property", "path": "/Axes", "property": "visible", "value": False})
        # a neutral scene (the offline viewer's background), the grid on the base plane
        commands.append({"type": "set_property", "path": "/Background", "property": "top_color", "value": [0.97, 0.97, 0.98]})
        commands.append({"type": "set_property", "path": "/Background", "property": "bottom_color",
                         "value": [0.80, 0.83, 0.87]})
        frame_pts = self._framing_points()
        base = self._T_world_base[:3, 3]
        radius = max(float(np.linalg.norm(frame_pts - base, axis=1).max()), 0.2)
        cell = float(10.0 ** np.round(np.log10(radius / 5)))
        grid = np.diag([cell / 0.5] * 3 + [1.0])
        grid[:3, 3] = [0.0, 0.0, base[2]]
        commands.append({"type": "set_transform", "path": "/Grid", "matrix": grid.T.ravel().tolist()})
        pts = np.array(boxes) if boxes else np.zeros((1, 3))
        if self.targets is not None:
            P = self.targets.points @ self._T_world_base[:3, :3].T + self._T_world_base[:3, 3]
            pts = np.vstack([pts, P])
            for g, X in enumerate(P):
                commands.append({"type": "set_object", "path": f"/meshcat/points/{g}",
                                 "object": viz.sphere_object(POINT_COLOURS[g % len(POINT_COLOURS)], 0.5)})
                commands.append({"type": "set_transform", "path": f"/meshcat/points/{g}",
                                 "matrix": _sphere_matrix(X, 0.5 * TIP_RADIUS)})
        everything = np.vstack([pts, frame_pts])
        target = 0.5 * (everything.min(axis=0) + everything.max(axis=0))
        toward = (self.targets.points.mean(axis=0)[:2] if self.targets is not None else np.array([1.0, 0.0]))
        toward = self._T_world_base[:2, :2] @ toward
        azimuth = float(np.arctan2(toward[1], toward[0])) - np.deg2rad(35) if np.linalg.norm(toward) > 1e-6 else -np.pi / 4
        elevation = np.deg2rad(28)
        direction = [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
        page_data = {
            "commands": [base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in commands],
            "links": links, "ghost_color": viz.GHOST_COLOR,
            "spheres": {str(c): viz.sphere_object(c) for c in POINT_COLOURS},
            "total": self.targets.n_rows if self.targets is not None else 0,
            "camera": {"target": target.tolist(), "direction": [float(v) for v in direction],
                       "frame": everything.tolist(), "pad": FRAME_PAD},
        }
        return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{html.escape(self.title)}</title><style>{PAGE_CSS}</style></head>
<body><div id="meshcat-pane"></div>
<div id="urdfcal-live"><div class="title">{html.escape(self.title)}</div>
<div id="urdfcal-progress">0 rows</div>
<div id="urdfcal-next"></div>
<div id="urdfcal-verdict">not yet</div>
<div class="small">predicted workspace error after calibrating [mm]</div>
<svg id="urdfcal-plot" width="310" height="110"></svg>
<div id="urdfcal-points"></div>
<div class="small">captured tips around each point, scatter &times;{TIP_MAGNIFICATION:g}; ghost: the next planned pose</div>
<div id="urdfcal-events"></div></div>
<script>{viz.viewer_js()}</script>
<script>var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));</script>
<script type="application/json" id="urdfcal-data">{viz.script_json(page_data)}</script>
<script>{viz.CAMERA_FIT_JS}</script>
<script>{PAGE_JS}</script>
</body></html>
"""

    def _framing_points(self) -> np.ndarray:
        """(K, 3) world points the camera keeps in view [m]: the link origins over the planned rows
        (or, without a plan, over spread configurations: the arm's reach) and the base."""
        rows = (self.targets.angles if self.targets is not None else self.robot.spread_angles(24))
        rows = rows[:: max(1, len(rows) // FRAME_POSES)]
        model, data = self.robot.model, self.robot.model.createData()
        out = [self._T_world_base[:3, 3]]
        for q in self.robot.configurations(rows):
            pin.forwardKinematics(model, data, q)
            out += [data.oMi[j].translation.copy() for j in range(1, model.njoints)]
        return np.array(out)

    def start(self, port: int | None = None) -> str:
        """Serve the page on 127.0.0.1 (:attr:`url`); the status at ``/status``."""
        import tornado.web

        page = self

        class _StatusHandler(tornado.web.RequestHandler):
            def get(self):
                self.set_header("Content-Type", "application/json")
                self.set_header("Cache-Control", "no-store")
                self.write(page.status())

        server = viz.LocalServer(self.html(), port=port)
        added = threading.Event()

        def add():
            server.bridge.app.add_handlers(r".*", [(r"/status", _StatusHandler)])
            added.set()

        server.bridge.ioloop.add_callback(add)
        added.wait(10.0)
        self.server, self.url = server, server.page_url
        return self.url

    def stop(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None
