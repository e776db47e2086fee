"""torque_node end to end: the node as its own process, a user's publisher in this one, real DDS."""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest

from rv12l_dynamics import paper
from rv12l_dynamics.robot.dynamics import InverseDynamics
from rv12l_dynamics.robot.model import RobotModel
from rv12l_dynamics.planning.planner import plan_joint, plan_seam
from rv12l_dynamics.engine.trajectory import JointTrajectoryData, TrajectorySampler

from ros_peer import NodeProcess, Peer

NAMES = tuple(f'joint_{i}' for i in range(1, 7))
Q_HOME = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])


class Cell:
    """A running node plus the peer, with a joint-state publisher that can be paused."""

    def __init__(self, env, args=(), command=None, namespace='', state_topics=True):
        self.node = NodeProcess(env, list(args), command)
        self.peer = Peer(int(env['ROS_DOMAIN_ID']), namespace, state_topics)
        self.q = Q_HOME.copy()
        self.qd = np.zeros(6)
        self.names = list(NAMES)

    def publish_state(self, stamp_s=None):
        self.peer.publish_joint_state(self.names, self.q, self.qd, stamp_s)

    def stream(self, seconds, rate_hz=200.0):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.publish_state()
            time.sleep(1.0 / rate_hz)

    def wait_efforts(self, count=1, timeout_s=60.0):  # (a start at load 17 took 19 s)
        start = len(self.peer.efforts)

        def enough():
            self.publish_state()
            return len(self.peer.efforts) >= start + count
        assert self.peer.wait_for(enough, timeout_s, 0.005), (
            f'no effort commands from torque_node; its output:\n{self.node.output()}')
        # The node's trajectory receiver is another participant, discovered apart: a
        # trajectory stamped from now must not then wait for it in publish_trajectory.
        self.peer.wait_trajectory_subscriber()

    def close(self):
        self.peer.close()
        return self.node.stop()


@pytest.fixture
def cell(ros_env):
    """The node at 500 Hz, joint_states stale only after 2 s: a test process stalled on a loaded
    machine between two of its states must not put the node on gravity hold under a test of
    something else (the tests of staleness start their own node)."""
    c = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'joint_state_timeout_s:=2.0'])
    yield c
    c.close()


def latest_status(peer, check, since=0.0):
    found = [s for _, s in peer.statuses(since) if s.name == f'torque_node: {check}']
    return found[-1] if found else None


def values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def level(status) -> int:
    return status.level[0] if isinstance(status.level, (bytes, bytearray)) else int(status.level)


def test_measured_state_gets_gravity_and_velocity_torques(cell, dyn):
    cell.qd = np.array([0.1, -0.2, 0.15, 0.3, -0.1, 0.2])
    cell.wait_efforts(20)
    # The next 50 commands, however long they take to come (not those of a fixed window: on a
    # loaded machine a window may hold none): each is the torque of the measured state.
    n0 = len(cell.peer.efforts)
    cell.wait_efforts(50)
    with cell.peer.lock:
        recent = [data for _, data in cell.peer.efforts[n0:]]
    expected = dyn.torque(cell.q, cell.qd, np.zeros(6))
    for data in recent:
        np.testing.assert_allclose(data, expected, rtol=1e-9, atol=1e-9)


def test_state_topics_reach_a_subscriber_that_comes_later(ros_env, dyn):
    """Unheard, ~/feedforward and ~/torque_terms are not computed; a subscriber that comes
    later gets them, with the eq. 2 breakdown of the commanded torque."""
    c = Cell(ros_env, ['-p', 'control_rate_hz:=500.0'], state_topics=False)
    try:
        c.qd = np.array([0.1, -0.2, 0.15, 0.3, -0.1, 0.2])
        c.wait_efforts(50)
        assert not c.peer.terms and not c.peer.feedforward
        c.peer.listen_state_topics()

        def heard():
            c.publish_state()
            return len(c.peer.terms) >= 20 and len(c.peer.feedforward) >= 20
        assert c.peer.wait_for(heard, 15.0, 0.005), c.node.output()
        expected = dyn.terms(c.q, c.qd, np.zeros(6))
        with c.peer.lock:
            rows = [np.reshape(m.data, (4, 6)) for m in c.peer.terms[-10:]]
            ff = c.peer.feedforward[-10:]
        for got in rows:
            for row, name in zip(got, ('inertial', 'coriolis_centrifugal', 'gravity', 'external')):
                np.testing.assert_allclose(row, getattr(expected, name), rtol=1e-9, atol=1e-9, err_msg=name)
            np.testing.assert_allclose(got.sum(axis=0), expected.tau, rtol=1e-9, atol=1e-9)
        for m in ff:
            np.testing.assert_allclose(m.position, c.q, atol=1e-12)
            np.testing.assert_allclose(m.effort, expected.tau, rtol=1e-9, atol=1e-9)
    finally:
        c.close()


def test_extra_and_shuffled_joints_are_matched_by_name(cell, dyn):
    order = [5, 0, 3, 2, 4, 1]
    cell.names = ['positioner_1'] + [NAMES[i] for i in order]
    q, cell.q = cell.q, None

    def publish_state(stamp_s=None):
        cell.peer.publish_joint_state(cell.names, [0.7] + [q[i] for i in order], [], stamp_s)
    cell.publish_state = publish_state
    cell.wait_efforts(20)
    time.sleep(0.05)
    with cell.peer.lock:
        last = cell.peer.efforts[-1][1]
    np.testing.assert_allclose(last, dyn.torque(q, np.zeros(6), np.zeros(6)), rtol=1e-9, atol=1e-9)


def joint_trajectory(robot, q_start, q_end, duration_s=1.0, dt_s=0.01):
    traj = plan_joint(robot, q_start, q_end, duration_s, dt_s)
    return traj.t_s, traj.q, traj.qd, traj.qdd


@pytest.fixture
def patient_cell(ros_env):
    """A cell whose node holds gravity only after 2 s without joint_states: on a loaded machine
    this process can stall for more than the default 0.1 s, and the node rightly holds."""
    c = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'joint_state_timeout_s:=2.0'])
    yield c
    c.close()


def test_trajectory_torques_equal_the_core(patient_cell, robot, dyn):
    cell = patient_cell
    cell.wait_efforts(5)
    t, q, qd, qdd = joint_trajectory(robot, Q_HOME, Q_HOME + np.radians([20, -10, 15, 30, -20, 40]))
    # The start leaves the worker time to prepare it on a loaded machine (0.25 s of wall time seen
    # at a load of 18): begun late, the node's samples would not be the trajectory's.
    lead_s = 3.0
    start = cell.peer.now_s() + lead_s
    cell.peer.publish_trajectory(NAMES, t, q, qd, qdd, start_s=start)
    assert cell.peer.wait_for(lambda: (cell.publish_state(), cell.peer.feedforward_past(start + t[-1] + 0.2))[1],
                              30 + lead_s, 0.005), cell.node.output()
    # The same samples, computed here by the core: the trajectory sampler and the RNEA.
    sampler = TrajectorySampler(robot.joint_names)
    sampler.set(JointTrajectoryData(NAMES, start, t, q, qd, qdd), start - lead_s, (Q_HOME, None, None))
    with cell.peer.lock:
        ff = [m for m in cell.peer.feedforward
              if start + 0.01 < m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 < start + t[-1] - 0.01]
    # Samples to compare: ~500 at 500 Hz; the floor is 2 % of that, so that only a loop that
    # all but stopped fails it (the rate itself is measured by bench/bench_loop.py, not here).
    assert len(ff) >= 10, f'only {len(ff)} feedforward messages during the trajectory'
    worst = 0.0
    for m in ff:
        ts = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        s = sampler.sample(ts)
        expected = dyn.torque(s.q_rad, s.qd_rad_s, s.qdd_rad_s2)
        np.testing.assert_allclose(m.position, s.q_rad, atol=1e-6, err_msg=f'at {ts:.6f} s (trajectory '
                                   f'{start:.6f}-{start + t[-1]:.6f} s); the node said:\n{cell.node.output()}')
        worst = max(worst, float(np.max(np.abs(np.array(m.effort) - expected))))
    # Stamps carry ns; the node sampled at the same ns as float seconds: the only difference
    # is the float rounding of a ~1.8e9 s time (0.24 us), times torque rates of ~1e3 N m/s.
    assert worst < 1e-3, f'feedforward torque differs from the core by {worst} N m'


def _jump_window(robot, half: int = 20):
    """The paper's seam from its jumping start: (the plan, the slice of `half` samples either
    side of its branch flip, their times from the slice's start, s)."""
    seam = plan_seam(robot, *paper.SEAM_START, *paper.SEAM_END, paper.SEAM_DURATION_S, paper.SEAM_DT_S,
                     q_start_deg=paper.SEAM_Q0_JUMP_DEG, with_torques=False)
    k = seam.jumps[0].index
    window = slice(k - half, k + half)
    return seam, window, seam.t_s[window] - seam.t_s[window][0]


