"""Soak run of torque_node: N minutes at 1 kHz under a varying trajectory (not a test).

Starts torque_node as its own process (loopback DDS, a ROS domain of its own) and, from this
process, plays the robot and its planner: joint_states at 500 Hz (the robot tracks the
desired motion exactly: they are sampled from the same trajectories), and a new joint
trajectory every few seconds (random targets, sometimes replacing one mid-way). It records:

- the node's resident memory (VmRSS) every 10 s: start, end, least-squares slope (kB/min)
  after a warm-up;
- the node's loop timing from its `torque_node: loop timing` diagnostics (rate_hz,
  compute_us_mean, compute_us_max, missed_cycles per window), summarised per minute, with
  the slope of the mean compute time, to show whether anything grows;
- whether a diagnostics period was missed (gaps between the periodic status sets);
- every effort command: count, non-finite ones, ones beyond the URDF effort limits.

    .venv/bin/python bench/soak.py --minutes 3
    .venv/bin/python bench/soak.py --minutes 10 --json soak.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import random
import subprocess
import sys
import threading
import time

import numpy as np

from children import spawn  # noqa: E402

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from builtin_interfaces.msg import Duration, Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from rv12l_dynamics.robot.model import RobotModel  # noqa: E402
from rv12l_dynamics.planning.planner import plan_joint  # noqa: E402
from rv12l_dynamics.engine.trajectory import JointTrajectoryData, TrajectorySampler  # noqa: E402

Q_HOME = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])


def to_time(t: float) -> Time:
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=min(999_999_999, int(round((t - sec) * 1e9))))


def to_duration(t: float) -> Duration:
    sec = math.floor(t)
    return Duration(sec=int(sec), nanosec=min(999_999_999, int(round((t - sec) * 1e9))))


def rss_kb(pid: int) -> int:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    return -1


def cpu_s(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def slope_per_min(points: list[tuple[float, float]]) -> float:
    """Least-squares slope of (t s, value) points, per minute."""
    if len(points) < 2:
        return math.nan
    t = np.array([p[0] for p in points])
    v = np.array([p[1] for p in points])
    return float(np.polyfit(t / 60.0, v, 1)[0])


class Peer:
    """The robot and the planner: publishes joint_states and trajectories, records the rest."""

    def __init__(self, domain: int, robot: RobotModel, js_rate_hz: float, traj_period_s: float, seed: int):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node('soak_peer', context=self.context)
        self.robot = robot
        self.names = list(robot.joint_names)
        self.limits = robot.limits.effort_nm.copy()
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.js_pub = self.node.create_publisher(JointState, 'joint_states', reliable)
        self.traj_pub = self.node.create_publisher(JointTrajectory, 'joint_trajectory', reliable)
        self.node.create_subscription(Float64MultiArray, 'effort_controller/commands', self._effort, reliable)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, reliable)
        self.lock = threading.Lock()
        self.efforts = 0
        self.bad_efforts: list[list[float]] = []
        self.first_effort_s: float | None = None
        self.timing: list[tuple[float, dict[str, float]]] = []  # (monotonic s, loop timing values)
        self.diag_arrays = 0
        self.sampler = TrajectorySampler(robot.joint_names)
        self.sampler_lock = threading.Lock()
        self.trajectories = 0
        self.js_sent = 0
        self.js_period = 1.0 / js_rate_hz
        self.traj_period = traj_period_s
        self.rng = random.Random(seed)
        self._stop = threading.Event()
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.threads = [threading.Thread(target=f, daemon=True)
                        for f in (self._spin, self._joint_states, self._planner)]
        for th in self.threads:
            th.start()

    def now_s(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def _effort(self, msg):
        data = msg.data
        arr = np.frombuffer(data, dtype=float) if hasattr(data, 'tobytes') else np.asarray(data, dtype=float)
        t = time.monotonic()
        with self.lock:
            self.efforts += 1
            if self.first_effort_s is None:
                self.first_effort_s = t
            if arr.shape != self.limits.shape or not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > self.limits * (1 + 1e-12)):
                self.bad_efforts.append(arr.tolist())

    def _diag(self, msg):
        t = time.monotonic()
        with self.lock:
            self.diag_arrays += 1
            for s in msg.status:
                if s.name.endswith(': loop timing'):
                    self.timing.append((t, {kv.key: float(kv.value) for kv in s.values}))

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        with self.sampler_lock:
            if not self.sampler.has_trajectory:
                return Q_HOME.copy(), np.zeros(6)
            s = self.sampler.sample(self.now_s())
            return s.q_rad.copy(), s.qd_rad_s.copy()

    def _joint_states(self):
        msg = JointState()
        msg.name = self.names
        next_t = time.monotonic()
        while not self._stop.is_set():
            q, qd = self._state()
            msg.header.stamp = to_time(self.now_s())
            msg.position = q.tolist()
            msg.velocity = qd.tolist()
            self.js_pub.publish(msg)
            self.js_sent += 1
            next_t += self.js_period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()

    def _planner(self):
        time.sleep(2.0)
        while not self._stop.is_set():
            q0, _ = self._state()
            target = Q_HOME + np.radians([self.rng.uniform(-30, 30) for _ in range(6)])
            duration = self.rng.uniform(1.5, 3.5)
            traj = plan_joint(self.robot, q0, target, duration, 0.01)
            msg = JointTrajectory()
            msg.joint_names = self.names
            for i, t in enumerate(traj.t_s):
                msg.points.append(JointTrajectoryPoint(
                    positions=traj.q[i].tolist(), velocities=traj.qd[i].tolist(),
                    accelerations=traj.qdd[i].tolist(), time_from_start=to_duration(float(t))))
            now = self.now_s()
            with self.sampler_lock:
                try:
                    self.sampler.set(JointTrajectoryData(tuple(self.names), now, traj.t_s, traj.q, traj.qd, traj.qdd),
                                     now, (q0, None, None))
                except Exception as err:  # keep soaking; report it
                    print(f'soak: planner trajectory refused locally: {err}', file=sys.stderr)
            msg.header.stamp = to_time(now)
            self.traj_pub.publish(msg)
            self.trajectories += 1
            self._stop.wait(self.traj_period * self.rng.uniform(0.6, 1.4))

    def close(self):
        self._stop.set()
        for th in self.threads:
            th.join(timeout=3)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--minutes', type=float, default=10.0, help='length of the run (default 10)')
    ap.add_argument('--rate-hz', type=float, default=1000.0, help='control_rate_hz of the node (default 1000)')
    ap.add_argument('--joint-states-hz', type=float, default=500.0, help='joint_states rate (default 500)')
    ap.add_argument('--trajectory-every-s', type=float, default=3.0,
                    help='mean time between new trajectories, s (default 3)')
    ap.add_argument('--executor', default='events', choices=('events', 'single_threaded'))
    ap.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default: from the pid)')
    ap.add_argument('--warmup-s', type=float, default=20.0, help='RSS slope fitted after this (default 20 s)')
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--json', type=Path, default=None, help='also write the figures to this file')
    args = ap.parse_args(argv)

    from rv12l_dynamics.ros.domains import claim_domain

    domain, _lock = claim_domain(args.domain)  # held while the soak runs: no test shares it
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain))
    exe = Path(sys.prefix) / 'bin' / 'torque_node'
    log = open(Path(os.environ.get('TMPDIR', '/tmp')) / f'soak_torque_node_{os.getpid()}.log', 'w+')
    proc = spawn([str(exe), '--ros-args', '-p', f'control_rate_hz:={args.rate_hz}',
                             '-p', f'executor:={args.executor}'], env=env, stdout=log, stderr=subprocess.STDOUT)
    robot = RobotModel.default()
    peer = Peer(domain, robot, args.joint_states_hz, args.trajectory_every_s, args.seed)
    rss: list[tuple[float, int]] = []
    try:
        deadline = time.monotonic() + 30
        while peer.first_effort_s is None:
            if time.monotonic() > deadline or proc.poll() is not None:
                print(f'soak: no effort commands from torque_node; its log: {log.name}', file=sys.stderr)
                return 1
            time.sleep(0.05)
        t0 = time.monotonic()
        cpu0 = cpu_s(proc.pid)
        load0 = os.getloadavg()[0]
        end = t0 + 60.0 * args.minutes
        print(f'soak: torque_node pid {proc.pid}, domain {domain}, {args.rate_hz:g} Hz ({args.executor}), '
              f'joint_states {args.joint_states_hz:g} Hz, a trajectory every ~{args.trajectory_every_s:g} s, '
              f'{args.minutes:g} min', flush=True)
        next_sample = t0
        while time.monotonic() < end and proc.poll() is None:
            now = time.monotonic()
            if now >= next_sample:
                rss.append((now - t0, rss_kb(proc.pid)))
                next_sample += 10.0
                if len(rss) % 6 == 1:
                    with peer.lock:
                        last = peer.timing[-1][1] if peer.timing else {}
                    print(f'  t={now - t0:6.0f} s  RSS {rss[-1][1]:7d} kB  efforts {peer.efforts:8d}  '
                          f'rate {last.get("rate_hz", math.nan):7.1f} Hz  compute mean '
                          f'{last.get("compute_mean_us", math.nan):6.0f} us  max {last.get("compute_max_us", math.nan):6.0f} us',
                          flush=True)
            time.sleep(min(0.5, max(0.0, end - time.monotonic())))
        alive = proc.poll() is None
        t_end = time.monotonic()
        if alive:
            rss.append((t_end - t0, rss_kb(proc.pid)))
            cpu = cpu_s(proc.pid) - cpu0
        else:
            cpu = math.nan
    finally:
        peer.close()
        if proc.poll() is None:
            proc.send_signal(2)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
    elapsed = t_end - t0

    with peer.lock:
        timing = [(t - t0, v) for t, v in peer.timing if t >= t0]
        efforts, bad = peer.efforts, list(peer.bad_efforts)
    fit = [(t, float(v)) for t, v in rss if t >= args.warmup_s]
    rss_slope = slope_per_min(fit)
    per_min: dict[int, list[dict[str, float]]] = {}
    for t, v in timing:
        per_min.setdefault(int(t // 60), []).append(v)
    gaps = np.diff([t for t, _ in timing]) if len(timing) > 1 else np.array([])
    period = 1.0  # diagnostics.period_s default
    missed_periods = int(np.sum(gaps > 1.5 * period))
    compute_slope = slope_per_min([(t, v['compute_mean_us']) for t, v in timing if t >= args.warmup_s])

    print(f'\nsoak: {elapsed / 60:.2f} min, node {"alive" if alive else "DIED (see " + log.name + ")"}, '
          f'{peer.trajectories} trajectories, {peer.js_sent} joint_states sent')
    print(f'RSS: start {rss[0][1]} kB, end {rss[-1][1]} kB, slope {rss_slope:+.1f} kB/min '
          f'(least squares over {len(fit)} samples from t={args.warmup_s:g} s)')
    print(f'node CPU: {cpu:.1f} s in {elapsed:.0f} s ({100 * cpu / elapsed:.0f} % of one core); '
          f'machine load average {load0:.2f} at start, {os.getloadavg()[0]:.2f} at end '
          f'({os.cpu_count()} CPUs): other processes inflate compute times and missed cycles')
    print('loop timing per minute (from the loop timing diagnostics, one window per period):')
    print('  minute  windows  rate_hz mean/min  compute_us mean  compute_us max  missed_cycles')
    for m, vs in sorted(per_min.items()):
        print(f'  {m:6d}  {len(vs):7d}  {np.mean([v["rate_hz"] for v in vs]):8.1f} / {min(v["rate_hz"] for v in vs):6.1f}'
              f'  {np.mean([v["compute_mean_us"] for v in vs]):15.1f}  {max(v["compute_max_us"] for v in vs):14.0f}'
              f'  {int(sum(v["missed_cycles"] for v in vs)):13d}')
    print(f'compute_us_mean slope: {compute_slope:+.2f} us/min')
    print(f'diagnostics: {len(timing)} periodic sets, longest gap {gaps.max() if gaps.size else math.nan:.3f} s '
          f'(period {period:g} s), missed periods (gap > 1.5 periods): {missed_periods}')
    print(f'efforts: {efforts} received ({efforts / elapsed:.0f}/s), {len(bad)} non-finite or beyond the limits')
    figures = {
        'minutes': elapsed / 60, 'alive': alive, 'rate_hz_target': args.rate_hz,
        'joint_states_hz': args.joint_states_hz, 'trajectories': peer.trajectories,
        'rss_start_kb': rss[0][1], 'rss_end_kb': rss[-1][1], 'rss_slope_kb_per_min': rss_slope,
        'rss_samples': rss, 'node_cpu_fraction': cpu / elapsed, 'load_average_start': load0,
        'load_average_end': os.getloadavg()[0],
        'per_minute': {m: {'windows': len(vs), 'rate_hz_mean': float(np.mean([v['rate_hz'] for v in vs])),
                           'compute_us_mean': float(np.mean([v['compute_mean_us'] for v in vs])),
                           'compute_us_max': float(max(v['compute_max_us'] for v in vs)),
                           'missed_cycles': int(sum(v['missed_cycles'] for v in vs))}
                       for m, vs in sorted(per_min.items())},
        'compute_us_mean_slope_per_min': compute_slope,
        'diagnostics_sets': len(timing), 'diagnostics_longest_gap_s': float(gaps.max()) if gaps.size else None,
        'diagnostics_missed_periods': missed_periods, 'efforts': efforts, 'bad_efforts': len(bad),
    }
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + '\n')
        print(f'figures written to {args.json}')
    return 0 if alive and not bad else 1


if __name__ == '__main__':
    sys.exit(main())
