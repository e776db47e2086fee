"""A serial chain read from a URDF with xml.etree alone: the plain-numpy input of the oracles."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING
import xml.etree.ElementTree as ET

import numpy as np

from rv12l_dynamics.errors import ModelError
from rv12l_dynamics.robot.urdf import inertial_numbers, numbers, origin_numbers, read_urdf, unit_axis

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rv12l_dynamics.robot.payload import Payload

STANDARD_GRAVITY_M_S2 = (0.0, 0.0, -9.80665)
"""Gravity in the base frame, m/s^2 (the same default as RobotModel)."""

_MOVING = {'revolute': 'revolute', 'continuous': 'revolute', 'prismatic': 'prismatic'}


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF rpy (fixed-axis roll, pitch, yaw, rad) as a rotation: R = Rz(y) Ry(p) Rx(r)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def homogeneous(rotation: np.ndarray, translation: Sequence[float]) -> np.ndarray:
    """4x4 transform from a 3x3 rotation and a translation (m)."""
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


@dataclass(frozen=True)
class ChainJoint:
    """One moving joint and the rigid body it carries (the link lumped with its fixed children).

    Attributes:
        name: URDF joint name.
        kind: 'revolute' (q in rad) or 'prismatic' (q in m).
        origin: 4x4 placement of this joint's frame in the previous joint's frame (or the
            base link's frame for the first joint) at q = 0; lengths in m.
        axis: unit joint axis in this joint's frame.
        mass_kg: lumped link mass, kg.
        com_m: lumped centre of mass in this joint's frame, m.
        inertia_kgm2: lumped 3x3 inertia about the centre of mass, this joint's axes, kg m^2.
        lower, upper: position limits (rad or m); velocity (rad/s or m/s); effort (N m or N).
    """

    name: str
    kind: str
    origin: np.ndarray
    axis: np.ndarray
    mass_kg: float
    com_m: np.ndarray
    inertia_kgm2: np.ndarray
    lower: float
    upper: float
    velocity: float
    effort: float

    @property
    def pseudo_inertia(self) -> np.ndarray:
        """The 4x4 pseudo-inertia J = integral of [r 1]^T [r 1] dm in this joint's frame (eq. 1)."""
        m, c = self.mass_kg, self.com_m
        inertia_origin = self.inertia_kgm2 + m * (c @ c * np.eye(3) - np.outer(c, c))
        j = np.empty((4, 4))
        # integral of r r^T dm = tr(I_o)/2 * 1 - I_o, the second moment of the mass.
        j[:3, :3] = 0.5 * np.trace(inertia_origin) * np.eye(3) - inertia_origin
        j[:3, 3] = j[3, :3] = m * c
        j[3, 3] = m
        return j


@dataclass(frozen=True)
class Chain:
    """The moving joints from a base link to a tool link, in order, with gravity in base axes.

    Attributes:
        base_link, tool_link: URDF link names.
        joints: the moving joints, base to tool.
        tool_placement: 4x4 placement of the tool frame in the last joint's frame (m).
        gravity_m_s2: gravity in the base frame, m/s^2.
    """

    base_link: str
    tool_link: str
    joints: tuple[ChainJoint, ...]
    tool_placement: np.ndarray
    gravity_m_s2: np.ndarray

    @property
    def n(self) -> int:
        """Number of moving joints."""
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.joints])

    def with_payload(self, payload: Payload) -> Chain:
        """The chain with a payload (mass, COM in tool frame, inertia in tool axes) on the last link."""
        if payload.is_empty:
            return self
        last = self.joints[-1]
        rot, pos = self.tool_placement[:3, :3], self.tool_placement[:3, 3]
        body = (payload.mass_kg, pos + rot @ np.asarray(payload.com_m),
                rot @ payload.inertia_matrix @ rot.T)
        mass, com, inertia = lump([(last.mass_kg, last.com_m, last.inertia_kgm2), body])
        joints = (*self.joints[:-1], replace(last, mass_kg=mass, com_m=com, inertia_kgm2=inertia))
        return replace(self, joints=joints)


