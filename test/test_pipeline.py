"""TorquePipeline without ROS: the node's split cycle (command, publish, check) is cycle()."""

from __future__ import annotations

import numpy as np
import pytest

from rv12l_dynamics.engine import diagnostics
from rv12l_dynamics import paper
from rv12l_dynamics.engine.pipeline import PipelineConfig, TorquePipeline
from rv12l_dynamics.planning.planner import plan_seam
from rv12l_dynamics.engine.trajectory import JointTrajectoryData


def test_command_then_check_is_cycle_on_a_seam_that_jumps(robot):
    """The node puts the effort command out between command() and check(); the torques and
    the events must be those of cycle(), cycle for cycle."""
    seam = plan_seam(robot, *paper.SEAM_START, *paper.SEAM_END, paper.SEAM_DURATION_S, paper.SEAM_DT_S,
                     q_start_deg=paper.SEAM_Q0_JUMP_DEG, with_torques=False)
    traj = JointTrajectoryData(robot.joint_names, 10.0, seam.t_s - seam.t_s[0], seam.q, seam.qd, seam.qdd)
    # The branch change is 235 times the speed limit: refused by default; let through here,
    # so that the detector sees it.
    whole, split = (TorquePipeline(robot, PipelineConfig(trajectory_velocity_margin=1e3)) for _ in range(2))
    for p in (whole, split):
        p.joint_state(robot.joint_names, seam.q[0], np.zeros(6), 9.9, 9.9)
        assert p.trajectory(traj, 9.9) is None
    kinds = []
    for k, now_s in enumerate(np.arange(10.0, 10.0 + seam.t_s[-1] - seam.t_s[0], 0.002)):
        if k % 5 == 0:  # fresh joint_states every 10 ms
            for p in (whole, split):
                p.joint_state(robot.joint_names, seam.q[0], np.zeros(6), now_s, now_s)
        a = whole.cycle(now_s)
        b = split.command(now_s)
        # The trajectory was evaluated whole when it came: the cycle serves its events, the
        # detector does not run.
        assert b.publish and b.predicted and not b.unchecked
        np.testing.assert_array_equal(a.tau_nm, b.tau_nm)
        events = split.check(b, now_s)
        assert events is b.events and split.check(b, now_s) is b.events  # once only
        assert [(e.kind, e.joint, e.cause) for e in events] == [(e.kind, e.joint, e.cause) for e in a.events]
        kinds += [e.kind.value for e in events]
    assert 'branch_flip' in kinds or 'position_jump' in kinds or 'velocity' in kinds, kinds


def test_a_cycle_takes_the_breakdown_its_block_computed_for_its_sample(robot):
    """Bag replay's fast path hands the cycles the pipeline runs itself the block's breakdown
    of their sample (CycleBlock.computed): taken for that very sample, bit for bit what the
    cycle computes itself; another sample's is not taken."""
    rng = np.random.default_rng(5)
    q, qd = rng.uniform(-1.0, 1.0, (4, 6)), rng.uniform(-1.0, 1.0, (4, 6))
    now = 10.0 + 0.001 * np.arange(4)
    own, took = TorquePipeline(robot), TorquePipeline(robot)
    cb = took.command_block(now, q, qd, now - 1e-4, now - 1e-4)
    for k in range(4):
        for p in (own, took):
            p.joint_state(robot.joint_names, q[k], qd[k], now[k] - 1e-4, now[k] - 1e-4)
        a = own.command(now[k])
        other = took.command(now[k], cb.computed((k + 1) % 4))
        assert callable(other.breakdown)  # not this sample's: computed as usual
        row = cb.computed(k)
        b = took.command(now[k], row)
        assert b.breakdown is row.terms
        assert a.tau_rnea_nm.tobytes() == b.tau_rnea_nm.tobytes()
        for name in ('tau', 'inertial', 'coriolis_centrifugal', 'gravity', 'external'):
            assert getattr(a.terms, name).tobytes() == getattr(b.terms, name).tobytes(), name


@pytest.mark.parametrize('wrench_from_s, horizon_s', [(None, None), (12.36, None), (None, 0.25)])
def test_the_cycles_serve_the_events_the_per_cycle_detector_finds(robot, wrench_from_s, horizon_s, monkeypatch):
    """With the preview (the default) the cycles take the trajectory's events from its
    evaluation; without (control_rate_hz 0) the detector checks each cycle: the same events,
    at the same cycles, with the same torques (bit for bit: the cycle still samples and
    computes its own). A wrench from wrench_from_s on (just after the flip) makes the checks
    live again: the detector goes on from the preview's state there. A seam longer than the
    preview at receipt (horizon_s, preview.HORIZON_S) is served all along too: its
    evaluation goes on a chunk at a time as the cycles need it (the node's worker keeps it ahead)."""
    if horizon_s is not None:
        from rv12l_dynamics.engine import preview

        monkeypatch.setattr(preview, 'HORIZON_S', horizon_s)
        monkeypatch.setattr(preview, 'CHUNK_ROWS', 97)  # chunks end anywhere: the same events
    seam = plan_seam(robot, *paper.SEAM_START, *paper.SEAM_END, paper.SEAM_DURATION_S, paper.SEAM_DT_S,
                     q_start_deg=paper.SEAM_Q0_JUMP_DEG, with_torques=False)
    traj = JointTrajectoryData(robot.joint_names, 10.0, seam.t_s - seam.t_s[0], seam.q, seam.qd, seam.qdd)
    served = TorquePipeline(robot, PipelineConfig(trajectory_velocity_margin=1e3))
    live = TorquePipeline(robot, PipelineConfig(trajectory_velocity_margin=1e3, control_rate_hz=0.0))
    for p in (served, live):
        p.joint_state(robot.joint_names, seam.q[0], np.zeros(6), 9.9, 9.9)
        assert p.trajectory(traj, 9.9) is None
    assert served.preview is not None and live.preview is None
    if horizon_s is not None:
        assert served.evaluations[1].end_s == pytest.approx(10.0 + horizon_s)  # the rest to come
    found = {id(p): [] for p in (served, live)}
    for k, now_s in enumerate(np.arange(10.0, 10.0 + seam.t_s[-1] - seam.t_s[0] + 0.5, 0.002)):
        if k % 5 == 0:
            for p in (served, live):
                p.joint_state(robot.joint_names, seam.q[0], np.zeros(6), now_s, now_s)
                if wrench_from_s is not None and now_s >= wrench_from_s:
                    p.tool_wrench('', [0.0, 0.0, -20.0], [0.0, 0.0, 0.0], now_s, now_s)
        a, b = served.cycle(now_s), live.cycle(now_s)
        assert a.tau_nm.tobytes() == b.tau_nm.tobytes() and not b.predicted
        wrench = wrench_from_s is not None and now_s >= wrench_from_s
        assert a.predicted == (a.source == 'trajectory' and not wrench)
        for p, r in ((served, a), (live, b)):
            found[id(p)] += [(k, e.kind, e.joint, e.cause, e.severity) for e in r.events]
    assert found[id(served)] == found[id(live)] and found[id(live)]
    ours, theirs = served.detector.states(), live.detector.states()
    assert {k: (s.active, s.count) for k, s in ours.items()} == {k: (s.active, s.count) for k, s in theirs.items()}


