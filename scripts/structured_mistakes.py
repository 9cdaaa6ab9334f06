"""Structured user mistakes against the cross-validation, judged on simulated truth.

Commit e94b694 made the leave-one-point-out cross-validation (method step 14) read the robust
stage's row weights as precisions (row j's error variance sigma^2/w_j), so down-weighted rows count
less in its test. This battery looks for structured errors that the robust stage down-weights and
that might therefore now pass: simulated sessions (``simulate.simulate_session``, 0.1 mm touch,
20 urad encoders) edited as a user would get them wrong, every edited row re-solved by inverse
kinematics on the true arm (as ``bench_harness.another_tool`` does), arms ur5 and panda, with and
without one true known distance (p0-p1), several seeds. Cases:

1. ``moved N mm``: the fixture of one point (point ``seed % 4``) moved mid-point: the second half
   of its 12 rows touch a point N = 1, 2 or 5 mm away (random direction);
2. ``2 tools N mm``: points p2 and p3 touched with another tool whose tip is N = 5 or 20 mm from
   the true TCP (the same tool, random tool-frame direction);
3. ``K x N mm``: K = 2, 3 or 4 of the 12 rows of one point (point ``(seed + 1) % 4``) touched
   N = 0.5, 1 or 2 mm off it (random directions, one per row);
4. ``short K x 1 mm``: short sessions (2 points x 10 orientations, tilt <= 25 deg), K = 1 or 2 of
   the 20 rows 1 mm off;
5. ``clean 4x12``, ``clean 2x10``: the unedited session of each design.

Each session runs through ``urdfcal calibrate`` in process (written CSV, URDF and JSON report; the
verdict word from the report). The oracle is the same session without exactly the bad rows (case 2:
without p2 and p3; case 5: the session itself), run with ``--write-not-better`` so that it always writes.
Judged against the truth (held-out RMS tip error over 500 random configurations, base aligned,
``simulate.held_out_error`` on the written URDF), nominal = the nominal arm with the true tip:
- wrong claim: exit 0 and (GOOD with truth > 0.5x nominal, or truth > the report's
  ``predicted_workspace_bound_mm``, or truth > nominal);
- needless refusal: exit 2 where the oracle calibrates to < 0.5x nominal.

Prints a table per case and a final line with every wrong claim; ``--csv`` writes one row per
session (arm, case, seed, distance, exit, verdict, truth, bound, nominal, oracle, crossval).

Usage: python scripts/structured_mistakes.py [--seeds 3] [--arms ur5,panda] [--only moved] [--csv out.csv]
       python scripts/structured_mistakes.py --compare HEAD.csv BEFORE.csv   (paired differences)
Run against another checkout with PYTHONPATH=<checkout> (the script prints which urdfcal it ran).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from bench_harness import report_verdict_word

import urdfcal
from urdfcal.cli.main import main as cli
from urdfcal.design import simulate
from urdfcal.fit.cost import ChainKinematics
from urdfcal.model import dh
from urdfcal.model.robot import Robot, load_robot

TOUCH_SIGMA = 1e-4
ENCODER_SIGMA = 20e-6
SHORT = {"points": 2, "orientations": 10, "max_tilt": np.deg2rad(25.0)}


@dataclass
class Edited:
    """A session as the user recorded it: labels (N,), angles (N, n), and the indices of the rows
    the oracle leaves out (the mistaken ones)."""

    labels: list[str]
    angles: np.ndarray
    bad: list[int] = field(default_factory=list)


def resolve_rows(robot: Robot, session: simulate.Session, rows, targets: np.ndarray, tip: np.ndarray,
                 rng: np.random.Generator) -> Edited:
    """The session with ``rows`` re-solved by IK on the true arm: row k's tip ``tip`` (tool frame
    [m]) on ``targets[k]`` (base frame [m]) plus touch noise, same tool orientation as recorded,
    encoder noise added. Rows IK cannot reach are dropped (the returned ``bad`` indexes the rows
    kept)."""
    ds, truth = session.dataset, session.truth
    angles = ds.angles.copy()
    T_true = truth.tool_poses(robot, angles[list(rows)])
    keep = np.ones(len(ds.group), dtype=bool)
    for j, T, X in zip(rows, T_true, targets):
        target = np.eye(4)
        target[:3, :3] = T[:3, :3]
        target[:3, 3] = X + rng.normal(0.0, TOUCH_SIGMA, 3) - T[:3, :3] @ tip
        q = simulate.solve_ik(robot, truth.model, target, robot.configurations(angles[j])[0])
        if q is None:
            keep[j] = False
            continue
        angles[j] = simulate.angles_from_configurations(robot, q)[0] + (
            rng.normal(0.0, ENCODER_SIGMA, robot.n_joints) * ~robot.prismatic)
    labels = [ds.labels[g] for g in ds.group]
    new_index = np.cumsum(keep) - 1
    bad = sorted(int(new_index[j]) for j in rows if keep[j])
    return Edited([lab for lab, k in zip(labels, keep) if k], angles[keep], bad)


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def moved_fixture(robot, session, point, metres, rng) -> Edited:
    """Second half of ``point``'s rows touch a point ``metres`` away (random direction)."""
    rows = np.flatnonzero(session.dataset.group == point)
    late = rows[len(rows) // 2:]
    X = session.points[point] + metres * _unit(rng)
    return resolve_rows(robot, session, late, np.repeat(X[None], len(late), 0), session.truth.tcp, rng)


def two_tools(robot, session, points, metres, rng) -> Edited:
    """``points`` touched with another tool, its tip ``metres`` from the true TCP; the oracle drops
    those points whole."""
    tip = session.truth.tcp + metres * _unit(rng)
    rows = np.flatnonzero(np.isin(session.dataset.group, points))
    ed = resolve_rows(robot, session, rows, session.points[session.dataset.group[rows]], tip, rng)
    ed.bad = [i for i, lab in enumerate(ed.labels) if lab in {session.dataset.labels[g] for g in points}]
    return ed


def mistouches(robot, session, rows, metres, rng) -> Edited:
    """``rows`` touched ``metres`` off their points (one random direction per row)."""
    rows = np.asarray(sorted(rows))
    X = session.points[session.dataset.group[rows]] + metres * np.array([_unit(rng) for _ in rows])
    return resolve_rows(robot, session, rows, X, session.truth.tcp, rng)


def clean(session) -> Edited:
    ds = session.dataset
    return Edited([ds.labels[g] for g in ds.group], ds.angles.copy(), [])


def cases(robot, session, short, seed):
    """(case, variant, Edited) of one seed's two sessions (the 4 x 12 ``session``, the 2 x 10
    ``short``)."""
    out = [("clean 4x12", "", clean(session)), ("clean 2x10", "", clean(short))]
    for mm in (1.0, 2.0, 5.0):
        out.append(("moved fixture", f"{mm:g} mm", moved_fixture(
            robot, session, seed % 4, mm * 1e-3, np.random.default_rng([seed, 1, int(mm * 10)]))))
    for mm in (5.0, 20.0):
        out.append(("2 tools", f"{mm:g} mm", two_tools(
            robot, session, [2, 3], mm * 1e-3, np.random.default_rng([seed, 2, int(mm)]))))
    g = (seed + 1) % 4
    rows_g = np.flatnonzero(session.dataset.group == g)
    for k in (2, 3, 4):
        for mm in (0.5, 1.0, 2.0):
            rng = np.random.default_rng([seed, 3, k, int(mm * 10)])
            out.append(("mis-touches 1 pt", f"{k}x{mm:g} mm", mistouches(
                robot, session, rng.choice(rows_g, k, replace=False), mm * 1e-3, rng)))
    for k in (1, 2):
        rng = np.random.default_rng([seed, 4, k])
        out.append(("short mis-touch", f"{k}x1 mm", mistouches(
            robot, short, rng.choice(len(short.dataset.group), k, replace=False), 1e-3, rng)))
    return out


def _write(path: Path, labels, angles, names):
    lines = ["point," + ",".join(names)]
    lines += [f"{lab}," + ",".join(repr(float(v)) for v in row) for lab, row in zip(labels, angles)]
    path.write_text("\n".join(lines) + "\n")


def run(robot, folder: Path, stem: str, labels, angles, dist, extra=()):
    """``urdfcal calibrate`` in process: (exit status, URDF path or None, report dict or None,
    first error line)."""
    data, out, rep = folder / f"{stem}.csv", folder / f"{stem}.urdf", folder / f"{stem}.json"
    _write(data, labels, angles, robot.joint_names)
    for f in (out, rep):
        f.unlink(missing_ok=True)
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        rc = cli(["calibrate", robot.name, "--data", str(data), "--out", str(out), "--report", str(rep),
                  *dist, *extra])
    message = next((ln for ln in err.getvalue().splitlines() if ln.startswith("urdfcal: error")), "")
    report = json.loads(rep.read_text()) if rc == 0 and rep.exists() else None
    return rc, (out if rc == 0 and out.exists() else None), report, message.replace(str(data), "DATA.csv")


def held_out(robot, urdf: Path, truth) -> float:
    """Held-out RMS tip error [m] of the written URDF against the truth (base aligned)."""
    cal = load_robot(str(urdf), robot.base_frame, "tcp")
    chain = dh.chain_from_robot(cal)

    def tips(angles):
        return ChainKinematics(cal, chain, angles).tips(chain.params, np.zeros(3), jacobian=False)[0]

    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(7))["rms"]


