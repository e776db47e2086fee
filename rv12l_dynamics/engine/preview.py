"""A trajectory evaluated whole when it comes, before it moves: the node's preview.

The paper's lesson is to simulate the seam first. When a trajectory is accepted its plan
is evaluated at the control rate from its activation to its last point, on the batched
engine (evaluation.Engine), with the jump detector's state as the node's detector left it:
the events the cycles would find, and the torques they would command, are known before the
first cycle samples it. The node publishes the result as its `trajectory preview` status;
with preview.on_jump "reject" a predicted ERROR refuses the trajectory; and the control
cycle then serves the evaluated events instead of running the detector (pipeline.py).
Live checks that only measured inputs can trigger (a joint_states jump, staleness, a
wrench) stay in the cycle.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
import math
import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.engine import diagnostics
from rv12l_dynamics.engine.evaluation import Engine, step_segments
from rv12l_dynamics.engine.jumps import JumpKind, Severity
from rv12l_dynamics.engine.trajectory import sample_plan

if TYPE_CHECKING:
    from rv12l_dynamics.engine.jumps import DetectorState, JumpDetector, JumpEvent, JumpThresholds, StepClass
    from rv12l_dynamics.engine.trajectory import PreparedPlan
    from rv12l_dynamics.robot.dynamics import InverseDynamics
    from rv12l_dynamics.robot.model import RobotModel

PREVIEW_CHECK = 'trajectory preview'
"""The status's check name: '<node>: trajectory preview'."""

MAX_LISTED_EVENTS = 20
"""Events listed one by one in the status's KeyValues (the count is always there)."""

CHUNK_ROWS = 16384
"""Rows evaluated at once: the preview of a long trajectory keeps its events, not its arrays
(memory bounded whatever its length; the cycles compute their own torques)."""

HORIZON_S = 120.0
"""The preview at receipt covers at most this much of a trajectory from its activation, s (at
1 kHz, ~0.6 s of the worker's CPU; the trajectory is made active only once it is previewed);
the status says what was covered. The evaluation of a longer one goes on ahead of the cycles
(Timeline.extend: the node's worker keeps it ahead, replay extends it as its cycles need),
so that its cycles too are served, not checked live."""

REJECT_MAX_S = 600.0
"""Under preview.on_jump "reject" a trajectory is evaluated whole before it is accepted (so that
a refused one is never executed, whatever its length), in the worker thread: at most this much
of it from its activation, s; a longer one is refused (refusal_too_long)."""

ANCHOR_WINDOW_ROWS = 512
"""Rows looked back from a row for the wrist-flip anchor when the cycles stop serving a preview."""

LEAD_ROWS = ANCHOR_WINDOW_ROWS
"""Rows evaluated before a deferred start, at most: the handoff from what runs until then (a
hold, or the trajectory in force, which its own preview covers) is checked as the cycles meet
it, and a start hours ahead costs the same as one now (the wait is not evaluated row by row)."""


