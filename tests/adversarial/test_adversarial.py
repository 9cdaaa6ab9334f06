"""Issue 34's adversarial battery: every input a command reads and every file it writes, attacked
as a user or an attacker would (see ``adversarial_cases.py``). Each case runs one real
``urdfcal`` process and asserts the one-line message, the exit status (2, or the documented
success), the deadline, and that nothing was created or changed. Two races are tested here
directly: two recorders on one ``--out``, and a symbolic link planted after ``record`` started.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from adversarial_cases import CASE_NAMES, ROOT, build_cases, judge, order, prepare, stream_csv  # noqa: E402

CODE = ROOT  # this checkout


@pytest.fixture(scope="module")
def battery(tmp_path_factory):
    d = tmp_path_factory.mktemp("adversarial")
    return d, {c.name: c for c in order(build_cases(d))}


def test_every_case_is_collected(battery):
    assert list(battery[1]) == list(CASE_NAMES)


@pytest.mark.parametrize("name", CASE_NAMES)
def test_case(battery, name):
    d, cases = battery
    case = cases[name]
    prepare(case, CODE, d)
    ok, outcome, run = judge(case, CODE, d)
    assert ok, f"{name}: {outcome}\n{run.err[-2000:]}"


def _recorder(out: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(CODE), OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "urdfcal", "record", "ur5", "--tool-frame", "tool0", "--source",
                             "stdin", "--out", str(out), *extra], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, text=True)


def _wait_line(proc: subprocess.Popen, text: str, deadline: float = 60.0) -> str:
    end = time.monotonic() + deadline
    assert proc.stdout is not None
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if text in line:
            return line
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f"no line with {text!r}: {proc.stderr.read() if proc.stderr else ''}")


@pytest.mark.parametrize("mode", [[], ["--resume"], ["--force"]])
def test_two_recorders_on_one_out(tmp_path, mode):
    """While one recorder holds --out, a second one (plain, --resume or --force) is refused in one
    line and changes nothing; the first then records every row of its stream."""
    from urdfcal.model.robot import load_robot

    out = tmp_path / "rec.csv"
    stream = stream_csv(load_robot("ur5"))
    first = _recorder(out)
    _wait_line(first, "recording ur5")
    assert out.exists()  # taken (created exclusively and locked) at the start
    second = _recorder(out, *mode)
    _, err = second.communicate(stream, timeout=60)
    assert second.returncode == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "another process (a second urdfcal record?) is writing it" in lines[0], err
    first_out, _ = first.communicate(stream, timeout=60)
    assert first.returncode == 0
    rows = [line for line in out.read_text().splitlines() if line and not line.startswith(("#", "point"))]
    assert len(rows) == 6 and "stream ended: 6 rows" in first_out


def test_symlink_planted_after_start_is_not_written_through(tmp_path):
    """Swapping --out for a symbolic link to another file after record started: the other file is
    not written (the recorder writes the file it created, by its descriptor)."""
    from urdfcal.model.robot import load_robot

    out, victim = tmp_path / "rec.csv", tmp_path / "victim.txt"
    victim.write_text("precious\n")
    first = _recorder(out)
    _wait_line(first, "recording ur5")
    out.unlink()
    os.symlink(victim, out)
    first.communicate(stream_csv(load_robot("ur5")), timeout=60)
    assert victim.read_text() == "precious\n"
    assert out.is_symlink()


def test_export_origins_copy_the_calibrated_text(tmp_path):
    """``export --format origins`` gives each joint's xyz / rpy exactly as the calibrated URDF
    writes them (``-0.0`` included), read back from the URDF with ElementTree."""
    import xml.etree.ElementTree as ET

    import numpy as np
    import yaml

    from urdfcal.cli.main import main
    from urdfcal.design import simulate
    from urdfcal.fit.calibration import calibrate
    from urdfcal.model.robot import load_robot

    ur5 = load_robot("ur5")
    s = simulate.simulate_session(ur5, np.random.default_rng(0), points=4, orientations=12)
    cal = tmp_path / "cal.urdf"
    calibrate(ur5, s.dataset).write_urdf(cal, write_not_better=True)
    cal.write_text(cal.read_text().replace('rpy="0.0 0.0 0.0"', 'rpy="0.0 -0.0 0.0"'))  # as a fit can write it
    out = tmp_path / "o.yaml"
    assert main(["export", "ur5", "--calibrated", str(cal), "--format", "origins", "--out", str(out)]) == 0
    doc = yaml.safe_load(out.read_text())
    written = {j.get("name"): j.find("origin") for j in ET.parse(cal).getroot().findall("joint")}
    assert set(ur5.joint_names) <= set(doc)
    for name, entry in doc.items():
        assert entry["xyz"] == written[name].get("xyz") and entry["rpy"] == written[name].get("rpy"), name


def test_a_new_stream_layout_is_one_function():
    """A layout added beside json_lines/time_csv (here: ``stamp;name=value;...``) is read by the
    same parser, with its rules (byte-order mark, comments, a cut last line) unchanged."""
    import numpy as np

    from urdfcal.errors import DataError
    from urdfcal.session.live import LAYOUTS, JointMessage, LineParser, stream_messages

    def pairs(first, where, wanted):
        if ";" not in first or "=" not in first:
            return None

        def parse(line, where):
            stamp, *items = line.split(";")
            names, values = zip(*(item.split("=") for item in items))
            return JointMessage(tuple(names), np.array([float(v) for v in values]), float(stamp), where)

        return LineParser(False, parse)

    lines = ["\ufeff# a comment\n", "0.0;a=1;b=2\n", "0.01;b=4;a=3\n"]
    got = list(stream_messages(lines, "s", layouts=(pairs, *LAYOUTS)))
    assert [m.names for m in got] == [("a", "b"), ("b", "a")] and got[1].positions.tolist() == [4.0, 3.0]
    with pytest.raises(DataError, match="s line 2: the stream ended in the middle of a line"):
        list(stream_messages(["0.0;a=1\n", "0.01;a=1"], "s", layouts=(pairs, *LAYOUTS)))
