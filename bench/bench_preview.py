"""Preview latency: from a trajectory's bytes to its `trajectory preview`, in this process.

What the node's worker thread does when a trajectory arrives (TorqueNode._prepare_trajectory):
decode the CDR bytes, validate, build the splines, classify its steps and evaluate it whole
at the control rate (pipeline.prepare_trajectory, engine/preview.py); then what the loop does
to make it active (install_trajectory). Timed for the paper's 5 s seam (points every 10 ms),
stamped to start now, previewed at --rate (default 1 kHz), against the per-sample detector
over the same rows in the same run (what a preview one sample at a time would cost).
The CPU time of the thread (time.thread_time) is printed beside the wall time: on a loaded
machine the wall time also counts the waits for a core; and the thread's minor page faults
(getrusage). The C heap is kept as the tree's torque_node main() keeps it
(rv12l_dynamics.heap.keep_heap, in the trees that have it).

With --dds, the same trajectory over loopback DDS to a torque_node process (the tree on
PYTHONPATH, or each --pythonpath tree in turn, --rounds times): from the publication of its
bytes in this process to the arrival here of the node's `trajectory preview` status on
/diagnostics (both transports, the node's receipt, its worker thread and its publication
included), one trajectory every --gap s (after the previous one ended: each starts from rest),
while this process publishes joint_states at 200 Hz, held at the seam's start (the node logs the
step back to them at each seam's end: expected). The node runs under bench/preview_stages.py,
which stamps each stage in between (CLOCK_MONOTONIC, as this process stamps the publication);
the table gives the median of each interval per tree, and the worker thread's CPU time.

With --dds --before-states (and --hold-s, for a long one), each node gets one trajectory before
any joint_states, which it keeps waiting; 0.5 s later the joint_states start: the longest gap
from the first joint_states published to the first effort command (a trajectory prepared in the
loop's thread delays it), the longest gap between the node's effort commands in the 3 s after
the first one (the loop's stall while it is prepared elsewhere), and the time from the first
joint_states published to its `trajectory preview` status (8 s of joint_states at most); one node per --pythonpath tree, --rounds times.

With --hold-s S the seam's last point is held S s more and the trajectory is previewed as
under preview.on_jump "reject" (whole, up to preview.REJECT_MAX_S): the cost per s of it.

    PYTHONPATH=. python bench/bench_preview.py [--rate 1000] [--repeats 20] [--hold-s 595]
        [--dds [--gap 5.5] [--domain D] [--pythonpath BEFORE --pythonpath AFTER] [--rounds 2]]
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import time

import numpy as np


def load() -> str:
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--rate', type=float, default=1000.0, help='control rate the preview runs at, Hz')
    parser.add_argument('--repeats', type=int, default=20)
    parser.add_argument('--jump', action='store_true', help='the seam from its jumping start (a branch flip)')
    parser.add_argument('--dds', action='store_true', help='over DDS to a torque_node process (see above)')
    parser.add_argument('--hold-s', type=float, default=0.0,
                        help='hold the last point this much longer, s, previewed whole as under "reject"')
    parser.add_argument('--gap', type=float, default=5.5, help='with --dds: s between two trajectories')
    parser.add_argument('--domain', type=int, default=None, help='with --dds: ROS_DOMAIN_ID (default: a free one)')
    parser.add_argument('--pythonpath', action='append',
                        help='with --dds: the tree the node imports rv12l_dynamics from (repeat: one node per tree, '
                             'in turn; before/after in one run)')
    parser.add_argument('--rounds', type=int, default=1, help='with --dds: rounds over the --pythonpath trees')
    parser.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                        help='with --dds: another parameter for every node (repeat)')
    parser.add_argument('--before-states', action='store_true',
                        help='with --dds: one trajectory per node, sent before its first joint_states (see above)')
    args = parser.parse_args()

    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from rv12l_dynamics import paper
    from rv12l_dynamics.engine.jumps import JumpDetector
    from rv12l_dynamics.engine.messages import decode_joint_trajectory
    from rv12l_dynamics.engine.pipeline import PipelineConfig, TorquePipeline
    from rv12l_dynamics.planning.planner import plan_seam
    from rv12l_dynamics.robot.model import RobotModel

    robot = RobotModel.default()
    q0 = paper.SEAM_Q0_JUMP_DEG if args.jump else paper.SEAM_Q0_SMOOTH_DEG
    seam = plan_seam(robot, *paper.SEAM_START, *paper.SEAM_END, paper.SEAM_DURATION_S, paper.SEAM_DT_S,
                     q_start_deg=q0, with_torques=False)
    msg = JointTrajectory()
    msg.joint_names = list(robot.joint_names)
    for k, tk in enumerate((seam.t_s - seam.t_s[0]).tolist()):
        p = JointTrajectoryPoint()
        p.positions, p.velocities, p.accelerations = seam.q[k].tolist(), seam.qd[k].tolist(), seam.qdd[k].tolist()
        p.time_from_start.sec, p.time_from_start.nanosec = int(tk), int(round((tk - int(tk)) * 1e9))
        msg.points.append(p)
    if args.hold_s > 0:
        p = JointTrajectoryPoint()
        p.positions, p.velocities, p.accelerations = seam.q[-1].tolist(), [0.0] * 6, [0.0] * 6
        tk = float(seam.t_s[-1] - seam.t_s[0]) + args.hold_s
        p.time_from_start.sec, p.time_from_start.nanosec = int(tk), int(round((tk - int(tk)) * 1e9))
        msg.points.append(p)
    duration_s = float(seam.t_s[-1] - seam.t_s[0]) + args.hold_s
    raw = serialize_message(msg)  # header stamp 0: starts when it comes
    if args.dds:
        return over_dds(args, raw, seam.q[0], robot.joint_names, len(seam.t_s))
    try:  # as the tree's torque_node main() does (trees before it do not)
        from rv12l_dynamics.heap import keep_heap
    except ImportError:
        heap = 'not kept (no rv12l_dynamics.heap)'
    else:
        heap = 'kept' if keep_heap() else 'not kept (no glibc)'
    config = PipelineConfig(control_rate_hz=args.rate, trajectory_velocity_margin=1e3,
                            preview_on_jump='reject' if args.hold_s > 0 else 'warn')
    p = TorquePipeline(robot, config)
    now = 100.0
    p.joint_state(robot.joint_names, seam.q[0], np.zeros(6), now, now)
    p.cycle(now)
    total, preview, install, cpu, faults = [], [], [], [], []
    for _ in range(args.repeats + 1):  # the first one warms up (imports, the worker's engine)
        now += duration_s + 5.0
        p.joint_state(robot.joint_names, seam.q[0], np.zeros(6), now, now)
        f0 = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
        t0, c0 = time.perf_counter(), time.thread_time()
        request = p.trajectory_request(now)
        traj = decode_joint_trajectory(raw, max_names=6, max_points=p.sampler.max_points)
        prepared = p.prepare_trajectory(request, traj)
        t1, c1 = time.perf_counter(), time.thread_time()
        faults.append(resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - f0)
        reason = p.install_trajectory(prepared, now)
        t2 = time.perf_counter()
        assert reason is None and prepared.preview is not None, reason
        total.append(t1 - t0)
        cpu.append(c1 - c0)
        preview.append(prepared.preview.elapsed_s)
        install.append(t2 - t1)
        p.cycle(now + duration_s + 1.0)  # past its end: the next one starts from rest
    total, preview, install, cpu, faults = total[1:], preview[1:], install[1:], cpu[1:], faults[1:]
    rows = prepared.preview.timeline.rows
    events = prepared.preview.events
    if args.hold_s > 0:
        print(f'# bench_preview --hold-s: the paper\'s seam held to {duration_s:g} s, previewed whole at {args.rate:g} Hz '
              f'= {rows} rows; {args.repeats} repeats; load {load()}; C heap {heap}')
        print(f'  the evaluation (preview_plan): median {1e3 * statistics.median(preview):.1f} ms = '
              f'{1e3 * statistics.median(preview) / duration_s:.2f} ms per s of trajectory; thread CPU of the whole '
              f'preparation {1e3 * statistics.median(cpu) / duration_s:.2f} ms per s')
        return 0

    # The per-sample detector over the same rows, in the same run.
    t = np.array([prepared.preview.timeline.t_at(k) for k in range(rows)])
    block = p.sampler.sample_block(t)
    tau = p.dynamics.torque_batch(block.q_rad, block.qd_rad_s, block.qdd_rad_s2)
    det = JumpDetector(robot)
    c = time.perf_counter()
    for k in range(rows):
        det.update(t[k], block.q_rad[k], block.qd_rad_s[k], block.qdd_rad_s2[k], tau[k])
    per_sample = time.perf_counter() - c

    def ms(xs):
        return f'median {1e3 * statistics.median(xs):7.2f} ms  min {1e3 * min(xs):7.2f}  max {1e3 * max(xs):7.2f}'

    print(f'# bench_preview: the paper\'s {paper.SEAM_DURATION_S:g} s seam ({len(seam.t_s)} points, '
          f'{"jumping" if args.jump else "smooth"} start) previewed at {args.rate:g} Hz = {rows} rows, '
          f'{len(events)} events; {args.repeats} repeats; load {load()}; C heap {heap}')
    print(f'bytes -> preview (decode, validate, splines, steps, evaluation)  {ms(total)}')
    print(f'  the same, CPU time of the thread                                {ms(cpu)}')
    print(f'  of which the evaluation (preview_plan)                          {ms(preview)}')
    print(f'  minor page faults of the thread, per preview                    median {statistics.median(faults):7.0f}')
    print(f'install_trajectory (the loop thread)                              {ms(install)}')
    print(f'per-sample detector alone over the same rows (1 run)          {1e3 * per_sample:9.2f} ms '
          f'({per_sample / statistics.median(preview):.1f} x the whole evaluation)')
    return 0


def over_dds(args, raw: bytes, q0, names, points: int) -> int:
    """--dds: publication of the trajectory's bytes -> arrival of its preview status, s, and
    the node's stages between (bench/preview_stages.py), for each --pythonpath tree in turn."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_loop import claim

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    domain = claim(args.domain)
    trees = args.pythonpath or [None]
    results: dict[str | None, list[tuple[float, dict]]] = {t: [] for t in trees}
    rcs = []
    if args.before_states:
        return before_states(args, raw, q0, names, domain, trees)
    for _ in range(args.rounds):
        for tree in trees:
            got, rc, log = one_node(args, raw, q0, names, domain, tree)
            results[tree] += got
            rcs.append(f'{rc}')
    print(f'# bench_preview --dds: the paper\'s seam ({points} points, {len(raw)} bytes) to torque_node over loopback '
          f'DDS at {args.rate:g} Hz, {args.repeats} trajectories {args.gap:g} s apart per node, {args.rounds} '
          f'round(s) over {len(trees)} tree(s); load {load()}; node exits {",".join(rcs)} (last log {log})')
    print('# stage medians, ms (each an interval between two stamps on CLOCK_MONOTONIC, bench and node; '
          'medians of intervals do not add up to the median total)')
    rows = [('publish -> taken (DDS, take, dispatch)', 'sent', 'taken'),
            ('taken -> worker starts', 'taken', 'worker_start'),
            ('publish -> outcome read (receiver: DDS, take, decode, pipe)', 'sent', 'outcome_read'),
            ('outcome read -> queued (the loop\'s thread takes it)', 'outcome_read', 'queued'),
            ('queued -> worker starts', 'queued', 'worker_start'),
            ('decode', 'worker_start', 'decoded'),
            ('validate, splines', 'decoded', 'evaluating'),
            ('worker start -> evaluating (unpack, validate, splines)', 'worker_start', 'evaluating'),
            ('steps + evaluation', 'evaluating', 'evaluated'),
            ('evaluated -> prepared', 'evaluated', 'prepared'),
            ('prepared -> handed to the loop', 'prepared', 'handed'),
            ('worker start -> publishing', 'worker_start', 'publishing'),
            ('publishing -> published', 'publishing', 'published'),
            ('published -> received (DDS)', 'published', 'received'),
            ('worker wall (start -> prepared)', 'worker_start', 'prepared')]
    width = max(len(r[0]) for r in rows) + 2

    def med(xs):
        xs = [x for x in xs if x == x]
        return f'{1e3 * statistics.median(xs):8.2f}' if xs else '       -'
    header = ''.join(f'{(tree or "(PYTHONPATH)")[-28:]:>30}' for tree in trees)
    print(f'{"":{width}}{header}')
    for label, a, b in rows:
        cells = ''.join(f'{med([s.get(b, math.nan) - s.get(a, math.nan) for _, s in results[t]]):>30}'
                        for t in trees)
        print(f'{label:{width}}{cells}')
    cells = ''.join(f'{med([s.get("worker_cpu_s", math.nan) for _, s in results[t]]):>30}' for t in trees)
    print(f'{"worker thread CPU (start -> prepared)":{width}}{cells}')
    for key, label in (('worker_waits', 'worker: voluntary switches (GIL waits)'),
                       ('worker_preempted', 'worker: involuntary switches')):
        vals = [[s[key] for _, s in results[t] if key in s] for t in trees]
        if any(vals):
            cells = ''.join(f'{statistics.median(v) if v else "-":>30}' for v in vals)
            print(f'{label + ", median":{width}}{cells}')
    for tree in trees:
        lat = [x for x, _ in results[tree] if x == x]
        lost = sum(1 for x, _ in results[tree] if x != x)
        if lat:
            print(f'{tree or "(PYTHONPATH)"}: publish -> preview status received  median {1e3 * statistics.median(lat):7.2f} ms'
                  f'  min {1e3 * min(lat):7.2f}  max {1e3 * max(lat):7.2f}  ({len(lat)} trajectories; {lost} without a '
                  'status within --gap)')
        else:
            print(f'{tree or "(PYTHONPATH)"}: no preview status arrived ({lost} trajectories); see the node log')
    # Where the slowest trajectory of each tree lost its time (the max is the target's "every time").
    for tree in trees:
        got = [(x, s) for x, s in results[tree] if x == x]
        if not got:
            continue
        worst, s = max(got, key=lambda r: r[0])
        parts = ', '.join(f'{label.split(" (")[0]} {1e3 * (s[b] - s[a]):.2f}' for label, a, b in rows
                          if a in s and b in s and s[a] == s[a] and s[b] == s[b])
        print(f'{tree or "(PYTHONPATH)"}: slowest {1e3 * worst:.2f} ms: {parts}; worker CPU '
              f'{1e3 * s.get("worker_cpu_s", math.nan):.2f} ms')
    if len(trees) == 2:
        a, b = ([x for x, _ in results[t] if x == x] for t in trees)
        if a and b:
            print(f'ratio of medians, first tree / second: {statistics.median(a) / statistics.median(b):.2f}')
    return 0 if all(any(x == x for x, _ in r) for r in results.values()) else 1


