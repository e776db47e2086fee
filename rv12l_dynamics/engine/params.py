"""The node's parameters, declared once: name, type, default, description, validation.

As in ros2_controllers' generate_parameter_library tables, this one table is where the ROS
parameter declarations, the run-time checks and the documented `config/rv12l.yaml` all
come from, so they cannot drift apart. Plain Python: importable and testable without rclpy.
"""

from __future__ import annotations

import array
from dataclasses import dataclass
import math
from typing import TYPE_CHECKING, Any

from rv12l_dynamics.engine.annotate import DEFAULT_RATE_HZ
from rv12l_dynamics.engine.preview import HORIZON_S, REJECT_MAX_S
from rv12l_dynamics.errors import InputError

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Mapping


TIGHTER = ('lower', 'higher')
"""The run-time directions of ParamSpec.tighter."""


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter.

    Attributes:
        name: Full parameter name (dots for groups, as in a params file).
        default: Default value; its Python type is the parameter's type.
        description: What it does, when to change it, and what zero or empty means.
        read_only: Fixed at start-up (a change would need a restart): every parameter whose
            change could make the output less safe, and those a change would not reach.
        check: Returns None if a value is acceptable, else the reason it is not.
        max_len: For a string, the most characters; for a list, the most items. Checked
            before anything looks at the items, so a huge value costs no more than a small one.
        tighter: For a limit or threshold that may change at run time: 'lower' or 'higher',
            the direction that makes it stricter. A run-time change the other way, past the
            start-up value, is refused (it would loosen what the node was started with).
        zero_is_off: 0 disables the limit (a timeout): for `tighter`, 0 is the loosest value.
        order: For a choice with `tighter`: its values from the loosest to the strictest
            (with tighter 'higher', a run-time change to a value before the start-up one is refused).
    """

    name: str
    default: Any
    description: str
    read_only: bool = False
    check: Callable[[Any], str | None] | None = None
    max_len: int | None = None
    tighter: str | None = None
    zero_is_off: bool = False
    order: tuple = ()

    def __post_init__(self) -> None:
        if self.tighter not in (None, *TIGHTER):
            raise ValueError(f'{self.name}: tighter must be one of {TIGHTER}, not {self.tighter!r}')

    def validate(self, value: Any) -> Any:
        """The value, converted to the parameter's type, or InputError with the reason."""
        if self.max_len is not None and isinstance(value, (str, list, tuple, array.array)) and len(value) > self.max_len:
            what = 'characters' if isinstance(value, str) else 'items'
            raise InputError(f'parameter {self.name}: at most {self.max_len} {what} (got {len(value)})')
        value = _coerce(self.name, self.default, value)
        if self.check is not None:
            reason = self.check(value)
            if reason:
                raise InputError(f'parameter {self.name}: {reason} (got {_short(value)})')
        return value

    def loosens(self, value: Any, start_up: Any) -> bool:
        """Whether `value` is a looser limit than the start-up one (see `tighter`)."""
        if self.tighter is None:
            return False
        if self.order:
            new, old = self.order.index(value), self.order.index(start_up)
        else:
            new, old = (math.inf if self.zero_is_off and v == 0 else v for v in (value, start_up))
        return new > old if self.tighter == 'lower' else new < old

    @property
    def runtime_rule(self) -> str:
        """How the parameter may change at run time, for listings ('' when freely)."""
        if self.read_only:
            return 'read-only: fixed at start-up'
        if self.tighter is not None:
            way = ' -> '.join(self.order) if self.order else self.tighter
            return f'at run time it may only be made stricter ({way}) than at start-up'
        return ''


def _short(value: Any) -> str:
    """repr of a value for a reason line, cut (a refused value may be huge)."""
    text = repr(value)
    return text if len(text) <= 80 else f'{text[:60]}... ({len(text)} characters)'


def _coerce(name: str, default: Any, value: Any) -> Any:
    kind = type(default)
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if kind is list:  # (a list set over the parameter service arrives as an array.array)
        if not isinstance(value, (list, tuple, array.array)):
            raise InputError(f'parameter {name}: must be a list, got {_short(value)}')
        if default and isinstance(default[0], float):
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                raise InputError(f'parameter {name}: must be a list of numbers, got {_short(value)}')
            return [float(v) for v in value]
        return list(value)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise InputError(f'parameter {name}: must be a {kind.__name__}, got {_short(value)}')
    return value