def lump(bodies: Sequence[tuple[float, np.ndarray, np.ndarray]]) -> tuple[float, np.ndarray, np.ndarray]:
    """Combine rigid bodies (mass kg, COM m, inertia about COM kg m^2, one frame) into one."""
    mass = float(sum(b[0] for b in bodies))
    if mass == 0.0:
        return 0.0, np.zeros(3), sum((b[2] for b in bodies), np.zeros((3, 3)))
    com = sum(b[0] * b[1] for b in bodies) / mass
    inertia = np.zeros((3, 3))
    for m, c, i in bodies:
        d = c - com  # parallel-axis shift from each body's COM to the common COM
        inertia += i + m * (d @ d * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


def _limit(limit: ET.Element | None, attr: str, default: float, where: str) -> float:
    """One <limit> attribute (URDF: lower/upper default 0), or `default` when absent."""
    if limit is None or attr not in limit.attrib:
        return default
    return float(numbers(limit, attr, None, 1, where)[0])


def _origin(element: ET.Element, where: str) -> np.ndarray:
    xyz, rpy = origin_numbers(element, where)
    return homogeneous(rpy_matrix(rpy), xyz)


def _inertial(link: ET.Element) -> tuple[float, np.ndarray, np.ndarray]:
    """A link's inertial in its own frame: mass kg, COM m, inertia about the COM kg m^2."""
    inertial = link.find('inertial')
    if inertial is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    mass, com, rpy, local = inertial_numbers(inertial, f'link {link.get("name")!r}')
    rot = rpy_matrix(rpy)
    # The inertial origin's rpy gives the axes the tensor is written in.
    return mass, com, rot @ local @ rot.T


def load_chain(urdf: str | Path, base_link: str = 'base_link', tool_link: str = 'tool0',
               payload: Payload | None = None,
               gravity_m_s2: Sequence[float] = STANDARD_GRAVITY_M_S2) -> Chain:
    """Read the serial chain from `base_link` to `tool_link` of a URDF (a path or the XML).

    Fixed joints on the path are folded into the next joint origin or the tool placement.
    Every link hanging off the chain (through fixed joints, or through joints off the chain,
    which are locked at zero as RobotModel locks them) is lumped into its moving ancestor.
    What hangs below the base link's parent side does not move and is left out.

    Raises:
        ModelError: unreadable URDF, unknown links, no path, or an unsupported joint type.
    """
    _, root = read_urdf(urdf)
    links = {link.get('name'): link for link in root.findall('link')}
    joints = root.findall('joint')
    parent_joint: dict[str, ET.Element] = {}
    children: dict[str, list[ET.Element]] = {}
    for joint in joints:  # read_urdf checked that they make a tree of the URDF's links
        parent_name, child_name = joint.find('parent').get('link'), joint.find('child').get('link')
        parent_joint[child_name] = joint
        children.setdefault(parent_name, []).append(joint)
    for link, role in ((base_link, 'base'), (tool_link, 'tool')):
        if link not in links:
            raise ModelError(f'{role} link {link!r} is not in the URDF (links: {", ".join(sorted(links))})')

    path: list[ET.Element] = []  # joints from the base link down to the tool link
    link = tool_link
    while link != base_link:
        if link not in parent_joint:
            raise ModelError(f'tool link {tool_link!r} is not below base link {base_link!r} in the URDF')
        path.append(parent_joint[link])
        link = path[-1].find('parent').get('link')
    path.reverse()
    on_path = {id(j) for j in path}

    chain_joints: list[dict] = []
    placement = np.eye(4)  # of the current link in the last moving joint's frame (or the base's)
    for joint in path:
        name, kind = joint.get('name'), joint.get('type')
        origin = placement @ _origin(joint, f'joint {name!r}')
        if kind == 'fixed':
            placement = origin
        elif kind in _MOVING:
            joint_axis = unit_axis(joint, f'joint {name!r}')
            limit, where = joint.find('limit'), f'joint {name!r} limit'
            unbounded = kind == 'continuous'
            chain_joints.append(dict(
                name=name, kind=_MOVING[kind], origin=origin, axis=joint_axis,
                lower=-np.inf if unbounded else _limit(limit, 'lower', 0.0, where),
                upper=np.inf if unbounded else _limit(limit, 'upper', 0.0, where),
                velocity=_limit(limit, 'velocity', np.inf, where),
                effort=_limit(limit, 'effort', np.inf, where),
                link=joint.find('child').get('link')))
            placement = np.eye(4)
        else:
            raise ModelError(f'joint {name!r} on the chain is a {kind} joint; only revolute, continuous, '
                             'prismatic and fixed joints are supported')
    if not chain_joints:
        raise ModelError(f'no moving joint between {base_link!r} and {tool_link!r}')

    # Lump every link rigidly attached (at q_off = 0) to each moving joint's child link. The
    # walk from a moving link stops only at the next moving joint of the chain.
    result = []
    for spec in chain_joints:
        bodies = []
        stack = [(spec.pop('link'), np.eye(4))]
        while stack:
            link_name, where = stack.pop()
            mass, com, inertia = _inertial(links[link_name])
            rot = where[:3, :3]
            bodies.append((mass, where[:3, :3] @ com + where[:3, 3], rot @ inertia @ rot.T))
            for joint in children.get(link_name, []):
                if id(joint) in on_path and joint.get('type') in _MOVING:
                    continue
                stack.append((joint.find('child').get('link'),
                              where @ _origin(joint, f'joint {joint.get("name")!r}')))
        mass, com, inertia = lump(bodies)
        result.append(ChainJoint(mass_kg=mass, com_m=com, inertia_kgm2=inertia, **spec))
    gravity = np.asarray(gravity_m_s2, dtype=float)
    if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
        raise ModelError(f'gravity must be 3 finite numbers (m/s^2), got {gravity_m_s2!r}')
    chain = Chain(base_link=base_link, tool_link=tool_link, joints=tuple(result),
                  tool_placement=placement, gravity_m_s2=gravity)
    return chain if payload is None else chain.with_payload(payload)


