"""The batched engine: a block of N samples gives what N blocks of one give (the per-cycle
path), byte for byte, and the carried state makes a split block the same as a whole one."""

from __future__ import annotations

import math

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


@pytest.mark.parametrize('name', ['smooth', 'jump', 'velocity', 'limit', 'wrist', 'hover', 'flip'])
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


@pytest.mark.parametrize('name', ['jump', 'velocity', 'limit', 'wrist', 'hover', 'flip'])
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


def test_singularity_screen_is_close_to_the_detector(robot):
    from rv12l_dynamics.engine.singularity import SingularityScreen

    det = JumpDetector(robot)
    screen = SingularityScreen(det)
    rng = np.random.default_rng(4)
    q = rng.uniform(-3, 3, size=(300, 6))
    q[:50, 4] = rng.uniform(-0.05, 0.05, 50)  # near the wrist singularity
    m = screen.measures(q, det.thresholds)
    for k in range(300):
        exact = det.measure(q[k])
        for name in ('wrist', 'elbow', 'shoulder'):
            assert abs(exact[f'{name}_{"m" if name == "shoulder" else "rad"}'] - m[name][k]) < 1e-9
        lo, hi = m['jacobian_lo'][k], m['jacobian_hi'][k]
        assert lo - 1e-12 <= exact['jacobian_inv_cond'] <= hi + 1e-12
