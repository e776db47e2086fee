"""Diagnostic statuses (diagnostic_updater conventions) from the jump detector and the node's own checks, ROS-free."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
import math
from typing import TYPE_CHECKING, Any

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.engine.jumps import AFTER_A_GAP, JumpKind
from rv12l_dynamics.engine.trajectory import STATE_LAG_REMEDY, STATE_LAGS

if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping, Sequence
    from types import ModuleType

    from rv12l_dynamics.engine.jumps import JumpDetector, JumpEvent

    import numpy as np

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

GROUPS: dict[str, tuple[str, ...]] = {
    'motion': ('trajectory continuity', 'torque continuity'),
    'singularity': ('singularity',),
    'joint limits': ('joint limits',),
}
"""Checks whose findings belong to one incident when they come together: a jump of the
trajectory brings its torque steps, speed and acceleration spikes with it."""

_PRIORITY = (JumpKind.BRANCH_FLIP, JumpKind.WRIST_FLIP, JumpKind.WRAP, JumpKind.POSITION_JUMP, JumpKind.VELOCITY,
             JumpKind.TORQUE_STEP, JumpKind.ACCELERATION, JumpKind.TORQUE_RATE, JumpKind.INVALID_INPUT,
             JumpKind.SINGULARITY, JumpKind.JOINT_LIMIT, JumpKind.LIMIT_PROXIMITY)
"""Which finding names an incident: the cause (a flip) before its consequences (speed, torque)."""

CHECK_OF: dict[JumpKind, str] = {k: check for check, kinds in CHECK_KINDS.items() for k in kinds}
GROUP_OF: dict[JumpKind, str] = {k: g for g, checks in GROUPS.items() for c in checks for k in CHECK_KINDS[c]}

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


@dataclass
class Incident:
    """One event as an operator sees it: the findings of one group (see GROUPS) that follow
    each other within the hold time, named by the most telling one (`primary`).

    Attributes:
        primary: The finding that names it (a branch flip before the torque steps it causes).
        events: Its findings, in time order.
        count: How many times the primary happened (its kind and joint) in the incident:
            1 for one flip, whatever the sampling phase or how many cycles it spans.
        cycles: Control cycles (detector samples) with findings.
    """

    group: str
    primary: JumpEvent
    events: list[JumpEvent]

    @property
    def first(self) -> JumpEvent:
        return self.events[0]

    @property
    def last(self) -> JumpEvent:
        return self.events[-1]

    @property
    def count(self) -> int:
        p = self.primary
        return sum(1 for e in self.events if e.kind is p.kind and e.joint == p.joint)

    @property
    def cycles(self) -> int:
        return len({e.index for e in self.events})

    @property
    def severity(self) -> int:
        return max(int(e.severity) for e in self.events)

    @property
    def check(self) -> str:
        """The check whose status carries it."""
        return CHECK_OF[self.primary.kind]

    def findings(self) -> str:
        """'branch_flip 1, torque_step 30, ...' in priority order."""
        c = Counter(e.kind for e in self.events)
        return ', '.join(f'{k.value} {c[k]}' for k in _PRIORITY if c[k])


_PRIORITY_INDEX = {k: i for i, k in enumerate(_PRIORITY)}


# Kinds whose magnitude and threshold are the same quantity, so that magnitude / threshold says
# how far over it a finding is: of several of one kind the worst names the incident, not the first
# (the paper's flip was named by a 0.0096 rad step before the 0.40 rad one).
_GRADED = frozenset({JumpKind.POSITION_JUMP, JumpKind.VELOCITY, JumpKind.ACCELERATION,
                     JumpKind.TORQUE_STEP, JumpKind.TORQUE_RATE})


def _excess(e: JumpEvent) -> float:
    """magnitude / threshold (1 at the threshold) for a graded kind, 0 otherwise."""
    if e.kind in _GRADED and e.threshold > 0 and math.isfinite(e.magnitude) and math.isfinite(e.threshold):
        return abs(e.magnitude) / e.threshold
    return 0.0


def _rank(e: JumpEvent) -> tuple:
    return (_PRIORITY_INDEX[e.kind], -int(e.severity), -_excess(e))


def incidents(events: Iterable[JumpEvent], hold_s: float = DEFAULT_HOLD_S) -> list[Incident]:
    """The events (in time order) grouped into incidents: per group, findings less than
    `hold_s` apart belong to one. In the order they started."""
    out: list[Incident] = []
    open_: dict[str, Incident] = {}
    top: dict[str, tuple] = {}  # per group, the open incident's primary's rank
    for e in events:
        g = GROUP_OF[e.kind]
        inc = open_.get(g)
        if inc is None or e.t_s - inc.events[-1].t_s >= hold_s or e.t_s < inc.events[-1].t_s:
            inc = open_[g] = Incident(g, e, [e])
            top[g] = _rank(e)
            out.append(inc)
        else:
            inc.events.append(e)
            # The kind's priority decides most comparisons: the whole rank only where it ties
            # or beats the primary's (an incident of thousands of torque findings after a
            # jump is ranked at the cost of a dict look-up per finding).
            if _PRIORITY_INDEX[e.kind] <= top[g][0]:
                r = _rank(e)
                if r < top[g]:
                    inc.primary, top[g] = e, r
    return out


def recent_incidents(detector: JumpDetector, now_s: float, hold_s: float = DEFAULT_HOLD_S) -> dict[str, Incident]:
    """Per group, the incident whose last finding is less than hold_s before now_s."""
    since = now_s - hold_s
    picked: dict[str, list[JumpEvent]] = {}
    closed: set[str] = set()
    # Back from the newest finding while the gaps stay below hold_s, per group (history is
    # in time order).
    for e in reversed(detector.history):
        g = GROUP_OF[e.kind]
        if g in closed:
            if len(closed) == len(GROUPS):
                break
            continue
        chain = picked.get(g)
        if (chain is None and e.t_s < since) or (chain is not None and chain[-1].t_s - e.t_s >= hold_s):
            closed.add(g)
            continue
        picked.setdefault(g, []).append(e)
    out = {}
    for g, chain in picked.items():
        chain.reverse()
        inc = incidents(chain, hold_s)[-1]
        out[g] = inc
    return out


def started_incidents(detector: JumpDetector, events: Sequence[JumpEvent], hold_s: float = DEFAULT_HOLD_S) -> list[Incident]:
    """Of one cycle's events (the newest of detector.history), the incidents they start:
    no finding of their group in the hold_s before. One per group, named by its primary."""
    if not events:
        return []
    index = events[0].index
    groups = {GROUP_OF[e.kind] for e in events}
    for e in reversed(detector.history):
        if not groups:
            break
        if e.index >= index:
            continue
        if events[0].t_s - e.t_s >= hold_s:
            break
        groups.discard(GROUP_OF[e.kind])
    return [inc for inc in incidents(events, hold_s) if inc.group in groups]


def _joints(e: JumpEvent) -> str:
    names = e.joints or ((e.joint,) if e.joint else ())
    return ', '.join(names) if names else 'the arm'


def remedy(event: JumpEvent) -> str:
    """What to do about an event, in the welding engineer's terms."""
    k = event.kind
    joints = _joints(event)
    plan = '`rv12l plan --advise` plans the seam from every start configuration and recommends one that avoids it'
    if k is JumpKind.BRANCH_FLIP:
        return (f'the trajectory changes arm configuration (inverse-kinematics branch): {joints} must jump, '
                f'which the arm cannot follow. Re-plan the seam from a start configuration that stays on one '
                f'branch: {plan}')
    if k is JumpKind.WRIST_FLIP:
        return (f'the wrist flips: {joints} turn about half a turn while the middle wrist joint passes zero. Start '
                f'the seam with the other wrist configuration, or tilt the torch so that the wrist stays away '
                f'from straight: {plan}')
    if k is JumpKind.WRAP:
        return (f'{joints}: the same angle written with another turn (2 pi), not a motion. Unwrap the '
                'trajectory\'s positions (numpy.unwrap) before sending them')
    if event.point == 0 and STATE_LAGS in event.cause:
        return STATE_LAG_REMEDY
    if k is JumpKind.POSITION_JUMP and AFTER_A_GAP in event.cause:
        return ('find why the samples were so far apart: in the node, the loop timing status (a starved control '
                'loop) and the inputs\' (joint_states or the trajectory paused) at this time; in a plan or a bag, '
                'sample it at the control rate. The motion itself was within the speed limit; the step came from '
                'the gap')
    if k is JumpKind.POSITION_JUMP:
        return (f'{joints} cannot move that far in that time: check the trajectory\'s points here, give it more '
                f'time, or re-plan it ({plan})')
    if k in (JumpKind.VELOCITY, JumpKind.ACCELERATION):
        return f'{joints} beyond its speed or acceleration limit: slow the seam down (a longer duration) or re-time it'
    if k in (JumpKind.TORQUE_STEP, JumpKind.TORQUE_RATE):
        return (f'the drive torque of {joints} changes faster than the drives follow: send trajectories with '
                'velocities and accelerations (a smooth spline), slow the seam down, or re-plan it to avoid a jump')
    if k is JumpKind.SINGULARITY:
        if event.cause.startswith('wrist'):
            return ('near a wrist singularity (the wrist stretched straight) small torch motions turn the outer '
                    'wrist joints fast and the wrist may flip: tilt the torch (change A or O) so that the wrist '
                    f'stays bent, or start from another configuration ({plan})')
        if event.cause.startswith('elbow'):
            return ('near an elbow singularity (the arm fully stretched or folded) the arm loses a direction of '
                    'motion: move the seam closer to or farther from the robot')
        if event.cause.startswith('shoulder'):
            return ('near a shoulder singularity (the wrist above the axis of the first joint) the first joint '
                    'turns fast for small motions: move the seam away from the base axis')
        return 'near a singular configuration the joints turn fast for small torch motions: move or re-plan the seam'
    if k in (JumpKind.JOINT_LIMIT, JumpKind.LIMIT_PROXIMITY):
        return (f'{joints} at or near its limit: start the seam from another configuration ({plan}) or move '
                'the seam within reach')
    return 'fix the publisher: positions, velocities and efforts must be finite, stamps increasing'


