"""detection_node with calibration_source scene: compressed (JPEG) input, warm-up and learning state in /diagnostics,
outputs identical to the core's SceneSession, ~/overlay only for a subscriber, a corrupt JPEG skipped with its
cause, ROI, ~/save_calibration and a restarted node that resumes without a warm-up. Frames are 64x48 and the
warm-up 8 frames, so the test takes seconds."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from test_node_parameters import graph, status_values  # noqa: E402,F401  (the fixture)
from test_scene_session import WARMUP, scene_frames  # noqa: E402

NODE = "detection_node"


def _compressed(frames, codec="jpeg"):
    from std_msgs.msg import Header

    from noise_shadow_ros.ros.image_conversion import rgb_to_compressed

    out = []
    for k, f in enumerate(frames):
        header = Header()
        header.stamp.sec, header.stamp.nanosec = 100 + k, 0
        header.frame_id = "camera"
        out.append(rgb_to_compressed(f, header, codec=codec, quality=90))
    return out


def _node(graph, **parameters):
    from rclpy.parameter import Parameter

    from noise_shadow_ros.ros.detection_node import DetectionNode

    base = {"calibration_source": "scene", "compressed": True, "warmup_frames": WARMUP, "qos": "reliable",
            "qos_depth": 50}
    overrides = [Parameter(k, value=v) for k, v in {**base, **parameters}.items()]
    return graph.add(DetectionNode(context=graph.context, parameter_overrides=overrides))


def _start(graph, node):
    from sensor_msgs.msg import CompressedImage

    publisher = graph.publisher(CompressedImage, "/image_raw/compressed")
    assert graph.change_state(NODE, "configure") and graph.change_state(NODE, "activate")
    graph.spin_until(lambda: publisher.get_subscription_count() > 0, what="the node subscribing to the JPEG topic")
    return publisher


def _send(graph, node, publisher, msg):
    before = node._counts["received"]
    publisher.publish(msg)
    graph.spin_until(lambda: node._counts["received"] > before, what="the node receiving the frame")


def test_scene_mode_compressed_input_diagnostics_overlay_and_corrupt_jpeg(graph, monkeypatch):
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import Image

    from noise_shadow_ros.core.detect.session import DetectionConfig, open_session
    from noise_shadow_ros.ros import detection_node as module
    from noise_shadow_ros.ros.detection_outputs import input_to_rgb, overlay_rgb
    from noise_shadow_ros.ros.image_conversion import image_to_numpy

    built = []
    original = module.overlay_image
    monkeypatch.setattr(module, "overlay_image", lambda *a: built.append(1) or original(*a))
    frames, objects, _ = scene_frames(n=20)
    messages = _compressed(frames)
    node = _node(graph)
    assert node.value("image_topic") == "image_raw/compressed"      # the <topic>/compressed convention
    assert node.value("change_confidence") == 4.0 and node.value("postfilter") is True   # the scene's defaults
    diagnostics = graph.diagnostics()
    labels = graph.collect(Image, f"/{NODE}/labels", 50)
    frame_stats = graph.collect(DiagnosticStatus, f"/{NODE}/frame_stats", 50)
    publisher = _start(graph, node)
    graph.spin_until(lambda: node.count_subscribers(f"/{NODE}/labels") > 0, what="the node seeing /labels")
    for msg in messages[:3]:
        _send(graph, node, publisher, msg)
    graph.spin_until(lambda: any(v.get("learning") == "warming up 3/8" for v in status_values(diagnostics, NODE)),
                     timeout=5, what="/diagnostics saying the warm-up's progress")
    for msg in messages[3:14]:
        _send(graph, node, publisher, msg)
    assert node._counts["reference"] == WARMUP and node._counts["processed"] == 14 - WARMUP
    assert not built                                   # nobody watched: no overlay was built
    overlays = graph.collect(Image, f"/{NODE}/overlay", 50)
    graph.spin_until(lambda: node.count_subscribers(f"/{NODE}/overlay") > 0, what="the node seeing /overlay")
    # a corrupt JPEG: skipped with its cause, the node goes on
    bad = _compressed(frames[14:15])[0]
    bad.data = bytes(bad.data)[: len(bad.data) // 3]
    _send(graph, node, publisher, bad)
    assert node.error_counts.get("bad_image") == 1 and node._counts["skipped"] == 1
    for msg in messages[15:]:
        _send(graph, node, publisher, msg)
    graph.spin_until(lambda: len(labels) == 14 - WARMUP + 5 and len(overlays) == 5, what="every output")
    graph.spin_until(lambda: any(v.get("learning") == "learning" and v.get("errors.bad_image") == "1"
                                 for v in status_values(diagnostics, NODE)), timeout=5,
                     what="/diagnostics saying it learns and counting the corrupt JPEG")
    latest = [v for v in status_values(diagnostics, NODE) if v.get("learning") == "learning"][-1]
    assert latest["calibration_source"] == "scene" and latest["transfer"] == "srgb"
    assert all(key in latest for key in ("noise_bins_filled", "shadow_lines_learned", "last_noise_refresh", "gain"))
    assert len(built) == 5
    # the camera is named by its resolved topic; each frame's time is split into its stages, which add up
    assert {s.hardware_id for a in diagnostics for s in a.status if NODE in s.name} == {"/image_raw/compressed"}
    graph.spin_until(lambda: len(frame_stats) == len(labels), what="a frame_stats message per labelled frame")
    for stats in frame_stats:
        times = {kv.key: float(kv.value) for kv in stats.values if kv.key.endswith("_ms")}
        assert times["wait_ms"] >= 0 and times["input_ms"] > 0 and times["outputs_ms"] > 0
        assert times["time_total_ms"] <= times["session_ms"] + 1e-3
        parts = times["input_ms"] + times["session_ms"] + times["outputs_ms"]
        assert parts <= times["node_ms"] + 0.01 and times["node_ms"] <= times["latency_ms"] + 0.01

    # the same decoded frames through the core's session: identical labels, and the overlay is the core's tint
    session = open_session(DetectionConfig.from_parameters({"calibration_source": "scene", "warmup_frames": WARMUP}))
    expected = []
    for k, msg in enumerate(messages):
        if k == 14:
            continue
        result = session.add(input_to_rgb(msg)[0], "rgb8")
        if result is not None:
            expected.append((k, result))
    assert [(m.header.stamp.sec) for m in labels] == [100 + k for k, _ in expected]
    for msg, (k, result) in zip(labels, expected):
        np.testing.assert_array_equal(image_to_numpy(msg), result.labels)
    for msg, (k, result) in zip(overlays, expected[-5:]):
        assert msg.encoding == "rgb8"
        np.testing.assert_array_equal(image_to_numpy(msg), overlay_rgb(input_to_rgb(messages[k])[0], result.labels))
    # not vacuous: the moving object is change in the last frames
    last_k, last = expected[-1]
    assert np.mean(last.labels[objects[last_k]] == 255) > 0.8


def test_scene_mode_save_calibration_and_resume_without_warm_up(graph, tmp_path):
    import cv2
    from sensor_msgs.msg import Image

    from noise_shadow_ros.ros.image_conversion import image_to_numpy

    frames, _, _ = scene_frames(n=18)
    messages = _compressed(frames)
    roi = np.zeros(frames[0].shape[:2], np.uint8)
    roi[:, 16:] = 255
    cv2.imwrite(str(tmp_path / "ROI.bmp"), roi)
    state = tmp_path / "state"
    node = _node(graph, save_calibration_to=str(state), roi_mask=str(tmp_path / "ROI.bmp"))
    publisher = _start(graph, node)
    for msg in messages[:WARMUP - 1]:
        _send(graph, node, publisher, msg)
    early = graph.trigger(f"/{NODE}/save_calibration")
    assert not early.success and "warming up" in early.message
    for msg in messages[WARMUP - 1:12]:
        _send(graph, node, publisher, msg)
    saved = graph.trigger(f"/{NODE}/save_calibration")
    assert saved.success, saved.message
    assert {p.name for p in state.iterdir()} == {"scene_noise.yaml", "noise_profile.yaml", "illuminant_profile.yaml",
                                                 "scene_state.npz"}
    # the running node and a restarted one that resumes from the saved state label the next frames alike
    labels = graph.collect(Image, f"/{NODE}/labels", 50)
    graph.spin_until(lambda: node.count_subscribers(f"/{NODE}/labels") > 0, what="the node seeing /labels")
    for msg in messages[12:]:
        _send(graph, node, publisher, msg)
    graph.spin_until(lambda: len(labels) == 6, what="the running node's labels")
    assert graph.change_state(NODE, "deactivate") and graph.change_state(NODE, "cleanup")
    assert graph.set_parameters(NODE, calibration_state=str(state))[0].successful
    assert graph.change_state(NODE, "configure") and graph.change_state(NODE, "activate")
    resumed = graph.collect(Image, f"/{NODE}/labels", 50)
    graph.spin_until(lambda: node.count_subscribers(f"/{NODE}/labels") > 1, what="the node seeing the new reader")
    for msg in messages[12:]:
        _send(graph, node, publisher, msg)
    graph.spin_until(lambda: len(resumed) == 6, what="labels from the first frame after resuming")
    assert node._counts["reference"] == 0
    for a, b in zip(labels, resumed):
        first, second = image_to_numpy(a), image_to_numpy(b)
        np.testing.assert_array_equal(first, second)
        assert not first[:, :16].any()                     # ROI: nothing labelled outside
    # a state folder that does not exist: configure fails with the reason, the node stays up
    assert graph.change_state(NODE, "deactivate") and graph.change_state(NODE, "cleanup")
    assert graph.set_parameters(NODE, calibration_state=str(tmp_path / "nowhere"))[0].successful
    assert not graph.change_state(NODE, "configure")
    assert graph.state(NODE) == "unconfigured"


def test_lab_mode_save_calibration_is_refused_and_the_raw_topic_is_the_default(graph):
    from noise_shadow_ros.ros.detection_node import DetectionNode

    from noise_shadow_ros.core.detect.parameters import RULES

    node = graph.add(DetectionNode(context=graph.context))
    assert node.value("image_topic") == "image_raw" and node.value("calibration_source") == "lab"
    assert set(RULES) <= set(node._parameters)           # every setting's rule is a declared parameter
    for name, rule in RULES.items():
        assert node.describe_parameter(name).description == rule.description
    response = graph.trigger(f"/{NODE}/save_calibration")
    assert not response.success and "unconfigured" in response.message
    (refused,) = graph.set_parameters(NODE, decision_steps="hull,below_umbra")
    assert not refused.successful and "below_umbra" in refused.reason
    assert graph.set_parameters(NODE, decision_steps="hull", profile="indoor_halogen")[0].successful
    assert graph.change_state(NODE, "configure")
    assert node._session.detector.steps == ("hull",)
