"""What is left of a truncated or corrupt ROS 2 bag: its messages read up to the damage.

rosbags refuses to open a bag whose storage file was cut short (an MCAP without its footer
and summary, an sqlite3 file with pages missing), which is what a recorder killed by a power
cut or a full disk leaves. These readers go through the file front to back instead, so that
a replay can still use everything recorded before the damage. An MCAP file's chunks are
independent and each record carries its length: a complete chunk that is damaged (CRC
mismatch, bad compression, broken records inside) is skipped and described
(bagread.ChunkGap, messages lost counted from the message index records that follow it),
and the reading goes on with the next record; it stops where a record runs past the end of
the file or a record's own length is unreadable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import sqlite3
import struct
from typing import TYPE_CHECKING

from rv12l_dynamics.errors import Rv12lError

from rv12l_dynamics.bags.bagread import ChunkGap

if TYPE_CHECKING:
    from collections.abc import Collection, Mapping

MCAP_MAGIC = b'\x89MCAP0\r\n'


class SalvageError(Rv12lError):
    """Nothing of the bag can be read: no storage file, or damage before the first message."""


@dataclass
class Salvaged:
    """Messages read from a damaged bag.

    Attributes:
        topics: (topic, message type) of every channel/topic found (of the wanted topics).
        messages: (topic, log time ns, raw CDR bytes), sorted by log time (stable); only of
            the wanted type, where `wanted` gives types.
        error: What stopped the reading (None if the file read to its end).
        gaps: The damaged MCAP chunks skipped before that.
    """

    topics: set[tuple[str, str]]
    messages: list[tuple[str, int, bytes]]
    error: str | None
    gaps: list[ChunkGap] = field(default_factory=list)


def storage_files(bag: Path) -> list[Path]:
    """The bag's storage files, from metadata.yaml (or by extension)."""
    import yaml

    try:
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text(encoding='utf-8'))
        files = [bag / f for f in meta['rosbag2_bagfile_information']['relative_file_paths']]
    except Exception:  # noqa: BLE001 - a damaged metadata.yaml: fall back on the extensions
        files = sorted([*bag.glob('*.db3'), *bag.glob('*.mcap')])
    return [f for f in files if f.is_file()]


def salvage(bag: str | Path, wanted: Collection[str] | Mapping[str, str] | None = None) -> Salvaged:
    """Read every message of `bag` up to its damage: only topics in `wanted`, if given, and
    where it maps topic -> message type, only the connections of that type (a topic may
    carry several)."""
    bag = Path(bag)
    files = storage_files(bag)
    if not files:
        raise SalvageError(f'bag {bag} has no storage file (.db3 or .mcap) left to read')
    got = Salvaged(set(), [], None)
    for f in files:
        err = (_mcap if f.suffix == '.mcap' else _sqlite)(f, wanted, got)
        if err:
            got.error = f'{f.name}: {err}'
            break
    got.messages.sort(key=lambda x: x[1])
    return got


def _keep(wanted, topic: str, msgtype: str) -> bool:
    if wanted is None:
        return True
    if topic not in wanted:
        return False
    return not hasattr(wanted, 'keys') or wanted[topic] == msgtype


def _sqlite(path: Path, wanted, got: Salvaged) -> str | None:
    # immutable=1: never write (no journal, no recovery attempt) to the file being salvaged.
    try:
        db = sqlite3.connect(f'file:{path}?immutable=1', uri=True)
        # A file shorter than its header says is "malformed" to sqlite unless the schema is
        # writable; then it reads the pages the file has (nothing is written: immutable).
        db.execute('PRAGMA writable_schema=ON')
        rows = db.execute('SELECT id, name, type FROM topics').fetchall()
    except sqlite3.Error as err:
        raise SalvageError(f'{path.name}: the topics table cannot be read ({err})') from err
    got.topics.update((name, typ) for _, name, typ in rows if wanted is None or name in wanted)
    ids = {i: (name, typ) for i, name, typ in rows if _keep(wanted, name, typ)}
    # In rowid order (the recording order), not by timestamp: the timestamp index may be
    # what is lost, and the table pages around the damage are still good. A damaged page
    # loses its rows only: the b-tree's interior pages lead past it to the next good one.
    query = 'SELECT id, topic_id, timestamp, data FROM messages WHERE id >= ? ORDER BY id'
    error = None
    last, last_ts, frm = 0, None, -2**63
    while True:
        try:
            for rid, tid, ts, data in db.execute(query, (frm,)):
                if last_ts is not None and got.gaps and got.gaps[-1].end_ns is None:
                    got.gaps[-1].end_ns = ts
                last, last_ts = rid, ts
                if tid in ids:
                    got.messages.append((ids[tid][0], ts, bytes(data)))
            break
        except sqlite3.Error as err:
            frm = _readable_from(db, last + 1)
            if frm is None:
                error = f'{err} after message id {last}'
                break
            got.gaps.append(ChunkGap(path.name, 0, None, last_ts or 0, None, None, f'{err}', rows=(last + 1, frm - 1)))
    db.close()
    for gap in got.gaps:
        if gap.end_ns is None:
            gap.end_ns = gap.start_ns
    return error


