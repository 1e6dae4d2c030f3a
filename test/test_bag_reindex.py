"""``bag-reindex`` never destroys data (issue 19): it keeps every earlier original
(numbered), refuses a bag that is being written (the package's recorder, or any writer
holding the storage file open), reports exactly what it kept and rebuilt, and fails when
nothing could be recovered. Real bags written by the package's writer and by rosbags' own,
the package's recorder node on a fresh context, the command line in-process."""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest
from rclpy.parameter import Parameter

from ros_helpers import ros  # noqa: F401 (a fixture)
from ukf_orientation.bags import BagWriter, open_bag
from ukf_orientation.bags.recover import scan_mcap
from ukf_orientation.cli import main as cli_main

IMU = "sensor_msgs/msg/Imu"


def digest(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


def reindex(capsys, bag):
    code = cli_main(["bag-reindex", str(bag)])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


@pytest.fixture(scope="module")
def imu_messages(repo_root):
    """``(log time, CDR bytes)`` of the sample bag's 1000 IMU messages."""
    with open_bag(repo_root / "bags" / "sample") as b:
        return [(ns, bytes(d)) for _, ns, d in b.messages(["/imu/data_raw"])]


def write_chunked(folder: Path, messages, per_chunk: int = 100) -> Path:
    """A complete mcap bag from the package's writer, one chunk per ``per_chunk`` messages
    (as the recorder commits once a second); its storage file."""
    w = BagWriter(folder, "mcap")
    conn = w.add_topic("/imu/data_raw", IMU)
    for i, (ns, data) in enumerate(messages):
        w.write(conn, ns, data)
        if (i + 1) % per_chunk == 0:
            w.flush()
    w.close()
    return next(folder.glob("*.mcap"))


def damaged_copy(storage: Path, dst: Path, keep: float) -> int:
    """``dst``: the first ``keep`` of ``storage``'s bytes (its writer killed); the complete
    messages it holds."""
    data = storage.read_bytes()
    dst.write_bytes(data[:int(len(data) * keep)])
    return len(scan_mcap(dst)[1])


def test_a_second_reindex_keeps_the_first_original(imu_messages, tmp_path, capsys):
    """A folder with a damaged X.mcap and the X.mcap.orig of an earlier reindex: the
    1000-message .orig was replaced by the damaged file (os.replace), exit 0."""
    full = write_chunked(tmp_path / "full", imu_messages)
    bag = tmp_path / "ri_trunc"
    bag.mkdir()
    x = bag / "good.mcap"                  # not the folder's name: the report must say so
    n_damaged = damaged_copy(full, x, 0.35)
    assert 0 < n_damaged < len(imu_messages)
    orig = bag / "good.mcap.orig"          # what an earlier reindex kept: all 1000
    shutil.copyfile(full, orig)
    before = {orig: digest(orig), x: digest(x)}
    code, out, err = reindex(capsys, bag)
    assert code == 0, err
    assert digest(orig) == before[orig]                      # the earlier original, kept
    assert digest(bag / "good.mcap.orig.2") == before[x]     # today's damaged file, kept
    # It says exactly what it kept and what it rebuilt, under the names on disk.
    assert f"rebuilt good.mcap with {n_damaged} messages" in out, out
    assert "kept as good.mcap.orig.2" in out and "ri_trunc.mcap" not in out, out
    with open_bag(bag) as b:
        assert [bytes(d) for _, _, d in b.messages()] == [d for _, d in
                                                          imu_messages[:n_damaged]]
    # A third time (the folder's storage damaged again) keeps both earlier ones.
    assert damaged_copy(full, bag / "good.mcap", 0.6) > 0
    (bag / "metadata.yaml").rename(tmp_path / "meta.yaml")
    code, out, err = reindex(capsys, bag)
    assert code == 0, err
    assert digest(orig) == before[orig] and digest(bag / "good.mcap.orig.2") == before[x]
    assert (bag / "good.mcap.orig.3").is_file() and "kept as good.mcap.orig.3" in out, out


def test_nothing_recovered_is_a_failure_and_leaves_the_bag(imu_messages, tmp_path, capsys):
    """A rebuild with 0 messages was called a success (exit 0), the file renamed."""
    full = write_chunked(tmp_path / "full", imu_messages, per_chunk=2000)
    bag = tmp_path / "cut"
    bag.mkdir()
    assert damaged_copy(full, bag / "cut.mcap", 0.5) == 0        # no complete chunk
    before = digest(bag / "cut.mcap")
    code, out, err = reindex(capsys, bag)
    assert code == 2 and "nothing could be recovered" in err, (out, err)
    assert len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in bag.iterdir()) == ["cut.mcap"]
    assert digest(bag / "cut.mcap") == before