def _send_flip(cell, robot, lead_s: float):
    """Put the arm at the start of the jump window and send it, to start lead_s (s) from now:
    (seam, window, its times, its start on the node clock, monotonic time before sending)."""
    seam, window, t = _jump_window(robot)
    cell.q = seam.q[window][0].copy()
    cell.wait_efforts(5)
    start = cell.peer.now_s() + lead_s
    since = time.monotonic()
    cell.peer.publish_trajectory(NAMES, t, seam.q[window], seam.qd[window], seam.qdd[window], start_s=start)
    return seam, window, t, start, since


@pytest.fixture
def loose_cell(ros_env):
    """A node that lets through trajectories over the speed limit (a loosened
    trajectory_velocity_margin): to see a flip detected in the cycles that execute it."""
    # (and a 2 s joint_state_timeout: a test process stalled on a loaded machine must not put
    # the node on gravity hold, which checks no trajectory, while the flip goes by)
    c = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'trajectory_velocity_margin:=500.0',
                       '-p', 'joint_state_timeout_s:=2.0'])
    yield c
    c.close()


def test_a_branch_flip_is_refused_at_receipt_with_its_name_and_remedy(cell, robot):
    """By default the flip's step (235 times joint_1's speed limit) is refused when the
    trajectory comes, before it starts: an ERROR input validation naming the branch flip from
    the trajectory's points and what to do; the node goes on compensating the measured state."""
    # (Its start 60 s ahead, the refusal waited for 30: "before its start" does not depend on
    # how fast a loaded machine delivers the refusal; 2 s ahead did.)
    seam, window, t, start, since = _send_flip(cell, robot, 60.0)

    def refused():
        s = latest_status(cell.peer, 'input validation', since)
        return s is not None and 'It is a branch_flip' in s.message
    assert cell.peer.wait_for(refused, 30), cell.node.output()
    s = latest_status(cell.peer, 'input validation', since)
    assert level(s) == 2 and 'rv12l plan --advise' in s.message and values(s)['trajectories_rejected'] == '1'
    assert cell.peer.now_s() < start, 'refused only after its start time'


def test_a_refused_trajectory_is_an_error_in_the_log_as_on_diagnostics(cell):
    """A joint_1 step of 3 rad in 10 ms, refused when it comes: input validation is an ERROR,
    and so is its log line (review: [WARN] in the log, ERROR on /diagnostics)."""
    cell.wait_efforts(5)
    since = time.monotonic()
    cell.peer.publish_trajectory(NAMES, [0.0, 0.01], [Q_HOME, Q_HOME + np.array([-3.0, 0, 0, 0, 0, 0])],
                                 start_s=cell.peer.now_s() + 1.0)

    def refused():
        cell.publish_state()
        s = latest_status(cell.peer, 'input validation', since)
        return s is not None and values(s)['trajectories_rejected'] == '1'
    assert cell.peer.wait_for(refused, 10), cell.node.output()
    assert level(latest_status(cell.peer, 'input validation', since)) == 2

    # (the log line may be written after the status is on the wire: waited for, not raced)
    def lines() -> list[str]:
        return [line for line in cell.node.output().splitlines() if 'trajectory rejected' in line]
    assert cell.peer.wait_for(lambda: bool(lines()), 10), cell.node.output()
    assert all(line.startswith('[ERROR]') for line in lines()), lines()


def _preview(peer, since):
    """The first `trajectory preview` status received after `since` (monotonic), with the node
    clock stamp of its array, s; or None."""
    with peer.lock:
        arrays = [arr for tm, arr in peer.diagnostics if tm >= since]
    for arr in arrays:
        for s in arr.status:
            if s.name == 'torque_node: trajectory preview':
                return s, arr.header.stamp.sec + arr.header.stamp.nanosec * 1e-9
    return None


def test_a_branch_flip_gets_an_error_preview_before_its_start(loose_cell, robot):
    """Issue 15.2: the trajectory is evaluated whole when it comes: its flip is an ERROR
    `trajectory preview`, published before its start time, naming the event (time from the
    start, joint, kind, magnitude, threshold) and the peak torques against the limits."""
    cell = loose_cell
    # (Its start 30 s ahead: the preview is waited for, never the start, and "before its start"
    # must not depend on how fast a loaded machine prepares it; 2 s ahead did.)
    seam, window, t, start, since = _send_flip(cell, robot, 30.0)
    assert cell.peer.wait_for(lambda: (cell.publish_state(), _preview(cell.peer, since))[1] is not None, 30), \
        cell.node.output()
    status, stamp_s = _preview(cell.peer, since)
    assert stamp_s < start, f'the preview came {stamp_s - start:.3f} s after the start'
    v = values(status)
    assert level(status) == 2 and 'branch_flip' in status.message, status.message
    flip = next(i for i in range(int(v['events'])) if v[f'event.{i}.kind'] == 'branch_flip')
    assert v[f'event.{flip}.severity'] == 'ERROR'
    assert t[19] - 1e-6 <= float(v[f'event.{flip}.t_from_start_s']) <= t[20] + 0.003
    assert float(v[f'event.{flip}.magnitude']) > float(v[f'event.{flip}.threshold']) > 0.0
    assert v[f'event.{flip}.joint']
    assert {f'peak_torque_share.{j}' for j in NAMES} <= set(v) and float(v['peak_torque_share.joint_1']) > 0.0

    # (the log line may be written after the status is on the wire: waited for, not raced)
    def logged() -> bool:
        return any('[ERROR]' in line and 'trajectory preview' in line for line in cell.node.output().splitlines())
    assert cell.peer.wait_for(logged, 10), cell.node.output()


def test_a_clean_seam_gets_an_ok_preview(cell, robot):
    cell.wait_efforts(5)
    t, q, qd, qdd = joint_trajectory(robot, Q_HOME, Q_HOME + np.radians([10, -5, 8, 10, -10, 15]), 2.0)
    start = cell.peer.now_s() + 30.0  # (never waited for: only the preview, which must come before it)
    since = time.monotonic()
    cell.peer.publish_trajectory(NAMES, t, q, qd, qdd, start_s=start)
    assert cell.peer.wait_for(lambda: (cell.publish_state(), _preview(cell.peer, since))[1] is not None, 30), \
        cell.node.output()
    status, stamp_s = _preview(cell.peer, since)
    v = values(status)
    assert level(status) == 0 and v['events'] == '0' and 'no jump predicted' in status.message, status.message
    assert stamp_s < start and int(v['samples']) >= 1000 and v['rate_hz'] == '500'
    assert 0.0 < float(v['peak_torque_share.joint_2']) < 1.0


def test_a_trajectory_before_the_first_joint_states_is_previewed_when_they_come(ros_env, robot, dyn):
    """Sent before any joint_states, it waits for them, is then prepared by the worker thread (the
    control loop's thread previewed it: 0.4-1 s of stall for a long one), its preview published
    before its start, and it runs from the measured state: the core's torques. Before, its start
    also counted as the clock going back ('clock jumped back ... jump detector restarted')."""
    # (joint_states stale only after 5 s, its start 10 s ahead: it failed once at a load of 10-12
    # with 2 s and 5 s, the assertion not recorded; passed 3 of 3 so at that load)
    cell = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'joint_state_timeout_s:=5.0'])
    try:
        t, q, qd, qdd = joint_trajectory(robot, Q_HOME, Q_HOME + np.radians([10, -5, 8, 10, -10, 15]), 1.0)
        cell.peer.wait_trajectory_subscriber()
        since = time.monotonic()
        lead_s = 10.0  # (2 s: on a loaded machine the preview may come after the start)
        start = cell.peer.now_s() + lead_s
        cell.peer.publish_trajectory(NAMES, t, q, qd, qdd, start_s=start)
        time.sleep(0.3)  # (no joint_states yet: the node waits with it, commanding nothing)
        assert cell.peer.wait_for(lambda: (cell.publish_state(), _preview(cell.peer, since))[1] is not None, 15), \
            cell.node.output()
        status, stamp_s = _preview(cell.peer, since)
        assert level(status) == 0 and stamp_s < start, (status.message, stamp_s - start)
        assert cell.peer.wait_for(lambda: (cell.publish_state(), cell.peer.feedforward_past(start + t[-1] + 0.2))[1],
                                  30, 0.005), cell.node.output()
        accepted = latest_status(cell.peer, 'input validation', since)
        assert accepted is not None and values(accepted).get('trajectories_accepted') == '1', cell.node.output()
        said = [s.message for _, arr in cell.peer.diagnostics for s in arr.status] + cell.node.output().splitlines()
        assert not [m for m in said if 'clock jumped back' in m], [m for m in said if 'clock' in m]
        sampler = TrajectorySampler(robot.joint_names)
        sampler.set(JointTrajectoryData(NAMES, start, t, q, qd, qdd), start - lead_s, (Q_HOME, None, None))
        with cell.peer.lock:
            ff = [m for m in cell.peer.feedforward
                  if start + 0.01 < m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 < start + t[-1] - 0.01]
        assert len(ff) >= 10, f'only {len(ff)} feedforward messages during the trajectory'  # (of ~500)
        for m in ff:
            s = sampler.sample(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)
            np.testing.assert_allclose(m.position, s.q_rad, atol=1e-6)
            np.testing.assert_allclose(m.effort, dyn.torque(s.q_rad, s.qd_rad_s, s.qdd_rad_s2), atol=1e-3)
    finally:
        cell.close()


