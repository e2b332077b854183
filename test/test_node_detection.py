"""detection_node driven from another node: lifecycle, parameters, outputs identical to the core, bad input."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from test_node_parameters import graph, status_values  # noqa: E402,F401  (the fixture)

NODE = "detection_node"
SIZE = (96, 72)  # W, H: small, so every frame takes milliseconds


@pytest.fixture(scope="module")
def frames():
    """A static scene (the simulated chart under ambient + direct light), and comparison frames with a cast
    shadow (ambient light only in a box: the true n = 0) and an object (another colour in a box)."""
    from noise_shadow_ros.sim import chart_scene

    scene = chart_scene("i400_ccd", "indoor", frames=10, size=SIZE, seed=11)
    lit, ambient = scene.lit, scene.ambient
    comparisons = []
    for k in range(6, 10):
        frame = lit[k].copy()
        frame[10:40, 8 + 4 * (k - 6):40 + 4 * (k - 6)] = ambient[k][10:40, 8 + 4 * (k - 6):40 + 4 * (k - 6)]
        frame[45:65, 55:80] = lit[k][45:65, 55:80][..., ::-1]  # an "object": the channels swapped
        comparisons.append(frame)
    return {"reference": list(lit[:6]), "comparisons": comparisons}


def _profiles(name="indoor_halogen"):
    from noise_shadow_ros.core.parameter_sets import load_parameter_set

    parameter_set = load_parameter_set(name)
    noise, illuminant = parameter_set.load_profiles()
    return parameter_set, noise, illuminant


def _core_detector(reference_frames, settings, name="indoor_halogen", **changes):
    from noise_shadow_ros.core.detect import Detector

    _, noise, illuminant = _profiles(name)
    options = settings.to_document()
    options.update(changes)
    detector = Detector(noise, illuminant, method=options["method"], confidence=options["confidence"],
                        change_confidence=options["change_confidence"], lines=options["lines"],
                        postfilter=options["postfilter"], reference_frames=len(reference_frames),
                        change_test=options["change_test"], change_min_area=options["change_min_area"])
    total = np.zeros(reference_frames[0].shape, np.float64)
    for frame in reference_frames:
        total += frame
    detector.set_reference(total / len(reference_frames))
    return detector


def _image(array, stamp, encoding="rgb8"):
    from noise_shadow_ros.ros.image_conversion import numpy_to_image
    from std_msgs.msg import Header

    header = Header()
    header.stamp.sec, header.stamp.nanosec = int(stamp), 1000 * int(stamp)
    header.frame_id = "camera"
    return numpy_to_image(array, encoding, header)


class Outputs:
    """Subscriptions of the driver to every output of the node."""

    def __init__(self, graph, node):
        from diagnostic_msgs.msg import DiagnosticStatus
        from sensor_msgs.msg import Image

        self.topics = {name: f"/{node}/{name}" for name in ("labels", "change_mask", "shadow_mask", "shadow_free")}
        self.received = {name: graph.collect(Image, topic) for name, topic in self.topics.items()}
        self.stats = graph.collect(DiagnosticStatus, f"/{node}/frame_stats")

    def clear(self):
        for lst in self.received.values():
            lst.clear()
        self.stats.clear()


def _make_node(graph, **parameters):
    from rclpy.parameter import Parameter

    from noise_shadow_ros.ros.detection_node import DetectionNode

    overrides = [Parameter(k, value=v) for k, v in parameters.items()]
    return graph.add(DetectionNode(context=graph.context, parameter_overrides=overrides))


def _activate(graph, node_name=NODE):
    """Configure and activate through the lifecycle services, with the camera (the driver's publisher on
    /image_raw) already running, as a camera driver usually is; returns that publisher."""
    from sensor_msgs.msg import Image

    publisher = graph.publisher(Image, "/image_raw")
    assert graph.change_state(node_name, "configure")
    assert graph.state(node_name) == "inactive"
    assert graph.change_state(node_name, "activate")
    assert graph.state(node_name) == "active"
    return publisher


def _wire(graph, node, outputs, publisher):
    """Wait until the node sees the driver's output subscriptions and the driver's image publisher is matched."""
    graph.wait_for_image_subscription(node, publisher)
    for topic in list(outputs.topics.values()) + [f"/{NODE}/frame_stats"]:
        graph.spin_until(lambda t=topic: node.count_subscribers(t) > 0, what=f"the node seeing {topic}")
    return publisher


def _send(graph, node, publisher, msg, counter="processed"):
    before = node._counts[counter]
    publisher.publish(msg)
    graph.spin_until(lambda: node._counts[counter] > before, what=f"the node's {counter} count to grow")


def _assert_identical(outputs, index, result, msg):
    labels = outputs.received["labels"][index]
    assert (labels.header.stamp.sec, labels.header.stamp.nanosec, labels.header.frame_id) == (
        msg.header.stamp.sec, msg.header.stamp.nanosec, "camera")
    assert labels.encoding == "mono8"
    from noise_shadow_ros.ros.image_conversion import image_to_numpy

    assert np.array_equal(image_to_numpy(labels), result.labels)
    assert np.array_equal(image_to_numpy(outputs.received["change_mask"][index]), result.change_mask * np.uint8(255))
    assert np.array_equal(image_to_numpy(outputs.received["shadow_mask"][index]), result.shadow_mask * np.uint8(255))
    shadow_free = outputs.received["shadow_free"][index]
    assert shadow_free.encoding == msg.encoding
    assert np.array_equal(image_to_numpy(shadow_free), result.shadow_free)


def test_lifecycle_outputs_identical_to_the_core_and_bad_input(graph, frames):
    from lifecycle_msgs.srv import GetAvailableTransitions

    node = _make_node(graph, profile="indoor_halogen", reference_frames=3)
    assert graph.state(NODE) == "unconfigured"
    labels = {t.transition.label for t in graph.call(GetAvailableTransitions,
                                                     f"/{NODE}/get_available_transitions").available_transitions}
    assert "configure" in labels
    diagnostics = graph.diagnostics()
    outputs = Outputs(graph, NODE)
    assert graph.change_state(NODE, "configure")
    # Inactive: frames are ignored (rclpy does not gate subscriptions; the node does).
    from sensor_msgs.msg import Image

    publisher = graph.publisher(Image, "/image_raw")
    publisher.publish(_image(frames["reference"][0], 1))
    graph.spin(0.3)
    assert node._counts["received"] == 0 and outputs.received["labels"] == []

    assert graph.change_state(NODE, "activate") and graph.state(NODE) == "active"
    publisher = _wire(graph, node, outputs, publisher)
    reference = frames["reference"][:3]
    for k, frame in enumerate(reference):
        _send(graph, node, publisher, _image(frame, 10 + k), counter="reference")
    parameter_set, _, _ = _profiles()
    detector = _core_detector(reference, parameter_set.detection)
    sent = []
    for k, frame in enumerate(frames["comparisons"][:2]):
        msg = _image(frame, 20 + k)
        _send(graph, node, publisher, msg)
        sent.append((msg, detector.process(frame)))
    graph.spin_until(lambda: len(outputs.received["shadow_free"]) >= 2 and len(outputs.stats) >= 2,
                     what="two frames of output")
    for index, (msg, result) in enumerate(sent):
        _assert_identical(outputs, index, result, msg)
    # The scene holds both a shadow and a change, and the outputs say so.
    result = sent[0][1]
    assert result.shadow_mask.any() and result.change_mask.any()
    stats = {kv.key: kv.value for kv in outputs.stats[0].values}
    assert outputs.stats[0].message == "20.000020000"
    assert float(stats["fraction_change"]) == pytest.approx(result.stats["fraction_change"])
    assert float(stats["latency_ms"]) >= 0

    # Bad input: wrong size, no colour, another camera's bit depth. Skipped, counted, the node stays active.
    small = frames["comparisons"][2][:40, :50]
    _send(graph, node, publisher, _image(small, 30), counter="skipped")
    _send(graph, node, publisher, _image(frames["comparisons"][2][..., 1], 31, "mono8"), counter="skipped")
    _send(graph, node, publisher, _image(frames["comparisons"][2].astype(np.uint16) * 16, 32, "rgb16"),
          counter="skipped")
    assert graph.state(NODE) == "active"
    msg = _image(frames["comparisons"][3], 33)
    outputs.clear()
    _send(graph, node, publisher, msg)
    graph.spin_until(lambda: len(outputs.received["shadow_free"]) >= 1, what="output after bad frames")
    _assert_identical(outputs, 0, detector.process(frames["comparisons"][3]), msg)
    graph.spin_until(lambda: any(v.get("errors.camera_mismatch") for v in status_values(diagnostics, NODE)),
                     timeout=5.0, what="diagnostics with the bad-input causes")
    latest = status_values(diagnostics, NODE)[-1]
    assert latest["errors.wrong_size"] == "1" and latest["errors.unsupported_encoding"] == "1"
    assert latest["errors.camera_mismatch"] == "1" and latest["frames_skipped"] == "3"
    assert latest["parameter_set"] == "indoor_halogen" and latest["state"] == "active"
    assert latest["method"] == parameter_set.detection.method

    # Deactivate: nothing is processed; cleanup and shutdown release everything.
    assert graph.change_state(NODE, "deactivate") and graph.state(NODE) == "inactive"
    processed = node._counts["processed"]
    publisher.publish(_image(frames["comparisons"][0], 40))
    graph.spin(0.3)
    assert node._counts["processed"] == processed
    assert graph.change_state(NODE, "cleanup") and graph.state(NODE) == "unconfigured"
    assert node._session is None
    assert graph.change_state(NODE, "shutdown") and graph.state(NODE) == "finalized"


def test_runtime_parameters_validated_and_applied(graph, frames):
    node = _make_node(graph, profile="indoor_halogen", reference_frames=2)
    outputs = Outputs(graph, NODE)
    publisher = _wire(graph, node, outputs, _activate(graph))
    reference = frames["reference"][:2]
    for k, frame in enumerate(reference):
        _send(graph, node, publisher, _image(frame, 10 + k), counter="reference")

    rejected = {
        "confidence": 0.0,
        "change_confidence": -1.0,
        "method": "magic",
        "lines": "all",
        "profile": "outdoor_sunny",  # read at configure
    }
    for name, value in rejected.items():
        (result,) = graph.set_parameters(NODE, **{name: value})
        assert not result.successful, name
        assert result.reason, name
    (result,) = graph.set_parameters(NODE, confidence=0.0)
    assert "positive" in result.reason
    (result,) = graph.set_parameters(NODE, method="magic")
    assert "magic" in result.reason and "noise_limited" in result.reason
    (result,) = graph.set_parameters(NODE, profile="outdoor_sunny")
    assert "configure" in result.reason
    assert graph.get_parameters(NODE, "confidence", "method") == [2.0, _profiles()[0].detection.method]

    parameter_set = _profiles()[0]
    changes = {"method": "fixed_threshold", "confidence": 3.0, "postfilter": True, "lines": "chart",
               "change_confidence": 0.0}
    assert all(r.successful for r in graph.set_parameters(NODE, **changes))
    detector = _core_detector(reference, parameter_set.detection, method="fixed_threshold", confidence=3.0,
                              postfilter=True, lines="chart", change_confidence=None)
    msg = _image(frames["comparisons"][0], 20)
    _send(graph, node, publisher, msg)
    graph.spin_until(lambda: len(outputs.received["shadow_free"]) >= 1 and outputs.stats, what="output")
    _assert_identical(outputs, 0, detector.process(frames["comparisons"][0]), msg)
    assert {kv.key: kv.value for kv in outputs.stats[0].values}["method"] == "fixed_threshold"


def test_params_file_with_integers_for_floats_under_a_namespace(graph, frames, tmp_path):
    from noise_shadow_ros.ros.detection_node import DetectionNode

    params = tmp_path / "detection.yaml"
    params.write_text("/**/detection_node:\n  ros__parameters:\n    profile: outdoor_sunny\n    confidence: 3\n"
                      "    change_confidence: 5\n    reference_frames: 2\n")
    node = graph.add(DetectionNode(context=graph.context, namespace="/perception",
                                   cli_args=["--ros-args", "--params-file", str(params)]))
    name = "perception/detection_node"
    assert graph.get_parameters(name, "confidence", "change_confidence", "reference_frames") == [3.0, 5.0, 2]
    # Settings the file does not give come from the parameter set.
    outdoor = _profiles("outdoor_sunny")[0]
    assert graph.get_parameters(name, "method", "lines") == [outdoor.detection.method, outdoor.detection.lines]
    assert graph.change_state(name, "configure")
    assert node._illuminant.illumination == "outdoor_sunny"


def test_shipped_params_file_configures(graph):
    from noise_shadow_ros.ros.detection_node import DetectionNode

    node = graph.add(DetectionNode(context=graph.context,
                                   cli_args=["--ros-args", "--params-file", str(ROOT / "config" / "detection.yaml")]))
    assert graph.change_state(NODE, "configure")
    assert node._set.name == "indoor_halogen"
    assert graph.get_parameters(NODE, "reference_frames", "qos") == [10, "best_available"]
    assert graph.get_parameters(NODE, "output_qos_depth") == [10]


def test_output_qos_depth_sets_the_output_publishers_history(graph):
    """output_qos_depth (default 10, 1..1000, read at configure) is the history depth of the four image outputs
    (a recorder that lags behind loses nothing up to that many messages)."""
    from rclpy.qos import HistoryPolicy, ReliabilityPolicy

    from noise_shadow_ros.ros.detection_node import OUTPUTS

    node = _make_node(graph, profile="indoor_halogen")
    assert graph.get_parameters(NODE, "output_qos_depth") == [10]
    for bad in (0, 1001):
        (result,) = graph.set_parameters(NODE, output_qos_depth=bad)
        assert not result.successful
    assert graph.set_parameters(NODE, output_qos_depth=64)[0].successful
    assert graph.change_state(NODE, "configure")
    for name in OUTPUTS:
        qos = node._output_publishers[name].qos_profile
        assert (qos.depth, qos.history, qos.reliability) == (64, HistoryPolicy.KEEP_LAST, ReliabilityPolicy.RELIABLE)
    (result,) = graph.set_parameters(NODE, output_qos_depth=20)
    assert not result.successful and "configure" in result.reason


def test_configure_fails_with_a_reason_and_the_node_stays_up(graph, tmp_path):
    from noise_shadow_ros.core.illuminant.profile import IlluminantProfile

    node = _make_node(graph, profile="no_such_set")
    assert not graph.change_state(NODE, "configure")
    assert graph.state(NODE) == "unconfigured"
    # A profile for another camera: the illuminant profile's camera differs from the noise profile's.
    parameter_set, _, illuminant = _profiles()
    illuminant.camera = dict(illuminant.camera, name="another_camera")
    other = illuminant.save(tmp_path / "other_illuminant.yaml")
    assert IlluminantProfile.load(other).camera["name"] == "another_camera"
    node2 = graph.add(__import__("noise_shadow_ros.ros.detection_node", fromlist=["DetectionNode"]).DetectionNode(
        "detection_two", context=graph.context, parameter_overrides=_overrides(
            noise_profile=str(parameter_set.noise_profile), illuminant_profile=str(other))))
    assert not graph.change_state("detection_two", "configure")
    assert graph.state("detection_two") == "unconfigured"
    assert node._session is None and node2._session is None
    # Fixing the parameter while unconfigured and configuring again works, with the set's detection settings.
    (result,) = graph.set_parameters(NODE, profile="outdoor_sunny")
    assert result.successful
    assert graph.change_state(NODE, "configure")
    outdoor = _profiles("outdoor_sunny")[0].detection
    assert graph.get_parameters(NODE, "method", "change_min_area") == [outdoor.method, outdoor.change_min_area]
    assert node._illuminant.illumination == "outdoor_sunny"


def _overrides(**parameters):
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in parameters.items()]


def test_reference_file_set_reference_and_recording(graph, frames, tmp_path):
    from noise_shadow_ros.ros.bag import BagReader

    reference = frames["reference"][:2]
    mean = (reference[0].astype(np.float64) + reference[1]) / 2
    np.save(tmp_path / "reference.npy", mean)
    record = tmp_path / "run.mcap"
    node = _make_node(graph, profile="indoor_halogen", reference_frames=2,
                      reference_image=str(tmp_path / "reference.npy"), record=str(record))
    outputs = Outputs(graph, NODE)
    publisher = _wire(graph, node, outputs, _activate(graph))
    parameter_set = _profiles()[0]
    detector = _core_detector(reference, parameter_set.detection)
    # The file is the reference: the very first frame is processed.
    msg = _image(frames["comparisons"][0], 20)
    _send(graph, node, publisher, msg)
    graph.spin_until(lambda: len(outputs.received["shadow_free"]) >= 1, what="output")
    _assert_identical(outputs, 0, detector.process(frames["comparisons"][0]), msg)

    # ~/set_reference: the next 2 frames make the new reference (processed against the old one meanwhile).
    response = graph.trigger(f"/{NODE}/set_reference")
    assert response.success and "next 2 frames" in response.message
    new_reference = frames["reference"][2:4]
    for k, frame in enumerate(new_reference):
        _send(graph, node, publisher, _image(frame, 30 + k), counter="reference")
    graph.spin_until(lambda: len(outputs.received["shadow_free"]) >= 3, what="outputs of the reference frames")
    assert [m.header.stamp.sec for m in outputs.received["labels"]] == [20, 30, 31]
    outputs.clear()
    detector = _core_detector(new_reference, parameter_set.detection)
    msg = _image(frames["comparisons"][1], 40)
    _send(graph, node, publisher, msg)
    graph.spin_until(lambda: len(outputs.received["shadow_free"]) >= 1, what="output")
    _assert_identical(outputs, 0, detector.process(frames["comparisons"][1]), msg)

    assert graph.change_state(NODE, "deactivate")
    with BagReader(record) as bag:
        counts = {topic: info.message_count for topic, info in bag.topic_info().items()}
    # 4 inputs; each was processed (the 2 frames of the new reference against the file's reference)
    assert counts["/image_raw"] == 4
    assert counts[f"/{NODE}/labels"] == 4 and counts[f"/{NODE}/shadow_free"] == 4
    assert counts[f"/{NODE}/frame_stats"] == 4


def test_autostart(graph):
    _make_node(graph, profile="indoor_halogen", autostart=True)
    graph.spin_until(lambda: graph.state(NODE) == "active", timeout=20.0, what="autostart to activate")


def test_console_script_in_a_namespace_with_the_shipped_params_file(graph):
    """The installed executable as its own process: --ros-args, the shipped params file's '/**/detection_node'
    key after a namespace remap, autostart, and a clean exit on SIGINT."""
    import signal
    import subprocess

    from noise_shadow_ros.ros.local_dds import local_dds_environment

    exe = Path(sys.prefix) / "bin" / NODE
    if not exe.exists():
        pytest.skip(f"{exe} is not installed (pip install -e . puts it there)")
    process = subprocess.Popen(
        [str(exe), "--ros-args", "--params-file", str(ROOT / "config" / "detection.yaml"), "-r", "__ns:=/perception",
         "-p", "autostart:=true"],
        env=local_dds_environment(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        name = "perception/detection_node"
        graph.spin_until(lambda: graph.state(name) == "active", timeout=30.0, what="the process to become active")
        assert graph.get_parameters(name, "profile", "reference_frames") == ["indoor_halogen", 10]
    finally:
        process.send_signal(signal.SIGINT)
        try:
            output, _ = process.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            output, _ = process.communicate()
    assert process.returncode == 0, output
    assert "configured: parameter set indoor_halogen" in output


def test_bayer_input_outputs_in_the_input_encoding(graph, frames):
    """A raw Bayer camera: the node demosaics (image_to_rgb) and publishes shadow_free re-mosaiced."""
    from noise_shadow_ros.core.noise.model import mosaic
    from noise_shadow_ros.ros.image_conversion import image_to_numpy, image_to_rgb, rgb_to_image

    node = _make_node(graph, profile="indoor_halogen", reference_frames=2)
    outputs = Outputs(graph, NODE)
    publisher = _wire(graph, node, outputs, _activate(graph))
    raw = [mosaic(f, "RGGB").astype(np.uint8) for f in frames["reference"][:2] + frames["comparisons"][:1]]
    messages = [_image(r, 10 + k, "bayer_rggb8") for k, r in enumerate(raw)]
    for msg in messages[:2]:
        _send(graph, node, publisher, msg, counter="reference")
    _send(graph, node, publisher, messages[2])
    graph.spin_until(lambda: len(outputs.received["shadow_free"]) >= 1, what="output")
    detector = _core_detector([image_to_rgb(m) for m in messages[:2]], _profiles()[0].detection)
    result = detector.process(image_to_rgb(messages[2]))
    assert np.array_equal(image_to_numpy(outputs.received["labels"][0]), result.labels)
    shadow_free = outputs.received["shadow_free"][0]
    assert shadow_free.encoding == "bayer_rggb8"
    assert np.array_equal(image_to_numpy(shadow_free), image_to_numpy(rgb_to_image(result.shadow_free, "bayer_rggb8")))


_HEAP_PROBE = """
import resource, sys
from noise_shadow_ros.ros.detection_node import steady_heap
applied = steady_heap() if sys.argv[1] == "steady" else False
def one_frame():  # a buffer of a 1080p frame's float64 RGB size (50 MB), written, then freed
    buffer = bytearray(1920 * 1080 * 3 * 8)
    return len(buffer)