def _t_rel(e: JumpEvent) -> str:
    if e.t_from_start_s is None:
        return ''
    where = f' (trajectory point {e.point})' if e.point is not None else ''
    return f' at {e.t_from_start_s:.3f} s from the start{where}'


def incident_message(inc: Incident, torques: str = '') -> str:
    """One line: what happened, when, how often, the torques, and what to do."""
    p = inc.primary
    n = inc.count
    times = f'{n} times' if n > 1 else 'once'
    span = inc.last.t_s - inc.first.t_s
    over = f' over {span:.3f} s' if span > 0 else ''
    return (f'{p.cause}{_t_rel(p)}; {times}, {inc.cycles} cycle(s) with findings{over}'
            f'{torques}. What to do: {remedy(p)}')


def incident_values(inc: Incident, prefix: str = 'event.') -> list[tuple[str, str]]:
    p = inc.primary
    out = event_values(p, prefix)
    out += [(f'{prefix}count', str(inc.count)), (f'{prefix}cycles', str(inc.cycles)),
            (f'{prefix}findings', inc.findings()), (f'{prefix}joints', ', '.join(p.joints)),
            (f'{prefix}remedy', remedy(p))]
    if p.t_from_start_s is not None:
        out.append((f'{prefix}t_from_start_s', f'{p.t_from_start_s:.6f}'))
    if p.point is not None:
        out.append((f'{prefix}point', str(p.point)))
    return out


