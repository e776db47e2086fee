"""The node's watch on what its control loop cannot see from inside: a ROS clock that does not
advance, and another publisher of its effort commands. ROS-free: the node feeds it the clock
readings and the graph, on a timer of the steady clock, and publishes what it returns.
"""

from __future__ import annotations

from rv12l_dynamics.engine import diagnostics
from rv12l_dynamics.engine.diagnostics import Status

CLOCK_STALL_S = 1.0
"""The ROS clock is reported stopped once it has not advanced for this long (s, steady clock).
`ros2 bag play --clock` publishes /clock at 40 Hz."""

REPEAT_LOG_S = 10.0
"""A problem that persists is logged again this often (s); a new or changed one at once."""


class ClockWatch:
    """Whether the ROS clock (the node's clock, /clock under use_sim_time) advances.

    Under use_sim_time with no /clock, or a paused one, the timers on the ROS clock never
    fire: no timed control cycle, no command, no diagnostics from the cycle (with
    cycle_trigger "joint_states" the messages still trigger cycles, at a standing time).
    This is judged on the steady clock, which always runs.
    """

    def __init__(self, ros_ns: int, steady_s: float, sim_time: bool, stall_s: float = CLOCK_STALL_S) -> None:
        self.sim_time = sim_time
        self.stall_s = stall_s
        self._ros_ns = ros_ns
        self._advanced_s = steady_s  # steady time the ROS clock last moved
        self._ever_moved = False
        self.stopped = False
        self._stopped_for_s = 0.0

    def update(self, ros_ns: int, steady_s: float) -> str | None:
        """Feed a reading of both clocks; the log line when the clock stops or resumes."""
        if ros_ns != self._ros_ns:
            self._ros_ns, self._advanced_s, self._ever_moved = ros_ns, steady_s, True
            self._stopped_for_s = 0.0
            if self.stopped:
                self.stopped = False
                return f'ROS clock advancing again at {ros_ns * 1e-9:.3f} s: control cycles resume'
            return None
        self._stopped_for_s = steady_s - self._advanced_s
        if not self.stopped and self._stopped_for_s >= self.stall_s:
            self.stopped = True
            return self.message()
        return None

    def message(self) -> str:
        if not self.stopped:
            return f'ROS clock advancing ({"sim time from /clock" if self.sim_time else "system time"})'
        if self.sim_time:
            cause = ('use_sim_time is true and no /clock has come' if not self._ever_moved and self._ros_ns == 0
                     else 'use_sim_time is true and /clock has stopped (paused, or its publisher gone)')
        else:
            cause = 'the system clock does not advance'
        return (f'ROS clock stopped at {self._ros_ns * 1e-9:.3f} s for {self._stopped_for_s:.1f} s ({cause}): '
                'the control timer does not fire: no effort commands from it')

    def status(self, node_name: str, hardware_id: str = '') -> Status:
        return Status(diagnostics.ERROR if self.stopped else diagnostics.OK, f'{node_name}: clock', self.message(),
                      hardware_id, [('use_sim_time', str(self.sim_time).lower()),
                                    ('ros_time_s', f'{self._ros_ns * 1e-9:.6f}'),
                                    ('stopped_for_s', f'{self._stopped_for_s:.3f}')])


def command_publishers_status(node_name: str, own: str, topic: str, publishers: list[str], nodes: list[str],
                              hardware_id: str = '') -> Status:
    """ERROR when the effort commands are not this node's alone.

    own: this node's fully qualified name; publishers: the fully qualified node names of
    every publisher on `topic` (this node's own among them); nodes: every node in the graph.
    Two nodes of one name cannot be told apart by name: that clash is its own finding.
    A node killed with SIGKILL stays in the graph until DDS times its participant out.
    """
    others = sorted({p for p in publishers if p != own})
    twins = max(publishers.count(own) - 1, nodes.count(own) - 1, 0)
    problems = []
    if others:
        problems.append(f'another publisher on {topic}: {", ".join(others)}')
    if twins:
        problems.append(f'{twins + 1} nodes named {own} in this domain (this one and {twins} other'
                        f'{"s" if twins > 1 else ""}; or one killed, not yet timed out)')
    if problems:
        message = '; '.join(problems) + ': the controller gets more than one command stream'
    else:
        message = f'sole publisher on {topic}'
    return Status(diagnostics.ERROR if problems else diagnostics.OK, f'{node_name}: command publishers', message,
                  hardware_id, [('topic', topic), ('publishers', ', '.join(publishers)),
                                ('nodes_named_like_this', str(nodes.count(own)))])


class ReportLimiter:
    """When a persisting problem is logged: at once when new or changed, then every repeat_s."""

    def __init__(self, repeat_s: float = REPEAT_LOG_S) -> None:
        self.repeat_s = repeat_s
        self._last: dict[str, tuple[str, float]] = {}  # key: (problem, when last logged)

    def due(self, key: str, problem: str | None, now_s: float) -> bool:
        """Whether to log the problem `key` now; `problem` is what identifies it (a changed one
        is logged at once), None once it is gone (True then if it had been logged: say so)."""
        if problem is None:
            return self._last.pop(key, None) is not None
        last = self._last.get(key)
        if last is None or last[0] != problem or now_s - last[1] >= self.repeat_s:
            self._last[key] = (problem, now_s)
            return True
        return False
