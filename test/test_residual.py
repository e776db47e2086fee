"""The momentum observer and the contact check (issue 17), on synthetic motions with known
external forces: pure logic, no ROS."""

from __future__ import annotations

import numpy as np
import pytest

from rv12l_dynamics.engine import residual as rs
from rv12l_dynamics.errors import InputError
from rv12l_dynamics.robot.dynamics import InverseDynamics, WrenchFrame
from rv12l_dynamics.robot.model import RobotModel
from rv12l_dynamics.robot.payload import Payload

RATE_HZ = 1000.0


@pytest.fixture(scope='module')
def robot() -> RobotModel:
    return RobotModel.default()


def motion(duration_s: float, seed: int = 0, rate_hz: float = RATE_HZ):
    """A smooth multi-sine motion of every joint: t (s), q (rad), qd (rad/s), qdd (rad/s^2)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    q0 = np.array([0.1, -0.3, 0.4, 0.2, 0.6, -0.2])
    amp = rng.uniform(0.1, 0.3, (3, 6))
    w = rng.uniform(0.5, 2.0, (3, 6))
    ph = rng.uniform(0, 2 * np.pi, (3, 6))
    arg = w[None] * t[:, None, None] + ph[None]
    q = q0 + (amp * np.sin(arg)).sum(axis=1)
    qd = (amp * w * np.cos(arg)).sum(axis=1)
    qdd = (-amp * w ** 2 * np.sin(arg)).sum(axis=1)
    return t, q, qd, qdd


def efforts(robot: RobotModel, q, qd, qdd, wrench_of_t=None, t=None) -> np.ndarray:
    """The drives' torques of `robot` along the motion, a wrench (base axes) on the tool."""
    dyn = InverseDynamics(robot)
    out = np.empty_like(q)
    for k in range(len(q)):
        w = None if wrench_of_t is None else wrench_of_t(t[k])
        out[k] = dyn.torque(q[k], qd[k], qdd[k], w, WrenchFrame.BASE)
    return out


def step_wrench(t0_s: float, wrench):
    w = np.asarray(wrench, dtype=float)
    return lambda t: w if t >= t0_s else None


def test_the_residual_is_zero_without_an_external_torque_and_follows_one(robot):
    t, q, qd, qdd = motion(2.0)
    applied = np.array([0.0, 150.0, -200.0, 0.0, 0.0, 0.0])
    tau = efforts(robot, q, qd, qdd, step_wrench(1.0, applied), t)
    obs = rs.MomentumObserver(robot).observe(rs.ObserverState(), t, q, qd, tau)
    before = obs.r_nm[t < 1.0]
    # The rectangle rule on exact data leaves an error of order dt * d(tau)/dt: small.
    assert np.max(np.abs(before)) < 0.5
    dyn = InverseDynamics(robot)
    k = np.searchsorted(t, 1.0 + 10.0 / rs.DEFAULT_GAIN_PER_S)  # ten time constants later
    expected = dyn.tool_jacobian(q[k], WrenchFrame.BASE).T @ applied
    np.testing.assert_allclose(obs.r_nm[k], expected, atol=0.02 * np.max(np.abs(expected)))


def test_a_batch_of_n_equals_n_batches_of_one(robot):
    t, q, qd, qdd = motion(0.3)
    tau = efforts(robot, q, qd, qdd, step_wrench(0.1, [30.0, 0, 0, 0, 0, 0]), t)
    observer = rs.MomentumObserver(robot)
    whole = observer.observe(rs.ObserverState(), t, q, qd, tau)
    state, rows = rs.ObserverState(), []
    for k in range(len(t)):
        one = observer.observe(state, t[k:k + 1], q[k:k + 1], qd[k:k + 1], tau[k:k + 1])
        state = one.state
        rows.append(one.r_nm[0])
    np.testing.assert_array_equal(np.array(rows), whole.r_nm)
    assert state.t_s == whole.state.t_s and state.restarts == whole.state.restarts == 1


def test_a_gap_restarts_the_observer_instead_of_integrating_across_it(robot):
    t, q, qd, qdd = motion(1.0)
    tau = efforts(robot, q, qd, qdd)
    keep = (t < 0.4) | (t >= 0.6)  # 200 ms without joint_states
    obs = rs.MomentumObserver(robot).observe(rs.ObserverState(), t[keep], q[keep], qd[keep], tau[keep])
    assert obs.state.restarts == 2
    assert np.max(np.abs(obs.r_nm)) < 0.5


