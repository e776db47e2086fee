"""payload_file: the torch of a model file (`rv12l identify --payload-only -o F`) read by the
node and replay at start-up, instead of copying its values into payload.* by hand."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from rv12l_dynamics.bags.replay import NodeSetup
from rv12l_dynamics.errors import InputError
from rv12l_dynamics.identification import modelfile
from rv12l_dynamics.identification.parameters import link_parameters
from rv12l_dynamics.robot.dynamics import InverseDynamics
from rv12l_dynamics.robot.model import RobotModel
from rv12l_dynamics.robot.payload import Payload

TORCH = Payload(mass_kg=7.5, com_m=(0.01, -0.02, 0.15),
                inertia_kgm2=np.array([[0.05, 0.004, 0.0], [0.004, 0.07, 0.0], [0.0, 0.0, 0.03]]))
"""A torch a payload identification found: not the 12 kg default, a full inertia tensor (of a body: its
principal moments 0.03, 0.049, 0.071 kg m^2 meet the triangle inequality)."""


def payload_document(robot: RobotModel, torch: Payload = TORCH, **changes) -> dict:
    """A payload model file as `rv12l identify --payload-only -o` writes it (links: the URDF's)."""
    names = list(robot.joint_names)
    bare = link_parameters(robot.with_payload(Payload.none()).pin_model)
    doc = {modelfile.HEADER: modelfile.VERSION, 'kind': 'payload', 'urdf': None, 'base_link': robot.base_link,
           'tool_link': robot.tool_link, 'joint_names': names,
           'links': {n: {'dynamic_parameters': bare[10 * j:10 * j + 10].tolist()} for j, n in enumerate(names)},
           'payload': {'mass_kg': torch.mass_kg, 'com_m': list(torch.com_m),
                       'inertia_kgm2': torch.inertia_matrix.tolist()},
           'friction': {n: {'coulomb_nm': 0.0, 'viscous_nm_s_rad': 0.0} for n in names}}
    doc.update(changes)
    return doc


@pytest.fixture(scope='module')
def robot() -> RobotModel:
    return RobotModel.default()


@pytest.fixture
def torch_file(robot, tmp_path):
    path = tmp_path / 'torch.yaml'
    path.write_text(yaml.safe_dump(payload_document(robot)))
    return path


def test_replay_and_the_node_take_the_payload_of_the_file(robot, torch_file):
    """NodeSetup.from_values is the robot build torque_node and replay share (robot_from_params)."""
    setup = NodeSetup.from_values({'payload_file': str(torch_file), 'payload.mass_kg': 12.0})
    got = setup.robot.payload
    assert (got.mass_kg, got.com_m) == (TORCH.mass_kg, TORCH.com_m)
    np.testing.assert_array_equal(setup.robot.payload.inertia_matrix, TORCH.inertia_matrix)
    q = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    np.testing.assert_allclose(InverseDynamics(setup.robot).torque(q, np.zeros(6), np.zeros(6)),
                               InverseDynamics(robot.with_payload(TORCH)).torque(q, np.zeros(6), np.zeros(6)))


@pytest.mark.parametrize('content, reason', [
    ('[1, 2', 'is not YAML'),
    ('payload: {mass_kg: 7.5}\n', 'is not an rv12l identified model'),
    (dict(tool_link='flange'), "gives the payload on 'flange', the chain ends at tool_link 'tool0'"),
    (dict(payload={'mass_kg': 5000.0, 'com_m': [0, 0, 0.1], 'inertia_kgm2': np.eye(3).tolist()}),
     'parameter payload.mass_kg: must be'),
    (dict(payload={'mass_kg': 7.5, 'com_m': [0, 0], 'inertia_kgm2': np.eye(3).tolist()}),
     'payload centre of mass must be 3 finite numbers'),
])
def test_a_malformed_payload_file_is_refused_in_one_line(robot, tmp_path, content, reason):
    path = tmp_path / 'bad.yaml'
    path.write_text(content if isinstance(content, str) else yaml.safe_dump(payload_document(robot, **content)))
    with pytest.raises(InputError) as err:
        NodeSetup.from_values({'payload_file': str(path)})
    text = str(err.value)
    assert text.startswith('parameter payload_file: ') and reason in text and '\n' not in text, text


def test_torque_node_commands_the_torch_of_the_payload_file_and_keeps_it(robot, torch_file, ros_env):
    """Over DDS: the effort command holds the file's torch, not the payload.* defaults; a
    run-time payload.* change is refused (the file gives the payload); a malformed file stops
    the node with one line."""
    from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from ros_peer import NodeProcess, Peer

    q = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    expected = InverseDynamics(robot.with_payload(TORCH)).torque(q, np.zeros(6), np.zeros(6))
    node = NodeProcess(ros_env, ['-p', f'payload_file:={torch_file}', '-p', 'joint_state_timeout_s:=2.0'])
    peer = Peer(int(ros_env['ROS_DOMAIN_ID']))
    try:
        def commanded():
            peer.publish_joint_state(robot.joint_names, q, np.zeros(6))
            return len(peer.efforts) >= 3
        assert peer.wait_for(commanded, 30.0, 0.01), node.output()
        with peer.lock:
            last = np.array(peer.efforts[-1][1])
        np.testing.assert_allclose(last, expected, rtol=1e-9, atol=1e-9)
        assert 'payload 7.5 kg' in node.output()
        client = peer.node.create_client(SetParameters, '/torque_node/set_parameters')
        assert client.wait_for_service(timeout_sec=10.0)
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=12.0)
        result = peer.call(lambda: client.call_async(SetParameters.Request(
            parameters=[ParameterMsg(name='payload.mass_kg', value=value)]))).results[0]
        assert not result.successful and 'payload_file' in result.reason, result.reason
    finally:
        peer.close()
        node.stop()
    bad = torch_file.with_name('bad.yaml')
    bad.write_text('payload: {mass_kg: 7.5}\n')
    code, lines = NodeProcess(ros_env, ['-p', f'payload_file:={bad}']).exit_lines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith('torque_node: error: parameter payload_file: model file'), lines