def before_states(args, raw: bytes, q0, names, domain: int, trees) -> int:
    """--dds --before-states (see above)."""
    import subprocess
    import tempfile
    import threading

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory

    from bench_loop import node_command, ros_env, spawn, stop

    figures: dict[str | None, list[tuple[float, float]]] = {t: [] for t in trees}
    for _ in range(args.rounds):
        for tree in trees:
            env = ros_env(domain)
            if tree:
                env['PYTHONPATH'] = tree + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
            log = tempfile.NamedTemporaryFile('w+', prefix='bench_preview_node_', suffix='.log', delete=False)
            node = spawn([*node_command(), '--ros-args',
                                     '-p', f'control_rate_hz:={args.rate}', '-p', 'trajectory_velocity_margin:=1000.0',
                                     '-p', 'joint_state_timeout_s:=2.0'],
                                    env=env, stdout=log, stderr=subprocess.STDOUT)
            context = Context()
            rclpy.init(context=context, domain_id=domain)
            me = rclpy.create_node('bench_preview', context=context)
            qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
            traj_pub = me.create_publisher(JointTrajectory, 'joint_trajectory', qos)
            state_pub = me.create_publisher(JointState, 'joint_states', qos)
            efforts: list[float] = []
            previews: list[float] = []
            me.create_subscription(Float64MultiArray, 'effort_controller/commands',
                                   lambda _m: efforts.append(time.monotonic()), qos)

            def on_diag(msg, previews=previews):
                t = time.monotonic()
                if any(st.name.endswith(': trajectory preview') for st in msg.status):
                    previews.append(t)
            me.create_subscription(DiagnosticArray, '/diagnostics', on_diag, qos)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(me)
            running = [True]

            def spin(executor=executor, context=context, running=running):
                while running[0] and context.ok():
                    executor.spin_once(timeout_sec=0.01)
            spinner = threading.Thread(target=spin, daemon=True)
            spinner.start()
            try:
                deadline = time.monotonic() + 30.0
                while traj_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                    time.sleep(0.05)
                time.sleep(1.0)
                traj_pub.publish(raw)  # stamp 0: it starts when it comes, and waits for the state
                time.sleep(0.5)
                msg = JointState(name=list(names), position=[float(x) for x in q0], velocity=[0.0] * len(names))
                first = time.monotonic()
                end = first + 8.0
                while time.monotonic() < end:
                    msg.header.stamp = me.get_clock().now().to_msg()
                    state_pub.publish(msg)
                    time.sleep(0.005)
            finally:
                running[0] = False
                spinner.join(2.0)
                rc = stop(node)
                executor.shutdown()
                me.destroy_node()
                rclpy.shutdown(context=context)
            e = np.array([t for t in efforts if t >= first])
            e = e[e < e[0] + 3.0] if len(e) else e
            gap = float(np.diff(e).max()) if len(e) > 1 else math.nan
            seen = [t - first for t in previews if t >= first]
            first_effort = float(e[0] - first) if len(e) else math.nan
            figures[tree].append((gap, seen[0] if seen else math.nan, first_effort))
            print(f'  {tree or "(PYTHONPATH)"}: first joint_states -> first effort command {1e3 * first_effort:.1f} ms, '
                  f'longest gap between effort commands {1e3 * gap:.1f} ms ({len(e)} in 3 s); first joint_states -> '
                  f'preview status {1e3 * seen[0] if seen else math.nan:.1f} ms; node exit {rc} (log {log.name})',
                  flush=True)
    print(f'# bench_preview --dds --before-states: a {args.hold_s + 5.0:g} s trajectory sent before the first '
          f'joint_states, node at {args.rate:g} Hz, {args.rounds} round(s); load {load()}')
    for tree in trees:
        gaps, seen, firsts = zip(*figures[tree])
        print(f'{tree or "(PYTHONPATH)"}: first joint_states -> first effort command median '
              f'{1e3 * statistics.median(firsts):.1f} ms; longest effort gap median {1e3 * statistics.median(gaps):.1f} ms '
              f'(max {1e3 * max(gaps):.1f}); first joint_states -> preview median {1e3 * statistics.median(seen):.1f} ms')
    return 0


