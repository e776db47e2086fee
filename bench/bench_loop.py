"""The live loop of torque_node over DDS, against a bare rclpy node started the same way.

    .venv/bin/python bench/bench_loop.py [--rate 1000] [--seconds 60] [--executors events,single_threaded]
                                         [--modes timer,joint_states] [--subjects bare,node]

For each executor and cycle mode, four processes on this machine (loopback DDS, domain
--domain): the subject (torque_node, or the bare node of `bench_loop.py bare`), a publisher
(`bench_loop.py pub`: one long trajectory, then joint_states at --rate) and a recorder
(`bench_loop.py rec`: subscribes to everything the subject publishes, stamps arrivals).

Figures, over a window of --seconds after --warmup seconds of streaming:

* cycles on time: cycle starts (torque_node: the ~/feedforward header stamp, taken at the
  start of the cycle on the node clock; bare: the first value of its message, the same
  instant) whose gap from the previous start is at most 1.5 periods, over the cycles the
  window should hold (rate x window). A late or skipped cycle counts as not on time.
* latency (mode joint_states): every joint_states message carries its publish instant in
  header.stamp (CLOCK_REALTIME, which is also the node's ROS clock on this machine) and a
  position unique within 20 s (a smooth motion with a sequence number folded in). With
  command_source "measured", ~/feedforward echoes that position exactly (and the torques of
  the effort command, bit for bit), so each effort command is matched to the joint_states
  message it was computed from. `in->out` is the effort command's arrival at the recorder
  minus the joint_states stamp: the whole round trip a controller sees (DDS both ways and
  the node's cycle); `in->cycle` is the feedforward stamp minus the joint_states stamp (DDS
  in and the executor's dispatch, up to the start of the cycle).
* CPU: utime+stime of the subject from /proc/<pid>/stat over the window, % of one core.

The bare node is the floor: mode timer publishes one Float64MultiArray of 6 values per
timer tick, mode joint_states (echo) publishes one per joint_states message received.
"""

from __future__ import annotations

import os

# Before rclpy is imported anywhere: DDS discovery stays on loopback.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '60')

import argparse
import array
import json
import math
from pathlib import Path
import signal
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np

from children import spawn  # noqa: E402,F401 - (the other benchmarks take it from here too)

HERE = Path(__file__).resolve()
NAMES = tuple(f'joint_{i}' for i in range(1, 7))
Q_HOME = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
PATTERN = 20000
"""joint_states positions repeat after this many messages (20 s at 1 kHz)."""
CLK_TCK = os.sysconf('SC_CLK_TCK')


# -- shared helpers (bench_startup.py and bench_memory.py import these) ---------------------

_DOMAIN_LOCKS: dict[int, object] = {}


def claim(domain: int | None = None) -> int:
    """`domain` (None: a free one), held for this process's life with the lock tests take
    (rv12l_dynamics.ros.domains): a test in the same domain took a benchmark's torque_node
    /diagnostics for its own node's. One line and exit 2 if another run holds it."""
    from rv12l_dynamics.ros.domains import DomainTaken, claim_domain

    if domain in _DOMAIN_LOCKS:
        return domain
    try:
        domain, lock = claim_domain(domain)
    except DomainTaken as err:
        print(f'{Path(sys.argv[0]).name}: {err}', file=sys.stderr)
        sys.exit(2)
    _DOMAIN_LOCKS[domain] = lock
    return domain


def ros_env(domain: int | None = None) -> dict[str, str]:
    """The environment of a benchmark's processes, in `domain` claim()ed."""
    domain = claim(domain)
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def node_command() -> list[str]:
    return [str(Path(sys.prefix) / 'bin' / 'torque_node')]


