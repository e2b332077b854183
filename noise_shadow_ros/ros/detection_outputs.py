"""The detection node's messages from a frame's result: the ROS side of the one frame path.

The node (:mod:`noise_shadow_ros.ros.detection_node`) and offline replay (:mod:`noise_shadow_ros.ros.replay`) both
turn an input message into an array (:func:`input_to_rgb`: ``sensor_msgs/Image`` or ``CompressedImage``), hand it
to the core's session (:mod:`noise_shadow_ros.core.detect.session`) and build their outputs here
(:func:`output_images`, :func:`overlay_image`, :func:`frame_stats_status`), so both publish the same bytes.
"""
from __future__ import annotations

from typing import Iterable

import numpy as np

from noise_shadow_ros.core.detect.common import LABEL_CHANGE, LABEL_SHADOW

__all__ = ["OUTPUTS", "OVERLAY", "FRAME_STATS", "stamp_ns", "input_to_rgb", "output_images", "overlay_image",
           "overlay_rgb", "frame_stats_status", "is_compressed"]

#: The node's image outputs (``/<node>/labels`` ...).
OUTPUTS = ("labels", "change_mask", "shadow_mask", "shadow_free")
#: The viewer's output (``/<node>/overlay``, rgb8), published only while someone subscribes.
OVERLAY = "overlay"
#: The node's per-frame statistics topic (``/<node>/frame_stats``).
FRAME_STATS = "frame_stats"

#: Overlay tints (RGB) and their weight: scene change red, shadow blue.
_CHANGE_TINT = np.array([255, 0, 0], np.float32)
_SHADOW_TINT = np.array([0, 64, 255], np.float32)
_TINT_WEIGHT = 0.55


def stamp_ns(header) -> int:
    """A header's stamp in nanoseconds."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def is_compressed(msg) -> bool:
    """A ``sensor_msgs/CompressedImage`` (it has ``format``, not ``encoding``)."""
    return hasattr(msg, "format") and not hasattr(msg, "encoding")


def input_to_rgb(msg) -> tuple[np.ndarray, str]:
    """``(pixels, encoding)`` of an input message: an ``Image`` through
    :func:`~noise_shadow_ros.ros.image_conversion.image_to_rgb` (its own encoding), a ``CompressedImage`` decoded
    by :func:`~noise_shadow_ros.ros.image_conversion.compressed_to_rgb` (``rgb8`` / ``rgb16``). Raises
    ``ValueError`` with the cause (unknown encoding, corrupt JPEG ...)."""
    from noise_shadow_ros.ros.image_conversion import compressed_to_rgb, image_to_rgb

    if is_compressed(msg):
        return compressed_to_rgb(msg)
    return image_to_rgb(msg), msg.encoding


def output_images(msg, result, names: Iterable[str] | None = None, encoding: str | None = None) -> dict:
    """The node's output images of one frame (``sensor_msgs/Image``, the input's header), by output name
    (:data:`OUTPUTS`, or only ``names``): ``labels`` mono8, ``change_mask`` / ``shadow_mask`` mono8 0/255,
    ``shadow_free`` in the input's encoding (``encoding``: a compressed input's decoded one)."""
    from noise_shadow_ros.ros.image_conversion import numpy_to_image, rgb_to_image

    header = msg.header
    encoding = encoding or getattr(msg, "encoding", "rgb8")
    makers = {
        "labels": lambda: numpy_to_image(result.labels, "mono8", header),
        "change_mask": lambda: numpy_to_image(result.change_mask.view(np.uint8) * np.uint8(255), "mono8", header),
        "shadow_mask": lambda: numpy_to_image(result.shadow_mask.view(np.uint8) * np.uint8(255), "mono8", header),
        "shadow_free": lambda: rgb_to_image(result.shadow_free, encoding, header),
    }
    wanted = OUTPUTS if names is None else [n for n in OUTPUTS if n in set(names)]
    return {name: makers[name]() for name in wanted}


def overlay_rgb(rgb: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The input (8-bit RGB for display) with scene change tinted red and shadow tinted blue (H, W, 3) uint8.

    16-bit input is shown scaled to 8 bits; other values keep their pixels, so the scene stays recognisable
    (mono8 labels 0/50/170/255 look black in a viewer)."""
    rgb = np.asarray(rgb)
    if rgb.dtype == np.uint16:
        base = (rgb >> 8).astype(np.uint8)
    elif rgb.dtype != np.uint8:
        top = float(np.max(rgb)) or 1.0
        base = np.clip(np.asarray(rgb, np.float32) / top * 255.0, 0, 255).astype(np.uint8)
    else:
        base = rgb
    out = np.array(base, copy=True)
    for value, tint in ((LABEL_CHANGE, _CHANGE_TINT), (LABEL_SHADOW, _SHADOW_TINT)):
        where = labels == value
        if np.any(where):
            pixels = out[where].astype(np.float32)
            out[where] = np.rint((1.0 - _TINT_WEIGHT) * pixels + _TINT_WEIGHT * tint).astype(np.uint8)
    return out


def overlay_image(msg, rgb: np.ndarray, result):
    """``~/overlay`` (``sensor_msgs/Image`` rgb8, the input's header): :func:`overlay_rgb` of the frame."""
    from noise_shadow_ros.ros.image_conversion import numpy_to_image

    return numpy_to_image(overlay_rgb(rgb, result.labels), "rgb8", msg.header)


def frame_stats_status(node: str, msg, result, latency_ms: float | None = None, times: dict | None = None):
    """The node's ``~/frame_stats`` message for one frame: ``name`` the node, ``message`` the input stamp
    (``sec.nanosec``), ``hardware_id`` the frame id, ``values`` the detector's statistics and, live, the
    ``latency_ms`` from the input stamp to publication (offline there is none) and the node's ``times`` (ms,
    live only): ``wait_ms`` input stamp to the callback (transport and queueing), ``input_ms`` decoding /
    conversion to an array, ``session_ms`` the core's session (``time_total_ms`` is the detection in it),
    ``outputs_ms`` building and publishing the output images, ``node_ms`` callback to publication."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    status = DiagnosticStatus()
    status.level = b"\x00"
    status.name = node
    status.message = f"{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"
    status.hardware_id = msg.header.frame_id
    values = [KeyValue(key=str(k), value=str(v)) for k, v in result.stats.items()]
    if latency_ms is not None:
        values.append(KeyValue(key="latency_ms", value=f"{latency_ms:.3f}"))
    for key, value in (times or {}).items():
        values.append(KeyValue(key=str(key), value=f"{value:.3f}"))
    status.values = values
    return status
