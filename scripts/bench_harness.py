"""Shared pieces of the benchmarks in scripts/: adapters to the library's names, an independent
Bayes (MAP) fit in joint-origin space, and simulated mistakes.

The adapters are the one place where the benchmarks name a CLI flag or a verdict word, so that a
renamed flag (``--prior-length-mm`` -> ``--tolerance-xyz-mm``) or a new verdict (three outcomes:
GOOD written, WEAK written, refused) is a one-line change here, and the scripts run against the
code of today and of after the merge alike. Nothing here is a test; tests/test_bench_harness.py
checks the pieces against independent truth.

Units: metres and radians throughout (as the library); tips in the robot's base frame.
"""

from __future__ import annotations

import contextlib
import functools
import io
import re
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from urdfcal.design import simulate
from urdfcal.errors import UrdfcalError
from urdfcal.fit.pivot import pivot_tcp
from urdfcal.model.robot import Robot, joint_axes_local, with_joint_placements
from urdfcal.session.data import Dataset

# --------------------------------------------------------------------------------------------
# Adapters: CLI flags, verdict words, outcomes
# --------------------------------------------------------------------------------------------

TOLERANCE_FLAGS = {
    # family: (flag after issue 23, flag of today); values in the units the flags name (mm, deg)
    "translation": ("--tolerance-xyz-mm", "--prior-length-mm"),
    "rotation": ("--tolerance-rpy-deg", "--prior-twist-deg"),
    "offset": ("--tolerance-offset-deg", "--prior-offset-deg"),
}
THREE_OUTCOMES_FLAG = "--require-good"
"""The CLI knows this flag once WEAK results are written (issue 23 item 1): its presence switches
:func:`written` to the three-outcome rule."""
WRITTEN_WORDS = {"GOOD"}
WRITTEN_WORDS_THREE = {"GOOD", "WEAK"}
"""First word of ``quality.verdict()`` for which the CLI writes the result (exit 0) without
``--write-not-better``; any other word (WEAK today, REFUSED/NOT-BETTER after the merge) is a refusal."""


@functools.lru_cache(maxsize=None)
def cli_flags(command: str = "calibrate") -> frozenset[str]:
    """Every option string the CLI's ``command`` accepts (read from the real parser)."""
    from urdfcal.cli.main import build_parser

    parser = build_parser()
    for action in parser._actions:  # argparse keeps sub-parsers only here
        choices = getattr(action, "choices", None)
        if isinstance(choices, dict) and command in choices:
            return frozenset(s for a in choices[command]._actions for s in a.option_strings)
    raise KeyError(f"the CLI has no command {command!r}")


def three_outcomes() -> bool:
    """True when the CLI writes WEAK results (GOOD / WEAK / refused), False for today's two."""
    return THREE_OUTCOMES_FLAG in cli_flags()


def tolerance_flag(family: str) -> str:
    """The CLI flag of a tolerance family (``translation``, ``rotation``, ``offset``) that this
    version of the CLI accepts."""
    new, old = TOLERANCE_FLAGS[family]
    return new if new in cli_flags() else old


def verdict_word(quality) -> str:
    """The first word of the verdict, upper case (``GOOD``, ``WEAK``, ...), from
    ``result.quality.verdict()`` (a string today; an object with ``name`` or ``value`` accepted)."""
    v = quality.verdict() if callable(getattr(quality, "verdict", None)) else quality
    text = getattr(v, "name", None) or getattr(v, "value", None) or str(v)
    m = re.match(r"\s*(?:verdict:\s*)?([A-Za-z][A-Za-z_-]*)", str(text), re.IGNORECASE)
    return m.group(1).upper() if m else "?"


def written(word: str) -> bool:
    """Whether the CLI (no --write-not-better, no --require-good) writes a result with this verdict word."""
    return word in (WRITTEN_WORDS_THREE if three_outcomes() else WRITTEN_WORDS)


def outcome_label(word: str | None) -> str:
    """``GOOD`` / ``WEAK`` (written) or ``refused``; ``None`` (calibrate raised) is ``refused``."""
    if word is None or not written(word):
        return "refused"
    return word


