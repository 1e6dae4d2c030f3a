"""The messages of some topics of an indexed mcap bag, read chunk by chunk into one buffer
per topic, without a Python object per message: what
:meth:`~ukf_orientation.bags.BagReader.read_topics` uses where it can.

rosbags' reader yields one ``(connection, time, bytes)`` per message through four
generators and a heap merge (about 3 µs a message, 1.1 s for an hour of 100 Hz IMU);
here each chunk is read and checked exactly as rosbags reads it (the same offsets, its
``decompress`` with the CRC check), its records are walked with one ``struct`` call each,
and the wanted messages' places go into numpy arrays. Where the chunk's message indexes
(the records rosbags' writer and rosbag2 write after each chunk) name records that tile the
chunk exactly, those are the records, found without the walk. The order is rosbags': storage
file by storage file, within a file by log time, ties by the chunk's offset in the file
and then by the record's place in its chunk (rosbags sorts each chunk by log time, stably,
and merges the chunks on ``(log time, chunk offset)``).

:func:`read_chunked` returns None where this does not apply (not a bag folder of indexed
mcap files, per-message compression, a rosbags without the attributes used here) and
raises on anything it does not expect: the caller then reads through rosbags, which
says what is wrong in its own words. ``test_cdr_decode`` holds both paths equal.
"""
from __future__ import annotations

import struct
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["read_chunked"]

_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q").unpack_from
_INDEX_HEAD = struct.Struct("<HI").unpack_from      # channel u16, records' bytes u32
_MESSAGE = 0x05
_MESSAGE_HEAD = 22          # channel u16, sequence u32, log time u64, publish time u64
#: Keep a chunk whole when at least this share of it is wanted, else copy the messages out
#: (a chunk of camera frames with a few IMU messages in it is not held in memory).
_KEEP_WHOLE = 0.5


def _storage_connections(storage, connections) -> dict[int, object]:
    """Storage connection id → the bag's connection, matched as rosbags'
    ``DirectoryReader.messages`` matches them."""
    out = {}
    for x in storage.connections:
        conn = next((y for y in connections
                     if y.topic == x.topic and y.msgtype == x.msgtype and y.ext == x.ext
                     and (not x.digest or not y.digest or y.digest == x.digest)), None)
        if conn is not None:
            out[x.id] = conn
    return out


def _records(raw: bytes, end: int | None = None) -> tuple[list[int], list[int]]:
    """Start and length of every record of a decompressed chunk (rosbags' walk of it), or
    of those before byte ``end`` (which must be where one starts)."""
    starts, lengths = [], []
    pos, end = 0, len(raw) if end is None else end
    add_start, add_length = starts.append, lengths.append
    while pos < end:
        if pos + 9 > end:
            raise ValueError("truncated record in a chunk")
        (n,) = _U64(raw, pos + 1)
        add_start(pos)
        add_length(n)
        pos += 9 + n
    if pos != end:
        raise ValueError("a record runs past its chunk")
    return starts, lengths


def _indexed_records(bio, info, raw: bytes) -> tuple[NDArray, NDArray] | None:
    """Start and length of every record of a decompressed chunk from the chunk's message
    indexes (the records after it), when the records they name tile the chunk exactly
    (each starts where the one before ends, to the last byte: then they are the records a
    walk visits; records before the first one named are walked); None otherwise (other
    records between the messages, no index)."""
    offsets = info.message_index_offsets
    begin = info.chunk_start_offset + info.chunk_length
    end = begin + info.message_index_length
    if not offsets or not all(begin <= o < end for o in offsets.values()):
        return None
    bio.seek(begin)
    index = bio.read(end - begin)
    if len(index) != end - begin:
        return None
    starts = []
    for cid, o in offsets.items():
        p = o - begin
        if p + 15 > len(index) or index[p] != 0x07:
            return None
        (n,) = _U64(index, p + 1)
        channel, size = _INDEX_HEAD(index, p + 9)
        if channel != cid or size % 16 or 6 + size > n or p + 15 + size > len(index):
            return None
        starts.append(np.frombuffer(index, dtype="<u8", count=size // 8,
                                    offset=p + 15)[1::2])
    pos = np.sort(np.concatenate(starts)).astype(np.int64) if starts else None
    if pos is None or pos.size == 0 or pos[0] < 0 or pos[-1] + 9 > len(raw):
        return None
    head = None
    if pos[0] > 0:              # records before the first message (rosbags' first chunk
        try:                    # begins with the schema and channel records): walked
            head = _records(raw, int(pos[0]))
        except ValueError:
            return None
    u8 = np.frombuffer(raw, dtype=np.uint8)
    lengths = u8[(pos + 1)[:, None] + np.arange(8)].copy().view("<u8").reshape(-1)
    if (lengths > len(raw)).any():
        return None
    lengths = lengths.astype(np.int64)
    ends = pos + 9 + lengths
    if ends[-1] != len(raw) or not np.array_equal(ends[:-1], pos[1:]):
        return None
    if head is not None:
        pos = np.concatenate([np.asarray(head[0], dtype=np.int64), pos])
        lengths = np.concatenate([np.asarray(head[1], dtype=np.int64), lengths])
    return pos, lengths


