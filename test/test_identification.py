"""Identification (issue 16) on synthetic bags: a ground-truth robot that differs from the
nominal model in every link's mass, centre of mass and inertia, in the payload and in
friction, recorded with noise on position, velocity and effort."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from rv12l_dynamics.cli import main
from rv12l_dynamics.identification.excitation import ExcitationLimits, FourierTrajectory, optimise
from rv12l_dynamics.identification.parameters import (
    Regressor, base_parameters, link_parameters, pseudo_inertia_basis, random_samples)
from rv12l_dynamics.identification.signals import IdentificationInputError, JointStateSeries, clean_stamps, estimate
from rv12l_dynamics.identification.synthetic import SensorNoise, TRUE_PAYLOAD, ground_truth, record_bag
from rv12l_dynamics.robot.friction import friction_torque
from rv12l_dynamics.robot.model import RobotModel

NOISE = SensorNoise()
EFFORT_SD = np.asarray(NOISE.effort_nm)
WRIST = np.array([False, False, False, True, True, True])


@pytest.fixture(scope='module')
def robot():
    return RobotModel.default()


def fourier(robot, seed: int, moving=None, scale: float = 0.3) -> FourierTrajectory:
    """A rest-to-rest Fourier motion with random coefficients around the middle of the ranges."""
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(2, robot.nq, 5)) * scale
    lv = np.arange(1, 6)
    a -= a.mean(axis=1, keepdims=True)
    b -= np.outer(b @ lv / (lv @ lv), lv)
    if moving is not None:
        a[~moving] = 0.0
        b[~moving] = 0.0
    mid = 0.5 * (robot.limits.lower_rad + robot.limits.upper_rad)
    return FourierTrajectory(mid, a, b, 8.0)


def bag(robot, path, truth, traj, duration=16.0, seed=0, **kw):
    return record_bag(truth, robot.joint_names, lambda t: traj.evaluate([t]), duration, path, NOISE,
                      rate_hz=200.0, seed=seed, **kw)


@pytest.fixture(scope='module')
def full_bags(robot, tmp_path_factory):
    d = tmp_path_factory.mktemp('ident')
    truth = ground_truth(robot)
    return (truth, bag(robot, d / 'fit', truth, fourier(robot, 1), duration=12.0),
            bag(robot, d / 'check', truth, fourier(robot, 2), duration=8.0, seed=1))


def identify_json(capsys, *args):
    assert main(['identify', *map(str, args), '--json']) == 0
    return json.loads(capsys.readouterr().out)


def fails(capsys, *args) -> str:
    assert main([*map(str, args)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_regressor_gives_rnea_plus_friction_and_base_parameters_the_same_torque(robot):
    reg = Regressor(robot.pin_model)
    lim = robot.limits
    base = base_parameters(reg, lim.lower_rad, lim.upper_rad, lim.velocity_rad_s)
    assert base.count == 48  # 36 inertial (a 6R arm with a vertical first axis) + 12 friction
    q, qd, qdd = random_samples(lim.lower_rad, lim.upper_rad, lim.velocity_rad_s, 20, seed=9)
    fc, fv = np.arange(1.0, 7.0), np.arange(2.0, 8.0)
    pi = np.concatenate([link_parameters(robot.pin_model), fc, fv])
    data = robot.new_data()
    tau = np.array([pin.rnea(robot.pin_model, data, *s) for s in zip(q, qd, qdd)]) + friction_torque(qd, fc, fv)
    rows = reg.rows(q, qd, qdd)
    np.testing.assert_allclose(rows @ pi, tau, atol=1e-9)
    np.testing.assert_allclose(rows[:, :, base.independent] @ base.beta(pi), tau, atol=1e-9)


@pytest.fixture(scope='module')
def identified(full_bags, tmp_path_factory):
    """`rv12l identify FIT --validate CHECK -o MODEL --json`: (its JSON, the model file)."""
    import contextlib
    import io

    _, fit, check = full_bags
    folder = tmp_path_factory.mktemp('model')
    model = folder / 'model.yaml'
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(['identify', str(fit), '--validate', str(check), '-o', str(model), '--json',
                     '--plot', str(folder / 'page.png')]) == 0
    return json.loads(out.getvalue()), model


def test_identified_residual_is_the_effort_noise_and_far_below_the_nominal(full_bags, identified):
    truth, _, _ = full_bags
    d, model = identified
    nominal = np.array(d['validation']['rms_nominal_nm'])
    ident = np.array(d['validation']['rms_identified_nm'])
    assert len(nominal) == len(ident) == 6
    # Per joint, the residual on a bag not fitted is the effort noise to within 10 % (the
    # resampling onto a uniform grid averages a little of it away: it may be below).
    np.testing.assert_array_less(ident, 1.10 * EFFORT_SD)
    np.testing.assert_array_less(0.85 * EFFORT_SD, ident)
    np.testing.assert_array_less(5.0 * ident, nominal)
    assert 1.0 < d['condition_number'] < 1e3
    np.testing.assert_allclose(d['friction']['coulomb_nm'], truth.coulomb_nm, rtol=0.1)
    np.testing.assert_allclose(d['friction']['viscous_nm_s_rad'], truth.viscous_nm_s_rad, rtol=0.15)
    assert all(p['std'] >= 0 for p in d['base_parameters'])
    assert d['model'] == str(model) and model.is_file()
    with open(d['plot'], 'rb') as page:  # the report page: measured, nominal, identified per joint
        assert page.read(8) == b'\x89PNG\r\n\x1a\n'


def test_physical_consistency_holds_on_the_identified_model(robot, identified):
    from rv12l_dynamics.identification import modelfile

    mf = modelfile.read(identified[1])
    # what was fitted: the links with the payload the file says was mounted on the last one
    fitted = link_parameters(modelfile.apply(mf, robot).pin_model)
    basis = pseudo_inertia_basis()
    for j in range(robot.nq):
        p = fitted[10 * j:10 * j + 10]
        assert np.linalg.eigvalsh(np.tensordot(p, basis, axes=1)).min() > 0.0
        body = pin.Inertia.FromDynamicParameters(p)
        assert body.mass > 0.0
        moments = np.linalg.eigvalsh(body.inertia)
        assert moments.min() > 0.0
        assert np.all(moments.sum() - moments >= moments - 1e-9)  # triangle inequality
    assert np.all(mf.coulomb_nm >= -1e-9) and np.all(mf.viscous_nm_s_rad >= -1e-9)


def test_payload_only_recovers_the_torch_from_a_wrist_motion(robot, tmp_path, capsys):
    truth = ground_truth(robot, arm_changed=False)
    wrist = bag(robot, tmp_path / 'wrist', truth, fourier(robot, 3, WRIST, scale=0.5), duration=12.0)
    d = identify_json(capsys, wrist, '--payload-only', '-o', tmp_path / 'payload.yaml')
    assert d['payload']['mass_kg'] == pytest.approx(TRUE_PAYLOAD.mass_kg, rel=0.02)
    np.testing.assert_allclose(d['payload']['com_m'], TRUE_PAYLOAD.com_m, atol=0.005)
    assert d['payload']['mass_std_kg'] < 0.1
    # the nominal model's torch is 12 kg: the estimate did not stay there
    assert abs(robot.payload.mass_kg - TRUE_PAYLOAD.mass_kg) > 2.0
    # the node and replay take the file as it is (-p payload_file:=), no copying into payload.*
    from rv12l_dynamics.bags.replay import NodeSetup

    loaded = NodeSetup.from_values({'payload_file': str(tmp_path / 'payload.yaml')}).robot.payload
    assert loaded.mass_kg == d['payload']['mass_kg'] and list(loaded.com_m) == d['payload']['com_m']
    np.testing.assert_array_equal(loaded.inertia_matrix, d['payload']['inertia_kgm2'])


def test_a_bag_without_efforts_is_refused_in_one_line(robot, tmp_path, capsys):
    from rv12l_dynamics.reference.synthbags import Recording, write_recording

    traj = fourier(robot, 4)
    plain = write_recording(Recording(robot.joint_names, states=lambda t: [x[0] for x in traj.evaluate([t])[:2]],
                                      states_duration_s=2.0), tmp_path / 'plain')
    line = fails(capsys, 'identify', plain)
    assert 'has no effort' in line and str(plain) in line


def test_efforts_of_the_wrong_length_are_refused(robot, tmp_path, capsys):
    from rv12l_dynamics.reference.synthbags import Recording, write_recording

    traj = fourier(robot, 4)
    short = write_recording(Recording(robot.joint_names, states_duration_s=2.0,
                                      states=lambda t: (*[x[0] for x in traj.evaluate([t])[:2]], np.zeros(5))),
                            tmp_path / 'short')
    line = fails(capsys, 'identify', short)
    assert '6 names, 6 positions and 5 efforts' in line


def test_too_little_motion_is_refused_naming_the_joints(robot, full_bags, tmp_path, capsys):
    truth, _, _ = full_bags
    still = np.array([True, True, False, False, False, False])
    slow = bag(robot, tmp_path / 'slow', truth, fourier(robot, 5, still, scale=0.2), duration=10.0)
    line = fails(capsys, 'identify', slow)
    assert 'do not excite the parameters' in line and 'condition number' in line
    assert 'joint_3' in line and 'joint_6' in line and 'joint_1 ' not in line


def test_gaps_are_said_and_each_stretch_is_used(robot, full_bags, tmp_path, capsys):
    truth, _, _ = full_bags
    gappy = bag(robot, tmp_path / 'gappy', truth, fourier(robot, 1), duration=12.0, gaps_s=[(5.0, 5.4), (9.0, 9.1)])
    assert main(['identify', str(gappy), '--json']) == 0
    out = capsys.readouterr()
    gap_lines = [w for w in out.err.splitlines() if 'gap' in w]
    assert len(gap_lines) == 1 and '2 gap(s)' in gap_lines[0] and 'longest 0.40' in gap_lines[0]
    d = json.loads(out.out)
    # the three stretches are fitted, each filtered on its own
    assert d['n_samples'] > 0.85 * 12.0 * 100
    np.testing.assert_allclose(d['friction']['coulomb_nm'], truth.coulomb_nm, rtol=0.1)


def test_stale_stamps_are_dropped_with_a_warning_and_all_stale_refused():
    t = np.arange(400) * 0.004 + 100.0
    t[100:110] = t[99]  # a driver republishing its last state
    q = np.sin(t)[:, None] * np.ones((1, 2))
    series = JointStateSeries('bagX', t, q, q)
    clean, warnings = clean_stamps(series)
    assert len(clean.stamp_s) == 390 and np.all(np.diff(clean.stamp_s) > 0)
    assert len(warnings) == 1 and 'bagX: 10 of 400 joint_states have a stale stamp' in warnings[0]
    stale = JointStateSeries('bagY', np.full(400, 5.0), q, q)
    with pytest.raises(IdentificationInputError, match='stale'):
        estimate(stale)
    with pytest.raises(IdentificationInputError, match='stamp is zero'):
        clean_stamps(JointStateSeries('bagZ', np.zeros(400), q, q))


def test_excitation_keeps_the_limits_starts_and_ends_at_rest_and_conditions_better(robot):
    lim = robot.limits
    clear = np.radians(5.0)
    limits = ExcitationLimits(lim.lower_rad + clear, lim.upper_rad - clear, 0.5 * lim.velocity_rad_s, np.full(6, 3.0))
    start = 0.5 * (lim.lower_rad + lim.upper_rad)
    ex = optimise(Regressor(robot.pin_model), limits, start, WRIST, period_s=8.0, harmonics=4, iterations=4)
    assert ex.condition_number < ex.initial_condition_number
    t = np.linspace(0.0, 8.0, 4001)
    q, qd, qdd = ex.trajectory.evaluate(t)
    tol = 1e-6
    assert np.all(q >= limits.lower_rad - tol) and np.all(q <= limits.upper_rad + tol)
    assert np.all(np.abs(qd) <= limits.velocity_rad_s + tol) and np.all(np.abs(qdd) <= 3.0 + tol)
    np.testing.assert_allclose(q[[0, -1]], [start, start], atol=1e-9)
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-9)
    np.testing.assert_allclose(qdd[[0, -1]], 0.0, atol=1e-9)
    np.testing.assert_array_equal(q[:, :3], np.broadcast_to(start[:3], (len(t), 3)))
    assert np.ptp(q[:, 3:], axis=0).min() > np.radians(10.0)


def test_excite_writes_a_bag_the_node_can_run(robot, tmp_path, capsys):
    from rv12l_dynamics.bags.replay import read_messages

    out = tmp_path / 'excite'
    assert main(['excite', '--joints', '4', '5', 'joint_6', '--iterations', '2', '--harmonics', '3',
                 '--period', '6', '--periods', '2', '-o', str(out), '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    assert d['excited'] == ['joint_4', 'joint_5', 'joint_6'] and d['condition_number'] > 1.0
    topics = {m[0] for m in read_messages(out)}
    assert topics == {'/joint_trajectory', '/joint_states'}
    line = fails(capsys, 'excite', '--joints', '7')
    assert "'7' is neither a joint number" in line


def test_point_with_the_identified_model_gives_the_true_robot_torques(robot, full_bags, identified, capsys):
    truth, _, _ = full_bags
    q_deg = [10, 30, -20, 10, 40, 5]
    q = np.radians(q_deg)
    true_tau = pin.rnea(truth.model, truth.model.createData(), q, np.zeros(6), np.zeros(6))
    nominal_tau = pin.rnea(robot.pin_model, robot.new_data(), q, np.zeros(6), np.zeros(6))
    assert main(['point', '--q', *map(str, q_deg), '--model', str(identified[1]), '--json']) == 0
    tau = np.array(json.loads(capsys.readouterr().out)['tau'])
    # gravity within 1 % of the largest true torque on every joint; the nominal model is 50 N m off
    np.testing.assert_allclose(tau, true_tau, atol=0.01 * np.abs(true_tau).max())
    assert np.abs(nominal_tau - true_tau).max() > 20.0
    # moving, the identified friction is in tau (not in the breakdown)
    assert main(['point', '--q', *map(str, q_deg), '--qd', '20', '-10', '0', '5', '0', '-30',
                 '--model', str(identified[1]), '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    qd = np.radians([20, -10, 0, 5, 0, -30])
    expected = friction_torque(qd, truth.coulomb_nm, truth.viscous_nm_s_rad)
    np.testing.assert_allclose(d['friction'], expected, rtol=0.05, atol=0.05)
    np.testing.assert_allclose(np.array(d['tau']) - sum(np.array(v) for v in d['terms'].values()), d['friction'],
                               atol=1e-9)
    line = fails(capsys, 'point', '--q', *map(str, q_deg), '--model', str(identified[1]), '--payload-mass', '5')
    assert '--model carries the payload' in line



def test_the_node_and_replay_load_the_model_file(robot, identified):
    """torque_node and replay build their robot with node_config.robot_from_params:
    NodeSetup.from_values is that build without ROS."""
    from rv12l_dynamics.bags.replay import NodeSetup
    from rv12l_dynamics.errors import InputError
    from rv12l_dynamics.identification import modelfile

    setup = NodeSetup.from_values({'model_file': str(identified[1])})
    expected = modelfile.apply(modelfile.read(identified[1]), robot)
    np.testing.assert_allclose(link_parameters(setup.robot.pin_model), link_parameters(expected.pin_model))
    assert not np.allclose(link_parameters(setup.robot.pin_model), link_parameters(robot.pin_model))
    with pytest.raises(InputError, match='model file /nonexistent.yaml: No such file'):
        NodeSetup.from_values({'model_file': '/nonexistent.yaml'})


def test_replay_with_the_model_file_adds_its_friction_to_the_feedforward(robot, identified, tmp_path):
    """torque_node's pipeline (replayed): with model_file, tau = the identified rigid-body torque
    (the breakdown) + the identified friction at the commanded velocity; friction_feedforward
    false leaves the rigid-body torque."""
    from rv12l_dynamics.bags.replay import ReplayOptions, replay_bag
    from rv12l_dynamics.identification import modelfile
    from rv12l_dynamics.reference.synthbags import Recording, write_recording

    traj = fourier(robot, 8, scale=0.1)
    t = np.arange(0.0, 2.0 + 1e-9, 0.02)
    goal = write_recording(Recording(robot.joint_names, t, *traj.evaluate(t), state_rate_hz=100.0), tmp_path / 'goal')
    mf = modelfile.read(identified[1])
    series = {}
    for on in (True, False):
        options = ReplayOptions(parameters={'model_file': str(identified[1]), 'friction_feedforward': on}, record=True)
        series[on] = replay_bag(goal, None, options).series
    for on, s in series.items():
        moving = np.flatnonzero((np.array(s.source) == 'trajectory') & (np.abs(s.qd_rad_s).max(axis=1) > 0.05))
        assert len(moving) > 50
        rigid = sum(s.terms_nm[k][moving] for k in ('inertial', 'coriolis_centrifugal', 'gravity', 'external'))
        friction = friction_torque(s.qd_rad_s[moving], mf.coulomb_nm, mf.viscous_nm_s_rad) if on else 0.0
        np.testing.assert_allclose(s.tau_nm[moving], rigid + friction, atol=1e-6)
    assert np.abs(series[True].tau_nm - series[False].tau_nm).max() > 10.0


def test_plan_with_the_model_file_includes_its_friction(robot, identified, capsys):
    from rv12l_dynamics.identification import modelfile
    from rv12l_dynamics.robot.dynamics import InverseDynamics

    seam = ['--start', '0.5', '0.4', '1.7', '30', '50', '60', '--end', '0.3', '-0.7', '1.9', '20', '-30', '50',
            '--duration', '2', '--dt', '0.02']
    assert main(['plan', *seam, '--model', str(identified[1]), '--json', '--samples']) == 0
    s = json.loads(capsys.readouterr().out)['samples']
    mf = modelfile.read(identified[1])
    arm = modelfile.apply(mf, robot)
    q, qd, qdd = (np.array(s[k]) for k in ('q_rad', 'qd_rad_s', 'qdd_rad_s2'))
    rigid = InverseDynamics(arm).torque_batch(q, qd, qdd)
    np.testing.assert_allclose(np.array(s['tau_nm']) - rigid, friction_torque(qd, mf.coulomb_nm, mf.viscous_nm_s_rad),
                               atol=1e-9)


def test_torque_node_commands_the_identified_model_with_its_friction(robot, identified, ros_env):
    """torque_node -p model_file:=MODEL.yaml, on measured states (no trajectory): the effort
    command is the identified arm's torque (with the default 12 kg torch parameters, the one
    the identification was given) plus the identified friction at the measured velocity."""
    from ros_peer import NodeProcess, Peer

    from rv12l_dynamics.identification import modelfile
    from rv12l_dynamics.robot.dynamics import InverseDynamics

    mf = modelfile.read(identified[1])
    arm = modelfile.apply(mf, robot)
    q, qd = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0]), np.array([0.2, -0.1, 0.1, 0.3, -0.2, 0.4])
    expected = InverseDynamics(arm).torque(q, qd, np.zeros(6)) + friction_torque(qd, mf.coulomb_nm,
                                                                                 mf.viscous_nm_s_rad)
    node = NodeProcess(ros_env, ['-p', f'model_file:={identified[1]}', '-p', 'joint_state_timeout_s:=2.0'])
    peer = Peer(int(ros_env['ROS_DOMAIN_ID']))
    try:
        def commanded():
            peer.publish_joint_state(robot.joint_names, q, qd)
            return len(peer.efforts) >= 3
        assert peer.wait_for(commanded, 30.0, 0.01), node.output()
        with peer.lock:
            last = np.array(peer.efforts[-1][1])
        np.testing.assert_allclose(last, expected, rtol=1e-9, atol=1e-9)
        assert np.abs(expected - InverseDynamics(arm).torque(q, qd, np.zeros(6))).max() > 10.0
    finally:
        peer.close()
        node.stop()


def test_validation_gives_contact_thresholds_tighter_than_the_nominal_default(robot, identified):
    """identify --validate reports contact thresholds for the node (issue 17): twice the
    largest residual of the node's observer on the validation bag, with the identified model
    and its friction; tighter than the nominal default (15 % of the effort limits)."""
    from rv12l_dynamics.identification import modelfile

    d, model = identified
    thr = np.array(d['validation']['contact_threshold_nm'])
    assert thr.shape == (6,) and np.all(thr > 0)
    nominal_thr = 0.15 * robot.limits.effort_nm
    # the identified model's thresholds are tighter than the nominal default on every joint
    np.testing.assert_array_less(thr, nominal_thr)
    assert modelfile.read(model).joint_names == robot.joint_names


def test_a_refused_plot_path_is_refused_before_anything_is_fitted_or_written(full_bags, tmp_path, capsys):
    """Review: `--plot README.md` ran the fit, wrote the model, then exited 2."""
    _, fit, check = full_bags
    notes = tmp_path / 'notes.md'
    notes.write_text('mine\n')
    model = tmp_path / 'model.yaml'
    assert main(['identify', str(fit), '--validate', str(check), '-o', str(model), '--plot', str(notes)]) == 2
    assert 'not a .png file' in capsys.readouterr().err
    assert not model.exists() and notes.read_text() == 'mine\n'


def test_force_replaces_only_a_plot_this_package_wrote(full_bags, tmp_path, capsys):
    """Review: any existing .png at --plot was replaced with --force (a photo of the user's):
    only a PNG carrying this package's mark is ours; checked before anything is fitted."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from rv12l_dynamics.bags.outputs import PNG_METADATA, png_foreign

    _, fit, check = full_bags
    photo, ours = tmp_path / 'photo.png', tmp_path / 'ours.png'
    fig = plt.figure()
    fig.savefig(photo)
    fig.savefig(ours, metadata=PNG_METADATA)
    plt.close(fig)
    before = photo.read_bytes()
    model = tmp_path / 'model.yaml'
    line = fails(capsys, 'identify', fit, '--validate', check, '-o', model, '--plot', photo, '--force')
    assert 'a PNG image this package did not write' in line and 'not replaced, force or not' in line
    assert photo.read_bytes() == before and not model.exists()
    assert png_foreign(ours) is None
    assert fails(capsys, 'identify', fit, '--validate', check, '--plot', ours).endswith(
        'already exists; pass --force to replace it')


@pytest.mark.parametrize('force', [False, True])
def test_the_plot_may_not_take_the_model_files_path(full_bags, tmp_path, capsys, force):
    """`-o same.png --plot same.png` wrote the model, then (with --force) replaced it with the
    plot, or (without) exited 2 with the model written: refused before anything is fitted."""
    _, fit, check = full_bags
    same = tmp_path / 'same.png'
    args = ['identify', str(fit), '--validate', str(check), '-o', str(same), '--plot', str(same)]
    assert main(args + ['--force'] * force) == 2
    assert 'is the --plot output' in capsys.readouterr().err
    assert not same.exists()


def test_the_plot_may_not_replace_the_model_it_was_given(full_bags, tmp_path, capsys):
    _, fit, check = full_bags
    model = tmp_path / 'model.png'  # (a model file is YAML whatever its name)
    model.write_bytes(b'mine\n')
    assert main(['identify', str(fit), '--validate', str(check), '--model', str(model), '--plot', str(model),
                 '--force']) == 2
    assert 'the input' in capsys.readouterr().err and model.read_bytes() == b'mine\n'


def _edited(identified, tmp_path, edit):
    import yaml

    doc = yaml.safe_load(identified[1].read_text())
    edit(doc)
    path = tmp_path / 'edited.yaml'
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _negative_mass(doc):
    link = doc['links']['joint_2']
    link['dynamic_parameters'] = [-v for v in link['dynamic_parameters']]


def _negative_friction(doc):
    doc['friction']['joint_2']['coulomb_nm'] = -500.0


@pytest.mark.parametrize('edit, reason', [(_negative_mass, 'the link of joint_2 is not physical: its mass is -'),
                                          (_negative_friction, 'friction of joint_2: coulomb_nm -500 is negative')])
def test_a_model_file_with_a_body_that_cannot_exist_is_refused(robot, identified, tmp_path, capsys, edit, reason):
    """A model file's link with a negative mass gave joint_2 -523 N m instead of -826 at q2 =
    90 deg, and a negative Coulomb friction -645 N m at 1 deg/s, silently (the URDF's are
    refused since issue 13): refused by the commands and by the node's model_file, one line."""
    from rv12l_dynamics.bags.replay import NodeSetup
    from rv12l_dynamics.errors import InputError

    path = _edited(identified, tmp_path, edit)
    line = fails(capsys, 'point', '--q', '0', '90', '0', '0', '0', '0', '--qd', '0', '1', '0', '0', '0', '0',
                 '--model', str(path))
    assert f'model file {path}: {reason}' in line, line
    with pytest.raises(InputError, match=reason):
        NodeSetup.from_values({'model_file': str(path)})


def test_a_model_file_giving_a_key_twice_is_refused(identified, tmp_path):
    """PyYAML keeps the last of two keys silently: a joint's friction written twice took the second."""
    from rv12l_dynamics.identification import modelfile

    text = identified[1].read_text()
    head, sep, tail = text.partition('friction:\n')
    path = tmp_path / 'twice.yaml'
    path.write_text(head + sep + '  joint_1:\n    coulomb_nm: 1.0\n    viscous_nm_s_rad: 1.0\n' + tail)
    with pytest.raises(modelfile.ModelFileError, match=r"key 'joint_1' given twice \(line \d+\)"):
        modelfile.read(path)


@pytest.mark.parametrize('extra, reason', [
    (['{fit}'], '{fit} is given twice (BAG and BAG): each bag once'),
    (['--validate', '{fit}'], '--validate {fit} is also a bag to fit: a validation needs a bag the fit did not see'),
    (['--validate', '{check}', '--validate', '{check}'], '{check} is given twice (--validate and --validate)'),
])
def test_a_bag_is_fitted_or_validated_on_once(full_bags, capsys, extra, reason):
    """`identify FIT FIT` weighed the bag double, `identify FIT --validate FIT` printed the fit's
    own residual as a validation: both silently."""
    _, fit, check = full_bags
    names = {'fit': fit, 'check': check}
    line = fails(capsys, 'identify', str(fit), *(e.format(**names) for e in extra))
    assert reason.format(**names) in line, line


def test_the_model_file_names_its_urdf_wherever_it_is_used_from(full_bags, tmp_path, monkeypatch, capsys):
    """`identify --urdf my.urdf -o models/m.yaml` stored `urdf: my.urdf`: from another folder the
    model then loaded no URDF, or another robot's my.urdf found there."""
    from rv12l_dynamics.identification import modelfile
    from rv12l_dynamics.robot.model import default_urdf_path

    _, fit, _ = full_bags
    (tmp_path / 'my.urdf').write_text(default_urdf_path().read_text())
    (tmp_path / 'models').mkdir()
    monkeypatch.chdir(tmp_path)
    assert main(['identify', str(fit), '--urdf', 'my.urdf', '-o', 'models/m.yaml']) == 0
    assert modelfile.read('models/m.yaml').urdf == str(tmp_path / 'my.urdf')
    monkeypatch.chdir(tmp_path / 'models')
    capsys.readouterr()
    assert main(['point', '--q', '0', '90', '0', '0', '0', '0', '--model', 'm.yaml']) == 0


def test_the_printed_node_commands_can_be_pasted(full_bags, tmp_path, capsys):
    """Review: identify printed `torque_node -p contact.threshold_nm:=[...]`, which rcl ignores
    without `--ros-args` (the node ran on the default thresholds, silently)."""
    _, fit, check = full_bags
    assert main(['identify', str(fit), '--validate', str(check), '-o', str(tmp_path / 'm.yaml')]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if 'torque_node' in ln]
    assert len(lines) == 2, lines  # the contact thresholds and the model file
    for line in lines:
        assert 'torque_node --ros-args -p ' in line, line


def _other_arm(tmp_path, name='other.urdf'):
    """The bundled RV12L with joint_3 0.05 m further out: another arm, the same joint names."""
    from rv12l_dynamics.robot.model import default_urdf_path

    text = default_urdf_path().read_text()
    head, sep, tail = text.partition('<joint name="joint_3"')
    origin = tail.index('xyz="') + len('xyz="')
    end = tail.index('"', origin)
    xyz = [float(v) for v in tail[origin:end].split()]
    xyz[0] += 0.05
    path = tmp_path / name
    path.write_text(head + sep + tail[:origin] + ' '.join(f'{v:g}' for v in xyz) + tail[end:])
    return path


def test_a_model_file_of_another_arm_is_refused_and_a_copy_of_its_urdf_is_not(identified, tmp_path, capsys):
    """The node and the commands never compared the model file's urdf: with the robot loaded:
    another arm of the same joint names took the identified inertias silently."""
    from rv12l_dynamics.bags.replay import NodeSetup
    from rv12l_dynamics.errors import InputError
    from rv12l_dynamics.robot.model import default_urdf_path

    other = _other_arm(tmp_path)
    model = str(identified[1])  # identified on the bundled RV12L (urdf: null)
    reason = ("was identified on another robot .*joint 'joint_3': origin xyz .* in the model's URDF, "
              ".* in the loaded robot's")
    with pytest.raises(InputError, match=reason):
        NodeSetup.from_values({'model_file': model, 'urdf_path': str(other)})
    with pytest.raises(InputError, match=reason):
        NodeSetup.from_values({'model_file': model, 'robot_description': other.read_text()})
    line = fails(capsys, 'point', '--q', '0', '90', '0', '0', '0', '0', '--urdf', str(other), '--model', model)
    assert 'identified on another robot' in line and "joint 'joint_3'" in line, line
    # A model naming the other arm's URDF, loaded on the bundled one: refused too.
    named = _edited(identified, tmp_path, lambda doc: doc.update(urdf=str(other)))
    with pytest.raises(InputError, match=f'urdf: {other}'):
        NodeSetup.from_values({'model_file': str(named)})
    gone = _edited(identified, tmp_path, lambda doc: doc.update(urdf=str(tmp_path / 'moved.urdf')))
    with pytest.raises(InputError, match=r'its urdf: cannot be checked .*URDF file not found: .*moved.urdf \(moved\?'):
        NodeSetup.from_values({'model_file': str(gone)})
    # The same robot from a copy elsewhere (robot_description, another path) is the same robot.
    copy = tmp_path / 'copy.urdf'
    copy.write_text(default_urdf_path().read_text())
    NodeSetup.from_values({'model_file': model, 'urdf_path': str(copy)})
    capsys.readouterr()
    assert main(['point', '--q', '0', '90', '0', '0', '0', '0', '--urdf', str(copy), '--model', model]) == 0


def _heavy_link(doc):
    link = doc['links']['joint_2']
    link['dynamic_parameters'] = [1e6 * v for v in link['dynamic_parameters']]


def _huge_friction(doc):
    doc['friction']['joint_2']['coulomb_nm'] = 1e308


def _huge_viscous(doc):
    doc['friction']['joint_5']['viscous_nm_s_rad'] = 1e4


@pytest.mark.parametrize('edit, reason', [
    (_heavy_link, r"the link of joint_2: its mass 4\.\d+e\+07 kg is beyond 10 times the URDF's \(45 kg\)"),
    (_huge_friction, r"friction of joint_2: coulomb_nm 1e\+308 N m is beyond the joint's effort limit"),
    (_huge_viscous, r"friction of joint_5: viscous_nm_s_rad at the velocity limit .* N m is beyond the joint's "
                    r"effort limit"),
])
def test_a_model_file_far_beyond_its_urdf_is_refused(identified, tmp_path, capsys, edit, reason):
    """1e6 times joint_2's link (a body that can exist) gave -1.5e8 N m, clamped; Coulomb
    friction 1e308 with clamp_efforts:=false put 1.2e308 N m on the wire: both accepted."""
    import re

    from rv12l_dynamics.bags.replay import NodeSetup
    from rv12l_dynamics.errors import InputError

    path = _edited(identified, tmp_path, edit)
    with pytest.raises(InputError, match=reason):
        NodeSetup.from_values({'model_file': str(path)})
    line = fails(capsys, 'point', '--q', '0', '90', '0', '0', '0', '0', '--model', str(path))
    assert re.search(reason, line), line


def test_torque_node_refuses_a_model_of_another_arm_and_clamp_efforts_false_at_start(identified, tmp_path, ros_env):
    """The node process itself (not only its configuration build): one line, exit status 2."""
    from ros_peer import NodeProcess

    other = _other_arm(tmp_path)
    code, lines = NodeProcess(ros_env, ['-p', f'model_file:={identified[1]}', '-p', f'urdf_path:={other}']).exit_lines()
    assert code == 2 and len(lines) == 1 and 'was identified on another robot' in lines[0], lines
    assert "joint 'joint_3': origin xyz" in lines[0], lines
    code, lines = NodeProcess(ros_env, ['-p', 'clamp_efforts:=false']).exit_lines()
    assert code == 2 and len(lines) == 1 and 'parameter clamp_efforts: must be true' in lines[0], lines


@pytest.mark.parametrize('damage', ['cut', 'page'])
def test_a_damaged_bag_is_refused_in_one_line(full_bags, tmp_path, capsys, damage):
    """A recording cut short (a recorder killed) or with a page of its storage overwritten:
    a traceback and exit 1 before (rosbags' AnyReaderError, sqlite's DatabaseError)."""
    import shutil

    damaged = tmp_path / 'damaged'
    shutil.copytree(full_bags[1], damaged)
    storage, = [p for p in damaged.iterdir() if p.suffix in ('.db3', '.mcap')]
    data = bytearray(storage.read_bytes())
    if damage == 'cut':
        data = data[:len(data) * 6 // 10]
    else:  # past the schema pages: the message rows
        data[len(data) // 2:len(data) // 2 + 8192] = b'\xa5' * 8192
    storage.write_bytes(bytes(data))
    line = fails(capsys, 'identify', damaged)
    assert line.startswith('rv12l identify: error: ') and str(damaged) in line and 'damaged' in line, line
