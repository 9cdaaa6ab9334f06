"""Issue 24 (items 1-7, 14-19, 21-23): safety, real-system input, API validation, no tracebacks.

Every case is checked against an independent fact: a marker file a payload would create, the
simulated truth of a session, the bytes of the input, or the exit status and one-line message.
"""

from __future__ import annotations

import numpy as np
import pytest

from urdfcal.cli.main import main
from urdfcal.errors import RobotError
from urdfcal.model.robot import LoadOptions, load_robot

ONE_JOINT = """<?xml version="1.0"?>
<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro">
  {extra}
  <link name="base"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="tip"/>
    <origin xyz="{x} 0 0.1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
"""


def _one_line_exit_2(capsys, argv) -> str:
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


# --- 3: a xacro is a program ------------------------------------------------------------------------

ESCAPES = {
    "comprehension to os.system": "${{[c.__init__.__globals__['system']('touch {marker}') for x in [()] "
                                  "for c in x.__class__.__base__.__subclasses__() if c.__name__=='_wrap_close'] and 0}}",
    "vars() to __subclasses__": "${{[s for t in [python.type(python.type)] for s in [python.vars(t)['_'+'_subclasses_'+'_']]] "
                                "and [open('{marker}', 'w') for o in [0]] and 0}}",
    "generator frame": "${{[g.gi_frame for g in [(x for x in [0])]] and 0 or '{marker}' and 0}}",
}


@pytest.mark.parametrize("case", sorted(ESCAPES))
def test_xacro_escape_is_refused_before_running(case, tmp_path, capsys):
    marker = tmp_path / "MARKER"
    path = tmp_path / "evil.urdf.xacro"
    path.write_text(ONE_JOINT.format(extra="", x=ESCAPES[case].format(marker=marker)))
    err = _one_line_exit_2(capsys, ["dh", str(path), "--tool-frame", "tip"])
    assert "refused" in err.split(str(marker))[-1] and err.endswith("(expanding a xacro runs its expressions)"), err
    assert not marker.exists()
    with pytest.raises(RobotError, match=r"refused.*\(expanding a xacro runs its expressions\)$"):
        load_robot(str(path), tool_frame="tip")
    assert not marker.exists()


def test_unguarded_xacro_would_run_the_payload(tmp_path):
    """The payload is real: upstream xacro's own safe_eval runs it (so the refusal above matters)."""
    import xacro

    marker = tmp_path / "MARKER"
    path = tmp_path / "evil.urdf.xacro"
    path.write_text(ONE_JOINT.format(extra="", x=ESCAPES["comprehension to os.system"].format(marker=marker)))
    xacro.process_file(str(path))
    assert marker.exists()


def test_load_yaml_only_inside_the_xacro_packages(tmp_path, capsys):
    secret = tmp_path / "outside" / "secret.yaml"
    secret.parent.mkdir()
    secret.write_text("x: 0.123456\n")
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "inside.yaml").write_text("x: 0.25\n")
    path = pkg / "r.urdf.xacro"
    path.write_text(ONE_JOINT.format(extra=f"<xacro:property name='c' value=\"${{xacro.load_yaml('{secret}')}}\"/>",
                                     x="${c['x']}"))
    err = _one_line_exit_2(capsys, ["dh", str(path), "--tool-frame", "tip"])
    assert "load_yaml" in err and "--package-dir" in err and "0.123456" not in err
    # the same file is read once its folder is given as a package
    robot = load_robot(str(path), tool_frame="tip", options=LoadOptions(package_dirs=(("outside", secret.parent),)))
    assert b"0.123456" in robot.urdf_xml
    # a yaml next to the xacro is fine
    path.write_text(ONE_JOINT.format(extra="<xacro:property name='c' value=\"${xacro.load_yaml('inside.yaml')}\"/>",
                                     x="${c['x']}"))
    assert b"0.25" in load_robot(str(path), tool_frame="tip").urdf_xml


def test_ordinary_xacro_expressions_still_work(tmp_path):
    path = tmp_path / "ok.urdf.xacro"
    expr = "${math.pi/4 + python.len([i*2 for i in range(3)]) - 3 + max(0, 1) - 1 + float('0.5') * 0}"
    path.write_text(ONE_JOINT.format(extra="", x=expr))
    robot = load_robot(str(path), tool_frame="tip")
    placement = robot.model.jointPlacements[robot.joint_ids[0]]
    assert placement.translation[0] == pytest.approx(np.pi / 4, abs=1e-12)
