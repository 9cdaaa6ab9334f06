"""Same numbers: a regression check for changes that must not change any result (speed work).

Builds a fixed set of sessions once — simulated ur5, panda, kinova and z1 sessions (4 × 12 and
2 × 10; no, one and two known distances; seeds 0 and 1), a few with mis-touches
(``simulate_session(..., mistouches=...)``), heavy-tailed touches (Student-t, ν = 3), arms 5× the
stated tolerances off, rows the screening leaves out (an 8 cm mis-touch, swapped labels), a slipped distance and a too short session (refused), a point touched with another tool (the cross-validation drops it), joint
compliance considered, and the two shipped real Panda recordings — and calibrates each. Saved per
session: the whole JSON report (every fitted number, std, covariance, prediction, bound, nominal
reference, verdict word and text, notes, rejections, robust weights), the printed summary lines,
the DH parameters and TCP, the solve history, or calibrate's refusal.

``--save FILE`` writes the sessions (their angles, labels and distances, so that a later run
calibrates exactly the same rows whatever the simulator does) and the results; ``--compare FILE``
calibrates the saved sessions again and compares: numbers within ``--rtol`` (default 1e-9)
relative to the largest magnitude of their list (a scalar: to itself), strings, words and notes
exactly. Exit status 1 on any difference; the largest relative difference seen is printed.

``--warm`` loads each arm once and calibrates every session twice with that robot object, so
that what calibrate keeps between calibrations of one robot is compared too.

Usage: python scripts/same_numbers.py --save /tmp/baseline.json [--arms ur5,panda,kinova,z1]
       python scripts/same_numbers.py --compare /tmp/baseline.json [--rtol 1e-9] [--warm]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from urdfcal.errors import CalibrationError, DataError
from urdfcal.fit.calibration import calibrate
from urdfcal.fit.report import build_report, summary_lines
from urdfcal.model.robot import load_robot
from urdfcal.session.data import Dataset, Distance

ARMS = ("ur5", "panda", "kinova", "z1")


def _cases(arms=ARMS) -> list[dict]:
    """The session recipes: name, arm, simulate_session keywords, distances, calibrate keywords
    (the plain designs on ``arms``, the special cases on the four default arms)."""
    cases = []
    for arm in arms:
        for seed in (0, 1):
            for pairs in ((), (("p0", "p1"),), (("p0", "p1"), ("p1", "p2"))):
                cases.append(dict(arm=arm, seed=seed, sim=dict(points=4, orientations=12), pairs=pairs))
            for pairs in ((), (("p0", "p1"),)):
                cases.append(dict(arm=arm, seed=seed, sim=dict(points=2, orientations=10), pairs=pairs))
    one = (("p0", "p1"),)
    cases += [
        dict(arm="ur5", seed=2, sim=dict(mistouches=2), pairs=one),
        dict(arm="panda", seed=3, sim=dict(mistouches=3), pairs=(("p0", "p1"), ("p1", "p2"))),
        dict(arm="kinova", seed=4, sim=dict(mistouches=2, mistouch_distance=2e-2), pairs=()),
        dict(arm="z1", seed=5, sim=dict(points=2, orientations=10, mistouches=1), pairs=one),
        dict(arm="panda", seed=6, sim=dict(noise_df=3.0), pairs=one),
        dict(arm="ur5", seed=7, sim=dict(noise_df=3.0, mistouches=1), pairs=()),
        dict(arm="ur5", seed=8, sim=dict(error_scale=5.0), pairs=one),
        dict(arm="panda", seed=9, sim=dict(error_scale=5.0), pairs=()),
        dict(arm="panda", seed=10, sim=dict(), pairs=one, calibrate=dict(compliance=True)),
        dict(arm="ur5", seed=11, sim=dict(), pairs=one, another_tool=(2, 5e-3)),
        dict(arm="panda", seed=12, sim=dict(), pairs=(("p0", "p1"), ("p1", "p2")), another_tool=(3, 5e-3)),
        dict(arm="ur5", seed=13, sim=dict(), pairs=one, calibrate=dict(cross_validate=False)),
        dict(arm="ur5", seed=14, sim=dict(), pairs=one, prior=dict(enabled=False)),
        dict(arm="panda", seed=15, sim=dict(), pairs=(), prior=dict(adaptive=False)),
        dict(arm="ur5", seed=16, sim=dict(), pairs=one, slip=1.02),  # a distance the data contradict: refused
        dict(arm="z1", seed=17, sim=dict(points=2, orientations=4), pairs=()),  # too few rows: refused
        dict(arm="ur5", seed=18, sim=dict(mistouches=1, mistouch_distance=0.08), pairs=one),  # screened out
        dict(arm="panda", seed=19, sim=dict(), pairs=one, swap=(3, 30)),  # two rows' labels swapped: screened
        dict(arm="kinova", seed=20, sim=dict(mistouches=2, mistouch_distance=0.05), pairs=(("p0", "p1"), ("p1", "p2"))),
    ]
    for c in cases:
        c["name"] = (f"{c['arm']}-s{c['seed']}-" + "-".join(f"{k}={v}" for k, v in sorted(c["sim"].items()))
                     + "-d" + "".join(a + b for a, b in c["pairs"])
                     + ("-" + "-".join(f"{k}={v}" for k, v in c.get("calibrate", {}).items()) if "calibrate" in c else "")
                     + ("-prior" + "-".join(f"{k}={v}" for k, v in c["prior"].items()) if "prior" in c else "")
                     + (f"-tool{c['another_tool']}" if "another_tool" in c else "")
                     + (f"-slip{c['slip']}" if "slip" in c else "")
                     + (f"-swap{c['swap']}" if "swap" in c else ""))
    return cases


def _build_sessions(arms=ARMS) -> list[dict]:
    """Each case's dataset as plain data (angles, labels, distances), simulated once."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench_harness
    from urdfcal.design import simulate

    out = []
    for c in _cases(arms):
        robot = load_robot(c["arm"])
        rng = np.random.default_rng(c["seed"])
        s = simulate.simulate_session(robot, rng, **c["sim"])
        true = {(d.a, d.b): d.metres for d in simulate.all_distances(s)}
        ds = s.dataset.with_distances([Distance(a, b, true[(a, b)] * c.get("slip", 1.0)) for a, b in c["pairs"]])
        if "another_tool" in c:
            from bench_harness import another_tool

            ds, _ = another_tool(robot, replace(s, dataset=ds), c["another_tool"][0], c["another_tool"][1], rng)
        labels = [ds.labels[g] for g in ds.group]
        if "swap" in c:
            a, b = c["swap"]
            labels[a], labels[b] = labels[b], labels[a]
        out.append({**c, "angles": ds.angles.tolist(), "labels": labels,
                    "distances": [[d.a, d.b, d.metres] for d in ds.distances]})
    from urdfcal.fit import realdata

    robot = load_robot("panda")
    for rec in realdata.RECORDINGS:
        ds = realdata.read_placements(rec.train, rec.folder)
        out.append(dict(name=f"real-{rec.name}", arm="panda", angles=ds.angles.tolist(),
                        labels=[ds.labels[g] for g in ds.group], lines=ds.lines.tolist(),
                        distances=[[d.a, d.b, d.metres] for d in ds.distances]))
    return out


