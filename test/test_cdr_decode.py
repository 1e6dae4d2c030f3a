"""The fixed-layout CDR decoder (``conversions/cdr_decode``) and the one-pass bag read
(``bags/streams.read_streams``) against rosbags' own deserialiser, on real bags written by
rosbags' Writer and serialiser (issue 28): every stamp, frame_id and float64 bit the same,
the messages off the layout (big-endian, odd sizes, damaged strings) handed to rosbags with
the same result or the same error, and ``estimate`` opening the bag once."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ukf_orientation.bags import jazzy_typestore, offered_qos, open_bag
from ukf_orientation.bags.streams import read_streams
from ukf_orientation.cli import main as cli_main
from ukf_orientation.conversions.cdr_decode import LAYOUTS, decode_stamped, flatten

IMU, MAG = "sensor_msgs/msg/Imu", "sensor_msgs/msg/MagneticField"
QS, POSE = "geometry_msgs/msg/QuaternionStamped", "geometry_msgs/msg/PoseStamped"
#: frame_ids of many lengths (every padding case), empty, long, multi-byte UTF-8
FRAMES = ["", "a", "ab", "abc", "imu", "imu_link", "x" * 7, "y" * 8, "z" * 9, "é∂ƒ",
          "sensor/imu_" + "k" * 70, "日本語のフレーム"]
SPECIAL = [np.nan, -np.nan, np.inf, -np.inf, -0.0, 0.0, 5e-324, -1.0, 1.7976931348623157e308]


def _values(rng, k: int) -> np.ndarray:
    """``k`` float64: mostly normal draws, some special values (NaN, ±inf, -0, subnormal)."""
    v = rng.normal(size=k) * 10.0 ** rng.integers(-8, 8, size=k)
    pick = rng.random(k) < 0.15
    v[pick] = rng.choice(SPECIAL, size=int(pick.sum()))
    return v


def _message(T, msgtype: str, ns: int, frame: str, v: np.ndarray):
    """A rosbags message of ``msgtype`` holding the float64 block ``v`` (LAYOUTS order)."""
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    V3, Q, P = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"], \
        T["geometry_msgs/msg/Point"]
    h = Header(stamp=Time(sec=int(ns // 10**9), nanosec=int(ns % 10**9)), frame_id=frame)
    f = [float(x) for x in v]
    if msgtype == IMU:
        return T[IMU](header=h, orientation=Q(*f[0:4]), orientation_covariance=v[4:13],
                      angular_velocity=V3(*f[13:16]), angular_velocity_covariance=v[16:25],
                      linear_acceleration=V3(*f[25:28]),
                      linear_acceleration_covariance=v[28:37])
    if msgtype == MAG:
        return T[MAG](header=h, magnetic_field=V3(*f[0:3]), magnetic_field_covariance=v[3:12])
    if msgtype == QS:
        return T[QS](header=h, quaternion=Q(*f[0:4]))
    return T[POSE](header=h, pose=T["geometry_msgs/msg/Pose"](position=P(*f[0:3]),
                                                               orientation=Q(*f[3:7])))


def _write_bag(path: Path, storage: str, topics: dict, n: int, *, seed: int = 0,
               big_endian_every: int = 0, extra: dict | None = None,
               unit_truth: bool = False):
    """A bag of ``topics`` (name → msgtype), ``n`` messages each, interleaved, written by
    rosbags' Writer with rosbags' serialiser; ``big_endian_every``: every k-th message
    big-endian CDR; ``extra``: ``{(topic, index): bytes}`` messages written as given
    instead; ``unit_truth``: QuaternionStamped values unit quaternions. Returns ``{topic: [serialized bytes, ...]}`` in bag order."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = jazzy_typestore()
    rng = np.random.default_rng(seed)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    written: dict[str, list[bytes]] = {t: [] for t in topics}
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns = {t: w.add_connection(t, m, typestore=ts, offered_qos_profiles=[offered_qos()])
                 for t, m in topics.items()}
        for i in range(n):
            for j, (t, msgtype) in enumerate(topics.items()):
                ns = int(rng.integers(0, 2**31)) * 10**9 + int(rng.integers(0, 10**9))
                v = _values(rng, LAYOUTS[msgtype])
                if unit_truth and msgtype == QS:          # what evaluate can score
                    v = rng.normal(size=4)
                    v /= np.linalg.norm(v)
                m = _message(ts.types, msgtype, ns, FRAMES[(i + j) % len(FRAMES)], v)
                le = not (big_endian_every and i % big_endian_every == big_endian_every - 1)
                data = bytes(ts.serialize_cdr(m, msgtype, little_endian=le))
                data = (extra or {}).get((t, i), data)
                written[t].append(data)
                w.write(conns[t], 1_000_000_000 + 10_000 * i + j, data)
    return written


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_decoder_is_rosbags_deserialiser_bit_for_bit(tmp_path, storage):
    topics = {"/imu": IMU, "/mag": MAG, "/q": QS, "/pose": POSE}
    written = _write_bag(tmp_path / "bag", storage, topics, 300, seed=1)
    ts = jazzy_typestore()
    with open_bag(tmp_path / "bag") as bag:
        raw = bag.read_topics(list(topics))
    for t, msgtype in topics.items():
        r = raw[t]
        assert [r.message(i) for i in range(len(r))] == written[t]      # the stored bytes
        block = decode_stamped(r.buffer, r.offsets, r.sizes, LAYOUTS[msgtype])
        assert block.ok.all(), t
        for i, data in enumerate(written[t]):
            m = ts.deserialize_cdr(data, msgtype)
            assert (block.sec[i], block.nanosec[i]) == (m.header.stamp.sec,
                                                         m.header.stamp.nanosec)
            assert block.frames[block.frame[i]] == m.header.frame_id
            assert block.values[i].tobytes() == np.array(flatten(m, msgtype)).tobytes(), (t, i)
        # The distinct frame_ids, in order of first appearance.
        firsts = list(dict.fromkeys(ts.deserialize_cdr(d, msgtype).header.frame_id
                                    for d in written[t]))
        assert block.frames == firsts


