"""The one bag writer: every bag this package writes (replay's output, `plan -o`, the
recorder of ros/playback, the synthetic bags of tests and scripts) is written here.

A BagWriter writes through rosbags' Writer into the staging folder of an outputs.Target
(outputs.Staging: a hidden `.NAME.partial-<pid>` sibling, renamed into place by commit(),
never a path it did not claim), its storage file named as `ros2 bag record` names it.

Many messages at once (write_cycles, write_rows) go the fast way when the installed rosbags
is one whose writer internals this module was checked against (FAST_ROSBAGS): rows inserted
many per SQL statement into rosbags' own sqlite3 cursor, or MCAP message records built with
numpy and appended to rosbags' pending chunk, whose close_chunk packs the chunk's message
index with numpy. Either way the bag is what rosbags' Writer.write, called once per message
in the same order, writes: the same messages, and the same storage file byte for byte
(test/test_writer.py). Any other rosbags, or a writer whose internals are not as expected,
gets exactly those Writer.write calls (the public API).
"""

from __future__ import annotations

from collections import defaultdict
from importlib.metadata import PackageNotFoundError, version
from io import BytesIO
from pathlib import Path
import sqlite3
import struct
import types
from typing import TYPE_CHECKING, Any

import numpy as np

from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.bags.outputs import (BAG, Staging, Target, WriteFailed, bag_inner, claim, failure_text,
                                         is_write_failure, WRITER_KEY, WRITER_MARK)

if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping, Sequence

STORAGES = ('sqlite3', 'mcap')
FAST_ROSBAGS = ('0.11.',)
"""rosbags versions (prefixes) whose Writer, Sqlite3Writer and McapWriter internals the fast
writes reproduce; any other version writes message by message through Writer.write."""
MCAP_CHUNK_BYTES = 2 ** 20
"""rosbags' McapWriter closes its pending chunk once it holds more than this (bytes)."""


class BagWriterError(Rv12lError):
    """A bag that cannot be started: unknown storage, or rosbags refuses the folder."""


def rosbags_version() -> str:
    try:
        return version('rosbags')
    except PackageNotFoundError:
        return ''


