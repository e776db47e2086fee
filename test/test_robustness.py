"""Bad input over real topics: a property-based campaign against a running torque_node.

Each test starts the node as its own process (one per input class, many generated messages
per process), publishes hypothesis-generated bad messages to it from a real rclpy peer in
this process, and checks, for every class:

- the node stays up (its process is alive);
- no effort command on the wire is non-finite or beyond the URDF effort limits (clamping is
  on by default);
- the problem is reported on /diagnostics with a reason (the input validation status, or
  the effort limits status for a clamped wrench);
- good input brings back normal output: the torques equal the dynamics core's,
  InverseDynamics(robot).torque(q, qd, 0), for a fresh measured state, and the input
  validation status goes back to "inputs valid".

The number of messages tried per class is printed (pytest -s) and written to
robustness_counts.json under the pytest temporary directory.
"""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from builtin_interfaces.msg import Duration, Time
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint


from ros_peer import NodeProcess, Peer, to_duration, to_time

NAMES = tuple(f'joint_{i}' for i in range(1, 7))
Q_GOOD = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
EXAMPLES = 100  # generated messages per class and node process

CAMPAIGN = settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=False,
                    suppress_health_check=list(HealthCheck))

COUNTS: dict[str, int] = {}
MEASURED: dict[str, float] = {}


@pytest.fixture(scope='module', autouse=True)
def report_counts(tmp_path_factory):
    yield
    path = tmp_path_factory.getbasetemp() / 'robustness_counts.json'
    path.write_text(json.dumps({'messages_per_class': COUNTS, 'measured': MEASURED}, indent=2,
                               sort_keys=True) + '\n')
    print('\nbad-input messages tried per class:')
    for name, n in sorted(COUNTS.items()):
        print(f'  {name:36s} {n:7d}')
    print(f'  {"total":36s} {sum(COUNTS.values()):7d}')
    print(f'counts written to {path}')


@pytest.fixture(scope='module')
def limits(robot) -> np.ndarray:
    return robot.limits.effort_nm.copy()


def level(status) -> int:
    return status.level[0] if isinstance(status.level, (bytes, bytearray)) else int(status.level)


def kv(status) -> dict[str, str]:
    return {x.key: x.value for x in status.values}


def latest(peer, check, since=0.0):
    found = [s for _, s in peer.statuses(since) if s.name == f'torque_node: {check}']
    return found[-1] if found else None


class Rig:
    """A running node, the peer, and a check of every effort command against the limits."""

    def __init__(self, env, limits, args=()):
        self.node = NodeProcess(env, ['-p', 'control_rate_hz:=500.0', *args])
        self.peer = Peer(int(env['ROS_DOMAIN_ID']))
        self.limits = limits
        self.checked = 0  # efforts checked so far
        self.q = Q_GOOD.copy()
        self.qd = np.zeros(6)

    def good_state(self):
        self.peer.publish_joint_state(NAMES, self.q, self.qd)

    def good_trajectory(self):
        """A trajectory holding where the arm is, waited for until accepted (before recover()
        moves the arm: from there, its 0.1 s approach would be over the speed limit, refused)."""
        s = latest(self.peer, 'input validation')
        accepted = int(kv(s)['trajectories_accepted']) if s is not None else 0
        self.peer.publish_trajectory(NAMES, [0.1, 0.2], [self.q, self.q])

        def done():
            self.good_state()
            s = latest(self.peer, 'input validation')
            return s is not None and int(kv(s)['trajectories_accepted']) > accepted
        assert self.peer.wait_for(done, 15, 0.005), latest(self.peer, 'input validation')

    def wait_started(self):
        assert self.peer.wait_for(lambda: (self.good_state(), len(self.peer.efforts) > 20)[1], 60, 0.005), \
            self.node.output()
        # (Bytes published on trajectory_pub reach the node's trajectory receiver once matched.)
        self.peer.wait_trajectory_subscriber()

    def check_wire(self):
        """Every effort command (and feedforward effort) since the last call is finite and in limits."""
        with self.peer.lock:
            new = [d for _, d in self.peer.efforts[self.checked:]]
            self.checked += len(new)
            ff = [list(m.effort) for m in self.peer.feedforward[-50:]]
        for data in new + ff:
            arr = np.asarray(data, dtype=float)
            assert arr.shape == (6,), data
            assert np.all(np.isfinite(arr)), f'non-finite effort on the wire: {data}'
            assert np.all(np.abs(arr) <= self.limits * (1 + 1e-12)), f'effort beyond the limits: {data}'

    def recover(self, dyn, q=None, qd=None, timeout_s=60.0):  # (15 s ran out at load 10)
        """Good joint_states with a fresh state until the output is the core's torque for it."""
        self.q = np.radians([-20.0, 45.0, 10.0, 30.0, -35.0, 60.0]) if q is None else q
        self.qd = np.array([0.1, -0.05, 0.08, 0.2, -0.1, 0.15]) if qd is None else qd
        expected = dyn.torque(self.q, self.qd, np.zeros(6))

        def back():
            self.good_state()
            with self.peer.lock:
                last = self.peer.efforts[-1][1] if self.peer.efforts else None
            return last is not None and np.allclose(last, expected, rtol=1e-9, atol=1e-9)
        assert self.peer.wait_for(back, timeout_s, 0.004), 'output did not return to the core torque'
        return expected

    def wait_valid(self, timeout_s=60.0):
        """Good joint_states until the input validation status reads 'inputs valid' again."""
        since = time.monotonic()

        def valid():
            self.good_state()
            s = latest(self.peer, 'input validation', since)
            return s is not None and level(s) == 0 and s.message == 'inputs valid'
        assert self.peer.wait_for(valid, timeout_s, 0.004), latest(self.peer, 'input validation', since)

    def close(self):
        self.peer.close()
        return self.node.stop()


