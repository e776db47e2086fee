"""Diagnostic statuses from the detector and the node's numbers, and their diagnostic_msgs form."""

from __future__ import annotations

import numpy as np
import pytest

from rv12l_dynamics.engine import diagnostics as diag
from rv12l_dynamics.engine.diagnostics import LoopTimer, Status, detector_statuses, input_freshness_status, \
    loop_timing_status, to_ros, to_ros_array
from rv12l_dynamics.errors import InputError
from rv12l_dynamics.engine.jumps import JumpDetector

Q0 = np.radians([49.977, 67.675, 70.594, 94.864, 71.475, 32.93])


def by_check(statuses):
    return {s.name.split(': ', 1)[1]: s for s in statuses}


def test_quiet_detector_is_all_ok(robot):
    det = JumpDetector(robot)
    det.update(0.0, Q0, np.zeros(6), np.zeros(6), np.zeros(6))
    sts = by_check(detector_statuses(det, 'rv12l_torque', now_s=0.0, hardware_id='rv12l'))
    assert list(sts) == ['trajectory continuity', 'torque continuity', 'singularity', 'joint limits']
    assert all(s.level == diag.OK for s in sts.values())
    assert sts['singularity'].name == 'rv12l_torque: singularity' and sts['singularity'].hardware_id == 'rv12l'
    assert dict(sts['singularity'].values)['wrist_rad'] == f'{abs(Q0[4]):.6g}'


def test_position_jump_holds_error_for_hold_time_then_clears(robot):
    det = JumpDetector(robot)
    q = Q0.copy()
    det.update(0.0, q)
    q[1] += 0.5
    det.update(0.01, q)
    traj = by_check(detector_statuses(det, 'n', now_s=1.0, hold_s=2.0))['trajectory continuity']
    assert traj.level == diag.ERROR and traj.message.startswith('joint_2 moved +0.5')
    values = dict(traj.values)
    assert values['event.kind'] == 'position_jump' and values['event.joint'] == 'joint_2'
    assert values['event.index'] == '1' and values['event.threshold'] == '0.036 rad'
    assert values['position_jump.count'] == '1'
    later = by_check(detector_statuses(det, 'n', now_s=3.0, hold_s=2.0))['trajectory continuity']
    assert later.level == diag.OK and later.message == 'joint motion continuous'


def test_of_several_jumps_of_one_kind_the_worst_names_the_incident(robot):
    # The paper's flip, replayed, was named by a 0.0096 rad step, the first over its threshold,
    # before the 0.40 rad one two cycles later: an operator needs the big one.
    det = JumpDetector(robot)
    q = Q0.copy()
    det.update(0.0, q)
    q[1] += 0.05
    det.update(0.01, q)
    q[1] += 0.6
    det.update(0.02, q)
    traj = by_check(detector_statuses(det, 'n', now_s=0.5, hold_s=2.0))['trajectory continuity']
    assert traj.level == diag.ERROR and traj.message.startswith('joint_2 moved +0.6'), traj.message
    assert '2 times' in traj.message


def test_active_condition_keeps_its_level_and_torque_check_is_separate(robot):
    det = JumpDetector(robot)
    q = Q0.copy()
    q[1] = robot.limits.upper_rad[1] + 0.01  # past joint_2's upper limit, and it stays there
    det.update(0.0, q, tau=np.zeros(6))
    det.update(0.01, q, tau=np.array([0, 300.0, 0, 0, 0, 0]))
    sts = by_check(detector_statuses(det, 'n', now_s=100.0))
    assert sts['joint limits'].level == diag.ERROR and 'past its upper limit' in sts['joint limits'].message
    assert dict(sts['joint limits'].values)['joint_limit.active'] == 'joint_2'
    # The torque step is instantaneous: gone after the hold time; at 0.01 s it is an ERROR.
    assert sts['torque continuity'].level == diag.OK
    assert by_check(detector_statuses(det, 'n', now_s=0.5))['torque continuity'].level == diag.ERROR


def test_input_freshness_levels():
    assert input_freshness_status('n', {'joint_states': 0.01}, max_age_s=0.1).level == diag.OK
    warn = input_freshness_status('n', {'joint_states': 0.3, 'wrench': 0.01}, max_age_s=0.1)
    assert warn.level == diag.WARN and warn.message == 'joint_states is 0.300 s old (limit 0.1 s)'
    assert input_freshness_status('n', {'joint_states': 2.0}, max_age_s=0.1).level == diag.ERROR
    stale = input_freshness_status('n', {'joint_states': None}, max_age_s=0.1)
    assert stale.level == diag.STALE and dict(stale.values)['joint_states.age_s'] == 'never received'
    assert stale.name == 'n: input freshness'