def cpu_s(pid: int) -> float:
    """utime + stime of a process, s."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_kib(pid: int) -> int:
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    return 0


def load() -> str:
    return '/'.join(f'{x:.2f}' for x in os.getloadavg())


def stop(proc: subprocess.Popen, timeout_s: float = 10.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def pattern_state(k: int, rate_hz: float) -> tuple[list[float], list[float]]:
    """Position and velocity of joint_states message k: a smooth motion, unique per k mod PATTERN."""
    t = (k % PATTERN) / rate_hz
    w = 2 * math.pi / (PATTERN / rate_hz)  # one period per pattern: continuous at the wrap
    amp = np.radians([20.0, 10.0, 15.0, 25.0, 15.0, 30.0])
    harm = np.array([1, 2, 1, 3, 2, 1])
    q = Q_HOME + amp * np.sin(harm * w * t)
    qd = amp * harm * w * np.cos(harm * w * t)
    return q.tolist(), qd.tolist()


def pattern_table(rate_hz: float) -> tuple[list[array.array], list[array.array]]:
    pos, vel = [], []
    for k in range(PATTERN):
        q, qd = pattern_state(k, rate_hz)
        pos.append(array.array('d', q))
        vel.append(array.array('d', qd))
    return pos, vel


def trajectory_msg(duration_s: float, start_ns: int, variant: int = 0):
    """A slow varying JointTrajectory with a point every 0.1 s (quintic: q, qd, qdd given);
    `variant` shifts its phase and amplitude, for a stream of different ones."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(start_ns, 1_000_000_000)
    msg.joint_names = list(NAMES)
    amp = np.radians([15.0, 8.0, 10.0, 20.0, 10.0, 25.0]) * (1.0 - 0.05 * (variant % 5))
    w = 2 * math.pi / 7.0
    phase = 0.7 * variant
    for t in np.arange(0.0, duration_s, 0.1):
        p = JointTrajectoryPoint()
        p.positions = (Q_HOME + amp * np.sin(w * t + phase)).tolist()
        p.velocities = (amp * w * np.cos(w * t + phase)).tolist()
        p.accelerations = (-amp * w * w * np.sin(w * t + phase)).tolist()
        p.time_from_start = Duration(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)) % 1_000_000_000)
        msg.points.append(p)
    return msg


def pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if len(a) else math.nan


# -- the processes ------------------------------------------------------------------------

