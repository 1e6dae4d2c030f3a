"""Recovering a bag whose writer died (SIGKILL, power loss): the storage file holds the
messages written so far, but there is no ``metadata.yaml`` and, for mcap, no summary and
footer, so no reader opens it.

:func:`recover` reads what the storage holds — mcap: every complete record from the start
of the file, messages inside complete chunks (the recorder closes a chunk at least once a
second); sqlite3: every committed row (the recorder commits at least once a second) — and
writes it as a new, complete bag in place of the old storage file, which is kept beside it
as ``<name>.orig`` (``<name>.orig.2``, ``.3``, … when an earlier re-index kept one: every
original is kept). The topics keep their types; the offered QoS of each topic is kept when
it can be read back. A storage file that is being written now is refused
(:mod:`.locking`), and so is one from which not a single message can be recovered.
"""
from __future__ import annotations

import os
import shutil
import sqlite3
import struct
from pathlib import Path
from typing import NamedTuple

from . import BagError, BagWriter, jazzy_typestore
from .integrity import MAGIC, chunk_records, read_chunk, records

__all__ = ["RecoveredTopic", "Recovery", "recover", "kept_name", "refuse_live_bag",
           "scan_mcap", "scan_sqlite3"]

_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06


class RecoveredTopic(NamedTuple):
    name: str
    msgtype: str
    qos: str            # the offered QoS as rosbag2 stored it (YAML text), may be empty


class _Cursor:
    """Little-endian reads from bytes; IndexError / struct.error when it runs out."""

    def __init__(self, data: bytes | memoryview, pos: int = 0):
        self.data, self.pos = data, pos

    def take(self, n: int) -> bytes | memoryview:
        if self.pos + n > len(self.data):
            raise IndexError("truncated")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def string(self) -> str:
        return bytes(self.take(self.u32())).decode("utf-8")


def scan_mcap(path: Path):
    """``(topics by channel id, messages)`` of an mcap file, however it ends; ``messages``
    is a list of ``(channel id, log time ns, CDR bytes)`` in file order."""
    data = Path(path).read_bytes()
    if not data.startswith(MAGIC):
        raise BagError(f"{path}: not an mcap file (no mcap magic)")
    schemas: dict[int, str] = {}
    topics: dict[int, RecoveredTopic] = {}
    messages: list[tuple[int, int, bytes]] = []

    def handle(op: int, rec: memoryview) -> None:
        c = _Cursor(rec)
        if op == _OP_SCHEMA:
            sid = c.u16()
            schemas[sid] = c.string()
        elif op == _OP_CHANNEL:
            cid, sid = c.u16(), c.u16()
            topic, _encoding = c.string(), c.string()
            meta, qos = _Cursor(c.take(c.u32())), ""
            while meta.pos < len(meta.data):
                key, value = meta.string(), meta.string()
                if key == "offered_qos_profiles":
                    qos = value
            topics[cid] = RecoveredTopic(topic, schemas.get(sid, ""), qos)
        elif op == _OP_MESSAGE:
            cid = c.u16()
            c.u32()
            log_time = c.u64()
            c.u64()
            messages.append((cid, log_time, bytes(rec[c.pos:])))
        elif op == _OP_CHUNK:
            body = chunk_records(rec, read_chunk(rec, 0))
            for op2, s, e in records(body, 0):
                handle(op2, memoryview(body)[s:e])

    view = memoryview(data)
    for op, s, e in records(data):
        try:
            handle(op, view[s:e])
        except (IndexError, struct.error, UnicodeDecodeError):
            break                       # a damaged record: keep what came before it
        except BagError as exc:         # e.g. a chunk compression that is not supported
            raise BagError(f"{path}: {exc}") from None
    return topics, messages


def scan_sqlite3(path: Path):
    """``(topics by id, messages)`` of a rosbag2 ``.db3`` (its committed rows)."""
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            rows = con.execute("SELECT id, name, type, offered_qos_profiles FROM topics").fetchall()
            topics = {int(i): RecoveredTopic(str(n), str(t), str(q or "")) for i, n, t, q in rows}
            messages = [(int(tid), int(ts), bytes(d)) for tid, ts, d in con.execute(
                "SELECT topic_id, timestamp, data FROM messages ORDER BY id")]
        finally:
            con.close()
    except sqlite3.Error as exc:
        raise BagError(f"{path}: not a readable rosbag2 sqlite3 file ({exc})") from None
    return topics, messages


def _qos_list(text: str) -> list:
    """rosbags ``Qos`` objects from rosbag2's stored YAML (empty when unreadable)."""
    if not text:
        return []
    try:
        import yaml

        from . import offered_qos

        out = []
        for q in yaml.safe_load(text) or []:
            def t(d):
                return (int(d.get("sec", 0)), int(d.get("nsec", 0)))
            out.append(offered_qos(
                history=str(q["history"]), depth=int(q["depth"]),
                reliability=str(q["reliability"]), durability=str(q["durability"]),
                liveliness=str(q["liveliness"]), deadline=t(q["deadline"]),
                lifespan=t(q["lifespan"]), lease=t(q["liveliness_lease_duration"]),
                avoid_ros_namespace_conventions=bool(q["avoid_ros_namespace_conventions"])))
        return out
    except Exception:  # noqa: BLE001 - QoS is informative; the messages are what matters
        return []


