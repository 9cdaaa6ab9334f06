"""The calibration: pivot TCP, identifiable set, Levenberg–Marquardt ML then MAP fit.

1. TCP by linear pivot calibration on the nominal model.
2. Identified parameters by pivoted QR at the start point (:mod:`urdfcal.identify`).
3. A data-only Levenberg–Marquardt fit (:mod:`urdfcal.lm`, analytic Jacobian) of the
   identified parameters from nominal; its scatter gives the noise level σ̂² = ‖r‖² / dof.
4. A MAP fit adding prior residuals σ̂·(φ − φ_nominal)/σ_prior for the kinematic parameters
   (manufacturing tolerances). With clean data σ̂ → 0 and the prior vanishes; with a short
   session it holds the weak combinations near nominal instead of fitting noise into them.
5. Uncertainty σ̂²(JᵀJ + prior)⁻¹ and the tip error it predicts.

Variables are solved in units of their tolerance (u = (φ − φ_nominal)/σ), so the problem is well
scaled for LM whatever the mix of metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from . import dh, identify, lm
from .cost import ChainKinematics, PivotProblem
from .data import Dataset
from .errors import CalibrationError
from .pivot import pivot_tcp
from .robot import Robot

TCP_SCALE = 0.01  # m: solver unit for the tip coordinates (no prior on the tip)
ML_FTOL = 1e-2
"""Relative cost decrease below which the data-only stage ends when a MAP stage follows (the
Gauss–Newton step's predicted decrease, or an accepted step's): that stage only supplies the
noise level and a start, and LM crawls along weakly observed valleys."""


@dataclass(frozen=True)
class Prior:
    """Manufacturing tolerances (one standard deviation) of the nominal geometry.

    ``length`` for d and a [m], ``twist`` for α and β [rad], ``offset`` for θ [rad].
    ``enabled=False`` gives the plain least-squares fit.
    """

    length: float = 1e-3
    twist: float = np.deg2rad(0.1)
    offset: float = np.deg2rad(0.3)
    enabled: bool = True

    def tolerances(self, n: int) -> np.ndarray:
        """(5n + 3,) tolerances of φ; the tip gets the solver scale ``TCP_SCALE``."""
        per_link = np.array([self.offset, self.length, self.length, self.twist, self.twist])
        return np.concatenate([np.tile(per_link, n), np.full(3, TCP_SCALE)])


@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate`. Lengths in m, angles in rad, criteria in m².

    ``x`` is the solution in solver units (identified parameters / tolerance), ``cost`` half the
    final sum of squared residuals (scipy's convention), ``jac`` the final residual Jacobian in
    those units.
    """

    chain: dh.DHChain
    dataset: Dataset  # the rows fitted (outliers removed)
    params: np.ndarray
    tcp: np.ndarray
    tcp_nominal: np.ndarray
    names: list[str]
    selection: identify.Selection
    std: np.ndarray  # (5n + 3,) standard deviation, 0 where held
    x: np.ndarray
    cost: float
    jac: np.ndarray
    status: int
    message: str
    iterations: int
    converged: bool
    sigma: float  # noise level of the data-only fit [m per axis]
    criterion_before: float
    criterion_after: float
    rms_before: np.ndarray  # per point [m]
    rms_after: np.ndarray
    condition_number: float
    predicted_tip_rms: float  # [m]
    damped: list[dict] = field(default_factory=list)
    history: list[tuple[str, int, float]] = field(default_factory=list)
    outliers: list[int] = field(default_factory=list)

    @property
    def identified_names(self) -> list[str]:
        return [self.names[i] for i in self.selection.identified]

    @property
    def phi(self) -> np.ndarray:
        return np.concatenate([self.params.ravel(), self.tcp])