def run_bare(args: argparse.Namespace) -> int:
    """The floor: a timer (or a joint_states callback) publishing one Float64MultiArray of 6."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = Node('bare_node')
    qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Float64MultiArray, 'effort_controller/commands', qos)
    msg = Float64MultiArray()
    clock = node.get_clock()

    def tick():
        msg.data = [clock.now().nanoseconds * 1e-9, 0.0, 1.0, 2.0, 3.0, 4.0]
        pub.publish(msg)

    def echo(js):
        msg.data = [clock.now().nanoseconds * 1e-9, js.header.stamp.sec + js.header.stamp.nanosec * 1e-9,
                    js.position[0], 2.0, 3.0, 4.0]
        pub.publish(msg)

    if args.mode == 'timer':
        node.create_timer(1.0 / args.rate, tick)
    else:
        node.create_subscription(JointState, 'joint_states', echo, qos)
    if args.executor == 'events':
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def run_pub(args: argparse.Namespace) -> int:
    """joint_states at --rate for --seconds (after the subject is up), and one trajectory."""
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    rclpy.init()
    node = Node('bench_publisher')
    qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
    js_pub = node.create_publisher(JointState, 'joint_states', qos)
    traj_pub = node.create_publisher(JointTrajectory, 'joint_trajectory', qos)
    pos, vel = pattern_table(args.rate)
    deadline = time.monotonic() + 30.0
    # Up means: it publishes effort commands, and (torque_node, echo) has matched joint_states.
    while time.monotonic() < deadline and not (
            node.count_publishers('effort_controller/commands') > 0
            and (not args.wait_js or js_pub.get_subscription_count() > 0)
            and (not args.trajectory or traj_pub.get_subscription_count() > 0)):
        time.sleep(0.01)
    if args.trajectory:
        traj_pub.publish(trajectory_msg(args.seconds + 5.0, time.time_ns() + 200_000_000))
    msg = JointState()
    msg.name = list(NAMES)
    n = int(args.seconds * args.rate)
    stamps = np.zeros(n, dtype=np.int64)
    period_ns = int(round(1e9 / args.rate))
    print(f'STREAMING {time.time_ns()}', flush=True)
    next_ns = time.monotonic_ns()
    k = 0
    every = int(args.traj_every * args.rate) if args.trajectory and args.traj_every > 0 else 0
    try:
        while k < n:
            if every and k and k % every == 0:
                # The next one, starting now: it replaces the rest of the one in force.
                traj_pub.publish(trajectory_msg(args.traj_every * 1.5, time.time_ns(), k // every))
            now = time.monotonic_ns()
            if now < next_ns:
                time.sleep((next_ns - now) * 1e-9)
            next_ns += period_ns
            r = k % PATTERN
            msg.position = pos[r]
            msg.velocity = vel[r]
            t = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
            js_pub.publish(msg)
            stamps[k] = t
            k += 1
    except KeyboardInterrupt:
        pass
    np.save(args.out, stamps[:k])
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def run_rec(args: argparse.Namespace) -> int:
    """Subscribes to every output of the subject; arrival instants (CLOCK_REALTIME ns) to --out."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = Node('bench_recorder')
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pos, _ = pattern_table(args.rate)
    residue = {bytes(p): k for k, p in enumerate(pos)}
    effort: list[tuple[int, bytes]] = []  # arrival ns, the torques' bytes
    bare: list[tuple[int, float, float]] = []  # arrival ns, cycle stamp s, joint_states stamp s
    ff: list[tuple[int, int, int, bytes]] = []  # arrival ns, stamp ns, residue or -1, torques' bytes
    counts = {'terms': 0, 'diagnostics': 0}

    def on_effort(m):
        t = time.time_ns()
        if args.bare:
            d = m.data
            bare.append((t, d[0], d[1]))
        else:
            effort.append((t, bytes(m.data)))

    def on_ff(m):
        t = time.time_ns()
        ff.append((t, m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                   residue.get(bytes(m.position), -1), bytes(m.effort)))

    def on_terms(_m):
        counts['terms'] += 1

    def on_diag(_m):
        counts['diagnostics'] += 1

    node.create_subscription(Float64MultiArray, 'effort_controller/commands', on_effort, qos)
    if not args.commands_only:
        node.create_subscription(JointState, 'torque_node/feedforward', on_ff, qos)
        node.create_subscription(Float64MultiArray, 'torque_node/torque_terms', on_terms, qos)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, qos)
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException, RuntimeError):
        pass  # RuntimeError: the EventsExecutor interrupted by SIGINT in rclpy 7.1
    if args.bare:
        arr = np.array(bare, dtype=float).reshape(-1, 3)
        np.savez(args.out, bare_arrival_ns=arr[:, 0].astype(np.int64), bare_stamp_s=arr[:, 1],
                 bare_js_s=arr[:, 2], **{k: v for k, v in counts.items()})
    elif args.commands_only:
        arr = np.array([t for t, _ in effort], dtype=np.int64)
        tau = np.frombuffer(b''.join(k for _, k in effort), dtype=np.float64).reshape(len(effort), -1)
        np.savez(args.out, effort_arrival_ns=arr, effort_tau=tau, **counts)
    else:
        by_tau: dict[bytes, list[int]] = {}
        for t, key in effort:
            by_tau.setdefault(key, []).append(t)
        # Join each feedforward with the effort command of the same cycle: the same torques,
        # the arrival nearest to its own (the torques recur with the joint_states pattern).
        rows = [(t_ff, stamp, r, min(by_tau[key], key=lambda t, t_ff=t_ff: abs(t - t_ff)) if key in by_tau else -1)
                for t_ff, stamp, r, key in ff]
        arr = np.array(rows, dtype=np.int64).reshape(-1, 4)
        np.savez(args.out, ff_arrival_ns=arr[:, 0], ff_stamp_ns=arr[:, 1], ff_residue=arr[:, 2],
                 effort_arrival_ns=arr[:, 3], efforts=len(effort), **counts)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# -- the cycle in-process ------------------------------------------------------------------