@pytest.fixture
def rig(ros_env, limits):
    r = Rig(ros_env, limits)
    r.wait_started()
    yield r
    r.close()


def joint_state_msg(names, position, velocity=(), stamp=None) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp if stamp is not None else Time()
    msg.name = list(names)
    msg.position = [float(x) for x in position]
    msg.velocity = [float(x) for x in velocity]
    return msg


# -- strategies -----------------------------------------------------------------------------

finite = st.floats(-3.0, 3.0, allow_nan=False)
nonfinite = st.sampled_from([math.nan, math.inf, -math.inf])
huge = st.floats(min_value=1e30, max_value=1e300) | st.floats(min_value=-1e300, max_value=-1e30)


@st.composite
def nonfinite_joint_states(draw):
    """Model joint names, one or more position or velocity entries NaN or infinite."""
    q = [draw(finite) for _ in NAMES]
    qd = [draw(finite) for _ in NAMES]
    for i in draw(st.lists(st.integers(0, 5), min_size=1, max_size=6)):
        (q if draw(st.booleans()) else qd)[i] = draw(nonfinite)
    return dict(names=NAMES, position=q, velocity=qd)


@st.composite
def huge_joint_states(draw):
    """Finite but absurd velocities (1e30..1e300 rad/s): the torque overflows or is huge."""
    qd = [draw(finite) for _ in NAMES]
    for i in draw(st.lists(st.integers(0, 5), min_size=1, max_size=6)):
        qd[i] = draw(huge)
    return dict(names=NAMES, position=list(Q_GOOD), velocity=qd)


@st.composite
def wrong_length_joint_states(draw):
    """Model names with positions or velocities of the wrong length (empty arrays included)."""
    n_pos = draw(st.integers(0, 12))
    n_vel = draw(st.sampled_from([0, 6]) if n_pos != 6 else st.integers(1, 12).filter(lambda n: n != 6))
    names = list(NAMES)
    if draw(st.booleans()) and n_pos != 6:
        names = names + ['positioner_1'] * draw(st.integers(0, 1))
        n_pos = n_pos if n_pos != len(names) else n_pos + 1
    return dict(names=names, position=[draw(finite) for _ in range(n_pos)],
                velocity=[draw(finite) for _ in range(n_vel)])


@st.composite
def bad_name_joint_states(draw):
    """Empty, duplicated, unknown or missing joint names (arrays as long as the names)."""
    kind = draw(st.sampled_from(['empty', 'duplicated', 'unknown', 'missing']))
    names = list(NAMES)
    if kind == 'empty':
        names = []
    elif kind == 'duplicated':
        i = draw(st.integers(0, 5))
        names.insert(draw(st.integers(0, 6)), names[i])
    elif kind == 'unknown':
        i = draw(st.integers(0, 5))
        names[i] = draw(st.text(min_size=0, max_size=12).filter(lambda s: s not in NAMES))
    else:
        for i in sorted(draw(st.lists(st.integers(0, 5), min_size=1, max_size=6, unique=True)), reverse=True):
            del names[i]
    names = draw(st.permutations(names))
    return dict(names=names, position=[draw(finite) for _ in names],
                velocity=[draw(finite) for _ in names] if draw(st.booleans()) else [])


@st.composite
def bad_stamp_offsets(draw):
    """Header stamps in the future, the past and zero, relative to now (s); None is zero."""
    kind = draw(st.sampled_from(['future', 'past', 'zero']))
    if kind == 'zero':
        return None
    offset = draw(st.floats(2.0, 1e6))
    return offset if kind == 'future' else -offset


def publish_raw_state(peer, spec, stamp_s=None):
    stamp = to_time(peer.now_s() if stamp_s is None else stamp_s)
    peer.joint_state_pub.publish(joint_state_msg(spec['names'], spec['position'], spec['velocity'], stamp))


