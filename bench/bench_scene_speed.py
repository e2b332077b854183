#!/usr/bin/env python3
"""Chart-free detection speed (issue 16): VideoPipeline.process against OpenCV MOG2 with shadow detection, per
frame size, on the same CDnet highway frames, single thread, interleaved, medians of repeated rounds.

    python bench/bench_scene_speed.py [--sizes 320x240,640x480,1280x720] [--rounds 5] [--frames 40]
        [--backend auto|numba|numpy] [--check] [--json]

Frames: CDnet 2014 highway (``../shared/data/cdnet2014/highway``), 320x240 native, upscaled (bilinear,
``cv2.resize``) to the larger sizes; decoded and resized before timing. Both methods learn from the same 64
warm-up frames (the last unlabelled ones: ours calibrates on them, MOG2 applies them), then see the same
labelled frames from 470 on, in order, each frame given to ours and to MOG2 one after the other (the order
alternating frame by frame), so that the machine's load falls on both alike. The first 5 frames after the
warm-up settle both (numba kernels loaded, MOG2's first model updates) and are not timed; then ``--rounds``
rounds of ``--frames`` frames each, the video continuing from round to round. Per round: frames/s of each (frames
over the sum of their per-frame times) and the ratio ours / MOG2; reported: the median over rounds, and ours'
per-frame latency over all timed frames (median, p99, max): those include the frames on which the noise windows'
steps, the noise refresh and the shadow re-learning run (they run inside ``process``).

Memory: the scene state's largest size over the run, per pixel (``state B/px``: the background, the per-pixel
variance, the change test's noise from the reference and the camera noise variance there, float32 RGB each,
48 B/px, plus the noise estimator's buffered window and the window being processed, of frames subsampled to at
most 80k pixels) and the fixed-size models (JSON ``state_bytes_max.fixed``).

``--stages``: also time the stages of ours' frames (the comparison noise's band, the gain, the change pass,
the classification, the shadow model's learning, the shadow direction, the background update, the noise window
step, a refresh applying) by wrapping them with timers, and print their medians and the split of the five
slowest frames (where p99 and max come from); the wrappers cost a few microseconds a frame.

Single thread: ``cv2.setNumThreads(1)``, one numba thread, one BLAS / OpenMP thread (set before numpy loads).
Settings: the pipeline's defaults (the product's configuration; nothing is chosen here) and MOG2's
(``createBackgroundSubtractorMOG2(detectShadows=True)``). ``--check``: also run the numpy reference backend,
with the noise windows processed in line (``noise_options={"amortise": False}``: the pipeline's arithmetic before
issue 16), on the same frames and count the frames whose labels differ from the default pipeline's (0 expected);
it is timed in the same loop (``numpy_fps``, and the compiled path's speed-up over it) but runs after both. ``--sizes 320x240 --rounds 1 --frames 1226 --check`` checks every labelled
frame. Target (issue 16): ours at least 2x MOG2's frames/s at 640x480 and 1280x720. The machine
may be shared: the figures are medians and ours and MOG2 share the load; re-run it on a quiet machine.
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

import cv2  # noqa: E402

from noise_shadow_ros.core.scene.cdnet import CDnetSequence  # noqa: E402
from noise_shadow_ros.core.scene.pipeline import VideoPipeline  # noqa: E402

DEFAULT_SEQUENCE = ROOT.parent / "shared" / "data" / "cdnet2014" / "highway"
WARM_UP, SETTLE = 64, 5


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r}: expected WxH, e.g. 640x480") from None
    if w < 32 or h < 32:
        raise argparse.ArgumentTypeError(f"size {text!r}: at least 32x32")
    return w, h


def _frames(sequence: CDnetSequence, indices, size):
    out = []
    for i in indices:
        f = sequence.image(i)
        if (f.shape[1], f.shape[0]) != size:
            f = cv2.resize(f, size, interpolation=cv2.INTER_LINEAR)
        out.append(f)
    return out


def _percentile(values, q):
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def _arrays_bytes(objects) -> int:
    return sum(int(o.nbytes) for o in objects if isinstance(o, np.ndarray))


def state_bytes(pipe: VideoPipeline) -> dict:
    """The scene state's memory now: per-pixel arrays (background, per-pixel variance, the change test's noise
    from the reference and the camera noise variance there, the noise window's buffered frames and the pending
    window's arrays) and the fixed-size models (noise sums and table, shadow
    histograms), in bytes."""
    est = pipe.noise_estimator
    held = est.held    # a refresh window being processed beside the frame path
    window = _arrays_bytes(est._buffer) + (0 if held is None else held.nbytes)
    table = pipe.noise.table
    per_pixel = _arrays_bytes([pipe.background.background, pipe.pixel_variance, pipe._base, pipe._camera_variance])
    if est._pending is not None and est._pending.gi_frame is not None:   # the window being processed
        window += _arrays_bytes(est._pending.gi_frame.f_locals.values())
    fixed = _arrays_bytes([est._w, est._s, est._m, table, pipe.shadow._hist_g, pipe.shadow._hist_kr,
                           pipe.shadow._hist_kb])
    return {"background_and_variance": per_pixel, "noise_windows": window, "fixed": fixed}


class StageTimers:
    """Per-frame time (ms) of ``VideoPipeline``'s stages, by wrapping its methods and its module's
    ``classify_scene`` (restored by :meth:`close`)."""

    STAGES = (("pipe", "_comparison_base", "base"), ("pipe", "_gain_table", "gain"),
              ("kernels", "change_statistic", "change"), ("pipeline", "classify_scene", "classify"),
              ("shadow", "update", "shadow_learning"), ("direction", "update", "direction"),
              ("background", "update", "background"), ("noise", "update", "noise_window"),
              ("pipe", "_finish_refresh", "refresh_apply"))

    def __init__(self, pipe: VideoPipeline):
        from noise_shadow_ros.core.scene import kernels, pipeline

        owners = {"pipe": pipe, "kernels": kernels, "pipeline": pipeline, "shadow": pipe.shadow,
                  "direction": pipe.shadow_direction, "background": pipe.background,
                  "noise": pipe.noise_estimator}
        self.frame: dict = {}
        self.frames: list = []
        self._restore = []
        for owner, name, tag in self.STAGES:
            obj = owners[owner]
            original = getattr(obj, name)
            self._restore.append((obj, name, original, name in vars(obj)))
            setattr(obj, name, self._timed(original, tag))

    def _timed(self, function, tag):
        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self.frame[tag] = self.frame.get(tag, 0.0) + 1e3 * (time.perf_counter() - t)
        return timed

    def end_frame(self, total_ms: float, keep: bool) -> None:
        if keep:
            self.frames.append((total_ms, self.frame))
        self.frame = {}

    def close(self) -> None:
        for obj, name, original, own in self._restore:
            if own:               # a module's function or an instance's own attribute
                setattr(obj, name, original)
            else:                 # a method: the class's again
                delattr(obj, name)

    def summary(self) -> dict:
        tags = [tag for _, _, tag in self.STAGES]
        medians = {tag: statistics.median(f.get(tag, 0.0) for _, f in self.frames) for tag in tags}
        slowest = sorted(self.frames, key=lambda f: -f[0])[:5]
        return {"median_ms": medians,
                "slowest": [{"total_ms": t, **{k: v for k, v in f.items() if v >= 0.05}} for t, f in slowest]}


def run_size(sequence, size, rounds: int, frames: int, backend: str, check: bool, stages: bool = False) -> dict:
    warm_idx = sequence.unlabelled_indices()[-WARM_UP:]
    labelled = sequence.labelled_indices()[:SETTLE + rounds * frames]
    warm, video = _frames(sequence, warm_idx, size), _frames(sequence, labelled, size)
    ours = VideoPipeline(transfer="srgb", backend=backend)
    ours.calibrate(warm)
    mog2 = cv2.createBackgroundSubtractorMOG2(detectShadows=True)
    for f in warm:
        mog2.apply(np.ascontiguousarray(f[..., ::-1]))
    reference = None
    if check:
        # the numpy reference without the amortised noise windows: the arithmetic before issue 16
        reference = VideoPipeline(transfer="srgb", backend="numpy", noise_options={"amortise": False})
        reference.calibrate(warm)
    times = {"ours": [], "MOG2": []}
    timers = StageTimers(ours) if stages else None
    differing = 0
    memory = {"background_and_variance": 0, "noise_windows": 0, "fixed": 0}
    for k, frame in enumerate(video):
        frame_bgr = np.ascontiguousarray(frame[..., ::-1])     # OpenCV's channel order, not timed
        order = ("ours", "MOG2") if k % 2 == 0 else ("MOG2", "ours")
        for name in order:
            t = time.perf_counter()
            if name == "ours":
                labels = ours.process(frame)
            else:
                mog2.apply(frame_bgr)
            elapsed = time.perf_counter() - t
            if k >= SETTLE:
                times[name].append(elapsed)
            if timers is not None and name == "ours":
                timers.end_frame(1e3 * elapsed, k >= SETTLE)
        memory = {key: max(value, state_bytes(ours)[key]) for key, value in memory.items()}
        if reference is not None:
            t = time.perf_counter()
            reference_labels = reference.process(frame)
            if k >= SETTLE:
                times.setdefault("numpy", []).append(time.perf_counter() - t)
            differing += int(not np.array_equal(reference_labels, labels))
    per_round = []
    for r in range(rounds):
        part = slice(r * frames, (r + 1) * frames)
        fps = {name: frames / sum(t[part]) for name, t in times.items()}
        per_round.append({**fps, "ratio": fps["ours"] / fps["MOG2"]})
        if "numpy" in fps:
            per_round[-1]["speed_up_over_numpy"] = fps["ours"] / fps["numpy"]
    ms = [1e3 * t for t in times["ours"]]
    ms_mog2 = [1e3 * t for t in times["MOG2"]]
    result = {
        "size": f"{size[0]}x{size[1]}",
        "ours_fps": statistics.median(r["ours"] for r in per_round),
        "mog2_fps": statistics.median(r["MOG2"] for r in per_round),
        "ratio": statistics.median(r["ratio"] for r in per_round),
        "ours_ms": {"median": _percentile(ms, 50), "p99": _percentile(ms, 99), "max": max(ms)},
        "mog2_ms": {"median": _percentile(ms_mog2, 50), "p99": _percentile(ms_mog2, 99), "max": max(ms_mog2)},
        "rounds": per_round,
        "timed_frames": len(ms),
        "backend": ours.backend,
        "state_bytes_max": memory,
        "state_bytes_per_pixel": (memory["background_and_variance"] + memory["noise_windows"]) / (size[0] * size[1]),
    }
    if timers is not None:
        timers.close()
        result["stages"] = timers.summary()
    if check:
        result["frames_differing_from_numpy"] = differing
        result["checked_frames"] = len(video)
        result["numpy_fps"] = statistics.median(r["numpy"] for r in per_round)
        result["speed_up_over_numpy"] = statistics.median(r["speed_up_over_numpy"] for r in per_round)
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", type=Path, default=DEFAULT_SEQUENCE)
    parser.add_argument("--sizes", default="320x240,640x480,1280x720",
                        help="comma-separated WxH (default %(default)s)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--frames", type=int, default=40, help="frames per round (default %(default)s)")
    parser.add_argument("--backend", default="auto", choices=("auto", "numba", "numpy"))
    parser.add_argument("--check", action="store_true",
                        help="also run the numpy reference backend and count frames with different labels")
    parser.add_argument("--stages", action="store_true",
                        help="also time ours' stages per frame (medians, and the five slowest frames' split)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    try:
        sizes = [_size(s) for s in args.sizes.split(",") if s.strip()]
    except argparse.ArgumentTypeError as exc:
        parser.error(str(exc))
    if args.rounds < 1 or args.frames < 1:
        parser.error("--rounds and --frames must be >= 1")
    if not (args.sequence / "input").is_dir():
        print(f"bench_scene_speed: sequence not available: {args.sequence} (../shared/data is not beside this "
              f"checkout)")
        if args.json:
            print(json.dumps({"skipped": True, "reason": f"{args.sequence} absent"}))
        return 0
    cv2.setNumThreads(1)
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):
        pass
    sequence = CDnetSequence(args.sequence)
    results = []
    print(f"CDnet {sequence.name}, {args.rounds} rounds x {args.frames} frames per size, single thread, ours "
          f"(VideoPipeline defaults) and MOG2 (shadow detection) interleaved; medians over rounds")
    print(f"{'size':>10} {'ours fps':>9} {'MOG2 fps':>9} {'ours/MOG2':>10} {'ours ms median':>15} {'p99':>7} "
          f"{'max':>7} {'state B/px':>10}" + ("  labels vs numpy" if args.check else ""))
    for size in sizes:
        r = run_size(sequence, size, args.rounds, args.frames, args.backend, args.check, args.stages)
        results.append(r)
        line = (f"{r['size']:>10} {r['ours_fps']:9.1f} {r['mog2_fps']:9.1f} {r['ratio']:9.2f}x "
                f"{r['ours_ms']['median']:15.1f} {r['ours_ms']['p99']:7.1f} {r['ours_ms']['max']:7.1f} "
                f"{r['state_bytes_per_pixel']:10.1f}")
        if args.check:
            line += (f"  {r['frames_differing_from_numpy']} of {r['checked_frames']} frames differ; numpy reference "
                     f"{r['numpy_fps']:.1f} fps (compiled {r['speed_up_over_numpy']:.2f}x)")
        print(line, flush=True)
        if args.stages:
            st = r["stages"]
            print(f"{'':>10} stage medians ms: " + ", ".join(f"{k} {v:.2f}" for k, v in st["median_ms"].items()))
            for f in st["slowest"]:
                print(f"{'':>10} slow frame {f['total_ms']:.1f} ms: " + ", ".join(
                    f"{k} {v:.1f}" for k, v in f.items() if k != "total_ms"))
    targets = {r["size"]: r["ratio"] >= 2.0 for r in results if r["size"] in ("640x480", "1280x720")}
    if targets:
        print("target ours >= 2x MOG2: " + ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in targets.items()))
    if args.json:
        print(json.dumps({"sequence": sequence.name, "rounds": args.rounds, "frames_per_round": args.frames,
                          "results": results, "target_2x_mog2": targets}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
