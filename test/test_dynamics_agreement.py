"""Three inverse dynamics agree: Pinocchio (dynamics.py), numpy Newton-Euler and Lagrange."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from rv12l_dynamics.reference import lagrange
from rv12l_dynamics.reference import newton_euler
from rv12l_dynamics.reference.chain import load_chain
from rv12l_dynamics.robot.dynamics import InverseDynamics, WrenchFrame
from rv12l_dynamics.errors import ModelError
from rv12l_dynamics.robot.model import RobotModel
from rv12l_dynamics.robot.payload import DEFAULT_TORCH, Payload

ROOT = Path(__file__).resolve().parent.parent
RV12L = ROOT / 'config' / 'rv12l.urdf'
UR5E = ROOT / 'test' / 'data' / 'ur5e_like.urdf'

# A payload with an off-diagonal tensor and an off-axis COM, so no symmetry hides an error.
ODD_PAYLOAD = Payload(mass_kg=2.5, com_m=(0.02, -0.01, 0.06),
                      inertia_kgm2=((0.012, 0.001, -0.002), (0.001, 0.010, 0.0005), (-0.002, 0.0005, 0.008)))

# A chain with a prismatic joint (a linear axis) between two revolute ones, rpy origins.
PRISMATIC_URDF = """<robot name="rpr">
  <link name="base_link"/>
  <link name="a"><inertial><origin xyz="0.1 0 0.2" rpy="0.1 0.2 0.3"/><mass value="5"/>
    <inertia ixx="0.1" ixy="0.01" ixz="0" iyy="0.2" iyz="0.02" izz="0.15"/></inertial></link>
  <link name="b"><inertial><origin xyz="0 0.05 0.1" rpy="0 0 0"/><mass value="3"/>
    <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.03"/></inertial></link>
  <link name="c"><inertial><origin xyz="0.02 0 0.05" rpy="0 0.5 0"/><mass value="1.5"/>
    <inertia ixx="0.01" ixy="0" ixz="0.001" iyy="0.012" iyz="0" izz="0.008"/></inertial></link>
  <link name="tool0"/>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="a"/>
    <origin xyz="0 0 0.3" rpy="0 0 0.4"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="100"/></joint>
  <joint name="j2" type="prismatic"><parent link="a"/><child link="b"/>
    <origin xyz="0.2 0 0.4" rpy="1.2 0 0.3"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-0.3" upper="0.5" velocity="1" effort="500"/></joint>
  <joint name="j3" type="revolute"><parent link="b"/><child link="c"/>
    <origin xyz="0 0.1 0.2" rpy="0 -0.7 0"/><axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" velocity="3" effort="50"/></joint>
  <joint name="tool" type="fixed"><parent link="c"/><child link="tool0"/>
    <origin xyz="0.05 0 0.15" rpy="0.3 0.2 0.1"/></joint>
