"""The identified model as a YAML file (`rv12l identify -o MODEL.yaml`).

    rv12l_identified_model: 1
    kind: full (every link and the friction identified) | payload (the payload alone)
    urdf: the URDF whose kinematics were used (null: the bundled RV12L)
    base_link, tool_link, joint_names
    links: per joint, the link it moves as Pinocchio carries it, without the payload: mass_kg,
        com_m (joint frame), inertia_kgm2 (3x3 about the centre of mass), dynamic_parameters
        (the 10 standard parameters, which are what is loaded). A full identification cannot
        tell the torch from the last link: the last link is what was identified less the
        payload the identification was told was mounted (the robot options, by default the
        12 kg torch), so that the same payload gives back what was identified, and another
        torch (a payload.* parameter, --payload-mass) replaces it. Standard parameters that the
        motion cannot separate (joint_1's mass, ...) stay near the model identified from.
    payload: mass_kg, com_m, inertia_kgm2 (about its centre of mass) in the tool frame: the one
        given to a full identification, or the one a payload identification found
    friction: per joint, coulomb_nm, viscous_nm_s_rad (fc tanh(qd / v0) + fv qd, v0 below);
        for kind payload, of the joints that moved (0 for the others: not identified)
    friction_velocity_rad_s, condition_number, base_parameters (name, value, std), sources

A model loads as its links plus its payload (apply): `--model MODEL.yaml` of the commands.
SI units throughout (kg, m, kg m^2, N m, rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rv12l_dynamics.bags.outputs import Kind, claim, first_line_foreign, staged
from rv12l_dynamics.errors import InputError, ModelError
from rv12l_dynamics.identification.parameters import N_INERTIAL
from rv12l_dynamics.robot.friction import FRICTION_VELOCITY_RAD_S
from rv12l_dynamics.robot.payload import Payload
from rv12l_dynamics.textfile import DuplicateKeyError, load_strict_yaml, read_text

HEADER = 'rv12l_identified_model'
VERSION = 1


MODEL_FILE = Kind('model file', first_line_foreign(HEADER, 'a model file of rv12l'), file=True)


class ModelFileError(InputError):
    """A model file that cannot be read."""


@dataclass
class ModelFile:
    """What a model file holds (module docstring), as arrays."""

    kind: str
    urdf: str | None
    base_link: str
    tool_link: str
    joint_names: tuple[str, ...]
    link_parameters: np.ndarray  # (nq * 10,)
    payload: Payload
    coulomb_nm: np.ndarray
    viscous_nm_s_rad: np.ndarray
    condition_number: float | None = None
    path: str = '(document)'


def document(ident, robot, urdf: str | None, sources) -> dict:
    """The YAML document of an Identification of `robot` (the model it was identified with,
    its payload the one that was mounted)."""
    import pinocchio as pin

    from rv12l_dynamics.identification.parameters import link_parameters

    names = list(robot.joint_names)
    doc = {HEADER: VERSION, 'kind': 'payload' if ident.payload is not None else 'full',
           'urdf': urdf, 'base_link': robot.base_link, 'tool_link': robot.tool_link, 'joint_names': names}
    bare = link_parameters(robot.with_payload(Payload.none()).pin_model)
    if ident.payload is None:
        # what the given payload adds to the links (on the tool's link) comes off again
        links, payload = ident.link_parameters - (link_parameters(robot.pin_model) - bare), robot.payload
    else:
        links, payload = bare, ident.payload
    doc['links'] = {}
    for j, name in enumerate(names):
        p = links[j * N_INERTIAL:(j + 1) * N_INERTIAL]
        body = pin.Inertia.FromDynamicParameters(p) if abs(p[0]) > 1e-9 else pin.Inertia.Zero()
        doc['links'][name] = {'mass_kg': float(body.mass), 'com_m': [float(c) for c in body.lever],
                              'inertia_kgm2': np.asarray(body.inertia).tolist(),
                              'dynamic_parameters': [float(v) for v in p]}
    doc['payload'] = {'mass_kg': payload.mass_kg, 'com_m': list(payload.com_m),
                      'inertia_kgm2': np.asarray(payload.inertia_matrix).tolist()}
    doc['friction'] = {n: {'coulomb_nm': float(fc), 'viscous_nm_s_rad': float(fv)}
                       for n, fc, fv in zip(names, ident.coulomb_nm, ident.viscous_nm_s_rad)}
    doc['friction_velocity_rad_s'] = FRICTION_VELOCITY_RAD_S
    doc['condition_number'] = float(ident.condition_number)
    doc['base_parameters'] = [{'name': name, 'value': float(v), 'std': float(s)} for name, v, s in
                              zip(ident.base_labels, ident.least_squares.beta, ident.least_squares.std)]
    doc['sources'] = [str(s) for s in sources]
    return doc


def write(doc: dict, path: str | Path, force: bool = False, inputs=()) -> Path:
    """Write a document (claimed like every output: outputs.claim, staged, renamed in place)."""
    import yaml

    target = claim(path, MODEL_FILE, force, inputs=inputs)
    with staged(target) as tmp:
        Path(tmp).write_text(yaml.safe_dump(doc, sort_keys=False, width=120), encoding='utf-8')
    return target.path


def read(path: str | Path) -> ModelFile:
    """Read and check a model file."""
    import yaml

    path = Path(path)
    try:
        doc = load_strict_yaml(read_text(path))
    except OSError as err:
        raise ModelFileError(f'model file {path}: {err.strerror}') from err
    except DuplicateKeyError as err:
        raise ModelFileError(f'model file {path}: {err}') from err
    except yaml.YAMLError as err:
        raise ModelFileError(f'model file {path} is not YAML: {str(err).splitlines()[0]}') from err
    return from_document(doc, path)


def from_document(doc: Any, path: str | Path = '(document)') -> ModelFile:
    """A model file's contents, checked (read() of a file, or a document() not written)."""
    if not isinstance(doc, dict) or doc.get(HEADER) != VERSION:
        raise ModelFileError(f'model file {path} is not an rv12l identified model (version {VERSION}); '
                             f'write one with rv12l identify -o')
    try:
        names = tuple(str(n) for n in doc['joint_names'])
        friction = doc['friction']
        fc = np.array([float(friction[n]['coulomb_nm']) for n in names])
        fv = np.array([float(friction[n]['viscous_nm_s_rad']) for n in names])
        kind = doc['kind']
        if kind not in ('full', 'payload'):
            raise ValueError(f'kind must be full or payload, not {kind!r}')
        links = np.concatenate([np.asarray(doc['links'][n]['dynamic_parameters'], dtype=float) for n in names])
        if links.shape != (len(names) * N_INERTIAL,):
            raise ValueError('each link needs 10 dynamic_parameters')
        p = doc['payload']
        payload = Payload(mass_kg=float(p['mass_kg']), com_m=tuple(float(c) for c in p['com_m']),
                          inertia_kgm2=np.asarray(p['inertia_kgm2'], dtype=float))
        mf = ModelFile(kind, doc.get('urdf'), str(doc['base_link']), str(doc['tool_link']), names, links,
                       payload, fc, fv, doc.get('condition_number'), str(path))
    except (KeyError, TypeError, ValueError, InputError) as err:
        raise ModelFileError(f'model file {path}: {type(err).__name__} {err}') from err
    if not (np.all(np.isfinite(fc)) and np.all(np.isfinite(fv)) and np.all(np.isfinite(links))):
        raise ModelFileError(f'model file {path}: a value is not finite')
    for name, coulomb, viscous in zip(names, fc, fv):
        for what, value in (('coulomb_nm', coulomb), ('viscous_nm_s_rad', viscous)):
            if value < -FRICTION_TOLERANCE:
                raise ModelFileError(f'model file {path}: friction of {name}: {what} {value:g} is negative '
                                     '(friction opposes the motion; rv12l identify fits it >= 0)')
    return mf


