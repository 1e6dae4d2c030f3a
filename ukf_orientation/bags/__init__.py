"""rosbag2 bags (mcap or sqlite3, metadata version 9 as ROS 2 Jazzy writes them) on top of
``rosbags``, without rclpy: messages cross this layer as serialized CDR bytes.

* :func:`open_bag` → :class:`BagReader`: checks a bag before anything is replayed and turns
  every way a bag can be broken (not a bag, no ``metadata.yaml``, a truncated or corrupt
  storage file, no messages) into one :class:`BagError` line;
* :meth:`BagReader.read_topics`: every message of some topics in one pass, as one buffer
  per topic (:class:`RawMessages`, what :mod:`ukf_orientation.conversions.cdr_decode`
  decodes);
* :class:`BagWriter`: a new bag, one topic per :meth:`~BagWriter.add_topic` with its
  offered QoS (:func:`offered_qos`) and the message definition from the Jazzy typestore;
  it holds the writers' lock on its storage file until closed (:mod:`.locking`: a bag
  being written is never re-indexed).

Log times are integer nanoseconds.
"""
from __future__ import annotations

import functools
from pathlib import Path
from typing import Iterator, NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray

from ..core.errors import UkfOrientationError

__all__ = ["BagError", "STORAGES", "BagReader", "BagWriter", "BagTopic", "RawMessages",
           "open_bag", "offered_qos", "jazzy_typestore", "INFINITE"]

#: Storage plugins, the default first.
STORAGES = ("mcap", "sqlite3")
#: RMW_DURATION_INFINITE as rosbag2 (Jazzy, metadata v9) writes an unset duration.
INFINITE = (9223372036, 854775807)


class BagError(UkfOrientationError):
    """A bag cannot be read or written."""


@functools.lru_cache(maxsize=1)
def jazzy_typestore():
    """rosbags' typestore of the ROS 2 Jazzy message definitions."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def offered_qos(*, history: str = "keep_last", depth: int = 10, reliability: str = "reliable",
                durability: str = "volatile", liveliness: str = "automatic",
                deadline=INFINITE, lifespan=INFINITE, lease=INFINITE,
                avoid_ros_namespace_conventions: bool = False):
    """A rosbags ``Qos`` (what a publisher offers), policies by their rosbag2 v9 names."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    return Qos(history=QosHistory[history.upper()], depth=int(depth),
               reliability=QosReliability[reliability.upper()],
               durability=QosDurability[durability.upper()],
               deadline=QosTime(*map(int, deadline)), lifespan=QosTime(*map(int, lifespan)),
               liveliness=QosLiveliness[liveliness.upper()],
               liveliness_lease_duration=QosTime(*map(int, lease)),
               avoid_ros_namespace_conventions=bool(avoid_ros_namespace_conventions))


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


class BagTopic(NamedTuple):
    """One topic of a bag: name, ROS 2 type name, message count, offered QoS (rosbags
    ``Qos`` list)."""

    name: str
    msgtype: str
    count: int
    qos: list


class RawMessages(NamedTuple):
    """The serialized messages of one topic in log-time order: message ``i`` is
    ``buffer[offsets[i]:offsets[i] + sizes[i]]``, logged at ``log_ns[i]`` (int64 ns)."""

    buffer: bytes | NDArray[np.uint8]
    offsets: NDArray[np.int64]
    sizes: NDArray[np.int64]
    log_ns: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.offsets.size)

    def message(self, i: int) -> bytes:
        """The bytes of message ``i``."""
        o = int(self.offsets[i])
        return bytes(memoryview(self.buffer)[o:o + int(self.sizes[i])])