def _chunk(bio, info) -> bytes:
    """The decompressed, CRC-checked bytes of one chunk (as rosbags' ``msgsrc``)."""
    from rosbags.rosbag2.storage_mcap import decompress, read_exact

    bio.seek(info.chunk_start_offset + 9 + 24)
    (crc,) = _U32.unpack(read_exact(bio, 4))
    bio.seek(info.chunk_start_offset + 9 + 40 + len(info.compression))
    data = read_exact(bio, info.compressed_size)
    return decompress(data, info.compression, info.uncompressed_size, crc)


class _Buffer:
    """Where the kept bytes go, one after the other: a buffer reserved up front for all
    the chunks that may be kept (``bound`` bytes; memory pages are only taken where
    written), so that an uncompressed chunk is read from the file straight into its place;
    beyond :data:`_RESERVE_MAX` bytes, pieces joined at the end."""

    def __init__(self, bound: int) -> None:
        self.array = np.empty(bound, dtype=np.uint8) if bound <= _RESERVE_MAX else None
        self.pieces: list[bytes] = []
        self.size = 0

    def read_chunk(self, bio, info):
        """An uncompressed chunk read into the buffer and checked as rosbags'
        ``decompress`` checks it (size, CRC); its bytes (a view of the buffer), or None
        where this buffer cannot take it."""
        if self.array is None or info.compression != "" or \
                info.compressed_size != info.uncompressed_size:
            return None
        from zlib import crc32

        from rosbags.rosbag2.storage_mcap import read_exact

        bio.seek(info.chunk_start_offset + 9 + 24)
        (crc,) = _U32.unpack(read_exact(bio, 4))
        bio.seek(info.chunk_start_offset + 9 + 40)
        n = info.uncompressed_size
        view = memoryview(self.array)[self.size:self.size + n]
        if bio.readinto(view) != n:
            raise ValueError("truncated chunk")
        if crc and crc32(view) != crc:
            raise ValueError("chunk checksum mismatch")
        return self.array[self.size:self.size + n]

    def keep_read(self, n: int) -> int:
        """The chunk :meth:`read_chunk` just read stays: its offset in the buffer."""
        at, self.size = self.size, self.size + n
        return at

    def add(self, data: bytes) -> int:
        """``data`` appended: its offset."""
        at = self.size
        if self.array is not None:
            self.array[at:at + len(data)] = np.frombuffer(data, dtype=np.uint8)
        else:
            self.pieces.append(data)
        self.size += len(data)
        return at

    def gather(self, raw, starts: NDArray, sizes: NDArray) -> NDArray:
        """The byte ranges ``starts``, ``sizes`` of ``raw`` appended: their offsets."""
        local = np.zeros(starts.size, dtype=np.int64)
        if starts.size > 1:
            np.cumsum(sizes[:-1], out=local[1:])
        total = int(sizes.sum())
        idx = np.repeat(starts - local, sizes) + np.arange(total, dtype=np.int64)
        return self.add(np.frombuffer(raw, dtype=np.uint8)[idx].tobytes()) + local

    def result(self):
        """Everything appended, as one buffer."""
        if self.array is not None:
            return self.array[:self.size]
        return b"".join(self.pieces)


#: Largest buffer reserved up front (bytes of the chunks that hold wanted messages).
_RESERVE_MAX = 1 << 30


def _all_wanted(info, wanted) -> bool:
    """Every message of the chunk is of a wanted channel (by its index counts)."""
    return all(cid in wanted for cid, count in info.channel_count.items() if count)


