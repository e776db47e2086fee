"""Preview latency: from a trajectory's bytes to its `trajectory preview`, in this process.

What the node's worker thread does when a trajectory arrives (TorqueNode._prepare_trajectory):
decode the CDR bytes, validate, build the splines, classify its steps and evaluate it whole
at the control rate (pipeline.prepare_trajectory, engine/preview.py); then what the loop does
to make it active (install_trajectory). Timed for the paper's 5 s seam (points every 10 ms),
stamped to start now, previewed at --rate (default 1 kHz), against the per-sample detector
over the same rows in the same run (what a preview one sample at a time would cost).

    PYTHONPATH=. python bench/bench_preview.py [--rate 1000] [--repeats 20]
"""

from __future__ import annotations

import argparse
import os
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
    raw = serialize_message(msg)  # header stamp 0: starts when it comes
    config = PipelineConfig(control_rate_hz=args.rate, trajectory_velocity_margin=1e3)
    p = TorquePipeline(robot, config)
    now = 100.0
    p.joint_state(robot.joint_names, seam.q[0], np.zeros(6), now, now)
    p.cycle(now)
    total, preview, install = [], [], []
    for _ in range(args.repeats + 1):  # the first one warms up (imports, the worker's engine)
        now += 10.0
        p.joint_state(robot.joint_names, seam.q[0], np.zeros(6), now, now)
        t0 = time.perf_counter()
        request = p.trajectory_request(now)
        traj = decode_joint_trajectory(raw, max_names=6, max_points=p.sampler.max_points)
        prepared = p.prepare_trajectory(request, traj)
        t1 = time.perf_counter()
        reason = p.install_trajectory(prepared, now)
        t2 = time.perf_counter()
        assert reason is None and prepared.preview is not None, reason
        total.append(t1 - t0)
        preview.append(prepared.preview.elapsed_s)
        install.append(t2 - t1)
        p.cycle(now + 6.0)  # past its end: the next one starts from rest
    total, preview, install = total[1:], preview[1:], install[1:]
    rows = prepared.preview.timeline.rows
    events = prepared.preview.events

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
          f'{len(events)} events; {args.repeats} repeats; load {load()}')
    print(f'bytes -> preview (decode, validate, splines, steps, evaluation)  {ms(total)}')
    print(f'  of which the evaluation (preview_plan)                          {ms(preview)}')
    print(f'install_trajectory (the loop thread)                              {ms(install)}')
    print(f'per-sample detector alone over the same rows (1 run)          {1e3 * per_sample:9.2f} ms '
          f'({per_sample / statistics.median(preview):.1f} x the whole evaluation)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
