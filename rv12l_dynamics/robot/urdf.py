"""Reading a URDF from a file path or from the XML itself (the ROS robot_description way).

Plain xml.etree, no Pinocchio: shared by model.py and by the Pinocchio-free oracles (chain.py).
Every number the robot's dynamics rest on is checked here, before urdfdom sees the text:
urdfdom drops an <inertial> it cannot read (printing to stderr) and loads the robot without
that link's mass, and takes a negative mass or a non-physical inertia as given.
"""

from __future__ import annotations

from pathlib import Path
import re
import xml.etree.ElementTree as ET

import numpy as np

from rv12l_dynamics.errors import ModelError
from rv12l_dynamics.textfile import read_text

_NUMBER = re.compile(r'[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?')
"""A decimal number as urdfdom reads one: no units, no `nan`/`inf`, no `1_000` (float() takes those)."""

INERTIA_TOLERANCE = 1e-3
"""How far, as a fraction of the trace, principal moments (kg m^2) may break positivity or the
triangle inequality: rounding of a thin plate's moments, not a body that cannot exist."""

INERTIA_KEYS = ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz')


def read_urdf(source: str | Path) -> tuple[str, ET.Element]:
    """The URDF's XML text and its parsed <robot> root, from a path or the XML itself.

    Raises:
        ModelError: the file is missing or unreadable, the text is not a URDF, or a number
            in it is unreadable or not physical (see check_urdf).
    """
    if isinstance(source, str) and source.lstrip().startswith('<'):
        xml = source
    else:
        path = Path(source)
        try:
            xml = read_text(path)
        except FileNotFoundError as err:
            raise ModelError(f'URDF file not found: {path}') from err
        except OSError as err:
            raise ModelError(f'URDF file cannot be read: {path}: {err.strerror}') from err
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as err:
        raise ModelError(f'URDF does not parse as XML: {err}') from err
    if root.tag != 'robot':
        raise ModelError(f'URDF root element must be <robot>, got <{root.tag}>')
    check_urdf(root, urdf_label(source, root))
    return xml, root


def urdf_label(source: str | Path, root: ET.Element) -> str:
    """How messages name a URDF: its path, or its robot name when it was given as XML text."""
    if isinstance(source, str) and source.lstrip().startswith('<'):
        return f'of robot {root.get("name")!r} (given as XML)'
    return str(source)


def numbers(element: ET.Element | None, attr: str, default: str | None, count: int, where: str) -> np.ndarray:
    """`count` finite numbers of an attribute (`default` when it or the element is absent).

    Raises:
        ModelError: the attribute is required (default None) and absent, or it does not hold
            exactly `count` finite decimal numbers; the message starts with `where`.
    """
    text = None if element is None else element.get(attr)
    if text is None:
        if default is None:
            tag = 'an element' if element is None else f'<{element.tag}>'
            raise ModelError(f'{where}: {tag} has no {attr}')
        text = default
    tokens = text.split()
    shown = f'<{element.tag} {attr}="{text}">' if element is not None else f'{attr}="{text}"'
    what = 'a number' if count == 1 else f'{count} numbers'
    if len(tokens) != count or not all(_NUMBER.fullmatch(t) for t in tokens):
        raise ModelError(f'{where}: {shown} is not {what}')
    if count == 1 and text != tokens[0]:
        # urdfdom reads a vector's numbers between spaces, but a lone number only bare.
        raise ModelError(f'{where}: {shown} has spaces around the number, which urdfdom does not read')
    values = np.array([float(t) for t in tokens])
    if not np.all(np.isfinite(values)):
        raise ModelError(f'{where}: {shown} is not finite')
    return values