def contact_case(robot, noise_nm=0.0, force_n=(0.0, 0.0, -300.0), seed=1, model_robot=None):
    t, q, qd, qdd = motion(2.0, seed=seed)
    applied = np.array([*force_n, 0.0, 0.0, 0.0])
    tau = efforts(robot, q, qd, qdd, step_wrench(1.0, applied), t)
    tau = tau + np.random.default_rng(seed).normal(0.0, noise_nm, tau.shape)
    observer = rs.MomentumObserver(model_robot or robot)
    return t, q, applied, observer.observe(rs.ObserverState(), t, q, qd, tau)


def test_a_contact_is_detected_within_20_ms_with_no_alarm_before_it(robot):
    t, q, applied, obs = contact_case(robot, noise_nm=1.0)
    k1 = np.searchsorted(t, 1.0 + 0.2)
    settled = np.abs(obs.r_nm[k1])
    # Thresholds a third of the settled residual on the joints it reaches (the case: a
    # force that makes a residual three times its threshold), and far above the noise elsewhere.
    thr = np.maximum(settled / 3.0, 5.0)
    check = rs.ContactCheck(robot, thr)
    started, ended, state = check.check(rs.ContactState(), obs, q)
    assert len(started) == 1 and state.count == 1 and not ended
    c = started[0]
    assert c.onset_s >= 1.0, 'an alarm before the contact'
    assert c.detected_s - 1.0 <= 0.020
    assert c.latency_s >= rs.DEFAULT_HOLD_S - 1e-9
    assert set(c.joints) <= set(robot.joint_names) and c.joints
    assert state.active.onset_s == c.onset_s and state.active.detected_s == c.detected_s


def test_the_estimated_wrench_is_the_applied_one_once_the_residual_settles(robot):
    t, q, applied, obs = contact_case(robot, noise_nm=0.5, force_n=(120.0, -80.0, -250.0))
    check = rs.ContactCheck(robot, 5.0)
    k = np.searchsorted(t, 1.3)
    wrench, tool = check.explain(q[k], obs.r_nm[k])
    np.testing.assert_allclose(wrench[:3], applied[:3], atol=0.03 * np.linalg.norm(applied))
    pose = robot.pin_model  # the tool position comes from the model's forward kinematics
    assert pose is not None and np.all(np.isfinite(tool)) and 0.2 < np.linalg.norm(tool) < 3.0


def test_a_model_that_differs_gives_no_alarm_at_thresholds_above_its_spread(robot):
    """The node's model differs from the robot's (a payload 20 % heavier, as a torch change or an
    identified model would): thresholds from the spread of a motion without contact hold on
    another motion without contact."""
    true = robot.with_payload(Payload(mass_kg=14.4, com_m=(0.0, 0.01, 0.11), inertia_kgm2=(0.07, 0.07, 0.035)))
    t, q, qd, qdd = motion(3.0, seed=3)
    obs = rs.MomentumObserver(robot).observe(rs.ObserverState(), t, q, qd,
                                              efforts(true, q, qd, qdd) + np.random.default_rng(3).normal(0, 1.0, q.shape))
    spread = np.max(np.abs(obs.r_nm), axis=0)
    check = rs.ContactCheck(robot, 1.5 * spread + 1.0)
    t2, q2, qd2, qdd2 = motion(3.0, seed=4)
    obs2 = rs.MomentumObserver(robot).observe(rs.ObserverState(), t2, q2, qd2,
                                               efforts(true, q2, qd2, qdd2) + np.random.default_rng(4).normal(0, 1.0, q2.shape))
    started, _, _ = check.check(rs.ContactState(), obs2, q2)
    assert started == []
    # and the same check still catches a torch crash on that model
    _, q3, _, obs3 = contact_case(true, noise_nm=1.0, force_n=(0.0, 0.0, -600.0), seed=4, model_robot=robot)
    started3, _, _ = check.check(rs.ContactState(), obs3, q3)
    assert len(started3) == 1 and started3[0].onset_s >= 1.0


