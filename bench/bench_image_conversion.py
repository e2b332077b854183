"""Benchmark: sensor_msgs/Image <-> numpy (noise_shadow_ros.ros.image_conversion).

Prints a table of median times (time.perf_counter, many runs) for to_msg (numpy_to_image) and from_msg
(image_to_numpy) at 640x480 and 1920x1080 rgb8, plus a few other paths, and the decoding of a JPEG
``CompressedImage`` (quality 90, a CDnet highway frame resized when the data set is there) straight into RGB against
the former BGR decoding + swap, called alternately; ``--json`` also prints one JSON object as the last line. Targets (issue 2): from_msg under 0.05 ms (a view), to_msg under 2 ms at 1920x1080.

    source scripts/dev-env.sh && python bench/bench_image_conversion.py [--json] [--runs N]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

try:
    import noise_shadow_ros  # noqa: F401
except ModuleNotFoundError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from noise_shadow_ros.ros.image_conversion import (  # noqa: E402
    compressed_to_rgb,
    image_to_numpy,
    image_to_rgb,
    numpy_to_image,
    rgb_to_compressed,
)

SIZES = {"640x480": (480, 640), "1920x1080": (1080, 1920)}
TARGET_FROM_MSG_MS = 0.05
TARGET_TO_MSG_1080P_MS = 2.0


def median_ms(function, runs: int) -> float:
    function()  # warm up
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def paired_median_ms(first, second, runs: int) -> tuple[float, float]:
    """Median ms of two functions called alternately (the same load on both)."""
    first(), second()
    a, b = [], []
    for _ in range(runs):
        for function, times in ((first, a), (second, b)):
            start = time.perf_counter()
            function()
            times.append(time.perf_counter() - start)
    return statistics.median(a) * 1e3, statistics.median(b) * 1e3


def _camera_like(height: int, width: int) -> np.ndarray:
    """A frame for the JPEG cases: CDnet highway's frame 600 resized, when the data set is there, else smooth
    random colours (a JPEG of pure noise would be several times a camera's size and decode time)."""
    import cv2

    frame = Path(__file__).resolve().parents[2] / "shared" / "data" / "cdnet2014" / "highway" / "input" / "in000600.jpg"
    if frame.is_file():
        return np.ascontiguousarray(cv2.resize(cv2.imread(str(frame))[..., ::-1], (width, height)))
    noise = np.random.default_rng(1).integers(0, 256, (height // 8, width // 8, 3), dtype=np.uint8)
    return cv2.resize(noise, (width, height), interpolation=cv2.INTER_CUBIC)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    parser.add_argument("--runs", type=int, default=200, help="timed runs per case (median reported)")
    args = parser.parse_args(argv)

    rng = np.random.default_rng(0)
    rows = []
    for label, (height, width) in SIZES.items():
        rgb = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        msg = numpy_to_image(rgb, "rgb8")
        bgr_msg = numpy_to_image(rgb[..., ::-1], "bgr8")
        bayer = numpy_to_image(rgb[..., 1].copy(), "bayer_rggb8")
        cases = [
            ("to_msg rgb8", lambda: numpy_to_image(rgb, "rgb8")),
            ("from_msg rgb8", lambda: image_to_numpy(msg)),
            ("to_msg rgb8 padded (+64 B/row)", lambda: numpy_to_image(rgb, "rgb8", step=width * 3 + 64)),
            ("image_to_rgb bgr8 (view)", lambda: image_to_rgb(bgr_msg)),
            ("image_to_rgb bayer_rggb8 (demosaic)", lambda: image_to_rgb(bayer)),
        ]
        for name, function in cases:
            runs = args.runs if "demosaic" not in name else max(20, args.runs // 5)
            rows.append({"case": name, "size": label, "median_ms": median_ms(function, runs), "runs": runs})
        # JPEG CompressedImage -> RGB (the node's decoding), against the former path (BGR, then swapped), alternately
        import cv2

        jpeg = rgb_to_compressed(_camera_like(height, width), quality=90)
        data = np.frombuffer(jpeg.data, np.uint8)
        runs = max(20, args.runs // 4)
        direct, former = paired_median_ms(
            lambda: compressed_to_rgb(jpeg),
            lambda: cv2.cvtColor(cv2.imdecode(data, cv2.IMREAD_UNCHANGED), cv2.COLOR_BGR2RGB), runs)
        rows.append({"case": f"compressed_to_rgb jpeg q90 ({data.size // 1024} KB)", "size": label,
                     "median_ms": direct, "runs": runs})
        rows.append({"case": "  former: imdecode BGR + cvtColor", "size": label, "median_ms": former, "runs": runs})

    def find(case, size):
        return next(r["median_ms"] for r in rows if r["case"] == case and r["size"] == size)

    result = {
        "from_msg_640x480_ms": find("from_msg rgb8", "640x480"),
        "from_msg_1920x1080_ms": find("from_msg rgb8", "1920x1080"),
        "to_msg_640x480_ms": find("to_msg rgb8", "640x480"),
        "to_msg_1920x1080_ms": find("to_msg rgb8", "1920x1080"),
    }
    result["from_msg_target_met"] = max(result["from_msg_640x480_ms"],
                                        result["from_msg_1920x1080_ms"]) < TARGET_FROM_MSG_MS
    result["to_msg_1080p_target_met"] = result["to_msg_1920x1080_ms"] < TARGET_TO_MSG_1080P_MS
    result["cases"] = rows

    print(f"{'case':40s} {'size':>10s} {'median ms':>10s} {'runs':>6s}")
    for row in rows:
        print(f"{row['case']:40s} {row['size']:>10s} {row['median_ms']:10.4f} {row['runs']:6d}")
    print(f"targets: from_msg < {TARGET_FROM_MSG_MS} ms: {'met' if result['from_msg_target_met'] else 'MISSED'}; "
          f"to_msg at 1920x1080 < {TARGET_TO_MSG_1080P_MS} ms: "
          f"{'met' if result['to_msg_1080p_target_met'] else 'MISSED'}")
    if args.json:
        print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
