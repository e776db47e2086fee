"""Identification of a robot's dynamics from samples of its motion and drive torques.

`identify`: every link's standard parameters (the payload lumped into the last link) and
each joint's Coulomb and viscous friction; `identify_payload`: the payload alone (mass,
centre of mass, inertia in the tool frame) on the nominal arm, and the friction of the
joints that move. Both refuse data whose base regressor is too badly conditioned, naming the
joints that barely move or whose parameters the data determine worst.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rv12l_dynamics.identification.fit import LeastSquares, consistent_fit, least_squares
from rv12l_dynamics.identification.parameters import (
    N_INERTIAL, PARAMETER_NAMES, BaseParameters, Regressor, base_parameters, link_parameters, parameter_labels,
    placement_transform)
from rv12l_dynamics.identification.signals import IdentificationInputError, Samples
from rv12l_dynamics.robot.payload import Payload

MAX_CONDITION = 1e4
"""Largest condition number of the base regressor identified from by default."""

MIN_RANGE_RAD = np.radians(2.0)
"""A joint whose position spans less than this (rad) over the data barely moves."""


@dataclass
class Identification:
    """What was identified.

    Attributes:
        joint_names: Model joint order.
        parameters: Full parameter vector (parameters.Regressor's columns): link standard
            parameters (payload included in the last link), Coulomb N m, viscous N m s/rad.
        labels: Name of each parameter.
        base: The base parameters; least_squares: their fit, with standard deviations;
            base_labels: their names (a regrouped one by its leading standard parameter).
        condition_number: Of the base regressor of the data.
        payload: The identified payload (payload-only), else None.
        payload_std: Standard deviations of (mass kg, com x y z m) for the payload-only fit.
        n_samples: Samples fitted; warnings: lines about the data.
    """

    joint_names: tuple[str, ...]
    parameters: np.ndarray
    labels: list[str]
    base: BaseParameters
    least_squares: LeastSquares
    condition_number: float
    base_labels: list[str] = field(default_factory=list)
    payload: Payload | None = None
    payload_std: np.ndarray | None = None
    n_samples: int = 0
    warnings: list[str] = field(default_factory=list)

    @property
    def nq(self) -> int:
        return len(self.joint_names)

    @property
    def link_parameters(self) -> np.ndarray:
        return self.parameters[:self.nq * N_INERTIAL]

    @property
    def coulomb_nm(self) -> np.ndarray:
        return self.parameters[self.nq * N_INERTIAL:self.nq * (N_INERTIAL + 1)]

    @property
    def viscous_nm_s_rad(self) -> np.ndarray:
        return self.parameters[self.nq * (N_INERTIAL + 1):]


def nominal_parameters(robot) -> np.ndarray:
    """The nominal model's full parameter vector (no friction)."""
    return np.concatenate([link_parameters(robot.pin_model), np.zeros(2 * robot.nq)])


def motion_warnings(robot, samples: Samples) -> tuple[np.ndarray, list[str]]:
    """Which joints move (bool mask), and a line naming those that barely do."""
    span = np.ptp(samples.q, axis=0)
    moving = span >= MIN_RANGE_RAD
    lines = []
    if not moving.all():
        lines.append('joints barely moving (range under %.0f deg): ' % np.degrees(MIN_RANGE_RAD)
                     + ', '.join(f'{robot.joint_names[i]} ({np.degrees(span[i]):.2f} deg)'
                                 for i in np.flatnonzero(~moving)))
    return moving, lines


def _refuse_if_ill_conditioned(robot, cond: float, max_condition: float, ls: LeastSquares, base: BaseParameters,
                               labels: list[str], still: list[str]) -> None:
    if cond <= max_condition:
        return
    rel = ls.std / np.maximum(np.abs(ls.beta), 1e-9)
    worst = [labels[base.independent[i]] for i in np.argsort(-rel)[:3]]
    joints = sorted({w.split('.')[0] for w in worst}, key=robot.joint_names.index)
    raise IdentificationInputError(
        f'the data do not excite the parameters: condition number of the base regressor {cond:.3g} '
        f'(at most {max_condition:.3g}); '
        + (still[0] if still else f'least determined: {", ".join(worst)} (joints {", ".join(joints)})')
        + '; record an excitation (rv12l excite) or pass a larger --max-condition')


def identify(robot, samples: Samples, max_condition: float = MAX_CONDITION, seed: int = 0) -> Identification:
    """All link parameters and friction of `robot`'s chain from `samples` (module docstring)."""
    reg = Regressor(robot.pin_model)
    lim = robot.limits
    base = base_parameters(reg, lim.lower_rad, lim.upper_rad, lim.velocity_rad_s, seed=seed)
    rows = reg.rows(samples.q, samples.qd, samples.qdd)
    ls = least_squares(rows, samples.tau, base)
    labels = parameter_labels(robot.joint_names)
    _, still = motion_warnings(robot, samples)
    _refuse_if_ill_conditioned(robot, ls.condition_number, max_condition, ls, base, labels, still)
    nq = robot.nq
    friction = np.arange(nq * N_INERTIAL, nq * (N_INERTIAL + 2))
    pi = consistent_fit(rows, samples.tau, ls.joint_sigma_nm, nominal_parameters(robot),
                        bodies=[N_INERTIAL * j for j in range(nq)], friction=friction)
    return Identification(robot.joint_names, pi, labels, base, ls, ls.condition_number,
                          [labels[c] for c in base.independent], n_samples=len(samples),
                          warnings=list(samples.warnings) + still)


def identify_payload(robot, samples: Samples, max_condition: float = MAX_CONDITION) -> Identification:
    """The payload on the tool frame (mass, centre of mass, inertia) with the nominal arm, and
    the friction of the joints that move; the model's own payload is replaced."""
    bare = robot.with_payload(Payload.none())
    reg = Regressor(bare.pin_model)
    nq = robot.nq
    moving, still = motion_warnings(robot, samples)
    if not moving.any():
        raise IdentificationInputError('no joint moves (range under %.0f deg): nothing to identify the payload from'
                                       % np.degrees(MIN_RANGE_RAD))
    tool = bare.pin_model.frames[bare.tool_frame_id]
    link = tool.parentJoint - 1
    to_link = placement_transform(tool.placement)
    full = reg.rows(samples.q, samples.qd, samples.qdd)
    arm = nominal_parameters(bare)
    tau = samples.tau - full @ arm  # what the payload and the friction must explain
    fr = [nq * N_INERTIAL + i for i in np.flatnonzero(moving)] + [nq * (N_INERTIAL + 1) + i for i in np.flatnonzero(moving)]
    rows = np.concatenate([full[:, :, link * N_INERTIAL:(link + 1) * N_INERTIAL] @ to_link, full[:, :, fr]], axis=2)
    labels = [f'payload.{p}' for p in PARAMETER_NAMES]
    all_labels = parameter_labels(robot.joint_names)
    labels += [all_labels[i] for i in fr]
    # Every column of this small regressor that the data touch is kept: a combination a wrist
    # motion cannot separate shows in the condition number and is refused there.
    w = rows.reshape(-1, rows.shape[2])
    col = np.linalg.norm(w, axis=0)
    used = np.flatnonzero(col > 1e-8 * col.max())
    base = BaseParameters(used, np.zeros(0, dtype=int), np.zeros((len(used), 0)), np.setdiff1d(np.arange(w.shape[1]), used))
    ls = least_squares(rows, tau, base)
    _refuse_if_ill_conditioned(robot, ls.condition_number, max_condition, ls, base, labels, still)
    nominal = np.concatenate([_payload_params(robot.payload), np.zeros(len(fr))])
    x = consistent_fit(rows, tau, ls.joint_sigma_nm, nominal, bodies=[0], friction=np.arange(N_INERTIAL, len(nominal)))
    import pinocchio as pin

    body = pin.Inertia.FromDynamicParameters(x[:N_INERTIAL])
    payload = Payload(mass_kg=float(body.mass), com_m=tuple(body.lever), inertia_kgm2=_symmetric(body.inertia))
    params = arm.copy()
    params[link * N_INERTIAL:(link + 1) * N_INERTIAL] += to_link @ x[:N_INERTIAL]
    params[fr] = x[N_INERTIAL:]
    # mass and c = h / m to first order: the standard deviations of m and of h / m
    m, h = x[0], x[1:4]
    std = np.full(4, np.nan)
    if all(k in used for k in (0, 1, 2, 3)):
        pos = {c: i for i, c in enumerate(used)}
        sd = ls.std[[pos[k] for k in range(4)]]
        std[0] = sd[0]
        std[1:] = np.sqrt((sd[1:] / m) ** 2 + (h * sd[0] / m ** 2) ** 2)
    # (the joints that do not move are meant to stand still here: no warning for them)
    return Identification(robot.joint_names, params, all_labels, base, ls, ls.condition_number,
                          [labels[c] for c in base.independent], payload=payload,
                          payload_std=std, n_samples=len(samples), warnings=list(samples.warnings))


def _payload_params(payload: Payload) -> np.ndarray:
    import pinocchio as pin

    if payload.is_empty:
        return np.zeros(N_INERTIAL)
    return pin.Inertia(payload.mass_kg, np.array(payload.com_m), payload.inertia_matrix).toDynamicParameters()


def _symmetric(m: np.ndarray) -> np.ndarray:
    return 0.5 * (m + m.T)
