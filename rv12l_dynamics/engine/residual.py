"""Torque-residual supervision: a generalized-momentum observer and the contact check on it.

The drives' measured torque against the model, the way industrial controllers supervise
motion (a torch that hits a fixture shows as torque the model does not explain). From
M(q) qdd + C(q, qd) qd + g(q) = tau + tau_ext and Mdot = C + C^T, the momentum p = M qd
obeys pdot = tau + C^T qd - g + tau_ext, so the residual

    r(t) = K (p(t) - p(t0) - integral_t0^t (tau + C^T qd - g + r) ds)

follows tau_ext through a first-order lag of time constant 1/K (rdot = K (tau_ext - r)) and
needs no acceleration: only the measured positions, velocities and efforts. The external
wrench at the tool that explains r is the least-squares solution of J^T w = r.

A process wrench measured at the tool (the node's tool_wrench: a welding force the process
exerts on purpose) is a known external torque J^T w_process: it goes into the momentum balance
with the efforts, so that r follows only what it does not explain (a contact), not the process.

Everything is ROS-free and batched: `observe` takes N measured samples and the carried
`ObserverState`, and returns the N residuals with the new state; a live node calls it with a
batch of one per joint_states message, replay with a block. Discretised at the samples' own
times (irregular stamps integrated as they came): the trapezoid rule for the model's terms and
implicit Euler for the residual's own feedback, r_k = K / (1 + K dt) (p_k - P_k-1 - dt d_k),
which is stable at any K dt (explicit Euler diverges once K dt > 2: 20 Hz joint_states at the
default K).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
import math

import numpy as np
import pinocchio as pin

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.robot.dynamics import InverseDynamics, WrenchFrame
from rv12l_dynamics.robot.model import RobotModel

DEFAULT_GAIN_PER_S = 50.0
"""Observer gain K (1/s): the residual reaches 1 - 1/e of a torque step in 1/K = 20 ms, and a
torque three times the threshold crosses it after ln(1.5)/K = 8.1 ms."""

DEFAULT_HOLD_S = 0.005
"""A residual must stay beyond its threshold this long (s) to be a contact: a one-sample
spike of effort noise is not one."""

MAX_GAP_S = 0.05
"""A gap between samples longer than this (s) restarts the observer from the next sample: the
integral over a long gap of fast motion would inject a false residual. joint_states slower than
20 Hz are not supervised (the status says so)."""

WARM_UP_TIME_CONSTANTS = 3.0
"""After a restart the residual is not judged for this many time constants 1/K (60 ms at the
default K): it starts at zero and needs that long to reach an external torque already there
(a contact in force through a gap is neither ended nor found again meanwhile)."""

IMPLAUSIBLE_SPEED_FACTOR = 2.0
"""A measured step faster than this many times a joint's URDF speed limit is no motion the
drives made (a branch flip in the data, a driver glitch): the observer restarts after it
instead of reading the momentum it implies as an external torque."""

CLEAR_FRACTION = 0.8
"""A contact ends once every residual is below this share of its threshold (hysteresis)."""


@dataclass(frozen=True)
class ObserverState:
    """What the observer carries from one batch to the next. Start with `ObserverState()`."""

    t_s: float | None = None
    """Time of the last sample (s); None before the first."""
    p_int_nms: np.ndarray | None = None
    """p(t0) + the integral so far (N m s), so that r = K (p - p_int)."""
    r_nm: np.ndarray | None = None
    """Residual at the last sample (N m)."""
    q_rad: np.ndarray | None = None
    """Position at the last sample (rad)."""
    drive_nm: np.ndarray | None = None
    """tau + C^T qd - g at the last sample (N m), for the trapezoid rule."""
    judged_from_s: float = -math.inf
    """Residuals before this time (s) are warming up after a restart: not judged."""
    same_stamp: int = 0
    """Samples skipped because their stamp equalled the one before (coarse clocks)."""
    restarts: int = 0
    """How often the observer restarted (first sample, a gap longer than MAX_GAP_S, a stamp
    that went back, a step faster than IMPLAUSIBLE_SPEED_FACTOR times the speed limits)."""


@dataclass(frozen=True)
class Observed:
    """The residuals of one batch, in the samples' order."""

    t_s: np.ndarray
    r_nm: np.ndarray
    """(N, nq) residual, N m: an estimate of the external joint torque (J^T of the wrench on
    the tool), low-passed with time constant 1/K."""
    state: ObserverState
    valid: np.ndarray | None = None
    """(N,) bool: the residual may be judged (not a restart or its warm-up); None: all."""


