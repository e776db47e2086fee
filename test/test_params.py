"""The parameter table: the shipped params file comes from it, and it validates changes."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.model import RobotModel
from rv12l_dynamics.node_config import (
    config_from_params, default_values, full_parameter_table, thresholds_from_params)
from rv12l_dynamics.params import params_yaml, validate_updates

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
    ({'payload.mass_kg': -2.0}, 'payload.mass_kg: must be a finite number >= 0'),
    ({'payload.com_m': [0.0, 0.1]}, 'payload.com_m: must be 3 finite numbers'),
    ({'control_rate_hz': 100.0}, 'control_rate_hz is read-only'),
    ({'command_source': 'magic'}, 'must be one of auto, trajectory, measured'),
    ({'joint_state_timeout_s': 'soon'}, 'must be a float'),
    ({'jumps.torque_step_nm.joint_2': -1.0}, None),
    ({'no_such_param': 1}, 'unknown parameter no_such_param'),
])
def test_invalid_updates_are_refused_with_a_reason(table, updates, reason):
    if reason is None:
        checked = validate_updates(table, updates)  # the table only checks the type ...
        with pytest.raises(InputError, match='torque_step_nm.joint_2 must be positive'):
            thresholds_from_params({**default_values(table), **checked}, RobotModel.default())  # ... the detector the value
        return
    with pytest.raises(InputError, match=reason):
        validate_updates(table, updates)


def test_valid_updates_are_converted(table):
    assert validate_updates(table, {'payload.mass_kg': 5, 'wrench_timeout_s': 0}) == {
        'payload.mass_kg': 5.0, 'wrench_timeout_s': 0.0}


def test_undeclared_parameters_typos_in_per_joint_names_are_refused():
    import pytest

    from rv12l_dynamics.errors import InputError
    from rv12l_dynamics.model import RobotModel
    from rv12l_dynamics.node_config import full_parameter_table, undeclared_parameters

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
