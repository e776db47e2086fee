"""What a wake-up costs the control cycle on this machine (not a test).

    .venv/bin/python bench/bench_wake.py [--calls 2000] [--repeats 3]

The node's cycle costs several times more thread CPU when it runs once a millisecond than
back to back (`bench_loop.py cycle` against `cycle --pace-us 900`). This separates the two
things that differ between those runs: the time between calls, and whether the CPU went
idle in it. One piece of the cycle (JumpDetector.update, pure Python and numpy) is timed

* back to back;
* after time.sleep(P): the thread blocks, the CPU idles (on a VM the vCPU may halt);
* after busy-waiting P: the same time passes but the CPU never idles;
* after os.sched_yield(): a system call and a pass through the scheduler, no idling.

and the same for a fixed loop over 256 KiB of memory in numpy (data caches only). It prints
each cost and its ratio to back to back, and what the kernel says about CPU idling
(cpuidle driver, haltpoll's guest_halt_poll_ns on its command line).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import time

import numpy as np


def idle_setup() -> str:
    parts = []
    driver = Path('/sys/devices/system/cpu/cpuidle/current_driver')
    if driver.exists():
        parts.append(f'cpuidle driver {driver.read_text().strip()}')
    try:
        cmdline = Path('/proc/cmdline').read_text().split()
    except OSError:
        cmdline = []
    parts += [w for w in cmdline if 'halt_poll' in w or w.startswith('idle=')]
    return ', '.join(parts) or 'unknown'


def busy(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def best_cost_us(work, pause, calls: int, repeats: int) -> float:
    """Least mean thread CPU (us) of one work() call over `repeats` runs of `calls`."""
    best = float('inf')
    for _ in range(repeats):
        total = 0.0
        for _ in range(calls):
            c = time.thread_time()
            work()
            total += time.thread_time() - c
            if pause is not None:
                pause()
        best = min(best, total / calls)
    return 1e6 * best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--calls', type=int, default=2000)
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--pause-us', type=float, default=900.0, help='the time between calls, us (1 kHz: ~900)')
    args = ap.parse_args()

    from rv12l_dynamics.engine.jumps import JumpDetector
    from rv12l_dynamics.robot.model import RobotModel

    det = JumpDetector(RobotModel.default())
    q = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    qd, qdd, tau = np.full(6, 0.1), np.full(6, 0.3), np.full(6, 5.0)
    t = [0.0]

    def detector() -> None:
        t[0] += 1e-3
        det.update(t[0], q, qd, qdd, tau)

    memory = np.arange(1 << 15, dtype=np.float64)  # 256 KiB

    def sweep() -> None:
        memory.sum()
        np.add(memory, 1.0, out=memory)

    p = args.pause_us * 1e-6
    pauses = {
        'back to back': None,
        f'after sleep({args.pause_us:g} us)': lambda: time.sleep(p),
        f'after busy-waiting {args.pause_us:g} us': lambda: busy(p),
        'after sched_yield()': os.sched_yield,
    }
    print(f'# bench_wake: thread CPU per call, best of {args.repeats} x {args.calls}; load '
          f'{"/".join(f"{x:.2f}" for x in os.getloadavg())}; {idle_setup()}')
    for name, work in (('JumpDetector.update', detector), ('numpy sweep of 256 KiB', sweep)):
        for _ in range(500):
            work()
        base = None
        for label, pause in pauses.items():
            cost = best_cost_us(work, pause, args.calls, args.repeats)
            base = base or cost
            print(f'{name:24s} {label:30s} {cost:8.1f} us  x{cost / base:4.2f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
