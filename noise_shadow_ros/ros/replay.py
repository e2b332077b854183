"""Offline replay: a bag's image topic through the same core as ``detection_node``, results into a new bag.

No DDS: the bag is read with :class:`~noise_shadow_ros.ros.bag.BagReader`, messages are deserialised with
``rclpy.serialization`` (no ``rclpy.init``), and every frame goes the node's way (ROS -> core -> ROS):

1. the message becomes an array (:func:`~noise_shadow_ros.ros.detection_outputs.input_to_rgb`: a
   ``sensor_msgs/Image``, or a ``CompressedImage`` (JPEG / PNG) decoded with OpenCV; one that does not decode is
   skipped as ``bad_image`` with the cause);
2. the core's session decides the labels (:func:`~noise_shadow_ros.core.detect.session.open_session`: the lab
   calibration's reference from the first ``reference_frames`` frames, or the scene calibration's warm-up on the
   first ``warmup_frames`` frames; frames that go into either get no outputs, frames the session cannot use are
   skipped and counted per cause);
3. the outputs are the node's (:mod:`noise_shadow_ros.ros.detection_outputs`): ``labels`` (``mono8``),
   ``change_mask`` and ``shadow_mask`` (``mono8`` 0/255), ``shadow_free`` (the input's encoding), each with the
   input's header, and ``frame_stats`` (``diagnostic_msgs/DiagnosticStatus``).

The parameters come from a ROS params file (:func:`~noise_shadow_ros.ros.params_file.read_parameters_file`) with
the node's semantics (:class:`~noise_shadow_ros.core.detect.session.DetectionConfig`). When the bag carries ground
truth (``mono8`` CDnet labels, matched to the images by header stamp), every frame is scored
(:func:`noise_shadow_ros.core.evaluate.confusion`) and the counts are summed.

Examples
--------
>>> config = detection_config("config/detection.yaml")                                  # doctest: +SKIP
>>> report = replay_bag("bags/scene.mcap", config, "/tmp/out.mcap")                    # doctest: +SKIP
>>> report.total.f_measure                                                             # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
import json
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from noise_shadow_ros.core.detect.session import (
    PARAMETER_DEFAULTS,
    DetectionConfig,
    DetectionSession,
    FrameSkipped,
    SceneSession,
    open_session,
)
from noise_shadow_ros.ros.detection_outputs import (
    FRAME_STATS,
    OUTPUTS,
    frame_stats_status,
    input_to_rgb,
    output_images,
    stamp_ns,
)
from noise_shadow_ros.ros.params_file import NODE_NAME, detection_config, node_name_matches, read_parameters_file

__all__ = [
    "NODE_NAME",
    "OUTPUTS",
    "PARAMETER_DEFAULTS",
    "IMAGE_TYPES",
    "read_parameters_file",
    "node_name_matches",
    "detection_config",
    "DetectionConfig",
    "DetectionSession",
    "SceneSession",
    "FrameSkipped",
    "output_images",
    "frame_stats_status",
    "FrameReport",
    "ReplayReport",
    "replay_bag",
    "replay_figure",
    "stamp_ns",
]

#: The message types replay (and the node) read images from.
IMAGE_TYPES = {"sensor_msgs/msg/Image": "Image", "sensor_msgs/Image": "Image",
               "sensor_msgs/msg/CompressedImage": "CompressedImage", "sensor_msgs/CompressedImage": "CompressedImage"}


# ------------------------------------------------------------------------------------------ replay
@dataclass
class FrameReport:
    """One input frame: its stamp, what happened (``processed``, ``reference``, ``skipped:<cause>``), the label
    fractions and, with ground truth, the frame's scores."""

    index: int
    stamp_ns: int
    status: str
    time_ms: float = 0.0
    fraction_change: float | None = None
    fraction_shadow: float | None = None
    scores: dict | None = None
    message: str = ""


