"""The calibration objective in solver units, and the Levenberg–Marquardt solve of it.

Shared by every stage that fits (data-only, robust re-weighted, MAP): the stages differ only in
the residual structure (:class:`urdfcal.fit.cost.PivotProblem`, possibly weighted) and the prior
weight, so they are one class with keyword arguments.

Solver units: u = (φ − φ_base)[columns] / scales, with φ = params.ravel() ++ tcp (5n + 3), the
identified ``columns`` and their tolerances as ``scales``. The prior rows are w·u on the
kinematic columns (``prior_rows``), w the prior weight (σ̂ for the MAP fit, 0 for none).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import field

import numpy as np

from .._records import record
from . import lm
from .cost import ChainKinematics, PivotProblem

ML_FTOL = 1e-2
"""Relative cost decrease below which a data-only stage ends when a MAP stage follows (the
Gauss–Newton step's predicted decrease, or an accepted step's): that stage only supplies the
noise level and a start, and LM crawls along weakly observed valleys."""

FINAL_FTOL = 1e-8
"""Relative cost decrease that ends the final stage."""

Progress = Callable[[str, int, float], None]
"""``progress(stage, passes, cost)``: called at each stage's start and after each accepted step."""


@record
class PassCounter:
    """Kinematics passes (one FK + regressor over the samples each) of a whole calibration, and
    the accepted points of every stage as ``(stage, passes, cost)``."""

    passes: int = 0
    history: list[tuple[str, int, float]] = field(default_factory=list)
    progress: Progress | None = None

    def record(self, stage: str, cost: float) -> None:
        self.history.append((stage, self.passes, cost))
        if self.progress is not None:
            self.progress(stage, self.passes, cost)


@record(frozen=True)
class Compliance:
    """Joint compliance as extra unknowns: the joints deflect under gravity, q_eff = q + c ⊙ τ_g(q).

    Attributes:
        angles: (N, n) recorded chain angles [rad].
        torques: (N, n) gravity torques at the recorded configurations [Nm].
        joints: chain joint indices that get a compliance c_k [rad/Nm] (those under load).
        scale: rad/Nm per solver unit (also the prior's standard deviation).
        theta_columns: flat φ index of θ_k for each joint in ``joints``: ∂x/∂c_k = ∂x/∂θ_k · τ_k.
    """

    angles: np.ndarray
    torques: np.ndarray
    joints: np.ndarray
    scale: float
    theta_columns: np.ndarray

    def deflected(self, c: np.ndarray) -> np.ndarray:
        """Chain angles (N, n) with compliances ``c`` (len(joints),) [rad/Nm] applied."""
        angles = self.angles.copy()
        angles[:, self.joints] += self.torques[:, self.joints] * c
        return angles


@record
class Objective:
    """Residuals and Jacobian in solver units; one :meth:`evaluate` is one kinematics pass.

    Attributes:
        kin: kinematics at the samples.
        problem: residual structure (point means, known distances, optional row weights).
        base: (5n + 3,) φ at u = 0 outside the identified columns (held values).
        columns: identified flat indices of φ.
        scales: tolerances of those columns [m or rad per solver unit].
        prior_rows: indices into u of the kinematic columns (which the prior acts on).
        prior_weight: w of the prior rows w·u (a scalar, or one per prior row); 0 for a
            data-only fit.
        stage: name under which accepted points are logged.
        counter: shared pass counter and history (``None``: a private one).
        compliance: joint compliance unknowns appended to u after the identified columns.
    """

    kin: ChainKinematics
    problem: PivotProblem
    base: np.ndarray
    columns: np.ndarray
    scales: np.ndarray
    prior_rows: np.ndarray
    prior_weight: float | np.ndarray = 0.0
    stage: str = "fit"
    counter: PassCounter = field(default_factory=PassCounter)
    compliance: Compliance | None = None

    @property
    def n_link(self) -> int:
        return len(self.base) - 3

    @property
    def n_geometric(self) -> int:
        """Unknowns of the geometry and tool tip (the compliances, if any, follow them in u)."""
        return len(self.columns)

    def phi(self, u: np.ndarray) -> np.ndarray:
        phi = self.base.copy()
        phi[self.columns] += self.scales * u[: self.n_geometric]
        return phi

    def compliances(self, u: np.ndarray) -> np.ndarray | None:
        """Joint compliances [rad/Nm] of the ``compliance.joints`` at ``u`` (None without)."""
        if self.compliance is None:
            return None
        return self.compliance.scale * u[self.n_geometric :]

    def _deflect(self, u: np.ndarray) -> None:
        if self.compliance is not None:
            self.kin.set_angles(self.compliance.deflected(self.compliance.scale * u[self.n_geometric :]))

    def split(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(params (n, 5), tcp (3,)) at ``u``."""
        phi = self.phi(u)
        return phi[: self.n_link].reshape(-1, 5), phi[self.n_link :]

    def tips(self, u: np.ndarray) -> np.ndarray:
        """Tips (N, 3) [m, base frame] at ``u`` without Jacobian (not counted as a pass)."""
        self._deflect(u)
        return self.kin.tips(*self.split(u), jacobian=False)[0]

    def data_rows(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Data residuals (M,) and their Jacobian (M, len(u)) in solver units at ``u``."""
        self._deflect(u)
        comp = self.compliance
        if comp is None:
            x, J = self.kin.tips(*self.split(u), columns=self.columns)
            r, Jr = self.problem.residuals(x, J)
            return r, Jr * self.scales
        P = self.n_geometric
        x, J = self.kin.tips(*self.split(u), columns=np.concatenate([self.columns, comp.theta_columns]))
        Jc = J[:, :, P:] * (comp.torques[:, None, comp.joints] * comp.scale)
        r, Jr = self.problem.residuals(x, np.concatenate([J[:, :, :P] * self.scales, Jc], axis=2))
        return r, Jr

    def with_prior(self, u: np.ndarray, r: np.ndarray, Jr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Append the prior rows to data rows (r, Jr) evaluated at ``u``."""
        k = self.prior_rows
        w = np.broadcast_to(np.asarray(self.prior_weight, dtype=float), (len(k),))
        if not np.any(w > 0):
            return r, Jr
        Jp = np.zeros((len(k), len(u)))
        Jp[np.arange(len(k)), k] = w
        return np.concatenate([r, w * u[k]]), np.vstack([Jr, Jp])

    def evaluate(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r, J) at ``u``: one kinematics pass, counted."""
        self.counter.passes += 1
        return self.with_prior(u, *self.data_rows(u))

    def solve(self, u0: np.ndarray, max_passes: int, ftol: float = FINAL_FTOL, first=None,
              stop_when_spent: bool = False) -> lm.LeastSquaresResult:
        """LM from ``u0`` (``first`` = its (r, J) if already known). Accepted points only are
        logged, so the logged cost never rises (rejected trial steps still count as passes).
        ``stop_when_spent``: as :func:`lm.least_squares`'s (a fixed number of passes)."""
        first = self.evaluate(u0) if first is None else first
        self.counter.record(self.stage, 0.5 * float(first[0] @ first[0]))
        return lm.least_squares(self.evaluate, u0, ftol=ftol, xtol=1e-8, gtol=1e-8, max_nfev=max_passes, first=first,
                                callback=lambda _, cost: self.counter.record(self.stage, cost),
                                stop_when_spent=stop_when_spent)