def positive(value: float) -> str | None:
    return None if math.isfinite(value) and value > 0 else 'must be a finite number > 0'


def non_negative(value: float) -> str | None:
    return None if math.isfinite(value) and value >= 0 else 'must be a finite number >= 0 (0 disables)'


def between(low: float, high: float, unit: str, *, zero_off: bool = False) -> Callable[[float], str | None]:
    """A number from low to high (both included; 0 too when zero_off: 0 disables)."""
    def check(value: float) -> str | None:
        if math.isfinite(value) and (low <= value <= high or (zero_off and value == 0)):
            return None
        return f'must be {"0 (off) or " if zero_off else ""}from {low:g} to {high:g} {unit}'.rstrip()
    return check


def one_of(*choices: str) -> Callable[[str], str | None]:
    def check(value: str) -> str | None:
        return None if value in choices else f'must be one of {", ".join(choices)}'
    return check


def finite_list(n: int, minimum: float | None = None, maximum: float | None = None) -> Callable[[list], str | None]:
    """n finite numbers, each within [minimum, maximum] (-maximum when minimum is None)."""
    def check(value: list) -> str | None:
        if len(value) != n or not all(math.isfinite(v) for v in value):
            return f'must be {n} finite numbers'
        low = -maximum if minimum is None and maximum is not None else minimum
        if low is not None and any(v < low for v in value):
            return f'every value must be >= {low:g}'
        if maximum is not None and any(v > maximum for v in value):
            return f'every value must be <= {maximum:g}'
        return None
    return check


GRAVITY_NORM_M_S2 = (9.7, 9.9)
"""The length a gravity_m_s2 may have, m/s^2: Earth's at any latitude and a cell's altitude
(9.76-9.84). A vector a decimal point off (-98.0665) or zero gave ten times (or none of) the
arm's gravity torques, silently."""


def earth_gravity(value: list) -> str | None:
    bad = finite_list(3, maximum=100.0)(value)
    if bad:
        return bad
    norm = math.sqrt(sum(v * v for v in value))
    low, high = GRAVITY_NORM_M_S2
    if not low <= norm <= high:
        return (f'its length must be Earth\'s gravity, {low:g} to {high:g} m/s^2, got {norm:.6g} '
                '(a wall or ceiling mount turns the vector, e.g. [0, 0, 9.80665] upside down)')
    return None


def unique_names(value: list) -> str | None:
    if len(set(value)) != len(value):
        return 'joint names must be unique'
    return None


MAX_NAME_CHARS = 256
"""The longest link, joint or hardware name (characters): every status carries hardware_id."""
MAX_PATH_CHARS = 4096
"""The longest urdf_path (Linux PATH_MAX)."""
MAX_URDF_CHARS = 16_000_000
"""The longest robot_description, characters (a URDF with its meshes referenced, not inlined)."""
MAX_JOINTS = 64
MAX_RATE_HZ = 10_000.0
"""The fastest control or state rate, Hz (a cycle every 100 us)."""
MIN_DIAGNOSTICS_PERIOD_S = 0.05
"""The shortest diagnostics.period_s: a full status set at most 20 times a second."""
MAX_PERIOD_S = 60.0
"""The longest diagnostics period and state or wrench timeout, s."""
MAX_TRAJECTORY_HOLD_S = 3600.0


NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('robot_description', '',
              'URDF XML of the robot (the ROS robot_description convention). Empty: use urdf_path.',
              read_only=True, max_len=MAX_URDF_CHARS),
    ParamSpec('urdf_path', '',
              'Path of a URDF file, used when robot_description is empty. Empty: the bundled '
              'RV12L (share/rv12l_dynamics/config/rv12l.urdf).', read_only=True, max_len=MAX_PATH_CHARS),
    ParamSpec('model_file', '',
              'Path of an identified model (rv12l identify -o MODEL.yaml): its link inertias replace '
              'the URDF\'s (its kinematics stay the URDF\'s); the payload stays the payload.* parameters '
              '(or payload_file\'s). Empty: the URDF\'s inertias.',
              read_only=True, max_len=MAX_PATH_CHARS),
    ParamSpec('payload_file', '',
              'Path of a model file of rv12l identify (a --payload-only one, or any -o MODEL.yaml): its '
              'payload (payload.mass_kg, payload.com_m in the tool_link frame, payload.inertia_kgm2 as a 3x3 '
              'tensor about the centre of mass) is the torch, read once at start-up, in place of the '
              'payload.* parameters, which are then refused at run time. A file that cannot be read, '
              'is not a model file, names another tool_link or gives a payload past the payload.* '
              'bounds stops the node with one line. Empty: the payload.* parameters.',
              read_only=True, max_len=MAX_PATH_CHARS),
    ParamSpec('friction_feedforward', True,
              'Add the joint friction of model_file (Coulomb and viscous, per joint, at the commanded '
              'velocity) to the feedforward torques. The torque breakdown stays the rigid-body one. '
              'No effect without model_file.', read_only=True),
    ParamSpec('base_link', 'base_link', 'First link of the chain; gravity and base-frame wrenches '
              'are expressed in its axes.', read_only=True, max_len=MAX_NAME_CHARS),
    ParamSpec('tool_link', 'tool0', 'Last link of the chain: where the torch payload and the '
              'process wrench act.', read_only=True, max_len=MAX_NAME_CHARS),
    ParamSpec('joints', [''],
              'Joint names, in the order of the effort command array (the joints parameter of '
              'the forward_command_controller). [""] or []: every joint of the chain, base to tool.',
              read_only=True, max_len=MAX_JOINTS,
              check=lambda v: None if all(isinstance(j, str) and len(j) <= MAX_NAME_CHARS for j in v)
              else f'every joint name must be at most {MAX_NAME_CHARS} characters'),
    ParamSpec('gravity_m_s2', [0.0, 0.0, -9.80665],
              'Gravity vector in the base_link frame, m/s^2. Change it for a wall or ceiling mount '
              f'(its direction; its length is Earth\'s, {GRAVITY_NORM_M_S2[0]:g} to {GRAVITY_NORM_M_S2[1]:g}).',
              read_only=True, check=earth_gravity, max_len=3),
    ParamSpec('payload.mass_kg', 12.0, 'Torch mass, kg (0: no torch; at most 1000). Can change at run time.',
              check=between(0.0, 1000.0, 'kg')),
    ParamSpec('payload.com_m', [0.0, 0.0, 0.10],
              'Torch centre of mass in the tool_link frame, m (each within +-10). Can change at run time.',
              check=finite_list(3, maximum=10.0), max_len=3),
    ParamSpec('payload.inertia_kgm2', [0.06, 0.06, 0.03],
              'Torch principal moments of inertia about its centre of mass, in tool_link axes, '
              'kg m^2 (0 to 1000, the largest at most the sum of the other two). Can change at run time.',
              check=finite_list(3, minimum=0.0, maximum=1000.0),
              max_len=3),
    ParamSpec('control_rate_hz', 500.0,
              'Rate of the control loop that samples the trajectory and publishes efforts, Hz '
              f'(1 to {MAX_RATE_HZ:g}). Holds 1 kHz and 2 kHz on the events executor.', read_only=True,
              check=between(1.0, MAX_RATE_HZ, 'Hz')),
    ParamSpec('cycle_trigger', 'timer',
              '"timer": a control cycle every 1/control_rate_hz on the node clock; '
              '"joint_states": a cycle on every joint_states message, right after it (the lowest '
              'latency from the measured state to the command, at the rate of the robot\'s '
              'state publisher). When they go stale (noticed within 10 ms of '
              'joint_state_timeout_s) the cycles go on at control_rate_hz on the timer.',
              read_only=True, check=one_of('timer', 'joint_states')),
    ParamSpec('state_publish_rate_hz', 0.0,
              'Rate of ~/feedforward and ~/torque_terms, Hz (joint_trajectory_controller\'s '
              'state_publish_rate). 0: every control cycle. The effort command always goes out every '
              'cycle; at 1 kHz each extra publication costs about as much CPU as the whole cycle\'s '
              'dynamics, so lower this when CPU matters more than a per-cycle record.',
              read_only=True, check=between(0.0, MAX_RATE_HZ, 'Hz')),
    # The two command outputs are fixed at start-up, both ways: off is not the safe side of a
    # switch for the robot the output feeds (a forward_command_controller holds the last effort
    # it got, in mid-seam; a JTC goes on with the last trajectory it got, not the one in force
    # here), and switched on at run time an output would start commanding a robot wired to the
    # other route. Which route drives the robot is decided when the cell is launched.
    ParamSpec('outputs.effort_commands', True,
              'Publish the effort command every cycle on effort_controller/commands (the '
              'forward_command_controller route). false: not published (the publisher is not even '
              'made): a node for the joint_trajectory_controller route, or a monitor.', read_only=True),
    ParamSpec('outputs.joint_trajectory_controller', True,
              'Publish each accepted trajectory, its points every 1/outputs.trajectory_rate_hz s with '
              'velocities, accelerations and the feedforward effort (RNEA with the payload, no process '
              'wrench, clamped as the effort commands), on joint_trajectory_controller/joint_trajectory '
              '(a stock JTC with an effort command interface executes it: docs/ros2_control.md). '
              'Refused trajectories are not published. false: not published.', read_only=True),
    ParamSpec('outputs.trajectory_rate_hz', DEFAULT_RATE_HZ,
              'Points per second of the trajectory for joint_trajectory_controller, Hz (1 to '
              f'{MAX_RATE_HZ:g}), besides the received points, which are all kept. JTC interpolates '
              'the effort linearly between points: at 100 Hz it stays within 0.03 N m of RNEA along '
              'the spline on a 2 s joint move given at 10 Hz (bench/bench_annotate.py). Fewer when '
              'a long trajectory would pass 100 000 points.',
              read_only=True, check=between(1.0, MAX_RATE_HZ, 'Hz')),
    ParamSpec('executor', 'events',
              '"events": rclpy.experimental.EventsExecutor (a third of the CPU at 1 kHz); '
              '"single_threaded": the classic executor.', read_only=True,
              check=one_of('events', 'single_threaded')),
    ParamSpec('thread_priority', 0,
              'SCHED_FIFO priority (1-99) of the node\'s threads (the control cycles, their timer, '
              'DDS; the trajectory worker one below), as ros2_control\'s controller_manager '
              'thread_priority; 0: normal scheduling. On a loaded machine it keeps the cycles on '
              'time. Needs the right to it (e.g. a group with rtprio 99 in /etc/security/limits.d, '
              'or CAP_SYS_NICE); without it the node says so once and runs at normal priority.',
              read_only=True, check=lambda v: None if 0 <= v <= 99 else 'must be 0 (off) or 1-99'),
    ParamSpec('cpu_affinity', -1,
              'The CPU core (0, 1, ...) to bind every thread of the node to, as ros2_control_node\'s '
              'cpu_affinity; -1: not bound. The cycle, its timer and the DDS threads that hand them '
              'their messages then share one core and its caches; best an isolated one (isolcpus).',
              read_only=True,
              check=lambda v: None if -1 <= v <= 4095 else 'must be -1 (not bound) or a core number 0-4095'),
    ParamSpec('command_source', 'auto',
              'What the torques are computed for. "trajectory": the active joint_trajectory '
              'only; "measured": gravity and velocity terms at the measured joint_states; '
              '"auto": the trajectory while one is active, else the measured state. Fixed at '
              'start-up: a switch in motion would step the torques.',
              read_only=True, check=one_of('auto', 'trajectory', 'measured')),
    ParamSpec('joint_state_timeout_s', 0.1,
              'joint_states older than this (by header stamp, and by arrival) are stale, s '
              f'(at most {MAX_PERIOD_S:g}). 0 disables the check.',
              check=between(1e-3, MAX_PERIOD_S, 's', zero_off=True), tighter='lower', zero_is_off=True),
    ParamSpec('joint_state_limit_margin_rad', 0.2,
              'How far beyond a URDF position limit a measured joint_states position may be, rad. '
              'Further out it is a driver fault (a wrong unit, an encoder or scaling fault: 1e10 rad '
              'is no pose): the message is rejected, reported in input validation, and the last good '
              'state held. 0.2 rad (11 deg) is more than the overtravel from a software limit to the '
              'hard stop of an arm of this size (a few degrees) and less than any limit read as '
              'degrees. Inside the margin, a position past the limit is taken and reported as a '
              'joint-limit violation.', read_only=True, check=between(0.0, 10.0, 'rad')),
    ParamSpec('trajectory_velocity_margin', 0.1,
              'How far (a fraction: 0.1 is 10 %) a trajectory\'s spline speed may exceed the URDF '
              'velocity limits; a trajectory over it, or whose points or splines leave the URDF '
              'position limits, is refused when it comes, naming the joint, the time and the value, '
              'and the one in force goes on. 10 % lets through the overshoot of re-interpolating a '
              'time-parameterised plan with cubic splines, not a plan made for another robot.',
              read_only=True, check=between(0.0, 1000.0, '')),
    ParamSpec('preview.on_jump', 'warn',
              'What a trajectory\'s preview does with a predicted ERROR (each trajectory is '
              'evaluated at the control rate when it comes, before its start, and its '
              '"trajectory preview" status published on /diagnostics): "warn": the status says it, '
              f'the trajectory runs (the status covers its first {HORIZON_S:g} s, the rest is checked as it '
              'runs); "reject": the trajectory is evaluated whole before it is accepted, in the '
              'worker thread (about 1.3 ms of CPU per s of trajectory at 500 Hz, 2.6 ms at 1 kHz), and '
              f'refused before it moves if it predicts an ERROR or runs longer than {REJECT_MAX_S:g} s, with the '
              'reason; the one in force goes on. At run time it may only be made stricter '
              '(warn -> reject) than at start-up.',
              check=one_of('warn', 'reject'), tighter='higher', order=('warn', 'reject')),
    ParamSpec('trajectory_timeout_s', 0.0,
              'With command_source "trajectory": how long after the end of the last trajectory '
              f'it is still held before the input is treated as stale, s (at most {MAX_TRAJECTORY_HOLD_S:g}). '
              '0: hold forever.',
              check=between(1e-3, MAX_TRAJECTORY_HOLD_S, 's', zero_off=True), tighter='lower', zero_is_off=True),
    ParamSpec('wrench_timeout_s', 0.1,
              'A tool_wrench older than this is dropped (treated as zero, with a warning), s '
              f'(at most {MAX_PERIOD_S:g}). 0: a wrench never expires.',
              check=between(1e-3, MAX_PERIOD_S, 's', zero_off=True), tighter='lower', zero_is_off=True),
    ParamSpec('stale_behavior', 'gravity_hold',
              'What the node commands when its input is stale. "gravity_hold": gravity '
              'compensation at the last measured joint positions; "stop": publish nothing.',
              read_only=True, check=one_of('gravity_hold', 'stop')),
    ParamSpec('clamp_efforts', True,
              'Clamp commanded torques to the effort limits (each clamp is reported). Only true: '
              'no torque beyond a limit goes on the wire, whatever the model (false published them).',
              read_only=True,
              check=lambda v: None if v else 'must be true: no torque beyond an effort limit goes on the '
                                             'wire (the clamp is reported on /diagnostics; '
                                             'effort_limit_scale tightens the limits)'),
    ParamSpec('effort_limit_scale', 1.0,
              'Factor on the URDF effort limits used for clamping and the torque checks '
              '(0 < scale <= 1 tightens them; it cannot raise them beyond what the drives give).',
              check=lambda v: None if math.isfinite(v) and 0 < v <= 1 else 'must be > 0 and at most 1',
              tighter='lower'),
    ParamSpec('contact.enabled', True,
              'Supervise the torque residual (a generalized-momentum observer on the efforts that '
              'joint_states carry) and raise `contact` on /diagnostics and ~/contact when it stays '
              'beyond its threshold: a torch crash or a fixture hit. Idle when joint_states carry no '
              'effort. Read-only (switching supervision off is less safe).', read_only=True),
    ParamSpec('contact.threshold_fraction', 0.15,
              'Contact threshold of each joint as a share of its effort limit (0.001 to 10), when '
              'contact.threshold_nm is not given: above what friction and a nominal model leave in '
              'the residual. At run time it may only be lowered.',
              check=between(0.001, 10.0, ''), tighter='lower'),
    ParamSpec('contact.threshold_nm', [0.0],
              'Contact thresholds, N m, one per joint in the chain\'s order (from the residual spread '
              'of an identified model\'s validation bag); [0.0]: use contact.threshold_fraction. '
              'Read-only.', read_only=True, max_len=64),
    ParamSpec('contact.hold_s', 0.005,
              'How long a residual must stay beyond its threshold to be a contact, s (0 to 1). At run '
              'time it may only be lowered.', check=between(0.0, 1.0, 's'), tighter='lower'),
    ParamSpec('contact.gain_per_s', 50.0,
              'Observer gain K, 1/s (1 to 1000): the residual follows an external torque with time '
              'constant 1/K; higher is faster and noisier. Read-only.',
              check=between(1.0, 1000.0, '1/s'), read_only=True),
    ParamSpec('diagnostics.period_s', 1.0,
              'Period of the full diagnostic status set on /diagnostics, s (diagnostic_updater '
              f'default; {MIN_DIAGNOSTICS_PERIOD_S:g} to {MAX_PERIOD_S:g}). Jump warnings go out the '
              'cycle they are detected.', check=between(MIN_DIAGNOSTICS_PERIOD_S, MAX_PERIOD_S, 's')),
    ParamSpec('diagnostics.hardware_id', 'rv12l',
              f'hardware_id of every diagnostic status (the cell or robot serial; at most {MAX_NAME_CHARS} '
              'characters).', max_len=MAX_NAME_CHARS),
    ParamSpec('inputs.max_trajectory_bytes', 64 * 1024 * 1024,
              'Largest serialized joint_trajectory message taken, bytes; a larger one is refused '
              'unread, with a diagnostic. 64 MiB admits every trajectory the 100 000-point cap '
              'admits, with positions, velocities, accelerations and efforts, for up to 19 joints '
              '(a 6-joint one takes at most 23 MB); a message beyond it is not a trajectory to run.',
              read_only=True, check=between(1024, 1 << 30, 'bytes')),
    ParamSpec('inputs.max_message_bytes', 64 * 1024,
              'Largest serialized joint_states or tool_wrench message taken, bytes; a larger one is '
              'refused unread, with a diagnostic. 64 KiB holds the joint_states of about 1000 joints '
              '(the arm\'s 6 take about 300 bytes).',
              read_only=True, check=between(1024, 1 << 30, 'bytes')),
    ParamSpec('inputs.trajectory_receiver', 'process',
              '"process" (the default): a receiver process the node starts (and restarts, and ends with it) '
              'takes, byte-caps and decodes joint_trajectory, so that a big message does not stall the control '
              'loop (160 MB over the cap: 259-1108 -> 8-14 ms here, under load), at ~70 MiB of RSS, a few '
              'ms more before a trajectory is taken (its take, decode and pipe: ~4 ms for the paper\'s 5 s seam) '
              'and a longer start (the node waits for the receiver to '
              'subscribe: first command 11-15 s against 5-9 s at load 11-13); it is its own DDS participant: a publisher that waits '
              'for joint_trajectory\'s subscriber waits for it. "node": the node takes joint_trajectory itself '
              '(a big one stalls the loop while rclpy takes it).',
              read_only=True, check=one_of('process', 'node')),
    ParamSpec('inputs.state_reader', 'thread',
              '"thread" (the default): a thread of the node takes joint_states and tool_wrench through rcl with the '
              'GIL released and sizes each message before Python holds it, so that one far over '
              'inputs.max_message_bytes does not stall the loop (27.6 MB: 58-72 -> 3 ms here); with '
              'cycle_trigger "joint_states" each message then hops from that thread to the executor\'s: more CPU '
              '(1 kHz, quiet: 57 -> 73 % of a core) and latency (in->out median 336 -> 470 us). "executor": '
              'rclpy\'s executor takes them, as before (a big one stalls the loop while rclpy copies it). '
              'Without support for the thread (an rclpy other than 7.x) the executor takes them, said in the log.',
              read_only=True, check=one_of('thread', 'executor')),
    ParamSpec('qos.depth', 10, 'History depth of every subscription and publisher (1 to 10000), but '
              'joint_trajectory\'s, which keeps every message until taken (a burst is counted, not dropped); '
              'also how many trajectories may wait to be prepared (one more supersedes the oldest, counted).',
              read_only=True, check=lambda v: None if 1 <= v <= 10_000 else 'must be from 1 to 10000'),
    ParamSpec('qos.reliability', 'reliable',
              '"reliable" or "best_effort" for joint_states and the effort commands; '
              'best_effort matches sensor-data publishers.', read_only=True,
              check=one_of('reliable', 'best_effort')),
)


