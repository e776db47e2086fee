"""`rv12l params`: the torque_node parameters, as a table or as the documented YAML file."""

from __future__ import annotations

import argparse
import json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'params', help="list torque_node's parameters, or write config/rv12l.yaml",
        description="torque_node's parameters with their defaults and descriptions. --yaml prints "
                    'the parameters file that --ros-args --params-file reads (config/rv12l.yaml '
                    'is this output).')
    p.add_argument('--yaml', action='store_true', help='print the documented parameters file')
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rv12l_dynamics.engine.node_config import full_parameter_table
    from rv12l_dynamics.engine.params import params_yaml

    table = full_parameter_table()
    if args.yaml:
        print(params_yaml(table), end='')
        return 0
    for spec in table.values():
        rule = f'  [{spec.runtime_rule}]' if spec.runtime_rule else ''
        print(f'{spec.name} = {json.dumps(spec.default)}{rule}\n    {spec.description}')
    return 0