def test_a_far_future_trajectory_is_queued_and_a_later_one_replaces_it(cell, robot):
    """A trajectory stamped in 2038 is previewed as at once as one starting now (its wait is
    not evaluated row by row), its status says it is queued, and a trajectory stamped now,
    sent after it, is still taken (JTC: it replaces the queued one from its own start).
    Before, the first one's preview evaluated the whole wait at 500 Hz and the node took no
    other trajectory, for good."""
    cell.wait_efforts(5)
    t, q, qd, qdd = joint_trajectory(robot, Q_HOME, Q_HOME + np.radians([5, 0, 0, 0, 0, 0]), 2.0)
    since = time.monotonic()
    cell.peer.publish_trajectory(NAMES, t, q, qd, qdd, start_s=float(2**31 - 10))
    assert cell.peer.wait_for(lambda: (cell.publish_state(), _preview(cell.peer, since))[1] is not None, 30), \
        cell.node.output()
    status, _ = _preview(cell.peer, since)
    v = values(status)
    assert 'queued: starts in' in status.message and float(v['wait_s']) > 1e8, status.message
    assert int(v['samples']) < 2 * 1001, v['samples']  # the 2 s trajectory and a short lead-in
    later = time.monotonic()
    cell.peer.publish_trajectory(NAMES, t, q, qd, qdd, start_s=0.0)

    def taken():
        cell.publish_state()
        s = latest_status(cell.peer, 'input validation', later)
        return s is not None and values(s).get('trajectories_accepted') == '2'
    assert cell.peer.wait_for(taken, 30), cell.node.output()

    def previewed_now():
        s = latest_status(cell.peer, 'trajectory preview', later)
        return s is not None and values(s)['wait_s'] == '0'
    assert cell.peer.wait_for(previewed_now, 10), latest_status(cell.peer, 'trajectory preview', later)


def test_with_preview_reject_a_flip_is_refused_and_never_executed(ros_env, robot):
    """preview.on_jump reject: the predicted ERROR refuses the trajectory before it moves
    (input validation names the reason), the node goes on with what it did: the cycles over
    the trajectory's time compensate the measured state, never the trajectory's."""
    cell = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'trajectory_velocity_margin:=500.0',
                          '-p', 'joint_state_timeout_s:=2.0', '-p', 'preview.on_jump:=reject'])
    try:
        cell.peer.listen_state_topics()
        seam, window, t, start, since = _send_flip(cell, robot, 1.0)

        def refused():
            cell.publish_state()
            s = latest_status(cell.peer, 'input validation', since)
            return s is not None and 'preview predicts branch_flip' in s.message
        assert cell.peer.wait_for(refused, 30), cell.node.output()
        s = latest_status(cell.peer, 'input validation', since)
        assert level(s) == 2 and values(s)['trajectories_rejected'] == '1' and 'preview.on_jump' in s.message
        assert level(_preview(cell.peer, since)[0]) == 2
        assert cell.peer.wait_for(lambda: (cell.publish_state(), cell.peer.feedforward_past(start + t[-1] + 0.2))[1],
                                  30, 0.005), cell.node.output()
        # Every cycle from the start on (not only those inside its 0.4 s, which a node stalled
        # on a loaded machine may skip): executed, the trajectory would show in them, during it
        # or holding its last point after it. One at least: feedforward_past said so.
        with cell.peer.lock:
            during = [m for m in cell.peer.feedforward if start <= m.header.stamp.sec + m.header.stamp.nanosec * 1e-9]
        assert during, 'no feedforward from the trajectory\'s start on'
        for m in during:
            np.testing.assert_allclose(m.position, cell.q, atol=1e-12)  # the measured state, not the trajectory
    finally:
        cell.close()


def test_with_preview_reject_a_flip_past_the_horizon_is_refused_and_too_long_a_seam_too(ros_env, robot):
    """preview.on_jump reject evaluates a trajectory whole before it accepts it: a flip 125 s in
    (past the HORIZON_S of a preview under "warn") is refused; one over REJECT_MAX_S is
    refused with that reason. Before, the flip was accepted and would have run."""
    from rv12l_dynamics.engine.preview import HORIZON_S, REJECT_MAX_S

    cell = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'trajectory_velocity_margin:=500.0',
                          '-p', 'joint_state_timeout_s:=2.0', '-p', 'preview.on_jump:=reject'])
    try:
        seam, window, t = _jump_window(robot)
        q = seam.q[window]
        cell.q = q[0].copy()
        cell.wait_efforts(5)
        late = HORIZON_S + 5.0
        since = time.monotonic()
        cell.peer.publish_trajectory(NAMES, np.concatenate([[0.0], late + t]), np.vstack([q[:1], q]), start_s=0.0)

        def refused(words):
            cell.publish_state()
            s = latest_status(cell.peer, 'input validation', since)
            return s is not None and words in s.message
        assert cell.peer.wait_for(lambda: refused('preview predicts branch_flip'), 30), cell.node.output()
        since = time.monotonic()
        cell.peer.publish_trajectory(NAMES, [0.0, REJECT_MAX_S + 1.0], [q[0], q[0]], start_s=0.0)
        assert cell.peer.wait_for(lambda: refused(f'over the {REJECT_MAX_S:g} s'), 30), cell.node.output()
        s = latest_status(cell.peer, 'input validation', since)
        assert values(s)['trajectories_rejected'] == '2' and values(s)['trajectories_accepted'] == '0', s
    finally:
        cell.close()


def test_jump_in_trajectory_raises_warning_within_one_cycle(loose_cell, robot):
    """The paper's seam from its first initial configuration flips branch at t = 2.35 s."""
    cell = loose_cell
    seam, window, t, start, since = _send_flip(cell, robot, 3.0)  # (0.5: passed at load 18)
    jump_t = start + t[20]

    def continuity_statuses():
        return [s for _, s in cell.peer.statuses(since) if s.name == 'torque_node: trajectory continuity'
                and level(s) >= 1 and 'event.t_s' in values(s)]
    # Until the node's cycles are past the trajectory here (not this process's clock: on a loaded
    # machine the node's statuses may still be on their way), then for the status itself.
    cell.peer.wait_for(lambda: (cell.publish_state(), cell.peer.feedforward_past(start + t[-1] + 0.3))[1], 30, 0.005)
    cell.peer.wait_for(lambda: (cell.publish_state(), continuity_statuses())[1], 5, 0.005)
    continuity = continuity_statuses()
    assert continuity, f'no trajectory-continuity warning for the branch flip; the node said:\n{cell.node.output()}'
    first = continuity[0]
    event_t = float(values(first)['event.t_s'])
    # The spline between the two samples either side of the flip carries it; the detector
    # must see it at the first control cycle (2 ms) inside that interval.
    assert t[19] + start - 1e-6 <= event_t <= jump_t + 0.002 + 1e-6, (event_t - start, t[19], t[20])
    assert values(first)['event.kind'] == 'branch_flip'


def test_a_branch_flip_is_one_status_with_count_torques_remedy_and_an_error_in_the_log(loose_cell, robot):
    """Issue 14.6 over DDS: the flip's cycles make one incident. It goes out once by itself
    when it starts (not a burst of statuses), and the periodic sets carry the same status:
    count, demanded and commanded torques, time from the trajectory start, the remedy; the
    node's log has one ERROR line for it."""
    cell = loose_cell
    seam, window, t, start, since = _send_flip(cell, robot, 3.0)  # (0.5: passed at load 18)
    # Until a periodic set (1 Hz) after the flip has come.
    cell.peer.wait_for(lambda: (cell.publish_state(), cell.peer.feedforward_past(start + t[-1] + 1.5))[1], 30, 0.005)
    with cell.peer.lock:
        arrays = [arr for tm, arr in cell.peer.diagnostics if tm >= since]
    flip = [(arr, s) for arr in arrays for s in arr.status
            if s.name == 'torque_node: trajectory continuity' and level(s) >= 1]
    assert flip, f'no trajectory-continuity status; the node said:\n{cell.node.output()}'
    # The immediate array is the one without the OK statuses: one, with the flip's status once
    # in it (beside the status of another incident that started in the same cycle, if one did:
    # a late cycle serves every previewed event it passed, a joint-limit approach as well).
    immediate = [arr for arr, _ in flip if all(level(x) >= 1 for x in arr.status)]
    names = [[x.name for x in a.status] for a in immediate]
    assert len(immediate) == 1 and names[0].count('torque_node: trajectory continuity') == 1, names
    keys = {(values(s)['event.kind'], values(s)['event.t_s']) for _, s in flip}
    assert len(keys) == 1, keys  # every copy is the same incident
    last = flip[-1][1]
    v = values(last)
    assert v['event.kind'] == 'branch_flip' and v['event.count'] == '1' and int(v['event.cycles']) >= 1
    assert v['event.point'] == '20' and t[19] - 1e-6 <= float(v['event.t_from_start_s']) <= t[20] + 0.003
    assert abs(float(v['torque.commanded_nm.joint_1'])) <= 600.0
    assert 'demanded' in last.message and 'commanded' in last.message
    assert 'rv12l plan --advise' in last.message and 'rv12l plan --advise' in v['event.remedy']
    def errors_logged() -> list[str]:
        return [line for line in cell.node.output().splitlines() if '[ERROR]' in line and 'trajectory continuity' in line]
    cell.peer.wait_for(lambda: bool(errors_logged()), 10)  # (written beside the status: not raced)
    log = cell.node.output()
    errors = errors_logged()
    assert len(errors) == 1 and 'branch flip' in errors[0] and 'rv12l plan --advise' in errors[0], log