def test_gravity_hold_is_not_checked(robot):
    p = TorquePipeline(robot)
    p.joint_state(robot.joint_names, np.zeros(6), np.zeros(6), 1.0, 1.0)
    r = p.command(5.0)  # joint_states 4 s old: stale
    assert r.source == 'gravity_hold' and r.publish and not r.unchecked
    assert p.check(r, 5.0) == [] and p.detector.samples == 0


def test_events_with_no_trajectory_are_at_no_time_from_a_start(robot):
    """The measured state at a wrist singularity, no trajectory ever sent: the singularity's
    status says no "s from the start" (there is no start; before, the time since the first cycle
    was given as one). A trajectory's own events keep their time from its start."""
    p = TorquePipeline(robot, PipelineConfig(joint_state_timeout_s=0.0))
    q = np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0])  # q5 = 0: wrist singular
    p.joint_state(robot.joint_names, q, np.zeros(6), 1.0, 1.0)
    events = []
    for now_s in np.arange(1.0, 30.0, 0.5):
        events += p.cycle(float(now_s)).events
    assert any(e.kind.value == 'singularity' for e in events), [e.kind for e in events]
    assert all(e.t_from_start_s is None for e in events), events
    texts = [s.message for s in p.statuses('torque_node', 30.0)]
    assert any('singular' in t for t in texts), texts
    assert not any('from the start' in t for t in texts), texts


def test_a_trajectory_before_the_first_joint_state_starts_from_that_state(robot, dyn):
    """It waits for the state (not sampled from zeros), then runs from it: the first cycles
    command the torques of the measured pose, moving towards the goal."""
    q0 = np.array([0.5, 1.0, 0.3, 0.2, 0.6, 0.1])
    goal = q0 + 0.2
    traj = JointTrajectoryData(robot.joint_names, 0.0, np.array([2.0]), goal[None, :], None, None)
    p = TorquePipeline(robot)
    assert p.trajectory(traj, 1.0) is None and p.trajectories_accepted == 0
    assert not p.cycle(1.002).publish  # no state: nothing commanded
    p.joint_state(robot.joint_names, q0, np.zeros(6), 1.004, 1.004)
    assert p.trajectories_accepted == 1 and p.pending_trajectory is None
    r = p.cycle(1.006)
    assert r.source == 'trajectory'
    np.testing.assert_allclose(r.q_rad, q0, atol=1e-3)  # 6 ms into a 2 s move from q0
    np.testing.assert_allclose(r.tau_nm, dyn.torque(r.q_rad, r.qd_rad_s, r.qdd_rad_s2), atol=1e-9)
    assert abs(r.tau_nm[1] - dyn.gravity(q0)[1]) < 5.0  # the pose's gravity, not that of q = 0
    late = p.cycle(3.5)  # after the end: the goal is held
    np.testing.assert_allclose(late.q_rad if late.source == 'trajectory' else goal, goal, atol=1e-9)


def test_a_trajectory_that_waited_for_the_first_joint_state_is_no_clock_going_back(robot):
    """It is prepared from when it came, before that state's time: the pipeline took that for
    the clock going back (a 'clock' fault, 'jump detector restarted') at every such start."""
    q0 = np.array([0.5, 1.0, 0.3, 0.2, 0.6, 0.1])
    traj = JointTrajectoryData(robot.joint_names, 0.0, np.array([2.0]), (q0 + 0.2)[None, :], None, None)
    p = TorquePipeline(robot)
    assert p.trajectory(traj, 1.0) is None
    p.joint_state(robot.joint_names, q0, np.zeros(6), 1.004, 1.004)
    assert p.trajectories_accepted == 1 and 'clock' not in p.faults, p.faults


