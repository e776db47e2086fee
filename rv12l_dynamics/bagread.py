"""Reading a rosbag2 bag's messages in bulk: exactly what rosbags' Reader.messages yields
(topic, log time, raw CDR bytes), in its order and with its errors, with far fewer Python
calls per message.

rosbags reads MCAP one record at a time through a chain of generators (msgsrc, a heap merge
of the chunks, Reader.messages, AnyReader.messages), which costs about 2.5 us a message;
here a chunk is decompressed with rosbags' own code and its records are walked in one loop.
The chunks are merged as rosbags' heapq.merge merges them: a chunk is opened when the merge
reaches its start time (so a damaged chunk raises after the same messages), and a chunk's
messages are sorted by log time (stably) and merged by (log time, chunk offset). A chunk
whose records are anything but well formed is read by rosbags' own msgsrc, which raises what
it raises. sqlite3 storage runs rosbags' own query on rosbags' connection, without the
generator layers. Anything else (rosbag1, several bags, per-message compression, another
storage class, an unindexed MCAP file) returns None: the caller uses rosbags.

Used by the columnar fast path of replay (rv12l_dynamics.replay, ReplayOptions.columnar);
the general path reads through rosbags, and test/test_columnar.py compares the two; test/
test_bagread.py compares this reader with rosbags' directly.
"""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Collection, Iterator

_HEAD = struct.Struct('<BQ')  # a record's opcode and length


def bulk_messages(reader: Any, connections: Collection[Any]) -> Iterator[tuple[str, int, bytes]] | None:
    """(topic, log ns, raw) of AnyReader `reader`'s messages on `connections`, as
    `reader.messages(connections=connections)` yields them; None where that is not known to
    hold (the caller then reads through rosbags)."""
    try:
        from rosbags.rosbag2 import Reader as Reader2
        from rosbags.rosbag2.reader import DirectoryReader
        from rosbags.rosbag2.storage_mcap import McapReader
        from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader
    except ImportError:
        return None
    readers = getattr(reader, 'readers', None)
    if not readers or len(readers) != 1 or type(readers[0]) is not Reader2:
        return None
    bag = getattr(readers[0], 'storage', None)
    if type(bag) is not DirectoryReader or bag.metadata.compression_mode == 'message' or not connections:
        return None
    if any(getattr(c, 'owner', None) not in (bag, readers[0]) for c in connections):
        return None
    storages = list(bag.storages)
    for storage in storages:
        if type(storage) is McapReader:
            if not storage.chunks or storage.bio is None:
                return None
        elif type(storage) is Sqlite3Reader:
            if getattr(storage, 'dbconn', None) is None:
                return None
        else:
            return None

    def gen() -> Iterator[tuple[str, int, bytes]]:
        for storage in storages:
            # rosbags' Reader.messages: the storage's connections matching the wanted ones
            topic_of: dict[int, str] = {}
            for x in storage.connections:
                conn = next((y for y in connections
                             if y.topic == x.topic and y.msgtype == x.msgtype and y.ext == x.ext
                             and (not x.digest or not y.digest or y.digest == x.digest)), None)
                if conn is not None:
                    topic_of[x.id] = conn.topic
            storage_conns = [x for x in storage.connections if x.id in topic_of]
            if not storage_conns:
                continue
            if type(storage) is McapReader:
                yield from _mcap(storage, storage_conns, topic_of)
            else:
                yield from _sqlite3(storage, storage_conns, topic_of)

    return gen()


def _sqlite3(storage: Any, storage_conns: list[Any], topic_of: dict[int, str]) -> Iterator[tuple[str, int, bytes]]:
    """Sqlite3Reader.messages(storage_conns): its query, its order."""
    ids = tuple({x.id for x in storage_conns})
    query = ('SELECT topics.id,messages.timestamp,messages.data FROM messages JOIN topics ON '
             f'messages.topic_id=topics.id WHERE topics.id IN ({",".join("?" for _ in ids)}) ORDER BY timestamp')
    for cid, t, data in storage.dbconn.execute(query, ids):
        yield topic_of[cid], t, data


def _mcap(storage: Any, storage_conns: list[Any], topic_of: dict[int, str]) -> Iterator[tuple[str, int, bytes]]:
    """McapReader.messages(storage_conns) over its chunk index, chunk by chunk."""
    channel_map = {conn.id: conn for conn in storage_conns}
    chunks = [x for x in storage.chunks if any(x.channel_count.get(cid, 0) for cid in channel_map)]
    # heapq.merge pops each chunk's first item, (message_start_time, 0, None, None), in key
    # order, ties by chunk position, and only then reads the chunk.
    opening = sorted(range(len(chunks)), key=lambda i: chunks[i].message_start_time)
    pending: list[tuple[np.ndarray, int, list]] = []  # (log times, chunk offset, [(topic, t, raw)])
    for i in opening:
        chunk = chunks[i]
        yield from _emit(pending, chunk.message_start_time)
        times, items = _read_chunk(storage, chunk, channel_map, topic_of)
        if items:
            pending.append((times, chunk.chunk_start_offset, items))
    yield from _emit(pending, None)