def test_stale_joint_states_hold_gravity_then_recover(ros_env, dyn):
    cell = Cell(ros_env, ['-p', 'control_rate_hz:=500.0'])  # joint_state_timeout_s 0.1 s
    try:
        _stale_joint_states_hold_gravity_then_recover(cell, dyn)
    finally:
        cell.close()


def _stale_joint_states_hold_gravity_then_recover(cell, dyn):
    cell.qd = np.array([0.2, 0.1, 0.0, 0.0, 0.0, 0.0])
    cell.wait_efforts(20)
    since = time.monotonic()
    # joint_states stop (timeout 0.1 s): the commands become gravity at the last position,
    # whenever the last ones before the hold have come (a fixed 0.6 s wait saw them late).
    held = dyn.gravity(cell.q)

    def holding():
        with cell.peer.lock:
            return np.allclose(cell.peer.efforts[-1][1], held, rtol=1e-9, atol=1e-9)
    assert cell.peer.wait_for(holding, 15), (cell.peer.efforts[-1][1], held)
    assert cell.peer.wait_for(lambda: (s := latest_status(cell.peer, 'input freshness', since)) is not None
                              and level(s) == 2, 5)
    assert 'stale' in latest_status(cell.peer, 'input freshness', since).message
    since = time.monotonic()
    expected = dyn.torque(cell.q, cell.qd, np.zeros(6))

    def recovered():  # (waited for while the states stream: a stall may hold gravity again)
        cell.publish_state()
        with cell.peer.lock:
            last = cell.peer.efforts[-1][1]
        s = latest_status(cell.peer, 'input freshness', since)
        return np.allclose(last, expected, rtol=1e-9, atol=1e-9) and s is not None and level(s) == 0
    assert cell.peer.wait_for(recovered, 15, 0.005), cell.node.output()


def test_stop_behaviour_publishes_nothing_when_stale(ros_env):
    c = Cell(ros_env, ['-p', 'stale_behavior:=stop', '-p', 'control_rate_hz:=500.0'])
    try:
        c.wait_efforts(10)
        # States stop: the commands stop 0.1 s later. Not counted over a fixed window (those of
        # the last fresh cycles may come late on a loaded machine): a quiet second must come,
        # which never does while the node commands at 500 Hz.
        def quiet_for(seconds):
            n, t = len(c.peer.efforts), time.monotonic()
            while time.monotonic() < t + seconds:
                time.sleep(0.02)
                if len(c.peer.efforts) != n:
                    return False
            return True
        deadline = time.monotonic() + 30
        while not quiet_for(1.0):
            assert time.monotonic() < deadline, 'efforts published with stale joint_states and stale_behavior stop'
        c.wait_efforts(10)
    finally:
        c.close()


def test_invalid_trajectories_are_rejected_and_the_old_one_stays(ros_env, robot):
    # joint_state_timeout_s 2 s: a test process stalled between two of its states (a loaded
    # machine) must not put the node on gravity hold, whose feedforward is the measured q.
    cell = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'joint_state_timeout_s:=2.0'])
    try:
        _invalid_trajectories_are_rejected_and_the_old_one_stays(cell, robot)
    finally:
        cell.close()


def _invalid_trajectories_are_rejected_and_the_old_one_stays(cell, robot):
    cell.wait_efforts(5)
    # 30 s long (3 s before): the check below must fall inside it however long a loaded machine
    # takes over the five refusals (it compares with the trajectory, which ends there).
    t, q, qd, qdd = joint_trajectory(robot, Q_HOME, Q_HOME + np.radians([30, 0, 0, 0, 0, 0]), 30.0, 0.05)
    start = cell.peer.now_s() + 0.2
    since = time.monotonic()
    cell.peer.publish_trajectory(NAMES, t, q, qd, qdd, start_s=start)

    def running():
        cell.publish_state()
        s = latest_status(cell.peer, 'input validation', since)
        return (s is not None and values(s)['trajectories_accepted'] == '1'
                and cell.peer.feedforward_past(start + 0.5))
    assert cell.peer.wait_for(running, 30, 0.005), cell.node.output()
    bad = {
        'non-increasing': (NAMES, [0.0, 0.5, 0.5], [Q_HOME] * 3, None),
        'NaN': (NAMES, [0.0, 0.5], [Q_HOME, np.full(6, np.nan)], None),
        'unknown joint': (('joint_1', 'joint_2', 'joint_3', 'joint_4', 'joint_5', 'wrist_9'), [0.0, 0.5], [Q_HOME] * 2, None),
        'lengths': (NAMES, [0.0, 0.5], [Q_HOME, Q_HOME[:4]], None),
        'past': (NAMES, [0.0, 0.5], [Q_HOME] * 2, cell.peer.now_s() - 100.0),
    }
    for count, (label, (names, times, pos, stamp)) in enumerate(bad.items(), start=1):
        since = time.monotonic()
        cell.peer.publish_trajectory(names, times, pos, start_s=stamp if stamp is not None else 0.0)

        def rejected():
            cell.publish_state()
            s = latest_status(cell.peer, 'input validation', since)
            return s is not None and values(s)['trajectories_rejected'] == str(count)
        assert cell.peer.wait_for(rejected, 15, 0.005), label
        status = latest_status(cell.peer, 'input validation', since)
        assert level(status) == 2 and 'trajectory rejected' in status.message, (label, status.message)
    # The first trajectory is still the one followed: the feedforward positions of the cycles
    # from now on are on it. (Not the last feedforward received: at load 10 that was stamped
    # before the trajectory took over, prepared 3.5 s after its start, as JTC takes a late one;
    # it was accepted before now, so it runs from before now.)
    t_check = cell.peer.now_s()
    assert cell.peer.wait_for(lambda: (cell.publish_state(), cell.peer.feedforward_past(t_check + 0.1))[1],
                              30, 0.005), cell.node.output()
    sampler = TrajectorySampler(robot.joint_names)
    sampler.set(JointTrajectoryData(NAMES, start, t, q, qd, qdd), start - 0.2, (Q_HOME, None, None))
    with cell.peer.lock:
        after = [m for m in cell.peer.feedforward if m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 >= t_check]
    assert after and t_check + 0.1 < start + t[-1]
    for m in after:
        ts = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        if ts < start + t[-1]:
            np.testing.assert_allclose(m.position, sampler.sample(ts).q_rad, atol=1e-6, err_msg=f'{ts - start:.3f} s in')


def test_nan_joint_states_never_reach_the_wire(cell, dyn):
    cell.wait_efforts(10)
    since = time.monotonic()
    for _ in range(50):
        cell.peer.publish_joint_state(NAMES, [math.nan] + list(Q_HOME[1:]), [])
        cell.peer.publish_joint_state(NAMES, list(Q_HOME[:5]) + [math.inf], [])
        cell.peer.publish_joint_state(NAMES, Q_HOME[:3], [])
        time.sleep(0.005)
    assert cell.peer.wait_for(
        lambda: (s := latest_status(cell.peer, 'input validation', since)) is not None and level(s) >= 1, 15)
    assert 'joint_states rejected' in latest_status(cell.peer, 'input validation', since).message
    with cell.peer.lock:
        assert all(np.all(np.isfinite(d)) for _, d in cell.peer.efforts)
    n0 = len(cell.peer.efforts)
    cell.wait_efforts(20)  # good states again, until 20 more commands have come
    with cell.peer.lock:
        assert all(np.all(np.isfinite(d)) for _, d in cell.peer.efforts)
        last = cell.peer.efforts[-1][1]
    assert len(cell.peer.efforts) > n0
    np.testing.assert_allclose(last, dyn.gravity(cell.q), rtol=1e-9, atol=1e-9)
    assert node_alive(cell)


