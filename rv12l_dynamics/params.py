"""The node's parameters, declared once: name, type, default, description, validation.

As in ros2_controllers' generate_parameter_library tables, this one table is where the ROS
parameter declarations, the run-time checks and the documented `config/rv12l.yaml` all
come from, so they cannot drift apart. Plain Python: importable and testable without rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import TYPE_CHECKING, Any

from rv12l_dynamics.errors import InputError

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Mapping


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter.

    Attributes:
        name: Full parameter name (dots for groups, as in a params file).
        default: Default value; its Python type is the parameter's type.
        description: What it does, when to change it, and what zero or empty means.
        read_only: Fixed at start-up (a change would need a restart).
        check: Returns None if a value is acceptable, else the reason it is not.
    """

    name: str
    default: Any
    description: str
    read_only: bool = False
    check: Callable[[Any], str | None] | None = None

    def validate(self, value: Any) -> Any:
        """The value, converted to the parameter's type, or InputError with the reason."""
        value = _coerce(self.name, self.default, value)
        if self.check is not None:
            reason = self.check(value)
            if reason:
                raise InputError(f'parameter {self.name}: {reason} (got {value!r})')
        return value


def _coerce(name: str, default: Any, value: Any) -> Any:
    kind = type(default)
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if kind is list:
        if not isinstance(value, (list, tuple)):
            raise InputError(f'parameter {name}: must be a list, got {value!r}')
        if default and isinstance(default[0], float):
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                raise InputError(f'parameter {name}: must be a list of numbers, got {value!r}')
            return [float(v) for v in value]
        return list(value)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise InputError(f'parameter {name}: must be a {kind.__name__}, got {value!r}')
    return value


def positive(value: float) -> str | None:
    return None if math.isfinite(value) and value > 0 else 'must be a finite number > 0'


def non_negative(value: float) -> str | None:
    return None if math.isfinite(value) and value >= 0 else 'must be a finite number >= 0 (0 disables)'


def one_of(*choices: str) -> Callable[[str], str | None]:
    def check(value: str) -> str | None:
        return None if value in choices else f'must be one of {", ".join(choices)}'
    return check


def finite_list(n: int, minimum: float | None = None) -> Callable[[list], str | None]:
    def check(value: list) -> str | None:
        if len(value) != n or not all(math.isfinite(v) for v in value):
            return f'must be {n} finite numbers'
        if minimum is not None and any(v < minimum for v in value):
            return f'every value must be >= {minimum}'
        return None
    return check


def unique_names(value: list) -> str | None:
    if len(set(value)) != len(value):
        return 'joint names must be unique'
    return None


NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('robot_description', '',
              'URDF XML of the robot (the ROS robot_description convention). Empty: use urdf_path.',
              read_only=True),
    ParamSpec('urdf_path', '',
              'Path of a URDF file, used when robot_description is empty. Empty: the bundled '
              'RV12L (share/rv12l_dynamics/config/rv12l.urdf).', read_only=True),
    ParamSpec('base_link', 'base_link', 'First link of the chain; gravity and base-frame wrenches '
              'are expressed in its axes.', read_only=True),
    ParamSpec('tool_link', 'tool0', 'Last link of the chain: where the torch payload and the '
              'process wrench act.', read_only=True),
    ParamSpec('joints', [''],
              'Joint names, in the order of the effort command array (the joints parameter of '
              'the forward_command_controller). [""] or []: every joint of the chain, base to tool.',
              read_only=True),
    ParamSpec('gravity_m_s2', [0.0, 0.0, -9.80665],
              'Gravity vector in the base_link frame, m/s^2. Change it for a wall or ceiling mount.',
              read_only=True, check=finite_list(3)),
    ParamSpec('payload.mass_kg', 12.0, 'Torch mass, kg (0: no torch). Can change at run time.',
              check=non_negative),
    ParamSpec('payload.com_m', [0.0, 0.0, 0.10],
              'Torch centre of mass in the tool_link frame, m. Can change at run time.',
              check=finite_list(3)),
    ParamSpec('payload.inertia_kgm2', [0.06, 0.06, 0.03],
              'Torch principal moments of inertia about its centre of mass, in tool_link axes, '
              'kg m^2. Can change at run time.', check=finite_list(3, minimum=0.0)),
    ParamSpec('control_rate_hz', 500.0,
              'Rate of the control loop that samples the trajectory and publishes efforts, Hz. '
              'Holds 1 kHz and 2 kHz on the events executor.', read_only=True, check=positive),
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
              read_only=True, check=non_negative),
    ParamSpec('executor', 'events',
              '"events": rclpy.experimental.EventsExecutor (a third of the CPU at 1 kHz); '
              '"single_threaded": the classic executor.', read_only=True,
              check=one_of('events', 'single_threaded')),
    ParamSpec('thread_priority', 0,
              'SCHED_FIFO priority (1-99) of the node\'s threads (the control cycles, their timer, '
              'DDS), as ros2_control\'s controller_manager thread_priority; 0: normal scheduling. '
              'On a loaded machine it keeps the cycles on time. Needs the right to it (e.g. a group '
              'with rtprio 99 in /etc/security/limits.d, or CAP_SYS_NICE); without it the node says '
              'so once and runs at normal priority.',
              read_only=True, check=lambda v: None if 0 <= v <= 99 else 'must be 0 (off) or 1-99'),
    ParamSpec('cpu_affinity', -1,
              'The CPU core (0, 1, ...) to bind every thread of the node to, as ros2_control_node\'s '
              'cpu_affinity; -1: not bound. The cycle, its timer and the DDS threads that hand them '
              'their messages then share one core and its caches; best an isolated one (isolcpus).',
              read_only=True, check=lambda v: None if v >= -1 else 'must be -1 (not bound) or a core number'),
    ParamSpec('command_source', 'auto',
              'What the torques are computed for. "trajectory": the active joint_trajectory '
              'only; "measured": gravity and velocity terms at the measured joint_states; '
              '"auto": the trajectory while one is active, else the measured state.',
              check=one_of('auto', 'trajectory', 'measured')),
    ParamSpec('joint_state_timeout_s', 0.1,
              'joint_states older than this (by header stamp, and by arrival) are stale, s. '
              '0 disables the check.', check=non_negative),
    ParamSpec('trajectory_timeout_s', 0.0,
              'With command_source "trajectory": how long after the end of the last trajectory '
              'it is still held before the input is treated as stale, s. 0: hold forever.',
              check=non_negative),
    ParamSpec('wrench_timeout_s', 0.1,
              'A tool_wrench older than this is dropped (treated as zero, with a warning), s. '
              '0: a wrench never expires.', check=non_negative),
    ParamSpec('stale_behavior', 'gravity_hold',
              'What the node commands when its input is stale. "gravity_hold": gravity '
              'compensation at the last measured joint positions; "stop": publish nothing.',
              check=one_of('gravity_hold', 'stop')),
    ParamSpec('clamp_efforts', True,
              'Clamp commanded torques to the effort limits (each clamp is reported). false: '
              'publish them unclamped, still reported.'),
    ParamSpec('effort_limit_scale', 1.0,
              'Factor on the URDF effort limits used for clamping and the torque checks '
              '(0 < scale <= 1 tightens them; it cannot raise them beyond what the drives give).',
              check=lambda v: None if math.isfinite(v) and 0 < v <= 1 else 'must be > 0 and at most 1'),
    ParamSpec('diagnostics.period_s', 1.0,
              'Period of the full diagnostic status set on /diagnostics, s (diagnostic_updater '
              'default). Jump warnings go out the cycle they are detected.', check=positive),
    ParamSpec('diagnostics.hardware_id', 'rv12l',
              'hardware_id of every diagnostic status (the cell or robot serial).'),
    ParamSpec('inputs.max_trajectory_bytes', 64 * 1024 * 1024,
              'Largest serialized joint_trajectory message taken, bytes; a larger one is refused '
              'unread, with a diagnostic. 64 MiB admits every trajectory the 100 000-point cap '
              'admits, with positions, velocities, accelerations and efforts, for up to 19 joints '
              '(a 6-joint one takes at most 23 MB); a message beyond it is not a trajectory to run.',
              read_only=True, check=lambda v: None if v >= 1024 else 'must be >= 1024 bytes'),
    ParamSpec('inputs.max_message_bytes', 64 * 1024,
              'Largest serialized joint_states or tool_wrench message taken, bytes; a larger one is '
              'refused unread, with a diagnostic. 64 KiB holds the joint_states of about 1000 joints '
              '(the arm\'s 6 take about 300 bytes).',
              read_only=True, check=lambda v: None if v >= 1024 else 'must be >= 1024 bytes'),
    ParamSpec('qos.depth', 10, 'History depth of every subscription and publisher.',
              read_only=True, check=lambda v: None if v >= 1 else 'must be >= 1'),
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


def validate_updates(table: Mapping[str, ParamSpec], updates: Mapping[str, Any]) -> dict[str, Any]:
    """Check a batch of run-time parameter changes; all of them, or InputError with a reason."""
    checked = {}
    for name, value in updates.items():
        spec = table.get(name)
        if spec is None:
            raise InputError(f'unknown parameter {name}')
        if spec.read_only:
            raise InputError(f'parameter {name} is read-only; restart the node to change it')
        checked[name] = spec.validate(value)
    return checked


def params_yaml(table: Mapping[str, ParamSpec], node_name: str = 'torque_node') -> str:
    """The documented parameters file (`--ros-args --params-file`), from the table."""
    import json

    lines = [
        '# Parameters of rv12l_dynamics torque_node, with their defaults.',
        '# Generated from rv12l_dynamics/params.py by `rv12l params --yaml`; do not edit by hand.',
        '# Use: ros2 run rv12l_dynamics torque_node --ros-args --params-file config/rv12l.yaml',
        f'{node_name}:',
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
            ro = ' (read-only)' if spec.read_only else ''
            for chunk in _wrap(spec.description + ro, 88 - len(indent) - 2):
                lines.append(f'{indent}# {chunk}')
            lines.append(f'{indent}{key}: {json.dumps(spec.default)}')
    return '\n'.join(lines) + '\n'


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width) or ['']