def joint_state_campaign(rig, cls, strategy, publish=publish_raw_state):
    """Publish EXAMPLES generated bad joint_states, each followed by a good one (as a driver
    that glitches now and then); check the wire after each."""
    COUNTS[cls] = 0

    @CAMPAIGN
    @given(spec=strategy)
    def one(spec):
        publish(rig.peer, spec)
        COUNTS[cls] += 1
        time.sleep(0.002)
        rig.good_state()
        time.sleep(0.002)
        rig.check_wire()
    one()


def assert_reported(rig, since, text, check='input validation', timeout_s=10.0):
    def seen():
        rig.good_state()
        return any(s.name == f'torque_node: {check}' and text in s.message and level(s) >= 1
                   for _, s in rig.peer.statuses(since))
    assert rig.peer.wait_for(seen, timeout_s, 0.005), (
        f'no {check!r} status mentioning {text!r}; last: {latest(rig.peer, check, since)}')


def finish(rig, dyn, also=None):
    """The node is up, and good input (joint_states, and `also`) brings back normal output."""
    assert rig.node.alive(), rig.node.output()
    if also is not None:
        good = rig.good_state
        rig.good_state = lambda: (also(), good())
    rig.recover(dyn)
    rig.wait_valid()
    rig.check_wire()
    assert rig.node.alive(), rig.node.output()


# -- joint_states ---------------------------------------------------------------------------

@pytest.mark.parametrize('cls, strategy, reason', [
    ('joint_states.nonfinite', nonfinite_joint_states(), 'non-finite position or velocity'),
    ('joint_states.wrong_lengths', wrong_length_joint_states(), 'joint_states rejected'),
    ('joint_states.bad_names', bad_name_joint_states(), 'joint_states rejected'),
])
def test_bad_joint_states(rig, dyn, cls, strategy, reason):
    since = time.monotonic()
    joint_state_campaign(rig, cls, strategy)
    assert_reported(rig, since, reason)
    finish(rig, dyn)


def test_absurd_joint_velocities_are_withheld_or_clamped(rig, dyn):
    """Velocities of 1e30..1e300 rad/s are finite, so accepted: the torque overflows (the
    command is withheld and reported) or is huge (clamped to the limits)."""
    since = time.monotonic()
    joint_state_campaign(rig, 'joint_states.absurd_velocity', huge_joint_states())
    # The last bad state is the one held until good input returns: its torque is reported.
    rig.peer.publish_joint_state(NAMES, Q_GOOD, [1e300] * 6)
    assert_reported(rig, since, 'computed torque not finite')
    finish(rig, dyn)


def test_bad_joint_state_stamps(rig, dyn):
    """Stamps far in the future, in the past and zero are refused with a reason; a future
    stamp must not lock out the good messages that follow it."""
    since = time.monotonic()

    def publish(peer, offset):
        stamp = 0.0 if offset is None else peer.now_s() + offset
        peer.joint_state_pub.publish(joint_state_msg(NAMES, rig.q + 0.3, rig.qd, to_time(stamp)))
    joint_state_campaign(rig, 'joint_states.bad_stamps', bad_stamp_offsets(), publish)
    assert_reported(rig, since, 'joint_states rejected: stamp')
    # The good messages kept being used: the output is the core's torque for them.
    finish(rig, dyn)


# -- joint_trajectory -----------------------------------------------------------------------

@st.composite
def bad_trajectories(draw):
    """Trajectories every one of which JTC would refuse: (kind, JointTrajectory-building dict)."""
    kind = draw(st.sampled_from(['non_increasing', 'negative_time', 'nan', 'names', 'past_start',
                                 'point_length', 'no_points', 'no_positions']))
    n = draw(st.integers(2, 8))
    times = sorted(draw(st.lists(st.floats(0.01, 3.0), min_size=n, max_size=n, unique=True)))
    pos = [[draw(finite) for _ in NAMES] for _ in range(n)]
    vel = [[draw(finite) for _ in NAMES] for _ in range(n)] if draw(st.booleans()) else None
    names = list(NAMES)
    start = 0.0
    if kind == 'non_increasing':
        i = draw(st.integers(1, n - 1))
        times[i] = times[i - 1] - draw(st.sampled_from([0.0, 0.001, 1.0]))
    elif kind == 'negative_time':
        times[0] = -draw(st.floats(0.001, 100.0))
    elif kind == 'nan':
        rows = draw(st.sampled_from(['pos', 'vel'])) if vel is not None else 'pos'
        target = pos if rows == 'pos' else vel
        target[draw(st.integers(0, n - 1))][draw(st.integers(0, 5))] = draw(nonfinite)
    elif kind == 'names':
        sub = draw(st.sampled_from(['unknown', 'missing', 'duplicated']))
        i = draw(st.integers(0, 5))
        if sub == 'unknown':
            names[i] = draw(st.text(max_size=10).filter(lambda s: s not in NAMES))
        elif sub == 'duplicated':
            names[i] = names[(i + 1) % 6]
        else:
            del names[i]
            pos = [p[:5] for p in pos]
            vel = None if vel is None else [v[:5] for v in vel]
    elif kind == 'past_start':
        start = -draw(st.floats(10.0, 1e6))  # relative to now, resolved at publication
    elif kind == 'point_length':
        i = draw(st.integers(0, n - 1))
        pos[i] = pos[i][:draw(st.integers(0, 5))] if draw(st.booleans()) else pos[i] + [0.0]
        if not pos[i]:
            pos[i] = [0.0] * 7
    elif kind == 'no_points':
        times, pos, vel = [], [], None
    else:  # velocities only
        vel = vel or [[0.0] * 6 for _ in range(n)]
        pos = [[] for _ in range(n)]
    return kind, dict(names=names, times=times, pos=pos, vel=vel, start=start)


