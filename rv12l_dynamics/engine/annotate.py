"""An accepted trajectory made ready for ros2_controllers' joint_trajectory_controller: its
splines sampled at a fixed rate, each point carrying the feedforward effort (no ROS here).

joint_trajectory_controller (JTC, Jazzy >= 4.22 with an `effort` command interface) adds a
point's `effort` to its command, interpolating it *linearly* between points, while it
interpolates positions with splines from each point's position, velocity and acceleration.
So the points are the node's own samples of the trajectory (TrajectorySampler, as the cycle
samples it): every received point is kept, and between them points at `rate_hz`, so that the
linear effort stays within a small error of RNEA along the spline (see DEFAULT_RATE_HZ). A
quintic or cubic segment is fixed by q, qd, qdd at its two ends, so JTC's splines through
these points are the node's splines (of a positions-only trajectory too, but in the last
interval before each received point, where the node's velocity steps).

The effort at each point is the RNEA torque of that point's q, qd, qdd with the torch payload
of the robot model, clamped to the effort limits when the node clamps (what the node's cycle
would command there), and with **no process wrench**: the wrench is measured while the seam is
welded, not known when the trajectory comes, and the JTC route runs without this node in its
loop. A wrench that matters goes through the node's effort command stream (or the JTC's PID).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.engine.trajectory import DEFAULT_MAX_POINTS, JointTrajectoryData, TrajectorySampler, validate
from rv12l_dynamics.robot.friction import friction_torque

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from rv12l_dynamics.robot.dynamics import InverseDynamics


DEFAULT_RATE_HZ = 100.0
"""Points per second added (the node's outputs.trajectory_rate_hz). JTC interpolates the effort
linearly between points; the spline's torque curves are smooth enough that at 100 Hz the linear
effort stays within 0.023 N m of RNEA on a 2 s joint move given at 10 Hz (0.0036 N m at
250 Hz), and within 0.0072 N m on the paper's 5 s seam given at 100 Hz: 501 points, 0.12 MB
(bench/bench_annotate.py prints these)."""


CHUNK_POINTS = 1024
"""Points sampled and given their RNEA between two calls of annotate()'s between_chunks
(about 10 ms here): a caller's thread may do more urgent work there, or give up."""


@dataclass(frozen=True)
class AnnotatedTrajectory:
    """A trajectory_msgs/JointTrajectory's numbers with effort filled.

    Attributes:
        joint_names: The columns' joints (the node's `joints` order).
        start_time_s: header.stamp, s, as received: 0 still means "when received", which JTC
            reads as the time it receives this one.
        time_from_start_ns: (M,) int64, ns, strictly increasing (Duration's resolution).
        positions, velocities, accelerations: (M, n) rad, rad/s, rad/s^2.
        effort: (M, n) N m, the feedforward at each point.
        rate_hz: The rate of the added points (lower than asked when the cap bound it; 0: the
            received points only).
        clamped_points: Points where an effort was clamped to its limit.
    """

    joint_names: tuple[str, ...]
    start_time_s: float
    time_from_start_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    effort: np.ndarray
    rate_hz: float
    clamped_points: int


def dense_times_ns(time_from_start_s: np.ndarray, rate_hz: float,
                   max_points: int = DEFAULT_MAX_POINTS) -> tuple[np.ndarray, float]:
    """The points' times (int64 ns from the start): every given one, and between the first and
    the last one every 1/rate_hz s (but within half of that of a given one); at most max_points
    in all (the rate lowered to fit, or only the given times when they fill the cap).
    time_from_start_s: increasing (trajectory.validate()'s). Returns (times, the rate used in Hz)."""
    given = np.round(np.asarray(time_from_start_s, dtype=float) * 1e9).astype(np.int64)
    span_ns = int(given[-1] - given[0])
    room = max_points - given.shape[0]
    rate = float(rate_hz)
    if span_ns <= 0 or room <= 0 or rate <= 0:
        return given, 0.0
    rate = min(rate, room / (span_ns * 1e-9))
    step_ns = 1e9 / rate
    n_extra = min(room, int(span_ns / step_ns))
    extra = given[0] + np.round(np.arange(1, n_extra + 1) * step_ns).astype(np.int64)
    # None within half a step of a received point: no sliver of a segment (a quintic over a few
    # microseconds divides by their fifth power), intervals at most 1.5 / rate_hz.
    after = np.searchsorted(given, extra)
    gap = np.minimum(given[np.minimum(after, len(given) - 1)] - extra, extra - given[np.maximum(after - 1, 0)])
    keep = (extra < given[-1]) & (gap >= step_ns / 2)
    # Both are sorted: merged at the insertion points, not sorted again (np.union1d's sort of
    # 10^5 times held the GIL 11-14 ms in the worker thread, the control loop's longest gap
    # while five 99 999-point trajectories came; bench/bench_big_inputs.py). A kept extra time
    # is never a given one (gap > 0); given times equal after the rounding to ns go once.
    extra, after = extra[keep], after[keep]
    times = np.empty(given.shape[0] + extra.shape[0], dtype=np.int64)
    at = after + np.arange(extra.shape[0])
    is_given = np.ones(times.shape[0], dtype=bool)
    is_given[at] = False
    times[at] = extra
    times[is_given] = given
    return times[np.concatenate(([True], times[1:] != times[:-1]))], rate


def annotate(dynamics: InverseDynamics, checked: JointTrajectoryData, rate_hz: float = DEFAULT_RATE_HZ, *,
             received_stamp_s: float, joints: Sequence[str] | None = None,
             effort_limits_nm: np.ndarray | None = None, max_points: int = DEFAULT_MAX_POINTS,
             between_chunks: Callable[[], bool] | None = None,
             friction: bool = True) -> AnnotatedTrajectory | None:
    """The annotated trajectory of a validated one (trajectory.validate(): model joint order,
    its start time resolved); None if between_chunks said to give up.

    Args:
        dynamics: The inverse dynamics of the robot with its payload (one per thread).
        checked: The validated trajectory.
        rate_hz: Points per second added between the given points.
        received_stamp_s: The received header.stamp, s (0: on receipt), kept as the output's.
        joints: The output's joint order (a permutation of the model's); None: model order.
        effort_limits_nm: Per model joint, N m: efforts clamped to +-these; None: not clamped.
        max_points: The most points (JTC has no cap; the node takes at most this many in).
        between_chunks: Called after every CHUNK_POINTS points; True: give up.
        friction: Add an identified model's joint friction (robot.friction) at each point's
            velocity, as the cycle does with friction_feedforward.
    """
    model = checked.joint_names
    times_ns, rate = dense_times_ns(checked.time_from_start_s, rate_hz, max_points)
    start, tfs = checked.start_time_s, checked.time_from_start_s
    sampler = TrajectorySampler(model, max_points=max_points)
    # Activated at its first point, from that point's own state: no approach segment, the
    # splines between the points exactly as the node's cycle samples them.
    sampler.set(checked, start + float(tfs[0]),
                tuple(None if a is None else a[0] for a in (checked.positions, checked.velocities,
                                                            checked.accelerations)))
    t_s = start + times_ns * 1e-9
    # The given points at the very times the sampler's segments start (not a rounding before).
    t_s[np.searchsorted(times_ns, np.round(tfs * 1e9).astype(np.int64))] = start + tfs
    order = np.arange(len(model)) if joints is None else np.array([model.index(j) for j in joints])
    # Clamped and put in the output's joint order chunk by chunk: over a whole 10^5-point
    # trajectory, abs/compare and the four column reorders held the GIL 6 and 14-19 ms (the
    # worker's, the control loop waiting; bench_big_inputs.py, x5).
    q, qd, qdd, effort = (np.empty((len(t_s), len(model))) for _ in range(4))
    clamped = 0
    for lo in range(0, len(t_s), CHUNK_POINTS):
        sl = slice(lo, lo + CHUNK_POINTS)
        q_c, qd_c, qdd_c = sampler.sample_many(t_s[sl])
        tau = dynamics.torque_batch(q_c, qd_c, qdd_c)
        if friction and dynamics.robot.friction is not None:
            tau += friction_torque(qd_c, *dynamics.robot.friction)
        if effort_limits_nm is not None:
            over = np.abs(tau) > effort_limits_nm
            clamped += int(np.count_nonzero(over.any(axis=1)))
            np.clip(tau, -effort_limits_nm, effort_limits_nm, out=tau)  # (the same values where not over)
        q[sl], qd[sl], qdd[sl], effort[sl] = q_c[:, order], qd_c[:, order], qdd_c[:, order], tau[:, order]
        if between_chunks is not None and between_chunks():
            return None
    return AnnotatedTrajectory(
        joint_names=tuple(model[i] for i in order), start_time_s=float(received_stamp_s),
        time_from_start_ns=times_ns, positions=q, velocities=qd,
        accelerations=qdd, effort=effort, rate_hz=rate,
        clamped_points=clamped)


def controller_message(dynamics: InverseDynamics, traj: JointTrajectoryData, received_s: float,
                       rate_hz: float = DEFAULT_RATE_HZ, *, joints: Sequence[str] | None = None,
                       effort_limits_nm: np.ndarray | None = None, max_points: int = DEFAULT_MAX_POINTS,
                       between_chunks: Callable[[], bool] | None = None,
                       friction: bool = True) -> tuple[AnnotatedTrajectory, memoryview] | None:
    """A received trajectory (as decoded, accepted by the node at received_s, s) annotated, and
    the CDR bytes of its JointTrajectory for joint_trajectory_controller; see annotate()
    (None: given up)."""
    from rv12l_dynamics.engine.messages import encode_joint_trajectory

    checked = validate(traj, dynamics.robot.joint_names, received_s, max_points=max_points)
    ann = annotate(dynamics, checked, rate_hz, received_stamp_s=traj.start_time_s, joints=joints,
                   effort_limits_nm=effort_limits_nm, max_points=max_points, between_chunks=between_chunks,
                   friction=friction)
    return None if ann is None else (ann, encode_joint_trajectory(ann))
