"""Bag I/O: rosbag2's MCAP layout, independent readers, truncated and broken files, rosbag2-written bags."""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from noise_shadow_ros.ros.bag import (
    BagError,
    BagReader,
    BagTruncatedWarning,
    BagWriter,
    message_definition,
    qos_profiles_from_yaml,
    qos_profiles_to_yaml,
    type_hash,
)

SHARE = Path(sys.prefix) / "share"
SEP = "=" * 80 + "\n"


def _msg_text(package, name):
    return (SHARE / package / "msg" / f"{name}.msg").read_text()


def _image(height=4, width=5, seed=0, stamp_ns=0):
    from sensor_msgs.msg import Image

    rng = np.random.default_rng(seed)
    pixels = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    msg = Image(height=height, width=width, encoding="rgb8", is_bigendian=0, step=width * 3)
    msg.header.frame_id = "camera"
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.data = pixels.tobytes()
    return msg


def _write_sample(path, n=6):
    """Images on /image_raw and strings on /note, interleaved; returns [(topic, type, bytes, t)]."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    written = []
    with BagWriter(path, chunk_size=600) as w:
        w.add_topic("/image_raw", "sensor_msgs/msg/Image",
                    [{"reliability": "best_effort", "durability": "volatile", "depth": 5}])
        w.add_topic("/note", "std_msgs/msg/String")
        for i in range(n):
            t = 1_700_000_000_000_000_000 + i * 33_000_000
            data = serialize_message(_image(seed=i, stamp_ns=t))
            w.write("/image_raw", data, t)
            written.append(("/image_raw", "sensor_msgs/msg/Image", data, t))
            note = serialize_message(String(data=f"frame {i}"))
            w.write("/note", note, t + 1000)
            written.append(("/note", "std_msgs/msg/String", note, t + 1000))
    return written


# -- message definitions and type hashes ------------------------------------------------------------------
def test_image_definition_is_rosbag2s_concatenation():
    expected = (_msg_text("sensor_msgs", "Image") + "\n" + SEP + "MSG: std_msgs/Header\n"
                + _msg_text("std_msgs", "Header") + "\n" + SEP + "MSG: builtin_interfaces/Time\n"
                + _msg_text("builtin_interfaces", "Time"))
    assert message_definition("sensor_msgs/msg/Image") == expected
    assert message_definition("sensor_msgs/Image") == expected


def test_definition_lists_each_dependency_once_depth_first_sorted():
    text = message_definition("diagnostic_msgs/msg/DiagnosticArray")
    names = re.findall(r"^MSG: (\S+)$", text, flags=re.M)
    # DiagnosticArray -> {diagnostic_msgs/DiagnosticStatus, std_msgs/Header} (sorted, as std::set);
    # DiagnosticStatus -> KeyValue; Header -> Time.
    assert names == ["diagnostic_msgs/DiagnosticStatus", "diagnostic_msgs/KeyValue", "std_msgs/Header",
                     "builtin_interfaces/Time"]
    assert text.count(SEP) == 4


def test_type_hash_from_the_interface_json():
    import json

    document = json.loads((SHARE / "sensor_msgs" / "msg" / "Image.json").read_text())
    expected = [h["hash_string"] for h in document["type_hashes"] if h["type_name"] == "sensor_msgs/msg/Image"]
    assert type_hash("sensor_msgs/msg/Image") == expected[0]
    assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", type_hash("std_msgs/msg/String"))


def test_unknown_type_is_a_clear_error(tmp_path):
    with BagWriter(tmp_path / "x.mcap") as w:
        with pytest.raises(BagError, match="no_such_msgs"):
            w.add_topic("/x", "no_such_msgs/msg/Thing")
        with pytest.raises(ValueError, match="absolute"):
            w.add_topic("relative", "std_msgs/msg/String")


# -- QoS metadata -----------------------------------------------------------------------------------------
def test_qos_yaml_has_rosbag2s_shape_and_round_trips():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    profile = QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    text = qos_profiles_to_yaml([profile])
    assert text.startswith("- history: keep_last\n  depth: 7\n  reliability: best_effort\n"
                           "  durability: transient_local\n  deadline:\n    sec: ")
    assert text.endswith("avoid_ros_namespace_conventions: false")
    parsed = yaml.safe_load(text)
    assert parsed[0]["deadline"].keys() == {"sec", "nsec"}
    back = qos_profiles_from_yaml(text)[0]
    assert (back["depth"], back["reliability"], back["durability"]) == (7, "best_effort", "transient_local")
    # the integer form of rosbag2 metadata version <= 8
    old = qos_profiles_from_yaml("- history: 1\n  depth: 3\n  reliability: 2\n  durability: 2\n"
                                 "  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n"
                                 "  liveliness: 1\n  liveliness_lease_duration: {sec: 0, nsec: 0}\n"
                                 "  avoid_ros_namespace_conventions: false")[0]
    assert (old["history"], old["reliability"], old["durability"]) == ("keep_last", "best_effort", "volatile")


# -- layout and independent readers -----------------------------------------------------------------------
def test_layout_is_rosbag2s(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "sample.mcap"
    written = _write_sample(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    assert summary.statistics.message_count == len(written)
    assert summary.statistics.chunk_count >= 2
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert all(c.message_index_offsets for c in summary.chunk_indexes)
    schemas = {s.name: s for s in summary.schemas.values()}
    assert schemas["sensor_msgs/msg/Image"].encoding == "ros2msg"
    assert schemas["sensor_msgs/msg/Image"].data.decode() == message_definition("sensor_msgs/msg/Image")
    channels = {c.topic: c for c in summary.channels.values()}
    image = channels["/image_raw"]
    assert image.message_encoding == "cdr"
    assert image.metadata["topic_type_hash"] == type_hash("sensor_msgs/msg/Image")
    assert qos_profiles_from_yaml(image.metadata["offered_qos_profiles"])[0]["reliability"] == "best_effort"
    assert channels["/note"].metadata["offered_qos_profiles"] == ""


def test_round_trip_through_our_reader(tmp_path):
    path = tmp_path / "sample.mcap"
    written = _write_sample(path)
    with BagReader(path) as r:
        assert not r.truncated and r.problem is None
        assert r.topics == {"/image_raw": "sensor_msgs/msg/Image", "/note": "std_msgs/msg/String"}
        assert r.message_count == len(written)
        assert r.duration_ns == written[-1][3] - written[0][3]
        got = [(m.topic, m.type, m.data, m.log_time_ns) for m in r.messages()]
        assert got == written
        images = list(r.messages(topics=["/image_raw"], start_ns=written[4][3]))
        assert [m.log_time_ns for m in images] == [t for topic, _, _, t in written[4:] if topic == "/image_raw"]
        first = images[0].message()
        assert (first.height, first.width, first.encoding) == (4, 5, "rgb8")
        assert bytes(first.data) == _image(seed=2).data.tobytes()


def test_mcap_library_and_mcap_ros2_read_identical_bytes(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "sample.mcap"
    written = _write_sample(path)
    with open(path, "rb") as f:
        raw = [(c.topic, s.name, m.data, m.log_time) for s, c, m in make_reader(f).iter_messages()]
    assert raw == written
    with open(path, "rb") as f:
        decoded = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    images = [d for _, c, _, d in decoded if c.topic == "/image_raw"]
    assert images[3].width == 5 and bytes(images[3].data) == _image(seed=3).data.tobytes()
    assert [d.data for _, c, _, d in decoded if c.topic == "/note"][:2] == ["frame 0", "frame 1"]


def test_rosbags_readers_read_identical_bytes(tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader

    path = tmp_path / "sample.mcap"
    written = _write_sample(path)
    with Reader(path) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {
            "/image_raw": "sensor_msgs/msg/Image", "/note": "std_msgs/msg/String"}
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        assert str(qos["/image_raw"][0].reliability).lower().endswith("best_effort")
        raw = [(c.topic, c.msgtype, bytes(d), t) for c, t, d in reader.messages()]
    assert raw == written
    with AnyReader([path]) as reader:
        decoded = [(c.topic, reader.deserialize(d, c.msgtype)) for c, _, d in reader.messages()]
        assert [bytes(d) for c, _, d in reader.messages()] == [w[2] for w in written]
    assert decoded[1][1].data == "frame 0"
    assert decoded[2][1].data.tobytes() == _image(seed=1).data.tobytes()


# -- rosbag2-written bags ---------------------------------------------------------------------------------
def test_reads_a_rosbag2_style_bag_written_by_rosbags(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    String = store.types["std_msgs/msg/String"]
    bag = tmp_path / "rosbag2_bag"
    expected = []
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for i in range(5):
            data = bytes(store.serialize_cdr(String(data=f"hello {i}"), "std_msgs/msg/String"))
            w.write(conn, 1000 + i, data)
            expected.append(data)
    mcap_files = sorted(bag.glob("*.mcap"))
    assert (bag / "metadata.yaml").is_file() and len(mcap_files) == 1
    for path in (bag, mcap_files[0]):
        with BagReader(path) as r:
            assert r.topics == {"/chatter": "std_msgs/msg/String"} and not r.truncated
            messages = list(r.messages())
            assert [m.data for m in messages] == expected
            assert [m.log_time_ns for m in messages] == [1000, 1001, 1002, 1003, 1004]
            assert messages[4].message().data == "hello 4"


# -- broken and truncated ---------------------------------------------------------------------------------
def test_unreadable_files_name_the_file(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        BagReader(tmp_path / "absent.mcap")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(BagError, match=r"empty\.mcap.*empty"):
        BagReader(empty)
    text = tmp_path / "notes.mcap"
    text.write_text("this is not a bag at all")
    with pytest.raises(BagError, match=r"notes\.mcap: not an MCAP file"):
        BagReader(text)
    with pytest.raises(BagError, match="exists already"):
        BagWriter(text)


def test_cut_file_yields_complete_chunks_then_warns(tmp_path):
    path = tmp_path / "sample.mcap"
    written = _write_sample(path, n=8)
    data = path.read_bytes()
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    # cut in the middle of the 4th chunk: chunks 1-3 (and nothing of the 4th) must come back
    cut_chunk = chunks[3]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: cut_chunk.chunk_start_offset + cut_chunk.chunk_length // 2])
    r = BagReader(cut)
    assert r.truncated and "cut.mcap" in r.problem and "CHUNK" in r.problem
    with pytest.warns(BagTruncatedWarning, match="cut.mcap"):
        got = [(m.topic, m.type, m.data, m.log_time_ns) for m in r.messages()]
    expected_count = sum(1 for w in written if w[3] <= chunks[2].message_end_time)
    assert got == written[:expected_count] and expected_count > 0
    assert r.message_count == expected_count
    with pytest.raises(BagError, match="truncated"):
        list(r.messages(on_truncated="raise"))


def test_corrupt_chunk_stops_the_scan_with_a_reason(tmp_path):
    path = tmp_path / "sample.mcap"
    written = _write_sample(path, n=4)
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    data = bytearray(path.read_bytes()[: chunks[-1].chunk_start_offset + chunks[-1].chunk_length])
    middle = chunks[1].chunk_start_offset + chunks[1].chunk_length - 10
    data[middle] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = BagReader(bad)
    assert r.truncated and "corrupt" in r.problem
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagTruncatedWarning)
        got = list(r.messages())
    in_first_chunk = [w for w in written if w[3] <= chunks[0].message_end_time]
    assert [(m.topic, m.type, m.data, m.log_time_ns) for m in got] == in_first_chunk and in_first_chunk


WRITER_SCRIPT = textwrap.dedent("""
    import sys, time
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    from noise_shadow_ros.ros.bag import BagWriter
    w = BagWriter(sys.argv[1], chunk_size=2000)
    w.add_topic("/count", "std_msgs/msg/String")
    i = 0
    while True:
        w.write("/count", serialize_message(String(data=f"message {i:06d} " + "x" * 100)), 1000 + i)
        i += 1
        if i == 200:
            print("ready", flush=True)
        if i > 200:
            time.sleep(0.001)
