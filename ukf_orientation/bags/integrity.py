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

__all__ = ["StorageCheck", "write_chunk_crcs", "check_storage"]

_MAGIC = b"\x89MCAP0\r\n"
_OP_CHUNK = 0x06


class StorageCheck(NamedTuple):
    checked: int          # chunks whose CRC matched (mcap), or 1 for a passing sqlite3 file
    unchecked: int        # chunks written without a CRC


def _chunks(data: bytes) -> Iterator[tuple[int, int, int, int, str]]:
    """``(crc field offset, stored crc, records start, records end, compression)`` of each
    top-level chunk."""
    pos = len(_MAGIC)
    n = len(data)
    while pos + 9 <= n:
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        start = pos + 9
        end = start + length
        if end > n:
            raise BagError(f"record at byte {pos} runs past the end of the file")
        if op == _OP_CHUNK:
            crc_at = start + 24
            (crc,) = struct.unpack_from("<I", data, crc_at)
            (clen,) = struct.unpack_from("<I", data, crc_at + 4)
            comp = bytes(data[crc_at + 8:crc_at + 8 + clen]).decode()
            p = crc_at + 8 + clen
            (size,) = struct.unpack_from("<Q", data, p)
            rec_start = p + 8
            yield crc_at, crc, rec_start, rec_start + size, comp
        if op == 0x0F:            # DataEnd: the summary follows
            return
        pos = end


def _uncompressed(data: bytes, start: int, end: int, comp: str) -> bytes:
    body = data[start:end]
    if comp == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(bytes(body))
    if comp:
        raise BagError(f"chunk compression {comp!r} is not supported")
    return bytes(body)


def write_chunk_crcs(path: str | Path) -> int:
    """Write the CRC-32 of every chunk's uncompressed records into a finished mcap file;
    returns the number of chunks."""
    path = Path(path)
    data = path.read_bytes()
    if not data.startswith(_MAGIC):
        raise BagError(f"{path}: not an mcap file")
    patches = [(crc_at, zlib.crc32(_uncompressed(data, s, e, comp)))
               for crc_at, _, s, e, comp in _chunks(data)]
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
    if not data.startswith(_MAGIC):
        raise BagError(f"{path}: not an mcap file")
    checked = unchecked = 0
    try:
        for crc_at, crc, s, e, comp in _chunks(data):
            if crc == 0:
                unchecked += 1
                continue
            if zlib.crc32(_uncompressed(data, s, e, comp)) != crc:
                raise BagError(f"{path}: the chunk at byte {crc_at - 33} is damaged (its "
                               f"CRC does not match its bytes)")
            checked += 1
    except (struct.error, UnicodeDecodeError, IndexError) as exc:
        raise BagError(f"{path}: the mcap file is damaged ({exc})") from None
    return StorageCheck(checked, unchecked)
