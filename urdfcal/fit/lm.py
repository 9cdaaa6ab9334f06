"""Levenberg–Marquardt for small dense least squares, residuals and Jacobian from one evaluation.

Minimises ½‖r(x)‖² where ``fun(x)`` returns ``(r, J)`` together: in the calibration both come
from one kinematics pass over the samples, and a trial point that is accepted (nearly all of
them here) has its Jacobian already. ``scipy.optimize.least_squares`` asks for them in separate
calls (a second pass per iteration), and importing any scipy subpackage costs 0.25–0.5 s on the
project's 2-core machines — more than calibrating a hand-recorded session — so the calibration
path does not import scipy. ``tests/test_lm.py`` checks this solver against scipy's on the same
problems.

Method (Madsen, Nielsen & Tingleff, *Methods for non-linear least squares problems*, 2004, §3.2,
in the QR form of Moré 1978): at x, the QR factorisation of [J | r] gives R and q = Qᵀr without
forming Q; the step minimises ‖Rδ + q‖² + λ‖Dδ‖², with D the running maximum of J's column
norms (so the solver is invariant to the units of x). λ = 0 (Gauss–Newton) until a step fails to
decrease the cost; then λ grows by ν = 2, 4, 8, … per failure and shrinks by
max(1/3, 1 − (2ρ − 1)³) per success (ρ = actual / predicted decrease).

Termination, with scipy's status codes:
    1  gtol: every column of J is within angle arccos(gtol) of orthogonal to r (MINPACK's test);
    2  ftol: the Gauss–Newton step would lower the cost by at most ftol·cost (checked before it is
       evaluated, so converged solves end without a wasted evaluation), or an accepted step
       lowered it by at most that much, as predicted;
    3  xtol: the step is below xtol·(xtol + ‖Dx‖) (it is still taken if it lowers the cost);
    0  the evaluation budget ran out.
The result is at the best point evaluated, with its residuals and Jacobian.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

ACCEPT_RATIO = 1e-4
"""A trial step is accepted when its actual decrease is at least this fraction of the predicted one."""

LAMBDA_FIRST = 1e-2
"""λ after the first failed Gauss–Newton step, relative to D² (Marquardt's classic start)."""

MESSAGES = {
    0: "The maximum number of function evaluations is exceeded.",
    1: "`gtol` termination condition is satisfied.",
    2: "`ftol` termination condition is satisfied.",
    3: "`xtol` termination condition is satisfied.",
}


class LeastSquaresResult:
    """Solution of :func:`least_squares`, with the fields of scipy's result of the same name.

    ``cost`` is ½‖r‖² at ``x``; ``fun`` and ``jac`` are r and J there; ``nfev`` counts calls of
    ``fun`` (each also gave the Jacobian); ``iterations`` counts accepted steps.
    """

    __slots__ = ("x", "cost", "fun", "jac", "status", "message", "nfev", "iterations")

    def __init__(self, x: np.ndarray, cost: float, fun: np.ndarray, jac: np.ndarray, status: int, message: str,
                 nfev: int, iterations: int) -> None:
        self.x = x
        self.cost = cost
        self.fun = fun
        self.jac = jac
        self.status = status
        self.message = message
        self.nfev = nfev
        self.iterations = iterations

    @property
    def success(self) -> bool:
        return self.status > 0


def _triangular(J: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R (P, P) and q = Qᵀr (P,) of J = QR, from one QR of [J | r] (Q is never formed)."""
    P = J.shape[1]
    Ra: np.ndarray = np.asarray(np.linalg.qr(np.column_stack([J, r]), mode="r"))
    if Ra.shape[0] < P:  # fewer residuals than unknowns
        Ra = np.vstack([Ra, np.zeros((P - Ra.shape[0], P + 1))])
    return Ra[:P, :P], Ra[:P, P]


def _step(R: np.ndarray, q: np.ndarray, lam: float, D: np.ndarray) -> np.ndarray:
    """argmin_δ ‖Rδ + q‖² + λ‖Dδ‖² (minimum-norm where R is singular and λ = 0)."""
    if lam == 0.0:
        return np.linalg.lstsq(R, -q, rcond=None)[0]
    A = np.vstack([R, np.sqrt(lam) * np.diag(D)])
    return np.linalg.lstsq(A, np.concatenate([-q, np.zeros(len(D))]), rcond=None)[0]


def least_squares(
    fun: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    x0: np.ndarray,
    ftol: float = 1e-8,
    xtol: float = 1e-8,
    gtol: float = 1e-8,
    max_nfev: int = 100,
    first: tuple[np.ndarray, np.ndarray] | None = None,
    callback: Callable[[int, float], None] | None = None,
    stop_when_spent: bool = False,
) -> LeastSquaresResult:
    """Minimise ½‖r(x)‖² from ``x0``.

    Args:
        fun: x (P,) → (r (M,), J (M, P)).
        first: ``fun(x0)`` if the caller has it already (not counted in ``nfev``).
        callback: called as ``callback(iterations, cost)`` after each accepted step.
        stop_when_spent: return (status 0) as soon as the ``max_nfev``-th evaluation is made,
            instead of factorising there only to find out which test ends the solve: the same
            point, residuals and Jacobian, for a caller that takes a fixed number of steps (the
            cross-validation's refits) and does not read the status.
    """
    x = np.array(x0, dtype=float)
    nfev = 0
    if first is None:
        r, J = fun(x)
        nfev = 1
    else:
        r, J = first
    cost = 0.5 * float(r @ r)
    D = np.zeros(len(x))
    lam, nu = 0.0, 2.0
    iterations = 0

    def result(status: int) -> LeastSquaresResult:
        return LeastSquaresResult(x, cost, r, J, status, MESSAGES[status], nfev, iterations)

    while True:
        R, q = _triangular(J, r)
        col = np.linalg.norm(R, axis=0)
        D = np.maximum(D, np.where(col > 0, col, 1.0))
        rnorm = np.sqrt(2.0 * cost)
        g = R.T @ q
        live = col > 0
        if rnorm == 0.0 or not live.any() or np.max(np.abs(g[live]) / (col[live] * rnorm)) <= gtol:
            return result(1)
        while True:  # trial steps from x until one lowers the cost
            delta = _step(R, q, lam, D)
            predicted = 0.5 * (float(q @ q) - float(np.sum((q + R @ delta) ** 2)))
            if lam == 0.0 and predicted <= ftol * cost:
                return result(2)
            tiny = np.linalg.norm(D * delta) <= xtol * (xtol + np.linalg.norm(D * x))
            if nfev >= max_nfev:
                return result(3 if tiny else 0)
            r_new, J_new = fun(x + delta)
            nfev += 1
            cost_new = 0.5 * float(r_new @ r_new)
            actual = cost - cost_new
            rho = actual / predicted if predicted > 0 and np.isfinite(cost_new) else -np.inf
            if rho > ACCEPT_RATIO:
                small_decrease = actual <= ftol * cost and predicted <= ftol * cost
                x, r, J, cost = x + delta, r_new, J_new, cost_new
                iterations += 1
                if callback is not None:
                    callback(iterations, cost)
                if tiny or small_decrease:
                    return result(3 if tiny else 2)
                lam = lam * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3) if lam > 0 else 0.0
                nu = 2.0
                if stop_when_spent and nfev >= max_nfev:
                    return result(0)
                break
            if tiny:
                return result(3)  # a negligible step that does not help: x is the answer
            lam = lam * nu if lam > 0 else LAMBDA_FIRST
            nu *= 2.0
            if stop_when_spent and nfev >= max_nfev:
                return result(0)
