"""One judge (issue 30): every command says the word calibrate says, a distance in millimetres is
refused before any work, the bound says what it is made of, and a single distance's possible slip
enters it in proportion to the evidence."""

from __future__ import annotations

import math
import re
import shlex

import numpy as np
import pytest

import urdfcal
from urdfcal.cli import main
from urdfcal.design import simulate
from urdfcal.fit import verdict
from urdfcal.fit.judge import REFUSED, judge_session
from urdfcal.session.data import write_csv

WORD = re.compile(r"verdict: ([A-Z][A-Z-]+)")


def _words(text: str) -> list[str]:
    return WORD.findall(text)


@pytest.mark.parametrize("arm, points, orientations, with_distance", [
    ("ur5", 4, 12, True), ("ur5", 2, 10, False), ("panda", 2, 10, True), ("z1", 4, 12, False)])
def test_assess_says_calibrates_word(arm, points, orientations, with_distance, tmp_path, capsys):
    robot = urdfcal.load_robot(arm)
    s = simulate.simulate_session(robot, np.random.default_rng(3), points=points, orientations=orientations)
    data = tmp_path / "d.csv"
    write_csv(data, s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    dist = ["--distance", d.a, d.b, repr(d.metres)] if with_distance else []
    code_a = main(["assess", arm, "--data", str(data), *dist])
    said = capsys.readouterr()
    code_c = main(["calibrate", arm, "--data", str(data), *dist, "--out", str(tmp_path / "c.urdf")])
    done = capsys.readouterr()
    word_a, word_c = _words(said.out)[-1], _words(done.out + done.err)[-1]
    assert word_a == word_c
    assert code_a == 0 and code_c == (0 if word_c in ("GOOD", "WEAK") else 2)
    # and the Python API's judge says it too
    ds = s.dataset.with_distances([d] if with_distance else [])
    assert judge_session(robot, ds).word == word_c


@pytest.fixture(scope="module")
def ur5_plan(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plan")
    plan = folder / "plan.csv"
    assert main(["plan", "ur5", "--points", "3", "--orientations", "6", "--tcp", "0.02", "0.01", "0.1",
                 "--known-distance", "--no-collision", "--seed", "0", "--out", str(plan)]) == 0
    return plan


def test_a_distance_in_millimetres_is_refused_by_every_command_before_any_work(ur5, ur5_plan, tmp_path, capsys):
    s = simulate.simulate_session(ur5, np.random.default_rng(0), points=3, orientations=8)
    data = tmp_path / "d.csv"
    write_csv(data, s.dataset, ur5.joint_names)
    d = simulate.all_distances(s)[0]
    mm = ["--distance", d.a, d.b, f"{d.metres * 1000:.1f}"]
    cases = [["calibrate", "ur5", "--data", str(data), *mm, "--out", str(tmp_path / "c.urdf")],
             ["assess", "ur5", "--data", str(data), *mm],
             ["record", "ur5", "--source", "sim", "--plan", str(ur5_plan), *mm, "--out", str(tmp_path / "r.csv")],
             ["record", "ur5", "--source", "stdin", *mm, "--out", str(tmp_path / "r2.csv")]]
    capsys.readouterr()
    for argv in cases:
        assert main(argv) == 2, argv
        got = capsys.readouterr()
        err = got.err.strip().splitlines()
        assert len(err) == 1 and "millimetres" in err[0] and f"{d.metres:.6g}"[:5] in err[0], got
        assert "sim:" not in got.out and "recording" not in got.out  # nothing started
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv"]  # nothing created
    with pytest.raises(urdfcal.DataError, match="millimetres"):  # the API, before any fit
        urdfcal.calibrate(ur5, s.dataset.with_distances([(d.a, d.b, d.metres * 1000)]))


def test_record_ends_with_calibrates_word_and_a_next_line_that_gives_it(ur5_plan, tmp_path, capsys):
    """The last word of record = calibrate's on the CSV it wrote, and its next: line, pasted, runs
    the same calibration (every option given repeated)."""
    out = tmp_path / "rec.csv"
    capsys.readouterr()
    opts = ["--tool-frame", "tool0", "--tolerance-xyz-mm", "1.5", "--distance-tolerance-mm", "0.2"]
    main(["simulate", "ur5", "--plan", str(ur5_plan), "--seed", "4", "--out", str(tmp_path / "probe")])
    true = re.search(r"--distance (\S+) (\S+) (\S+)", capsys.readouterr().out).groups()
    assert main(["record", "ur5", "--source", "sim", "--plan", str(ur5_plan), "--seed", "4", "--out", str(out),
                 "--distance", *true, *opts]) == 0
    said = capsys.readouterr().out
    last = [line for line in said.splitlines() if line.startswith("verdict: ")]
    nxt = [line for line in said.splitlines() if line.startswith("next: urdfcal calibrate")]
    assert len(last) == 1 and len(nxt) == 1
    argv = shlex.split(nxt[0][len("next: urdfcal "):])
    for flag in ("--tool-frame", "--tolerance-xyz-mm", "--distance-tolerance-mm", "--distance"):
        assert flag in argv
    argv[argv.index("--out") + 1] = str(tmp_path / "cal.urdf")
    main(argv)
    done = capsys.readouterr()
    assert _words(done.out + done.err)[-1] == _words(last[0])[0]
    assert "verdict: " + (done.out + done.err).split("verdict: ")[-1].splitlines()[0].split(" (nothing")[0] == last[0]


def test_bound_parts_add_up_to_the_bound(ur5):
    for seed, dist in ((0, True), (1, False)):
        s = simulate.simulate_session(ur5, np.random.default_rng(seed), points=4, orientations=12)
        r = urdfcal.calibrate(ur5, s.dataset.with_distances(simulate.all_distances(s)[:1] if dist else []))
        j = r.quality.judgement
        p = j.parts
        assert math.sqrt(p.noise**2 + p.prior**2 + p.scale**2 + p.slip**2) == pytest.approx(j.bound, rel=1e-9)
        assert p.noise > 0 and (p.scale > 0) == (not dist)  # without a distance the scale is a part
        assert j.word == r.quality.verdict_outcome() and r.quality.verdict() == j.line()


def test_slip_probability_is_the_two_normal_posterior():
    """Against the densities written out (an independent formula): z ~ N(0, 1) if right,
    N(0, 1 + w²) if slipped, prior SLIP_PRIOR."""
    w2 = verdict.SLIP_WIDTH**2
    for z in (0.0, 1.0, 2.0, 2.7, 3.0, 3.3, 5.0):
        right = math.exp(-z * z / 2) / math.sqrt(2 * math.pi)
        slip = math.exp(-z * z / (2 * (1 + w2))) / math.sqrt(2 * math.pi * (1 + w2))
        expected = verdict.SLIP_PRIOR * slip / (verdict.SLIP_PRIOR * slip + (1 - verdict.SLIP_PRIOR) * right)
        assert verdict.slip_probability(z) == pytest.approx(expected, rel=1e-9)
    assert verdict.slip_share(3.0) == 1.0 and 0.4 < verdict.slip_share(2.0) < 0.6 and verdict.slip_share(1.0) < 0.15
    assert verdict.slip_share(1.0) == pytest.approx(verdict.slip_probability(1.0) / 0.05)


def test_a_ten_mm_slip_of_a_single_distance_is_never_good_and_its_bound_holds(panda):
    """Panda 4 x 12, the only distance 10 mm long: the test cannot refuse it (about +3 sigma), so the
    bound must carry the slip; judged against the simulated truth."""
    for seed in range(3):
        rng = np.random.default_rng(seed)
        s = simulate.simulate_session(panda, rng, points=4, orientations=12)
        d = max(simulate.all_distances(s), key=lambda d: d.metres)
        try:
            r = urdfcal.calibrate(panda, s.dataset.with_distances([(d.a, d.b, d.metres + 0.010)]))
        except urdfcal.DataError:
            continue  # refused: fine
        actual = simulate.held_out_error(panda, r.model.tips, s.truth, rng)["rms"]
        assert r.quality.verdict_outcome() != verdict.GOOD
        assert actual <= r.quality.bound


def test_a_degenerate_workspace_is_not_judged(ur5, monkeypatch):
    """Joint limits of zero width put every workspace configuration on one pose: every error over
    them is zero, so nothing may be called GOOD."""
    s = simulate.simulate_session(ur5, np.random.default_rng(0), points=4, orientations=12)
    ds = s.dataset.with_distances(simulate.all_distances(s)[:1])
    monkeypatch.setattr(type(ur5), "spread_angles", lambda self, count: np.zeros((count, self.n_joints)))
    r = urdfcal.calibrate(ur5, ds)
    assert r.quality.verdict_outcome() == verdict.NOT_BETTER and "cannot be judged" in r.quality.verdict()


def test_each_reason_is_said_once_and_is_the_rule_that_fired():
    word, reason = verdict.decide(1e-4, 5e-3, 4, noise=verdict.NOISE_LIMIT * 1.5)
    assert word == verdict.NOT_BETTER and "scatter" in reason and "lost" not in reason
    word, reason = verdict.decide(3e-3, 5e-3, 4, dropped=["p2"])
    assert word == verdict.NOT_BETTER and "p2" in reason
    assert verdict.decide(1e-3, 5e-3, 4) == (verdict.GOOD, "")
    assert verdict.decide(1e-3, 0.0, 4)[0] == verdict.NOT_BETTER
    j = verdict.Judgement(verdict.NOT_BETTER, 1e-3, 6e-3, 5e-3, "the calibrated arm might be worse than nominal", "x")
    assert j.line().count("might be worse") == 1


def test_refused_session_is_the_same_word_everywhere(ur5, tmp_path, capsys):
    """Two orientations per point cannot give a TCP: calibrate refuses, and assess says REFUSED too."""
    s = simulate.simulate_session(ur5, np.random.default_rng(0), points=2, orientations=12)
    ds = s.dataset.subset(np.concatenate([np.flatnonzero(s.dataset.group == g)[:2] for g in range(2)]))
    data = tmp_path / "d.csv"
    write_csv(data, ds, ur5.joint_names)
    assert main(["assess", "ur5", "--data", str(data)]) == 2
    said = capsys.readouterr().out
    assert main(["calibrate", "ur5", "--data", str(data), "--out", str(tmp_path / "c.urdf")]) == 2
    err = capsys.readouterr().err
    assert _words(said)[-1] == _words(err)[-1] == REFUSED
