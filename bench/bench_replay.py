#!/usr/bin/env python3
"""Replay speed on a 60 s, 1 kHz, 6-joint bag with a trajectory: rosbags' own read-and-decode, the general (one-message-at-a-time) path, and the columnar fast path.

    .venv/bin/python bench/bench_replay.py [--seconds 60] [--rate 1000] [--storage sqlite3]
                                           [--out-storage mcap] [--no-trajectory] [--repeat 3]
                                           [--profile] [--skip-general]

Makes a bag of what `ros2 bag record` holds when a robot follows a trajectory: one
joint_trajectory goal (a slow sinusoidal motion of all six joints, a point every 10 ms,
--seconds long) and joint_states at --rate Hz following it (--no-trajectory: the
joint_states alone), then times, on the same bag:
  1. rosbags alone: AnyReader over every message, deserialize_cdr each (the floor of any
     replay that decodes with rosbags);
  2. the general path (ReplayOptions(columnar=False)) without and with an output bag;
  3. the columnar fast path (the default) without and with an output bag, and checks that
     its output bag is the general path's, message for message, byte for byte.
The input bag is --storage (sqlite3 by default); the output bags are --out-storage (by default
replay's own default, MCAP). A replay's time is replay_bag's wall time: opening the input,
reading, decoding, the cycles, encoding, writing and closing the output bag (not the
process's start-up and imports). Each timing is the best of --repeat runs (the machine may
be shared); the columnar path's first run is printed too. Prints cycles per second, x real
time, the ratios, the load average, and with --profile where the fast path's time goes.
Issue 7 asks for >= 100x real time at 1 kHz with the output bag written.

Suite (issue 15 item 5): `bench_replay.py suite [--seconds 300] [--rate 1000] [--only NAME ...] [--against DIR [--interleave]] [--bags DIR]`
builds 300 s, 1 kHz, 6-joint bags of different event densities (quiet; one trajectory; a
position blip every 1 s, 0.1 s and 1/30 s; a trajectory with a 100 Hz tool_wrench; 30
successive trajectories; the wrist in the flip zone near its singularity all along) and
prints per bag, in one run: rosbags' own read + deserialize time, the one-shot command
`rv12l replay BAG -o OUT -p control_rate_hz:=RATE` (a process: imports, reading, cycles,
writing), its x real time, the ratio command / rosbags, and the events it found; with
--against, the same command with another checkout's package on the same bag right after
(--interleave: this checkout, the other, the other, this one). Beside the wall times, the CPU
time of rosbags' decode (this process) and of each replay process (user + system): on a
machine shared with CPU-bound work those are the figures to compare. --bags DIR keeps the
bags there and takes those already made.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import re
import shutil
import sys
import tempfile
import time

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from rv12l_dynamics.bags.replay import (  # noqa: E402
    DEFAULT_STORAGE, NodeSetup, ReplayOptions, read_messages, replay_bag)
from rv12l_dynamics.reference.synthbags import Recording, write_recording  # noqa: E402

NAMES = tuple(f'joint_{i}' for i in range(1, 7))
Q_MID = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
AMP = np.radians([20.0, 10.0, 10.0, 30.0, 20.0, 40.0])
W = 2 * np.pi * np.array([0.10, 0.13, 0.17, 0.20, 0.23, 0.29])  # rad/s


def state(t_s: float):
    return Q_MID + AMP * np.sin(W * t_s), AMP * W * np.cos(W * t_s)


def recording(seconds: float, rate_hz: float, trajectory: bool) -> Recording:
    if not trajectory:
        return Recording(NAMES, states=state, states_duration_s=seconds, state_rate_hz=rate_hz, state_offset_s=0.0)
    t = np.arange(0.0, seconds + 1e-9, 0.01)
    ph = np.outer(t, W)
    return Recording(NAMES, t_s=t, q=Q_MID + AMP * np.sin(ph), qd=AMP * W * np.cos(ph),
                     qdd=-AMP * W ** 2 * np.sin(ph), state_rate_hz=rate_hz, state_offset_s=0.0,
                     start_delay_s=0.0, tail_s=0.0)


def read_decode(bag: Path, cpu: bool = False) -> tuple:
    """(messages, wall s) of rosbags' own read + deserialize of every message; cpu: (messages,
    CPU s, wall s), the CPU time of this process (a machine shared with CPU-bound work gives
    a process a share of a core: its wall time then says more of the others than of it)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    start, start_cpu = time.perf_counter(), time.process_time()
    n = 0
    with AnyReader([bag], default_typestore=ts) as reader:
        for conn, _t, raw in reader.messages():
            ts.deserialize_cdr(raw, conn.msgtype)
            n += 1
    if cpu:
        return n, time.process_time() - start_cpu, time.perf_counter() - start
    return n, time.perf_counter() - start


