#!/usr/bin/env python3
"""CDnet 2014 highway: our chart-free noise-limited detector against MOG2, KNN and the Cucchiara HSV test.

Scores over the sequence's labelled frames (temporalROI), CDnet convention: shadow (50) counts as background,
85 and 170 are ignored. For each method: precision, recall and F-measure of scene change, the share of true
shadow pixels reported as change, and frames per second -- over the FIRST half of the labelled frames (470..1084:
every choice of ours was made there), the SECOND half (1085..1700: reported only) and the whole. Contact sheets
of the worst frames (by errors and by shadow pixels reported as change) go to ``--pictures DIR`` (default
``bench_output/``): input, truth, ours scored, ours' labels, best peer scored.

    python bench/bench_cdnet.py [--sequence DIR] [--frames N] [--analysis] [--pictures DIR] [--json]
    python bench/bench_cdnet.py --choose [--grid NAME]     # the first-half choice grid (prints the choice)
    python bench/bench_cdnet.py --sensitivity [--stride K] [--only NAME,...]   # inherited parameters x 1/2, x 2
    python bench/bench_cdnet.py --set NAME=VALUE ...       # ours with one of those parameters set

``--analysis`` breaks the shadow pixels reported as change down by cause; ``--ablation`` adds "ours-thesis"
(the thesis's size filter only: no hole or hull filling, no umbra floor, no below-umbra test).

Calibration (ours) uses only the frames before the labelled range (CDnet's unscored warm-up): scene noise from
static pixels, the reference as their temporal median, shadow ratios from the shadows they show; it keeps learning
while it detects. MOG2 and KNN see the same warm-up and then every frame; Cucchiara is tested against the same
fixed temporal-median reference.

What the analysis found (``--analysis``, first half, the settings before this change: no below-umbra test, umbra
floor 0.02): 29,973 of 131,857 shadow pixels (22.7 %) were reported as change --
55 % by the change test with the shadow test failing *below the umbra* (``n`` clipped at 0: contact shadows
under the cars, linear green ratio I/B median 0.017 against a learned umbra of 0.02-0.03), 17 % off the line at
``n > 0`` (colour: penumbra, JPEG chroma), 26 % by the hull fill (the contact pixels joined the car's blob, whose
hull then swept the shadow strip in), 1.5 % by the enclosed-hole fill, none brighter than the background; no
early-sequence effect (thirds of the half: 23.5 %, 19.0 %, 26.4 %). True shadows here are deep in sRGB-linear
terms (green ratio 10/25/50/75/90 %: 0.015 0.029 0.157 0.484 0.885; encoded G median 42 on a road of 147), and
65 % of true object pixels have less than 0.6 of the road's green: grey cars' faces turned from a high sun are lit by the sky
alone, metamers of the road's shadow that no per-pixel test separates. A below-umbra test alone (contact shadow =
the umbra's colour at a lower level) cuts the share to 6 % but the recall to 0.65 (F 0.76): the hull of the sure
change no longer reaches the cars' lower faces. Hence the changes: the below-umbra pixels still delimit the
object's outline for the hull ("outline"), and of the shadow-like run the hull sweeps in along the learned
shadow direction (down, here), the end nearer the background than the object stays shadow ("side").

Measured (``python bench/bench_cdnet.py --analysis``, this machine, 2 shared cores), P / R / F / shadow->change,
before the sensitivity study's re-choice (background rate 0.02, noise window 8):

| frames | ours | MOG2 | KNN | Cucchiara |
|---|---|---|---|---|
| first half (chosen) | 0.927 0.758 0.834 13.2 % | 0.541 0.810 0.649 54.3 % | 0.824 0.811 0.817 53.3 % | 0.767 0.869 0.815 50.9 % |
| second half (reported) | 0.938 0.795 0.861 16.3 % | 0.843 0.751 0.794 67.7 % | 0.850 0.788 0.818 65.3 % | 0.769 0.877 0.819 64.4 % |
| whole | 0.933 0.779 0.849 15.2 % | 0.669 0.778 0.719 62.8 % | 0.838 0.798 0.818 60.9 % | 0.768 0.873 0.817 59.5 % |

fps: ours 16.5, MOG2 323, KNN 290, Cucchiara 211 (before the umbra change ours was 0.922 0.759 0.833 30.4 % at 17.6
fps on the whole). Both targets are met on each half. With the re-chosen background rate 0.01 and noise window 16
(``--sensitivity --stride 1 --only background_rate``, ours F / shadow->change; the peers are unchanged): first half
0.843 / 12.5 %, second half 0.860 / 16.0 %, whole 0.852 / 14.7 %. What is left (whole, ``--analysis``): 54,738 shadow pixels
reported as change, 64 % by the hull fill (shadow-like runs split by column at the nearer end: where the car's
dark face is longer than its shadow, part of the shadow goes with the car; stripes in the pictures), 22 % off the
line at n > 0, 14 % below the umbra yet not the umbra's colour; 92 % lie within 10 px of the object. Dark cars
remain reported as shadow (whole cars green in the labels): the metamerism no pixel test resolves.

How each parameter was chosen
- confidence 2 (shadow test), change_confidence 4 (change test), margin_sigma 3 (shadow candidates),
  ShadowDirection confidence 3: confidence levels (sigma), as the thesis's method has.
- occlusion "outline", shadow_side on, umbra floor ``min_ratio`` 0.03: by ``--choose`` on the first half
  (grid {off, outline, outline+side} x floor {none, 0.01, 0.02, 0.03, 0.05}; rule: smallest shadow share
  among the variants whose F is above all three peers' there). First half, shadow share / F: off+0.02 (the old
  default) 22.7 % / 0.822, outline+0.02 20.8 % / 0.831, outline+side+0.02 9.4 % / 0.811 (F below KNN's 0.817),
  outline+side+0.03 13.2 % / 0.834 (chosen), outline+side+0.05 15.9 % / 0.850, off+0.03 32.1 % / 0.852.
- transfer sRGB: the CDnet frames' stated encoding (not fitted). Size filter 9 px: the thesis's (5.7).
- The settings inherited from earlier sessions of issue #10 without a record of the data they were set on (the
  shadow model's chroma tolerances 0.12 + 0.25 |log g|, depth quantile 0.05, error floor 0.05, prior error 0.15,
  borrow 300, green-ratio window [0.01, 0.92], deep 0.7, grid 12 x 1.2, histogram bins 96, sample cap 20000,
  forgetting 0.01; the pipeline's hull minimum blob 30 px and enclosed-hole fill 5 %; the time constants: background
  rate, shadow-direction forgetting 0.01, noise window and its refresh every 8 windows) were each tried at about
  half and double (``--sensitivity``, table below), one at a time. A parameter *matters* when a target flips on
  either half or F there moves by more than 0.01. None of the shadow-model or post-filter settings matters: across
  all 32 of their variants F moves by at most 0.007 and the shadow share by at most 2.4 points (error floor 0.1,
  lower) on either half, and both targets hold on both halves in every one -- the result does not hinge on them, and
  they are kept. Two time constants matter: background rate 0.04 (was 0.02) costs 0.016 of first-half F (0.818, just
  above KNN's 0.817), and noise window 4 (was 8) adds 0.015 to second-half F with 23.4 % shadow ->change there (16.3
  % at 8). Both were re-chosen on the first half by the ``--choose`` rule among their three values. Background rate:
  0.01 (12.6 % / 0.842 against 13.2 % / 0.834 at 0.02), adopted. Noise window: the rule picks 16 (13.0 % / 0.835
  against 13.2 % / 0.834 at 8, a 0.2-point call), NOT adopted: the window is also the shortest calibration the
  pipeline accepts (``noise-shadow video --calibration 8``, its tests), and with 16 the CDnet slice test (48 warm-up
  frames: 3 windows, not 6) fell to F 0.808 below its bound; with rate 0.01 the window 16 would add 0.001 on the
  first half and lose 0.001 on the second (0.843 / 12.5 %, 0.860 / 16.0 %). The new defaults (rate 0.01, window 8):
  first half 0.842 / 12.6 %, second half 0.861 / 16.0 %, whole 0.853 / 14.8 % (before: 0.834 / 13.2 %, 0.861 / 16.3
  %, 0.849 / 15.2 %); second-half F did not move. Re-checked around the new defaults (last rows below): the rate no
  longer matters (0.005: +0.002 / +0.005 F, -0.4 / -0.3 points; the rule would take 0.005, 0.4 points less, but by
  the criterion above the rate no longer matters, so the search stops there); the window still does only through
  window 4's second half (F +0.017 with 23.4 % shadow->change), and the rule again prefers 16 by 0.1 point (not
  adopted, as above). Rate 0.02 there gives the old figures to the digit (the variant machinery's check: a copied,
  re-set pipeline scores as one built with those settings). Stride 4 (every 4th labelled frame processed, so every
  time constant spans 4 times the video) reads ours 0.839 / 11.2 % and 0.857 / 12.8 % with the old settings: the
  rows below compare variants at the same stride, not with the full-run figures.

Sensitivity (``python bench/bench_cdnet.py --sensitivity``: every 4th labelled frame, 308 frames, peers there:
best F 0.815 / 0.820 and half the best shadow share 24.5 % / 32.4 % on the first / second half; rows marked
"stride 1" from ``--sensitivity --stride 1 --only NAME``, all 1231 frames, peers 0.817 / 0.819 and 25.5 % / 32.2 %).
F / shadow->change / both targets hold, on the first half (where choices are made) and the second (reported):

| variant (settings before the re-choice) | first half | second half |
|---|---|---|
| current settings | 0.839 11.2 % yes | 0.857 12.8 % yes |
| chroma_tolerance 0.06 / 0.24 | 0.840 10.8 % yes / 0.838 11.9 % yes | 0.859 12.3 % yes / 0.853 13.8 % yes |
| chroma_tolerance_depth 0.125 / 0.5 | 0.840 10.8 % yes / 0.838 12.3 % yes | 0.860 12.0 % yes / 0.853 14.0 % yes |
| depth_quantile 0.025 / 0.1 | 0.838 11.2 % yes / 0.843 11.4 % yes | 0.857 12.8 % yes / 0.857 13.0 % yes |
| error_floor 0.025 / 0.1 | 0.841 11.9 % yes / 0.832 9.5 % yes | 0.857 13.3 % yes / 0.853 11.3 % yes |
| prior_error 0.075 / 0.3 | 0.840 11.4 % yes / 0.838 10.7 % yes | 0.856 13.0 % yes / 0.856 12.5 % yes |
| borrow 150 / 600 | 0.839 11.3 % yes / 0.838 11.1 % yes | 0.857 13.0 % yes / 0.856 12.7 % yes |
| darkest 0.005 / 0.02 | 0.839 11.1 % yes / 0.840 12.1 % yes | 0.857 12.9 % yes / 0.854 13.5 % yes |
| lightest 0.85 / 0.96 | 0.839 11.2 % yes / 0.839 11.2 % yes | 0.857 12.8 % yes / 0.857 12.8 % yes |
| deep 0.5 / 0.85 | 0.839 11.2 % yes / 0.840 10.5 % yes | 0.856 12.8 % yes / 0.858 12.6 % yes |
| grid 6 / 24 | 0.845 11.6 % yes / 0.840 11.5 % yes | 0.860 12.0 % yes / 0.855 13.1 % yes |
| extent 0.6 / 2.4 | 0.840 11.5 % yes / 0.845 11.6 % yes | 0.855 13.1 % yes / 0.860 12.0 % yes |
| histogram_bins 48 / 192 | 0.838 11.6 % yes / 0.839 11.2 % yes | 0.855 13.2 % yes / 0.857 12.9 % yes |
| forgetting 0.005 / 0.02 | 0.840 11.3 % yes / 0.838 11.1 % yes | 0.858 12.8 % yes / 0.856 12.8 % yes |
| max_samples 10000 / 40000 | 0.839 11.2 % yes / 0.839 11.2 % yes | 0.857 12.9 % yes / 0.857 12.9 % yes |
| hull_min_area 15 / 60 | 0.839 11.3 % yes / 0.838 11.2 % yes | 0.857 12.9 % yes / 0.856 12.8 % yes |
| enclosed_fraction 0.025 / 0.1 | 0.839 11.2 % yes / 0.839 11.2 % yes | 0.857 12.8 % yes / 0.857 12.8 % yes |
| direction_forgetting 0.005 / 0.02 | 0.839 11.2 % yes / 0.839 11.2 % yes | 0.857 12.8 % yes / 0.857 12.8 % yes |
| refresh_windows 4 / 16 | 0.836 10.7 % yes / 0.840 12.6 % yes | 0.856 12.5 % yes / 0.860 13.1 % yes |
| noise_window 4 / 16 | 0.859 14.7 % yes / 0.843 12.4 % yes | 0.874 13.7 % yes / 0.863 14.4 % yes |
| stride 1: current settings | 0.834 13.2 % yes | 0.861 16.3 % yes |
| stride 1: error_floor 0.025 / 0.1 | 0.837 13.6 % yes / 0.828 10.8 % yes | 0.861 16.8 % yes / 0.859 14.3 % yes |
| stride 1: grid 6 / 24 | 0.836 12.9 % yes / 0.833 13.1 % yes | 0.861 15.9 % yes / 0.859 16.7 % yes |
| stride 1: background_rate 0.01 / 0.04 | 0.842 12.6 % yes / **0.818** 14.2 % yes | 0.861 16.0 % yes / 0.857 17.5 % yes |
| stride 1: noise_window 4 / 16 | 0.835 14.1 % yes / 0.835 13.0 % yes | **0.876 23.4 %** yes / 0.857 15.9 % yes |
| stride 1, rate 0.01 and window 16 | 0.843 12.5 % yes | 0.860 16.0 % yes |
| stride 1, the new defaults (rate 0.01, window 8) | 0.842 12.6 % yes | 0.861 16.0 % yes |
| stride 1, new defaults: background_rate 0.005 / 0.02 | 0.844 12.2 % yes / 0.834 13.2 % yes | 0.866 15.7 % yes / 0.861 16.3 % yes |
| stride 1, new defaults: noise_window 4 / 16 | 0.844 13.5 % yes / 0.843 12.5 % yes | **0.878 23.4 %** yes / 0.860 16.0 % yes |

(grid 6 = extent 2.4 and grid 24 = extent 0.6 to the digit: the same bin width, the outer bins empty.
``lightest``, ``enclosed_fraction`` and the direction's forgetting change nothing to the digit; likely, not
checked: the 3-sigma darkening margin already rejects candidates lighter than ~0.85 of the road, no enclosed
hole lies between 2.5 and 10 % of the image, and the learned direction does not flip.)

The global gain (``--gain-estimate``, session of 2026-12-15): the pipeline's default became the lit mode
(:func:`~noise_shadow_ros.core.scene.background.lit_gain`; 10-15 % closer to the truth on ISTD's large shadow).
Here, where shadows are small, it changes little: first half 0.843 / 12.4 % (median: 0.842 / 12.6 %), second half
0.860 / 15.7 % (0.861 / 16.0 %), whole 0.852 / 14.5 % (0.853 / 14.8 %); by the rule above (first half only) the
lit mode is the choice. 39 fps.

Issue #17 round 3 (``bench_generalise.py`` docstring, finding 9): after the umbra histogram stopped piling
out-of-range values into its first bin (round 2) the learned umbra is 0.27-0.69 instead of 0.03, and highway's
deep cast shadows under the cars fall below it: ``--analysis`` then read 77,084 shadow pixels as change (21.3 %),
98.7 % of them swept by the fills, nearly all below-umbra pixels that ``occlusion="outline"`` makes part of the
outline, in the dark cars' columns that hold no sure change (so the shadow-side walk back met none). With the
side band (``VideoPipeline(side_band=16)``: the sure change behind a pixel looked for +-16 px across the axis)
and the edge-aware evidence windows, ``python bench/bench_cdnet.py --analysis`` reads: first half 0.855 /
13.7 %, second half 0.875 / 16.0 %, whole 0.866 / 15.1 % (P 0.938, R 0.805), 32 fps on 2 shared cores; of the
54,718 shadow pixels still reported as change, 98.2 % are swept by the fills (92 % within 10 px of the object),
1.7 % off the line; learned grey ratio 0.29 / 0.30 / 0.33.
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from noise_shadow_ros.core.scene.baselines import CucchiaraHSV  # noqa: E402
from noise_shadow_ros.core.scene.cdnet import GT_SHADOW, GT_MOTION, CDnetSequence, ChangeCounts, count_change  # noqa: E402
from noise_shadow_ros.core.scene.pipeline import VideoPipeline  # noqa: E402
from noise_shadow_ros.core.scene.scene_shadow import SceneShadowModel  # noqa: E402

DEFAULT_SEQUENCE = ROOT.parent / "shared" / "data" / "cdnet2014" / "highway"


def opencv_subtractor(kind: str):
    if kind == "MOG2":
        return cv2.createBackgroundSubtractorMOG2(detectShadows=True)
    return cv2.createBackgroundSubtractorKNN(detectShadows=True)


VARIANTS = {
    "ours": {},
    "ours-thesis": {"hull": False, "enclosed_fraction": 0.0, "occlusion": False, "shadow_side": False,
                    "shadow_options": {"min_ratio": None}},
}


def shadow_error_sources(details: dict, labels: np.ndarray, gt: np.ndarray, into: dict) -> None:
    """Add to ``into`` where the true shadow pixels (gt 50) that ``labels`` report as change come from: the
    change test with the shadow test failing below the umbra (``n`` clipped at 0) or off the line at ``n > 0``
    (colour), the enclosed-hole fill, the hull fill; their distance to the nearest true object pixel; and the
    green ratio ``I/B`` (linear) of shadow pixels found and missed."""
    shadow, final = gt == GT_SHADOW, labels == 255
    err = shadow & final
    test, size = details["change_test"], details["change_size"]
    n = details["n"]
    lin, ref = details["linear"], details["reference"]
    green = lin[..., 1] / np.maximum(ref[..., 1], 1e-3)
    dist = cv2.distanceTransform((gt != GT_MOTION).astype(np.uint8), cv2.DIST_L2, 3)
    parts = {
        "shadow_pixels": shadow,
        "as_change": err,
        "change_test_below_umbra": err & test & (n <= 0),
        "change_test_off_line": err & test & (n > 0),
        "hole_fill": err & ~test & size,
        "hull_fill": err & ~size,
        "within_5px_of_object": err & (dist <= 5),
        "5_to_10px": err & (dist > 5) & (dist <= 10),
        "beyond_10px": err & (dist > 10),
    }
    for k, m in parts.items():
        into[k] = into.get(k, 0) + int(np.count_nonzero(m))
    for k, m in (("green_ratio_kept", shadow & ~final), ("green_ratio_as_change", err)):
        into.setdefault(k, []).append(green[m][::4])


# pipeline settings that act after calibration (a variant differing only in these, and in the shadow model's
# options, is the calibrated base pipeline copied, its shadow model re-learned from the same warm-up frames:
# the same state as calibrating it from scratch, without repeating the scene noise estimate)
def _set_rate(pipe, value):
    pipe.background_rate = pipe.background.rate = float(value)


POST_CALIBRATION = {
    "occlusion": lambda p, v: setattr(p, "occlusion", v),
    "shadow_side": lambda p, v: setattr(p, "shadow_side", bool(v)),
    "hull": lambda p, v: setattr(p, "hull", v if v == "between" else bool(v)),
    "enclosed_fraction": lambda p, v: setattr(p, "enclosed_fraction", float(v)),
    "hull_min_area": lambda p, v: setattr(p, "hull_min_area", int(v)),
    "background_rate": _set_rate,
    "refresh_windows": lambda p, v: setattr(p, "refresh_windows", int(v)),
    "direction_forgetting": lambda p, v: setattr(p.shadow_direction, "forgetting", float(v)),
}


# of those, the ones VideoPipeline's constructor does not take (set on the built pipeline)
_SET_AFTER = {"refresh_windows", "direction_forgetting"}


def _make_pipeline(settings: dict) -> VideoPipeline:
    pipe = VideoPipeline(transfer="srgb", **{k: v for k, v in settings.items() if k not in _SET_AFTER})
    for key in _SET_AFTER & set(settings):
        POST_CALIBRATION[key](pipe, settings[key])
    return pipe


def build_pipelines(variants: dict, options: dict | None, warm_frames: list) -> tuple[dict, float]:
    """Calibrated pipelines, one per variant (``{name: extra options}``) on top of ``options``; returns them and
    the seconds the base calibration took."""
    options = dict(options or {})
    base = _make_pipeline(options)
    t0 = time.perf_counter()
    base.calibrate(warm_frames)
    calibration_seconds = time.perf_counter() - t0
    pipelines = {}
    for name, extra in variants.items():
        merged = _merge(options, extra)
        if not set(extra) <= set(POST_CALIBRATION) | {"shadow_options"}:
            pipelines[name] = _make_pipeline(merged)     # e.g. noise_window: calibrated from scratch
            pipelines[name].calibrate(warm_frames)
            continue
        pipe = copy.deepcopy(base)
        for key, value in extra.items():
            if key != "shadow_options":
                POST_CALIBRATION[key](pipe, value)
        if "shadow_options" in extra:
            pipe.shadow = SceneShadowModel(max_value=pipe.max_value, **merged["shadow_options"])
            for frame in warm_frames:   # as VideoPipeline.calibrate learns them
                pipe.shadow.update(pipe.linear(pipe.encoded(frame)), pipe.background.background, pipe.noise)
        pipelines[name] = pipe
    return pipelines, calibration_seconds


def run(sequence: CDnetSequence, max_frames: int | None = None, calibration: int | None = None, options=None,
        variants: dict | None = None, analysis: bool = False, stride: int = 1):
    labelled = sequence.labelled_indices()
    if max_frames:
        labelled = labelled[:max_frames]
    labelled = labelled[::max(1, int(stride))]
    warmup = sequence.unlabelled_indices()
    if calibration:
        warmup = warmup[-calibration:]
    variants = {"ours": {}} if variants is None else variants
    methods = list(variants) + ["MOG2", "KNN", "Cucchiara"]
    counts = {m: ChangeCounts() for m in methods}
    per_frame = {m: [] for m in methods}
    seconds = {m: 0.0 for m in methods}

    # --- ours: chart-free calibration on the warm-up frames
    warm_frames = [sequence.image(i) for i in warmup]
    pipelines, calibration_seconds = build_pipelines({"ours": {}, **variants}, options, warm_frames)
    pipelines = {name: pipelines[name] for name in variants}
    pipeline = pipelines.get("ours") or next(iter(pipelines.values()))
    pipeline.keep_details = analysis
    sources: dict = {}
    fixed_reference = np.round(pipeline.transfer.encode(pipeline.background.background, 255.0)).astype(np.uint8)
    cucchiara = CucchiaraHSV()
    cucchiara.set_reference(fixed_reference)
    peers = {k: opencv_subtractor(k) for k in ("MOG2", "KNN")}
    for frame in warm_frames:  # MOG2/KNN learn from the same warm-up (BGR, as OpenCV expects)
        for k, sub in peers.items():
            t = time.perf_counter()
            sub.apply(np.ascontiguousarray(frame[..., ::-1]))
            seconds[k] += 0.0 * (time.perf_counter() - t)  # warm-up not timed for anyone
    keep = {}
    for index in labelled:
        frame = sequence.image(index)
        gt = sequence.groundtruth(index)
        masks = {}
        for name, pipe in pipelines.items():
            t = time.perf_counter()
            labels = pipe.process(frame)
            seconds[name] += time.perf_counter() - t
            masks[name] = labels == 255
            if name == "ours":
                ours_labels = labels
            if analysis and name == "ours":
                shadow_error_sources(pipe.last_details, labels, gt, sources)
        for k, sub in peers.items():
            t = time.perf_counter()
            fg = sub.apply(np.ascontiguousarray(frame[..., ::-1]))
            seconds[k] += time.perf_counter() - t
            masks[k] = fg == 255  # 127 = shadow
        t = time.perf_counter()
        cl = cucchiara.classify(frame)
        seconds["Cucchiara"] += time.perf_counter() - t
        masks["Cucchiara"] = cl == 255
        for m in methods:
            c = count_change(masks[m], gt)
            counts[m] += c
            per_frame[m].append((index, c))
        keep[index] = (ours_labels, {k: masks[k] for k in ("MOG2", "KNN", "Cucchiara")})
    n = len(labelled)
    results = {
        m: {**counts[m].as_dict(), "fps": n / seconds[m] if seconds[m] > 0 else float("nan")} for m in methods
    }
    return results, per_frame, keep, pipeline, calibration_seconds, labelled, seconds, sources


def split_results(per_frame: dict, labelled: list, seconds: dict) -> dict:
    """Scores of each method over the first half of the labelled frames (where our own choices were made), the
    second half (reported, never looked at for a choice) and the whole."""
    half = labelled[len(labelled) // 2]
    out = {}
    for part, keep in (("first_half", lambda i: i < half), ("second_half", lambda i: i >= half),
                       ("whole", lambda i: True)):
        out[part] = {}
        for m, frames in per_frame.items():
            c = ChangeCounts()
            for i, counts in frames:
                if keep(i):
                    c += counts
            out[part][m] = c.as_dict()
        out[part]["frames"] = [i for i in labelled if keep(i)][:1] + [i for i in labelled if keep(i)][-1:]
    return out


def _colour(frame, gt, mask):
    out = np.zeros(frame.shape, np.uint8)
    positive = gt == GT_MOTION
    out[mask & positive] = (255, 255, 255)            # true change found
    out[mask & ~positive & (gt == 0)] = (255, 0, 0)   # false alarm
    out[mask & (gt == GT_SHADOW)] = (255, 160, 0)     # shadow called change
    out[~mask & positive] = (0, 120, 255)             # missed
    return out


def _labels_rgb(labels):
    out = np.zeros(labels.shape + (3,), np.uint8)
    out[labels == 50] = (0, 200, 0)
    out[labels == 170] = (120, 120, 120)
    out[labels == 255] = (255, 255, 255)
    return out


def contact_sheet(sequence, per_frame, keep, results, path: Path, rows: int = 4, by: str = "errors"):
    """The worst frames of ours, each row: input, truth, ours (scored), ours (labels), best peer (scored).

    ``by="errors"``: most false positives + false negatives; ``by="shadow"``: most true shadow pixels reported
    as change."""
    if by == "shadow":
        scored = [(c.shadow_as_change, i) for i, c in per_frame["ours"] if c.shadow_total > 0]
    else:
        scored = [(c.fp + c.fn, i) for i, c in per_frame["ours"] if c.tp + c.fn > 0]
    worst = [i for _, i in sorted(scored, reverse=True)[:rows]]
    peers = ("MOG2", "KNN", "Cucchiara")
    best_peer = max(peers, key=lambda k: np.nan_to_num(results[k]["f_measure"]))
    counts = dict(per_frame["ours"])
    tiles = []
    for index in worst:
        frame = sequence.image(index)
        gt = sequence.groundtruth(index)
        ours, peer_masks = keep[index]
        gt_rgb = np.repeat(gt[..., None], 3, axis=2)
        row = np.hstack([frame, gt_rgb, _colour(frame, gt, ours == 255), _labels_rgb(ours),
                         _colour(frame, gt, peer_masks[best_peer])])
        c = counts[index]
        cv2.putText(row, f"frame {index}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1)
        w = frame.shape[1]
        cv2.putText(row, f"ours: shadow->change {c.shadow_as_change}/{c.shadow_total} px", (2 * w + 4, 14),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 0), 1)
        cv2.putText(row, "ours: labels", (3 * w + 4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1)
        cv2.putText(row, best_peer, (4 * w + 4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1)
        tiles.append(row)
    if not tiles:
        return None
    sheet = np.vstack(tiles)
    legend = np.zeros((22, sheet.shape[1], 3), np.uint8)
    cv2.putText(legend, "white: change found  red: false alarm  orange: shadow called change  blue: missed   |   "
                "labels: white change, green shadow, grey unknown", (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                (255, 255, 255), 1)
    sheet = np.vstack([legend, sheet])
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), sheet[..., ::-1])
    return path


CHOICE_GRID = {
    f"{occ}{'+side' if side else ''} floor={floor}": {"occlusion": occ_value, "shadow_side": side,
                                                      "shadow_options": {"min_ratio": floor}}
    for occ, occ_value in (("off", False), ("outline", "outline"))
    for side in (False, True)
    for floor in (None, 0.01, 0.02, 0.03, 0.05)
    if not (occ == "off" and side)
}


def choose(sequence: CDnetSequence, options: dict, grid: dict | None = None) -> tuple[str, dict]:
    """Choose the pipeline's post-test settings on the FIRST half of the labelled frames only: among the
    ``grid`` variants whose F-measure there is above all three peers', the one with the smallest share of
    shadow pixels reported as change (ties: higher F). Returns the chosen name and every variant's scores."""
    grid = CHOICE_GRID if grid is None else grid
    labelled = sequence.labelled_indices()
    results, *_ = run(sequence, len(labelled) // 2, None, options, {"ours": {}, **grid})
    best_f = max(results[k]["f_measure"] for k in ("MOG2", "KNN", "Cucchiara"))
    eligible = [k for k in grid if results[k]["f_measure"] > best_f]
    pool = eligible or list(grid)
    chosen = min(pool, key=lambda k: (round(results[k]["shadow_as_change"], 3), -results[k]["f_measure"]))
    return chosen, results


# The inherited parameters (set by earlier sessions without a record of the data): each at about half and double
# its value, or the nearest values the model accepts. name: (where, current value, low, high); where "shadow" is
# a SceneShadowModel option, "pipeline" a VideoPipeline one.
SENSITIVITY = {
    "chroma_tolerance": ("shadow", 0.12, 0.06, 0.24),
    "chroma_tolerance_depth": ("shadow", 0.25, 0.125, 0.5),
    "depth_quantile": ("shadow", 0.05, 0.025, 0.1),
    "error_floor": ("shadow", 0.05, 0.025, 0.1),
    "prior_error": ("shadow", 0.15, 0.075, 0.3),
    "borrow": ("shadow", 300.0, 150.0, 600.0),
    "darkest": ("shadow", 0.01, 0.005, 0.02),
    "lightest": ("shadow", 0.92, 0.85, 0.96),      # 1 - lightest: the least darkening, 8 % -> 15 % / 4 %
    "deep": ("shadow", 0.7, 0.5, 0.85),            # must stay in (darkest, lightest]
    "grid": ("shadow", 12, 6, 24),
    "extent": ("shadow", 1.2, 0.6, 2.4),
    "histogram_bins": ("shadow", 96, 48, 192),
    "forgetting": ("shadow", 0.01, 0.005, 0.02),
    "hull_min_area": ("pipeline", 30, 15, 60),
    "enclosed_fraction": ("pipeline", 0.05, 0.025, 0.1),
    "max_samples": ("shadow", 20000, 10000, 40000),
    # time constants (frames of memory): background 100 (re-chosen: was 50), shadow direction 100, the scene
    # noise's window (8 frames) and its refresh (every 8 windows)
    "background_rate": ("pipeline", 0.01, 0.005, 0.02),
    "direction_forgetting": ("pipeline", 0.01, 0.005, 0.02),
    "noise_window": ("pipeline", 8, 4, 16),
    "refresh_windows": ("pipeline", 8, 4, 16),
}


def setting(name: str, value) -> dict:
    """The variant options that set one SENSITIVITY parameter to ``value``."""
    where, current, *_ = SENSITIVITY[name]
    value = type(current)(value)
    return {"shadow_options": {name: value}} if where == "shadow" else {name: value}


def _merge(*variants: dict) -> dict:
    out: dict = {}
    for v in variants:
        for k, x in v.items():
            out[k] = {**out.get(k, {}), **x} if k == "shadow_options" else x
    return out


def _half_scores(per_frame: dict, labelled: list, seconds: dict) -> dict:
    halves = split_results(per_frame, labelled, seconds)
    for part in halves.values():
        part.pop("frames", None)
    return halves


def sensitivity(sequence: CDnetSequence, options: dict, stride: int = 4, names: list | None = None,
                max_frames: int | None = None) -> dict:
    """Each SENSITIVITY parameter at its low and high value, one at a time, every ``stride``-th labelled frame:
    per variant the first- and second-half F and shadow share, the targets on each half, and per parameter
    whether it matters (a target flips on either half, or F moves by more than 0.01 there) and, if it does, the
    value chosen on the FIRST half only (the --choose rule: the smallest shadow share among the parameter's
    values whose F there is above all three peers'; ties: higher F)."""
    names = list(SENSITIVITY) if names is None else names
    variants = {"ours": {}}
    for name in names:
        _, current, low, high = SENSITIVITY[name]
        variants[f"{name}={low}"] = setting(name, low)
        variants[f"{name}={high}"] = setting(name, high)
    _, per_frame, _, _, _, labelled, seconds, _ = run(sequence, max_frames, None, options, variants, stride=stride)
    halves = _half_scores(per_frame, labelled, seconds)
    rows, params = {}, {}
    for v in variants:
        rows[v] = {}
        for part in ("first_half", "second_half", "whole"):
            t = _targets(halves[part], v)
            rows[v][part] = {"f_measure": halves[part][v]["f_measure"],
                             "shadow_as_change": halves[part][v]["shadow_as_change"],
                             "f_above_all_peers": t["f_above_all_peers"],
                             "shadow_at_most_half_best_peer": t["shadow_at_most_half_best_peer"]}
            rows[v][part]["targets_hold"] = t["f_above_all_peers"] and t["shadow_at_most_half_best_peer"]
    base = rows["ours"]
    for name in names:
        _, current, low, high = SENSITIVITY[name]
        keys = [f"{name}={low}", f"{name}={high}"]
        matters = any(_moved(rows[k], base) for k in keys)
        entry = {"current": current, "low": low, "high": high, "matters": bool(matters)}
        if matters:
            candidates = {current: "ours", low: keys[0], high: keys[1]}
            first = halves["first_half"]
            best_f = max(first[k]["f_measure"] for k in ("MOG2", "KNN", "Cucchiara"))
            eligible = [v for v, k in candidates.items() if first[k]["f_measure"] > best_f] or list(candidates)
            entry["chosen"] = min(eligible, key=lambda v: (round(first[candidates[v]]["shadow_as_change"], 3),
                                                           -first[candidates[v]]["f_measure"]))
        params[name] = entry
    peers = {part: {k: halves[part][k] for k in ("MOG2", "KNN", "Cucchiara")} for part in halves}
    return {"stride": stride, "frames": len(labelled), "variants": rows, "parameters": params, "peers": peers}


def _moved(row: dict, base: dict) -> bool:
    """A target flips on either half, or F there moves by more than 0.01."""
    return any(abs(row[h]["f_measure"] - base[h]["f_measure"]) > 0.01
               or row[h]["f_above_all_peers"] != base[h]["f_above_all_peers"]
               or row[h]["shadow_at_most_half_best_peer"] != base[h]["shadow_at_most_half_best_peer"]
               for h in ("first_half", "second_half"))


def print_sensitivity(result: dict) -> None:
    print(f"sensitivity: every {result['stride']}th labelled frame ({result['frames']} frames); F / shadow->change "
          f"on each half; 'both' = both targets hold on that half; * = F moved > 0.01 or a target flipped")
    for part in ("first_half", "second_half"):
        p = result["peers"][part]
        print(f"  peers {part.replace('_', ' ')}: best F {max(v['f_measure'] for v in p.values()):.3f}, "
              f"half the best shadow share {50 * min(v['shadow_as_change'] for v in p.values()):.1f} %")
    print(f"| {'variant':32s} | first half F | shadow | both | second half F | shadow | both |")
    print(f"|{'-' * 34}|---|---|---|---|---|---|")
    base = result["variants"]["ours"]
    for v, r in result["variants"].items():
        a, b = r["first_half"], r["second_half"]
        moved = v != "ours" and _moved(r, base)
        label = ("current settings" if v == "ours" else v) + (" *" if moved else "")
        print(f"| {label:32s} | {a['f_measure']:.3f} | {100 * a['shadow_as_change']:5.1f} % | "
              f"{'yes' if a['targets_hold'] else 'no'} | {b['f_measure']:.3f} | {100 * b['shadow_as_change']:5.1f} % | "
              f"{'yes' if b['targets_hold'] else 'no'} |")
    for name, e in result["parameters"].items():
        print(f"  {name:24s} {e['current']} (tried {e['low']}, {e['high']}): "
              + (f"matters; first-half choice {e['chosen']}" if e["matters"] else "does not matter"))


def _print_table(results: dict, fps: dict | None = None) -> None:
    print(f"{'method':16s} {'precision':>9s} {'recall':>7s} {'F':>7s} {'shadow->change':>15s} {'fps':>7s}")
    for m, r in results.items():
        if not isinstance(r, dict):
            continue
        f = (fps or {}).get(m, r.get("fps", float("nan")))
        print(f"{m:16s} {r['precision']:9.3f} {r['recall']:7.3f} {r['f_measure']:7.3f} "
              f"{100 * r['shadow_as_change']:14.1f}% {f:7.1f}")


def _targets(results: dict, ours: str = "ours") -> dict:
    peers = ("MOG2", "KNN", "Cucchiara")
    best_f = max(results[k]["f_measure"] for k in peers)
    best_shadow = min(results[k]["shadow_as_change"] for k in peers)
    return {
        "f_above_all_peers": bool(results[ours]["f_measure"] > best_f),
        "shadow_at_most_half_best_peer": bool(results[ours]["shadow_as_change"] <= 0.5 * best_shadow),
        "best_peer_f": best_f, "half_best_peer_shadow": 0.5 * best_shadow,
    }


def print_sources(sources: dict) -> dict:
    """The shadow-error breakdown (``--analysis``) as a table; returns it without the ratio samples."""
    total = max(sources.get("as_change", 0), 1)
    print(f"where the {sources.get('as_change', 0)} true shadow pixels reported as change come from "
          f"(of {sources.get('shadow_pixels', 0)}):")
    for k in ("change_test_below_umbra", "change_test_off_line", "hole_fill", "hull_fill",
              "within_5px_of_object", "5_to_10px", "beyond_10px"):
        print(f"  {k:26s} {sources.get(k, 0):9d} px {100 * sources.get(k, 0) / total:6.1f} %")
    out = {k: v for k, v in sources.items() if not isinstance(v, list)}
    for k, what in (("green_ratio_kept", "not reported"), ("green_ratio_as_change", "reported as change")):
        if sources.get(k):
            v = np.concatenate(sources[k])
            if v.size:
                q = np.quantile(v, [0.1, 0.25, 0.5, 0.75, 0.9])
                out[k + "_quantiles_10_25_50_75_90"] = q.round(4).tolist()
                print(f"  linear green ratio I/B of shadow pixels {what:18s}: "
                      + " ".join(f"{x:.3f}" for x in q) + "  (10/25/50/75/90 %)")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", type=Path, default=DEFAULT_SEQUENCE)
    parser.add_argument("--frames", type=int, default=None, help="score only the first N labelled frames")
    parser.add_argument("--stride", type=int, default=None,
                        help="process and score every K-th labelled frame only (default 1; 4 with --sensitivity)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="set one of the --sensitivity parameters for ours (repeatable)")
    parser.add_argument("--sensitivity", action="store_true",
                        help="each inherited parameter at about half and double its value, one at a time")
    parser.add_argument("--only", default=None,
                        help="with --sensitivity: comma-separated parameter names (default all)")
    parser.add_argument("--calibration", type=int, default=None, help="use only the last N warm-up frames")
    parser.add_argument("--confidence", type=float, default=2.0)
    parser.add_argument("--change-confidence", type=float, default=4.0)
    parser.add_argument("--occlusion", default=None, choices=["off", "on", "outline"],
                        help="the below-umbra (ambient occlusion) shadow test and how the hull uses it "
                             "(default: the pipeline's)")
    parser.add_argument("--gain-estimate", default=None, choices=["lit_mode", "median"],
                        help="the pipeline's global gain estimate (default: the pipeline's, lit_mode)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--no-sheet", action="store_true")
    parser.add_argument("--pictures", type=Path, default=None,
                        help="folder for the contact sheets of the worst frames (default bench_output/)")
    parser.add_argument("--analysis", action="store_true",
                        help="break the shadow pixels reported as change down by cause (ours)")
    parser.add_argument("--choose", action="store_true",
                        help="run the choice grid (occlusion / shadow side / umbra floor) on the first half only")
    parser.add_argument("--grid", default=None, help="with --choose: only the grid variants whose name contains this")
    parser.add_argument("--ablation", action="store_true",
                        help="also run 'ours-thesis': no hull/enclosed-hole filling, no floor under the umbra, "
                             "no below-umbra test")
    args = parser.parse_args(argv)
    if not (args.sequence / "input").is_dir():
        print(f"bench_cdnet: sequence not available: {args.sequence} (../shared/data is not beside this checkout)")
        if args.json:
            print(json.dumps({"skipped": True, "reason": f"{args.sequence} absent"}))
        return 0
    sequence = CDnetSequence(args.sequence)
    options = {"confidence": args.confidence, "change_confidence": args.change_confidence}
    if args.gain_estimate is not None:
        options["gain_estimate"] = args.gain_estimate
    for item in args.set:
        name, _, value = item.partition("=")
        if name not in SENSITIVITY or not value:
            raise SystemExit(f"bench_cdnet: --set {item!r}: expected NAME=VALUE with NAME one of {sorted(SENSITIVITY)}")
        options = _merge(options, setting(name, value))
    if args.sensitivity:
        names = None if args.only is None else [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = sorted(set(names or []) - set(SENSITIVITY))
        if unknown:
            raise SystemExit(f"bench_cdnet: --only: unknown parameters {unknown}; known: {sorted(SENSITIVITY)}")
        result = sensitivity(sequence, options, args.stride or 4, names, args.frames)
        print_sensitivity(result)
        if args.json:
            print(json.dumps({"sensitivity": result}))
        return 0
    if args.choose:
        grid = {k: v for k, v in CHOICE_GRID.items() if args.grid is None or args.grid in k}
        chosen, scores = choose(sequence, options, grid)
        print(f"choice on the first {len(sequence.labelled_indices()) // 2} labelled frames (the second half is "
              f"not looked at): {chosen}")
        _print_table(scores)
        if args.json:
            print(json.dumps({"chosen": chosen, "first_half": scores}))
        return 0
    if args.occlusion is not None:
        options["occlusion"] = {"off": False, "on": True, "outline": "outline"}[args.occlusion]
    variants = VARIANTS if args.ablation else {"ours": {}}
    results, per_frame, keep, pipeline, cal_s, labelled, seconds, sources = run(
        sequence, args.frames, args.calibration, options, variants, analysis=args.analysis, stride=args.stride or 1)
    print(f"CDnet {sequence.name}: {len(labelled)} labelled frames ({labelled[0]}..{labelled[-1]}), "
          f"calibration on {pipeline.stats.calibration_frames} warm-up frames in {cal_s:.1f} s; "
          f"classifier {pipeline.stats.detector}, occlusion {pipeline.occlusion!r}")
    halves = split_results(per_frame, labelled, seconds)
    fps = {m: r["fps"] for m, r in results.items()}
    for part in ("first_half", "second_half", "whole"):
        first, last = halves[part].pop("frames")
        print(f"-- {part.replace('_', ' ')}: frames {first}..{last}"
              + (" (choices were made here)" if part == "first_half" else
                 " (reported only)" if part == "second_half" else ""))
        _print_table(halves[part], fps)
        t = _targets(halves[part])
        print(f"   targets: F above all peers ({t['best_peer_f']:.3f}): {t['f_above_all_peers']}; shadow->change "
              f"at most half of best peer's ({100 * t['half_best_peer_shadow']:.1f}%): "
              f"{t['shadow_at_most_half_best_peer']}")
        halves[part]["targets"] = t
    targets = halves["whole"]["targets"]
    summary = pipeline.shadow.summary()
    noise = pipeline.encoded_noise
    sigma_mid = [float(noise.sigma_temporal(c, 128.0)) for c in range(3)]
    print(f"scene noise (encoded DN) at 128: R {sigma_mid[0]:.2f} G {sigma_mid[1]:.2f} B {sigma_mid[2]:.2f}; "
          f"learned shadow ratio (grey) {summary['ratio_grey']} (prior {summary['prior_ratio_grey']})")
    breakdown = print_sources(sources) if args.analysis else None
    sheets = []
    if not args.no_sheet:
        folder = args.pictures or (ROOT / "bench_output")
        for by in ("errors", "shadow"):
            sheet = contact_sheet(sequence, per_frame, keep, results, folder / f"cdnet_{sequence.name}_worst_{by}.png",
                                  by=by)
            if sheet:
                sheets.append(str(sheet))
                print(f"worst frames by {by}: {sheet}")
    if args.json:
        print(json.dumps({"sequence": sequence.name, "frames": len(labelled), "results": results, "targets": targets,
                          "halves": halves, "scene_noise_sigma_at_128": sigma_mid, "shadow_model": summary,
                          "shadow_error_sources": breakdown, "contact_sheets": sheets}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
