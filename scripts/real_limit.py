"""How low panda_2's held-out figure can go on its split: the limits behind issue 31's 0.45 mm.

The protocol (../shared/data/README.md, ``urdfcal.fit.realdata``): train on ``front_center`` +
``front_left`` (120 rows), score consistency / distortion on the seven other placements (mm, the
mean over them). Two limits are printed beside urdfcal's figure:

1. **The oracle** — a model fitted to *all nine* placements, the seven scored ones included, then
   scored on those seven: an optimistic floor for any model of that class trained on less (it sees
   the rows it is scored on, and fits part of their noise). Rows: urdfcal's own fit
   (``calibrate``), and scripts/real_levers.py's scratch MAP fitter, geometric and with the extra
   joint-angle terms issue 31 names (1st / 2nd harmonics of each joint angle, gravity compliance
   of every joint). Each is also trained on the split's two placements, for comparison.
2. **A geometric world with the real rows' errors** — the arm made exactly geometric: the truth is
   urdfcal's fit to all nine placements; every recorded row is moved (least-norm joint change,
   Gauss-Newton on the truth's tip) so that its tip lies at its socket (the socket pairs put
   0.050 m apart) plus an error drawn from the real rows' own residuals under the truth,
   permuted within the socket (``perm``: the real sizes and the heavy tail, the unseated balls of
   ``high`` included, independent of the pose) or Gaussian at each socket's RMS (``gauss``). urdfcal
   is trained on the split's two placements of that world and scored on its seven; ``truth`` is
   the truth scored the same way (the noise alone). The mean over ``--draws`` worlds, its spread,
   and the share at or below 0.45 mm.

The gap between urdfcal on the real split and on the geometric world is error the real training
rows carry that a geometric model cannot transfer; the oracle shows how much of it any model of the
classes tried could remove even with the held-out rows in hand.

Usage: python scripts/real_limit.py [--draws 10] [--noise perm|gauss|both]   (~2 min)
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from urdfcal.fit import realdata
from urdfcal.fit.calibration import calibrate
from urdfcal.fit.evaluate import consistency
from urdfcal.model.robot import load_robot

sys.path.insert(0, str(Path(__file__).resolve().parent))
from real_levers import MapFit  # noqa: E402  (the scratch fitter, scripts/real_levers.py)

TARGET = 0.45e-3
"""Issue 31's panda_2 target [m]."""


def scores(tips_of, sets) -> tuple[float, float, float, float]:
    """Mean consistency, mean distortion, ``high``'s consistency and the mean consistency of the
    others [mm] of a tip model over the held-out placements ``sets`` (name -> dataset);
    ``tips_of`` maps a dataset to its tips (N, 3)."""
    c = {p: consistency(tips_of(d), d) for p, d in sets.items()}
    cons = np.array([x.rms.mean() for x in c.values()]) * 1e3
    dist = np.array([abs(x.distance_errors[0]) for x in c.values()]) * 1e3
    high = list(sets).index("high")
    return float(cons.mean()), float(dist.mean()), float(cons[high]), float(np.delete(cons, high).mean())