@dataclass
class Timeline:
    """What the cycles need of a preview: its events, and the detector's state at any row.

    Rows are at start_s + (k + offset) * period_s, k = 0 .. rows - 1; the arrays are
    not kept: state_at() samples the plan again where it is asked. A long trajectory's rows
    come in chunks (extend()) up to total_rows. `served`: the events the preview at receipt
    found from activation_s on (its status lists them; the cycles serve no earlier ones).
    """

    plan: PreparedPlan
    steps: dict[int, StepClass]
    start_s: float
    period_s: float
    rows: int
    events: list[JumpEvent]
    snapshots: list[tuple[int, DetectorState]]
    initial: DetectorState
    first_index: int
    wrist_flip_zone_rad: float
    activation_s: float = -math.inf  # the rows before it sample the trajectory it follows
    offset: int = 0  # row k is at start_s + (k + offset) * period_s
    total_rows: int = 0  # rows up to the trajectory's end (and one past it); 0: `rows`
    state: DetectorState | None = None  # the detector's state after the last row: extend() goes on from it
    origin_s: float | None = None  # the events' time origin (the trajectory's start), s
    robot: RobotModel | None = None  # what it was evaluated with (extend() uses the same)
    thresholds: JumpThresholds | None = None

    def __post_init__(self) -> None:
        self._event_t = [e.t_s for e in self.events]
        self.total_rows = max(self.total_rows, self.rows)
        self.end_s = self.t_at(self.rows - 1)  # the last row's time, s
        # Served from activation on (before it, the trajectory in force has its own preview).
        self.served_after_s = float(np.nextafter(self.activation_s, -math.inf))
        self.served = self.events[bisect_right(self._event_t, self.served_after_s):]
        self._lock = threading.Lock()

    @property
    def complete(self) -> bool:
        """Evaluated to the trajectory's end."""
        return self.rows >= self.total_rows

    def extend(self, engine: Engine, until_s: float, max_rows: int = CHUNK_ROWS) -> np.ndarray | None:
        """Evaluate the next rows, up to the first at or after until_s (s) and at most max_rows,
        from the state the last row left (the same rows and events as one evaluation of all:
        blocks carry the detector's state). Returns the largest |demanded torque| per joint
        over the new rows, N m (non-finite: inf), or None if there were none. Any thread, with
        its own engine (set up with `robot` and `thresholds`); the control loop reads the rows
        already there meanwhile: rows and end_s move only once a chunk's events are in."""
        with self._lock:
            target = min(self.total_rows, self.rows + max_rows)
            if until_s < self.t_at(target - 1):
                target = max(self.rows, math.ceil((until_s - self.start_s) / self.period_s) - self.offset + 1)
            peak = None
            for lo in range(self.rows, target, CHUNK_ROWS):
                hi = min(target, lo + CHUNK_ROWS)
                times = self.start_s + np.arange(self.offset + lo, self.offset + hi) * self.period_s
                ev = engine.evaluate_plan(self.plan.plan, times, self.steps, self.plan.generation, self.origin_s,
                                          self.state, snapshots=True)
                self.events.extend(ev.events)  # before their times: events_in() bisects these
                self._event_t.extend(e.t_s for e in ev.events)
                self.snapshots.extend((lo + k, snap) for k, snap in ev.snapshots)
                self.state = ev.state
                tau = np.abs(ev.tau_rnea_nm)
                chunk = np.where(np.isfinite(tau), tau, np.inf).max(axis=0)
                peak = chunk if peak is None else np.maximum(peak, chunk)
                self.end_s = self.t_at(hi - 1)
                self.rows = hi
            return peak

    def t_at(self, row: int) -> float:
        """Row time, s, as preview_plan computes it."""
        return float(self.start_s + np.float64(row + self.offset) * self.period_s)

    def covers(self, t_s: float) -> bool:
        return self.activation_s <= t_s <= self.end_s

    def row_at(self, t_s: float) -> int:
        """The last row at or before t_s (s); -1 before the first."""
        if not math.isfinite(t_s) or t_s < self.t_at(0):
            return -1
        k = min(self.rows - 1, math.floor((t_s - self.start_s) / self.period_s) - self.offset)
        while k + 1 < self.rows and self.t_at(k + 1) <= t_s:
            k += 1
        while k >= 0 and self.t_at(k) > t_s:
            k -= 1
        return k

    def events_in(self, after_s: float, until_s: float) -> list[JumpEvent]:
        """The events of the rows with after_s < t <= until_s (s)."""
        return self.events[bisect_right(self._event_t, after_s):bisect_right(self._event_t, until_s)]

    def state_at(self, row: int, detector: JumpDetector, dynamics: InverseDynamics) -> DetectorState:
        """The detector's state after `row` (a new object): the lasting conditions of the last
        snapshot at or before it, the last sample, anchor, step and measures of the row itself
        (the plan sampled again, with the caller's Pinocchio data). Counts and latest events
        are the snapshot's: the caller keeps its own record."""
        keys = [k for k, _ in self.snapshots]
        at = bisect_right(keys, row) - 1
        state = (self.snapshots[at][1] if at >= 0 else self.initial).copy()
        lo = max(0, row - ANCHOR_WINDOW_ROWS + 1)
        times = np.array([self.t_at(k) for k in range(lo, row + 1)])
        block = sample_plan(self.plan.plan, times)
        q, qd, qdd = block.q_rad[-1:], block.qd_rad_s[-1:], block.qdd_rad_s2[-1:]
        t = float(times[-1])
        state.count = self.first_index + row + 1
        state.t_last = state.t_q = state.t_tau = t
        state.q_prev[:] = q[0]
        state.tau_prev[:] = dynamics.torque_batch(q, qd, qdd)[0]
        if detector._geometry is not None:
            outside = np.flatnonzero(np.abs(block.q_rad[:, 4]) >= self.wrist_flip_zone_rad)
            out_row = lo + int(outside[-1]) if len(outside) else -1
            flips = [e.index - self.first_index for e in self.events[:bisect_right(self._event_t, t)]
                     if e.kind is JumpKind.WRIST_FLIP]
            anchor_row = max(out_row, flips[-1] if flips else -1)
            if anchor_row >= lo:
                q4, q5, q6 = block.q_rad[anchor_row - lo, 3:6].tolist()
                state.anchor = (self.first_index + anchor_row, q5, q4, q6)
        segments = step_segments(times, block.segment, block.generation, self.steps, self.plan.generation)
        state.seg_prev = segments[-1] if segments else None
        state.measures = detector.measure(q[0])
        return state


