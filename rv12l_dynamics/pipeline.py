"""The control cycle of torque_node, without ROS: inputs in, torques, events and faults out.

The live node and bag replay both drive this class, so that the same messages give the
same torques and the same warnings whether they come over DDS or out of a bag. Times are
seconds on one clock (the node's ROS clock, or the bag's), never wall time read in here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.dynamics import InverseDynamics, TorqueTerms
from rv12l_dynamics.errors import InputError
from rv12l_dynamics.jumps import JumpDetector, JumpThresholds
from rv12l_dynamics.payload import Payload
from rv12l_dynamics import diagnostics
from rv12l_dynamics.trajectory import JointTrajectoryData, Phase, PreparedPlan, TrajectorySampler, validate

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from rv12l_dynamics.model import RobotModel


FAULT_HOLD_S = diagnostics.DEFAULT_HOLD_S
"""How long (s) a rejected joint_states or tool_wrench message, or a withheld torque, keeps
the input validation status at WARN or ERROR after good input is back."""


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


@dataclass(frozen=True)
class PreparedTrajectory:
    """A trajectory checked against a TrajectoryRequest, for install_trajectory(): its
    plan (None while no joint state has come: validated only), or why it is refused."""

    request: TrajectoryRequest
    traj: JointTrajectoryData
    plan: PreparedPlan | None
    reason: str | None


@dataclass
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
        events: Jump events first detected this cycle (filled by TorquePipeline.check).
        unchecked: True between command() and check(): the jump detector has yet to see
            this cycle.
        tau_rnea_nm: The RNEA torque before clamping, N m (None: terms.tau).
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
        self.trajectories_rejected = 0
        self.clamp_count = 0
        self.nonfinite_count = 0
        self.rejected = {'joint_states': 0, 'tool_wrench': 0}
        # Messages refused before being decoded (malformed CDR, over the byte cap), by input.
        self.undecoded = {'joint_states': 0, 'joint_trajectory': 0, 'tool_wrench': 0}
        self.last: CycleResult | None = None
        self._names_cache: tuple[tuple[str, ...], np.ndarray] | None = None
        self._zero = np.zeros(n)
        self._no_clamp = np.zeros(n, dtype=bool)
        self._clock_s = -math.inf  # the latest now_s seen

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

        Joints are matched by name; extra joints (a positioner) are ignored. An empty
        velocity array means zero velocity, as joint_state_broadcaster allows.
        """
        if now_s < self._clock_s:
            self._clock_went_back(now_s)
        self._clock_s = now_s
        key = tuple(names)
        try:
            if self._names_cache is None or self._names_cache[0] != key:
                self._names_cache = (key, self.robot.index_of(key))
            idx = self._names_cache[1]
            if len(position) != len(key):
                raise InputError(f'{len(position)} positions for {len(key)} names')
            if len(velocity) not in (0, len(key)):
                raise InputError(f'{len(velocity)} velocities for {len(key)} names')
            q = np.asarray(position, dtype=float)[idx]
            qd = np.asarray(velocity, dtype=float)[idx] if len(velocity) else self._zero
            if not (np.isfinite(q).all() and np.isfinite(qd).all()):
                bad = [self.robot.joint_names[i] for i in np.flatnonzero(~(np.isfinite(q) & np.isfinite(qd)))]
                raise InputError(f'non-finite position or velocity for {", ".join(bad)}')
            if not math.isfinite(stamp_s):
                raise InputError('header stamp is not finite')
        except InputError as err:
            self._names_cache = None
            return self._fault('joint_states', f'joint_states rejected: {err}', now_s)
        if stamp_s > now_s + FUTURE_STAMP_S:
            return self._fault('joint_states', f'joint_states rejected: stamp {stamp_s:.6f} s is '
                               f'{stamp_s - now_s:.3f} s ahead of the node clock ({now_s:.6f} s); '
                               'are the clocks synchronised?', now_s)
        if stamp_s < self.state_stamp_s and self.have_state:
            return self._fault('joint_states', f'joint_states rejected: stamp {stamp_s:.6f} s is older '
                               f'than the last one ({self.state_stamp_s:.6f} s)', now_s)
        self.q_meas[:] = q
        self.qd_meas[:] = qd
        self.have_state = True
        # A stamp slightly ahead orders the next ones from the node's time, not its own.
        self.state_stamp_s = min(stamp_s, now_s)
        self.state_arrival_s = now_s
        self._clear('joint_states', now_s)
        if self.pending_trajectory is not None:
            traj, came_s = self.pending_trajectory
            self.pending_trajectory = None
            self.refused_on_activation = self._activate(traj, came_s)
        return None

    def input_rejected(self, name: str, reason: str, now_s: float) -> str:
        """A message on input `name` ('joint_states', 'joint_trajectory', 'tool_wrench') refused
        before it was decoded (malformed, or over the byte cap): counted and recorded as
        rejected, for the input validation diagnostic."""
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

    def trajectory_request(self, now_s: float) -> TrajectoryRequest:
        """What preparing a trajectory received at now_s (s) needs of the pipeline's state.

        The node takes it when the message comes and prepares the trajectory in another
        thread (prepare_trajectory(), which reads nothing else that changes), so that a big
        one does not stall the control loop; install_trajectory() then makes it active.
        """
        if now_s < self._clock_s:
            self._clock_went_back(now_s)
        self._clock_s = now_s
        return TrajectoryRequest(now_s, self._current_state() if self.have_state else None)

    def prepare_trajectory(self, request: TrajectoryRequest, traj: JointTrajectoryData) -> PreparedTrajectory:
        """Validate the trajectory and compute its splines; changes nothing (any thread)."""
        try:
            if request.state is None:
                # Where the arm is, and so where the trajectory starts from, comes with the
                # first joint state: it is made active then, with that state as the state at
                # now_s (as joint_trajectory_controller takes its start state at its first
                # update). Sampled from zeros instead, it commanded the torques of another pose.
                validate(traj, self.sampler.joint_names, request.now_s, max_points=self.sampler.max_points)
                return PreparedTrajectory(request, traj, None, None)
            return PreparedTrajectory(request, traj, self.sampler.prepare(traj, request.now_s, request.state), None)
        except InputError as err:
            return PreparedTrajectory(request, traj, None, f'trajectory rejected: {err}')

    def install_trajectory(self, prepared: PreparedTrajectory, now_s: float) -> str | None:
        """Make a prepared trajectory active (or pending: no joint state when it came); the
        reason if it is rejected. Cheap: the control loop calls it between two cycles."""
        reason = prepared.reason
        if reason is None and prepared.plan is None:
            self.pending_trajectory = (prepared.traj, prepared.request.now_s)
            if not self.have_state:
                return None
            # The first joint state came while it was prepared: it starts from that one.
            self.pending_trajectory = None
            return self._activate(prepared.traj, prepared.request.now_s)
        if reason is None:
            try:
                self.sampler.install(prepared.plan)
            except InputError as err:  # the clock went back, or the pending one became active
                reason = f'trajectory rejected: {err}'
        if reason:
            self.trajectories_rejected += 1
            return self._fault('joint_trajectory', reason, now_s)
        self.trajectories_accepted += 1
        self.faults.pop('joint_trajectory', None)
        return None

    def _activate(self, traj: JointTrajectoryData, now_s: float) -> str | None:
        try:
            self.sampler.set(traj, now_s, self._current_state())
        except InputError as err:
            self.trajectories_rejected += 1
            return self._fault('joint_trajectory', f'trajectory rejected: {err}', now_s)
        self.trajectories_accepted += 1
        self.faults.pop('joint_trajectory', None)
        return None

    def tool_wrench(self, frame_id: str, force_n: Sequence[float], torque_nm: Sequence[float],
                    stamp_s: float, now_s: float) -> str | None:
        """Take the process wrench on the torch; frame_id must be the tool or base link.

        The force is the one the environment exerts on the torch (N), the torque its moment
        about the tool origin (N m), along the axes of frame_id.
        """
        w = np.concatenate([np.asarray(force_n, dtype=float), np.asarray(torque_nm, dtype=float)])
        if frame_id in ('', self.robot.tool_link):
            frame = 'tool'
        elif frame_id == self.robot.base_link:
            frame = 'base'
        else:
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

    def _wrench_now(self, now_s: float) -> tuple[np.ndarray | None, str]:
        timeout = self.config.wrench_timeout_s
        if self.wrench_arrival_s == -math.inf:
            return None, 'tool'
        age = max(now_s - self.wrench_stamp_s, now_s - self.wrench_arrival_s)
        if timeout > 0 and age > timeout:
            if 'tool_wrench' not in self.faults:
                self._fault('tool_wrench', f'tool_wrench stale ({age:.3f} s old > {timeout:g} s): '
                            'treated as zero', now_s)
            return None, 'tool'
        return self.wrench, self.wrench_frame

    def cycle(self, now_s: float) -> CycleResult:
        """One control cycle at time now_s (s): command(), then check()."""
        result = self.command(now_s)
        self.check(result, now_s)
        return result

    def check(self, result: CycleResult, now_s: float) -> list:
        """The jump detector's look at the cycle command() computed; its new events.

        Apart from command() so that the node can put the effort command on the wire first:
        nothing here changes the torques, and the detector is half a cycle's CPU.
        """
        if result.unchecked:
            result.unchecked = False
            tau = result.tau_rnea_nm if result.tau_rnea_nm is not None else result.terms.tau
            result.events = self.detector.update(now_s, result.q_rad, result.qd_rad_s, result.qdd_rad_s2, tau)
        return result.events

    def command(self, now_s: float) -> CycleResult:
        """The torques of the control cycle at time now_s (s): choose the source, compute,
        clamp. The result is unchecked (see check()) unless nothing was computed."""
        cfg = self.config
        if now_s < self._clock_s:
            self._clock_went_back(now_s)
        self._clock_s = now_s
        self._clear('clock', now_s)
        stale_state = self.joint_state_stale(now_s)
        sample = self.sampler.sample(now_s) if self.sampler.has_trajectory else None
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
            self.faults.pop('freshness', None)
            self.stale_cause = None
            if use_traj:
                q, qd, qdd = sample.q_rad.copy(), sample.qd_rad_s.copy(), sample.qdd_rad_s2.copy()
                source = 'trajectory'
            else:
                q, qd, qdd, source = self.q_meas.copy(), self.qd_meas.copy(), self._zero.copy(), 'measured'
        wrench, frame = self._wrench_now(now_s)
        if source == 'gravity_hold':
            wrench = None
        dyn = self.dynamics
        try:
            tau_rnea = dyn.torque(q, qd, qdd, wrench, frame)
        except InputError:
            # A trajectory sample that overflowed (huge positions over tiny steps).
            tau_rnea, source = None, 'none'

        w = None if wrench is None else wrench.copy()  # self.wrench is refilled by the next message

        def breakdown() -> TorqueTerms:  # the same calls as dyn.terms(), RNEA's torque not redone
            return dyn.terms(q, qd, qdd, w, frame, tau=tau_rnea)

        if tau_rnea is None or not np.all(np.isfinite(tau_rnea)):
            # Never on the wire: a non-finite torque is dropped and reported.
            self.nonfinite_count += 1
            self._fault('output', 'computed torque not finite: command withheld', now_s)
            result = CycleResult(False, source, self._zero.copy(), q, qd, qdd,
                                 breakdown if tau_rnea is not None else None, self._no_clamp)
            self.last = result
            return result
        self._clear('output', now_s)
        limits = cfg.effort_limits_nm
        tau = tau_rnea
        clamped = np.abs(tau) > limits
        if clamped.any():
            self.clamp_count += 1
            if cfg.clamp_efforts:
                tau = np.clip(tau, -limits, limits)
        result = CycleResult(True, source, tau, q, qd, qdd, breakdown, clamped, unchecked=source != 'gravity_hold',
                             tau_rnea_nm=tau_rnea)
        self.last = result
        return result

    # -- diagnostics ----------------------------------------------------------------------

    def statuses(self, node_name: str, now_s: float, hardware_id: str = '') -> list[diagnostics.Status]:
        """The full status set but loop timing (which the node measures on the wall clock)."""
        out = diagnostics.detector_statuses(self.detector, node_name, now_s, hardware_id=hardware_id)
        ages = {'joint_states': self.joint_state_age_s(now_s) if self.have_state else None,
                'tool_wrench': (now_s - self.wrench_arrival_s) if self.wrench_arrival_s > -math.inf else None}
        fresh = diagnostics.input_freshness_status(
            node_name, {'joint_states': ages['joint_states']},
            self.config.joint_state_timeout_s or math.inf, hardware_id=hardware_id)
        if ages['tool_wrench'] is not None:
            fresh.values.append(('tool_wrench.age_s', f'{ages["tool_wrench"]:.6g}'))
        if self.stale:
            fresh.level = diagnostics.ERROR
            fresh.message = self.faults['freshness'].reason + (
                '; holding gravity compensation at the last measured position'
                if self.config.stale_behavior == 'gravity_hold' and self.have_state else '; not commanding')
        out.append(fresh)
        rejected = [f for k, f in self.faults.items() if k != 'freshness']
        level = diagnostics.OK
        if rejected:
            level = diagnostics.ERROR if any(f.input in ('joint_trajectory', 'output') for f in rejected) \
                else diagnostics.WARN
        out.append(diagnostics.Status(
            level, f'{node_name}: input validation',
            '; '.join(f.reason for f in rejected) if rejected else 'inputs valid', hardware_id,
            [('trajectories_accepted', str(self.trajectories_accepted)),
             ('trajectories_rejected', str(self.trajectories_rejected)),
             ('nonfinite_torques_withheld', str(self.nonfinite_count)),
             *[(f'{k}_rejected', str(v)) for k, v in self.rejected.items()],
             *[(f'{k}_undecoded', str(v)) for k, v in self.undecoded.items()],
             *[(f'{f.input}.last_problem_t_s', f'{f.t_s:.6f}') for f in rejected]]))
        clamped = self.last is not None and bool(self.last.clamped.any())
        out.append(diagnostics.Status(
            diagnostics.WARN if clamped else diagnostics.OK, f'{node_name}: effort limits',
            (('clamped' if self.config.clamp_efforts else 'beyond limits, not clamped') + ': ' + ', '.join(
                j for j, c in zip(self.robot.joint_names, self.last.clamped) if c)) if clamped else 'within effort limits',
            hardware_id, [('cycles_beyond_limits', str(self.clamp_count)),
                          *[(f'limit_nm.{j}', f'{v:g}') for j, v in zip(self.robot.joint_names, self.config.effort_limits_nm)]]))
        return out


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

    def set_period(self, period_s: float, now_s: float) -> None:
        """A new period (s), in force from now: the next full set within period_s."""
        self.period_s = period_s
        if self.next_s is not None:
            self.next_s = min(self.next_s, now_s + period_s)

    def due(self, pipeline: TorquePipeline, result: CycleResult, now_s: float, node_name: str,
            hardware_id: str = '') -> tuple[list[diagnostics.Status], bool] | None:
        """(statuses, periodic) to publish after this cycle, or None."""
        clamped = bool(result.clamped.any())
        clamp_started = clamped and not self._was_clamped
        self._was_clamped = clamped
        if self.next_s is None or now_s < self.next_s - self.period_s:
            self.next_s = now_s + self.period_s  # first cycle, or the clock jumped back (bag loop)
        if now_s >= self.next_s:
            self.next_s += self.period_s * max(1, math.floor((now_s - self.next_s) / self.period_s) + 1)
            return pipeline.statuses(node_name, now_s, hardware_id), True
        if result.events or clamp_started:
            statuses = pipeline.statuses(node_name, now_s, hardware_id)
            return [s for s in statuses if s.level != diagnostics.OK], False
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
