"""The messages of some topics of an indexed mcap bag, read chunk by chunk into one buffer
per topic, without a Python object per message: what
:meth:`~ukf_orientation.bags.BagReader.read_topics` uses where it can.

rosbags' reader yields one ``(connection, time, bytes)`` per message through four
generators and a heap merge (about 3 µs a message, 1.1 s for an hour of 100 Hz IMU);
here each chunk is read and checked exactly as rosbags reads it (the same offsets, its
``decompress`` with the CRC check), its records are walked with one ``struct`` call each,
and the wanted messages' places go into numpy arrays. The order is rosbags': storage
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


def _records(raw: bytes) -> tuple[list[int], list[int]]:
    """Start and length of every record of a decompressed chunk (rosbags' walk of it)."""
    starts, lengths = [], []
    pos, end = 0, len(raw)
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


def _chunk(bio, info) -> bytes:
    """The decompressed, CRC-checked bytes of one chunk (as rosbags' ``msgsrc``)."""
    from rosbags.rosbag2.storage_mcap import decompress, read_exact

    bio.seek(info.chunk_start_offset + 9 + 24)
    (crc,) = _U32.unpack(read_exact(bio, 4))
    bio.seek(info.chunk_start_offset + 9 + 40 + len(info.compression))
    data = read_exact(bio, info.compressed_size)
    return decompress(data, info.compression, info.uncompressed_size, crc)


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
    pieces: list[bytes] = []            # the kept bytes, one piece per chunk
    size_so_far = 0
    columns: list[list[NDArray]] = [[] for _ in range(5)]  # topic, pos, size, log, key
    for s_index, st in enumerate(storages):
        conn_of = _storage_connections(st, connections)
        if not conn_of:
            continue
        wanted = {cid: topic_index[c.topic] for cid, c in conn_of.items()}
        ids = np.array(sorted(wanted), dtype=np.int64)
        topic_of = np.array([wanted[i] for i in sorted(wanted)], dtype=np.int64)
        for info in st.chunks:
            if not any(info.channel_count.get(cid, 0) for cid in wanted):
                continue
            raw = _chunk(st.bio, info)
            starts, lengths = _records(raw)
            u8 = np.frombuffer(raw, dtype=np.uint8)
            pos = np.asarray(starts, dtype=np.int64)
            n = np.asarray(lengths, dtype=np.int64)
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
            if data_size.sum() >= _KEEP_WHOLE * len(raw):
                pieces.append(raw)
                local = data_pos
                piece_size = len(raw)
            else:
                piece = b"".join([raw[a:a + b] for a, b in zip(data_pos.tolist(),
                                                                data_size.tolist())])
                pieces.append(piece)
                local = np.zeros(rec.size, dtype=np.int64)
                if rec.size > 1:
                    np.cumsum(data_size[:-1], out=local[1:])
                piece_size = len(piece)
            columns[0].append(topic_of[k[rec]])
            columns[1].append(local + size_so_far)
            columns[2].append(data_size)
            columns[3].append(log[rec])
            # Order key besides the log time: storage, chunk offset, place in the chunk.
            columns[4].append(np.stack([np.full(rec.size, s_index, dtype=np.int64),
                                        np.full(rec.size, info.chunk_start_offset,
                                                dtype=np.int64), rec], axis=1))
            size_so_far += piece_size
    buffer = b"".join(pieces)
    del pieces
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
        out[t] = (buffer, pos_a[sel], size_a[sel], log_a[sel])
    return out