@dataclass
class ReplayReport:
    """The outcome of :func:`replay_bag`."""

    bag: str
    out: str
    topic: str
    truth_topic: str | None
    node: str
    config: dict
    frames: list = field(default_factory=list)
    total: Any = None  # Confusion over the scored frames, or None without ground truth
    processed: int = 0
    reference_frames: int = 0
    skipped: dict = field(default_factory=dict)
    unmatched_truth: int = 0
    unscored_frames: int = 0
    setup_s: float = 0.0
    reference_s: float = 0.0  # building the reference (and the detector's warm-up on it)
    process_s: float = 0.0
    wall_s: float = 0.0
    truncated: bool = False
    problem: str | None = None
    messages_written: int = 0

    @property
    def frames_per_second(self) -> float | None:
        """Processed frames per second of the core alone (``Detector.process``)."""
        return self.processed / self.process_s if self.process_s > 0 else None

    @property
    def steady_frames_per_second(self) -> float | None:
        """Like :attr:`frames_per_second` without the first processed frame (the node's warm-up on the reference
        builds the method's tables; without a warm-up the first frame would)."""
        times = [f.time_ms for f in self.frames if f.status == "processed"][1:]
        return 1e3 * len(times) / sum(times) if times and sum(times) > 0 else None

    @property
    def first_frame_ms(self) -> float | None:
        """Core time of the first processed frame (ms)."""
        times = [f.time_ms for f in self.frames if f.status == "processed"]
        return times[0] if times else None

    @property
    def wall_frames_per_second(self) -> float | None:
        """Input frames per second end to end (read, decode, detect, encode, write), set-up excluded."""
        n = len(self.frames)
        span = self.wall_s - self.setup_s
        return n / span if span > 0 and n else None

    def summary(self) -> dict:
        out = {
            "bag": self.bag, "out": self.out, "topic": self.topic, "truth_topic": self.truth_topic,
            "node": self.node, "config": self.config, "input_frames": len(self.frames),
            "processed": self.processed, "reference_frames": self.reference_frames, "skipped": self.skipped,
            "messages_written": self.messages_written, "setup_seconds": self.setup_s,
            "reference_seconds": self.reference_s,
            "process_seconds": self.process_s, "wall_seconds": self.wall_s,
            "frames_per_second": self.frames_per_second,
            "steady_frames_per_second": self.steady_frames_per_second, "first_frame_ms": self.first_frame_ms,
            "wall_frames_per_second": self.wall_frames_per_second,
            "truncated": self.truncated, "problem": self.problem,
        }
        if self.total is not None:
            out["scored_frames"] = self.total.frames
            out["unmatched_truth"] = self.unmatched_truth
            out["unscored_frames"] = self.unscored_frames
            out["scores"] = self.total.scores()
        out["per_frame"] = [dataclasses.asdict(f) for f in self.frames]
        return out


def _image_topics(reader) -> list[str]:
    return [t for t, ty in reader.topics.items() if ty in IMAGE_TYPES]