class MomentumObserver:
    """The observer for one robot model (identified or nominal), one Pinocchio data of its own.

    Args:
        robot: the model (its payload included).
        gain_per_s: K, one value or one per joint (1/s).
        friction_nm: optional friction model, qd (rad/s) -> joint torques (N m) the drives spend
            on friction; subtracted from the measured effort (an identified model's).
    """

    def __init__(self, robot: RobotModel, gain_per_s: float | np.ndarray = DEFAULT_GAIN_PER_S,
                 friction_nm: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        gain = np.broadcast_to(np.asarray(gain_per_s, dtype=float), (robot.nq,)).copy()
        if not np.all(np.isfinite(gain)) or np.any(gain <= 0):
            raise InputError(f'observer gain must be positive (1/s), got {gain_per_s!r}')
        self.robot = robot
        self.gain_per_s = gain
        self.friction_nm = friction_nm
        self._max_step_rad_per_s = IMPLAUSIBLE_SPEED_FACTOR * robot.limits.velocity_rad_s
        self._model = robot.pin_model
        self._data = self._model.createData()
        # M qd is the RNEA at zero velocity with qd as the acceleration, without gravity.
        self._weightless = pin.Model(self._model)
        self._weightless.gravity = pin.Motion.Zero()
        self._pools = (pin.ModelPool(self._weightless), pin.ModelPool(self._model))

    def _momentum_terms(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """p = M qd (N m s) and C^T qd - g (N m) at N samples ((N, nq) arrays)."""
        m, d, n = self._model, self._data, len(q)
        zero = np.zeros((self.robot.nq, n))
        qt, qdt = np.asfortranarray(q.T), np.asfortranarray(qd.T)
        nq = self.robot.nq
        # (nq, N) out; a batch of one comes back as a vector
        p = np.reshape(pin.rneaInParallel(1, self._pools[0], qt, zero, qdt), (nq, n)).T
        beta = -np.reshape(pin.rneaInParallel(1, self._pools[1], qt, zero, zero), (nq, n)).T
        for k in range(n):
            beta[k] += pin.computeCoriolisMatrix(m, d, q[k], qd[k]).T @ qd[k]
        return p, beta

    def observe(self, state: ObserverState, t_s: np.ndarray, q: np.ndarray, qd: np.ndarray,
                effort_nm: np.ndarray, known_nm: np.ndarray | None = None) -> Observed:
        """Residuals at N measured samples (times s, positions rad, velocities rad/s, efforts
        N m; arrays (N,) and (N, nq) in model joint order), continuing from `state`.

        known_nm: (N, nq) joint torques (N m) of external forces already known (J^T of a
        measured process wrench on the tool): not part of the residual."""
        t_s = np.asarray(t_s, dtype=float).reshape(-1)
        n, nq = len(t_s), self.robot.nq
        q, qd, tau = (np.asarray(a, dtype=float).reshape(n, nq) for a in (q, qd, effort_nm))
        if self.friction_nm is not None:
            tau = tau - np.asarray(self.friction_nm(qd), dtype=float).reshape(n, nq)
        if known_nm is not None:
            tau = tau + np.asarray(known_nm, dtype=float).reshape(n, nq)
        out = np.empty((n, nq))
        valid = np.ones(n, dtype=bool)
        st = state
        t_last, p_int, r, q_last, d_last = st.t_s, st.p_int_nms, st.r_nm, st.q_rad, st.drive_nm
        restarts, judged_from, same = st.restarts, st.judged_from_s, st.same_stamp
        vmax = self._max_step_rad_per_s
        gain = self.gain_per_s
        warm_up_s = WARM_UP_TIME_CONSTANTS / float(np.min(gain))
        p_all, beta_all = self._momentum_terms(q, qd)
        drive = tau + beta_all
        for k in range(n):
            dt = math.inf if t_last is None else t_s[k] - t_last
            if dt == 0.0:
                # The same stamp again (a coarse clock): no time passed, nothing to integrate;
                # the residual is the last one, judged as it was.
                same += 1
                out[k] = r
                valid[k] = t_s[k] >= judged_from
                continue
            if not 0.0 < dt <= MAX_GAP_S or np.any(np.abs(q[k] - q_last) > vmax * dt):
                # First sample, gap, stamp back or a step no drive made: start again from this
                # sample's momentum.
                p_int, r, restarts = p_all[k].copy(), np.zeros(nq), restarts + 1
                judged_from = float(t_s[k]) + warm_up_s
            else:
                step = 0.5 * dt * (drive[k] + d_last)
                r = gain / (1.0 + gain * dt) * (p_all[k] - p_int - step)
                p_int = p_int + step + dt * r
            out[k] = r
            valid[k] = t_s[k] >= judged_from
            t_last, q_last, d_last = float(t_s[k]), q[k], drive[k]
        copy = (lambda a: None if a is None else a.copy())
        return Observed(t_s, out, ObserverState(t_s=t_last, p_int_nms=p_int, r_nm=r, q_rad=copy(q_last),
                                                drive_nm=copy(d_last), judged_from_s=judged_from,
                                                same_stamp=same, restarts=restarts), valid)


@dataclass(frozen=True)
class Contact:
    """One contact: a residual beyond its threshold for at least the hold time."""

    onset_s: float
    """When the first residual crossed its threshold (s, the samples' clock)."""
    detected_s: float
    """When it had stayed beyond for the hold time: the alarm (s)."""
    joints: tuple[str, ...]
    """Joints whose residual was beyond its threshold at detection."""
    residual_nm: np.ndarray
    """Residuals (N m) at the contact's peak so far (at detection, in the `started` list)."""
    threshold_nm: np.ndarray
    wrench_base: np.ndarray
    """Least-squares wrench on the tool (N, N m about the tool origin, base axes) explaining
    residual_nm: positive = what the environment exerts on the tool."""
    tool_position_m: np.ndarray
    """Tool origin at that sample (m, base frame)."""
    ended_s: float | None = None
    """When every residual fell back below CLEAR_FRACTION of its threshold; None while it lasts."""

    @property
    def latency_s(self) -> float:
        return self.detected_s - self.onset_s


@dataclass(frozen=True)
class ContactState:
    """What the contact check carries between batches."""

    over_since_s: float | None = None
    """Start of the current run of samples with a residual beyond its threshold."""
    active: Contact | None = None
    count: int = 0
    """Contacts detected so far."""
    below_since_s: float | None = None
    """Start of the current run of samples below the clearing level, while a contact lasts."""


@dataclass
class ContactCheck:
    """Per-joint thresholds (N m) and a hold time (s) over the observer's residuals."""

    robot: RobotModel
    threshold_nm: np.ndarray
    hold_s: float = DEFAULT_HOLD_S
    _dynamics: InverseDynamics = field(init=False, repr=False)

    def __post_init__(self) -> None:
        thr = np.broadcast_to(np.asarray(self.threshold_nm, dtype=float), (self.robot.nq,)).copy()
        if not np.all(np.isfinite(thr)) or np.any(thr <= 0):
            raise InputError(f'contact thresholds must be positive (N m), got {self.threshold_nm!r}')
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0):
            raise InputError(f'contact hold time must be >= 0 s, got {self.hold_s!r}')
        self.threshold_nm = thr
        self._dynamics = InverseDynamics(self.robot)

    def process_torque(self, q: np.ndarray, wrench: np.ndarray, frame: WrenchFrame | str) -> np.ndarray:
        """J^T w (N m): the joint torques a wrench (N, N m, exerted on the tool, in `frame`'s
        axes) puts on the arm at q (rad), that an observer must not read as a contact."""
        return -self._dynamics.external_torque(q, wrench, frame)

    def explain(self, q: np.ndarray, r_nm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The tool wrench (base axes) whose J^T w is nearest r, and the tool position (m)."""
        jac = self._dynamics.tool_jacobian(q, WrenchFrame.BASE)
        wrench = np.linalg.lstsq(jac.T, r_nm, rcond=None)[0]
        pin.framesForwardKinematics(self._dynamics.model, self._dynamics.data, np.asarray(q, dtype=float))
        data = self._dynamics.data
        base = data.oMf[self.robot.base_frame_id]
        tool = data.oMf[self.robot.tool_frame_id]
        return wrench, base.actInv(tool).translation.copy()

    def check(self, state: ContactState, observed: Observed, q: np.ndarray
              ) -> tuple[list[Contact], list[Contact], ContactState]:
        """Contacts started and contacts ended in a batch of residuals, and the new state; q
        (N, nq) rad are the samples' positions, for the wrench and the tool position."""
        mag = np.abs(observed.r_nm)
        valid = np.ones(len(mag), dtype=bool) if observed.valid is None else observed.valid
        over_joint = mag > self.threshold_nm
        over = over_joint.any(axis=1) & valid
        below = (mag < CLEAR_FRACTION * self.threshold_nm).all(axis=1)
        since, active, count, calm = state.over_since_s, state.active, state.count, state.below_since_s
        started: list[Contact] = []
        ended: list[Contact] = []
        if active is None and since is None and not over.any():
            return started, ended, state  # the quiet batch: nothing can change
        share = (mag / self.threshold_nm).max(axis=1)
        active_share = 0.0 if active is None else float(np.max(np.abs(active.residual_nm) / self.threshold_nm))
        first = 0 if active is not None or since is not None else int(np.argmax(over))
        for k in range(first, len(over)):
            t = float(observed.t_s[k])
            if not valid[k]:  # a restart or its warm-up: a contact in force stays, a run restarts
                since = calm = None
                continue
            if active is not None:
                if below[k]:
                    # Ended once every residual has stayed below for the hold time too: a
                    # residual that dips for a sample does not make the alarm flap.
                    calm = t if calm is None else calm
                    if t - calm >= self.hold_s:
                        ended.append(replace(active, ended_s=calm))
                        active, since, calm = None, None, None
                    continue
                calm = None
                if share[k] > active_share:
                    # The residual still rises towards the external torque (its lag 1/K): the
                    # wrench at the peak explains the contact better than the one at the alarm.
                    wrench, tool = self.explain(q[k], observed.r_nm[k])
                    active = replace(active, residual_nm=observed.r_nm[k].copy(), wrench_base=wrench,
                                     tool_position_m=tool)
                    active_share = share[k]
            elif not over[k]:
                since = None
            else:
                since = t if since is None else since
                if t - since >= self.hold_s:
                    wrench, tool = self.explain(q[k], observed.r_nm[k])
                    names = tuple(n for n, o in zip(self.robot.joint_names, over_joint[k]) if o)
                    active = Contact(since, t, names, observed.r_nm[k].copy(), self.threshold_nm.copy(),
                                     wrench, tool)
                    started.append(active)
                    active_share = share[k]
                    count += 1
        return started, ended, ContactState(since, active, count, calm)


DEFAULT_THRESHOLD_FRACTION = 0.15
"""Without thresholds of its own, a joint's contact threshold is this share of its effort
limit: above what friction and a nominal model's errors usually leave in the residual of a
welding arm at seam speeds, so that the nominal model does not alarm; an identified model's
residual spread (`rv12l identify --validate`) gives tighter ones."""

EFFORT_FAULT_FACTOR = 10.0
"""A measured effort beyond this many times the joint's effort limit (or not finite) is a
driver fault, not a torque: the sample is left out and counted."""

ALARM_HOLD_S = 2.0
"""A contact status stays ERROR this long (s) after the residuals fell back, so that a short
contact is seen on /diagnostics at its 1 s period."""


@dataclass
class ContactSupervisor:
    """Observer + contact check over measured joint states that carry efforts, for the node and
    for replay: feed it each accepted joint state (model joint order), read its status.

    Joint states without efforts (many drivers publish none) leave it idle, and its status says
    that the residual is not supervised.
    """

    robot: RobotModel
    threshold_nm: np.ndarray | None = None
    """Per joint (N m, model order); None: DEFAULT_THRESHOLD_FRACTION of the effort limits."""
    hold_s: float = DEFAULT_HOLD_S
    gain_per_s: float = DEFAULT_GAIN_PER_S
    observer_state: ObserverState = field(default_factory=ObserverState)
    contact_state: ContactState = field(default_factory=ContactState)
    samples: int = 0
    """Joint states with efforts observed."""
    without_effort: int = 0
    """Joint states that came without (or with too few) efforts."""
    last: Contact | None = None
    """The latest contact (active or ended)."""
    peak_share: float = 0.0
    """Largest |residual| / threshold seen since the last status (the margin to an alarm)."""
    bad_efforts: int = 0
    """Samples left out: efforts not finite or beyond EFFORT_FAULT_FACTOR times the limits."""
    window: list = field(default_factory=lambda: [0, 0])
    """[samples, judged samples] since the last status."""
    with_process_wrench: int = 0
    """Samples observed with a measured process wrench taken off the residual."""
    t0_s: float | None = None
    """The start its times are given from (s, the samples' clock): the node's first supervised
    joint_states, a replay's first input; None: set by the first sample."""

    def __post_init__(self) -> None:
        thr = (DEFAULT_THRESHOLD_FRACTION * self.robot.limits.effort_nm if self.threshold_nm is None
               else self.threshold_nm)
        self.check = ContactCheck(self.robot, thr, self.hold_s)
        self.threshold_nm = self.check.threshold_nm
        self.observer = _observer_of(self.robot, self.gain_per_s)

    def update(self, t_s: np.ndarray, q: np.ndarray, qd: np.ndarray, effort_nm: np.ndarray | None,
               wrench: np.ndarray | None = None, frame: WrenchFrame | str = WrenchFrame.TOOL) -> list[Contact]:
        """Observe N samples ((N,) s, (N, nq) rad, rad/s, N m); the contacts that started.

        wrench: the process wrench measured on the tool meanwhile ((6,) or (N, 6), N and N m,
        exerted on the tool, in `frame`'s axes; None: none): taken off the residual, so that a
        welding force is not a contact."""
        if self.t0_s is None:
            self.t0_s = float(np.atleast_1d(t_s)[0])
        if effort_nm is None or np.size(effort_nm) != np.size(q):
            # (A float t_s: the node's one sample a cycle; np.size() of a float costs ~2 us.)
            self.without_effort += 1 if isinstance(t_s, float) else np.size(t_s)
            return []
        t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
        q2, qd2 = np.atleast_2d(q), np.atleast_2d(qd)
        tau = np.atleast_2d(np.asarray(effort_nm, dtype=float))
        known = None
        if wrench is not None and np.any(wrench):
            w = np.broadcast_to(np.asarray(wrench, dtype=float), (len(t_s), 6))
            known = np.array([self.check.process_torque(q2[k], w[k], frame) for k in range(len(t_s))])
        with np.errstate(invalid='ignore'):
            good = (np.abs(tau) <= EFFORT_FAULT_FACTOR * self.robot.limits.effort_nm).all(axis=1)
        if not good.all():
            # A driver's NaN or absurd effort: the sample left out (its position is good); the
            # observer bridges it as a gap.
            self.bad_efforts += int(np.count_nonzero(~good))
            t_s, q2, qd2, tau = t_s[good], q2[good], qd2[good], tau[good]
            known = None if known is None else known[good]
            if not len(t_s):
                return []
        observed = self.observer.observe(self.observer_state, t_s, q2, qd2, tau, known)
        self.observer_state = observed.state
        self.with_process_wrench += 0 if known is None else len(t_s)
        self.samples += len(observed.t_s)
        judged = observed.valid if observed.valid is not None else np.ones(len(t_s), dtype=bool)
        self.window[0] += len(t_s)
        self.window[1] += int(np.count_nonzero(judged))
        if judged.any():
            self.peak_share = max(self.peak_share,
                                  float(np.max(np.abs(observed.r_nm[judged]) / self.threshold_nm)))
        started, ended, self.contact_state = self.check.check(self.contact_state, observed, q2)
        for c in (*started, *ended):
            self.last = c
        return started

    @property
    def residual_nm(self) -> np.ndarray | None:
        return self.observer_state.r_nm

    def status_fields(self, now_s: float) -> tuple[int, str, list[tuple[str, str]]]:
        """(level 0/2, message, KeyValues) of the `contact` status at now_s (the samples' clock)."""
        names = self.robot.joint_names
        values = [('contact.count', str(self.contact_state.count)), ('samples', str(self.samples)),
                  ('hold_s', f'{self.hold_s:g}'), ('gain_per_s', f'{self.gain_per_s:g}')]
        values += [(f'{n}.threshold_nm', f'{t:.6g}') for n, t in zip(names, self.threshold_nm)]
        if self.residual_nm is not None:
            values += [(f'{n}.residual_nm', f'{r:.6g}') for n, r in zip(names, self.residual_nm)]
        st = self.observer_state
        values += [('peak_share_of_threshold', f'{self.peak_share:.3g}'), ('observer.restarts', str(st.restarts)),
                   ('samples.same_stamp', str(st.same_stamp)), ('samples.bad_effort', str(self.bad_efforts)),
                   ('samples.without_effort', str(self.without_effort)),
                   ('samples.with_process_wrench', str(self.with_process_wrench))]
        t0 = self.t0_s if self.t0_s is not None else now_s
        values.append(('start_utc', utc_text(t0)))
        self.peak_share = 0.0
        seen, judged = self.window
        self.window = [0, 0]
        if self.samples == 0:
            return 0, 'torque residual not supervised: joint_states carry no effort', values
        if seen and judged < 0.5 * seen and self.contact_state.active is None:
            why = ('their stamps do not advance' if st.same_stamp >= st.restarts else
                   f'they come more than {MAX_GAP_S * 1e3:g} ms apart or jump')
            return 1, (f'torque residual not supervised: {seen - judged} of the last {seen} joint_states '
                       f'could not be judged ({why})'), values
        c = self.contact_state.active or self.last
        if c is None:
            return 0, 'no contact', values
        # Times since the start (start_utc) and as UTC: a stamp's 1.7e9 s means nothing to a reader.
        values += [('last.onset_since_start_s', f'{c.onset_s - t0:.6f}'),
                   ('last.detected_since_start_s', f'{c.detected_s - t0:.6f}'),
                   ('last.detected_utc', utc_text(c.detected_s)),
                   ('last.latency_s', f'{c.latency_s:.4f}'), ('last.joints', ', '.join(c.joints)),
                   ('last.ended_since_start_s', 'ongoing' if c.ended_s is None else f'{c.ended_s - t0:.6f}')]
        values += [(f'last.{n}.residual_nm', f'{r:.6g}') for n, r in zip(names, c.residual_nm)]
        values += [('last.force_base_n', ' '.join(f'{x:.4g}' for x in c.wrench_base[:3])),
                   ('last.moment_base_nm', ' '.join(f'{x:.4g}' for x in c.wrench_base[3:])),
                   ('last.tool_position_m', ' '.join(f'{x:.4f}' for x in c.tool_position_m))]
        active = c.ended_s is None or now_s - c.ended_s < ALARM_HOLD_S
        line = contact_message(c, names, t0)
        return (2, line, values) if active else (0, f'no contact (last: {line})', values)

    def configure(self, robot: RobotModel | None = None, threshold_nm: np.ndarray | None = None,
                  hold_s: float | None = None) -> None:
        """A run-time change (another payload, tighter thresholds): counts and the last contact
        kept; a new model restarts the observer's integral."""
        if robot is not None and robot is not self.robot:
            self.robot = robot
            self.observer = _observer_of(robot, self.gain_per_s)
            self.observer_state = ObserverState(restarts=self.observer_state.restarts)
        self.hold_s = self.hold_s if hold_s is None else float(hold_s)
        self.check = ContactCheck(self.robot, self.threshold_nm if threshold_nm is None else threshold_nm,
                                  self.hold_s)
        self.threshold_nm = self.check.threshold_nm


def _observer_of(robot: RobotModel, gain_per_s: float) -> MomentumObserver:
    """The observer of a model, its friction (an identified model's robot.friction) taken off
    the measured efforts."""
    friction = getattr(robot, 'friction', None)
    if friction is None:
        return MomentumObserver(robot, gain_per_s)
    from rv12l_dynamics.robot.friction import friction_torque

    coulomb, viscous = friction
    return MomentumObserver(robot, gain_per_s, lambda qd: friction_torque(qd, coulomb, viscous))


def contact_message(c: Contact, joint_names: tuple[str, ...], t0_s: float) -> str:
    """One line for the operator: where, how much, and what force at the tool explains it;
    times as t0+s after the start t0_s (s: the supervisor's t0_s, a replay's first input) and
    as UTC."""
    worst = int(np.argmax(np.abs(c.residual_nm) / c.threshold_nm))
    f = c.wrench_base[:3]
    return (f'contact at {_at(c.detected_s, t0_s)} on {", ".join(c.joints)}: residual {c.residual_nm[worst]:+.1f} N m '
            f'on {joint_names[worst]} (threshold {c.threshold_nm[worst]:.1f}); a force of {np.linalg.norm(f):.0f} N '
            f'({f[0]:+.0f}, {f[1]:+.0f}, {f[2]:+.0f}) at the tool, at ({c.tool_position_m[0]:.3f}, '
            f'{c.tool_position_m[1]:.3f}, {c.tool_position_m[2]:.3f}) m, explains it'
            + ('' if c.ended_s is None else f'; ended at {_at(c.ended_s, t0_s)}'))


def utc_text(t_s: float) -> str:
    """A stamp (s since the Unix epoch, as ROS time is) as ISO 8601 UTC to the microsecond."""
    import datetime

    try:
        at = datetime.datetime.fromtimestamp(t_s, datetime.timezone.utc)
    except (OverflowError, OSError, ValueError):
        return f'{t_s:.6f} s'
    return at.isoformat(timespec='microseconds').replace('+00:00', 'Z')


def _at(t_s: float, t0_s: float) -> str:
    return f't0+{t_s - t0_s:.3f} s ({utc_text(t_s)})'
