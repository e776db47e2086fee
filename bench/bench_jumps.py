"""Cost of one JumpDetector.update() in microseconds, and per sample of update_block() over the
same rows, against one pinocchio.rnea call in the same run."""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np
import pinocchio as pin

from rv12l_dynamics.robot.dynamics import InverseDynamics
from rv12l_dynamics.engine.jumps import JumpDetector
from rv12l_dynamics.robot.model import RobotModel


def _smooth_motion(robot: RobotModel, n: int, dt_s: float) -> tuple[np.ndarray, ...]:
    """A 1 kHz-style quintic joint motion with its RNEA torques, rows (n, nq)."""
    q0 = np.radians([49.977, 67.675, 70.594, 94.864, 71.475, 32.93])
    q1 = np.radians([-20.0, 30.0, 40.0, 10.0, 40.0, 100.0])
    t = np.arange(n) * dt_s
    s = t / t[-1]
    dur = t[-1]
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    v = (30 * s**2 - 60 * s**3 + 30 * s**4) / dur
    a = (60 * s - 180 * s**2 + 120 * s**3) / dur**2
    h = q1 - q0
    q, qd, qdd = q0 + np.outer(p, h), np.outer(v, h), np.outer(a, h)
    tau = InverseDynamics(robot).torque_batch(q, qd, qdd)
    return t, q, qd, qdd, tau


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--samples', type=int, default=5000, help='samples per repeat (default 5000 = 5 s at 1 kHz)')
    parser.add_argument('--repeats', type=int, default=5, help='repeats; the best one is reported')
    args = parser.parse_args()

    robot = RobotModel.default()
    t, q, qd, qdd, tau = _smooth_motion(robot, args.samples, 0.001)
    rows = [(float(t[k]), q[k].copy(), qd[k].copy(), qdd[k].copy(), tau[k].copy()) for k in range(len(t))]

    det = JumpDetector(robot)
    best_update = float('inf')
    for _ in range(args.repeats):
        det.reset()
        start = time.perf_counter()
        for tk, qk, qdk, qddk, tauk in rows:
            det.update(tk, qk, qdk, qddk, tauk)
        best_update = min(best_update, (time.perf_counter() - start) / len(rows))

    # The same rows as one block (update_block: screened with array operations, exact where
    # something can happen), as the preview and replay evaluate them.
    best_block = float('inf')
    for _ in range(args.repeats):
        det.reset()
        start = time.perf_counter()
        det.update_block(t, q, qd, qdd, tau)
        best_block = min(best_block, (time.perf_counter() - start) / len(rows))

    model = robot.pin_model
    data = model.createData()
    best_rnea = float('inf')
    for _ in range(args.repeats):
        start = time.perf_counter()
        for _tk, qk, qdk, qddk, _tauk in rows:
            pin.rnea(model, data, qk, qdk, qddk)
        best_rnea = min(best_rnea, (time.perf_counter() - start) / len(rows))

    # Allocations left in the hot path: bytes still held after a run are history only.
    det.reset()
    tracemalloc.start()
    snap0 = tracemalloc.take_snapshot()
    for tk, qk, qdk, qddk, tauk in rows[:1000]:
        det.update(tk, qk, qdk, qddk, tauk)
    grown = sum(s.size_diff for s in tracemalloc.take_snapshot().compare_to(snap0, 'filename'))
    tracemalloc.stop()

    print(f'JumpDetector.update: {1e6 * best_update:8.2f} us per sample (best of {args.repeats} x {len(rows)})')
    print(f'JumpDetector.update_block: {1e6 * best_block:8.2f} us per sample ({best_update / best_block:.1f} x '
          'fewer than update)')
    print(f'pinocchio.rnea:      {1e6 * best_rnea:8.2f} us per call')
    print(f'ratio update / rnea: {best_update / best_rnea:8.1f}')
    print(f'share of a 1 kHz cycle: {100 * best_update / 1e-3:.1f} %')
    print(f'memory retained after 1000 updates: {grown} bytes')


if __name__ == '__main__':
    main()