def test_a_trajectory_that_waited_can_be_prepared_elsewhere_with_the_same_torques(robot):
    """activate_pending False (the node: its worker thread prepares it, not the joint_state()
    call in the loop): take_pending() hands it out, prepared from when it came, and the cycles
    then command what the inline activation commands, bit for bit, late start said alike."""
    q0 = np.array([0.5, 1.0, 0.3, 0.2, 0.6, 0.1])
    traj = JointTrajectoryData(robot.joint_names, 0.0, np.linspace(0.5, 2.0, 4),
                               q0 + np.linspace(0.05, 0.2, 4)[:, None], None, None)
    inline = TorquePipeline(robot, PipelineConfig(control_rate_hz=500.0))
    apart = TorquePipeline(robot, PipelineConfig(control_rate_hz=500.0, activate_pending=False))
    for p in (inline, apart):
        assert p.trajectory(traj, 1.0) is None and p.take_pending() is None  # no state yet
        p.joint_state(robot.joint_names, q0, np.zeros(6), 1.3, 1.3)
    assert inline.trajectories_accepted == 1 and inline.take_pending() is None
    assert apart.trajectories_accepted == 0 and apart.pending_trajectory is not None
    waited, received_s = apart.take_pending()
    assert received_s == 1.0 and apart.pending_trajectory is None and apart.take_pending() is None
    prepared = apart.prepare_trajectory(apart.trajectory_request(1.3, received_s), waited)
    assert prepared.reason is None and prepared.preview is not None
    assert apart.install_trajectory(prepared, 1.3) is None and apart.trajectories_accepted == 1
    assert inline.late_start == apart.late_start and '0.30 s' in apart.late_start
    assert 'clock' not in apart.faults, apart.faults
    for now_s in 1.3 + np.arange(1, 400) * 0.002:
        for p in (inline, apart):  # (fresh states: not stale)
            p.joint_state(robot.joint_names, q0, np.zeros(6), float(now_s), float(now_s))
        a, b = inline.cycle(float(now_s)), apart.cycle(float(now_s))
        assert a.source == b.source == 'trajectory'
        np.testing.assert_array_equal(a.tau_nm, b.tau_nm)


def test_a_bad_trajectory_before_the_first_joint_state_is_refused_at_once(robot):
    traj = JointTrajectoryData(('a', 'b'), 0.0, np.array([1.0]), np.zeros((1, 2)), None, None)
    p = TorquePipeline(robot)
    reason = p.trajectory(traj, 1.0)
    assert reason and 'rejected' in reason and p.pending_trajectory is None and p.trajectories_rejected == 1


def test_the_freshness_reason_follows_the_cause(robot):
    """Stale first for want of any state, then by stamps that lag, then by a stall: the
    freshness fault says which, each time the cause changes."""
    p = TorquePipeline(robot)
    q = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    p.cycle(1.0)
    assert p.faults['freshness'].reason == 'no joint_states received yet'
    for k in range(10):  # they come every 2 ms, stamped 0.15 s behind
        now = 1.002 + 0.002 * k
        p.joint_state(robot.joint_names, q, np.zeros(6), now - 0.15, now)
        r = p.cycle(now + 0.001)
    assert r.source == 'gravity_hold' and p.stale_cause == 'stamps'
    assert 'stale by their stamps' in p.faults['freshness'].reason
    assert 'stale by their stamps' in [s for s in p.statuses('n', now) if 'freshness' in s.name][0].message
    p.joint_state(robot.joint_names, q, np.zeros(6), 1.03, 1.03)  # a good one: fresh again
    assert p.cycle(1.031).source == 'measured' and 'freshness' not in p.faults and p.stale_cause is None
    p.cycle(1.5)  # then nothing for 0.47 s
    assert p.stale_cause == 'arrival' and 'the last one came 0.470 s ago' in p.faults['freshness'].reason


def test_joint_states_that_stop_are_not_blamed_on_the_clocks(robot):
    """Stamped 0.3 ms before they come, then none: the stamp age crosses the timeout a moment
    before the arrival age; the cause is still that they stopped."""
    p = TorquePipeline(robot)
    q = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    for k in range(250):
        now = 1.0 + 0.002 * k
        p.joint_state(robot.joint_names, q, np.zeros(6), now - 0.0003, now)
        p.cycle(now + 0.001)
    last = 1.0 + 0.002 * 249
    for k in range(1, 200):  # cycles every 1 ms after the last message
        p.cycle(last + 0.001 * k)
        if p.stale:
            assert p.stale_cause == 'arrival', (k, p.faults['freshness'].reason)
    assert 'the last one came' in p.faults['freshness'].reason


def test_a_trajectory_refused_when_the_first_state_comes_is_reported(robot):
    """validate() cannot see the start state: a spline from an absurd measured velocity
    overflows only then. The refusal is counted and left for the caller to report."""
    traj = JointTrajectoryData(robot.joint_names, 0.0, np.array([0.5, 1.0]),
                               np.zeros((2, 6)) + 0.1, np.zeros((2, 6)), None)
    p = TorquePipeline(robot)
    assert p.trajectory(traj, 1.0) is None
    p.joint_state(robot.joint_names, np.zeros(6), np.full(6, 1.7e308), 1.001, 1.001)
    assert p.refused_on_activation and 'rejected' in p.refused_on_activation
    assert p.trajectories_rejected == 1 and p.trajectories_accepted == 0 and 'joint_trajectory' in p.faults


# -- issue 14.7: a jump is named by the trajectory's own points, whatever the sampling phase --

PHASES = 7
"""Sampling phases swept: the control cycles fall at k x period + phase x period / PHASES."""


def _named_over_phases(robot, times_s, positions, period_s=0.002, span_s=None):
    """Each phase's (kind, joint, point, t_from_start_s) of the continuity events of the
    trajectory sampled by the pipeline's control cycles, and the statuses of the last cycle."""
    out = []
    # Up to the last point: after it the pipeline compensates the measured state again.
    span_s = span_s or times_s[-1] - 0.005
    for phase in range(PHASES):
        p = TorquePipeline(robot)
        # Such a step is over the speed limit: refused at receipt by default (see below); let
        # through here, as a loosened trajectory_velocity_margin would, to see it named in cycles.
        p.config.trajectory_velocity_margin = 1e3
        t_start = 100.0
        p.joint_state(robot.joint_names, positions[0], np.zeros(6), t_start - 0.01, t_start - 0.01)
        assert p.trajectory(JointTrajectoryData(robot.joint_names, t_start, np.asarray(times_s), positions),
                            t_start - 0.01) is None
        events = []
        for k in range(int(span_s / period_s)):
            now = t_start + (k + phase / PHASES) * period_s
            p.joint_state(robot.joint_names, positions[0], np.zeros(6), now, now)
            events += p.cycle(now).events
        # (the time: the first cycle inside the step, within one period of its first point)
        out.append([(e.kind.value, e.joint, e.point, int(np.floor(e.t_from_start_s / period_s + 1e-6))) for e in events
                    if e.kind.value in ('position_jump', 'wrist_flip', 'branch_flip', 'wrap')])
    return out