def test_a_contact_ends_below_the_hysteresis_and_a_second_one_counts(robot):
    t, q, qd, qdd = motion(3.0, seed=5)
    w = np.array([0.0, 0.0, -400.0, 0.0, 0.0, 0.0])
    tau = efforts(robot, q, qd, qdd, lambda s: w if (0.5 <= s < 1.0 or 2.0 <= s < 2.5) else None, t)
    obs = rs.MomentumObserver(robot).observe(rs.ObserverState(), t, q, qd, tau)
    check = rs.ContactCheck(robot, 10.0)
    # in two batches split inside the first contact: the carried state joins them
    cut = np.searchsorted(t, 0.52)
    a = rs.Observed(obs.t_s[:cut], obs.r_nm[:cut], obs.state)
    b = rs.Observed(obs.t_s[cut:], obs.r_nm[cut:], obs.state)
    s1, e1, st = check.check(rs.ContactState(), a, q[:cut])
    s2, e2, st = check.check(st, b, q[cut:])
    starts = s1 + s2
    ends = e1 + e2
    assert [round(c.onset_s, 1) for c in starts] == [0.5, 2.0]
    assert len(ends) == 2 and all(e.ended_s > e.detected_s for e in ends) and st.count == 2


@pytest.mark.parametrize('bad', [0.0, -1.0, float('nan')])
def test_bad_gains_and_thresholds_are_one_line(robot, bad):
    with pytest.raises(InputError, match='gain'):
        rs.MomentumObserver(robot, gain_per_s=bad)
    with pytest.raises(InputError, match='threshold'):
        rs.ContactCheck(robot, bad)


def test_the_supervisor_says_when_it_cannot_supervise_and_reports_a_contact(robot):
    sup = rs.ContactSupervisor(robot)
    np.testing.assert_allclose(sup.threshold_nm, rs.DEFAULT_THRESHOLD_FRACTION * robot.limits.effort_nm)
    t, q, qd, qdd = motion(0.05)
    sup.update(t[:1], q[:1], qd[:1], None)
    level, message, _ = sup.status_fields(0.0)
    assert level == 0 and 'not supervised' in message and sup.without_effort == 1
    t, q, qd, qdd = motion(2.0, seed=7)
    w = np.array([0.0, 0.0, -900.0, 0.0, 0.0, 0.0])
    tau = efforts(robot, q, qd, qdd, step_wrench(1.0, w), t)
    started = []
    for k in range(len(t)):  # one joint_states message at a time, as the node feeds it
        started += sup.update(t[k:k + 1], q[k:k + 1], qd[k:k + 1], tau[k:k + 1])
    assert len(started) == 1 and 1.0 <= started[0].onset_s
    level, message, values = sup.status_fields(float(t[-1]))
    keys = dict(values)
    assert level == 2 and message.startswith('contact at t0+') and 'at the tool' in message
    assert keys['contact.count'] == '1' and keys['last.ended_since_start_s'] == 'ongoing'
    force = np.array([float(x) for x in keys['last.force_base_n'].split()])
    assert force[2] < 0  # pushing down on the tool, as applied
    # a NaN effort is skipped, counted, and restarts the integral (no false residual from it)
    bad = tau[-1:].copy()
    bad[0, 2] = np.nan
    assert sup.update(t[-1:] + 0.001, q[-1:], qd[-1:], bad) == [] and sup.bad_efforts == 1
    np.testing.assert_allclose(force, w[:3], atol=0.05 * 900.0)  # the peak's wrench, not the alarm's


def test_a_measured_step_no_drive_could_make_restarts_the_observer_instead_of_alarming(robot):
    """A branch flip in recorded data (joint_3 0.8 rad in one sample, the efforts those of the
    states as recorded) implies a step of momentum no drive made: not a contact."""
    t, q, qd, qdd = motion(1.0, seed=8)
    q = q.copy()
    q[500:, 2] += 0.8
    tau = efforts(robot, q, qd, qdd)
    obs = rs.MomentumObserver(robot).observe(rs.ObserverState(), t, q, qd, tau)
    assert obs.state.restarts == 2
    check = rs.ContactCheck(robot, 0.15 * robot.limits.effort_nm)
    assert check.check(rs.ContactState(), obs, q)[0] == []
    assert np.max(np.abs(obs.r_nm)) < 1.0