def test_columns_pick_from_the_block(tmp_path):
    written = _write_bag(tmp_path / "bag", "mcap", {"/imu": IMU}, 40, seed=2)
    with open_bag(tmp_path / "bag") as bag:
        r = bag.read_topics(["/imu"])["/imu"]
    whole = decode_stamped(r.buffer, r.offsets, r.sizes, 37).values
    some = decode_stamped(r.buffer, r.offsets, r.sizes, 37, columns=[36, 0, 13]).values
    assert some.tobytes() == whole[:, [36, 0, 13]].tobytes()
    assert len(written["/imu"]) == 40
    with pytest.raises(ValueError):
        decode_stamped(r.buffer, r.offsets, r.sizes, 37, columns=[37])


def _off_layout_messages():
    """Imu messages the fast path must not take, each with what rosbags makes of it."""
    ts = jazzy_typestore()
    rng = np.random.default_rng(3)
    good = bytes(ts.serialize_cdr(_message(ts.types, IMU, 5 * 10**9 + 7, "imu", _values(rng, 37)),
                                  IMU))
    fid_end = 16 + 4                                   # "imu" + NUL end at byte 20
    return {
        "big endian": bytes(ts.serialize_cdr(_message(ts.types, IMU, 10**9, "imu",
                                                      _values(rng, 37)), IMU,
                                             little_endian=False)),
        "two padding bytes": good + b"\x00\x00",       # rosbags accepts up to 3
        "eight extra bytes": good + bytes(8),          # rosbags refuses
        "no terminator": good[:fid_end - 1] + b"x" + good[fid_end:],
        "not UTF-8": good[:16] + b"\xff\xfe\xfd" + good[19:],
        "truncated": good[:100],
        "other encapsulation": b"\x00\x03" + good[2:],
    }


def test_messages_off_the_layout_are_left_to_rosbags(tmp_path):
    ts = jazzy_typestore()
    cases = _off_layout_messages()
    msgs = list(cases.values())
    from ukf_orientation.conversions.cdr_decode import concatenate

    buf, off, size = concatenate(msgs)
    block = decode_stamped(buf, off, size, 37)
    assert not block.ok.any(), dict(zip(cases, block.ok))
    assert (block.values == 0).all() and (block.frame == -1).all()
    # What rosbags makes of them: the first two decode, the rest are errors.
    for name, data in cases.items():
        try:
            ts.deserialize_cdr(data, IMU)
            decodes = True
        except Exception:  # noqa: BLE001
            decodes = False
        assert decodes == (name in ("big endian", "two padding bytes")), name


