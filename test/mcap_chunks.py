"""MCAP bags as `ros2 bag record` writes them (many chunks, each with its CRC), and damage to one chunk.

rosbags' writer closes a chunk at 1 MiB and writes CRC 0 (not checked); the C++ MCAP writer
of rosbag2 writes the CRC of every chunk. Test data only: `small_chunks` reaches into
rosbags' McapWriter (its pending chunk), which has no public chunk-size setting.
"""

from __future__ import annotations

import binascii
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def small_chunks(max_bytes: int):
    """While open, rosbags' MCAP writer closes a chunk once it holds more than max_bytes."""
    from rosbags.rosbag2.storage_mcap import McapWriter

    orig = McapWriter.write

    def write(self, connection, timestamp, data):
        orig(self, connection, timestamp, data)
        if self.chunk.bio.tell() > max_bytes:
            self.close_chunk()

    McapWriter.write = write
    try:
        yield
    finally:
        McapWriter.write = orig


def chunks(bag: Path) -> list:
    """The chunk index of the bag's MCAP file (rosbags' ChunkInfo), in file order."""
    from rosbags.rosbag2.storage_mcap import McapReader

    r = McapReader(next(bag.glob('*.mcap')))
    r.open()
    try:
        return sorted(r.chunks, key=lambda c: c.chunk_start_offset)
    finally:
        r.close()


def _records_at(c) -> int:
    """Where a chunk's records begin: opcode, length, start, end, size, CRC, compression, size."""
    return c.chunk_start_offset + 9 + 40 + len(c.compression)


def stamp_crcs(bag: Path) -> None:
    """Write each (uncompressed) chunk's CRC into its header, as rosbag2's MCAP writer does."""
    f = next(bag.glob('*.mcap'))
    data = bytearray(f.read_bytes())
    for c in chunks(bag):
        assert not c.compression
        start = _records_at(c)
        crc = binascii.crc32(bytes(data[start:start + c.compressed_size]))
        data[c.chunk_start_offset + 9 + 24:c.chunk_start_offset + 9 + 28] = crc.to_bytes(4, 'little')
    f.write_bytes(bytes(data))


def corrupt_chunk(bag: Path, k: int, at: int | None = None) -> object:
    """Flip one byte of chunk k's records (0-based, file order), `at` bytes into them (default:
    the middle; 8 is the top byte of the first record's length); its ChunkInfo."""
    f = next(bag.glob('*.mcap'))
    data = bytearray(f.read_bytes())
    c = chunks(bag)[k]
    data[_records_at(c) + (c.compressed_size // 2 if at is None else at)] ^= 0xFF
    f.write_bytes(bytes(data))
    return c
