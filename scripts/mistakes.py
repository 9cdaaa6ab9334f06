"""The mistakes users make, judged against simulated truth: refused, repaired, or how wrong.

Each case edits a good simulated session (4 points × 12 orientations, 0.1 mm touch, 20 µrad
encoders) as a user would get it wrong, runs ``urdfcal calibrate`` on it (the command itself, in
process, writing real files), and loads the written URDF to measure its held-out tool-tip error
against the truth (500 random configurations, base aligned). Outcome per run:
- ``refused``: exit 2, no URDF (the first words of the message are counted);
- ``repaired``: exit 0 with the bad row(s) named in the report, or a point dropped (the report
  counts fewer points than the data);
- ``ok``: exit 0, nothing flagged;
- ``named``: exit 0 with a WEAK verdict whose notes flag the known distance the mistake is in
  (beyond ``checks.DISTANCE_Z_WARN`` of the arm's own scale, below the refusal limit);
a written result whose verdict is WEAK (written once the CLI has three outcomes) adds `` WEAK``.
Cases include "another tool N mm": fixed point p3 recorded with another tool whose tip is N mm
(5, 20, 40) from the true TCP, every one of its rows re-solved by IK on the true arm (see
scripts/bench_harness.py ``another_tool``; arms with 6+ joints); its clean reference is the same
session without p3.
The targets (issues 11, 23): no exit 0 with an arm worse than half the nominal error for a case
with a mistake in it (a clean case — ``clean``, ``label whitespace``, an accepted tolerance —
written as WEAK needs only to beat nominal; a ``named`` one — a slip too small to refuse without
refusing correct distances too, issue 23 — must be better than nominal and within its own 'up to'
figure, as WEAK claims); repaired runs within 1.3x of the clean fit (same
session without the bad row, or with the right distance). Tolerance flags and verdict words are
read through bench_harness (``--prior-length-mm`` today, ``--tolerance-xyz-mm`` after issue 23).
Issue 23's target for another tool wants >= 64 such sessions: ``--seeds 6`` gives 72 (2 arms x
6 seeds x 3 offsets x with/without a distance).

Usage: python scripts/mistakes.py [--seeds 3] [--arms ur5,panda] [--only 'another tool'] [--margins]
(--margins prints the screening statistic of clean sessions: largest tip distance / robust scale.)
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np
from bench_harness import another_tool, report_verdict_word, tolerance_flag

from urdfcal.cli.main import main as cli
from urdfcal.design import simulate
from urdfcal.fit import checks
from urdfcal.fit.cost import ChainKinematics
from urdfcal.model import dh
from urdfcal.model.robot import load_robot


def _write(path: Path, labels, angles, names):
    lines = ["point," + ",".join(names)]
    lines += [f"{lab}," + ",".join(repr(float(v)) for v in row) for lab, row in zip(labels, angles)]
    path.write_text("\n".join(lines) + "\n")


ANOTHER_TOOL_MM = (5.0, 20.0, 40.0)
CLEAN_DATA = ("clean", "label whitespace")
"""Case names (prefixes) whose data hold no mistake: a WEAK result written for them needs only to
beat nominal (the tolerance cases are added by :func:`_cases`)."""


def _cases(session, robot, seed=0):
    """(name, labels, angles, distance args, extra args, rows to drop for the clean reference,
    distance for the clean reference) — the right data for the clean reference."""
    ds = session.dataset
    labels = [ds.labels[g] for g in ds.group]
    angles = ds.angles.copy()
    d = simulate.all_distances(session)[0]
    true_d = ["--distance", d.a, d.b, repr(d.metres)]
    out = []
    for with_d in (False, True):
        dist = true_d if with_d else []
        tag = " +D" if with_d else ""
        out.append(("clean" + tag, labels, angles, dist, [], [], dist))
        swapped = list(labels)
        swapped[4] = "p1"  # CSV line 6: a p0 row labelled p1
        out.append(("wrong label" + tag, swapped, angles, dist, [], [4], dist))
        glitch = angles.copy()
        glitch[17, 1] += 0.5  # one joint of one row off by 0.5 rad (dropped encoder packet)
        out.append(("encoder glitch" + tag, labels, glitch, dist, [], [17], dist))
        small = angles.copy()
        small[17, 4] += 0.05  # a small glitch on a wrist joint: millimetres at the tip
        out.append(("glitch 0.05 rad wrist" + tag, labels, small, dist, [], [17], dist))
        spaced = list(labels)
        spaced[7] = "p0 "
        out.append(("label whitespace" + tag, spaced, angles, dist, [], [], dist))
        flag = tolerance_flag("translation")
        for value in ("0", "-1", "nan", "inf", "1e-6", "0.01"):  # 0.01 mm: far too tight, the data widen it
            out.append((f"{flag[2:]} {value}" + tag, labels, angles, dist, [flag, value], [], dist))
        if robot.n_joints >= 6:
            p3 = list(np.flatnonzero(ds.group == 3))
            for mm in ANOTHER_TOOL_MM:
                other, _ = another_tool(robot, session, 3, mm * 1e-3, np.random.default_rng([seed, int(mm), with_d]))
                out.append((f"another tool {mm:.0f} mm" + tag, [other.labels[g] for g in other.group], other.angles,
                            dist, [], p3, dist))
    for name, metres in (("distance in mm", d.metres * 1000), ("distance 1e9", 1e9), ("distance 1e-300", 1e-300),
                         ("distance 1% off", d.metres * 1.01), ("distance 10 mm off", d.metres + 0.010)):
        out.append((name, labels, angles, ["--distance", d.a, d.b, repr(metres)], [], [], true_d))
    twin = list(labels)
    for j in np.flatnonzero(ds.group == 2)[::2]:
        twin[j] = "p2b"  # one physical point under two labels, with a tiny distance
    out.append(("coincident labels", twin, angles, ["--distance", "p2", "p2b", "0.0001"], [], [], []))
    return out


def _mistouch(robot, seed, metres):
    return simulate.simulate_session(robot, np.random.default_rng(seed), mistouches=1, mistouch_distance=metres)


def _held_out(robot, urdf: Path, truth, tcp_frame="tcp"):
    cal = load_robot(str(urdf), robot.base_frame, tcp_frame)
    chain = dh.chain_from_robot(cal)

    def tips(angles):
        return ChainKinematics(cal, chain, angles).tips(chain.params, np.zeros(3), jacobian=False)[0]

    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(7))["rms"]


def _run(robot, folder: Path, name, labels, angles, dist, extra):
    data = folder / f"{abs(hash(name))}.csv"
    _write(data, labels, angles, robot.joint_names)
    out, rep = folder / f"{abs(hash(name))}.urdf", folder / f"{abs(hash(name))}.json"
    for f in (out, rep):
        f.unlink(missing_ok=True)
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        rc = cli(["calibrate", robot.name, "--data", str(data), "--out", str(out), "--report", str(rep), *dist, *extra])
    message = [ln for ln in err.getvalue().splitlines() if ln.startswith("urdfcal: error")]
    report = json.loads(rep.read_text()) if rc == 0 else None
    first = message[0].replace(str(data), "DATA.csv") if message else ""  # the temporary path says nothing
    return rc, out if rc == 0 else None, report, first


def margins(arms, seeds):
    from urdfcal.fit.screen import screen_rows

    print("screening statistic on clean sessions at nominal (largest tip distance / robust scale; flagged above 10)")
    for name in arms:
        robot = load_robot(name)
        chain = dh.chain_from_robot(robot)
        for scale in (1.0, 5.0):
            worst = 0.0
            for seed in range(seeds):
                s = simulate.simulate_session(robot, np.random.default_rng(100 + seed), error_scale=scale)
                T = ChainKinematics(robot, chain, s.dataset.angles).tool_poses(chain.params)
                sc = screen_rows(T, s.dataset.group, s.dataset.n_points)
                worst = max(worst, float(sc.distances.max() / sc.scale))
            print(f"  {name:<13} errors x{scale:g}: {worst:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--arms", default="ur5,panda")
    ap.add_argument("--margins", action="store_true")
    ap.add_argument("--only", help="run only the cases whose name contains this text (e.g. 'another tool')")
    args = ap.parse_args()
    arms = args.arms.split(",")
    if args.margins:
        margins(arms, args.seeds)
        return
    rows = defaultdict(list)
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for arm in arms:
            robot = load_robot(arm)
            for seed in range(args.seeds):
                s = simulate.simulate_session(robot, np.random.default_rng(1000 + seed))
                nominal_err = simulate.held_out_error(
                    robot, simulate.dh_tips(dh.chain_from_robot(robot), dh.chain_from_robot(robot).params, s.truth.tcp),
                    s.truth, np.random.default_rng(7))["rms"]
                cases = [(*c, s) for c in _cases(s, robot, seed)]
                for metres in (0.2, 0.03):
                    far = _mistouch(robot, 1000 + seed, metres)
                    fl = [far.dataset.labels[g] for g in far.dataset.group]
                    cases.append((f"mis-touch {metres * 1e3:.0f} mm", fl, far.dataset.angles, [], [], [int(far.mistouched[0])],
                                  [], far))
                clean_cache = {}
                if args.only:
                    cases = [c for c in cases if args.only in c[0]]
                for name, labels, angles, dist, extra, drop, ref_dist, source in cases:
                    rc, urdf, report, msg = _run(robot, folder, name, labels, angles, dist, extra)
                    truth = source.truth
                    err = _held_out(robot, urdf, truth) if urdf else None
                    key = (id(source), tuple(drop), tuple(ref_dist))
                    if key not in clean_cache:
                        keep = [i for i in range(len(labels)) if i not in drop]
                        src_labels = [source.dataset.labels[g] for g in source.dataset.group]
                        src_angles = source.dataset.angles
                        rc0, urdf0, _, _ = _run(robot, folder, f"ref{key}", [src_labels[i] for i in keep], src_angles[keep],
                                                ref_dist, ["--write-not-better"])
                        clean_cache[key] = _held_out(robot, urdf0, truth) if urdf0 else None
                    clean = clean_cache[key]
                    points = len({lab.strip() for lab in labels})
                    flagged = bool(report.get("outliers") or report.get("points", points) < points) if report else False
                    word = report_verdict_word(report)
                    # a known distance flagged in the notes (|z| > DISTANCE_Z_WARN) of a WEAK result: the
                    # mistake is named to the user, and the 'up to' figure carries what it may cost
                    named = bool(report) and word == "WEAK" and any(
                        abs(d["z"]) > checks.DISTANCE_Z_WARN for d in report.get("distance_tests", []))
                    outcome = "refused" if rc != 0 else ("named" if named else "repaired" if flagged else "ok") + (
                        " WEAK" if word == "WEAK" else "")
                    if source is not s:
                        nominal_err = simulate.held_out_error(
                            robot, simulate.dh_tips(dh.chain_from_robot(robot), dh.chain_from_robot(robot).params, truth.tcp),
                            truth, np.random.default_rng(7))["rms"]
                    rows[(arm, name)].append((outcome, err, nominal_err, clean, msg))
                    clean_data = name.startswith(CLEAN_DATA) or (name.startswith(tolerance_flag("translation")[2:])
                                                                 and rc == 0)
                    limit = 1.0 if clean_data and word == "WEAK" else 0.5
                    if named:  # WEAK's own claim: better than nominal, and within its 'up to' figure
                        bound = report["predicted_workspace_bound_mm"] * 1e-3
                        if err > min(bound, nominal_err):
                            failures.append(f"{arm} {name} seed {seed}: named WEAK with {err * 1e3:.3f} mm beyond "
                                            f"its bound {bound * 1e3:.3f} or nominal {nominal_err * 1e3:.3f}")
                    elif rc == 0 and err > limit * nominal_err:
                        failures.append(f"{arm} {name} seed {seed}: exit 0 ({word}) with {err * 1e3:.3f} mm "
                                        f"(nominal {nominal_err * 1e3:.3f}, limit {limit:g}x)")
                    if outcome.startswith("repaired") and clean and err > 1.3 * clean:
                        failures.append(f"{arm} {name} seed {seed}: repaired to {err * 1e3:.3f} mm, clean {clean * 1e3:.3f}")
    print(f"mistakes on simulated sessions ({args.seeds} seeds each): outcome counts; held-out RMS mm when a URDF was written")
    print(f"{'arm':<6} {'case':<26} {'outcome':<22} {'written mm':>10} {'nominal':>8} {'clean':>8}  message (first)")
    for (arm, name), runs in rows.items():
        counts = defaultdict(int)
        for o, *_ in runs:
            counts[o] += 1
        errs = [e for _, e, *_ in runs if e is not None]
        cleans = [c for *_, c, _ in runs if c is not None]
        msg = next((m for *_, m in runs if m), "")
        print(f"{arm:<6} {name:<26} {', '.join(f'{k} {v}' for k, v in sorted(counts.items())):<22} "
              f"{(np.mean(errs) * 1e3 if errs else float('nan')):10.3f} {np.mean([r[2] for r in runs]) * 1e3:8.3f} "
              f"{(np.mean(cleans) * 1e3 if cleans else float('nan')):8.3f}  {msg[15:110]}")
    other = [r for (arm, name), runs in rows.items() if name.startswith("another tool") for r in runs]
    if other:
        bad = sum(1 for o, e, nom, *_ in other if e is not None and e > 0.5 * nom)
        print(f"another tool (5-40 mm on one point): {len(other)} sessions, {sum(e is not None for _, e, *_ in other)} "
              f"written, {bad} written worse than 0.5x nominal (target 0 over >= 64 sessions)")
    print("targets violated:" if failures else "targets met: no exit 0 worse than half nominal (a named WEAK: within its "
          "bound and better than nominal); repaired within 1.3x clean")
    for f in failures:
        print("  " + f)
    raise SystemExit(1 if failures else 0)


if __name__ == "__main__":
    main()