def check_urdf(root: ET.Element, label: str) -> None:
    """Refuse a URDF whose links or joints would load with a wrong or missing number.

    Names: each link and joint has its own. Links: an <inertial> (none is fine: a massless
    frame) has a finite mass > 0 kg, a finite origin and an inertia tensor that a body can have
    (principal moments >= 0 and each at most the sum of the other two, within
    INERTIA_TOLERANCE; zero moments, a point mass, are allowed). Joints: a parent and a child
    link of the URDF, making one tree (one parent per link, one root, no loop); a finite
    origin; a non-zero axis (Pinocchio, KDL and MoveIt normalise it, so its length does not
    matter); and for revolute and prismatic joints a <limit> with lower < upper (both default
    to 0), effort > 0 (N m or N) and velocity > 0 (rad/s or m/s). Joints off the chain are
    checked too: a broken number is a mistake wherever it is, and urdfdom refuses or drops it
    the same.

    Raises:
        ModelError: `URDF <label>: link|joint '<name>': <the problem>`, one line.
    """
    for tag in ('link', 'joint'):
        names = [element.get('name') for element in root.findall(tag)]
        twice = sorted({n for n in names if names.count(n) > 1}, key=str)
        if twice or None in names:
            problem = f'two {tag}s are named {twice[0]!r}' if twice else f'a <{tag}> has no name'
            raise ModelError(f'URDF {label}: {problem}')
    links = {link.get('name') for link in root.findall('link')}
    if not links:
        raise ModelError(f'URDF {label}: has no <link>')
    for link in root.findall('link'):
        inertial = link.find('inertial')
        if inertial is not None:
            inertial_numbers(inertial, f'URDF {label}: link {link.get("name")!r}')
    parent_of: dict[str, str] = {}  # child link -> parent link
    for joint in root.findall('joint'):
        where = f'URDF {label}: joint {joint.get("name")!r}'
        kind = joint.get('type')
        if kind not in JOINT_TYPES:
            raise ModelError(f'{where}: type="{kind}" is none of {", ".join(JOINT_TYPES)}')
        for role in ('parent', 'child'):
            element = joint.find(role)
            link = None if element is None else element.get('link')
            if link not in links:
                raise ModelError(f'{where}: <{role} link="{link}"> is no link of the URDF' if link
                                 else f'{where}: has no <{role} link=...>')
        child = joint.find('child').get('link')
        if child in parent_of:
            raise ModelError(f'{where}: link {child!r} has a second parent joint (a URDF is a tree)')
        parent_of[child] = joint.find('parent').get('link')
        origin_numbers(joint, where)
        if kind in ('revolute', 'continuous', 'prismatic'):
            unit_axis(joint, where)
        _check_limit(joint, kind, where)
    roots = [link.get('name') for link in root.findall('link') if link.get('name') not in parent_of]
    if len(roots) > 1:
        raise ModelError(f'URDF {label}: links {", ".join(map(repr, roots))} have no parent joint: '
                         'a URDF is one tree, with one root link')
    for link in parent_of:
        seen = {link}
        while link in parent_of:
            link = parent_of[link]
            if link in seen:  # urdfdom would load the tree below the root and drop the loop
                raise ModelError(f'URDF {label}: link {link!r} is its own ancestor: the joints make a loop')
            seen.add(link)


JOINT_TYPES = ('revolute', 'continuous', 'prismatic', 'fixed', 'floating', 'planar')


def _check_limit(joint: ET.Element, kind: str, where: str) -> None:
    limit = joint.find('limit')
    if limit is None:
        if kind in ('revolute', 'prismatic'):
            raise ModelError(f'{where}: a {kind} joint needs a <limit lower upper effort velocity>')
        return
    lower, upper = (float(numbers(limit, attr, '0', 1, where)[0]) for attr in ('lower', 'upper'))
    for attr in ('effort', 'velocity'):
        value = float(numbers(limit, attr, None, 1, where)[0])
        if kind != 'fixed' and not value > 0.0:
            raise ModelError(f'{where}: <limit {attr}="{limit.get(attr)}"> must be > 0')
    # urdfdom ignores a continuous joint's lower and upper.
    if kind in ('revolute', 'prismatic') and not lower < upper:
        raise ModelError(f'{where}: <limit lower="{limit.get("lower", "0")}" upper="{limit.get("upper", "0")}"> '
                         'must have lower < upper (both default to 0)')


