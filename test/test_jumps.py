"""The jump detector: each kind of jump found at its sample with its cause, nothing on smooth motion."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.engine.jumps import JumpDetector, JumpKind, JumpThresholds, Severity, detect_all
from rv12l_dynamics.paper import SEAM_Q0_JUMP_DEG, SEAM_Q0_SMOOTH_DEG

# The paper's smooth start of example 3.3.2 (deg): far from limits and singularities.
Q_SMOOTH = np.radians(SEAM_Q0_SMOOTH_DEG)
Q_JUMPY = np.radians(SEAM_Q0_JUMP_DEG)
Q_END = np.radians([-20.0, 30.0, 40.0, 10.0, 40.0, 100.0])


def quintic(q0, q1, duration_s: float, dt_s: float):
    """Rest-to-rest quintic joint motion: t (s), q (rad), qd (rad/s), qdd (rad/s^2)."""
    t = np.arange(0.0, duration_s + dt_s / 2, dt_s)
    s = t / duration_s
    h = np.asarray(q1, float) - np.asarray(q0, float)
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    v = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration_s
    a = (60 * s - 180 * s**2 + 120 * s**3) / duration_s**2
    return t, q0 + np.outer(p, h), np.outer(v, h), np.outer(a, h)


def summary(events):
    return [(e.index, e.kind, e.joint) for e in events]


@pytest.mark.parametrize('dt_s', [0.01, 0.001])
def test_smooth_quintic_with_rnea_torques_reports_nothing(robot, dyn, dt_s):
    t, q, qd, qdd = quintic(Q_SMOOTH, Q_END, 5.0, dt_s)
    tau = dyn.torque_batch(q, qd, qdd)
    assert detect_all(robot, t, q, qd, qdd, tau) == []


def test_position_jump_at_its_sample(robot):
    t, q, qd, qdd = quintic(Q_SMOOTH, Q_END, 2.0, 0.01)
    q[120:, 1] += 0.3  # joint_2 jumps 0.3 rad between samples 119 and 120
    events = detect_all(robot, t, q, qd, qdd)
    assert summary(events) == [(120, JumpKind.POSITION_JUMP, 'joint_2')]
    e = events[0]
    assert e.severity is Severity.ERROR and e.unit == 'rad'
    assert 'joint_2 moved +0.29' in e.cause and 'threshold 0.0360 rad' in e.cause
    # Relative threshold binds at 100 Hz: 1.5 x 2.4 rad/s x 0.01 s.
    assert e.threshold == pytest.approx(0.036)
    assert e.magnitude == pytest.approx(0.3, abs=0.02)


def test_absolute_threshold_binds_on_coarse_sampling(robot):
    """At 5 Hz the relative threshold (1.5 x 2.4 x 0.2 = 0.72 rad) is above the absolute 0.24 rad."""
    t = np.arange(6) * 0.2
    q = np.tile(Q_SMOOTH, (6, 1))
    q[3:, 0] += 0.3
    events = detect_all(robot, t, q)
    assert summary(events) == [(3, JumpKind.POSITION_JUMP, 'joint_1')]
    assert events[0].threshold == pytest.approx(0.24)


def test_a_step_after_a_gap_says_the_gap_not_a_fast_motion(robot):
    """A loop starved for 3.5 s (or a pause in its input) commands a 1.2 rad step at 0.35 rad/s,
    well within the speed limit: the absolute cap flags it (the output did step), and the cause
    says the samples were far apart, so that the stall is looked for. A step too fast for the
    speed limit says nothing of a gap."""
    t = np.array([0.0, 0.001, 0.002, 3.4916, 3.4926])
    q = np.tile(Q_SMOOTH, (5, 1))
    q[3:, 3] -= 1.2217
    events = detect_all(robot, t, q)
    assert summary(events) == [(3, JumpKind.POSITION_JUMP, 'joint_4')]
    e = events[0]
    assert e.severity is Severity.ERROR
    assert 'joint_4 moved -1.2217 rad in 3.4896 s' in e.cause
    assert 'The samples are 3.4896 s apart' in e.cause and 'a stalled loop' in e.cause, e.cause
    from rv12l_dynamics.engine.diagnostics import remedy

    assert 'loop timing' in remedy(e) and 'cannot move that far' not in remedy(e), remedy(e)
    t2 = np.arange(6) * 0.2  # 5 Hz: 0.9 rad in 0.2 s is 4.5 rad/s, beyond 1.5 x joint_1's limit
    q2 = np.tile(Q_SMOOTH, (6, 1))
    q2[3:, 0] += 0.9
    fast = detect_all(robot, t2, q2)
    assert summary(fast) == [(3, JumpKind.POSITION_JUMP, 'joint_1')]
    assert 'apart' not in fast[0].cause, fast[0].cause
    assert 'cannot move that far' in remedy(fast[0])


def test_wrap_around_is_not_a_position_jump(robot):
    t, q, qd, qdd = quintic(Q_SMOOTH, Q_END, 2.0, 0.01)
    q[80:, 5] -= 2 * math.pi  # joint_6 written one turn lower from sample 80 (still within +-360 deg)
    events = detect_all(robot, t, q, qd, qdd)
    assert summary(events) == [(80, JumpKind.WRAP, 'joint_6')]
    assert events[0].severity is Severity.WARN
    assert '-1 x 2 pi' in events[0].cause and 'wrap-around' in events[0].cause


def test_torque_step_and_nothing_else(robot, dyn):
    t, q, qd, qdd = quintic(Q_SMOOTH, Q_END, 2.0, 0.001)
    tau = dyn.torque_batch(q, qd, qdd)
    tau[700:, 2] += 120.0  # joint_3 effort 450 N m: step threshold 90 N m
    events = detect_all(robot, t, q, qd, qdd, tau)
    assert summary(events) == [(700, JumpKind.TORQUE_STEP, 'joint_3')]
    e = events[0]
    assert e.severity is Severity.ERROR and e.unit == 'N m' and e.threshold == pytest.approx(90.0)
    assert 'joint_3 torque stepped +119.9 N m' in e.cause


def test_torque_rate_reported_once_when_it_starts(robot, dyn):
    t, q, qd, qdd = quintic(Q_SMOOTH, Q_END, 2.0, 0.001)
    tau = dyn.torque_batch(q, qd, qdd)
    ramp = np.clip((np.arange(len(t)) - 500) / 4.0, 0.0, 1.0) * 40.0  # 10 N m per ms, 4 samples
    tau[:, 3] += ramp  # joint_4: below the 14 N m step, above the 1400 N m/s rate
    events = detect_all(robot, t, q, qd, qdd, tau)
    assert summary(events) == [(501, JumpKind.TORQUE_RATE, 'joint_4')]
    assert events[0].severity is Severity.WARN and events[0].unit == 'N m/s'


def test_branch_flip_between_two_ik_solutions_of_one_pose(robot):
    """The paper's two start vectors reach the same pose on different branches."""
    t = np.arange(10) * 0.01
    q = np.array([Q_JUMPY] * 5 + [Q_SMOOTH] * 5)
    branches = ['back/up/flip'] * 5 + ['front/up/noflip'] * 5
    events = detect_all(robot, t, q, branches=branches)
    assert summary(events) == [(5, JumpKind.BRANCH_FLIP, None)]
    e = events[0]
    assert e.severity is Severity.ERROR
    assert 'shoulder and wrist flipped' in e.cause and 'joint_1 +3.14' in e.cause
    # The individual joint jumps are inside the branch-flip event, not events of their own.
    assert e.magnitude == pytest.approx(abs(Q_SMOOTH - Q_JUMPY).max())


