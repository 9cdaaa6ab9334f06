"""The before/after page in a real browser (headless Chromium), the local server, the plots."""

from __future__ import annotations

import io
import shutil
import urllib.request

import numpy as np
import pytest

from urdfcal.design import simulate
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot
from urdfcal.outputs import viz

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]


@pytest.fixture(scope="module")
def calibrated_ur5():
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(0), points=3, orientations=10)
    s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
    return robot, s, calibrate(robot, s.dataset)


def test_scene_contents(calibrated_ur5):
    robot, s, result = calibrated_ur5
    scene, model = viz.scene_data(robot, s.dataset, result=result)
    assert scene.tips_nominal.shape == scene.tips_calibrated.shape == (30, 3)
    # calibrated tips of one point gather (noise level), nominal ones are spread by mm
    g = s.dataset.group == 0
    spread = lambda x: np.sqrt(np.mean(np.sum((x[g] - x[g].mean(0)) ** 2, axis=1)))  # noqa: E731
    assert spread(scene.tips_calibrated) < 0.5e-3 < spread(scene.tips_nominal)
    np.testing.assert_allclose(scene.tcp, scene.tips_calibrated[0])


def test_local_server_listens_on_loopback_only():
    with viz.LocalServer() as server:
        addresses = server.listening_addresses()
        assert addresses and set(addresses) == {"127.0.0.1"}
        assert server.web_url.startswith("http://127.0.0.1:")
        assert urllib.request.urlopen(server.web_url, timeout=5).status == 200
        assert server.zmq_url.startswith("tcp://127.0.0.1:")


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)


def _colour_fractions(rgb: np.ndarray) -> tuple[float, float]:
    """Fractions of a screenshot covered by the red and by the green tip markers (lit, so by hue)."""
    R, G, B = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return float(((R > G + 50) & (R > B + 50)).mean()), float(((G > R + 30) & (G > B + 20)).mean())


def _blocked_page(p, route_log):
    browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    page = browser.new_page(viewport={"width": 1000, "height": 800})

    def route(r):
        if r.request.url.startswith(("file:", "data:")):
            return r.continue_()
        route_log.append(r.request.url)
        return r.abort()

    page.route("**/*", route)
    return browser, page