class BagReader:
    """An opened, checked bag (use :func:`open_bag`). Iterate :meth:`messages` (any number
    of times); :meth:`close` at the end (or use it as a context manager)."""

    def __init__(self, path: Path, reader):
        self.path = path
        self._reader = reader
        self.storage = _storage_of(reader)
        by_topic: dict[str, BagTopic] = {}
        for c in reader.connections:
            t = by_topic.get(c.topic)
            qos = list(getattr(c.ext, "offered_qos_profiles", []) or [])
            if t is None:
                by_topic[c.topic] = BagTopic(c.topic, c.msgtype, c.msgcount, qos)
            elif t.msgtype != c.msgtype:
                raise BagError(f"{path}: topic {c.topic} has two types, {t.msgtype} and "
                               f"{c.msgtype}")
            else:
                by_topic[c.topic] = t._replace(count=t.count + c.msgcount, qos=t.qos + qos)
        self.topics: list[BagTopic] = list(by_topic.values())
        self.message_count = int(reader.message_count)
        self.start_time = int(reader.start_time) if self.message_count else 0
        self.end_time = int(reader.end_time) if self.message_count else 0

    def messages(self, topics: Sequence[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """``(topic, log time ns, serialized bytes)`` in log-time order (of ``topics``
        only, if given). A storage file that breaks while being read raises
        :class:`BagError`."""
        conns = [c for c in self._reader.connections
                 if topics is None or c.topic in topics]
        seen: dict[str, int] = {}
        try:
            for conn, ns, data in self._reader.messages(connections=conns):
                seen[conn.topic] = seen.get(conn.topic, 0) + 1
                yield conn.topic, ns, data
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - any reader failure is the bag's fault
            raise BagError(f"{self.path}: the bag is damaged ({_one_line(exc)})") from None
        self._check_counts(seen, topics)

    def _check_counts(self, seen: dict[str, int], topics: Sequence[str] | None) -> None:
        """Read to the end: the storage must hold what metadata.yaml lists (a player waiting
        for the rest would wait forever; a summary would contradict itself)."""
        differ = [f"{t.name} {seen.get(t.name, 0)} of {t.count}" for t in self.topics
                  if (topics is None or t.name in topics) and seen.get(t.name, 0) != t.count]
        if differ:
            listed = sum(t.count for t in self.topics if topics is None or t.name in topics)
            raise BagError(f"{self.path}: the storage holds {sum(seen.values())} messages where "
                           f"metadata.yaml lists {listed} ({', '.join(differ)}): the bag is "
                           f"damaged (ukf-orientation bag-reindex rebuilds it from what is "
                           f"there)")

    def read_topics(self, topics: Sequence[str], *, chunked: bool = True
                    ) -> dict[str, RawMessages]:
        """Every message of ``topics`` in one pass over the bag, per topic in the order of
        :meth:`messages`, with the same checks and the same :class:`BagError` as
        :meth:`messages`. An indexed mcap bag is read chunk by chunk straight into the
        buffers (:mod:`.mcap_chunks`, ``chunked``; False, or anything else: through
        rosbags' message iterator, one message at a time)."""
        topics = list(dict.fromkeys(topics))
        if chunked:
            got = self._read_chunked(topics)
            if got is not None:
                return got
        from ..conversions.cdr_decode import concatenate

        data: dict[str, list] = {t: [] for t in topics}
        logs: dict[str, list] = {t: [] for t in topics}
        for topic, ns, raw in self.messages(list(topics)):
            data[topic].append(raw)
            logs[topic].append(ns)
        out = {}
        for t in topics:
            buf, offsets, sizes = concatenate(data.pop(t))
            out[t] = RawMessages(buf, offsets, sizes, np.asarray(logs[t], dtype=np.int64))
        return out

    def _read_chunked(self, topics: list[str]) -> dict[str, RawMessages] | None:
        """:func:`.mcap_chunks.read_chunked`, checked like :meth:`messages`; None where it
        does not apply or meets anything unexpected (rosbags' iterator then reads the bag
        and says what is wrong in its words)."""
        from .mcap_chunks import read_chunked

        conns = [c for c in self._reader.connections if c.topic in topics]
        try:
            got = read_chunked(self._reader, conns)
        except Exception:  # noqa: BLE001 - rosbags' own read says what it is
            return None
        if got is None:
            return None
        out = {t: RawMessages(*got[t]) for t in topics}
        self._check_counts({t: len(r) for t, r in out.items()}, topics)
        return out

    def close(self) -> None:
        try:
            self._reader.close()
        except Exception:  # noqa: BLE001
            pass

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _storage_of(reader) -> str:
    files = getattr(reader.storage, "files", None) or []
    name = str(files[0]["path"]) if files and isinstance(files[0], dict) else ""
    if name.endswith(".db3"):
        return "sqlite3"
    if name.endswith(".mcap"):
        return "mcap"
    return ""


def _storage_paths(path: Path) -> list[Path]:
    """The storage files ``metadata.yaml`` names (as rosbags resolves them: by file name in
    the bag folder); empty when the metadata cannot be read (rosbags then says why)."""
    import yaml

    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text())
        names = meta["rosbag2_bagfile_information"]["relative_file_paths"]
        return [path / Path(str(n)).name for n in names]
    except Exception:  # noqa: BLE001
        return []


def open_bag(path: str | Path, *, require_messages: bool = True) -> BagReader:
    """Open and check the rosbag2 bag (directory) at ``path``; :class:`BagError` with one
    line for anything that is not a readable bag."""
    from rosbags.rosbag2 import Reader

    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if not path.is_dir():
        raise BagError(f"{path}: not a bag (a rosbag2 bag is a folder with metadata.yaml "
                       f"and its .mcap or .db3 files)")
    if not (path / "metadata.yaml").is_file():
        raise BagError(f"{path}: not a bag: no metadata.yaml in it")
    try:
        reader = Reader(path)
    except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds here
        raise BagError(f"{path}: cannot read the bag ({_one_line(exc)})") from None
    for f in _storage_paths(path):
        # A FIFO or a device would block the read forever; a missing file is rosbags' error.
        if f.exists() and not f.is_file():
            raise BagError(f"{f}: the bag's storage file is not a regular file")
    try:
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds here
        raise BagError(f"{path}: cannot read the bag ({_one_line(exc)})") from None
    try:
        bag = BagReader(path, reader)
        if require_messages and bag.message_count == 0:
            raise BagError(f"{path}: the bag has no messages")
    except BaseException:
        try:
            reader.close()
        except Exception:  # noqa: BLE001
            pass
        raise
    return bag


class BagWriter:
    """A new rosbag2 bag (version 9) at ``path`` with ``storage`` ``mcap`` or ``sqlite3``.

    ``add_topic`` returns a handle for ``write(handle, ns, data)``; ``close`` writes
    ``metadata.yaml`` (a bag without it is not a bag: always close, also on errors)."""

    def __init__(self, path: str | Path, storage: str = "mcap"):
        from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(f"unknown storage {storage!r} (use {' or '.join(STORAGES)})")
        if self.path.exists():
            raise BagError(f"{self.path}: exists already (a bag is never overwritten)")
        parent = self.path.parent if str(self.path.parent) else Path(".")
        if not parent.is_dir():
            raise BagError(f"{self.path}: cannot create the bag: folder {parent} does not "
                           f"exist")
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        try:
            self._writer = Writer(self.path, version=9, storage_plugin=plugin)
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"{self.path}: cannot create the bag ({_one_line(exc)})") from None
        from .locking import lock_exclusive

        # Held until close (the kernel drops it if this process dies): bag-reindex refuses
        # a storage file that is being written.
        self._locks = [lock_exclusive(p) for p in sorted(self.path.iterdir())
                       if p.suffix in (".mcap", ".db3")]
        self.storage = storage
        self.counts: dict[str, int] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, qos: Sequence = ()):
        """Register ``topic`` of ROS 2 type ``msgtype`` (e.g. ``sensor_msgs/msg/Imu``)."""
        ts = jazzy_typestore()
        if msgtype not in ts.fielddefs:
            raise BagError(f"{self.path}: message type {msgtype} (topic {topic}) is not in "
                           f"the ROS 2 Jazzy typestore")
        conn = self._writer.add_connection(topic, msgtype, typestore=ts,
                                           offered_qos_profiles=list(qos))
        self.counts[topic] = 0
        return conn

    def _failed(self, exc: BaseException) -> BagError:
        """A storage error (a full disk: sqlite3.OperationalError, OSError) as one line."""
        return BagError(f"{self.path}: cannot write the bag ({_one_line(exc)})")

    def write(self, conn, ns: int, data: bytes | memoryview) -> None:
        import sqlite3

        try:
            self._writer.write(conn, int(ns), data)
        except (sqlite3.Error, OSError) as exc:
            raise self._failed(exc) from None
        self.counts[conn.topic] += 1

    def flush(self) -> None:
        """Make what was written so far survive the process being killed: sqlite3 commits
        its transaction, mcap closes the pending chunk and flushes the file (a bag whose
        writer died is then recovered with ``ukf-orientation bag-reindex``)."""
        if self.closed:
            return
        storage = getattr(self._writer, "storage", None)
        if storage is None:
            return
        import sqlite3

        try:
            if self.storage == "sqlite3":
                storage.conn.commit()
            else:
                if storage.chunk.bio.tell():
                    storage.close_chunk()
                storage.bio.flush()
        except (sqlite3.Error, OSError) as exc:
            raise self._failed(exc) from None

    def close(self) -> None:
        import sqlite3

        if not self.closed:
            self.closed = True
            from .locking import unlock

            try:
                self._writer.close()
                if self.storage == "mcap":        # rosbags leaves the chunk CRCs at 0
                    from .integrity import write_chunk_crcs

                    for f in self.path.glob("*.mcap"):
                        write_chunk_crcs(f)
            except (sqlite3.Error, OSError) as exc:
                raise self._failed(exc) from None
            finally:
                for fd in self._locks:
                    unlock(fd)
                self._locks = []

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
