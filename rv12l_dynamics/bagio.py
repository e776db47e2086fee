"""Writing a planned joint trajectory to a ROS 2 bag (rosbags, no ROS install needed)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.outputs import BAG, Target, claim, staged_bag

if TYPE_CHECKING:
    from collections.abc import Sequence

MSGTYPE = 'trajectory_msgs/msg/JointTrajectory'


class BagError(Rv12lError):
    """A bag that cannot be written (path taken, unknown storage, I/O failure)."""


def write_joint_trajectory_bag(joint_names: Sequence[str], t_s: np.ndarray, q: np.ndarray, qd: np.ndarray,
                               qdd: np.ndarray, path: str | Path | Target, storage: str = 'sqlite3',
                               topic: str = 'joint_trajectory', force: bool = False) -> Path:
    """Write one JointTrajectory message (positions rad, velocities rad/s, accelerations
    rad/s^2, time_from_start) on `topic`, stamped 0, to a new bag directory at `path`.

    The bag is written under a temporary name beside `path` and renamed when complete, so a
    failed write never leaves a complete-looking bag; its storage file is NAME_0.db3 (.mcap).
    `path` is checked by outputs.claim (a Target already claimed is taken as is): with force,
    only a bag is replaced.

    Raises:
        BagError: `storage` is not 'sqlite3' or 'mcap'.
        outputs.OutputError: `path` is refused. outputs.WriteFailed: the disk refused the bag.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    plugins = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}
    if storage not in plugins:
        raise BagError(f'bag storage must be one of {sorted(plugins)}, got {storage!r}')
    target = claim(path, BAG, force)
    ts = get_typestore(Stores.ROS2_JAZZY)
    msgs = ts.types
    header = msgs['std_msgs/msg/Header'](stamp=msgs['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id='')
    duration = msgs['builtin_interfaces/msg/Duration']
    point = msgs['trajectory_msgs/msg/JointTrajectoryPoint']
    points = []
    for k, t in enumerate(np.asarray(t_s, dtype=float)):
        ns = int(round(t * 1e9))
        points.append(point(positions=np.asarray(q[k], dtype=np.float64),
                            velocities=np.asarray(qd[k], dtype=np.float64),
                            accelerations=np.asarray(qdd[k], dtype=np.float64),
                            effort=np.empty(0, dtype=np.float64),
                            time_from_start=duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)))
    msg = msgs[MSGTYPE](header=header, joint_names=list(joint_names), points=points)
    with staged_bag(target) as tmp, Writer(tmp, version=9, storage_plugin=plugins[storage]) as writer:
        conn = writer.add_connection(topic, MSGTYPE, typestore=ts)
        writer.write(conn, 0, ts.serialize_cdr(msg, MSGTYPE))
    return target.path