def typestore():
    """rosbags' ROS 2 Jazzy type store (the node's message definitions)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class BagWriter:
    """A bag being written at a claimed Target; commit() puts it in place, abort() removes it.

    As a context manager: committed on a clean exit, aborted on an exception (a failure of
    the disk raised as outputs.WriteFailed).
    """

    def __init__(self, target: Target, storage: str = 'mcap', ts: Any = None, fast: bool = True) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        if storage not in STORAGES:
            raise BagWriterError(f'bag storage must be one of {", ".join(STORAGES)}, got {storage!r}')
        self.target = target
        self.ts = ts if ts is not None else typestore()
        self.stage = Staging(target, inner=bag_inner(target))
        try:
            plugin = StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP
            self.writer = Writer(self.stage.path, version=9, storage_plugin=plugin)
            self.conns: dict[str, Any] = {}
            self._heads: dict[tuple[tuple[int, ...], tuple[int, ...]], np.ndarray] = {}  # _record_heads'
            try:
                self.writer.open()
            except Exception as err:  # noqa: BLE001 - rosbags raises several kinds
                if is_write_failure(err):
                    raise WriteFailed(f'cannot write output bag {target.path}: {failure_text(err)}') from err
                raise BagWriterError(f'cannot create output bag {target.path}: {err}') from err
            self.fast = _fast_kind(self.writer) if fast and rosbags_version().startswith(FAST_ROSBAGS) else None
            """'sqlite3' or 'mcap' when the many-message writes take the fast way, else None."""
            if self.fast == 'mcap':
                _install_fast_close_chunk(self.writer.storage)
        except BaseException:
            # Whatever it was, a Ctrl-C too (no caller holds this writer yet to abort it): before,
            # a KeyboardInterrupt here left the partial folder behind (test_cli_errors).
            self.stage.abort()
            raise

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, kind, err, tb) -> None:
        if err is None:
            self.commit()
            return
        self.abort()
        if is_write_failure(err):
            raise WriteFailed(f'cannot write output bag {self.target.path}: {failure_text(err)}') from err

    def connection(self, topic: str, msgtype: str) -> Any:
        """The bag's connection for `topic` (added on first use)."""
        conn = self.conns.get(topic)
        if conn is None:
            conn = self.conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.ts)
        return conn

    def write(self, topic: str, msgtype: str, t_ns: int, data: bytes | memoryview) -> None:
        """One message (serialized CDR) at log time t_ns."""
        conn = self.connection(topic, msgtype)
        if self.fast == 'mcap':
            self._message_mcap(conn.id, t_ns, data)
        else:
            self.writer.write(conn, t_ns, data)

    def _message_mcap(self, cid: int, t: int, data: bytes | memoryview) -> None:
        """What Writer.write and McapWriter.write do for one message, the record packed in one
        call (a replay writes each cycle the pipeline runs itself so, three messages a cycle;
        rosbags' write builds the record field by field in a BytesIO). write_rows keeps
        rosbags' write: the bags it makes (write_bag) are rosbags' own, message by message."""
        writer = self.writer
        storage = writer.storage
        chunk = storage.chunk
        storage.message_start_time = min(t, storage.message_start_time)
        storage.message_end_time = max(t, storage.message_end_time)
        storage.channel_stats[cid] += 1
        chunk.message_start_time = min(t, chunk.message_start_time)
        chunk.message_end_time = max(t, chunk.message_end_time)
        bio = chunk.bio
        chunk.msgs[cid].append((t, bio.tell()))
        size = data.nbytes if isinstance(data, memoryview) else len(data)
        bio.write(_MESSAGE_HEAD.pack(0x05, 22 + size, cid, 0, t, t))
        bio.write(data)
        if bio.tell() > MCAP_CHUNK_BYTES:
            storage.close_chunk()
        writer.counts[cid] += 1
        writer.min_timestamp = min(t, writer.min_timestamp)
        writer.max_timestamp = max(t, writer.max_timestamp)

    def write_rows(self, rows: Sequence[tuple[Any, int, bytes | memoryview]]) -> None:
        """(connection, log time ns, data) rows, in this order."""
        writer = self.writer
        if self.fast != 'sqlite3':
            for conn, t, data in rows:
                writer.write(conn, t, data)
            return
        if not rows:
            return
        writer.storage.cursor.executemany('INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)',
                                          [(c.id, t, d) for c, t, d in rows])
        for c, _t, _d in rows:
            writer.counts[c.id] += 1
        times = [t for _, t, _ in rows]
        writer.min_timestamp = min(min(times), writer.min_timestamp)
        writer.max_timestamp = max(max(times), writer.max_timestamp)

    def write_cycles(self, conns: Sequence[Any], t_ns: np.ndarray, arrays: Sequence[np.ndarray]) -> None:
        """Per row k of t_ns (log times, ns), one message on each of `conns` in that order,
        arrays[j][k] (uint8 rows of one length per array) on conns[j]."""
        n = len(t_ns)
        if not n:
            return
        if self.fast == 'mcap':
            self._cycles_mcap(conns, t_ns, arrays)
            return
        parts = []
        for arr in arrays:
            buf, ln = arr.tobytes(), arr.shape[1]
            parts.append([buf[k * ln:(k + 1) * ln] for k in range(n)])
        t_list = np.asarray(t_ns).tolist()
        if self.fast != 'sqlite3':
            write = self.writer.write
            for k, t in enumerate(t_list):
                for conn, part in zip(conns, parts):
                    write(conn, t, part[k])
            return
        self._cycles_sqlite(conns, t_list, parts)

    def _cycles_sqlite(self, conns: Sequence[Any], t_list: list[int], parts: list[list[bytes]]) -> None:
        writer = self.writer
        ids = [c.id for c in conns]
        n, k = len(t_list), len(conns)
        flat: list = [None] * (3 * k * n)
        for j, (cid, part) in enumerate(zip(ids, parts)):
            flat[3 * j::3 * k] = [cid] * n
            flat[3 * j + 1::3 * k] = t_list
            flat[3 * j + 2::3 * k] = part
        # Many rows per INSERT statement: the same rows in the same order, a third of the
        # per-row statement overhead of executemany (SQLite's variable limit before 3.32: 999).
        per = 3000 if sqlite3.sqlite_version_info >= (3, 32, 0) else 333
        width = 3 * per
        full = len(flat) // width * width
        cursor = writer.storage.cursor
        if full:
            sql = 'INSERT INTO messages (topic_id, timestamp, data) VALUES ' + ','.join(['(?, ?, ?)'] * per)
            cursor.executemany(sql, [flat[i:i + width] for i in range(0, full, width)])
        rest = flat[full:]
        if rest:
            cursor.executemany('INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)',
                               [rest[i:i + 3] for i in range(0, len(rest), 3)])
        for i in ids:
            writer.counts[i] += n
        writer.min_timestamp = min(t_list[0], writer.min_timestamp)
        writer.max_timestamp = max(t_list[-1], writer.max_timestamp)

    def _record_heads(self, ids: tuple[int, ...], sizes: tuple[int, ...]) -> np.ndarray:
        """One row of _cycles_mcap's records (sizes: bytes per record) with what does not
        change from row to row: opcode 5, record length, channel id, sequence 0 (times and
        data zero). Kept per (ids, sizes): a replay writes a few such sets."""
        cache = self._heads
        head = cache.get((ids, sizes))
        if head is None:
            head = np.zeros(sum(sizes), dtype=np.uint8)
            off = 0
            for cid, size in zip(ids, sizes):
                head[off] = 0x05
                head[off + 1:off + 9].view('<u8')[0] = size - 9
                head[off + 9:off + 11].view('<u2')[0] = cid
                off += size
            cache[(ids, sizes)] = head
        return head

    def _cycles_mcap(self, conns: Sequence[Any], t_ns: np.ndarray, arrays: Sequence[np.ndarray]) -> None:
        """The records McapWriter.write makes, message for message (opcode 5, length, channel,
        sequence 0, log and publish time, data), built with numpy and appended to the pending
        chunk, which is closed where write() would close it."""
        writer = self.writer
        storage = writer.storage
        n, k = len(t_ns), len(conns)
        ids = [c.id for c in conns]
        sizes = [31 + a.shape[1] for a in arrays]
        row_bytes = sum(sizes)
        buf = np.empty((n, row_bytes), dtype=np.uint8)
        # The bytes every row shares (opcode, length, channel, sequence 0), then per row its
        # times and data: fewer numpy calls for the short stretches between events.
        buf[:] = self._record_heads(tuple(ids), tuple(sizes))
        t = np.asarray(t_ns, dtype=np.int64).astype('<u8')
        offs = []
        off = 0
        for arr, size in zip(arrays, sizes):
            offs.append(off)
            buf[:, off + 15:off + 23].view('<u8')[:, 0] = t
            buf[:, off + 23:off + 31].view('<u8')[:, 0] = t
            buf[:, off + 31:off + size] = arr
            off += size
        flat = memoryview(buf.reshape(-1))
        chunk = storage.chunk
        tell0 = chunk.bio.tell()
        if tell0 + n * row_bytes - sizes[-1] <= MCAP_CHUNK_BYTES:
            # Every record but perhaps the last ends within the chunk: all of them go into it
            # (the loop below, whose first pass would take them all), the index entries of a
            # channel at a fixed offset in each row.
            chunk.bio.write(flat)
            starts = tell0 + row_bytes * np.arange(n, dtype=np.int64)
            for j, cid in enumerate(ids):
                entries = np.empty((n, 2), dtype='<u8')
                entries[:, 0] = t
                entries[:, 1] = starts + offs[j]
                chunk.msgs[cid].append(entries)
                storage.channel_stats[cid] += n
                writer.counts[cid] += n
            lo, hi = int(t_ns[0]), int(t_ns[-1])
            chunk.message_start_time = min(lo, chunk.message_start_time)
            chunk.message_end_time = max(hi, chunk.message_end_time)
            storage.message_start_time = min(lo, storage.message_start_time)
            storage.message_end_time = max(hi, storage.message_end_time)
            writer.min_timestamp = min(lo, writer.min_timestamp)
            writer.max_timestamp = max(hi, writer.max_timestamp)
            if chunk.bio.tell() > MCAP_CHUNK_BYTES:
                storage.close_chunk()
            return
        rec_sizes = np.tile(np.asarray(sizes, dtype=np.int64), n)
        kinds = np.tile(np.arange(k), n)
        t_all = np.repeat(np.asarray(t_ns, dtype=np.int64), k)
        total = n * k
        first, byte_pos = 0, 0
        while first < total:
            chunk = storage.chunk
            tell0 = chunk.bio.tell()
            ends = tell0 + np.cumsum(rec_sizes[first:])
            over = int(np.searchsorted(ends, MCAP_CHUNK_BYTES, side='right'))  # first record ending past it
            last = first + min(over + 1, total - first)  # records [first, last) go into this chunk
            nbytes = int(ends[last - first - 1]) - tell0
            starts = ends[:last - first] - rec_sizes[first:last]
            chunk.bio.write(flat[byte_pos:byte_pos + nbytes])
            kind = kinds[first:last]
            times = t_all[first:last]
            # chunk.msgs per channel in the order they first appear (a dict's order)
            for j in [int(kind[0] + i) % k for i in range(k)]:
                sel = np.flatnonzero(kind == j)
                if len(sel):
                    entries = np.empty((len(sel), 2), dtype='<u8')
                    entries[:, 0] = times[sel]
                    entries[:, 1] = starts[sel]
                    chunk.msgs[ids[j]].append(entries)
                    storage.channel_stats[ids[j]] += len(sel)
                    writer.counts[ids[j]] += len(sel)
            lo, hi = int(times[0]), int(times[-1])
            chunk.message_start_time = min(lo, chunk.message_start_time)
            chunk.message_end_time = max(hi, chunk.message_end_time)
            storage.message_start_time = min(lo, storage.message_start_time)
            storage.message_end_time = max(hi, storage.message_end_time)
            writer.min_timestamp = min(lo, writer.min_timestamp)
            writer.max_timestamp = max(hi, writer.max_timestamp)
            byte_pos += nbytes
            first = last
            if chunk.bio.tell() > MCAP_CHUNK_BYTES:
                storage.close_chunk()

    def commit(self, custom: Mapping[str, str] | None = None) -> Path:
        """Close the bag (with `custom` in its metadata's custom_data, and the mark that this
        package wrote it: outputs.WRITER_KEY) and rename it into place (replacing an old one
        only now)."""
        for key, value in {**(custom or {}), WRITER_KEY: WRITER_MARK}.items():
            self.writer.set_custom_data(key, value)
        try:
            # The close writes what the messages did not (sqlite's commit, MCAP's summary, the
            # metadata): a disk that took the messages may still refuse it.
            self.writer.close()
        except BaseException as err:
            self.abort()
            if is_write_failure(err) or isinstance(err.__cause__, OSError):
                raise WriteFailed(f'cannot write output bag {self.target.path}: '
                                  f'{failure_text(err.__cause__ if isinstance(err.__cause__, OSError) else err)}'
                                  ) from err
            raise
        return self.stage.commit()

    def abort(self) -> None:
        # abort, not close: close would write the index again onto a full disk, fail, and
        # leave the storage file open (its space not given back until garbage collection).
        try:
            self.writer.abort()
        except Exception:  # noqa: BLE001 - the temporary bag goes anyway
            pass
        self.stage.abort()