def replay_bag(bag: str | os.PathLike, config: DetectionConfig, out: str | os.PathLike, *,
               topic: str = "/camera/image_raw", truth_topic: str | None = "/ground_truth/labels",
               node: str = NODE_NAME, overwrite: bool = True, with_input: bool = False,
               compression: str = "zstd", progress=None, on_outputs=None) -> ReplayReport:
    """Run the detection node's core over ``topic`` of ``bag`` and write its outputs to the bag ``out``.

    Parameters
    ----------
    bag : path
        The input (``.mcap`` or a rosbag2 directory). A truncated bag is replayed as far as it is readable
        (:attr:`ReplayReport.truncated` and :attr:`ReplayReport.problem` say so).
    config : DetectionConfig
        The node's settings (:meth:`DetectionConfig.from_file`).
    out : path
        The output ``.mcap``: ``/<node>/labels``, ``change_mask``, ``shadow_mask``, ``shadow_free``
        (``sensor_msgs/Image``, the input's header; log time = the input's), ``/<node>/frame_stats``, and with
        ground truth ``/<node>/scores`` (``std_msgs/String``, JSON: the frame's confusion counts and scores).
    topic : str
        The image topic to replay.
    truth_topic : str or None
        Ground-truth labels (``mono8`` CDnet values) matched by header stamp; ignored when absent from the bag.
    node : str
        The node's fully qualified name (the output topics' namespace).
    with_input : bool
        Also copy the input topic (and the truth topic) into ``out``.
    compression : {"zstd", "lz4", "none"}
        Chunk compression of ``out`` (zstd: smallest; lz4 and none: faster to write).
    progress : callable, optional
        Called with each :class:`FrameReport`.
    on_outputs : callable, optional
        Called with each processed frame's :class:`FrameReport` and its output images (name -> the
        ``sensor_msgs/Image`` as written), e.g. to digest the labels without reading ``out`` again.

    Raises
    ------
    noise_shadow_ros.ros.bag.BagError
        The bag cannot be read at all, or has no topic ``topic``.
    ValueError
        A profile or setting is invalid (the message names it).
    """
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import CompressedImage, Image
    from std_msgs.msg import String

    from noise_shadow_ros.core.evaluate import Confusion, confusion
    from noise_shadow_ros.ros.bag import BagError, BagReader, BagWriter
    from noise_shadow_ros.ros.image_conversion import image_to_numpy, skip_cause

    started = time.perf_counter()
    node = node if node.startswith("/") else "/" + node
    reader = BagReader(bag)
    infos = reader.topic_info()
    if topic not in infos:
        raise BagError(f"{bag}: no topic {topic} (image topics: {', '.join(_image_topics(reader)) or 'none'}; "
                       f"choose one with --topic)")
    if truth_topic is not None and truth_topic not in infos:
        truth_topic = None
    report = ReplayReport(bag=str(bag), out=str(out), topic=topic, truth_topic=truth_topic, node=node,
                          config=config.settings(), truncated=reader.truncated, problem=reader.problem)
    session = open_session(config)
    input_class = CompressedImage if IMAGE_TYPES.get(infos[topic].type) == "CompressedImage" else Image
    report.setup_s = time.perf_counter() - started
    total = Confusion() if truth_topic else None
    pending_truth: dict[int, np.ndarray] = {}
    pending_labels: dict[int, tuple[FrameReport, np.ndarray, int]] = {}
    unprocessed: set[int] = set()  # stamps of input frames without outputs (reference, skipped)
    topics = [topic] + ([truth_topic] if truth_topic else [])
    out_topics = {name: f"{node}/{name}" for name in OUTPUTS}

    with BagWriter(out, overwrite=overwrite, compression=compression) as writer:
        for name in OUTPUTS:
            writer.add_topic(out_topics[name], "sensor_msgs/msg/Image")
        writer.add_topic(f"{node}/{FRAME_STATS}", "diagnostic_msgs/msg/DiagnosticStatus")
        if truth_topic:
            writer.add_topic(f"{node}/scores", "std_msgs/msg/String")
        if with_input:
            for t in topics:
                writer.add_topic(t, infos[t].type, infos[t].offered_qos_profiles or None)

        def score(frame: FrameReport, labels: np.ndarray, truth: np.ndarray, log_ns: int) -> None:
            nonlocal total
            counts = confusion(labels, truth)
            total = total + counts
            scores = counts.scores()
            frame.scores = {k: v for k, v in scores.items() if k != "counts"}
            writer.write(f"{node}/scores", serialize_message(String(data=json.dumps(
                {"stamp_ns": frame.stamp_ns, **scores}, allow_nan=True))), log_ns)
            if progress:
                progress(frame)

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a truncated bag is reported through report.problem
            messages = reader.messages(topics=topics, on_truncated="ignore")
            for message in messages:
                if with_input:
                    writer.write(message.topic, message.data, message.log_time_ns, message.publish_time_ns)
                try:
                    msg = deserialize_message(bytes(message.data), input_class if message.topic == topic else Image)
                except Exception as exc:
                    if message.topic == topic:
                        index = len(report.frames)
                        report.frames.append(FrameReport(index, 0, "skipped:bad_image", message=str(exc)))
                        report.skipped["bad_image"] = report.skipped.get("bad_image", 0) + 1
                    continue
                stamp = stamp_ns(msg.header)
                if message.topic != topic:  # ground truth
                    if stamp in unprocessed:
                        continue  # the truth of a reference or skipped frame
                    truth = np.array(image_to_numpy(msg), copy=True)
                    if stamp in pending_labels:
                        frame, labels, log_ns = pending_labels.pop(stamp)
                        score(frame, labels, truth, log_ns)
                    else:
                        pending_truth[stamp] = truth
                    continue
                frame = FrameReport(len(report.frames), stamp, "processed")
                report.frames.append(frame)
                try:
                    rgb, encoding = input_to_rgb(msg)
                    t0 = time.perf_counter()
                    result = session.add(rgb, encoding)
                    elapsed = time.perf_counter() - t0
                except FrameSkipped as exc:
                    if exc.result is None:
                        skipped = exc
                    else:  # processed against the old reference, refused by the new one: outputs and a skip
                        result, skipped = exc.result, None
                        elapsed = time.perf_counter() - t0
                        report.skipped[exc.cause] = report.skipped.get(exc.cause, 0) + 1
                        frame.message = str(exc)
                except Exception as exc:  # as the node: a frame's failure never stops the replay
                    skipped = exc
                else:
                    skipped = None
                if skipped is not None:
                    exc = skipped
                    cause = skip_cause(exc)
                    if cause == "internal_error":
                        exc = f"{type(exc).__name__}: {exc}"
                    frame.status, frame.message = f"skipped:{cause}", str(exc)
                    report.skipped[cause] = report.skipped.get(cause, 0) + 1
                    unprocessed.add(stamp)
                    pending_truth.pop(stamp, None)
                    if progress:
                        progress(frame)
                    continue
                if result is None:
                    frame.status = "reference"
                    frame.time_ms = 1e3 * elapsed
                    report.reference_frames += 1
                    report.reference_s += elapsed
                    unprocessed.add(stamp)
                    pending_truth.pop(stamp, None)
                    if progress:
                        progress(frame)
                    continue
                report.processed += 1
                report.process_s += elapsed
                frame.time_ms = 1e3 * elapsed
                frame.fraction_change = result.stats["fraction_change"]
                frame.fraction_shadow = result.stats["fraction_shadow"]
                log_ns = message.log_time_ns
                images = output_images(msg, result, encoding=encoding)
                for name, image in images.items():
                    writer.write(out_topics[name], serialize_message(image), log_ns)
                if on_outputs:
                    on_outputs(frame, images)
                writer.write(f"{node}/{FRAME_STATS}", serialize_message(frame_stats_status(node, msg, result)),
                             log_ns)
                if truth_topic:
                    if stamp in pending_truth:
                        score(frame, result.labels, pending_truth.pop(stamp), log_ns)
                    else:  # scored (and reported) when its truth comes
                        pending_labels[stamp] = (frame, result.labels, log_ns)
                elif progress:
                    progress(frame)
        report.messages_written = writer.message_count
    if progress:
        for frame, _, _ in pending_labels.values():
            progress(frame)
    report.unmatched_truth = len(pending_truth)
    report.unscored_frames = len(pending_labels)
    report.truncated, report.problem = reader.truncated, reader.problem  # damaged chunks met while reading
    report.total = total
    report.wall_s = time.perf_counter() - started
    return report