@dataclass(frozen=True)
class Preview:
    """A trajectory's evaluation at the control rate, before its start.

    Attributes:
        timeline: Its events and states by row (what the cycles serve).
        origin_s: The trajectory's start (header stamp), s: events' t_from_start_s count from it.
        activation_s: When it takes effect, s.
        rate_hz: The control rate it was evaluated at.
        level: The worst predicted event's severity (diagnostics OK, WARN or ERROR).
        elapsed_s: The evaluation's wall time (perf_counter), s.
        peak_share: (n,) per joint the largest demanded torque over its effort limit (1: at it).
        motion_s: The trajectory's time from activation to its last point, s (the preview
            covers min(motion_s, HORIZON_S) of it).
    """

    timeline: Timeline
    origin_s: float
    activation_s: float
    rate_hz: float
    level: int
    elapsed_s: float
    peak_share: np.ndarray
    motion_s: float = 0.0
    wait_s: float = 0.0  # from receipt to activation, s (a deferred start: queued until then)
    rows: int = 0  # rows evaluated at receipt (the timeline goes on: Timeline.extend)
    end_s: float = -math.inf  # the last of them, s

    @property
    def events(self) -> list[JumpEvent]:
        """The predicted events from activation on."""
        return self.timeline.served

    @property
    def first_error(self):
        """The first predicted ERROR event, or None."""
        return next((e for e in self.events if e.severity >= Severity.ERROR), None)

    def refusal(self) -> str:
        """Why preview.on_jump "reject" refuses it (one line)."""
        e = self.first_error
        return (f'the preview predicts {e.kind.value} (ERROR) at {e.t_s - self.origin_s:.3f} s from its start: '
                f'{e.cause}. What to do: {diagnostics.remedy(e)} (preview.on_jump is "reject": the '
                'trajectory in force goes on)')

    def status(self, node_name: str, joint_names, hardware_id: str = '',
               now_s: float | None = None) -> diagnostics.Status:
        """The `trajectory preview` status: level the worst predicted event; message the count
        and the first of the worst; KeyValues per event (time from start, joint, kind,
        magnitude, threshold, severity) and the peak torque share of each joint's limit.
        now_s (s, the node's clock; None: at receipt) says where the trajectory is then: still
        queued, running or ended (the periodic sets repeat the status long after receipt)."""
        events = self.events
        duration = self.end_s - self.activation_s
        values = [('events', str(len(events))), ('samples', str(self.rows)), ('rate_hz', f'{self.rate_hz:g}'),
                  ('duration_s', f'{self.motion_s:.6g}'), ('previewed_s', f'{duration:.6g}'),
                  ('start_in_s', f'{self.activation_s - self.origin_s:.6g}'), ('wait_s', f'{self.wait_s:.6g}')]
        # (Not the time the evaluation took: replay's outputs are the same bytes on every run.)
        for i, e in enumerate(events[:MAX_LISTED_EVENTS]):
            values += [(f'event.{i}.t_from_start_s', f'{e.t_s - self.origin_s:.6f}'),
                       (f'event.{i}.joint', e.joint or ','.join(e.joints) or 'arm'),
                       (f'event.{i}.kind', e.kind.value), (f'event.{i}.severity', e.severity.name),
                       (f'event.{i}.magnitude', f'{e.magnitude:.6g}'), (f'event.{i}.threshold', f'{e.threshold:.6g}'),
                       (f'event.{i}.unit', e.unit)]
        values += [(f'peak_torque_share.{j}', f'{s:.4f}') for j, s in zip(joint_names, self.peak_share.tolist())]
        worst = max(self.peak_share.tolist(), default=0.0)
        if not events:
            message = (f'no jump predicted over {duration:.3f} s at {self.rate_hz:g} Hz; peak torque '
                       f'{100 * worst:.0f} % of its limit')
        else:
            top = max(events, key=lambda e: e.severity)
            message = (f'{len(events)} event(s) predicted over {duration:.3f} s; first {top.severity.name}: '
                       f'{top.kind.value} at {top.t_s - self.origin_s:.3f} s from the start: {top.cause}')
        wait_s = self.wait_s if now_s is None else self.activation_s - now_s
        if wait_s > 0:
            message += (f'; queued: starts in {wait_s:.6g} s (a trajectory received before then replaces it '
                        'from its own start)')
        elif now_s is not None and now_s <= self.activation_s + self.motion_s:
            message += f'; running: {now_s - self.activation_s:.3f} s of {self.motion_s:.3f} s'
        elif now_s is not None:
            message += f'; ended {now_s - self.activation_s - self.motion_s:.3f} s ago'
        if self.motion_s > duration:
            message += (f' (the first {duration:.0f} s of {self.motion_s:.0f} s previewed, HORIZON_S; the rest '
                        'is checked as it runs)')
        return diagnostics.Status(self.level, f'{node_name}: {PREVIEW_CHECK}', message, hardware_id, values)