def write_bag(path: str | Path | Target, messages: Iterable[tuple[str, str, int, bytes | memoryview]],
              storage: str = 'sqlite3', custom: Mapping[str, str] | None = None, force: bool = False,
              connections: Sequence[tuple[str, str]] = ()) -> Path:
    """A new bag at `path` (outputs.claim'ed unless a Target) of (topic, msgtype, log time ns,
    CDR) messages, written in the order given; `connections` (topic, msgtype) are added first
    in their order, the others as their topics first come."""
    target = path if isinstance(path, Target) else claim(path, BAG, force)
    with BagWriter(target, storage) as out:
        for topic, msgtype in connections:
            out.connection(topic, msgtype)
        rows = [(out.connection(topic, msgtype), t, raw) for topic, msgtype, t, raw in messages]
        out.write_rows(rows)
        for key, value in (custom or {}).items():
            out.writer.set_custom_data(key, value)
    return target.path


# -- rosbags' internals, behind the version check ------------------------------------------

_MESSAGE_HEAD = struct.Struct('<BQHIQQ')
"""An MCAP Message record's head: opcode 5, record length (u64), channel id (u16), sequence
(u32, 0 as rosbags writes it), log time and publish time (u64 ns)."""

def _fast_kind(writer) -> str | None:
    """'sqlite3' / 'mcap' when rosbags' writer has the internals the fast writes use, uncompressed."""
    storage = getattr(writer, 'storage', None)
    plain = (isinstance(getattr(writer, 'counts', None), dict) and hasattr(writer, 'min_timestamp')
             and hasattr(writer, 'max_timestamp'))
    mode = getattr(getattr(writer, 'compression_mode', None), 'name', '')
    if not plain:
        return None
    if type(storage).__name__ == 'Sqlite3Writer' and getattr(storage, 'cursor', None) is not None and mode == 'NONE':
        return 'sqlite3'
    chunk = getattr(storage, 'chunk', None)
    if (type(storage).__name__ == 'McapWriter' and chunk is not None and mode in ('NONE', 'STORAGE')
            and all(hasattr(chunk, a) for a in ('bio', 'msgs', 'message_start_time', 'message_end_time'))
            and all(hasattr(storage, a) for a in ('close_chunk', 'channel_stats', 'message_start_time',
                                                  'message_end_time', 'compression', 'compressor', 'chunks'))):
        try:
            import rosbags.rosbag2.storage_mcap as m

            if all(hasattr(m, a) for a in ('PendingChunk', 'write_record', 'write_string', 'write_uint16',
                                           'write_uint32', 'write_uint64')):
                return 'mcap'
        except ImportError:
            pass
    return None


