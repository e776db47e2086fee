"""Jump detection on a joint-space motion, one sample at a time, shared by the node, planner and replay."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, fields, replace as _replace
from enum import Enum, IntEnum
import math
import re
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.engine.singularity import ScreenUnavailable, SingularityScreen, sure
from rv12l_dynamics.robot.ik import geometric_branch

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Mapping, Sequence

    from rv12l_dynamics.robot.model import RobotModel

TWO_PI = 2.0 * math.pi

# How the per-joint defaults follow from the URDF limits (see JumpThresholds.for_robot).
POSITION_JUMP_TIME_S = 0.1
"""Absolute position jump default: the distance a joint covers at full URDF speed in 0.1 s."""
ACCELERATION_RAMP_S = 0.2
"""Acceleration limit default: URDF speed reached from rest in 0.2 s (URDFs carry no
acceleration limits; 0.2 s is typical of industrial arms of the RV12L's size)."""
TORQUE_STEP_FRACTION = 0.2
"""Torque step default: 20 % of the URDF effort limit between two consecutive samples."""
TORQUE_RATE_TIME_S = 0.05
"""Torque rate default: the full URDF effort built up in 50 ms (effort / 0.05 s)."""
LIMIT_MARGIN_FRACTION = 0.02
"""Joint-limit proximity default: 2 % of the joint's range from either limit."""
SHOULDER_FRACTION = 0.05
"""Shoulder singularity default: wrist centre within 5 % of the arm length of axis 1."""


AFTER_A_GAP = ('the output stepped after a gap between samples (a stalled loop, a paused input, or samples '
               'too coarse for this check)')
"""In a position jump's cause where only the absolute cap flagged a move within the speed bound
(engine/diagnostics.py gives it its own remedy)."""


class JumpKind(str, Enum):
    """What a JumpEvent is about."""

    POSITION_JUMP = 'position_jump'
    VELOCITY = 'velocity'
    ACCELERATION = 'acceleration'
    TORQUE_STEP = 'torque_step'
    TORQUE_RATE = 'torque_rate'
    BRANCH_FLIP = 'branch_flip'
    WRIST_FLIP = 'wrist_flip'
    SINGULARITY = 'singularity'
    JOINT_LIMIT = 'joint_limit'
    LIMIT_PROXIMITY = 'limit_proximity'
    WRAP = 'wrap'
    INVALID_INPUT = 'invalid_input'


class Severity(IntEnum):
    """Event severity, numbered like diagnostic_msgs/DiagnosticStatus levels."""

    WARN = 1
    ERROR = 2


@dataclass(frozen=True)
class JumpEvent:
    """One finding of the detector.

    Attributes:
        t_s: Sample time, s (the caller's clock: ROS time for the node, trajectory time
            for the planner, bag time for replay).
        index: Sample index, counting every update() call from 0 (or the last reset()).
        joint: The joint it concerns, or None for the whole arm (a branch flip, the Jacobian).
        kind: What was found.
        cause: One sentence for a person: what happened, how big, against what threshold.
        magnitude: The measured value, in `unit`.
        threshold: The threshold it crossed, in `unit` (for JOINT_LIMIT: magnitude is q, threshold the limit).
        unit: Unit of magnitude and threshold ('rad', 'rad/s', 'rad/s^2', 'N m', 'N m/s',
            'm', '1' for a ratio or '' for invalid input).
        severity: WARN or ERROR.
        joints: Every joint the event concerns (a flip moves several), most moved first.
        point: For a step the trajectory itself makes (see JumpDetector.classify_trajectory):
            the index of the trajectory point it goes to (0: from the start state to the
            first point); None when it was found from sampled differences.
        t_from_start_s: Sample time from the start of the trajectory in force (its header
            stamp), or from the first cycle when none is, s; None when the caller gave no origin.
    """

    t_s: float
    index: int
    joint: str | None
    kind: JumpKind
    cause: str
    magnitude: float
    threshold: float
    unit: str
    severity: Severity
    joints: tuple[str, ...] = ()
    point: int | None = None
    t_from_start_s: float | None = None


@dataclass(frozen=True)
class StepClass:
    """What one step of a motion is, read from its two ends (two trajectory points, or two
    samples of the planner), so that its name does not depend on where samples fall.

    Attributes:
        kind: BRANCH_FLIP (shoulder or elbow changed; or the wrist label without the flip's
            swing), WRIST_FLIP (q5 changes sign while q4 and q6 swing opposite ways by about
            pi), WRAP (a joint changes by whole turns) or POSITION_JUMP.
        severity: ERROR when a joint cannot cover the step in its time at full speed, else WARN.
        joints: Joints that jump (or, for a continuous flip, that take part), most moved first.
        cause: One sentence for a person.
        magnitude, threshold, unit: The largest joint step and its threshold, rad.
        branch_before, branch_after: IK branch labels ('front/up/noflip') either side, or ''.
        point: Trajectory point the step goes to (None between planner samples).
        t_from_start_s: Time of the point the step leaves, s from the trajectory start.
        begin_s, end_s: The step's time span on the caller's clock, s (the spline segment).
    """

    kind: JumpKind
    severity: Severity
    joints: tuple[str, ...]
    cause: str
    magnitude: float
    threshold: float
    unit: str = 'rad'
    branch_before: str = ''
    branch_after: str = ''
    point: int | None = None
    t_from_start_s: float | None = None
    begin_s: float = -math.inf
    end_s: float = math.inf


@dataclass(frozen=True)
class CheckState:
    """Current state of one check, for diagnostics.

    Attributes:
        kind: The check.
        active: What is in the condition now (joint names, or 'wrist'/'elbow'/'shoulder'/
            'jacobian' for singularities, or input field names); empty for checks that
            only report instants (position jumps, torque steps, flips, wraps).
        count: Events of this kind since the start or last reset().
        last: The latest event of this kind, or None.
    """

    kind: JumpKind
    active: tuple[str, ...]
    count: int
    last: JumpEvent | None


def _per_joint(unit: str, doc: str) -> Any:
    return field(metadata={'unit': unit, 'per_joint': True, 'doc': doc})


def _scalar(default: float, unit: str, doc: str) -> Any:
    return field(default=default, metadata={'unit': unit, 'per_joint': False, 'doc': doc})


@dataclass(frozen=True)
class JumpThresholds:
    """Every threshold of the JumpDetector: one table, validated, usable as ROS parameters.

    Per-joint fields are maps keyed by joint name; build a complete set from a robot with
    `JumpThresholds.for_robot(robot)`, change it with `replace(**changes)` (a value per
    joint or one value for all) or `updated({'torque_step_nm.joint_2': 150.0})` (flat
    ROS-parameter names). Every value must be positive and finite; an invalid change raises
    InputError with the reason, so a parameter callback can reject it.
    """

    position_jump_rad: Mapping[str, float] = _per_joint(
        'rad', 'Absolute position jump between two samples (MoveIt-style absolute jump '
        f'threshold). Default: URDF velocity limit x {POSITION_JUMP_TIME_S} s.')
    velocity_rad_s: Mapping[str, float] = _per_joint(
        'rad/s', 'Speed above which a velocity spike is reported (ERROR). Default: URDF velocity limit.')
    acceleration_rad_s2: Mapping[str, float] = _per_joint(
        'rad/s^2', 'Acceleration above which a spike is reported (WARN). Default: URDF '
        f'velocity limit / {ACCELERATION_RAMP_S} s (URDFs have no acceleration limits).')
    torque_step_nm: Mapping[str, float] = _per_joint(
        'N m', 'Torque change between two samples reported as a torque step (ERROR). '
        f'Default: {TORQUE_STEP_FRACTION} x URDF effort limit.')
    torque_rate_nm_s: Mapping[str, float] = _per_joint(
        'N m/s', 'Torque rate |dtau/dt| reported as too fast (WARN). Default: URDF effort '
        f'limit / {TORQUE_RATE_TIME_S} s.')
    limit_margin_rad: Mapping[str, float] = _per_joint(
        'rad', 'Distance to a position limit reported as limit proximity (WARN). Default: '
        f'{LIMIT_MARGIN_FRACTION} x the joint range.')
    position_jump_factor: float = _scalar(
        1.5, '1', 'Relative position jump threshold: a step above factor x velocity limit x dt '
        'is a jump (the joint cannot get there at full speed). Below 1 flags legal motions.')
    hysteresis_fraction: float = _scalar(
        0.1, '1', 'A velocity, acceleration, torque-rate or limit condition clears only once '
        'the value is this fraction back inside its threshold, so noise does not chatter.')
    wrist_flip_swing_rad: float = _scalar(
        math.pi / 2, 'rad', 'A wrist flip is joint 5 changing sign while joints 4 and 6 '
        'swing opposite ways by at least this much each (a full flip is about pi).')
    wrist_flip_zone_rad: float = _scalar(
        0.2, 'rad', 'Half-width of the band around q5 = 0 that a flip may take to cross; '
        'joint 4 and 6 swings are measured from the last sample outside it.')
    wrist_enter_rad: float = _scalar(
        math.radians(5.0), 'rad', 'Wrist singularity entered: axes 4 and 6 closer than this to parallel.')
    wrist_leave_rad: float = _scalar(
        math.radians(7.5), 'rad', 'Wrist singularity left: axes 4 and 6 farther than this from parallel.')
    elbow_enter_rad: float = _scalar(
        math.radians(5.0), 'rad', 'Elbow singularity entered: the forearm (joint 3 to wrist '
        'centre) closer than this angle to the line of joints 2-3 (stretched or folded).')
    elbow_leave_rad: float = _scalar(
        math.radians(7.5), 'rad', 'Elbow singularity left: forearm farther than this from the line of joints 2-3.')
    shoulder_enter_m: float = _scalar(
        0.066, 'm', 'Shoulder singularity entered: wrist centre closer than this to axis 1. '
        f'Default: {SHOULDER_FRACTION} x the arm length (joint 2 to wrist centre).')
    shoulder_leave_m: float = _scalar(
        0.099, 'm', 'Shoulder singularity left: wrist centre farther than this from axis 1 '
        '(default 1.5 x the enter value).')
    jacobian_enter: float = _scalar(
        0.005, '1', 'Singularity entered: inverse condition number of the tool Jacobian '
        '(linear rows divided by the arm length) below this. Reported as its own event only '
        'for arms without a spherical wrist; otherwise shown with the geometric checks.')
    jacobian_leave: float = _scalar(
        0.0075, '1', 'Singularity left: inverse condition number of the scaled Jacobian above this.')

    def __post_init__(self) -> None:
        names: tuple[str, ...] | None = None
        for f in fields(self):
            value = getattr(self, f.name)
            unit = f.metadata['unit']
            if f.metadata['per_joint']:
                if not hasattr(value, 'items'):
                    raise InputError(f'jump threshold {f.name} must map joint names to values ({unit}), got {value!r}')
                clean = {}
                for joint, v in value.items():
                    clean[str(joint)] = _positive(f'{f.name}.{joint}', v, unit)
                keys = tuple(clean)
                if names is None:
                    names = keys
                elif set(keys) != set(names):
                    raise InputError(f'jump threshold {f.name} names joints {", ".join(keys)}; '
                                     f'expected {", ".join(names)}')
                object.__setattr__(self, f.name, MappingProxyType({n: clean[n] for n in names}))
            else:
                object.__setattr__(self, f.name, _positive(f.name, value, unit))
        for enter, leave in (('wrist_enter_rad', 'wrist_leave_rad'), ('elbow_enter_rad', 'elbow_leave_rad'),
                             ('shoulder_enter_m', 'shoulder_leave_m'), ('jacobian_enter', 'jacobian_leave')):
            if not getattr(self, leave) > getattr(self, enter):
                raise InputError(f'jump threshold {leave} ({getattr(self, leave):g}) must be greater than '
                                 f'{enter} ({getattr(self, enter):g}): the gap is the hysteresis')
        if self.hysteresis_fraction >= 1.0:
            raise InputError(f'jump threshold hysteresis_fraction must be below 1, got {self.hysteresis_fraction:g}')

    @classmethod
    def for_robot(cls, robot: RobotModel, **changes: Any) -> JumpThresholds:
        """Defaults derived from the robot's URDF limits and geometry, then `changes`."""
        lim = robot.limits
        names = robot.joint_names

        def per_joint(values: np.ndarray) -> dict[str, float]:
            # Rounded so that 2.4 / 0.2 reads 12.0 in a parameter listing, not 11.999999999999998.
            return {n: round(float(v), 9) for n, v in zip(names, values)}

        base = {
            'position_jump_rad': per_joint(lim.velocity_rad_s * POSITION_JUMP_TIME_S),
            'velocity_rad_s': per_joint(lim.velocity_rad_s),
            'acceleration_rad_s2': per_joint(lim.velocity_rad_s / ACCELERATION_RAMP_S),
            'torque_step_nm': per_joint(lim.effort_nm * TORQUE_STEP_FRACTION),
            'torque_rate_nm_s': per_joint(lim.effort_nm / TORQUE_RATE_TIME_S),
            'limit_margin_rad': per_joint((lim.upper_rad - lim.lower_rad) * LIMIT_MARGIN_FRACTION),
        }
        geometry = _WristGeometry.of(robot)
        if geometry is not None:
            base['shoulder_enter_m'] = SHOULDER_FRACTION * geometry.arm_length_m
            base['shoulder_leave_m'] = 1.5 * base['shoulder_enter_m']
        return cls(**base).replace(**changes)

    @classmethod
    def from_mapping(cls, robot: RobotModel, mapping: Mapping[str, Any]) -> JumpThresholds:
        """The robot's defaults updated from flat parameter names (see `updated`)."""
        return cls.for_robot(robot).updated(mapping)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.velocity_rad_s)

    def replace(self, **changes: Any) -> JumpThresholds:
        """A validated copy with `changes`; a per-joint field takes a map of some joints or one number for all."""
        known = {f.name: f for f in fields(self)}
        values = {name: getattr(self, name) for name in known}
        for name, value in changes.items():
            if name not in known:
                raise InputError(f'unknown jump threshold {name!r} (known: {", ".join(known)})')
            if known[name].metadata['per_joint']:
                merged = dict(values[name])
                if hasattr(value, 'items'):
                    for joint, v in value.items():
                        if joint not in merged:
                            raise InputError(f'jump threshold {name}: unknown joint {joint!r} '
                                             f'(joints: {", ".join(merged)})')
                        merged[joint] = v
                else:
                    merged = dict.fromkeys(merged, value)
                value = merged
            values[name] = value
        return type(self)(**values)

    def updated(self, mapping: Mapping[str, Any]) -> JumpThresholds:
        """A validated copy from flat names: 'position_jump_factor' or 'torque_step_nm.joint_2'.

        A parameter callback passes the changed parameters (prefix stripped) and turns an
        InputError into a rejection with its message as the reason.
        """
        changes: dict[str, Any] = {}
        for key, value in mapping.items():
            name, _, joint = key.partition('.')
            if joint:
                changes.setdefault(name, {})
                if not isinstance(changes[name], dict):
                    raise InputError(f'jump threshold {name} given both for all joints and for {joint}')
                changes[name][joint] = value
            else:
                changes[name] = value
        return self.replace(**changes)

    def as_parameters(self) -> dict[str, float]:
        """Flat parameter names to values, in declaration order (per-joint as 'field.joint')."""
        out: dict[str, float] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.metadata['per_joint']:
                for joint, v in value.items():
                    out[f'{f.name}.{joint}'] = v
            else:
                out[f.name] = value
        return out

    @classmethod
    def describe(cls, name: str) -> str:
        """Description of a field (or flat parameter name), with its unit, for a ParameterDescriptor."""
        base = name.partition('.')[0]
        for f in fields(cls):
            if f.name == base:
                return f'{f.metadata["doc"]} Unit: {f.metadata["unit"]}.'
        raise InputError(f'unknown jump threshold {name!r}')


