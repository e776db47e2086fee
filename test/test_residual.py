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
    assert level == 2 and message.startswith('contact at t=') and 'at the tool' in message
    assert keys['contact.count'] == '1' and keys['last.ended_s'] == 'ongoing'
    force = np.array([float(x) for x in keys['last.force_base_n'].split()])
    assert force[2] < 0  # pushing down on the tool, as applied
    # a NaN effort is skipped, counted, and restarts the integral (no false residual from it)
    bad = tau[-1:].copy()
    bad[0, 2] = np.nan
    assert sup.update(t[-1:] + 0.001, q[-1:], qd[-1:], bad) == [] and sup.without_effort == 2
    np.testing.assert_allclose(force, w[:3], atol=0.05 * 900.0)  # the peak's wrench, not the alarm's