class _Objective:
    """Residuals and Jacobian in solver units (u = (φ − φ_nominal)/σ on the identified columns).

    One :meth:`evaluate` is one kinematics pass with Jacobian (Pinocchio's FK and regressor per
    sample). With ``prior_weight`` > 0 the prior rows w·u (kinematic columns) follow the data rows.
    """

    def __init__(self, kin, problem, phi0, columns, scales, prior_rows, prior_weight, progress, stage, history):
        self.kin, self.problem = kin, problem
        self.phi0, self.columns, self.scales = phi0, columns, scales
        self.prior_rows, self.prior_weight = prior_rows, prior_weight
        self.progress, self.stage, self.history = progress, stage, history
        self.n_link = len(phi0) - 3
        self.iterations = 0

    def phi(self, u):
        phi = self.phi0.copy()
        phi[self.columns] += self.scales * u
        return phi

    def _split(self, u):
        phi = self.phi(u)
        return phi[: self.n_link].reshape(-1, 5), phi[self.n_link :]

    def data_rows(self, u):
        """Data residuals (M,) and their Jacobian (M, P) in solver units at ``u``."""
        x, J = self.kin.tips(*self._split(u), columns=self.columns)
        r, Jr = self.problem.residuals(x, J)
        return r, Jr * self.scales

    def with_prior(self, u, r, Jr):
        """Append the prior rows to data rows (r, Jr) evaluated at ``u``."""
        if self.prior_weight <= 0:
            return r, Jr
        k = self.prior_rows
        Jp = np.zeros((len(k), len(u)))
        Jp[np.arange(len(k)), k] = self.prior_weight
        return np.concatenate([r, self.prior_weight * u[k]]), np.vstack([Jr, Jp])

    def evaluate(self, u):
        """(r, J) at ``u``: one kinematics pass, counted in ``iterations``."""
        self.iterations += 1
        return self.with_prior(u, *self.data_rows(u))

    def record(self, cost):
        """Log an accepted point (the stage's start or an LM step) at the current pass count."""
        self.history.append((self.stage, self.iterations, cost))
        if self.progress is not None:
            self.progress(self.stage, self.iterations, cost)


def _solve(objective, u0, max_iterations, ftol=1e-8, first=None):
    """LM from ``u0`` (``first`` = its (r, J) if already known); progress at accepted points only,
    so the reported cost never rises (rejected trial steps still count as passes)."""
    first = objective.evaluate(u0) if first is None else first
    objective.record(0.5 * float(first[0] @ first[0]))
    return lm.least_squares(objective.evaluate, u0, ftol=ftol, xtol=1e-8, gtol=1e-8,
                            max_nfev=max_iterations, first=first,
                            callback=lambda _, cost: objective.record(cost))


def calibrate(
    robot: Robot,
    dataset: Dataset,
    prior: Prior = Prior(),
    progress: Callable[[str, int, float], None] | None = None,
    max_iterations: int = 100,
    chain: dh.DHChain | None = None,
    start: tuple[np.ndarray, np.ndarray] | None = None,
    reject_outliers: bool = True,
) -> CalibrationResult:
    """Calibrate ``robot``'s chain from a pivot ``dataset``.

    Args:
        prior: manufacturing tolerances (MAP); ``Prior(enabled=False)`` for plain least squares.
        progress: called as ``progress(stage, iteration, cost)`` at each stage's start and after
            each accepted LM step; ``iteration`` counts kinematics passes so far (all stages).
        start: optional (params, tcp) to start from instead of nominal + pivot TCP (the prior
            stays centred on nominal); used to compare with fits started from the truth.
        reject_outliers: find mis-touches (see :mod:`urdfcal.outliers`) and fit without them.

    Raises:
        CalibrationError: if the session cannot determine the TCP or the parameters.
    """
    chain = dh.chain_from_robot(robot) if chain is None else chain
    setup = _Setup.prepare(robot, chain, dataset, prior, start)
    history: list = []
    ml = _Objective(setup.kin, setup.problem, setup.base, setup.cols, setup.scales, setup.kinematic,
                    0.0, progress, "fit", history)
    sol = _solve(ml, setup.u0, max_iterations, ML_FTOL if prior.enabled else 1e-8)
    rejected = np.zeros(dataset.n_samples, dtype=bool)
    if reject_outliers:
        from .outliers import find_outliers

        rejected, u_robust = find_outliers(setup, ml, sol.x, max_iterations)
    if rejected.any():
        previous = setup.cols
        setup = _Setup.prepare(robot, chain, dataset.subset(~rejected), prior, start)
        ml = _Objective(setup.kin, setup.problem, setup.base, setup.cols, setup.scales, setup.kinematic,
                        0.0, progress, "refit", history)
        ml.iterations = len(history)
        u_start = u_robust if np.array_equal(previous, setup.cols) else setup.u0
        sol = _solve(ml, u_start, max_iterations, ML_FTOL if prior.enabled else 1e-8)
    result = _finish(setup, ml, sol, prior, progress, history, max_iterations)
    result.outliers = [int(v) for v in dataset.lines[rejected]]
    return result