def _index_bytes(msgs: list) -> tuple[int, bytes]:
    """A chunk's message index entries for one channel, as McapWriter.write appends them
    ((log time, offset) tuples) or as _cycles_mcap does ((m, 2) uint64 arrays), packed:
    (entries, bytes)."""
    parts: list[np.ndarray] = []
    run: list = []
    for x in msgs:
        if isinstance(x, np.ndarray):
            if run:
                parts.append(np.array(run, dtype='<u8').reshape(-1, 2))
                run = []
            parts.append(x)
        else:
            run.append(x)
    if run:
        parts.append(np.array(run, dtype='<u8').reshape(-1, 2))
    if not parts:
        return 0, b''
    idx = parts[0] if len(parts) == 1 else np.concatenate(parts)
    return len(idx), idx.astype('<u8', copy=False).tobytes()


def _install_fast_close_chunk(storage) -> None:
    """Give rosbags' McapWriter `storage` a close_chunk that writes the bytes of rosbags
    0.11's with the message indexes (16 bytes per message) packed by numpy instead of two
    calls per message; the pending chunk's index lists may then hold (m, 2) arrays."""
    from rosbags.rosbag2.storage_mcap import (
        PendingChunk, write_record, write_string, write_uint16, write_uint32, write_uint64)

    def close_chunk(self) -> None:  # rosbags 0.11 McapWriter.close_chunk, the index loop packed
        rec = BytesIO()
        write_uint64(rec, self.chunk.message_start_time)
        write_uint64(rec, self.chunk.message_end_time)
        write_uint64(rec, self.chunk.bio.tell())
        write_uint32(rec, 0)
        # the chunk record as write_record(self.bio, 0x06, head + data) writes it, the data
        # written from the pending chunk's buffer (not copied twice first)
        raw = self.chunk.bio.getbuffer()
        compressed = self.compressor(bytes(raw)) if self.compression else raw
        write_string(rec, self.compression)
        write_uint64(rec, len(compressed))
        chunk_start = self.bio.tell()
        self.bio.write(b'\x06')
        write_uint64(self.bio, rec.tell() + len(compressed))
        self.bio.write(rec.getbuffer())
        self.bio.write(compressed)
        compressed_size = len(compressed)
        del compressed
        raw.release()
        chunk_end = self.bio.tell()
        offsets: list[tuple[int, int]] = []
        for cid, msgs in self.chunk.msgs.items():
            offsets.append((cid, self.bio.tell()))
            count, packed = _index_bytes(msgs)
            rec = BytesIO()
            write_uint16(rec, cid)
            write_uint32(rec, count * 16)
            rec.write(packed)
            write_record(self.bio, 0x07, rec)
        rec = BytesIO()
        write_uint64(rec, self.chunk.message_start_time)
        write_uint64(rec, self.chunk.message_end_time)
        write_uint64(rec, chunk_start)
        write_uint64(rec, chunk_end - chunk_start)
        write_uint32(rec, len(offsets) * 10)
        for cid, offset in offsets:
            write_uint16(rec, cid)
            write_uint64(rec, offset)
        write_uint64(rec, self.bio.tell() - chunk_end)
        write_string(rec, self.compression)
        write_uint64(rec, compressed_size)
        write_uint64(rec, self.chunk.bio.tell())
        self.chunks.append(rec)
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))

    storage.close_chunk = types.MethodType(close_chunk, storage)