def bound(quality) -> float:
    """The verdict's "up to" figure [m] (its bound on the workspace error)."""
    b = getattr(quality, "predicted_workspace_bound", None)
    return float(quality.predicted_workspace_rms if b is None else b)


NOMINAL_ATTRIBUTE = "nominal_workspace_rms"
"""The ``Quality`` field holding the verdict's nominal workspace error [m]."""


def nominal_reference(quality) -> float:
    """The verdict's nominal workspace error [m] (what it compares the bound with); nan if this
    version of ``Quality`` has no such field."""
    return float(getattr(quality, NOMINAL_ATTRIBUTE, np.nan))


@dataclass
class Attempt:
    """One in-process ``calibrate`` call: the result, or the one-line refusal it raised."""

    result: object | None
    error: str = ""
    error_type: str = ""

    @property
    def word(self) -> str | None:
        return None if self.result is None else verdict_word(self.result.quality)

    @property
    def outcome(self) -> str:
        return outcome_label(self.word)


def attempt(calibrate, *args, **kwargs) -> Attempt:
    """Call ``calibrate(*args, **kwargs)``; a UrdfcalError (a refusal with a message) is kept."""
    try:
        return Attempt(calibrate(*args, **kwargs))
    except UrdfcalError as exc:
        return Attempt(None, str(exc).splitlines()[0], type(exc).__name__)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``urdfcal ARGV`` in process: (exit status, stdout, stderr)."""
    from urdfcal.cli.main import main as cli

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli(argv)
    return rc, out.getvalue(), err.getvalue()


def cli_calibrate(robot: Robot, ds: Dataset, folder, stem: str, extra: tuple[str, ...] = ()) -> tuple[int, bool, str]:
    """``urdfcal calibrate ROBOT --data CSV --out URDF [--distance A B M ...] EXTRA`` in process on
    ``ds`` written to ``folder``: (exit status, whether the URDF was written, the error line)."""
    from pathlib import Path

    from urdfcal.session.data import write_csv

    folder = Path(folder)
    data, out = folder / f"{stem}.csv", folder / f"{stem}.urdf"
    out.unlink(missing_ok=True)
    write_csv(data, ds, robot.joint_names)
    dist = [x for d in ds.distances for x in ("--distance", d.a, d.b, repr(d.metres))]
    rc, _, err = run_cli(["calibrate", robot.name, "--data", str(data), "--out", str(out), *dist, *extra])
    message = next((ln for ln in err.splitlines() if ln.startswith("urdfcal: error")), "")
    return rc, out.exists(), message


def report_verdict_word(report: dict | None) -> str | None:
    """The verdict word from a written JSON report (``report["verdict"]["text"]``)."""
    if not report:
        return None
    v = report.get("verdict")
    text = v.get("text", "") if isinstance(v, dict) else str(v or "")
    return verdict_word(text) if text else None


# --------------------------------------------------------------------------------------------
# Judging against simulated truth
# --------------------------------------------------------------------------------------------


def held_out(robot: Robot, tips, truth: simulate.TrueRobot, count: int = 500, seed: int = 7) -> float:
    """Held-out RMS tip error [m] of ``tips`` (angles (N, n) -> (N, 3)) against the truth, base
    frame aligned (rigid), over ``count`` random configurations (fixed ``seed``: every model of a
    session is judged on the same configurations)."""
    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(seed), count)["rms"]


def nominal_tips(robot: Robot, ds: Dataset):
    """Tip function of the nominal URDF with the pivot TCP of ``ds`` (what the user has without
    calibrating), independent of any calibration result."""
    tcp, _, _ = pivot_tcp(robot.frame_poses(ds.angles), ds.group, ds.n_points)

    def tips(angles):
        T = robot.frame_poses(angles)
        return T[:, :3, :3] @ tcp + T[:, :3, 3]

    return tips


# --------------------------------------------------------------------------------------------
# The Bayes column: MAP in joint-origin space under the generating prior
# --------------------------------------------------------------------------------------------


def origin_placements(robot: Robot, delta: np.ndarray) -> np.ndarray:
    """Chain joint placements (n, 4, 4) of the nominal model composed with origin errors
    ``delta`` (n, 7): translation [m] (3), rotation vector [rad] (3), joint zero offset [rad, or
    m for a prismatic joint] (1), in each origin's own frame, exactly as ``simulate.perturb``
    applies them: placement · SE3(exp3(dr), dt) · (rotation about / slide along the joint axis)."""
    axes = joint_axes_local(robot)
    out = np.empty((robot.n_joints, 4, 4))
    for k, (jid, axis, kind) in enumerate(zip(robot.joint_ids, axes, robot.joint_types)):
        dt, dr, off = delta[k, :3], delta[k, 3:6], delta[k, 6]
        d = pin.SE3(pin.exp3(dr), dt)
        if kind == "prismatic":
            d = d * pin.SE3(np.eye(3), axis * off)
        else:
            d = d * pin.SE3(pin.exp3(axis * off), np.zeros(3))
        out[k] = (robot.model.jointPlacements[jid] * d).homogeneous
    return out


def generating_sigmas(robot: Robot, error_scale: float = 1.0) -> np.ndarray:
    """(n, 7) standard deviations with which ``simulate.perturb(robot, rng, error_scale)`` draws
    the origin errors (translation m, rotation rad, offset rad or m)."""
    sig = np.empty((robot.n_joints, 7))
    sig[:, :3] = simulate.ERROR_LENGTH * error_scale
    sig[:, 3:6] = simulate.ERROR_TWIST * error_scale
    sig[:, 6] = [simulate.ERROR_LENGTH * error_scale if kind == "prismatic" else simulate.ERROR_OFFSET * error_scale
                 for kind in robot.joint_types]
    return sig


@dataclass
class BayesFit:
    """The MAP estimate: origin errors (n, 7), the tool tip [m, tool frame], the fixed points
    (G, 3) [m, base frame], the Pinocchio model, and scipy's result."""

    delta: np.ndarray
    tcp: np.ndarray
    points: np.ndarray
    model: pin.Model
    solution: object

    def tips(self, robot: Robot, angles: np.ndarray) -> np.ndarray:
        T = robot.frame_poses(angles, self.model)
        return T[:, :3, :3] @ self.tcp + T[:, :3, 3]


