"""The control cycle of torque_node, without ROS: inputs in, torques, events and faults out.

The live node and bag replay both drive this class, so that the same messages give the
same torques and the same warnings whether they come over DDS or out of a bag. Times are
seconds on one clock (the node's ROS clock, or the bag's), never wall time read in here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import struct
import threading
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.robot.dynamics import InverseDynamics, TorqueTerms
from rv12l_dynamics.errors import InputError
from rv12l_dynamics.engine.evaluation import Engine
from rv12l_dynamics.engine.jumps import (CheckedSample, DetectorState, JumpDetector, JumpEvent, JumpKind, JumpThresholds,
                                          StepClass)
from rv12l_dynamics.engine.preview import (
    CHUNK_ROWS, REJECT_MAX_S, Preview, Timeline, motion_s, preview_plan, refusal_too_long)
from rv12l_dynamics.robot.friction import friction_torque
from rv12l_dynamics.robot.payload import Payload
from rv12l_dynamics.engine import diagnostics
from rv12l_dynamics.engine.trajectory import (
    APPROACH, JointTrajectoryData, LimitsError, Phase, PreparedPlan, TrajectoryLimits, TrajectorySampler,
    STATE_LAG_REMEDY, STATE_LAGS, check_limits, degrees_hint, start_state_note, validate)

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from rv12l_dynamics.robot.model import RobotModel


FAULT_HOLD_S = diagnostics.DEFAULT_HOLD_S
"""How long (s) a rejected joint_states or tool_wrench message, or a withheld torque, keeps
the input validation status at WARN or ERROR after good input is back."""


LATE_START_S = 0.1
"""A trajectory that waited for the first joint_states this long past its start is said."""

FUTURE_STAMP_S = 1.0
"""joint_states stamped more than this (s) ahead of the node clock are rejected: accepted,
one such stamp made every later, correctly stamped message "older than the last one"."""


@dataclass
class PipelineConfig:
    """The pipeline's share of the node parameters (see params.py for their descriptions)."""

    command_source: str = 'auto'
    joint_state_timeout_s: float = 0.1
    trajectory_timeout_s: float = 0.0
    wrench_timeout_s: float = 0.1
    stale_behavior: str = 'gravity_hold'
    clamp_efforts: bool = True
    effort_limits_nm: np.ndarray | None = None
    joint_state_limit_margin_rad: float = 0.2
    trajectory_velocity_margin: float = 0.1
    friction_feedforward: bool = True
    control_rate_hz: float = 500.0  # the rate trajectories are previewed at
    preview_on_jump: str = 'warn'
    # A cycle past what a trajectory's preview has evaluated evaluates the next chunk itself
    # (replay); the node keeps its previews ahead from its worker thread instead (False).
    extend_previews: bool = True
    # A trajectory that waited for the first joint_states is prepared, previewed and made active
    # inside the joint_state() that brings that state (replay); the node takes it out with
    # take_pending() and has its worker thread prepare it instead (False): a 120 s one
    # previewed at 1 kHz held the control loop 0.4-2.3 s (bench_preview.py --dds --before-states).
    activate_pending: bool = True


def beyond_limits(q_rad: np.ndarray, lower_rad: np.ndarray, upper_rad: np.ndarray, margin_rad: float) -> np.ndarray:
    """Where measured positions q_rad (..., n) lie more than margin_rad beyond their limits:
    no pose of the arm, a driver fault (True there). Shared by the pipeline and replay's
    columnar path, which must reject the same messages."""
    return (q_rad < lower_rad - margin_rad) | (q_rad > upper_rad + margin_rad)


ERROR_INPUTS = ('joint_trajectory', 'output')
"""Inputs whose refusal is an ERROR in input validation: a refused trajectory is a motion not
compensated, a withheld output a missing command; a bad joint_states or tool_wrench message
is a WARN (the next one is likely good)."""


def fault_level(name: str) -> int:
    """The diagnostic level (diagnostics.WARN or ERROR) of a problem with input `name`, the
    same in input validation and in the node's log line."""
    return diagnostics.ERROR if name in ERROR_INPUTS else diagnostics.WARN


@dataclass
class InputFault:
    """The latest problem with one input, for the input-freshness diagnostic."""

    input: str
    reason: str
    t_s: float


@dataclass(frozen=True)
class TrajectoryRequest:
    """The pipeline's state a trajectory received at now_s is prepared from (see
    TorquePipeline.trajectory_request): copies, not views of arrays the loop refills."""

    now_s: float
    state: tuple[np.ndarray, np.ndarray, np.ndarray] | None  # q, qd, qdd; None: no joint state yet
    # For the preview: the detector's state (a copy), its thresholds, the robot (its payload).
    detector: DetectorState | None = None
    thresholds: JumpThresholds | None = None
    robot: RobotModel | None = None
    state_age_s: float | None = None  # age of the joint_states `state` is; None: the desired state
    # A trajectory that waited for the first joint_states: when that state came, s (now_s is
    # when the trajectory came, the time it is prepared from); None for the others.
    first_state_s: float | None = None


@dataclass(frozen=True)
class PreparedTrajectory:
    """A trajectory checked against a TrajectoryRequest, for install_trajectory(): its
    plan (None while no joint state has come: validated only), or why it is refused."""

    request: TrajectoryRequest
    traj: JointTrajectoryData
    plan: PreparedPlan | None
    reason: str | None
    refused: JointTrajectoryData | None = None  # validated, when refused at its limits
    steps: dict[int, StepClass] | None = None  # its classified steps by segment (JumpDetector.classify_trajectory)
    preview: Preview | None = None


@dataclass(slots=True)  # (made every cycle: slots make it and its reads cheaper)
class CycleResult:
    """What one control cycle decided.

    Attributes:
        publish: False when nothing may be commanded (stale input with stale_behavior
            "stop", no state yet, or a non-finite result): publish no effort command.
        source: "trajectory", "measured", "gravity_hold" or "none".
        tau_nm: Commanded joint torques, N m, after clamping, in model joint order.
        q_rad, qd_rad_s, qdd_rad_s2: The state the torques were computed for.
        breakdown: The eq. 2 breakdown (before clamping), or the function that computes it
            (read `terms`: the breakdown costs three more Pinocchio calls, made only if asked).
        clamped: Per joint, True where the torque was beyond its effort limit.
        any_clamped: Whether any is (the diagnostics schedule's test, no look at the array).
        events: Jump events first detected this cycle (filled by TorquePipeline.check, or
            by command() from the trajectory's preview: see `predicted`).
        unchecked: True between command() and check(): the jump detector has yet to see
            this cycle.
        tau_rnea_nm: The RNEA torque before clamping, N m (None: terms.tau), plus the joint
            friction of an identified model (robot.friction, with friction_feedforward), which
            the breakdown, of the rigid-body torque, leaves out.
        step: The classified trajectory step (a flip, wrap or jump the trajectory's own
            points make) the sample lies in, or None.
        origin_s: Start of the trajectory sampled (its own, else the latest one's), s: the
            events' time from the start; None when the cycle samples no trajectory (the
            measured state, gravity hold): its events are then at no time from a start.
        predicted: True when the events are the preview's (the trajectory was evaluated
            whole when it came): the detector does not run in this cycle.
    """

    publish: bool
    source: str
    tau_nm: np.ndarray
    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    qdd_rad_s2: np.ndarray
    breakdown: TorqueTerms | Callable[[], TorqueTerms] | None
    clamped: np.ndarray
    events: list = field(default_factory=list)
    unchecked: bool = False
    tau_rnea_nm: np.ndarray | None = None
    step: StepClass | None = None
    origin_s: float | None = None
    predicted: bool = False
    any_clamped: bool = False

    @property
    def terms(self) -> TorqueTerms | None:
        """The eq. 2 breakdown, N m (computed on first use)."""
        b = self.breakdown
        if callable(b):
            b = self.breakdown = b()
        return b