def parameter_table(extra: Iterable[ParamSpec] = ()) -> dict[str, ParamSpec]:
    """Every parameter of the node by name, with `extra` (the jump thresholds) appended."""
    table = {p.name: p for p in NODE_PARAMETERS}
    for p in extra:
        table[p.name] = p
    return table


def validate_updates(table: Mapping[str, ParamSpec], updates: Mapping[str, Any],
                     start_up: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Check a batch of run-time parameter changes; all of them, or InputError with a reason.

    With the values the node started with (`start_up`), a limit may only be made stricter
    than it was then: a peer on the network cannot loosen what the operator started with.
    """
    checked = {}
    for name, value in updates.items():
        spec = table.get(name)
        if spec is None:
            raise InputError(f'unknown parameter {name}')
        if spec.read_only:
            raise InputError(f'parameter {name} is fixed at start-up (read-only); restart the node to change it')
        checked[name] = spec.validate(value)
        if start_up is not None and name in start_up and spec.loosens(checked[name], start_up[name]):
            now, was = (f'{v:g}' if isinstance(v, float) else repr(v) for v in (checked[name], start_up[name]))
            raise InputError(
                f'parameter {name}: {now} would loosen the start-up value {was}'
                f'{" (0: off)" if spec.zero_is_off else ""}; at run time it may only be made stricter '
                f'({spec.tighter}): restart the node with the new value to loosen it')
    return checked


def params_yaml(table: Mapping[str, ParamSpec], node_name: str = 'torque_node') -> str:
    """The documented parameters file (`--ros-args --params-file`), from the table. Its one
    section is `/**/<node_name>:`, which rcl applies to that node in any namespace (a plain
    `torque_node:` would apply only in the root one: rv12l_dynamics.engine.params_file)."""
    import json

    lines = [
        '# Parameters of rv12l_dynamics torque_node, with their defaults.',
        '# Generated from rv12l_dynamics/engine/params.py by `rv12l params --yaml`; do not edit by hand.',
        '# Use: ros2 run rv12l_dynamics torque_node --ros-args --params-file config/rv12l.yaml',
        '# The key below applies in any namespace (-r __ns:=/cell_1 included).',
        f'/**/{node_name}:',
        '  ros__parameters:',
    ]
    groups: dict[str, list[ParamSpec]] = {}
    for spec in table.values():
        groups.setdefault(spec.name.split('.')[0] if '.' in spec.name else '', []).append(spec)
    for group, specs in groups.items():
        indent = '    '
        if group:
            lines.append(f'{indent}{group}:')
            indent += '  '
        for spec in specs:
            key = spec.name.split('.', 1)[1] if group else spec.name
            rule = f' ({spec.runtime_rule})' if spec.runtime_rule else ''
            for chunk in _wrap(spec.description + rule, 88 - len(indent) - 2):
                lines.append(f'{indent}# {chunk}')
            lines.append(f'{indent}{key}: {json.dumps(spec.default)}')
    return '\n'.join(lines) + '\n'


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width) or ['']
