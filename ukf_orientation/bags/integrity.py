"""Checksums of bag storage files.

rosbags writes mcap chunks with ``uncompressed_crc`` 0 ("not computed"), so a chunk whose
bytes were changed reads back without complaint. :func:`write_chunk_crcs` fills in the
CRC-32 of every chunk of a finished mcap file (in place: four bytes per chunk);
:func:`check_storage` verifies them (chunks with CRC 0 cannot be checked and are counted)
and, for sqlite3, runs SQLite's own ``PRAGMA quick_check``.
"""
from __future__ import annotations

import sqlite3
import struct
import zlib
from pathlib import Path
from typing import Iterator, NamedTuple

from . import BagError

__all__ = ["StorageCheck", "MAGIC", "Chunk", "records", "read_chunk", "chunk_records",
           "write_chunk_crcs", "check_storage"]

#: The first bytes of every mcap file.
MAGIC = b"\x89MCAP0\r\n"
_OP_CHUNK = 0x06
_OP_DATA_END = 0x0F


class StorageCheck(NamedTuple):
    checked: int          # chunks whose CRC matched (mcap), or 1 for a passing sqlite3 file
    unchecked: int        # chunks written without a CRC


class Chunk(NamedTuple):
    """An mcap chunk record's header: where its CRC field is, the CRC, the compression and
    where its (possibly compressed) records lie in the file."""

    crc_offset: int
    crc: int
    compression: str
    start: int
    end: int


def records(data: bytes | memoryview, pos: int = len(MAGIC), *,
            strict: bool = False) -> Iterator[tuple[int, int, int]]:
    """``(opcode, content start, content end)`` of each record from ``pos``. A record cut
    short (a writer that died mid-record) ends the walk, or raises :class:`BagError` when
    ``strict``."""
    n = len(data)
    while pos + 9 <= n:
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        start, end = pos + 9, pos + 9 + length
        if end > n:
            if strict:
                raise BagError(f"record at byte {pos} runs past the end of the file")
            return
        yield op, start, end
        pos = end


def read_chunk(data: bytes | memoryview, start: int) -> Chunk:
    """The header of the chunk record whose content starts at ``start``."""
    crc_at = start + 24                                  # after start, end, uncompressed size
    (crc,) = struct.unpack_from("<I", data, crc_at)
    (clen,) = struct.unpack_from("<I", data, crc_at + 4)
    compression = bytes(data[crc_at + 8:crc_at + 8 + clen]).decode()
    (size,) = struct.unpack_from("<Q", data, crc_at + 8 + clen)
    rec_start = crc_at + 16 + clen
    return Chunk(crc_at, crc, compression, rec_start, rec_start + size)


def chunk_records(data: bytes | memoryview, chunk: Chunk) -> bytes:
    """The chunk's records, uncompressed."""
    body = data[chunk.start:chunk.end]
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(bytes(body))
    if chunk.compression:
        raise BagError(f"chunk compression {chunk.compression!r} is not supported")
    return bytes(body)


def _chunks(data: bytes) -> Iterator[Chunk]:
    """Every top-level chunk of a finished mcap file (up to the summary)."""
    for op, start, _ in records(data, strict=True):
        if op == _OP_CHUNK:
            yield read_chunk(data, start)
        elif op == _OP_DATA_END:
            return


def write_chunk_crcs(path: str | Path) -> int:
    """Write the CRC-32 of every chunk's uncompressed records into a finished mcap file;
    returns the number of chunks."""
    path = Path(path)
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise BagError(f"{path}: not an mcap file")
    patches = [(c.crc_offset, zlib.crc32(chunk_records(data, c))) for c in _chunks(data)]
    with open(path, "r+b") as fh:
        for crc_at, crc in patches:
            fh.seek(crc_at)
            fh.write(struct.pack("<I", crc))
    return len(patches)


def check_storage(path: str | Path) -> StorageCheck:
    """Verify a storage file: mcap chunk CRCs, sqlite3 ``quick_check``; :class:`BagError`
    naming the first damaged part."""
    path = Path(path)
    if path.suffix == ".db3":
        try:
            con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
            try:
                result = con.execute("PRAGMA quick_check").fetchone()[0]
            finally:
                con.close()
        except sqlite3.Error as exc:
            raise BagError(f"{path}: the sqlite3 file is damaged ({exc})") from None
        if result != "ok":
            raise BagError(f"{path}: the sqlite3 file is damaged ({result})")
        return StorageCheck(1, 0)
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise BagError(f"{path}: not an mcap file")
    checked = unchecked = 0
    try:
        for c in _chunks(data):
            if c.crc == 0:
                unchecked += 1
                continue
            if zlib.crc32(chunk_records(data, c)) != c.crc:
                raise BagError(f"{path}: the chunk at byte {c.crc_offset - 33} is damaged "
                               f"(its CRC does not match its bytes)")
            checked += 1
    except (struct.error, UnicodeDecodeError, IndexError) as exc:
        raise BagError(f"{path}: the mcap file is damaged ({exc})") from None
    return StorageCheck(checked, unchecked)