def bayes_fit(robot: Robot, ds: Dataset, error_scale: float = 1.0, touch_sigma: float = 1e-4,
              encoder_sigma: float = 20e-6, distance_sigma: float = 1e-5, max_nfev: int = 200) -> BayesFit:
    """MAP fit of the joint-origin errors under the prior the simulated truth was drawn from.

    Independent of urdfcal's DH/Hayati parametrisation and of its LM: the unknowns are the
    6-DoF origin error and zero offset of every chain joint (as ``simulate.perturb`` draws them,
    prior N(0, :func:`generating_sigmas`²), no gauge fixed: the prior settles the unobservable
    base), the tool tip and the fixed points (flat priors). Data residual of sample j touching
    point g: the tip x_j − X_g whitened by its noise covariance σ_touch² I + σ_enc² J_j J_jᵀ
    (J_j the tip's joint Jacobian at nominal, prismatic joints noise-free as in the simulator);
    a known distance adds (‖X_a − X_b‖ − D) / ``distance_sigma``. Started at nominal (zero
    errors, the pivot TCP and points), solved by scipy.optimize.least_squares (trust-region,
    finite-difference Jacobian) on models built by ``with_joint_placements``.
    """
    n, G = robot.n_joints, ds.n_points
    sig = generating_sigmas(robot, error_scale)
    T0 = robot.frame_poses(ds.angles)
    tcp0, X0, _ = pivot_tcp(T0, ds.group, G)
    W = _whiteners(robot, ds.angles, tcp0, touch_sigma, encoder_sigma)
    pairs = [(ds.labels.index(d.a), ds.labels.index(d.b), d.metres) for d in ds.distances]
    lengths_mm = 1e3  # tip and points in mm in the solver vector: comparable to whitened origins

    def unpack(z):
        delta = z[: 7 * n].reshape(n, 7) * sig
        tcp = z[7 * n: 7 * n + 3] / lengths_mm
        X = z[7 * n + 3:].reshape(G, 3) / lengths_mm
        return delta, tcp, X

    def residuals(z):
        delta, tcp, X = unpack(z)
        model = with_joint_placements(robot, origin_placements(robot, delta))
        T = robot.frame_poses(ds.angles, model)
        x = T[:, :3, :3] @ tcp + T[:, :3, 3]
        data = np.einsum("nij,nj->ni", W, x - X[ds.group]).ravel()
        dist = [(np.linalg.norm(X[a] - X[b]) - d) / distance_sigma for a, b, d in pairs]
        return np.concatenate([data, dist, z[: 7 * n]])

    z0 = np.concatenate([np.zeros(7 * n), tcp0 * lengths_mm, np.asarray(X0).ravel() * lengths_mm])
    sol = least_squares(residuals, z0, method="trf", x_scale="jac", max_nfev=max_nfev)
    delta, tcp, X = unpack(sol.x)
    return BayesFit(delta, tcp, X, with_joint_placements(robot, origin_placements(robot, delta)), sol)


