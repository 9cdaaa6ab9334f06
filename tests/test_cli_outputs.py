"""Commands end to end: inputs never touched, failures after the fit leave nothing, one line
and exit status 2 for every bad argument, quiet on a closed pipe, C locale, DTDs in any encoding."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import stat
import subprocess
import sys

import numpy as np
import pytest

from urdfcal.cli.main import main
from urdfcal.model.robot import load_robot

JOINTS = "shoulder_pan_joint,shoulder_lift_joint,elbow_joint,wrist_1_joint,wrist_2_joint,wrist_3_joint"


def _tree(folder):
    """Every path under ``folder`` with its bytes (or kind): a snapshot to compare."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = os.lstat(p)
        out[str(p.relative_to(folder))] = p.read_bytes() if stat.S_ISREG(st.st_mode) else stat.S_IFMT(st.st_mode)
    return out


def _run(capsys, argv):
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        rc = exc.code
    captured = capsys.readouterr()
    return rc, captured.err


def _one_error(err):
    errors = [line for line in err.splitlines() if "error" in line.lower()]
    assert "Traceback" not in err and len(errors) == 1 and errors[0].startswith("urdfcal: error: "), err
    return errors[0]


@pytest.fixture
def work(tmp_path, sim_csv):
    """A folder with the inputs a user has: data, distances, a profile, socket recordings."""
    shutil.copy(sim_csv, tmp_path / "data.csv")
    (tmp_path / "d.csv").write_text("a,b,metres\np0,p1,0.1\n")
    (tmp_path / "prof.toml").write_text('urdf = "ur5"\nbase_frame = "base_link"\ntool_frame = "tool0"\n')
    plate = tmp_path / "plate"
    plate.mkdir()
    rows = np.loadtxt(sim_csv, delimiter=",", skiprows=1, usecols=range(1, 7))
    for k in range(2):
        np.savetxt(plate / f"hole_{k}.csv", rows[10 * k : 10 * k + 10], delimiter=",")
    (plate / "photos").mkdir()  # an unrelated folder beside the recordings is fine
    (tmp_path / "plate2" / "hole_0.csv").mkdir(parents=True)
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "adir").mkdir()
    (tmp_path / "plain.txt").write_text("not a folder")
    (tmp_path / "data_link.csv").symlink_to(tmp_path / "data.csv")
    return tmp_path


def _cal(work, *extra):
    return ["calibrate", work / "prof.toml", "--data", work / "data.csv", *extra]