def detector_statuses(detector: JumpDetector, node_name: str, now_s: float, hold_s: float = DEFAULT_HOLD_S,
                      hardware_id: str = '', torques: str = '',
                      torque_values: Sequence[tuple[str, str]] = ()) -> list[Status]:
    """The four detector statuses: trajectory continuity, torque continuity, singularity, joint limits.

    A check is at the worst severity of its conditions active now (a speed over its limit,
    a joint in its limit margin, a singularity zone) and of the incident of its group within
    the last `hold_s` seconds (see `incidents`): one incident, one status whose count grows,
    however many cycles it spans. The incident's status says what happened, when (from the
    trajectory's start), how often, and what to do; `torques` (text) and `torque_values`
    (KeyValues), the demanded and commanded torques of a motion incident, are added to it.
    `now_s` is on the clock of the t_s fed to the detector (ROS time in the node, bag time
    in replay).
    """
    states = detector.states()
    current = recent_incidents(detector, now_s, hold_s)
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
        if check == 'singularity':
            for key, value in detector.measures.items():
                values.append((key, _fmt(value)))
        group = next(g for g, checks in GROUPS.items() if check in checks)
        inc = current.get(group)
        mine = [e for e in inc.events if e.kind in kinds] if inc is not None else []
        if inc is not None and inc.check == check:
            level = max(level, inc.severity)
            motion = group == 'motion'
            message = incident_message(inc, torques if motion else '')
            values.extend(incident_values(inc))
            if motion:
                values.extend(torque_values)
        elif mine:
            # Findings of this check that are the consequence of another check's incident.
            level = max(level, max(int(e.severity) for e in mine))
            # min(mine, key=_rank) (the first of the best), ranked among the kind of best
            # priority only: a torque incident's thousands of rate findings need no rank.
            best = min(_PRIORITY_INDEX[e.kind] for e in mine)
            top = min((e for e in mine if _PRIORITY_INDEX[e.kind] == best), key=_rank)
            message = (f'{top.cause} ({len(mine)} finding(s)); part of the {inc.primary.kind.value}'
                       f'{_t_rel(inc.primary)}: see {node_name}: {inc.check}')
            values.extend(event_values(top))
        elif worst is not None:
            message = worst.cause + _t_rel(worst) + f'. What to do: {remedy(worst)}'
            values.extend(event_values(worst))
            values.append(('event.remedy', remedy(worst)))
        else:
            message = _OK_MESSAGES[check]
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
        self._late_gap_s = 1.5 * self._period_s  # a gap above it skipped cycles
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
        last = self._last_start
        if last is not None:
            gap = start_s - last
            if gap > self._late_gap_s:
                self._missed += round(gap / self._period_s) - 1
            if gap > self._longest_gap_s:
                self._longest_gap_s = gap
        elif self._window_start is None:  # (the first cycle: status() sets it from then on)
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
