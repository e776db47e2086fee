"""torque_node with the stages of a trajectory's preview timed: for bench_preview.py --dds only.

`python bench/preview_stages.py [--ros-args ...]` runs rv12l_dynamics.ros.torque_node.main (the
tree on PYTHONPATH) after wrapping, in this process only, the methods a received trajectory
goes through; the node's code is not changed and nothing of this is in it. Each stage's time is
time.monotonic() (CLOCK_MONOTONIC, the clock bench_preview.py stamps its publication with, the
same in both processes), one line to stdout each: `PREVIEW_STAGE <name> <value>`.

Stages (absent when the tree does not pass there):
  taken         the joint_trajectory callback starts (DDS delivery and rclpy's take done)
  outcome_read  (trajectory receiver process) its outcome read from the pipe, in the node's
                reading thread (DDS, the receiver's take and decode, the pipe done)
  queued        the loop's thread queues it for the worker
  worker_start  the worker thread starts preparing it (it holds the GIL)
  decoded       its bytes decoded and validated (read_trajectory)
  evaluating    splines built, steps about to be classified and the preview evaluated
  evaluated     the preview's evaluation returned
  prepared      the worker's preparation returned
  handed        the loop thread takes the prepared trajectory (to make it active)
  publishing    the `trajectory preview` status is about to be built and published
  published     ... published (rclpy's publish returned; the log line written if not OK)
worker_cpu_s: the worker thread's CPU time (time.thread_time) from worker_start to prepared, s:
the rest of that interval it waited for the GIL or a core. worker_waits, worker_preempted: its
voluntary context switches in that interval (it slept: for the GIL, mostly) and involuntary ones
(the kernel gave its core to another thread).
"""

from __future__ import annotations

import resource
import sys
import threading
import time


def main() -> int:
    from rv12l_dynamics.engine import pipeline as pipeline_module
    from rv12l_dynamics.engine import trajectory_transfer as transfer
    from rv12l_dynamics.ros import torque_node as tn

    lock = threading.Lock()

    def say(name: str, value: float) -> None:
        # (One line a stage, grouped by the bench by time: the order of the stages differs
        # between trees, a preview published before or after its trajectory is handed over.)
        with lock:
            print(f'PREVIEW_STAGE {name} {value!r}', flush=True)

    def wrap(owner, name: str, before: str | None = None, after: str | None = None, thread_cpu: bool = False):
        original = getattr(owner, name, None)
        if original is None:
            return

        def wrapper(*args, **kwargs):
            if before:
                say(before, time.monotonic())
            c = time.thread_time() if thread_cpu else 0.0
            r = resource.getrusage(resource.RUSAGE_THREAD) if thread_cpu else None
            try:
                return original(*args, **kwargs)
            finally:
                if after:
                    say(after, time.monotonic())
                if thread_cpu:
                    say('worker_cpu_s', time.thread_time() - c)
                    r1 = resource.getrusage(resource.RUSAGE_THREAD)
                    say('worker_waits', r1.ru_nvcsw - r.ru_nvcsw)
                    say('worker_preempted', r1.ru_nivcsw - r.ru_nivcsw)
        setattr(owner, name, wrapper)

    wrap(tn.TorqueNode, '_on_trajectory_raw', before='taken')
    # (The receiver process's own reader of its stdin is in that process: not wrapped.)
    wrap(transfer.OutcomeReader, 'read', after='outcome_read')
    wrap(tn.TorqueNode, '_queue_trajectory', before='queued')
    wrap(tn.TorqueNode, '_prepare_trajectory', before='worker_start', after='prepared', thread_cpu=True)
    wrap(tn, 'read_trajectory', after='decoded')
    wrap(pipeline_module.TorquePipeline, '_preview', before='evaluating', after='evaluated')
    wrap(tn.TorqueNode, '_install_trajectories', before='handed')
    wrap(tn.TorqueNode, '_publish_preview', before='publishing', after='published')
    return tn.main()


if __name__ == '__main__':
    sys.exit(main())