def _whiteners(robot: Robot, angles: np.ndarray, tcp: np.ndarray, touch_sigma: float, encoder_sigma: float,
               step: float = 1e-6) -> np.ndarray:
    """(N, 3, 3) W_j with W_jᵀ W_j = (σ_touch² I + σ_enc² J_j J_jᵀ)⁻¹, J_j by central differences."""
    N, n = angles.shape
    J = np.empty((N, 3, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = step
        Tp, Tm = robot.frame_poses(angles + e), robot.frame_poses(angles - e)
        J[:, :, k] = ((Tp[:, :3, :3] @ tcp + Tp[:, :3, 3]) - (Tm[:, :3, :3] @ tcp + Tm[:, :3, 3])) / (2 * step)
    J = J * ~robot.prismatic
    C = touch_sigma**2 * np.eye(3) + encoder_sigma**2 * J @ np.swapaxes(J, 1, 2)
    L = np.linalg.cholesky(C)
    return np.linalg.inv(L)


# --------------------------------------------------------------------------------------------
# Simulated mistakes
# --------------------------------------------------------------------------------------------


def another_tool(robot: Robot, session: simulate.Session, point: int, offset: float, rng: np.random.Generator,
                 touch_sigma: float = 1e-4, encoder_sigma: float = 20e-6) -> tuple[Dataset, np.ndarray]:
    """The session with fixed point ``point`` recorded with another tool: its tip ``offset`` [m]
    from the true TCP in a random direction (tool frame). Each of that point's rows is re-solved
    by inverse kinematics on the true arm, same orientation, the other tip on the same fixed
    point (touch and encoder noise as the simulator's). Returns the dataset (same labels, rows,
    distances) and the tool-frame offset vector. Arms with fewer than 6 joints cannot hold a
    demanded orientation: refused (ValueError)."""
    if robot.n_joints < 6:
        raise ValueError(f"{robot.name}: another_tool needs an arm that reaches orientations (6+ joints)")
    ds, truth = session.dataset, session.truth
    direction = rng.normal(size=3)
    shift = offset * direction / np.linalg.norm(direction)
    other = truth.tcp + shift
    angles = ds.angles.copy()
    rows = np.flatnonzero(ds.group == point)
    T_true = truth.tool_poses(robot, angles[rows])
    keep = np.ones(len(ds.group), dtype=bool)
    for j, T in zip(rows, T_true):
        target = np.eye(4)
        target[:3, :3] = T[:3, :3]
        target[:3, 3] = session.points[point] + rng.normal(0.0, touch_sigma, 3) - T[:3, :3] @ other
        q = simulate.solve_ik(robot, truth.model, target, robot.configurations(angles[j])[0])
        if q is None:
            keep[j] = False
            continue
        noise = rng.normal(0.0, encoder_sigma, robot.n_joints) * ~robot.prismatic
        angles[j] = simulate.angles_from_configurations(robot, q)[0] + noise
    labels = [ds.labels[g] for g in ds.group]
    out = Dataset.from_arrays(angles[keep], [lab for lab, k in zip(labels, keep) if k], distances=ds.distances)
    return out, shift