def test_a_wrist_flip_between_two_points_is_a_wrist_flip_at_every_phase(robot):
    """q4 and q6 by about +-pi with q5 changing sign between two points 10 ms apart: before,
    the sampled differences named it wrist_flip at 2 of 5 phases, position_jump otherwise."""
    import math

    q_a = np.array([0.4, 0.6, 0.5, -1.0, 0.3, 0.5])
    q_b = q_a + [0, 0, 0, math.pi, 0, -math.pi]
    q_b[4] = -q_a[4]
    times = np.array([0.0, 0.1, 0.11, 0.2])
    positions = np.array([q_a, q_a, q_b, q_b])
    named = _named_over_phases(robot, times, positions)
    assert all(n == [('wrist_flip', 'joint_5', 2, 50)] for n in named), named


def test_a_branch_flip_is_a_branch_flip_at_every_phase_and_plan_says_so_too(robot):
    """The paper's jumping seam: the node's, replay's and plan's name is the branch flip."""
    seam = plan_seam(robot, *paper.SEAM_START, *paper.SEAM_END, paper.SEAM_DURATION_S, paper.SEAM_DT_S,
                     q_start_deg=paper.SEAM_Q0_JUMP_DEG)
    k = seam.jumps[0].index
    window = slice(k - 5, k + 5)
    times = seam.t_s[window] - seam.t_s[window][0]
    named = _named_over_phases(robot, times, seam.q[window])
    assert all(n == [('branch_flip', None, 5, int(np.floor(times[4] / 0.002 + 1e-6)))] for n in named), named
    assert [e.kind.value for e in seam.detections if e.kind.value in ('branch_flip', 'position_jump')] \
        == ['branch_flip']


def test_one_flip_is_one_status_with_count_torques_time_and_remedy(robot):
    """The jump's cycles make one incident: one status, published once when it starts, with
    its count, demanded and commanded torques, time from the start and what to do."""
    from rv12l_dynamics.engine import diagnostics
    from rv12l_dynamics.engine.pipeline import DiagnosticsSchedule

    seam = plan_seam(robot, *paper.SEAM_START, *paper.SEAM_END, paper.SEAM_DURATION_S, paper.SEAM_DT_S,
                     q_start_deg=paper.SEAM_Q0_JUMP_DEG, with_torques=False)
    k = seam.jumps[0].index
    window = slice(k - 50, k + 50)
    times = seam.t_s[window] - seam.t_s[window][0]
    p = TorquePipeline(robot)
    p.config.trajectory_velocity_margin = 1e3  # (as above: let through, to be seen in the cycles)
    schedule = DiagnosticsSchedule(1.0)
    p.joint_state(robot.joint_names, seam.q[window][0], np.zeros(6), 99.0, 99.0)
    assert p.trajectory(JointTrajectoryData(robot.joint_names, 100.0, times, seam.q[window], seam.qd[window],
                                            seam.qdd[window]), 99.0) is None
    published = []
    for j in range(1500):
        now = 100.0 + j * 0.002
        p.joint_state(robot.joint_names, seam.q[window][0], np.zeros(6), now, now)
        due = schedule.due(p, p.cycle(now), now, 'n')
        if due is not None:
            published.append((now, due))
    # (joint_1 nears its limit before the flip: another incident, its own status)
    immediate = [(t, s) for t, (sts, periodic) in published if not periodic for s in sts
                 if not s.name.endswith('joint limits')]
    assert [s.name for _, s in immediate] == ['n: trajectory continuity'], [s.message for _, s in immediate]
    last = [s for t, (sts, periodic) in published if periodic and 100.0 + times[50] < t for s in sts
            if s.name == 'n: trajectory continuity'][0]
    v = dict(last.values)
    assert last.level == diagnostics.ERROR and v['event.kind'] == 'branch_flip' and v['event.count'] == '1'
    assert int(v['event.cycles']) >= 4 and v['event.point'] == '50'
    assert times[49] <= float(v['event.t_from_start_s']) < times[49] + 0.002
    assert float(v['event.t_s']) > 100.0  # the absolute stamp, for the logs
    assert abs(float(v['torque.commanded_nm.joint_6'])) <= 35.0 < abs(float(v['torque.demanded_nm.joint_6']))
    assert 'demanded' in last.message and 'commanded' in last.message and 'N m over its' in last.message
    assert 'rv12l plan --advise' in last.message and 'joint_1' in v['event.joints']


def test_a_flip_refused_at_receipt_is_named_with_its_remedy(robot):
    """At the default speed margin a flip's step is refused when the trajectory comes; the
    reason names the flip from the trajectory's points and says what to do."""
    import math

    q_a = np.array([0.4, 0.6, 0.5, -1.0, 0.3, 0.5])
    q_b = q_a + [0, 0, 0, math.pi, 0, -math.pi]
    q_b[4] = -q_a[4]
    p = TorquePipeline(robot)
    p.joint_state(robot.joint_names, q_a, np.zeros(6), 99.99, 99.99)
    reason = p.trajectory(JointTrajectoryData(robot.joint_names, 100.0, np.array([0.0, 0.1, 0.11, 0.2]),
                                              np.array([q_a, q_a, q_b, q_b])), 99.99)
    assert reason.startswith('trajectory rejected: 0.1 s from the start, between points 1 and 2: joint_4 moves at')
    assert 'It is a wrist_flip: wrist flip: joint_5 crossed zero' in reason and 'rv12l plan --advise' in reason
    seam = plan_seam(robot, *paper.SEAM_START, *paper.SEAM_END, paper.SEAM_DURATION_S, paper.SEAM_DT_S,
                     q_start_deg=paper.SEAM_Q0_JUMP_DEG, with_torques=False)
    p = TorquePipeline(robot)
    p.joint_state(robot.joint_names, seam.q[0], np.zeros(6), 99.99, 99.99)
    reason = p.trajectory(JointTrajectoryData(robot.joint_names, 100.0, seam.t_s - seam.t_s[0], seam.q, seam.qd,
                                              seam.qdd), 99.99)
    assert 'It is a branch_flip: branch flip: inverse-kinematics branch changed' in reason, reason
    assert 'joint_1 +3.130 rad (+179.4 deg)' in reason and 'rv12l plan --advise' in reason
    assert p.trajectories_rejected == 1 and not p.sampler.has_trajectory