# config/program_ten_seams.yaml: its home and the start of seam_01, 4.26 s apart by the air
# move; joint_3 passes through the stretched arm (the elbow singularity) on the way.
Q_HOME = np.radians([0.0, 60.0, 60.0, 0.0, 60.0, 0.0])
Q_SEAM_01 = np.radians([47.22, 41.67, -96.18, -2.94, 88.54, -172.23])


def test_a_continuous_pass_through_the_elbow_singularity_is_no_branch_flip_with_labels_or_without(robot):
    """Review: `rv12l program config/program_ten_seams.yaml` warned of a branch_flip at 1.87 s
    (air move to seam_01) that the node, replaying the program's bag, never reports. The
    planner's labels changed front/down -> front/up as joint_3 passed through the stretched arm,
    and detect_all classified every label change; the node reads the labels only where a
    joint steps beyond its speed threshold or joint_5 crosses zero. One rule for both: the
    singularity is reported, the continuous change of label is not."""
    det = JumpDetector(robot)
    t, q, qd, qdd = quintic(Q_HOME, Q_SEAM_01, 4.26, 0.01)
    labels = [det.branch_label(x) for x in q]
    assert labels[0] == 'front/down/noflip' and labels[-1] == 'front/up/noflip'
    with_labels = detect_all(robot, t, q, qd, qdd, branches=labels)
    without = detect_all(robot, t, q, qd, qdd)
    assert [(e.index, e.kind, e.joint, e.severity) for e in with_labels] == \
        [(e.index, e.kind, e.joint, e.severity) for e in without]
    assert JumpKind.BRANCH_FLIP not in {e.kind for e in with_labels}
    assert JumpKind.SINGULARITY in {e.kind for e in with_labels}
    # The node's rule for the same samples sent as a trajectory's points: no step to classify.
    assert det.classify_trajectory(t, q, Q_HOME, -1.0, 0.0) == {}
    # A label change where a joint does jump is still classified, from the given labels.
    t2 = np.arange(10) * 0.01
    q2 = np.array([Q_JUMPY] * 5 + [Q_SMOOTH] * 5)
    events = detect_all(robot, t2, q2, branches=['back/up/flip'] * 5 + ['front/up/noflip'] * 5)
    assert summary(events) == [(5, JumpKind.BRANCH_FLIP, None)]