def _battery(w):
    """(argv, message) per case: every sub-command with bad arguments."""
    cal = lambda *extra: _cal(w, "--out", w / "o.urdf", *extra)  # noqa: E731
    view = ["view", w / "prof.toml", "--data", w / "data.csv", "--calibrated", w / "nope.urdf"]
    sim = ["simulate", "ur5", "--out"]
    imp = ["import-sockets", w / "plate", "--joints", JOINTS, "--out"]
    ev = ["evaluate", w / "prof.toml", "--data", w / "data.csv", "--calibrated"]
    return {
        "dh missing urdf": (["dh", w / "missing.urdf", "--tool-frame", "x"], "no such URDF file"),
        "dh unknown robot": (["dh", "ur55"], "is neither a URDF file"),
        "dh unknown tool frame": (["dh", w / "prof.toml", "--tool-frame", "nowhere"], "unknown frame 'nowhere'"),
        "dh urdf is a folder": (["dh", w / "adir", "--tool-frame", "x"], "adir"),
        "calibrate prior nan": (cal("--tolerance-xyz-mm", "nan"), "--tolerance-xyz-mm nan: a tolerance must be a positive"),
        "calibrate prior negative": (cal("--tolerance-rpy-deg", "-1"), "--tolerance-rpy-deg -1: a tolerance must be"),
        "calibrate prior inf": (cal("--tolerance-offset-deg", "inf"), "a tolerance must be a positive finite number"),
        "calibrate retired prior flag": (cal("--prior-length-mm", "1"), "use --tolerance-xyz-mm"),
        "calibrate sample negative": (cal("--html", w / "v.html", "--sample", "-5"), "'-5' is not an integer >= 0"),
        "calibrate sample too large": (cal("--html", w / "v.html", "--sample", "999"), "--sample 999: the data has 30 samples"),
        "calibrate empty tcp name": (cal("--tcp-name", ""), "non-empty name"),
        "calibrate tcp name taken": (cal("--tcp-name", "tool0"), "'tool0' is already a link or joint"),
        "calibrate out is a folder": (_cal(w, "--out", w / "adir", "--force"), "is a folder; only a regular file"),
        "calibrate out is a FIFO": (_cal(w, "--out", w / "fifo", "--force"), "is a FIFO"),
        "calibrate out folder missing": (_cal(w, "--out", w / "no" / "o.urdf"), "does not exist"),
        "calibrate out exists": (_cal(w, "--out", w / "plain.txt"), "exists (use --force"),
        "calibrate report = distances": (cal("--distances", w / "d.csv", "--report", w / "d.csv", "--force"), "input file"),
        "calibrate report = profile": (cal("--report", w / "prof.toml", "--force"), "input file"),
        "calibrate out = data via symlink": (_cal(w, "--out", w / "data_link.csv", "--force"), "symbolic link"),
        "calibrate out = data via ..": (_cal(w, "--out", w / "adir" / ".." / "data.csv", "--force"), "input file"),
        "calibrate out = report": (cal("--report", w / "o.urdf"), "the same file as --out"),
        "calibrate html is a folder": (cal("--html", w / "adir", "--force"), "is a folder"),
        "calibrate plots onto a file": (cal("--plots", w / "plain.txt"), "plain.txt is not a folder"),
        "calibrate missing data": (["calibrate", "ur5", "--data", w / "nope.csv", "--out", w / "o.urdf"], "no such data file"),
"calibrate data is a FIFO": (["calibrate", "ur5", "--data", w / "fifo", "--out", w / "o.urdf"], "fifo: is a FIFO"),
        "calibrate distances is a folder": (cal("--distances", w / "adir"), "adir: is a folder"),
        "calibrate missing distances": (cal("--distances", w / "nope.csv"), "nope.csv"),
        "calibrate bad distance": (cal("--distance", "p0", "p1", "x"), "'x' is not a number"),
        "calibrate no --out": (_cal(w), "--out"),
        "view neither html nor serve": (view, "give --html FILE, --serve, or both"),
        "view missing calibrated": (view + ["--html", w / "v.html"], "nope.urdf: no such URDF file"),
        "view html is a folder": (view + ["--html", w / "adir", "--force"], "is a folder"),
        "view html = data": (view + ["--html", w / "data.csv", "--force"], "input file"),
        "view sample negative": (view + ["--html", w / "v.html", "--sample", "-1"], "is not an integer >= 0"),
        "simulate out is a file": (sim + [w / "plain.txt"], "is not a folder"),
        "simulate out has files": (sim + [w], "exists (use --force"),
        "simulate points zero": (sim + [w / "new", "--points", "0"], "is not a positive integer"),
        "simulate noise nan": (sim + [w / "new", "--touch-mm", "nan"], "is not a finite number >= 0"),
        "simulate negative seed": (sim + [w / "new", "--seed", "-3"], "is not an integer >= 0"),
        "simulate tilt zero": (sim + [w / "new", "--max-tilt-deg", "0"], "is not a positive finite number"),
        "import-sockets over a recording": (imp + [w / "plate" / "hole_0.csv", "--force"], "input file"),
        "import-sockets bad recording folder": (["import-sockets", w / "plate2", "--joints", JOINTS, "--out", w / "s.csv"],
                                                "hole_0.csv: is a folder"),
        "import-sockets no joints": (["import-sockets", w / "plate", "--joints", ",", "--out", w / "s.csv"], "no joint names"),
        "import-sockets duplicate joints": (["import-sockets", w / "plate", "--joints", "a,a", "--out", w / "s.csv"], "duplicate"),
        "import-sockets missing folder": (["import-sockets", w / "nowhere", "--joints", JOINTS, "--out", w / "s.csv"], "not a folder"),
        "import-sockets same outputs": (imp + [w / "s.csv", "--distances-out", w / "s.csv"], "the same file as --out"),
        "import-sockets distance nan": (imp + [w / "s.csv", "--distance", "nan"], "not a positive finite length"),
        "evaluate missing calibrated": (ev + [w / "nope.urdf"], "no such URDF file"),
        "evaluate calibrated is a FIFO": (ev + [w / "fifo"], "fifo"),
        "demo out is a file": (["demo", "--out", w / "plain.txt"], "is not a folder"),
        "demo out has files": (["demo", "--out", w, "--points", "3"], "exists (use --force"),
        "demo unknown robot": (["demo", "--robot", "ur55"], "is neither a URDF file"),
        "demo orientations zero": (["demo", "--orientations", "0"], "is not a positive integer"),
        "unknown sub-command": (["calibrat"], "invalid choice"),
    }


