"""Sampling joint trajectories as joint_trajectory_controller does: splines, replacement, rejections."""

from __future__ import annotations

import numpy as np
import pytest

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.robot.model import RobotModel
from rv12l_dynamics.engine.trajectory import (
    JointTrajectoryData,
    Phase,
    TrajectoryError,
    TrajectoryLimits,
    TrajectorySampler,
    check_limits,
    validate,
)

NAMES = RobotModel.default().joint_names
N = len(NAMES)
ZERO = np.zeros(N)
KINDS = ('linear', 'cubic', 'quintic')


def make_traj(kind: str = 'quintic', start_s: float = 100.0, points: int = 5, dt_s: float = 0.5,
              seed: int = 0, first_s: float | None = None) -> JointTrajectoryData:
    rng = np.random.default_rng(seed)
    first = dt_s if first_s is None else first_s
    tfs = first + np.concatenate([[0.0], np.cumsum(dt_s * rng.uniform(0.8, 1.2, points - 1))])
    pos = rng.uniform(-1.0, 1.0, (points, N))
    vel = rng.uniform(-1.0, 1.0, (points, N)) if kind in ('cubic', 'quintic') else None
    acc = rng.uniform(-2.0, 2.0, (points, N)) if kind == 'quintic' else None
    return JointTrajectoryData(NAMES, start_s, tfs, pos, vel, acc)


def active(traj: JointTrajectoryData, now_s: float = 100.0, state=(ZERO, ZERO, ZERO)) -> TrajectorySampler:
    sampler = TrajectorySampler(NAMES)
    sampler.set(traj, now_s, state)
    return sampler