def node_alive(cell) -> bool:
    return cell.node.alive()


def test_wrench_in_tool_and_base_frames(cell, dyn):
    cell.wait_efforts(5)
    w = np.array([30.0, -20.0, 80.0, 1.0, -2.0, 0.5])
    for frame_id, frame in (('tool0', 'tool'), ('base_link', 'base')):
        expected = dyn.torque(cell.q, cell.qd, np.zeros(6), w, frame)

        def commanded():  # (until the command carries this wrench: it may come late under load)
            cell.peer.publish_wrench(frame_id, w[:3], w[3:])
            cell.publish_state()
            with cell.peer.lock:
                last = cell.peer.efforts[-1][1] if cell.peer.efforts else None
            return last is not None and np.allclose(last, expected, rtol=1e-9, atol=1e-9)
        assert cell.peer.wait_for(commanded, 30, 0.005), cell.node.output()[-3000:]
        with cell.peer.lock:
            last = cell.peer.efforts[-1][1]
        np.testing.assert_allclose(last, expected, rtol=1e-9, atol=1e-9)
    since = time.monotonic()
    cell.peer.publish_wrench('camera_link', w[:3], w[3:])
    assert cell.peer.wait_for(lambda: (s := latest_status(cell.peer, 'input validation', since)) is not None
                              and "frame_id 'camera_link'" in s.message, 15)


def test_efforts_beyond_limits_are_clamped_and_reported(ros_env, dyn, robot):
    c = Cell(ros_env, ['-p', 'effort_limits_nm.joint_2:=100.0'])
    try:
        c.q = np.radians([0, 90, 0, 0, 0, 0])  # arm horizontal: joint 2 holds ~830 N m
        since = time.monotonic()
        c.wait_efforts(20)
        with c.peer.lock:
            last = c.peer.efforts[-1][1]
        assert abs(last[1]) == pytest.approx(100.0)
        assert c.peer.wait_for(lambda: (s := latest_status(c.peer, 'effort limits', since)) is not None
                               and level(s) == 1 and 'joint_2' in s.message, 5)
    finally:
        c.close()


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_shutdown_is_clean_and_quick(ros_env, sig):
    """Stopped in the middle of 1 kHz cycles that publish to a subscriber: no FATAL from a
    callback racing the shutdown (seen in about one stop in three with rclpy's own handlers)."""
    import threading

    for _ in range(3):
        c = Cell(ros_env, ['-p', 'control_rate_hz:=1000.0'])
        c.wait_efforts(5)
        streaming = threading.Event()
        streaming.set()

        def stream():
            while streaming.is_set():
                c.publish_state()
                time.sleep(0.002)
        t = threading.Thread(target=stream, daemon=True)
        t.start()
        time.sleep(0.3)
        code, seconds = c.node.stop(sig)
        streaming.clear()
        t.join()
        c.peer.close()
        out = c.node.output()
        # Ended by itself (stop() kills it after 10 s: code -9): quick enough, on a loaded
        # machine too (a bound of 3 s measured how busy the machine was).
        assert code == 0, (code, seconds, out)
        assert 'Traceback' not in out and 'FATAL' not in out and 'Exception' not in out, out


@pytest.mark.parametrize('executor', ['events', 'single_threaded'])
def test_shutdown_under_sim_time_with_the_clock_paused(ros_env, executor):
    """No /clock (a paused bag): SIGINT still ends the node (its stop check is on the steady clock)."""
    node = NodeProcess(ros_env, ['-p', 'use_sim_time:=true', '-p', f'executor:={executor}'])
    deadline = time.monotonic() + 20
    while 'commanding' not in node.output() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    code, seconds = node.stop(signal.SIGINT)
    # Ended by itself, not killed after stop()'s 10 s (a stop check on the paused ROS clock
    # never ends it): no shorter bound, which would measure the machine's load.
    assert code == 0, (code, seconds, node.output())


def test_a_second_signal_ends_the_node_at_once(ros_env):
    """Ctrl-C pressed twice: the second one ends the process by its default action, with no
    KeyboardInterrupt raised inside a callback (which the executor logged as FATAL)."""
    c = Cell(ros_env, ['-p', 'control_rate_hz:=1000.0'])
    try:
        c.wait_efforts(5)
        c.node.proc.send_signal(signal.SIGINT)
        time.sleep(0.02)
        c.node.proc.send_signal(signal.SIGINT)
        code = c.node.proc.wait(10)
        out = c.node.output()
        assert code in (0, -signal.SIGINT), (code, out)
        assert 'FATAL' not in out and 'Traceback' not in out and 'KeyboardInterrupt' not in out, out
    finally:
        c.close()


def test_namespace_per_cell(ros_env, dyn):
    c = Cell(ros_env, ['-r', '__ns:=/cell_7'], namespace='/cell_7')
    try:
        c.wait_efforts(10)
        with c.peer.lock:
            last = c.peer.efforts[-1][1]
        np.testing.assert_allclose(last, dyn.gravity(Q_HOME), rtol=1e-9, atol=1e-9)
    finally:
        c.close()


def test_colcon_built_torque_node(ros_env, colcon_install, dyn):
    exe = colcon_install / 'rv12l_dynamics' / 'lib' / 'rv12l_dynamics' / 'torque_node'
    assert exe.is_file()
    env = dict(ros_env)
    env['PYTHONPATH'] = str(next((colcon_install / 'rv12l_dynamics' / 'lib').glob('python3*/site-packages')))
    env['AMENT_PREFIX_PATH'] = str(colcon_install / 'rv12l_dynamics')
    c = Cell(env, command=[str(exe)])
    try:
        c.wait_efforts(10)
        with c.peer.lock:
            last = c.peer.efforts[-1][1]
        np.testing.assert_allclose(last, dyn.gravity(Q_HOME), rtol=1e-9, atol=1e-9)
    finally:
        c.close()


