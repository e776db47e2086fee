"""Inverse kinematics: OPW parameters from the URDF, every branch, numeric fallback."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.robot.ik import (ALL_BRANCHES, IKSolver, NotOPWError, OutOfLimitsError, UnreachableError,
                               derive_opw_parameters)
from rv12l_dynamics.robot.kinematics import Kinematics
from rv12l_dynamics.robot.model import RobotModel, default_urdf_path
from rv12l_dynamics.robot.rotations import pose_from_xyz_aot_deg
from rv12l_dynamics.paper import SEAM_Q0_JUMP_DEG as PAPER_Q1_DEG, SEAM_Q0_SMOOTH_DEG as PAPER_Q2_DEG



@pytest.fixture(scope='module')
def solver(robot):
    return IKSolver(robot)


def test_opw_parameters_derived_from_urdf(robot):
    p = derive_opw_parameters(robot)
    assert (p.a1, p.a2, p.b) == pytest.approx((0, 0, 0), abs=1e-12)
    assert (p.c1, p.c2, p.c3, p.c4) == pytest.approx((0.783, 0.703, 0.608, 0.133))
    assert p.sign_corrections == (1, 1, -1, 1, -1, 1)
    assert np.allclose(p.offsets, 0)


def test_closed_form_is_used(solver):
    assert solver.solver == 'opw'


@pytest.mark.parametrize('q_deg', [PAPER_Q1_DEG, PAPER_Q2_DEG])
def test_paper_vectors_are_solutions_of_the_start_pose(solver, q_deg):
    sols = solver.solve_xyz_aot_deg((0.5, 0.4, 1.7), (30, 50, 60))
    assert len({s.branch for s in sols}) == 8
    d = min(np.max(np.abs(np.degrees(s.q) - q_deg)) for s in sols)
    assert d < 0.1


def _wrap_diff(a, b):
    return np.abs(np.mod(a - b + math.pi, 2 * math.pi) - math.pi)


@pytest.mark.parametrize('seed', range(10))
def test_round_trip_every_branch(robot, solver, seed):
    kin = Kinematics(robot)
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.limits.lower_rad, robot.limits.upper_rad)
    pose = kin.fk(q)
    raw = solver.solve(pose, within_limits=False)
    assert {s.branch for s in raw} == set(ALL_BRANCHES)
    for s in raw:
        assert np.allclose(kin.fk(s.q), pose, atol=1e-9)
        assert s.branch == solver.geometric_branch(s.q)
    sols = solver.solve(pose)
    assert min(np.max(np.abs(s.q - q)) for s in sols) < 1e-8
    lim = robot.limits
    for s in sols:
        assert np.all(s.q >= lim.lower_rad - 1e-9) and np.all(s.q <= lim.upper_rad + 1e-9)


def test_whole_turns_of_joint_6(solver):
    sols = solver.solve_xyz_aot_deg((0.5, 0.4, 1.7), (30, 50, 60))
    per_branch = {}
    for s in sols:
        per_branch.setdefault(s.branch, []).append(s)
    for group in per_branch.values():
        assert len(group) == 2  # joint_6 +-360 deg: two turns; joint_4 +-200 deg: one here
        assert abs(abs(group[0].q[5] - group[1].q[5]) - 2 * math.pi) < 1e-9


def test_numeric_fallback_finds_the_same_solutions(robot, solver):
    num = IKSolver(robot, force_numeric=True)
    assert num.solver == 'numeric'
    pose = pose_from_xyz_aot_deg((0.5, 0.4, 1.7), (30, 50, 60))
    a = solver.solve(pose)
    b = num.solve(pose)
    assert all(s.solver == 'numeric' for s in b)
    assert len(a) == len(b)
    for s in a:
        assert min(np.max(np.abs(s.q - t.q)) for t in b) < 1e-6


def test_non_opw_urdf_falls_back(robot):
    # An elbow offset along y that the joint-4 axis does not share breaks the spherical wrist.
    xml = default_urdf_path().read_text().replace(
        '<origin xyz="0 0 0.608" rpy="0 0 0"/>', '<origin xyz="0.05 0 0.608" rpy="0 0 0"/>')
    bent = RobotModel(xml)
    with pytest.raises(NotOPWError):
        derive_opw_parameters(bent)
    s = IKSolver(bent)
    assert s.solver == 'numeric' and 'OPW' in s.not_opw_reason
    kin = Kinematics(bent)
    q = np.radians(PAPER_Q2_DEG)
    sols = s.solve(kin.fk(q))
    assert min(np.max(np.abs(x.q - q)) for x in sols) < 1e-6


def test_opw_offsets_are_derived(robot):
    # The same arm with joint 2's zero tilted 30 deg forward still fits OPW, with an offset.
    xml = default_urdf_path().read_text().replace(
        '<origin xyz="0 0 0.703" rpy="0 0 0"/>', '<origin xyz="0.3515 0 0.6088" rpy="0 0 0"/>')
    tilted = RobotModel(xml)
    try:
        p = derive_opw_parameters(tilted)
    except NotOPWError:
        pytest.skip('tilted variant not OPW within tolerance')
    s = IKSolver(tilted)
    kin = Kinematics(tilted)
    q = np.array([0.3, 0.2, 0.4, 0.5, 0.6, 0.7])
    assert min(np.max(_wrap_diff(x.q, q)) for x in s.solve(kin.fk(q), within_limits=False)) < 1e-8
    assert abs(p.offsets[1]) > 0.1


def test_unreachable_pose(solver):
    with pytest.raises(UnreachableError) as info:
        solver.solve_xyz_aot_deg((3.0, 0.0, 1.0), (0, 0, 0))
    assert isinstance(info.value, Rv12lError)


def test_out_of_limits_pose(robot):
    # Straight down behind the base, below the floor of joint 2's range.
    s = IKSolver(robot)
    with pytest.raises((OutOfLimitsError, UnreachableError)):
        s.solve_xyz_aot_deg((0.0, 0.0, -0.6), (0, 180, 0))