# -- measured positions, other devices' joint_states, trajectories past the limits -------------

def _validation(p, now_s):
    return next(s for s in p.statuses('torque_node', now_s) if s.name.endswith('input validation'))


def test_positions_far_beyond_the_limits_are_a_driver_fault(robot, dyn):
    """q2 = 1e10, 1e154, 1e300 rad (and 90, degrees typed for radians) are no pose: rejected
    with the joint, value and limit; the last good state is held (gravity hold at it once the
    good ones stop), never the torques at those angles. Inside the margin a position past
    the limit is taken (the detector reports it)."""
    q0 = np.array([0.5, 1.0, 0.3, 0.2, 0.6, 0.1])
    p = TorquePipeline(robot)
    assert p.joint_state(robot.joint_names, q0, np.zeros(6), 1.0, 1.0) is None
    t = 1.0
    for value in (1e10, 1e154, 1e300, 90.0, -1.5):
        t += 0.002
        q = q0.copy()
        q[1] = value
        reason = p.joint_state(robot.joint_names, q, np.zeros(6), t, t)
        assert reason and 'joint_2' in reason and f'{value:.6g} rad' in reason and 'driver fault' in reason, reason
        assert 'limit +2.530727 rad' in reason or 'limit -1.221730 rad' in reason, reason
        np.testing.assert_array_equal(p.q_meas, q0)
        assert 'driver fault' in _validation(p, t).message
    q = q0.copy()
    q[1] = 90.0
    assert 'in degrees? 90 deg is 1.5708 rad' in p.joint_state(robot.joint_names, q, np.zeros(6), t, t)
    r = p.cycle(t + 0.5)  # no good state since 1.0 s: the hold, at the last good one
    assert r.publish and r.source == 'gravity_hold'
    np.testing.assert_allclose(r.tau_nm, dyn.gravity(q0), rtol=1e-12, atol=1e-12)
    assert p.rejected['joint_states'] == 6
    q[1] = robot.limits.upper_rad[1] + 0.1  # within joint_state_limit_margin_rad
    assert p.joint_state(robot.joint_names, q, np.zeros(6), t + 0.6, t + 0.6) is None
    p.config.joint_state_limit_margin_rad = 0.05
    assert 'more than 0.05 rad' in p.joint_state(robot.joint_names, q, np.zeros(6), t + 0.7, t + 0.7)


def test_joint_states_naming_none_of_the_arm_joints_are_not_the_arms(robot):
    """A positioner's own joint_states, between the arm's: ignored, counted in the input
    validation values, never "joints missing"; some but not all of the arm's joints is."""
    p = TorquePipeline(robot)
    q0 = np.array([0.5, 1.0, 0.3, 0.2, 0.6, 0.1])
    for k in range(10):
        t = 1.0 + 0.004 * k
        assert p.joint_state(robot.joint_names, q0, np.zeros(6), t, t) is None
        assert p.joint_state(('positioner_1', 'positioner_2'), [1e10, 3.0], [], t, t) is None
    assert p.joint_state((), [], [], t, t) is None
    st = _validation(p, t)
    assert st.level == 0 and st.message == 'inputs valid', st
    assert dict(st.values)['joint_states_not_the_arm'] == '11'
    assert p.rejected['joint_states'] == 0
    reason = p.joint_state(robot.joint_names[:3] + ('positioner_1',), [0.0] * 4, [], t, t)
    assert reason and 'joints missing: joint_4, joint_5, joint_6' in reason



def test_joint_states_in_any_order_alternating_with_model_order_land_in_model_order(robot):
    """joint_states in model order are taken without an index (the common case); a message in
    another order, with a positioner's joint among them, right after, is reordered, and the
    next one in model order is not (the kept index follows the names of each message)."""
    p = TorquePipeline(robot)
    q = np.array([0.5, 1.0, 0.3, 0.2, 0.6, 0.1])
    qd = np.array([0.01, 0.02, 0.03, 0.04, 0.05, 0.06])
    order = [4, 2, 0, 5, 1, 3]
    names = tuple(robot.joint_names[i] for i in order)
    for k in (0.0, 0.1, 0.2):
        t = 1.0 + k
        assert p.joint_state(robot.joint_names, q + k, qd + k, t, t) is None
        np.testing.assert_array_equal(p.q_meas, q + k)
        np.testing.assert_array_equal(p.qd_meas, qd + k)
        shuffled = ('positioner_1',) + names
        assert p.joint_state(shuffled, [9.0, *(q + k)[order]], [9.0, *(qd + k)[order]], t + 0.005, t + 0.005) is None
        np.testing.assert_array_equal(p.q_meas, q + k)
        np.testing.assert_array_equal(p.qd_meas, qd + k)
        assert p.joint_state(names, (q + k)[order], [], t + 0.006, t + 0.006) is None  # no velocities: zero
        np.testing.assert_array_equal(p.q_meas, q + k)
        np.testing.assert_array_equal(p.qd_meas, np.zeros(6))

def _two_points(q0, q1, t1_s=1.0):
    return JointTrajectoryData(('joint_1', 'joint_2', 'joint_3', 'joint_4', 'joint_5', 'joint_6'), 0.0,
                               np.array([0.5, 0.5 + t1_s]), np.vstack([q0, q1]), None, None)


