"""Physics the Pinocchio path must obey whatever the implementation: symmetry, energy, statics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from rv12l_dynamics.robot.dynamics import InverseDynamics, WrenchFrame
from rv12l_dynamics.robot.model import RobotModel
from rv12l_dynamics.robot.payload import DEFAULT_TORCH, Payload

ROOT = Path(__file__).resolve().parent.parent
RV12L = ROOT / 'config' / 'rv12l.urdf'
UR5E = ROOT / 'test' / 'data' / 'ur5e_like.urdf'
G = 9.80665

ROBOTS = {'rv12l-torch': (RV12L, DEFAULT_TORCH), 'ur5e-bare': (UR5E, Payload.none())}


@pytest.fixture(params=sorted(ROBOTS), scope='module')
def idyn(request):
    urdf, payload = ROBOTS[request.param]
    return InverseDynamics(RobotModel(urdf, payload=payload))


def random_state(robot: RobotModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    q = rng.uniform(robot.limits.lower_rad, robot.limits.upper_rad)
    qd = rng.uniform(-1.0, 1.0, robot.nq) * np.minimum(robot.limits.velocity_rad_s, 3.0)
    return q, qd


def tool_pose(idyn: InverseDynamics, q: np.ndarray) -> pin.SE3:
    """Tool frame in base frame, from forward kinematics only (no Jacobian code)."""
    model, data = idyn.robot.pin_model, idyn.robot.new_data()
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[idyn.robot.base_frame_id].inverse() * data.oMf[idyn.robot.tool_frame_id]


def energy(idyn: InverseDynamics, q: np.ndarray, qd: np.ndarray, force_base: np.ndarray) -> float:
    """KE + PE (J), PE of gravity plus that of a constant force (N, base axes) on the tool."""
    model, data = idyn.robot.pin_model, idyn.robot.new_data()
    kinetic = 0.5 * qd @ idyn.mass_matrix(q) @ qd
    potential = pin.computePotentialEnergy(model, data, q)
    # A constant force F does work F . dp on the tool origin: its potential is -F . p.
    return kinetic + potential - force_base @ tool_pose(idyn, q).translation


def test_mass_matrix_symmetric_positive_definite_and_equal_to_rnea_columns(idyn):
    rng = np.random.default_rng(10)
    n = idyn.robot.nq
    for _ in range(10):
        q, _ = random_state(idyn.robot, rng)
        m = idyn.mass_matrix(q)
        np.testing.assert_allclose(m, m.T, rtol=0, atol=1e-12 * np.abs(m).max())
        assert np.linalg.eigvalsh(m).min() > 0.0
        # Column j of M is the torque for qdd = e_j with no velocity, minus gravity (RNEA, not CRBA).
        cols = np.column_stack([idyn.torque(q, np.zeros(n), e) for e in np.eye(n)])
        cols -= idyn.gravity(q)[:, None]
        np.testing.assert_allclose(m, cols, rtol=0, atol=1e-10 * np.abs(m).max())


def test_mdot_minus_2c_is_skew_symmetric(idyn):
    """Mdot - 2C skew (passivity), Mdot by central differences along qd: M(q + h qd) - M(q - h qd)."""
    rng = np.random.default_rng(11)
    n, h = idyn.robot.nq, 1e-5
    for _ in range(10):
        q, qd = random_state(idyn.robot, rng)
        mdot = (idyn.mass_matrix(q + h * qd) - idyn.mass_matrix(q - h * qd)) / (2 * h)
        c = idyn.coriolis_matrix(q, qd)
        skew = mdot - 2 * c
        # Central-difference error h^2 M''' plus round-off 1e-16 |M| / h (measured: below
        # 3e-9 of the scale); 1e-7 of it is far below the O(1) error a wrong C would leave.
        tol = 1e-7 * max(np.abs(mdot).max(), np.abs(c).max())
        np.testing.assert_allclose(skew + skew.T, 0.0, rtol=0, atol=tol)
        # And C qd is the velocity torque of the RNEA.
        velocity = idyn.torque(q, qd, np.zeros(n)) - idyn.gravity(q)
        np.testing.assert_allclose(c @ qd, velocity, rtol=0, atol=1e-10 * max(1.0, np.abs(velocity).max()))


@pytest.mark.parametrize('force_base', [np.zeros(3), np.array([40.0, -25.0, -120.0])])
def test_power_balance_along_a_smooth_motion(idyn, force_base):
    """qd . tau = d/dt (KE + PE) for q(t) = q0 + a sin(w t + phi), by central differences in t.

    With a constant force F on the tool (base axes), the drives also do the work that F
    takes: tau includes -J^T F, and F's potential -F . p_tool is in the energy.
    """
    robot = idyn.robot
    rng = np.random.default_rng(12)
    n = robot.nq
    mid = 0.5 * (robot.limits.lower_rad + robot.limits.upper_rad)
    q0 = mid + rng.uniform(-0.3, 0.3, n)
    amp = rng.uniform(0.2, 0.6, n)
    omega = rng.uniform(1.0, 3.0, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    wrench = np.concatenate([force_base, np.zeros(3)])

    def state(t: float):
        arg = omega * t + phase
        return q0 + amp * np.sin(arg), amp * omega * np.cos(arg), -amp * omega**2 * np.sin(arg)

    dt = 1e-4
    for t in np.linspace(0.0, 2.0, 9):
        q, qd, qdd = state(t)
        power = qd @ idyn.torque(q, qd, qdd, wrench, WrenchFrame.BASE)
        later, earlier = state(t + dt), state(t - dt)
        de_dt = (energy(idyn, *later[:2], force_base) - energy(idyn, *earlier[:2], force_base)) / (2 * dt)
        # Central difference in t: error dt^2/6 E''' plus round-off 1e-16 E / dt (measured:
        # below 1e-8 of the power scale |qd| |tau|); 1e-6 of it leaves margin yet catches a
        # missing term (a wrong inertia or gravity shows at 1e-3 and more).
        scale = np.abs(qd) @ np.abs(idyn.torque(q, qd, qdd, wrench, WrenchFrame.BASE)) + 1.0
        assert power == pytest.approx(de_dt, abs=1e-6 * scale)


@pytest.mark.parametrize('frame', [WrenchFrame.TOOL, WrenchFrame.BASE])
def test_static_balance_is_gravity_minus_jacobian_transpose_wrench(idyn, frame):
    rng = np.random.default_rng(13)
    n = idyn.robot.nq
    for _ in range(5):
        q, _ = random_state(idyn.robot, rng)
        w = np.concatenate([rng.uniform(-200, 200, 3), rng.uniform(-40, 40, 3)])
        tau = idyn.torque(q, np.zeros(n), np.zeros(n), w, frame)
        expected = idyn.gravity(q) - idyn.tool_jacobian(q, frame).T @ w
        np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-10 * np.abs(expected).max())


def test_jacobian_matches_finite_differences_and_frames_agree(idyn):
    """J's linear rows are d p_tool / dq (base axes); a wrench in tool axes rotated to base axes
    gives the same torques, since J_tool^T w_tool = J_base^T (R w_tool)."""
    rng = np.random.default_rng(14)
    n, h = idyn.robot.nq, 1e-6
    q, _ = random_state(idyn.robot, rng)
    jac = idyn.tool_jacobian(q, WrenchFrame.BASE)
    fd = np.column_stack([(tool_pose(idyn, q + h * e).translation - tool_pose(idyn, q - h * e).translation) / (2 * h)
                          for e in np.eye(n)])
    np.testing.assert_allclose(jac[:3], fd, rtol=0, atol=1e-8)
    rot = tool_pose(idyn, q).rotation
    w_tool = np.concatenate([rng.uniform(-200, 200, 3), rng.uniform(-40, 40, 3)])
    w_base = np.concatenate([rot @ w_tool[:3], rot @ w_tool[3:]])
    zero = np.zeros(n)
    np.testing.assert_allclose(idyn.torque(q, zero, zero, w_tool, WrenchFrame.TOOL),
                               idyn.torque(q, zero, zero, w_base, WrenchFrame.BASE), rtol=0, atol=1e-9)


# RV12L numbers typed from shared/docs/rv12l-model.md, not read from the URDF: link masses
# (kg) of links 2..6 and the torch, and their COM distance (m) from joint 2 along the arm
# when it is stretched out horizontally (q2 = 90 deg): joint 3 is 0.703 m out, the wrist
# centre 0.703 + 0.608, tool0 0.133 beyond it, the torch COM 0.10 beyond tool0.
LINK_MASSES = np.array([45.0, 35.0, 14.0, 6.0, 1.0, 12.0])
LEVER_FROM_J2 = np.array([0.343, 0.703 + 0.05, 0.703 + 0.328, 1.311 + 0.03, 1.311 + 0.113, 1.444 + 0.10])
HORIZONTAL = np.radians([0.0, 90.0, 0.0, 0.0, 0.0, 0.0])


def test_rv12l_gravity_torques_by_hand():
    idyn = InverseDynamics(RobotModel(RV12L, payload=DEFAULT_TORCH))
    g = idyn.gravity(HORIZONTAL)
    # Joint 2 (axis +y) turning further lowers the arm, which lies along +x: dV/dq2 = -m g x.
    assert g[1] == pytest.approx(-G * LINK_MASSES @ LEVER_FROM_J2, rel=1e-12)
    assert g[1] == pytest.approx(-826.0, abs=0.5)  # the model notes' "about 826 N m"
    # Joint 3 (axis -y) at 0.703 m carries links 3..6 and the torch: the sign flips with the axis.
    assert g[2] == pytest.approx(G * LINK_MASSES[1:] @ (LEVER_FROM_J2[1:] - 0.703), rel=1e-12)
    assert g[0] == pytest.approx(0.0, abs=1e-9)  # joint 1's axis is vertical
    # Arm upright (q = 0): every COM on joint 2's vertical axis except link 1's, which
    # joint 2 does not carry, so no gravity torque on joints 2..6.
    np.testing.assert_allclose(idyn.gravity(np.zeros(6)), 0.0, atol=1e-9)


def test_pushing_down_on_the_tool_adds_to_the_holding_torque():
    idyn = InverseDynamics(RobotModel(RV12L, payload=DEFAULT_TORCH))
    zero = np.zeros(6)
    hold = idyn.torque(HORIZONTAL, zero, zero)
    push = 100.0  # N, straight down on the torch tip (base axes), e.g. leaning on the workpiece
    pushed = idyn.torque(HORIZONTAL, zero, zero, [0, 0, -push, 0, 0, 0], WrenchFrame.BASE)
    # Same sense as gravity: joint 2 holds more, by the push times tool0's lever of 1.444 m.
    assert pushed[1] < hold[1] < 0.0
    assert pushed[1] - hold[1] == pytest.approx(-push * 1.444, rel=1e-12)
    # Lifting the tool (environment pushes up) relieves joint 2 by the same amount.
    lifted = idyn.torque(HORIZONTAL, zero, zero, [0, 0, push, 0, 0, 0], WrenchFrame.BASE)
    assert lifted[1] - hold[1] == pytest.approx(push * 1.444, rel=1e-12)
    # A moment about base y on the tool is held by joints 2, 3, 5 (all along +-y here) alone.
    twist = idyn.torque(HORIZONTAL, zero, zero, [0, 0, 0, 0, 10.0, 0], WrenchFrame.BASE) - hold
    np.testing.assert_allclose(twist, [0, -10.0, 10.0, 0, 10.0, 0], atol=1e-9)
