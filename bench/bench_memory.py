"""Memory of torque_node over a long 1 kHz run: RSS at the start and the end, and its slope.

    .venv/bin/python bench/bench_memory.py [--minutes 10] [--rate 1000] [--executor events]

The processes of bench_loop.py (loopback DDS, domain --domain): torque_node with
cycle_trigger timer, a publisher streaming joint_states at --rate and a new trajectory
every --traj-every s (each replaces the rest of the one in force, so the sampler's plans
come and go), and a recorder subscribed to everything the node publishes.

RSS (VmRSS of /proc/<pid>/status) is sampled every --sample-s. "start" is the first sample
after --warmup s (imports, first allocations and DDS matching are done by then). The slope
is the least-squares fit over the samples after the warm-up, and again over the second half
only (an early rise that levels off is not a leak; a constant slope is).
"""

from __future__ import annotations

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import argparse
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_loop import HERE, claim, load, node_command, ros_env, rss_kib, spawn, stop  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--minutes', type=float, default=10.0, help='length of the run, min (default 10)')
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--executor', default='events', choices=('events', 'single_threaded'))
    parser.add_argument('--traj-every', type=float, default=10.0, help='a new trajectory every this many s')
    parser.add_argument('--warmup', type=float, default=20.0, help='s before the start sample')
    parser.add_argument('--sample-s', type=float, default=5.0)
    parser.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default: a free one)')
    parser.add_argument('--pythonpath', help='import rv12l_dynamics for torque_node from this folder first')
    args = parser.parse_args()

    args.domain = claim(args.domain)
    env = ros_env(args.domain)
    if args.pythonpath:
        env['PYTHONPATH'] = os.pathsep.join(filter(None, (args.pythonpath, env.get('PYTHONPATH'))))
    total_s = args.minutes * 60.0
    print(f'# bench_memory: {args.minutes:g} min at {args.rate:g} Hz, executor {args.executor}, new trajectory '
          f'every {args.traj_every:g} s, domain {args.domain}, load {load()}', flush=True)
    with tempfile.TemporaryDirectory(prefix='bench_memory_') as tmpdir:
        tmp = Path(tmpdir)
        log = open(tmp / 'processes.log', 'w')
        node = spawn([*node_command(), '--ros-args', '-p', f'control_rate_hz:={args.rate}',
                                 '-p', f'executor:={args.executor}'], env=env, stdout=log, stderr=subprocess.STDOUT)
        rec = spawn([sys.executable, str(HERE), 'rec', '--rate', str(args.rate), '--out', str(tmp / 'rec.npz')],
                               env=env, stdout=log, stderr=subprocess.STDOUT)
        pub = spawn([sys.executable, str(HERE), 'pub', '--rate', str(args.rate),
                                '--seconds', str(total_s + args.warmup + 5.0), '--out', str(tmp / 'js.npy'),
                                '--wait-js', '--trajectory', '--traj-every', str(args.traj_every)],
                               env=env, stdout=subprocess.PIPE, stderr=log, text=True)
        samples: list[tuple[float, int]] = []
        try:
            if not pub.stdout.readline().startswith('STREAMING'):
                raise RuntimeError(f'the publisher did not start; see {tmp / "processes.log"}')
            t0 = time.monotonic()
            time.sleep(args.warmup)
            start = time.monotonic()
            while time.monotonic() - start <= total_s and node.poll() is None:
                samples.append((time.monotonic() - start, rss_kib(node.pid)))
                time.sleep(args.sample_s)
            print(f'run: {time.monotonic() - t0:.0f} s, load at the end {load()}')
        finally:
            stop(pub)
            stop(rec)
            code = stop(node)
            log.close()
        if len(samples) < 3:
            print(f'too few samples (node exit {code}); see the log', file=sys.stderr)
            return 1
        t = np.array([s[0] for s in samples]) / 60.0
        rss = np.array([s[1] for s in samples], dtype=float)
        slope = np.polyfit(t, rss, 1)[0]
        half = t >= t[-1] / 2
        slope2 = np.polyfit(t[half], rss[half], 1)[0] if half.sum() >= 3 else float('nan')
        print(f'RSS start {rss[0] / 1024:.1f} MiB, end {rss[-1] / 1024:.1f} MiB, min {rss.min() / 1024:.1f}, '
              f'max {rss.max() / 1024:.1f} MiB over {t[-1]:.1f} min ({len(rss)} samples)')
        print(f'slope {slope:+.1f} KiB/min over the run, {slope2:+.1f} KiB/min over the second half '
              f'(node exit {code})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
