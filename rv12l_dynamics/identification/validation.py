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

    contact_threshold_nm: np.ndarray | None = None
    """Per joint, CONTACT_MARGIN times the largest torque residual the node's contact observer
    (engine/residual.py) leaves on the validation recording with the identified model: thresholds
    for torque_node's contact.threshold_nm that this motion does not reach."""

    def as_dict(self) -> dict:
        d = {'rms_nominal_nm': self.rms_nominal_nm.tolist(), 'rms_identified_nm': self.rms_identified_nm.tolist(),
             'n_samples': int(len(self.t_s))}
        if self.contact_threshold_nm is not None:
            d['contact_threshold_nm'] = self.contact_threshold_nm.tolist()
        return d


CONTACT_MARGIN = 2.0
"""Contact thresholds are this many times the largest observer residual of the validation bag."""


def contact_thresholds(identified_robot, samples: Samples) -> np.ndarray:
    """CONTACT_MARGIN x max |r| per joint of the momentum observer (the node's, with the
    identified model and its friction) over `samples` (N m)."""
    from rv12l_dynamics.engine.residual import ContactSupervisor

    sup = ContactSupervisor(identified_robot)
    obs = sup.observer.observe(sup.observer_state, samples.t_s, samples.q, samples.qd, samples.tau)
    judged = obs.r_nm if obs.valid is None else obs.r_nm[obs.valid]
    return CONTACT_MARGIN * np.max(np.abs(judged), axis=0)


def validate(model, samples: Samples, nominal: np.ndarray, identified: np.ndarray) -> Validation:
    """Residuals of two full parameter vectors (parameters.Regressor's columns) on `samples`;
    `model` is the Pinocchio model whose kinematics the regressor uses."""
    rows = Regressor(model).rows(samples.q, samples.qd, samples.qdd)
    tau_nom = rows @ nominal
    tau_id = rows @ identified
    rms = lambda pred: np.sqrt(np.mean((samples.tau - pred) ** 2, axis=0))  # noqa: E731
    return Validation(rms(tau_nom), rms(tau_id), samples.t_s, samples.tau, tau_nom, tau_id)