def test_a_trajectory_past_the_limits_or_too_fast_is_refused_at_receipt(robot):
    """60 times the speed limit, a point past joint_3's upper limit, a cubic spline over it
    between two points within it, an approach from the arm's state too fast: each refused when
    it comes, the reason naming the joint, the time from the start, the value and the limit;
    the trajectory in force goes on."""
    q0 = np.array([0.5, 1.0, 0.3, 0.2, 0.6, 0.1])
    p = TorquePipeline(robot)
    p.joint_state(robot.joint_names, q0, np.zeros(6), 1.0, 1.0)
    good = _two_points(q0, q0 + 0.2, 5.0)
    assert p.trajectory(good, 1.0) is None
    plan = p.sampler._plan
    fast = q0.copy()
    fast[0] += 60 * 2.4 * 0.01  # joint_1, 2.4 rad/s: 60 times that over 10 ms
    past = q0.copy()
    past[2] = 2.2  # joint_3's upper limit is 2.094395 rad
    over = q0.copy()
    over[2] = 2.0
    v = np.zeros((2, 6))
    v[0, 2] = 2.0  # leaves joint_3 at 2.0 rad rising at 2 rad/s, back at 2.0 rad 1 s later
    cases = [
        (JointTrajectoryData(good.joint_names, 0.0, np.array([0.5, 0.51]), np.vstack([q0, fast]), None, None),
         ['joint_1 moves at 144 rad/s', 'over its URDF velocity limit 2.4 rad/s', '0.5 s from the start',
          'between points 0 and 1', '60 times']),
        (_two_points(q0, past), ['point 1 (1.5 s from the start): joint_3 at 2.2 rad is past its upper limit +2.094395 rad']),
        (JointTrajectoryData(good.joint_names, 0.0, np.array([0.5, 1.5]), np.vstack([over, over]), v, None),
         ['between points 0 and 1, the spline of joint_3 goes past its upper limit +2.094395 rad', 'overshoots']),
        (JointTrajectoryData(good.joint_names, 0.0, np.array([0.05]), (q0 + [0, 0.5, 0, 0, 0, 0])[None], None, None),
         ['on the way from the start state to point 0: joint_2 moves at 10 rad/s']),
    ]
    for k, (traj, words) in enumerate(cases):
        reason = p.trajectory(traj, 1.1)
        assert reason and reason.startswith('trajectory rejected: '), reason
        for w in words:
            assert w in reason, (w, reason)
        assert p.sampler._plan is plan and p.trajectories_accepted == 1 and p.trajectories_rejected == k + 1
        st = _validation(p, 1.1)
        assert st.level == 2 and reason in st.message
    # Before any joint_states (no start state yet): refused at receipt all the same.
    early = TorquePipeline(robot)
    assert 'joint_3 at 2.2 rad is past its upper limit' in early.trajectory(_two_points(q0, past), 1.0)
    assert 'joint_1 moves at 144 rad/s' in early.trajectory(cases[0][0], 1.0)
    assert early.pending_trajectory is None
    # Within the margin: 5 % over the speed limit is let through (10 % by default).
    ok = q0.copy()
    ok[0] += 1.05 * 2.4 * 0.5
    assert p.trajectory(JointTrajectoryData(good.joint_names, 0.0, np.array([0.5, 1.0]), np.vstack([q0, ok]),
                                            None, None), 1.1) is None
    p.config.trajectory_velocity_margin = 0.01
    assert 'margin of 1 %' in p.trajectory(JointTrajectoryData(good.joint_names, 0.0, np.array([0.5, 1.0]),
                                                               np.vstack([q0, ok]), None, None), 1.2)


def test_freshness_says_what_arrives_and_why_it_is_refused(robot):
    """Issue 14.8: with wrong joint names (or refused states) the freshness status says what
    arrives and why, not "no joint_states received yet"."""
    p = TorquePipeline(robot)
    others = [f'joint{i}' for i in range(1, 7)]  # the driver's names, not the URDF's
    for k in range(3):
        p.joint_state(others, np.zeros(6), np.zeros(6), 1.0 + 0.01 * k, 1.0 + 0.01 * k)
    p.cycle(1.05)
    fresh = next(s for s in p.statuses('torque_node', 1.05) if s.name.endswith('input freshness'))
    assert fresh.level == diagnostics.ERROR
    assert 'no joint_states received yet' in fresh.message
    assert '3 joint_states naming none of the arm\'s joints' in fresh.message and 'joint1, joint2' in fresh.message
    names = list(robot.joint_names)
    p.joint_state(names, np.zeros(5), np.zeros(6), 1.06, 1.06)  # refused: a position missing
    p.cycle(1.07)
    fresh = next(s for s in p.statuses('torque_node', 1.07) if s.name.endswith('input freshness'))
    assert 'joint_states do arrive (1 rejected so far), but are refused: joint_states rejected' in fresh.message


def test_a_trajectory_prepared_apart_changes_nothing_until_installed(robot):
    """The node prepares a trajectory in another thread: prepare_trajectory() leaves the
    pipeline as it was (the cycles go on with the old trajectory), install_trajectory() makes
    it active, and the result is what trajectory() gives at the request time."""
    q0 = np.array([0.5, 1.0, 0.3, 0.2, 0.6, 0.1])
    old = JointTrajectoryData(robot.joint_names, 0.0, np.array([5.0]), (q0 + 0.3)[None, :], None, None)
    new = JointTrajectoryData(robot.joint_names, 0.0, np.array([1.0, 2.0]), np.vstack([q0 - 0.2, q0 - 0.1]), None, None)
    apart, direct = TorquePipeline(robot), TorquePipeline(robot)
    for p in (apart, direct):
        p.joint_state(robot.joint_names, q0, np.zeros(6), 1.0, 1.0)
        assert p.trajectory(old, 1.0) is None
        p.cycle(1.5)
    request = apart.trajectory_request(1.5)
    prepared = apart.prepare_trajectory(request, new)
    assert prepared.reason is None and apart.trajectories_accepted == 1
    before = direct.cycle(1.502)
    np.testing.assert_array_equal(apart.cycle(1.502).tau_nm, before.tau_nm)  # still the old one
    assert apart.install_trajectory(prepared, 1.504) is None and apart.trajectories_accepted == 2
    assert direct.trajectory(new, 1.5) is None
    for t in (1.506, 2.0, 3.0, 4.0):
        np.testing.assert_array_equal(apart.cycle(t).tau_nm, direct.cycle(t).tau_nm)