def set_parameters(peer, **params):
    """Set parameters of /torque_node over its parameter service; the results."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(peer.node, 'torque_node')
    assert client.wait_for_services(timeout_sec=10.0)
    return peer.call(lambda: client.set_parameters([Parameter(k.replace('__', '.'), value=v)
                                                    for k, v in params.items()])).results


def get_parameter_types(peer, *names):
    """The ParameterType of each named parameter of /torque_node, over its service."""
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(peer.node, 'torque_node')
    assert client.wait_for_services(timeout_sec=10.0)
    return [v.type for v in peer.call(lambda: client.get_parameters(list(names))).values]


def test_runtime_parameters_are_validated(cell, dyn, robot):
    from rv12l_dynamics.robot.payload import Payload

    cell.wait_efforts(10)
    bad = set_parameters(cell.peer, payload__mass_kg=-3.0)
    assert not bad[0].successful and 'payload.mass_kg' in bad[0].reason
    bad = set_parameters(cell.peer, jumps__torque_step_nm__joint_2=0.0)
    assert not bad[0].successful and 'torque_step_nm.joint_2' in bad[0].reason
    ro = set_parameters(cell.peer, control_rate_hz=100.0)
    assert not ro[0].successful
    bad = set_parameters(cell.peer, payload__mass_kg='heavy')
    assert not bad[0].successful and 'payload.mass_kg' in bad[0].reason
    # Limits can be tightened, not raised beyond what the drives give (the URDF's).
    bad = set_parameters(cell.peer, effort_limit_scale=5.0)
    assert not bad[0].successful and 'at most 1' in bad[0].reason
    bad = set_parameters(cell.peer, effort_limits_nm__joint_1=1e308)
    assert not bad[0].successful and 'URDF' in bad[0].reason
    ok = set_parameters(cell.peer, payload__mass_kg=4)  # an integer for a double: taken as 4.0
    assert ok[0].successful, ok[0].reason
    from rcl_interfaces.msg import ParameterType
    assert get_parameter_types(cell.peer, 'payload.mass_kg') == [ParameterType.PARAMETER_DOUBLE]
    lighter = InverseDynamics(robot.with_payload(Payload(mass_kg=4.0))).gravity(cell.q)

    def applied():  # the next commands are those of the lighter torch (whenever they come)
        cell.publish_state()
        with cell.peer.lock:
            last = cell.peer.efforts[-1][1]
        return np.allclose(last, lighter, rtol=1e-9, atol=1e-9)
    assert cell.peer.wait_for(applied, 10.0, 0.005), (cell.peer.efforts[-1][1], lighter)


def test_params_file_and_sim_time(ros_env, dyn):
    """With use_sim_time the node runs on /clock, as in a bag replay with `ros2 bag play --clock`."""
    from rosgraph_msgs.msg import Clock

    from ros_peer import REPO, to_time

    c = Cell(ros_env, ['--params-file', str(REPO / 'config' / 'rv12l.yaml'), '-p', 'use_sim_time:=true'])
    try:
        clock_pub = c.peer.node.create_publisher(Clock, '/clock', 10)
        sim_t = 1000.0
        end = time.monotonic() + 15.0
        while time.monotonic() < end and (len(c.peer.efforts) < 20 or len(c.peer.feedforward) < 5):
            sim_t += 0.01
            clock_pub.publish(Clock(clock=to_time(sim_t)))
            c.publish_state(stamp_s=sim_t)
            time.sleep(0.01)
        assert len(c.peer.efforts) >= 20, c.node.output()
        with c.peer.lock:
            stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in c.peer.feedforward]
        assert 1000.0 < stamps[-1] <= sim_t + 1e-6, 'feedforward is stamped on the simulated clock'
    finally:
        c.close()


def _state_indices(efforts, expected):
    """For each effort command, the index of the joint state whose torque it is (None: none)."""
    out = []
    for data in efforts:
        err = np.abs(expected - np.asarray(data)).max(axis=1)
        k = int(np.argmin(err))
        out.append(k if err[k] < 1e-6 else None)
    return out


def test_cycle_on_joint_states(ros_env, dyn):
    """cycle_trigger joint_states: one cycle per message while they are fresh, gravity hold at
    the control rate once they stop, and one per message again when they are back.

    Each message has its own position, so each command says which message it answers: the
    assertions are on that correspondence, not on counts within a time window (a loaded
    machine may delay or merge deliveries, never add cycles). joint_state_timeout_s is 3 s so
    that a stalled test process does not make the states stale while it publishes (a hold
    cycle there answers the last state again: a state answered twice)."""
    c = Cell(ros_env, ['-p', 'cycle_trigger:=joint_states', '-p', 'control_rate_hz:=1000.0',
                       '-p', 'joint_state_timeout_s:=3.0'])

    def burst(offsets):
        qs = [Q_HOME + np.array([0.0, d, 0.0, 0.0, 0.0, 0.0]) for d in offsets]
        expected = np.array([dyn.torque(q, np.zeros(6), np.zeros(6)) for q in qs])
        n0 = len(c.peer.efforts)
        for q in qs:
            c.q = q
            c.publish_state()
            time.sleep(0.004)
        assert c.peer.wait_for(
            lambda: len(c.peer.efforts) > n0
            and np.allclose(c.peer.efforts[-1][1], expected[-1], atol=1e-6), 15.0), c.node.output()
        with c.peer.lock:
            got = [data for _, data in c.peer.efforts[n0:]]
        return _state_indices(got, expected)

    try:
        c.wait_efforts(5)
        time.sleep(0.05)
        first = burst(np.linspace(0.001, 0.1, 100))
        # Once the first message is taken, every command answers one of the messages, in order,
        # none twice: no timer cycles. Before it, a loaded machine may still deliver commands of
        # the states wait_efforts published (they answer no message of the burst).
        first_new = next(i for i, k in enumerate(first) if k is not None)
        assert None not in first[first_new:], first
        seen = [k for k in first if k is not None]
        assert seen == sorted(set(seen)) and seen[-1] == 99, first
        # Once they are stale the watchdog takes over: gravity hold at the last position.
        n_hold = len(c.peer.efforts)
        assert c.peer.wait_for(lambda: len(c.peer.efforts) >= n_hold + 50, 15.0), c.node.output()
        with c.peer.lock:
            hold = [data for _, data in c.peer.efforts[n_hold:n_hold + 50]]
        last = c.peer.efforts[n_hold - 1][1]
        for data in hold:
            np.testing.assert_allclose(data, last, atol=1e-9)
        # Back again: one command per message, the hold timer stopped.
        second = burst(np.linspace(-0.001, -0.1, 100))
        rest = [k for k in second if k is not None]
        assert rest == sorted(set(rest)) and rest[-1] == 99, second
        # Hold cycles (the old torque) only before the first new message was taken.
        first_new = next(i for i, k in enumerate(second) if k is not None)
        assert None not in second[first_new:], second
    finally:
        c.close()


def test_another_robot_from_its_urdf(ros_env):
    """A UR5e-like URDF with a positioner beside it: its own joints, limits and thresholds."""
    from ros_peer import REPO

    urdf = REPO / 'test' / 'data' / 'ur5e_like.urdf'
    ur = RobotModel(urdf)
    c = Cell(ros_env, ['-p', f'urdf_path:={urdf}', '-p', 'payload.mass_kg:=2.0'])
    try:
        c.names = list(ur.joint_names)
        c.q = np.radians([10, -60, 45, -30, 80, 20])
        c.wait_efforts(10)
        with c.peer.lock:
            last = c.peer.efforts[-1][1]
        from rv12l_dynamics.robot.payload import Payload
        expected = InverseDynamics(ur.with_payload(Payload(mass_kg=2.0))).gravity(c.q)
        np.testing.assert_allclose(last, expected, rtol=1e-9, atol=1e-9)
        ok = set_parameters(c.peer, **{f'jumps__torque_step_nm__{ur.joint_names[1]}': 20.0})  # stricter than its 30
        assert ok[0].successful, ok[0].reason
    finally:
        c.close()


def test_bad_params_file_stops_the_node_with_the_reason(ros_env, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('torque_node:\n  ros__parameters:\n    control_rate_hz: -5.0\n')
    node = NodeProcess(ros_env, ['--params-file', str(bad)])
    assert node.proc.wait(20) == 2
    assert 'control_rate_hz' in node.output() and 'Traceback' not in node.output()


@pytest.mark.parametrize('old, new, message', [
    # Ran, with urdfdom's "Could not parse inertial element" on stderr: -674.6 N m on joint_2 for -825.9.
    ('<mass value="45"/>', '<mass value="45kg"/>', "link 'link_2': <mass value=\"45kg\"> is not a number"),
    # Stopped, blamed on a jump threshold: "torque_step_nm.joint_2 must be positive".
    ('velocity="2.4" effort="1200"', 'velocity="2.4" effort="0"', "joint 'joint_2': <limit effort=\"0\"> must be > 0"),
])
def test_a_urdf_mistake_stops_the_node_with_one_line(ros_env, mutated_urdf, old, new, message):
    bad = mutated_urdf(old, new)
    code, lines = NodeProcess(ros_env, ['-p', f'urdf_path:={bad}']).exit_lines()
    assert code == 2 and lines == [f'torque_node: error: URDF {bad}: {message}'], lines


def test_integers_are_taken_for_double_parameters(ros_env, tmp_path, dyn, robot):
    """`control_rate_hz:=1000` or `mass_kg: 4` in a params file: what people type for a double."""
    from rv12l_dynamics.robot.payload import Payload

    params = tmp_path / 'ints.yaml'
    params.write_text('torque_node:\n  ros__parameters:\n    payload:\n      mass_kg: 4\n'
                      '      com_m: [0, 0, 0]\n')
    c = Cell(ros_env, ['-p', 'control_rate_hz:=250', '--params-file', str(params)])
    try:
        c.wait_efforts(10)
        assert 'at 250 Hz' in c.node.output()
        from rcl_interfaces.msg import ParameterType
        # Stored as doubles, as declared (control_rate_hz is read-only: kept as given).
        assert get_parameter_types(c.peer, 'payload.mass_kg', 'payload.com_m') == [
            ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY]
        with c.peer.lock:
            last = c.peer.efforts[-1][1]
        lighter = InverseDynamics(robot.with_payload(Payload(mass_kg=4.0, com_m=(0.0, 0.0, 0.0))))
        np.testing.assert_allclose(last, lighter.gravity(c.q), rtol=1e-9, atol=1e-9)
    finally:
        c.close()


def test_arguments_rcl_refuses_stop_the_node_with_the_reason(ros_env):
    """rcl's own parser refuses `[0,0,-9.81]` (integers and doubles in one array)."""
    node = NodeProcess(ros_env, ['-p', 'gravity_m_s2:=[0,0,-9.81]'])
    assert node.proc.wait(30) == 2
    out = node.output()
    assert 'ROS 2 refused the arguments' in out and 'Sequence should be of same type' in out, out
    assert 'Traceback' not in out, out


def test_a_mistyped_joint_parameter_stops_the_node_with_the_reason(ros_env, tmp_path):
    """`joint1` for `joint_1`: rclpy would drop it and the URDF limit would stay in force unseen."""
    typo = tmp_path / 'typo.yaml'
    typo.write_text('torque_node:\n  ros__parameters:\n    effort_limits_nm:\n      joint1: 100.0\n'
                    '    control_rate: 100.0\n')
    node = NodeProcess(ros_env, ['--params-file', str(typo)])
    assert node.proc.wait(30) == 2
    out = node.output()
    assert 'effort_limits_nm.joint1 names no joint of the chain' in out and 'Traceback' not in out, out


def test_a_parameter_of_the_wrong_type_stops_the_node_with_the_reason(ros_env):
    for override, name in (('executor:=3', 'executor'), ('control_rate_hz:=fast', 'control_rate_hz')):
        node = NodeProcess(ros_env, ['-p', override])
        assert node.proc.wait(20) == 2, node.output()
        assert name in node.output() and 'Traceback' not in node.output(), node.output()