def run_cycle(args: argparse.Namespace) -> int:
    """CPU per control cycle, in this process: TorqueNode._on_joint_state_raw (which runs the cycle,
    cycle_trigger joint_states, command_source auto on an active trajectory) and its parts. The
    trajectory comes as the node's own do (its bytes to the subscription's callback: the worker
    thread prepares and previews it); the figures say how many cycles its preview served.
    (thread time: the worker's evaluation ahead, ~5 us per row, is not in them.)"""
    import rclpy

    from rclpy.serialization import serialize_message

    from rv12l_dynamics.ros.torque_node import TorqueNode
    from sensor_msgs.msg import JointState

    from rv12l_dynamics.engine import preview
    from rv12l_dynamics.ros.torque_node import SUPERVISE_PERIOD_S

    if args.horizon_s is not None:  # a seam longer than its preview at receipt, within the run
        preview.HORIZON_S = args.horizon_s
    rclpy.init(args=['--ros-args', '-p', 'cycle_trigger:=joint_states', '-p', f'control_rate_hz:={args.rate}'])
    node = TorqueNode()
    p = node.pipeline
    pos, vel = pattern_table(args.rate)
    js = JointState()
    js.name = list(NAMES)
    raws = []
    for r in range(min(PATTERN, 4 * args.cycles)):  # serialized as DDS delivers them; stamps patched in
        js.position, js.velocity = pos[r], vel[r]
        raws.append(bytearray(serialize_message(js)))
    k = [0]
    supervise = [time.monotonic()]

    keep_ahead = getattr(node, 'keep_previews_ahead', lambda: None)  # (a tree from before it: none)

    def supervision():  # the node's supervision timer (no executor spins here)
        if time.monotonic() >= supervise[0]:
            supervise[0] += SUPERVISE_PERIOD_S
            keep_ahead()

    def feed():
        raw = raws[k[0] % len(raws)]
        k[0] += 1
        struct.pack_into('<iI', raw, 4, *divmod(time.time_ns(), 1_000_000_000))
        node._on_joint_state_raw(bytes(raw))
        supervision()

    # The trajectory as the node gets it: its bytes on joint_trajectory, prepared and previewed
    # by the worker thread while the cycles go on, made active between two cycles.
    for _ in range(200):
        feed()
    node._on_trajectory_raw(serialize_message(trajectory_msg(args.seam_s, time.time_ns())))
    while p.trajectories_accepted == 0:
        feed()
    # What the worker does for it meanwhile (the copy annotated for a JTC: some seconds of a long
    # seam, at a short switch interval that makes this thread hand the GIL over and over: +1 to +8 us
    # a cycle, measured) done first: a job queued behind it. The figures are the cycle's own.
    from threading import Event
    worker_idle = Event()
    submit = getattr(node._worker, 'submit_background', None)  # (a tree from before it: none)
    if submit is None:
        worker_idle.set()
    else:
        submit(worker_idle.set)
    while not worker_idle.is_set():
        feed()
    served = [0, 0]  # whole cycles measured, of which served by the preview

    def whole():
        feed()
        served[0] += 1
        served[1] += p.last.predicted

    q, qd, qdd = np.array(pos[0]), np.array(vel[0]), np.full(6, 0.3)
    from rv12l_dynamics.engine.jumps import JumpDetector

    dyn, det = p.dynamics, JumpDetector(p.robot)  # its own detector: its own sample times
    t_det = [0.0]

    def detector():
        t_det[0] += 1e-3
        det.update(t_det[0], q, qd, qdd, q)

    def fresh_cycle(now_s):
        p.state_stamp_s = p.state_arrival_s = now_s  # joint_states fresh: the whole cycle runs
        p.cycle(now_s)
        supervision()

    # The floor rclpy sets: what the bare node's timer callback does each tick (run_bare: the
    # clock, a Float64MultiArray of 6 filled and published), and a publication of the node's
    # effort bytes through rclpy's Publisher.publish, on a publisher of the same QoS.
    from std_msgs.msg import Float64MultiArray

    bare_pub = node.create_publisher(Float64MultiArray, 'bench_bare_commands', 10)
    bare_msg, bare_clock = Float64MultiArray(), node.get_clock()

    def bare_tick():
        bare_msg.data = [bare_clock.now().nanoseconds * 1e-9, 0.0, 1.0, 2.0, 3.0, 4.0]
        bare_pub.publish(bare_msg)

    effort_bytes = node._effort_raw.bytes()
    parts = {
        'whole cycle (joint_states callback)': whole,
        '  pipeline.joint_state': lambda: p.joint_state(NAMES, pos[1], vel[1], 1.0, node.now_s()),
        '  pipeline.cycle': lambda: fresh_cycle(node.now_s()),
        '    sampler.sample': lambda: p.sampler.sample(node.now_s()),
        '    dynamics.terms': lambda: dyn.terms(q, qd, qdd, None, 'tool'),
        '    detector.update': detector,
        '  node clock now()': node.get_clock().now,
        '  node.now_ns() (the cycle\'s read of that clock)': node.now_ns,
        'rclpy floor: bare node tick (now, fill, publish)': bare_tick,
        'rclpy floor: Publisher.publish(effort bytes)': lambda: bare_pub.publish(effort_bytes),
        'this harness: an empty call (in every line above)': lambda: None,
    }
    print(f'# bench_loop cycle: CPU per call (thread time), best of {args.repeats} x {args.cycles}, '
          f'paced {args.pace_us:g} us; load {load()}')
    for _ in range(2000):
        feed()
    assert p.last is not None and p.last.source == 'trajectory', p.last and p.last.source
    for name, fn in parts.items():
        best = math.inf
        for _ in range(args.repeats):
            total = 0.0
            for _ in range(args.cycles):
                c = time.thread_time()
                fn()
                total += time.thread_time() - c
                if args.pace_us:
                    time.sleep(args.pace_us * 1e-6)
            best = min(best, total / args.cycles)
        print(f'{name:50s} {1e6 * best:8.1f} us')
        if fn is whole:
            tl = p.evaluations.get(p.sampler.generation)
            print(f'# {served[1]} of {served[0]} whole cycles served by the trajectory\'s preview (its events '
                  f'evaluated ahead, the detector not run); a {args.seam_s:g} s seam, preview at receipt '
                  f'{getattr(p.preview, "rows", p.preview and p.preview.timeline.rows)} rows '
                  f'(HORIZON_S {preview.HORIZON_S:g} s), '
                  f'evaluated now {tl.rows if tl else 0} of {getattr(tl, "total_rows", "?")} rows')
    if args.count_calls:
        # Calls per whole cycle (sys.setprofile): Python functions and C functions the cycle
        # enters, the bench's own feed left out. A count the machine's load does not change.
        counts = {'call': 0, 'c_call': 0}
        own = {'feed', 'supervision', 'pack_into', 'divmod', 'time_ns', 'monotonic'}

        def count(frame, event, arg):
            if event == 'call' and frame.f_code.co_name not in own:
                counts['call'] += 1
            elif event == 'c_call' and getattr(arg, '__name__', '') not in own:
                counts['c_call'] += 1

        sys.setprofile(count)
        for _ in range(args.count_calls):
            feed()
        sys.setprofile(None)
        print(f'calls per whole cycle: {counts["call"] / args.count_calls:.1f} Python, '
              f'{counts["c_call"] / args.count_calls:.1f} C (of {args.count_calls} cycles)')
    if args.profile:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.enable()
        for _ in range(args.cycles):
            feed()
        prof.disable()
        pstats.Stats(prof).sort_stats('tottime').print_stats(args.profile)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# -- the orchestration --------------------------------------------------------------------