def _tool_pose(robot, q):
    data = robot.new_data()
    pin.framesForwardKinematics(robot.pin_model, data, q)
    return data.oMf[robot.tool_frame_id].homogeneous.copy()


def test_wrist_flip_seen_from_q_alone(robot):
    q_a = np.array([0.4, 0.6, 0.5, -1.0, 0.3, 0.5])
    q_b = q_a + [0, 0, 0, math.pi, 0, -math.pi]
    q_b[4] = -q_a[4]
    # The other wrist solution of the same tool pose.
    np.testing.assert_allclose(_tool_pose(robot, q_a), _tool_pose(robot, q_b), atol=1e-12)
    t = np.arange(12) * 0.01
    q = np.array([q_a] * 7 + [q_b] * 5)
    events = detect_all(robot, t, q)
    assert summary(events) == [(7, JumpKind.WRIST_FLIP, 'joint_5')]
    e = events[0]
    assert e.severity is Severity.ERROR
    assert 'joint_5 crossed zero' in e.cause and 'joint_4 swung +3.14' in e.cause and 'joint_6 -3.14' in e.cause


def test_wrist_flip_through_the_singularity_over_many_samples(robot):
    """q5 passes 0 slowly while 4 and 6 turn half a turn opposite ways, within speed limits."""
    dt = 0.01
    t = np.arange(0.0, 2.0 + dt / 2, dt)
    u = t / t[-1]
    swing = math.pi * (3 * u**2 - 2 * u**3)  # smoothstep: peak rate 1.5 pi / 2 s = 2.4 rad/s
    q = np.tile([0.4, 0.6, 0.5, -1.0, 0.0, 0.5], (len(t), 1))
    q[:, 4] = 0.2 - 0.6 * u
    q[:, 3] += swing
    q[:, 5] -= swing
    events = detect_all(robot, t, q)
    enter = int(np.argmax(np.abs(q[:, 4]) < math.radians(5.0)))
    flip = int(np.argmax((q[:, 4] < 0) & (swing >= math.pi / 2)))
    assert summary(events) == [(enter, JumpKind.SINGULARITY, 'joint_5'), (flip, JumpKind.WRIST_FLIP, 'joint_5')]
    assert 'wrist singularity' in events[0].cause
    assert events[1].severity is Severity.WARN and f'over {flip} samples' in events[1].cause


def test_joint_limit_approach_and_hit(robot):
    upper = robot.limits.upper_rad[1]
    q_end = Q_SMOOTH.copy()
    q_end[1] = upper + 0.05
    t, q, qd, qdd = quintic(Q_SMOOTH, q_end, 2.0, 0.01)
    events = detect_all(robot, t, q, qd, qdd)
    margin = JumpThresholds.for_robot(robot).limit_margin_rad['joint_2']
    near = int(np.argmax(q[:, 1] > upper - margin))
    past = int(np.argmax(q[:, 1] > upper))
    assert summary(events) == [(near, JumpKind.LIMIT_PROXIMITY, 'joint_2'), (past, JumpKind.JOINT_LIMIT, 'joint_2')]
    assert events[0].severity is Severity.WARN and 'from its upper limit' in events[0].cause
    assert events[1].severity is Severity.ERROR and 'past its upper limit' in events[1].cause