def _reference(bag_path: Path, topic: str, msgtype: str):
    """(stamps ns, float64 blocks, first non-empty frame_id, log ns): every message
    deserialised by rosbags' AnyReader, one at a time (the old way)."""
    from rosbags.highlevel import AnyReader

    ns, vals, logs, frame = [], [], [], ""
    with AnyReader([bag_path], default_typestore=jazzy_typestore()) as r:
        conns = [c for c in r.connections if c.topic == topic]
        for conn, log, raw in r.messages(connections=conns):
            m = r.deserialize(raw, msgtype)
            ns.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
            vals.append(flatten(m, msgtype))
            logs.append(log)
            frame = frame or m.header.frame_id
    return np.array(ns), np.array(vals), frame, np.array(logs)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_read_streams_is_deserialising_every_message(tmp_path, storage):
    """IMU, magnetometer and truth in one pass, some messages big-endian (rosbags decodes
    those), equal to rosbags message by message."""
    topics = {"/imu/data_raw": IMU, "/imu/mag": MAG, "/gt": QS}
    two = _off_layout_messages()
    extra = {("/imu/data_raw", 5): two["two padding bytes"]}
    _write_bag(tmp_path / "bag", storage, topics, 200, seed=4, big_endian_every=7,
               extra=extra, unit_truth=True)
    with open_bag(tmp_path / "bag") as bag:
        got = read_streams(bag, imu="/imu/data_raw", mag="/imu/mag", truth="/gt")
    ns, v, frame, logs = _reference(tmp_path / "bag", "/imu/data_raw", IMU)
    s = got.imu
    np.testing.assert_array_equal(s.ns, ns)
    np.testing.assert_array_equal(s.log_ns, logs)
    assert s.accel.tobytes() == np.ascontiguousarray(v[:, 25:28]).tobytes()
    assert s.gyro.tobytes() == np.ascontiguousarray(v[:, 13:16]).tobytes()
    np.testing.assert_array_equal(s.gyro_valid, v[:, 16] != -1.0)
    np.testing.assert_array_equal(s.accel_valid, v[:, 28] != -1.0)
    assert s.frame_id == frame == "a"            # the first non-empty one (message 0: "")
    ns, v, frame, logs = _reference(tmp_path / "bag", "/imu/mag", MAG)
    np.testing.assert_array_equal(got.mag.ns, ns)
    np.testing.assert_array_equal(got.mag.log_ns, logs)
    assert got.mag.field.tobytes() == np.ascontiguousarray(v[:, 0:3]).tobytes()
    assert got.mag.frame_id == frame
    assert got.truth[0] == "/gt"


