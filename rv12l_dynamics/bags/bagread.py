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

Used by the columnar fast path of replay (rv12l_dynamics.bags.replay, ReplayOptions.columnar);
the general path reads through rosbags, and test/test_columnar.py compares the two; test/
test_bagread.py compares this reader with rosbags' directly.
"""

from __future__ import annotations

from dataclasses import dataclass
import heapq
from pathlib import Path
import struct
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Collection, Iterator

_HEAD = struct.Struct('<BQ')  # a record's opcode and length


@dataclass
class ChunkGap:
    """A damaged MCAP chunk (CRC mismatch, bad compression, broken records) that was skipped:
    MCAP chunks are independent, so the chunks after it are read; what it held is lost.

    Attributes:
        file: The storage file's name.
        chunk: Its number in the file, 1-based, in file order; chunks: how many the file has
            (None when unknown: a salvaged file without its index).
        start_ns, end_ns: The log times the chunk covers (its header's), ns.
        lost: Messages lost per topic (of the topics read; from the index), or None when unknown.
        reason: Why it could not be read.
        rows: For an sqlite3 file (chunk 0): the message ids (first, last) of the damaged
            page(s), whose topics are unknown; start_ns, end_ns are then the log times of the
            good messages on either side.
    """

    file: str
    chunk: int
    chunks: int | None
    start_ns: int
    end_ns: int
    lost: dict[str, int] | None
    reason: str
    rows: tuple[int, int] | None = None

    @property
    def lost_total(self) -> int | None:
        return None if self.lost is None else sum(self.lost.values())

    def describe(self, t0_ns: int | None = None) -> str:
        """One line: which chunk, the time range lost (log time, and from t0_ns, s), how many messages."""
        of = f' of {self.chunks}' if self.chunks else ''
        part = f'message ids {self.rows[0]} to {self.rows[1]}' if self.rows else f'chunk {self.chunk}{of}'
        rel = (f' (t0+{(self.start_ns - t0_ns) * 1e-9:.3f} to t0+{(self.end_ns - t0_ns) * 1e-9:.3f} s)'
               if t0_ns is not None else '')
        if self.rows:
            lost = f'{self.rows[1] - self.rows[0] + 1} messages of unknown topics lost'
        elif self.lost is None:
            lost = 'messages lost: unknown'
        else:
            lost = f'{self.lost_total} messages lost' + (
                ' (' + ', '.join(f'{t} {n}' for t, n in sorted(self.lost.items())) + ')' if self.lost else '')
        return (f'{self.file} {part} skipped ({self.reason}): log time '
                f'{self.start_ns * 1e-9:.6f} to {self.end_ns * 1e-9:.6f} s{rel}, {lost}')


def _plan(reader: Any, connections: Collection[Any]) -> list[tuple[Any, list[Any], dict[int, str]]] | None:
    """Per storage file of AnyReader `reader`: (storage, its connections among `connections`,
    connection id -> topic), as rosbags' Reader.messages matches them; None where the storage
    is not one this module reads."""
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
    plan = []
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
        if storage_conns:
            plan.append((storage, storage_conns, topic_of))
    return plan


def _is_mcap(storage: Any) -> bool:
    from rosbags.rosbag2.storage_mcap import McapReader

    return type(storage) is McapReader


def bulk_messages(reader: Any, connections: Collection[Any],
                  gaps: list[ChunkGap] | None = None) -> Iterator[tuple[str, int, bytes]] | None:
    """(topic, log ns, raw) of AnyReader `reader`'s messages on `connections`, as
    `reader.messages(connections=connections)` yields them; None where that is not known to
    hold (the caller then reads through rosbags). With a `gaps` list, a damaged MCAP chunk
    is skipped and described there (as skipping_messages does) instead of raising."""
    plan = _plan(reader, connections)
    if plan is None:
        return None

    def gen() -> Iterator[tuple[str, int, bytes]]:
        for storage, storage_conns, topic_of in plan:
            if _is_mcap(storage):
                yield from _mcap(storage, storage_conns, topic_of, gaps)
            else:
                yield from _sqlite3(storage, storage_conns, topic_of)

    return gen()


def skipping_messages(reader: Any, connections: Collection[Any],
                      gaps: list[ChunkGap]) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log ns, raw) as `reader.messages(connections=connections)` yields them, read by
    rosbags' own per-chunk reader (storage_mcap.msgsrc) merged as McapReader.messages merges
    the chunks, except that a chunk that cannot be read (a chunk is read whole before any of
    its messages is given) is skipped and described in `gaps`. Where bulk_messages does not
    read the storage: rosbags' reader.messages, which stops at the damage."""
    plan = _plan(reader, connections)
    if plan is None:
        return ((c.topic, t, raw) for c, t, raw in reader.messages(connections=connections))

    def gen() -> Iterator[tuple[str, int, bytes]]:
        from rosbags.rosbag2.storage_mcap import msgsrc

        for storage, storage_conns, topic_of in plan:
            if not _is_mcap(storage):
                for x, t, raw in storage.messages(storage_conns):
                    yield topic_of[x.id], t, raw
                continue
            channel_map = {conn.id: conn for conn in storage_conns}
            number = _chunk_numbers(storage)

            def chunk_source(chunk: Any) -> Iterator[Any]:
                source = msgsrc(chunk, channel_map, chunk.message_start_time, chunk.message_end_time + 1, storage.bio)
                yield next(source)  # the merge's key, read before the chunk is
                try:
                    got = list(source)
                except Exception as err:  # noqa: BLE001 - whatever the chunk's damage raises
                    gaps.append(_gap(storage, chunk, number, channel_map, topic_of, err))
                    return
                yield from got

            sources = [chunk_source(x) for x in storage.chunks
                       if any(x.channel_count.get(cid, 0) for cid in channel_map)]
            for m in heapq.merge(*sources):
                if m.offset:
                    yield topic_of[m.connection.id], m.timestamp, m.data

    return gen()


def _chunk_numbers(storage: Any) -> dict[int, int]:
    """chunk start offset -> its 1-based number in file order."""
    return {off: k + 1 for k, off in enumerate(sorted(c.chunk_start_offset for c in storage.chunks))}


def _gap(storage: Any, chunk: Any, number: dict[int, int], channel_map: dict[int, Any],
         topic_of: dict[int, str], err: Exception) -> ChunkGap:
    lost: dict[str, int] = {}
    for cid in channel_map:
        if chunk.channel_count.get(cid, 0):
            lost[topic_of[cid]] = lost.get(topic_of[cid], 0) + chunk.channel_count[cid]
    return ChunkGap(Path(str(storage.path)).name, number[chunk.chunk_start_offset], len(storage.chunks),
                    chunk.message_start_time, chunk.message_end_time, lost,
                    f'{type(err).__name__}: {err}' if str(err) else type(err).__name__)


def _sqlite3(storage: Any, storage_conns: list[Any], topic_of: dict[int, str]) -> Iterator[tuple[str, int, bytes]]:
    """Sqlite3Reader.messages(storage_conns): its query, its order."""
    ids = tuple({x.id for x in storage_conns})
    query = ('SELECT topics.id,messages.timestamp,messages.data FROM messages JOIN topics ON '
             f'messages.topic_id=topics.id WHERE topics.id IN ({",".join("?" for _ in ids)}) ORDER BY timestamp')
    for cid, t, data in storage.dbconn.execute(query, ids):
        yield topic_of[cid], t, data


def _mcap(storage: Any, storage_conns: list[Any], topic_of: dict[int, str],
          gaps: list[ChunkGap] | None) -> Iterator[tuple[str, int, bytes]]:
    """McapReader.messages(storage_conns) over its chunk index, chunk by chunk (a damaged
    chunk skipped into `gaps` when given, else its error raised)."""
    channel_map = {conn.id: conn for conn in storage_conns}
    chunks = [x for x in storage.chunks if any(x.channel_count.get(cid, 0) for cid in channel_map)]
    # heapq.merge pops each chunk's first item, (message_start_time, 0, None, None), in key
    # order, ties by chunk position, and only then reads the chunk.
    opening = sorted(range(len(chunks)), key=lambda i: chunks[i].message_start_time)
    number = _chunk_numbers(storage)
    pending: list[tuple[np.ndarray, int, list]] = []  # (log times, chunk offset, [(topic, t, raw)])
    for i in opening:
        chunk = chunks[i]
        yield from _emit(pending, chunk.message_start_time)
        try:
            times, items = _read_chunk(storage, chunk, channel_map, topic_of)
        except Exception as err:  # noqa: BLE001 - whatever the chunk's damage raises
            if gaps is None:
                raise
            gaps.append(_gap(storage, chunk, number, channel_map, topic_of, err))
            continue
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
    done, window = 0, 64
    # Windows growing fourfold: a short run (two topics interleaved) costs its own length,
    # not the rest of the chunk.
    while done < count:
        m = min(window, count - done)
        start = pos + done * size
        heads = arr[start:start + m * size].reshape(m, size)[:, :9]
        ok = (heads[:, 0] == 0x05) & (heads[:, 1:].copy().view('<u8')[:, 0] == ln)
        bad = np.flatnonzero(~ok)
        if len(bad):
            return done + int(bad[0])
        done += m
        window *= 4
    return count