FRICTION_TOLERANCE = 1e-9
"""How far below zero (N m, N m s/rad) a friction coefficient may be: the solver's rounding."""

PSEUDO_INERTIA_TOLERANCE = 1e-6
"""How far below zero a link's pseudo-inertia eigenvalue may be, as a share of its trace (kg m^2):
rounding, not a body that cannot exist."""


def _check_physical(mf: ModelFile, robot) -> None:
    """Every link of `robot` (the file's links carrying the file's payload, which is what was
    identified: the tool's link alone may be lighter than zero less its payload) a body that
    can exist: its pseudo-inertia positive semi-definite (mass >= 0, inertia positive with the
    triangle inequality), as rv12l identify fits them and as a URDF is checked."""
    import pinocchio as pin

    model = robot.pin_model
    for j in range(1, model.njoints):
        pseudo = pin.PseudoInertia.FromInertia(model.inertias[j]).toMatrix()
        ev = np.linalg.eigvalsh(0.5 * (pseudo + pseudo.T))
        if ev[0] < -PSEUDO_INERTIA_TOLERANCE * max(float(np.sum(np.abs(ev))), 1e-300):
            name = mf.joint_names[j - 1]
            mass = model.inertias[j].mass
            what = (f'its mass is {mass:.6g} kg' if mass < 0 else
                    f'its inertia cannot be a body\'s (pseudo-inertia eigenvalues {", ".join(f"{e:.3g}" for e in ev)})')
            carried = (' with the file\'s payload' if not mf.payload.is_empty
                       and model.frames[robot.tool_frame_id].parentJoint == j else '')
            raise ModelFileError(f'model file {mf.path}: the link of {name}{carried} is not physical: {what} '
                                 '(rv12l identify writes physically consistent links; was it edited?)')