def test_offline_page_in_headless_chromium(calibrated_ur5, tmp_path):
    """The default view, no interaction, all network blocked: red and green clouds each cover
    >= 0.3% of a 1000x800 screenshot, the robots are in view, the legend shows k and the per-point
    RMS of the calibration result; then the slider rescales the clouds by the new k."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not shutil.which(CHROMIUM):
        pytest.skip("no Chromium on this machine")
    robot, s, result = calibrated_ur5
    scene, model = viz.scene_data(robot, s.dataset, result=result)
    page_path = tmp_path / "view.html"
    page_path.write_text(viz.static_page(robot, model, scene, viz.page_title(robot, "session.csv")))
    requested = []
    with sync_api.sync_playwright() as p:
        browser, page = _blocked_page(p, requested)
        page.goto(page_path.as_uri())
        page.wait_for_function("() => window.urdfcal !== undefined", timeout=60_000)
        page.wait_for_timeout(300)
        default = _pixels(page.screenshot())
        title = page.title()
        legend = page.inner_text("#urdfcal-legend")
        k = page.evaluate("() => window.urdfcal.k")
        for path in (["nominal"], ["calibrated"], ["tips", "nominal"], ["tips", "calibrated"], ["points"]):
            node = f"viewer.scene_tree.find({['meshcat', *path]!r})"
            assert page.evaluate(f"() => Object.keys({node}.children).length"), path
        # the ghost shares the calibrated arm's geometry objects (one copy of each mesh)
        shared = page.evaluate("""() => { const c = viewer.scene_tree.find(['meshcat', 'calibrated']).children;
            return Object.keys(c).every(n => viewer.scene_tree.find(['meshcat', 'nominal', n, '<object>']).object.geometry
                                               === c[n].children['<object>'].object.geometry); }""")
        # k -> 2k with the slider's own code path: every red marker moves twice as far from its point
        tip = "o => [o.position.x, o.position.y, o.position.z]"
        pos = lambda: np.array(page.evaluate(  # noqa: E731
            f"() => Object.values(viewer.scene_tree.find(['meshcat', 'tips', 'nominal']).children).map(n => ({tip})(n.object))"))
        before = pos()
        page.evaluate(f"() => window.urdfcal.apply({2 * k})")
        after = pos()
        page.evaluate(f"() => window.urdfcal.apply({k})")
        page.evaluate("() => { for (const p of ['/meshcat/nominal', '/meshcat/calibrated'])"
                      " viewer.handle_command({type: 'set_property', path: p, property: 'visible', value: false}); }")
        page.wait_for_timeout(300)
        without = _pixels(page.screenshot())
        browser.close()
    red, green = _colour_fractions(default)
    robots = np.any(np.abs(default - without) > 12, axis=2).mean()
    print(f"default view: red {red:.2%}, green {green:.2%}, robots {robots:.1%}; page {page_path.stat().st_size / 1e6:.2f} MB")
    assert red >= 0.003 and green >= 0.003, (red, green)
    assert robots > 0.03, f"robots cover only {robots:.1%} of the view"
    assert requested == []
    assert "ur5" in title and "session.csv" in title
    assert f"errors ×{k:g}" in legend
    for label, b, a in zip(s.dataset.labels, result.scatter.rms_before, result.scatter.rms_after):
        assert f"{label}\t{b * 1e3:.3f}\t→\t{a * 1e3:.3f}" in legend, legend
    assert shared
    centres = scene.points[scene.group]
    np.testing.assert_allclose(after - centres, 2 * (before - centres), atol=1e-6)
    offsets = scene.tips_nominal - np.array([scene.tips_nominal[scene.group == g].mean(0) for g in range(3)])[scene.group]
    np.testing.assert_allclose(before - centres, k * offsets, atol=1e-6)  # magnified around each point


def test_ur5_page_is_light(calibrated_ur5):
    """The UR5 page stays under 6 MB; the decimated meshes stay within a cell of the originals."""
    from scipy.spatial import cKDTree

    robot, s, result = calibrated_ur5
    scene, model = viz.scene_data(robot, s.dataset, result=result)
    page = viz.static_page(robot, model, scene)
    assert len(page.encode()) <= 6e6
    geom = viz.visual_geometry(robot, robot.model, ghost=False)
    mesh = viz._mesh_of(geom.geometryObjects[2].geometry)  # the upper arm
    cell = 0.8e-3
    small = viz.decimate(mesh, cell)
    assert len(small.faces) < 0.8 * len(mesh.faces)
    d, _ = cKDTree(small.vertices).query(mesh.vertices[np.unique(mesh.faces)])  # every vertex a triangle uses
    assert d.max() <= cell * np.sqrt(3) + 1e-7
    assert small.faces.max() < len(small.vertices) and np.all(np.ptp(np.sort(small.faces, 1), axis=1) > 0)


def test_meshes_are_decimated_once_and_read_back_from_the_cache(monkeypatch, tmp_path):
    """visual_parts against Pinocchio's own load of the URDF (visual_geometry): the same objects,
    links and placements, each mesh within a cache cell of the file's triangles; a second call
    reads the cache (one entry per mesh file) and parses no mesh file, with identical meshes."""
    from scipy.spatial import cKDTree

    monkeypatch.setenv("URDFCAL_CACHE_DIR", str(tmp_path))
    robot = load_robot("ur5")
    reference = viz.visual_geometry(robot, robot.model, ghost=False).geometryObjects
    first = viz.visual_parts(robot, robot.model)
    entries = sorted(p.name for p in viz.mesh_cache_dir().iterdir())
    assert len(entries) == len({o.meshPath for o in reference}) == 7 and all(e.endswith(".npz") for e in entries)
    assert [o.name for o, _ in first] == [o.name for o in reference]
    for (obj, mesh), ref in zip(first, reference):
        assert obj.parentJoint == ref.parentJoint and obj.placement.isApprox(ref.placement)
        full = viz._mesh_of(ref.geometry)
        extent = float(np.ptp(full.vertices, axis=0).max())
        d, _ = cKDTree(mesh.vertices).query(full.vertices[np.unique(full.faces)])
        assert d.max() <= viz.CACHE_CELL_FRACTION * extent * np.sqrt(3) + 1e-6
        assert len(mesh.faces) <= len(full.faces)

    def no_mesh_files(*args, **kwargs):
        raise AssertionError("a mesh file was parsed although every mesh is in the cache")

    monkeypatch.setattr(viz, "visual_geometry", no_mesh_files)
    second = viz.visual_parts(robot, robot.model)
    assert [o.name for o, _ in second] == [o.name for o, _ in first]
    for (a, ma), (b, mb) in zip(first, second):
        assert a.parentJoint == b.parentJoint and a.placement.isApprox(b.placement)
        np.testing.assert_array_equal(ma.vertices, mb.vertices)
        np.testing.assert_array_equal(ma.faces, mb.faces)
    mesh_file = tmp_path / "m.stl"
    mesh_file.write_bytes(b"solid x\nendsolid x\n")
    key = viz._mesh_key(mesh_file, "1 1 1")
    mesh_file.write_bytes(b"solid y\nendsolid y\n")
    assert viz._mesh_key(mesh_file, "1 1 1") != key != viz._mesh_key(mesh_file, "2 2 2")  # a changed file: a new entry


def test_plots_are_rendered_with_literal_labels(calibrated_ur5):
    from PIL import Image

    from urdfcal.fit.cost import ChainKinematics
    from urdfcal.outputs.plots import render_plots

    robot, s, result = calibrated_ur5
    kin = ChainKinematics(robot, result.model.chain, result.dataset.angles)
    before = kin.tips(result.model.chain.params, result.model.tcp_nominal, jacobian=False)[0]
    after = kin.tips(result.model.params, result.model.tcp, jacobian=False)[0]
    labels = [r"$\foo{$", "p1", "50% $x"]  # not typesettable as mathtext: shown literally
    pngs = render_plots(labels, result.scatter.rms_before, result.scatter.rms_after, before, after, result.dataset.group, result.solve.history)
    assert list(pngs) == ["scatter.png", "clouds.png", "convergence.png"]
    for png in pngs.values():
        w, h = Image.open(io.BytesIO(png)).size
        assert w > 300 and h > 200


def test_view_serve_stops_cleanly_on_ctrl_c(calibrated_ur5, tmp_path):
    import signal
    import subprocess
    import sys

    from urdfcal.model.urdf_writer import write_calibrated_urdf
    from urdfcal.session.data import write_csv

    robot, s, result = calibrated_ur5
    data, cal = tmp_path / "data.csv", tmp_path / "cal.urdf"
    write_csv(data, s.dataset, robot.joint_names)
    write_calibrated_urdf(robot, result.model.chain, result.model.params, result.model.tcp, cal)
    proc = subprocess.Popen([sys.executable, "-m", "urdfcal", "view", "ur5", "--data", str(data),
                             "--calibrated", str(cal), "--serve"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert "http://127.0.0.1:" in line and "127.0.0.1 only" in line
        url = line.split()[3]
        reply = urllib.request.urlopen(url, timeout=5)
        body = reply.read().decode()
        assert reply.status == 200 and url.endswith("/view")
        # the same page as --html: legend, title naming robot and data, the scene's data
        assert 'id="urdfcal-legend"' in body and "<title>urdfcal: ur5 calibrated on data.csv</title>" in body
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "viewer stopped" in out and "Traceback" not in err


def _status(port: int, path: str, headers: dict) -> int:
    """HTTP status of a raw GET (the Host header is ours to choose, as a rebinding page's is)."""
    import socket

    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall((f"GET {path} HTTP/1.1\r\n" + "".join(f"{k}: {v}\r\n" for k, v in headers.items()) + "\r\n").encode())
        return int(s.recv(100).split(b" ", 2)[1])


def test_local_server_refuses_dns_rebinding():
    import re

    ws = {"Upgrade": "websocket", "Connection": "Upgrade", "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==",
          "Sec-WebSocket-Version": "13"}
    with viz.LocalServer(page="<p>the page</p>") as server:
        port = int(re.search(r":(\d+)/", server.web_url).group(1))
        assert server.page_url == f"http://127.0.0.1:{port}/view"
        assert _status(port, "/view", {"Host": f"127.0.0.1:{port}"}) == 200
        assert _status(port, "/view", {"Host": f"evil.example:{port}"}) == 403
        assert _status(port, "/static/", {"Host": f"127.0.0.1:{port}"}) == 200
        assert _status(port, "/static/", {"Host": f"localhost:{port}"}) == 200
        assert _status(port, "/static/", {"Host": "evil.example"}) == 403
        assert _status(port, "/static/", {"Host": f"evil.example:{port}"}) == 403
        assert _status(port, "/static/", {"Host": f"127.0.0.1:{port + 1}"}) == 403
        assert _status(port, "/static/", {}) in (400, 403)  # tornado itself rejects HTTP/1.1 without Host
        assert _status(port, "/", {**ws, "Host": f"evil.example:{port}", "Origin": f"http://evil.example:{port}"}) == 403
        assert _status(port, "/", {**ws, "Host": f"127.0.0.1:{port}", "Origin": f"http://evil.example:{port}"}) == 403
        assert _status(port, "/", {**ws, "Host": f"127.0.0.1:{port}", "Origin": "null"}) == 403
        assert _status(port, "/", {**ws, "Host": f"127.0.0.1:{port}", "Origin": f"http://127.0.0.1:{port}"}) == 101
    assert not viz.loopback_request("127.0.0.1.evil.example:80", None, 80)
    assert viz.loopback_request("[::1]:80", "http://[::1]:80", 80)


def test_scaled_mesh_is_sent_once_in_metres(tmp_path):
    """A mesh given in mm with scale 0.001: the page carries its vertices in metres (Pinocchio
    scales at load; scaling again would shrink it 1000x), once, for the calibrated arm only."""
    (tmp_path / "a.stl").write_text("solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 50 0 0\n"
                                    "vertex 0 50 0\nendloop\nendfacet\nendsolid t\n")
    (tmp_path / "r.urdf").write_text(
        '<robot name="r"><link name="base"/>'
        '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>'
        '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
        '<link name="l1"><visual><geometry><mesh filename="a.stl" scale="0.001 0.001 0.001"/></geometry></visual></link>'
        '<joint name="t" type="fixed"><parent link="l1"/><child link="tool"/><origin xyz="0.3 0 0"/></joint><link name="tool"/></robot>')
    robot = load_robot(str(tmp_path / "r.urdf"), "base", "tool")
    tips = np.array([[0.3, 0, 0.1], [0.301, 0, 0.1], [0.3, 0.1, 0.1], [0.3, 0.1, 0.102]])
    scene = viz.SceneData(np.zeros(robot.model.nq), tips, tips, np.array([[0.3, 0, 0.1], [0.3, 0.1, 0.1]]), tips[0],
                          np.array([0, 0, 1, 1]), ("a", "b"))
    built = viz.build_scene(robot, robot.model, scene)
    meshes = [c["object"]["geometries"][0] for c in built.commands
              if c["type"] == "set_object" and c["object"]["geometries"][0]["type"] == "BufferGeometry"]
    assert len(meshes) == 1 and [g["name"] for g in built.data["ghost"]] == ["00_l1_0"]  # on a moving link: ghosted
    xyz = np.frombuffer(meshes[0]["data"]["attributes"]["position"]["array"].data, dtype=np.float32).reshape(-1, 3)
    np.testing.assert_allclose(np.ptp(xyz, axis=0), [0.05, 0.05, 0.0], atol=1e-6)
    # k from the 1-2-5 series: the RMS scatter here is 1 mm, the scene radius ~0.2 m
    assert built.magnification in {m * 10.0**e for e in range(0, 4) for m in (1, 2, 5)}
    assert 0.3 <= built.magnification * viz.overall_rms(tips, scene.group, 2) / (0.1 * 0.2) <= 3


def test_primitive_shapes_lower_as_pinocchios_meshcat_viewer_does():
    """primitive_object (written out: Pinocchio's viewer module imports trimesh and viser) against
    pinocchio.visualize's loadPrimitive + meshcat's lowering: the same three.js geometry and matrix."""
    import coal
    import meshcat.geometry as mg
    import pinocchio as pin
    from pinocchio.visualize.meshcat_visualizer import loadPrimitive

    shapes = [coal.Box(0.1, 0.2, 0.3), coal.Sphere(0.05), coal.Cylinder(0.04, 0.3), coal.Cone(0.05, 0.2)]
    for k, shape in enumerate(shapes):
        obj = pin.GeometryObject(f"s{k}", 0, pin.SE3.Identity(), shape)
        ours, ref = viz.primitive_object(obj, 0x123456), mg.Mesh(loadPrimitive(obj), mg.MeshLambertMaterial(color=0x123456)).lower()
        a, b = ours["geometries"][0], ref["geometries"][0]
        assert a["type"] == b["type"] and {k for k in a if k != "uuid"} <= set(b), (a, b)
        for key in a:
            if key not in ("uuid", "type"):
                assert np.allclose(a[key], b[key]), (key, a[key], b[key])
        np.testing.assert_allclose(ours["object"]["matrix"], np.array(ref["object"]["matrix"], dtype=float))
        assert ours["materials"][0]["color"] == 0x123456


def test_generated_ur_arms_say_they_are_drawn_as_cylinders():
    robot = load_robot("ur5e")
    notes = viz.mesh_notes(robot)
    assert any("ur5e is drawn with plain cylinders" in n for n in notes)
    assert all(mesh is None for _, mesh in viz.visual_parts(robot, robot.model))  # no meshes indeed
    assert not any("cylinders" in n for n in viz.mesh_notes(load_robot("ur5")))  # example-robot-data's meshes
