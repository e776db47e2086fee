"""The node's watch on its clock and on the effort topic's publishers (pure logic)."""

from __future__ import annotations

from rv12l_dynamics.engine import diagnostics
from rv12l_dynamics.engine.supervision import ClockWatch, ReportLimiter, command_publishers_status


def test_a_sim_clock_that_never_comes_is_reported_stopped():
    w = ClockWatch(0, 100.0, sim_time=True, stall_s=1.0)
    assert w.update(0, 100.5) is None and not w.stopped
    line = w.update(0, 101.0)
    assert w.stopped and 'no /clock has come' in line and 'no effort commands from it' in line
    assert w.update(0, 101.5) is None  # said once; the status keeps saying it
    st = w.status('torque_node', 'rv12l')
    assert st.level == diagnostics.ERROR and st.name == 'torque_node: clock'
    assert dict(st.values)['stopped_for_s'] == '1.500'


def test_a_paused_clock_is_reported_and_its_resumption_too():
    w = ClockWatch(5_000_000_000, 0.0, sim_time=True, stall_s=1.0)
    assert w.update(5_100_000_000, 0.5) is None
    assert 'has stopped' in w.update(5_100_000_000, 1.6)
    assert 'advancing again' in w.update(5_200_000_000, 3.0)
    assert not w.stopped and w.status('n').level == diagnostics.OK


def test_the_sole_publisher_is_ok():
    st = command_publishers_status('torque_node', '/torque_node', '/effort_controller/commands',
                                   ['/torque_node'], ['/torque_node', '/test_peer'])
    assert st.level == diagnostics.OK


def test_another_publisher_is_an_error_naming_it():
    st = command_publishers_status('torque_node', '/torque_node', '/effort_controller/commands',
                                   ['/torque_node', '/teleop'], ['/torque_node', '/teleop'])
    assert st.level == diagnostics.ERROR and 'another publisher on /effort_controller/commands: /teleop' in st.message


def test_a_node_of_the_same_name_is_an_error():
    st = command_publishers_status('torque_node', '/torque_node', '/effort_controller/commands',
                                   ['/torque_node', '/torque_node'], ['/torque_node', '/torque_node'])
    assert st.level == diagnostics.ERROR and '2 nodes named /torque_node' in st.message
    # The other one's publisher not yet discovered: the name clash alone.
    st = command_publishers_status('torque_node', '/torque_node', '/effort_controller/commands',
                                   ['/torque_node'], ['/torque_node', '/torque_node'])
    assert st.level == diagnostics.ERROR


def test_reports_are_rate_limited_but_a_new_problem_is_logged_at_once():
    r = ReportLimiter(repeat_s=10.0)
    assert r.due('k', 'a', 0.0)
    assert not r.due('k', 'a', 5.0)
    assert r.due('k', 'b', 6.0)  # changed
    assert r.due('k', 'b', 16.0)  # repeated
    assert r.due('k', None, 17.0)  # gone, and it had been logged: say so
    assert not r.due('k', None, 18.0)
