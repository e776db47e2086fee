"""How well a model predicts the measured torques: per-joint RMS residuals on a recording."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rv12l_dynamics.identification.parameters import Regressor
from rv12l_dynamics.identification.signals import Samples


@dataclass
class Validation:
    """Per-joint RMS of measured minus predicted torque, N m, for the nominal and the
    identified model, and the torques themselves (for the report page)."""

    rms_nominal_nm: np.ndarray
    rms_identified_nm: np.ndarray
    t_s: np.ndarray
    measured_nm: np.ndarray
    nominal_nm: np.ndarray
    identified_nm: np.ndarray

    def as_dict(self) -> dict:
        return {'rms_nominal_nm': self.rms_nominal_nm.tolist(), 'rms_identified_nm': self.rms_identified_nm.tolist(),
                'n_samples': int(len(self.t_s))}


def validate(model, samples: Samples, nominal: np.ndarray, identified: np.ndarray) -> Validation:
    """Residuals of two full parameter vectors (parameters.Regressor's columns) on `samples`;
    `model` is the Pinocchio model whose kinematics the regressor uses."""
    rows = Regressor(model).rows(samples.q, samples.qd, samples.qdd)
    tau_nom = rows @ nominal
    tau_id = rows @ identified
    rms = lambda pred: np.sqrt(np.mean((samples.tau - pred) ** 2, axis=0))  # noqa: E731
    return Validation(rms(tau_nom), rms(tau_id), samples.t_s, samples.tau, tau_nom, tau_id)
