"""The one bag writer (bags/writer.py): its fast writes give the storage file rosbags'
Writer.write gives, byte for byte; any other rosbags version gets Writer.write itself; it
writes only where outputs.claim lets it, and leaves nothing half-written."""

from __future__ import annotations

from pathlib import Path
import re

import numpy as np
import pytest

from rv12l_dynamics.bags import writer as writer_mod
from rv12l_dynamics.bags.outputs import BAG, OutputError, claim
from rv12l_dynamics.bags.replay import read_messages
from rv12l_dynamics.bags.writer import BagWriter, BagWriterError, write_bag

REPO = Path(__file__).resolve().parent.parent
T0 = 1_700_000_000 * 1_000_000_000


def _fill(out: BagWriter, rng: np.random.Generator, n_cycles: int) -> None:
    """A few single messages, rows and many cycles (more than one MCAP chunk)."""
    a = out.connection('/a', 'std_msgs/msg/Float64MultiArray')
    b = out.connection('/b', 'sensor_msgs/msg/JointState')
    c = out.connection('/c', 'std_msgs/msg/Float64MultiArray')
    out.write('/d', 'std_msgs/msg/String', T0, b'\x00\x01\x00\x00\x03\x00\x00\x00hi\x00')
    out.write_rows([(b, T0 + 5, bytes(rng.integers(0, 255, 120, dtype=np.uint8))), (a, T0 + 5, b'x' * 9)])
    t = T0 + 10 + np.arange(n_cycles, dtype=np.int64) * 1_000_000
    arrays = [rng.integers(0, 255, (n_cycles, size), dtype=np.uint8) for size in (60, 180, 250)]
    out.write_cycles([a, b, c], t, arrays)
    out.write_rows([(c, int(t[-1]) + 1, b'tail')])
    out.write_cycles([a, c], t[-1:] + 2, [arrays[0][-1:], arrays[2][-1:]])


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_fast_writes_are_writer_write_byte_for_byte(storage, tmp_path):
    files = {}
    for fast in (True, False):
        path = tmp_path / ('fast' if fast else 'plain') / 'bag'
        path.parent.mkdir()
        with BagWriter(claim(path, BAG), storage, fast=fast) as out:
            assert out.fast == (storage if fast else None)
            _fill(out, np.random.default_rng(1), 4000)
        files[fast] = {p.name: p.read_bytes() for p in path.iterdir()}
        assert set(files[fast]) == {'metadata.yaml', f'bag_0.{"mcap" if storage == "mcap" else "db3"}'}
    assert files[True] == files[False]
    assert read_messages(tmp_path / 'fast' / 'bag') == read_messages(tmp_path / 'plain' / 'bag')
    assert len(read_messages(tmp_path / 'fast' / 'bag')) == 3 + 3 * 4000 + 1 + 2


def test_another_rosbags_version_writes_message_by_message(tmp_path, monkeypatch):
    monkeypatch.setattr(writer_mod, 'rosbags_version', lambda: '0.12.0')
    with BagWriter(claim(tmp_path / 'bag', BAG), 'mcap') as out:
        assert out.fast is None
        _fill(out, np.random.default_rng(1), 50)
    assert len(read_messages(tmp_path / 'bag')) == 3 + 3 * 50 + 1 + 2


def test_a_failed_write_leaves_nothing_and_the_old_bag(tmp_path):
    bag = write_bag(tmp_path / 'bag', [('/a', 'std_msgs/msg/String', T0, b'\x00\x01\x00\x00\x01\x00\x00\x00\x00')])
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    with pytest.raises(RuntimeError):
        with BagWriter(claim(bag, BAG, force=True), 'mcap') as out:
            out.write('/b', 'std_msgs/msg/String', T0, b'\x00\x01\x00\x00\x01\x00\x00\x00\x00')
            raise RuntimeError('stop')
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag']


def test_only_where_claim_allows(tmp_path):
    mine = tmp_path / 'notes'
    mine.mkdir()
    (mine / 'todo.txt').write_text('keep me')
    with pytest.raises(OutputError):
        write_bag(mine, [], force=True)
    assert (mine / 'todo.txt').read_text() == 'keep me'
    with pytest.raises(BagWriterError, match='storage'):
        BagWriter(claim(tmp_path / 'x', BAG), 'rosbag1')
    assert not any(tmp_path.glob('.x*'))


def test_runtime_code_does_not_import_the_reference_implementations():
    """cli/, planning/ and the rest of the runtime use none of reference/ (tests' and scripts')."""
    pkg = REPO / 'rv12l_dynamics'
    imports = re.compile(r'^\s*(from|import)\s+rv12l_dynamics\.reference\b', re.MULTILINE)
    offenders = [str(p.relative_to(REPO)) for p in pkg.rglob('*.py')
                 if p.parent.name != 'reference' and imports.search(p.read_text(encoding='utf-8'))]
    assert not offenders, offenders
