"""Diagnostic statuses (diagnostic_updater conventions) from the jump detector and the node's own checks, ROS-free."""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import TYPE_CHECKING, Any

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.jumps import JumpKind

if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping
    from types import ModuleType

    from rv12l_dynamics.jumps import JumpDetector, JumpEvent

# Levels as in diagnostic_msgs/msg/DiagnosticStatus (a byte there; plain ints here).
OK = 0
WARN = 1
ERROR = 2
STALE = 3
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}

DEFAULT_HOLD_S = 2.0
"""How long (s) an instantaneous event (a jump, a step, a flip) keeps its check at WARN or
ERROR: diagnostics are published at about 1 Hz, a jump lasts one sample."""

CHECK_KINDS: dict[str, tuple[JumpKind, ...]] = {
    'trajectory continuity': (JumpKind.POSITION_JUMP, JumpKind.WRAP, JumpKind.BRANCH_FLIP, JumpKind.WRIST_FLIP,
                              JumpKind.VELOCITY, JumpKind.ACCELERATION, JumpKind.INVALID_INPUT),
    'torque continuity': (JumpKind.TORQUE_STEP, JumpKind.TORQUE_RATE),
    'singularity': (JumpKind.SINGULARITY,),
    'joint limits': (JumpKind.JOINT_LIMIT, JumpKind.LIMIT_PROXIMITY),
}
"""Which detector event kinds feed which status (one status per check)."""

_OK_MESSAGES = {
    'trajectory continuity': 'joint motion continuous',
    'torque continuity': 'torques continuous',
    'singularity': 'away from singularities',
    'joint limits': 'within joint limits',
}


@dataclass
class Status:
    """One diagnostic status, field for field like diagnostic_msgs/msg/DiagnosticStatus.

    Attributes:
        level: OK (0), WARN (1), ERROR (2) or STALE (3).
        name: '<node name>: <check>', as diagnostic_updater names its tasks.
        message: One line for the operator.
        hardware_id: The robot (e.g. its URDF name).
        values: (key, value) string pairs, the KeyValues.
    """

    level: int
    name: str
    message: str
    hardware_id: str = ''
    values: list[tuple[str, str]] = field(default_factory=list)

    @property
    def level_name(self) -> str:
        return LEVEL_NAMES.get(self.level, str(self.level))


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return 'nan' if math.isnan(x) else f'{x:.6g}'
    return str(x)


def event_values(event: JumpEvent, prefix: str = 'event.') -> list[tuple[str, str]]:
    """The event's fields as KeyValues (magnitude and threshold with their unit)."""
    unit = f' {event.unit}' if event.unit else ''
    return [
        (f'{prefix}kind', event.kind.value),
        (f'{prefix}severity', event.severity.name),
        (f'{prefix}joint', event.joint or ''),
        (f'{prefix}t_s', f'{event.t_s:.6f}'),
        (f'{prefix}index', str(event.index)),
        (f'{prefix}magnitude', _fmt(event.magnitude) + unit),
        (f'{prefix}threshold', _fmt(event.threshold) + unit),
        (f'{prefix}cause', event.cause),
    ]


def detector_statuses(detector: JumpDetector, node_name: str, now_s: float, hold_s: float = DEFAULT_HOLD_S,
                      hardware_id: str = '') -> list[Status]:
    """The four detector statuses: trajectory continuity, torque continuity, singularity, joint limits.

    A check is at the worst severity of its conditions active now (a speed over its limit,
    a joint in its limit margin, a singularity zone) and of its events within the last
    `hold_s` seconds. `now_s` is on the clock of the t_s fed to the detector (ROS time in
    the node, bag time in replay).
    """
    states = detector.states()
    since = now_s - hold_s
    recent: dict[JumpKind, list[JumpEvent]] = {}
    for e in reversed(detector.history):
        if e.t_s < since:
            break  # history is in time order
        recent.setdefault(e.kind, []).append(e)
    out = []
    for check, kinds in CHECK_KINDS.items():
        level, worst = OK, None
        values: list[tuple[str, str]] = []
        for kind in kinds:
            st = states[kind]
            values.append((f'{kind.value}.count', str(st.count)))
            if st.active:
                values.append((f'{kind.value}.active', ', '.join(st.active)))
                if st.last is not None and int(st.last.severity) > level:
                    level, worst = int(st.last.severity), st.last
            for e in recent.get(kind, ()):
                if int(e.severity) > level or (int(e.severity) == level and worst is not None
                                               and e.t_s > worst.t_s):
                    level, worst = int(e.severity), e
        if check == 'singularity':
            for key, value in detector.measures.items():
                values.append((key, _fmt(value)))
        n_recent = sum(len(recent.get(k, ())) for k in kinds)
        if worst is None:
            message = _OK_MESSAGES[check]
        else:
            message = worst.cause
            if n_recent > 1:
                message += f' (+{n_recent - 1} more in the last {hold_s:g} s)'
            values.extend(event_values(worst))
        out.append(Status(level, f'{node_name}: {check}', message, hardware_id, values))
    return out


