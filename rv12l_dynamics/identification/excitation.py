"""Excitation trajectories: finite Fourier series optimised for the identification regressor.

Joint j follows (Swevers et al. 1997), with w = 2 pi / period:

    q_j(t) = q_start_j + sum_l [ a_jl / (w l) sin(w l t) - b_jl / (w l) (cos(w l t) - 1) ]

so q(0) = q_start; sum_l a_jl = 0 and sum_l b_jl l = 0 make the velocity and acceleration
zero at t = 0 and, the series being periodic, at the end of every period: the motion starts
and ends at rest at q_start, and may be repeated. Position, velocity and acceleration are
linear in (a, b): the limits, checked at every sample of a fine grid, are linear constraints,
and scipy's SLSQP minimises the log of the condition number of the base regressor (the
identifiable parameters, friction included) stacked over the samples of one period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.identification.parameters import Regressor, base_parameters


MAX_HARMONICS = 10
"""Most harmonics per joint: the limit constraints grow as harmonics^2 (a grid of 160 points per
harmonic times 2 coefficients per harmonic and joint): 10 took 0.5 GB and a minute for two
iterations, 20 1.3 GB and more than five minutes; a typed 50 would need about 8 GB."""


@dataclass(frozen=True)
class ExcitationLimits:
    """Bounds the excitation keeps, per joint in model order (rad, rad/s, rad/s^2)."""

    lower_rad: np.ndarray
    upper_rad: np.ndarray
    velocity_rad_s: np.ndarray
    acceleration_rad_s2: np.ndarray


@dataclass
class FourierTrajectory:
    """A Fourier-series excitation (module docstring).

    Attributes:
        q_start_rad: (nq,) where it starts and ends, rad.
        a, b: (nq, harmonics) coefficients, rad/s (zero rows for joints not excited).
        period_s: Period, s.
    """

    q_start_rad: np.ndarray
    a: np.ndarray
    b: np.ndarray
    period_s: float

    @property
    def harmonics(self) -> int:
        return self.a.shape[1]

    def basis(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _basis(np.asarray(t_s, dtype=float), self.period_s, self.harmonics)

    def evaluate(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd), each (N, nq), at times t_s (s)."""
        (pa, pb), (va, vb), (aa, ab) = self.basis(t_s)
        q = self.q_start_rad + pa @ self.a.T + pb @ self.b.T
        return q, va @ self.a.T + vb @ self.b.T, aa @ self.a.T + ab @ self.b.T


def _basis(t: np.ndarray, period_s: float, harmonics: int):
    """Per quantity (position, velocity, acceleration): the (N, L) matrices multiplying a and b."""
    w = 2.0 * np.pi / period_s
    wl = w * np.arange(1, harmonics + 1)
    arg = np.outer(t, wl)
    s, c = np.sin(arg), np.cos(arg)
    return ((s / wl, (1.0 - c) / wl), (c, s), (-s * wl, c * wl))


@dataclass
class Excitation:
    """An optimised excitation and how well it conditions the regressor."""

    trajectory: FourierTrajectory
    condition_number: float
    initial_condition_number: float
    n_base: int
    moving: np.ndarray
    iterations: int
    message: str


def _rest_constraints(harmonics: int) -> np.ndarray:
    """(2, 2L) rows of the equalities sum a = 0, sum l b = 0 on one joint's (a, b)."""
    lv = np.arange(1, harmonics + 1, dtype=float)
    return np.array([np.concatenate([np.ones(harmonics), np.zeros(harmonics)]),
                     np.concatenate([np.zeros(harmonics), lv])])