def test_a_prepared_trajectory_whose_base_was_dropped_is_refused_with_the_reason(robot):
    q0 = np.zeros(6)
    traj = JointTrajectoryData(robot.joint_names, 0.0, np.array([1.0]), (q0 + 0.1)[None, :], None, None)
    p = TorquePipeline(robot)
    p.joint_state(robot.joint_names, q0, np.zeros(6), 10.0, 10.0)
    assert p.trajectory(traj, 10.0) is None
    prepared = p.prepare_trajectory(p.trajectory_request(10.1), traj)
    p.cycle(5.0)  # the clock jumped back: the trajectory in force is dropped
    reason = p.install_trajectory(prepared, 5.002)
    assert reason and 'changed while this one was prepared' in reason and p.trajectories_rejected == 1


def test_undecodable_inputs_are_counted_per_topic(robot):
    p = TorquePipeline(robot)
    for topic in ('joint_states', 'joint_trajectory', 'tool_wrench', 'tool_wrench'):
        assert p.input_rejected(topic, 'cannot decode (truncated)', 1.0).endswith('rejected: cannot decode (truncated)')
    assert p.undecoded == {'joint_states': 1, 'joint_trajectory': 1, 'tool_wrench': 2}
    assert p.trajectories_rejected == 1 and p.rejected['joint_states'] == 1
    status = next(s for s in p.statuses('n', 1.0) if s.name == 'n: input validation')
    assert ('tool_wrench_undecoded', '2') in status.values and 'cannot decode (truncated)' in status.message


def test_degrees_typed_for_radians_are_said_and_not_read_as_a_flip(robot):
    """Issue 14.9: a trajectory at 60 "rad" (degrees) is refused with the hint, and its jump
    is not named a branch flip (a value past the limits is no pose to read a branch from)."""
    p = TorquePipeline(robot)
    q0 = np.radians([10, 30, 20, -15, 40, 5])
    p.joint_state(robot.joint_names, q0, np.zeros(6), 1.0, 1.0)
    q1 = q0.copy()
    q1[1] = 60.0
    reason = p.trajectory(JointTrajectoryData(robot.joint_names, 0.0, np.array([0.0, 30.0]), np.vstack([q0, q1])), 1.0)
    assert 'joint_2 at 60 rad is past its upper limit' in reason and 'in degrees? 60 deg is 1.0472 rad' in reason
    assert 'branch_flip' not in reason, reason


def test_a_start_deferred_over_a_running_trajectory_is_previewed_through_the_handoff(robot):
    """The preview of a trajectory that starts later, while another runs, evaluates from now:
    the rows up to its start follow the one in force, so the arm's motion meanwhile (0.5 rad
    of joint_1 here) is no predicted position jump; the handoff itself is checked."""
    from rv12l_dynamics.engine.trajectory import TrajectorySampler

    q0 = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    q1 = q0 + [1.0, 0, 0, 0, 0, 0]
    times = np.linspace(0.0, 2.0, 21)
    s = (times / 2.0) ** 2 * (3 - 2 * times / 2.0)
    first = JointTrajectoryData(robot.joint_names, 10.0, times, q0 + np.outer(s, q1 - q0))
    p = TorquePipeline(robot)
    p.joint_state(robot.joint_names, q0, np.zeros(6), 10.0, 10.0)
    assert p.trajectory(first, 10.0) is None
    for k in range(250):
        now = 10.0 + 0.002 * k
        p.joint_state(robot.joint_names, q0, np.zeros(6), now, now)
        p.cycle(now)
    # The rest of the first, as a new trajectory to start at 11.5 s: continuous with it.
    ref = TrajectorySampler(robot.joint_names)
    ref.set(first, 10.0, (q0, None, None))
    rest_t = np.linspace(0.0, 0.5, 11)
    q_rest, qd_rest, _ = ref.sample_many(11.5 + rest_t)
    second = JointTrajectoryData(robot.joint_names, 11.5, rest_t, q_rest, qd_rest)
    prepared = p.prepare_trajectory(p.trajectory_request(10.5), second)
    assert prepared.reason is None and prepared.preview is not None
    assert [e.kind.value for e in prepared.preview.events if e.kind.value == 'position_jump'] == []
    assert np.max(np.abs(ref.sample(11.5).q_rad.copy() - ref.sample(10.498).q_rad)) > 0.4  # the arm moves meanwhile


def test_a_trajectory_that_waited_for_the_first_joint_states_says_it_starts_late(robot):
    """Review: a trajectory stamped 'now' that arrives 2.5 s before the first joint_states starts
    2.5 s into it, as JTC's rule has it; the node said nothing. Now it says so, once."""
    q0 = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    times = np.linspace(0.0, 5.0, 51)
    traj = JointTrajectoryData(robot.joint_names, 0.0, times, np.tile(q0, (51, 1)))
    p = TorquePipeline(robot)
    assert p.trajectory(traj, 100.0) is None and p.pending_trajectory is not None
    p.joint_state(robot.joint_names, q0, np.zeros(6), 102.5, 102.5)
    assert p.late_start is not None and '2.50 s' in p.late_start and p.refused_on_activation is None
    p2 = TorquePipeline(robot)
    p2.trajectory(traj, 100.0)
    p2.joint_state(robot.joint_names, q0, np.zeros(6), 100.02, 100.02)
    assert p2.late_start is None