def test_battery_of_bad_arguments(work, capsys):
    before = _tree(work)
    cases = _battery(work)
    outcomes = {}
    for name, (argv, message) in cases.items():
        rc, err = _run(capsys, argv)
        assert err.strip(), (name, rc)
        line = _one_error(err)
        outcomes[name] = line
        assert rc == 2, (name, rc, err)
        assert message in line, (name, line)
        assert _tree(work) == before, f"{name}: files changed or appeared"
    print("\n".join(f"{k}: {v}" for k, v in outcomes.items()))


def test_refusals_come_before_the_fit(work, capsys):
    for extra in (["--tcp-name", ""], ["--plots", work / "plain.txt"], ["--html", work / "adir", "--force"],
                  ["--html", work / "v.html", "--sample", "999"]):
        rc, err = _run(capsys, _cal(work, "--out", work / "o.urdf", *extra))
        assert rc == 2 and "[fit]" not in err and "[map]" not in err, err


def test_failures_after_the_fit_leave_no_output(work, capsys, monkeypatch):
    from urdfcal.outputs import viz

    outputs = lambda: [p for p in ("o.urdf", "r.json", "v.html", "plots") if (work / p).exists()]  # noqa: E731
    before = _tree(work)

    def broken_page(*args, **kwargs):
        raise RuntimeError("mesh loader crashed\nsecond line")

    monkeypatch.setattr(viz, "static_page", broken_page)
    argv = _cal(work, "--out", work / "o.urdf", "--report", work / "r.json", "--html", work / "v.html", "--plots", work / "plots",
                "--verbose")
    rc, err = _run(capsys, argv)
    assert rc == 2 and "[fit]" in err and "--html: cannot build the page" in _one_error(err) and "mesh loader crashed" in err
    assert outputs() == [] and _tree(work) == before
    monkeypatch.undo()

    from urdfcal.outputs import plots, svg_plots

    def broken(*args, **kwargs):
        raise ValueError("the plots exploded")

    for module, name, extra in ((svg_plots, "render_svg_plots", []), (plots, "render_plots", ["--plots-format", "png"])):
        monkeypatch.setattr(module, name, broken)
        with pytest.raises(ValueError):  # an unexpected error still leaves nothing behind
            main([str(a) for a in _cal(work, "--out", work / "o.urdf", "--report", work / "r.json", "--plots", work / "plots",
                                       *extra)])
        capsys.readouterr()
        assert outputs() == [] and _tree(work) == before


@pytest.mark.parametrize("fmt,magic", [("svg", b"<svg "), ("png", b"\x89PNG")])
def test_plots_obey_the_output_rules(work, capsys, fmt, magic):
    plots = work / "plots"
    plots.mkdir()
    (plots / f"scatter.{fmt}").write_bytes(b"mine")
    (plots / f"clouds.{fmt}").symlink_to(work / "data.csv")
    data = (work / "data.csv").read_bytes()
    flags = ["--plots", plots] + (["--plots-format", fmt] if fmt != "svg" else [])
    rc, err = _run(capsys, _cal(work, "--out", work / "o.urdf", *flags))
    assert rc == 2 and f"scatter.{fmt}: exists (use --force" in _one_error(err)
    rc, err = _run(capsys, _cal(work, "--out", work / "o.urdf", *flags, "--force"))
    assert rc == 2 and f"clouds.{fmt}: is a symbolic link" in _one_error(err)
    assert (plots / f"scatter.{fmt}").read_bytes() == b"mine" and (work / "data.csv").read_bytes() == data
    assert not (work / "o.urdf").exists()
    (plots / f"clouds.{fmt}").unlink()
    rc, err = _run(capsys, _cal(work, "--out", work / "o.urdf", *flags, "--force"))
    assert rc == 0, err
    names = [f"{n}.{fmt}" for n in ("clouds", "convergence", "scatter")]
    assert all((plots / n).read_bytes().startswith(magic) for n in names)
    assert sorted(p.name for p in plots.iterdir()) == names


