"""Benchmark: shadow-aware scene-change detection, our methods against OpenCV's MOG2 and KNN (issue 9).

On simulated ``shadows`` scenes (seeds x {indoor, outdoor} x {CCD, CMOS}) every method is scored the same way
(:mod:`noise_shadow_ros.core.evaluate`: the thesis's object % and shadow %, eta, xi, CDnet precision / recall /
F with shadow as background), counts summed over the frames of each scene. The reference is the mean of the
background frames, and MOG2 / KNN (shadow detection on) are trained on the same frames. Noise: the camera's
TRUE noise (``NoiseProfile.from_camera_model``); illuminant: calibrated by the real pipeline
(``calibrate_illuminant`` on ``chart_scene`` frames of the same camera and light); rows ``@measured`` use the
noise profile measured by the real pipeline instead (``calibrate_noise`` on simulated flat fields). Variants:
``_pf`` the 5.7 post-filter, ``_fa`` the change test at a per-frame budget of 1 false pixel plus the 9 px blob
rule (SPEC section 4), ``_nomix`` without the demosaic-mixing second test. ``obj-mm`` / ``F-mm`` leave out the scene's metamer object, whose colour is the
shadowed floor's by construction (no per-pixel colour test can separate it). Frames per second of each
method at 640x480 and 1280x720 (:func:`speed`): single thread (``cv2.setNumThreads(1)``, one numba / OpenMP /
BLAS thread), all methods on the same frames, interleaved frame by frame in a rotating order so that the
machine's load falls on all alike, medians of ``--rounds`` rounds of ``--runs`` frames, each method's ratio to
MOG2's frames/s of the same rounds printed beside it (``x MOG2``) with the load average; and the build time of
the noise-limited look-up tables for 131 lines. ``--speed-only`` prints only these (about a minute).

    source scripts/dev-env.sh && python bench/bench_detection.py [--json] [--seeds 0 1] [--frames 4]
        [--size 320x240] [--quick] [--speed-only] [--rounds 5] [--runs 15]

Uses ``noise_shadow_ros.sim.shadows_scene`` when the simulator provides it, else a built-in scene from the
simulator's spectral primitives (``render_surfaces``, ``random_reflectances``, ``metamer``, the camera model).
"""
from __future__ import annotations

import os

# single thread (numba's kernels, OpenMP / BLAS) for the frames-per-second figures, set before numpy loads
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys
import time
from pathlib import Path

import numpy as np

try:
    import noise_shadow_ros  # noqa: F401
except ModuleNotFoundError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2

from noise_shadow_ros.core.detect import Detector, build_noise_limited_regions
from noise_shadow_ros.core.detect.common import NoiseTable
from noise_shadow_ros.core.evaluate import Confusion, confusion

# name -> (method, Detector keyword arguments)
METHODS = {
    "fixed_threshold": ("fixed_threshold", {"lines": "chart"}),
    "noise_limited_19": ("noise_limited", {"lines": "chart"}),
    "noise_limited_131": ("noise_limited", {"lines": "interpolated"}),
    "noise_limited_131_pf": ("noise_limited", {"lines": "interpolated", "postfilter": True}),
    "noise_limited_131_fa": ("noise_limited", {"lines": "interpolated", "false_alarms_per_frame": 1.0,
                                               "change_min_area": 9}),
    "shadow_likelihood": ("shadow_likelihood", {}),
    "shadow_likelihood_fa": ("shadow_likelihood", {"false_alarms_per_frame": 1.0, "change_min_area": 9}),
    "shadow_likelihood_nomix": ("shadow_likelihood", {"demosaic_mixing": False}),
}
PEERS = ("mog2", "knn")
#: scene settings beyond the named pairs: (pair, shadows_scene options). ``indoor_light``: the indoor pair with
#: the light shadows under which the thesis's method reaches its figures (ambient 74 % of the full light, a
#: 10 deg lamp: wide penumbrae); see bench/bench_noise_limited.py for why depth decides.
#: ``indoor_offchart``: the indoor pair over a floor with no chart colour (like the thesis's photographs and cloth),
#: where each shadow line comes from the nearest calibration line: the 19 -> 131-line gain of 5.6 shows there.
SCENE_VARIANTS = {"indoor_light": ("indoor", {"direct_to_ambient": 0.35, "light_radius_deg": 10.0}),
                  "indoor_offchart": ("indoor", {"floor": "off_chart"})}
