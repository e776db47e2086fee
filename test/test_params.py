"""The parameter table: the shipped params file comes from it, and it validates changes."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.robot.model import RobotModel
from rv12l_dynamics.engine.node_config import (
    config_from_params, default_values, full_parameter_table, thresholds_from_params)
from rv12l_dynamics.engine.params import params_yaml, validate_updates

CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'rv12l.yaml'


@pytest.fixture(scope='module')
def table():
    return full_parameter_table()


def test_shipped_params_file_is_the_table(table):
    assert CONFIG.read_text() == params_yaml(table), 'regenerate with: rv12l params --yaml > config/rv12l.yaml'


def test_params_file_parses_as_ros_params(table):
    doc = yaml.safe_load(CONFIG.read_text())
    flat = {}

    def walk(prefix, node):
        for key, value in node.items():
            if isinstance(value, dict):
                walk(f'{prefix}{key}.', value)
            else:
                flat[f'{prefix}{key}'] = value
    walk('', doc['/**/torque_node']['ros__parameters'])
    assert set(flat) == set(table)
    for name, value in flat.items():
        assert table[name].validate(value) == table[name].default


def test_every_parameter_is_documented(table):
    for spec in table.values():
        assert len(spec.description) > 20, spec.name


def test_defaults_build_the_pipeline_config(table):
    robot = RobotModel.default()
    values = default_values(table)
    cfg = config_from_params(values, robot)
    assert list(cfg.effort_limits_nm) == list(robot.limits.effort_nm)
    th = thresholds_from_params(values, robot)
    assert th.torque_step_nm['joint_2'] == pytest.approx(0.2 * 1200)


@pytest.mark.parametrize('updates, reason', [
    ({'payload.mass_kg': -2.0}, 'payload.mass_kg: must be from 0 to 1000 kg'),
    ({'payload.com_m': [0.0, 0.1]}, 'payload.com_m: must be 3 finite numbers'),
    ({'control_rate_hz': 100.0}, 'control_rate_hz is fixed at start-up'),
    ({'joint_state_timeout_s': 'soon'}, 'must be a float'),
    ({'jumps.torque_step_nm.joint_2': -1.0}, 'jumps.torque_step_nm.joint_2: must be positive'),
    ({'no_such_param': 1}, 'unknown parameter no_such_param'),
])
def test_invalid_updates_are_refused_with_a_reason(table, updates, reason):
    with pytest.raises(InputError, match=reason):
        validate_updates(table, updates)


def test_valid_updates_are_converted(table):
    assert validate_updates(table, {'payload.mass_kg': 5, 'wrench_timeout_s': 0}) == {
        'payload.mass_kg': 5.0, 'wrench_timeout_s': 0.0}


def test_undeclared_parameters_typos_in_per_joint_names_are_refused():
    import pytest

    from rv12l_dynamics.errors import InputError
    from rv12l_dynamics.robot.model import RobotModel
    from rv12l_dynamics.engine.node_config import full_parameter_table, undeclared_parameters

    robot = RobotModel.default()
    table = full_parameter_table(robot)
    assert undeclared_parameters(['use_sim_time', 'qos_overrides./x.publisher.depth', 'control_rate_hz',
                                  'start_type_description_service', 'foo'], table, robot) == ['foo']
    with pytest.raises(InputError, match='names no joint of the chain'):
        undeclared_parameters(['effort_limits_nm.joint1'], table, robot)
    with pytest.raises(InputError, match='names no joint of the chain'):
        undeclared_parameters(['jumps.velocity_rad_s.joint1'], table, robot)
    with pytest.raises(InputError, match='is not a jump threshold'):
        undeclared_parameters(['jumps.velocty_rad_s.joint_1'], table, robot)


# -- bounds and the run-time rules (issue 13, items 2 and 9) ---------------------------------

HUGE = 100_000


def test_every_parameter_is_bounded(table):
    """No parameter takes an unbounded value: strings and lists have a length cap (checked
    before the items), numbers a range. A 100 000-character hardware_id is refused."""
    for spec in table.values():
        default = spec.default
        if isinstance(default, bool):
            continue
        if isinstance(default, str):  # (robot_description: a URDF may be long, not unbounded)
            with pytest.raises(InputError, match=spec.name):
                spec.validate('x' * max(HUGE, (spec.max_len or 0) + 1))
        elif isinstance(default, list):
            with pytest.raises(InputError, match=f'{spec.name}: at most'):
                spec.validate([default[0]] * HUGE)
        else:
            for value in (type(default)(10**12), type(default)(-10**12)):
                with pytest.raises(InputError, match=spec.name):
                    spec.validate(value)
    with pytest.raises(InputError, match='diagnostics.hardware_id: at most 256 characters'):
        validate_updates(table, {'diagnostics.hardware_id': 'x' * HUGE})
    with pytest.raises(InputError, match='diagnostics.period_s: must be from 0.05'):
        validate_updates(table, {'diagnostics.period_s': 1e-9})


def test_a_refused_huge_value_gives_a_short_reason(table):
    with pytest.raises(InputError) as err:
        validate_updates(table, {'payload.mass_kg': 'x' * HUGE})
    assert len(str(err.value)) < 200


SAFETY_FIXED = ('clamp_efforts', 'stale_behavior', 'command_source', 'control_rate_hz', 'cycle_trigger',
                'robot_description', 'urdf_path', 'model_file', 'friction_feedforward', 'gravity_m_s2', 'joints')
FREE_AT_RUN_TIME = ('payload.mass_kg', 'payload.com_m', 'payload.inertia_kgm2', 'diagnostics.period_s',
                    'diagnostics.hardware_id')
"""What may change at run time in either direction: the torch (a tool change), and how the
node reports. Every other parameter is fixed at start-up or may only be made stricter."""


def test_what_can_make_the_output_less_safe_is_fixed_at_start_up(table):
    for name in SAFETY_FIXED:
        assert table[name].read_only, name
        with pytest.raises(InputError, match=f'{name} is fixed at start-up'):
            validate_updates(table, {name: table[name].default})
    for name, spec in table.items():
        assert spec.read_only or spec.tighter or name in FREE_AT_RUN_TIME, name


@pytest.mark.parametrize('name, start_up, stricter, looser', [
    ('effort_limits_nm.joint_2', 1000.0, 900.0, 1100.0),
    ('effort_limit_scale', 0.8, 0.5, 0.9),
    ('joint_state_timeout_s', 0.1, 0.05, 0.0),  # 0 disables: the loosest
    ('wrench_timeout_s', 0.0, 0.5, None),  # started off: anything is stricter
    ('jumps.torque_step_nm.joint_2', 240.0, 100.0, 300.0),
    ('jumps.limit_margin_rad.joint_3', 0.1, 0.2, 0.05),  # a wider margin warns sooner
    ('preview.on_jump', 'warn', 'reject', None),
    ('preview.on_jump', 'reject', 'reject', 'warn'),  # started rejecting: it may not stop
])
def test_run_time_changes_may_only_tighten_the_start_up_value(table, name, start_up, stricter, looser):
    values = {**default_values(table), name: start_up}
    assert validate_updates(table, {name: stricter}, values) == {name: stricter}
    assert validate_updates(table, {name: start_up}, values) == {name: start_up}
    if looser is not None:
        with pytest.raises(InputError, match=f'{name}: .* would loosen the start-up value'):
            validate_updates(table, {name: looser}, values)


def test_jump_threshold_directions_name_real_thresholds():
    from dataclasses import fields

    from rv12l_dynamics.engine.jumps import JumpThresholds
    from rv12l_dynamics.engine.node_config import _STRICTER_HIGHER

    assert _STRICTER_HIGHER <= {f.name for f in fields(JumpThresholds)}


def test_use_sim_time_is_fixed_at_start_up():
    from rv12l_dynamics.engine.node_config import refuse_fixed_ros_parameters

    refuse_fixed_ros_parameters({'use_sim_time': False, 'payload.mass_kg': 3.0}, {'use_sim_time': False})
    with pytest.raises(InputError, match='use_sim_time is fixed at start-up \\(started with false'):
        refuse_fixed_ros_parameters({'use_sim_time': True}, {'use_sim_time': False})


@pytest.mark.parametrize('text, value', [('1e9', 1e9), ('5e0', 5.0), ('1.0e9', 1e9), ('-2E-3', -0.002), ('.5e3', 500.0),
                                         ('[1e-300, 1.0]', [1e-300, 1.0]), ('1.5', 1.5), ('3', 3), ('1e', '1e')])
def test_replay_types_numbers_with_an_exponent_as_the_node_does(text, value, tmp_path):
    """rcl reads `-p contact.hold_s:=1e9` as a double (the node: "must be from 0 to 1 s"), PyYAML
    as a string (replay: "must be a float, got '1e9'"; `payload.mass_kg:=5e0` ran on the node and
    was refused by replay); the same in a params file."""
    from rv12l_dynamics.bags.replay import parse_param
    from rv12l_dynamics.engine.params_file import values_for

    assert parse_param(f'x:={text}') == ('x', value)
    path = tmp_path / 'params.yaml'
    path.write_text(f'/**:\n  ros__parameters:\n    x: {text}\n')
    assert values_for(path, '/torque_node')[0] == {'x': value}


def test_clamp_efforts_false_is_refused_at_start_up():
    """clamp_efforts:=false published torques beyond the effort limits (1.2e308 N m on both
    outputs from a model file's friction 1e308): the brief's rule (no over-limit torque on the
    wire) wins, for the node and replay alike (NodeSetup builds their configuration)."""
    from rv12l_dynamics.bags.replay import NodeSetup

    with pytest.raises(InputError, match='parameter clamp_efforts: must be true: no torque beyond an effort limit'):
        NodeSetup.from_values({'clamp_efforts': False})
    NodeSetup.from_values({'clamp_efforts': True})


@pytest.mark.parametrize('gravity', [[0.0, 0.0, -98.0665], [0.0, 0.0, -0.980665], [0.0, 0.0, 0.0], [-9.8, 0.0, -9.8]])
def test_a_gravity_no_earth_cell_has_is_refused(gravity):
    """gravity_m_s2 a decimal point off, zero, or a mount's two components both whole: the
    node and replay computed 10 times (or none of) the arm's gravity torques, silently (each
    component within +-100 was all that was checked). A wall or ceiling mount turns the vector;
    its length stays Earth's."""
    from rv12l_dynamics.bags.replay import NodeSetup

    with pytest.raises(InputError, match=r'parameter gravity_m_s2: its length must be Earth.s gravity'):
        NodeSetup.from_values({'gravity_m_s2': gravity})
    NodeSetup.from_values({'gravity_m_s2': [0.0, 9.81, 0.0]})  # a wall mount
    NodeSetup.from_values({'gravity_m_s2': [0.0, 0.0, 9.80665]})  # a ceiling mount