def state_at(sampler: TrajectorySampler, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = sampler.sample(t_s)
    return s.q_rad.copy(), s.qd_rad_s.copy(), s.qdd_rad_s2.copy()


def reference(kind, t0, t1, a, b, t):
    """Independent spline: solve for the polynomial through the boundary conditions."""
    T = t1 - t0
    deg = {'linear': 1, 'cubic': 3, 'quintic': 5}[kind]
    rows, rhs = [], []
    def d(order, x):
        return [0.0 if j < order else float(np.prod(range(j - order + 1, j + 1))) * x ** (j - order)
                for j in range(deg + 1)]
    for order in range((deg + 1) // 2):
        rows += [d(order, 0.0), d(order, T)]
        rhs += [a[order], b[order]]
    coef = np.linalg.solve(np.array(rows), np.array(rhs))
    x = t - t0
    return [np.dot(d(order, x), coef) for order in range(3)]


@pytest.mark.parametrize('kind', KINDS)
def test_points_are_reproduced_exactly_at_their_times(kind):
    traj = make_traj(kind)
    sampler = active(traj)
    for i, tfs in enumerate(traj.time_from_start_s):
        s = sampler.sample(traj.start_time_s + tfs)
        np.testing.assert_array_equal(s.q_rad, traj.positions[i])
        if i == len(traj.time_from_start_s) - 1:
            assert s.phase is Phase.FINISHED and s.segment == len(traj.time_from_start_s)
            np.testing.assert_array_equal(s.qd_rad_s, ZERO)
            np.testing.assert_array_equal(s.qdd_rad_s2, ZERO)
            continue
        assert s.phase is Phase.ACTIVE and s.segment == i + 1
        if kind in ('cubic', 'quintic'):
            np.testing.assert_array_equal(s.qd_rad_s, traj.velocities[i])
        if kind == 'quintic':
            np.testing.assert_array_equal(s.qdd_rad_s2, traj.accelerations[i])


@pytest.mark.parametrize('kind', KINDS)
def test_segments_match_an_independent_spline(kind):
    traj = make_traj(kind)
    sampler = active(traj)
    times = traj.start_time_s + traj.time_from_start_s
    for i in range(len(times) - 1):
        for frac in (0.1, 0.5, 0.9):
            t = times[i] + frac * (times[i + 1] - times[i])
            s = sampler.sample(t)
            for j in range(N):
                a = [traj.positions[i, j]] + ([traj.velocities[i, j]] if kind != 'linear' else []) \
                    + ([traj.accelerations[i, j]] if kind == 'quintic' else [])
                b = [traj.positions[i + 1, j]] + ([traj.velocities[i + 1, j]] if kind != 'linear' else []) \
                    + ([traj.accelerations[i + 1, j]] if kind == 'quintic' else [])
                q, qd, qdd = reference(kind, times[i], times[i + 1], a, b, t)
                assert s.q_rad[j] == pytest.approx(q, abs=1e-9)
                assert s.qd_rad_s[j] == pytest.approx(qd, abs=1e-8)
                assert s.qdd_rad_s2[j] == pytest.approx(qdd, abs=1e-6)
    if kind == 'linear':
        # JTC: a linear segment commands the slope and no acceleration.
        s = sampler.sample(0.5 * (times[0] + times[1]))
        slope = (traj.positions[1] - traj.positions[0]) / (times[1] - times[0])
        np.testing.assert_allclose(s.qd_rad_s, slope)
        np.testing.assert_array_equal(s.qdd_rad_s2, ZERO)


@pytest.mark.parametrize('kind', KINDS)
def test_continuity_at_knots(kind):
    traj = make_traj(kind, start_s=0.0, points=6)
    sampler = active(traj, now_s=0.0)
    eps = 1e-7
    for i, t in enumerate(traj.time_from_start_s[:-1]):
        left, right = state_at(sampler, t - eps), state_at(sampler, t)
        np.testing.assert_allclose(left[0], right[0], atol=1e-5)
        np.testing.assert_allclose(left[0], traj.positions[i], atol=1e-5)
        if kind != 'linear':
            np.testing.assert_allclose(left[1], right[1], atol=1e-4)
            np.testing.assert_allclose(left[1], traj.velocities[i], atol=1e-4)
        if kind == 'quintic':
            np.testing.assert_allclose(left[2], right[2], atol=1e-3)
            np.testing.assert_allclose(left[2], traj.accelerations[i], atol=1e-3)


@pytest.mark.parametrize('kind', KINDS)
def test_approach_starts_from_the_current_state(kind):
    q0, qd0, qdd0 = np.full(N, 0.3), np.full(N, -0.2), np.full(N, 0.7)
    traj = make_traj(kind, start_s=0.0, first_s=1.0)
    sampler = active(traj, now_s=50.0, state=(q0, qd0, qdd0))
    s = sampler.sample(50.0)
    assert s.phase is Phase.ACTIVE and s.segment == 0
    np.testing.assert_array_equal(s.q_rad, q0)
    if kind != 'linear':  # JTC ignores the current velocity when the points have none
        np.testing.assert_array_equal(s.qd_rad_s, qd0)
    if kind == 'quintic':
        np.testing.assert_array_equal(s.qdd_rad_s2, qdd0)
    np.testing.assert_array_equal(sampler.sample(51.0).q_rad, traj.positions[0])


def test_start_time_zero_means_now():
    relative = make_traj(start_s=0.0)
    absolute = make_traj(start_s=7.25)
    a, b = active(relative, now_s=7.25), active(absolute, now_s=7.25)
    for t in 7.25 + np.linspace(0.0, 4.0, 37):
        np.testing.assert_array_equal(a.sample(t).q_rad, b.sample(t).q_rad)
    np.testing.assert_array_equal(a.sample(7.25 + relative.time_from_start_s[2]).q_rad, relative.positions[2])


def test_holds_after_the_end():
    traj = make_traj('cubic')
    sampler = active(traj)
    end = traj.start_time_s + traj.time_from_start_s[-1]
    assert sampler.end_time_s == end
    for t in (end, end + 0.001, end + 1e4):
        s = sampler.sample(t)
        assert s.phase is Phase.FINISHED and s.segment == len(traj.time_from_start_s)
        np.testing.assert_array_equal(s.q_rad, traj.positions[-1])
        np.testing.assert_array_equal(s.qd_rad_s, ZERO)
        np.testing.assert_array_equal(s.qdd_rad_s2, ZERO)


def test_future_start_without_a_running_trajectory_holds_the_current_position():
    q0 = np.full(N, 0.4)
    traj = make_traj('quintic', start_s=20.0)
    sampler = active(traj, now_s=10.0, state=(q0, np.ones(N), np.ones(N)))
    for t in (10.0, 15.0, 19.999):
        s = sampler.sample(t)
        assert s.phase is Phase.BEFORE_START
        np.testing.assert_array_equal(s.q_rad, q0)
        np.testing.assert_array_equal(s.qd_rad_s, ZERO)
    s = sampler.sample(20.0)  # the approach starts from the held position, at rest
    assert s.phase is Phase.ACTIVE and s.segment == 0
    np.testing.assert_array_equal(s.q_rad, q0)
    np.testing.assert_array_equal(s.qd_rad_s, ZERO)


def test_replacement_mid_way_runs_the_old_one_until_the_new_start():
    old = make_traj('quintic', start_s=0.0, points=8, seed=1)
    new = make_traj('quintic', start_s=2.0, points=4, seed=2)
    alone = active(old, now_s=0.0)
    sampler = active(old, now_s=0.0)
    sampler.set(new, 1.0, (np.full(N, 9.0), ZERO, ZERO))  # current state unused: the old one runs on
    for t in np.arange(1.0, 2.0, 0.01):
        s = sampler.sample(t)
        assert s.generation == 1
        np.testing.assert_array_equal(s.q_rad, alone.sample(t).q_rad)
    handoff = state_at(alone, 2.0)
    fresh = active(new, now_s=2.0, state=handoff)
    for t in np.arange(2.0, 8.0, 0.01):
        s = sampler.sample(t)
        assert s.generation == 2
        np.testing.assert_array_equal(s.q_rad, fresh.sample(t).q_rad)
        np.testing.assert_array_equal(s.qd_rad_s, fresh.sample(t).qd_rad_s)
    np.testing.assert_array_equal(sampler.sample(2.0).q_rad, handoff[0])  # no jump at the handoff
    assert not np.array_equal(state_at(sampler, 2.5)[0], state_at(alone, 2.5)[0])


def test_a_second_deferred_trajectory_replaces_the_first_from_its_own_start():
    first = make_traj('cubic', start_s=5.0, points=4, seed=1)
    second = make_traj('cubic', start_s=3.0, points=4, seed=2)
    q0 = np.full(N, 0.25)
    sampler = active(first, now_s=1.0, state=(q0, ZERO, ZERO))
    sampler.set(second, 2.0, (np.full(N, 9.0), ZERO, ZERO))
    fresh = active(second, now_s=3.0, state=(q0, ZERO, ZERO))
    np.testing.assert_array_equal(sampler.sample(2.5).q_rad, q0)  # still holding
    for t in np.arange(3.0, 9.0, 0.01):  # the first never runs
        s = sampler.sample(t)
        assert s.generation == 2
        np.testing.assert_array_equal(s.q_rad, fresh.sample(t).q_rad)


def test_replacement_starting_now_drops_the_old_one():
    old = make_traj('cubic', start_s=0.0, points=8, seed=1)
    new = make_traj('cubic', start_s=0.0, points=3, seed=2)
    current = (np.full(N, 0.1), np.full(N, 0.2), ZERO)
    sampler = active(old, now_s=0.0)
    sampler.set(new, 1.5, current)
    fresh = active(new, now_s=1.5, state=current)
    for t in np.arange(1.5, 6.0, 0.01):
        np.testing.assert_array_equal(sampler.sample(t).q_rad, fresh.sample(t).q_rad)
    np.testing.assert_array_equal(sampler.sample(1.5).q_rad, current[0])


def test_start_in_the_past_is_sampled_where_it_is_now():
    traj = make_traj('quintic', start_s=10.0)
    on_time = active(traj, now_s=10.0)
    late = active(traj, now_s=11.2)  # JTC does not re-time late points: it jumps to where it is now
    for t in np.arange(11.2, 14.0, 0.05):
        np.testing.assert_array_equal(late.sample(t).q_rad, on_time.sample(t).q_rad)
        assert late.sample(t).segment == on_time.sample(t).segment


def test_joint_order_of_the_message_does_not_matter():
    traj = make_traj('quintic')
    perm = [3, 0, 5, 1, 4, 2]
    shuffled = JointTrajectoryData(tuple(NAMES[i] for i in perm), traj.start_time_s, traj.time_from_start_s,
                                   traj.positions[:, perm], traj.velocities[:, perm],
                                   traj.accelerations[:, perm])
    a, b = active(traj), active(shuffled)
    for t in np.arange(99.0, 104.0, 0.01):
        sa, sb = a.sample(t), b.sample(t)
        np.testing.assert_array_equal(sa.q_rad, sb.q_rad)
        np.testing.assert_array_equal(sa.qd_rad_s, sb.qd_rad_s)
        np.testing.assert_array_equal(sa.qdd_rad_s2, sb.qdd_rad_s2)


def test_per_point_fields_as_the_message_holds_them():
    traj = make_traj('cubic')
    rows = JointTrajectoryData(traj.joint_names, traj.start_time_s, traj.time_from_start_s,
                               [list(p) for p in traj.positions], [list(v) for v in traj.velocities],
                               [[] for _ in traj.positions])
    a, b = active(traj), active(rows)
    for t in np.arange(100.0, 104.0, 0.1):
        np.testing.assert_array_equal(a.sample(t).q_rad, b.sample(t).q_rad)


def test_sample_many_matches_sample_bit_for_bit():
    old = make_traj('quintic', start_s=0.0, points=8, seed=1)
    sampler = active(old, now_s=0.0)
    sampler.set(make_traj('cubic', start_s=2.0, points=4, seed=2), 1.0, (ZERO, ZERO, ZERO))
    times = 1.0 + 0.001 * np.arange(8000)
    q, qd, qdd = sampler.sample_many(times)
    assert q.shape == (8000, N)
    for i in range(0, 8000, 7):
        s = sampler.sample(times[i])
        np.testing.assert_array_equal(q[i], s.q_rad)
        np.testing.assert_array_equal(qd[i], s.qd_rad_s)
        np.testing.assert_array_equal(qdd[i], s.qdd_rad_s2)


def test_sample_reuses_its_buffers_and_does_not_depend_on_the_previous_sample():
    sampler = active(make_traj('quintic'))
    a = sampler.sample(101.0)
    forward = a.q_rad.copy()
    b = sampler.sample(103.5)
    assert b.q_rad is a.q_rad  # no new arrays in the control loop
    np.testing.assert_array_equal(sampler.sample(101.0).q_rad, forward)  # backwards: bisect



def test_sample_into_an_array_is_sample_bit_for_bit_in_every_phase():
    """sample(t, out) (the control cycle's: no copies) writes what sample(t) returns, before
    the start, between points and after the end, and returns out's rows."""
    sampler = active(make_traj('quintic', start_s=101.0), now_s=100.0, state=(ZERO + 0.1, ZERO, ZERO))
    phases = set()
    for t in (99.0, 100.5, 101.0, 101.3, 102.2, 103.0, 110.0):
        out = np.full((3, N), np.nan)
        mine = sampler.sample(t, out)
        own = sampler.sample(t)
        phases.add(own.phase)
        assert (mine.phase, mine.segment, mine.generation) == (own.phase, own.segment, own.generation)
        for a, b, row in zip((mine.q_rad, mine.qd_rad_s, mine.qdd_rad_s2), (own.q_rad, own.qd_rad_s, own.qdd_rad_s2), out):
            np.testing.assert_array_equal(a, b)
            assert np.shares_memory(a, row) and not np.shares_memory(a, own.q_rad)
    assert len(phases) >= 3, phases

def test_sample_before_set_or_at_nan_raises():
    sampler = TrajectorySampler(NAMES)
    with pytest.raises(TrajectoryError, match='no trajectory has been set'):
        sampler.sample(0.0)
    sampler.set(make_traj(), 100.0, (ZERO, None, None))
    with pytest.raises(TrajectoryError, match='sample time must be finite'):
        sampler.sample(float('nan'))


def _replace(traj: JointTrajectoryData, **fields) -> JointTrajectoryData:
    values = {k: getattr(traj, k) for k in ('joint_names', 'start_time_s', 'time_from_start_s',
                                            'positions', 'velocities', 'accelerations')}
    values.update(fields)
    return JointTrajectoryData(**values)


def _with(array, index, value):
    out = np.array(array, dtype=float)
    out[index] = value
    return out


BASE = make_traj('quintic')
P = len(BASE.time_from_start_s)


@pytest.mark.parametrize('traj, message', [
    (_replace(BASE, time_from_start_s=np.zeros(0), positions=np.zeros((0, N)), velocities=None,
              accelerations=None), 'has no points'),
    (_replace(BASE, joint_names=(*NAMES[:5], 'joint_7')), 'names joints the model does not have: joint_7'),
    (_replace(BASE, joint_names=NAMES[:5], positions=BASE.positions[:, :5], velocities=None,
              accelerations=None), 'lacks model joints joint_6'),
    (_replace(BASE, joint_names=(*NAMES[:5], 'joint_1')), 'appear twice in the trajectory: joint_1'),
    (_replace(BASE, time_from_start_s=_with(BASE.time_from_start_s, 2, BASE.time_from_start_s[1])),
     'not strictly increasing at point 2'),
    (_replace(BASE, time_from_start_s=_with(BASE.time_from_start_s, 0, -0.1)), 'negative at point 0'),
    (_replace(BASE, time_from_start_s=_with(BASE.time_from_start_s, 3, np.nan)),
     'time_from_start is not finite at point 3'),
    (_replace(BASE, positions=_with(BASE.positions, (1, 2), np.nan)), 'positions is not finite at point 1'),
    (_replace(BASE, velocities=_with(BASE.velocities, (4, 0), np.inf)),
     'velocities is not finite at point 4'),
    (_replace(BASE, accelerations=_with(BASE.accelerations, (0, 5), -np.inf)), 'accelerations is not finite'),
    (_replace(BASE, start_time_s=float('inf')), 'start_time_s must be a finite time'),
    (_replace(BASE, positions=BASE.positions[:, :5]), r'positions must have shape \(5, 6\)'),
    (_replace(BASE, positions=[list(p) for p in BASE.positions[:, :5]]),
     'positions must have 6 values per point'),
    (_replace(BASE, velocities=[list(v) if i != 2 else [] for i, v in enumerate(BASE.velocities)]),
     'velocities are given on some points and not on points 2'),
    (_replace(BASE, velocities=BASE.velocities[:3]), r'velocities must have shape \(5, 6\)'),
    (_replace(BASE, velocities=None), 'accelerations but no velocities'),
    (_replace(BASE, positions=None, accelerations=None), 'has no positions'),
    (_replace(BASE, start_time_s=10.0), 'ends in the past'),
])
def test_rejections_name_the_problem(traj, message):
    with pytest.raises(TrajectoryError, match=message) as err:
        validate(traj, NAMES, now_s=100.0)
    assert isinstance(err.value, InputError)


def test_point_cap():
    traj = make_traj('linear', points=50)
    with pytest.raises(TrajectoryError, match='50 points, more than the limit of 20'):
        TrajectorySampler(NAMES, max_points=20).set(traj, 100.0, (ZERO, None, None))
    assert validate(traj, NAMES, 100.0, max_points=50).positions.shape == (50, N)


def test_a_rejected_trajectory_leaves_the_active_one_running():
    traj = make_traj('cubic')
    sampler = active(traj)
    before = state_at(sampler, 101.3)
    with pytest.raises(TrajectoryError, match='ends in the past'):
        sampler.set(_replace(traj, start_time_s=1.0), 100.5, (ZERO, None, None))
    with pytest.raises(TrajectoryError, match='current position must be 6 finite numbers'):
        sampler.set(traj, 100.5, (np.full(N, np.nan), None, None))
    np.testing.assert_array_equal(state_at(sampler, 101.3)[0], before[0])
    assert sampler.sample(101.3).generation == 1


def test_an_end_exactly_now_is_accepted_and_held():
    traj = make_traj('linear', start_s=10.0)
    end = 10.0 + traj.time_from_start_s[-1]
    s = active(traj, now_s=end).sample(end)
    assert s.phase is Phase.FINISHED
    np.testing.assert_array_equal(s.q_rad, traj.positions[-1])


# -- limits -------------------------------------------------------------------------------

LIMITS = TrajectoryLimits(RobotModel.default().limits.lower_rad, RobotModel.default().limits.upper_rad,
                          RobotModel.default().limits.velocity_rad_s)


@pytest.mark.parametrize('kind', KINDS)
def test_limits_agree_with_the_sampled_splines(kind):
    """check_limits() accepts exactly what a dense sampling of sample() keeps within the
    limits: the same splines (the approach included), not a look at the points only."""
    rng = np.random.default_rng(3)
    verdicts = []
    for seed in range(16):
        traj = make_traj(kind, points=4, dt_s=rng.uniform(0.3, 1.5), seed=seed)
        state = (rng.uniform(-0.5, 0.5, N), rng.uniform(-0.5, 0.5, N), ZERO)
        sampler = TrajectorySampler(NAMES)
        checked = sampler.set(traj, 100.0, state)
        t = np.linspace(100.0, checked.start_time_s + checked.time_from_start_s[-1], 5001)
        q, qd, _ = sampler.sample_many(t)
        inside = bool(np.all((q >= LIMITS.lower_rad - 1e-6) & (q <= LIMITS.upper_rad + 1e-6))
                      and np.all(np.abs(qd) <= 1.1 * LIMITS.velocity_rad_s))
        try:
            check_limits(checked, LIMITS, start_state=np.array(state), activation_s=100.0)
            accepted = True
        except TrajectoryError:
            accepted = False
        verdicts.append(accepted)
        if accepted != inside:  # only a sliver at the edge may differ (sampling of either side)
            margin = max(np.max(q - LIMITS.upper_rad), np.max(LIMITS.lower_rad - q),
                         np.max(np.abs(qd) / LIMITS.velocity_rad_s - 1.1))
            assert abs(margin) < 1e-3, (seed, accepted, inside, margin)
    assert any(verdicts) and not all(verdicts), verdicts  # both kinds of trajectory were tried


def test_quintic_overshoot_between_points_within_the_limits():
    """Points on joint_3's upper limit, velocities and accelerations that carry the quintic
    over it in between: refused, with where and how far."""
    q = np.zeros((3, N))
    q[:, 2] = LIMITS.upper_rad[2]
    v = np.zeros((3, N))
    v[0, 2] = 1.0
    a = np.zeros((3, N))
    traj = validate(JointTrajectoryData(NAMES, 0.0, np.array([0.0, 1.0, 2.0]), q, v, a), NAMES, 5.0)
    with pytest.raises(TrajectoryError, match=r'between points 0 and 1, the spline of joint_3 goes past its '
                                              r'upper limit \+2.094395 rad .* s from the start, to 2.2'):
        check_limits(traj, LIMITS)


def test_limits_of_a_100000_point_trajectory_in_one_vectorised_pass():
    """The whole of a 100 000-point quintic trajectory is checked (chunks of segments, no loop
    per sample): one speed excess in its last segment is found, with its time."""
    n = 100_000
    t = np.arange(1, n + 1) * 0.01
    q = 0.3 * np.sin(0.5 * t)[:, None] * np.ones(N)
    v = 0.15 * np.cos(0.5 * t)[:, None] * np.ones(N)
    a = -0.075 * np.sin(0.5 * t)[:, None] * np.ones(N)
    traj = validate(JointTrajectoryData(NAMES, 0.0, t, q, v, a), NAMES, 1.0)
    check_limits(traj, LIMITS)
    q = q.copy()
    q[-1, 1] += 0.1  # 10 rad/s over the last 10 ms
    traj = validate(JointTrajectoryData(NAMES, 0.0, t, q, v, a), NAMES, 1.0)
    with pytest.raises(TrajectoryError, match=r'^999.99\d* s from the start, between points 99998 and 99999: '
                                              r'joint_2 moves at'):
        check_limits(traj, LIMITS)


def test_no_limits_no_check():
    """The sampler alone (limits None) follows any trajectory, as before: the pipeline passes them."""
    traj = make_traj('linear')
    fast = JointTrajectoryData(traj.joint_names, traj.start_time_s, traj.time_from_start_s * 1e-3 + 0.001,
                               np.asarray(traj.positions) * 3.0)
    TrajectorySampler(NAMES).set(fast, 100.0, (ZERO, None, None))
    with pytest.raises(TrajectoryError):
        TrajectorySampler(NAMES).set(fast, 100.0, (ZERO, None, None), LIMITS)


def test_a_trajectory_stamped_at_a_ros_time_samples_as_one_stamped_near_zero():
    """Segment durations from time_from_start, not from differences of absolute times: at a
    ROS time of 1.7e9 s those lose 2e-7 s to rounding, and every 25th 10 ms quintic of a seam
    bent into a torque blip of 0.4 N m (review of the quick-start seam's report)."""
    names = tuple(f'joint_{i}' for i in range(1, 7))
    tfs = np.arange(0, 201) * 0.01
    q = np.outer(np.sin(tfs), np.linspace(0.2, 0.7, 6))
    qd = np.outer(np.cos(tfs), np.linspace(0.2, 0.7, 6))
    qdd = np.outer(-np.sin(tfs), np.linspace(0.2, 0.7, 6))
    out = []
    for start in (10.0, 1_700_000_000.0):
        s = TrajectorySampler(names)
        s.set(JointTrajectoryData(names, start, tfs, q, qd, qdd), start, (q[0], qd[0], qdd[0]))
        out.append(s.sample_many(start + np.arange(1, 1999) * 0.001))
    for near_zero, at_ros_time in zip(*out):
        # what remains is the sample times' own rounding at 1.7e9 s (2.4e-7 s)
        np.testing.assert_allclose(at_ros_time, near_zero, atol=1e-5)
