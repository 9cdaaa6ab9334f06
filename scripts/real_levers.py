"""Levers tried on the real Panda recordings for issue 31's panda_2 target (held-out <= 0.45 mm).

One row per lever: held-out consistency / distortion on panda_2 (train front_center + front_left,
score the seven others; also the mean over the six without ``high`` and ``high`` alone), its
training-only cross-validation (train on one of the two training placements, score the other: the
only choice the protocol allows without the held-out data), and panda_7 (train front, score right);
mm throughout, consistency scored as in ../shared/data/README.md (RMS of all rows to their socket
mean, averaged over the two sockets). Below the table, the scoring check: the same held-out models
scored with rows left out first (MUKCa's own interquartile rule, which their evaluate_model computes
but does not apply; or the rows each placement's own calibration weighs as mis-touches).

Three families of levers:

- urdfcal itself: robust stage on/off, loss, Student-t ν held, joint compliance (``compliance=True``,
  chosen by its evidence);
- a scratch MAP fitter (``MapFit`` below: 6 twist parameters per joint origin, zero offsets, tip,
  Gaussian prior 1 mm / 0.1° / 0.3° per origin, explicit socket positions, the robust weights urdfcal
  gives the same rows) with extra terms: joint-angle harmonics, gravity compliance of every joint
  (q + c τ_g), a seat depth per socket (hole 0 / hole 1 of the plate, along the tool axis), the
  along-tool-axis part of each residual weighted by k, and residuals correlated in joint space (a
  squared-exponential covariance, generalised least squares);
- the scoring itself (below the table).

Nothing here is used by urdfcal; it is the record of what did not reach the target.

Usage: python scripts/real_levers.py [--quick]   (--quick: urdfcal levers only, ~15 s; all: ~1 min)
"""

from __future__ import annotations

import argparse
import functools

import numpy as np
import pinocchio as pin

from urdfcal.fit import calibration, outliers, realdata
from urdfcal.fit.calibration import calibrate
from urdfcal.fit.cost import PivotProblem
from urdfcal.fit.evaluate import consistency
from urdfcal.fit.pivot import pivot_tcp
from urdfcal.model.robot import load_robot

SIGMA = 1.5e-4
"""Touch noise per axis [m] the scratch fitter weighs the rows with (urdfcal's estimate on panda_2's
training rows is 0.13-0.17 mm)."""


def gravity_torques(robot, angles: np.ndarray) -> np.ndarray:
    """(N, n) gravity torques [Nm] of the chain joints at chain angles (N, n) [rad]."""
    model = robot.model
    data = model.createData()
    out = np.zeros_like(angles)
    for i, q in enumerate(angles):
        full = robot.q_reference.copy()
        for k, jid in enumerate(robot.joint_ids):
            full[model.joints[jid].idx_q] = q[k]
        g = pin.computeGeneralizedGravity(model, data, full)
        out[i] = [g[model.joints[jid].idx_v] for jid in robot.joint_ids]
    return out


def features(kind: str | None, robot, angles: np.ndarray) -> np.ndarray:
    """(N, n, F) joint-angle corrections: q_eff_k = q_k + Σ_f c_kf · feature_kf."""
    if kind is None:
        return np.zeros(angles.shape + (0,))
    if kind == "h1":
        return np.stack([np.sin(angles), np.cos(angles) - 1.0], -1)
    if kind == "h2":
        return np.stack([np.sin(angles), np.cos(angles) - 1.0, np.sin(2 * angles), np.cos(2 * angles) - 1.0], -1)
    if kind == "gravity":
        return gravity_torques(robot, angles)[:, :, None]
    raise ValueError(kind)


def holes(ds) -> np.ndarray:
    """(N,) socket of the plate (0 or 1) of each row, from labels ``placement/0``, ``placement/1``."""
    return np.array([int(ds.labels[g].rsplit("/", 1)[-1]) for g in ds.group])


