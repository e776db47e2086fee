"""The batched engine: a block of N samples gives what N blocks of one give (the per-cycle
path), byte for byte, and the carried state makes a split block the same as a whole one."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rv12l_dynamics.engine.evaluation import Engine
from rv12l_dynamics.engine.jumps import DetectorState, JumpDetector, JumpKind

from test_jumps import Q_END, Q_SMOOTH, quintic


def _motions(robot):
    """Motions that raise every kind of finding the detector makes from sampled values."""
    out = {}
    t, q, qd, qdd = quintic(Q_SMOOTH, Q_END, 3.0, 0.001)
    out['smooth'] = (t, q, qd, qdd)
    qj = q.copy()
    qj[1500:, 1] += 0.3  # a position jump, and the torque step it makes
    out['jump'] = (t, qj, qd, qdd)
    qf = qd.copy()
    qf[800:900, 0] = 5.0  # a velocity spike of 100 samples
    out['velocity'] = (t, q, qf, qdd)
    upper = robot.limits.upper_rad[1]
    q_end = Q_SMOOTH.copy()
    q_end[1] = upper + 0.05
    out['limit'] = quintic(Q_SMOOTH, q_end, 3.0, 0.001)
    # The wrist through its singularity while 4 and 6 swing: a flip over many samples.
    dt = 0.001
    tw = np.arange(0.0, 2.0 + dt / 2, dt)
    u = tw / tw[-1]
    swing = math.pi * (3 * u**2 - 2 * u**3)
    qw = np.tile([0.4, 0.6, 0.5, -1.0, 0.0, 0.5], (len(tw), 1))
    qw[:, 4] = 0.2 - 0.6 * u
    qw[:, 3] += swing
    qw[:, 5] -= swing
    out['wrist'] = (tw, qw, np.gradient(qw, dt, axis=0), np.zeros_like(qw))
    # Hovering at the wrist singularity's hysteresis band with noise: in, out, in.
    rng = np.random.default_rng(1)
    qh = np.tile([0.4, 0.6, 0.5, -1.0, 0.0, 0.5], (len(tw), 1))
    qh[:, 4] = np.radians(6.25 + 2.0 * np.sin(2 * np.pi * tw * 1.5)) + rng.normal(0, 1e-4, len(tw))
    out['hover'] = (tw, qh, np.zeros_like(qh), np.zeros_like(qh))
    # The elbow through its singularity (stretched at q3 = 0), then the wrist centre across axis
    # 1 (the shoulder's, near q3 = 1.31), the other joints moving: the screen's first level
    # decides the samples far from them, its second those near.
    te = np.arange(0.0, 4.5 + dt / 2, dt)  # over singularity.LEVEL1_MIN_ROWS samples
    u = te / te[-1]
    qe = np.tile([0.2, 0.6, 0.0, 0.3, 0.7, 0.1], (len(te), 1)) + u[:, None] * [0.3, 0.1, 0.0, 0.5, -0.2, -0.5]
    qe[:, 2] = np.interp(u, [0.0, 0.4, 1.0], [0.25, -0.25, 1.5])
    out['elbow_shoulder'] = (te, qe, np.gradient(qe, dt, axis=0), np.zeros_like(qe))
    # An instant wrist flip (the other IK solution of one pose).
    q_a = np.array([0.4, 0.6, 0.5, -1.0, 0.3, 0.5])
    q_b = q_a + [0, 0, 0, math.pi, 0, -math.pi]
    q_b[4] = -q_a[4]
    tf = np.arange(200) * 0.001
    out['flip'] = (tf, np.array([q_a] * 100 + [q_b] * 100), np.zeros((200, 6)), np.zeros((200, 6)))
    return out


def _one_by_one(robot, t, q, qd, qdd):
    engine = Engine(robot)
    state = engine.initial_state()
    events, taus = [], []
    for k in range(len(t)):
        ev = engine.evaluate(t[k:k + 1], q[k:k + 1], qd[k:k + 1], qdd[k:k + 1], state)
        events += ev.events
        taus.append(ev.tau_nm)
        state = ev.state
    return events, np.vstack(taus), state


def _same_state(a: DetectorState, b: DetectorState) -> None:
    for name in ('count', 't_last', 't_q', 't_tau', 'branch', 'sing_active', 'bad_input', 'anchor', 'seg_done',
                 'seg_prev', 'counts', 'last', 'measures'):
        assert getattr(a, name) == getattr(b, name), name
    assert a.q_prev.tobytes() == b.q_prev.tobytes() and a.tau_prev.tobytes() == b.tau_prev.tobytes()
    assert {k: v.tobytes() for k, v in a.active.items()} == {k: v.tobytes() for k, v in b.active.items()}


@pytest.mark.parametrize('name', ['smooth', 'jump', 'velocity', 'limit', 'wrist', 'hover', 'elbow_shoulder',
                                  'flip'])
def test_a_block_of_n_is_n_blocks_of_one(robot, name):
    t, q, qd, qdd = _motions(robot)[name]
    whole = Engine(robot).evaluate(t, q, qd, qdd)
    events, taus, state = _one_by_one(robot, t, q, qd, qdd)
    assert whole.events == events
    assert whole.tau_nm.tobytes() == taus.tobytes()
    _same_state(whole.state, state)
    if name != 'smooth':
        assert events  # the motion does raise something


def test_the_per_cycle_detector_is_the_block_of_one(robot):
    t, q, qd, qdd = _motions(robot)['hover']
    det = JumpDetector(robot)
    tau = Engine(robot).evaluate(t, q, qd, qdd).tau_rnea_nm
    per = [e for k in range(len(t)) for e in det.update(t[k], q[k], qd[k], qdd[k], tau[k])]
    block = Engine(robot).evaluate(t, q, qd, qdd)
    assert per == block.events and [e.kind for e in per].count(JumpKind.SINGULARITY) >= 2


@pytest.mark.parametrize('cuts', [[1], [17, 18, 500], [999, 1000, 1001, 1502], [1999]])
def test_the_carried_state_makes_split_blocks_one(robot, cuts):
    t, q, qd, qdd = _motions(robot)['jump']
    engine = Engine(robot)
    whole = engine.evaluate(t, q, qd, qdd)
    state = None
    events, taus = [], []
    for a, b in zip([0, *cuts], [*cuts, len(t)]):
        ev = engine.evaluate(t[a:b], q[a:b], qd[a:b], qdd[a:b], state.copy() if state else None)
        events += ev.events
        taus.append(ev.tau_nm)
        state = ev.state
    assert events == whole.events
    assert np.vstack(taus).tobytes() == whole.tau_nm.tobytes()
    _same_state(state, whole.state)


@pytest.mark.parametrize('name', ['jump', 'velocity', 'limit', 'wrist', 'hover', 'elbow_shoulder', 'flip'])
def test_the_states_around_an_event_are_those_of_the_blocks_that_end_there(robot, name):
    # Replay resumes from them (bags/columnar.py) instead of checking the samples before an
    # event a second time: `before` must be what a block ending just before the event's row
    # leaves (measures included), `after` what a block ending with that row leaves.
    t, q, qd, qdd = _motions(robot)[name]
    whole = Engine(robot).evaluate(t, q, qd, qdd, at_events=True)
    rows = [k for k, _, _ in whole.at_events]
    assert rows and rows == sorted({e.index for e in whole.events})
    for k, before, after in whole.at_events[:3] + whole.at_events[-2:]:
        engine = Engine(robot)
        if k:
            _same_state(before, engine.evaluate(t[:k], q[:k], qd[:k], qdd[:k]).state)
        else:
            _same_state(before, engine.initial_state())
        _same_state(after, Engine(robot).evaluate(t[:k + 1], q[:k + 1], qd[:k + 1], qdd[:k + 1]).state)
        assert before.resumes_like(before.with_tallies_of(after)) and not before.resumes_like(after)


@pytest.mark.parametrize('name', ['jump', 'velocity', 'limit', 'wrist', 'hover', 'elbow_shoulder', 'flip'])
def test_a_detector_takes_the_evaluation_s_check_of_an_event_s_sample(robot, name):
    # Replay's pipeline cycle takes the evaluation's check of an event's sample instead of
    # checking it a second time (bags/columnar.py): the events, the state and the history must
    # be those of its own check; another sample, or another state, is checked as usual.
    from dataclasses import replace

    t, q, qd, qdd = _motions(robot)[name]
    whole = Engine(robot).evaluate(t, q, qd, qdd, at_events=True)
    checked = whole.checked()
    assert sorted(checked) == [k for k, _, _ in whole.at_events]
    tau = whole.tau_rnea_nm
    own, took, probe = JumpDetector(robot), JumpDetector(robot), JumpDetector(robot)
    probed = 0
    for k in range(len(t)):
        c = checked.get(k)
        if c is not None and probed < 3:
            probed += 1
            blank = replace(c, events=())  # an outcome the real check never gives: shows which was used
            probe.state = took.state.copy()
            assert probe.update(t[k], q[k], qd[k], qdd[k], tau[k], checked=blank) == []
            off = q[k].copy()
            off[0] = np.nextafter(off[0], np.inf)
            probe.state = took.state.copy()
            assert probe.update(t[k], off, qd[k], qdd[k], tau[k], checked=blank)
            probe.state = took.state.copy()
            probe.state.count += 1
            assert probe.update(t[k], q[k], qd[k], qdd[k], tau[k], checked=blank)
        assert took.update(t[k], q[k], qd[k], qdd[k], tau[k], checked=c) == own.update(t[k], q[k], qd[k], qdd[k], tau[k])
    assert probed
    _same_state(took.state, own.state)
    assert list(took.history) == list(own.history)


def test_state_copy_is_independent(robot):
    t, q, qd, qdd = _motions(robot)['jump']
    engine = Engine(robot)
    first = engine.evaluate(t[:1000], q[:1000], qd[:1000], qdd[:1000])
    keep = first.state.copy()
    a = engine.evaluate(t[1000:], q[1000:], qd[1000:], qdd[1000:], first.state)
    b = engine.evaluate(t[1000:], q[1000:], qd[1000:], qdd[1000:], keep)
    assert a.events == b.events and a.events


def test_batched_dynamics_are_the_per_sample_terms(dyn):
    rng = np.random.default_rng(3)
    q, qd, qdd = (rng.uniform(-3, 3, size=(500, 6)) for _ in range(3))
    got = dyn.terms_batch(q, qd, qdd)
    for k in range(500):
        ref = dyn.terms(q[k], qd[k], qdd[k])
        for name in ('tau', 'inertial', 'coriolis_centrifugal', 'gravity', 'external'):
            assert getattr(ref, name).tobytes() == got[name][k].tobytes(), (name, k)


def _variants():
    """The bundled arm and others whose geometry the screen's bounds must hold for: a forearm
    offset and tilt at joint 4 (still a spherical wrist), joint 3 moved forward, an elbow offset
    that breaks the spherical wrist (the Jacobian's measure alone), a UR-like arm."""
    import re

    from rv12l_dynamics.robot.model import RobotModel, default_urdf_path

    text = default_urdf_path().read_text()
    j4 = re.search(r'<joint name="joint_4".*?</joint>', text, re.S).group(0)
    return {'rv12l': RobotModel.default(),
            'offset wrist': RobotModel(text.replace(j4, j4.replace('<origin xyz="0 0 0" rpy="0 0 0"/>',
                                                                   '<origin xyz="0.1 0.02 0" rpy="0 0.2 0.1"/>'))),
            'tilted': RobotModel(text.replace('<origin xyz="0 0 0.703" rpy="0 0 0"/>',
                                              '<origin xyz="0.3515 0 0.6088" rpy="0 0 0"/>')),
            'bent': RobotModel(text.replace('<origin xyz="0 0 0.608" rpy="0 0 0"/>',
                                            '<origin xyz="0.05 0 0.608" rpy="0 0 0"/>')),
            'ur5e-like': RobotModel(str(Path(__file__).parent / 'data' / 'ur5e_like.urdf'))}


@pytest.mark.parametrize('name', ['rv12l', 'offset wrist', 'tilted', 'bent', 'ur5e-like'])
def test_the_screen_bounds_how_far_each_measure_moves(name):
    # The first level bounds a sample's measures by sum_i L_i |dq_i| from an anchor's: no pair
    # of configurations, near or far apart, may move a measure (or the scaled Jacobian, in the
    # Frobenius norm) by more.
    robot = _variants()[name]
    det = JumpDetector(robot)
    screen = det._screen_fk
    assert screen.lipschitz is not None
    assert screen.measures_of_arm == (('jacobian', 'wrist', 'elbow', 'shoulder') if name in (
        'rv12l', 'offset wrist', 'tilted') else ('jacobian',))
    rng = np.random.default_rng(7)
    for scale in (1e-3, 0.1, 3.0):
        qa = rng.uniform(-3, 3, size=(400, 6))
        qb = qa + rng.normal(0.0, scale, size=qa.shape)
        bound = np.abs(qb - qa) @ screen.lipschitz
        ka, kb = screen._kinematics(qa.T), screen._kinematics(qb.T)
        moved = np.sqrt(((ka['jt'] - kb['jt']) ** 2).sum(axis=(0, 1)))
        assert (moved <= bound[:, 0] + 1e-12).all()
        for col, m in enumerate(screen.measures_of_arm[1:], start=1):
            assert (np.abs(ka[m] - kb[m]) <= bound[:, col] + 1e-12).all(), m
    # The screen's forward kinematics is the detector's (Pinocchio's) to rounding.
    for k in range(0, 400, 20):
        exact = det.measure(qa[k])
        sv = np.linalg.svd(ka['jt'][:, :, k], compute_uv=False)
        assert abs(sv[-1] / sv[0] - exact['jacobian_inv_cond']) < 1e-12
        for m in screen.measures_of_arm[1:]:
            assert abs(ka[m][k] - exact[f'{m}_{"m" if m == "shoulder" else "rad"}']) < 1e-12


def test_singularity_screen_holds_the_detector_measures(robot):
    from rv12l_dynamics.engine.singularity import ANCHOR_ROWS, LEVEL1_MIN_ROWS, SingularityScreen

    det = JumpDetector(robot)
    screen = SingularityScreen(det)
    rng = np.random.default_rng(4)
    jumpy = rng.uniform(-3, 3, size=(300, 6))
    jumpy[:50, 4] = rng.uniform(-0.05, 0.05, 50)  # near the wrist singularity
    # A smooth sweep of all joints through the wrist singularity (the first level decides the
    # runs far from it, the second those near a threshold).
    u = np.linspace(0.0, 1.0, LEVEL1_MIN_ROWS + 7)[:, None]
    sweep = np.array([0.3, 0.2, -0.8, -1.0, 0.8, 0.5]) + u * np.array([0.5, 0.3, -0.4, 1.0, -1.1, -1.0])
    for q in (jumpy, sweep):
        m = screen.measures(np.ascontiguousarray(q.T), det.thresholds)
        for k in range(len(q)):
            exact = det.measure(q[k])
            for name, key in (('wrist', 'wrist_rad'), ('elbow', 'elbow_rad'), ('shoulder', 'shoulder_m'),
                              ('jacobian', 'jacobian_inv_cond')):
                assert m[f'{name}_lo'][k] - 1e-12 <= exact[key] <= m[f'{name}_hi'][k] + 1e-12, (name, k)
    # Both levels took part in the sweep: bounds (lo < hi) far from the thresholds, the
    # measures themselves (lo = hi) near them.
    assert (m['wrist_lo'] < m['wrist_hi']).any() and (m['wrist_lo'] == m['wrist_hi'])[ANCHOR_ROWS:].any()


def test_singular_value_bounds_hold_the_svd():
    """The screen's anchors take intervals of the singular values from J^T J's eigenvalues:
    they hold LAPACK's SVD values, near a singularity too (where squaring loses the most)."""
    from rv12l_dynamics.engine.singularity import _singular_bounds

    rng = np.random.default_rng(7)
    jacs = rng.normal(size=(400, 6, 6))
    u, s, vt = np.linalg.svd(jacs[200:])
    s[:, -1] = np.geomspace(1e-9, 1e-2, 200)  # nearly singular, down to 1e-9 of the largest
    jacs[200:] = np.matmul(u * s[:, None, :], vt)
    sv = np.linalg.svd(jacs, compute_uv=False)
    smin_lo, smin_hi, smax_lo, smax_hi = _singular_bounds(jacs)
    assert (smin_lo <= sv[:, -1]).all() and (sv[:, -1] <= smin_hi).all()
    assert (smax_lo <= sv[:, 0]).all() and (sv[:, 0] <= smax_hi).all()
    # Far narrower than the screen's margin where the detector's thresholds are (an inverse
    # condition number of ~0.005): the anchors send no more samples to the exact check.
    from rv12l_dynamics.engine.singularity import SING_MARGIN
    near = sv[:, -1] / sv[:, 0] > 1e-3
    assert (smin_hi - smin_lo)[near].max() < 1e-2 * SING_MARGIN