def rnea_reference_us(setup) -> float:
    """us per pinocchio RNEA of the robot, batched (best of 5 x 20000 samples): how fast the
    machine is just now (the fast path spends ~40 % of its time in such calls), beside the load."""
    import pinocchio as pin

    model = setup.robot.pin_model
    pool = pin.ModelPool(model, 1)
    rng = np.random.default_rng(0)
    q = np.asfortranarray(rng.uniform(-1.0, 1.0, (model.nq, 20000)))
    out = np.zeros_like(q)
    times = []
    for _ in range(5):
        t = time.perf_counter()
        pin.rneaInParallel(1, pool, q, q, q, out)
        times.append(time.perf_counter() - t)
    return min(times) / q.shape[1] * 1e6


def best(runs: int, fn):
    results = [fn() for _ in range(runs)]
    return min(results, key=lambda r: r[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=60.0, help='bag length, s (default: %(default)s)')
    ap.add_argument('--rate', type=float, default=1000.0,
                    help='joint_states rate and control rate, Hz (default: %(default)s)')
    ap.add_argument('--storage', choices=('sqlite3', 'mcap'), default='sqlite3',
                    help='input bag storage (default: %(default)s)')
    ap.add_argument('--out-storage', choices=('sqlite3', 'mcap'), default=DEFAULT_STORAGE,
                    help="output bag storage (default: replay's default, %(default)s)")
    ap.add_argument('--no-trajectory', action='store_true', help='joint_states only, no trajectory goal')
    ap.add_argument('--repeat', type=int, default=3, help='best of this many runs (default: %(default)s)')
    ap.add_argument('--profile', action='store_true', help="print the fast path's time per part")
    ap.add_argument('--skip-general', action='store_true',
                    help='time the columnar path only (a long bag); the output is then not compared')
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix='bench_replay_'))
    try:
        bag = work / 'bench'
        t = time.perf_counter()
        write_recording(recording(args.seconds, args.rate, not args.no_trajectory), bag, args.storage)
        what = 'joint_states' if args.no_trajectory else 'a trajectory and joint_states'
        print(f'bag: {args.seconds:g} s of {what} at {args.rate:g} Hz ({args.storage}, '
              f'{sum(f.stat().st_size for f in bag.iterdir()) / 1e6:.1f} MB), made in {time.perf_counter() - t:.1f} s; '
              f'output bags: {args.out_storage}')
        print('load average at the start: {:.2f} {:.2f} {:.2f}'.format(*os.getloadavg()))
        setup = NodeSetup.from_values({'control_rate_hz': args.rate})
        dur = args.seconds
        print(f'machine reference: {rnea_reference_us(setup):.2f} us per batched RNEA (0.80 when this 2-core '
              'machine was quiet)')

        n, dt = best(args.repeat, lambda: read_decode(bag))
        print(f'rosbags read + deserialize:   {n} messages in {dt:.3f} s = {n / dt:,.0f} msg/s, '
              f'{dur / dt:.1f}x real time')
        rows = {}
        runs = (('general, no output bag', False, False), ('general, writing the bag', False, True),
                ('columnar, no output bag', True, False), ('columnar, writing the bag', True, True))
        for label, col, out in runs[2:] if args.skip_general else runs:
            def run(col=col, out=out, label=label):
                o = work / ('out_fast' if col else 'out_general') if out else None
                if o is not None:
                    shutil.rmtree(o, ignore_errors=True)
                s = replay_bag(bag, o, ReplayOptions(progress=False, columnar=col, storage=args.out_storage),
                               setup=setup)
                return s, s.wall_s
            results = [run() for _ in range(1 if not col else args.repeat)]
            s, wall = min(results, key=lambda r: r[-1])
            rows[label] = s
            first = f' (first run {dur / results[0][1]:.1f}x)' if len(results) > 1 else ''
            print(f'{label + ":":29s} {s.cycles} cycles in {wall:.3f} s = {s.cycles / wall:,.0f} cycles/s, '
                  f'{s.speed_x:.1f}x real time{first}')
        f0, f1 = rows['columnar, no output bag'], rows['columnar, writing the bag']
        if args.skip_general:
            print(f"columnar takes {f0.wall_s / dt:.2f}x the time of rosbags' read+decode without output, "
                  f'{f1.wall_s / dt:.2f}x with it')
            g0 = g1 = None
        else:
            g0, g1 = rows['general, no output bag'], rows['general, writing the bag']
        same = args.skip_general or read_messages(work / 'out_general') == read_messages(work / 'out_fast')
        print(f'output bags identical (topics, log times, bytes): {"not compared" if args.skip_general else same}; '
              f'fast path took {f1.columnar["fast_cycles"]} cycles, the general code {f1.columnar["general_cycles"]}')
        if g0 is not None:
            print(f'ratios: columnar / general speed {g0.wall_s / f0.wall_s:.1f}x without output, '
                  f'{g1.wall_s / f1.wall_s:.1f}x writing the bag; columnar takes {f0.wall_s / dt:.2f}x '
                  f"the time of rosbags' read+decode without output, {f1.wall_s / dt:.2f}x with it")
        print(f"issue 7's 100x real time: {f1.speed_x / 100:.0%} of it writing the bag, "
              f'{f0.speed_x / 100:.0%} without output')
        if args.profile:
            for label, s in (('no output', f0), ('writing', f1)):
                secs = s.columnar['seconds']
                other = s.wall_s - sum(secs.values())
                parts = ', '.join(f'{k} {v:.3f}' for k, v in secs.items() if v) + f', other {other:.3f}'
                print(f'columnar {label}, s: {parts} (total {s.wall_s:.3f})')
        print('load average at the end: {:.2f} {:.2f} {:.2f}; machine reference: {:.2f} us per RNEA'.format(
            *os.getloadavg(), rnea_reference_us(setup)))
        if not same:
            return 1
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