def _emit(pending: list[tuple[np.ndarray, int, list]], before: int | None) -> Iterator[tuple[str, int, bytes]]:
    """Yield (and drop) the pending messages with log time < `before` (all for None), in
    heapq.merge's order: by (log time, chunk offset), a chunk's own order kept."""
    if not pending:
        return
    cut = [len(t) if before is None else int(np.searchsorted(t, before, side='left')) for t, _, _ in pending]
    if len(pending) == 1:
        times, off, items = pending[0]
        k = cut[0]
        if k:
            yield from items[:k] if k < len(items) else items
        if k == len(items):
            pending.clear()
        else:
            pending[0] = (times[k:], off, items[k:])
        return
    t_all = np.concatenate([t[:k] for (t, _, _), k in zip(pending, cut)])
    o_all = np.concatenate([np.full(k, off, dtype=np.int64) for (_, off, _), k in zip(pending, cut)])
    seq = np.arange(len(t_all))
    flat = [m for (_, _, items), k in zip(pending, cut) for m in items[:k]]
    for j in np.lexsort((seq, o_all, t_all)).tolist():
        yield flat[j]
    rest = [(t[k:], off, items[k:]) for (t, off, items), k in zip(pending, cut) if k < len(items)]
    pending[:] = rest


def _read_chunk(storage: Any, chunk: Any, channel_map: dict[int, Any],
                topic_of: dict[int, str]) -> tuple[np.ndarray, list[tuple[str, int, bytes]]]:
    """The messages rosbags' msgsrc yields for `chunk` (log times ascending, stable), as
    (log times, [(topic, t, raw)])."""
    from rosbags.rosbag2.storage_mcap import decompress, deserialize_uint32, msgsrc, read_exact

    bio = storage.bio
    # msgsrc's reading and decompression, with its errors
    bio.seek(chunk.chunk_start_offset + 9 + 24)
    crc = deserialize_uint32(read_exact(bio, 4))[0]
    bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
    compressed = read_exact(bio, chunk.compressed_size)
    buf = decompress(compressed, chunk.compression, chunk.uncompressed_size, crc)
    start, stop = chunk.message_start_time, chunk.message_end_time + 1
    starts = _message_records(buf)
    if starts is None:  # not well formed: rosbags' own walk, its messages or its error
        got = [m for m in msgsrc(chunk, channel_map, start, stop, bio) if m.offset]
        items = [(topic_of[m.connection.id], m.timestamp, m.data) for m in got]
        return np.array([m[1] for m in items], dtype=np.int64), items
    if not len(starts):
        return np.zeros(0, dtype=np.int64), []
    arr = np.frombuffer(buf, dtype=np.uint8)
    at = np.asarray(starts, dtype=np.int64)
    length = _gather(arr, at + 1, 8).view('<u8')[:, 0].astype(np.int64)
    channel = _gather(arr, at + 9, 2).view('<u2')[:, 0].astype(np.int64)
    log_time = _gather(arr, at + 15, 8).view('<u8')[:, 0]
    keep = (log_time >= start) & (log_time < stop) & np.isin(channel, np.fromiter(channel_map, dtype=np.int64))
    if not keep.all():
        at, length, channel, log_time = at[keep], length[keep], channel[keep], log_time[keep]
    order = np.argsort(log_time, kind='stable')
    if (order != np.arange(len(order))).any():
        at, length, channel, log_time = at[order], length[order], channel[order], log_time[order]
    times = log_time.astype(np.int64)
    begin = (at + 31).tolist()
    end = (at + 9 + length).tolist()
    t_list = times.tolist()
    cids = channel.tolist()
    if len(set(cids)) == 1:
        topic = topic_of[cids[0]]
        items = [(topic, t, buf[a:b]) for t, a, b in zip(t_list, begin, end)]
    else:
        items = [(topic_of[c], t, buf[a:b]) for c, t, a, b in zip(cids, t_list, begin, end)]
    return times, items


def _gather(arr: np.ndarray, at: np.ndarray, width: int) -> np.ndarray:
    return arr[at[:, None] + np.arange(width)].copy()


def _message_records(buf: bytes) -> list[int] | None:
    """Offsets of the message records (opcode 0x05) of a decompressed chunk, or None when a
    record runs past the end or a message record is shorter than its fixed fields."""
    n = len(buf)
    pos = 0
    out: list[int] = []
    append = out.append
    unpack = _HEAD.unpack_from
    # A run of records of one size (the usual case) is checked with numpy, the rest walked.
    arr = None
    while pos < n:
        if pos + 9 > n:
            return None
        op, ln = unpack(buf, pos)
        size = 9 + ln
        if pos + size > n:
            return None
        if op == 0x05:
            if ln < 22:
                return None
            if n - pos >= 64 * size:
                if arr is None:
                    arr = np.frombuffer(buf, dtype=np.uint8)
                k = _same_size_run(arr, pos, size, ln, n)
                if k > 1:
                    out.extend(range(pos, pos + k * size, size))
                    pos += k * size
                    continue
            append(pos)
        pos += size
    return out


def _same_size_run(arr: np.ndarray, pos: int, size: int, ln: int, n: int) -> int:
    """How many message records of `size` bytes follow one another from `pos`."""
    count = (n - pos) // size
    heads = arr[pos:pos + count * size].reshape(count, size)[:, :9]
    ok = (heads[:, 0] == 0x05) & (heads[:, 1:].copy().view('<u8')[:, 0] == ln)
    bad = np.flatnonzero(~ok)
    return int(bad[0]) if len(bad) else count
