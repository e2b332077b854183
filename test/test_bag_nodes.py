"""bag_player_node and bag_recorder_node, driven through ~/change_state from a test client node.

Each test has its own rclpy.Context; the recorder's SIGTERM / SIGINT handling is checked on a subprocess
started with the console script and the localhost-only DDS environment.
"""
from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from noise_shadow_ros.ros.bag import BagReader, BagWriter, qos_profiles_from_yaml
from noise_shadow_ros.ros.bag_player_node import BagPlayerNode, parse_remaps
from noise_shadow_ros.ros.bag_recorder_node import BagRecorderNode, resolve_output_path
from noise_shadow_ros.ros.local_dds import local_dds_environment
from test_lifecycle_base import RosHarness

CONFIGURE, ACTIVATE = Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE
DEACTIVATE, CLEANUP = Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP
RELIABLE = [{"reliability": "reliable", "durability": "volatile", "depth": 10}]


@pytest.fixture
def ros():
    harness = RosHarness()
    yield harness
    harness.close()


def _image_bytes(i):
    from sensor_msgs.msg import Image

    msg = Image(height=3, width=4, encoding="mono8", step=4)
    msg.header.frame_id = f"f{i}"
    msg.data = bytes((i * 7 + k) % 256 for k in range(12))
    return serialize_message(msg)


def _source_bag(path, n=12, spacing_ns=20_000_000):
    """/cam/image (Image) and /cam/note (String), alternating every ``spacing_ns``."""
    written = []
    with BagWriter(path) as w:
        w.add_topic("/cam/image", "sensor_msgs/msg/Image", RELIABLE)
        w.add_topic("/cam/note", "std_msgs/msg/String", RELIABLE)
        for i in range(n):
            t = 5_000_000_000 + i * spacing_ns
            if i % 2 == 0:
                topic, data = "/cam/image", _image_bytes(i)
            else:
                topic, data = "/cam/note", serialize_message(String(data=f"note {i}"))
            w.write(topic, data, t)
            written.append((topic, data, t))
    return written


def _recorder(ros, output, topics, **extra):
    overrides = [Parameter("topics", value=topics), Parameter("output", value=str(output)),
                 Parameter("discovery_period", value=0.05)]
    overrides += [Parameter(k, value=v) for k, v in extra.items()]
    return ros.add(BagRecorderNode(context=ros.context, parameter_overrides=overrides))


def _player(ros, bag, **extra):
    overrides = [Parameter("bag", value=str(bag)), Parameter("wait_for_subscribers_timeout", value=5.0)]
    overrides += [Parameter(k, value=v) for k, v in extra.items()]
    return ros.add(BagPlayerNode(context=ros.context, parameter_overrides=overrides))


def test_player_to_recorder_round_trip_keeps_bytes_order_and_timing(ros, tmp_path):
    source = tmp_path / "source.mcap"
    written = _source_bag(source)
    player = _player(ros, source, rate=2.0)
    recorder = _recorder(ros, tmp_path / "copy.mcap", ["/cam/image", "/cam/note"])
    assert ros.change_state("bag_player", CONFIGURE)
    assert ros.change_state("bag_recorder", CONFIGURE)
    assert ros.change_state("bag_recorder", ACTIVATE)
    ros.wait_for(lambda: not recorder.diagnostics_values()["waiting_for"], what="recorder subscribed")
    assert ros.change_state("bag_player", ACTIVATE)
    ros.wait_for(lambda: player.finished_playing, timeout=10, what="playback to finish")
    ros.wait_for(lambda: ros.get_state("bag_player") == "inactive", what="player inactive when done")
    ros.wait_for(lambda: sum(int(v) for k, v in recorder.diagnostics_values().items()
                             if k.startswith("messages.")) == len(written), what="all messages recorded")
    assert ros.change_state("bag_recorder", DEACTIVATE)
    recorded_path = recorder.last_output
    assert recorded_path == tmp_path / "copy.mcap"
    with BagReader(recorded_path) as r:
        assert not r.truncated
        assert r.topics == {"/cam/image": "sensor_msgs/msg/Image", "/cam/note": "std_msgs/msg/String"}
        recorded = list(r.messages())
        info = r.topic_info()["/cam/image"]
    # bytes and order per topic (DDS orders a topic's messages; across topics 10 ms apart, load may swap them)
    for topic in ("/cam/image", "/cam/note"):
        assert [m.data for m in recorded if m.topic == topic] == [d for t, d, _ in written if t == topic]
    # original timing at rate 2: the player's pace, judged on the publisher's source timestamps (the recorder
    # stores them as publish time) so delivery delays on a loaded machine do not count, and by the median of
    # the pairwise slopes (Theil-Sen) so one message the player's thread sent late does not either
    by_bag = {d: t for _, d, t in written}
    bag_s = np.array([by_bag[m.data] for m in recorded]) / 1e9
    sent_s = np.array([m.publish_time_ns for m in recorded]) / 1e9
    assert all(m.publish_time_ns != m.log_time_ns for m in recorded)  # a source timestamp, not the receipt time
    assert np.all(sent_s <= np.array([m.log_time_ns for m in recorded]) / 1e9 + 0.001)  # sent before received
    i, j = np.triu_indices(len(recorded), 1)
    slope = np.median((sent_s[j] - sent_s[i]) / (bag_s[j] - bag_s[i]))
    assert 0.8 / 2.0 <= slope <= 1.25 / 2.0, slope  # wall s per bag s at rate 2
    # the recorder stored the player's offered QoS and the type hash
    assert qos_profiles_from_yaml(info.offered_qos_profiles)[0]["reliability"] == "reliable"
    assert info.type_hash.startswith("RIHS01_")


