"""What is left of a truncated or corrupt ROS 2 bag: its messages read up to the damage.

rosbags refuses to open a bag whose storage file was cut short (an MCAP without its footer
and summary, an sqlite3 file with pages missing), which is what a recorder killed by a power
cut or a full disk leaves. These readers go through the file front to back instead and stop
at the first damaged record, so that a replay can still use everything recorded before it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import sqlite3
import struct
from typing import TYPE_CHECKING

from rv12l_dynamics.errors import Rv12lError

if TYPE_CHECKING:
    from collections.abc import Collection

MCAP_MAGIC = b'\x89MCAP0\r\n'


class SalvageError(Rv12lError):
    """Nothing of the bag can be read: no storage file, or damage before the first message."""


@dataclass
class Salvaged:
    """Messages read from a damaged bag.

    Attributes:
        topics: topic -> message type of every channel/topic found.
        messages: (topic, log time ns, raw CDR bytes), sorted by log time (stable).
        error: What stopped the reading (None if the file read to its end).
    """

    topics: dict[str, str]
    messages: list[tuple[str, int, bytes]]
    error: str | None


def storage_files(bag: Path) -> list[Path]:
    """The bag's storage files, from metadata.yaml (or by extension)."""
    import yaml

    try:
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text(encoding='utf-8'))
        files = [bag / f for f in meta['rosbag2_bagfile_information']['relative_file_paths']]
    except Exception:  # noqa: BLE001 - a damaged metadata.yaml: fall back on the extensions
        files = sorted([*bag.glob('*.db3'), *bag.glob('*.mcap')])
    return [f for f in files if f.is_file()]


def salvage(bag: str | Path, wanted: Collection[str] | None = None) -> Salvaged:
    """Read every message of `bag` (only topics in `wanted`, if given) up to its damage."""
    bag = Path(bag)
    files = storage_files(bag)
    if not files:
        raise SalvageError(f'bag {bag} has no storage file (.db3 or .mcap) left to read')
    topics: dict[str, str] = {}
    messages: list[tuple[str, int, bytes]] = []
    error = None
    for f in files:
        if f.suffix == '.mcap':
            t, m, err = _mcap(f, wanted)
        else:
            t, m, err = _sqlite(f, wanted)
        topics.update(t)
        messages.extend(m)
        if err:
            error = f'{f.name}: {err}'
            break
    messages.sort(key=lambda x: x[1])
    return Salvaged(topics, messages, error)


def _sqlite(path: Path, wanted) -> tuple[dict[str, str], list, str | None]:
    # immutable=1: never write (no journal, no recovery attempt) to the file being salvaged.
    try:
        db = sqlite3.connect(f'file:{path}?immutable=1', uri=True)
        # A file shorter than its header says is "malformed" to sqlite unless the schema is
        # writable; then it reads the pages the file has (nothing is written: immutable).
        db.execute('PRAGMA writable_schema=ON')
        rows = db.execute('SELECT id, name, type FROM topics').fetchall()
    except sqlite3.Error as err:
        raise SalvageError(f'{path.name}: the topics table cannot be read ({err})') from err
    ids = {i: (name, typ) for i, name, typ in rows if wanted is None or name in wanted}
    messages = []
    error = None
    last = -1
    # In rowid order (the recording order), not by timestamp: the timestamp index may be
    # what is lost, and the table pages before the damage are still good.
    try:
        for rid, tid, ts, data in db.execute('SELECT id, topic_id, timestamp, data FROM messages ORDER BY id'):
            last = rid
            if tid in ids:
                messages.append((ids[tid][0], ts, bytes(data)))
    except sqlite3.Error as err:
        error = f'{err} after message id {last}'
    db.close()
    return {n: t for n, t in ids.values()}, messages, error


def _mcap(path: Path, wanted) -> tuple[dict[str, str], list, str | None]:
    data = path.read_bytes()
    if not data.startswith(MCAP_MAGIC):
        raise SalvageError(f'{path.name} is not an MCAP file (bad magic)')
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    messages: list[tuple[str, int, bytes]] = []
    try:
        _records(memoryview(data)[8:], schemas, channels, messages, wanted)
        error = None
    except _Cut as cut:
        error = str(cut)
    topics = {t: typ for t, typ in channels.values() if wanted is None or t in wanted}
    return topics, messages, error


class _Cut(Exception):
    """The file ends, or a record is corrupt, at this point."""


def _records(buf: memoryview, schemas, channels, messages, wanted) -> None:
    pos, end = 0, len(buf)
    while pos < end:
        if end - pos < 9:
            raise _Cut(f'file ends inside a record header at byte {pos}')
        op = buf[pos]
        (size,) = struct.unpack_from('<Q', buf, pos + 1)
        body_start = pos + 9
        if body_start + size > end:
            if op == 0x06:
                _partial_chunk(buf[body_start:end], schemas, channels, messages, wanted)
            raise _Cut(f'file ends inside a record (op 0x{op:02x}, {size} bytes) at byte {pos}')
        body = buf[body_start:body_start + size]
        if op == 0x03:  # Schema: id, name, encoding, data
            sid = struct.unpack_from('<H', body, 0)[0]
            name, _ = _string(body, 2)
            schemas[sid] = name
        elif op == 0x04:  # Channel: id, schema id, topic, message encoding, metadata
            cid, sid = struct.unpack_from('<HH', body, 0)
            topic, _ = _string(body, 4)
            channels[cid] = (topic, schemas.get(sid, ''))
        elif op == 0x05:  # Message: channel, sequence, log time, publish time, data
            cid, _seq, log_time, _pub = struct.unpack_from('<HIQQ', body, 0)
            ch = channels.get(cid)
            if ch is not None and (wanted is None or ch[0] in wanted):
                messages.append((ch[0], log_time, bytes(body[22:])))
        elif op == 0x06:  # Chunk: start, end, uncompressed size, crc, compression, records
            _chunk(body, schemas, channels, messages, wanted)
        elif op in (0x02, 0x0F):  # Footer, DataEnd: the data section is over
            return
        pos = body_start + size


def _string(buf, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from('<I', buf, pos)
    return bytes(buf[pos + 4:pos + 4 + n]).decode('utf-8'), pos + 4 + n


def _chunk(body, schemas, channels, messages, wanted) -> None:
    _start, _end, usize, _crc = struct.unpack_from('<QQQI', body, 0)
    compression, pos = _string(body, 28)
    (csize,) = struct.unpack_from('<Q', body, pos)
    records = bytes(body[pos + 8:pos + 8 + csize])
    if compression:
        try:
            from rosbags.rosbag2.storage_mcap import decompress

            records = decompress(records, compression, usize, 0)
        except Exception as err:  # noqa: BLE001 - a corrupt chunk ends the salvage
            raise _Cut(f'a {compression} chunk cannot be decompressed ({err})') from err
    _records(memoryview(records), schemas, channels, messages, wanted)


def _partial_chunk(body, schemas, channels, messages, wanted) -> None:
    """The records of a chunk the file ends in, if it is uncompressed (else none)."""
    if len(body) < 40:
        return
    compression, pos = _string(body, 28)
    if compression or pos + 8 > len(body):
        return
    try:
        _records(memoryview(bytes(body[pos + 8:])), schemas, channels, messages, wanted)
    except _Cut:
        pass