</robot>"""

CASES = {
    'rv12l-bare': (RV12L, Payload.none()),
    'rv12l-torch': (RV12L, DEFAULT_TORCH),
    'ur5e-bare': (UR5E, Payload.none()),
    'ur5e-payload': (UR5E, ODD_PAYLOAD),
    'rpr-payload': (PRISMATIC_URDF, ODD_PAYLOAD),
}

# All three are exact algorithms in double precision; what separates them is round-off,
# a few 1e-16 of the torque scale times the number of operations (measured: below 1e-15
# relative). 1e-9 of the scale leaves ample margin for that and still flags any modelling
# difference: a lumped gram at 0.1 m, a wrong rpy sign or a frame mix-up is >= 1e-6.
RTOL = 1e-9
SAMPLES = 12


def scale(*arrays: np.ndarray) -> float:
    """The torque scale (N m) the tolerance is relative to: the largest torque involved."""
    return max(1.0, *(float(np.max(np.abs(a))) for a in arrays))


@pytest.fixture(params=sorted(CASES), scope='module')
def setup(request):
    urdf, payload = CASES[request.param]
    robot = RobotModel(urdf, payload=payload)
    return robot, InverseDynamics(robot), load_chain(urdf, payload=payload)


def random_states(robot: RobotModel, seed: int, n: int = SAMPLES):
    rng = np.random.default_rng(seed)
    lim = robot.limits
    q = rng.uniform(lim.lower_rad, lim.upper_rad, size=(n, robot.nq))
    qd = rng.uniform(-1.0, 1.0, size=(n, robot.nq)) * np.minimum(lim.velocity_rad_s, 4.0)
    qdd = rng.uniform(-15.0, 15.0, size=(n, robot.nq))
    wrench = np.hstack([rng.uniform(-300, 300, (n, 3)), rng.uniform(-60, 60, (n, 3))])
    return q, qd, qdd, wrench


@pytest.mark.parametrize('frame', [WrenchFrame.TOOL, WrenchFrame.BASE])
def test_three_implementations_agree(setup, frame):
    robot, idyn, chain = setup
    assert chain.joint_names == robot.joint_names
    q, qd, qdd, wrench = random_states(robot, seed=1 if frame is WrenchFrame.TOOL else 2)
    pin_tau = np.array([idyn.torque(*s, frame=frame) for s in zip(q, qd, qdd, wrench)])
    ne_tau = newton_euler.torque(chain, q, qd, qdd, wrench, frame.value)  # one batch call
    lag_tau = np.array([lagrange.torque(chain, *s, frame=frame.value) for s in zip(q, qd, qdd, wrench)])
    tol = RTOL * scale(pin_tau)
    np.testing.assert_allclose(ne_tau, pin_tau, rtol=0, atol=tol)
    np.testing.assert_allclose(lag_tau, pin_tau, rtol=0, atol=tol)
    # The batch path of dynamics.py too.
    np.testing.assert_allclose(idyn.torque_batch(q, qd, qdd, wrench, frame), pin_tau, rtol=0, atol=tol)


def test_newton_euler_batch_equals_single_samples_and_broadcast_wrench(setup):
    robot, _, chain = setup
    q, qd, qdd, wrench = random_states(robot, seed=3)
    batch = newton_euler.torque(chain, q, qd, qdd, wrench[0])  # (6,) broadcast to every sample
    single = np.array([newton_euler.torque(chain, *s, wrench=wrench[0]) for s in zip(q, qd, qdd)])
    np.testing.assert_allclose(batch, single, rtol=0, atol=RTOL * scale(batch))


def test_joint_moments_are_the_loads_pinocchio_transmits(setup):
    """The paper's N1..N6 (3-vectors): compare with Pinocchio's joint forces data.f."""
    robot, idyn, chain = setup
    q, qd, qdd, wrench = random_states(robot, seed=4, n=4)
    result = newton_euler.inverse_dynamics(chain, q, qd, qdd, wrench, 'base')
    model, data = robot.pin_model, robot.new_data()
    for s in range(len(q)):
        fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            fext.append(pin.Force.Zero())
        fext[idyn._tool_joint] = idyn._tool_force(q[s], wrench[s], WrenchFrame.BASE)
        pin.rnea(model, data, q[s], qd[s], qdd[s], fext)
        moments = np.array([data.f[j].angular for j in range(1, model.njoints)])
        forces = np.array([data.f[j].linear for j in range(1, model.njoints)])
        np.testing.assert_allclose(result.joint_moments[s], moments, rtol=0, atol=RTOL * scale(moments))
        np.testing.assert_allclose(result.joint_forces[s], forces, rtol=0, atol=RTOL * scale(forces))
    # The torque is the moment's component along the joint axis (revolute joints).
    for i, joint in enumerate(chain.joints):
        if joint.kind == 'revolute':
            np.testing.assert_allclose(result.joint_moments[:, i] @ joint.axis, result.tau[:, i])


def test_eq2_terms_match_lagrange(setup):
    """dynamics.TorqueTerms against Lagrange's A(q) qdd, velocity term, G and -J^T w."""
    robot, idyn, chain = setup
    q, qd, qdd, wrench = random_states(robot, seed=5, n=5)
    for frame in (WrenchFrame.TOOL, WrenchFrame.BASE):
        for s in range(len(q)):
            terms = idyn.terms(q[s], qd[s], qdd[s], wrench[s], frame)
            ref = lagrange.inverse_dynamics(chain, q[s], qd[s], qdd[s], wrench[s], frame.value)
            tol = RTOL * scale(terms.tau, terms.inertial, terms.coriolis_centrifugal,
                               terms.gravity, terms.external)
            np.testing.assert_allclose(terms.inertial, ref.inertial, rtol=0, atol=tol)
            np.testing.assert_allclose(terms.coriolis_centrifugal, ref.velocity, rtol=0, atol=tol)
            np.testing.assert_allclose(terms.gravity, ref.gravity, rtol=0, atol=tol)
            np.testing.assert_allclose(terms.external, ref.external, rtol=0, atol=tol)
            np.testing.assert_allclose(terms.tau, ref.tau, rtol=0, atol=tol)
            a = idyn.mass_matrix(q[s])
            np.testing.assert_allclose(ref.A, a, rtol=0, atol=RTOL * scale(a))
            jac = idyn.tool_jacobian(q[s], frame)
            np.testing.assert_allclose(lagrange.tool_jacobian(chain, q[s], frame.value), jac, rtol=0, atol=1e-12)