def trajectory_msg(peer, spec) -> JointTrajectory:
    msg = JointTrajectory()
    start = spec['start']
    msg.header.stamp = to_time(peer.now_s() + start) if start < 0 else to_time(start)
    msg.joint_names = list(spec['names'])
    for i, t in enumerate(spec['times']):
        p = JointTrajectoryPoint()
        p.positions = [float(x) for x in spec['pos'][i]]
        if spec['vel'] is not None:
            p.velocities = [float(x) for x in spec['vel'][i]]
        sec = math.floor(t)
        p.time_from_start = Duration(sec=int(sec), nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)
        msg.points.append(p)
    return msg


def wait_rejected(rig, count, timeout_s=10.0):
    def done():
        rig.good_state()
        s = latest(rig.peer, 'input validation')
        return s is not None and kv(s)['trajectories_rejected'] == str(count)
    assert rig.peer.wait_for(done, timeout_s, 0.005), latest(rig.peer, 'input validation')


def test_bad_trajectories_are_all_rejected(rig, dyn):
    """Non-increasing or negative time_from_start, NaN, wrong names, a start far in the past,
    wrong point lengths, no points, no positions: each one rejected (the node's count of
    rejected trajectories equals the number sent, none accepted), reported at once."""
    kinds: dict[str, int] = {}
    COUNTS['joint_trajectory.invalid'] = 0

    @CAMPAIGN
    @given(case=bad_trajectories())
    def one(case):
        kind, spec = case
        rig.peer.trajectory_pub.publish(trajectory_msg(rig.peer, spec))
        COUNTS['joint_trajectory.invalid'] += 1
        kinds[kind] = kinds.get(kind, 0) + 1
        rig.good_state()
        time.sleep(0.003)
        rig.check_wire()
    one()
    print(f'\ninvalid trajectories by kind: {kinds}')
    wait_rejected(rig, COUNTS['joint_trajectory.invalid'])
    status = latest(rig.peer, 'input validation')
    assert kv(status)['trajectories_accepted'] == '0'
    assert level(status) == 2 and 'trajectory rejected' in status.message
    # A good trajectory is accepted after all that; once it is over, the measured state rules.
    rig.good_trajectory()
    rig.recover(dyn)
    rig.wait_valid()
    s = latest(rig.peer, 'input validation')
    assert kv(s)['trajectories_accepted'] == '1'
    rig.check_wire()
    assert rig.node.alive()


@st.composite
def absurd_trajectories(draw):
    """Valid in form, absurd in size: positions up to 1e300 rad, steps down to 1 ns."""
    n = draw(st.integers(2, 5))
    step = draw(st.sampled_from([1e-9, 1e-6, 1e-3]))
    times = [0.001 + i * step for i in range(n)]
    pos = [[draw(huge | finite) for _ in NAMES] for _ in range(n)]
    vel = [[draw(huge | finite) for _ in NAMES] for _ in range(n)] if draw(st.booleans()) else None
    return dict(names=list(NAMES), times=times, pos=pos, vel=vel, start=0.0)


def test_absurd_trajectories_never_reach_the_wire(rig, dyn):
    """Huge positions and velocities over tiny steps overflow the splines: such a trajectory
    must be refused (or its output withheld), never crash the loop."""
    since = time.monotonic()
    COUNTS['joint_trajectory.absurd_values'] = 0

    @CAMPAIGN
    @given(spec=absurd_trajectories())
    def one(spec):
        rig.peer.trajectory_pub.publish(trajectory_msg(rig.peer, spec))
        COUNTS['joint_trajectory.absurd_values'] += 1
        for _ in range(3):
            rig.good_state()
            time.sleep(0.002)
        rig.check_wire()
        assert rig.node.alive(), rig.node.output()
    one()
    assert_reported(rig, since, 'trajectory')
    rig.good_trajectory()
    finish(rig, dyn)