def feed(sup, t, q, qd, tau, block=1):
    started, ended = [], []
    for a in range(0, len(t), block):
        started += sup.update(t[a:a + block], q[a:a + block], qd[a:a + block], tau[a:a + block])
    return started


@pytest.mark.parametrize('rate_hz, gain', [(20.0, 50.0), (100.0, 1000.0), (250.0, 1000.0)])
def test_the_observer_is_stable_at_any_gain_and_rate(robot, rate_hz, gain):
    """Explicit Euler diverges once K dt > 2; the implicit update does not (review: 20 Hz
    joint_states at the default gain gave a residual of 7e14 N m and a false contact)."""
    t, q, qd, qdd = motion(3.0, seed=9, rate_hz=rate_hz)
    tau = efforts(robot, q, qd, qdd) + np.random.default_rng(9).normal(0, 0.1, q.shape)
    sup = rs.ContactSupervisor(robot, gain_per_s=gain)
    assert feed(sup, t, q, qd, tau) == []
    assert np.all(np.abs(sup.residual_nm) < 0.05 * robot.limits.effort_nm)


def fast_motion(seconds: float, rate_hz: float = 500.0):
    """motion() three times faster: joints near their speed limits."""
    t, q, qd, qdd = motion(3.0 * seconds, seed=10, rate_hz=rate_hz / 3.0)
    return t / 3.0, q, 3.0 * qd, 9.0 * qdd


@pytest.mark.parametrize('gap_s', [0.03, 0.045, 0.06, 0.09])
def test_a_dropped_burst_of_joint_states_in_fast_motion_is_no_contact(robot, gap_s):
    t, q, qd, qdd = fast_motion(1.5)
    assert np.max(np.abs(qd) / robot.limits.velocity_rad_s) > 0.6
    tau = efforts(robot, q, qd, qdd)
    keep = (t < 0.5) | (t >= 0.5 + gap_s)
    sup = rs.ContactSupervisor(robot)
    assert feed(sup, t[keep], q[keep], qd[keep], tau[keep]) == []


def test_repeated_stamps_are_skipped_and_a_push_is_found_once(robot):
    """500 Hz messages with stamps of 10 ms resolution (review: 22 contacts in 1.5 s, the
    alarm toggling)."""
    t, q, qd, qdd = motion(2.0, seed=11, rate_hz=500.0)
    push = np.array([0.0, 0.0, -1000.0, 0.0, 0.0, 0.0])
    tau = efforts(robot, q, qd, qdd, step_wrench(1.0, push), t)
    coarse = np.floor(t / 0.01) * 0.01
    sup = rs.ContactSupervisor(robot)
    started = feed(sup, coarse, q, qd, tau)
    assert len(started) == 1 and started[0].onset_s >= 1.0
    assert sup.observer_state.same_stamp > 0.7 * len(t)
    assert sup.contact_state.active is not None  # the push is still on


def test_stamps_that_never_advance_say_the_residual_is_not_supervised(robot):
    t, q, qd, qdd = motion(0.5, seed=12)
    sup = rs.ContactSupervisor(robot)
    feed(sup, np.full(len(t), 5.0), q, qd, efforts(robot, q, qd, qdd))
    level, message, values = sup.status_fields(5.0)
    assert level == 1 and 'not supervised' in message and 'stamps do not advance' in message


def test_slow_joint_states_say_the_residual_is_not_supervised(robot):
    t, q, qd, qdd = motion(3.0, seed=12, rate_hz=5.0)
    sup = rs.ContactSupervisor(robot)
    feed(sup, t, q, qd, efforts(robot, q, qd, qdd))
    level, message, _ = sup.status_fields(3.0)
    assert level == 1 and 'more than 50 ms apart' in message


def test_a_gap_during_a_contact_neither_ends_it_nor_counts_it_twice(robot):
    t, q, qd, qdd = motion(2.0, seed=13)
    push = np.array([0.0, 0.0, -1000.0, 0.0, 0.0, 0.0])
    tau = efforts(robot, q, qd, qdd, step_wrench(0.5, push), t)
    keep = (t < 1.0) | (t >= 1.12)  # 120 ms without joint_states, the torch still pressed
    sup = rs.ContactSupervisor(robot)
    started = feed(sup, t[keep], q[keep], qd[keep], tau[keep])
    assert len(started) == 1 and sup.contact_state.count == 1
    assert sup.contact_state.active is not None and sup.last.ended_s is None


