"""Joint friction of an identified model: Coulomb and viscous, per joint."""

from __future__ import annotations

import numpy as np

FRICTION_VELOCITY_RAD_S = 0.01
"""Coulomb friction is fc * tanh(qd / FRICTION_VELOCITY_RAD_S): a sign smoothed over this speed,
rad/s, so that the noise of a velocity estimate at rest does not flip a full fc."""


def coulomb_sign(qd_rad_s: np.ndarray) -> np.ndarray:
    """The smoothed sign the Coulomb friction term multiplies (dimensionless)."""
    return np.tanh(np.asarray(qd_rad_s, dtype=float) / FRICTION_VELOCITY_RAD_S)


def friction_torque(qd_rad_s: np.ndarray, coulomb_nm: np.ndarray, viscous_nm_s_rad: np.ndarray) -> np.ndarray:
    """Friction torque, N m, of velocities (..., nq): fc tanh(qd / v0) + fv qd."""
    qd = np.asarray(qd_rad_s, dtype=float)
    return np.asarray(coulomb_nm) * coulomb_sign(qd) + np.asarray(viscous_nm_s_rad) * qd