#: Display colours of the CDnet label values (background black, shadow blue, unknown grey, change white).
LABEL_COLOURS = {0: (0.0, 0.0, 0.0), 50: (0.3, 0.4, 1.0), 85: (0.2, 0.2, 0.2), 170: (0.55, 0.55, 0.55),
                 255: (1.0, 1.0, 1.0)}


def _label_colours(labels: np.ndarray) -> np.ndarray:
    out = np.zeros(labels.shape + (3,), np.float32)
    for value, colour in LABEL_COLOURS.items():
        out[labels == value] = colour
    return out


def replay_figure(bag: str | os.PathLike, out: str | os.PathLike, path: str | os.PathLike, *,
                  topic: str = "/camera/image_raw", truth_topic: str | None = "/ground_truth/labels",
                  node: str = NODE_NAME, frames: int = 3) -> Path:
    """A contact sheet of a replay: for ``frames`` processed frames (those with the most scene change, in time
    order) the input, the ground truth (if any), the labels (black unchanged, blue shadow, grey unknown, white
    scene change) and the shadow-free image (4.20), side by side. Returns the PNG's path."""
    from noise_shadow_ros.ros.bag import BagReader
    from noise_shadow_ros.ros.image_conversion import image_to_numpy
    from noise_shadow_ros.sim.figures import contact_sheet, display_rgb

    node = node if node.startswith("/") else "/" + node

    def by_stamp(bag_path, wanted, convert):
        got: dict[str, dict[int, np.ndarray]] = {t: {} for t in wanted}
        with warnings.catch_warnings(), BagReader(bag_path) as reader:
            warnings.simplefilter("ignore")
            present = [t for t in wanted if t in reader.topics]
            for m in reader.messages(present, on_truncated="ignore"):
                msg = m.message()
                got[m.topic][stamp_ns(msg.header)] = convert(msg)
        return got

    outputs = by_stamp(out, [f"{node}/labels", f"{node}/shadow_free"], lambda m: np.array(image_to_numpy(m)))
    labels, shadow_free = outputs[f"{node}/labels"], outputs[f"{node}/shadow_free"]
    if not labels:
        raise ValueError(f"{out}: no {node}/labels messages to show")
    ranked = sorted(labels, key=lambda s: -int(np.count_nonzero(labels[s] == 255)))[:max(1, int(frames))]
    chosen = sorted(ranked)
    inputs = by_stamp(bag, [topic] + ([truth_topic] if truth_topic else []), lambda m: m)
    panels = []
    for stamp in chosen:
        when = f"{stamp / 1e9:.3f} s"
        msg = inputs[topic].get(stamp)
        if msg is not None:
            rgb, _ = input_to_rgb(msg)
            top = float(np.iinfo(rgb.dtype).max) if np.issubdtype(rgb.dtype, np.integer) else float(rgb.max() or 1)
            panels.append((f"input {when}", display_rgb(rgb, top), {}))
        truth = inputs.get(truth_topic, {}).get(stamp) if truth_topic else None
        if truth_topic:
            panels.append((f"ground truth {when}", _label_colours(image_to_numpy(truth)) if truth is not None
                           else np.zeros(labels[stamp].shape + (3,), np.float32), {}))
        panels.append((f"labels {when}", _label_colours(labels[stamp]), {}))
        if stamp in shadow_free:
            free = shadow_free[stamp]
            top = float(np.iinfo(free.dtype).max) if np.issubdtype(free.dtype, np.integer) else float(free.max() or 1)
            panels.append((f"shadow-free {when}", display_rgb(free, top), {}))
    columns = len(panels) // len(chosen)
    return contact_sheet(panels, path, columns=columns,
                         title=f"replay of {Path(bag).name} ({topic}): blue shadow, white scene change, grey unknown")