_ROBOTS: dict = {}


def _run(session: dict, warm: bool = False) -> dict:
    """Calibrate one saved session: its report, summary, model and history, or the refusal.
    ``warm``: with the robot object of the earlier sessions of its arm (what calibrate keeps
    between calibrations of one robot is then in play), else a freshly loaded one."""
    from urdfcal.fit.calibration import Prior

    if warm and session["arm"] not in _ROBOTS:
        _ROBOTS[session["arm"]] = load_robot(session["arm"])
    robot = _ROBOTS[session["arm"]] if warm else load_robot(session["arm"])
    ds = Dataset.from_arrays(np.array(session["angles"]), session["labels"],
                             [Distance(a, b, m) for a, b, m in session["distances"]], lines=session.get("lines"))
    try:
        result = calibrate(robot, ds, prior=Prior(**session.get("prior", {})), **session.get("calibrate", {}))
    except (CalibrationError, DataError) as exc:
        return {"refused": f"{type(exc).__name__}: {exc}"}
    report = build_report(robot, ds, result)
    return {"report": report, "summary": summary_lines(report), "params": result.model.params.tolist(),
            "tcp": result.model.tcp.tolist(), "history": [list(h) for h in result.solve.history],
            "solve_x": result.solve.x.tolist(), "tip_std": result.uncertainty.std.tolist()}


