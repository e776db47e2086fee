"""Writing a planned joint trajectory to a ROS 2 bag (rosbags, no ROS install needed)."""

from __future__ import annotations

import os
from pathlib import Path
import shutil
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.errors import Rv12lError

if TYPE_CHECKING:
    from collections.abc import Sequence

MSGTYPE = 'trajectory_msgs/msg/JointTrajectory'


class BagError(Rv12lError):
    """A bag that cannot be written (path taken, unknown storage, I/O failure)."""


def write_joint_trajectory_bag(joint_names: Sequence[str], t_s: np.ndarray, q: np.ndarray, qd: np.ndarray,
                               qdd: np.ndarray, path: str | Path, storage: str = 'sqlite3',
                               topic: str = 'joint_trajectory') -> Path:
    """Write one JointTrajectory message (positions rad, velocities rad/s, accelerations
    rad/s^2, time_from_start) on `topic`, stamped 0, to a new bag directory at `path`.

    The bag is written under a temporary name beside `path` and renamed when complete, so a
    failed write never leaves a complete-looking bag.

    Raises:
        BagError: `path` exists, `storage` is not 'sqlite3' or 'mcap', or writing fails.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    plugins = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}
    if storage not in plugins:
        raise BagError(f'bag storage must be one of {sorted(plugins)}, got {storage!r}')
    if path.exists():
        raise BagError(f'bag path already exists: {path}')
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
    tmp = path.with_name(f'.{path.name}.partial-{os.getpid()}')
    try:
        with Writer(tmp, version=9, storage_plugin=plugins[storage]) as writer:
            conn = writer.add_connection(topic, MSGTYPE, typestore=ts)
            writer.write(conn, 0, ts.serialize_cdr(msg, MSGTYPE))
        os.rename(tmp, path)
    except Exception as err:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(err, Rv12lError):
            raise
        raise BagError(f'cannot write bag {path}: {err}') from err
    return path
