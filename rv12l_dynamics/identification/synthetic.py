"""A ground-truth robot that differs from the nominal model, and what its sensors would report.

For tests and demonstrations of the identification: every link's mass, centre of mass and
inertia are changed (the inertia scaled and given an extra box-shaped part, so that it stays
physically consistent), the payload is another torch, and the joints have Coulomb and
viscous friction (the nominal model has none).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from rv12l_dynamics.identification.parameters import link_parameters
from rv12l_dynamics.robot.friction import friction_torque
from rv12l_dynamics.robot.payload import Payload

TRUE_PAYLOAD = Payload(mass_kg=9.5, com_m=(0.01, -0.02, 0.14), inertia_kgm2=(0.05, 0.045, 0.02))
"""The torch the ground-truth robot carries (the nominal model's is 12 kg at 0.10 m)."""

TRUE_COULOMB_NM = np.array([28.0, 35.0, 18.0, 5.0, 4.0, 2.5])
TRUE_VISCOUS_NM_S_RAD = np.array([14.0, 20.0, 9.0, 2.0, 1.5, 0.8])


@dataclass
class GroundTruth:
    """The true robot: standard link parameters (payload included), friction.

    Attributes:
        model: Its Pinocchio model (the nominal kinematics, the true inertias).
        coulomb_nm, viscous_nm_s_rad: (nq,) friction coefficients, N m and N m s/rad.
        payload: The payload it carries (part of model's last link).
    """

    model: pin.Model
    coulomb_nm: np.ndarray
    viscous_nm_s_rad: np.ndarray
    payload: Payload

    @property
    def parameters(self) -> np.ndarray:
        """The full parameter vector of parameters.Regressor: links, then fc, then fv."""
        return np.concatenate([link_parameters(self.model), self.coulomb_nm, self.viscous_nm_s_rad])

    def torque(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Drive torques, N m, (N, nq): rigid-body dynamics plus friction."""
        data = self.model.createData()
        rigid = np.array([pin.rnea(self.model, data, a, b, c) for a, b, c in zip(q, qd, qdd)])
        return rigid + friction_torque(qd, self.coulomb_nm, self.viscous_nm_s_rad)


def ground_truth(nominal, seed: int = 7, payload: Payload = TRUE_PAYLOAD, arm_changed: bool = True) -> GroundTruth:
    """A GroundTruth from the nominal RobotModel: links changed by up to 20 % in mass, 3 cm in
    centre of mass, 25 % in inertia (unless not arm_changed), the given payload, friction."""
    rng = np.random.default_rng(seed)
    bare = nominal.with_payload(Payload.none()).pin_model
    loaded = nominal.with_payload(payload).pin_model
    truth = pin.Model(loaded)
    for j in range(1, bare.njoints):
        link = bare.inertias[j]
        if arm_changed:
            box = pin.Inertia.FromBox(link.mass * 0.1, *rng.uniform(0.05, 0.3, size=3))
            inertia = link.inertia * rng.uniform(0.75, 1.25) + box.inertia
            link = pin.Inertia(link.mass * rng.uniform(0.8, 1.2), link.lever + rng.uniform(-0.03, 0.03, size=3),
                               inertia)
        params = (link.toDynamicParameters() + loaded.inertias[j].toDynamicParameters()
                  - bare.inertias[j].toDynamicParameters())
        truth.inertias[j] = pin.Inertia.FromDynamicParameters(params)
    return GroundTruth(truth, TRUE_COULOMB_NM.copy(), TRUE_VISCOUS_NM_S_RAD.copy(), payload)


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the white noise on what the drives report: position rad,
    velocity rad/s, effort N m (per joint or one for all)."""

    position_rad: float | np.ndarray = 2e-5
    velocity_rad_s: float | np.ndarray = 2e-3
    effort_nm: float | np.ndarray = (2.0, 3.0, 1.5, 0.4, 0.3, 0.2)



def record_bag(truth: GroundTruth, joint_names, motion, duration_s: float, path, noise: SensorNoise = SensorNoise(),
               rate_hz: float = 250.0, seed: int = 0, gaps_s=(), storage: str = 'sqlite3'):
    """A bag of what the true robot's drives report while following `motion` (t_s -> (q, qd,
    qdd), rad, rad/s, rad/s^2, t from the first state) for duration_s: /joint_states with
    position, velocity and effort (its torque) plus white noise, at rate_hz
    (bags.tracking.write_recording, the bag writer of `rv12l plan -o`)."""
    from rv12l_dynamics.bags.tracking import Recording, write_recording

    rng = np.random.default_rng(seed)
    n = len(joint_names)
    sd = [np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in
          (noise.position_rad, noise.velocity_rad_s, noise.effort_nm)]
    start = [None]

    def states(t_s: float):
        if start[0] is None:
            start[0] = t_s
        q, qd, qdd = (np.atleast_2d(a) for a in motion(t_s - start[0]))
        tau = truth.torque(q, qd, qdd)[0]
        return (q[0] + rng.normal(size=n) * sd[0], qd[0] + rng.normal(size=n) * sd[1],
                tau + rng.normal(size=n) * sd[2])

    rec = Recording(tuple(joint_names), states=states, states_duration_s=duration_s, state_rate_hz=rate_hz,
                    gaps_s=gaps_s)
    return write_recording(rec, path, storage)