@pytest.mark.parametrize('value', [1e300, 1.7e308, float('inf')])
def test_absurd_efforts_are_a_driver_fault_not_a_contact(robot, value):
    t, q, qd, qdd = motion(1.0, seed=14)
    tau = efforts(robot, q, qd, qdd)
    tau[300:320, 1] = value
    sup = rs.ContactSupervisor(robot)
    assert feed(sup, t, q, qd, tau) == []
    assert sup.bad_efforts == 20
    level, message, values = sup.status_fields(1.0)
    assert level == 0 and dict(values)['samples.bad_effort'] == '20'


def test_a_measured_process_wrench_is_no_contact_and_an_unmeasured_force_still_is(robot):
    """Review (issue 17): the residual did not subtract the measured tool_wrench, so a welding
    process force the node compensates (the drives push against it) was reported as a contact."""
    t, q, qd, qdd = motion(2.0, seed=3)
    process = np.array([0.0, 0.0, -900.0, 0.0, 0.0, 0.0])  # base axes, on the tool from 1 s
    tau = efforts(robot, q, qd, qdd, step_wrench(1.0, process), t)
    measured = np.where((t >= 1.0)[:, None], process, 0.0)
    told, blind = rs.ContactSupervisor(robot), rs.ContactSupervisor(robot)
    for k in range(len(t)):
        told.update(t[k:k + 1], q[k:k + 1], qd[k:k + 1], tau[k:k + 1], measured[k], WrenchFrame.BASE)
        blind.update(t[k:k + 1], q[k:k + 1], qd[k:k + 1], tau[k:k + 1])
    assert blind.contact_state.count == 1  # the same efforts, the wrench not given: a contact
    assert told.contact_state.count == 0 and told.peak_share < 0.2
    assert dict(told.status_fields(float(t[-1]))[2])['samples.with_process_wrench'] == str(int(np.sum(t >= 1.0)))
    # a contact on top of the process force is still one, its residual the contact's alone
    extra = np.array([200.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    tau2 = efforts(robot, q, qd, qdd, lambda s: process + (extra if s >= 1.5 else 0.0), t)
    sup = rs.ContactSupervisor(robot, threshold_nm=0.03 * robot.limits.effort_nm)
    for k in range(len(t)):
        sup.update(t[k:k + 1], q[k:k + 1], qd[k:k + 1], tau2[k:k + 1], process, 'base')
    assert sup.contact_state.count == 1 and sup.last.onset_s >= 1.5
    expected = InverseDynamics(robot).tool_jacobian(q[-1], WrenchFrame.BASE).T @ extra
    np.testing.assert_allclose(sup.residual_nm, expected, atol=0.02 * np.max(np.abs(expected)))


def test_contact_times_are_given_since_the_start_and_as_utc_not_as_epoch_seconds(robot):
    """Review: the status printed stamps (1.7e9 s) where a reader wants the time since the start
    or a date."""
    t, q, qd, qdd = motion(2.0, seed=7)
    epoch_s = 1_781_000_000.0  # 2026-06-09T10:13:20Z
    tau = efforts(robot, q, qd, qdd, step_wrench(1.0, [0.0, 0.0, -900.0, 0.0, 0.0, 0.0]), t)
    sup = rs.ContactSupervisor(robot)
    for k in range(len(t)):
        sup.update(epoch_s + t[k:k + 1], q[k:k + 1], qd[k:k + 1], tau[k:k + 1])
    level, message, values = sup.status_fields(epoch_s + float(t[-1]))
    keys = dict(values)
    detected = sup.last.detected_s - epoch_s
    assert level == 2 and message.startswith(f'contact at t0+{detected:.3f} s (2026-06-09T10:13:2')
    assert '1781000' not in message and not any('1781000' in v for v in keys.values())
    assert float(keys['last.detected_since_start_s']) == pytest.approx(detected, abs=1e-6)
    assert keys['start_utc'] == '2026-06-09T10:13:20.000000Z'
    assert keys['last.detected_utc'].startswith('2026-06-09T10:13:21.')