def moved_to(tips, angles: np.ndarray, targets: np.ndarray, iterations: int = 8) -> np.ndarray:
    """(N, n) joint values near ``angles`` whose tips under ``tips`` are ``targets`` (N, 3) [m]:
    Gauss-Newton with the least-norm step, forward-difference Jacobian (batched over the rows)."""
    q = np.array(angles, dtype=float)
    h = 1e-7
    for _ in range(iterations):
        x = tips(q)
        e = targets - x
        if np.max(np.abs(e)) < 1e-12:
            break
        J = np.empty((len(q), 3, q.shape[1]))
        for k in range(q.shape[1]):
            dq = q.copy()
            dq[:, k] += h
            J[:, :, k] = (tips(dq) - x) / h
        q += np.einsum("nij,nj->ni", np.linalg.pinv(J), e)
    return q


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=10, help="simulated worlds per noise model (default 10)")
    ap.add_argument("--noise", choices=("perm", "gauss", "both"), default="both")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    robot = load_robot("panda")
    rec = next(r for r in realdata.RECORDINGS if r.name == "panda_2")
    names = realdata.placements(rec.folder)
    every = realdata.read_placements(names, rec.folder)
    train = realdata.read_placements(rec.train, rec.folder)
    held = {p: realdata.read_placements([p], rec.folder) for p in rec.held_out}

    def urdfcal_fit(ds):
        return lambda d, m=calibrate(robot, ds).model: m.tips(d.angles)

    def scratch(**kw):
        return lambda ds: MapFit(robot, ds, **kw).solve().tips_of

    print(f"panda_2, train {' + '.join(rec.train)} ({train.n_samples} rows), scored on the {len(held)} others: "
          "consistency / distortion (mean), high's consistency, the mean of the six others, mm")
    print(f"{'model':<44}{'trained on all nine (oracle)':>40}{'trained on the split':>40}")
    fits = [("urdfcal", urdfcal_fit), ("scratch MAP, geometric", scratch()),
            ("scratch MAP + 1st harmonics (0.3 mrad)", scratch(kind="h1", sig_x=3e-4)),
            ("scratch MAP + 1st, 2nd harmonics (0.3 mrad)", scratch(kind="h2", sig_x=3e-4)),
            ("scratch MAP + gravity compliance (100 urad/Nm)", scratch(kind="gravity", sig_x=1e-4))]
    for label, fit in fits:
        cells = []
        for ds in (every, train):
            c, d, hi, six = scores(fit(ds), held)
            cells.append(f"{c:.3f} / {d:.3f}  high {hi:.3f}  six {six:.3f}")
        print(f"{label:<44}{cells[0]:>40}{cells[1]:>40}", flush=True)

    truth = calibrate(robot, every, cross_validate=False).model
    tips = truth.tips(every.angles)
    centre = np.array([tips[every.group == g].mean(0) for g in range(every.n_points)])
    residual = tips - centre[every.group]
    for p in names:  # the world's plate: its two sockets 0.050 m apart, about their midpoint
        a, b = every.labels.index(f"{p}/0"), every.labels.index(f"{p}/1")
        mid, v = (centre[a] + centre[b]) / 2, centre[b] - centre[a]
        v *= realdata.SOCKET_SPACING / np.linalg.norm(v) / 2
        centre[a], centre[b] = mid - v, mid + v
    rng = np.random.default_rng(args.seed)
    index = {p: np.flatnonzero(np.isin(np.array(every.labels)[every.group], [f"{p}/0", f"{p}/1"])) for p in names}
    print(f"\ngeometric world (truth: urdfcal on all nine; the real rows' errors), {args.draws} draws each")
    print(f"{'errors':<44}{'urdfcal on the split':>24}{'(sd)':>7}{'high':>8}{'six':>7}"
          f"{'truth':>16}{'high':>7}{'six':>7}{'<= 0.45':>9}")
    for noise in (("perm", "gauss") if args.noise == "both" else (args.noise,)):
        rows = []
        for _ in range(args.draws):
            err = np.empty_like(residual)
            for g in range(every.n_points):
                idx = np.flatnonzero(every.group == g)
                if noise == "perm":
                    err[idx] = residual[rng.permutation(idx)]
                else:
                    err[idx] = rng.normal(0.0, np.sqrt(np.mean(np.sum(residual[idx] ** 2, 1)) / 3), (len(idx), 3))
            world = dataclasses.replace(every, angles=moved_to(truth.tips, every.angles, centre[every.group] + err))
            w_train = world.subset(np.concatenate([index[p] for p in rec.train]))
            w_held = {p: world.subset(index[p]) for p in rec.held_out}
            model = calibrate(robot, w_train).model
            u = scores(lambda d: model.tips(d.angles), w_held)
            t = scores(lambda d: truth.tips(d.angles), w_held)
            rows.append((u[0], u[1], u[2], u[3], t[0], t[1], t[2], t[3]))
        r = np.array(rows)
        label = "real residuals, permuted in their socket" if noise == "perm" else "Gaussian, each socket's RMS"
        print(f"{label:<44}{r[:, 0].mean():>12.3f} / {r[:, 1].mean():.3f}{r[:, 0].std(ddof=1):>7.3f}"
              f"{r[:, 2].mean():>8.3f}{r[:, 3].mean():>7.3f}{r[:, 4].mean():>8.3f} / {r[:, 5].mean():.3f}"
              f"{r[:, 6].mean():>7.3f}{r[:, 7].mean():>7.3f}"
              f"{np.mean(r[:, 0] <= TARGET * 1e3) * 100:>8.0f}%", flush=True)


if __name__ == "__main__":
    main()