class Recovery(NamedTuple):
    """What :func:`recover` did: the rebuilt storage file (under the damaged file's own
    name), where the damaged file and the old ``metadata.yaml`` were kept, the messages
    written per topic, the complete messages found in the damaged file, the messages the
    old ``metadata.yaml`` listed (None without one) and the topics left out (type not in
    the Jazzy typestore)."""

    storage: Path
    kept: Path
    kept_metadata: Path | None
    counts: dict
    found: int
    listed: int | None
    skipped_topics: list


def kept_name(path: Path) -> Path:
    """Where a damaged file is kept: ``NAME.orig``, or ``NAME.orig.2``, ``.3``, … when an
    earlier re-index kept one already (never replaced: it may hold more than today's)."""
    first = path.with_name(path.name + ".orig")
    if not first.exists() and not first.is_symlink():
        return first
    n = 2
    while True:
        p = path.with_name(f"{path.name}.orig.{n}")
        if not p.exists() and not p.is_symlink():
            return p
        n += 1


def refuse_live_bag(bag: Path, src: Path) -> None:
    """:class:`BagError` when ``src`` is being written now (see :mod:`.locking`)."""
    from .locking import locked_by_a_writer, processes_writing

    writers = processes_writing(src)
    if writers:
        who = "; ".join(f"process {pid} ({cmd})" for pid, cmd in writers[:3])
        raise BagError(f"{bag}: {src.name} is being written ({who} has it open for "
                       f"writing): stop the recorder first, it writes metadata.yaml itself; "
                       f"bag-reindex is for a bag whose recorder died")
    if locked_by_a_writer(src):
        raise BagError(f"{bag}: {src.name} is being written (a recorder holds its lock): "
                       f"stop the recorder first, it writes metadata.yaml itself; "
                       f"bag-reindex is for a bag whose recorder died")


def _listed(bag: Path) -> int | None:
    """The message count an existing ``metadata.yaml`` states (None: none readable)."""
    try:
        import yaml

        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        return int(info["message_count"])
    except Exception:  # noqa: BLE001 - informative only
        return None


def recover(bag: str | Path) -> Recovery:
    """Rebuild ``bag`` (a folder whose writer died) from its storage file. The damaged
    file is kept under :func:`kept_name` (an earlier one is never replaced), an existing
    ``metadata.yaml`` likewise, and the rebuilt file takes the damaged one's name. Raises
    :class:`BagError`, leaving the bag as it was, when there is nothing to recover from,
    when not a single message can be recovered, or when the storage file is being written
    right now (:func:`refuse_live_bag`)."""
    import tempfile

    from .locking import lock_exclusive, unlock

    bag = Path(bag)
    if not bag.is_dir():
        raise BagError(f"{bag}: no such bag folder")
    files = sorted(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3") and p.is_file())
    if len(files) != 1:
        raise BagError(f"{bag}: expected one .mcap or .db3 storage file, found "
                       f"{len(files) or 'none'}")
    src = files[0]
    storage = "mcap" if src.suffix == ".mcap" else "sqlite3"
    refuse_live_bag(bag, src)
    lock = lock_exclusive(src)          # no writer may start on it while it is rebuilt
    if lock is None:
        refuse_live_bag(bag, src)
        raise BagError(f"{bag}: {src.name} is locked by another program")
    tmp = None
    try:
        topics, messages = scan_mcap(src) if storage == "mcap" else scan_sqlite3(src)
        known = jazzy_typestore().fielddefs
        usable = {k: t for k, t in topics.items() if t.msgtype in known}
        skipped = sorted({f"{t.name} ({t.msgtype or 'no type'})" for k, t in topics.items()
                          if k not in usable})
        n_usable = sum(1 for cid, _, _ in messages if cid in usable)
        if n_usable == 0:
            raise BagError(
                f"{bag}: nothing could be recovered from {src.name}: "
                + (f"{len(messages)} complete messages, none of a known type (topics "
                   f"{', '.join(skipped)})" if messages else
                   "it holds no complete message (its recorder died before it wrote the "
                   "first chunk)")
                + "; the bag is left as it was")
        tmp = Path(tempfile.mkdtemp(dir=bag.parent, prefix=f".{bag.name}.reindex-"))
        counts: dict[str, int] = {}
        writer = BagWriter(tmp / "rebuilt", storage)
        try:
            conns = {k: writer.add_topic(t.name, t.msgtype, _qos_list(t.qos))
                     for k, t in usable.items()}
            for cid, ns, data in messages:
                conn = conns.get(cid)
                if conn is not None:
                    writer.write(conn, ns, data)
            counts = dict(writer.counts)
        finally:
            writer.close()
        new = tmp / "rebuilt" / f"rebuilt{src.suffix}"
        meta = (tmp / "rebuilt" / "metadata.yaml").read_text().replace(new.name, src.name)
        listed = _listed(bag)
        kept = kept_name(src)
        kept_meta = None
        if (bag / "metadata.yaml").exists():
            kept_meta = kept_name(bag / "metadata.yaml")
            os.replace(bag / "metadata.yaml", kept_meta)
        os.replace(src, kept)
        os.replace(new, src)
        from ..core.atomic import atomic_open

        with atomic_open(bag / "metadata.yaml", "w") as fh:
            fh.write(meta)
    finally:
        unlock(lock)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return Recovery(src, kept, kept_meta, counts, len(messages), listed, skipped)