def refusal_too_long(motion_s: float) -> str:
    """Why preview.on_jump "reject" refuses a trajectory of motion_s (s from its activation to its
    last point) over REJECT_MAX_S (one line)."""
    return (f'it runs {motion_s:.6g} s from its activation, over the {REJECT_MAX_S:g} s that preview.on_jump '
            '"reject" evaluates whole before it accepts a trajectory. What to do: send the seam in parts of '
            f'at most {REJECT_MAX_S:g} s, or set preview.on_jump to "warn" (the preview then covers the first '
            f'{HORIZON_S:g} s and the rest is checked as it runs)')


def motion_s(prepared: PreparedPlan, activation_s: float) -> float:
    """A prepared trajectory's time from activation_s to its last point, s (0 if past)."""
    checked = prepared.checked
    return max(0.0, checked.start_time_s + float(checked.time_from_start_s[-1]) - activation_s)


def preview_plan(engine: Engine, prepared: PreparedPlan, steps: dict[int, StepClass], activation_s: float,
                 rate_hz: float, state: DetectorState | None, effort_limits_nm: np.ndarray,
                 from_s: float | None = None, horizon_s: float | None = None) -> Preview:
    """Evaluate a prepared trajectory's plan from from_s (default activation_s) to its last
    point (and one row past it) at rate_hz, CHUNK_ROWS rows at a time; the detector starts
    from `state` (taken over; None: fresh), the state at from_s. A start deferred after now
    is evaluated from now (from_s), or from LEAD_ROWS rows before activation_s if that is
    later: the rows before activation_s sample what runs until then (the plan keeps it), so
    that the handoff is checked as the cycles will meet it; only the events from activation_s
    on are the trajectory's (Preview.events). horizon_s (None: HORIZON_S; inf: whole) counts
    from activation_s."""
    start = time.perf_counter()
    checked = prepared.checked
    origin = checked.start_time_s
    end = activation_s + motion_s(prepared, activation_s)
    period = 1.0 / rate_hz
    state = state if state is not None else engine.initial_state()
    # Rows at activation + k / rate (the grid hits the activation), from from_s on, after the
    # detector's last sample (a cycle at the very time the trajectory came).
    offset = -math.floor((activation_s - from_s) / period) if from_s is not None and from_s < activation_s else 0
    # A longer wait starts LEAD_ROWS before activation: the detector's first step spans the
    # gap (its thresholds grow with the step's time, and the events before activation are not
    # the trajectory's), the rows after it settle its state on what runs then.
    offset = max(offset, -LEAD_ROWS)
    while state.t_last is not None and activation_s + offset * period <= state.t_last:
        offset += 1
    total = max(1, int(np.floor((end - activation_s) / period + 1e-9)) + 2 - offset)
    horizon_s = HORIZON_S if horizon_s is None else horizon_s
    rows = total if horizon_s == math.inf else min(total, int(horizon_s * rate_hz) + 1 - min(offset, 0))
    timeline = Timeline(prepared, steps, activation_s, period, 0, [], [], state.copy(), state.count,
                        engine.detector.thresholds.wrist_flip_zone_rad, activation_s, offset, total_rows=total,
                        state=state, origin_s=origin, robot=engine.robot, thresholds=engine.detector.thresholds)
    peak = timeline.extend(engine, math.inf, max_rows=rows)
    timeline.served = timeline.events[bisect_right(timeline._event_t, timeline.served_after_s):]
    level = max((int(e.severity) for e in timeline.served), default=diagnostics.OK)
    return Preview(timeline, origin, activation_s, rate_hz, level, time.perf_counter() - start,
                   peak / np.asarray(effort_limits_nm, dtype=float), end - activation_s,
                   0.0 if from_s is None else max(0.0, activation_s - from_s), timeline.rows, timeline.end_s)