SELECTION_SAMPLES = 2000
"""The identifiable set is chosen on at most this many samples, spread over every point."""


def _spread_subset(dataset: Dataset, count: int) -> np.ndarray:
    """Indices of about ``count`` samples, evenly spread within each point."""
    per_point = max(2, int(np.ceil(count / dataset.n_points)))
    idx = []
    for g in range(dataset.n_points):
        members = np.flatnonzero(dataset.group == g)
        take = np.linspace(0, len(members) - 1, min(per_point, len(members))).astype(int)  # increasing, distinct
        idx.append(members[take])
    return np.sort(np.concatenate(idx))


@dataclass
class _Setup:
    """Everything fixed before the solve: kinematics, residual structure, identified set, start."""

    chain: dh.DHChain
    dataset: Dataset
    kin: ChainKinematics
    problem: PivotProblem
    tcp_nominal: np.ndarray
    tips_nominal: np.ndarray
    selection: identify.Selection
    cols: np.ndarray
    scales: np.ndarray
    kinematic: np.ndarray
    base: np.ndarray
    u0: np.ndarray
    dof: int

    @staticmethod
    def prepare(robot, chain, dataset, prior, start) -> "_Setup":
        n = chain.n
        kin = ChainKinematics(robot, chain, dataset.angles)
        problem = PivotProblem.from_dataset(dataset)
        N, G = dataset.n_samples, dataset.n_points
        tcp_nominal, _, _ = pivot_tcp(kin.tool_poses(chain.params, keep_jacobian=True), dataset.group, G)
        phi_nominal = np.concatenate([chain.params.ravel(), tcp_nominal])
        phi_start = phi_nominal if start is None else np.concatenate([np.asarray(start[0]).ravel(), start[1]])
        tol = prior.tolerances(n)
        has_distance = len(dataset.distances) > 0
        # one pass with Jacobian at nominal (for the TCP, the selection and the fit's first
        # iteration); the rank structure needs no more than a few thousand of its rows
        x0, J0 = kin.tips(chain.params, tcp_nominal)
        rows = _spread_subset(dataset, SELECTION_SAMPLES) if N > SELECTION_SAMPLES else np.arange(N)
        sub = dataset.subset(rows) if len(rows) < N else dataset
        r0, Jr0 = PivotProblem.from_dataset(sub).residuals(x0[rows], J0[rows])
        selection = identify.select(chain, Jr0, r0, 3 * sub.n_samples, tol, has_distance)
        cols = selection.identified
        expected = identify.structural_count(robot, chain, tol, has_distance)
        equations = 3 * N + len(problem.pairs) - 3 * G
        if equations <= expected:
            raise CalibrationError(
                f"{N} samples on {G} points give {equations} independent equations, fewer than the "
                f"{expected} identifiable parameters (plus noise estimate): record more orientations "
                f"per point (at least {int(np.ceil((expected + 1 + 3 * G - len(problem.pairs)) / 3))} samples in all)"
            )
        if len(cols) < expected:
            raise CalibrationError(
                f"this session determines only {len(cols)} of the {expected} identifiable parameter "
                "combinations: touch more points spread over the workspace, each in orientations tilted "
                "in several directions"
            )
        scales = tol[cols]
        base = phi_start.copy()  # nominal geometry with the start point's held values
        base[cols] = phi_nominal[cols]
        return _Setup(
            chain=chain, dataset=dataset, kin=kin, problem=problem, tcp_nominal=tcp_nominal, tips_nominal=x0,
            selection=selection, cols=cols, scales=scales, kinematic=np.flatnonzero(cols < 5 * n),
            base=base, u0=(phi_start[cols] - phi_nominal[cols]) / scales, dof=equations - len(cols),
        )