def test_velocity_and_acceleration_spikes_reported_once_each(robot):
    t, q, qd, qdd = quintic(Q_SMOOTH, Q_END, 2.0, 0.01)
    qd[100:110, 0] = 3.0   # joint_1 limit 2.4 rad/s, for ten samples
    qdd[50, 5] = 40.0      # joint_6 derived limit 6.8 / 0.2 = 34 rad/s^2
    events = detect_all(robot, t, q, qd, qdd)
    assert summary(events) == [(50, JumpKind.ACCELERATION, 'joint_6'), (100, JumpKind.VELOCITY, 'joint_1')]
    assert events[0].severity is Severity.WARN and events[1].severity is Severity.ERROR
    assert events[1].threshold == pytest.approx(2.4) and events[1].unit == 'rad/s'


def test_near_but_not_into_the_wrist_singularity_is_quiet(robot):
    """q5 comes down to 6 deg (enter below 5 deg) and back: nothing to report."""
    t = np.arange(0.0, 2.0, 0.01)
    q = np.tile([0.4, 0.6, 0.5, -1.0, 0.0, 0.5], (len(t), 1))
    q[:, 4] = math.radians(6.0) + 0.4 * (1 - np.sin(np.pi * t / 2.0))
    det = JumpDetector(robot)
    events = [e for k in range(len(t)) for e in det.update(t[k], q[k])]
    assert events == []
    assert det.measures['wrist_rad'] == pytest.approx(q[-1, 4])


def test_singularity_hysteresis_does_not_chatter(robot):
    """q5 oscillates between 4.5 and 7 deg: in once, never far enough out to leave."""
    t = np.arange(0.0, 3.0, 0.01)
    q = np.tile([0.4, 0.6, 0.5, -1.0, 0.0, 0.5], (len(t), 1))
    q[:, 4] = np.radians(5.75 + 1.25 * np.cos(2 * np.pi * t))
    det = JumpDetector(robot)
    events = [e for k in range(len(t)) for e in det.update(t[k], q[k])]
    first_in = int(np.argmax(q[:, 4] < math.radians(5.0)))
    assert summary(events) == [(first_in, JumpKind.SINGULARITY, 'joint_5')]
    assert det.states()[JumpKind.SINGULARITY].active == ('wrist',)


@pytest.mark.parametrize('which, joint, q_at', [
    ('elbow', 'joint_3', [0.4, 0.6, 0.0, -1.0, 0.6, 0.5]),           # forearm in line with the upper arm
    ('shoulder', 'joint_1', [0.4, 0.6, -1.2, -1.0, 0.6, 0.5]),       # wrist centre over axis 1
])
def test_arm_singularities(robot, which, joint, q_at):
    q_at = np.array(q_at)
    if which == 'shoulder':
        # Find q2 putting the wrist centre on axis 1 for this q3 (a 1-D root by bisection).
        data = robot.new_data()

        def x_of(q2: float) -> float:
            qq = q_at.copy()
            qq[1] = q2
            pin.forwardKinematics(robot.pin_model, data, qq)
            p = data.oMi[5].translation
            return float(p[0] * math.cos(qq[0]) + p[1] * math.sin(qq[0]))

        lo, hi = -1.0, 0.5
        assert x_of(lo) * x_of(hi) < 0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if x_of(lo) * x_of(mid) > 0 else (lo, mid)
        q_at[1] = lo
    q_from = q_at + [0, 0.3, 0.3 if which == 'elbow' else 0.0, 0, 0, 0]
    t, q, _, _ = quintic(q_from, q_at, 2.0, 0.01)
    det = JumpDetector(robot)
    events = [e for k in range(len(t)) for e in det.update(t[k], q[k])]
    assert [(e.kind, e.joint) for e in events] == [(JumpKind.SINGULARITY, joint)]
    assert f'{which} singularity' in events[0].cause
    assert events[0].magnitude < events[0].threshold
    assert det.states()[JumpKind.SINGULARITY].active[0] == which


