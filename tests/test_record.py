"""``urdfcal record``: the live hold detector against the batch one, the sim loop against simulated
truth, stdin against import-stream, crash safety and resume, bad input, the live page in
headless Chromium, and the Franka adapter against franky-sim."""

from __future__ import annotations

import contextlib
import gc
import importlib
import io
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import urdfcal
from urdfcal.design import simulate
from urdfcal.design.recording import simulate_recording
from urdfcal.design.rehearsal import PlanTargets, operator_stream, rehearse
from urdfcal.model.robot import load_robot
from urdfcal.session import holds
from urdfcal.session.data import Dataset, read_csv, write_csv


@pytest.fixture
def cli(monkeypatch):
    """urdfcal's main(); returns (exit code, stdout, stderr)."""
    main_module = importlib.import_module("urdfcal.cli.main")

    def run(argv, stdin: str | None = None):
        if stdin is not None:
            monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main_module.main([str(a) for a in argv])
        return code, out.getvalue(), err.getvalue()

    return run


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def nominal_plan(robot, seed: int, points: int = 3, orientations: int = 8) -> Dataset:
    """A plan-like session: rows whose nominal tips (TCP 0.1 m along tool z) sit exactly on points."""
    from urdfcal.design.plan import within_margin

    truth = simulate.TrueRobot(robot.model, np.array([0.0, 0.0, 0.1]), {})
    s = simulate.simulate_session(robot, np.random.default_rng(seed), points=points, orientations=2 * orientations,
                                  touch_sigma=0.0, encoder_sigma=0.0, truth=truth, max_tilt=np.deg2rad(35))
    ds = s.dataset
    ok = within_margin(robot, ds.angles, np.deg2rad(5.0))  # as planned rows: inside the limits
    keep = np.concatenate([np.flatnonzero((ds.group == g) & ok)[:orientations] for g in range(points)])
    assert len(keep) == points * orientations
    return ds.subset(keep)


@pytest.fixture(scope="module")
def plan_file(panda, tmp_path_factory):
    path = tmp_path_factory.mktemp("plan") / "plan.csv"
    write_csv(path, nominal_plan(panda, 3), panda.joint_names)
    return path


def test_tracker_finds_the_batch_holds_live():
    """Pushed in 20 ms chunks, the live detector reports the holds find_holds finds (same count,
    spans within one sample, medians within 2 urad), each within 0.2 s of stream after the arm
    moved 1 mrad (about 1 mm at the tip) off the held pose."""
    rng = np.random.default_rng(1)
    rec = simulate_recording(rng.uniform(-1, 1, (10, 6)), rng, glitches=3, pauses=2)
    batch = holds.find_holds(rec.times, rec.values)
    tracker = holds.HoldTracker(6, max_speed=batch.max_speed)
    got, delay = [], []
    k = 0
    while k < len(rec.times):
        j = min(k + 2, len(rec.times))
        for h in tracker.push(rec.times[k:j], rec.values[k:j]):
            got.append(h)
            overlap = np.minimum(rec.holds[:, 1], h.end) - np.maximum(rec.holds[:, 0], h.start)
            end = rec.holds[int(np.argmax(overlap)), 1]
            after = np.flatnonzero((rec.times > end) & (np.abs(rec.values - h.angles).max(axis=1) > 1e-3))
            delay.append(rec.times[j - 1] - rec.times[after[0]])
        k = j
    got += tracker.finish()
    assert len(got) == len(batch.holds) == len(rec.holds)
    for live, ref in zip(got, batch.holds):
        assert abs(live.first - ref.first) <= 1 and abs(live.last - ref.last) <= 1
        assert np.abs(live.angles - ref.angles).max() < 2e-6
    assert max(delay) < 0.2, delay


def test_tracker_refuses_time_going_back_and_nan():
    tracker = holds.HoldTracker(2)
    tracker.push([0.0, 0.01], np.zeros((2, 2)))
    with pytest.raises(holds.DataError, match="do not increase"):
        tracker.push([0.005], np.zeros((1, 2)))
    with pytest.raises(holds.DataError, match="not finite"):
        tracker.push([0.02], np.array([[0.0, np.nan]]))