def test_the_writers_lock_is_held_while_a_bag_is_open(imu_messages, tmp_path):
    from ukf_orientation.bags.locking import locked_by_a_writer

    for storage in ("mcap", "sqlite3"):
        w = BagWriter(tmp_path / storage, storage)
        f = next(p for p in (tmp_path / storage).iterdir() if p.suffix in (".mcap", ".db3"))
        assert locked_by_a_writer(f)
        w.close()
        assert not locked_by_a_writer(f)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_reindex_refuses_a_bag_the_recorder_is_writing(ros, imu_messages, tmp_path, capsys,
                                                       storage):
    """bag-reindex on a bag still being recorded (no metadata.yaml yet, like a killed one)
    renamed the live file to .orig; the recorder went on writing into it and at exit wrote
    a metadata.yaml listing every message for the rebuilt file, which held fewer (a second
    reindex then lost them for good). The package's recorder node records here, and its
    storage holds committed messages when bag-reindex is asked."""
    from std_msgs.msg import String

    from ukf_orientation.nodes.recorder_node import BagRecorder

    out = tmp_path / "live"
    rec = ros.add(BagRecorder, parameter_overrides=[
        Parameter("topics", value=["chatter"]), Parameter("types", value=["std_msgs/msg/String"]),
        Parameter("output", value=str(out)), Parameter("storage", value=storage)])
    talker = ros.node("talker")
    pub = talker.create_publisher(String, "chatter", 1000)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0)
    topic = f"{rec.get_namespace()}/chatter"
    sent = 0

    def publish(n):
        nonlocal sent
        for _ in range(n):
            pub.publish(String(data=f"message {sent}"))
            sent += 1

    publish(200)
    storage_file = next(p for p in out.iterdir() if p.suffix in (".mcap", ".db3"))

    def committed() -> int:
        rec._flush()                      # what its one-second timer does
        if storage == "mcap":
            return len(scan_mcap(storage_file)[1])
        from ukf_orientation.bags.recover import scan_sqlite3

        return len(scan_sqlite3(storage_file)[1])

    assert ros.spin_until(lambda: rec.counts[topic] == 200 and committed() == 200, 10)
    assert not (out / "metadata.yaml").exists()         # looks like a killed recorder's
    inode = storage_file.stat().st_ino
    code, _, err = reindex(capsys, out)
    assert code == 2 and "is being written" in err, err
    assert storage_file.stat().st_ino == inode and not list(out.glob("*.orig*"))
    publish(150)                                        # it records on, untouched
    assert ros.spin_until(lambda: rec.counts[topic] == 350, 10)
    rec.close()
    with open_bag(out) as b:
        got = [bytes(d) for _, _, d in b.messages()]
    assert len(got) == 350
    code, out_text, _ = reindex(capsys, out)
    assert code == 0 and "nothing to do" in out_text


def test_reindex_refuses_a_file_another_writer_holds_open(repo_root, tmp_path, capsys):
    """Not only the package's recorder: any writer (here rosbags' own Writer, as
    ``ros2 bag record`` would hold it) that has the storage file open for writing."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from ukf_orientation.bags import jazzy_typestore

    out = tmp_path / "foreign"
    store = jazzy_typestore()
    with open_bag(repo_root / "bags" / "sample") as b:
        msgs = [(t, ns, bytes(d)) for t, ns, d in b.messages()]
        types = {t.name: t.msgtype for t in b.topics}
    w = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    try:
        conns = {t: w.add_connection(t, typ, typestore=store) for t, typ in types.items()}
        for t, ns, d in msgs:                     # 2.7 MB: some chunks are complete
            w.write(conns[t], ns, d)
        storage_file = next(out.glob("*.mcap"))
        assert scan_mcap(storage_file)[1]
        before = digest(storage_file)
        code, _, err = reindex(capsys, out)
        assert code == 2 and "is being written" in err and "open for writing" in err, err
        assert digest(storage_file) == before and not list(out.glob("*.orig*"))
    finally:
        w.close()
    with open_bag(out) as b:
        assert b.message_count == len(msgs)