def _finish(setup: _Setup, ml: _Objective, sol, prior: Prior, progress, history, max_iterations) -> CalibrationResult:
    """MAP stage from the data-only solution, then uncertainty and the result object."""
    kin, problem, cols, scales, kinematic = setup.kin, setup.problem, setup.cols, setup.scales, setup.kinematic
    n = setup.chain.n
    sigma = float(np.sqrt(2.0 * sol.cost / setup.dof))
    objective, final = ml, sol
    if prior.enabled and sigma > 0:
        objective = _Objective(kin, problem, setup.base, cols, scales, kinematic, sigma, progress, "map", history)
        objective.iterations = ml.iterations
        final = _solve(objective, sol.x, max_iterations, first=objective.with_prior(sol.x, sol.fun, sol.jac))

    phi = objective.phi(final.x)
    params, tcp = phi[: 5 * n].reshape(n, 5), phi[5 * n :]
    crit_before, rms_before = problem.criterion(setup.tips_nominal)
    x1, J1 = kin.tips(params, tcp, columns=cols)  # memoised: the solver's last evaluation
    Jr1 = final.jac[: len(sol.fun)]  # the data rows (the prior rows follow them)
    crit_after, rms_after = problem.criterion(x1)

    prior_info = np.zeros(len(cols))
    if objective is not ml:
        prior_info[kinematic] = 1.0
    H = Jr1.T @ Jr1 + sigma**2 * np.diag(prior_info)
    cov_u = sigma**2 * np.linalg.pinv(H)
    std = np.zeros(5 * n + 3)
    std[cols] = scales * np.sqrt(np.clip(np.diag(cov_u), 0.0, None))
    Jx = J1 * scales
    Jx = Jx.reshape(-1, len(cols))
    tip_var = np.sum((Jx @ cov_u) * Jx, axis=1).reshape(-1, 3).sum(axis=1)
    col_norm = np.linalg.norm(Jr1, axis=0)
    sv = np.linalg.svd(Jr1 / np.where(col_norm > 0, col_norm, 1.0), compute_uv=False)
    names = identify.parameter_names(setup.chain)
    return CalibrationResult(
        chain=setup.chain,
        dataset=setup.dataset,
        params=params,
        tcp=tcp,
        tcp_nominal=setup.tcp_nominal,
        names=names,
        selection=setup.selection,
        std=std,
        x=final.x,
        cost=float(final.cost),
        jac=final.jac,
        status=int(final.status),
        message=str(final.message),
        iterations=objective.iterations,
        converged=bool(final.status > 0),
        sigma=sigma,
        criterion_before=crit_before,
        criterion_after=crit_after,
        rms_before=rms_before,
        rms_after=rms_after,
        condition_number=float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf"),
        predicted_tip_rms=float(np.sqrt(np.mean(tip_var))),
        damped=_damped_directions(Jr1, sigma, kinematic, cols, names) if objective is not ml else [],
        history=history,
    )


def _damped_directions(J, sigma, kinematic, cols, names, top=3) -> list[dict]:
    """Directions of the kinematic parameters where the prior outweighs the data.

    The data information J^T J / σ̂² (tip marginalised out) is compared with the prior's (the
    identity in tolerance units); eigen-directions with a ratio below 1 are reported.
    """
    F = J.T @ J / sigma**2
    k = kinematic
    t = np.flatnonzero(~np.isin(np.arange(len(cols)), k, kind="table"))
    Fk = F[np.ix_(k, k)]
    if len(t):
        Fk = Fk - F[np.ix_(k, t)] @ np.linalg.pinv(F[np.ix_(t, t)]) @ F[np.ix_(t, k)]
    w, V = np.linalg.eigh(Fk)
    out = []
    for lam, v in zip(w, V.T):
        if lam >= 1.0:
            break
        order = np.argsort(-np.abs(v))[:top]
        out.append(
            {
                "data_to_prior": float(max(lam, 0.0)),
                "components": [{"name": names[cols[k[i]]], "weight": float(v[i])} for i in order],
            }
        )
    return out