def _plan_rows(path: Path) -> list[int]:
    return [int(m.group(1)) for m in re.finditer(r"^# p\d+ planned row (\d+)", path.read_text(), re.M)]


def _held_out(robot, path: Path, truth, distance) -> float:
    from urdfcal.fit.calibration import calibrate
    from urdfcal.session.data import Distance, read_session

    ds = read_session(path, robot, distances=[Distance(*distance)])
    result = calibrate(robot, ds)
    tips = simulate.dh_tips(result.model.chain, result.model.params, result.model.tcp)
    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(7))["rms"]


def test_sim_loop_labels_every_row_and_calibrates_like_hand_written_rows(cli, panda, plan_file, tmp_path):
    """record --source sim: every planned row captured once, in order, labelled with its point; its
    last word is calibrate's on the CSV it wrote; the recording calibrates within 1.10x of the same poses written by hand
    (simulate --plan, same seed), judged against the simulated truth."""
    out = tmp_path / "recorded.csv"
    t0 = time.perf_counter()
    code, text, err = cli(["record", "panda", "--source", "sim", "--plan", plan_file, "--out", out, "--seed", "4"])
    elapsed = time.perf_counter() - t0
    assert code == 0, err
    assert err == ""
    plan = read_csv(plan_file, panda.joint_names)
    got = read_csv(out, panda.joint_names)
    assert [got.labels[g] for g in got.group] == [plan.labels[g] for g in plan.group]
    assert _plan_rows(out) == list(range(1, 25))
    assert "plan complete: 24 of 24" in text
    last = [line for line in text.splitlines() if line.startswith("verdict: ")]
    assert len(last) == 1 and last[0] == "verdict: " + urdfcal.judge_session(panda, read_csv(out, panda.joint_names)).line()
    assert "captured p0 orientation 1/8" in text
    distance = re.search(r"--distance (p0) (p1) (\S+)", text).groups()
    assert (tmp_path / "recorded.truth.json").is_file() and (tmp_path / "recorded.true.urdf").is_file()
    code, _, err = cli(["simulate", "panda", "--plan", plan_file, "--out", tmp_path / "hand", "--seed", "4"])
    assert code == 0, err
    rehearsal = rehearse(panda, plan, np.random.default_rng(4))
    truth = rehearsal.session.truth
    d = (distance[0], distance[1], float(distance[2]))
    recorded = _held_out(panda, out, truth, d)
    by_hand = _held_out(panda, tmp_path / "hand" / "data.csv", truth, d)
    print(f"sim loop {elapsed:.1f} s; held-out RMS recorded {recorded * 1e3:.3f} mm, by hand {by_hand * 1e3:.3f} mm")
    assert recorded <= 1.10 * by_hand, (recorded, by_hand)


def _stream_csv(robot, rng) -> tuple[str, np.ndarray]:
    """A joint-stream CSV (time,<joints>, 100 Hz) visiting 3 points x 5 orientations in order."""
    s = simulate.simulate_session(robot, rng, points=3, orientations=5)
    rec = simulate_recording(s.dataset.angles, rng, hold_s=(0.8, 1.2), move_speed=1.0, min_move_s=0.5)
    lines = ["time," + ",".join(robot.joint_names)]
    lines += [f"{float(t)!r}," + ",".join(repr(float(v)) for v in q) for t, q in zip(100.0 + rec.times, rec.values)]
    return "\n".join(lines) + "\n", rec.times