def test_non_finite_input_reported_without_poisoning_the_state(robot):
    t, q, qd, qdd = quintic(Q_SMOOTH, Q_END, 1.0, 0.01)
    q[30, 2] = math.nan
    qd[30:33, 0] = math.inf
    det = JumpDetector(robot)
    events = []
    for k in range(len(t)):
        tk = math.nan if k == 60 else t[k]
        events += det.update(tk, q[k], qd[k], qdd[k])
    assert summary(events) == [(30, JumpKind.INVALID_INPUT, 'joint_3'), (30, JumpKind.INVALID_INPUT, 'joint_1'),
                               (60, JumpKind.INVALID_INPUT, None)]
    assert all(e.severity is Severity.ERROR for e in events)
    assert 'q is not finite for joint_3' in events[0].cause
    assert 'sample time nan' in events[2].cause
    assert det.states()[JumpKind.INVALID_INPUT].active == ()
    # The same time twice: the second sample is refused, the next good one is fine.
    assert [e.kind for e in det.update(t[-1], q[-1])] == [JumpKind.INVALID_INPUT]
    assert det.update(t[-1] + 0.01, q[-1]) == []


def test_wrong_length_raises(robot):
    with pytest.raises(InputError, match='q must have 6 values'):
        JumpDetector(robot).update(0.0, [0.0] * 5)


def test_history_is_bounded_and_states_count(robot):
    det = JumpDetector(robot, history=3)
    q = Q_SMOOTH.copy()
    for k in range(10):
        q[0] += 0.3 * (-1) ** k
        det.update(0.01 * k, q)
    assert len(det.history) == 3
    state = det.states()[JumpKind.POSITION_JUMP]
    assert state.count == 9 and state.last.index == 9


def test_detect_all_runs_the_same_code_as_update(robot, dyn):
    t, q, qd, qdd = quintic(Q_SMOOTH, Q_END, 1.0, 0.01)
    tau = dyn.torque_batch(q, qd, qdd)
    q[40:, 0] += 0.5
    tau[60:, 1] += 500.0
    det = JumpDetector(robot)
    one_by_one = [e for k in range(len(t)) for e in det.update(t[k], q[k], qd[k], qdd[k], tau[k])]
    assert detect_all(robot, t, q, qd, qdd, tau) == one_by_one
    assert summary(one_by_one) == [(40, JumpKind.POSITION_JUMP, 'joint_1'), (60, JumpKind.TORQUE_STEP, 'joint_2')]


def test_thresholds_defaults_from_the_urdf(robot):
    th = JumpThresholds.for_robot(robot)
    assert th.velocity_rad_s['joint_4'] == 4.6
    assert th.position_jump_rad['joint_1'] == pytest.approx(0.24)
    assert th.acceleration_rad_s2['joint_1'] == 12.0
    assert th.torque_step_nm['joint_2'] == 240.0
    assert th.torque_rate_nm_s['joint_6'] == 700.0
    assert th.limit_margin_rad['joint_5'] == pytest.approx(0.02 * 2 * math.radians(123))
    assert th.shoulder_enter_m == pytest.approx(0.05 * (0.703 + 0.608))
    params = th.as_parameters()
    assert params['torque_step_nm.joint_3'] == 90.0 and params['position_jump_factor'] == 1.5
    assert 'Unit: N m' in JumpThresholds.describe('torque_step_nm.joint_3')


def test_thresholds_update_and_validation(robot):
    th = JumpThresholds.for_robot(robot)
    th2 = th.updated({'torque_step_nm.joint_2': 150, 'position_jump_factor': 2.0})
    assert th2.torque_step_nm['joint_2'] == 150.0 and th2.torque_step_nm['joint_1'] == 120.0
    assert th2.position_jump_factor == 2.0
    assert set(th.replace(velocity_rad_s=1.0).velocity_rad_s.values()) == {1.0}
    assert th == JumpThresholds.from_mapping(robot, {})
    with pytest.raises(InputError, match='torque_step_nm.joint_2 must be positive and finite'):
        th.updated({'torque_step_nm.joint_2': -1})
    with pytest.raises(InputError, match='must be positive and finite'):
        th.replace(position_jump_factor=math.inf)
    with pytest.raises(InputError, match="unknown joint 'joint_7'"):
        th.updated({'velocity_rad_s.joint_7': 1.0})
    with pytest.raises(InputError, match="unknown jump threshold 'speed'"):
        th.updated({'speed': 1.0})
    with pytest.raises(InputError, match='wrist_leave_rad .* must be greater than wrist_enter_rad'):
        th.replace(wrist_enter_rad=0.2)
    with pytest.raises(InputError, match='must be a number'):
        th.replace(hysteresis_fraction='lots')


