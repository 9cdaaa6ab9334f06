"""The mistakes users make, judged against simulated truth: refused, repaired, or how wrong.

Each case edits a good simulated session (4 points × 12 orientations, 0.1 mm touch, 20 µrad
encoders) as a user would get it wrong, runs ``urdfcal calibrate`` on it (the command itself, in
process, writing real files), and loads the written URDF to measure its held-out tool-tip error
against the truth (500 random configurations, base aligned). Outcome per run:
- ``refused``: exit 2, no URDF (the first words of the message are counted);
- ``repaired``: exit 0 with the bad row(s) named in the report;
- ``ok``: exit 0, nothing flagged.
The targets (issue 11): no exit 0 with an arm worse than half the nominal error; repaired runs
within 1.3x of the clean fit (same session without the bad row, or with the right distance).

Usage: python scripts/mistakes.py [--seeds 3] [--arms ur5,panda] [--margins]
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

from urdfcal.cli.main import main as cli
from urdfcal.design import simulate
from urdfcal.fit.cost import ChainKinematics
from urdfcal.model import dh
from urdfcal.model.robot import load_robot


def _write(path: Path, labels, angles, names):
    lines = ["point," + ",".join(names)]
    lines += [f"{lab}," + ",".join(repr(float(v)) for v in row) for lab, row in zip(labels, angles)]
    path.write_text("\n".join(lines) + "\n")


def _cases(session, robot):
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
        for value in ("0", "-1", "nan", "inf", "1e-6", "0.01"):  # 0.01 mm: far too tight, the data widen it
            out.append((f"tolerance-xyz-mm {value}" + tag, labels, angles, dist, ["--tolerance-xyz-mm", value], [], dist))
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
    message = [l for l in err.getvalue().splitlines() if l.startswith("urdfcal: error")]
    report = json.loads(rep.read_text()) if rc == 0 else None
    return rc, out if rc == 0 else None, report, (message[0] if message else "")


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
                cases = [(*c, s) for c in _cases(s, robot)]
                for metres in (0.2, 0.03):
                    far = _mistouch(robot, 1000 + seed, metres)
                    fl = [far.dataset.labels[g] for g in far.dataset.group]
                    cases.append((f"mis-touch {metres * 1e3:.0f} mm", fl, far.dataset.angles, [], [], [int(far.mistouched[0])],
                                  [], far))
                clean_cache = {}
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
                                                ref_dist, ["--accept-weak"])
                        clean_cache[key] = _held_out(robot, urdf0, truth) if urdf0 else None
                    clean = clean_cache[key]
                    flagged = report["outliers"] if report else []
                    outcome = "refused" if rc != 0 else ("repaired" if flagged else "ok")
                    if source is not s:
                        nominal_err = simulate.held_out_error(
                            robot, simulate.dh_tips(dh.chain_from_robot(robot), dh.chain_from_robot(robot).params, truth.tcp),
                            truth, np.random.default_rng(7))["rms"]
                    rows[(arm, name)].append((outcome, err, nominal_err, clean, msg))
                    if rc == 0 and err > 0.5 * nominal_err:
                        failures.append(f"{arm} {name} seed {seed}: exit 0 with {err * 1e3:.3f} mm (nominal {nominal_err * 1e3:.3f})")
                    if outcome == "repaired" and clean and err > 1.3 * clean:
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
    print("targets violated:" if failures else "targets met: no exit 0 worse than half nominal; repaired within 1.3x clean")
    for f in failures:
        print("  " + f)
    raise SystemExit(1 if failures else 0)


if __name__ == "__main__":
    main()
