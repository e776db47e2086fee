"""rv12l_dynamics.bags.bagread yields what rosbags' AnyReader yields: the same messages, in the
same order, and the same error after the same messages when the storage is damaged."""

from __future__ import annotations

import functools
from pathlib import Path
import shutil

import numpy as np
import pytest

from rv12l_dynamics.bags.bagread import bulk_messages
from rv12l_dynamics.reference.synthbags import Recording, write_recording

REPO = Path(__file__).resolve().parent.parent
BAGS = REPO / 'bags'
NAMES = tuple(f'joint_{i}' for i in range(1, 7))


@functools.cache
def _ts():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _sine(t_s: float):
    w = np.arange(1, 7) * 0.3
    return np.sin(w * t_s), w * np.cos(w * t_s)


def both_ways(bag: Path, topics: set[str] | None = None):
    """(rosbags' messages, error) and (bagread's messages, error); messages as (topic, t, bytes)."""
    from rosbags.highlevel import AnyReader

    out = []
    for bulk in (False, True):
        with AnyReader([bag], default_typestore=_ts()) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            if bulk:
                it = bulk_messages(reader, conns)
                assert it is not None
            else:
                it = ((c.topic, t, raw) for c, t, raw in reader.messages(connections=conns))
            got, err = [], None
            try:
                for topic, t, raw in it:
                    got.append((topic, t, bytes(raw)))
            except Exception as e:  # noqa: BLE001 - the storage's own errors, compared below
                err = (type(e), str(e))
            out.append((got, err))
    return out


def assert_same(bag: Path, topics: set[str] | None = None) -> list:
    (ref, ref_err), (got, got_err) = both_ways(bag, topics)
    assert len(ref) == len(got)
    assert ref == got
    assert ref_err == got_err
    return ref


@pytest.mark.parametrize('name', ['paper_seam_jump', 'paper_seam_smooth', 'gravity_only', 'seam_with_wrench'])
def test_shipped_bags(name):
    assert assert_same(BAGS / name)


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_many_chunks_and_a_topic_subset(storage, tmp_path):
    rec = Recording(NAMES, states=_sine, states_duration_s=8.0, state_rate_hz=1000.0)
    bag = write_recording(rec, tmp_path / 'long', storage)
    msgs = assert_same(bag)
    assert len(msgs) >= 8000
    assert_same(bag, {'/joint_states'})


def _write(path: Path, rows, storage: str = 'mcap', compress: bool = False) -> Path:
    """A bag of (topic, log ns, raw) rows, written in the order given."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    ts = _ts()
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3)
    if compress:
        w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with w:
        conns = {}
        for topic, t, raw in rows:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, 'std_msgs/msg/String', typestore=ts)
            w.write(conns[topic], t, raw)
    return path


def _string(text: str) -> bytes:
    ts = _ts()
    return bytes(ts.serialize_cdr(ts.types['std_msgs/msg/String'](data=text), 'std_msgs/msg/String'))


def _rows(n: int, seed: int, sizes: bool = True) -> list[tuple[str, int, bytes]]:
    """Out-of-order log times (overlapping chunks), equal times, two topics, varied sizes."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, n // 4, n)) * 1000
    t = t + rng.integers(-3, 4, n) * 1000  # not in order: chunks overlap in time
    rows = []
    for k in range(n):
        topic = '/a' if rng.random() < 0.7 else '/b'
        text = 'x' * (int(rng.integers(0, 900)) if sizes else 40) + str(k)
        rows.append((topic, int(t[k]) + 10**9, _string(text)))
    return rows


@pytest.mark.parametrize('compress', [False, True])
@pytest.mark.parametrize('seed', [1, 2])
def test_overlapping_chunks_equal_times_two_topics(seed, compress, tmp_path):
    rows = _rows(9000, seed)
    bag = _write(tmp_path / 'olap', rows, compress=compress)
    got = assert_same(bag)
    assert len(got) == len(rows)
    assert_same(bag, {'/b'})
    # one size of record: the run of equal records is checked in bulk
    assert_same(_write(tmp_path / 'fixed', _rows(9000, seed, sizes=False), compress=compress))


def test_sqlite_with_equal_times(tmp_path):
    assert_same(_write(tmp_path / 'sq', _rows(3000, 3), storage='sqlite3'))


def _chunk_data_offsets(path: Path) -> list[tuple[int, int]]:
    """(start, size) of each chunk's (uncompressed) records in the MCAP file."""
    from rosbags.rosbag2.storage_mcap import McapReader

    r = McapReader(path)
    r.open()
    try:
        return [(c.chunk_start_offset + 9 + 40 + len(c.compression), c.compressed_size) for c in r.chunks]
    finally:
        r.close()