class _Diff:
    def __init__(self, rtol: float):
        self.rtol, self.worst, self.problems = rtol, 0.0, []

    def compare(self, a, b, path: str, scale: float | None = None) -> None:
        if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None or isinstance(a, str):
            if a != b:
                self.problems.append(f"{path}: {a!r} != {b!r}")
            return
        if isinstance(a, (int, float)) and isinstance(b, (int, float)):
            if isinstance(a, int) and isinstance(b, int):
                if a != b:
                    self.problems.append(f"{path}: {a} != {b}")
                return
            fa, fb = float(a), float(b)
            if math.isnan(fa) or math.isnan(fb) or math.isinf(fa) or math.isinf(fb):
                if not (fa == fb or (math.isnan(fa) and math.isnan(fb))):
                    self.problems.append(f"{path}: {a!r} != {b!r}")
                return
            ref = max(abs(fa), abs(fb)) if scale is None else scale
            rel = abs(fa - fb) / ref if ref > 0 else abs(fa - fb)
            self.worst = max(self.worst, rel)
            if rel > self.rtol:
                self.problems.append(f"{path}: {a!r} != {b!r} (relative {rel:.2e})")
            return
        if isinstance(a, list) and isinstance(b, list):
            if len(a) != len(b):
                self.problems.append(f"{path}: length {len(a)} != {len(b)}")
                return
            inner = None
            if _numeric(a) and _numeric(b):  # a vector or matrix: its entries at the scale of its largest
                flat = _numbers(a) + _numbers(b)
                inner = max((abs(v) for v in flat), default=0.0)
            for i, (x, y) in enumerate(zip(a, b)):
                self.compare(x, y, f"{path}[{i}]", inner)
            return
        if isinstance(a, dict) and isinstance(b, dict):
            if set(a) != set(b):
                self.problems.append(f"{path}: keys {sorted(set(a) ^ set(b))} differ")
                return
            for k in a:
                self.compare(a[k], b[k], f"{path}.{k}")
            return
        if type(a) is not type(b):
            self.problems.append(f"{path}: {type(a).__name__} != {type(b).__name__}")


def _numeric(v) -> bool:
    """A number, or a (nested) list of numbers only."""
    if isinstance(v, bool) or v is None:
        return False
    if isinstance(v, (int, float)):
        return True
    return isinstance(v, list) and all(_numeric(x) for x in v)


def _numbers(v) -> list[float]:
    """Every finite float of a nested list (the magnitude a list's entries are compared at)."""
    if isinstance(v, bool):
        return []
    if isinstance(v, (int, float)):
        return [float(v)] if math.isfinite(v) else []
    if isinstance(v, list):
        return [x for item in v for x in _numbers(item)]
    return []


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--save", help="simulate the sessions, calibrate them and write sessions and results here")
    group.add_argument("--compare", help="calibrate the sessions saved here again and compare with its results")
    ap.add_argument("--rtol", type=float, default=1e-9)
    ap.add_argument("--arms", default=",".join(ARMS), help="with --save: the arms of the plain designs")
    ap.add_argument("--only", default="", help="with --compare: only the sessions whose name contains this")
    ap.add_argument("--warm", action="store_true",
                    help="with --compare: one robot object per arm, each session calibrated twice (both compared)")
    args = ap.parse_args()
    if args.save:
        sessions = _build_sessions(tuple(args.arms.split(",")))
        t0 = time.perf_counter()
        for s in sessions:
            s["result"] = _run(s)
        with open(args.save, "w") as f:
            json.dump({"sessions": sessions}, f)
        words = [s["result"].get("report", {}).get("verdict", {}).get("outcome", "REFUSED") for s in sessions]
        print(f"{len(sessions)} sessions saved to {args.save} ({time.perf_counter() - t0:.1f} s to calibrate): "
              + ", ".join(f"{w} {words.count(w)}" for w in sorted(set(words))))
        return
    with open(args.compare) as f:
        sessions = [s for s in json.load(f)["sessions"] if args.only in s["name"]]
    diff = _Diff(args.rtol)
    t0 = time.perf_counter()
    for s in sessions:
        for round_ in range(2 if args.warm else 1):
            now = json.loads(json.dumps(_run(s, warm=args.warm)))
            diff.compare(s["result"], now, s["name"] + (f" (round {round_ + 1})" if args.warm else ""))
    elapsed = time.perf_counter() - t0
    for p in diff.problems[:40]:
        print(p)
    if len(diff.problems) > 40:
        print(f"... and {len(diff.problems) - 40} more")
    print(f"{len(sessions)} sessions, {len(diff.problems)} difference(s); largest relative difference "
          f"{diff.worst:.2e} (rtol {args.rtol:g}); {elapsed:.1f} s")
    sys.exit(1 if diff.problems else 0)


if __name__ == "__main__":
    main()