class TorquePipeline:
    """Feedforward torques for a stream of joint states, trajectories and tool wrenches."""

    def __init__(self, robot: RobotModel, config: PipelineConfig | None = None,
                 thresholds: JumpThresholds | None = None) -> None:
        self.robot = robot
        self.config = config or PipelineConfig()
        if self.config.effort_limits_nm is None:
            self.config.effort_limits_nm = robot.limits.effort_nm.copy()
        self.dynamics = InverseDynamics(robot)
        self.sampler = TrajectorySampler(robot.joint_names)
        self.detector = JumpDetector(robot, thresholds)
        n = robot.nq
        self.q_meas = np.zeros(n)
        self.qd_meas = np.zeros(n)
        self._pack_state = struct.Struct(f'={n}d')  # n native doubles: q_meas's, qd_meas's
        self.have_state = False
        self.state_stamp_s = -math.inf
        self.state_arrival_s = -math.inf
        self.wrench = np.zeros(6)
        self.wrench_frame = 'tool'
        self.wrench_stamp_s = -math.inf
        self.wrench_arrival_s = -math.inf
        self.faults: dict[str, InputFault] = {}
        self.stale = False
        self.stale_cause: str | None = None  # why, while stale: 'no_state', 'stamps', 'arrival', 'no_trajectory'
        self.trajectories_accepted = 0
        # A trajectory that came before any joint_states: its start state is not known yet.
        # (trajectory, the time it came, s), made active with the first joint state.
        self.pending_trajectory: tuple[JointTrajectoryData, float] | None = None
        # Why it was refused when the first state came (validate() cannot see the start
        # state), for the caller to report as a trajectory rejection; None otherwise.
        self.refused_on_activation: str | None = None
        self.late_start: str | None = None
        """Set when a trajectory that waited for the first joint_states starts later than its own
        start (said once by the node and replay, then cleared)."""
        self.trajectories_rejected = 0
        self.clamp_count = 0
        self.nonfinite_count = 0
        self.rejected = {'joint_states': 0, 'tool_wrench': 0}
        # joint_states naming none of the arm's joints (a positioner's, another arm's): not
        # the arm's, ignored and counted; their names, so that each is recognised at once.
        self.joint_states_not_the_arm = 0
        self._not_the_arm: tuple[str, ...] | None = None
        # Messages refused before being decoded (malformed CDR, over the byte cap), by input.
        self.undecoded = {'joint_states': 0, 'joint_trajectory': 0, 'tool_wrench': 0}
        self.last: CycleResult | None = None
        self._names_cache: tuple[tuple[str, ...], np.ndarray | None] | None = None  # see _joint_index
        self._margin_bounds: tuple | None = None  # see _inside_margin
        self._limits_list: tuple | None = None  # see _beyond_limits
        self._zero = np.zeros(n)
        self._sample_shape = (3, n)
        self._no_clamp = np.zeros(n, dtype=bool)
        self._clock_s = -math.inf  # the latest now_s seen
        # Per trajectory generation (TrajectorySample.generation): its start (s) and its
        # classified steps by segment (JumpDetector.classify_trajectory). Two kept: a
        # deferred trajectory runs after the one still in force.
        self.steps: dict[int, tuple[float, dict[int, StepClass]]] = {}
        self.origin_s: float | None = None  # see CycleResult.origin_s
        # The motion incident's torques (diagnostics.GROUPS): per joint the demanded (RNEA)
        # torque of largest magnitude over its cycles with findings, and the commanded one
        # of that cycle, N m; None before the first.
        self.incident_torques: tuple[np.ndarray, np.ndarray] | None = None
        # The previews (preview.py) by trajectory generation, two kept as `steps`; the
        # latest; the time up to which each one's events were served to the cycles; the
        # one the cycles serve now (the detector's state is taken from it when they stop).
        self.evaluations: dict[int, Timeline] = {}
        self.preview: Preview | None = None
        self._served_s: dict[int, float] = {}
        self._predicting: tuple[int, Timeline] | None = None
        self._preview_engines: dict[int, Engine] = {}  # by thread (each its own Pinocchio data)

    # -- inputs ---------------------------------------------------------------------------

    def _fault(self, name: str, reason: str, now_s: float) -> str:
        self.faults[name] = InputFault(name, reason, now_s)
        if name in self.rejected and 'rejected' in reason:
            self.rejected[name] += 1
        return reason

    def _clock_went_back(self, now_s: float) -> None:
        """The clock went back (a bag loop under use_sim_time, a clock step): a new time line.

        Stamps and arrival times of the old one are brought to now_s, so that messages
        stamped on the new one are not "older than the last one"; the jump detector starts
        over; a trajectory in force is dropped (its times are on the old time line).
        """
        back = self._clock_s - now_s
        self.state_stamp_s = min(self.state_stamp_s, now_s)
        self.state_arrival_s = min(self.state_arrival_s, now_s)
        self.wrench_stamp_s = min(self.wrench_stamp_s, now_s)
        self.wrench_arrival_s = min(self.wrench_arrival_s, now_s)
        for f in self.faults.values():
            f.t_s = min(f.t_s, now_s)
        self.detector.reset()
        dropped = ''
        if self.pending_trajectory is not None:
            self.pending_trajectory = None
            dropped = ', the trajectory waiting for joint_states dropped'
        if self.sampler.has_trajectory:
            self.sampler = TrajectorySampler(self.robot.joint_names, max_points=self.sampler.max_points)
            dropped = ', the trajectory in force dropped'
        self.steps = {}
        self.evaluations, self._served_s, self._predicting = {}, {}, None
        self.last = None
        self._fault('clock', f'clock jumped back {back:.3f} s: a new time line, jump detector '
                    f'restarted{dropped}', now_s)

    def _clear(self, name: str, now_s: float) -> None:
        """Good input again: drop the fault once it is FAULT_HOLD_S old, so that a lone bad
        message between good ones still reaches the next periodic /diagnostics."""
        f = self.faults.get(name)
        if f is not None and not (0.0 <= now_s - f.t_s < FAULT_HOLD_S):
            del self.faults[name]

    def joint_state(self, names: Sequence[str], position: Sequence[float], velocity: Sequence[float],
                    stamp_s: float, now_s: float) -> str | None:
        """Take a measured joint state; returns the reason it was rejected, or None.

        Joints are matched by name; extra joints (a positioner) are ignored. A message that
        names none of the arm's joints (a positioner's own) is not the arm's: ignored, counted
        in joint_states_not_the_arm (None is returned). An empty velocity array means zero
        velocity, as joint_state_broadcaster allows. A position more than
        joint_state_limit_margin_rad beyond its limit is a driver fault: rejected, the last
        good state held.
        """
        if now_s < self._clock_s:
            self._clock_went_back(now_s)
        self._clock_s = now_s
        key = tuple(names)
        if key == self._not_the_arm:
            self.joint_states_not_the_arm += 1
            return None
        try:
            cache = self._names_cache
            if cache is not None and cache[0] is key:
                idx = cache[1]  # (JointStateDecoder's names: one tuple while the layout holds)
            else:
                if cache is None or cache[0] != key:
                    if not set(self.robot.joint_names).intersection(key):
                        self._not_the_arm = key
                        self.joint_states_not_the_arm += 1
                        return None
                idx = self._joint_index(key)
            n, n_vel = len(key), len(velocity)
            if len(position) != n:
                raise InputError(f'{len(position)} positions for {n} names')
            if n_vel not in (0, n):
                raise InputError(f'{n_vel} velocities for {n} names')
            if idx is None and type(position) is tuple and type(velocity) is tuple:
                # Python floats in model order (JointStateDecoder's): checked as they are, taken
                # into q_meas by _take_joint_state, no array of their own made.
                q, qd = position, velocity if n_vel else self._zero
                q_values, qd_values = position, velocity
            else:
                q = np.asarray(position, dtype=float)
                qd = np.asarray(velocity, dtype=float) if n_vel else self._zero
                if idx is not None:
                    q = q[idx]
                    qd = qd[idx] if n_vel else qd
                q_values, qd_values = q.tolist(), qd.tolist()
            # The common case in Python numbers (numpy's calls on 6 values cost ~10 times more):
            # every position within its limits and the margin, so finite, and the velocities'
            # sum finite, so each; anything else goes through the checks that say what is wrong.
            if not (self._inside_margin(q_values) and math.isfinite(sum(qd_values)) and math.isfinite(stamp_s)):
                self._check_joint_state(np.asarray(q, dtype=float), np.asarray(qd, dtype=float), stamp_s)
        except InputError as err:
            self._names_cache = None
            return self._fault('joint_states', f'joint_states rejected: {err}', now_s)
        return self._take_joint_state(q, qd, stamp_s, now_s)

    def _joint_index(self, names: tuple[str, ...]) -> np.ndarray | None:
        """robot.index_of(names), kept while the names are the same; None when they are the
        arm's joints in model order (a driver's usual message): its arrays are taken without
        the fancy index (~0.4 us a call on 6 values)."""
        if self._names_cache is None or self._names_cache[0] != names:
            idx = self.robot.index_of(names)
            in_order = len(names) == len(idx) and idx.tolist() == list(range(len(idx)))
            self._names_cache = (names, None if in_order else idx)
        return self._names_cache[1]

    def _inside_margin(self, q_rad: list[float]) -> bool:
        """No position (rad) beyond_limits() with the margin (NaN is not inside)."""
        margin = self.config.joint_state_limit_margin_rad
        lim = self.robot.limits
        bounds = self._margin_bounds
        if bounds is None or bounds[0] != margin or bounds[1] is not lim:
            bounds = self._margin_bounds = (margin, lim, (lim.lower_rad - margin).tolist(),
                                            (lim.upper_rad + margin).tolist())
        for lo, x, hi in zip(bounds[2], q_rad, bounds[3]):  # (a loop: all() over a generator costs more)
            if not lo <= x <= hi:
                return False
        return True

    def _check_joint_state(self, q: np.ndarray, qd: np.ndarray, stamp_s: float) -> None:
        """Raise InputError with what is wrong with a measured state (model order, rad, rad/s)."""
        if not (np.isfinite(q).all() and np.isfinite(qd).all()):
            bad = [self.robot.joint_names[i] for i in np.flatnonzero(~(np.isfinite(q) & np.isfinite(qd)))]
            raise InputError(f'non-finite position or velocity for {", ".join(bad)}')
        if not math.isfinite(stamp_s):
            raise InputError('header stamp is not finite')
        lim = self.robot.limits
        margin = self.config.joint_state_limit_margin_rad
        far = beyond_limits(q, lim.lower_rad, lim.upper_rad, margin)
        if far.any():
            i = int(np.argmax(far))
            v = float(q[i])
            side, limit = ('upper', lim.upper_rad[i]) if v > lim.upper_rad[i] else ('lower', lim.lower_rad[i])
            raise InputError(
                f'{self.robot.joint_names[i]} at {v:.6g} rad is more than {margin:g} rad '
                f'(joint_state_limit_margin_rad) past its {side} limit {limit:+.6f} rad: a driver fault'
                + (', the last good state held' if self.have_state else '')
                + degrees_hint(v, lim.lower_rad[i], lim.upper_rad[i]))

    def _take_joint_state(self, q: Sequence[float], qd: Sequence[float], stamp_s: float, now_s: float) -> str | None:
        """A valid state (model order, rad and rad/s: arrays, or Python floats): kept unless its
        stamp is out of order (the reason then)."""
        if stamp_s > now_s + FUTURE_STAMP_S:
            return self._fault('joint_states', f'joint_states rejected: stamp {stamp_s:.6f} s is '
                               f'{stamp_s - now_s:.3f} s ahead of the node clock ({now_s:.6f} s); '
                               'are the clocks synchronised?', now_s)
        if stamp_s < self.state_stamp_s and self.have_state:
            return self._fault('joint_states', f'joint_states rejected: stamp {stamp_s:.6f} s is older '
                               f'than the last one ({self.state_stamp_s:.6f} s)', now_s)
        if type(q) is tuple:
            # Python floats (joint_state()'s fast path) packed into the arrays' buffers: numpy's
            # assignment of a tuple looks at each item's type first, several times the cost.
            self._pack_state.pack_into(self.q_meas, 0, *q)
        else:
            self.q_meas[:] = q
        if type(qd) is tuple:
            self._pack_state.pack_into(self.qd_meas, 0, *qd)
        else:
            self.qd_meas[:] = qd
        self.have_state = True
        # A stamp slightly ahead orders the next ones from the node's time, not its own.
        self.state_stamp_s = min(stamp_s, now_s)
        self.state_arrival_s = now_s
        if 'joint_states' in self.faults:
            self._clear('joint_states', now_s)
        if self.pending_trajectory is not None and self.config.activate_pending:
            traj, came_s = self.pending_trajectory
            self.pending_trajectory = None
            self.refused_on_activation = self._activate(traj, came_s, now_s)
        return None

    def take_pending(self) -> tuple[JointTrajectoryData, float] | None:
        """The trajectory that waited for the first joint_states and when it came (s), once that
        state is here: taken (no longer pending), to prepare from trajectory_request(now_s,
        received_s) (prepare_trajectory(), any thread; then install_trajectory()); None
        otherwise. For config.activate_pending False; with True, joint_state() does all that."""
        if self.pending_trajectory is None or not self.have_state:
            return None
        pending, self.pending_trajectory = self.pending_trajectory, None
        return pending

    def input_rejected(self, name: str, reason: str, now_s: float, *, undecoded: bool = True) -> str:
        """A message on input `name` ('joint_states', 'joint_trajectory', 'tool_wrench') refused
        before it was decoded (malformed, or over the byte cap; undecoded False: dropped for
        another reason, a trajectory superseded while it waited): counted and recorded as
        rejected, for the input validation diagnostic."""
        if undecoded:
            self.undecoded[name] = self.undecoded.get(name, 0) + 1
        if name == 'joint_trajectory':
            self.trajectories_rejected += 1
            return self._fault(name, f'trajectory rejected: {reason}', now_s)
        return self._fault(name, f'{name} rejected: {reason}', now_s)

    def trajectory(self, traj: JointTrajectoryData, now_s: float) -> str | None:
        """Take a new trajectory (it replaces the rest of the old one); the reason if rejected.

        A rejected trajectory leaves the one in force untouched. The three steps of
        trajectory_request(), prepare_trajectory() and install_trajectory() at once.
        """
        return self.install_trajectory(self.prepare_trajectory(self.trajectory_request(now_s), traj), now_s)

    def trajectory_request(self, now_s: float, received_s: float | None = None) -> TrajectoryRequest:
        """What preparing a trajectory received at now_s (s) needs of the pipeline's state.

        The node takes it when the message comes and prepares the trajectory in another
        thread (prepare_trajectory(), which reads nothing else that changes), so that a big
        one does not stall the control loop; install_trajectory() then makes it active.
        received_s: a trajectory that waited for the first joint_states (now_s: when that
        came) was received then, s, and is prepared from then.
        """
        # (now_s, not received_s, is the clock: a received_s before it is no clock going back;
        # taken for one, it restarted the detector and said so when a waiting one became active.)
        if now_s < self._clock_s:
            self._clock_went_back(now_s)
        self._clock_s = now_s
        came_s = now_s if received_s is None else received_s
        if not self.have_state:
            return TrajectoryRequest(came_s, None)
        self._sync_detector(keep_predicting=True)  # the preview starts from the detector's state now
        measured = not (self.last is not None and self.last.source == 'trajectory')  # as _current_state()
        return TrajectoryRequest(came_s, self._current_state(), self.detector.state.copy(), self.detector.thresholds,
                                 self.robot, self.joint_state_age_s(now_s) if measured else None,
                                 None if received_s is None else now_s)

    def prepare_trajectory(self, request: TrajectoryRequest, traj: JointTrajectoryData) -> PreparedTrajectory:
        """Validate the trajectory and compute its splines; changes nothing (any thread)."""
        try:
            if request.state is None:
                # Where the arm is, and so where the trajectory starts from, comes with the
                # first joint state: it is made active then, with that state as the state at
                # now_s (as joint_trajectory_controller takes its start state at its first
                # update). Sampled from zeros instead, it commanded the torques of another pose.
                # Its points and splines are checked now; the approach from that state then.
                check_limits(validate(traj, self.sampler.joint_names, request.now_s,
                                      max_points=self.sampler.max_points), self.trajectory_limits())
                return PreparedTrajectory(request, traj, None, None)
            plan = self.sampler.prepare(traj, request.now_s, request.state, self.trajectory_limits())
            reject = self.config.preview_on_jump == 'reject'  # read once: it may change meanwhile
            steps, preview = self._preview(request, plan, reject)
            reason = None
            if preview is not None and reject:
                if not preview.timeline.complete:
                    reason = f'trajectory rejected: {refusal_too_long(preview.motion_s)}'
                elif preview.level >= diagnostics.ERROR:
                    reason = f'trajectory rejected: {preview.refusal()}'
            return PreparedTrajectory(request, traj, plan, reason, steps=steps, preview=preview)
        except LimitsError as err:
            note = ''
            if APPROACH in str(err) and err.traj is not None and request.state is not None:
                note = start_state_note(self.sampler.joint_names, request.state[0], err.traj.positions[0],
                                        request.state_age_s, (request.robot or self.robot).limits.velocity_rad_s)
                note += f'. What to do: {STATE_LAG_REMEDY}' if STATE_LAGS in note else ''
            return PreparedTrajectory(request, traj, None, f'trajectory rejected: {err}{note}', refused=err.traj)
        except InputError as err:
            return PreparedTrajectory(request, traj, None, f'trajectory rejected: {err}')

    def _preview(self, request: TrajectoryRequest, plan: PreparedPlan,
                 reject: bool = False) -> tuple[dict[int, StepClass], Preview | None]:
        """The trajectory's classified steps and its preview (any thread: its own engine); with
        `reject` (preview.on_jump), whole up to REJECT_MAX_S: one longer has its first HORIZON_S."""
        robot = request.robot or self.robot
        engine = self._preview_engine(robot, request.thresholds)
        cfg = self.config
        checked = plan.checked
        start = checked.start_time_s
        activation = max(float(request.now_s), start)
        # A deferred start over a running trajectory approaches from that one's state then,
        # not from now's: its approach is left to the sampled checks.
        start_q = None if (activation > request.now_s and plan.base is not None) else request.state[0]
        note = '' if start_q is None else start_state_note(self.sampler.joint_names, start_q, checked.positions[0],
                                                            request.state_age_s, robot.limits.velocity_rad_s)
        steps = engine.detector.classify_trajectory(start + checked.time_from_start_s, checked.positions, start_q,
                                                    activation, start, start_note=note)
        if request.detector is None or not cfg.control_rate_hz > 0:
            return steps, None
        # Whole under "reject", so that a refused trajectory is never executed.
        whole = reject and motion_s(plan, activation) <= REJECT_MAX_S
        return steps, preview_plan(engine, plan, steps, activation, cfg.control_rate_hz, request.detector.copy(),
                                   cfg.effort_limits_nm, from_s=request.now_s,
                                   horizon_s=math.inf if whole else None)

    def _preview_engine(self, robot: RobotModel, thresholds: JumpThresholds | None) -> Engine:
        """This thread's engine for previews, set up for robot and thresholds (None: the detector's)."""
        thread = threading.get_ident()
        engine = self._preview_engines.get(thread)
        if engine is None or engine.robot is not robot:
            engine = self._preview_engines[thread] = Engine(robot, thresholds or self.detector.thresholds)
        if thresholds is not None and engine.detector.thresholds is not thresholds:
            engine.detector.set_thresholds(thresholds)
        engine.effort_limits_nm = self.config.effort_limits_nm
        engine.clamp_efforts = self.config.clamp_efforts
        return engine

    def extend_previews(self, until_s: float, between_chunks: Callable[[], bool] | None = None) -> None:
        """Evaluate the previews of the trajectories in force on, to until_s (s) or their end, a
        chunk at a time (any thread: its own engine). between_chunks() True stops it. The node's
        worker calls it ahead of the cycles; without, command() does as its cycles need."""
        for timeline in list(self.evaluations.values()):
            while not timeline.complete and timeline.end_s < until_s:
                if between_chunks is not None and between_chunks():
                    return
                timeline.extend(self._preview_engine(timeline.robot, timeline.thresholds), until_s)

    def install_trajectory(self, prepared: PreparedTrajectory, now_s: float) -> str | None:
        """Make a prepared trajectory active (or pending: no joint state when it came); the
        reason if it is rejected. Cheap: the control loop calls it between two cycles."""
        reason = prepared.reason
        if reason is None and prepared.plan is None:
            self.pending_trajectory = (prepared.traj, prepared.request.now_s)
            if not self.have_state or not self.config.activate_pending:
                return None  # (the first joint state came while it was prepared: take_pending() has it)
            # The first joint state came while it was prepared: it starts from that one.
            self.pending_trajectory = None
            return self._activate(prepared.traj, prepared.request.now_s, now_s)
        if reason is None:
            try:
                self.sampler.install(prepared.plan)
            except InputError as err:  # the clock went back, or the pending one became active
                reason = f'trajectory rejected: {err}'
        if reason:
            self.trajectories_rejected += 1
            return self._fault('joint_trajectory', self._named_steps(reason, prepared), now_s)
        self._installed(prepared.plan.checked, prepared.request.now_s, prepared.request.state[0],
                        prepared.plan.base is not None, prepared.steps, prepared.preview)
        first_state_s = prepared.request.first_state_s
        late = -math.inf if first_state_s is None else (
            first_state_s - max(prepared.request.now_s, prepared.plan.checked.start_time_s))
        if late > LATE_START_S:
            # JTC's rule (a trajectory runs from its own start time) holds, but the operator
            # should know the first command is not the trajectory's first point.
            self.late_start = (f'trajectory received {late:.2f} s before the first joint_states: it runs from '
                               f'its own start time, so the first effort command is {late:.2f} s into it '
                               '(right if the robot\'s controller executed it meanwhile; otherwise send it again)')
        return None

    def trajectory_limits(self) -> TrajectoryLimits:
        """The URDF position and speed limits every trajectory must keep, with the margin."""
        lim = self.robot.limits
        return TrajectoryLimits(lim.lower_rad, lim.upper_rad, lim.velocity_rad_s,
                                self.config.trajectory_velocity_margin)

    def _activate(self, traj: JointTrajectoryData, received_s: float, now_s: float) -> str | None:
        """Prepare and install at once a trajectory received at received_s (s) that waited for the
        first joint state, here at now_s (s)."""
        return self.install_trajectory(self.prepare_trajectory(self.trajectory_request(now_s, received_s), traj),
                                       now_s)

    def _installed(self, checked: JointTrajectoryData, now_s: float, start_q: np.ndarray,
                   deferred_over: bool, steps: dict[int, StepClass] | None = None,
                   preview: Preview | None = None) -> None:
        """A trajectory just made active: counted, and its flips and jumps named from its own
        points, once (the cycles that sample a step then name it alike whatever their phase),
        and its preview kept for the cycles."""
        self.trajectories_accepted += 1
        start = checked.start_time_s
        activation = max(float(now_s), start)
        if steps is None:
            # A deferred start over a running trajectory approaches from that one's state then,
            # not from now's: its approach is left to the sampled checks.
            steps = self.detector.classify_trajectory(
                start + checked.time_from_start_s, checked.positions,
                None if (activation > now_s and deferred_over) else start_q, activation, start)
        generation = self.sampler.generation
        self.steps = {g: v for g, v in self.steps.items() if g == generation - 1}
        self.steps[generation] = (start, steps)
        self.evaluations = {g: v for g, v in self.evaluations.items() if g == generation - 1}
        if preview is not None:
            self.evaluations[generation] = preview.timeline
            self.preview = preview
        self.origin_s = start
        self.faults.pop('joint_trajectory', None)

    def _named_steps(self, reason: str, prepared: PreparedTrajectory) -> str:
        """A trajectory refused at its limits, with what its points show: a branch or wrist flip
        asks for the speeds that it cannot have, and the remedy is another start, not a
        slower seam. (Here, in the loop's thread: the classification uses the detector's model.)"""
        traj = prepared.refused
        lim = self.robot.limits
        # Points outside the limits (a value in degrees, say) make no pose to read a branch from.
        if traj is None or np.any(traj.positions < lim.lower_rad - 1e-6) or np.any(traj.positions > lim.upper_rad + 1e-6):
            return reason
        start = traj.start_time_s
        state = prepared.request.state
        activation = max(float(prepared.request.now_s), start)
        steps = self.detector.classify_trajectory(start + traj.time_from_start_s, traj.positions,
                                                  None if state is None else state[0], activation, start)
        named = [c for c in steps.values() if c.kind is not JumpKind.POSITION_JUMP]
        if not named:
            return reason
        first = min(named, key=lambda c: c.t_from_start_s)
        event = JumpEvent(start + first.t_from_start_s, 0, None, first.kind, first.cause, first.magnitude,
                          first.threshold, first.unit, first.severity, joints=first.joints, point=first.point)
        return f'{reason}. It is a {first.kind.value}: {first.cause}. What to do: {diagnostics.remedy(event)}'

    def tool_wrench(self, frame_id: str, force_n: Sequence[float], torque_nm: Sequence[float],
                    stamp_s: float, now_s: float) -> str | None:
        """Take the process wrench on the torch; frame_id must be the tool or base link.

        The force is the one the environment exerts on the torch (N), the torque its moment
        about the tool origin (N m), along the axes of frame_id.
        """
        w = np.concatenate([np.asarray(force_n, dtype=float), np.asarray(torque_nm, dtype=float)])
        frame = self.wrench_frame_for(frame_id)
        if frame is None:
            return self._fault('tool_wrench', f'tool_wrench rejected: frame_id {frame_id!r} is '
                               f'neither the tool link {self.robot.tool_link!r} nor the base link '
                               f'{self.robot.base_link!r}', now_s)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            return self._fault('tool_wrench', 'tool_wrench rejected: not finite', now_s)
        self.wrench[:] = w
        self.wrench_frame = frame
        self.wrench_stamp_s = stamp_s
        self.wrench_arrival_s = now_s
        self._clear('tool_wrench', now_s)
        return None

    def wrench_frame_for(self, frame_id: str) -> str | None:
        """'tool' or 'base' for a wrench's frame_id (the tool or base link), else None."""
        if frame_id in ('', self.robot.tool_link):
            return 'tool'
        return 'base' if frame_id == self.robot.base_link else None

    def set_payload(self, payload: Payload) -> None:
        """Change the torch; the dynamics switch over from the next cycle."""
        self.robot = self.robot.with_payload(payload)
        self.dynamics = InverseDynamics(self.robot)

    # -- the cycle ------------------------------------------------------------------------

    def _current_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where a new trajectory starts from: the desired state while one is being
        followed (JTC's interpolate_from_desired_state), else the measured state."""
        if self.last is not None and self.last.source == 'trajectory':
            return self.last.q_rad.copy(), self.last.qd_rad_s.copy(), self.last.qdd_rad_s2.copy()
        return self.q_meas.copy(), self.qd_meas.copy(), np.zeros(self.robot.nq)

    def joint_state_age_s(self, now_s: float) -> float:
        """Age of the joint state, s: the larger of stamp age and time since arrival."""
        return max(now_s - self.state_stamp_s, now_s - self.state_arrival_s)

    def joint_state_stale(self, now_s: float) -> bool:
        """No joint_states yet, or the last one older than joint_state_timeout_s."""
        timeout = self.config.joint_state_timeout_s
        return not self.have_state or (timeout > 0 and self.joint_state_age_s(now_s) > timeout)

    def _stale_cause(self, now_s: float, stale_state: bool) -> str:
        if not self.have_state:
            return 'no_state'
        if not stale_state:
            return 'no_trajectory'
        # By the lag the last one had when it came, not by the two ages: those cross the
        # timeout a transport latency apart when the messages merely stop.
        if self.state_arrival_s - self.state_stamp_s > self.config.joint_state_timeout_s:
            return 'stamps'  # they come, but stamped too long ago
        return 'arrival'

    def _stale_reason(self, cause: str, now_s: float) -> str:
        timeout = self.config.joint_state_timeout_s
        if cause == 'no_state':
            return 'no joint_states received yet'
        if cause == 'no_trajectory':
            return 'no trajectory in force (command_source "trajectory")'
        if cause == 'stamps':
            return (f'joint_states stale by their stamps: they come (the last {now_s - self.state_arrival_s:.3f} s '
                    f'ago) but are stamped {now_s - self.state_stamp_s:.3f} s before the node clock (> {timeout:g} s): '
                    'not stamped (zero), or the robot driver\'s clock is not synchronised with this one '
                    '(or raise joint_state_timeout_s)')
        return f'joint_states stale: the last one came {now_s - self.state_arrival_s:.3f} s ago (> {timeout:g} s)'

    def _refused_since_last_good(self) -> str:
        """While stale: joint_states that do arrive but are refused, and why (a driver naming its
        joints otherwise is not a driver that stopped)."""
        out = ''
        fault = self.faults.get('joint_states')
        if fault is not None and fault.t_s >= (self.state_arrival_s if self.have_state else -math.inf):
            out = (f'; joint_states do arrive ({self.rejected["joint_states"]} rejected so far), but are refused: '
                   f'{fault.reason}')
        if self._not_the_arm is not None and not self.have_state:
            names = ', '.join(self._not_the_arm[:6]) + (', ...' if len(self._not_the_arm) > 6 else '')
            out += (f'; {self.joint_states_not_the_arm} joint_states naming none of the arm\'s joints '
                    f'({", ".join(self.robot.joint_names)}) were ignored as another device\'s: they name {names} '
                    '(the URDF\'s joint names and the driver\'s must agree)')
        return out

    def wrench_of_state(self) -> tuple[np.ndarray | None, str]:
        """The process wrench that the last accepted joint state's efforts carry, and its frame
        ('tool' or 'base'); None when none came or it is stale for that state.

        Judged in the state's own terms, stamp against stamp and arrival against arrival: a
        driver and a force sensor both delivering late (a loaded machine, a backlog) still pair
        the state stamped t with the wrench stamped t. (Judged by the node clock at the
        state's arrival, a state that came more than wrench_timeout_s after its stamp lost the
        wrench of its own stamp, and the welding force its efforts carry was a contact: seen
        beside CPU burners, states 2.3 s late.)"""
        return self._wrench_in_force(self.state_stamp_s, self.state_arrival_s)

    def _wrench_in_force(self, stamp_s: float, arrival_s: float,
                         report: bool = False) -> tuple[np.ndarray | None, str]:
        """The wrench for a moment stamped stamp_s (s) that came (or is now) at arrival_s (s);
        report: its going stale is a fault (the cycle's, at arrival_s)."""
        timeout = self.config.wrench_timeout_s
        if self.wrench_arrival_s == -math.inf:
            return None, 'tool'
        age = max(stamp_s - self.wrench_stamp_s, arrival_s - self.wrench_arrival_s)
        if timeout > 0 and age > timeout:
            if report and 'tool_wrench' not in self.faults:
                self._fault('tool_wrench', f'tool_wrench stale ({age:.3f} s old > {timeout:g} s): '
                            'treated as zero', arrival_s)
            return None, 'tool'
        return self.wrench, self.wrench_frame

    def cycle(self, now_s: float, checked: CheckedSample | None = None,
              computed: ComputedSample | None = None) -> CycleResult:
        """One control cycle at time now_s (s): command(), then check() (`computed`, `checked`: see there)."""
        result = self.command(now_s, computed)
        self.check(result, now_s, checked)
        return result

    def check(self, result: CycleResult, now_s: float, checked: CheckedSample | None = None) -> list:
        """The jump detector's look at the cycle command() computed; its new events.

        Apart from command() so that the node can put the effort command on the wire first:
        nothing here changes the torques, and the detector is half a cycle's CPU.
        checked: the cycle's sample as an evaluation of its block already checked it (bag
        replay's fast path, Evaluation.checked): taken by the detector if it is this cycle's
        sample from the detector's state (JumpDetector.update's checked), else ignored.
        """
        if result.unchecked:
            result.unchecked = False
            tau = result.tau_rnea_nm if result.tau_rnea_nm is not None else result.terms.tau
            result.events = self.detector.update(now_s, result.q_rad, result.qd_rad_s, result.qdd_rad_s2, tau,
                                                 segment=result.step, origin_s=result.origin_s, checked=checked)
            if result.events and any(diagnostics.GROUP_OF[e.kind] == 'motion' for e in result.events):
                self._incident_torques(result, tau)
        return result.events

    def _incident_torques(self, result: CycleResult, demanded: np.ndarray) -> None:
        """Keep the demanded and commanded torques of the motion incident's worst cycles."""
        started = diagnostics.started_incidents(self.detector, result.events)
        if self.incident_torques is None or any(inc.group == 'motion' for inc in started):
            self.incident_torques = (demanded.copy(), result.tau_nm.copy())
            return
        peak, cmd = self.incident_torques
        worse = np.abs(demanded) > np.abs(peak)
        peak[worse] = demanded[worse]
        cmd[worse] = result.tau_nm[worse]

    def command(self, now_s: float, computed: ComputedSample | None = None) -> CycleResult:
        """The torques of the control cycle at time now_s (s): choose the source, compute,
        clamp. The result is unchecked (see check()) unless nothing was computed.

        computed: this cycle's sample as a block computed it already (bag replay's fast path:
        CycleBlock.computed): its eq. 2 breakdown is the result's if it is this cycle's sample
        (ComputedSample.breakdown_of), instead of the breakdown's three Pinocchio calls.
        """
        cfg = self.config
        if now_s < self._clock_s:
            self._clock_went_back(now_s)
        self._clock_s = now_s
        faults = self.faults  # (empty in most cycles: one test for the three looks below)
        if faults and 'clock' in faults:
            self._clear('clock', now_s)
        stale_state = self.joint_state_stale(now_s)
        # (Into an array of the cycle's own: its rows are the result's q, qd, qdd, not copied.)
        sample = self.sampler.sample(now_s, np.empty(self._sample_shape)) if self.sampler.has_trajectory else None
        traj_stale = False
        if cfg.command_source == 'trajectory':
            use_traj = True
            traj_stale = sample is None or (
                cfg.trajectory_timeout_s > 0 and now_s > self.sampler.end_time_s + cfg.trajectory_timeout_s)
        elif cfg.command_source == 'auto':
            # Before its start and after its end, compensating the measured state is better
            # than holding the trajectory's position.
            use_traj = sample is not None and sample.phase is Phase.ACTIVE
        else:
            use_traj = False
        # Stale joint_states mean the robot's driver is not reporting: the safe behaviour,
        # whatever the source, since nothing says the arm is where the torques assume.
        self.stale = stale_state or traj_stale
        step, origin_s = None, None  # no trajectory sampled: no time from its start
        predicted: tuple[int, Timeline] | None = None
        if self.stale:
            cause = self._stale_cause(now_s, stale_state)
            if cause != self.stale_cause or 'freshness' not in self.faults:
                self.stale_cause = cause
                self._fault('freshness', self._stale_reason(cause, now_s), now_s)
            if cfg.stale_behavior == 'stop' or not self.have_state:
                result = CycleResult(False, 'none', self._zero.copy(), self.q_meas.copy(), self._zero.copy(),
                                     self._zero.copy(), None, self._no_clamp)
                self.last = result
                return result
            q, qd, qdd, source = self.q_meas.copy(), self._zero.copy(), self._zero.copy(), 'gravity_hold'
        else:
            if faults:
                faults.pop('freshness', None)
            self.stale_cause = None
            if use_traj:
                q, qd, qdd = sample.q_rad, sample.qd_rad_s, sample.qdd_rad_s2
                source = 'trajectory'
                evaluated = self.evaluations.get(sample.generation)
                if evaluated is not None:
                    if now_s > evaluated.end_s and cfg.extend_previews and not evaluated.complete:
                        # A chunk past now at once (an evaluation's fixed cost is some hundred µs).
                        self.extend_previews(now_s + CHUNK_ROWS * evaluated.period_s)
                    if evaluated.covers(now_s):
                        predicted = (sample.generation, evaluated)
                origin, steps = self.steps.get(sample.generation, (None, None))
                if steps:
                    step = steps.get(sample.segment)
                    prev_s = self.detector.state.t_q if self._predicting is None else self._served_s.get(
                        self._predicting[0])
                    if step is None and prev_s is not None:
                        # A late cycle (a loaded machine) may skip a whole short step: the
                        # difference to the previous sample spans it, and it names it.
                        step = next((c for c in steps.values() if prev_s < c.end_s and c.begin_s < now_s), None)
                origin_s = origin if origin is not None else self.origin_s
            else:
                q, qd, qdd, source = self.q_meas.copy(), self.qd_meas.copy(), self._zero.copy(), 'measured'
        wrench, frame = self._wrench_in_force(now_s, now_s, report=True)  # the cycle's, now
        if source == 'gravity_hold':
            wrench = None
        if wrench is not None and np.any(wrench):
            predicted = None  # a measured wrench in the torques: the detector checks them live
        if predicted is None and self._predicting is not None:
            self._sync_detector()
        if predicted is None and use_traj and not self.stale and sample.generation in self.evaluations:
            # Checked live (a wrench, the preview not that far yet): served later from here on only.
            self._served_s[sample.generation] = now_s
        dyn = self.dynamics
        tau_rnea = dyn.torque_unchecked(q, qd, qdd, wrench, frame)
        if cfg.friction_feedforward and dyn.robot.friction is not None:
            # An identified model's joint friction at the commanded velocity (the breakdown,
            # of the rigid-body torque, leaves it out).
            tau_rnea = tau_rnea + friction_torque(qd, *dyn.robot.friction)
        # (A finite sum is all finite: Python numbers, ten times cheaper than numpy's all() here.)
        tau_list = tau_rnea.tolist()
        finite = math.isfinite(sum(tau_list)) or bool(np.isfinite(tau_rnea).all())
        if not finite and not (np.isfinite(q).all() and np.isfinite(qd).all() and np.isfinite(qdd).all()):
            # A trajectory sample that overflowed (huge positions over tiny steps).
            tau_rnea, source = None, 'none'

        w = None if wrench is None else wrench.copy()  # self.wrench is refilled by the next message

        def breakdown() -> TorqueTerms:  # the same calls as dyn.terms(), RNEA's torque not redone
            return dyn.terms(q, qd, qdd, w, frame, tau=tau_rnea)

        if not finite:
            # Never on the wire: a non-finite torque is dropped and reported.
            self.nonfinite_count += 1
            self._fault('output', 'computed torque not finite: command withheld', now_s)
            result = CycleResult(False, source, self._zero.copy(), q, qd, qdd,
                                 breakdown if tau_rnea is not None else None, self._no_clamp)
            self.last = result
            return result
        if faults and 'output' in faults:
            self._clear('output', now_s)
        limits = cfg.effort_limits_nm
        tau = tau_rnea
        clamped = self._no_clamp
        beyond = self._beyond_limits(tau_list, limits)
        if beyond:
            clamped = np.abs(tau) > limits
            self.clamp_count += 1
            if cfg.clamp_efforts:
                tau = np.clip(tau, -limits, limits)
        known = None if computed is None or w is not None else computed.breakdown_of(q, qd, qdd, tau_rnea)
        result = CycleResult(True, source, tau, q, qd, qdd, breakdown if known is None else known, clamped,
                             unchecked=source != 'gravity_hold' and predicted is None,
                             tau_rnea_nm=tau_rnea, step=step, origin_s=origin_s, predicted=predicted is not None,
                             any_clamped=beyond)
        if predicted is not None:
            self._serve(predicted, now_s, result)
        self.last = result
        return result

    def _beyond_limits(self, tau_nm: list[float], limits_nm: np.ndarray) -> bool:
        """Any |torque| (N m, Python numbers) above its effort limit (N m): a plain loop over
        the limits as a list, kept while the limits array is the same (any() over a generator
        and limits.tolist() each cycle cost three times as much)."""
        cached = self._limits_list
        if cached is None or cached[0] is not limits_nm:
            cached = self._limits_list = (limits_nm, limits_nm.tolist())
        for x, lim in zip(tau_nm, cached[1]):
            if x > lim or -x > lim:
                return True
        return False

    def _serve(self, predicted: tuple[int, Timeline], now_s: float, result: CycleResult) -> None:
        """The cycle's events from the trajectory's preview: those of its rows since the last
        cycle served, recorded in the detector as if it had found them."""
        generation, evaluated = predicted
        if self._predicting is None or self._predicting[0] != generation:
            if self._predicting is not None:
                self._sync_detector()
            self._predicting = predicted
        events = evaluated.events_in(self._served_s.get(generation, evaluated.served_after_s), now_s)
        self._served_s[generation] = now_s
        if events:
            self.detector.record(events)
            result.events = events
            if any(diagnostics.GROUP_OF[e.kind] == 'motion' for e in events):
                self._incident_torques(result, result.tau_rnea_nm)

    def _sync_detector(self, keep_predicting: bool = False) -> None:
        """The cycles stop serving a preview: the detector takes the state the preview had at
        the last row served (its lasting conditions, the last sample), keeping its own counts.
        With keep_predicting, only for a look at the state (the diagnostics)."""
        if self._predicting is None:
            return
        _, evaluated = self._predicting
        if not keep_predicting:
            self._predicting = None
        row = evaluated.row_at(self._served_s.get(_, -math.inf))
        if row < 0:
            return
        det = self.detector
        state = evaluated.state_at(row, det, self.dynamics)
        state.counts, state.last = det.state.counts, det.state.last
        det.state = state

    # -- blocks of cycles (bag replay's fast path) ----------------------------------------
    # The cycles between a block's input messages computed at once, and the state n such
    # cycles leave set here: the caller runs through cycle() each one where the pipeline
    # decides something (CycleBlock.special, events, the diagnostics schedule).

    def accepts_joint_states(self, stamp_s: np.ndarray, now_s: np.ndarray) -> int:
        """How many of a block of joint_states (header stamps and arrival times (m,), s; their
        names, values and limits already checked) joint_state() takes one after the other before
        the first it rejects by its stamp, or the first that makes a waiting trajectory active."""
        if self.pending_trajectory is not None:
            return 0
        prev = np.empty(len(stamp_s))
        prev[0] = self.state_stamp_s if self.have_state else -math.inf
        prev[1:] = np.minimum(stamp_s, now_s)[:-1]
        rejected = (stamp_s > now_s + FUTURE_STAMP_S) | (stamp_s < prev)
        return int(np.argmax(rejected)) if rejected.any() else len(stamp_s)

    def take_joint_states(self, names: tuple[str, ...], q_rad: np.ndarray, qd_rad_s: np.ndarray,
                          stamp_s: np.ndarray, now_s: np.ndarray) -> None:
        """joint_state() of m messages it accepts (accepts_joint_states): q_rad, qd_rad_s (m, n)
        in model order, stamp_s and now_s (m,) s."""
        self.q_meas[:] = q_rad[-1]
        self.qd_meas[:] = qd_rad_s[-1]
        self.have_state = True
        self.state_stamp_s = min(float(stamp_s[-1]), float(now_s[-1]))
        self.state_arrival_s = float(now_s[-1])
        self._joint_index(names)
        self._clock_s = max(self._clock_s, float(now_s[-1]))
        self._clear_block('joint_states', now_s)

    def take_wrenches(self, frame_id: str, wrench: np.ndarray, stamp_s: np.ndarray, now_s: np.ndarray) -> None:
        """tool_wrench() of m finite wrenches (m, 6) (N, N m) of one valid frame_id, stamped
        stamp_s and arriving at now_s (m,) s."""
        self.wrench[:] = wrench[-1]
        self.wrench_frame = self.wrench_frame_for(frame_id)
        self.wrench_stamp_s = float(stamp_s[-1])
        self.wrench_arrival_s = float(now_s[-1])
        self._clear_block('tool_wrench', now_s)

    def _clear_block(self, name: str, now_s: np.ndarray) -> None:
        """_clear(name, t) for each t of now_s (s) in turn."""
        f = self.faults.get(name)
        if f is not None and (~((0.0 <= now_s - f.t_s) & (now_s - f.t_s < FAULT_HOLD_S))).any():
            del self.faults[name]

    def command_block(self, now_s: np.ndarray, q_meas: np.ndarray, qd_meas: np.ndarray, stamp_s: np.ndarray,
                      arrival_s: np.ndarray, wrench: np.ndarray | None = None, wrench_stamp_s: np.ndarray | None = None,
                      wrench_arrival_s: np.ndarray | None = None, wrench_frame: str | None = None) -> CycleBlock:
        """command() for N cycles at now_s (N,) s at once, each with the inputs it sees (held
        since their messages): the measured state q_meas, qd_meas (N, n) stamped stamp_s and
        arriving at arrival_s (N,) s; the wrench (N, 6) (N, N m; in wrench_frame, else the held one's) stamped
        wrench_stamp_s, arriving at wrench_arrival_s (-inf: none yet). Changes nothing: the
        cycles it marks special go through cycle(), the others are commit_block()'s."""
        cfg = self.config
        n_cyc = len(now_s)
        age = np.maximum(now_s - np.minimum(stamp_s, arrival_s), now_s - arrival_s)
        timeout = cfg.joint_state_timeout_s
        special = (age > timeout) if timeout > 0 else np.zeros(n_cyc, dtype=bool)
        special[0] = True
        sampler = self.sampler
        block = sampler.sample_block(now_s) if sampler.has_trajectory else None
        if cfg.command_source == 'trajectory':
            use = np.ones(n_cyc, dtype=bool)
            if block is None:
                special[:] = True
            elif cfg.trajectory_timeout_s > 0:
                special |= now_s > sampler.end_time_s + cfg.trajectory_timeout_s
        elif cfg.command_source == 'auto' and block is not None:
            use = block.phase == int(Phase.ACTIVE)
        else:
            use = np.zeros(n_cyc, dtype=bool)
        if block is not None and use.any():
            q = np.where(use[:, None], block.q_rad, q_meas)
            qd = np.where(use[:, None], block.qd_rad_s, qd_meas)
            qdd = np.where(use[:, None], block.qdd_rad_s2, 0.0)
        else:
            q, qd, qdd = q_meas, qd_meas, np.zeros_like(q_meas)
        finite = np.isfinite(q).all(1) & np.isfinite(qd).all(1) & np.isfinite(qdd).all(1)
        if not finite.all():
            special |= ~finite
            q, qd, qdd = (np.where(finite[:, None], a, 0.0) for a in (q, qd, qdd))
        live = None  # the cycles with a wrench in their torques (command's _wrench_in_force)
        if wrench is not None:
            have = wrench_arrival_s > -math.inf
            w_age = np.maximum(now_s - wrench_stamp_s, now_s - wrench_arrival_s)
            w_stale = have & (w_age > cfg.wrench_timeout_s) if cfg.wrench_timeout_s > 0 else np.zeros(n_cyc, bool)
            # A wrench going stale is said (a fault) in its first cycle; after it the cycles drop it.
            # (and again after each message: taking one may clear the fault, the next stale cycle sets it)
            after = np.concatenate([[False], w_stale[:-1]])
            special |= w_stale & (~after | np.concatenate([[True], wrench_arrival_s[1:] != wrench_arrival_s[:-1]]))
            live = have & ~w_stale & wrench.any(1)
            wrench = np.where(live[:, None], wrench, 0.0) if live.any() else None
        terms = self.dynamics.terms_batch(q, qd, qdd, wrench=wrench, frame=wrench_frame or self.wrench_frame)
        tau = terms['tau']
        special |= ~np.isfinite(tau).all(1)
        lim = cfg.effort_limits_nm
        clamped = np.abs(tau) > lim
        any_cl = clamped.any(1)
        tau_out = tau
        if cfg.clamp_efforts and any_cl.any():
            tau_out = tau.copy()
            tau_out[any_cl] = np.clip(tau[any_cl], -lim, lim)
        # A classified trajectory step (a flip the trajectory's points make) and the cycle
        # after it go through the detector, which names them by the step.
        for _, steps in self.steps.values():
            for step in steps.values():
                inside = (now_s >= step.begin_s) & (now_s < step.end_s)
                special |= inside
                special[1:] |= inside[:-1] | ((now_s[:-1] < step.end_s) & (step.begin_s < now_s[1:]))
        # The cycles whose events the trajectory's preview holds (command() serves them: the
        # detector does not run); where that starts or stops, or the trajectory changes, cycle().
        served = np.full(n_cyc, -1, dtype=np.int64)
        if block is not None and use.any() and self.evaluations:
            if cfg.extend_previews:  # as far as these cycles would make command() extend them (a cache, not state)
                self.extend_previews(float(now_s[use][-1]))
            for gen, ev in self.evaluations.items():
                served[use & (block.generation == gen) & (ev.activation_s <= now_s) & (now_s <= ev.end_s)] = gen
            if live is not None:
                served[live] = -1  # a measured wrench in the torques: the detector checks them
        if n_cyc > 1:
            special[1:] |= any_cl[1:] & ~any_cl[:-1]  # a clamp starts: statuses go out
            special[1:] |= served[1:] != served[:-1]
        return CycleBlock(now_s, q, qd, qdd, tau, tau_out, clamped, any_cl, use, terms, served,
                          None if block is None else block.generation, special)

    def served_block(self, generation: int, now_s: np.ndarray) -> int:
        """Of cycles at now_s (s) whose events the preview of trajectory `generation` holds
        (CycleBlock.served), how many come before the first that serves one (_serve): those
        are recorded as served."""
        ev = self.evaluations[generation]
        events = ev.events_in(self._served_s.get(generation, ev.served_after_s), float(now_s[-1]))
        n = len(now_s)
        if events:
            n = min(n, int(np.searchsorted(now_s, min(e.t_s for e in events), side='left')))
        if n > 0:
            self._served_s[generation] = float(now_s[n - 1])
        return n

    def commit_block(self, cb: CycleBlock, a: int, b: int) -> int:
        """The state cycles [a, b) of `cb` leave, none of them special, their jump checks done
        (JumpDetector.update_block or served_block): as b - a calls of cycle() would. Returns
        how many of them were clamped."""
        sl, last = slice(a, b), b - 1
        now = cb.now_s[sl]
        self.faults.pop('freshness', None)
        self._clear_block('output', now)
        self._clear_block('clock', now)
        self._clock_s = float(now[-1])
        self.stale = False
        self.stale_cause = None
        n_cl = int(np.count_nonzero(cb.any_clamped[sl]))
        self.clamp_count += n_cl
        origin = self.origin_s if cb.use[last] else None  # as command(): no trajectory, no start
        if cb.use[last] and cb.generation is not None:
            step_origin = self.steps.get(int(cb.generation[last]), (None, None))[0]
            origin = origin if step_origin is None else step_origin
        row = cb.computed(last)
        self.last = CycleResult(
            True, 'trajectory' if cb.use[last] else 'measured', cb.tau_nm[last].copy(), row.q_rad, row.qd_rad_s,
            row.qdd_rad_s2, row.terms, cb.clamped[last].copy(), [],
            tau_rnea_nm=cb.tau_rnea_nm[last].copy(), origin_s=origin, predicted=bool(cb.served[last] >= 0),
            any_clamped=bool(cb.any_clamped[last]))
        return n_cl

    # -- diagnostics ----------------------------------------------------------------------

    def statuses(self, node_name: str, now_s: float, hardware_id: str = '') -> list[diagnostics.Status]:
        """The full status set but loop timing (which the node measures on the wall clock)."""
        self._sync_detector(keep_predicting=True)
        text, kv = self._torque_report()
        out = diagnostics.detector_statuses(self.detector, node_name, now_s, hardware_id=hardware_id,
                                            torques=text, torque_values=kv)
        ages = {'joint_states': self.joint_state_age_s(now_s) if self.have_state else None,
                'tool_wrench': (now_s - self.wrench_arrival_s) if self.wrench_arrival_s > -math.inf else None}
        fresh = diagnostics.input_freshness_status(
            node_name, {'joint_states': ages['joint_states']},
            self.config.joint_state_timeout_s or math.inf, hardware_id=hardware_id)
        if ages['tool_wrench'] is not None:
            fresh.values.append(('tool_wrench.age_s', f'{ages["tool_wrench"]:.6g}'))
        if self.stale:
            fresh.level = diagnostics.ERROR
            fresh.message = self.faults['freshness'].reason + self._refused_since_last_good() + (
                '; holding gravity compensation at the last measured position'
                if self.config.stale_behavior == 'gravity_hold' and self.have_state else '; not commanding')
        out.append(fresh)
        rejected = [f for k, f in self.faults.items() if k != 'freshness']
        level = max((fault_level(f.input) for f in rejected), default=diagnostics.OK)
        out.append(diagnostics.Status(
            level, f'{node_name}: input validation',
            '; '.join(f.reason for f in rejected) if rejected else 'inputs valid', hardware_id,
            [('trajectories_accepted', str(self.trajectories_accepted)),
             ('trajectories_rejected', str(self.trajectories_rejected)),
             ('nonfinite_torques_withheld', str(self.nonfinite_count)),
             *[(f'{k}_rejected', str(v)) for k, v in self.rejected.items()],
             ('joint_states_not_the_arm', str(self.joint_states_not_the_arm)),
             *[(f'{k}_undecoded', str(v)) for k, v in self.undecoded.items()],
             *[(f'{f.input}.last_problem_t_s', f'{f.t_s:.6f}') for f in rejected]]))
        clamped = self.last is not None and bool(self.last.clamped.any())
        message = 'within effort limits'
        if clamped:
            last = self.last
            demanded = last.tau_rnea_nm if last.tau_rnea_nm is not None else last.tau_nm
            message = (('clamped' if self.config.clamp_efforts else 'beyond limits, not clamped') + ': ' + '; '.join(
                self._over_limit(i, float(demanded[i]), float(last.tau_nm[i]))
                for i in np.flatnonzero(last.clamped).tolist()))
        out.append(diagnostics.Status(
            diagnostics.WARN if clamped else diagnostics.OK, f'{node_name}: effort limits', message,
            hardware_id, [('cycles_beyond_limits', str(self.clamp_count)),
                          *[(f'limit_nm.{j}', f'{v:g}') for j, v in zip(self.robot.joint_names, self.config.effort_limits_nm)]]))
        if self.preview is not None:
            out.append(self.preview.status(node_name, self.robot.joint_names, hardware_id, now_s))
        return out

    def _over_limit(self, i: int, demanded_nm: float, commanded_nm: float) -> str:
        """'joint_6 demanded -4194.6 N m, 4159.6 N m over its 35 N m limit, commanded -35.0 N m'."""
        limit = float(self.config.effort_limits_nm[i])
        over = abs(demanded_nm) - limit
        how = f'{over:.1f} N m over its {limit:g} N m limit' if over > 0 else f'within its {limit:g} N m limit'
        return f'{self.robot.joint_names[i]} demanded {demanded_nm:+.1f} N m, {how}, commanded {commanded_nm:+.1f} N m'

    def _torque_report(self) -> tuple[str, list[tuple[str, str]]]:
        """The motion incident's torques as text and KeyValues: the joints most over their
        effort limits (demanded before the clamp, commanded after it)."""
        if self.incident_torques is None:
            return '', []
        demanded, commanded = self.incident_torques
        limits = self.config.effort_limits_nm
        ratio = np.abs(demanded) / limits
        worst = [int(i) for i in np.argsort(-ratio)]
        shown = [i for i in worst if ratio[i] > 1.0][:3] or worst[:1]
        text = '; torques: ' + '; '.join(self._over_limit(i, float(demanded[i]), float(commanded[i])) for i in shown)
        names = self.robot.joint_names
        kv = [(f'torque.demanded_nm.{names[i]}', f'{demanded[i]:.6g}') for i in range(len(names))]
        kv += [(f'torque.commanded_nm.{names[i]}', f'{commanded[i]:.6g}') for i in range(len(names))]
        return text, kv


@dataclass
class CycleBlock:
    """N cycles computed at once (TorquePipeline.command_block): per cycle (rows), the state
    the torques are for (rad, rad/s, rad/s^2), the demanded and commanded torques (N m), the
    clamp, the source (use: the trajectory, else the measured state), the eq. 2 terms (N m),
    the trajectory whose preview serves its events (-1: none) and its generation, and
    `special`: the cycles the pipeline decides something in (cycle() runs them)."""

    now_s: np.ndarray
    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    qdd_rad_s2: np.ndarray
    tau_rnea_nm: np.ndarray
    tau_nm: np.ndarray
    clamped: np.ndarray
    any_clamped: np.ndarray
    use: np.ndarray
    terms: dict[str, np.ndarray]
    served: np.ndarray
    generation: np.ndarray | None
    special: np.ndarray

    def computed(self, row: int) -> ComputedSample:
        """One cycle's sample and its eq. 2 breakdown (copies of its rows)."""
        return ComputedSample(self.q_rad[row].copy(), self.qd_rad_s[row].copy(), self.qdd_rad_s2[row].copy(),
                              TorqueTerms(**{k: v[row].copy() for k, v in self.terms.items()}))


@dataclass
class ComputedSample:
    """A cycle's sample as a block computed it (CycleBlock.computed): q, qd, qdd (n,) rad,
    rad/s, rad/s^2, and its eq. 2 breakdown (N m), the demanded torque in terms.tau."""

    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    qdd_rad_s2: np.ndarray
    terms: TorqueTerms

    def breakdown_of(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tau_nm: np.ndarray) -> TorqueTerms | None:
        """The breakdown, if it is that of a sample q, qd, qdd with torque tau_nm (N m) and no
        wrench: the same inputs and torque byte for byte, the block's row without a wrench
        either (external all +0.0, as terms() makes it without one). terms_batch's rows are
        terms()' bit for bit (test_evaluation), so it is what the cycle's own breakdown would
        be. Else None."""
        t = self.terms
        if (tau_nm is None or any(t.external.tobytes()) or tau_nm.tobytes() != t.tau.tobytes()
                or q.tobytes() != self.q_rad.tobytes() or qd.tobytes() != self.qd_rad_s.tobytes()
                or qdd.tobytes() != self.qdd_rad_s2.tobytes()):
            return None
        return t


class DiagnosticsSchedule:
    """When the node publishes /diagnostics: the full set every period_s, and the
    statuses that are not OK in the very cycle a jump is detected or a clamp starts.

    Driven by the same clock as the pipeline, so bag replay emits the same arrays at the
    same times as the live node did.
    """

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.next_s: float | None = None
        self._was_clamped = False
        self.new_incidents: list[diagnostics.Status] = []

    def clamp_starts(self, clamped: bool) -> bool:
        """Whether a cycle clamped so would start a clamp (its statuses due)."""
        return clamped and not self._was_clamped

    def passed(self, clamped: bool) -> None:
        """Cycles went by with nothing due (bag replay's batches); the last one clamped or not."""
        self._was_clamped = clamped

    def set_period(self, period_s: float, now_s: float) -> None:
        """A new period (s), in force from now: the next full set within period_s."""
        self.period_s = period_s
        if self.next_s is not None:
            self.next_s = min(self.next_s, now_s + period_s)

    def due(self, pipeline: TorquePipeline, result: CycleResult, now_s: float, node_name: str,
            hardware_id: str = '') -> tuple[list[diagnostics.Status], bool] | None:
        """(statuses, periodic) to publish after this cycle, or None.

        Besides the periodic set, an incident (see diagnostics.incidents) is published once,
        in the cycle it starts: its one status; further findings of it only raise its count
        in the next periodic set. A clamp that starts outside a motion incident publishes
        the effort-limits status. `new_incidents` holds the statuses of the incidents that
        started this cycle (the node logs them).
        """
        clamped = result.any_clamped
        was_clamped, self._was_clamped = self._was_clamped, clamped
        nxt = self.next_s
        if (not result.events and (was_clamped or not clamped) and nxt is not None
                and nxt - self.period_s <= now_s < nxt):
            # Nothing due, the case of most cycles: no event, no clamp starting, and the
            # periodic set not yet due with the clock not gone back (one chained comparison).
            if self.new_incidents:
                self.new_incidents = []
            return None
        clamp_started = clamped and not was_clamped
        self.new_incidents = []
        started = diagnostics.started_incidents(pipeline.detector, result.events) if result.events else []
        statuses = None
        if started:
            statuses = pipeline.statuses(node_name, now_s, hardware_id)
            checks = {f'{node_name}: {inc.check}' for inc in started}
            self.new_incidents = [s for s in statuses if s.name in checks]
        if self.next_s is None or now_s < self.next_s - self.period_s:
            self.next_s = now_s + self.period_s  # first cycle, or the clock jumped back (bag loop)
        if now_s >= self.next_s:
            self.next_s += self.period_s * max(1, math.floor((now_s - self.next_s) / self.period_s) + 1)
            return statuses or pipeline.statuses(node_name, now_s, hardware_id), True
        # A clamp in the cycles of a motion incident is quoted by that incident's status.
        if clamp_started and not any(diagnostics.GROUP_OF[e.kind] == 'motion' for e in result.events):
            statuses = statuses or pipeline.statuses(node_name, now_s, hardware_id)
            return self.new_incidents + [s for s in statuses if s.name == f'{node_name}: effort limits'], False
        if self.new_incidents:
            return list(self.new_incidents), False
        return None


class StateSchedule:
    """When the node publishes ~/feedforward and ~/torque_terms: every cycle (rate 0), or
    at state_publish_rate_hz, as joint_trajectory_controller's state_publish_rate.

    Driven by the pipeline's clock, so that bag replay publishes in the same cycles.
    """

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.next_s: float | None = None

    def due(self, now_s: float) -> bool:
        if self.period_s == 0.0:
            return True
        if self.next_s is None or now_s < self.next_s - self.period_s:
            self.next_s = now_s  # first cycle, or the clock jumped back (bag loop)
        if now_s >= self.next_s:
            self.next_s += self.period_s * max(1, math.floor((now_s - self.next_s) / self.period_s) + 1)
            return True
        return False
