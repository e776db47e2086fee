#!/usr/bin/env python3
"""Replay speed of the one-message-at-a-time path on a 60 s, 1 kHz, 6-joint bag, against rosbags' own read-and-decode.

    .venv/bin/python bench/bench_replay.py [--seconds 60] [--rate 1000] [--storage sqlite3]

Makes a bag of joint_states at --rate Hz (a slow sinusoidal motion of all six joints, as a
robot reports it), then times, on the same bag:
  1. rosbags alone: AnyReader over every message, deserialize_cdr each (the floor);
  2. replay without an output bag (read, decode, pipeline cycle at control_rate_hz = --rate);
  3. replay writing the output bag (everything torque_node publishes).
Prints messages or cycles per second, x real time, and the ratios. Issue 7 asks for >= 100x
real time at 1 kHz (a columnar fast path); this measures where the plain path stands.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import shutil
import sys
import tempfile
import time

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from rv12l_dynamics.replay import NodeSetup, ReplayOptions, replay_bag  # noqa: E402
from rv12l_dynamics.synthbags import Recording, write_recording  # noqa: E402

NAMES = tuple(f'joint_{i}' for i in range(1, 7))
Q_MID = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
AMP = np.radians([20.0, 10.0, 10.0, 30.0, 20.0, 40.0])
W = 2 * np.pi * np.array([0.10, 0.13, 0.17, 0.20, 0.23, 0.29])  # rad/s


def state(t_s: float):
    return Q_MID + AMP * np.sin(W * t_s), AMP * W * np.cos(W * t_s)


def read_decode(bag: Path) -> tuple[int, float]:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    start = time.perf_counter()
    n = 0
    with AnyReader([bag], default_typestore=ts) as reader:
        for conn, _t, raw in reader.messages():
            ts.deserialize_cdr(raw, conn.msgtype)
            n += 1
    return n, time.perf_counter() - start


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=60.0, help='bag length, s (default: %(default)s)')
    ap.add_argument('--rate', type=float, default=1000.0,
                    help='joint_states rate and control rate, Hz (default: %(default)s)')
    ap.add_argument('--storage', choices=('sqlite3', 'mcap'), default='sqlite3', help='bag storage (default: %(default)s)')
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix='bench_replay_'))
    try:
        bag = work / 'bench'
        t = time.perf_counter()
        write_recording(Recording(NAMES, states=state, states_duration_s=args.seconds, state_rate_hz=args.rate,
                                  state_offset_s=0.0), bag, args.storage)
        print(f'bag: {args.seconds:g} s of joint_states at {args.rate:g} Hz ({args.storage}, '
              f'{sum(f.stat().st_size for f in bag.iterdir()) / 1e6:.1f} MB), made in {time.perf_counter() - t:.1f} s')
        setup = NodeSetup.from_values({'control_rate_hz': args.rate})

        n, dt = read_decode(bag)
        print(f'rosbags read + deserialize: {n} messages in {dt:.2f} s = {n / dt:,.0f} msg/s, '
              f'{args.seconds / dt:.0f}x real time')
        s = replay_bag(bag, None, ReplayOptions(progress=False), setup=setup)
        print(f'replay, no output bag:      {s.cycles} cycles in {s.wall_s:.2f} s = {s.cycles / s.wall_s:,.0f} '
              f'cycles/s, {s.speed_x:.1f}x real time')
        w = replay_bag(bag, work / 'out', ReplayOptions(progress=False), setup=setup)
        print(f'replay, writing the bag:    {w.cycles} cycles in {w.wall_s:.2f} s = {w.cycles / w.wall_s:,.0f} '
              f'cycles/s, {w.speed_x:.1f}x real time')
        print(f'ratios: the replay takes {s.wall_s / dt:.1f}x the time of rosbags\' read+decode without an '
              f'output bag, {w.wall_s / dt:.1f}x with it (writing adds {100 * (w.wall_s - s.wall_s) / s.wall_s:.0f} %); '
              f'issue 7\'s 100x real time is {100 / w.speed_x:.0f}x away ({100 / s.speed_x:.0f}x without output)')
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