@pytest.mark.parametrize('text, message', [
    # rcl keeps the last: the node ran at 5 Hz, replay too, without a word
    ('torque_node:\n  ros__parameters:\n    control_rate_hz: 500.0\n    control_rate_hz: 5.0\n',
     "key 'control_rate_hz' given twice (line 4)"),
    ('torque_node:\n  ros__parameters:\n    effort_limits_nm:\n      joint_2: 900.0\n'
     '    effort_limits_nm:\n      joint_3: 400.0\n', "key 'effort_limits_nm' given twice (line 5)"),
    # rcl refuses it ("Cannot have a value before ros__parameters"); replay ignored it
    ('torque_node:\n  ros__parameters:\n    control_rate_hz: 500.0\n  control_rate_hz: 5.0\n',
     "section 'torque_node' gives control_rate_hz beside its ros__parameters"),
    # seven lines of PyYAML's report before
    ('torque_node:\n  ros__parameters:\n    control_rate_hz: [1, 2\n', 'is not valid YAML: line 4'),
])
def test_a_params_file_mistake_is_one_line(tmp_path, text, message):
    from rv12l_dynamics.bags.replay import ReplayError, load_params_file

    path = tmp_path / 'p.yaml'
    path.write_text(text)
    with pytest.raises(ReplayError) as err:
        load_params_file(path)
    assert message in str(err.value) and len(str(err.value).splitlines()) == 1, str(err.value)


@pytest.mark.parametrize('text, message', [
    ('payload.com_m:={a: 1, a: 2}', "key 'a' given twice"),  # a traceback before
    ('payload.com_m:=[1, 2', 'is not valid YAML: line 1, column 6'),  # seven lines before
])
def test_a_bad_param_value_is_one_line(text, message):
    from rv12l_dynamics.bags.replay import ReplayError, parse_param

    with pytest.raises(ReplayError) as err:
        parse_param(text)
    assert message in str(err.value) and len(str(err.value).splitlines()) == 1, str(err.value)
