"""Loading robots: the bundled RV12L, any URDF by path or string, chains, payloads, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from rv12l_dynamics.dynamics import InverseDynamics
from rv12l_dynamics.errors import InputError, ModelError
from rv12l_dynamics.model import RobotModel, default_urdf_path
from rv12l_dynamics.payload import Payload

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


def test_base_must_be_an_ancestor_of_the_tool_in_the_link_tree():
    """A link beside the arm (a positioner's base) is no base for it, even off one parent."""
    from pathlib import Path

    urdf = Path(__file__).parent / 'data' / 'ur5e_like.urdf'
    assert len(RobotModel(urdf).joint_names) == 6
    with pytest.raises(ModelError, match="not below base link 'positioner_base'"):
        RobotModel(urdf, base_link='positioner_base')
