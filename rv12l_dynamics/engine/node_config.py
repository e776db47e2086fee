"""From node parameter values to the core's objects: pipeline config, payload, thresholds.

Kept apart from torque_node.py so that it is testable without rclpy, and so that bag replay
builds its pipeline from the same parameters file as the live node.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.engine.jumps import JumpThresholds
from rv12l_dynamics.engine.params import NODE_PARAMETERS, ParamSpec, positive
from rv12l_dynamics.robot.payload import Payload
from rv12l_dynamics.engine.pipeline import PipelineConfig
from rv12l_dynamics.engine.residual import ContactSupervisor

if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping

    from rv12l_dynamics.robot.model import RobotModel

JUMPS_PREFIX = 'jumps.'
EFFORT_PREFIX = 'effort_limits_nm.'


JUMP_THRESHOLD_SCALE = 1000.0
"""A jump threshold is at most this many times its default (derived from the URDF limits)."""

_STRICTER_HIGHER = frozenset({
    'limit_margin_rad', 'hysteresis_fraction', 'wrist_flip_zone_rad', 'wrist_enter_rad', 'wrist_leave_rad',
    'elbow_enter_rad', 'elbow_leave_rad', 'shoulder_enter_m', 'shoulder_leave_m', 'jacobian_enter',
    'jacobian_leave'})
"""Jump thresholds that warn sooner when raised (a wider margin or zone, an earlier singularity
entry, a later all-clear); the others (speeds, steps, rates, swing) warn sooner when lowered."""


def robot_parameters(robot: RobotModel) -> list[ParamSpec]:
    """The parameters whose names or defaults depend on the robot: per-joint maps. At run
    time an effort limit may only be lowered, and a jump threshold only made to warn sooner."""
    specs = [ParamSpec(f'{EFFORT_PREFIX}{joint}', float(limit),
                       f'Effort limit of {joint}, N m, for clamping and the torque checks. '
                       'Default, and the most it can be: the URDF <limit effort> (what the drive gives).',
                       check=_at_most_urdf(float(limit)), tighter='lower')
             for joint, limit in zip(robot.joint_names, robot.limits.effort_nm)]
    for name, value in JumpThresholds.for_robot(robot).as_parameters().items():
        base = name.partition('.')[0]
        specs.append(ParamSpec(f'{JUMPS_PREFIX}{name}', float(value), JumpThresholds.describe(name),
                               check=_positive_up_to(JUMP_THRESHOLD_SCALE * float(value)),
                               tighter='higher' if base in _STRICTER_HIGHER else 'lower'))
    return specs


def _positive_up_to(most: float):
    def check(value: float) -> str | None:
        if math.isfinite(value) and 0 < value <= most:
            return None
        return f'must be positive and at most {JUMP_THRESHOLD_SCALE:g} x its default ({most:g})'
    return check


def _at_most_urdf(urdf_nm: float):
    def check(value: float) -> str | None:
        reason = positive(value)
        if reason is None and value > urdf_nm:
            reason = (f'must be at most the URDF <limit effort> of {urdf_nm:g} N m: a larger feedforward '
                      'is more than the drive gives (raise it in the URDF if the drive can; or was the params '
                      'file made for another robot? leave its effort_limits_nm out, the URDF\'s then apply)')
        return reason
    return check


def full_parameter_table(robot: RobotModel | None = None) -> dict[str, ParamSpec]:
    """Every parameter of torque_node; the robot-dependent ones for `robot` (default: the RV12L)."""
    if robot is None:
        from rv12l_dynamics.robot.model import RobotModel

        robot = RobotModel.default()
    table = {p.name: p for p in NODE_PARAMETERS}
    table.update({p.name: p for p in robot_parameters(robot)})
    return table


def payload_from_params(values: Mapping[str, Any]) -> Payload:
    """The payload.* parameters' payload (the run-time changes of the torch)."""
    return Payload(mass_kg=values['payload.mass_kg'], com_m=tuple(values['payload.com_m']),
                   inertia_kgm2=tuple(values['payload.inertia_kgm2']))


def start_payload(values: Mapping[str, Any]) -> Payload:
    """The torch at start-up: payload_file's when given, else the payload.* parameters."""
    if not values.get('payload_file'):
        return payload_from_params(values)
    from rv12l_dynamics.identification import modelfile

    path = values['payload_file']
    try:
        mf = modelfile.read(path)
        if mf.tool_link != values['tool_link']:
            raise InputError(f'{path} gives the payload on {mf.tool_link!r}, the chain ends at tool_link '
                             f'{values["tool_link"]!r}')
        table = {p.name: p for p in NODE_PARAMETERS}
        # The bounds a payload.* parameter has hold for the file's values too.
        table['payload.mass_kg'].validate(mf.payload.mass_kg)
        table['payload.com_m'].validate(list(mf.payload.com_m))
        table['payload.inertia_kgm2'].validate([float(x) for x in np.linalg.eigvalsh(mf.payload.inertia_matrix)])
    except InputError as err:
        raise InputError(f'parameter payload_file: {err}') from None
    return mf.payload


def thresholds_from_params(values: Mapping[str, Any], robot: RobotModel) -> JumpThresholds:
    return JumpThresholds.from_mapping(robot, {k[len(JUMPS_PREFIX):]: v for k, v in values.items()
                                               if k.startswith(JUMPS_PREFIX)})


ROS_OWN_PARAMETERS = ('use_sim_time', 'qos_overrides.', 'start_type_description_service')
"""Parameters rclpy itself declares or reads (not torque_node's, not to be reported)."""