@pytest.mark.parametrize('where', ['length', 'opcode', 'short'])
def test_damaged_chunk_records(where, tmp_path):
    """A chunk whose records are broken (chunk CRC 0: not checked): the same messages before
    the same error, or the same messages if rosbags reads past it."""
    bag = _write(tmp_path / 'd', _rows(30000, 4, sizes=False))
    f = next(bag.glob('*.mcap'))
    data = bytearray(f.read_bytes())
    chunks = _chunk_data_offsets(f)
    start, _ = chunks[len(chunks) // 2]
    # the 5th message record of the chunk (after its schema and channel records, if any)
    pos, seen = start, 0
    while True:
        op, ln = data[pos], int.from_bytes(data[pos + 1:pos + 9], 'little')
        if op == 0x05:
            seen += 1
            if seen == 5:
                break
        pos += 9 + ln
    if where == 'length':
        data[pos + 1:pos + 9] = (10**8).to_bytes(8, 'little')  # runs past the chunk
    elif where == 'opcode':
        data[pos] = 0x42  # an unknown record: skipped, its message lost
    else:
        data[pos + 1:pos + 9] = (21).to_bytes(8, 'little')  # shorter than a message's fields
    f.write_bytes(bytes(data))
    (ref, ref_err), _ = both_ways(bag)
    assert ref and len(ref) < 30000
    assert (ref_err is None) == (where == 'opcode'), ref_err
    assert_same(bag)


def test_corrupt_compressed_chunk(tmp_path):
    bag = _write(tmp_path / 'z', _rows(6000, 5), compress=True)
    f = next(bag.glob('*.mcap'))
    data = bytearray(f.read_bytes())
    chunks = _chunk_data_offsets(f)
    start, _ = chunks[1]
    data[start:start + 4] = b'\xff' * 4  # not a zstd frame
    f.write_bytes(bytes(data))
    (ref, ref_err), _ = both_ways(bag)
    assert ref_err is not None and ref
    assert_same(bag)


def test_what_it_does_not_read_is_left_to_rosbags(tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    bag = tmp_path / 'per_message'
    ts = _ts()
    w = Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3)
    w.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with w:
        c = w.add_connection('/a', 'std_msgs/msg/String', typestore=ts)
        w.write(c, 1, _string('hello'))
    with AnyReader([bag], default_typestore=ts) as reader:
        assert bulk_messages(reader, reader.connections) is None
    two = tmp_path / 'two'
    shutil.copytree(BAGS / 'gravity_only', two)
    with AnyReader([BAGS / 'gravity_only', two], default_typestore=ts) as reader:
        assert bulk_messages(reader, reader.connections) is None


def skipping_both_ways(bag: Path):
    """(messages, gaps) of bagread.skipping_messages and of bulk_messages with gaps."""
    from rosbags.highlevel import AnyReader

    from rv12l_dynamics.bags.bagread import skipping_messages

    out = []
    for bulk in (False, True):
        gaps: list = []
        with AnyReader([bag], default_typestore=_ts()) as reader:
            it = (bulk_messages if bulk else skipping_messages)(reader, reader.connections, gaps)
            out.append(([(topic, t, bytes(raw)) for topic, t, raw in it], gaps))
    return out


def test_a_damaged_chunk_is_skipped_and_the_rest_read(tmp_path):
    """A chunk whose CRC fails (as rosbag2's MCAP writer stamps them): rosbags stops there;
    skipping_messages and bulk_messages with gaps give every other chunk's messages, in
    rosbags' order, and one gap naming the chunk, its time range and its messages."""
    from mcap_chunks import chunks, corrupt_chunk, small_chunks, stamp_crcs

    rows = _rows(6000, 6)
    with small_chunks(50_000):
        bag = _write(tmp_path / 'crc', rows)
    stamp_crcs(bag)
    whole = both_ways(bag)[0][0]
    index = chunks(bag)
    assert len(index) >= 20
    k = len(index) // 2
    bad = corrupt_chunk(bag, k)
    (ref, ref_err), _ = both_ways(bag)
    assert ref_err is not None and 'checksum' in ref_err[1] and len(ref) < len(whole)
    (plain, plain_gaps), (bulk, bulk_gaps) = skipping_both_ways(bag)
    assert plain == bulk and plain_gaps == bulk_gaps
    assert len(plain_gaps) == 1
    gap = plain_gaps[0]
    assert (gap.chunk, gap.chunks) == (k + 1, len(index))
    assert (gap.start_ns, gap.end_ns) == (bad.message_start_time, bad.message_end_time)
    assert gap.lost_total == sum(bad.channel_count.values()) == len(whole) - len(plain)
    assert 'checksum mismatch' in gap.reason
    # what is read is the undamaged bag's messages, less those of the damaged chunk, in order
    data_at = {(t, raw) for _, t, raw in plain}
    assert [m for m in whole if (m[1], m[2]) in data_at] == plain
    assert plain[-1] == whole[-1]


def test_a_corrupt_compressed_chunk_is_skipped(tmp_path):
    bag = _write(tmp_path / 'z', _rows(6000, 5), compress=True)
    f = next(bag.glob('*.mcap'))
    data = bytearray(f.read_bytes())
    start, _ = _chunk_data_offsets(f)[1]
    data[start:start + 4] = b'\xff' * 4  # not a zstd frame
    f.write_bytes(bytes(data))
    (plain, plain_gaps), (bulk, bulk_gaps) = skipping_both_ways(bag)
    assert plain == bulk and plain_gaps == bulk_gaps
    assert [g.chunk for g in plain_gaps] == [2] and plain_gaps[0].lost_total + len(plain) == 6000
