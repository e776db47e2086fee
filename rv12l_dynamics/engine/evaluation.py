"""The feedforward engine over time: a block of samples evaluated at once.

One computation for the node, replay, the planner and `--advise`: given the samples of a
motion (a trajectory sampled at the cycle times, or a block of measured joint states) and
their times, `Engine.evaluate` computes at once the dynamics (Pinocchio's batched RNEA), the
clamp to the effort limits and every jump check (JumpDetector.update_block), with the
detector's carried state (last sample, hysteresis, counts: DetectorState) going in and
coming out explicitly. `Engine.evaluate_plan` samples a prepared trajectory first.

How a caller evaluates a block::

    engine = Engine(robot, thresholds, effort_limits_nm=limits, clamp_efforts=True)
    state = None                                    # or the DetectorState a previous block left
    ev = engine.evaluate(t_s, q, qd, qdd, state)    # t_s (N,) s; q, qd, qdd (N, n) rad, rad/s, rad/s^2
    ev.tau_nm, ev.clamped, ev.events                # commanded torques, clamp mask, events of the block
    state = ev.state                                # goes into the next block
    terms = engine.terms(ev)                        # eq. 2 breakdown, (N, n) arrays (on demand: 3 more calls per sample)

The state passed in is taken over (its arrays are updated in place and it is returned as
ev.state): pass state.copy() to keep it. Blocks evaluated one after the other with the
state carried give the same torques and events, byte for byte, as one block of all their
samples, and as the node's per-cycle path (TorquePipeline, a block of one), because they
are the same code (test/test_evaluation.py).

Without ROS; one Engine per thread (it holds its own Pinocchio data).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.engine.jumps import (CheckedSample, DetectorState, JumpDetector, JumpEvent, JumpThresholds,
                                          StepClass)
from rv12l_dynamics.engine.trajectory import sample_plan
from rv12l_dynamics.robot.dynamics import InverseDynamics

if TYPE_CHECKING:
    from collections.abc import Mapping

    from rv12l_dynamics.engine.trajectory import _Plan
    from rv12l_dynamics.robot.model import RobotModel


@dataclass
class Evaluation:
    """A block of N samples evaluated by Engine.evaluate.

    Attributes:
        t_s: (N,) sample times, s.
        q_rad, qd_rad_s, qdd_rad_s2: (N, n) the state the torques are computed for.
        tau_rnea_nm: (N, n) demanded (RNEA) torques, N m, before the clamp.
        tau_nm: (N, n) commanded torques, N m: clamped to the effort limits if clamping.
        clamped: (N, n) True where the demanded torque is beyond its effort limit.
        finite: (N,) False where a torque is not finite (never to be commanded).
        events: The jump events of the block, in sample order (JumpEvent.index counts the
            detector's samples: state.count before the block + the row).
        state: The detector's state after the block: what the next block takes.
        snapshots: (row, state copy) after each row where a lasting condition started or
            cleared (evaluate(snapshots=True); preview.Timeline.state_at uses them).
        at_events: (row, state before, state after) of each row that raises events
            (evaluate(at_events=True); JumpDetector.update_block's at_events).
        segments: (N,) the classified trajectory step each row lies in, or None entries
            (evaluate_plan), else None.
        phase: (N,) trajectory Phase values (evaluate_plan), else None.
        origin_s: The events' time origin (the trajectory's start), s, or None.
        first_index: The detector's sample count before the block (row k is sample first_index + k).
    """

    t_s: np.ndarray
    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    qdd_rad_s2: np.ndarray
    tau_rnea_nm: np.ndarray
    tau_nm: np.ndarray
    clamped: np.ndarray
    finite: np.ndarray
    events: list[JumpEvent]
    state: DetectorState
    snapshots: list[tuple[int, DetectorState]] = field(default_factory=list)
    at_events: list[tuple[int, DetectorState, DetectorState]] = field(default_factory=list)
    segments: list[StepClass | None] | None = None
    phase: np.ndarray | None = None
    origin_s: float | None = None
    first_index: int = 0

    def __len__(self) -> int:
        return self.t_s.shape[0]

    def row_at(self, t_s: float) -> int:
        """The last row at or before t_s (s); -1 before the first."""
        return int(np.searchsorted(self.t_s, t_s, side='right')) - 1

    def events_in(self, after_s: float, until_s: float) -> list[JumpEvent]:
        """The events of the rows with after_s < t <= until_s (s)."""
        return [e for e in self.events if after_s < e.t_s <= until_s]

    def checked(self) -> dict[int, CheckedSample]:
        """Per row of at_events (evaluate(at_events=True)), its exact check as a CheckedSample:
        a detector that stands where this evaluation stood before that row takes it
        (JumpDetector.update(checked=)) instead of checking the row a second time."""
        by_row: dict[int, list[JumpEvent]] = {}
        for e in self.events:
            by_row.setdefault(e.index - self.first_index, []).append(e)
        seg = self.segments
        return {k: CheckedSample(float(self.t_s[k]), self.q_rad[k], self.qd_rad_s[k], self.qdd_rad_s2[k],
                                 self.tau_rnea_nm[k], None, None if seg is None else seg[k], self.origin_s,
                                 before, after, tuple(by_row[k]))
                for k, before, after in self.at_events}


class Engine:
    """Torques, clamp and jump checks for blocks of samples (see the module docstring).

    Args:
        robot: The model (its payload included).
        thresholds: Jump thresholds (None: the robot's defaults).
        effort_limits_nm: (n,) the clamp's limits, N m (None: the URDF's).
        clamp_efforts: Clamp the commanded torques to the limits (the demanded ones are kept).
    """

    def __init__(self, robot: RobotModel, thresholds: JumpThresholds | None = None,
                 effort_limits_nm: np.ndarray | None = None, clamp_efforts: bool = True) -> None:
        self.robot = robot
        self.dynamics = InverseDynamics(robot)
        self.detector = JumpDetector(robot, thresholds, history=1)
        self.effort_limits_nm = (robot.limits.effort_nm if effort_limits_nm is None
                                 else np.asarray(effort_limits_nm, dtype=float)).copy()
        self.clamp_efforts = clamp_efforts

    def initial_state(self) -> DetectorState:
        """The state before any sample."""
        return DetectorState.initial(self.robot.nq)

    def evaluate(self, t_s: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                 state: DetectorState | None = None, *, tau_rnea_nm: np.ndarray | None = None,
                 segments: list[StepClass | None] | None = None, origin_s: float | None = None,
                 snapshots: bool = False, at_events: bool = False) -> Evaluation:
        """Evaluate N samples: t_s (N,) s; q, qd, qdd (N, n) rad, rad/s, rad/s^2.

        state: the detector's state before the block (taken over; None: the initial one).
        tau_rnea_nm: (N, n) torques already computed (a wrench included), else the RNEA of
        the samples without a wrench. segments, origin_s: as JumpDetector.update_block's.
        snapshots: keep the state where lasting conditions change (Evaluation.snapshots).
        at_events: keep the states before and after each row with events (Evaluation.at_events).
        """
        t = np.asarray(t_s, dtype=float).reshape(-1)
        q, qd, qdd = (np.ascontiguousarray(a, dtype=float) for a in (q, qd, qdd))
        tau = self.dynamics.torque_batch(q, qd, qdd) if tau_rnea_nm is None else np.asarray(tau_rnea_nm, float)
        finite = np.isfinite(tau).all(axis=1)
        limits = self.effort_limits_nm
        clamped = np.abs(tau) > limits
        tau_out = tau
        if self.clamp_efforts and clamped.any():
            tau_out = np.clip(tau, -limits, limits)
        det = self.detector
        det.state = state if state is not None else self.initial_state()
        first = det.state.count
        snaps: list[tuple[int, DetectorState]] | None = [] if snapshots else None
        # A torque that is not finite is never commanded; the detector sees it as invalid input.
        around: list[tuple[int, DetectorState, DetectorState]] | None = [] if at_events else None
        events = det.update_block(t, q, qd, qdd, tau, segments=segments, origin_s=origin_s, snapshots=snaps,
                                  at_events=around)
        return Evaluation(t, q, qd, qdd, tau, tau_out, clamped, finite, events, det.state,
                          snaps or [], around or [], segments, None, origin_s, first)

    def evaluate_plan(self, plan: _Plan, t_s: np.ndarray, steps: Mapping[int, StepClass] | None = None,
                      generation: int | None = None, origin_s: float | None = None,
                      state: DetectorState | None = None, snapshots: bool = False) -> Evaluation:
        """Sample a trajectory's plan (TrajectorySampler's, installed or only prepared) at
        t_s (N,) s, and evaluate it. steps: its classified steps by segment
        (JumpDetector.classify_trajectory) for the rows of `generation`."""
        block = sample_plan(plan, t_s)
        segments = step_segments(np.asarray(t_s, dtype=float).reshape(-1), block.segment, block.generation, steps,
                                 generation)
        ev = self.evaluate(t_s, block.q_rad, block.qd_rad_s, block.qdd_rad_s2, state, segments=segments,
                           origin_s=origin_s, snapshots=snapshots)
        ev.phase = block.phase
        return ev

    def terms(self, ev: Evaluation) -> dict[str, np.ndarray]:
        """The eq. 2 breakdown of an evaluation's rows without a wrench (InverseDynamics.terms_batch)."""
        return self.dynamics.terms_batch(ev.q_rad, ev.qd_rad_s, ev.qdd_rad_s2, tau=ev.tau_rnea_nm)


def step_segments(t_s: np.ndarray, segment: np.ndarray, generation: np.ndarray,
                  steps: Mapping[int, StepClass] | None, ours: int | None) -> list[StepClass | None] | None:
    """Per sample (times t_s, s; the sampler's segment and generation of each), the classified
    step it lies in (steps by segment, for generation `ours`), or None; None without steps.
    A sample that steps over a whole short step (the difference to the sample before spans
    it) is named by it, as a late cycle is in the node."""
    if not steps:
        return None
    mine = generation == ours if ours is not None else np.ones(len(t_s), dtype=bool)
    # Most rows lie in no classified step: only the few that do are looked up.
    out: list[StepClass | None] = [None] * len(t_s)
    at = np.flatnonzero(mine & np.isin(segment, np.fromiter(steps, dtype=np.int64, count=len(steps))))
    for k, s in zip(at.tolist(), segment[at].tolist()):
        out[k] = steps[s]
    for c in steps.values():
        over = np.flatnonzero((t_s[1:] > c.begin_s) & (t_s[:-1] < c.end_s)) + 1
        for k in over.tolist():
            if out[k] is None and mine[k]:
                out[k] = c
    return out