def _positive(name: str, value: Any, unit: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as err:
        raise InputError(f'jump threshold {name} must be a number ({unit}), got {value!r}') from err
    if not (math.isfinite(x) and x > 0.0):
        raise InputError(f'jump threshold {name} must be positive and finite ({unit}), got {value!r}')
    return x


@dataclass(frozen=True)
class _WristGeometry:
    """Where to look for the spherical-wrist singularities of a 6R arm.

    Joint ids (Pinocchio, 1-based) of joints 1, 2, 3, 5; velocity indices of joints 1, 4, 6
    (their world axes are columns of the joint Jacobian); the wrist centre (where axes 4, 5
    and 6 meet) in joint 5's frame; the arm length for scaling.
    """

    j1: int
    j2: int
    j3: int
    j5: int
    v1: int
    v4: int
    v6: int
    centre_in_j5: np.ndarray
    centre_is_origin: bool
    arm_length_m: float
    axis1: tuple[tuple[float, float, float], tuple[float, float, float]]

    @classmethod
    def of(cls, robot: RobotModel) -> _WristGeometry | None:
        """The geometry, or None when the arm is not a 6R chain with a spherical wrist."""
        model = robot.pin_model
        if robot.nq != 6 or model.njoints != 7:
            return None
        data = model.createData()
        q0 = pin.neutral(model)
        pin.computeJointJacobians(model, data, q0)
        axes = [np.array(data.J[3:, i]) for i in range(6)]
        if any(abs(np.linalg.norm(a) - 1.0) > 1e-9 for a in axes):
            return None  # a prismatic joint: no angular axis
        origins = [np.array(data.oMi[j].translation) for j in range(1, 7)]
        # The wrist centre: the point nearest to axes 4, 5, 6 (least squares on the
        # projections orthogonal to each axis).
        a_mat = np.zeros((3, 3))
        b_vec = np.zeros(3)
        for k in (3, 4, 5):
            proj = np.eye(3) - np.outer(axes[k], axes[k])
            a_mat += proj
            b_vec += proj @ origins[k]
        try:
            centre = np.linalg.solve(a_mat, b_vec)
        except np.linalg.LinAlgError:
            return None  # parallel wrist axes at zero: not a usable spherical wrist
        arm = float(np.linalg.norm(origins[2] - origins[1]) + np.linalg.norm(centre - origins[2]))
        for k in (3, 4, 5):
            off = centre - origins[k]
            if np.linalg.norm(off - axes[k] * (off @ axes[k])) > 1e-3 * max(arm, 1e-3):
                return None  # the wrist axes do not meet
        m5 = data.oMi[5]
        centre_j5 = m5.rotation.T @ (centre - m5.translation)
        return cls(j1=1, j2=2, j3=3, j5=5, v1=0, v4=3, v6=5, centre_in_j5=centre_j5,
                   centre_is_origin=bool(np.linalg.norm(centre_j5) < 1e-12), arm_length_m=arm,
                   axis1=(tuple(origins[0].tolist()), tuple(axes[0].tolist())))


def _reach_m(robot: RobotModel) -> float:
    """Base-to-tool distance at the neutral configuration, m (scales the Jacobian)."""
    data = robot.new_data()
    pin.framesForwardKinematics(robot.pin_model, data, pin.neutral(robot.pin_model))
    return max(1e-3, float(np.linalg.norm(data.oMf[robot.tool_frame_id].translation
                                          - data.oMf[robot.base_frame_id].translation)))


def _branch_parts(label: Any) -> tuple | None:
    """(shoulder, elbow, wrist) of an IK branch label, when it can be read; else None."""
    if all(hasattr(label, p) for p in ('shoulder', 'elbow', 'wrist')):
        return (label.shoulder, label.elbow, label.wrist)
    if hasattr(label, 'get') and all(p in label for p in ('shoulder', 'elbow', 'wrist')):
        return (label['shoulder'], label['elbow'], label['wrist'])
    if isinstance(label, str):
        parts = [p for p in re.split(r'[\s,;/|]+', label.strip()) if p]
        if len(parts) == 3:
            return tuple(parts)
        return None
    if isinstance(label, (tuple, list)) and len(label) == 3:
        return tuple(label)
    return None


_LEVEL_KINDS = (JumpKind.VELOCITY, JumpKind.ACCELERATION, JumpKind.TORQUE_RATE,
                JumpKind.JOINT_LIMIT, JumpKind.LIMIT_PROXIMITY)
_SING_NAMES = ('wrist', 'elbow', 'shoulder', 'jacobian')


STEP_CHUNK_POINTS = 8192
"""Points per numpy call of JumpDetector.steps_to_classify (each call holds the GIL)."""


def _changes(on: np.ndarray, off: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """Where a condition with hysteresis changes over a block of samples: `on` (N, m) sets
    it, `off` clears it (never both), `initial` (m,) is the state before the block. (N,)
    True at each sample where some column's state differs from the sample before."""
    n_rows = on.shape[0]
    if not initial.any() and not on.any():
        return np.zeros(n_rows, dtype=bool)  # never set: nothing changes (most blocks)
    touched = on | off
    idx = np.where(touched, np.arange(n_rows)[:, None], -1)
    np.maximum.accumulate(idx, axis=0, out=idx)
    state = np.where(idx >= 0, np.take_along_axis(on, np.maximum(idx, 0), axis=0), initial[None, :])
    before = np.vstack([initial[None, :], state[:-1]])
    return (state != before).any(axis=1)


@dataclass
class DetectorState:
    """Everything a JumpDetector carries from one sample to the next: what goes into a block
    of samples and comes out of it (JumpDetector.state; JumpDetector.update_block).

    A block evaluated from a copy() of a state, and the next block from the state it left,
    finds the same events as one block of both (see evaluation.py). Arrays are in model
    joint order; times are s on the caller's clock.

    Attributes:
        count: Samples seen (the next sample's index).
        t_last: Time of the last sample with a valid time; None before the first.
        t_q, q_prev: Time and positions (rad) of the last finite q.
        t_tau, tau_prev: Time and torques (N m) of the last finite tau.
        branch: IK branch label kept with q_prev (labels given by the planner).
        active: Per lasting per-joint check, which joints are in the condition.
        sing_active: Per singularity measure ('wrist', 'elbow', 'shoulder', 'jacobian'), whether in it.
        bad_input: Per input field, whether it is non-finite now (INVALID_INPUT active).
        anchor: The wrist-flip anchor: (index, q5, q4, q6) of the last sample outside the
            band around q5 = 0 (rad), or None.
        seg_done, seg_prev: The classified trajectory step already reported, and the step of
            the previous sample (the samples of a step are named by it, not by their differences).
        counts, last: Events per kind, and the latest of each kind.
        measures: Latest singularity measures (wrist_rad, elbow_rad, shoulder_m,
            jacobian_inv_cond).
    """

    count: int
    t_last: float | None
    t_q: float | None
    q_prev: np.ndarray
    t_tau: float | None
    tau_prev: np.ndarray
    branch: Any
    active: dict[JumpKind, np.ndarray]
    sing_active: dict[str, bool]
    bad_input: dict[str, bool]
    anchor: tuple[int, float, float, float] | None
    seg_done: StepClass | None
    seg_prev: StepClass | None
    counts: dict[JumpKind, int]
    last: dict[JumpKind, JumpEvent]
    measures: dict[str, float]

    @classmethod
    def initial(cls, n: int) -> DetectorState:
        """The state before any sample, for n joints."""
        return cls(count=0, t_last=None, t_q=None, q_prev=np.zeros(n), t_tau=None, tau_prev=np.zeros(n),
                   branch=None, active={k: np.zeros(n, dtype=bool) for k in _LEVEL_KINDS},
                   sing_active=dict.fromkeys(_SING_NAMES, False), bad_input={}, anchor=None, seg_done=None,
                   seg_prev=None, counts=dict.fromkeys(JumpKind, 0), last={}, measures={})

    def condition(self) -> tuple:
        """What is in a lasting condition now (level checks, singularities, invalid input, the
        step being named), comparable: it changes only where the state does beyond the last sample."""
        return (tuple(a.tobytes() for a in self.active.values()), tuple(self.sing_active.values()),
                tuple(self.bad_input.items()), id(self.seg_done), id(self.seg_prev))

    def resumes_like(self, other: DetectorState) -> bool:
        """Whether the same samples from this state and from `other` leave the same state
        apart from the event tallies (counts, last) and the singularity measures, which no
        check reads: everything else equal, byte for byte."""
        return (self.count == other.count and self.t_last == other.t_last and self.t_q == other.t_q
                and self.t_tau == other.t_tau and self.q_prev.tobytes() == other.q_prev.tobytes()
                and self.tau_prev.tobytes() == other.tau_prev.tobytes() and self.branch == other.branch
                and self.condition() == other.condition() and self.anchor == other.anchor
                and self.seg_done is other.seg_done and self.seg_prev is other.seg_prev
                and self.active.keys() == other.active.keys())

    def with_tallies_of(self, other: DetectorState) -> DetectorState:
        """An independent copy of this state with the event tallies (counts, last) of `other`
        (arrays and maps copied; events and steps are immutable)."""
        # Not dataclasses.replace, which goes through __init__: a third of the time, and
        # update_block(at_events=...) takes one before every exact sample, replay two more at
        # every event's cycle.
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__, q_prev=self.q_prev.copy(), tau_prev=self.tau_prev.copy(),
                            active={k: v.copy() for k, v in self.active.items()},
                            sing_active=dict(self.sing_active), bad_input=dict(self.bad_input),
                            counts=dict(other.counts), last=dict(other.last), measures=dict(self.measures))
        return new

    def copy(self) -> DetectorState:
        """An independent copy (see with_tallies_of)."""
        return self.with_tallies_of(self)


@dataclass(eq=False)  # (not frozen: replay makes one per event's sample, and frozen fields cost a setattr each)
class CheckedSample:
    """One sample an update_block checked exactly and found events in (a row of its
    at_events), kept for a caller that runs the same sample again another way (bag replay's
    pipeline cycle): update(..., checked=) takes its outcome instead of checking it a second
    time when the sample and the detector's state are these.

    Attributes:
        t_s: Sample time, s.
        q_rad, qd_rad_s, qdd_rad_s2, tau_nm: The sample's inputs (n,), rad, rad/s, rad/s^2,
            N m (qd, qdd, tau None where the block had none).
        branch, segment, origin_s: Its branch label, classified step and events' origin (s).
        before, after: The state before the sample (after carrying the samples before it)
            and the state it left (update_block's at_events).
        events: The events it raised, in the order the check found them.
    """

    t_s: float
    q_rad: np.ndarray
    qd_rad_s: np.ndarray | None
    qdd_rad_s2: np.ndarray | None
    tau_nm: np.ndarray | None
    branch: Any
    segment: StepClass | None
    origin_s: float | None
    before: DetectorState
    after: DetectorState
    events: tuple[JumpEvent, ...]

    def same_sample(self, t_s: float, q: Any, qd: Any, qdd: Any, tau: Any, branch: Any,
                    segment: StepClass | None, origin_s: float | None) -> bool:
        """Whether update()'s arguments are this sample, byte for byte."""
        def same(a: np.ndarray | None, b: Any) -> bool:
            if a is None or b is None:
                return a is None and b is None
            return isinstance(b, np.ndarray) and b.dtype == a.dtype and b.tobytes() == a.tobytes()

        return (t_s == self.t_s and segment is self.segment and origin_s == self.origin_s
                and branch == self.branch and same(self.q_rad, q) and same(self.qd_rad_s, qd)
                and same(self.qdd_rad_s2, qdd) and same(self.tau_nm, tau))


class JumpDetector:
    """Finds jumps in a joint-space motion fed one sample at a time (see `update`).

    The same code serves the live node (one call per joint_states message), the planner and
    bag replay (`detect_all`), so all three report the same events for the same motion.

    Instantaneous findings (position jumps, wraps, torque steps, branch and wrist flips)
    are reported at every sample where they occur. Conditions that last (velocity,
    acceleration and torque-rate spikes, joint limits and their proximity, singularities,
    invalid input) are reported once when they start, and clear with hysteresis; `states()`
    says which are active now.

    Holds its own Pinocchio data and preallocated buffers: one instance per stream.
    """

    def __init__(self, robot: RobotModel, thresholds: JumpThresholds | None = None,
                 history: int = 1000) -> None:
        self.robot = robot
        self.joint_names = robot.joint_names
        self._n = robot.nq
        self._model = robot.pin_model
        self._data = self._model.createData()
        self._tool = robot.tool_frame_id
        self._geometry = _WristGeometry.of(robot)
        self._arm_length_m = (self._geometry.arm_length_m if self._geometry is not None
                              else _reach_m(robot))
        self._lower = robot.limits.lower_rad.copy()
        self._upper = robot.limits.upper_rad.copy()
        self._vlim = robot.limits.velocity_rad_s.copy()
        self._mid = 0.5 * (self._lower + self._upper)
        self._half_range = 0.5 * (self._upper - self._lower)
        self.history: deque[JumpEvent] = deque(maxlen=history)
        n = self._n
        # Scratch buffers, reused by every update() so that a cycle allocates (almost) nothing.
        self._buf_a = np.empty(n)
        self._buf_b = np.empty(n)
        self._buf_c = np.empty(n)
        self._mask = np.empty(n, dtype=bool)
        self._mask2 = np.empty(n, dtype=bool)
        self._fin = np.empty(n, dtype=bool)
        self.set_thresholds(thresholds if thresholds is not None else JumpThresholds.for_robot(robot))
        try:
            self._screen_fk: SingularityScreen | None = SingularityScreen(self)
        except ScreenUnavailable:  # joints the numpy kinematics does not model: every sample exactly
            self._screen_fk = None
        self.reset()

    # -- configuration and state --------------------------------------------------------

    def set_thresholds(self, thresholds: JumpThresholds) -> None:
        """Use new thresholds from the next sample on (state is kept); InputError if they name other joints."""
        if set(thresholds.joint_names) != set(self.joint_names):
            raise InputError(f'jump thresholds are for joints {", ".join(thresholds.joint_names)}; '
                             f'the robot has {", ".join(self.joint_names)}')
        self.thresholds = th = thresholds

        def arr(m: Mapping[str, float]) -> np.ndarray:
            return np.array([m[n] for n in self.joint_names], dtype=float)

        self._pos_abs = arr(th.position_jump_rad)
        self._pos_rel = self._vlim * th.position_jump_factor  # times dt gives the relative threshold
        keep = 1.0 - th.hysteresis_fraction
        self._vel = arr(th.velocity_rad_s)
        self._vel_clear = self._vel * keep
        self._acc = arr(th.acceleration_rad_s2)
        self._acc_clear = self._acc * keep
        self._step = arr(th.torque_step_nm)
        self._rate = arr(th.torque_rate_nm_s)
        self._rate_clear = self._rate * keep
        self._margin = arr(th.limit_margin_rad)
        self._margin_clear = self._margin * (1.0 + th.hysteresis_fraction)
        self._viol_clear = self._margin * th.hysteresis_fraction

    def reset(self) -> None:
        """Forget the previous samples and all state (a new trajectory, a replay restart)."""
        self.state = DetectorState.initial(self._n)
        self.history.clear()

    @property
    def measures(self) -> dict[str, float]:
        """Latest singularity measures: wrist_rad, elbow_rad, shoulder_m, jacobian_inv_cond (1)."""
        return self.state.measures

    @property
    def samples(self) -> int:
        """Samples seen (update() calls) since the start or the last reset()."""
        return self.state.count

    def states(self) -> dict[JumpKind, CheckState]:
        """Per-check state now (built on demand: for diagnostics, not for the control loop)."""
        out = {}
        for kind in JumpKind:
            if kind in self.state.active:
                active = tuple(n for n, a in zip(self.joint_names, self.state.active[kind]) if a)
            elif kind is JumpKind.SINGULARITY:
                active = tuple(s for s in _SING_NAMES if self.state.sing_active[s])
            elif kind is JumpKind.INVALID_INPUT:
                active = tuple(s for s, bad in self.state.bad_input.items() if bad)
            else:
                active = ()
            out[kind] = CheckState(kind, active, self.state.counts[kind], self.state.last.get(kind))
        return out

    # -- the per-sample check -----------------------------------------------------------

    def update(self, t_s: float, q: Sequence[float] | np.ndarray, qd: Sequence[float] | np.ndarray | None = None,
               qdd: Sequence[float] | np.ndarray | None = None, tau: Sequence[float] | np.ndarray | None = None,
               branch: Any = None, segment: StepClass | None = None,
               origin_s: float | None = None, checked: CheckedSample | None = None) -> list[JumpEvent]:
        """Check one sample and return the events it raises (usually none): update_block()
        for a block of one sample (the exact check every screened-out sample of a block gets).

        Args:
            t_s: Sample time, s; must increase from sample to sample.
            q: Joint positions, rad; qd: velocities, rad/s; qdd: accelerations, rad/s^2;
                tau: joint torques, N m; all in model joint order. qd, qdd and tau may be
                None (a bag without efforts): their checks are skipped for this sample.
            branch: The IK branch label of q (a (shoulder, elbow, wrist) tuple, an object or
                map with those keys, a 'left/up/noflip'-style string, or any comparable
                label), or None if unknown.
            segment: The classified trajectory step this sample lies in (from
                classify_trajectory), or None: its first sample reports it as one event
                named by the trajectory's own points; the sampled position jumps, wraps and
                wrist flips of its samples are part of it.
            origin_s: The trajectory's start (or the stream's), s on the clock of t_s: the
                events' t_from_start_s; None leaves it None.
            checked: This sample as another detector's update_block already checked it
                (CheckedSample, from an Engine's evaluation): when the arguments are its
                sample and this detector stands where that one stood before it (the same
                state but for the event tallies), the state it left and its events are taken
                (counted here as found) instead of checking it again; otherwise ignored.

        A non-finite value, or a time that does not increase, is an INVALID_INPUT event
        (ERROR): the bad field is skipped and the state keeps the last good values. A vector
        of the wrong length is a caller's bug and raises InputError.
        """
        if checked is not None and checked.same_sample(t_s, q, qd, qdd, tau, branch, segment, origin_s) \
                and self.state.resumes_like(checked.before):
            # The same code from the same state on the same sample leaves the same state and
            # events (update_block's exact check is _sample): only the tallies are this detector's.
            self.state = checked.after.with_tallies_of(self.state)
            events = list(checked.events)
            self.record(events)
            return events
        return self._sample(t_s, q, qd, qdd, tau, branch, segment, origin_s)

    def update_block(self, t_s: Sequence[float] | np.ndarray, q: np.ndarray, qd: np.ndarray | None = None,
                     qdd: np.ndarray | None = None, tau: np.ndarray | None = None,
                     branches: Sequence[Any] | None = None, segments: Sequence[StepClass | None] | None = None,
                     origin_s: float | None = None,
                     snapshots: list[tuple[int, DetectorState]] | None = None,
                     at_events: list[tuple[int, DetectorState, DetectorState]] | None = None) -> list[JumpEvent]:
        """Check N samples at once: the events (and the state left) of N update() calls.

        Args:
            t_s: (N,) sample times, s, increasing.
            q, qd, qdd, tau: (N, n) arrays in rad, rad/s, rad/s^2, N m (qd, qdd, tau may be
                None: those checks skipped).
            branches, segments: N labels / classified steps (None entries allowed), or None.
            origin_s: as update()'s, for every sample.
            snapshots: If given, (block index, state copy) is appended after each sample
                where a lasting condition started or cleared (see DetectorState.condition),
                for Evaluation.state_at.
            at_events: If given, (block index, state before, state after) is appended for each
                sample that raises events: `before` is the state a block ending just before that
                sample would leave (its measures those of the sample before), `after` the state
                the sample leaves. A caller that runs an event's sample another way (replay's
                pipeline cycle) resumes from them instead of checking the samples in between again.

        Each check is evaluated over the whole block as array operations (the singularity
        measures by a numpy forward kinematics, engine/singularity.py), only to find the
        samples where something could happen: where a threshold is crossed, a hysteresis
        state could change, a flip could start, an input is not finite. Those samples get the
        exact per-sample check (update()), in order; in between, the state is carried
        forward as those samples would leave it. The events are therefore those of N
        update() calls, byte for byte, at the cost of the array operations plus one exact
        check per interesting sample (and the last one, which leaves exact measures).
        """
        t = np.asarray(t_s, dtype=float).reshape(-1)
        n_rows = t.shape[0]
        arrays = [None if a is None else np.asarray(a, dtype=float) for a in (q, qd, qdd, tau)]
        for name, a in zip(('q', 'qd', 'qdd', 'tau'), arrays):
            if a is not None and a.shape != (n_rows, self._n):
                raise InputError(f'{name} must have shape ({n_rows}, {self._n}) to match t_s, got {a.shape}')
        for name, labels in (('branches', branches), ('segments', segments)):
            if labels is not None and len(labels) != n_rows:
                raise InputError(f'{name} must have {n_rows} entries to match t_s, got {len(labels)}')
        q, qd, qdd, tau = arrays
        exact, singular = self._screen(t, q, qd, qdd, tau, branches, segments)
        events: list[JumpEvent] = []
        state = self.state
        base = state.count
        done = 0
        mark = state.condition() if snapshots is not None else None
        last_row = n_rows - 1
        measured = True  # whether the state's measures are the last sample's
        rows = exact.tolist()
        # The singularity measures the exact checks take, found for all their rows at once
        # (measure_rows: one stacked SVD); a block the screen passed is finite, so each of
        # them reaches its singularity check.
        pre: dict[int, dict[str, float]] = {}
        if singular is not None:
            sing_rows = [k for k in rows if k == last_row or singular[k]]
            pre = dict(zip(sing_rows, self.measure_rows(q[sing_rows])))
        # (row, dict) of the states kept at events whose measures are filled after the loop,
        # at once: measures are a function of q alone, and nothing reads those states before.
        pending: list[tuple[int, dict[str, float]]] = []
        for k in rows:
            carried = k > done
            if carried:
                self._carry(base, done, k, t, q, tau, branches)
            before = state.copy() if at_events is not None else None
            # The last sample's singularity check always runs: its measures are what the block leaves.
            sing = singular is None or k == last_row or bool(singular[k])
            found = self._sample(t[k], q[k], None if qd is None else qd[k], None if qdd is None else qdd[k],
                                 None if tau is None else tau[k], None if branches is None else branches[k],
                                 None if segments is None else segments[k], origin_s, sing, pre.get(k))
            if found:
                events.extend(found)
                if before is not None:
                    if carried or not measured:
                        # A block ending at k - 1 checks it exactly: its measures are the last ones.
                        pending.append((k - 1, before.measures))
                    after = state.copy()
                    if not sing:
                        pending.append((k, after.measures))
                    at_events.append((k, before, after))
            measured = sing
            done = k + 1
            if mark is not None:
                now = state.condition()
                if now != mark:
                    mark = now
                    snapshots.append((k, state.copy()))
        if pending:
            self.measure_rows(q[[k for k, _ in pending]], [m for _, m in pending])
        return events

    SCREEN_MIN_SAMPLES = 16
    """Blocks shorter than this are checked sample by sample (the screen costs more)."""

    def _screen(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray | None, qdd: np.ndarray | None,
                tau: np.ndarray | None, branches: Sequence[Any] | None,
                segments: Sequence[StepClass | None] | None) -> tuple[np.ndarray, np.ndarray | None]:
        """Indices of the samples of a block that need the exact check (sorted; the first
        and the last always), and (N,) where that check must include the singularity
        measures (None: everywhere). Elsewhere the measures are surely on one side of every
        threshold and the singularity state cannot change: only the latest measures would,
        which the block's last sample leaves exact."""
        n_rows = t.shape[0]
        every = np.arange(n_rows)
        if n_rows < self.SCREEN_MIN_SAMPLES or self._screen_fk is None:
            return every, None
        state = self.state
        rows = [a for a in (q, qd, qdd, tau) if a is not None]
        # Invalid input (non-finite values, times that do not increase): the whole block
        # exactly, as it is rare and its skipped fields make the differences irregular.
        if not np.isfinite(t).all() or not all(np.isfinite(a).all() for a in rows) or (
                n_rows > 1 and not (t[1:] > t[:-1]).all()) or (state.t_last is not None and t[0] <= state.t_last):
            return every, None
        need = np.zeros(n_rows, dtype=bool)
        need[0] = need[-1] = True
        if segments is not None:
            inside = np.fromiter((s is not None for s in segments), dtype=bool, count=n_rows)
            need |= inside
            need[1:] |= inside[:-1]
        if branches is not None:
            need[1:] |= np.fromiter((branches[k] != branches[k - 1] for k in range(1, n_rows)), dtype=bool,
                                    count=n_rows - 1)
        # Samples last from here: with the joints first, each operation runs along the samples
        # (a (6,) threshold broadcast along rows of six, or any() across them, costs several
        # times the whole row-wise pass). The same element-wise arithmetic as the exact check's.
        q_t = np.ascontiguousarray(q.T)
        dt = t[1:] - t[:-1]
        if n_rows > 1:
            # Position jumps and wraps (the threshold as _check_positions computes it).
            thr = np.minimum(self._pos_rel[:, None] * dt[None, :], self._pos_abs[:, None])
            need[1:] |= (np.abs(q_t[:, 1:] - q_t[:, :-1]) > thr).any(axis=0)
        th = self.thresholds
        if self._geometry is not None:
            need |= self._flip_candidates(q_t)
        # (kind, on, off): (n, N) each; `off` made only where the condition can be set (most blocks: nowhere).
        levels: list[tuple[JumpKind, np.ndarray, Callable[[], np.ndarray]]] = []
        inside_lim = self._half_range[:, None] - np.abs(q_t - self._mid[:, None])
        levels.append((JumpKind.LIMIT_PROXIMITY, inside_lim < self._margin[:, None],
                       lambda: inside_lim > self._margin_clear[:, None]))
        levels.append((JumpKind.JOINT_LIMIT, inside_lim < 0.0, lambda: inside_lim > self._viol_clear[:, None]))
        if qd is not None:
            v = np.abs(qd.T, order='C')
            levels.append((JumpKind.VELOCITY, v > self._vel[:, None], lambda: v < self._vel_clear[:, None]))
        if qdd is not None:
            a = np.abs(qdd.T, order='C')
            levels.append((JumpKind.ACCELERATION, a > self._acc[:, None], lambda: a < self._acc_clear[:, None]))
        if tau is not None:
            # Row 0 against the state's last torques, as _check_torques takes it (none: no rate).
            tau_t = np.ascontiguousarray(tau.T)
            absd = np.empty_like(tau_t)
            np.abs(tau_t[:, 1:] - tau_t[:, :-1], out=absd[:, 1:])
            step_dt = np.empty(n_rows)
            step_dt[1:] = dt
            first = state.t_tau is not None
            if first:
                np.abs(tau_t[:, 0] - state.tau_prev, out=absd[:, 0])
                step_dt[0] = t[0] - state.t_tau
            else:
                absd[:, 0] = 0.0
                step_dt[0] = 1.0
            need |= (absd > self._step[:, None]).any(axis=0)
            rate = absd / step_dt[None, :]
            on_rate = rate > self._rate[:, None]
            if not first:
                on_rate[:, 0] = False

            def off_rate() -> np.ndarray:
                off = rate < self._rate_clear[:, None]
                if not first:
                    off[:, 0] = False
                return off
            levels.append((JumpKind.TORQUE_RATE, on_rate, off_rate))
        for kind, on, off in levels:
            initial = state.active[kind]
            if initial.any() or on.any():
                need |= _changes(on.T, off().T, initial)
        screen = self._screen_fk
        meas = screen.measures(q_t, th)  # an interval holding each measure, per sample
        singular = np.zeros(n_rows, dtype=bool)
        for name in screen.measures_of_arm:
            on, off, unsure = sure(meas[f'{name}_lo'], meas[f'{name}_hi'], *screen.thresholds_of(name, th))
            initial = np.array([state.sing_active[name]])
            if initial[0] or on.any():
                singular |= _changes(on[:, None], off[:, None], initial)
            if not unsure.any():
                continue
            singular |= unsure
            # After an unsure sample the state is the exact check's: the next sure one is exact too.
            known = on | off
            last_unsure = np.maximum.accumulate(np.where(unsure, every, -1))
            last_known = np.maximum.accumulate(np.where(known, every, -1))
            singular[1:] |= known[1:] & (last_unsure[:-1] > last_known[:-1])
        need |= singular
        return np.flatnonzero(need), singular

    def _flip_candidates(self, q_t: np.ndarray) -> np.ndarray:
        """(N,) the samples of a block (q_t (n, N) rad, samples last) where _wrist_flip could
        find a flip, and after each such one the samples up to the next one outside the band
        around q5 = 0 (a flip found moves the anchor there). The test is _wrist_flip's, against
        the anchor each sample would see if no flip were found: the last sample outside the
        band before it."""
        th = self.thresholds
        n_rows = q_t.shape[1]
        rows = np.arange(n_rows)
        q4, q5, q6 = q_t[3], q_t[4], q_t[5]
        outside = np.abs(q5) >= th.wrist_flip_zone_rad
        last_out = np.maximum.accumulate(np.where(outside, rows, -1))
        before = np.empty(n_rows, dtype=np.int64)  # the anchor's row before each sample; -1: the state's
        before[0] = -1
        before[1:] = last_out[:-1]
        anchor = self.state.anchor
        if anchor is None:
            have = before >= 0
            a = np.maximum(before, 0)
            a5, a4, a6 = q5[a], q4[a], q6[a]
        else:
            have = np.ones(n_rows, dtype=bool)
            a = np.maximum(before, 0)
            first = before < 0
            a5 = np.where(first, anchor[1], q5[a])
            a4 = np.where(first, anchor[2], q4[a])
            a6 = np.where(first, anchor[3], q6[a])
        d4, d6 = q4 - a4, q6 - a6
        sw = th.wrist_flip_swing_rad
        cand = have & (q5 != 0.0) & ((q5 > 0.0) != (a5 > 0.0)) & (np.abs(d4) >= sw) & (np.abs(d6) >= sw) & (
            d4 * d6 < 0.0)
        if not cand.any():
            return cand
        last_cand = np.maximum.accumulate(np.where(cand, rows, -1))
        return last_cand > before

    def _carry(self, base: int, a: int, b: int, t: np.ndarray, q: np.ndarray, tau: np.ndarray | None,
               branches: Sequence[Any] | None) -> None:
        """The state samples a..b-1 of a block leave, when the screen found nothing in them:
        their times and values become the last ones, the wrist-flip anchor the last of them
        outside the band around q5 = 0 (if any)."""
        state = self.state
        last = b - 1
        state.count = base + b
        state.t_last = state.t_q = float(t[last])
        state.q_prev[:] = q[last]
        if tau is not None:
            state.tau_prev[:] = tau[last]
            state.t_tau = float(t[last])
        if self._geometry is not None:
            out = np.flatnonzero(np.abs(q[a:b, 4]) >= self.thresholds.wrist_flip_zone_rad)
            if len(out):
                at = a + int(out[-1])
                q4, q5, q6 = q[at, 3:6].tolist()
                state.anchor = (base + at, q5, q4, q6)
        state.seg_prev = None
        if branches is not None and branches[last] is not None:
            state.branch = branches[last]

    def _sample(self, t_s: float, q: Any, qd: Any, qdd: Any, tau: Any, branch: Any, segment: StepClass | None,
                origin_s: float | None, singular: bool = True,
                measured: dict[str, float] | None = None) -> list[JumpEvent]:
        """The exact check of one sample (see update()); singular False skips the singularity
        check where the block's screen found it cannot change anything (update_block);
        `measured`: the singularity measures of q, found already (update_block's batch)."""
        index = self.state.count
        self.state.count += 1
        events: list[JumpEvent] = []
        t = float(t_s)
        if not math.isfinite(t) or (self.state.t_last is not None and t <= self.state.t_last):
            self._input_bad(events, t, index, 'time', f'sample time {t!r} s is not finite or does not increase '
                            f'(previous {self.state.t_last!r} s); sample ignored')
            return events
        self.state.t_last = t
        if self.state.bad_input.get('time'):
            self.state.bad_input['time'] = False

        q = self._checked('q', q, t, index, events)
        if q is not None:
            self._check_positions(t, index, q, branch, events, segment)
            self._check_limits(t, index, q, events)
            if singular:
                self._check_singularity(t, index, q, events, measured)
            self.state.q_prev[:] = q
            self.state.t_q = t
            # Kept with its q: a label arriving with a bad q is compared at the next good one.
            if branch is not None:
                self.state.branch = branch
        if qd is not None:
            qd = self._checked('qd', qd, t, index, events)
            if qd is not None:
                np.abs(qd, out=self._buf_a)
                self._level(JumpKind.VELOCITY, t, index, self._buf_a, self._vel, self._vel_clear, qd, 'rad/s',
                            Severity.ERROR, 'speed {v:.3f} rad/s is above its limit {lim:.3f} rad/s', events)
        if qdd is not None:
            qdd = self._checked('qdd', qdd, t, index, events)
            if qdd is not None:
                np.abs(qdd, out=self._buf_a)
                self._level(JumpKind.ACCELERATION, t, index, self._buf_a, self._acc, self._acc_clear, qdd,
                            'rad/s^2', Severity.WARN,
                            'acceleration {v:.2f} rad/s^2 is above its limit {lim:.2f} rad/s^2', events)
        if tau is not None:
            tau = self._checked('tau', tau, t, index, events)
            if tau is not None:
                self._check_torques(t, index, tau, events)
                self.state.tau_prev[:] = tau
                self.state.t_tau = t
        if events and origin_s is not None:
            events[:] = [_replace(e, t_from_start_s=t - origin_s) for e in events]
        if events:
            self.record(events)
        return events

    def record(self, events: Iterable[JumpEvent]) -> None:
        """Count events as found (in counts, latest, history): the detector's own, or those a
        preview found for the samples the cycles now take from it."""
        state = self.state
        for e in events:
            state.counts[e.kind] += 1
            state.last[e.kind] = e
            self.history.append(e)

    def _checked(self, name: str, values: Any, t: float, index: int, events: list[JumpEvent]) -> np.ndarray | None:
        arr = values if type(values) is np.ndarray and values.dtype == np.float64 else np.asarray(values, dtype=float)
        if arr.shape != (self._n,):
            raise InputError(f'{name} must have {self._n} values (one per joint {", ".join(self.joint_names)}), '
                             f'got shape {arr.shape}')
        np.isfinite(arr, out=self._fin)
        if np.count_nonzero(self._fin) == self._n:
            if self.state.bad_input.get(name):
                self.state.bad_input[name] = False
            return arr
        bad = [self.joint_names[i] for i in np.flatnonzero(~self._fin)]
        self._input_bad(events, t, index, name, f'{name} is not finite for {", ".join(bad)}; '
                        f'its checks are skipped and the last good {name} is kept', joint=bad[0] if len(bad) == 1 else None)
        return None

    def _input_bad(self, events: list[JumpEvent], t: float, index: int, name: str, cause: str,
                   joint: str | None = None) -> None:
        if self.state.bad_input.get(name):
            return  # reported when it started; still active
        self.state.bad_input[name] = True
        events.append(JumpEvent(t, index, joint, JumpKind.INVALID_INPUT, cause, math.nan, math.nan, '',
                                Severity.ERROR))

    def _check_positions(self, t: float, index: int, q: np.ndarray, branch: Any, events: list[JumpEvent],
                         segment: StepClass | None = None) -> None:
        """Position jumps and wraps against the last good q; branch flips; wrist flips from q."""
        jumps: list[tuple[int, float, float]] = []  # joint index, step rad, threshold rad
        wraps: list[JumpEvent] = []
        dt = 0.0
        if self.state.t_q is not None:
            dt = t - self.state.t_q
            dq, absd, thr = self._buf_a, self._buf_b, self._buf_c
            np.subtract(q, self.state.q_prev, out=dq)
            np.abs(dq, out=absd)
            # MoveIt-style: a jump if the step beats either the absolute or the relative
            # (velocity limit x dt x factor) threshold, i.e. the smaller of the two.
            np.multiply(self._pos_rel, dt, out=thr)
            np.minimum(thr, self._pos_abs, out=thr)
            np.greater(absd, thr, out=self._mask)
            # count_nonzero: a quarter of the cost of ndarray.any() on six booleans.
            if np.count_nonzero(self._mask):
                for i in np.flatnonzero(self._mask).tolist():
                    step, th = float(dq[i]), float(thr[i])
                    turns = round(step / TWO_PI)
                    if turns != 0 and abs(step - turns * TWO_PI) <= th:
                        wraps.append(JumpEvent(
                            t, index, self.joint_names[i], JumpKind.WRAP,
                            f'{self.joint_names[i]} changed by {step:+.4f} rad = {turns:+d} x 2 pi in {dt:.4f} s: '
                            'the same angle written another way (wrap-around), not a motion; unwrap it '
                            'before commanding it', abs(step), th, 'rad', Severity.WARN,
                            joints=(self.joint_names[i],)))
                    else:
                        jumps.append((i, step, th))

        # A step the trajectory itself makes, classified from its points when it was accepted.
        in_step = segment is not None or self.state.seg_prev is not None
        self.state.seg_prev = segment
        if segment is not None and segment is not self.state.seg_done:
            self.state.seg_done = segment
            events.append(self._step_event(t, index, segment))
        if in_step:
            if self._geometry is not None:
                self._wrist_flip(index, q)  # keeps its anchor; the step named the flip
            return

        if branch is not None and self.state.branch is not None and branch != self.state.branch:
            # Labels given (the planner): the step between the two samples, classified as the
            # node and replay classify a trajectory's points; a continuous motion is none (it
            # goes on below, as the node's samples do).
            step_class = self.classify_step(self.state.q_prev, q, dt, self.state.branch, branch)
            if step_class is not None:
                events.append(self._step_event(t, index, step_class))
                if self._geometry is not None:
                    self._wrist_flip(index, q)
                return

        events.extend(wraps)
        absorbed: set[int] = set()
        if self._geometry is not None:
            flip = self._wrist_flip(index, q)
            if flip is not None:
                since, d4, d6, q5_old = flip
                names = self.joint_names
                one_step = since == index - 1
                how = f'between two samples ({dt:.4f} s)' if one_step else f'over {index - since} samples'
                events.append(JumpEvent(
                    t, index, names[4], JumpKind.WRIST_FLIP,
                    f'wrist flip: {names[4]} crossed zero ({q5_old:+.3f} -> {float(q[4]):+.3f} rad) while '
                    f'{names[3]} swung {d4:+.3f} rad and {names[5]} {d6:+.3f} rad {how}',
                    min(abs(d4), abs(d6)), self.thresholds.wrist_flip_swing_rad, 'rad',
                    Severity.ERROR if one_step else Severity.WARN, joints=(names[3], names[4], names[5])))
                if one_step:
                    absorbed.update((3, 4, 5))

        for i, step, th in jumps:
            if i in absorbed:
                continue
            name = self.joint_names[i]
            # Only the absolute cap (meant for the control period) flagged a move within the speed
            # bound: the samples are far apart (a loop starved for seconds, a pause in the input),
            # and the output did step that far, but the motion itself was not too fast: said, so
            # that the stall is looked for, not a fault in the trajectory.
            gap = ('' if abs(step) > self._pos_rel[i] * dt else
                   f'. The samples are {dt:.4f} s apart, longer than this check judges at {name}\'s speed limit '
                   f'({self._pos_abs[i] / self._pos_rel[i]:.4f} s): within the limit, a move this long reads as a '
                   f'jump; {AFTER_A_GAP}')
            events.append(JumpEvent(
                t, index, name, JumpKind.POSITION_JUMP,
                f'{name} moved {step:+.4f} rad in {dt:.4f} s ({abs(step) / dt:.1f} rad/s); threshold {th:.4f} rad '
                f'= min(absolute {self._pos_abs[i]:.4f} rad, {self.thresholds.position_jump_factor:g} x '
                f'{self._vlim[i]:.2f} rad/s x {dt:.4f} s){gap}', abs(step), th, 'rad', Severity.ERROR,
                joints=(name,)))

    def _step_event(self, t: float, index: int, c: StepClass) -> JumpEvent:
        joint = None if c.kind is JumpKind.BRANCH_FLIP else (
            self.joint_names[4] if c.kind is JumpKind.WRIST_FLIP else (c.joints[0] if c.joints else None))
        return JumpEvent(t, index, joint, c.kind, c.cause, c.magnitude, c.threshold, c.unit, c.severity,
                         joints=c.joints, point=c.point)

    def branch_label(self, q: np.ndarray) -> str:
        """The IK branch label of q ('front/up/noflip', ik.geometric_branch), or '' for an arm
        without a spherical wrist."""
        if self._geometry is None:
            return ''
        return '/'.join(geometric_branch(self._model, self._data, q))

    @property
    def coarsest_step_s(self) -> float:
        """The longest sample step (s) classify_step can judge: up to it, the position-jump
        threshold grows with the step (position_jump_factor x speed limit x dt); beyond it the
        absolute position_jump_rad, meant for the control rate, caps it, and a joint well within
        its speed limit reads as a jump (at dt 0.5 s, one at 20 % of it with the defaults)."""
        return float(np.min(self._pos_abs / self._pos_rel))

    def classify_step(self, q_a: np.ndarray, q_b: np.ndarray, dt_s: float, label_a: Any = None,
                      label_b: Any = None, where: str = '', sampled: bool = True) -> StepClass | None:
        """What the step from q_a to q_b (rad) in dt_s (s) is, or None for an ordinary motion.

        One rule for the planner's samples (labels given) and a trajectory's points (labels
        from ik.geometric_branch), looked at only where a joint steps beyond its threshold or
        q5 changes sign (else None, whatever the labels): a branch flip when the shoulder or
        elbow label changes, a
        wrist flip when q5 changes sign while q4 and q6 swing opposite ways by at least
        wrist_flip_swing_rad, a wrap when the only jumps are whole turns, else a position jump
        when a joint cannot cover its step at position_jump_factor x its speed limit.
        `where` ('between points 3 and 4') goes into the cause. `sampled`: q_a and q_b are two
        samples of a motion (position_jump_rad caps the step too); False for two points of a
        trajectory, between which the spline moves at its speed: only the speed rule applies (a
        slow move given as two points 10 s apart is no jump; its samples are checked as such).
        """
        names = self.joint_names
        q_a = np.asarray(q_a, dtype=float)
        q_b = np.asarray(q_b, dtype=float)
        dq = q_b - q_a
        thr = np.minimum(self._pos_rel * dt_s, self._pos_abs) if sampled else self._pos_rel * dt_s
        fast = np.abs(dq) > thr
        turns = np.round(dq / TWO_PI)
        wrap = fast & (turns != 0) & (np.abs(dq - turns * TWO_PI) <= thr)
        jump = fast & ~wrap
        geo = self._geometry is not None
        sign_change = geo and (q_a[4] > 0.0) != (q_b[4] > 0.0)
        # Only a step that jumps or takes joint_5 across zero is classified, labels given or
        # not: the node reads a trajectory's labels at those steps alone (steps_to_classify),
        # so a label that changes on a continuous motion (joint_3 through the stretched arm:
        # the elbow singularity, which the singularity check reports) is no event for the
        # planner either (review: `rv12l program` warned of a branch_flip its replay lacked).
        if not (fast.any() or sign_change):
            return None
        if label_a is None and label_b is None:
            label_a, label_b = self.branch_label(q_a), self.branch_label(q_b)
        parts_a, parts_b = _branch_parts(label_a), _branch_parts(label_b)
        if parts_a is not None and parts_b is not None:
            which = [p for p, a, b in zip(('shoulder', 'elbow', 'wrist'), parts_a, parts_b) if a != b]
            text_a, text_b = '/'.join(map(str, parts_a)), '/'.join(map(str, parts_b))
        else:
            which = ['label'] if label_a != label_b else []
            text_a, text_b = str(label_a), str(label_b)
        th = self.thresholds
        d4, d6 = (float(dq[3]), float(dq[5])) if geo else (0.0, 0.0)
        swing = geo and sign_change and abs(d4) >= th.wrist_flip_swing_rad and abs(d6) >= th.wrist_flip_swing_rad \
            and d4 * d6 < 0.0
        order = [int(i) for i in np.argsort(-np.abs(dq))]
        moved = [i for i in order if jump[i]]
        severity = Severity.ERROR if moved else Severity.WARN
        at = f' {where}' if where else ''
        biggest = max(moved, key=lambda i: abs(dq[i]), default=None)
        mag, lim = (float(abs(dq[biggest])), float(thr[biggest])) if biggest is not None else (0.0, 0.0)

        def listing(idx: Sequence[int]) -> str:
            return ', '.join(f'{names[i]} {dq[i]:+.3f} rad ({math.degrees(dq[i]):+.1f} deg)' for i in idx)

        tail = (f'; joints jumped in {dt_s:.4f} s: {listing(moved)}' if moved
                else '; the joint motion stayed continuous (a pass through a singularity)')
        if any(p in which for p in ('shoulder', 'elbow')) or (which and not swing):
            what = ' and '.join(which) + ' flipped' if which != ['label'] else 'label changed'
            return StepClass(JumpKind.BRANCH_FLIP, severity, tuple(names[i] for i in (moved or order[:3])),
                             f'branch flip: inverse-kinematics branch changed from {text_a!r} to {text_b!r} '
                             f'({what}){at}{tail}', mag, lim, branch_before=text_a, branch_after=text_b)
        if swing:
            wrist = (names[3], names[4], names[5])
            return StepClass(JumpKind.WRIST_FLIP, severity, tuple(dict.fromkeys([*(names[i] for i in moved), *wrist])),
                             f'wrist flip: {names[4]} crossed zero ({q_a[4]:+.3f} -> {q_b[4]:+.3f} rad) while '
                             f'{names[3]} swung {d4:+.3f} rad and {names[5]} {d6:+.3f} rad in {dt_s:.4f} s{at}',
                             min(abs(d4), abs(d6)), th.wrist_flip_swing_rad, branch_before=text_a, branch_after=text_b)
        if moved:
            return StepClass(JumpKind.POSITION_JUMP, Severity.ERROR, tuple(names[i] for i in moved),
                             f'position jump{at}: {listing(moved)} in {dt_s:.4f} s, beyond the joint speed limits',
                             mag, lim, branch_before=text_a, branch_after=text_b)
        if wrap.any():
            idx = [i for i in order if wrap[i]]
            return StepClass(JumpKind.WRAP, Severity.WARN, tuple(names[i] for i in idx),
                             f'wrap-around{at}: ' + ', '.join(f'{names[i]} changed by {dq[i]:+.4f} rad = '
                                                             f'{int(turns[i]):+d} x 2 pi' for i in idx)
                             + f' in {dt_s:.4f} s: the same angle written another way, not a motion; unwrap it',
                             float(abs(dq[idx[0]])), float(thr[idx[0]]), branch_before=text_a, branch_after=text_b)
        return None

    def steps_to_classify(self, times_s: np.ndarray, positions: np.ndarray, start_q: np.ndarray | None,
                          activation_s: float) -> np.ndarray:
        """The steps classify_trajectory() looks at: indices k of the steps from point k - 1 to
        point k (k = 0: the approach from start_q, when there is one) where a joint moves faster
        than its jump threshold or q5 changes sign (most trajectories: none).

        Numpy over STEP_CHUNK_POINTS points at a time, on thresholds read once: the worker thread
        that prepares a trajectory calls it, and the control loop, which waits for the GIL each
        numpy call holds, then runs only classify_trajectory()'s few classifications (over
        100 000 points the whole took the loop thread 30-100 ms).
        """
        times = np.asarray(times_s, dtype=float)
        pts = np.asarray(positions, dtype=float)
        # Points, not samples: the speed rule only (classify_step(sampled=False)).
        pos_rel, pos_abs, wrist = self._pos_rel, np.full_like(self._pos_abs, np.inf), self._geometry is not None
        approach = start_q is not None and bool(times[0] > activation_s)
        found = []
        if approach:
            first = np.vstack([np.asarray(start_q, dtype=float)[None, :], pts[:1]])
            found.append(self._flagged(first, np.array([activation_s, times[0]]), pos_rel, pos_abs, wrist))
        for lo in range(0, max(len(times) - 1, 0), STEP_CHUNK_POINTS):
            sl = slice(lo, lo + STEP_CHUNK_POINTS + 1)
            found.append(self._flagged(pts[sl], times[sl], pos_rel, pos_abs, wrist) + lo + 1)
        return np.concatenate(found) if found else np.zeros(0, dtype=np.int64)

    @staticmethod
    def _flagged(pts: np.ndarray, times: np.ndarray, pos_rel: np.ndarray, pos_abs: np.ndarray,
                 wrist: bool) -> np.ndarray:
        """Indices j of the steps pts[j] -> pts[j + 1] over a threshold or across q5 = 0."""
        dq = np.abs(np.diff(pts, axis=0))
        thr = np.minimum(pos_rel[None, :] * np.diff(times)[:, None], pos_abs[None, :])
        flag = (dq > thr).any(axis=1)
        if wrist:
            flag |= (pts[1:, 4] > 0.0) != (pts[:-1, 4] > 0.0)
        return np.flatnonzero(flag)

    def classify_trajectory(self, times_s: np.ndarray, positions: np.ndarray, start_q: np.ndarray | None,
                            activation_s: float, origin_s: float,
                            steps: np.ndarray | None = None, start_note: str = '') -> dict[int, StepClass]:
        """The steps of a trajectory that are flips, wraps or jumps, by sampler segment index.

        Args:
            times_s: (P,) point times on the caller's clock, s (stamp + time_from_start).
            positions: (P, n) rad, model joint order.
            start_q: Where the approach to the first point starts (rad), or None to skip it.
            activation_s: When the trajectory takes effect, s (the approach starts then).
            origin_s: The trajectory's start (header stamp), s: for t_from_start_s.
            steps: steps_to_classify() of the same arguments, if already found (in another
                thread); None: found here.
            start_note: Appended to the approach's cause (trajectory.start_state_note(): whether
                the trajectory or a lagging measured state is at fault).

        Segment k is the sampler's (TrajectorySample.segment): 0 from the start state to
        point 0, k from point k - 1 to point k.
        """
        times = np.asarray(times_s, dtype=float)
        pts = np.asarray(positions, dtype=float)
        if steps is None:
            steps = self.steps_to_classify(times, pts, start_q, activation_s)

        def point(k: int) -> tuple[np.ndarray, float]:  # (q, t) of point k - 1; k = 0: the approach's start
            return (np.asarray(start_q, dtype=float), float(activation_s)) if k == 0 else (pts[k - 1], float(times[k - 1]))
        out: dict[int, StepClass] = {}
        for seg in np.asarray(steps).tolist():
            (qa, ta), (qb, tb) = point(seg), point(seg + 1)
            where = (f'between the start state and point 0 ({tb - origin_s:.3f} s){start_note}' if seg == 0 else
                     f'between trajectory points {seg - 1} ({ta - origin_s:.3f} s) and {seg} '
                     f'({tb - origin_s:.3f} s)')
            c = self.classify_step(qa, qb, tb - ta, where=where, sampled=False)
            if c is not None:
                out[seg] = _replace(c, point=seg, t_from_start_s=float(ta - origin_s), begin_s=ta, end_s=tb)
        return out

    def _wrist_flip(self, index: int, q: np.ndarray) -> tuple[int, float, float, float] | None:
        """Joint 5 changed sign while 4 and 6 swung opposite ways: (anchor index, d4, d6, old q5)."""
        q4, q5, q6 = q[3:6].tolist()
        th = self.thresholds
        found = None
        anchor = self.state.anchor
        if anchor is not None and q5 != 0.0 and (q5 > 0.0) != (anchor[1] > 0.0):
            d4, d6 = q4 - anchor[2], q6 - anchor[3]
            sw = th.wrist_flip_swing_rad
            if abs(d4) >= sw and abs(d6) >= sw and d4 * d6 < 0.0:
                found = (anchor[0], d4, d6, anchor[1])
                self.state.anchor = (index, q5, q4, q6)
        if abs(q5) >= th.wrist_flip_zone_rad:
            self.state.anchor = (index, q5, q4, q6)
        return found

    def _check_limits(self, t: float, index: int, q: np.ndarray, events: list[JumpEvent]) -> None:
        """Joint-limit violation (ERROR) and proximity (WARN), each reported when it starts."""
        tmp = self._buf_b
        # Distance inside the nearest limit, half range - |q - mid range|: negative past a limit.
        np.subtract(q, self._mid, out=tmp)
        np.abs(tmp, out=tmp)
        np.subtract(self._half_range, tmp, out=tmp)
        viol = self.state.active[JumpKind.JOINT_LIMIT]
        prox = self.state.active[JumpKind.LIMIT_PROXIMITY]
        np.less(tmp, self._margin, out=self._mask)
        if not (np.count_nonzero(self._mask) or np.count_nonzero(prox)):
            return
        for i in range(self._n):
            inside = float(tmp[i])
            name = self.joint_names[i]
            side = 'upper' if q[i] > self._mid[i] else 'lower'
            limit = self._upper[i] if side == 'upper' else self._lower[i]
            if not prox[i] and inside < self._margin[i]:
                prox[i] = True
                if inside >= 0.0:
                    events.append(JumpEvent(
                        t, index, name, JumpKind.LIMIT_PROXIMITY,
                        f'{name} at {float(q[i]):+.4f} rad is {inside:.4f} rad from its {side} limit '
                        f'{limit:+.4f} rad (margin {self._margin[i]:.4f} rad)',
                        inside, float(self._margin[i]), 'rad', Severity.WARN))
            elif prox[i] and inside > self._margin_clear[i]:
                prox[i] = False
            if not viol[i] and inside < 0.0:
                viol[i] = True
                events.append(JumpEvent(
                    t, index, name, JumpKind.JOINT_LIMIT,
                    f'{name} at {float(q[i]):+.4f} rad is {-inside:.4f} rad past its {side} limit {limit:+.4f} rad',
                    float(q[i]), float(limit), 'rad', Severity.ERROR))
            elif viol[i] and inside > self._viol_clear[i]:
                viol[i] = False

    def _level(self, kind: JumpKind, t: float, index: int, mag: np.ndarray, limit: np.ndarray, clear: np.ndarray,
               raw: np.ndarray, unit: str, severity: Severity, text: str, events: list[JumpEvent],
               suppress: set[int] | None = None) -> None:
        """A lasting condition per joint: report when |value| passes `limit`, clear below `clear`."""
        active = self.state.active[kind]
        np.greater(mag, limit, out=self._mask)
        if not (np.count_nonzero(self._mask) or np.count_nonzero(active)):
            return
        for i in range(self._n):
            v = float(mag[i])
            if not active[i] and v > limit[i]:
                active[i] = True
                if suppress and i in suppress:
                    continue
                name = self.joint_names[i]
                events.append(JumpEvent(t, index, name, kind,
                                        f'{name} ' + text.format(v=float(raw[i]), lim=float(limit[i])),
                                        v, float(limit[i]), unit, severity))
            elif active[i] and v < clear[i]:
                active[i] = False

    def _check_torques(self, t: float, index: int, tau: np.ndarray, events: list[JumpEvent]) -> None:
        """Torque steps between samples (ERROR, each time) and torque rate (WARN, when it starts)."""
        if self.state.t_tau is None:
            return
        dt = t - self.state.t_tau
        dtau, absd = self._buf_a, self._buf_b
        np.subtract(tau, self.state.tau_prev, out=dtau)
        np.abs(dtau, out=absd)
        np.greater(absd, self._step, out=self._mask)
        stepped: set[int] | None = None
        if np.count_nonzero(self._mask):
            stepped = set()
            for i in np.flatnonzero(self._mask).tolist():
                name = self.joint_names[i]
                stepped.add(i)
                events.append(JumpEvent(
                    t, index, name, JumpKind.TORQUE_STEP,
                    f'{name} torque stepped {float(dtau[i]):+.1f} N m in {dt:.4f} s '
                    f'({float(self.state.tau_prev[i]):+.1f} -> {float(tau[i]):+.1f} N m); threshold {self._step[i]:.1f} N m',
                    float(absd[i]), float(self._step[i]), 'N m', Severity.ERROR))
        rate = self._buf_c
        np.divide(absd, dt, out=rate)
        np.copysign(rate, dtau, out=dtau)  # signed rate for the message, |rate| in `rate`
        # A step is also a steep rate: the step event says it, the rate state still latches.
        self._level(JumpKind.TORQUE_RATE, t, index, rate, self._rate, self._rate_clear, dtau, 'N m/s',
                    Severity.WARN, 'torque rate {v:+.0f} N m/s is above {lim:.0f} N m/s', events, stepped)

    def _check_singularity(self, t: float, index: int, q: np.ndarray, events: list[JumpEvent],
                           measured: dict[str, float] | None = None) -> None:
        """Closeness to a singularity: the Jacobian's inverse condition number, and the
        wrist, elbow and shoulder configurations of a spherical-wrist arm, with hysteresis
        (`measured`: q's measures, found already)."""
        measures = self.state.measures
        if measured is None:
            self.measure(q, measures)
        else:
            measures.update(measured)
        inv_cond = measures['jacobian_inv_cond']
        th = self.thresholds
        if self._geometry is not None:
            self._hysteresis(t, index, 'wrist', measures['wrist_rad'], th.wrist_enter_rad, th.wrist_leave_rad,
                             inv_cond, events)
            self._hysteresis(t, index, 'elbow', measures['elbow_rad'], th.elbow_enter_rad, th.elbow_leave_rad,
                             inv_cond, events)
            self._hysteresis(t, index, 'shoulder', measures['shoulder_m'], th.shoulder_enter_m, th.shoulder_leave_m,
                             inv_cond, events)
        self._hysteresis(t, index, 'jacobian', inv_cond, th.jacobian_enter, th.jacobian_leave, inv_cond, events)

    def measure(self, q: np.ndarray, measures: dict[str, float] | None = None) -> dict[str, float]:
        """The singularity measures of q (rad): jacobian_inv_cond (1), and for a spherical
        wrist wrist_rad, elbow_rad, shoulder_m; into `measures` if given. No state changes.
        measure_rows() of one row."""
        return self.measure_rows(np.asarray(q, dtype=float)[None, :], [{} if measures is None else measures])[0]

    def measure_rows(self, q: np.ndarray, into: list[dict[str, float]] | None = None) -> list[dict[str, float]]:
        """measure() of each row of q (m, n) rad (into: one dict per row to fill, else new
        ones). Pinocchio's Jacobian row by row, their singular values in one stacked SVD:
        numpy's per-call overhead of a 6 x 6 SVD (~70 us) is most of a measure, and LAPACK
        takes each matrix of the stack as it takes one alone (the same values, bit for bit)."""
        m = q.shape[0]
        out = [{} for _ in range(m)] if into is None else into
        if not m:
            return out
        model, data = self._model, self._data
        jacs = np.empty((m, 6, model.nv))
        geo = self._geometry
        scale = 1.0 / self._arm_length_m
        for r in range(m):
            measures = out[r]
            pin.computeJointJacobians(model, data, q[r])  # also the joint placements data.oMi
            pin.updateFramePlacement(model, data, self._tool)
            jac = jacs[r]
            jac[:] = pin.getFrameJacobian(model, data, self._tool, pin.LOCAL)
            # Divide the linear rows by the arm length so m/rad and rad/rad rows compare.
            jac[:3] *= scale
            # First in a new dict's order (the statuses list them so); its value after the SVD.
            measures['jacobian_inv_cond'] = 0.0
            if geo is not None:
                self._wrist_elbow_shoulder(data, geo, measures)
        sv = np.linalg.svd(jacs, compute_uv=False)
        for measures, lo, hi in zip(out, sv[:, -1].tolist(), sv[:, 0].tolist()):
            measures['jacobian_inv_cond'] = lo / hi if hi > 0.0 else 0.0
        return out

    @staticmethod
    def _wrist_elbow_shoulder(data: Any, geo: _WristGeometry, measures: dict[str, float]) -> None:
        """wrist_rad, elbow_rad, shoulder_m of the configuration `data` holds (after
        computeJointJacobians), into `measures`."""
        jw = data.J  # world-frame joint Jacobian: angular rows are the joint axes
        oMi = data.oMi
        # Axis 1 does not move with q: its point and direction were taken once.
        (p1x, p1y, p1z), (a1x, a1y, a1z) = geo.axis1
        a4x, a4y, a4z = jw[3:, geo.v4].tolist()
        a6x, a6y, a6z = jw[3:, geo.v6].tolist()
        m5 = oMi[geo.j5]
        if geo.centre_is_origin:
            wx, wy, wz = m5.translation.tolist()
        else:
            wx, wy, wz = (m5.rotation @ geo.centre_in_j5 + m5.translation).tolist()
        p2x, p2y, p2z = oMi[geo.j2].translation.tolist()
        p3x, p3y, p3z = oMi[geo.j3].translation.tolist()
        # Wrist: angle between axes 4 and 6, folded to [0, pi/2] (parallel or antiparallel).
        cx, cy, cz = a4y * a6z - a4z * a6y, a4z * a6x - a4x * a6z, a4x * a6y - a4y * a6x
        wrist = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), abs(a4x * a6x + a4y * a6y + a4z * a6z))
        # Elbow: angle of the forearm (joint 3 -> wrist centre) from the line of joints 2-3.
        ux, uy, uz = p3x - p2x, p3y - p2y, p3z - p2z
        un = math.sqrt(ux * ux + uy * uy + uz * uz) or 1.0
        ux, uy, uz = ux / un, uy / un, uz / un
        fx, fy, fz = wx - p3x, wy - p3y, wz - p3z
        along = fx * ux + fy * uy + fz * uz
        ox, oy, oz = fx - along * ux, fy - along * uy, fz - along * uz
        elbow = math.atan2(math.sqrt(ox * ox + oy * oy + oz * oz), abs(along))
        # Shoulder: distance of the wrist centre from axis 1.
        vx, vy, vz = wx - p1x, wy - p1y, wz - p1z
        along = vx * a1x + vy * a1y + vz * a1z
        ox, oy, oz = vx - along * a1x, vy - along * a1y, vz - along * a1z
        shoulder = math.sqrt(ox * ox + oy * oy + oz * oz)
        measures['wrist_rad'] = wrist
        measures['elbow_rad'] = elbow
        measures['shoulder_m'] = shoulder

    def _hysteresis(self, t: float, index: int, name: str, value: float, enter: float, leave: float,
                    inv_cond: float, events: list[JumpEvent]) -> None:
        active = self.state.sing_active
        if active[name]:
            if value > leave:
                active[name] = False
            return
        if value >= enter:
            return
        active[name] = True
        if name == 'jacobian' and self._geometry is not None:
            return  # with the geometric checks available, the Jacobian measure only adds detail
        names, th = self.joint_names, self.thresholds
        if name == 'wrist':
            joint, unit = names[4], 'rad'
            cause = (f'wrist singularity: axes of {names[3]} and {names[5]} are {math.degrees(value):.2f} deg '
                     f'from parallel (enter below {math.degrees(enter):.2f} deg, leave above '
                     f'{math.degrees(leave):.2f} deg)')
        elif name == 'elbow':
            joint, unit = names[2], 'rad'
            cause = (f'elbow singularity: arm stretched or folded, the wrist centre {math.degrees(value):.2f} deg '
                     f'off the line of {names[1]}-{names[2]} (enter below {math.degrees(enter):.2f} deg, '
                     f'leave above {math.degrees(leave):.2f} deg)')
        elif name == 'shoulder':
            joint, unit = names[0], 'm'
            cause = (f'shoulder singularity: the wrist centre is {value:.4f} m from the axis of {names[0]} '
                     f'(enter below {enter:.4f} m, leave above {leave:.4f} m)')
        else:
            joint, unit = None, '1'
            cause = (f'near a singularity: inverse condition number of the scaled tool Jacobian {value:.4g} '
                     f'(enter below {th.jacobian_enter:g}, leave above {th.jacobian_leave:g})')
        events.append(JumpEvent(t, index, joint, JumpKind.SINGULARITY,
                                f'{cause}; Jacobian inverse condition number {inv_cond:.4g}',
                                value, enter, unit, Severity.WARN))