@pytest.mark.parametrize('margin', [0.1, 1e3])
def test_a_far_approach_says_whether_the_trajectory_or_lagging_joint_states_are_at_fault(robot, margin):
    """Review: a trajectory that starts where the arm really is, from a measured state 0.2 s
    old (the joint_states lag), was worded as the trajectory's fault ('check the trajectory's
    points'). The joint_states' age says which one it is: a gap the arm can cover in that time
    is the state's; with fresh joint_states it is the trajectory's. Refused at its speed limits
    (margin 0.1) or let through to the continuity check (margin 1e3): the same words."""
    from rv12l_dynamics.engine.trajectory import STATE_LAGS

    q_then = np.array([0.0, -0.5, 0.5, 0.0, 0.6, 0.0])
    q_now = q_then + np.array([0.0, 0.3, 0.0, 0.0, 0.0, 0.0])  # 0.125 s at joint_2's 2.4 rad/s
    said = {}
    for age_s in (0.2, 0.01):
        p = TorquePipeline(robot, PipelineConfig(trajectory_velocity_margin=margin, joint_state_timeout_s=1.0))
        p.joint_state(robot.joint_names, q_then, np.zeros(6), 10.0 - age_s, 10.0 - age_s)
        reason = p.trajectory(JointTrajectoryData(robot.joint_names, 10.0, np.array([0.05, 1.0]),
                                                  np.vstack([q_now, q_now]), None, None), 10.0)
        if margin < 1:
            said[age_s] = reason
            continue
        assert reason is None
        for now_s in np.arange(10.0, 10.2, 0.002):
            p.cycle(now_s)
        status = next(s for s in p.statuses('torque_node', 10.2, '') if s.name == 'torque_node: trajectory continuity')
        assert status.level == diagnostics.ERROR
        said[age_s] = status.message
        assert dict(status.values)['event.remedy'] in status.message
    lag, fresh = said[0.2], said[0.01]
    assert STATE_LAGS in lag and 'joint_states, 0.200 s old' in lag and 'fix the joint_states' in lag
    assert "check the trajectory's points" not in lag
    assert STATE_LAGS not in fresh and 'fix the joint_states' not in fresh
    assert "the trajectory's point 0 is joint_2 0.300 rad from where the arm is" in fresh


def test_the_wrench_of_a_state_is_judged_by_its_stamps_however_late_both_came(robot):
    """A joint state and the tool_wrench of its stamp, both come 1.5 s late (> wrench_timeout_s
    1 s): the residual's wrench is that one, while the cycle at the state's arrival has none
    (too old to be in this command's torques). A wrench that stopped coming is stale for the
    state too, by its stamps and by its arrivals. (The node judged the residual's by the clock
    at arrival: the welding force was a contact when the states came late.)"""
    p = TorquePipeline(robot, PipelineConfig(wrench_timeout_s=1.0))
    assert p.wrench_of_state()[0] is None  # none came yet
    force = [0.0, 0.0, -1000.0]
    assert p.tool_wrench(robot.base_link, force, [0.0, 0.0, 0.0], 100.0, 101.5) is None
    assert p.joint_state(robot.joint_names, np.zeros(6), np.zeros(6), 100.002, 101.502) is None
    wrench, frame = p.wrench_of_state()
    np.testing.assert_array_equal(wrench, [*force, 0.0, 0.0, 0.0])
    assert frame == 'base'
    assert p.cycle(101.502).tau_nm is not None and 'tool_wrench' in p.faults  # the command's: stale
    # No wrench stamped after 100.0 s: stale for a state stamped 1.2 s later, however it came.
    assert p.joint_state(robot.joint_names, np.zeros(6), np.zeros(6), 101.2, 101.6) is None
    assert p.wrench_of_state()[0] is None
    # Stamped ahead, but the wrench's last arrival 1.2 s before this state's: stale too.
    p2 = TorquePipeline(robot, PipelineConfig(wrench_timeout_s=1.0))
    p2.tool_wrench(robot.base_link, force, [0.0, 0.0, 0.0], 100.0, 100.0)
    p2.joint_state(robot.joint_names, np.zeros(6), np.zeros(6), 100.002, 101.2)
    assert p2.wrench_of_state()[0] is None


# -- joint_states as Python floats (JointStateDecoder's tuples) or as arrays: one outcome --

@pytest.mark.parametrize('case', ['good', 'nan position', 'inf velocity', 'beyond margin', 'no velocity',
                                  'huge velocities'])
def test_joint_state_takes_tuples_as_it_takes_arrays(robot, case):
    """The decoder's tuples of floats take joint_state()'s fast path (checked as Python numbers,
    packed into q_meas): the same state kept, the same rejection, bit for bit, as arrays."""
    q = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0]) + 1e-13 * np.arange(6)
    qd = np.linspace(-0.3, 0.4, 6)
    if case == 'nan position':
        q[2] = np.nan
    elif case == 'inf velocity':
        qd[4] = np.inf
    elif case == 'beyond margin':
        q[1] = robot.limits.upper_rad[1] + 0.5
    elif case == 'no velocity':
        qd = np.zeros(0)
    elif case == 'huge velocities':
        qd = np.full(6, 1.7e308)  # their sum overflows: each is finite, the state is good
    names = tuple(robot.joint_names)
    outcomes = []
    for position, velocity in ((q, qd), (tuple(q.tolist()), tuple(qd.tolist()))):
        p = TorquePipeline(robot)
        reason = p.joint_state(names, position, velocity, 1.0, 1.0)
        outcomes.append((reason, p.have_state, p.q_meas.tobytes(), p.qd_meas.tobytes()))
    assert outcomes[0] == outcomes[1]
    assert (outcomes[0][0] is None) == (case in ('good', 'no velocity', 'huge velocities'))
    if case == 'good':
        assert outcomes[1][2] == q.tobytes() and outcomes[1][3] == qd.tobytes()