def nominal_error(robot, truth) -> float:
    chain = dh.chain_from_robot(robot)
    return simulate.held_out_error(robot, simulate.dh_tips(chain, chain.params, truth.tcp), truth,
                                   np.random.default_rng(7))["rms"]


def _crossval_ratio(report) -> float:
    """Largest statistic / limit over the cross-validated points of a written report (nan if none)."""
    cv = (report or {}).get("crossval") or {}
    vals = [p["statistic"] / p["limit"] for p in cv.get("points", []) if p.get("limit")]
    return max(vals) if vals else float("nan")


def _name(r) -> str:
    return f"{r['arm']} {r['case']} {r['variant']}{' +D' if r['distance'] else ''} seed {r['seed']}".replace("  ", " ")


def _mm(v) -> str:
    return "none" if v is None or v == "" else f"{float(v) * 1e3:.3f}"


def compare(head: str, before: str) -> None:
    """Paired differences of two ``--csv`` files of the same sessions (same seeds and arms): every
    session whose exit status, verdict, wrong claim or needless refusal differs."""
    def load(path):
        with open(path) as f:
            return {(r["arm"], r["case"], r["variant"], r["seed"], r["distance"]): r for r in csv.DictReader(f)}

    a, b = load(head), load(before)
    keys = [k for k in a if k in b]
    print(f"{len(keys)} sessions in both; first = {head}, second = {before}")
    changed = [k for k in keys if any(a[k][f] != b[k][f] for f in ("rc", "verdict", "wrong", "needless"))]
    count = defaultdict(lambda: [0, 0, 0, 0, 0, 0])
    for k in keys:
        c = count[k[1]]
        c[0] += a[k]["wrong"] == "True"
        c[1] += b[k]["wrong"] == "True"
        c[2] += a[k]["needless"] == "True"
        c[3] += b[k]["needless"] == "True"
        c[4] += a[k]["rc"] == "0"
        c[5] += b[k]["rc"] == "0"
    print(f"{'case':<18} {'wrong 1st':>9} {'wrong 2nd':>9} {'needl 1st':>9} {'needl 2nd':>9} "
          f"{'written 1st':>11} {'written 2nd':>11}")
    for case, c in count.items():
        print(f"{case:<18} {c[0]:>9} {c[1]:>9} {c[2]:>9} {c[3]:>9} {c[4]:>11} {c[5]:>11}")
    print(f"{len(changed)} sessions differ (first -> second: verdict, truth mm, bound mm, oracle mm; wrong/needless):")
    for k in changed:
        x, y = a[k], b[k]
        t = [_mm(v["truth"]) if v["truth"] else "-" for v in (x, y)]
        print(f"  {_name(dict(arm=k[0], case=k[1], variant=k[2], seed=k[3], distance=k[4] == 'True'))}: "
              f"{x['verdict']} {t[0]} (bound {_mm(x['bound'])}{', WRONG ' + x['why'] if x['wrong'] == 'True' else ''}"
              f"{', needless' if x['needless'] == 'True' else ''}) -> {y['verdict']} {t[1]} (bound {_mm(y['bound'])}"
              f"{', WRONG ' + y['why'] if y['wrong'] == 'True' else ''}{', needless' if y['needless'] == 'True' else ''})"
              f"; oracle {_mm(x['oracle'])} / {_mm(y['oracle'])}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--arms", default="ur5,panda")
    ap.add_argument("--only", help="run only the cases whose name contains this text")
    ap.add_argument("--csv", help="write one row per session here")
    ap.add_argument("--compare", nargs=2, metavar=("FIRST.csv", "SECOND.csv"),
                    help="no runs: the paired differences of two --csv files of the same sessions")
    args = ap.parse_args()
    if args.compare:
        compare(*args.compare)
        return
    started = time.time()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for arm in args.arms.split(","):
            robot = load_robot(arm)
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                s = simulate.simulate_session(robot, np.random.default_rng(3000 + seed))
                sh = simulate.simulate_session(robot, np.random.default_rng(4000 + seed), **SHORT)
                nominal = {id(s): nominal_error(robot, s.truth), id(sh): nominal_error(robot, sh.truth)}
                todo = cases(robot, s, sh, seed)
                if args.only:
                    todo = [c for c in todo if args.only in c[0] + " " + c[1]]
                for case, variant, ed in todo:
                    source = sh if case.startswith(("clean 2x10", "short")) else s
                    nom = nominal[id(source)]
                    for with_d in (False, True):
                        dist = []
                        if with_d:
                            d = simulate.all_distances(source)[0]
                            dist = ["--distance", d.a, d.b, repr(d.metres)]
                        stem = f"{arm}-{seed}-{case}-{variant}-{with_d}".replace(" ", "_")
                        rc, urdf, report, msg = run(robot, folder, stem, ed.labels, ed.angles, dist)
                        truth = held_out(robot, urdf, source.truth) if urdf else None
                        keep = [i for i in range(len(ed.labels)) if i not in set(ed.bad)]
                        rc0, urdf0, _, _ = run(robot, folder, stem + "-oracle", [ed.labels[i] for i in keep],
                                               ed.angles[keep], dist, ["--write-not-better"])
                        oracle = held_out(robot, urdf0, source.truth) if urdf0 else None
                        word = report_verdict_word(report) if rc == 0 else "refused"
                        bound = (report or {}).get("predicted_workspace_bound_mm")
                        bound = None if bound is None else bound * 1e-3
                        why = [] if rc != 0 or truth is None else [
                            label for label, bad in (("GOOD>0.5x nominal", word == "GOOD" and truth > 0.5 * nom),
                                                     (">bound", bound is not None and truth > bound),
                                                     (">nominal", truth > nom)) if bad]
                        wrong = bool(why)
                        needless = rc != 0 and oracle is not None and oracle < 0.5 * nom
                        results.append(dict(arm=arm, case=case, variant=variant, seed=seed, distance=with_d,
                                            rc=rc, verdict=word, truth=truth, bound=bound, nominal=nom,
                                            oracle=oracle, bad_rows=len(ed.bad), crossval=_crossval_ratio(report),
                                            wrong=wrong, why="+".join(why), needless=needless,
                                            message=msg[15:120]))
    print(f"urdfcal from {Path(urdfcal.__file__).parent}; {len(results)} sessions, "
          f"seeds {args.first_seed}-{args.first_seed + args.seeds - 1}, {time.time() - started:.0f} s")
    by_case = defaultdict(list)
    for r in results:
        by_case[r["case"]].append(r)
    for case, rows in by_case.items():
        print(f"\n{case}: sessions; GOOD / WEAK written, refused (exit 2); wrong claims; needless refusals; "
              "held-out mm: mean written and mean oracle on the same sessions, mean nominal; max crossval S/limit")
        print(f"  {'arm':<6} {'variant':<10} {'D':<2} {'n':>3} {'GOOD':>4} {'WEAK':>4} {'ref':>4} {'wrong':>5} "
              f"{'needl':>5} {'written':>8} {'oracle':>8} {'nominal':>8} {'cv':>6}  refusal (first)")
        groups = defaultdict(list)
        for r in rows:
            groups[(r["arm"], r["variant"], r["distance"])].append(r)
        for (arm, variant, with_d), g in groups.items():
            w = [r for r in g if r["truth"] is not None]
            cv = [r["crossval"] for r in w if np.isfinite(r["crossval"])]
            msg = next((r["message"] for r in g if r["message"]), "")
            print(f"  {arm:<6} {variant:<10} {'+D' if with_d else '':<2} {len(g):>3} "
                  f"{sum(r['verdict'] == 'GOOD' for r in g):>4} {sum(r['verdict'] == 'WEAK' for r in g):>4} "
                  f"{sum(r['rc'] != 0 for r in g):>4} {sum(r['wrong'] for r in g):>5} {sum(r['needless'] for r in g):>5} "
                  f"{(np.mean([r['truth'] for r in w]) * 1e3 if w else float('nan')):8.3f} "
                  f"{(np.mean([r['oracle'] for r in w if r['oracle'] is not None]) * 1e3 if w else float('nan')):8.3f} "
                  f"{np.mean([r['nominal'] for r in g]) * 1e3:8.3f} {(max(cv) if cv else float('nan')):6.2f}  {msg[:60]}")
    wrong = [r for r in results if r["wrong"]]
    needless = [r for r in results if r["needless"]]
    print(f"\ntotal: {len(results)} sessions, {sum(r['rc'] == 0 for r in results)} written, "
          f"{len(wrong)} wrong claims, {len(needless)} needless refusals")
    print("needless refusals (exit 2, the oracle < 0.5x nominal):")
    for r in needless:
        print(f"  {_name(r)}: oracle {r['oracle'] * 1e3:.3f} mm, nominal {r['nominal'] * 1e3:.3f} ({r['message'][:60]})")
    print(f"wrong claims ({len(wrong)}): " + ("; ".join(
        f"{_name(r)} truth {r['truth'] * 1e3:.3f} mm bound {_mm(r['bound'])} nominal {r['nominal'] * 1e3:.3f} "
        f"{r['verdict']} ({r['why']})" for r in wrong) or "none"))
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            wr = csv.DictWriter(f, fieldnames=list(results[0]))
            wr.writeheader()
            wr.writerows(results)


if __name__ == "__main__":
    main()
