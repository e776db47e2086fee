"""The robot model: a URDF chain from a base link to a tool link, with its payload and limits."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import sys
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from rv12l_dynamics.errors import InputError, ModelError
from rv12l_dynamics.robot.payload import DEFAULT_TORCH, Payload
from rv12l_dynamics.robot.urdf import read_urdf, urdf_label

if TYPE_CHECKING:
    from collections.abc import Sequence

STANDARD_GRAVITY_M_S2 = (0.0, 0.0, -9.80665)
"""Gravity in the base frame, m/s^2 (base z up)."""


def default_urdf_path() -> Path:
    """The bundled RV12L URDF (config/rv12l.urdf), installed or in the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory('rv12l_dynamics'))
        if (share / 'config' / 'rv12l.urdf').is_file():
            return share / 'config' / 'rv12l.urdf'
    except Exception:  # noqa: BLE001 - not installed the ROS way: fall back to the package data
        pass
    # pip puts setup.py's data_files under the environment's prefix.
    bundled = Path(sys.prefix) / 'share' / 'rv12l_dynamics' / 'config' / 'rv12l.urdf'
    if bundled.is_file():
        return bundled
    source_tree = Path(__file__).resolve().parents[2] / 'config' / 'rv12l.urdf'
    if source_tree.is_file():
        return source_tree
    raise ModelError('the bundled RV12L URDF was not found; pass a URDF path explicitly')


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits in model joint order.

    Attributes:
        lower_rad, upper_rad: Position limits, rad.
        velocity_rad_s: Speed limits, rad/s.
        effort_nm: Effort limits, N m.
    """

    lower_rad: np.ndarray
    upper_rad: np.ndarray
    velocity_rad_s: np.ndarray
    effort_nm: np.ndarray


class RobotModel:
    """A serial chain of a URDF, from `base_link` to `tool_link`, with a payload on the tool.

    Joints off the chain (a positioner, a second arm, gripper fingers) are locked at zero,
    so that any URDF of a cell loads the same way. Joints are identified by name.

    The Pinocchio model (`pin_model`) is immutable once built; each consumer makes its own
    `pin.Data` scratch space from it (see `new_data`).
    """

    def __init__(self, urdf: str | Path, base_link: str = 'base_link', tool_link: str = 'tool0',
                 payload: Payload = DEFAULT_TORCH,
                 gravity_m_s2: Sequence[float] = STANDARD_GRAVITY_M_S2) -> None:
        self.urdf_xml, root = read_urdf(urdf)
        label = urdf_label(urdf, root)
        self.base_link = base_link
        self.tool_link = tool_link
        try:
            full = pin.buildModelFromXML(self.urdf_xml)
        except (RuntimeError, ValueError) as err:
            raise ModelError(f'URDF {label} cannot be loaded: {err}') from err
        _check_mass_kept(full, root, label)
        self._bare = self._reduce_to_chain(full, base_link, tool_link)
        for jid in range(1, self._bare.njoints):
            joint = self._bare.joints[jid]
            if joint.nq != 1 or joint.nv != 1:
                raise ModelError(
                    f'joint {self._bare.names[jid]!r} is a {joint.shortname()} joint; only '
                    'revolute and prismatic joints with limits are supported (give continuous '
                    'joints a revolute type and limits)')
        self.base_frame_id = self._bare.getFrameId(base_link)
        self.tool_frame_id = self._bare.getFrameId(tool_link)
        self.joint_names: tuple[str, ...] = tuple(self._bare.names[1:])
        self.payload = payload
        # (Coulomb N m, viscous N m s/rad) per joint of an identified model (robot.friction), or None
        self.friction: tuple[np.ndarray, np.ndarray] | None = None
        self.gravity_base_m_s2 = _finite_vector('gravity', gravity_m_s2, 3)
        self.pin_model = self._build_dynamic_model(payload, self.gravity_base_m_s2)
        m = self.pin_model
        self.limits = JointLimits(
            lower_rad=np.array(m.lowerPositionLimit, dtype=float),
            upper_rad=np.array(m.upperPositionLimit, dtype=float),
            velocity_rad_s=np.array(m.velocityLimit, dtype=float),
            effort_nm=np.array(m.effortLimit, dtype=float),
        )

    @classmethod
    def default(cls, payload: Payload = DEFAULT_TORCH) -> RobotModel:
        """The bundled RV12L with the 12 kg torch (or the given payload)."""
        return cls(default_urdf_path(), payload=payload)

    @staticmethod
    def _reduce_to_chain(full: pin.Model, base_link: str, tool_link: str) -> pin.Model:
        for link, role in ((base_link, 'base'), (tool_link, 'tool')):
            if not full.existFrame(link):
                known = sorted({f.name for f in full.frames if f.type == pin.FrameType.BODY})
                raise ModelError(f'{role} link {link!r} is not in the URDF (links: {", ".join(known)})')

        # Walk the link tree (frames, so fixed joints count) from the tool up to the base:
        # the base must be an ancestor of the tool, not merely share a moving parent.
        base_id = full.getFrameId(base_link)
        fid, chain_joints = full.getFrameId(tool_link), []
        while fid != base_id:
            frame = full.frames[fid]
            if frame.type == pin.FrameType.JOINT:
                chain_joints.append(frame.parentJoint)
            if fid == 0:
                raise ModelError(f'tool link {tool_link!r} is not below base link {base_link!r} in the URDF')
            fid = frame.parentFrame
        chain = set(chain_joints)
        if not chain:
            raise ModelError(f'no moving joint between {base_link!r} and {tool_link!r}')
        locked = [jid for jid in range(1, full.njoints) if jid not in chain]
        if not locked:
            return full
        return pin.buildReducedModel(full, locked, pin.neutral(full))

    def _build_dynamic_model(self, payload: Payload, gravity_base: np.ndarray) -> pin.Model:
        model = pin.Model(self._bare)
        data = model.createData()
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        # Gravity is given in the base frame; Pinocchio wants it in the world (root) frame.
        rot_world_base = data.oMf[self.base_frame_id].rotation
        model.gravity = pin.Motion(np.concatenate([rot_world_base @ gravity_base, np.zeros(3)]))
        if not payload.is_empty:
            tool = model.frames[self.tool_frame_id]
            body = pin.Inertia(payload.mass_kg, np.array(payload.com_m), payload.inertia_matrix)
            model.inertias[tool.parentJoint] = model.inertias[tool.parentJoint] + tool.placement.act(body)
        return model

    def with_payload(self, payload: Payload) -> RobotModel:
        """The same robot carrying another payload (a torch change)."""
        clone = object.__new__(RobotModel)
        clone.__dict__.update(self.__dict__)
        clone.payload = payload
        clone.pin_model = self._build_dynamic_model(payload, self.gravity_base_m_s2)
        return clone

    def with_link_parameters(self, parameters: Sequence[float] | np.ndarray) -> RobotModel:
        """The same chain with other link inertias (an identified model): the 10 standard
        parameters of each joint's link (pin.Inertia.toDynamicParameters: kg, kg m, kg m^2
        about the joint frame origin), in joint order; the payload is added on top as usual."""
        params = np.asarray(parameters, dtype=float)
        if params.shape != (10 * self.nq,) or not np.all(np.isfinite(params)):
            raise ModelError(f'link parameters must be {10 * self.nq} finite numbers (10 per joint), '
                             f'got shape {params.shape}')
        clone = object.__new__(RobotModel)
        clone.__dict__.update(self.__dict__)
        clone._bare = pin.Model(self._bare)
        for j in range(1, clone._bare.njoints):
            clone._bare.inertias[j] = pin.Inertia.FromDynamicParameters(params[10 * (j - 1):10 * j])
        clone.pin_model = clone._build_dynamic_model(self.payload, self.gravity_base_m_s2)
        return clone

    @property
    def nq(self) -> int:
        """Number of joints of the chain."""
        return len(self.joint_names)

    def new_data(self) -> pin.Data:
        """Fresh Pinocchio scratch space for this model: make one per user, reuse it."""
        return self.pin_model.createData()

    def joint_vector(self, name: str, values: Sequence[float] | np.ndarray) -> np.ndarray:
        """Check a joint-space vector (length nq, finite) and return it as float array."""
        arr = np.asarray(values, dtype=float)
        if arr.shape != (self.nq,):
            raise InputError(f'{name} must have {self.nq} values (one per joint '
                             f'{", ".join(self.joint_names)}), got shape {arr.shape}')
        bad = ~np.isfinite(arr)
        if bad.any():
            names = [self.joint_names[i] for i in np.flatnonzero(bad)]
            raise InputError(f'{name} is not finite for {", ".join(names)}')
        return arr

    def index_of(self, names: Sequence[str]) -> np.ndarray:
        """Positions in `names` (a message's joint list) of this model's joints, in model order.

        Extra names (a positioner's joints) are ignored; a missing or duplicated model joint
        is an InputError.
        """
        where: dict[str, int] = {}
        for i, name in enumerate(names):
            if name in where and name in self.joint_names:
                raise InputError(f'joint {name!r} appears twice')
            where.setdefault(name, i)
        missing = [n for n in self.joint_names if n not in where]
        if missing:
            raise InputError(f'joints missing: {", ".join(missing)}')
        return np.array([where[n] for n in self.joint_names], dtype=int)

    def frame_id(self, name: str) -> int:
        """Pinocchio frame id of a link or frame name, or ModelError."""
        if not self.pin_model.existFrame(name):
            raise ModelError(f'frame {name!r} is not in the model')
        return self.pin_model.getFrameId(name)


def _check_mass_kept(full: pin.Model, root, label: str) -> None:
    """Refuse a model into which urdfdom did not take every link's mass: it drops an
    <inertial> it cannot read (saying so on stderr only), whatever urdf.check_urdf let pass."""
    written = sum(float(m) for m in (e.get('value') for e in root.iterfind('link/inertial/mass')) if m)
    kept = sum(inertia.mass for inertia in full.inertias)
    if not np.isclose(kept, written, rtol=1e-9, atol=1e-12):
        raise ModelError(f'URDF {label}: its links weigh {written:g} kg, the model built from it '
                         f'{kept:g} kg (an <inertial> that urdfdom could not read)')


def _finite_vector(name: str, values: Sequence[float] | np.ndarray, n: int) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise InputError(f'{name} must be {n} finite numbers, got {values!r}')
    return arr