LINK_FACTOR = 10.0
"""How many times the URDF's a link's mass (kg) or largest moment of inertia about its joint
(kg m^2) may be in a model file. An identification starts from the URDF and moves the
parameters it can see by tens of percent (a CAD model without cables and motors); ten times is
an edited or broken file, whose torques would be ten times the arm's. The URDF's figure is
taken as at least LINK_FLOOR of the chain's heaviest link, so that a light flange may take a
torch the identification was not told of."""

LINK_FLOOR = 0.1
"""The share of the chain's heaviest link (mass, moment) below which a link's URDF figure is
not taken as its bound's base (see LINK_FACTOR)."""


def check_robot(mf: ModelFile, robot) -> None:
    """ModelFileError unless `robot` is the robot the model file was identified on: the chain of
    the URDF the file names (urdf:, null the bundled RV12L) from its base_link to its tool_link
    has the joints of robot's chain (names, types, axes, origins, limits: urdf.chain_difference).
    The URDF's contents are compared, not its path: a copy elsewhere is the same robot."""
    from rv12l_dynamics.robot.model import default_urdf_path
    from rv12l_dynamics.robot.urdf import chain_difference, chain_joints, read_urdf, urdf_label

    source = mf.urdf or default_urdf_path()
    try:
        _, theirs_root = read_urdf(source)
        theirs = chain_joints(theirs_root, mf.base_link, mf.tool_link)
    except (InputError, ModelError) as err:
        raise ModelFileError(f'model file {mf.path}: its urdf: cannot be checked against the loaded robot: '
                             f'{err} (moved? point its urdf: at the file)') from None
    ours = chain_joints(read_urdf(robot.urdf_xml)[1], robot.base_link, robot.tool_link)
    diff = chain_difference(theirs, ours, ('the model\'s URDF', 'the loaded robot\'s'))
    if diff is not None:
        raise ModelFileError(f'model file {mf.path} was identified on another robot '
                             f'(urdf: {urdf_label(source, theirs_root)}): {diff}')


def _check_bounds(mf: ModelFile, robot) -> None:
    """Each link of the file within LINK_FACTOR of the URDF's (robot: the URDF's links), each
    joint's friction within its effort limit: Coulomb friction (N m) at most the limit, viscous
    friction at the joint's velocity limit at most the limit (friction the motor could not
    overcome is no identified arm's)."""
    urdf = robot.with_payload(Payload.none()).pin_model.inertias
    mass = np.array([urdf[j].mass for j in range(1, len(urdf))])
    moment = np.array([_largest_moment(urdf[j].toDynamicParameters()) for j in range(1, len(urdf))])
    for j, name in enumerate(mf.joint_names):
        p = mf.link_parameters[j * N_INERTIAL:(j + 1) * N_INERTIAL]
        for what, value, base, unit in (('mass', p[0], mass, 'kg'),
                                        ('largest moment of inertia about its joint', _largest_moment(p), moment,
                                         'kg m^2')):
            bound = LINK_FACTOR * max(base[j], LINK_FLOOR * float(base.max()))
            if value > bound:
                raise ModelFileError(f'model file {mf.path}: the link of {name}: its {what} {value:.6g} {unit} is '
                                     f'beyond {LINK_FACTOR:g} times the URDF\'s ({base[j]:.6g} {unit}): edited or '
                                     'for another robot?')
    effort, speed = robot.limits.effort_nm, robot.limits.velocity_rad_s
    for j, name in enumerate(mf.joint_names):
        for what, value in (('coulomb_nm', mf.coulomb_nm[j]),
                            ('viscous_nm_s_rad at the velocity limit', mf.viscous_nm_s_rad[j] * speed[j])):
            if value > effort[j]:
                raise ModelFileError(f'model file {mf.path}: friction of {name}: {what} {value:.6g} N m is beyond '
                                     f'the joint\'s effort limit ({effort[j]:g} N m): edited or for another robot?')


def _largest_moment(p: np.ndarray) -> float:
    """The largest principal moment (kg m^2) of 10 standard parameters' inertia about the joint."""
    ixx, ixy, iyy, ixz, iyz, izz = p[4:10]
    return float(np.linalg.eigvalsh(np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))[-1])


def apply(mf: ModelFile, robot, payload: bool = True):
    """`robot` (a RobotModel of the robot the file was identified on: check_robot) with the
    model file's links and friction (robot.friction), checked against the URDF's
    (_check_bounds), and its payload unless not `payload` (the robot's own stays)."""
    if tuple(robot.joint_names) != mf.joint_names:
        raise ModelFileError(f'the model file is for joints {", ".join(mf.joint_names)}; the robot has '
                             f'{", ".join(robot.joint_names)}')
    check_robot(mf, robot)
    _check_bounds(mf, robot)
    robot = robot.with_link_parameters(mf.link_parameters)
    _check_physical(mf, robot.with_payload(mf.payload))
    robot.friction = (mf.coulomb_nm.copy(), mf.viscous_nm_s_rad.copy())
    return robot.with_payload(mf.payload) if payload else robot
