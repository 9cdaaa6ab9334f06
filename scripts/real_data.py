"""Held-out evaluation on the real Franka Panda socket recordings shipped in urdfcal/data.

Every split of ``urdfcal.fit.realdata.RECORDINGS`` (panda_2: train on front_center + front_left,
seven placements held out; panda_7: train on front, judge on right) is calibrated on its training
placements, then every held-out placement is scored: consistency (mean over its two sockets of the
RMS distance of the computed ball centres to the socket mean, mm) and distortion (|distance between
the socket means - 0.050 m|, mm), averaged over the held-out placements. Columns:

- urdfcal: ``calibrate(robot, train)`` as shipped;
- no robust: the same with ``reject_outliers=False`` (no screening, no robust weights);
- plain LSQ: ``realdata.plain_joint_origin_fit`` (6 parameters per joint origin + zero offsets +
  tip, Gauss-Newton, no prior, no robust weights; what the dataset authors' tool does);
- ratio: urdfcal's consistency over plain LSQ's (the target: never above 1.02);
- floor: each held-out placement calibrated on itself (plain LSQ, and urdfcal), scored on itself:
  the best a model can do there (optimistic: the fit absorbs some of the noise);
- all placements: urdfcal trained on every placement of the recording, the held-out ones included,
  scored on the held-out ones: the best one geometric model of the arm does on them (optimistic as
  the floor; above it by the error that differs from placement to placement, which no single model
  carries; scripts/real_limit.py takes panda_2's limits further);
- published: the dataset authors' own held-out figures on that split.

Below the table: the rows urdfcal down-weighted as mis-touches (weight < 0.1, by CSV line) and its
notes on the robust stage. --per-placement prints each held-out placement; --compliance adds a
column for ``calibrate(..., compliance=True)``; --train a,b runs panda_2 on another split, with
--data DIR another recording.

Usage: python scripts/real_data.py [--per-placement] [--compliance] [--no-floor (and no all-placements column)] [[--data DIR] --train a,b]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from urdfcal.errors import CalibrationError, DataError
from urdfcal.fit import realdata
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot

MISTOUCH = 0.1
"""A row urdfcal weighs below this is listed as a mis-touch under the table."""


def _mean(rows, column):
    return (float(np.mean([r.consistency[column] for r in rows])) * 1e3,
            float(np.mean([r.distortion[column] for r in rows])) * 1e3)


def _floors(robot, rec: realdata.Recording) -> dict[str, list[float]]:
    """Each held-out placement calibrated on itself and scored on itself (consistency, m), by
    plain LSQ and by urdfcal (nan where urdfcal refuses the placement alone)."""
    plain, own = [], []
    for name in rec.held_out:
        ds = realdata.read_placements([name], rec.folder)
        fit = realdata.plain_joint_origin_fit(robot, ds)
        plain.append(realdata.held_out({"p": fit.tips}, [name], rec.folder)[0].consistency["p"])
        try:
            result = calibrate(robot, ds)
            own.append(realdata.held_out({"u": result.model.tips}, [name], rec.folder)[0].consistency["u"])
        except (CalibrationError, DataError):
            own.append(float("nan"))
    return {"plain": plain, "urdfcal": own}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, help="another recording (placement folders of hole_0/hole_1.csv)")
    ap.add_argument("--train", help="its training placements, comma-separated")
    ap.add_argument("--per-placement", action="store_true")
    ap.add_argument("--compliance", action="store_true")
    ap.add_argument("--no-floor", action="store_true", help="skip the self-calibrated floors (faster)")
    args = ap.parse_args()
    robot = load_robot("panda")
    recordings = list(realdata.RECORDINGS)
    if args.data is not None or args.train:
        if not args.train:
            ap.error("--data needs --train")
        folder = realdata.DATA_DIR if args.data is None else args.data
        recordings = [realdata.Recording(folder.name, folder, tuple(args.train.split(",")))]

    columns = ["urdfcal", "no robust", "plain LSQ"] + (["+compliance"] if args.compliance else [])
    columns += [] if args.no_floor else ["all placements"]
    lines, details, per_placement = [], [], []
    for rec in recordings:
        train = realdata.read_placements(rec.train, rec.folder)
        t0 = time.perf_counter()
        result = calibrate(robot, train)
        wall = time.perf_counter() - t0
        models = {"urdfcal": result.model.tips,
                  "no robust": calibrate(robot, train, reject_outliers=False).model.tips,
                  "plain LSQ": realdata.plain_joint_origin_fit(robot, train).tips}
        if args.compliance:
            models["+compliance"] = calibrate(robot, train, compliance=True).model.tips
        if not args.no_floor:
            every = realdata.read_placements(realdata.placements(rec.folder), rec.folder)
            models["all placements"] = calibrate(robot, every).model.tips
        rows = realdata.held_out(models, rec.held_out, rec.folder)
        means = {c: _mean(rows, c) for c in columns}
        floor = None if args.no_floor else _floors(robot, rec)
        lines.append((rec, train, means, floor))
        robust = result.robust
        low = [] if robust is None else np.flatnonzero(robust.weights < MISTOUCH)
        ds = result.dataset
        named = ", ".join(f"{ds.labels[ds.group[j]]} line {ds.lines[j]} ({robust.distances[j] * 1e3:.2f} mm, "
                          f"weight {robust.weights[j]:.2f})" for j in low) or "none"
        rejected = ", ".join(f"{r.point} line {r.line} ({r.stage})" for r in result.rejections) or "none"
        notes = [n for n in result.quality.notes if n.startswith("robust weights")]
        details.append(f"{rec.name}: verdict {result.quality.outcome or '?'}; "
                       f"mis-touches (weight < {MISTOUCH}): {named}; rows left out: {rejected}; "
                       f"calibration {wall:.2f} s" + "".join(f"\n  note: {n}" for n in notes))
        per_placement.append((rec, rows, floor))

    head = f"{'recording (train: rows -> held out)':<50}" + "".join(f"{c:>16}" for c in columns)
    head += f"{'ratio':>7}{'floor plain':>13}{'floor urdfcal':>15}{'published':>15}"
    print("held-out consistency / distortion, mm (mean over the held-out placements)")
    print(head)
    for rec, train, means, floor in lines:
        split = f"{rec.name} ({'+'.join(rec.train)}: {train.n_samples} rows -> {len(rec.held_out)})"
        text = f"{split:<50}" + "".join(f"{means[c][0]:>8.3f} /{means[c][1]:>6.3f}" for c in columns)
        text += f"{means['urdfcal'][0] / means['plain LSQ'][0]:>7.2f}"
        text += (f"{np.mean(floor['plain']) * 1e3:>13.3f}{np.mean(floor['urdfcal']) * 1e3:>15.3f}" if floor
                 else f"{'-':>13}{'-':>15}")
        pub = rec.published
        text += f"{pub[0] * 1e3:>8.3f} /{pub[1] * 1e3:>5.3f}" if pub else f"{'-':>15}"
        print(text)
    for d in details:
        print(d)
    if args.per_placement:
        for rec, rows, floor in per_placement:
            print(f"\n{rec.name}: {'held-out placement':<16}" + "".join(f"{c:>16}" for c in columns)
                  + f"{'floor plain':>13}{'floor urdfcal':>15}")
            for i, r in enumerate(rows):
                print(f"{'':<{len(rec.name) + 2}}{r.placement:<16}"
                      + "".join(f"{r.consistency[c] * 1e3:>8.3f} /{r.distortion[c] * 1e3:>6.3f}" for c in columns)
                      + (f"{floor['plain'][i] * 1e3:>13.3f}{floor['urdfcal'][i] * 1e3:>15.3f}" if floor else ""))


if __name__ == "__main__":
    main()