def optimise(regressor: Regressor, limits: ExcitationLimits, q_start_rad: np.ndarray, moving: np.ndarray,
             period_s: float = 10.0, harmonics: int = 5, n_samples: int = 100, iterations: int = 60,
             seed: int = 0) -> Excitation:
    """The Fourier excitation of the `moving` joints (bool mask) within `limits`, starting and
    ending at rest at q_start_rad, that minimises cond(base regressor) over n_samples per period."""
    from scipy.optimize import LinearConstraint, minimize

    q_start = np.asarray(q_start_rad, dtype=float)
    moving = np.asarray(moving, dtype=bool)
    nq = len(q_start)
    if not moving.any():
        raise InputError('no joint to excite')
    lo, hi = limits.lower_rad, limits.upper_rad
    outside = [i for i in range(nq) if not lo[i] <= q_start[i] <= hi[i]]
    if outside:
        raise InputError('the start position is outside the excitation range (limits less clearance) of joint(s) '
                         + ', '.join(str(i + 1) for i in outside))
    if not (np.isfinite(period_s) and period_s > 0) or not 1 <= harmonics <= MAX_HARMONICS:
        raise InputError(f'the period must be > 0 s and harmonics from 1 to {MAX_HARMONICS}, got {period_s!r}, '
                         f'{harmonics!r}')
    t = np.linspace(0.0, period_s, n_samples, endpoint=False)
    t_check = np.linspace(0.0, period_s, max(20 * harmonics * 8, 400), endpoint=False)
    (pa, pb), (va, vb), (aa, ab) = _basis(t_check, period_s, harmonics)
    joints = np.flatnonzero(moving)
    k = len(joints)
    nx = 2 * harmonics * k
    # x = [a_j, b_j] per moving joint j, concatenated.
    rows, lows, highs = [], [], []
    for n, j in enumerate(joints):
        for (ma, mb), low, high in (((pa, pb), lo[j] - q_start[j], hi[j] - q_start[j]),
                                    ((va, vb), -limits.velocity_rad_s[j], limits.velocity_rad_s[j]),
                                    ((aa, ab), -limits.acceleration_rad_s2[j], limits.acceleration_rad_s2[j])):
            block = np.zeros((len(t_check), nx))
            block[:, 2 * harmonics * n:2 * harmonics * (n + 1)] = np.hstack([ma, mb])
            rows.append(block)
            lows.append(np.full(len(t_check), low))
            highs.append(np.full(len(t_check), high))
    a_ineq = np.vstack(rows)
    lb, ub = np.concatenate(lows), np.concatenate(highs)
    rest = _rest_constraints(harmonics)
    a_eq = np.zeros((2 * k, nx))
    for n in range(k):
        a_eq[2 * n:2 * n + 2, 2 * harmonics * n:2 * harmonics * (n + 1)] = rest
    base = base_parameters(regressor, limits.lower_rad, limits.upper_rad, limits.velocity_rad_s,
                           moving=moving, q_rest=q_start, seed=seed)
    cols = base.independent

    def trajectory(x: np.ndarray) -> FourierTrajectory:
        a = np.zeros((nq, harmonics))
        b = np.zeros((nq, harmonics))
        xs = x.reshape(k, 2, harmonics)
        a[joints], b[joints] = xs[:, 0], xs[:, 1]
        return FourierTrajectory(q_start, a, b, period_s)

    def cost(x: np.ndarray) -> float:
        w = regressor.stacked(*trajectory(x).evaluate(t))[:, cols]
        # eigenvalues of the normal matrix: an SVD of the tall regressor costs ten times more
        ev = np.linalg.eigvalsh(w.T @ w)
        return float(0.5 * np.log(ev[-1] / max(ev[0], ev[-1] * 1e-300)))

    rng = np.random.default_rng(seed)
    x0 = rng.normal(size=nx)
    # onto the rest equalities, then scaled into the bounds (which contain x = 0)
    x0 -= np.linalg.pinv(a_eq) @ (a_eq @ x0)
    y = a_ineq @ x0
    with np.errstate(divide='ignore', invalid='ignore'):
        room = np.where(y > 0, ub / y, np.where(y < 0, lb / y, np.inf))
    x0 *= 0.9 * float(np.min(room))
    start_cost = cost(x0)
    res = minimize(cost, x0, method='SLSQP',
                   constraints=[LinearConstraint(a_ineq, lb, ub), LinearConstraint(a_eq, 0.0, 0.0)],
                   options={'maxiter': iterations, 'ftol': 1e-4})
    x = res.x if cost(res.x) < start_cost else x0
    # SLSQP may end a hair outside a bound, and the bounds were checked on a grid: scale the
    # motion about q_start back inside them on a grid 50 times finer (x = 0 is feasible).
    fine = trajectory(x).evaluate(np.linspace(0.0, period_s, 50 * len(t_check) + 1))
    over = 1.0
    for values, low, high in ((fine[0] - q_start, lo - q_start, hi - q_start),
                              (fine[1], -limits.velocity_rad_s, limits.velocity_rad_s),
                              (fine[2], -limits.acceleration_rad_s2, limits.acceleration_rad_s2)):
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = np.where(values > 0, values / high, np.where(values < 0, values / low, 0.0))
        over = max(over, float(np.nanmax(ratio[:, joints])))
    x = x / over
    return Excitation(trajectory(x), float(np.exp(cost(x))), float(np.exp(start_cost)), base.count, moving,
                      int(res.nit), str(res.message))