for _ in range(3):
    one_frame()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(5):
    one_frame()
print(applied, (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 5)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt (Linux)")
def test_steady_heap_reuses_a_1080p_frames_buffers():
    """With steady_heap (detection_node's main) a 1080p frame's 50 MB buffers come from the heap and are reused: a
    few page faults a frame instead of one per 4 KiB page (12,150 for 50 MB) as glibc maps each afresh."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    faults = {}
    for mode in ("steady", "default"):
        out = subprocess.run([sys.executable, "-c", _HEAP_PROBE, mode], env=env, capture_output=True, text=True,
                             check=True, timeout=120).stdout.split()
        faults[mode] = (out[0], float(out[1]))
    assert faults["steady"][0] == "True" and faults["steady"][1] < 100, faults
    assert faults["default"][1] > 5000, faults  # not vacuous: without it, every frame faults its buffers in again


_TRIM_PROBE = """
from noise_shadow_ros.ros.detection_node import steady_heap, trim_heap
def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1]) / 1024
assert steady_heap()
warm_up = [bytearray(6 * 1024 * 1024) for _ in range(60)]  # a warm-up's frames: 360 MB, written
keep = bytearray(1024)  # something allocated after them, so the heap's top cannot simply shrink
del warm_up
held = rss_mb()
trimmed = trim_heap()
print(held, trimmed, rss_mb())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim (Linux)")
def test_trim_heap_returns_what_a_warm_up_freed():
    """With steady_heap the freed warm-up frames stay resident; trim_heap (the node calls it when the warm-up or a
    reference is done) gives them back."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    out = subprocess.run([sys.executable, "-c", _TRIM_PROBE], env=env, capture_output=True, text=True, check=True,
                         timeout=120).stdout.split()
    held, trimmed, after = float(out[0]), out[1], float(out[2])
    assert trimmed == "True" and held - after > 300, out  # the 360 MB went back
