"""Hand poses typed on the command line: the paper's X Y Z A O T, or a position and a quaternion."""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.errors import InputError

if TYPE_CHECKING:
    from collections.abc import Sequence

AOT_METAVAR = ('X', 'Y', 'Z', 'A', 'O', 'T')
QUAT_METAVAR = ('X', 'Y', 'Z', 'QX', 'QY', 'QZ', 'QW')
AOT_HELP = 'position X Y Z (m) and the paper\'s orientation angles A O T (deg), R = Rz(A) Ry(O) Rx(T)'


def add_pose_options(group, required: bool = False) -> None:
    """--pose X Y Z A O T | --quat X Y Z QX QY QZ QW, mutually exclusive."""
    ex = group.add_mutually_exclusive_group(required=required)
    ex.add_argument('--pose', type=float, nargs=6, metavar=AOT_METAVAR,
                    help=f'hand (tool0) pose relative to the base: {AOT_HELP}')
    ex.add_argument('--quat', type=float, nargs=7, metavar=QUAT_METAVAR,
                    help='hand pose as position X Y Z (m) and unit quaternion QX QY QZ QW (ROS order, '
                         'normalised here)')


def pose_of_args(args: argparse.Namespace, radians: bool = False) -> np.ndarray | None:
    """The 4x4 pose of --pose / --quat (None when neither was given)."""
    from rv12l_dynamics.robot.rotations import pose_matrix, quat_to_matrix

    if getattr(args, 'pose', None) is not None:
        return xyz_aot_pose('--pose', args.pose, radians)
    if getattr(args, 'quat', None) is not None:
        _finite('--quat', args.quat)
        return pose_matrix(args.quat[:3], quat_to_matrix(args.quat[3:]))
    return None


def xyz_aot_pose(name: str, values: Sequence[float], radians: bool = False) -> np.ndarray:
    """4x4 pose of six typed numbers X Y Z (m) A O T (deg, or rad when `radians`)."""
    from rv12l_dynamics.robot.rotations import aot_to_matrix, pose_matrix

    _finite(name, values)
    if len(values) != 6:
        raise InputError(f'{name} needs 6 values (X Y Z in m, A O T in deg), got {len(values)}')
    a, o, t = (v if radians else math.radians(v) for v in values[3:])
    return pose_matrix(values[:3], aot_to_matrix(a, o, t))


def describe_pose(pose: np.ndarray) -> str:
    """'p = (x, y, z) m, A O T = (a, o, t) deg' of a 4x4 pose."""
    from rv12l_dynamics.robot.rotations import matrix_to_aot_deg

    p, aot = pose[:3, 3], matrix_to_aot_deg(pose[:3, :3])
    return (f'p = ({p[0]:g}, {p[1]:g}, {p[2]:g}) m, A O T = '
            f'({aot[0]:.6g}, {aot[1]:.6g}, {aot[2]:.6g}) deg')


def pose_record(pose: np.ndarray) -> dict:
    """A 4x4 pose as JSON: position (m), A O T (rad) and the ROS quaternion (x, y, z, w)."""
    from rv12l_dynamics.robot.rotations import matrix_to_aot, matrix_to_quat

    return {'position_m': pose[:3, 3].tolist(), 'aot_rad': matrix_to_aot(pose[:3, :3]).tolist(),
            'quat_xyzw': matrix_to_quat(pose[:3, :3]).tolist()}


def reexpressed_note(typed_aot: Sequence[float], pose: np.ndarray, radians: bool = False) -> str | None:
    """Why the A O T printed differ from the typed ones, when they do: the same rotation has two
    A O T triples, and the one printed is the one with O in [-90, 90] deg."""
    from rv12l_dynamics.robot.rotations import matrix_to_aot_deg

    typed = np.asarray(typed_aot, dtype=float)
    typed = typed if not radians else np.degrees(typed)
    shown = matrix_to_aot_deg(pose[:3, :3])
    if np.all(np.abs((typed - shown + 180.0) % 360.0 - 180.0) < 1e-6):
        return None
    return (f'note: A O T ({", ".join(f"{v:g}" for v in typed)}) deg is the same orientation as '
            f'({", ".join(f"{v:.6g}" for v in shown)}) deg, printed with O within [-90, 90] deg')


def _finite(name: str, values: Sequence[float]) -> None:
    if not all(math.isfinite(v) for v in values):
        raise InputError(f'{name} values must be finite numbers, got {" ".join(f"{v:g}" for v in values)}')