def test_huge_trajectory_is_capped_without_stalling(rig, dyn):
    """200 000 points (17.6 MB): refused by the 100 000-point cap before it is converted.
    The longest gap between effort commands while it arrives is printed."""
    msg = JointTrajectory()
    msg.joint_names = list(NAMES)
    point = [float(x) for x in rig.q]
    msg.points = [JointTrajectoryPoint(positions=point, time_from_start=to_duration(0.001 * (i + 1)))
                  for i in range(200_000)]
    stop = threading.Event()

    def stream():
        while not stop.is_set():
            rig.good_state()
            time.sleep(0.002)
    th = threading.Thread(target=stream, daemon=True)
    th.start()
    try:
        time.sleep(0.3)
        t0 = time.monotonic()
        rig.peer.trajectory_pub.publish(msg)
        COUNTS['joint_trajectory.huge_200k_points'] = 1
        assert rig.peer.wait_for(lambda: (s := latest(rig.peer, 'input validation', t0)) is not None
                                 and 'more than the limit' in s.message, 20)
        time.sleep(0.5)
    finally:
        stop.set()
        th.join()
    with rig.peer.lock:
        times = [t for t, _ in rig.peer.efforts if t > t0 - 0.2]
    # (printed, not asserted: bench/bench_big_inputs.py measures it; nan, not a crash, if a
    # loaded machine delivered fewer than two commands meanwhile)
    gap = float(np.max(np.diff(times))) if len(times) > 1 else math.nan
    print(f'\n200k-point trajectory: longest gap between effort commands {gap * 1e3:.1f} ms')
    MEASURED['huge_trajectory_max_gap_ms'] = round(gap * 1e3, 1)
    s = latest(rig.peer, 'input validation', t0)
    assert '200000 points' in s.message and kv(s)['trajectories_accepted'] == '0'
    rig.good_trajectory()
    finish(rig, dyn)



# -- tool_wrench ----------------------------------------------------------------------------

@st.composite
def bad_wrenches(draw):
    kind = draw(st.sampled_from(['unknown_frame', 'nonfinite', 'absurd']))
    w = [draw(st.floats(-100, 100)) for _ in range(6)]
    frame = draw(st.sampled_from(['tool0', 'base_link', '']))
    if kind == 'unknown_frame':
        frame = draw(st.text(min_size=1, max_size=16).filter(lambda s: s not in ('tool0', 'base_link')))
    elif kind == 'nonfinite':
        for i in draw(st.lists(st.integers(0, 5), min_size=1, max_size=6)):
            w[i] = draw(nonfinite)
    else:
        for i in draw(st.lists(st.integers(0, 5), min_size=1, max_size=6)):
            w[i] = draw(st.sampled_from([1e12, -1e12]) | huge)
    return kind, frame, w


def test_bad_wrenches(rig, dyn, limits):
    """Unknown frames and NaN are refused with a reason; absurd magnitudes (1e12 N and up)
    are accepted and the torques clamped to the effort limits, or withheld if they overflow."""
    kinds: dict[str, int] = {}
    since = time.monotonic()
    COUNTS['tool_wrench.bad'] = 0

    @CAMPAIGN
    @given(case=bad_wrenches())
    def one(case):
        kind, frame, w = case
        rig.peer.publish_wrench(frame, w[:3], w[3:])
        COUNTS['tool_wrench.bad'] += 1
        kinds[kind] = kinds.get(kind, 0) + 1
        rig.good_state()
        time.sleep(0.003)
        rig.check_wire()
    one()
    print(f'\nbad wrenches by kind: {kinds}')
    assert_reported(rig, since, 'tool_wrench rejected')
    # 1e12 N along the tool's x axis: every joint it loads is clamped to its limit. Published
    # until a clamped command comes (not for a fixed window: on a loaded machine the commands of
    # a 0.3 s window all came before the node had taken the first such wrench, once).
    since = time.monotonic()
    start = len(rig.peer.efforts)
    COUNTS['tool_wrench.1e12_N'] = 0

    def clamped():
        rig.peer.publish_wrench('tool0', [1e12, 0.0, 0.0], [0.0, 0.0, 0.0])
        COUNTS['tool_wrench.1e12_N'] += 1
        rig.good_state()
        with rig.peer.lock:
            return any(np.any(np.isclose(np.abs(d), limits, rtol=1e-12)) for _, d in rig.peer.efforts[start:])
    assert rig.peer.wait_for(clamped, 15, 0.004), 'no clamped effort command under a 1e12 N wrench'
    rig.check_wire()
    # The effort-limits status is in the periodic set (diagnostics.period_s): the wrench goes
    # on until one has come, or it would have expired by then on a slow machine.
    good = rig.good_state
    rig.good_state = lambda: (rig.peer.publish_wrench('tool0', [1e12, 0.0, 0.0], [0.0, 0.0, 0.0]), good())
    try:
        assert_reported(rig, since, 'clamped', check='effort limits')
    finally:
        rig.good_state = good
    # A wrench that stops is itself a warning (treated as zero): the sensor keeps publishing.
    finish(rig, dyn, also=lambda: rig.peer.publish_wrench('tool0', [0.0] * 3, [0.0] * 3))