def _readable_from(db: sqlite3.Connection, after: int) -> int | None:
    """The smallest message id >= `after` from which the table reads again, or None."""
    def reads(at: int) -> bool:
        try:
            db.execute('SELECT id, topic_id, timestamp, data FROM messages WHERE id >= ? ORDER BY id LIMIT 2',
                       (at,)).fetchall()
            return True
        except sqlite3.Error:
            return False

    try:
        (top,) = db.execute('SELECT max(id) FROM messages').fetchone()
    except sqlite3.Error:
        return None
    if top is None or after > top:
        return None
    bad, step = after, 1
    while not reads(bad + step):  # past the damaged page(s): doubling steps, then bisect
        if bad + step > top:
            return None
        bad, step = bad + step, step * 2
    good = bad + step
    while good - bad > 1:
        mid = (bad + good) // 2
        bad, good = (bad, mid) if reads(mid) else (mid, good)
    return good


def _mcap(path: Path, wanted, got: Salvaged) -> str | None:
    data = path.read_bytes()
    if not data.startswith(MCAP_MAGIC):
        raise SalvageError(f'{path.name} is not an MCAP file (bad magic)')
    walk = _Walk(path.name, wanted, got)
    try:
        walk.records(memoryview(data)[8:], top=True)
        error = None
    except _Cut as cut:
        error = str(cut)
    got.topics.update(t for t in walk.channels.values() if wanted is None or t[0] in wanted)
    return error


class _Cut(Exception):
    """The file ends, or a record is corrupt, at this point."""


class _Walk:
    """The records of one MCAP file, front to back."""

    def __init__(self, file: str, wanted, got: Salvaged) -> None:
        self.file, self.wanted, self.got = file, wanted, got
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, str]] = {}
        self.chunks = 0
        self.gap: ChunkGap | None = None  # of the chunk just skipped: its message indexes follow

    def records(self, buf: memoryview, top: bool = False) -> None:
        pos, end = 0, len(buf)
        while pos < end:
            if end - pos < 9:
                raise _Cut(f'file ends inside a record header at byte {pos}')
            op = buf[pos]
            (size,) = struct.unpack_from('<Q', buf, pos + 1)
            body_start = pos + 9
            if body_start + size > end:
                if op == 0x06:
                    self.partial_chunk(buf[body_start:end])
                raise _Cut(f'file ends inside a record (op 0x{op:02x}, {size} bytes) at byte {pos}')
            body = buf[body_start:body_start + size]
            if op == 0x07 and top:  # MessageIndex: channel, then 16 bytes per message
                self.count_lost(body)
            else:
                self.gap = None
            if op == 0x03:  # Schema: id, name, encoding, data
                sid = struct.unpack_from('<H', body, 0)[0]
                name, _ = _string(body, 2)
                self.schemas[sid] = name
            elif op == 0x04:  # Channel: id, schema id, topic, message encoding, metadata
                cid, sid = struct.unpack_from('<HH', body, 0)
                topic, _ = _string(body, 4)
                self.channels[cid] = (topic, self.schemas.get(sid, ''))
            elif op == 0x05:  # Message: channel, sequence, log time, publish time, data
                cid, _seq, log_time, _pub = struct.unpack_from('<HIQQ', body, 0)
                ch = self.channels.get(cid)
                if ch is not None and _keep(self.wanted, *ch):
                    self.got.messages.append((ch[0], log_time, bytes(body[22:])))
            elif op == 0x06:  # Chunk: start, end, uncompressed size, crc, compression, records
                if not top:
                    raise _Cut('a chunk inside a chunk')
                self.chunk(body)
            elif op in (0x02, 0x0F) and top:  # Footer, DataEnd: the data section is over
                return
            pos = body_start + size

    def chunk(self, body) -> None:
        self.chunks += 1
        kept = len(self.got.messages)
        try:
            start, stop, usize, crc = struct.unpack_from('<QQQI', body, 0)
            compression, pos = _string(body, 28)
            (csize,) = struct.unpack_from('<Q', body, pos)
            if pos + 8 + csize > len(body):
                raise _Cut(f'its records ({csize} bytes) run past the chunk record')
            from rosbags.rosbag2.storage_mcap import decompress

            # rosbags' check of the size and the CRC (if not 0), and its decompression
            records = decompress(bytes(body[pos + 8:pos + 8 + csize]), compression, usize, crc)
            self.records(memoryview(records))
        except Exception as err:  # noqa: BLE001 - whatever the damage raises: the chunk is lost
            del self.got.messages[kept:]
            times = struct.unpack_from('<QQ', body, 0) if len(body) >= 16 else (0, 0)
            self.gap = ChunkGap(self.file, self.chunks, None, *times, None,
                                f'{type(err).__name__}: {err}' if str(err) else type(err).__name__)
            self.got.gaps.append(self.gap)
            return
        self.gap = None

    def count_lost(self, body) -> None:
        if self.gap is None:
            return
        cid, length = struct.unpack_from('<HI', body, 0)
        lost = self.gap.lost if self.gap.lost is not None else {}
        ch = self.channels.get(cid)
        if ch is not None and _keep(self.wanted, *ch):
            lost[ch[0]] = lost.get(ch[0], 0) + length // 16
        self.gap.lost = lost

    def partial_chunk(self, body) -> None:
        """The records of a chunk the file ends in, if it is uncompressed (else none)."""
        if len(body) < 40:
            return
        compression, pos = _string(body, 28)
        if compression or pos + 8 > len(body):
            return
        try:
            self.records(memoryview(bytes(body[pos + 8:])))
        except (_Cut, struct.error, UnicodeDecodeError):
            pass


def _string(buf, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from('<I', buf, pos)
    return bytes(buf[pos + 4:pos + 4 + n]).decode('utf-8'), pos + 4 + n