THESIS = {"noise_limited_131": (0.9322, 0.8713), "noise_limited_131_pf": (0.9517, 0.9561),
          "noise_limited_19": (0.9320, 0.7765), "fixed_threshold": (0.9133, 0.8370)}


# ------------------------------------------------------------------------------------------ scenes
def _parse_size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


class BuiltinShadowsScene:
    """A textured background of off-chart surfaces, objects (random colours and metamers of the shadowed
    background), and their cast shadows (umbra n = 0 with a penumbra ramp), captured by the camera model."""

    def __init__(self, camera, illumination, frames, size, seed, background_frames=16):
        from noise_shadow_ros.sim import camera_preset, illumination_pair, metamer, random_reflectances, render_surfaces

        self.camera = camera_preset(camera)
        self.pair = illumination_pair(illumination)
        w, h = size
        rng = np.random.default_rng([seed, 99])
        n_bg, n_obj = 24, 6
        refl = random_reflectances(n_bg + n_obj, seed=seed)
        metamers = [metamer(refl[i], self.pair, source_n=0.0, target_n=1.0, seed=seed + i) for i in range(2)]
        everything = render_surfaces(np.concatenate([refl, np.stack(metamers)]), self.pair, self.camera, level=0.8)
        self.surfaces = everything
        self.exposure_s = everything.exposure_s
        # background: blocks of 24 surfaces (16 px at 320x240, scaled), lightly varied in brightness
        block = max(8, w // 20)
        gy, gx = -(-h // block), -(-w // block)
        grid = rng.integers(0, n_bg, (gy, gx))
        self.labels_bg = np.kron(grid, np.ones((block, block), int))[:h, :w]
        self.gain = 0.75 + 0.25 * cv2.GaussianBlur(rng.uniform(0, 1, (h, w)).astype(np.float32), (0, 0), block / 2)[..., None]
        self.frames_n = frames
        self.background_frames = background_frames
        self.rng = rng
        self.seed = seed
        self.size = (w, h)
        self.n_bg, self.n_obj = n_bg, n_obj

    def _electrons(self, labels, n):
        amb = self.surfaces.ambient_electrons[labels]
        lit = self.surfaces.lit_electrons[labels]
        return (amb + n[..., None] * (lit - amb)) * self.gain

    def background(self):
        e = self._electrons(self.labels_bg, np.ones(self.labels_bg.shape))
        return self.camera.capture(e.astype(np.float32), exposure_s=self.exposure_s,
                                   rng=np.random.default_rng([self.seed, 1]), frames=self.background_frames)

    def frames(self):
        w, h = self.size
        for k in range(self.frames_n):
            rng = np.random.default_rng([self.seed, 10 + k])
            labels = self.labels_bg.copy()
            obj = np.zeros((h, w), np.uint8)
            shadow = np.zeros((h, w), np.float32)
            for j in range(3):
                cx, cy = rng.uniform(0.15, 0.85) * w, rng.uniform(0.2, 0.8) * h
                ax, ay = rng.uniform(0.04, 0.09) * w, rng.uniform(0.06, 0.14) * h
                dx, dy = rng.uniform(0.5, 1.2) * ax, rng.uniform(0.3, 0.8) * ay
                m = np.zeros((h, w), np.uint8)
                cv2.ellipse(m, (int(cx), int(cy)), (int(ax), int(ay)), 0, 0, 360, 1, -1)
                s = np.zeros((h, w), np.uint8)
                cv2.ellipse(s, (int(cx + dx), int(cy + dy)), (int(ax * 1.3), int(ay * 1.1)), 0, 0, 360, 1, -1)
                shadow = np.maximum(shadow, s.astype(np.float32))
                # an object of a random colour, or (one in three) a metamer of the shadowed background
                surface = self.n_bg + j if j < 2 else self.n_bg + self.n_obj + (k % 2)
                labels[m > 0] = surface
                obj |= m
            penumbra = cv2.GaussianBlur(shadow, (0, 0), 1.5)
            n = 1.0 - penumbra
            n[obj > 0] = 1.0
            e = self._electrons(labels, n)
            image = self.camera.capture(e.astype(np.float32), exposure_s=self.exposure_s, rng=rng, frames=1)[0]
            truth = np.zeros((h, w), np.uint8)
            truth[(n < 0.98) & (obj == 0)] = 50
            truth[obj > 0] = 255
            yield image, truth


def make_scene(camera, illumination, frames, size, seed):
    illumination, options = SCENE_VARIANTS.get(illumination, (illumination, {}))
    try:
        from noise_shadow_ros.sim import shadows_scene  # the simulator's, when it exists
    except ImportError:
        shadows_scene = None
    if shadows_scene is None:
        return "builtin", BuiltinShadowsScene(camera, illumination, frames, size, seed)
    scene = shadows_scene(camera, illumination, frames=frames, size=size, seed=seed, **options)
    return "sim", _SimAdapter(scene)


class _SimAdapter:
    """Adapts the simulator's ShadowsScene to (background frames, (image, CDnet truth) pairs)."""

    def __init__(self, scene):
        self.scene = scene
        self.camera = getattr(scene, "camera", None)

    def background(self):
        return np.asarray(self.scene.background(16))

    def frames(self):
        names = list(getattr(self.scene, "surface_names", []))
        metamers = [i for i, n in enumerate(names) if "metamer" in n]
        for frame in self.scene.frames():
            truth = getattr(frame, "labels", None)
            if truth is None or np.asarray(truth).dtype != np.uint8 or np.asarray(truth).ndim != 2:
                truth = np.zeros(frame.object_mask.shape, np.uint8)
                truth[np.asarray(frame.shadow_mask, bool)] = 50
                truth[np.asarray(frame.object_mask, bool)] = 255
            truth = np.asarray(truth)
            self.last_metamer = None
            if metamers and getattr(frame, "surface_labels", None) is not None:
                # objects whose colour IS a shadowed floor's: no pixel-colour test can tell them (metamerism)
                self.last_metamer = np.isin(frame.surface_labels, metamers) & (truth == 255)
            yield np.asarray(frame.image), truth


# ------------------------------------------------------------------------------------------ profiles
_PROFILES: dict = {}
_MEASURED: dict = {}
#: methods also run with the noise profile MEASURED by the real pipeline (flat fields -> calibrate_noise)
MEASURED_METHODS = ("noise_limited_131", "shadow_likelihood_fa")


def measured_noise(camera_name):
    """A NoiseProfile measured by the project's pipeline (``calibrate_noise``, unbiased estimator) from
    simulated flat fields of the camera: 12 levels x 32 frames, 160x120, plus dark frames."""
    if camera_name not in _MEASURED:
        from noise_shadow_ros.core.noise.calibrate import Level, calibrate_noise
        from noise_shadow_ros.core.profile_io import camera_identity
        from noise_shadow_ros.sim import camera_preset, flat_scene

        camera = camera_preset(camera_name)
        flats = flat_scene(camera, levels=12, frames=32, size=(160, 120), seed=5)
        _MEASURED[camera_name] = calibrate_noise(
            [Level(lv.frames, lv.exposure_s, f"lit {i}") for i, lv in enumerate(flats.levels)],
            [Level(lv.frames, lv.exposure_s, f"dark {i}") for i, lv in enumerate(flats.dark)],
            camera=camera_identity(camera_name, bit_depth=int(camera.bit_depth), demosaic="bilinear"),
            max_value=float(camera.max_value), demosaic="bilinear",
            sensor="cmos" if "cmos" in camera_name else "ccd").profile
    return _MEASURED[camera_name]


def profiles(camera_name, illumination, direct_to_ambient=None):
    """The camera's true noise profile and the illuminant profile calibrated from simulated chart frames of
    ``illumination`` (a pair or a :data:`SCENE_VARIANTS` name; ``direct_to_ambient`` overrides its ratio),
    cached."""
    key = (camera_name, illumination, direct_to_ambient)
    if key not in _PROFILES:
        from noise_shadow_ros.core.illuminant.profile import calibrate_illuminant
        from noise_shadow_ros.core.noise.profile import NoiseProfile
        from noise_shadow_ros.sim import camera_preset, chart_scene

        camera = camera_preset(camera_name)
        illumination, options = SCENE_VARIANTS.get(illumination, (illumination, {}))
        ratio = options.get("direct_to_ambient") if direct_to_ambient is None else direct_to_ambient
        chart = chart_scene(camera, illumination, frames=8, size=(640, 480), seed=7, direct_to_ambient=ratio)
        illuminant = calibrate_illuminant(chart.ambient, chart.lit, boxes=chart.panel_boxes, camera=camera_name,
                                          illumination=illumination, max_value=camera.max_value,
                                          black_level=chart.truth["offset_dn"])
        _PROFILES[key] = (NoiseProfile.from_camera_model(camera), illuminant)
    return _PROFILES[key]


# ------------------------------------------------------------------------------------------ peers
def peer(name):
    if name == "mog2":
        return cv2.createBackgroundSubtractorMOG2(detectShadows=True)
    return cv2.createBackgroundSubtractorKNN(detectShadows=True)


def peer_labels(mask):
    out = np.zeros(mask.shape, np.uint8)
    out[mask == 127] = 50
    out[mask == 255] = 255
    return out


def to_8bit_bgr(image, max_value):
    if max_value > 255:
        image = np.clip(np.rint(image.astype(np.float32) * (255.0 / max_value)), 0, 255).astype(np.uint8)
    return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)


# ------------------------------------------------------------------------------------------ runs
def score_scene(camera_name, illumination, seed, frames, size, methods=None, measured_methods=MEASURED_METHODS,
                peer_names=PEERS):
    """Summed confusions of ``methods`` (names in :data:`METHODS`, default all), ``measured_methods`` with the
    measured noise profile (as ``name@measured``) and the ``peer_names`` on one scene, with and without its
    metamer object: ``(source, totals, no_metamer)``."""
    noise, illuminant = profiles(camera_name, illumination)
    source, scene = make_scene(camera_name, illumination, frames, size, seed)
    background = scene.background()
    reference = background.astype(np.float64).mean(axis=0)
    max_value = float(noise.max_value)
    detectors = {}
    for name in METHODS if methods is None else methods:
        method, kwargs = METHODS[name]
        det = Detector(noise, illuminant, method=method, reference_frames=len(background), **kwargs)
        det.set_reference(reference)
        detectors[name] = det
    measured = measured_noise(camera_name) if measured_methods else None
    for name in measured_methods:
        method, kwargs = METHODS[name]
        det = Detector(measured, illuminant, method=method, reference_frames=len(background), **kwargs)
        det.set_reference(reference)
        detectors[name + "@measured"] = det
    peers = {}
    for name in peer_names:
        p = peer(name)
        for b in background:
            p.apply(to_8bit_bgr(b, max_value))
        peers[name] = p
    totals = {name: Confusion() for name in list(detectors) + list(peers)}
    no_metamer = {name: Confusion() for name in list(detectors) + list(peers)}
    for image, truth in scene.frames():
        metamer = getattr(scene, "last_metamer", None)
        truth_nm = truth.copy()
        if metamer is not None:
            truth_nm[metamer] = 170  # ignored
        outputs = {name: det.process(image).labels for name, det in detectors.items()}
        for name, p in peers.items():
            outputs[name] = peer_labels(p.apply(to_8bit_bgr(image, max_value), learningRate=0))
        for name, labels in outputs.items():
            totals[name] = totals[name] + confusion(labels, truth)
            no_metamer[name] = no_metamer[name] + confusion(labels, truth_nm)
    return source, totals, no_metamer


def speed(size, runs, rounds=5, camera_name="i400_ccd", illumination="indoor"):
    """Frames per second of each method at ``size``, single thread, interleaved frame by frame.

    Every method (ours: ``Detector.process`` on the camera's frame; MOG2 / KNN: ``apply`` on its 8-bit BGR
    conversion, made before timing, learning as they do in use) sees the same frames with objects; in each
    frame all methods run one after the other, in an order that rotates from frame to frame, so that the
    machine's load falls on all of them alike. ``rounds`` rounds of ``runs`` frames; per round, frames/s =
    frames / the summed per-frame times; reported: the median over rounds, and each method's ratio to MOG2
    as the median of the per-round ratios (``x_mog2``). One untimed call first (kernels loaded)."""
    noise, illuminant = profiles(camera_name, illumination)
    _, scene = make_scene(camera_name, illumination, 8, size, 11)
    background = scene.background()
    reference = background.astype(np.float64).mean(axis=0)
    images = [img for img, truth in scene.frames() if np.any(truth == 255)][:3]  # frames with objects
    timed = {
        "noise_limited_131": ("noise_limited", {"lines": "interpolated"}),
        "noise_limited_131_fa": METHODS["noise_limited_131_fa"],
        "shadow_likelihood": ("shadow_likelihood", {}),
        "shadow_likelihood_fa": METHODS["shadow_likelihood_fa"],
        "shadow_likelihood_nomix": METHODS["shadow_likelihood_nomix"],
        "fixed_threshold": METHODS["fixed_threshold"],
    }
    functions = {}
    changed = {}
    for name, (method, kwargs) in timed.items():
        det = Detector(noise, illuminant, method=method, reference_frames=len(background), **kwargs)
        det.set_reference(reference)
        functions[name] = (lambda k, d=det: d.process(images[k % len(images)]))
        changed[name] = det.process(images[0]).stats["changed_pixels"] / (size[0] * size[1])
    bgr = [to_8bit_bgr(i, noise.max_value) for i in images]
    for name in PEERS:
        p = peer(name)
        for b in background:
            p.apply(to_8bit_bgr(b, noise.max_value))
        functions[name] = (lambda k, p=p: p.apply(bgr[k % len(bgr)]))
        functions[name](0)
    names = list(functions)
    fps = {name: [] for name in names}
    for _ in range(rounds):
        spent = dict.fromkeys(names, 0.0)
        for k in range(runs):
            shift = k % len(names)
            for name in names[shift:] + names[:shift]:
                t = time.perf_counter()
                functions[name](k)
                spent[name] += time.perf_counter() - t
        for name in names:
            fps[name].append(runs / spent[name])
    out = {}
    for name in names:
        median_fps = statistics.median(fps[name])
        out[name] = {"fps": median_fps, "ms": 1e3 / median_fps, "changed_fraction": changed.get(name),
                     "x_mog2": statistics.median(f / m for f, m in zip(fps[name], fps["mog2"])),
                     "fps_rounds": fps[name]}
    return out


def lut_build_seconds(camera_name="i400_ccd", illumination="indoor"):
    noise, illuminant = profiles(camera_name, illumination)
    table = NoiseTable(noise, getattr(illuminant, "black_level", 0.0))
    times = []
    for _ in range(3):
        regions = build_noise_limited_regions(illuminant.interpolated, table, 2.0)
        times.append(regions.build_seconds)
    return min(times), regions.info


# ------------------------------------------------------------------------------------------ main
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--size", default="320x240", help="scene size for the accuracy runs")
    parser.add_argument("--cameras", nargs="+", default=["i400_ccd", "cmos"])
    parser.add_argument("--pairs", nargs="+", default=["indoor", "outdoor", "indoor_light", "indoor_offchart"],
                        help=f"illumination pairs, or the scene variants {sorted(SCENE_VARIANTS)}")
    parser.add_argument("--runs", type=int, default=15, help="timed frames per round for the fps figures")
    parser.add_argument("--rounds", type=int, default=5, help="rounds of --runs frames for the fps figures")
    parser.add_argument("--speed-only", action="store_true",
                        help="only the frames-per-second figures (no accuracy runs)")
    parser.add_argument("--quick", action="store_true", help="one seed, one camera, 2 frames, few timing runs")
    parser.add_argument("--figure", metavar="PNG", help="also write the regions / acceptance figure here")
    args = parser.parse_args(argv)
    if args.quick:
        args.seeds, args.frames, args.cameras, args.runs = args.seeds[:1], 2, args.cameras[:1], 5
    cv2.setNumThreads(1)
    if args.speed_only:
        args.pairs = []
    size = _parse_size(args.size)
    names = list(METHODS) + [n + "@measured" for n in MEASURED_METHODS] + list(PEERS)
    rows, per_pair = [], {}
    source = None
    for pair in args.pairs:
        pair_total = {n: Confusion() for n in names}
        pair_nm = {n: Confusion() for n in names}
        for camera in args.cameras:
            for seed in args.seeds:
                source, totals, no_metamer = score_scene(camera, pair, seed, args.frames, size)
                scene_id = f"{pair}/{camera}/seed{seed}"
                for n in names:
                    pair_total[n] = pair_total[n] + totals[n]
                    pair_nm[n] = pair_nm[n] + no_metamer[n]
                    rows.append({"scene": scene_id, "method": n, **{k: v for k, v in totals[n].scores().items() if k != "counts"},
                                 "object_excluding_metamers": no_metamer[n].object,
                                 "f_measure_excluding_metamers": no_metamer[n].f_measure})
        per_pair[pair] = {n: pair_total[n].scores() for n in names}
        for n in names:
            per_pair[pair][n]["object_excluding_metamers"] = pair_nm[n].object
            per_pair[pair][n]["f_measure_excluding_metamers"] = pair_nm[n].f_measure

    if per_pair:  # the accuracy runs (none with --speed-only)
        print(f"scenes: {source} shadows scenes, {size[0]}x{size[1]}, seeds {args.seeds}, cameras {args.cameras}, "
              f"{args.frames} frames each; true noise (@measured: measured noise profile), calibrated illuminant")
        header = (f"{'pair':15s} {'method':31s} {'object%':>8s} {'obj-mm%':>8s} {'shadow%':>8s} {'eta%':>7s} {'xi%':>7s} "
                  f"{'prec':>6s} {'recall':>6s} {'F':>6s} {'F-mm':>6s} {'FA%':>6s}")
        print(header)
        for pair, table in per_pair.items():
            for n in names:
                s = table[n]
                print(f"{pair:15s} {n:31s} {100 * s['object']:8.2f} {100 * s['object_excluding_metamers']:8.2f} "
                      f"{100 * s['shadow']:8.2f} {100 * s['eta']:7.2f} "
                      f"{100 * s['xi']:7.2f} {s['precision']:6.3f} {s['recall']:6.3f} {s['f_measure']:6.3f} "
                      f"{s['f_measure_excluding_metamers']:6.3f} {100 * s['false_alarm_rate']:6.2f}")
        print("(obj-mm, F-mm: scored without the metamer object, whose colour is the shadowed floor's by construction)")
        # per-scene F for "ahead of MOG2 and KNN on every scene"
        by_scene: dict = {}
        for r in rows:
            by_scene.setdefault(r["scene"], {})[r["method"]] = r
        print("\nper scene, F (F without the metamer):")
        for scene_id, s in by_scene.items():
            cells = [f"{n} {s[n]['f_measure']:.3f} ({s[n]['f_measure_excluding_metamers']:.3f})"
                     for n in ("shadow_likelihood_fa", "mog2", "knn") if n in s]
            print(f"  {scene_id:28s} " + "   ".join(cells))
    lut_s, lut_info = lut_build_seconds()
    print(f"\nnoise-limited look-up tables, 131 lines, k = 2: built in {lut_s:.3f} s ({lut_info})")
    speeds = {}
    loads = {}
    for label, sz in (("640x480", (640, 480)), ("1280x720", (1280, 720))):
        load_before = os.getloadavg()[0]
        speeds[label] = speed(sz, args.runs, args.rounds)
        loads[label] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
        print(f"\nframes per second at {label} (single thread, interleaved frame by frame, median of {args.rounds} "
              f"rounds of {args.runs} frames; load average {loads[label][0]:.1f}-{loads[label][1]:.1f} on "
              f"{os.cpu_count()} cores):")
        for n, v in speeds[label].items():
            extra = f"  changed {100 * v['changed_fraction']:.1f} %" if v["changed_fraction"] is not None else ""
            print(f"  {n:22s} {v['fps']:8.1f} fps  {v['ms']:7.2f} ms  {v['x_mog2']:5.2f}x MOG2{extra}")

    if args.figure:
        from noise_shadow_ros.core.detect.figures import comparison_figure

        comparison_figure(profiles("i400_ccd", "indoor")[0], args.figure)
        print(f"\nfigure written: {args.figure}")

    targets = {}
    ind = per_pair.get("indoor")
    if ind:
        targets["noise_limited_131_indoor_object>=93"] = ind["noise_limited_131"]["object"] >= 0.93
        targets["noise_limited_131_indoor_shadow>=87"] = ind["noise_limited_131"]["shadow"] >= 0.87
        targets["noise_limited_131_pf_indoor_95/95"] = (ind["noise_limited_131_pf"]["object"] >= 0.95
                                                        and ind["noise_limited_131_pf"]["shadow"] >= 0.95)
        targets["noise_limited_19_shadow_below_131"] = ind["noise_limited_19"]["shadow"] < ind["noise_limited_131"]["shadow"]
    light = per_pair.get("indoor_light")
    if light:  # the thesis's figures under light shadows; object % without the metamer (by construction lost)
        targets["noise_limited_131_indoor_light_object_excluding_metamers>=93"] = (
            light["noise_limited_131"]["object_excluding_metamers"] >= 0.93)
        targets["noise_limited_131_indoor_light_shadow>=87"] = light["noise_limited_131"]["shadow"] >= 0.87
        targets["noise_limited_131_pf_indoor_light_95/95_excluding_metamers"] = (
            light["noise_limited_131_pf"]["object_excluding_metamers"] >= 0.95
            and light["noise_limited_131_pf"]["shadow"] >= 0.95)
        targets["noise_limited_19_indoor_light_shadow_below_131"] = (
            light["noise_limited_19"]["shadow"] < light["noise_limited_131"]["shadow"])
    off = per_pair.get("indoor_offchart")
    if off:  # 5.6: interpolated lines matter where no surface is on the chart
        targets["noise_limited_19_indoor_offchart_shadow_below_131"] = (
            off["noise_limited_19"]["shadow"] < off["noise_limited_131"]["shadow"])
    if per_pair:
        named = [t for p, t in per_pair.items() if p not in SCENE_VARIANTS]  # "all pairs": the named pairs
        # "every scene": the named pairs' scenes (the issue's); the variants' are checked on a line of their own
        named_scenes = [s for scene_id, s in by_scene.items() if scene_id.split("/")[0] not in SCENE_VARIANTS]
        for variant in ("shadow_likelihood", "shadow_likelihood_fa"):
            targets[f"{variant}_object>=97_all_pairs"] = all(t[variant]["object"] >= 0.97 for t in named)
            targets[f"{variant}_shadow>=95_all_pairs"] = all(t[variant]["shadow"] >= 0.95 for t in named)
            targets[f"{variant}_F>=0.90_all_pairs"] = all(t[variant]["f_measure"] >= 0.90 for t in named)
            targets[f"{variant}_F_ahead_of_mog2_knn_every_scene"] = all(
                s[variant]["f_measure"] > max(s["mog2"]["f_measure"], s["knn"]["f_measure"]) for s in named_scenes)
            # the same without the metamer object (its colour is the shadowed floor's: no colour test separates it)
            targets[f"{variant}_object>=97_all_pairs_excluding_metamers"] = all(
                t[variant]["object_excluding_metamers"] >= 0.97 for t in named)
            targets[f"{variant}_F>=0.90_all_pairs_excluding_metamers"] = all(
                t[variant]["f_measure_excluding_metamers"] >= 0.90 for t in named)
            for suffix, scenes in (("", named_scenes), ("_and_variants", list(by_scene.values()))):
                if suffix and len(scenes) == len(named_scenes):
                    continue
                targets[f"{variant}_F_ahead_of_mog2_knn_every_scene{suffix}_excluding_metamers"] = all(
                    s[variant]["f_measure_excluding_metamers"] > max(s["mog2"]["f_measure_excluding_metamers"],
                                                                     s["knn"]["f_measure_excluding_metamers"])
                    for s in scenes)
    for label, sp in speeds.items():
        for variant in ("noise_limited_131", "shadow_likelihood", "noise_limited_131_fa", "shadow_likelihood_fa"):
            targets[f"{variant}_fps>=2x_mog2_{label}"] = sp[variant]["x_mog2"] >= 2.0
    targets["lut_131_lines<1s"] = lut_s < 1.0
    print("\ntargets:")
    for k, v in targets.items():
        print(f"  {'MET ' if v else 'MISS'} {k}")
    print("why the known misses miss (see the README's Limitations):\n"
          "  noise_limited_131_indoor_*: the thesis's noise at the reference's P_G is too small for shadows that keep "
          "a third of the light;\n    its figures match shadows that keep about two thirds or more "
          "(bench/bench_shadow_depth.py, bench/bench_noise_limited.py)\n"
          "  *_object>=97 / *_F>=0.90 with the metamer: one object per scene has the shadowed rug's colour by "
          "construction;\n    the *_excluding_metamers lines score without it\n"
          "  shadow_likelihood (2 sigma) F: 4.5 % of unchanged pixels flagged by chance; the _fa variant tests change "
          "at its own level")
    if args.json:
        print(json.dumps({"scene_source": source, "size": list(size), "seeds": args.seeds, "cameras": args.cameras,
                          "frames": args.frames, "per_pair": {p: {n: {k: v for k, v in s.items() if k != "counts"}
                                                                  for n, s in t.items()} for p, t in per_pair.items()},
                          "per_scene": rows, "speed": speeds, "speed_load_average": loads,
                          "lut_build_seconds": lut_s, "targets": targets,
                          "thesis": THESIS}, allow_nan=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