def test_loop_timing_levels_and_timer():
    assert loop_timing_status('n', 1000.0, 1000.0, 40.0, 90.0, 0).level == diag.OK
    slow = loop_timing_status('n', 850.0, 1000.0, 40.0, 1200.0, 3)
    assert slow.level == diag.WARN and 'outside 1000 Hz +- 10 %' in slow.message
    assert '3 cycle(s) missed' in slow.message
    assert loop_timing_status('n', 100.0, 1000.0, 40.0, 90.0, 0).level == diag.ERROR
    timer = LoopTimer(1000.0)
    for k in range(1000):
        if k in (500, 501):
            continue  # two cycles skipped
        timer.cycle(k * 0.001, k * 0.001 + 50e-6)
    st = timer.status('n', now_s=1.0)
    values = dict(st.values)
    assert values['missed_cycles'] == '2' and float(values['compute_max_us']) == pytest.approx(50.0)
    assert float(values['longest_gap_ms']) == pytest.approx(3.0)
    # Two late cycles in a thousand, on a shared machine: said in the values, not a WARN that
    # an operator learns to ignore (it came every second on an idle node).
    assert st.level == diag.OK, st.message
    with pytest.raises(InputError, match='target loop rate'):
        LoopTimer(0.0)


def _window(timer, starts_s, busy_s=50e-6):
    for t in starts_s:
        timer.cycle(t, t + busy_s)
    return timer.status('n', now_s=starts_s[-1] + 0.001)


def test_loop_timing_warns_on_what_an_operator_should_act_on():
    t = np.arange(1000) * 0.001
    # One cycle over the period: in the values only.
    long_one = LoopTimer(1000.0)
    for k, start in enumerate(t):
        long_one.cycle(start, start + (1.5e-3 if k == 10 else 50e-6))
    st = long_one.status('n', now_s=1.0)
    assert st.level == diag.OK and float(dict(st.values)['compute_max_us']) == pytest.approx(1500.0)
    # 3 % of the cycles missed, spread out: WARN, with the share.
    lossy = _window(LoopTimer(1000.0), np.delete(t, np.arange(5, 1000, 33)))
    assert lossy.level == diag.WARN and '% of those due' in lossy.message, lossy.message
    # One 50 ms hole in the commands: WARN, however few cycles that is in the window.
    t5 = np.arange(5000) * 0.001
    holed = _window(LoopTimer(1000.0), np.concatenate([t5[:400], t5[430:]]))
    assert holed.level == diag.WARN and holed.message.startswith('no command for 31.0 ms'), holed.message
    # Mean compute time beyond the period: the loop cannot keep up.
    busy = _window(LoopTimer(1000.0), t, busy_s=1.2e-3)
    assert busy.level == diag.WARN and 'lower control_rate_hz' in busy.message
    # Cycles triggered by joint_states at 200 Hz: their rate is not the control rate's.
    triggered = _window(LoopTimer(1000.0, paced=False), np.arange(200) * 0.005)
    assert triggered.level == diag.OK, triggered.message


def test_conversion_to_diagnostic_msgs(robot):
    msg = pytest.importorskip('diagnostic_msgs.msg')
    status = Status(diag.WARN, 'n: singularity', 'near', 'rv12l', [('wrist_rad', '0.05')])
    ros = to_ros(status, msg)
    assert isinstance(ros, msg.DiagnosticStatus)
    assert ros.level == msg.DiagnosticStatus.WARN and ros.name == 'n: singularity' and ros.hardware_id == 'rv12l'
    assert [(kv.key, kv.value) for kv in ros.values] == [('wrist_rad', '0.05')]
    for level, const in ((diag.OK, msg.DiagnosticStatus.OK), (diag.ERROR, msg.DiagnosticStatus.ERROR),
                         (diag.STALE, msg.DiagnosticStatus.STALE)):
        assert to_ros(Status(level, 'x', ''), msg).level == const
    det = JumpDetector(robot)
    det.update(0.0, Q0)
    arr = to_ros_array(detector_statuses(det, 'n', 0.0), msg)
    assert isinstance(arr, msg.DiagnosticArray) and len(arr.status) == 4


def test_modules_do_not_import_ros():
    import subprocess
    import sys

    code = ('import sys, rv12l_dynamics.engine.jumps, rv12l_dynamics.engine.diagnostics; '
            'bad = [m for m in sys.modules if m.startswith(("rclpy", "diagnostic_msgs", "std_msgs"))]; '
            'print(bad); sys.exit(1 if bad else 0)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