# -- messages that are not CDR of their type, and big ones -----------------------------------

def malformed(good: bytes) -> dict[str, bytes]:
    """Three ways a message fails to deserialize: cut in the middle, the first string's
    length set to 0x7fffffff (header.frame_id, after the 8-byte stamp), garbage."""
    huge_string = bytearray(good)
    huge_string[12:16] = (0x7fffffff).to_bytes(4, 'little')
    return {'truncated': good[:len(good) // 2], 'string_0x7fffffff': bytes(huge_string),
            'garbage': b'\x00\x01\x00\x00' + b'\xff' * 24}


def test_malformed_cdr_on_every_topic_is_refused_counted_and_reported(rig, dyn):
    """Raw bytes that fail to deserialize, on each subscribed topic: the node stays up, goes on
    commanding after each, and reports the topic, the reason and the count in input validation."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message

    traj = JointTrajectory(joint_names=list(NAMES),
                           points=[JointTrajectoryPoint(positions=[float(x) for x in rig.q], time_from_start=to_duration(0.1))])
    goods = {'joint_states': (rig.peer.joint_state_pub, joint_state_msg(NAMES, rig.q, rig.qd)),
             'joint_trajectory': (rig.peer.trajectory_pub, traj),
             'tool_wrench': (rig.peer.wrench_pub, WrenchStamped())}
    for topic, (pub, msg) in goods.items():
        for n, (kind, raw) in enumerate(malformed(serialize_message(msg)).items(), start=1):
            since = time.monotonic()
            pub.publish(raw)
            COUNTS[f'{topic}.malformed_cdr'] = COUNTS.get(f'{topic}.malformed_cdr', 0) + 1

            def reported():
                rig.good_state()
                s = latest(rig.peer, 'input validation', since)
                return s is not None and kv(s)[f'{topic}_undecoded'] == str(n)
            assert rig.peer.wait_for(reported, 15, 0.005), (kind, latest(rig.peer, 'input validation', since),
                                                            rig.node.output()[-3000:])
            s = latest(rig.peer, 'input validation', since)
            assert level(s) >= 1 and f'{topic if topic != "joint_trajectory" else "trajectory"} rejected: cannot decode' \
                in s.message, (kind, s.message)
            assert rig.node.alive(), rig.node.output()
            after = len(rig.peer.efforts)
            assert rig.peer.wait_for(lambda: (rig.good_state(), len(rig.peer.efforts) > after + 5)[1], 15, 0.005), \
                f'no effort commands after the {kind} {topic} message'
            rig.check_wire()
    rig.good_trajectory()
    finish(rig, dyn, also=lambda: rig.peer.publish_wrench('tool0', [0.0] * 3, [0.0] * 3))


def big_trajectory_bytes(q, n_points: int, first_s: float = 0.001) -> bytes:
    """A trajectory holding q (rad) for n_points points 1 ms apart from first_s (s after its
    start), serialized."""
    import array

    from rclpy.serialization import serialize_message

    msg = JointTrajectory()
    msg.joint_names = list(NAMES)
    point = array.array('d', [float(x) for x in q])
    msg.points = [JointTrajectoryPoint(positions=point, time_from_start=to_duration(first_s + 0.001 * i))
                  for i in range(n_points)]
    return serialize_message(msg)


def test_a_big_trajectory_is_prepared_while_the_node_commands_then_executed(rig, dyn):
    """99 999 points (8.8 MB) are decoded and prepared off the control loop: cycles run while
    it is prepared (the node says how many), then its torques are commanded."""
    q_b = np.radians([-30.0, 50.0, -10.0, 20.0, 30.0, -40.0])
    # Its first point 3 s after the start: the approach from where the arm is keeps the speed
    # limits (reached in 1 ms, it is refused at receipt).
    raw = big_trajectory_bytes(q_b, 99_999, first_s=3.0)
    t0 = time.monotonic()
    rig.peer.trajectory_pub.publish(raw)
    COUNTS['joint_trajectory.big_99999_points'] = 1
    expected = dyn.torque(q_b, np.zeros(6), np.zeros(6))

    def executing():
        rig.good_state()
        with rig.peer.lock:
            last = rig.peer.efforts[-1][1] if rig.peer.efforts else None
        return last is not None and np.allclose(last, expected, rtol=1e-9, atol=1e-9)
    # (60 s: at load 10 the 8.8 MB reached the node 30 s after the publish)
    assert rig.peer.wait_for(executing, 60, 0.004), rig.node.output()[-3000:]
    s = latest(rig.peer, 'input validation', t0)
    assert s is None or kv(s)['trajectories_rejected'] == '0', s
    log = rig.node.output()
    import re
    m = re.search(r'trajectory of 99999 points prepared in [0-9.]+ s, (\d+) control cycles meanwhile', log)
    assert m and int(m.group(1)) > 0, log[-3000:]
    with rig.peer.lock:
        times = [t for t, _ in rig.peer.efforts if t > t0]
    print(f'\n99 999-point trajectory: {m.group(0)}; longest gap between effort commands '
          f'{np.max(np.diff(times)) * 1e3:.1f} ms')
    rig.check_wire()
    assert rig.node.alive()


def test_a_trajectory_over_the_byte_cap_is_refused_unread(ros_env, limits, dyn):
    rig = Rig(ros_env, limits, ['-p', 'inputs.max_trajectory_bytes:=100000'])
    try:
        rig.wait_started()
        raw = big_trajectory_bytes(rig.q, 2000)  # 176 kB
        since = time.monotonic()
        rig.peer.trajectory_pub.publish(raw)
        COUNTS['joint_trajectory.over_byte_cap'] = 1
        assert_reported(rig, since, f'trajectory rejected: {len(raw)} bytes, more than '
                        'inputs.max_trajectory_bytes (100000)')
        s = latest(rig.peer, 'input validation', since)
        assert kv(s)['joint_trajectory_undecoded'] == '1' and kv(s)['trajectories_rejected'] == '1'
        rig.good_trajectory()
        finish(rig, dyn)
    finally:
        rig.close()


def test_joint_states_and_wrenches_over_the_byte_cap_are_refused_unread(rig, dyn):
    """A joint_states of 200 000 names (5.4 MB) and a wrench with a 100 kB frame id, both far
    over inputs.max_message_bytes: refused unread (the node's reader thread sizes each message
    before Python holds it: capped_subscription.py), counted, and the node commands on."""
    import array

    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message

    names = [f'joint_{i}' for i in range(200_000)]
    big_state = serialize_message(JointState(name=names, position=array.array('d', bytes(8 * len(names)))))
    from std_msgs.msg import Header
    big_wrench = serialize_message(WrenchStamped(header=Header(frame_id="x" * 100_000)))
    for topic, pub, raw in (('joint_states', rig.peer.joint_state_pub, big_state),
                            ('tool_wrench', rig.peer.wrench_pub, big_wrench)):
        since = time.monotonic()
        pub.publish(raw)
        COUNTS[f'{topic}.over_byte_cap'] = 1
        # (Counted on /diagnostics; the reason there or in the log: the next good state may
        # clear the status's message before the periodic set goes out, and the log is
        # throttled to one refusal a second.)
        text = f'{topic} rejected: {len(raw)} bytes, more than inputs.max_message_bytes (65536) (refused unread)'

        def counted():  # (no good states meanwhile: 10 of them would push the big one out of the
            # peer's KEEP_LAST history before DDS has delivered all its fragments, under load)
            s = latest(rig.peer, 'input validation', since)
            return (s is not None and kv(s)[f'{topic}_undecoded'] == '1'
                    and (text in s.message or text in rig.node.output()))
        assert rig.peer.wait_for(counted, 15, 0.005), (latest(rig.peer, 'input validation', since),
                                                       rig.node.output()[-3000:])
        after = len(rig.peer.efforts)
        assert rig.peer.wait_for(lambda: (rig.good_state(), len(rig.peer.efforts) > after + 5)[1], 15, 0.005), \
            f'no effort commands after the {topic} message over the cap'
        rig.check_wire()
    finish(rig, dyn, also=lambda: rig.peer.publish_wrench('tool0', [0.0] * 3, [0.0] * 3))



@pytest.mark.parametrize('executor', ['events', 'single_threaded'])
def test_with_cycle_trigger_joint_states_a_state_taken_before_the_spin_is_answered(ros_env, executor):
    """cycle_trigger joint_states, the node in this process (real rclpy and DDS, the peer a
    participant of its own): one state, taken by the node's reader thread before the node is
    spun, and no other after it, is answered with a command once the node spins. Its wake found
    no executor (node.executor None until spin adds the node), so it sat in the inbox with no
    cycle until a next state came (attack10: no command in 20 s over DDS in 1 of 3 starts)."""
    import rclpy
    from rclpy.parameter import Parameter

    from rv12l_dynamics.ros.torque_node import TorqueNode, spin

    peer = Peer(int(ros_env['ROS_DOMAIN_ID']))
    # (The default context: spin() runs the node's own executors on it, as main() does.)
    rclpy.init(domain_id=int(ros_env['ROS_DOMAIN_ID']))
    stop = threading.Event()
    spinner = None
    try:
        node = TorqueNode(parameter_overrides=[
            Parameter('cycle_trigger', value='joint_states'), Parameter('executor', value=executor),
            Parameter('joint_state_timeout_s', value=60.0), Parameter('inputs.trajectory_receiver', value='node')])
        assert node._inputs is not None, 'the reader is not supported here: nothing to test'
        # (The command must find the peer's subscription matched: no other comes.)
        assert peer.wait_for(lambda: peer.joint_state_pub.get_subscription_count() > 0
                             and node.effort_pub.get_subscription_count() > 0, 30, 0.001)
        peer.publish_joint_state(NAMES, Q_GOOD, np.zeros(6))
        assert peer.wait_for(lambda: len(node._inputs.inboxes['joint_states']) > 0, 30, 0.001), 'the reader took nothing'
        spinner = threading.Thread(target=spin, args=(node, executor, stop.is_set), daemon=True)
        spinner.start()
        # (Stale only after 60 s: until then a cycle comes only with a state.)
        assert peer.wait_for(lambda: len(peer.efforts) > 0, 10, 0.01), 'the state taken before the spin: no command'
    finally:
        stop.set()
        if spinner is not None:
            spinner.join(10)
        peer.close()
        if spinner is None or not spinner.is_alive():
            node.destroy_node()
        rclpy.try_shutdown()


FLOOD = '''
import array, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('flooder')
pub = node.create_publisher(JointState, 'joint_states', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
n = int(sys.argv[1]) // 12
raw = serialize_message(JointState(name=['j'] * n, position=array.array('d', bytes(8 * n))))
while pub.get_subscription_count() == 0:
    time.sleep(0.01)
print(len(raw), flush=True)
end = time.monotonic() + float(sys.argv[2])
sent = 0
while time.monotonic() < end:
    pub.publish(raw)
    sent += 1
print(sent, flush=True)
'''


def test_a_flood_of_joint_states_just_over_the_byte_cap_does_not_stall_the_loop(rig, ros_env):
    """joint_states of 88 kB (just over inputs.max_message_bytes, 64 KiB) published as fast as
    a process can (10-14 kHz here) for 4 s: each is refused unread and counted, and the 500 Hz
    loop keeps most of its rate. Each refusal's throttled log call cost the loop's thread
    0.40-0.44 ms in rclpy even when the line was dropped: the loop fell to 9-81 cycles/s of 500
    during such a flood (attack10, load 2-2.6; 454-475 once decided before rclpy's logger).
    (A tenth of the rate measured just before, in the same run: the stalled loop kept 0.3
    cycles/s in this test, the fixed one most of its rate, also beside two CPU-bound processes.)"""
    import subprocess
    import sys

    def cycles_per_s(seconds):
        n0, t0 = len(rig.peer.efforts), time.monotonic()
        time.sleep(seconds)
        return (len(rig.peer.efforts) - n0) / (time.monotonic() - t0)

    before = cycles_per_s(2.0)
    flood = subprocess.Popen([sys.executable, '-c', FLOOD, '88000', '4.0'], env=ros_env,
                             stdout=subprocess.PIPE, text=True)
    try:
        size = int(flood.stdout.readline())  # (matched: the flood starts)
        time.sleep(0.5)
        during = cycles_per_s(3.0)
        sent = int(flood.stdout.readline())
    finally:
        flood.kill()
        flood.wait()
    assert size > 65536
    assert rig.node.alive()
    s = latest(rig.peer, 'input validation')
    assert rig.peer.wait_for(lambda: (rig.good_state(), int(kv(latest(rig.peer, 'input validation'))
                                                            ['joint_states_undecoded']) > 0)[1], 15, 0.01), s
    COUNTS['joint_states.over_byte_cap_flood'] = sent
    MEASURED['over_cap_flood_cycles_per_s_before_during'] = (before, during)
    assert during > before / 10, f'{during:.0f} cycles/s during the flood of {sent} messages, {before:.0f} before'
    rig.check_wire()


def test_with_the_executor_as_state_reader_a_big_joint_states_is_refused_after_rclpys_take(ros_env, limits, dyn):
    """inputs.state_reader "executor": rclpy's executor takes joint_states (no reader thread),
    and one over the byte cap is still refused and counted, after the take (no "unread")."""
    import array

    from rclpy.serialization import serialize_message

    rig = Rig(ros_env, limits, ['-p', 'inputs.state_reader:=executor'])
    try:
        rig.wait_started()
        names = [f'joint_{i}' for i in range(20_000)]
        raw = serialize_message(JointState(name=names, position=array.array('d', bytes(8 * len(names)))))
        since = time.monotonic()
        rig.peer.joint_state_pub.publish(raw)
        text = f'joint_states rejected: {len(raw)} bytes, more than inputs.max_message_bytes (65536)'

        def counted():  # (no good states meanwhile: they could push the big one out of the peer's history)
            s = latest(rig.peer, 'input validation', since)
            return s is not None and kv(s)['joint_states_undecoded'] == '1' and text in rig.node.output()
        assert rig.peer.wait_for(counted, 15, 0.005), rig.node.output()[-3000:]
        assert f'{text} (refused unread)' not in rig.node.output()
        assert 'taken by the executor' not in rig.node.output()  # (asked for: no warning)
        finish(rig, dyn)
    finally:
        rig.close()
