"""urdfcal plan / urdfcal assess (issue 16): planned rows against independent kinematics
(yourdfpy), the planner's promises against a simulated truth calibrated by urdfcal.calibrate."""

from __future__ import annotations

import numpy as np
import pytest
import yourdfpy

import urdfcal
from urdfcal.cli.main import main
from urdfcal.design.plan import LIMIT_MARGIN, PlanRequest, assess, plan_session
from urdfcal.design.simulate import (
    all_distances,
    angles_from_configurations,
    held_out_error,
    perturb,
    simulate_session,
    solve_position_ik,
)
from urdfcal.session.data import Distance, read_csv, write_csv

TCP = [0.02, 0.01, 0.1]


@pytest.fixture(scope="module")
def ur5_plan(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plan")
    out = folder / "plan.csv"
    assert main(["plan", "ur5", "--points", "3", "--orientations", "8", "--tcp", *map(str, TCP),
                 "--seed", "4", "--out", str(out)]) == 0
    return out


def _yourdfpy_tips(robot, angles, tcp):
    """Tips and tool z axes [base frame] by yourdfpy, a second URDF kinematics library."""
    urdf = yourdfpy.URDF.load(str(robot.urdf_path), load_meshes=False, load_collision_meshes=False)
    tips, z = [], []
    for q in angles:
        urdf.update_cfg(dict(zip(robot.joint_names, q)))
        T = urdf.get_transform(robot.tool_frame, robot.base_frame)
        tips.append(T[:3, :3] @ tcp + T[:3, 3])
        z.append(T[:3, 2])
    return np.array(tips), np.array(z)


def test_plan_rows_within_limits_tilt_and_on_their_points(ur5_plan, ur5):
    ds = read_csv(ur5_plan, ur5.joint_names)
    assert ds.n_samples == 24 and ds.labels == ["p0", "p1", "p2"]
    lo, hi = ur5.joint_limits()
    inset = np.minimum(LIMIT_MARGIN, 0.25 * (hi - lo))
    assert np.all(ds.angles >= lo + inset - 1e-12) and np.all(ds.angles <= hi - inset + 1e-12)
    tips, z = _yourdfpy_tips(ur5, ds.angles, np.array(TCP))
    tilt = np.rad2deg(np.arccos(np.clip(-z[:, 2], -1, 1)))
    assert tilt.max() <= 40.0 + 1e-6 and tilt.max() > 20.0  # tilted, within the limit
    for g in range(3):
        members = tips[ds.group == g]
        assert np.abs(members - members.mean(axis=0)).max() < 1e-6
        assert members.mean(axis=0)[2] >= 0.05  # above the table
    # the points are spread, not one cluster
    centres = np.array([tips[ds.group == g].mean(axis=0) for g in range(3)])
    assert min(np.linalg.norm(centres[i] - centres[j]) for i in range(3) for j in range(i)) > 0.15


def test_plan_given_point_deterministic_with_seed(tmp_path, panda):
    point = ["0.45", "0.1", "0.25"]
    runs = []
    for seed, name in (("1", "a.csv"), ("1", "b.csv"), ("2", "c.csv")):
        out = tmp_path / name
        assert main(["plan", "panda", "--point", *point, "--point", "0.3", "-0.35", "0.35", "--orientations", "6",
                     "--tcp", *map(str, TCP), "--seed", seed, "--no-collision", "--out", str(out)]) == 0
        runs.append(out.read_bytes())
    assert runs[0] == runs[1] and runs[0] != runs[2]
    ds = read_csv(tmp_path / "a.csv", panda.joint_names)
    tips, _ = _yourdfpy_tips(panda, ds.angles[ds.group == 0], np.array(TCP))
    assert np.abs(tips - np.array(point, dtype=float)).max() < 1e-6


@pytest.mark.parametrize("argv, words", [
    (["--point", "2.0", "0", "0.1"], "--point 2 0 0.1: not reachable"),
    (["--max-tilt-deg", "0"], "--max-tilt-deg 0"),
    (["--points", "0"], "--points: '0' is not a positive integer"),
    (["--orientations", "0"], "--orientations: '0' is not a positive integer"),
])
def test_plan_bad_input_one_line_exit_2(tmp_path, capsys, argv, words):
    out = tmp_path / "plan.csv"
    assert main(["plan", "ur5", "--tcp", *map(str, TCP), "--no-collision", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("urdfcal: error:") and words in err
    assert not out.exists()


def test_assess_cli_prints_verdict_and_advice(ur5_plan, capsys):
    assert main(["assess", "ur5", "--data", str(ur5_plan)]) == 0
    text = capsys.readouterr().out
    assert "identifiable parameters: 20 of 20" in text and "weak directions" in text
    # a plan is not a recording: its word is the judge's on simulated recordings of it (no distance: WEAK)
    assert "expected verdict of a simulated recording of it: WEAK" in text and "length scale" in text


def test_assess_one_point_session_is_not_better(ur5, tmp_path, capsys):
    """One point: nothing checks the fit away from it. The design view still names the weak
    directions; the verdict is calibrate's (NOT-BETTER), the same in assess."""
    session = simulate_session(ur5, np.random.default_rng(2), points=1, orientations=12)
    assert assess(ur5, session.dataset).weak
    data = tmp_path / "one.csv"
    write_csv(data, session.dataset, ur5.joint_names)
    assert main(["assess", "ur5", "--data", str(data)]) == 0
    said = capsys.readouterr().out
    assert "verdict: NOT-BETTER" in said and "1 fixed point only" in said


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_assess_predicts_held_out_error(name):
    """The assessment's expected workspace error matches the RMS held-out error of calibrating
    simulated sessions (one known distance) against their truth, over several seeds."""
    robot = urdfcal.load_robot(name)
    predicted, actual = [], []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        s = simulate_session(robot, rng, 3, 8)
        ds = s.dataset.with_distances(all_distances(s)[:1])
        predicted.append(assess(robot, ds).predicted_rms)
        result = urdfcal.calibrate(robot, ds)
        actual.append(held_out_error(robot, result.model.tips, s.truth, rng)["rms"])
    ratio = np.sqrt(np.mean(np.square(predicted))) / np.sqrt(np.mean(np.square(actual)))
    assert 0.5 < ratio < 2.0, (predicted, actual)


def test_planned_ur5_session_beats_random_on_simulated_truth(ur5):
    """Planned (executed on the true arm: true tip on the point) vs random sessions of 3 x 8."""
    planned, random = [], []
    for seed in range(4):
        rng = np.random.default_rng(seed)
        truth = perturb(ur5, rng)
        s = simulate_session(ur5, rng, 3, 8, truth=truth)
        plan = plan_session(ur5, PlanRequest(tcp=truth.tcp, orientations=8, n_points=3, known_distance=True),
                            np.random.default_rng(100 + seed))
        rows = []
        for a, label in zip(plan.angles, plan.labels):
            X = plan.points[int(label[1:])] + rng.normal(0, 1e-4, 3)
            q = solve_position_ik(ur5, truth.model, X, truth.tcp, ur5.configurations(a)[0])
            rows.append(angles_from_configurations(ur5, q)[0] + rng.normal(0, 20e-6, ur5.n_joints))
        d01 = float(np.linalg.norm(plan.points[0] - plan.points[1]))
        ds_p = urdfcal.Dataset.from_arrays(np.array(rows), plan.labels, [Distance("p0", "p1", d01)])
        ds_r = s.dataset.with_distances(all_distances(s)[:1])
        for ds, out in ((ds_p, planned), (ds_r, random)):
            result = urdfcal.calibrate(ur5, ds)
            out.append(held_out_error(ur5, result.model.tips, truth, rng)["rms"])
    assert np.median(planned) < 0.8 * np.median(random), (planned, random)


@pytest.mark.parametrize("argv, words", [
    (["--data", "missing.csv"], "missing.csv: no such data file"),
    (["--distance", "p0", "p9", "0.5"], "unknown point label 'p9'"),
])
def test_assess_bad_input_one_line_exit_2(ur5_plan, tmp_path, monkeypatch, capsys, argv, words):
    monkeypatch.chdir(tmp_path)
    base = [] if argv[0] == "--data" else ["--data", str(ur5_plan)]
    assert main(["assess", "ur5", *base, *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("urdfcal: error:") and words in err


@pytest.mark.parametrize("arm", ["ur5e", "panda", "talos_arm"])
def test_batched_ik_is_solve_ik(arm):
    """solve_ik_batch (the planner's pools, numpy on the DH chain) against solve_ik (Pinocchio, one
    target at a time) from the same starts: the same targets reached, the same solutions (to 1e-9
    rad), and each solution puts Pinocchio's tool frame on its target."""
    from urdfcal.design.simulate import solve_ik, solve_ik_batch
    from urdfcal.model import dh
    from urdfcal.model.robot import load_robot

    robot = load_robot(arm)
    rng = np.random.default_rng(3)
    goal = robot.random_angles(rng, 60, margin=0.3)
    T = robot.frame_poses(goal)
    starts = np.clip(goal + rng.normal(0.0, 0.5, goal.shape), *robot.joint_limits())
    a, ok = solve_ik_batch(robot, dh.chain_from_robot(robot), T, starts)
    one = [solve_ik(robot, robot.model, T[k], robot.configurations(starts[k])[0]) for k in range(len(T))]
    assert ok.tolist() == [q is not None for q in one] and 20 < ok.sum() < 60
    serial = angles_from_configurations(robot, np.array([q for q in one if q is not None]))
    np.testing.assert_allclose(a[ok], serial, atol=1e-9)
    np.testing.assert_allclose(robot.frame_poses(a[ok]), T[ok], atol=1e-9)


# --- which collision pairs the planner checks ---------------------------------------------------


def _pair_names(geom, pairs) -> set[tuple[str, str]]:
    return {(geom.geometryObjects[p.first].name, geom.geometryObjects[p.second].name) for p in pairs}


def test_collision_pairs_left_out_touch_nowhere_in_their_joints_range(panda):
    """Of the pairs the Panda's checker leaves out, those that do not overlap in most
    configurations (the rule before neighbours were left out) are moved by no chain joint (their
    contact constant: checked once here) or by one alone, swept over that joint's range (inside
    the planner's limit margin) in 2 deg steps: none touches anywhere, so leaving them out
    changes no plan. Those kept are moved by two or more joints."""
    import pinocchio as pin

    from urdfcal.design.plan import chain_joints_between, load_collision_checker

    checker = load_collision_checker(panda)
    geom = checker.geom.copy()
    kept = _pair_names(geom, geom.collisionPairs)
    geom.addAllCollisionPairs()
    parent = [o.parentJoint for o in geom.geometryObjects]
    moving = lambda p: chain_joints_between(panda, parent[p.first], parent[p.second])  # noqa: E731
    assert all(len(moving(p)) >= 2 for p in geom.collisionPairs if _pair_names(geom, [p]) <= kept)
    left = [pin.CollisionPair(p.first, p.second) for p in geom.collisionPairs if _pair_names(geom, [p]) - kept]  # copies
    geom.removeAllCollisionPairs()
    for p in left:
        geom.addCollisionPair(p)
    data, mdata = pin.GeometryData(geom), panda.model.createData()
    spread = panda.configurations(panda.spread_angles(24))
    hits = np.zeros(len(left))
    for q in spread:
        pin.computeCollisions(panda.model, mdata, geom, data, q, False)
        hits += [r.isCollision() for r in data.collisionResults]
    lo, hi = panda.joint_limits()
    middle = panda.spread_angles(1)[0]
    neighbours = [k for k in range(len(left)) if hits[k] <= 0.5 * len(spread)]
    assert checker.n_pairs == 75 and len(neighbours) == checker.n_neighbours == 41
    swept = 0
    for k in neighbours:
        joints = moving(left[k])
        assert len(joints) <= 1
        values = [middle]
        if joints:
            values = []
            for angle in np.arange(lo[joints[0]] + LIMIT_MARGIN, hi[joints[0]] - LIMIT_MARGIN + 1e-9, np.deg2rad(2.0)):
                values.append(middle.copy())
                values[-1][joints[0]] = angle
            swept += 1
        for a in values:
            pin.updateGeometryPlacements(panda.model, mdata, geom, data, panda.configurations(a)[0])
            assert not pin.computeCollision(geom, data, k), (_pair_names(geom, [left[k]]), np.rad2deg(a))
    assert swept == 12  # link0-link1, link2-link3, link6-link7, and link6 against the hand and its 8 finger pads


def test_neighbours_that_fold_onto_each_other_near_a_limit_stay_checked(tmp_path):
    """A two-link arm of boxes whose second link folds back onto the first beyond 162 deg of its
    joint (limit 166 deg): the pair is moved by that joint alone but touches at the inset limit,
    so it stays checked, and a configuration there collides; the base and the first link, which
    touch nowhere, are left out."""
    from urdfcal.design.plan import load_collision_checker

    def box(size, xyz):
        return f'<collision><origin xyz="{xyz}"/><geometry><box size="{size}"/></geometry></collision>'

    def joint(name, parent, child, xyz, axis, limit):
        return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{xyz}"/><axis xyz="{axis}"/><limit lower="-{limit}" upper="{limit}" effort="1" '
                'velocity="1"/></joint>')

    urdf = tmp_path / "fold.urdf"
    urdf.write_text("".join([
        '<robot name="fold">', f'<link name="base">{box("0.1 0.1 0.05", "0 0 0.025")}</link>',
        joint("j1", "base", "l1", "0 0 0.1", "0 0 1", 2.0), f'<link name="l1">{box("0.3 0.05 0.05", "0.15 0 0")}</link>',
        joint("j2", "l1", "l2", "0.3 0 0", "0 1 0", 2.9), f'<link name="l2">{box("0.3 0.05 0.05", "0.3 0 0")}</link>',
        joint("j3", "l2", "tool", "0.45 0 0", "1 0 0", 3.0), '<link name="tool"/>', "</robot>"]))
    robot = urdfcal.load_robot(str(urdf), tool_frame="tool")
    checker = load_collision_checker(robot)
    assert _pair_names(checker.geom, checker.geom.collisionPairs) == {("base_0", "l2_0"), ("l1_0", "l2_0")}
    assert checker.n_neighbours == 1  # base-l1
    assert checker.collides(np.array([1.5, 2.85, 0.0])) and not checker.collides(np.array([1.5, 2.0, 0.0]))