# -- the density suite (issue 15 item 5) ----------------------------------------------------

SUITE = ('quiet', 'trajectory', 'events_1hz', 'events_10hz', 'events_30hz', 'wrench', 'trajectories_30',
         'wrist_near_singular')
"""The suite's bags, from the fewest events to the most demanding (events_*: the density sweep,
a 10 ms position blip every 1 s, 0.1 s, 1/30 s)."""
EVERY_S = {'events_1hz': 1.0, 'events_10hz': 0.1, 'events_30hz': 1 / 30}


def _suite_messages(kind: str, seconds: float, rate_hz: float):
    """(log ns, topic, msgtype, message) of one suite bag, sorted by log time."""
    from rosbags.typesys import Stores, get_typestore

    from rv12l_dynamics.reference.synthbags import EPOCH_NS

    t = get_typestore(Stores.ROS2_JAZZY).types
    Time, Duration, Header = (t['builtin_interfaces/msg/Time'], t['builtin_interfaces/msg/Duration'],
                              t['std_msgs/msg/Header'])
    JS, JT, JTP = (t['sensor_msgs/msg/JointState'], t['trajectory_msgs/msg/JointTrajectory'],
                   t['trajectory_msgs/msg/JointTrajectoryPoint'])
    empty = np.empty(0)

    def stamp(ns: int):
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    n = int(round(seconds * rate_hz))
    log = EPOCH_NS + 1_000_000 + np.rint(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
    ts = (log - EPOCH_NS - 250_000) * 1e-9  # the stamps, 0.25 ms behind the log times, s from the bag start
    ph = np.outer(ts, W)
    q = Q_MID + AMP * np.sin(ph)
    qd = AMP * W * np.cos(ph)
    if kind.startswith('events_'):
        every = EVERY_S[kind]
        blip = (ts % every) < 0.01  # a 0.4 rad position jump of joint 2 there and back, 10 ms long
        q[blip, 1] += 0.4
    if kind == 'wrist_near_singular':
        q[:, 4] = 0.12 + 0.05 * np.sin(2 * np.pi * 0.05 * ts)  # rad: inside the flip zone, near the singularity
        qd[:, 4] = 0.05 * 2 * np.pi * 0.05 * np.cos(2 * np.pi * 0.05 * ts)
    out = [(int(log[k]), '/joint_states', 'sensor_msgs/msg/JointState',
            JS(header=Header(stamp=stamp(int(log[k]) - 250_000), frame_id=''), name=list(NAMES),
               position=q[k].copy(), velocity=qd[k].copy(), effort=empty)) for k in range(n)]
    goals = {'trajectory': 1, 'wrench': 1, 'trajectories_30': 30}.get(kind, 0)
    for g in range(goals):
        span = seconds / goals
        t_start = g * span  # s from the bag start: each goal replaces the last
        tp = np.arange(0.0, span + 1e-9, 0.01)
        php = np.outer(t_start + tp, W)
        qp, qdp, qddp = Q_MID + AMP * np.sin(php), AMP * W * np.cos(php), -AMP * W ** 2 * np.sin(php)
        points = [JTP(positions=qp[k], velocities=qdp[k], accelerations=qddp[k], effort=empty,
                      time_from_start=Duration(sec=int(d // 1_000_000_000), nanosec=int(d % 1_000_000_000)))
                  for k, d in enumerate(np.rint(tp * 1e9).astype(np.int64).tolist())]
        at = EPOCH_NS + int(round(t_start * 1e9))
        out.append((at, '/joint_trajectory', 'trajectory_msgs/msg/JointTrajectory',
                    JT(header=Header(stamp=stamp(at), frame_id=''), joint_names=list(NAMES), points=points)))
    if kind == 'wrench':
        V, Wr, WS = t['geometry_msgs/msg/Vector3'], t['geometry_msgs/msg/Wrench'], t['geometry_msgs/msg/WrenchStamped']
        for k in range(int(seconds * 100)):
            at = EPOCH_NS + k * 10_000_000 + 500_000
            fz = -30.0 - 5.0 * math.sin(2 * math.pi * 0.8 * k * 0.01)  # N along the torch
            out.append((at, '/tool_wrench', 'geometry_msgs/msg/WrenchStamped',
                        WS(header=Header(stamp=stamp(at - 200_000), frame_id='tool0'),
                           wrench=Wr(force=V(x=4.0, y=-2.5, z=fz), torque=V(x=0.3, y=0.2, z=0.05)))))
    out.sort(key=lambda m: m[0])
    return out


def write_suite_bag(kind: str, path: Path, seconds: float, rate_hz: float, storage: str) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    msgs = _suite_messages(kind, seconds, rate_hz)
    plugin = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for at, topic, typ, msg in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=ts)
            writer.write(conns[topic], at, ts.serialize_cdr(msg, typ))
    return path


def replay_command(bag: Path, out: Path, rate_hz: float, repo: Path = REPO) -> tuple[float, str, float]:
    """Wall time (s), stdout and CPU time (user + system, s) of the one-shot `rv12l replay BAG
    -o OUT` in a new process, with the package of checkout `repo`. OUT is removed first: every
    run writes a new bag (with --force over the last run's, each would first read that bag's
    metadata.yaml, 25 MB for 30 events a second, and the suite's first run alone would not)."""
    import resource
    import subprocess

    shutil.rmtree(out, ignore_errors=True)

    # The checkout first; other entries kept (an extra site, say), other checkouts of the package not.
    rest = [x for x in os.environ.get('PYTHONPATH', '').split(os.pathsep) if x and not (Path(x) / 'rv12l_dynamics').is_dir()]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(repo), *rest]))
    cmd = [sys.executable, '-m', 'rv12l_dynamics.cli', 'replay', str(bag), '-o', str(out), '--force',
           '--no-progress', '-p', f'control_rate_hz:={rate_hz}']
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    # In the checkout's folder: `python -m` puts the working directory first on sys.path.
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=repo)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode not in (0, 1):
        raise SystemExit(f'{" ".join(cmd)} failed ({done.returncode}): {done.stderr.strip()}')
    return wall, done.stdout, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def suite(argv) -> int:
    ap = argparse.ArgumentParser(prog='bench_replay.py suite', description='the density suite')
    ap.add_argument('--seconds', type=float, default=300.0, help='bag length, s (default: %(default)s)')
    ap.add_argument('--rate', type=float, default=1000.0, help='joint_states and control rate, Hz (default: %(default)s)')
    ap.add_argument('--storage', choices=('sqlite3', 'mcap'), default='mcap', help='input storage (default: %(default)s)')
    ap.add_argument('--only', nargs='+', choices=SUITE, help='these bags only')
    ap.add_argument('--repeat', type=int, default=1, help='best of this many runs of each (default: %(default)s)')
    ap.add_argument('--against', type=Path, metavar='CHECKOUT',
                    help="also time the replay with the package of another checkout (e.g. `git worktree add "
                         "/tmp/before main`) on the same bags, right after this one's: before and after in one run")
    ap.add_argument('--bags', type=Path, metavar='DIR',
                    help='keep the bags in DIR and take those already there (made by an earlier run with the same '
                         '--seconds, --rate and --storage): a loaded machine spends minutes making them')
    ap.add_argument('--interleave', action='store_true',
                    help='with --against: this checkout, the other, the other, this one (each figure the best of its '
                         'two), so a load that changes during a bag weighs on both alike')
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix='bench_replay_suite_'))
    print('load average at the start: {:.2f} {:.2f} {:.2f}'.format(*os.getloadavg()))
    print(f'{"bag":20s} {"msgs":>7s} {"rosbags s":>9s} {"rosbags x":>9s} {"replay s":>8s} {"replay x":>8s} '
          f'{"replay/rosbags":>14s} {"in-process s":>12s}'
          + (f' {"against s":>9s} {"against x":>9s} {"against/rosbags":>15s}' if args.against else '')
          + f' | CPU s: {"rosbags":>7s} {"replay":>6s} {"x":>5s} {"/rosbags":>8s}'
          + (f' {"against":>7s} {"x":>5s} {"/rosbags":>8s}' if args.against else '') + '  events')
    try:
        for kind in args.only or SUITE:
            if args.bags is not None and (args.bags / kind / 'metadata.yaml').is_file():
                bag = args.bags / kind
            else:
                bag = write_suite_bag(kind, (args.bags or work) / kind, args.seconds, args.rate, args.storage)
            decoded = [read_decode(bag, cpu=True) for _ in range(args.repeat)]
            n, dt = min(decoded, key=lambda r: r[2])[::2]
            cpu_ref = min(r[1] for r in decoded)
            runs = [replay_command(bag, work / f'{kind}_out', args.rate) for _ in range(args.repeat)]
            other = cpu_other = ''
            if args.against:
                theirs = [replay_command(bag, work / f'{kind}_out', args.rate, args.against)
                          for _ in range(args.repeat * (2 if args.interleave else 1))]
                if args.interleave:
                    runs += [replay_command(bag, work / f'{kind}_out', args.rate) for _ in range(args.repeat)]
                w2, c2 = min(r[0] for r in theirs), min(r[2] for r in theirs)
                other = f' {w2:9.2f} {args.seconds / w2:9.1f} {w2 / dt:15.2f}'
                cpu_other = f' {c2:7.2f} {args.seconds / c2:5.0f} {c2 / cpu_ref:8.2f}'
            wall, text, _ = min(runs, key=lambda r: r[0])
            c1 = min(r[2] for r in runs)
            inner = re.search(r'in ([0-9.]+) s \(', text)
            jumps = re.search(r'jumps: (.*)', text)
            print(f'{kind:20s} {n:7d} {dt:9.2f} {args.seconds / dt:9.1f} {wall:8.2f} {args.seconds / wall:8.1f} '
                  f'{wall / dt:14.2f} {inner.group(1) if inner else "?":>12s}{other} |        {cpu_ref:7.2f} '
                  f'{c1:6.2f} {args.seconds / c1:5.0f} {c1 / cpu_ref:8.2f}{cpu_other}  {jumps.group(1) if jumps else "?"}',
                  flush=True)
            if args.bags is None:
                shutil.rmtree(bag, ignore_errors=True)
            shutil.rmtree(work / f'{kind}_out', ignore_errors=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print('load average at the end: {:.2f} {:.2f} {:.2f}'.format(*os.getloadavg()))
    print('targets (issue 15 item 5): replay x >= 150 and replay/rosbags <= 0.5 on every bag')
    return 0


if __name__ == '__main__':
    sys.exit(suite(sys.argv[2:]) if sys.argv[1:2] == ['suite'] else main())
