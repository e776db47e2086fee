"""The initial-configuration advisor on the paper's example 3.3.2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rv12l_dynamics.planning.advisor import advise_seam
from rv12l_dynamics.planning.planner import PlanningError
from rv12l_dynamics.paper import SEAM_END as END, SEAM_Q0_JUMP_DEG as PAPER_Q1_DEG, SEAM_Q0_SMOOTH_DEG as PAPER_Q2_DEG, SEAM_START as START  # noqa: E501



@pytest.fixture(scope='module')
def advice(robot):
    return advise_seam(robot, *START, *END, 5.0, 0.01)


def _find(advice, q_deg):
    return min(advice.branches, key=lambda b: np.max(np.abs(np.degrees(b.q0_rad) - q_deg)))


def test_every_start_is_evaluated(advice):
    assert len(advice.branches) == 16  # 8 branches x 2 turns of joint 6
    assert len({b.branch for b in advice.branches}) == 8


def test_paper_vectors(advice):
    bad, good = _find(advice, PAPER_Q1_DEG), _find(advice, PAPER_Q2_DEG)
    assert not bad.ok and bad.jumps[0]['cause'] == 'joint_limit'
    assert bad.jumps[0]['time_s'] == pytest.approx(2.35)
    assert good.ok and good.jumps == []


def test_back_shoulder_always_jumps_front_down_never(advice):
    for b in advice.branches:
        if b.branch.startswith('back/'):
            assert not b.ok
        if b.branch.startswith('front/down/'):
            assert b.ok


def test_recommendation(advice):
    rec = advice.branches[advice.recommended]
    assert rec.ok and rec.speed_ok and rec.torque_ok
    assert advice.ranking[0] == advice.recommended
    assert rec.branch.startswith('front/')


def test_json(advice):
    d = json.loads(advice.to_json())
    assert {'branches', 'recommended'} <= set(d)
    b = d['branches'][0]
    assert {'q0', 'jumps', 'ok', 'peak_speed_rad_s', 'peak_torque_nm', 'peak_torque_rate_nm_s',
            'min_sigma', 'limit_hits'} <= set(b)
    assert isinstance(d['recommended'], int)


def test_none_when_every_branch_jumps(robot):
    # The wrist centre passes 2 cm from the joint 1 axis: joint 1 must turn ~180 deg in an
    # instant on every branch (shoulder singularity).
    a = advise_seam(robot, (0.5, 0.02, 1.5), (0, 0, 0), (-0.5, 0.02, 1.5), (0, 0, 0), 2.0, 0.02)
    assert a.recommended is None
    assert 'every start' in a.reason and 'singularity' in a.reason
    assert all(any(j['cause'] == 'singularity' for j in b.jumps) for b in a.branches)
    assert json.loads(a.to_json())['recommended'] is None


def test_bad_duration(robot):
    with pytest.raises(PlanningError):
        advise_seam(robot, *START, *END, 0.0, 0.01)


def test_shared_detector_runs_on_every_start(advice):
    bad, good = _find(advice, PAPER_Q1_DEG), _find(advice, PAPER_Q2_DEG)
    kinds = {(d['kind'], d['severity']) for d in bad.detections}
    assert ('branch_flip', 'ERROR') in kinds and ('torque_step', 'ERROR') in kinds
    flip = next(d for d in bad.detections if d['kind'] == 'branch_flip')
    assert flip['time_s'] == pytest.approx(bad.jumps[0]['time_s']) and flip['joint'] is None
    assert good.detections == [] and good.detector_errors == 0
    assert json.loads(advice.to_json())['branches'][0]['detections'] is not None


def test_detector_error_alone_makes_a_start_not_ok(robot):
    """No planner jump on a short, smooth seam, but a torque-step threshold no motion can
    meet: every start has detector ERRORs, so none is recommended, and the reason says why."""
    from rv12l_dynamics.engine.jumps import JumpThresholds

    strict = JumpThresholds.for_robot(robot, torque_step_nm=1e-6)
    a = advise_seam(robot, *START, (0.5, 0.3, 1.7), (30, 50, 60), 0.5, 0.05, thresholds=strict)
    assert all(b.jumps == [] for b in a.branches if b.branch.startswith('front/down/'))
    assert all(not b.ok and b.detector_errors > 0 for b in a.branches)
    assert a.recommended is None and 'jump detector errors: torque_step' in a.reason
    lenient = advise_seam(robot, *START, (0.5, 0.3, 1.7), (30, 50, 60), 0.5, 0.05)
    assert lenient.recommended is not None


def test_ranking_puts_detector_errors_after_clean_starts(advice, robot):
    from dataclasses import replace

    from rv12l_dynamics.planning.advisor import _score

    good = _find(advice, PAPER_Q2_DEG)
    flagged = replace(good, detections=[{'severity': 'ERROR', 'kind': 'torque_step'}])
    assert _score(good, robot.limits) < _score(flagged, robot.limits)