def origin_numbers(element: ET.Element, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The <origin> of a joint or an inertial: xyz (m) and rpy (rad), zeros when absent."""
    element = element.find('origin')
    return numbers(element, 'xyz', '0 0 0', 3, where), numbers(element, 'rpy', '0 0 0', 3, where)


def unit_axis(joint: ET.Element, where: str) -> np.ndarray:
    """A moving joint's unit axis (URDF default x); a zero axis is a ModelError."""
    element = joint.find('axis')
    xyz = numbers(element, 'xyz', '1 0 0', 3, where)
    norm = float(np.linalg.norm(xyz))
    if norm < 1e-12:
        raise ModelError(f'{where}: <axis xyz="{element.get("xyz")}"> is zero: a joint turns about a direction')
    return xyz / norm


def inertial_numbers(inertial: ET.Element, where: str) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """An <inertial>: mass (kg), origin xyz (m) and rpy (rad), and the 3x3 inertia (kg m^2)
    about the centre of mass in the origin's axes, each checked (see check_urdf)."""
    xyz, rpy = origin_numbers(inertial, where)
    mass_element = inertial.find('mass')
    if mass_element is None:
        raise ModelError(f'{where}: <inertial> has no <mass> (a massless frame has no <inertial>)')
    mass = float(numbers(mass_element, 'value', None, 1, where)[0])
    if mass <= 0.0:
        raise ModelError(f'{where}: <mass value="{mass_element.get("value")}"> must be > 0 kg '
                         '(a massless frame has no <inertial>)')
    element = inertial.find('inertia')
    if element is None:
        raise ModelError(f'{where}: <inertial> has no <inertia>')
    ixx, ixy, ixz, iyy, iyz, izz = (float(numbers(element, k, None, 1, where)[0]) for k in INERTIA_KEYS)
    tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    moments = np.linalg.eigvalsh(tensor)
    tol = INERTIA_TOLERANCE * max(float(np.sum(np.abs(moments))), 1e-300)
    shown = ', '.join(f'{m:.6g}' for m in moments)
    if moments[0] < -tol:
        raise ModelError(f'{where}: <inertia> is not positive definite: a principal moment is negative '
                         f'({shown} kg m^2)')
    # Sorted ascending: the largest against the sum of the other two is the only binding case.
    if moments[2] > moments[0] + moments[1] + tol:
        raise ModelError(f'{where}: <inertia> breaks the triangle inequality: principal moments {shown} '
                         'kg m^2, the largest above the sum of the other two (no body has such)')
    return mass, xyz, rpy, tensor


def chain_joints(root: ET.Element, base_link: str, tool_link: str) -> list[dict]:
    """The joints from `base_link` down to `tool_link`, base first, fixed ones included (they
    place the next joint and the tool): what the dynamics of that chain rest on, beyond the
    links' inertias. Each a dict: name, type, origin xyz (m) and rpy (rad), unit axis (None
    for a fixed joint), limit lower, upper, effort, velocity (None without a <limit>).

    Raises:
        ModelError: a link is not in the URDF, or the tool is not below the base.
    """
    joint_of = {j.find('child').get('link'): j for j in root.findall('joint')}
    links = {link.get('name') for link in root.findall('link')}
    for link, role in ((base_link, 'base'), (tool_link, 'tool')):
        if link not in links:
            raise ModelError(f'{role} link {link!r} is not in the URDF')
    chain, link = [], tool_link
    while link != base_link:
        if link not in joint_of:
            raise ModelError(f'tool link {tool_link!r} is not below base link {base_link!r} in the URDF')
        joint = joint_of[link]
        where = f'joint {joint.get("name")!r}'
        xyz, rpy = origin_numbers(joint, where)
        kind = joint.get('type')
        limit = joint.find('limit')
        chain.append({
            'name': joint.get('name'), 'type': kind, 'xyz': xyz, 'rpy': rpy,
            'axis': None if kind == 'fixed' else unit_axis(joint, where),
            'limit': None if limit is None else np.array(
                [float(numbers(limit, a, '0' if a in ('lower', 'upper') else None, 1, where)[0])
                 for a in ('lower', 'upper', 'effort', 'velocity')])})
        link = joint.find('parent').get('link')
    return chain[::-1]


CHAIN_TOLERANCE = 1e-6
"""How far (relative, and absolute in m, rad, N m, rad/s) two chains' numbers may differ and
still be the same robot: a URDF written again with fewer digits (xacro, a CAD export)."""


def chain_difference(ours: list[dict], theirs: list[dict],
                     labels: tuple[str, str] = ('one', 'the other')) -> str | None:
    """The first difference between two chain_joints() (None: the same robot), in words:
    `joint 'joint_2': origin xyz 0 0 0.45 in <labels[0]>, 0 0 0.4 in <labels[1]>`."""
    def shown(v):
        return 'none' if v is None else ' '.join(f'{x:.6g}' for x in np.atleast_1d(v))

    for a, b in zip(ours, theirs):
        if a['name'] != b['name']:
            return f'joint {a["name"]!r} in {labels[0]} where {labels[1]} has {b["name"]!r}'
        for key, what in (('type', 'type'), ('xyz', 'origin xyz'), ('rpy', 'origin rpy'), ('axis', 'axis'),
                          ('limit', 'limit lower upper effort velocity')):
            x, y = a[key], b[key]
            same = (x is y if x is None or y is None else x == y if isinstance(x, str)
                    else np.allclose(x, y, rtol=CHAIN_TOLERANCE, atol=CHAIN_TOLERANCE))
            if not same:
                x, y = (x, y) if key == 'type' else (shown(x), shown(y))
                return f'joint {a["name"]!r}: {what} {x} in {labels[0]}, {y} in {labels[1]}'
    if len(ours) != len(theirs):
        longer, label = (ours, labels[0]) if len(ours) > len(theirs) else (theirs, labels[1])
        return f'only {label} has joint {longer[min(len(ours), len(theirs))]["name"]!r}'
    return None