""")


def test_sigkill_while_writing_leaves_a_readable_prefix(tmp_path):
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from noise_shadow_ros.ros.local_dds import local_dds_environment

    path = tmp_path / "killed.mcap"
    script = tmp_path / "writer.py"
    script.write_text(WRITER_SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script), str(path)], stdout=subprocess.PIPE,
                            env=local_dds_environment(), text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    r = BagReader(path)
    assert r.truncated and "killed.mcap" in r.problem
    with pytest.warns(BagTruncatedWarning):
        messages = list(r.messages())
    assert len(messages) >= 150  # 200 messages of ~130 bytes in 2000-byte chunks: all but the open chunk
    texts = [deserialize_message(m.data, String).data for m in messages]
    assert texts == [f"message {i:06d} " + "x" * 100 for i in range(len(messages))]
    assert [m.log_time_ns for m in messages] == list(range(1000, 1000 + len(messages)))


# -- noise-shadow bag info --------------------------------------------------------------------------------
def test_bag_info_cli(tmp_path, capsys):
    import json

    from noise_shadow_ros.cli import main

    path = tmp_path / "sample.mcap"
    written = _write_sample(path, n=3)
    assert main(["bag", "info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["message_count"] == 6 and info["truncated"] is False
    assert {t["topic"]: t["message_count"] for t in info["topics"]} == {"/image_raw": 3, "/note": 3}
    assert info["duration_s"] == pytest.approx((written[-1][3] - written[0][3]) / 1e9)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-100])
    assert main(["bag", "info", str(cut)]) == 1
    assert "truncated:    yes" in capsys.readouterr().out
    assert main(["bag", "info", str(tmp_path / "nope.mcap")]) == 2
    assert "no such bag" in capsys.readouterr().err
