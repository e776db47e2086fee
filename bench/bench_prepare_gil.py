"""How long preparing a big trajectory holds the GIL: the longest a probe thread waits (issue 13, item 3).

    .venv/bin/python bench/bench_prepare_gil.py [--pythonpath TREE]... [--runs 3]

The node prepares an accepted trajectory in a worker thread (decode, validation, splines,
the preview's evaluation at 500 Hz) while its control loop runs in another; a stretch in
which the worker holds the GIL is a stall of the loop. For each tree (the folder
rv12l_dynamics is imported from), a child process decodes and prepares a 99 999-point
trajectory (1 ms apart, 8.8 MB of CDR) in a thread, as the node's worker does (GIL switch
interval 0.5 ms), while a probe thread sleeps 0.5 ms at a time; and, as the baseline, the
same probe beside a thread running plain Python for as long. Printed per tree and run:

* the probe's longest wait between two wake-ups (wall time: it includes what other
  processes on the machine do to the scheduling, hence the baseline beside it), and where
  the worker was when the longest one ended;
* then, traced (sys.setprofile for numpy's and the interpreter's C calls, a wrapper around
  each of Pinocchio's functions), the longest single calls in CPU time of the worker
  thread: each holds the GIL throughout (unless it releases it), and CPU time does not count
  the time other processes take the core (a figure the load hardly changes).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys

HERE = Path(__file__).resolve()

CHILD = r'''
import sys, threading, time, traceback
import numpy as np
from rv12l_dynamics.robot.model import RobotModel
from rv12l_dynamics.engine.pipeline import PipelineConfig, TorquePipeline
from rv12l_dynamics.engine.trajectory_transfer import read_trajectory
sys.path.insert(0, TEST_DIR)
from test_robustness import big_trajectory_bytes

robot = RobotModel.default()
pipeline = TorquePipeline(robot, PipelineConfig())
q = np.radians([-30.0, 50.0, -10.0, 20.0, 30.0, -40.0])
pipeline.joint_state(robot.joint_names, q, np.zeros(6), 9.9, 9.9)
raw = big_trajectory_bytes(q, 99_999, first_s=3.0)
sys.setswitchinterval(0.0005)  # as the node's worker (PREPARE_SWITCH_INTERVAL_S)


def prepare():
    traj = read_trajectory(raw, max_names=6, max_points=pipeline.sampler.max_points)
    prepared = pipeline.prepare_trajectory(pipeline.trajectory_request(10.0), traj)
    assert prepared.reason is None, prepared.reason


def run(work, seconds=None):
    done = threading.Event()
    ident = []
    worst = [0.0, 0.0, '']  # gap, held, where

    def probe():
        clock = None
        while not ident:
            time.sleep(0.0005)
        clock = time.pthread_getcpuclockid(ident[0])
        last, last_cpu = time.perf_counter(), time.clock_gettime(clock)
        while not done.is_set():
            time.sleep(0.0005)
            now = time.perf_counter()
            try:
                cpu = time.clock_gettime(clock)
            except OSError:
                break
            gap, held = now - last, cpu - last_cpu
            if held > worst[1]:
                worst[1] = held
            if gap > worst[0]:
                frame = sys._current_frames().get(ident[0])
                where = traceback.extract_stack(frame)[-1] if frame is not None else None
                worst[0], worst[2] = gap, f'{Path(where.filename).name}:{where.lineno} {where.name}' if where else '-'
            last, last_cpu = now, cpu

    def worker():  # (get_ident: the pthread_t pthread_getcpuclockid needs)
        ident.append(threading.get_ident())
        t0 = time.perf_counter()
        work()
        worst.append(time.perf_counter() - t0)

    p = threading.Thread(target=probe)
    p.start()
    w = threading.Thread(target=worker)
    w.start()
    w.join()
    done.set()
    p.join()
    return worst


from pathlib import Path
import pinocchio
import rv12l_dynamics

print(f'  (rv12l_dynamics from {Path(rv12l_dynamics.__file__).parent})')

calls = {}  # Pinocchio function -> calls
longest = {}  # (call, caller) -> ms of the worker's CPU time in one call
stack = []


def note(name, caller, cpu_s):
    key = (name, caller)
    longest[key] = max(longest.get(key, 0.0), cpu_s * 1e3)


def caller_of(frame):
    return f'{Path(frame.f_code.co_filename).name}:{frame.f_lineno}'


def profile(frame, event, arg):
    """numpy's and the interpreter's C calls (a C call holds the GIL unless it releases it)."""
    if event == 'c_call':
        stack.append(time.thread_time())
    elif event in ('c_return', 'c_exception') and stack:
        note(getattr(arg, '__qualname__', repr(arg)), caller_of(frame), time.thread_time() - stack.pop())


def timed(name, fn):
    """Pinocchio's functions (Boost.Python: no c_call event), each call timed."""
    def call(*a, **k):
        t0 = time.thread_time()
        try:
            return fn(*a, **k)
        finally:
            note(f'pinocchio.{name}', caller_of(sys._getframe(1)), time.thread_time() - t0)
            calls[name] = calls.get(name, 0) + 1
    return call


import gc

gc_started = []


def on_gc(phase, info):
    """The collector's passes: each holds the GIL (perf_counter: it runs in whichever thread)."""
    if phase == 'start':
        gc_started[:] = [time.perf_counter()]
    elif gc_started:
        note(f'gc generation {info["generation"]}', '-', time.perf_counter() - gc_started[0])


for name in dir(pinocchio):
    fn = getattr(pinocchio, name)
    if type(fn).__name__ == 'function' and type(fn).__module__ == 'Boost.Python':
        setattr(pinocchio, name, timed(name, fn))

for _ in range(RUNS):
    gap, held, where, took = run(prepare)

    def python(seconds=took):
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            pass
    base_gap, base_held, _, _ = run(python)
    print(f'prepare {took * 1e3:5.0f} ms: probe gap {gap * 1e3:5.1f} ms (at {where}) | '
          f'plain Python beside: gap {base_gap * 1e3:5.1f} ms', flush=True)


def traced():
    stack.clear()  # (setprofile(None)'s own c_call, left by the run before)
    sys.setprofile(profile)
    try:
        prepare()
    finally:
        sys.setprofile(None)


gc.callbacks.append(on_gc)
for _ in range(RUNS):
    t = threading.Thread(target=traced)
    t.start()
    t.join()
gc.callbacks.remove(on_gc)
print('longest calls holding the GIL (ms of the worker thread\'s CPU time, the longest of the runs):')
print(f'  (Pinocchio calls: {calls})')
for (name, caller), ms in sorted(longest.items(), key=lambda kv: -kv[1])[:6]:
    print(f'  {ms:6.1f}  {name} from {caller}')
'''


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--pythonpath', action='append', default=None)
    ap.add_argument('--runs', type=int, default=3)
    args = ap.parse_args()
    trees = args.pythonpath or [str(HERE.parent.parent)]
    print(f'load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}')
    for tree in trees:
        print(f'-- {tree}', flush=True)
        code = CHILD.replace('TEST_DIR', repr(str(HERE.parent.parent / 'test'))).replace('RUNS', str(args.runs))
        # -P: not the working directory first on the path (it is a tree too)
        subprocess.run([sys.executable, '-P', '-c', code], env=dict(os.environ, PYTHONPATH=str(Path(tree).resolve())),
                       check=True)
    print(f'load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}')


if __name__ == '__main__':
    main()