COUNTS = ('worker_cpu_s', 'worker_waits', 'worker_preempted')
"""Stages of preview_stages.py that are amounts of the worker's interval, not times."""


def one_node(args, raw: bytes, q0, names, domain: int, tree: str | None):
    """One torque_node (preview_stages.py, `tree` first on its PYTHONPATH): [(latency s, stages)]
    of --repeats trajectories after one that warms it up, its exit status, its log's name."""
    import subprocess
    import sys
    import tempfile
    import threading
    from pathlib import Path

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from bench_loop import ros_env, spawn, stop

    env = ros_env(domain)
    if tree:
        env['PYTHONPATH'] = tree + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
    log = tempfile.NamedTemporaryFile('w+', prefix='bench_preview_node_', suffix='.log', delete=False)
    node = spawn([sys.executable, str(Path(__file__).resolve().parent / 'preview_stages.py'),
                             '--ros-args', '-p', f'control_rate_hz:={args.rate}',
                             '-p', 'trajectory_velocity_margin:=1000.0',
                             *(x for param in args.param for x in ('-p', param))],
                            env=env, stdout=log, stderr=subprocess.STDOUT)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    me = rclpy.create_node('bench_preview', context=context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    traj_pub = me.create_publisher(JointTrajectory, 'joint_trajectory', qos)
    state_pub = me.create_publisher(JointState, 'joint_states', qos)
    arrivals: list[tuple[float, str]] = []
    lock = threading.Lock()

    def on_diag(msg: DiagnosticArray) -> None:
        t = time.monotonic()
        for st in msg.status:
            # Not the periodic sets' repeat of the last preview (it says the trajectory is running
            # or ended): taken for the new one's, it cut a latency to ~1 ms.
            if st.name.endswith(': trajectory preview') and '; running: ' not in st.message and (
                    '; ended ' not in st.message):
                with lock:
                    arrivals.append((t, st.message))
    me.create_subscription(DiagnosticArray, '/diagnostics', on_diag, qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(me)
    running = True

    def spin() -> None:
        while running and context.ok():
            executor.spin_once(timeout_sec=0.01)

    def states() -> None:
        msg = JointState(name=list(names), position=[float(x) for x in q0], velocity=[0.0] * len(names))
        while running:
            msg.header.stamp = me.get_clock().now().to_msg()
            state_pub.publish(msg)
            time.sleep(0.005)
    threads = [threading.Thread(target=f, daemon=True) for f in (spin, states)]
    for th in threads:
        th.start()
    sent, lat = [], []
    try:
        deadline = time.monotonic() + 30.0
        while traj_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # the node has its first joint states
        for k in range(args.repeats + 1):  # the first one warms the node's worker up
            with lock:
                seen = len(arrivals)
            t0 = time.monotonic()
            traj_pub.publish(raw)
            sent.append(t0)
            end = t0 + args.gap
            got = math.nan
            while time.monotonic() < end:
                with lock:
                    new = arrivals[seen:]
                if new and got != got:
                    got = new[0][0]
                time.sleep(0.001)
            lat.append(got)
    finally:
        running = False
        for th in threads:
            th.join(2.0)
        rc = stop(node)
        executor.shutdown()
        me.destroy_node()
        rclpy.shutdown(context=context)
    log.seek(0)
    marks = [line.split()[1:3] for line in log if line.startswith('PREVIEW_STAGE ')]
    out = []
    for k in range(1, args.repeats + 1):
        # The stages of trajectory k: from the first `taken` or `outcome_read` after its publication (or, a tree
        # whose trajectory receiver process takes it, the worker's start) until the next
        # publication (each stage's first; the worker's CPU the one after its start).
        s: dict[str, float] = {'sent': sent[k], 'received': lat[k]}
        end = sent[k + 1] if k + 1 < len(sent) else math.inf
        window = False
        for name, value in marks:
            v = float(value)
            if name in ('taken', 'outcome_read', 'worker_start') and sent[k] <= v < end:
                window = True
            elif name not in COUNTS and not (sent[k] <= v < end):
                if window and v >= end:
                    break
                continue
            if window:
                s.setdefault(name, v)
        out.append((lat[k] - sent[k], s))
    return out, rc, log.name


if __name__ == '__main__':
    raise SystemExit(main())