ROS_FIXED_AT_START_UP = {
    'use_sim_time': 'switched at run time, the node clock would wait for /clock: no control cycles, no commands',
}
"""Parameters rclpy declares changeable that torque_node refuses to change at run time, and why
(rclpy's qos_overrides and start_type_description_service are read-only already)."""


def refuse_fixed_ros_parameters(updates: Mapping[str, Any], start_up: Mapping[str, Any]) -> None:
    """InputError if a run-time change sets one of ROS_FIXED_AT_START_UP to another value."""
    for name, why in ROS_FIXED_AT_START_UP.items():
        if name in updates and updates[name] != start_up.get(name):
            was = start_up.get(name)
            was = str(was).lower() if isinstance(was, bool) else repr(was)
            raise InputError(f'parameter {name} is fixed at start-up (started with {was}; '
                             f'{why}): restart the node to change it')


def undeclared_parameters(names: Iterable[str], table: Mapping[str, ParamSpec], robot: RobotModel) -> list[str]:
    """The names given (params file, -p) that torque_node does not declare, sorted: rclpy
    ignores them, and so do the node and replay, saying so. A per-joint name that matches no
    joint of the chain (`effort_limits_nm.joint1` for joint_1) is a typo that would silently
    leave the default limit in force: InputError."""
    unknown = sorted(n for n in names if n not in table and not n.startswith(ROS_OWN_PARAMETERS))
    kinds = {n[len(JUMPS_PREFIX):].split('.')[0] for n in table if n.startswith(JUMPS_PREFIX)}
    for name in unknown:
        if name.startswith(JUMPS_PREFIX) and name[len(JUMPS_PREFIX):].split('.')[0] not in kinds:
            raise InputError(f'parameter {name} is not a jump threshold (`rv12l params` lists them)')
        if name.startswith((EFFORT_PREFIX, JUMPS_PREFIX)):
            raise InputError(f'parameter {name} names no joint of the chain ({", ".join(robot.joint_names)})')
    return unknown


def config_from_params(values: Mapping[str, Any], robot: RobotModel) -> PipelineConfig:
    limits = np.array([values.get(f'{EFFORT_PREFIX}{j}', robot.limits.effort_nm[i])
                       for i, j in enumerate(robot.joint_names)], dtype=float)
    return PipelineConfig(
        command_source=values['command_source'],
        joint_state_timeout_s=values['joint_state_timeout_s'],
        trajectory_timeout_s=values['trajectory_timeout_s'],
        wrench_timeout_s=values['wrench_timeout_s'],
        stale_behavior=values['stale_behavior'],
        clamp_efforts=values['clamp_efforts'],
        effort_limits_nm=limits * values['effort_limit_scale'],
        joint_state_limit_margin_rad=values['joint_state_limit_margin_rad'],
        trajectory_velocity_margin=values['trajectory_velocity_margin'],
        friction_feedforward=values.get('friction_feedforward', True),
        control_rate_hz=values['control_rate_hz'],
        preview_on_jump=values['preview.on_jump'],
    )


def default_values(table: Mapping[str, ParamSpec]) -> dict[str, Any]:
    return {name: spec.default for name, spec in table.items()}


def robot_from_params(values: Mapping[str, Any]) -> RobotModel:
    """The RobotModel torque_node builds from its parameters: robot_description, else
    urdf_path, else the bundled RV12L; the chain base_link -> tool_link, gravity, payload
    (start_payload: payload_file's or payload.*); the link inertias of model_file when given."""
    from rv12l_dynamics.robot.model import RobotModel, default_urdf_path

    source = values['robot_description'] or values['urdf_path'] or default_urdf_path()
    robot = RobotModel(source, values['base_link'], values['tool_link'], start_payload(values),
                       values['gravity_m_s2'])
    if values.get('model_file'):
        from rv12l_dynamics.identification import modelfile

        robot = modelfile.apply(modelfile.read(values['model_file']), robot, payload=False)
    return robot


def command_joints(values: Mapping[str, Any], robot: RobotModel) -> tuple[str, ...]:
    """The joints parameter resolved as torque_node does: the order of the effort command
    array; every joint of the chain, base to tool, when it is empty or [""]."""
    from rv12l_dynamics.errors import InputError

    joints = [j for j in values['joints'] if j]
    if not joints:
        return robot.joint_names
    unknown = [j for j in joints if j not in robot.joint_names]
    if unknown:
        raise InputError(f'parameter joints: {", ".join(unknown)} not in the chain '
                         f'({", ".join(robot.joint_names)})')
    if sorted(joints) != sorted(robot.joint_names):
        raise InputError('parameter joints must list every joint of the chain once')
    return tuple(joints)


def contact_from_params(values: Mapping[str, Any], robot: RobotModel) -> ContactSupervisor | None:
    """The torque-residual supervisor the contact.* parameters ask for (None: switched off)."""
    if not values['contact.enabled']:
        return None
    given = [float(x) for x in values['contact.threshold_nm']]
    if given == [0.0]:
        thresholds = values['contact.threshold_fraction'] * robot.limits.effort_nm
    elif len(given) != robot.nq or not all(math.isfinite(x) and x > 0 for x in given):
        raise InputError(f'parameter contact.threshold_nm: {robot.nq} thresholds > 0 N m, one per joint '
                         f'({", ".join(robot.joint_names)}), or [0.0] for contact.threshold_fraction; '
                         f'got {given[:12]}')
    else:
        thresholds = np.array(given)
    return ContactSupervisor(robot, thresholds, hold_s=values['contact.hold_s'],
                             gain_per_s=values['contact.gain_per_s'])
