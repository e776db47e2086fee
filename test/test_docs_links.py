"""Every relative link of README.md and docs/*.md points to a file that exists, and its
`#anchor` to a heading of that file (GitHub's heading ids)."""

from __future__ import annotations

from pathlib import Path
import re
import sys

import pytest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'scripts'))
from update_readme import documents  # noqa: E402

LINK = re.compile(r'\[[^\]]*\]\(([^)\s]+)\)')
FENCE = re.compile(r'^```.*?^```', re.S | re.M)


def heading_ids(text: str) -> set[str]:
    """The anchors GitHub gives a Markdown file's headings: lower case, punctuation but `-` and
    `_` dropped, spaces to `-`, a repeated one suffixed -1, -2, ..."""
    ids: set[str] = set()
    for title in re.findall(r'^#{1,6} +(.+?) *#* *$', FENCE.sub('', text), flags=re.M):
        slug = re.sub(r'[^\w\- ]', '', title.lower()).replace(' ', '-')
        n, candidate = 0, slug
        while candidate in ids:
            n += 1
            candidate = f'{slug}-{n}'
        ids.add(candidate)
    return ids


def links(path: Path) -> list[str]:
    """The relative link targets of a Markdown file, outside code blocks."""
    return [t for t in LINK.findall(FENCE.sub('', path.read_text()))
            if not re.match(r'[a-z][a-z0-9+.-]*:', t)]


LINKS = [(path, target) for path in documents() for target in links(path)]


@pytest.mark.parametrize('path, target', LINKS, ids=[f'{p.relative_to(REPO)} -> {t}' for p, t in LINKS])
def test_relative_link_points_to_an_existing_file_and_anchor(path, target):
    name, _, anchor = target.partition('#')
    dest = (path.parent / name).resolve() if name else path
    assert dest.exists(), f'{path.relative_to(REPO)}: {target}: no such file'
    if anchor:
        assert dest.suffix == '.md', f'{path.relative_to(REPO)}: {target}: an anchor into a file that is not Markdown'
        assert anchor in heading_ids(dest.read_text()), \
            f'{path.relative_to(REPO)}: {target}: no heading with that anchor in {dest.relative_to(REPO)}'


def test_every_doc_is_linked_from_the_readme():
    linked = {(REPO / t.partition('#')[0]).resolve() for t in links(REPO / 'README.md')}
    assert [p.name for p in documents()[1:] if p.resolve() not in linked] == []


def test_heading_ids_follow_github():
    ids = heading_ids("# A `rv12l` command: plan --retime\n## The trajectory (issue 15, fifth session)\n## Limits\n## Limits\n"
                      "```\n# not a heading\n```\n")
    assert ids == {'a-rv12l-command-plan---retime', 'the-trajectory-issue-15-fifth-session', 'limits', 'limits-1'}
