"""Recorded-style ROS 2 bags from planned motions: a trajectory goal, then joint_states as a robot reports them.

`rv12l plan -o` writes its seam so (planner.write_bag); scripts/make_bags.py, the tests and
the benchmarks build their bags with it too (also as rv12l_dynamics.reference.synthbags).

What `ros2 bag record joint_trajectory joint_states tool_wrench` would hold had a robot
tracked the motion perfectly: one trajectory_msgs/JointTrajectory logged at the start,
sensor_msgs/JointState at a fixed rate sampled from that trajectory with the same spline
interpolation the node uses (trajectory.TrajectorySampler), and optionally a
geometry_msgs/WrenchStamped stream. Times are integer nanoseconds on a ROS-epoch clock.
Used by scripts/make_bags.py (the shipped bags), the tests and the replay benchmark.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.bags.outputs import BAG, claim
from rv12l_dynamics.bags.writer import STORAGES, typestore, write_bag
from rv12l_dynamics.engine.trajectory import JointTrajectoryData, TrajectorySampler

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

EPOCH_NS = 1_700_000_000 * 1_000_000_000
"""Default bag start, ns: a ROS time of 2023, as a real recording would carry."""


class SynthBagError(Rv12lError):
    """A bag that cannot be made: the path is taken, unknown storage, bad rates or times."""


@dataclass
class Recording:
    """What goes into one bag.

    Attributes:
        joint_names: Joint names of the messages.
        t_s, q, qd, qdd: The planned motion (s from its start; rad, rad/s, rad/s^2), shape (N, n);
            None for a bag of joint_states only (then `states` must be given).
        start_delay_s: Time from the trajectory message's log time to its header stamp (start), s.
        state_rate_hz: joint_states rate, Hz; state_offset_s: first state after the bag start, s.
        state_latency_s: How much older the header stamp is than the log time, s.
        tail_s: joint_states kept coming this long after the motion ended, s.
        states: Instead of sampling the trajectory: a function t_s (from the bag start) ->
            (q rad, qd rad/s) or (q rad, qd rad/s, effort N m), and states_duration_s how
            long it reports.
        wrench: A function t_s (from the bag start) -> (force N, torque N m) in wrench_frame,
            published at wrench_rate_hz from the trajectory start to its end, or None.
        gaps_s: (from, to) intervals (s from the bag start) in which no joint_states are logged.
    """

    joint_names: tuple[str, ...]
    t_s: np.ndarray | None = None
    q: np.ndarray | None = None
    qd: np.ndarray | None = None
    qdd: np.ndarray | None = None
    start_delay_s: float = 0.2
    state_rate_hz: float = 500.0
    state_offset_s: float = 0.001
    state_latency_s: float = 0.00025
    tail_s: float = 0.3
    states: Callable[[float], tuple[np.ndarray, ...]] | None = None
    states_duration_s: float = 0.0
    wrench: Callable[[float], tuple[Sequence[float], Sequence[float]]] | None = None
    wrench_rate_hz: float = 100.0
    wrench_frame: str = 'tool0'
    gaps_s: Sequence[tuple[float, float]] = ()


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


def write_recording(rec: Recording, path: str | Path, storage: str = 'sqlite3', start_ns: int = EPOCH_NS,
                    topics: dict[str, str] | None = None, custom: dict[str, str] | None = None) -> Path:
    """Write `rec` as a bag at `path` (a new folder, outputs.claim'ed; written under a temporary
    name and renamed when complete, storage file NAME_0.db3 or .mcap). `topics` renames 'joint_states', 'joint_trajectory', 'tool_wrench';
    `custom` goes into the metadata's custom_data."""
    target = claim(path, BAG)
    if storage not in STORAGES:
        raise SynthBagError(f'bag storage must be one of {sorted(STORAGES)}, got {storage!r}')
    names = {'joint_states': '/joint_states', 'joint_trajectory': '/joint_trajectory', 'tool_wrench': '/tool_wrench'}
    names.update(topics or {})
    ts = typestore()
    t = ts.types
    Time, Duration, Header = t['builtin_interfaces/msg/Time'], t['builtin_interfaces/msg/Duration'], t['std_msgs/msg/Header']
    empty = np.empty(0, dtype=np.float64)

    def stamp(ns: int):
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    out: list[tuple[int, str, str, object]] = []  # (log ns, topic key, msgtype, message)
    names_list = list(rec.joint_names)
    motion_start_ns = start_ns + _ns(rec.start_delay_s)
    if rec.t_s is not None:
        points = []
        for k, tk in enumerate(rec.t_s):
            d = _ns(float(tk))
            points.append(t['trajectory_msgs/msg/JointTrajectoryPoint'](
                positions=np.asarray(rec.q[k], dtype=np.float64), velocities=np.asarray(rec.qd[k], dtype=np.float64),
                accelerations=np.asarray(rec.qdd[k], dtype=np.float64), effort=empty,
                time_from_start=Duration(sec=d // 1_000_000_000, nanosec=d % 1_000_000_000)))
        goal = t['trajectory_msgs/msg/JointTrajectory'](header=Header(stamp=stamp(motion_start_ns), frame_id=''),
                                                         joint_names=names_list, points=points)
        out.append((start_ns, 'joint_trajectory', 'trajectory_msgs/msg/JointTrajectory', goal))
        # The robot tracks the goal perfectly: its states are the node's own spline samples.
        sampler = TrajectorySampler(rec.joint_names)
        q0 = np.asarray(rec.q[0], dtype=float)
        sampler.set(JointTrajectoryData(rec.joint_names, motion_start_ns * 1e-9, np.asarray(rec.t_s, dtype=float),
                                        rec.q, rec.qd, rec.qdd), start_ns * 1e-9, (q0, None, None))

        def state(ts_s: float):
            s = sampler.sample(ts_s)
            return s.q_rad, s.qd_rad_s
        end_s = rec.start_delay_s + float(rec.t_s[-1]) + rec.tail_s
    elif rec.states is not None:
        def state(ts_s: float):
            return rec.states(ts_s - start_ns * 1e-9)
        end_s = rec.states_duration_s
    else:
        raise SynthBagError('a recording needs a planned motion (t_s, q, qd, qdd) or a states function')
    if not rec.state_rate_hz > 0:
        raise SynthBagError(f'joint_states rate must be > 0 Hz, got {rec.state_rate_hz}')
    period_ns = 1e9 / rec.state_rate_hz
    k = 0
    while True:
        log_ns = start_ns + _ns(rec.state_offset_s) + round(k * period_ns)
        k += 1
        rel = (log_ns - start_ns) * 1e-9
        if rel > end_s:
            break
        if any(a <= rel < b for a, b in rec.gaps_s):
            continue
        st_ns = log_ns - _ns(rec.state_latency_s)
        q, qd, *effort = state(st_ns * 1e-9)
        out.append((log_ns, 'joint_states', 'sensor_msgs/msg/JointState', t['sensor_msgs/msg/JointState'](
            header=Header(stamp=stamp(st_ns), frame_id=''), name=names_list,
            position=np.array(q, dtype=np.float64), velocity=np.array(qd, dtype=np.float64),
            effort=np.array(effort[0], dtype=np.float64) if effort else empty)))
    if rec.wrench is not None:
        w_end = (rec.start_delay_s + float(rec.t_s[-1])) if rec.t_s is not None else end_s
        w_start = rec.start_delay_s if rec.t_s is not None else 0.0
        wp = 1e9 / rec.wrench_rate_hz
        k = 0
        while (rel_ns := _ns(w_start) + round(k * wp)) <= _ns(w_end):
            k += 1
            log_ns = start_ns + rel_ns + 500_000  # a sensor on its own clock, not in step with the states
            f, m = rec.wrench(rel_ns * 1e-9)
            V = t['geometry_msgs/msg/Vector3']
            msg = t['geometry_msgs/msg/WrenchStamped'](
                header=Header(stamp=stamp(log_ns - 200_000), frame_id=rec.wrench_frame),
                wrench=t['geometry_msgs/msg/Wrench'](force=V(x=float(f[0]), y=float(f[1]), z=float(f[2])),
                                                     torque=V(x=float(m[0]), y=float(m[1]), z=float(m[2]))))
            out.append((log_ns, 'tool_wrench', 'geometry_msgs/msg/WrenchStamped', msg))
    out.sort(key=lambda m: m[0])  # stable: equal times keep their order
    # Connections in this order whatever the messages' order: the bags' bytes stay as they were.
    order = {key: k for k, key in enumerate(('joint_trajectory', 'joint_states', 'tool_wrench'))}
    types = {key: typ for _, key, typ, _ in out}
    connections = [(names[key], types[key]) for key in sorted(types, key=order.__getitem__)]
    messages = ((names[key], typ, log_ns, ts.serialize_cdr(msg, typ)) for log_ns, key, typ, msg in out)
    return write_bag(target, messages, storage, custom=custom, connections=connections)