def _policies(pid: int) -> list[int]:
    """SCHED_* policy of each thread of a process (field 41 of /proc/<pid>/task/<tid>/stat)."""
    from pathlib import Path

    out = []
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            out.append(int(task.joinpath('stat').read_text().rsplit(')', 1)[1].split()[38]))
        except (FileNotFoundError, ProcessLookupError):
            pass  # a thread that just ended
    return out


def _schedules(pid: int) -> dict[str, set[tuple[int, int]]]:
    """Thread name (comm) -> the (SCHED_* policy, real-time priority) of the threads of that name."""
    from pathlib import Path

    out: dict[str, set[tuple[int, int]]] = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            comm, fields = task.joinpath('stat').read_text().rsplit(')', 1)
            fields = fields.split()
            out.setdefault(comm.split('(', 1)[1], set()).add((int(fields[38]), int(fields[37])))
        except (FileNotFoundError, ProcessLookupError):
            pass  # a thread that just ended
    return out


def test_thread_priority_puts_the_node_under_sched_fifo(ros_env):
    """Every thread under SCHED_FIFO at thread_priority, the trajectory worker one below: at the
    loop's priority (it set itself to normal scheduling before main() put every thread at the
    loop's) it kept its core through a whole preparation."""
    import os

    from rv12l_dynamics.ros.torque_node import WORKER_THREAD_NAME

    c = Cell(ros_env, ['-p', 'thread_priority:=10'])
    try:
        c.wait_efforts(5)
        policies = _policies(c.node.proc.pid)
        if os.geteuid() == 0:  # root here (CI): allowed, every thread FIFO (1)
            assert policies and set(policies) == {1}, policies
            schedules = _schedules(c.node.proc.pid)
            assert schedules.pop(WORKER_THREAD_NAME, None) == {(1, 9)}, _schedules(c.node.proc.pid)
            assert set().union(*schedules.values()) == {(1, 10)}, schedules
        else:  # not allowed: said once, normal scheduling, still commanding
            assert 'could not enable SCHED_FIFO' in c.node.output() and set(policies) == {0}
    finally:
        c.close()


def test_sched_fifo_refused_is_a_reason_not_a_crash():
    from rv12l_dynamics.ros.torque_node import configure_sched_fifo

    assert configure_sched_fifo(0) is None
    reason = configure_sched_fifo(100)  # beyond SCHED_FIFO's 1-99: refused by the kernel
    assert reason is not None and 'thread_priority:=0' in reason


def _affinities(pid: int) -> list[str]:
    """Cpus_allowed_list of each thread of a process."""
    from pathlib import Path

    out = []
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            out += [line.split(':', 1)[1].strip() for line in task.joinpath('status').read_text().splitlines()
                    if line.startswith('Cpus_allowed_list:')]
        except (FileNotFoundError, ProcessLookupError):
            pass
    return out


def test_cpu_affinity_binds_every_thread_of_the_node(ros_env):
    import os

    core = max(os.sched_getaffinity(0))  # one this process may use
    c = Cell(ros_env, ['-p', f'cpu_affinity:={core}'])
    try:
        c.wait_efforts(5)
        cores = _affinities(c.node.proc.pid)
        assert len(cores) > 3 and set(cores) == {str(core)}, cores  # DDS and executor threads too
    finally:
        c.close()


def test_cpu_affinity_refused_is_a_reason_not_a_crash():
    import os

    from rv12l_dynamics.ros.torque_node import configure_cpu_affinity

    before = os.sched_getaffinity(0)
    assert configure_cpu_affinity(-1) is None
    reason = configure_cpu_affinity(4096)  # no such core
    assert reason is not None and 'runs unbound' in reason
    assert os.sched_getaffinity(0) == before


def test_unheard_state_topics_are_not_computed(ros_env):
    """In the node's own process (real rclpy, no DDS peer): with nobody on ~/torque_terms the
    cycle leaves the eq. 2 breakdown uncomputed; once somebody subscribes it is computed."""
    import rclpy
    from rclpy.context import Context
    from std_msgs.msg import Float64MultiArray

    from rv12l_dynamics.robot.dynamics import TorqueTerms
    from rv12l_dynamics.ros.torque_node import TorqueNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    try:
        node = TorqueNode(context=ctx)
        p = node.pipeline

        def cycles(n):
            for _ in range(n):
                now = node.now_s()
                p.joint_state(NAMES, Q_HOME, np.full(6, 0.1), now, now)
                node._on_cycle()
            return p.last

        def look_again():  # as if 1/LISTENERS_PER_S had passed
            node._listen_next = -math.inf

        last = cycles(3)
        assert last.publish and callable(last.breakdown)
        listener = node.create_subscription(Float64MultiArray, '~/torque_terms', lambda m: None, 10)
        assert node.terms_pub.get_subscription_count() == 1
        look_again()
        assert isinstance(cycles(1).breakdown, TorqueTerms)
        node.destroy_subscription(listener)
        look_again()
        assert callable(cycles(2).breakdown)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_diagnostics_period_changes_at_run_time(ros_env):
    """In the node's process (real rclpy): a new diagnostics.period_s is in force at once."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from rv12l_dynamics.ros.torque_node import TorqueNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    try:
        node = TorqueNode(context=ctx)
        p, sent = node.pipeline, []
        node._send = lambda statuses: sent.append((node.now_s(), len(statuses)))

        def run(seconds):
            end = node.now_s() + seconds
            while node.now_s() < end:
                now = node.now_s()
                p.joint_state(NAMES, Q_HOME, np.zeros(6), now, now)
                node._on_cycle()
                time.sleep(0.002)

        run(0.3)
        assert node.set_parameters([Parameter('diagnostics.period_s', value=0.05)])[0].successful
        sent.clear()
        end = time.monotonic() + 30

        def full():  # the periodic full sets' times, s
            return [t for t, n in sent if n >= 5]
        while len(full()) < 6 and time.monotonic() < end:
            run(0.1)
        gaps = np.diff(full())
        # Every 0.05 s: the shortest of five gaps well under the old 1 s period (not a count in a
        # fixed 0.5 s, which a process stalled on a loaded machine does not fill).
        assert len(gaps) >= 5 and gaps.min() < 0.5, sent
        assert node.schedule.period_s == 0.05
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def _started_output(node, text='commanding', timeout_s=30.0) -> str:
    """The node's output once `text` (and the start-up line) is in it, or the time is up."""
    deadline = time.monotonic() + timeout_s
    while not ('commanding' in node.output() and text in node.output()) and node.alive() \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    return node.output()


def test_params_file_under_a_namespace(ros_env, tmp_path):
    """The README's `--params-file ... -r __ns:=/cell_1`: a `/**/torque_node:` section (the
    shipped file's form) applies there; a `torque_node:` one does not (rcl's rule: the root
    namespace only), and neither does a misspelled one: the node says so, naming the sections
    and its own full name, instead of running on its defaults unseen."""
    body = '  ros__parameters:\n    payload:\n      mass_kg: 8.0\n'
    cases = {'/**/torque_node': 'payload 8 kg', 'torque_node': 'the node /torque_node only',
             'torque_nod': 'looks like a misspelling of "torque_node"'}
    for key, expected in cases.items():
        params = tmp_path / f'{key.strip("/*").replace("/", "_")}.yaml'
        params.write_text(f'{key}:\n{body}')
        node = NodeProcess(ros_env, ['--params-file', str(params), '-r', '__ns:=/cell_1'])
        try:
            out = _started_output(node, expected)
            assert expected in out, out
            if key != '/**/torque_node':
                assert 'has no section for the node /cell_1/torque_node' in out and 'payload 12 kg' in out, out
                assert 'NOT applied' in out, out
            else:
                assert 'has no section' not in out, out
        finally:
            node.stop()


def test_the_shipped_params_file_applies_in_a_namespace(ros_env, tmp_path):
    from ros_peer import REPO

    text = (REPO / 'config' / 'rv12l.yaml').read_text().replace('mass_kg: 12.0', 'mass_kg: 7.5')
    assert 'mass_kg: 7.5' in text
    params = tmp_path / 'cell.yaml'
    params.write_text(text)
    node = NodeProcess(ros_env, ['--params-file', str(params), '-r', '__ns:=/cell_1'])
    try:
        out = _started_output(node)
        assert 'payload 7.5 kg' in out and 'has no section' not in out, out
    finally:
        node.stop()


# -- the joint_trajectory_controller route (issue 15 item 4) -------------------------------