@pytest.mark.parametrize("case,why", [
    ("eight extra bytes", "CDR message size mismatch"),
    ("no terminator", "Missing string terminator"),
    ("not UTF-8", "utf-8"),
    ("truncated", "Could not deserialize"),
])
def test_a_damaged_message_is_rosbags_error_in_one_line(tmp_path, capsys, case, why):
    msgs = _off_layout_messages()
    _write_bag(tmp_path / "bag", "mcap", {"/imu/data_raw": IMU}, 30, seed=5,
               extra={("/imu/data_raw", 12): msgs[case]})
    assert cli_main(["estimate", str(tmp_path / "bag"), "-o", str(tmp_path / "e.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "a message does not deserialize as sensor_msgs/msg/Imu" in err[0]
    assert why.lower() in err[0].lower(), err[0]
    assert not (tmp_path / "e.csv").exists()


def test_a_bad_nanosec_is_refused_before_a_later_damaged_message(tmp_path, capsys):
    """The first problem in bag order is the one said, as deserialising one message after
    the other said it."""
    ts = jazzy_typestore()
    rng = np.random.default_rng(6)
    good = bytes(ts.serialize_cdr(_message(ts.types, IMU, 10**9, "imu", _values(rng, 37)),
                                  IMU))
    bad_ns = good[:8] + (1_500_000_000).to_bytes(4, "little") + good[12:]
    msgs = _off_layout_messages()
    _write_bag(tmp_path / "bag", "mcap", {"/imu/data_raw": IMU}, 30, seed=6,
               extra={("/imu/data_raw", 3): bad_ns,
                      ("/imu/data_raw", 9): msgs["no terminator"]})
    assert cli_main(["estimate", str(tmp_path / "bag"), "-o", str(tmp_path / "e.csv")]) == 2
    err = capsys.readouterr().err
    assert "nanosec 1500000000" in err and "deserialize" not in err, err


def test_estimate_opens_the_bag_once(tmp_path, monkeypatch):
    """IMU and magnetometer of a bag come from one opening of it (the issue: three), and
    evaluate reads its ground truth in the same pass."""
    from rosbags.rosbag2 import Reader

    topics = {"/imu/data_raw": IMU, "/imu/mag": MAG, "/gt": QS}
    _write_bag(tmp_path / "bag", "mcap", topics, 50, seed=7, unit_truth=True)
    opened = []
    real_open = Reader.open

    def counting_open(self):
        opened.append(self.path)
        return real_open(self)

    monkeypatch.setattr(Reader, "open", counting_open)
    cli_main(["estimate", str(tmp_path / "bag"), "-o", str(tmp_path / "e.csv")])
    assert len(opened) == 1, opened
    opened.clear()
    cli_main(["evaluate", str(tmp_path / "bag")])
    assert len(opened) == 1, opened


# ---- the mcap read chunk by chunk (bags/mcap_chunks) against rosbags' iterator ----------

def _both(bag_path: Path, topics=None):
    """``(chunked, rosbags)`` read_topics of the bag; the chunked path must apply."""
    with open_bag(bag_path) as bag:
        topics = topics or [t.name for t in bag.topics]
        chunked = bag._read_chunked(topics)
        assert chunked is not None, "the chunked read did not apply"
        return chunked, bag.read_topics(topics, chunked=False)


def _same(a, b):
    assert a.keys() == b.keys()
    for t in a:
        assert len(a[t]) == len(b[t]), t
        np.testing.assert_array_equal(a[t].log_ns, b[t].log_ns)
        assert [a[t].message(i) for i in range(len(a[t]))] == \
            [b[t].message(i) for i in range(len(b[t]))], t


@pytest.mark.parametrize("reserve", ["up front", "pieces"])
def test_chunked_read_is_rosbags_order_with_ties_and_unsorted_chunks(tmp_path, monkeypatch,
                                                                     reserve):
    """Many chunks (BagWriter.flush closes one), log times out of order inside a chunk and
    equal across chunks, a camera-sized topic beside the IMU's (its chunks copied out, not
    kept whole): the same messages in the same order as rosbags' iterator gives them; with
    the buffer reserved up front and (a bag beyond the reserve) joined from pieces."""
    from ukf_orientation.bags import BagWriter, mcap_chunks

    if reserve == "pieces":
        monkeypatch.setattr(mcap_chunks, "_RESERVE_MAX", 0)

    ts = jazzy_typestore()
    rng = np.random.default_rng(8)
    with BagWriter(tmp_path / "bag", "mcap") as w:
        imu = w.add_topic("/imu/data_raw", IMU)
        mag = w.add_topic("/imu/mag", MAG)
        img = w.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
        frame = bytes(ts.serialize_cdr(ts.types["sensor_msgs/msg/Image"](
            header=ts.types["std_msgs/msg/Header"](
                stamp=ts.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
                frame_id="cam"), height=100, width=100, encoding="rgb8", is_bigendian=0,
            step=300, data=rng.integers(0, 256, 30000, dtype=np.uint8)),
            "sensor_msgs/msg/Image"))
        for i in range(600):
            t = 10**9 + 10**7 * (i // 3)                  # three messages per log time
            if i % 5 == 0:
                t += 5 * 10**6                           # then one out of order
            m = _message(ts.types, IMU, t, "imu", _values(rng, 37))
            w.write(imu, t, ts.serialize_cdr(m, IMU))
            if i % 4 == 0:
                w.write(mag, t, ts.serialize_cdr(_message(ts.types, MAG, t, "imu",
                                                          _values(rng, 12)), MAG))
            if i % 50 == 0:
                w.write(img, t, frame)
            if i % 37 == 36:
                w.flush()                                # a chunk ends here
    chunked, slow = _both(tmp_path / "bag")
    _same(chunked, slow)
    assert len(chunked["/imu/data_raw"]) == 600 and len(chunked["/camera/image_raw"]) == 12
    # The IMU and the magnetometer alone: the frames' bytes are not in their buffer.
    chunked, slow = _both(tmp_path / "bag", ["/imu/data_raw", "/imu/mag"])
    _same(chunked, slow)
    assert len(chunked["/imu/data_raw"].buffer) < 600 * 400 + 150 * 200


def test_chunked_read_of_the_sample_and_a_bag_rosbags_wrote(repo_root, tmp_path):
    _same(*_both(repo_root / "bags" / "sample"))
    _write_bag(tmp_path / "bag", "mcap", {"/imu": IMU, "/mag": MAG, "/q": QS}, 400, seed=9)
    _same(*_both(tmp_path / "bag"))


def test_a_changed_byte_in_a_chunk_is_rosbags_error(repo_root, tmp_path, capsys):
    """A chunk whose CRC does not match: the chunked read leaves it to rosbags, whose error
    ``estimate`` says in one line, as before."""
    import shutil

    bag = tmp_path / "bag"
    shutil.copytree(repo_root / "bags" / "sample", bag)
    (f,) = bag.glob("*.mcap")
    data = bytearray(f.read_bytes())
    at = data.find(b"imu_link", len(data) // 3)
    data[at] ^= 0x20
    f.write_bytes(bytes(data))
    with open_bag(bag) as b:
        assert b._read_chunked(["/imu/data_raw"]) is None
        with pytest.raises(Exception) as slow:
            b.read_topics(["/imu/data_raw"], chunked=False)
    assert cli_main(["estimate", str(bag), "--no-mag", "-o", str(tmp_path / "e.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "damaged" in err[-1] and str(slow.value) in err[-1], err