def input_freshness_status(node_name: str, ages_s: Mapping[str, float | None], max_age_s: float,
                           error_age_s: float | None = None, hardware_id: str = '') -> Status:
    """Input freshness: how old (s) the latest message of each input is.

    An input never received (age None) is STALE; older than `max_age_s` is WARN; older
    than `error_age_s` (default 10 x max_age_s) is ERROR.
    """
    error_age_s = 10.0 * max_age_s if error_age_s is None else error_age_s
    level, worst_msg = OK, ''
    values = [('max_age_s', _fmt(float(max_age_s))), ('error_age_s', _fmt(float(error_age_s)))]
    never = [name for name, age in ages_s.items() if age is None]
    for name, age in ages_s.items():
        values.append((f'{name}.age_s', 'never received' if age is None else _fmt(float(age))))
        if age is None:
            continue
        lvl = ERROR if age > error_age_s else WARN if age > max_age_s else OK
        if lvl > level:
            level, worst_msg = lvl, f'{name} is {age:.3f} s old (limit {max_age_s:g} s)'
    if never and level < ERROR:
        level, worst_msg = STALE, f'no message received yet on {", ".join(never)}'
    return Status(level, f'{node_name}: input freshness', worst_msg or 'inputs fresh', hardware_id, values)


MISSED_WARN_FRACTION = 0.01
"""Loop timing WARNs when more than this share of the cycles due in a window were missed: an
odd late cycle on a shared machine is normal, a per cent of them is a loop that cannot keep up."""

STALL_WARN_PERIODS = 20
"""... or when one gap between two cycles exceeds this many periods (40 ms at 500 Hz): a hole
in the command stream that the controller downstream sees."""


def loop_timing_status(node_name: str, rate_hz: float, target_rate_hz: float, compute_mean_us: float,
                       compute_max_us: float, missed_cycles: int, rate_tolerance: float = 0.1,
                       hardware_id: str = '', cycles: int | None = None, longest_gap_s: float = 0.0,
                       paced: bool = True) -> Status:
    """Loop timing: measured rate (Hz) against the target, compute time (us) against the period.

    WARN, for what the operator should act on rather than the odd late cycle of a shared
    machine: the rate outside target x (1 +- rate_tolerance) (as diagnostic_updater's
    FrequencyStatus), more than MISSED_WARN_FRACTION of the cycles due missed (of `cycles`
    run plus those missed; all missed ones count when `cycles` is not given), one gap between
    cycles longer than STALL_WARN_PERIODS periods, or a mean compute time above the period. A
    single cycle longer than the period is in the values, not warned about.
    ERROR: rate below half the target (or no cycles at all).
    With `paced` False (cycles triggered by joint_states) the rate and the gaps are those of
    joint_states (input freshness judges them): reported, not judged.
    """
    period_us = 1e6 / target_rate_hz
    problems: list[str] = []
    level = OK
    if paced:
        if rate_hz < 0.5 * target_rate_hz:
            level = ERROR
            problems.append(f'rate {rate_hz:.1f} Hz is below half the target {target_rate_hz:g} Hz: the '
                            'node is starved of CPU (see thread_priority) or control_rate_hz is too high')
        elif abs(rate_hz - target_rate_hz) > rate_tolerance * target_rate_hz:
            level = WARN
            problems.append(f'rate {rate_hz:.1f} Hz is outside {target_rate_hz:g} Hz +- {100 * rate_tolerance:g} %')
        due = missed_cycles + (cycles if cycles is not None else 0)
        if missed_cycles > 0 and missed_cycles > MISSED_WARN_FRACTION * due:
            level = max(level, WARN)
            problems.append(f'{missed_cycles} cycle(s) missed ({100 * missed_cycles / due:.1f} % of those due)')
        if longest_gap_s * 1e6 > STALL_WARN_PERIODS * period_us:
            level = max(level, WARN)
            problems.append(f'no command for {1e3 * longest_gap_s:.1f} ms (more than {STALL_WARN_PERIODS} periods)')
    if compute_mean_us > period_us:
        level = max(level, WARN)
        problems.append(f'compute time {compute_mean_us:.0f} us on average exceeds the {period_us:.0f} us '
                        'period: lower control_rate_hz')
    values = [('rate_hz', _fmt(float(rate_hz))), ('target_rate_hz', _fmt(float(target_rate_hz))),
              ('compute_mean_us', _fmt(float(compute_mean_us))), ('compute_max_us', _fmt(float(compute_max_us))),
              ('period_us', _fmt(period_us)), ('missed_cycles', str(int(missed_cycles))),
              ('longest_gap_ms', _fmt(1e3 * float(longest_gap_s)))]
    message = '; '.join(problems) if problems else (
        f'{rate_hz:.1f} Hz, compute {compute_mean_us:.0f} us mean, {compute_max_us:.0f} us max')
    return Status(level, f'{node_name}: loop timing', message, hardware_id, values)