def test_labels_matplotlib_cannot_typeset(work, capsys):
    text = (work / "data.csv").read_text().replace("p0,", "$\\foo{$,")
    (work / "data.csv").write_text(text)
    rc, err = _run(capsys, _cal(work, "--out", work / "o.urdf", "--plots", work / "plots", "--plots-format", "png"))
    assert rc == 0, err
    assert (work / "plots" / "clouds.png").read_bytes().startswith(b"\x89PNG")
    rc, err = _run(capsys, _cal(work, "--out", work / "o.urdf", "--plots", work / "plots", "--force"))
    assert rc == 0, err
    assert "$\\foo{$" in (work / "plots" / "clouds.svg").read_text()  # SVG: escaped text, never markup


def test_provenance_comment_and_simulate_folder(work, capsys):
    rc, _ = _run(capsys, _cal(work, "--out", work / "o.urdf", "--report", work / "r.json"))
    assert rc == 0
    report = json.loads((work / "r.json").read_text())
    text = (work / "o.urdf").read_text()
    comment = re.search(r"<!-- urdfcal: calibrated tool tip.*?-->", text, re.S).group(0)
    assert re.search(r"urdfcal 0\.1\.0, 20\d\d-\d\d-\d\dT\d\d:\d\d:\d\dZ; data data\.csv: 30 samples on 3 points", comment)
    assert f"RMS scatter {report['rms_scatter_before_mm']:.4f} -> {report['rms_scatter_after_mm']:.4f} mm" in comment
    assert f"predicted tip error {report['predicted_tip_rms_mm']:.4f} mm" in comment
    # simulate creates a missing folder (with parents) only when it writes
    rc, _ = _run(capsys, ["simulate", "ur5", "--out", work / "a" / "b", "--points", "3", "--orientations", "8"])
    assert rc == 0 and sorted(p.name for p in (work / "a" / "b").iterdir()) == ["data.csv", "true.urdf", "truth.json"]