def _ns_of(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _controller_trajectories(cell, count=1, timeout_s=15.0):
    """What came on joint_trajectory_controller/joint_trajectory once `count` have."""
    def arrived():
        cell.publish_state()
        with cell.peer.lock:
            return len(cell.peer.controller_trajectories) >= count
    assert cell.peer.wait_for(arrived, timeout_s, 0.005), (
        f'nothing on joint_trajectory_controller/joint_trajectory; the node said:\n{cell.node.output()}')
    with cell.peer.lock:
        return list(cell.peer.controller_trajectories)


def _accepted(cell, count, since):
    def seen():
        cell.publish_state()
        s = latest_status(cell.peer, 'input validation', since)
        return s is not None and values(s)['trajectories_accepted'] == str(count)
    assert cell.peer.wait_for(seen, 15, 0.005), cell.node.output()


def _controller_route_trajectory(cell, robot, dyn):
    """Send a refused trajectory then a good one; check what a JTC gets: the good one alone, at
    100 Hz (outputs.trajectory_rate_hz's default) with every point sent, efforts = RNEA."""
    since = time.monotonic()
    # Refused at its limits (joint_1 over its speed limit): the controller must never see it.
    cell.peer.publish_trajectory(NAMES, [0.0, 0.05], [Q_HOME, Q_HOME + np.radians([60, 0, 0, 0, 0, 0])])

    def rejected():
        cell.publish_state()
        s = latest_status(cell.peer, 'input validation', since)
        return s is not None and values(s)['trajectories_rejected'] == '1'
    assert cell.peer.wait_for(rejected, 15, 0.005), cell.node.output()
    t, q, qd, qdd = joint_trajectory(robot, Q_HOME, Q_HOME + np.radians([20, -10, 15, 30, -20, 40]), 1.0, 0.05)
    start = cell.peer.now_s() + 0.5
    cell.peer.publish_trajectory(NAMES, t, q, qd, qdd, start_s=start)
    got = _controller_trajectories(cell)
    # (the refused one came first on the same reliable topic: had it been sent, it would be here first)
    assert len(got) == 1, [len(m.points) for m in got]
    msg = got[0]
    # The stamp as sent, to the float resolution of an epoch time in s (0.24 us).
    assert abs(_ns_of(msg.header.stamp) - round(start * 1e9)) < 1000
    assert tuple(msg.joint_names) == NAMES
    t_ns = np.array([_ns_of(p.time_from_start) for p in msg.points])
    assert len(t_ns) == 101 and np.diff(t_ns).max() == 10_000_000 and np.diff(t_ns).min() == 10_000_000
    given = np.searchsorted(t_ns, np.round(t * 1e9).astype(np.int64))
    np.testing.assert_array_equal(t_ns[given], np.round(t * 1e9))
    pts = {f: np.array([list(getattr(p, f)) for p in msg.points])
           for f in ('positions', 'velocities', 'accelerations', 'effort')}
    np.testing.assert_allclose(pts['positions'][given], q, atol=1e-12)
    assert np.abs(pts['accelerations']).max() > 0.1 and np.abs(pts['velocities']).max() > 0.1
    expected = np.array([dyn.torque(*row) for row in zip(pts['positions'], pts['velocities'], pts['accelerations'])])
    np.testing.assert_allclose(pts['effort'], expected, rtol=1e-9, atol=1e-9)
    return msg


def test_an_accepted_trajectory_goes_to_joint_trajectory_controller_with_its_efforts(cell, robot, dyn):
    cell.wait_efforts(5)
    _controller_route_trajectory(cell, robot, dyn)
    # Which routes the node feeds is fixed at start-up: neither is switched off (or on) at run time.
    results = set_parameters(cell.peer, outputs__joint_trajectory_controller=False, outputs__effort_commands=False,
                             outputs__trajectory_rate_hz=500.0)
    assert not any(r.successful for r in results), [r.reason for r in results]
    assert all('read-only' in r.reason or 'read only' in r.reason.lower() for r in results), [r.reason for r in results]


@pytest.mark.parametrize('receiver', ['process', 'node'])
def test_effort_commands_off_leaves_the_controller_route(ros_env, robot, dyn, receiver):
    """outputs.effort_commands false: nobody publishes effort_controller/commands (no publisher
    at all), the cycles go on (~/feedforward), and the JTC gets its trajectory: from the
    receiver process when there is one (inputs.trajectory_receiver process, the default: its
    big publication would stall the loop), else from the node. The node counts the receiver's
    publisher as its own (no ERROR 'another publisher' on the one command output in use)."""
    c = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'joint_state_timeout_s:=2.0',
                       '-p', 'outputs.effort_commands:=false', '-p', f'inputs.trajectory_receiver:={receiver}'])
    try:
        def cycling():
            c.publish_state()
            return len(c.peer.feedforward) >= 20
        assert c.peer.wait_for(cycling, 15, 0.005), c.node.output()
        assert c.peer.publishers_of('effort_controller/commands') == []
        assert not c.peer.efforts
        since = time.monotonic()
        _controller_route_trajectory(c, robot, dyn)
        publisher = '/torque_node_trajectory_receiver' if receiver == 'process' else '/torque_node'
        assert c.peer.publishers_of('joint_trajectory_controller/joint_trajectory') == [publisher]

        def checked():
            c.publish_state()
            return latest_status(c.peer, 'command publishers', since) is not None
        assert c.peer.wait_for(checked, 15, 0.005), c.node.output()
        status = latest_status(c.peer, 'command publishers', since)
        assert level(status) == 0, status.message
        assert status.message == 'sole publisher on /joint_trajectory_controller/joint_trajectory', status.message
    finally:
        c.close()


def test_the_controller_trajectory_is_switched_off_by_its_parameter(ros_env, robot):
    c = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'joint_state_timeout_s:=2.0',
                       '-p', 'outputs.joint_trajectory_controller:=false'])
    try:
        c.wait_efforts(5)
        since = time.monotonic()
        t, q, qd, qdd = joint_trajectory(robot, Q_HOME, Q_HOME + np.radians([20, -10, 15, 30, -20, 40]), 1.0, 0.05)
        c.peer.publish_trajectory(NAMES, t, q, qd, qdd, start_s=c.peer.now_s() + 0.3)
        _accepted(c, 1, since)
        # No publisher on the topic at all (not a silent one), so nothing can come on it.
        assert c.peer.publishers_of('joint_trajectory_controller/joint_trajectory') == []
        assert c.peer.publishers_of('effort_controller/commands') == ['/torque_node']
        assert not c.peer.controller_trajectories
    finally:
        c.close()


def test_both_outputs_off_is_a_monitor_and_says_so(ros_env):
    """outputs.effort_commands and outputs.joint_trajectory_controller false: the node commands
    nothing and its log says so (before: "commanding joint_1 ... at 500 Hz"), one WARN naming
    both parameters; the cycles go on (~/feedforward)."""
    c = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'joint_state_timeout_s:=2.0',
                       '-p', 'outputs.effort_commands:=false', '-p', 'outputs.joint_trajectory_controller:=false'])
    try:
        def cycling():
            c.publish_state()
            return len(c.peer.feedforward) >= 20
        assert c.peer.wait_for(cycling, 15, 0.005), c.node.output()
        lines = c.node.output().splitlines()
        assert not any('commanding joint_1' in line for line in lines), lines
        assert any('monitoring (commanding nothing) joint_1' in line for line in lines), lines
        warned = [line for line in lines if '[WARN]' in line and 'are both false' in line]
        assert len(warned) == 1 and 'outputs.joint_trajectory_controller' in warned[0], lines
        assert c.peer.publishers_of('effort_controller/commands') == []
        assert c.peer.publishers_of('joint_trajectory_controller/joint_trajectory') == []
    finally:
        c.close()


def test_the_controller_trajectory_on_the_nodes_own_input_stops_it_with_the_reason(ros_env):
    node = NodeProcess(ros_env, ['-r', 'joint_trajectory:=joint_trajectory_controller/joint_trajectory'])
    try:
        node.proc.wait(30)
    finally:
        node.stop()
    assert node.proc.returncode == 2, node.output()
    assert 'would take its own output' in node.output() and 'Traceback' not in node.output(), node.output()


def test_a_gravity_typo_stops_the_node_with_one_line(ros_env):
    """`gravity_m_s2: [0.0, 0.0, -98.0665]` (a decimal point off): the node ran and commanded
    ten times the gravity torques (clamped at the effort limits)."""
    code, lines = NodeProcess(ros_env, ['-p', 'gravity_m_s2:=[0.0,0.0,-98.0665]']).exit_lines()
    assert code == 2 and len(lines) == 1 and 'parameter gravity_m_s2: its length must be' in lines[0], lines


def test_a_params_file_giving_a_key_twice_stops_the_node(ros_env, tmp_path):
    """`control_rate_hz` pasted twice: rcl keeps the last (5 Hz), and the node ran on it, silently."""
    twice = tmp_path / 'twice.yaml'
    twice.write_text('torque_node:\n  ros__parameters:\n    control_rate_hz: 500.0\n    control_rate_hz: 5.0\n')
    code, lines = NodeProcess(ros_env, ['--params-file', str(twice)]).exit_lines()
    assert code == 2 and len(lines) == 1 and "key 'control_rate_hz' given twice (line 4)" in lines[0], lines