def read_chunked(reader, connections: Sequence) -> dict[str, tuple] | None:
    """``{topic: (buffer, offsets, sizes, log_ns)}`` of the messages of ``connections``
    (rosbags connections of ``reader``, an opened rosbags ``Reader``), each topic in the
    order rosbags yields them; None where this path does not apply (see the module)."""
    from rosbags.rosbag2.storage_mcap import McapReader

    storage = getattr(reader, "storage", None)
    storages = getattr(storage, "storages", None)
    metadata = getattr(storage, "metadata", None)
    if not storages or metadata is None or getattr(metadata, "compression_mode", None):
        return None
    if not all(isinstance(s, McapReader) and s.chunks and s.bio is not None
               for s in storages):
        return None
    topics = list(dict.fromkeys(c.topic for c in connections))
    topic_index = {t: k for k, t in enumerate(topics)}
    plan = []                            # (storage index, storage, wanted ids, chunks)
    for s_index, st in enumerate(storages):
        conn_of = _storage_connections(st, connections)
        if conn_of:
            wanted = {cid: topic_index[c.topic] for cid, c in conn_of.items()}
            plan.append((s_index, st, wanted, [
                info for info in st.chunks
                if any(info.channel_count.get(cid, 0) for cid in wanted)]))
    buffer = _Buffer(sum(info.uncompressed_size for *_, chunks in plan for info in chunks))
    columns: list[list[NDArray]] = [[] for _ in range(5)]  # topic, pos, size, log, key
    for s_index, st, wanted, chunks in plan:
        ids = np.array(sorted(wanted), dtype=np.int64)
        topic_of = np.array([wanted[i] for i in sorted(wanted)], dtype=np.int64)
        for info in chunks:
            raw = buffer.read_chunk(st.bio, info) if _all_wanted(info, wanted) else None
            in_buffer = raw is not None
            if raw is None:
                raw = _chunk(st.bio, info)
            found = _indexed_records(st.bio, info, raw)
            if found is None:
                starts, lengths = _records(raw)
                found = (np.asarray(starts, dtype=np.int64),
                         np.asarray(lengths, dtype=np.int64))
            pos, n = found
            u8 = np.frombuffer(raw, dtype=np.uint8)
            is_msg = u8[pos] == _MESSAGE
            if (n[is_msg] < _MESSAGE_HEAD).any():
                raise ValueError("a message record shorter than its header")
            pos, n = pos[is_msg], n[is_msg]
            head = u8[(pos + 9)[:, None] + np.arange(14, dtype=np.int64)]
            channel = head[:, 0:2].copy().view("<u2").reshape(-1).astype(np.int64)
            log = head[:, 6:14].copy().view("<u8").reshape(-1)
            if (log > np.iinfo(np.int64).max).any():
                raise ValueError("a log time beyond int64")
            log = log.astype(np.int64)
            k = np.searchsorted(ids, channel)
            k = np.minimum(k, ids.size - 1)
            keep = ((ids[k] == channel) & (log >= info.message_start_time)
                    & (log < info.message_end_time + 1))
            rec = np.flatnonzero(keep)
            data_pos = pos[rec] + 9 + _MESSAGE_HEAD
            data_size = n[rec] - _MESSAGE_HEAD
            if in_buffer:
                local = data_pos + buffer.keep_read(len(raw))
            elif data_size.sum() >= _KEEP_WHOLE * len(raw):
                local = data_pos + buffer.add(raw)
            else:
                local = buffer.gather(raw, data_pos, data_size)
            columns[0].append(topic_of[k[rec]])
            columns[1].append(local)
            columns[2].append(data_size)
            columns[3].append(log[rec])
            # Order key besides the log time: storage, chunk offset, place in the chunk.
            columns[4].append(np.stack([np.full(rec.size, s_index, dtype=np.int64),
                                        np.full(rec.size, info.chunk_start_offset,
                                                dtype=np.int64), rec], axis=1))
    data = buffer.result()
    if columns[0]:
        topic_a, pos_a, size_a, log_a = (np.concatenate(c) for c in columns[:4])
        key = np.concatenate(columns[4])
        order = np.lexsort((key[:, 2], key[:, 1], log_a, key[:, 0]))
    else:
        topic_a = pos_a = size_a = log_a = np.zeros(0, dtype=np.int64)
        order = np.zeros(0, dtype=np.int64)
    out = {}
    for t, k in topic_index.items():
        sel = order[topic_a[order] == k]
        out[t] = (data, pos_a[sel], size_a[sel], log_a[sel])
    return out
