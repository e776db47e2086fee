"""The README and docs/ report what the commands print: every `$ rv12l ...` example and every
generated section is rerun here (scripts/update_readme.py regenerates them, with the same functions)."""

from __future__ import annotations

from pathlib import Path
import re
import sys

import pytest

from rv12l_dynamics.cli.params import params_markdown
from rv12l_dynamics.engine.node_config import full_parameter_table

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'scripts'))
import update_readme as docs  # noqa: E402

EXAMPLES = [(path.relative_to(REPO).as_posix(), command, shown)
            for path in docs.documents() for command, shown in docs.examples(path.read_text())]
SECTIONS = [(path.relative_to(REPO).as_posix(), command, text)
            for path in docs.documents() for command, text in docs.generated(path.read_text())]


@pytest.mark.parametrize('doc, command, shown', EXAMPLES, ids=[f'{d}: {c[:60]}' for d, c, _ in EXAMPLES])
def test_readme_example_output_is_what_the_command_prints(doc, command, shown):
    assert shown == docs.example_output(command, shown), f'{doc}: rerun scripts/update_readme.py'


@pytest.mark.parametrize('doc, command, text', SECTIONS, ids=[f'{d}: {c}' for d, c, _ in SECTIONS])
def test_generated_section_is_what_the_command_prints(doc, command, text):
    assert text == docs.section(command), f'{doc}: rerun scripts/update_readme.py'


def test_readme_has_the_papers_examples():
    """The paper's 3.3.1 instant and 3.3.2 seam with its advice are shown, and checked, in
    docs/paper.md; the README's quick start shows a checked command of its own."""
    paper = [c for d, c, _ in EXAMPLES if d == 'docs/paper.md']
    assert any('--pose 0.3 -0.6 1.8 20 40 60' in c for c in paper)
    assert any('--initial -130.02 -2.95 70.594' in c for c in paper)
    assert any('--initial 49.977 67.675 70.594' in c for c in paper)
    assert any('--advise' in c for c in paper)
    assert any(d == 'README.md' for d, _, _ in EXAMPLES)


def test_the_parameter_table_is_generated():
    assert ('docs/torque_node.md', 'rv12l params --markdown') in [(d, c) for d, c, _ in SECTIONS]


def test_elision_keeps_the_opening_and_closing_lines():
    out = ['a', 'b', 'c', 'd', 'e']
    assert docs.as_shown(out, ['a', '...', 'e']) == ['a', '...', 'e']
    assert docs.as_shown(out, ['x', 'y', '...']) == ['a', 'b', '...']
    assert docs.as_shown(out, ['x']) == out


def test_the_parameter_table_has_one_row_of_four_cells_per_parameter():
    """A `|` in a description or a default is escaped, so that no row splits into more cells."""
    table = full_parameter_table()
    rows = params_markdown(table).rstrip('\n').split('\n')[2:]
    assert len(rows) == len(table)
    assert all(len(re.split(r'(?<!\\)\|', row)) == 6 for row in rows)
    assert any('\\|' in row for row in rows)