def test_stdin_at_10x_real_time_gives_import_streams_rows(panda, tmp_path):
    """A stream piped in at 10x real time (a subprocess, as `... | urdfcal record`) gives the rows and
    labels import-stream finds in the same data."""
    text, times = _stream_csv(panda, np.random.default_rng(5))
    stream = tmp_path / "stream.csv"
    stream.write_text(text)
    batch = tmp_path / "batch.csv"
    subprocess.run([sys.executable, "-m", "urdfcal", "import-stream", "panda", str(stream), "--out", str(batch)],
                   check=True, capture_output=True)
    live = tmp_path / "live.csv"
    p = subprocess.Popen([sys.executable, "-m", "urdfcal", "record", "panda", "--source", "stdin", "--out", str(live)],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = text.splitlines(keepends=True)
    start = time.perf_counter()
    p.stdin.write(lines[0])
    for t, line in zip(times, lines[1:]):
        delay = start + t / 10.0 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        p.stdin.write(line)
        p.stdin.flush()
    p.stdin.close()
    _, err = p.stdout.read(), p.stderr.read()  # (a few kB: the pipes never filled)
    p.wait(60)
    assert p.returncode == 0, err
    a, b = read_csv(batch, panda.joint_names), read_csv(live, panda.joint_names)
    assert [a.labels[g] for g in a.group] == [b.labels[g] for g in b.group]
    assert len(a.angles) == 15
    assert np.abs(a.angles - b.angles).max() < 1e-5


def test_json_lines_with_extra_joints_and_reordered_names(cli, panda, tmp_path):
    text, _ = _stream_csv(panda, np.random.default_rng(6))
    rows = [line.split(",") for line in text.splitlines()[1:]]
    names = list(panda.joint_names)
    msgs = []
    for k, row in enumerate(rows):
        order = np.random.default_rng(k).permutation(len(names))
        msgs.append('{"name": [%s, "gripper"], "position": [%s, 0.01], "stamp": {"sec": %d, "nanosec": %d}}' % (
            ", ".join(f'"{names[i]}"' for i in order), ", ".join(row[1 + i] for i in order),
            int(float(row[0])), int(round((float(row[0]) % 1) * 1e9))))
        if k % 50 == 0:
            msgs.append('{"name": ["other_arm_joint"], "position": [0.3], "stamp": 1.0}')  # another publisher
    out = tmp_path / "json.csv"
    code, stdout, err = cli(["record", "panda", "--source", "stdin", "--out", out], stdin="\n".join(msgs) + "\n")
    assert code == 0, err
    ds = read_csv(out, panda.joint_names)
    assert ds.n_samples == 15 and ds.n_points == 3


def _one_line_error(code, err, pattern):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert re.search(pattern, lines[0]), lines[0]


def test_bad_streams_give_one_line_and_keep_what_was_captured(cli, panda, tmp_path):
    text, _ = _stream_csv(panda, np.random.default_rng(8))
    lines = text.splitlines()
    half = len(lines) // 2  # several holds have been captured by then
    cases = {
        "backwards": (lines[:half] + [lines[half - 5]] + lines[half:], r"stdin line \d+: time .* does not increase"),
        "nan": (lines[:half] + [lines[half].split(",")[0] + ",nan" + "," .join([""] + lines[half].split(",")[2:])],
                r"stdin line \d+: joint \S+ is not finite"),
        "drop": (lines[:half] + [lines[half][:25]], r"stdin line \d+: the stream ended in the middle of a line"),
    }
    for name, (body, pattern) in cases.items():
        out = tmp_path / f"{name}.csv"
        stdin = "\n".join(body) + ("" if name == "drop" else "\n")
        code, stdout, err = cli(["record", "panda", "--source", "stdin", "--out", out], stdin=stdin)
        _one_line_error(code, err, pattern)
        captured = stdout.count("\ncaptured ")
        assert captured >= 4, (name, stdout)
        kept = [line for line in out.read_text().splitlines()[2:] if not line.startswith("#")]
        assert len(kept) == captured, name
        assert out.read_text().endswith("\n")
    code, _, err = cli(["record", "panda", "--source", "stdin", "--out", tmp_path / "none.csv"],
                       stdin="time,a,b\n0.0,1,2\n0.01,1,2\n")
    _one_line_error(code, err, r"stdin line 1: chain joint\(s\) panda_joint1.* not in the joint states")
    assert not (tmp_path / "none.csv").exists()
    code, _, err = cli(["record", "panda", "--source", "stdin", "--out", tmp_path / "none.csv"],
                       stdin='{"name": ["x"], "position": [1.0], "stamp": 0.0}\n')
    _one_line_error(code, err, r"stdin: 1 message\(s\) and none names the chain: chain joint\(s\) panda_joint1")


def test_bad_arguments_give_one_line(cli, panda, plan_file, tmp_path):
    ur5 = load_robot("ur5")
    other = tmp_path / "ur5_plan.csv"
    write_csv(other, nominal_plan(ur5, 1, orientations=4), ur5.joint_names)
    code, _, err = cli(["record", "panda", "--source", "sim", "--plan", other, "--out", tmp_path / "x.csv"])
    _one_line_error(code, err, r"ur5_plan.csv.*panda_joint1")
    existing = tmp_path / "existing.csv"
    existing.write_text("keep me\n")
    code, _, err = cli(["record", "panda", "--source", "sim", "--plan", plan_file, "--out", existing])
    _one_line_error(code, err, r"--out .*existing.csv exists: --resume to continue it, --force to replace it")
    assert existing.read_text() == "keep me\n"
    code, _, err = cli(["record", "panda", "--source", "stdin", "--out", existing, "--force"], stdin="time,a\n0,1\n")
    _one_line_error(code, err, r"stdin line 1: chain joint")
    assert existing.read_text() == "keep me\n"  # --force replaces it with the first captured row, not before
    code, _, err = cli(["record", "panda", "--source", "sim", "--out", tmp_path / "y.csv"])
    _one_line_error(code, err, r"--source sim needs --plan")
    code, _, err = cli(["record", "panda", "--source", "serial:/dev/x", "--out", tmp_path / "y.csv"])
    _one_line_error(code, err, r"--source serial:/dev/x: give stdin, sim or franka:HOST")
    code, _, err = cli(["record", "panda", "--source", "stdin", "--plan", plan_file, "--out", plan_file, "--force"])
    _one_line_error(code, err, r"--out")
    assert read_csv(plan_file, panda.joint_names).n_samples == 24


def test_kill_loses_nothing_and_resume_completes_the_plan(cli, panda, plan_file, tmp_path):
    """SIGKILL mid-session: every line in the file is whole and every row printed as captured is
    there; --resume continues where it stopped and ends with each planned row once, labelled right."""
    out = tmp_path / "rec.csv"
    p = subprocess.Popen([sys.executable, "-m", "urdfcal", "record", "panda", "--source", "sim", "--plan", str(plan_file),
                          "--out", str(out), "--speed", "40", "--seed", "2"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    captured = 0
    deadline = time.time() + 60
    while captured < 7 and time.time() < deadline:
        line = p.stdout.readline()
        if not line:
            break
        captured += line.startswith("captured ")
    p.kill()
    p.wait()
    data = out.read_bytes()
    assert data.endswith(b"\n")
    rows = [line for line in data.decode().splitlines()[2:] if not line.startswith("#")]
    assert len(rows) >= captured >= 7
    code, text, err = cli(["record", "panda", "--source", "sim", "--plan", plan_file, "--out", out, "--resume",
                           "--seed", "2"])
    assert code == 0, err
    assert f"resumed with {len(rows)} rows" in text
    plan = read_csv(plan_file, panda.joint_names)
    got = read_csv(out, panda.joint_names)
    assert sorted(_plan_rows(out)) == list(range(1, 25))
    assert [got.labels[g] for g in got.group] == [plan.labels[g] for g in plan.group]
    complete = out.read_bytes()  # resumed once more: nothing left, said so, exit 0, the file as it was
    code, text, err = cli(["record", "panda", "--source", "sim", "--plan", plan_file, "--out", out, "--resume",
                           "--seed", "2"])
    assert code == 0 and "the plan is complete (24 of 24 planned rows captured)" in text, (text, err)
    assert "next: urdfcal calibrate panda --data" in text and "verdict: " in text
    assert out.read_bytes() == complete


def test_plan_targets_describe_rows(panda, plan_file):
    t = PlanTargets.of(panda, read_csv(plan_file, panda.joint_names))
    np.testing.assert_allclose(t.tcp, [0.0, 0.0, 0.1], atol=1e-9)  # the plan's own pivot fit
    text = t.describe(9)
    assert text.startswith("p1 orientation 2/8: tilt ") and "spin" in text


def test_operator_stream_holds_the_seated_angles():
    rng = np.random.default_rng(0)
    held = rng.uniform(-1, 1, (4, 6))
    times, values, spans = operator_stream(held, rng, encoder_sigma=0.0)
    for q, (a, b) in zip(held, spans):
        inside = (times >= a) & (times <= b)
        assert inside.sum() >= 90
        np.testing.assert_allclose(values[inside], np.tile(q, (inside.sum(), 1)), atol=1e-12)


# --- the live page ------------------------------------------------------------------------------

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]


def test_live_page_in_headless_chromium(panda, plan_file, tmp_path):
    """record --serve, fed the simulated operator's stream hold by hold (stdin, as a pipe from a
    robot would): after each row the page shows the progress counted up, the ghost shows the next
    planned pose while rows are missing and goes when the plan is complete, tips appear per point,
    the plot gains a dot per judged row (from the row that gives a second point its third
    orientation), and calibrate's word on the rows appears once the plan is complete; the status is
    refused under a foreign Host. Each step waits on the page (generous deadlines), never on the
    clock: a loaded machine makes it slower, not wrong."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip("no Chromium on this machine")
    import urllib.error
    import urllib.request

    plan = read_csv(plan_file, panda.joint_names)
    rehearsal = rehearse(panda, plan, np.random.default_rng(0))
    stream = [f"{float(t)!r}," + ",".join(repr(float(v)) for v in q) + "\n"
              for t, q in zip(rehearsal.times, rehearsal.values)]
    # the stream in six pieces, each up to the start of the hold after its last row (a row is
    # captured once the arm has left it): after piece j, 4 (j + 1) rows are in
    ends = [int(np.searchsorted(rehearsal.times, rehearsal.holds[r, 0])) for r in range(4, 24, 4)] + [len(stream)]
    snapshot = """() => ({
        progress: document.getElementById('urdfcal-progress').textContent,
        verdict: document.getElementById('urdfcal-verdict').textContent,
        next: document.getElementById('urdfcal-next').textContent,
        ghost: viewer.scene_tree.find(['meshcat', 'ghost']).object.visible,
        tips: Object.keys(viewer.scene_tree.find(['meshcat', 'tips']).children).length,
        dots: document.querySelectorAll('#urdfcal-plot .urdfcal-dot').length})"""
    seen = []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1000, "height": 800})
        p = subprocess.Popen([sys.executable, "-m", "urdfcal", "record", "panda", "--source", "stdin", "--plan",
                              str(plan_file), "--out", str(tmp_path / "rec.csv"), "--serve"],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines = _lines_of(p)
        try:
            assert _wait_for(lines, "live page: ", 120), lines
            url = next(re.search(r"live page: (\S+)", line).group(1) for line in lines if line.startswith("live page: "))
            page.goto(url, timeout=120_000)
            page.wait_for_function("() => window.urdfcal !== undefined", timeout=120_000)
            status = url.replace("/view", "/status")
            port = url.rsplit(":", 1)[1].split("/")[0]
            request = urllib.request.Request(status, headers={"Host": f"evil.example:{port}"})
            with pytest.raises(urllib.error.HTTPError, match="403"):
                urllib.request.urlopen(request, timeout=30)
            p.stdin.write("time," + ",".join(panda.joint_names) + "\n")
            begin = 0
            for j, end in enumerate(ends):
                p.stdin.write("".join(stream[begin:end]))
                p.stdin.flush()
                begin = end
                if j == len(ends) - 1:
                    p.stdin.close()  # the stream ends: the last hold is in, the page stays served
                rows = 4 * (j + 1)
                page.wait_for_function(f"() => parseInt(document.getElementById('urdfcal-progress').textContent) >= {rows}",
                                       timeout=120_000)
                seen.append(page.evaluate(snapshot))
            page.wait_for_function("() => /^(GOOD|WEAK|NOT-BETTER|REFUSED):/.test("
                                   "document.getElementById('urdfcal-verdict').textContent)"
                                   " && parseInt(document.getElementById('urdfcal-progress').textContent) >= 24"
                                   " && !viewer.scene_tree.find(['meshcat', 'ghost']).object.visible", timeout=120_000)
            seen.append(page.evaluate(snapshot))
        finally:
            browser.close()
            p.send_signal(signal.SIGINT)
            p.wait(60)
    assert p.returncode == 0, p.stderr.read()
    done = [int(s["progress"].split()[0]) for s in seen[:-1]]
    assert done == [4, 8, 12, 16, 20, 24], done  # counted up while the page watched
    partial = seen[:5]
    assert all(s["ghost"] and s["next"].startswith("next: p") for s in partial), partial
    assert [s["tips"] for s in partial] == [1, 1, 2, 2, 3], partial  # the plan's rows: p0 x 8, p1 x 8, p2 x 8
    last = seen[-1]
    assert last["progress"].startswith("24 of 24"), last
    # the page's last word is the judge's on the rows (calibrate's on the CSV it wrote; no distance given)
    recorded = read_csv(tmp_path / "rec.csv", panda.joint_names)
    assert last["verdict"] == urdfcal.judge_session(panda, recorded).line(), last
    assert not last["ghost"] and last["tips"] == 3 and last["dots"] == 24 - 10, last  # judged from row 11 (p1's 3rd)


# --- the Franka adapter against franky-sim ----------------------------------------------------------

def _free(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


@pytest.fixture
def franky_sim(tmp_path):
    """franky-sim (MuJoCo, headless) on 127.0.0.1: its process, or a skip naming why it cannot run here."""
    pytest.importorskip("franky", reason="franky-control not installed (pip install 'urdfcal[franka-sim]')")
    exe = shutil.which("franky-sim") or str(Path(sys.executable).with_name("franky-sim"))
    if not Path(exe).exists():
        pytest.skip("franky-sim not installed (pip install 'urdfcal[franka-sim]')")
    if not _free(1337):
        pytest.skip("port 1337 (libfranka's) is taken on 127.0.0.1")
    log_path = tmp_path / "franky-sim.log"
    with open(log_path, "w") as log:
        p = subprocess.Popen([exe, "-s", "mujoco", "--hostname", "127.0.0.1"], stdout=log, stderr=subprocess.STDOUT)
    deadline = time.time() + 30
    while _free(1337) and time.time() < deadline and p.poll() is None:  # (a probe connection would hold the arm)
        time.sleep(0.2)
    if _free(1337):
        p.kill()
        p.wait()
        pytest.skip(f"franky-sim did not start: {log_path.read_text()[-300:]}")
    deadline = time.time() + 30
    while "Press Ctrl+C" not in log_path.read_text() and time.time() < deadline:  # the port opens before it serves
        time.sleep(0.2)
    time.sleep(1.0)
    yield p
    p.terminate()
    try:
        p.wait(10)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()


def _lines_of(proc) -> list[str]:
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True).start()
    return lines


def _wait_for(lines, prefix: str, timeout: float) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if any(line.startswith(prefix) for line in lines):
            return True
        time.sleep(0.1)
    return False


def test_franka_adapter_against_franky_sim(franky_sim, panda, tmp_path):
    """The CLI connects to the simulated FR3 (read-only) and Ctrl-C ends it with a summary. Then a
    thread moves the arm through a plan's rows with franky's JointMotion, holding each, while the
    record loop reads the same connection (the arm serves one client): every row is captured,
    labelled right, and the recording calibrates. Killing the simulator is one line, exit 2."""
    import argparse

    import franky

    from urdfcal.cli import record_commands
    from urdfcal.fit.calibration import calibrate
    from urdfcal.session.live import FrankaSource

    cli_out = tmp_path / "cli.csv"
    proc = subprocess.Popen([sys.executable, "-m", "urdfcal", "record", "panda", "--source", "franka:127.0.0.1",
                             "--out", str(cli_out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = _lines_of(proc)
    try:
        assert _wait_for(lines, "recording panda", 120), lines
        assert _wait_for(lines, "  hold still", 120), lines  # the record loop reads the arm's states
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(20)
    time.sleep(0.5)
    assert proc.returncode == 0, proc.stderr.read()
    assert any(line.startswith("stopped (Ctrl-C): 0 rows") for line in lines), lines
    assert not cli_out.exists()

    lo, hi = panda.joint_limits()
    plan = nominal_plan(panda, 11, points=3, orientations=5)
    plan_path = tmp_path / "plan.csv"
    write_csv(plan_path, plan, panda.joint_names)
    def shared_session():  # returns with the connection closed (the CLI below needs it)
        robot = franky.Robot("127.0.0.1", realtime_config=franky.RealtimeConfig.Ignore)
        robot.relative_dynamics_factor = 1.0
        robot.move(franky.JointMotion(plan.angles[0].tolist()))
        out = tmp_path / "franka.csv"
        args = argparse.Namespace(robot="panda", base_frame=None, tool_frame=None, package_dir=[], xacro_arg=[],
                                  allow_mesh_dir=[], source="franka:127.0.0.1", plan=plan_path, out=out, distance=[],
                                  serve=None, resume=False, force=False, tol_mm=40.0, min_hold_s=0.5, max_speed=None,
                                  trim_s=0.1, min_poses=4, speed=None, seed=0, touch_mm=0.1, encoder_urad=20.0, errors=1.0)
        # (--tol-mm 40: franky-sim's impedance controller holds some poses ~25 mm off the commanded one
        # under gravity; the points lie >= 150 mm apart, so 40 mm still names the point unambiguously)
        failures = []

        def move(q):
            robot.move(franky.JointMotion(np.asarray(q).tolist()))

        def said(text: str) -> int:
            return sum(line.startswith(text) for line in printed.getvalue().splitlines())

        def still_after_capture(r: int) -> bool:
            """Whether the loop said "hold still" after its r-th capture (the arm settled on row r + 1)."""
            lines = printed.getvalue().splitlines()
            captured = [i for i, line in enumerate(lines) if line.startswith("captured ")]
            if len(captured) < r:  # row r not captured yet (a loaded machine): not yet
                return False
            after = captured[r - 1] + 1 if r else 0
            return any(line.startswith("  hold still") for line in lines[after:])

        def wait_until(condition, what: str) -> None:
            deadline = time.time() + 120  # generous: a loaded machine is slower, not wrong
            while not condition():
                if time.time() > deadline:
                    raise RuntimeError(f"no {what} within 120 s")
                time.sleep(0.05)

        def operator():
            # each step waits on what the record loop says: it saw the arm still (the simulated arm
            # settles under impedance control, at the pace the simulator gets), then two seconds more
            # of holding (the states' time stamps are the host's clock), then on to the next row;
            # the row just left is captured before the arm settles on the next one
            try:
                for r, q in enumerate(plan.angles):
                    move(q)
                    wait_until(lambda: still_after_capture(r), f"hold at planned row {r + 1}")
                    time.sleep(2.0)
                move(plan.angles[-1] + 0.1)  # and away: the last hold ends
                wait_until(lambda: said("plan complete") >= 1, "complete plan")
            except (franky.Exception, RuntimeError) as exc:
                failures.append(exc)

        source = FrankaSource("127.0.0.1", panda.joint_names, robot=robot)

        def operator_then_stop():
            try:
                operator()
            except BaseException as exc:  # whatever ends this thread fails the test, never hangs it
                failures.append(exc)
            finally:
                source.close()  # the record loop ends by itself once every row is in; this only bounds it

        mover = threading.Thread(target=operator_then_stop, daemon=True)
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            mover.start()
            code = record_commands.record(args, source=source)
        mover.join(30)
        assert not failures and code == 0, (failures, printed.getvalue()[-2000:])
        got = read_csv(out, panda.joint_names)
        assert [got.labels[g] for g in got.group] == [plan.labels[g] for g in plan.group], printed.getvalue()[-3000:]
        assert _plan_rows(out) == list(range(1, len(plan.angles) + 1))
        off = np.abs(got.angles - plan.angles).max(axis=1)  # the commanded rows, up to the controller's error:
        assert np.median(off) < 5e-3 and off.max() < 0.2, off  # most within a few mrad, one sagging pose 0.1 rad
        result = calibrate(panda, got)
        assert np.isfinite(result.uncertainty.sigma)
        return got

    shared_session()
    gc.collect()

    proc = subprocess.Popen([sys.executable, "-m", "urdfcal", "record", "panda", "--source", "franka:127.0.0.1",
                             "--out", str(tmp_path / "drop.csv")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    lines = _lines_of(proc)
    assert _wait_for(lines, "recording panda", 30), lines
    franky_sim.kill()
    franky_sim.wait()
    try:
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    _one_line_error(proc.returncode, proc.stderr.read(), r"franka:127.0.0.1: the connection dropped")


def test_missing_franky_names_the_extra(cli, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "franky", None)  # import franky -> ImportError
    code, _, err = cli(["record", "panda", "--source", "franka:127.0.0.1", "--out", tmp_path / "f.csv"])
    _one_line_error(code, err, r"--source franka:127.0.0.1 needs franky-control: pip install 'urdfcal\[franka\]'")



def test_serve_port_is_used_and_a_taken_port_is_one_line(cli, tmp_path):
    """--serve PORT serves on that port of 127.0.0.1; a port another process holds is refused in
    one line (exit 2) with nothing written; a port outside 1024-65535 is a usage error."""
    from urdfcal.outputs import viz

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        free = s.getsockname()[1]
    server = viz.LocalServer("<p>x</p>", port=free)
    try:
        assert server.page_url.startswith(f"http://127.0.0.1:{free}/")
        panda = load_robot("panda")
        plan = tmp_path / "plan.csv"
        s = simulate.simulate_session(panda, np.random.default_rng(0), points=3, orientations=8)
        write_csv(plan, s.dataset, panda.joint_names)
        out = tmp_path / "rec.csv"
        code, _, err = cli(["record", "panda", "--source", "sim", "--plan", plan, "--out", out, "--serve", str(free)])
        assert code == 2 and not out.exists(), err
        line = err.strip().splitlines()[-1]
        assert line.startswith("urdfcal: error: cannot serve on 127.0.0.1:") and str(free) in line, err
    finally:
        server.stop()
    code, _, err = cli(["record", "panda", "--source", "sim", "--plan", tmp_path / "p.csv", "--out", tmp_path / "r.csv",
                        "--serve", "80"])
    assert code == 2 and "outside 1024-65535" in err


def test_demo_record_calibrates_its_recording_well_below_nominal(cli, tmp_path):
    """demo --record: plan, record from the sim source, calibrate with the two true distances; the
    recording's word equals calibrate's, and the held-out error against the simulated truth is
    below half the nominal's (what GOOD claims)."""
    code, text, err = cli(["demo", "--record", "--out", tmp_path / "demo"])
    assert code == 0, err
    words = re.findall(r"^verdict: ([A-Z-]+)", text, re.M) + re.findall(r"known distance\(s\) p0-p1, p1-p2\): ([A-Z-]+)", text)
    assert len(words) == 2 and words[0] == words[1] == "GOOD", text[-1500:]
    nominal = float(re.search(r"nominal\s+RMS\s+([0-9.]+) mm", text).group(1))
    calibrated = float(re.search(r"calibrated RMS\s+([0-9.]+) mm", text).group(1))
    assert calibrated < 0.5 * nominal
