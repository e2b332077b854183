#!/usr/bin/env python3
"""The scene shadow model's per-frame cost (issue 16) by stage: its numpy reference against its compiled kernels
(:mod:`noise_shadow_ros.core.scene.shadow_kernels`), inside the default chart-free pipeline, on the same frames.

    python bench/bench_shadow_model.py [--size 640x480] [--frames 60] [--json]

Frames: CDnet 2014 highway (``../shared/data/cdnet2014/highway``), upscaled (bilinear) to ``--size`` as
``bench/bench_scene_speed.py`` makes them: two default pipelines (numba backend for the rest of the frame path)
calibrate on the same 64 unlabelled frames, one with the shadow model's numpy reference (``shadow.backend =
"numpy"``), one with its compiled kernels; then the labelled frames from 470 on, each frame given to both, one
after the other (the order alternating), so that the machine's load falls on both alike; the first 5 frames are
not timed. Both label every frame the same (checked: ``frames_differing``, 0 expected).

Stages (exclusive times, ms per frame, medians over the timed frames):

* ``learning`` -- :meth:`SceneShadowModel.update` without the estimates it asks for: the candidates (tests,
  log ratios, chroma test at the shadow ratio of the background's colour) and the histograms' decay and counts;
* ``estimate_umbra`` -- the umbra part of the estimate (the difference-of-Gaussians mode of every bin and the
  pooled one), which the colour's votes of the same update need;
* ``estimate_rest`` -- the rest of the estimate (the colour's quantiles, the spreads, the error), made at the
  first look-up after an update;
* ``lookup`` -- the shadow ratio and its error at the changed pixels (the shadow test's lines; one pass for both
  with the compiled model, ``shadow_ratio_and_error``);
* ``direction`` -- :class:`~noise_shadow_ros.core.scene.geometry.ShadowDirection`'s update (from the labels;
  compiled with the pipeline's backend, numba, in both runs);
* ``total`` -- their sum per frame (median of the sums).

Single thread (as ``bench_scene_speed``). The machine may be shared: the figures are medians and both runs share
the load; nothing is chosen here (the pipeline's defaults).
"""
from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
try:
    import noise_shadow_ros  # noqa: F401
except ModuleNotFoundError:  # run from a checkout without the package installed
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import cv2  # noqa: E402

from bench_scene_speed import DEFAULT_SEQUENCE, SETTLE, WARM_UP, _frames, _size  # noqa: E402
from noise_shadow_ros.core.scene.cdnet import CDnetSequence  # noqa: E402
from noise_shadow_ros.core.scene.geometry import ShadowDirection  # noqa: E402
from noise_shadow_ros.core.scene.pipeline import VideoPipeline  # noqa: E402
from noise_shadow_ros.core.scene.scene_shadow import SceneShadowModel  # noqa: E402

STAGES = ("learning", "estimate_umbra", "estimate_rest", "lookup", "direction")
_WRAPPED = {"update": "learning", "_estimate_umbra": "estimate_umbra", "_estimate": "estimate_rest",
            "shadow_ratio": "lookup", "shadow_ratio_error": "lookup", "shadow_ratio_and_error": "lookup"}


class StageTimer:
    """Exclusive time per stage of the wrapped methods (a nested call's time is its own stage's, not its
    caller's), per model instance."""

    def __init__(self):
        self.stack: list = []
        self.seconds: dict = {}

    def wrap(self, cls, name: str, stage: str) -> None:
        function = getattr(cls, name, None)
        if function is None:     # an older model (before the estimate was split): its stage stays empty
            return
        timer = self

        def timed(obj, *args, **kwargs):
            key = (id(obj), stage)
            t0 = time.perf_counter()
            timer.stack.append(0.0)
            try:
                return function(obj, *args, **kwargs)
            finally:
                inner = timer.stack.pop()
                spent = time.perf_counter() - t0
                timer.seconds[key] = timer.seconds.get(key, 0.0) + spent - inner
                if timer.stack:
                    timer.stack[-1] += spent

        setattr(cls, name, timed)

    def take(self, obj) -> dict:
        out = {s: self.seconds.pop((id(obj), s), 0.0) for s in STAGES}
        return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", type=Path, default=DEFAULT_SEQUENCE)
    parser.add_argument("--size", type=_size, default=(640, 480))
    parser.add_argument("--frames", type=int, default=60, help="timed frames (default %(default)s)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.frames < 1:
        parser.error("--frames must be >= 1")
    if not (args.sequence / "input").is_dir():
        print(f"bench_shadow_model: sequence not available: {args.sequence} (../shared/data is not beside this "
              f"checkout)")
        if args.json:
            print(json.dumps({"skipped": True, "reason": f"{args.sequence} absent"}))
        return 0
    from noise_shadow_ros.core.detect.kernels import AVAILABLE

    if not AVAILABLE:
        print("bench_shadow_model: numba is not installed")
        return 2
    cv2.setNumThreads(1)
    import numba

    numba.set_num_threads(1)
    sequence = CDnetSequence(args.sequence)
    warm = _frames(sequence, sequence.unlabelled_indices()[-WARM_UP:], args.size)
    video = _frames(sequence, sequence.labelled_indices()[:SETTLE + args.frames], args.size)
    timer = StageTimer()
    for name, stage in _WRAPPED.items():
        timer.wrap(SceneShadowModel, name, stage)
    timer.wrap(ShadowDirection, "update", "direction")
    timer.wrap(ShadowDirection, "update_labels", "direction")
    pipes = {}
    for backend in ("numpy", "numba"):
        pipe = VideoPipeline(transfer="srgb", backend="numba")
        pipe.shadow.backend = backend
        pipe.calibrate(warm)
        pipes[backend] = pipe
    per_frame = {b: {s: [] for s in STAGES + ("total",)} for b in pipes}
    differing = 0
    for k, frame in enumerate(video):
        order = ("numpy", "numba") if k % 2 == 0 else ("numba", "numpy")
        labels = {}
        for backend in order:
            pipe = pipes[backend]
            timer.take(pipe.shadow), timer.take(pipe.shadow_direction)
            labels[backend] = pipe.process(frame)
            stages = timer.take(pipe.shadow)
            stages["direction"] = timer.take(pipe.shadow_direction)["direction"]
            if k >= SETTLE:
                for s in STAGES:
                    per_frame[backend][s].append(1e3 * stages[s])
                per_frame[backend]["total"].append(1e3 * sum(stages.values()))
        differing += int(not np.array_equal(labels["numpy"], labels["numba"]))
    medians = {b: {s: statistics.median(v) for s, v in stages.items()} for b, stages in per_frame.items()}
    size = f"{args.size[0]}x{args.size[1]}"
    print(f"CDnet {sequence.name} at {size}, {args.frames} timed frames, single thread, the shadow model's numpy "
          f"reference and its compiled kernels interleaved (same pipeline otherwise); ms per frame, medians")
    print(f"{'stage':>15} {'numpy':>8} {'numba':>8} {'speed-up':>9}")
    for s in STAGES + ("total",):
        a, b = medians["numpy"][s], medians["numba"][s]
        print(f"{s:>15} {a:8.3f} {b:8.3f} {a / b if b > 0 else float('nan'):8.1f}x")
    print(f"frames whose labels differ between the two: {differing} of {len(video)}")
    if args.json:
        print(json.dumps({"sequence": sequence.name, "size": size, "timed_frames": args.frames,
                          "ms_median": medians, "frames_differing": differing, "checked_frames": len(video)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