def test_player_filter_remap_and_offset(ros, tmp_path):
    source = tmp_path / "source.mcap"
    written = _source_bag(source, n=10, spacing_ns=10_000_000)
    got = []
    ros.client.create_subscription(String, "/renamed", lambda m: got.append(m.data),
                                   QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    player = _player(ros, source, topics=["/cam/note"], remap=["/cam/note:=/renamed"], start_offset=0.045,
                     rate=5.0)
    assert ros.change_state("bag_player", CONFIGURE)
    assert ros.change_state("bag_player", ACTIVATE)
    ros.wait_for(lambda: player.finished_playing, timeout=10, what="playback to finish")
    ros.wait_for(lambda: len(got) >= 3, what="the last message to arrive")
    time.sleep(0.05)
    # notes are the odd frames at 10 ms spacing; 45 ms in skips notes 1 and 3
    assert got == [f"note {i}" for i in (5, 7, 9)]
    assert len(written) == 10


def test_player_refuses_bad_configuration(ros, tmp_path):
    source = tmp_path / "source.mcap"
    _source_bag(source, n=2)
    _player(ros, tmp_path / "missing.mcap")
    assert not ros.change_state("bag_player", CONFIGURE)
    assert ros.get_state("bag_player") == "unconfigured"
    other = ros.add(BagPlayerNode("other_player", context=ros.context, parameter_overrides=[
        Parameter("bag", value=str(source)), Parameter("topics", value=["/not/there"])]))
    assert not ros.change_state("other_player", CONFIGURE)
    assert other.state_label == "unconfigured"
    result = ros.set_parameters("other_player", Parameter("remap", value=["no separator"]))
    assert not result[0].successful and "from:=to" in result[0].reason
    assert parse_remaps(["/a:=/b", " c := d "]) == {"/a": "/b", "c": "d"}
    with pytest.raises(ValueError, match="from:=to"):
        parse_remaps(["/a=/b"])


def test_player_loops_and_waits_for_subscribers(ros, tmp_path):
    source = tmp_path / "source.mcap"
    _source_bag(source, n=4, spacing_ns=1_000_000)
    player = _player(ros, source, topics=["/cam/note"], loop=True)
    assert ros.change_state("bag_player", CONFIGURE)
    assert ros.change_state("bag_player", ACTIVATE)
    time.sleep(0.3)
    assert player._played == 0  # nobody listening yet: waiting
    got = []
    ros.client.create_subscription(String, "/cam/note", lambda m: got.append(m.data), 50)
    ros.wait_for(lambda: len(got) >= 6, what="looped messages")
    assert got[:4] == ["note 1", "note 3", "note 1", "note 3"]
    assert ros.change_state("bag_player", DEACTIVATE)
    assert player._thread is None


def test_recorder_waits_for_topics_to_appear_and_refuses_empty_topics(ros, tmp_path):
    recorder = _recorder(ros, tmp_path / "late.mcap", ["/late"])
    assert ros.change_state("bag_recorder", CONFIGURE)
    assert ros.change_state("bag_recorder", ACTIVATE)
    time.sleep(0.2)
    assert recorder.diagnostics_values()["waiting_for"] == "/late"
    publisher = ros.client.create_publisher(String, "/late", 10)
    ros.wait_for(lambda: not recorder.diagnostics_values()["waiting_for"], what="topic discovered")
    ros.wait_for(lambda: publisher.get_subscription_count() > 0, what="match")
    for i in range(5):
        publisher.publish(String(data=f"late {i}"))
    ros.wait_for(lambda: recorder.diagnostics_values()["messages./late"] == "5", what="5 recorded")
    assert ros.change_state("bag_recorder", DEACTIVATE)
    with BagReader(tmp_path / "late.mcap") as r:
        assert [m.message().data for m in r.messages()] == [f"late {i}" for i in range(5)]
    # activating again never overwrites the first file
    assert ros.change_state("bag_recorder", ACTIVATE)
    assert recorder.output_path == tmp_path / "late_1.mcap"
    assert ros.change_state("bag_recorder", DEACTIVATE)
    assert ros.change_state("bag_recorder", CLEANUP)
    ros.add(BagRecorderNode("empty_recorder", context=ros.context))
    assert not ros.change_state("empty_recorder", CONFIGURE)


def test_resolve_output_path(tmp_path):
    import datetime

    now = datetime.datetime(2026, 1, 2, 3, 4, 5)
    assert resolve_output_path(str(tmp_path / "a"), now) == tmp_path / "a.mcap"
    assert resolve_output_path(str(tmp_path) + "/", now) == tmp_path / "recording_20260102_030405.mcap"
    (tmp_path / "a.mcap").write_bytes(b"")
    assert resolve_output_path(str(tmp_path / "a.mcap"), now) == tmp_path / "a_1.mcap"


def _console_script(name):
    for candidate in (Path(sys.prefix) / "bin" / name, Path(sys.prefix) / "lib" / "noise_shadow_ros" / name):
        if candidate.is_file():
            return [str(candidate)]
    found = shutil.which(name)
    return [found] if found else [sys.executable, "-m", f"noise_shadow_ros.ros.{name}"]


@pytest.mark.parametrize("stop_signal", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_recorder_subprocess_closes_the_file_on_signal(ros, tmp_path, stop_signal):
    output = tmp_path / "signalled.mcap"
    command = _console_script("bag_recorder_node") + [
        "--ros-args", "-p", "topics:=[/chatter]", "-p", f"output:={output}", "-p", "autostart:=true",
        "-p", "discovery_period:=0.05", "-p", "flush_period:=0.0"]
    proc = subprocess.Popen(command, env=local_dds_environment(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    publisher = ros.client.create_publisher(String, "/chatter", 100)
    counts = {}

    def on_diagnostics(array):
        for status in array.status:
            values = {kv.key: kv.value for kv in status.values}
            if "messages./chatter" in values:
                counts.update(values)

    ros.client.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    sent = []
    try:
        ros.wait_for(lambda: publisher.get_subscription_count() > 0, timeout=20, what="the recorder to subscribe")
        time.sleep(0.2)
        for i in range(30):
            publisher.publish(String(data=f"chat {i}"))
            sent.append(f"chat {i}")
            time.sleep(0.005)
        # signalled once its /diagnostics (1 Hz) say all 30 arrived: an event, not a guess at delivery time
        ros.wait_for(lambda: counts.get("messages./chatter") == "30", timeout=20, what="the recorder to get all 30")
        proc.send_signal(stop_signal)
        out, _ = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    with BagReader(output) as r:
        assert not r.truncated, r.problem  # closed properly: summary and footer written
        texts = [m.message().data for m in r.messages()]
    assert texts == sent, out


def test_recorder_adapts_to_a_best_effort_publisher(ros, tmp_path):
    from rclpy.qos import qos_profile_sensor_data

    recorder = _recorder(ros, tmp_path / "be.mcap", ["/sensor"])
    publisher = ros.client.create_publisher(String, "/sensor", qos_profile_sensor_data)
    assert ros.change_state("bag_recorder", CONFIGURE) and ros.change_state("bag_recorder", ACTIVATE)
    ros.wait_for(lambda: publisher.get_subscription_count() > 0, what="a best-effort match")
    subscription = recorder._subscriptions_by_topic["/sensor"]
    assert subscription.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    time.sleep(0.1)
    for i in range(5):
        publisher.publish(String(data=f"s{i}"))
        time.sleep(0.01)
    ros.wait_for(lambda: recorder.diagnostics_values()["messages./sensor"] == "5", what="5 recorded")
    assert ros.change_state("bag_recorder", DEACTIVATE)
    with BagReader(tmp_path / "be.mcap") as r:
        offered = qos_profiles_from_yaml(r.topic_info()["/sensor"].offered_qos_profiles)
        assert [p["reliability"] for p in offered] == ["best_effort"]
        assert [m.message().data for m in r.messages()] == [f"s{i}" for i in range(5)]


def test_player_subprocess_exits_when_done(ros, tmp_path):
    source = tmp_path / "source.mcap"
    written = _source_bag(source, n=6, spacing_ns=5_000_000)
    got = []
    ros.client.create_subscription(String, "/cam/note", lambda m: got.append(m.data), 50)
    command = _console_script("bag_player_node") + [
        "--ros-args", "-p", f"bag:={source}", "-p", "topics:=[/cam/note]", "-p", "autostart:=true",
        "-p", "exit_when_done:=true"]
    proc = subprocess.Popen(command, env=local_dds_environment(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    assert "done: played 3 messages" in out
    ros.wait_for(lambda: len(got) == 3, what="the notes")
    assert got == ["note 1", "note 3", "note 5"]
    assert len(written) == 6


def _corrupted_image_bag(path, n=20):
    """``n`` incompressible 64x48 mono8 images on /cam/image, one zstd chunk each, then the middle of the file
    overwritten (as when a bag is rewritten under a player that has read its index): returns ``n``."""
    import numpy as np
    from sensor_msgs.msg import Image

    rng = np.random.default_rng(0)
    with BagWriter(path, compression="zstd", chunk_size=2048) as w:
        w.add_topic("/cam/image", "sensor_msgs/msg/Image", RELIABLE)
        for i in range(n):
            msg = Image(height=48, width=64, encoding="mono8", step=64)
            msg.header.stamp.sec = i
            msg.data = rng.integers(0, 256, 64 * 48, dtype=np.uint8).tobytes()
            w.write("/cam/image", serialize_message(msg), 1_000_000_000 + i * 10_000_000)
    return n


def _corrupt_middle(path, how="garbage"):
    """Damage the middle of a bag in place (same length: the index read before still points into it):
    ``garbage`` overwrites 2 KiB (a chunk's CRC fails), ``zstd`` destroys a middle chunk's zstd frame magic
    (the decompressor fails, the error of issue 6)."""
    data = bytearray(path.read_bytes())
    if how == "zstd":
        frames = [i for i in range(len(data) - 3) if data[i:i + 4] == b"\x28\xb5\x2f\xfd"]
        assert len(frames) > 4, "no zstd chunks"
        position = frames[len(frames) // 2]
        data[position:position + 4] = b"\x00\x00\x00\x00"
    else:
        position = len(data) // 2
        data[position:position + 2048] = bytes(range(256)) * 8
    with open(path, "r+b") as f:
        f.write(data)


@pytest.mark.parametrize("damage", ["zstd", "garbage"])
def test_player_skips_a_chunk_damaged_under_it_and_plays_the_rest(ros, tmp_path, damage):
    """A bag damaged while the player holds it (a zstd frame destroyed, or garbage over a chunk): the damaged
    chunk is skipped, every other message is played in order, the damage is reported once with the messages
    it held, and the node finishes (deactivates itself) as when done (issue 19 item 9)."""
    from sensor_msgs.msg import Image

    bag = tmp_path / "corrupt.mcap"
    total = _corrupted_image_bag(bag)
    got = []
    ros.client.create_subscription(Image, "/cam/image", lambda m: got.append(m.header.stamp.sec), 50)
    player = _player(ros, bag, rate=20.0)
    assert ros.change_state("bag_player", CONFIGURE)  # the index is read here, intact
    _corrupt_middle(bag, damage)
    assert ros.change_state("bag_player", ACTIVATE)
    ros.wait_for(lambda: player.state_label == "inactive", timeout=20, what="the player to finish")
    assert player.finished_playing and not player.playback_error
    assert player.error_counts.get("damaged_bag") == 1 and player.bag_damaged
    reader = player._reader
    lost = reader.lost_messages
    assert 1 <= len(reader.bad_chunks) <= 2 and lost == len(reader.bad_chunks)  # one image per chunk
    values = player.diagnostics_values()
    assert int(values["played"]) == total - lost and values["bag_damaged"] == player.bag_damaged
    ros.wait_for(lambda: len(got) == total - lost, what="every undamaged message")
    assert got == sorted(got) and len(set(got)) == len(got) and set(got) <= set(range(total))
    assert ros.change_state("bag_player", CLEANUP) and player.state_label == "unconfigured"


def test_player_subprocess_plays_past_damage_and_exits_1(ros, tmp_path):
    bag = tmp_path / "corrupt.mcap"
    _corrupted_image_bag(bag)
    _corrupt_middle(bag)
    command = _console_script("bag_player_node") + [
        "--ros-args", "-p", f"bag:={bag}", "-p", "autostart:=true", "-p", "exit_when_done:=true",
        "-p", "rate:=50.0", "-p", "wait_for_subscribers:=false"]
    proc = subprocess.Popen(command, env=local_dds_environment(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, out
    assert "damaged chunk(s) skipped" in out and "done: played 1" in out and str(bag) in out, out


def test_player_subprocess_exits_when_its_bag_cannot_be_configured(ros, tmp_path):
    """Issue 19 item 10: with exit_when_done a bag that fails to configure ends the process (status 1)."""
    bag = tmp_path / "not_a_bag.mcap"
    bag.write_bytes(b"this is not an MCAP file")
    command = _console_script("bag_player_node") + [
        "--ros-args", "-p", f"bag:={bag}", "-p", "autostart:=true", "-p", "exit_when_done:=true"]
    proc = subprocess.Popen(command, env=local_dds_environment(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, out
    assert "not an MCAP file" in out and "shutting down" in out, out