def detect_all(robot: RobotModel, t: Sequence[float] | np.ndarray, q: Sequence | np.ndarray,
               qd: Sequence | np.ndarray | None = None, qdd: Sequence | np.ndarray | None = None,
               tau: Sequence | np.ndarray | None = None, branches: Iterable[Any] | None = None,
               thresholds: JumpThresholds | None = None) -> list[JumpEvent]:
    """All events of a whole motion (the planner, bag replay): JumpDetector.update_block.

    Args:
        t: N sample times, s; q, qd, qdd, tau: arrays (N, nq) in rad, rad/s, rad/s^2, N m,
            or None to skip those checks; branches: N IK branch labels, or None.
    """
    t_arr = np.asarray(t, dtype=float)
    if t_arr.ndim != 1:
        raise InputError(f't must be a 1-D array of sample times (s), got shape {t_arr.shape}')
    n = len(t_arr)

    def rows(name: str, a: Any) -> np.ndarray | None:
        if a is None:
            return None
        arr = np.asarray(a, dtype=float)
        if arr.shape != (n, robot.nq):
            raise InputError(f'{name} must have shape ({n}, {robot.nq}) to match t, got {arr.shape}')
        return arr

    q_a, qd_a, qdd_a, tau_a = rows('q', q), rows('qd', qd), rows('qdd', qdd), rows('tau', tau)
    labels = list(branches) if branches is not None else None
    if labels is not None and len(labels) != n:
        raise InputError(f'branches must have {n} labels to match t, got {len(labels)}')
    if q_a is None:
        raise InputError('q is needed: the positions of the motion (rad)')
    detector = JumpDetector(robot, thresholds, history=1)
    return detector.update_block(t_arr, q_a, qd_a, qdd_a, tau_a, labels)
