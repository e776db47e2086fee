"""The fits: least squares on the base parameters, and the physically consistent estimate.

1. Weighted least squares on the base parameters (parameters.BaseParameters): each joint's
   rows weighted by the inverse of its residual standard deviation from an unweighted first
   pass (efforts of a 600 N m axis and a 35 N m wrist are not equally noisy). The standard
   deviation of each base parameter is sqrt(diag(sigma^2 (W^T W)^-1)) of the weighted fit.
2. The physically consistent fit: the same weighted residual over the standard parameters,
   subject to each link's pseudo-inertia matrix being positive definite (Wensing, Kim,
   Slotine 2017: mass positive, inertia positive definite and meeting the triangle
   inequality, i.e. some positive mass density has these moments) and the friction
   coefficients >= 0; a semidefinite program solved by cvxpy with Clarabel. The directions
   the data do not determine are held near the nominal model by a small ridge term.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.identification.parameters import N_INERTIAL, BaseParameters, pseudo_inertia_basis

RIDGE = 1e-6
"""Weight of ||pi - pi_nominal||^2 against the residual, relative to the regressor's mean
squared column norm: small enough to leave what the data determine alone."""

MIN_EIGENVALUE = 1e-8
"""Smallest eigenvalue the fit leaves a pseudo-inertia matrix, kg m^2."""


class FitError(Rv12lError):
    """The solver found no consistent estimate."""


@dataclass
class LeastSquares:
    """Weighted least squares on the base parameters.

    Attributes:
        beta: Base parameter estimates; std: their standard deviations (same units).
        joint_sigma_nm: (nq,) the residual standard deviation per joint of the first pass, N m
            (the weights are its inverse).
        condition_number: Of the (unweighted) base regressor.
    """

    beta: np.ndarray
    std: np.ndarray
    joint_sigma_nm: np.ndarray
    condition_number: float


def joint_weights(y: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Per-joint residual standard deviation (N m) of an unweighted fit of tau (N, nq) by the
    rows y (N, nq, p)."""
    n, nq, p = y.shape
    w = y.reshape(-1, p)
    x, *_ = np.linalg.lstsq(w, tau.ravel(), rcond=None)
    r = (tau.ravel() - w @ x).reshape(n, nq)
    sigma = np.sqrt(np.mean(r ** 2, axis=0))
    floor = 1e-6 * max(float(sigma.max()), 1e-12)
    return np.maximum(sigma, floor)


def least_squares(rows: np.ndarray, tau: np.ndarray, base: BaseParameters) -> LeastSquares:
    """Fit of the base parameters to tau (N, nq) from the full regressor rows (N, nq, p)."""
    yb = rows[:, :, base.independent]
    n, nq, p = yb.shape
    sigma = joint_weights(yb, tau)
    w = (yb / sigma[None, :, None]).reshape(-1, p)
    z = (tau / sigma).ravel()
    beta, *_ = np.linalg.lstsq(w, z, rcond=None)
    dof = max(len(z) - p, 1)
    s2 = float(np.sum((z - w @ beta) ** 2)) / dof
    cov = s2 * np.linalg.pinv(w.T @ w)
    cond = float(np.linalg.cond(yb.reshape(-1, p)))
    return LeastSquares(beta, np.sqrt(np.maximum(np.diag(cov), 0.0)), sigma, cond)


def consistent_fit(rows: np.ndarray, tau: np.ndarray, sigma_nm: np.ndarray, nominal: np.ndarray,
                   bodies: list[int], friction: np.ndarray | None = None) -> np.ndarray:
    """The physically consistent standard parameters (module docstring, 2).

    Args:
        rows: (N, nq, p) regressor; tau: (N, nq) efforts, N m; sigma_nm: (nq,) per-joint weights.
        nominal: (p,) parameters the ridge pulls towards (the nominal model).
        bodies: start columns of the 10-parameter blocks that must be physically consistent.
        friction: column indices that must be >= 0 (Coulomb and viscous coefficients).
    """
    import cvxpy as cp

    n, nq, p = rows.shape
    w = (rows / sigma_nm[None, :, None]).reshape(-1, p)
    z = (tau / sigma_nm).ravel()
    # ||w x - z||^2 = ||L x - y||^2 + const with L^T L = w^T w (from its eigenvalues, which
    # may be zero: the unidentifiable directions): a p x p problem instead of (N nq) x p.
    gram = w.T @ w
    lam, vec = np.linalg.eigh(gram)
    keep = lam > 1e-12 * lam[-1]
    root = np.sqrt(lam[keep])
    lmat = root[:, None] * vec[:, keep].T
    y = (vec[:, keep].T @ (w.T @ z)) / root
    scale = float(np.trace(gram)) / p
    x = cp.Variable(p)
    objective = cp.sum_squares(lmat @ x - y) + RIDGE * scale * cp.sum_squares(x - nominal)
    basis = pseudo_inertia_basis()
    constraints = []
    for start in bodies:
        pseudo = sum(x[start + k] * basis[k] for k in range(N_INERTIAL))
        constraints.append(pseudo >> MIN_EIGENVALUE * np.eye(4))
    if friction is not None and len(friction):
        constraints.append(x[np.asarray(friction)] >= 0.0)
    problem = cp.Problem(cp.Minimize(objective), constraints)
    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as err:
        raise FitError(f'the consistent fit failed: {err}') from err
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or x.value is None:
        raise FitError(f'the consistent fit found no solution (solver status {problem.status})')
    return np.asarray(x.value, dtype=float)