def test_lagrange_velocity_coefficients_structure(setup):
    """H_ijk is symmetric in j, k, and the centrifugal coefficient H_iii vanishes (eq. 2's C)."""
    robot, _, chain = setup
    q = random_states(robot, seed=6, n=1)[0][0]
    h = lagrange.velocity_coefficients(chain, q)
    size = scale(h)
    np.testing.assert_allclose(h, h.transpose(0, 2, 1), rtol=0, atol=1e-12 * size)
    np.testing.assert_allclose(np.einsum('iii->i', h), 0.0, rtol=0, atol=1e-12 * size)


def test_chain_of_the_ur5e_like_cell():
    """Off-chain joints: the finger is locked and lumped, the positioner is left out."""
    chain = load_chain(UR5E)
    assert chain.joint_names == ('shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint',
                                 'wrist_1_joint', 'wrist_2_joint', 'wrist_3_joint')
    masses = [j.mass_kg for j in chain.joints]
    # wrist_3 0.365 kg + gripper body 0.9 kg + finger 0.08 kg (UR5e masses typed from the URDF comment).
    np.testing.assert_allclose(masses, [3.761, 8.058, 2.846, 1.37, 1.3, 0.365 + 0.9 + 0.08])
    total = sum(j.pseudo_inertia[3, 3] for j in chain.joints)
    assert total == pytest.approx(sum(masses))
    # tool0 sits on wrist_3's axis (UR5e: d6 along the last joint axis), at zero offset.
    np.testing.assert_allclose(chain.tool_placement[:3, 3], 0.0, atol=1e-12)
    # The first joint origin: base_link turned by pi, then d1 = 0.1625 m up.
    np.testing.assert_allclose(chain.joints[0].origin[:3, 3], [0, 0, 0.1625], atol=1e-12)
    np.testing.assert_allclose(chain.joints[0].origin[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-12)


def test_chain_errors():
    with pytest.raises(ModelError, match='not in the URDF'):
        load_chain(RV12L, tool_link='torch_tip')
    with pytest.raises(ModelError, match='not below'):
        load_chain(UR5E, base_link='positioner_base')
    with pytest.raises(ModelError, match='no moving joint'):
        load_chain(UR5E, base_link='world', tool_link='base_link')
    with pytest.raises(ModelError, match='URDF file not found'):
        load_chain(ROOT / 'no_such.urdf')
    with pytest.raises(ModelError, match='parse as XML'):
        load_chain('<robot><link></robot>')


def test_torque_batch_in_slices_is_torque_of_each_sample_bit_for_bit(robot):
    """torque_batch calls Pinocchio RNEA_SLICE_SAMPLES samples at a time (a call holds the GIL:
    16 384 samples at once held it 16 ms while a trajectory was prepared beside the control
    loop); across the slices' edges each row is still torque() of its sample, bit for bit."""
    from rv12l_dynamics.robot.dynamics import RNEA_SLICE_SAMPLES, InverseDynamics

    idyn = InverseDynamics(robot)
    rng = np.random.default_rng(7)
    n = 2 * RNEA_SLICE_SAMPLES + 3
    q, qd, qdd = (rng.uniform(-2.0, 2.0, (n, robot.nq)) for _ in range(3))
    batch = idyn.torque_batch(q, qd, qdd)
    assert batch.shape == (n, robot.nq) and batch.flags.c_contiguous
    np.testing.assert_array_equal(batch, [idyn.torque(*s) for s in zip(q, qd, qdd)])