def test_new_thresholds_take_effect_on_the_next_sample(robot):
    det = JumpDetector(robot)
    q = Q_SMOOTH.copy()
    det.update(0.0, q)
    det.set_thresholds(det.thresholds.replace(position_jump_factor=10.0))
    q[0] += 0.2  # 0.2 rad in 10 ms: under 10 x 2.4 x 0.01 = 0.24 rad
    assert det.update(0.01, q) == []
    other = JumpThresholds.for_robot(robot).replace()
    with pytest.raises(InputError, match='jump thresholds are for joints'):
        det.set_thresholds(type(other)(**{**{f: getattr(other, f) for f in other.__dataclass_fields__},
                                          'velocity_rad_s': {'a': 1.0}, 'position_jump_rad': {'a': 1.0},
                                          'acceleration_rad_s2': {'a': 1.0}, 'torque_step_nm': {'a': 1.0},
                                          'torque_rate_nm_s': {'a': 1.0}, 'limit_margin_rad': {'a': 1.0}}))


def test_paper_seam_smooth_branch_has_no_jumps(robot):
    """Example 3.3.2 planned by planning.py: the smooth start stays on its branch; the other jumps."""
    planning = pytest.importorskip('rv12l_dynamics.planning.planner')
    seam = ((0.5, 0.4, 1.7), (30, 50, 60), (0.3, -0.7, 1.9), (20, -30, 50), 5.0, 0.01)
    bad = {JumpKind.POSITION_JUMP, JumpKind.BRANCH_FLIP, JumpKind.TORQUE_STEP}
    smooth = planning.plan_seam(robot, *seam, q_start_deg=np.degrees(Q_SMOOTH))
    events = detect_all(robot, smooth.t_s, smooth.q, smooth.qd, smooth.qdd, smooth.tau, smooth.branches)
    assert [e for e in events if e.kind in bad] == []
    jumpy = planning.plan_seam(robot, *seam, q_start_deg=np.degrees(Q_JUMPY))
    events = detect_all(robot, jumpy.t_s, jumpy.q, jumpy.qd, jumpy.qdd, jumpy.tau, jumpy.branches)
    assert {e.kind for e in events} & bad
    flips = [e for e in events if e.kind is JumpKind.BRANCH_FLIP]
    assert flips and flips[0].index == jumpy.jumps[0].index


@pytest.mark.parametrize('dq_rad, duration_s, jumps', [(0.3, 10.0, False), (0.5, 2.0, False), (0.5, 0.05, True)])
def test_a_trajectory_s_points_are_judged_by_the_speed_between_them(robot, dq_rad, duration_s, jumps):
    """Review: a 2-point trajectory moving joint_1 0.3 rad in 10 s (0.03 rad/s) was an ERROR
    position jump 'beyond the joint speed limits' at receipt, by the absolute cap meant for two
    samples (0.24 rad); sparse waypoints are ordinary JTC input. Between points only the speed
    rule holds (1.5 x 2.4 rad/s): 0.5 rad in 0.05 s is a jump, in 2 s not."""
    det = JumpDetector(robot)
    points = np.vstack([Q_SMOOTH, Q_SMOOTH + np.array([dq_rad, 0, 0, 0, 0, 0])])
    times = np.array([0.0, duration_s])
    steps = det.classify_trajectory(times, points, Q_SMOOTH, -1.0, 0.0)
    assert bool(steps) is jumps, steps
    if jumps:
        (step,) = steps.values()
        assert step.kind is JumpKind.POSITION_JUMP and 'joint_1' in step.cause
    # Two samples that far apart are still held to the absolute cap.
    assert det.classify_step(points[0], points[1], duration_s) is not None
