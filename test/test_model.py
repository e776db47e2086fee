"""Loading robots: the bundled RV12L, any URDF by path or string, chains, payloads, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from rv12l_dynamics.robot.dynamics import InverseDynamics
from rv12l_dynamics.errors import InputError, ModelError
from rv12l_dynamics.robot.model import RobotModel, default_urdf_path
from rv12l_dynamics.robot.payload import Payload

G = 9.80665


def test_default_robot_names_and_limits():
    robot = RobotModel.default()
    assert robot.joint_names == tuple(f'joint_{i}' for i in range(1, 7))
    np.testing.assert_allclose(np.degrees(robot.limits.upper_rad), [179.5, 145, 120, 200, 123, 360], atol=1e-4)
    np.testing.assert_allclose(robot.limits.effort_nm, [600, 1200, 450, 70, 70, 35])
    np.testing.assert_allclose(robot.limits.velocity_rad_s, [2.4, 2.4, 2.4, 4.6, 4.6, 6.8])


def test_urdf_string_loads_like_the_file():
    xml = default_urdf_path().read_text()
    a, b = RobotModel(xml), RobotModel(default_urdf_path())
    q = np.radians([10, 20, 30, 40, 50, 60])
    np.testing.assert_array_equal(InverseDynamics(a).gravity(q), InverseDynamics(b).gravity(q))


def test_payload_adds_its_weight_at_the_tool():
    """Arm horizontal (q2 = 90 deg): the torch adds m g times its lever arm to joint 2."""
    q = np.radians([0, 90, 0, 0, 0, 0])
    bare = InverseDynamics(RobotModel.default(payload=Payload.none())).gravity(q)
    torch = InverseDynamics(RobotModel.default()).gravity(q)
    # Horizontal reach from joint 2 to the torch COM: 0.703 + 0.608 + 0.133 + 0.10 m.
    lever_m = 0.703 + 0.608 + 0.133 + 0.10
    assert abs(abs(torch[1] - bare[1]) - 12.0 * G * lever_m) < 1e-9


def test_with_payload_changes_only_the_payload():
    robot = RobotModel.default()
    light = robot.with_payload(Payload(mass_kg=3.0))
    q = np.radians([0, 90, 0, 0, 0, 0])
    diff = InverseDynamics(robot).gravity(q)[1] - InverseDynamics(light).gravity(q)[1]
    assert abs(abs(diff) - 9.0 * G * (0.703 + 0.608 + 0.133 + 0.10)) < 1e-9
    assert robot.payload.mass_kg == 12.0


def test_chain_can_end_at_an_inner_link():
    robot = RobotModel(default_urdf_path(), tool_link='link_3')
    assert robot.joint_names == ('joint_1', 'joint_2', 'joint_3')


@pytest.mark.parametrize('source, match', [
    ('/nonexistent/robot.urdf', 'URDF file not found'),
    ('<robot name="x"><link name="a"></robot>', 'does not parse'),
    ('<model/>', 'root element must be <robot>'),
])
def test_bad_urdf_is_a_model_error(source, match):
    with pytest.raises(ModelError, match=match):
        RobotModel(source)


def test_missing_links_are_named():
    with pytest.raises(ModelError, match="tool link 'flange'.*links: base_link"):
        RobotModel(default_urdf_path(), tool_link='flange')
    with pytest.raises(ModelError, match="tool link 'link_1' is not below base link 'link_3'"):
        RobotModel(default_urdf_path(), base_link='link_3', tool_link='link_1')


def test_joint_vectors_are_checked():
    robot = RobotModel.default()
    with pytest.raises(InputError, match='must have 6 values'):
        robot.joint_vector('q', [0, 0, 0])
    with pytest.raises(InputError, match='not finite for joint_3'):
        robot.joint_vector('q', [0, 0, np.nan, 0, 0, 0])


def test_joints_are_matched_by_name():
    robot = RobotModel.default()
    names = ['positioner_1', 'joint_6', 'joint_5', 'joint_4', 'joint_3', 'joint_2', 'joint_1']
    idx = robot.index_of(names)
    assert [names[i] for i in idx] == list(robot.joint_names)
    with pytest.raises(InputError, match='joints missing: joint_1'):
        robot.index_of(names[:-1])
    with pytest.raises(InputError, match="'joint_2' appears twice"):
        robot.index_of(names + ['joint_2'])


def test_bad_payload_is_an_input_error():
    with pytest.raises(InputError, match='mass'):
        Payload(mass_kg=-1)
    with pytest.raises(InputError, match='positive semi-definite'):
        Payload(inertia_kgm2=(-1.0, 1.0, 1.0))


@pytest.mark.parametrize('inertia', [(10.0, 0.01, 0.01), np.diag([0.01, 3.0, 0.5])])
def test_a_payload_inertia_no_body_has_is_refused(inertia):
    """Principal moments whose largest is above the sum of the other two (a URDF's such
    <inertia> is refused by check_urdf): the torch's torques would be those of no body.
    (Accepted before, from payload.* and from a payload file alike.)"""
    with pytest.raises(InputError, match='triangle inequality'):
        Payload(mass_kg=5.0, inertia_kgm2=inertia)
    Payload(mass_kg=5.0, inertia_kgm2=(0.02, 0.01, 0.01))  # a thin rod's limit: allowed


def test_base_must_be_an_ancestor_of_the_tool_in_the_link_tree():
    """A link beside the arm (a positioner's base) is no base for it, even off one parent."""
    from pathlib import Path

    urdf = Path(__file__).parent / 'data' / 'ur5e_like.urdf'
    assert len(RobotModel(urdf).joint_names) == 6
    with pytest.raises(ModelError, match="not below base link 'positioner_base'"):
        RobotModel(urdf, base_link='positioner_base')


MASS_2 = '<mass value="45"/>'
INERTIA_2 = '<inertia ixx="2.9" ixy="0" ixz="0" iyy="2.9" iyz="0" izz="0.38"/>'
COM_2 = '<origin xyz="0 0 0.343" rpy="0 0 0"/>'
AXIS_2 = '<axis xyz="0 1 0"/>'
LIMIT_2 = '<limit lower="-1.221730" upper="2.530727" velocity="2.4" effort="1200"/>'
ORIGIN_3 = '<origin xyz="0 0 0.703" rpy="0 0 0"/>'


@pytest.mark.parametrize('old, new, who, problem', [
    # urdfdom dropped link_2's inertial (stderr only): joint_2 at 90 deg got -674.6, not -825.9 N m.
    (MASS_2, '<mass value="45kg"/>', "link 'link_2'", '<mass value="45kg"> is not a number'),
    (MASS_2, '<mass value="nan"/>', "link 'link_2'", '<mass value="nan"> is not a number'),
    (MASS_2, '<mass value="1e400"/>', "link 'link_2'", '<mass value="1e400"> is not finite'),
    (MASS_2, '<mass value=" 45 "/>', "link 'link_2'", 'has spaces around the number'),
    (MASS_2, '<mass/>', "link 'link_2'", '<mass> has no value'),
    (MASS_2, '', "link 'link_2'", '<inertial> has no <mass>'),
    # Taken as given: 6.2e36 N m.
    (MASS_2, '<mass value="-45"/>', "link 'link_2'", '<mass value="-45"> must be > 0 kg'),
    (MASS_2, '<mass value="0"/>', "link 'link_2'", '<mass value="0"> must be > 0 kg'),
    (INERTIA_2, '', "link 'link_2'", '<inertial> has no <inertia>'),
    (INERTIA_2, INERTIA_2.replace(' izz="0.38"', ''), "link 'link_2'", '<inertia> has no izz'),
    (INERTIA_2, INERTIA_2.replace('0.38', '0.38e'), "link 'link_2'", '<inertia izz="0.38e"> is not a number'),
    (INERTIA_2, INERTIA_2.replace('0.38', '-0.38'), "link 'link_2'", 'not positive definite'),
    (INERTIA_2, INERTIA_2.replace('0.38', '8'), "link 'link_2'", 'breaks the triangle inequality'),
    (INERTIA_2, INERTIA_2.replace('ixy="0"', 'ixy="3"'), "link 'link_2'", 'not positive definite'),
    (COM_2, '<origin xyz="0 0 nan" rpy="0 0 0"/>', "link 'link_2'", '<origin xyz="0 0 nan"> is not 3 numbers'),
    (COM_2, '<origin xyz="0 0.343" rpy="0 0 0"/>', "link 'link_2'", 'is not 3 numbers'),
    # Gave 0 N m on joint_2.
    (AXIS_2, '<axis xyz="0 0 0"/>', "joint 'joint_2'", '<axis xyz="0 0 0"> is zero'),
    (AXIS_2, '<axis xyz="0 1 inf"/>', "joint 'joint_2'", 'is not 3 numbers'),
    (ORIGIN_3, '<origin xyz="0 0 0.703m" rpy="0 0 0"/>', "joint 'joint_3'", 'is not 3 numbers'),
    (ORIGIN_3, '<origin xyz="0 0 0.703" rpy="0 0 1e999"/>', "joint 'joint_3'", 'rpy="0 0 1e999"> is not finite'),
    # Blamed on a jump threshold ("torque_step_nm.joint_2 must be positive").
    (LIMIT_2, LIMIT_2.replace('"1200"', '"0"'), "joint 'joint_2'", '<limit effort="0"> must be > 0'),
    (LIMIT_2, LIMIT_2.replace('"1200"', '"-1200"'), "joint 'joint_2'", '<limit effort="-1200"> must be > 0'),
    (LIMIT_2, LIMIT_2.replace('"2.4"', '"0"'), "joint 'joint_2'", '<limit velocity="0"> must be > 0'),
    (LIMIT_2, LIMIT_2.replace('lower="-1.221730"', 'lower="3"'), "joint 'joint_2'", 'must have lower < upper'),
    (LIMIT_2, '<limit velocity="2.4" effort="1200"/>', "joint 'joint_2'", 'must have lower < upper'),
    (LIMIT_2, LIMIT_2.replace(' effort="1200"', ''), "joint 'joint_2'", '<limit> has no effort'),
    (LIMIT_2, LIMIT_2.replace('"1200"', '"1.2kNm"'), "joint 'joint_2'", 'is not a number'),
    (LIMIT_2, '', "joint 'joint_2'", 'a revolute joint needs a <limit'),
    ('<child link="link_3"/>', '<child link="link3"/>', "joint 'joint_3'", '<child link="link3"> is no link'),
    ('<joint name="joint_2" type="revolute">', '<joint name="joint_2" type="revolut">', "joint 'joint_2'",
     'type="revolut" is none of'),
    ('<link name="tool0"/>', '<link name="tool0"/><link name="spare"/>', "links 'base_link', 'spare'",
     'no parent joint'),
    ('<link name="tool0"/>', '<link name="link_3"/>', 'two links', "named 'link_3'"),
    ('<joint name="joint_5"', '<joint name="joint_4"', 'two joints', "named 'joint_4'"),
    ('<child link="link_2"/>', '<child link="link_3"/>', "joint 'joint_3'", "link 'link_3' has a second parent"),
    ('<child link="link_1"/>', '<child link="base_link"/>', "link 'base_link'", 'is its own ancestor'),
])
def test_urdf_mistakes_are_refused_naming_the_file_and_the_part(mutated_urdf, old, new, who, problem):
    """Each once loaded with a wrong torque, or failed with urdfdom's lines and a message not
    naming the URDF: now one line naming the file, the link or joint and the problem."""
    from rv12l_dynamics.reference.chain import load_chain

    path = mutated_urdf(old, new)
    for load in (RobotModel, load_chain):  # the oracles read through the same checks
        with pytest.raises(ModelError) as err:
            load(path)
        message = str(err.value)
        assert message.startswith(f'URDF {path}: {who}') and problem in message, message
        assert '\n' not in message


def test_urdf_given_as_xml_is_named_by_its_robot(mutated_urdf):
    xml = mutated_urdf(MASS_2, '<mass value="45kg"/>').read_text()
    with pytest.raises(ModelError, match=r"^URDF of robot 'rv12l' \(given as XML\): link 'link_2': "):
        RobotModel(xml)


def test_what_urdf_allows_still_loads(mutated_urdf, dyn):
    """A massless frame (no <inertial>), a point mass (inertia zero), a non-unit axis (Pinocchio,
    KDL and MoveIt normalise it), numbers as `+45` or `.45e2`: loaded, with the torques they mean."""
    q = np.radians([0, 90, 0, 0, 0, 0])
    frame = ('<link name="tool0"/>', '<link name="tool0"/><link name="weld_frame"/><joint name="weld" type="fixed">'
             '<parent link="tool0"/><child link="weld_frame"/><origin xyz="0 0 0.1"/></joint>')
    massless = RobotModel(mutated_urdf(*frame), tool_link='weld_frame')
    assert massless.nq == 6
    long_axis = RobotModel(mutated_urdf(AXIS_2, '<axis xyz="0 2.5 0"/>'))
    np.testing.assert_allclose(InverseDynamics(long_axis).gravity(q), dyn.gravity(q), rtol=1e-12, atol=1e-9)
    for mass in ('+45', '.45e2', '45.'):
        same = RobotModel(mutated_urdf(MASS_2, f'<mass value="{mass}"/>'))
        np.testing.assert_allclose(InverseDynamics(same).gravity(q), dyn.gravity(q), rtol=1e-12, atol=1e-9)
    point = RobotModel(mutated_urdf(INERTIA_2, '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'))
    assert point.pin_model.inertias[2].mass == 45.0
    # A thin disc rounded to three digits breaks the triangle inequality by 0.08 % of its trace.
    RobotModel(mutated_urdf(INERTIA_2, '<inertia ixx="0.123" ixy="0" ixz="0" iyy="0.123" iyz="0" izz="0.2464"/>'))


def test_a_model_missing_a_link_mass_is_refused():
    """The check behind the XML's: a mass urdfdom dropped for a reason the XML check missed."""
    import xml.etree.ElementTree as ET

    import pinocchio as pin

    from rv12l_dynamics.robot.model import _check_mass_kept

    text = default_urdf_path().read_text()
    light = pin.buildModelFromXML(text.replace(MASS_2, '<mass value="4.5"/>'))
    with pytest.raises(ModelError, match=r"^URDF x: its links weigh 246 kg, the model built from it 205.5 kg"):
        _check_mass_kept(light, ET.fromstring(text), 'x')