class LoopTimer:
    """Collects the control loop's cycle times between two diagnostic publications.

    Call `cycle(start_s, end_s)` once per control cycle (monotonic clock, s); a gap between
    cycle starts above 1.5 periods counts the cycles it skipped as missed. `status()`
    builds the loop-timing status of the window and starts a new one. `paced` False: the
    cycles follow joint_states, not a timer (see loop_timing_status).
    """

    def __init__(self, target_rate_hz: float, paced: bool = True) -> None:
        if not (math.isfinite(target_rate_hz) and target_rate_hz > 0.0):
            raise InputError(f'target loop rate must be positive and finite (Hz), got {target_rate_hz!r}')
        self.target_rate_hz = float(target_rate_hz)
        self.paced = paced
        self._period_s = 1.0 / self.target_rate_hz
        self._last_start: float | None = None
        self._window_start: float | None = None
        self._reset_window()

    def _reset_window(self) -> None:
        self._cycles = 0
        self._compute_sum_s = 0.0
        self._compute_max_s = 0.0
        self._missed = 0
        self._longest_gap_s = 0.0

    def cycle(self, start_s: float, end_s: float) -> None:
        """Record one cycle that began at start_s and finished its work at end_s (s)."""
        if self._last_start is not None:
            gap = start_s - self._last_start
            if gap > 1.5 * self._period_s:
                self._missed += round(gap / self._period_s) - 1
            if gap > self._longest_gap_s:
                self._longest_gap_s = gap
        if self._window_start is None:
            self._window_start = start_s
        self._last_start = start_s
        busy = end_s - start_s
        self._cycles += 1
        self._compute_sum_s += busy
        if busy > self._compute_max_s:
            self._compute_max_s = busy

    def status(self, node_name: str, now_s: float, hardware_id: str = '') -> Status:
        """The loop-timing status of the cycles since the last call (now_s on the same clock)."""
        span = (now_s - self._window_start) if self._window_start is not None else 0.0
        rate = self._cycles / span if span > 0.0 else 0.0
        mean_us = 1e6 * self._compute_sum_s / self._cycles if self._cycles else 0.0
        st = loop_timing_status(node_name, rate, self.target_rate_hz, mean_us, 1e6 * self._compute_max_s,
                                self._missed, hardware_id=hardware_id, cycles=self._cycles,
                                longest_gap_s=self._longest_gap_s, paced=self.paced)
        self._reset_window()
        self._window_start = now_s
        return st


def to_ros(status: Status, msg_module: ModuleType) -> Any:
    """A diagnostic_msgs/msg/DiagnosticStatus from a Status; pass `diagnostic_msgs.msg` as msg_module."""
    return msg_module.DiagnosticStatus(
        level=bytes([status.level]), name=status.name, message=status.message, hardware_id=status.hardware_id,
        values=[msg_module.KeyValue(key=k, value=v) for k, v in status.values])


def to_ros_array(statuses: Iterable[Status], msg_module: ModuleType, stamp: Any = None) -> Any:
    """A diagnostic_msgs/msg/DiagnosticArray of the statuses; `stamp` a builtin_interfaces Time, or None."""
    arr = msg_module.DiagnosticArray(status=[to_ros(s, msg_module) for s in statuses])
    if stamp is not None:
        arr.header.stamp = stamp
    return arr
