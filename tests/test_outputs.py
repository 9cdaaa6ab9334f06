"""OutputPlan: what may be replaced, all-or-nothing publishing, concurrent writers, SIGTERM."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap

import pytest

from urdfcal.errors import OutputError
from urdfcal.files import OutputPlan


def _listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_fifo_directory_symlink_are_never_replaced_even_with_force(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    folder = tmp_path / "adir"
    folder.mkdir()
    target = tmp_path / "other.txt"
    target.write_text("other")
    link = tmp_path / "link.txt"
    link.symlink_to(target)
    for path, kind in ((fifo, "is a FIFO"), (folder, "is a folder"), (link, "symbolic link")):
        with pytest.raises(OutputError, match=kind):
            OutputPlan([], force=True).file(path)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and folder.is_dir() and link.is_symlink()
    assert target.read_text() == "other"


def test_inputs_are_protected_through_symlinks_dotdot_and_hard_links(tmp_path):
    data = tmp_path / "data.csv"
    data.write_text("point,j\n")
    (tmp_path / "sub").mkdir()
    via_dotdot = tmp_path / "sub" / ".." / "data.csv"
    hard = tmp_path / "hard.csv"
    os.link(data, hard)
    linked_dir = tmp_path / "linked"
    linked_dir.symlink_to(tmp_path, target_is_directory=True)
    plan = OutputPlan([data], force=True)
    for path in (data, via_dotdot, hard, linked_dir / "data.csv"):
        with pytest.raises(OutputError, match="input file"):
            plan.file(path)
    # the input given through a symlinked folder is protected as well
    with pytest.raises(OutputError, match="input file"):
        OutputPlan([linked_dir / "data.csv"], force=True).file(data)
    assert data.read_text() == "point,j\n"


def test_existing_needs_force_missing_folder_and_duplicates(tmp_path):
    existing = tmp_path / "a.urdf"
    existing.write_text("old")
    with pytest.raises(OutputError, match="exists \\(use --force"):
        OutputPlan([]).file(existing)
    with pytest.raises(OutputError, match="does not exist"):
        OutputPlan([]).file(tmp_path / "nope" / "x.urdf")
    plan = OutputPlan([], force=True)
    plan.file(existing, "--out")
    with pytest.raises(OutputError, match="the same file as --out"):
        plan.file(tmp_path / "." / "a.urdf", "--report")


def test_publish_is_all_or_nothing_and_restores_replaced_files(tmp_path):
    old = tmp_path / "old.txt"
    old.write_text("previous")
    with pytest.raises(OutputError, match="someone else"):
        with OutputPlan([], force=False) as plan:
            a, b = plan.file(tmp_path / "a.txt"), plan.file(tmp_path / "b.txt")
            plan.stage(a, "A")
            plan.stage(b, "B")
            (tmp_path / "b.txt").write_text("theirs")  # another writer gets to b first
            plan.publish()
    assert not (tmp_path / "a.txt").exists() and (tmp_path / "b.txt").read_text() == "theirs"
    assert _listing(tmp_path) == ["b.txt", "old.txt"]

    (tmp_path / "b.txt").unlink()
    with pytest.raises(OutputError):
        with OutputPlan([], force=True) as plan:
            plan.file(old)
            plan.file(tmp_path / "c")
            plan.stage(old, "new")
            plan.stage(tmp_path / "c", "C")
            os.mkfifo(tmp_path / "c")  # replaced by a FIFO after the check: refused at publish
            plan.publish()
    assert old.read_text() == "previous"  # restored
    assert stat.S_ISFIFO(os.lstat(tmp_path / "c").st_mode)
    assert _listing(tmp_path) == ["c", "old.txt"]


def test_two_concurrent_writers_the_second_fails(tmp_path):
    out = tmp_path / "out.urdf"
    first, second = OutputPlan([]), OutputPlan([])
    with first, second:
        first.file(out)
        second.file(out)  # both checked while the file did not exist
        first.stage(out, "first")
        second.stage(out, "second")
        first.publish()
        with pytest.raises(OutputError, match="created by someone else meanwhile"):
            second.publish()
    assert out.read_text() == "first"
    assert _listing(tmp_path) == ["out.urdf"]


def test_failure_before_publish_leaves_nothing_and_removes_created_folders(tmp_path):
    with pytest.raises(RuntimeError):
        with OutputPlan([]) as plan:
            plan.folder(tmp_path / "new" / "deeper")
            plan.file(tmp_path / "new" / "deeper" / "x.png")
            plan.stage(tmp_path / "new" / "deeper" / "x.png", b"png")
            raise RuntimeError("after the fit")
    assert _listing(tmp_path) == []


SIGTERM_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys, time
    from urdfcal.outputs import svg_plots
    from urdfcal.cli.main import main

    def killed(*args, **kwargs):  # the URDF and report are staged by now
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
        raise SystemExit("SIGTERM did not interrupt")

    svg_plots.render_svg_plots = killed
    sys.exit(main(sys.argv[1:]))
    """
)


def test_sigterm_after_staging_leaves_no_temporary_or_output_files(tmp_path, sim_csv):
    work = tmp_path / "work"
    work.mkdir()
    argv = ["calibrate", "ur5", "--data", str(sim_csv), "--out", str(work / "cal.urdf"),
            "--report", str(work / "report.json"), "--plots", str(work / "plots")]
    proc = subprocess.run([sys.executable, "-c", SIGTERM_SCRIPT, *argv], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "urdfcal: terminated" and "Traceback" not in proc.stderr
    assert _listing(work) == []


def test_without_hard_links_publish_still_refuses_a_file_created_meanwhile(tmp_path, monkeypatch):
    import errno

    def no_links(src, dst):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_links)
    out, late = tmp_path / "out.txt", tmp_path / "late.txt"
    with OutputPlan([]) as plan:
        plan.file(out)
        plan.stage(out, "mine")
        plan.publish()
    assert out.read_text() == "mine"
    with pytest.raises(OutputError, match="someone else"):
        with OutputPlan([]) as plan:
            plan.file(late)
            plan.stage(late, "mine")
            late.write_text("theirs")
            plan.publish()
    assert late.read_text() == "theirs" and _listing(tmp_path) == ["late.txt", "out.txt"]