def test_closed_stdout_pipe_exits_quietly(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "urdfcal", "dh", "ur5", "--tool-frame", "tool0", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    proc.stdout.close()  # like `| head` that has already exited
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 128 + signal.SIGPIPE
    assert err == ""


def test_c_locale_and_non_ascii_comments(tmp_path, sim_csv):
    src = load_robot("ur5").urdf_path.read_text(encoding="utf-8")
    urdf = tmp_path / "ur5_é.urdf"
    urdf.write_text(src.replace("<robot", "<!-- Größe: µm, © Ünïcödé -->\n<robot", 1), encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("LC_", "LANG", "PYTHONIO"))}
    env.update(LC_ALL="C", PYTHONUTF8="0", PYTHONCOERCECLOCALE="0")
    out = tmp_path / "cal_é.urdf"
    proc = subprocess.run([sys.executable, "-m", "urdfcal", "calibrate", str(urdf), "--tool-frame", "tool0",
                           "--data", str(sim_csv), "--out", str(out), "--report", str(tmp_path / "r.json")],
                          capture_output=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode(errors="replace")[-2000:]
    assert "<!-- Größe: µm, © Ünïcödé -->".encode() in out.read_bytes()


DTD_DOC = '<?xml version="1.0" encoding="{enc}"?><!DOCTYPE r [<!ENTITY x "y">]><robot name="&x;"><link name="a"/></robot>'
PLAIN_DOC = ('<?xml version="1.0" encoding="{enc}"?>\n<robot name="r"><link name="a"/><link name="b"/>'
             '<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
             '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>\n')


@pytest.mark.parametrize("codec, declared, bom", [
    ("utf-16-le", "UTF-16", True), ("utf-16-be", "UTF-16", True), ("utf-16-le", "UTF-16", False),
    ("utf-16-be", "UTF-16", False), ("utf-16-le", "UTF-16LE", False), ("utf-16-be", "UTF-16BE", False),
    ("utf-32-le", "UTF-32", True), ("utf-8", "UTF-8", True), ("iso-8859-1", "ISO-8859-1", False),
])
def test_dtd_refused_in_any_encoding_and_plain_files_load(codec, declared, bom, tmp_path, capsys):
    boms = {"utf-16-le": b"\xff\xfe", "utf-16-be": b"\xfe\xff", "utf-32-le": b"\xff\xfe\x00\x00", "utf-8": b"\xef\xbb\xbf"}
    prefix = boms.get(codec, b"") if bom else b""
    bad = tmp_path / "dtd.urdf"
    bad.write_bytes(prefix + DTD_DOC.format(enc=declared).encode(codec))
    rc, err = _run(capsys, ["dh", bad, "--tool-frame", "a"])
    assert rc == 2 and "DTD or entity declaration; refused" in _one_error(err)
    good = tmp_path / "plain.urdf"
    good.write_bytes(prefix + PLAIN_DOC.format(enc=declared).encode(codec))
    robot = load_robot(str(good), "a", "b")
    assert robot.joint_names == ["j"]


def test_import_sockets_writes_beside_unrelated_folders(work, capsys):
    rc, err = _run(capsys, ["import-sockets", work / "plate", "--joints", JOINTS, "--distance", "0.05",
                            "--out", work / "s.csv", "--distances-out", work / "sd.csv"])
    assert rc == 0, err
    assert (work / "s.csv").read_text().count("\n") == 21 and "plate/0,plate/1,0.05" in (work / "sd.csv").read_text()


def test_html_pages_from_calibrate_and_view(work, capsys):
    rc, err = _run(capsys, _cal(work, "--out", work / "o.urdf", "--html", work / "v.html", "--sample", "29"))
    assert rc == 0, err
    page = (work / "v.html").read_bytes()
    assert b"<html" in page[:2000].lower() and len(page) > 1_000_000
    view = ["view", work / "prof.toml", "--data", work / "data.csv", "--calibrated", work / "o.urdf", "--html", work / "v.html"]
    rc, err = _run(capsys, view)
    assert rc == 2 and "exists (use --force" in _one_error(err) and (work / "v.html").read_bytes() == page
    rc, err = _run(capsys, view + ["--force"])
    assert rc == 0 and (work / "v.html").read_bytes() != page


def test_progress_line_only_on_a_terminal_and_after_a_second():
    """cli.progress.StageBar: silent on a pipe; on a terminal nothing in the first second, then one
    line redrawn in place (the bar's filled share is done/total), cleared by close()."""
    import io

    from urdfcal.cli.progress import BAR_WIDTH, StageBar

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    now = [0.0]
    pipe, tty = io.StringIO(), Terminal()
    quiet, bar = StageBar("plan", pipe, clock=lambda: now[0]), StageBar("plan", tty, clock=lambda: now[0])
    for b in (quiet, bar):
        b.update("candidate point 1 of 4", 1, 4)
    assert pipe.getvalue() == "" and tty.getvalue() == ""
    now[0] = 1.5
    for b in (quiet, bar):
        b.update("candidate point 3 of 4", 3, 4)
    line = tty.getvalue()
    assert pipe.getvalue() == "" and line.startswith("\rplan: candidate point 3 of 4 [") and line.endswith("] 3/4")
    assert line.count("#") == round(0.75 * BAR_WIDTH) and line.count("#") + line.count("-") == BAR_WIDTH
    bar.close()
    assert tty.getvalue().endswith("\r" + " " * (len(line) - 1) + "\r")


def test_help_lists_commands_in_workflow_order_with_an_example_each(capsys):
    """urdfcal --help: the sub-commands in a session's order; each command's --help ends with its
    example, which the parser accepts as written; the robot-loading flags are one group."""
    import shlex

    from urdfcal.cli.main import EXAMPLES, WORKFLOW, build_parser

    parser = build_parser([])
    sub = next(a for a in parser._actions if a.dest == "command")
    listed = list(sub.choices)
    assert listed == [name for name in WORKFLOW if name in listed] and set(listed) <= set(WORKFLOW)
    assert set(listed) <= set(EXAMPLES)  # every command has its example
    for name in (n for n in listed if n in EXAMPLES):
        example = EXAMPLES[name]
        argv = shlex.split(example.split("  (")[0].split(" <")[0])[1:]
        assert argv[0] == name
        build_parser(argv).parse_args(argv)  # a usage error would exit 2
        command = build_parser([name])._subparsers._group_actions[0].choices[name]
        helptext = command.format_help()
        assert helptext.rstrip().endswith(example), helptext[-300:]
        if "--tool-frame" in helptext and name != "demo":
            group = helptext.split("robot model:", 1)
            assert len(group) == 2 and "--tool-frame" in group[1] and "--package-dir" in group[1], name