def effort_rows(rate: float) -> dict[bytes, int]:
    """The effort command torque_node sends for each joint_states row of the pattern (mode
    joint_states, command_source measured, no wrench), bit for bit: the same code on the same
    numbers. It identifies the message each command was computed from when the subscriber
    takes the commands only."""
    from rv12l_dynamics.robot.dynamics import InverseDynamics
    from rv12l_dynamics.engine.node_config import robot_from_params
    from rv12l_dynamics.engine.params import NODE_PARAMETERS

    robot = robot_from_params({spec.name: spec.default for spec in NODE_PARAMETERS})
    dyn = InverseDynamics(robot)
    limits = robot.limits.effort_nm
    pos, vel = pattern_table(rate)
    zero = np.zeros(robot.nq)
    table = {}
    for k, (q, qd) in enumerate(zip(pos, vel)):
        tau = dyn.terms(np.asarray(q), np.asarray(qd), zero, None, 'tool').tau
        table[np.clip(tau, -limits, limits).tobytes()] = k
    return table


def analyse(subject: str, mode: str, rate: float, window: tuple[int, int], rec, stamps: np.ndarray,
            commands_only: bool = False) -> dict:
    t_a, t_b = window
    period = 1e9 / rate
    expected = (t_b - t_a) / period
    out: dict = {}
    if subject == 'node' and commands_only:
        # The cycles as the controller sees them: the commands' arrivals.
        arrival = rec['effort_arrival_ns']
        sel = (arrival >= t_a) & (arrival < t_b)
        cyc = arrival[sel]
        if mode == 'joint_states':
            table = effort_rows(rate)
            rows = np.array([table.get(t.tobytes(), -1) for t in rec['effort_tau'][sel]], dtype=np.int64)
            js = np.full(len(cyc), -1, dtype=np.int64)
            for i, (r, a) in enumerate(zip(rows.tolist(), cyc.tolist())):
                if r >= 0:
                    cand = stamps[r::PATTERN]
                    cand = cand[cand <= a]
                    js[i] = cand[-1] if len(cand) else -1
            good = (js >= 0) & (cyc - js < PATTERN / rate / 2 * 1e9)
            out['matched'] = int(good.sum())
            out['mismatched'] = int((~good).sum())
            out['in_out_us'] = (cyc[good] - js[good]) / 1e3
            out['in_cycle_us'] = np.zeros(0)
    elif subject == 'bare':
        cyc = (rec['bare_stamp_s'] * 1e9).astype(np.int64)
        arrival = rec['bare_arrival_ns']
        js = (rec['bare_js_s'] * 1e9).astype(np.int64)
        sel = (cyc >= t_a) & (cyc < t_b)
        cyc, arrival, js = cyc[sel], arrival[sel], js[sel]
        if mode == 'joint_states':
            out['in_out_us'] = (arrival - js) / 1e3
            out['in_cycle_us'] = (cyc - js) / 1e3 if not commands_only else np.zeros(0)
        if commands_only:
            cyc = arrival  # timed as the node is: by arrival at the subscriber
    else:
        cyc = rec['ff_stamp_ns']
        sel = (cyc >= t_a) & (cyc < t_b)
        cyc = cyc[sel]
        if mode == 'joint_states':
            res, eff = rec['ff_residue'][sel], rec['effort_arrival_ns'][sel]
            ok = (res >= 0) & (eff >= 0)
            # The joint_states message of that residue published last before the cycle.
            idx_all = np.arange(len(stamps))
            js = np.empty(int(ok.sum()), dtype=np.int64)
            for i, (r, c) in enumerate(zip(res[ok], cyc[ok])):
                cand = idx_all[r::PATTERN]
                cand = cand[stamps[cand] <= c]
                js[i] = stamps[cand[-1]] if len(cand) else -1
            # A latency beyond half the pattern's period is a match to the wrong repeat: dropped, counted.
            good = (js >= 0) & (np.abs(eff[ok] - js) < PATTERN / rate / 2 * 1e9)
            out['matched'] = int(good.sum())
            out['mismatched'] = int((~good).sum())
            out['in_out_us'] = (eff[ok][good] - js[good]) / 1e3
            out['in_cycle_us'] = (cyc[ok][good] - js[good]) / 1e3
    cyc = np.sort(cyc)
    gaps = np.diff(cyc)
    out['cycles'] = len(cyc)
    out['expected'] = expected
    out['on_time_pct'] = min(100.0, 100.0 * (int(np.count_nonzero(gaps <= 1.5 * period)) + 1) / expected)
    out['gap_p99_us'] = pct(gaps, 99) / 1e3
    out['gap_max_us'] = float(gaps.max()) / 1e3 if len(gaps) else math.nan
    return out


