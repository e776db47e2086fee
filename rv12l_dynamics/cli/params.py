"""`rv12l params`: the torque_node parameters, as a listing, a Markdown table or the documented YAML file."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
import json
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the command line starts without the engine's imports
    from rv12l_dynamics.engine.params import ParamSpec


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'params', help="list torque_node's parameters, or write config/rv12l.yaml",
        description="torque_node's parameters with their defaults and descriptions. --yaml prints "
                    'the parameters file that --ros-args --params-file reads (config/rv12l.yaml '
                    'is this output).')
    form = p.add_mutually_exclusive_group()
    form.add_argument('--yaml', action='store_true', help='print the documented parameters file')
    form.add_argument('--markdown', action='store_true',
                      help="print a Markdown table (docs/torque_node.md's parameter table is this output)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rv12l_dynamics.engine.node_config import full_parameter_table
    from rv12l_dynamics.engine.params import params_yaml

    table = full_parameter_table()
    if args.yaml:
        print(params_yaml(table), end='')
        return 0
    if args.markdown:
        print(params_markdown(table), end='')
        return 0
    for spec in table.values():
        rule = f'  [{spec.runtime_rule}]' if spec.runtime_rule else ''
        print(f'{spec.name} = {json.dumps(spec.default)}{rule}\n    {spec.description}')
    return 0


def params_markdown(table: Mapping[str, ParamSpec]) -> str:
    """The parameter table as Markdown: name, default, run-time rule, description."""
    def cell(text: str) -> str:
        return text.replace('|', '\\|')

    rows = ['| parameter | default | at run time | description |', '|---|---|---|---|']
    for spec in table.values():
        rows.append(f'| `{spec.name}` | `{cell(json.dumps(spec.default))}` | '
                    f'{cell(spec.runtime_rule or "free, within its bounds")} | {cell(spec.description)} |')
    return '\n'.join(rows) + '\n'