class MapFit:
    """Scratch MAP fit of a socket dataset (see the module docstring); unknowns in prior units.

    Args:
        weights: (N,) robust row weights (None: 1).
        kind: extra joint-angle term (``features``) with prior ``sig_x`` per coefficient.
        seat: a seat depth per socket (hole 0 / 1) along the tool axis, prior 1 mm.
        along: factor on the along-tool-axis part of each residual (1: isotropic rows).
        gp: (s [m], ℓ [rad]) of a joint-space squared-exponential covariance added to the rows'
            noise (None: independent rows).
    """

    def __init__(self, robot, ds, weights=None, kind=None, sig_x=1e-4, seat=False, along=1.0, gp=None):
        self.robot, self.ds, self.kind, self.seat = robot, ds, kind, seat
        n = robot.n_joints
        self.n = n
        self.feat = features(kind, robot, ds.angles)
        tcp0, _, _ = pivot_tcp(robot.frame_poses(ds.angles), ds.group, ds.n_points)
        self.tcp0 = tcp0
        nf = self.feat.shape[2]
        self.scales = np.concatenate([np.tile(np.r_[[1e-3] * 3, [np.radians(0.1)] * 3], n), [np.radians(0.3)] * n,
                                      [0.05] * 3, [sig_x] * (n * nf), [1e-3] * (2 if seat else 0)])
        self.n_free = len(self.scales)
        w = np.ones(ds.n_samples) if weights is None else np.maximum(np.asarray(weights, dtype=float), 1e-6)
        K = np.zeros((ds.n_samples, ds.n_samples))
        if gp is not None:
            d2 = np.sum((ds.angles[:, None] - ds.angles[None]) ** 2, axis=-1)
            K = gp[0] ** 2 * np.exp(-0.5 * d2 / gp[1] ** 2)
        self.whiten = np.linalg.inv(np.linalg.cholesky(K + np.diag(SIGMA**2 / w)))
        z = robot.frame_poses(ds.angles)[:, :3, 2]
        self.P = np.eye(3)[None] + (along - 1.0) * z[:, :, None] * z[:, None, :]
        problem = PivotProblem.from_dataset(ds, w)
        self.pairs, self.lengths = problem.pairs, problem.lengths
        self.pair_sigma = SIGMA * np.sqrt(1.0 / problem.counts[self.pairs[:, 0]] + 1.0 / problem.counts[self.pairs[:, 1]])

    def _tips(self, z, angles, feat, hole):
        x = z[: self.n_free] * self.scales
        n, nf = self.n, feat.shape[2]
        origins, offsets, tcp = x[: 6 * n].reshape(n, 6), x[6 * n: 7 * n], self.tcp0 + x[7 * n: 7 * n + 3]
        c = x[7 * n + 3: 7 * n + 3 + n * nf].reshape(n, nf)
        model = self.robot.model.copy()
        for jid, d in zip(self.robot.joint_ids, origins):
            model.jointPlacements[jid] = self.robot.model.jointPlacements[jid] * pin.exp6(pin.Motion(d[:3], d[3:]))
        T = self.robot.frame_poses(angles + offsets + np.einsum("nkf,kf->nk", feat, c), model)
        p = np.broadcast_to(tcp, (len(angles), 3)).copy()
        if self.seat:
            depth = x[-2:] - x[-2:].mean()  # the mean is the tip's
            p[:, 2] += depth[hole]
        return np.einsum("nij,nj->ni", T[:, :3, :3], p) + T[:, :3, 3]

    def residuals(self, zz):
        z, X = zz[: self.n_free], zz[self.n_free:].reshape(-1, 3) * 1e-3
        e = self._tips(z, self.ds.angles, self.feat, holes(self.ds)) - X[self.ds.group]
        e = np.einsum("nij,nj->ni", self.P, e)
        d = np.linalg.norm(X[self.pairs[:, 0]] - X[self.pairs[:, 1]], axis=1) - self.lengths
        prior = z.copy()
        prior[7 * self.n: 7 * self.n + 3] = 0.0  # the tip has no prior
        return np.concatenate([(self.whiten @ e).ravel(), d / self.pair_sigma, prior])

    def solve(self, iterations=15):
        """Gauss–Newton from nominal, central-difference Jacobian."""
        x0 = self._tips(np.zeros(self.n_free), self.ds.angles, self.feat, holes(self.ds))
        X0 = np.array([x0[self.ds.group == g].mean(0) for g in range(self.ds.n_points)]) * 1e3
        zz = np.concatenate([np.zeros(self.n_free), X0.ravel()])
        r = self.residuals(zz)
        for _ in range(iterations):
            J = np.empty((len(r), len(zz)))
            for i in range(len(zz)):
                e = np.zeros(len(zz))
                e[i] = 1e-3
                J[:, i] = (self.residuals(zz + e) - self.residuals(zz - e)) / 2e-3
            zz = zz - np.linalg.lstsq(J, r, rcond=1e-10)[0]
            new = self.residuals(zz)
            done = abs(float(r @ r) - float(new @ new)) < 1e-8 * float(r @ r)
            r = new
            if done:
                break
        self.z = zz[: self.n_free]
        return self

    def tips_of(self, ds):
        """Tips (N, 3) [m] of another socket dataset under the fitted model (seat depth by socket)."""
        return self._tips(self.z, ds.angles, features(self.kind, self.robot, ds.angles), holes(ds))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="urdfcal's own levers only")
    args = ap.parse_args()
    robot = load_robot("panda")
    recs = {r.name: r for r in realdata.RECORDINGS}
    held = {k: [realdata.read_placements([p], r.folder) for p in r.held_out] for k, r in recs.items()}
    trains = {k: realdata.read_placements(r.train, r.folder) for k, r in recs.items()}
    p2 = recs["panda_2"]
    singles = {p: realdata.read_placements([p], p2.folder) for p in p2.train}
    high = p2.held_out.index("high")
    weights: dict[int, tuple] = {}

    def robust_rows(ds):
        """urdfcal's own rows and robust weights for ``ds`` (cached by row count)."""
        if ds.n_samples not in weights:
            res = calibrate(robot, ds)
            weights[ds.n_samples] = (res.dataset, res.robust.weights if res.robust and res.robust.reweighted else None)
        return weights[ds.n_samples]

    def urdfcal_model(nu=None, loss=None, **kw):
        def fit(ds):
            extra = {k: v for k, v in (("nu", nu), ("loss", loss)) if v is not None}
            original = calibration.robust_fit
            calibration.robust_fit = functools.partial(outliers.robust_fit, **extra)
            try:
                return calibrate(robot, ds, **kw).model.tips
            finally:
                calibration.robust_fit = original
        return fit

    def drop_named(ds):
        keep = ~(np.isin(ds.lines, [113, 114]) & (ds.group == ds.labels.index("front_left/1"))) \
            if "front_left/1" in ds.labels else np.ones(ds.n_samples, dtype=bool)
        return calibrate(robot, ds.subset(keep), reject_outliers=False).model.tips

    def scratch(**kw):
        def fit(ds):
            rows, w = robust_rows(ds)
            return MapFit(robot, rows, w, **kw).solve().tips_of
        return fit

    def scored(tips_of, sets, by_dataset):
        c = [consistency(tips_of(d) if by_dataset else tips_of(d.angles), d) for d in sets]
        return np.array([x.rms.mean() for x in c]) * 1e3, np.array([abs(x.distance_errors[0]) for x in c]) * 1e3

    def row(label, fit, by_dataset=False):
        out = {}
        for k in recs:
            out[k] = scored(fit(trains[k]), held[k], by_dataset)
        cv = []
        for a, b in (p2.train, p2.train[::-1]):
            cv.append(scored(fit(singles[a]), [singles[b]], by_dataset)[0][0])
        c2, d2 = out["panda_2"]
        six = np.delete(c2, high).mean()
        c7, d7 = out["panda_7"]
        print(f"{label:<46}{c2.mean():>7.3f} /{d2.mean():>6.3f}{six:>8.3f}{c2[high]:>8.3f}{np.mean(cv):>9.3f}"
              f"{c7.mean():>9.3f} /{d7.mean():>6.3f}", flush=True)

    print("held-out consistency / distortion, mm; train-CV: panda_2 trained on one of its two training placements, "
          "scored on the other")
    print(f"{'lever':<46}{'panda_2':>15}{'six':>8}{'high':>8}{'train-CV':>9}{'panda_7':>17}")
    row("urdfcal as shipped", urdfcal_model())
    row("urdfcal, no robust weights", urdfcal_model(reject_outliers=False))
    row("urdfcal, the 2 named rows left out, no weights", drop_named)
    for loss in ("cauchy", "tukey"):
        row(f"urdfcal, robust loss {loss}", urdfcal_model(loss=loss))
    for nu in (1.0, 2.0, 10.0):
        row(f"urdfcal, Student-t nu held at {nu:g}", urdfcal_model(nu=nu))
    row("urdfcal, compliance=True (evidence)", urdfcal_model(compliance=True))
    if not args.quick:
        row("scratch MAP, geometric", scratch(), True)
        for sx in (5e-5, 1e-4, 3e-4):
            row(f"scratch MAP + 1st harmonics (prior {sx * 1e3:g} mrad)", scratch(kind="h1", sig_x=sx), True)
        row("scratch MAP + 1st, 2nd harmonics (0.1 mrad)", scratch(kind="h2", sig_x=1e-4), True)
        for sx in (1e-5, 3e-5, 1e-4, 3e-4):
            row(f"scratch MAP + gravity compliance ({sx * 1e6:g} urad/Nm)", scratch(kind="gravity", sig_x=sx), True)
        row("scratch MAP + seat depth per socket", scratch(seat=True), True)
        for k in (0.6, 1.5):
            row(f"scratch MAP, along-tool-axis rows x{k:g}", scratch(along=k), True)
        for s, ell in ((1e-4, 0.7), (2e-4, 0.7), (2e-4, 1.5)):
            row(f"scratch GLS, joint-space GP {s * 1e3:g} mm, {ell:g} rad", scratch(gp=(s, ell)), True)

    print("\nscoring check (panda_2 held out, mean of 7 / high): all rows (the protocol) | MUKCa's interquartile "
          "rule (alpha 2, in their code but not applied) | rows each placement's own calibration weighs < 0.1")
    own_keep = []
    for d in held["panda_2"]:
        own = calibrate(robot, d)
        w = own.robust.weights if own.robust is not None else np.ones(own.dataset.n_samples)
        low = set(own.dataset.lines[w < 0.1]) | {r.line for r in own.rejections}
        own_keep.append(~np.isin(d.lines, sorted(low)))
    models = {"urdfcal": urdfcal_model()(trains["panda_2"]),
              "no robust": urdfcal_model(reject_outliers=False)(trains["panda_2"]),
              "plain LSQ": realdata.plain_joint_origin_fit(robot, trains["panda_2"]).tips}
    for name, tips in models.items():
        cols = [[], [], []]
        for d, keep in zip(held["panda_2"], own_keep):
            x = tips(d.angles)
            iqr = np.ones(d.n_samples, dtype=bool)
            for g in range(d.n_points):
                s = d.group == g
                q1, q3 = np.percentile(x[s], 25, axis=0), np.percentile(x[s], 75, axis=0)
                iqr[s] = np.all((x[s] >= q1 - 2 * (q3 - q1)) & (x[s] <= q3 + 2 * (q3 - q1)), axis=1)
            for col, mask in zip(cols, (np.ones(d.n_samples, dtype=bool), iqr, keep)):
                col.append(consistency(x[mask], d.subset(mask)).rms.mean() * 1e3)
        print(f"  {name:<12}" + " | ".join(f"{np.mean(c):.3f} / {c[high]:.3f}" for c in cols))


if __name__ == "__main__":
    main()