def one_run(args: argparse.Namespace, subject: str, executor: str, mode: str, tmp: Path) -> dict:
    env = ros_env(args.domain)
    if args.pythonpath:  # another tree of the package for the subject, e.g. `git archive` of a commit
        env['PYTHONPATH'] = os.pathsep.join(filter(None, (args.pythonpath, env.get('PYTHONPATH'))))
    tag = f'{subject}_{executor}_{mode}_{int(args.rate)}'
    log = open(tmp / f'{tag}.log', 'w')
    if subject == 'node':
        source = 'measured' if mode == 'joint_states' else 'auto'
        cmd = [*node_command(), '--ros-args', '-p', f'control_rate_hz:={args.rate}', '-p', f'executor:={executor}',
               '-p', f'cycle_trigger:={mode}', '-p', f'command_source:={source}',
               *[a for p in args.node_param for a in ('-p', p)]]
    else:
        cmd = [sys.executable, str(HERE), 'bare', '--rate', str(args.rate), '--executor', executor,
               '--mode', 'timer' if mode == 'timer' else 'echo']
    subj = spawn(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    commands_only = args.subscriber == 'commands'
    rec = spawn([sys.executable, str(HERE), 'rec', '--rate', str(args.rate), '--out', str(tmp / f'{tag}_rec.npz'),
                            *(['--bare'] if subject == 'bare' else []),
                            *(['--commands-only'] if commands_only else [])],
                           env=env, stdout=log, stderr=subprocess.STDOUT)
    total = args.warmup + args.seconds + 1.0
    pub = spawn([sys.executable, str(HERE), 'pub', '--rate', str(args.rate), '--seconds', str(total),
                            '--out', str(tmp / f'{tag}_js.npy'),
                            *(['--wait-js'] if (subject == 'node' or mode == 'joint_states') else []),
                            *(['--trajectory'] if subject == 'node' else [])],
                           env=env, stdout=subprocess.PIPE, stderr=log, text=True)
    try:
        line = pub.stdout.readline()
        if not line.startswith('STREAMING'):
            raise RuntimeError(f'{tag}: the publisher did not start; see {tmp / (tag + ".log")}')
        time.sleep(args.warmup)
        load_a = load()
        c0, p0, r0, t_a, m_a = cpu_s(subj.pid), cpu_s(pub.pid), cpu_s(rec.pid), time.time_ns(), time.monotonic()
        time.sleep(args.seconds)
        c1, p1, r1, t_b, m_b = cpu_s(subj.pid), cpu_s(pub.pid), cpu_s(rec.pid), time.time_ns(), time.monotonic()
        load_b = load()
        pub.wait(total + 30)
        time.sleep(0.3)
    finally:
        stop(pub)
        stop(rec)
        code = stop(subj)
        log.close()
    span = m_b - m_a
    rec_data = np.load(tmp / f'{tag}_rec.npz')
    stamps = np.load(tmp / f'{tag}_js.npy')
    res = analyse(subject, mode, args.rate, (t_a, t_b), rec_data, stamps, commands_only)
    res.update(subject=subject, executor=executor, mode=mode, rate=args.rate, seconds=span,
               cpu_pct=100 * (c1 - c0) / span, pub_cpu_pct=100 * (p1 - p0) / span,
               rec_cpu_pct=100 * (r1 - r0) / span, load=f'{load_a} -> {load_b}', exit=code)
    return res


def fmt(res: dict) -> str:
    lat = ''
    if 'in_out_us' in res:
        io, ic = res['in_out_us'], res['in_cycle_us']
        lat = f' in->out p50 {pct(io, 50):6.0f} p99 {pct(io, 99):6.0f} max {np.max(io) if len(io) else math.nan:6.0f} us'
        if len(ic):
            lat += f' | in->cycle p50 {pct(ic, 50):5.0f} p99 {pct(ic, 99):5.0f} us'
        lat += f' (n {len(io)})'
    return (f'{res["subject"]:4s} {res["executor"]:15s} {res["mode"]:12s} {res["rate"]:5.0f} Hz '
            f'on time {res["on_time_pct"]:7.3f} % ({res["cycles"]}/{res["expected"]:.0f}) '
            f'gap p99 {res["gap_p99_us"]:5.0f} max {res["gap_max_us"]:6.0f} us '
            f'CPU {res["cpu_pct"]:5.1f} % (pub {res["pub_cpu_pct"]:4.1f}, rec {res["rec_cpu_pct"]:4.1f})'
            f'{lat} load {res["load"]}')


def run_all(args: argparse.Namespace) -> int:
    print(f'# bench_loop: rate {args.rate:g} Hz, {args.seconds:g} s per run after {args.warmup:g} s warm-up, '
          f'domain {args.domain}, {os.cpu_count()} cpus, subscriber takes {args.subscriber}, load {load()}', flush=True)
    results = []
    with tempfile.TemporaryDirectory(prefix='bench_loop_') as tmpdir:
        tmp = Path(tmpdir)
        for executor in args.executors.split(','):
            for mode in args.modes.split(','):
                for subject in args.subjects.split(','):
                    res = one_run(args, subject, executor, mode, tmp)
                    results.append(res)
                    print(fmt(res), flush=True)
                    if args.keep:
                        Path(args.keep).mkdir(parents=True, exist_ok=True)
                        for f in tmp.glob('*.log'):
                            (Path(args.keep) / f.name).write_text(f.read_text())
    print('# CPU ratio node / bare (same executor, same mode, this run):')
    summary = []
    for r in results:
        if r['subject'] != 'node':
            continue
        bare = next((b for b in results if b['subject'] == 'bare' and b['executor'] == r['executor']
                     and b['mode'] == r['mode']), None)
        bare_timer = next((b for b in results if b['subject'] == 'bare' and b['executor'] == r['executor']
                           and b['mode'] == 'timer'), None)
        line = f'{r["executor"]:15s} {r["mode"]:12s}'
        if bare:
            line += f' node/bare({bare["mode"] if bare["mode"] == "timer" else "echo"}) {r["cpu_pct"] / bare["cpu_pct"]:.2f}'
        if bare_timer and r['mode'] != 'timer':
            line += f'  node/bare(timer) {r["cpu_pct"] / bare_timer["cpu_pct"]:.2f}'
        print(line)
        summary.append(line)
    if args.json:
        clean = [{k: (v if not isinstance(v, np.ndarray) else
                      {'p50': pct(v, 50), 'p99': pct(v, 99), 'max': float(v.max()) if len(v) else None, 'n': len(v)})
                  for k, v in r.items()} for r in results]
        Path(args.json).write_text(json.dumps(clean, indent=1, default=float))
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='cmd')
    p = sub.add_parser('run', help='the benchmark (default)')
    for q in (parser, p):
        q.add_argument('--rate', type=float, default=1000.0, help='control rate, Hz (default 1000)')
        q.add_argument('--seconds', type=float, default=60.0, help='measurement window per run, s (default 60)')
        q.add_argument('--warmup', type=float, default=3.0, help='streaming before the window, s (default 3)')
        q.add_argument('--executors', default='events,single_threaded')
        q.add_argument('--modes', default='timer,joint_states')
        q.add_argument('--subjects', default='bare,node')
        q.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID of the runs (default: a free one)')
        q.add_argument('--json', help='write the figures to this file')
        q.add_argument('--node-param', action='append', default=[], metavar='NAME:=VALUE',
                       help='another torque_node parameter (repeatable). With state_publish_rate_hz the '
                            '~/feedforward stamps that time the cycles are decimated: read CPU only, and '
                            'the node\'s own loop-timing diagnostic for its rate')
        q.add_argument('--subscriber', choices=('all', 'commands'), default='all',
                       help='what the subscriber process takes: "all" the subject publishes (cycles timed '
                            'by the ~/feedforward stamps, taken at the start of each cycle), or "commands": '
                            'the effort commands (and /diagnostics) only, as forward_command_controller '
                            'does; cycles are then timed by the commands\' arrival, for both subjects, and '
                            'each command is matched to its joint_states message by its torques')
        q.add_argument('--keep', help='copy the process logs to this folder')
        q.add_argument('--pythonpath', help='import rv12l_dynamics for torque_node from this folder first '
                       '(before/after comparisons: `git archive <commit> rv12l_dynamics | tar -x -C DIR`)')
    b = sub.add_parser('bare', help='(internal) the bare node')
    b.add_argument('--rate', type=float, default=1000.0)
    b.add_argument('--executor', default='events')
    b.add_argument('--mode', choices=('timer', 'echo'), default='timer')
    pp = sub.add_parser('pub', help='(internal) the joint_states and trajectory publisher')
    pp.add_argument('--rate', type=float, default=1000.0)
    pp.add_argument('--seconds', type=float, default=60.0)
    pp.add_argument('--out', required=True)
    pp.add_argument('--wait-js', action='store_true')
    pp.add_argument('--trajectory', action='store_true')
    pp.add_argument('--traj-every', type=float, default=0.0, help='a new trajectory every this many s (0: one)')
    c = sub.add_parser('cycle', help='CPU per cycle in-process, by part (no DDS peer)')
    c.add_argument('--rate', type=float, default=1000.0)
    c.add_argument('--cycles', type=int, default=3000)
    c.add_argument('--repeats', type=int, default=5)
    c.add_argument('--pace-us', type=float, default=0.0, help='sleep between calls, us (0: back to back)')
    c.add_argument('--profile', type=int, default=0, help='also print the top N functions of cProfile')
    c.add_argument('--count-calls', type=int, default=0, metavar='N',
                   help='also count the Python and C calls per whole cycle over N cycles (sys.setprofile)')
    c.add_argument('--seam-s', type=float, default=3600.0, help='the trajectory\'s length, s (default 3600)')
    c.add_argument('--horizon-s', type=float, default=None,
                   help='the preview at receipt covers this much, s (default the node\'s preview.HORIZON_S): '
                        'with 1 s the cycles measured run past it, as those of a long seam do')
    r = sub.add_parser('rec', help='(internal) the recorder')
    r.add_argument('--rate', type=float, default=1000.0)
    r.add_argument('--out', required=True)
    r.add_argument('--bare', action='store_true')
    r.add_argument('--commands-only', action='store_true')
    args = parser.parse_args()
    if args.cmd == 'bare':
        return run_bare(args)
    if args.cmd == 'pub':
        return run_pub(args)
    if args.cmd == 'rec':
        return run_rec(args)
    if args.cmd == 'cycle':
        return run_cycle(args)
    args.domain = claim(args.domain)  # (the internal roles above run in the domain of their env)
    return run_all(args)


if __name__ == '__main__':
    sys.exit(main())
