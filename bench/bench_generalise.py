#!/usr/bin/env python3
"""Generalisation: chart-free detection (``noise-shadow video``) on video it was never tuned on.

What it runs
------------
32 simulated street videos (:func:`noise_shadow_ros.sim.street.random_street`, seeds 0..31, 160x120, 150 frames),
each with its own randomised light pair (sun and sky at elevations 5-70 degrees and turbidities 2-6, overcast
near-neutral diffuse light, LED + LED, LED + high-pressure sodium, sodium + metal halide, fluorescent + tungsten,
tungsten + fluorescent; direct / ambient 0.3-9), camera (the thesis's CCD or a 12-bit CMOS, noise x 0.5-4),
response curve (sRGB, gamma 1.8 / 2.2 / 2.4, a filmic S-curve), JPEG quality (60-95, or none), auto-exposure steps
(gain 0.8-1.2), off-chart ground surfaces with a grain, objects (people whose shadows start at their feet, cars
whose shadows lie beside and under them, small and large, 0.4-3.5 px/frame) and shadows (any direction, length
0.3-1.4 of the object's height, penumbra 0.3-4 px); plus CDnet highway and the ISTD triplet from
``../shared/data`` (each skipped with a message when absent). Every method sees the video as a new user's
``noise-shadow video FRAMES --transfer srgb`` would: sRGB assumed whatever the true response, nothing else told.

Protocol: frames 0..39 are the warm-up (ours calibrates there: scene noise, temporal-median reference, shadow
ratios; MOG2 and KNN learn from them; Cucchiara tests against ours' reference encoded back), frames 40..149 are
scored by the CDnet rules (:func:`~noise_shadow_ros.core.scene.cdnet.count_change`: shadow counts as background,
170 ignored). Per sequence and as the mean over sequences: F-measure of change and the share of true shadow
pixels reported as change (shadow->change), for ours, OpenCV MOG2 and KNN (``detectShadows=True``, defaults) and
the Cucchiara HSV test (:mod:`noise_shadow_ros.core.scene.baselines`).

The split and the rule (written before any result was looked at)
----------------------------------------------------------------
*Choose* half: the even seeds; *report* half: the odd seeds. Every setting of ours that differs from the
pipeline's defaults before this work is chosen on the choose half only, by this rule: among the candidate
variants (``--choose`` lists them), take the one that meets both per-sequence targets (F above the best peer's,
shadow->change below the lowest peer's) on the most choose-half sequences; ties go to the smaller mean
shadow->change there, then to the higher mean F. The report half is printed, never used to choose. CDnet highway
keeps its own split (bench_cdnet: first half chooses, second reports) and is checked, not chosen on here; ISTD
is one image pair, reported only.

    python bench/bench_generalise.py [--seeds 0-31] [--json] [--pictures DIR] [--no-real] [--cache DIR]
    python bench/bench_generalise.py --choose          # the choice grid on the choose half, and the choice

Rendered videos are cached (``--cache``, default ``bench_output/generalise_cache``; never committed).

Why the failing cases failed (before any change of the method)
-------------------------------------------------------------
From the contact sheets (``--pictures DIR``: each sequence's worst frames: input, truth, ours scored -- orange is
shadow reported as change --, ours' labels, the best peer scored) and the breakdown of the shadow pixels reported
as change by cause (as ``bench_cdnet.py --analysis``), on the choose half, with the former shadow model (outdoor
sun/sky prior, umbra = 5 % quantile of the candidates' green ratio, colour gate against the current model):
choose-half mean shadow->change 56.6 %, report half 38.5 % (peers 34-41 %), F above every peer on 28 of 32.

1. **The learned shadow has the prior's colour, not the scene's** (the change test fires, the shadow test fails
   at ``n > 0``: 36-99 % of the errors in 11 of 12 sequences analysed). The candidates that teach the model are
   gated by the model's own colour of darkening, which starts as the sun/sky prior's bluish shadow: under LED +
   sodium (seed 0: true umbra green 0.49, the shadow blue-shifted), fluorescent + tungsten or a neutral overcast
   sky, the scene's real shadows are rejected as "another colour" and never teach it (seed 0 learned
   R/G/B 0.19/0.14/0.12 against a shadow that keeps more red than blue; with the gate widened by hand its share
   fell from 69 % to 21 %). Whole shadows are orange in the sheets (seeds 2, 14, 16, 28).
2. **The umbra is taken from the darkest candidates**: the 5 % quantile of the green ratio is the objects' own
   dark parts (car windows and tyres, dark trousers) more than the umbra: on the overcast seed 14 the learned
   umbra was 0.11 where the true one is 0.67; shallow shadows then lie far along a line of the wrong colour.
3. **The hull takes the attached shadow**: a person's shadow starts at the feet and a car's lies under and
   beside it, so the change blob's convex hull covers part of it and every shadow-like pixel inside is made
   change (25-100 % of the errors in 9 of 12; the overcast seeds 6 and 14 lose their shadows only this way);
   the enclosed-hole fill adds 2-28 % (a shadow ringed by penumbra pixels the shadow test missed becomes a hole).
4. What is left once these are fixed (see the results): **late convergence** -- when the warm-up shows only
   shallow or partial shadows, the model's umbra stays there until deeper shadows have outweighed them (seed 28:
   frames 60-85, ``--convergence`` for the frames and shadow area needed); and the **response curve**: every
   sequence is linearised as sRGB whatever its true curve (gamma 1.8-2.4, filmic), which bends the line
   (4.13) so that penumbra pixels fall off it (seeds 8, 24: filmic and gamma 1.8).

Round 2: why the cases still failed with that model (before the round's changes)
---------------------------------------------------------------------------------
Measured on the choose half and on highway and ISTD, with pictures (``--pictures DIR``; e.g. seeds 16 and 18)
and per-pixel breakdowns of the shadow reported as change (change test fired; shadow test failed at ``n > 0``
"off the line", failed at ``n = 0`` "below the umbra", or passed and was swept into change by the fills):

5. **Highway's learned grey ratio 0.03 is the cars, by an artefact.** Over 400 labelled frames 781k of the
   model's candidate pixels lie on true objects (grey cars' faces lit by the sky alone, green ratio spread flat
   from 0.01 to 0.3) and 53k on true shadow. The umbra histogram (log green ratio, range 0.025-10 around the
   neutral prior's 0.5) clipped every candidate darker than its range into its first bin; that pile was the
   highest peak, and ``min_ratio`` clamped it to 0.03. Fixed (values beyond the range are not counted); highway
   then learns 0.1-0.6 (it wanders: among the cars' flat spread the road's shadows make no clear peak). The
   simulated videos are unaffected (identical choose-half figures).
6. **Off the line: a response curve other than the assumed sRGB** (17-61 % of the errors; largest on filmic and
   gamma 1.8/2.4 sequences: seeds 8, 16, 18, 22, 24). Mis-linearised, a surface's shadow ratio depends on its
   level, so one ratio per chromaticity misses a ground of several brightnesses (seed 18: the person's shadow
   is orange where it crosses the lighter patch; seed 16, sodium + filmic: the true umbra's green ratio spreads
   from 0.11 (10 %) to 0.31 (median)). The learned umbra itself is right: within 0.03 of the true umbra's 10 %
   quantile on 13 of 16. The line's error, though, was a fixed 5 % once learned.
7. **Swept by the hull** (43-99 % of the errors, ~55 % typical): a car's shadow under and beside it and a
   person's at the feet lie inside the blob's hull (seed 18's car). The texture evidence rarely speaks on the
   simulator's ground: 85-90 % of swept pixels have a window whose texture is below the noise (seeds 2, 6, 18;
   SNR median 0.5-0.9), and where it is textured (seed 28, SNR 3) the swept shadow pixels beside the object
   correlate poorly (median 0.38, 55 % read as "object"): the 7x7 window straddles the object or the penumbra.
   Learning only from candidates that show the background's texture (tried) fails for the same reason: choose
   half both targets 3 of 16, shadow->change 38.0 %; on highway F 0.884 but 25-33 % (it learned the trees'
   sway, 0.69).
8. **ISTD** (one pair): 96 % of its shadow reported as change is swept. The learned peak (green 0.46-0.49) is the
   shadow's typical depth (truth median 0.42), but this pair's shadow depth spreads (quartiles 0.34-0.47: its two
   shots went through different tone curves), so the deeper part is below the umbra; those pixels delimit the
   outline (``occlusion="outline"``) and the hull of the lit background's change (42 % of it: the pair is not one
   gain apart) sweeps the shadow in. The former 5 % quantile umbra sat below all of it (7 %). Taking the umbra
   at the deep edge of its peak (half height) cuts ISTD to 14 %, but the choose half did not pick it (both
   targets 6 vs 5 of 16 without the learned error, 9 vs 10 with it): not adopted.

What was changed, and the choice
--------------------------------
For 1 and 2 (``core/scene/scene_shadow.py``): a neutral prior, the umbra as the peak (a difference of Gaussians) of the
green-ratio histogram, the colour voted near it, the colour gate wide until the scene has voted. For 3
(``core/scene/attached.py``): texture evidence on the pixels the fills sweep in. ``--choose`` on the choose half
(mean F / mean shadow->change / sequences meeting both targets of 16):

| variant | F | shadow->change | both |
|---|---|---|---|
| former shadow model (hull only) | 0.766 | 56.6 % | 1 |
| scene model, hull only | 0.803 | 40.1 % | 5 |
| scene model, hull + cast evidence | 0.811 | 36.4 % | 5 |
| scene model, hull + scene-share evidence | 0.812 | 34.3 % | 5 |
| scene model, hull + object evidence (r 2 / 3 / 3 + forgetting 0.03) | 0.808 / 0.807 / 0.809 | 20.8 / 22.9 / 22.1 % | 8 |
| scene model, no hull | 0.814 | 19.7 % | 8 |
| scene model, no hull, no enclosed fill | 0.807 | 18.1 % | 8 |

The scene model wins in every combination and is the default. The rule picks "no hull, no enclosed fill" for the
post-filter; it was **not adopted** as the default: on CDnet highway (the one real video, its first half) it drops
F from 0.851 to 0.694 (every 4th frame), below all three peers, because highway's dark cars are metamers of the
road's shadow on a road with too little texture for evidence, and only the outline keeps them (the simulator's
objects are rarely such metamers: a limit of the simulator). The default is the rule's pick among the variants that
keep the hull (so that highway stays above its peers): hull + scene-share evidence (``attached_evidence="scene"``:
textured swept pixels by their evidence, flat ones as the scene's textured ones mostly are). The report run
scores both (``ours`` and ``ours-nohull``). This departure from the written rule was decided after seeing
highway; it is stated here so that it can be judged.

Round 2 changes (for 5 and 6, ``core/scene/scene_shadow.py``): the umbra histogram counts only values in its
range; the line's relative error adds, in quadrature, the spread the scene's own umbra shows (``learned_error``:
the RMS distance below the peak of the candidates within ``mode_window`` of it, and the colour's spread), so that
a scene whose shadows spread (an unknown response curve, compression) widens the test by what it shows. Choose
half (the older rows as above, for comparison):

| variant | F | shadow->change | both |
|---|---|---|---|
| scene model, hull + scene-share evidence (round 1's default) | 0.812 | 34.3 % | 5 |
| texture-gated learning (finding 7) | 0.800 | 38.0 % | 3 |
| umbra at the peak's deep edge, half / quarter height (finding 8) | 0.816 / 0.814 | 35.4 / 37.3 % | 6 / 5 |
| same, quarter height, no hull, no enclosed fill | 0.802 | 23.5 % | 8 |
| **learned error**, hull + scene-share evidence | **0.840** | 13.0 % | **10** |
| learned error, hull + object evidence (with / without enclosed fill) | 0.787 / 0.785 | 7.8 / 7.8 % | 9 / 9 |
| learned error, hull + scene-share evidence, no enclosed fill | 0.838 | 12.9 % | 10 |
| learned error, no hull, no enclosed fill | 0.768 | **5.1 %** | **10** |

The learned error is the default. On the post-filter the rule again picks no hull (both variants meet both
targets on 10; the tie goes to the smaller shadow->change) and the default again keeps the hull, for highway
(the same departure as in round 1, stated as before). Among the variants that keep the hull the rule's pick is
"no enclosed fill" by a tenth of a point (12.9 against 13.0 %, F 0.838 against 0.840; highway 0.835 / 18.4 % and
0.854 / 22.8 % on its halves against 0.838 / 18.6 % and 0.857 / 23.0 %): ``enclosed_fraction`` is the pipeline's
default, left as it is in this round and stated here. The histogram fix is not a setting: it changes nothing
on the simulated videos and is kept because counting values beyond a histogram's range into its end bins is
wrong, although on highway it costs shadow->change.

Report run (``python bench/bench_generalise.py --json``, 2 shared cores, 13 min): report half, ours 0.789 /
14.6 % (round 1: 0.811 / 32.0 %), both targets on 7 of 16 (F above every peer on 13, shadow below every peer on
9); without the hull 0.693 / 6.4 %, 7 of 16; MOG2 / KNN / Cucchiara 0.594 / 34.0 %, 0.621 / 36.1 %, 0.542 /
35.7 %. CDnet highway, whole: ours 0.850 / 21.3 % (round 1: 0.857 / 13.1 %), without the hull 0.594 / 0.3 %,
KNN 0.818 / 60.9 %. ISTD 114-5: 30.3 % of its shadow as change (round 1: 32.8 %).

Round 3: why highway's shadow figure rose, and attached shadows by evidence
----------------------------------------------------------------------------
9. **Highway: the deep cast shadow below the learned umbra delimits the outline** (``bench_cdnet.py --analysis``
   and a per-pixel breakdown before this round's changes: of the 77,084 true shadow pixels reported as change
   over the whole sequence, 98.7 % came from the fills, and at stride 4 95 % of them had passed the *below-umbra*
   test and 99.5 % lay outside the hull of the sure change alone, i.e. they were swept only because
   ``occlusion="outline"`` makes below-umbra pixels part of the outline). With the clipped histogram the learned
   umbra was 0.03, the depth of highway's cast shadows under the cars (those reported as change: green ratio
   median 0.029), so they lay on the line and not in the outline; with finding 5's fix the umbra is 0.27-0.69,
   the cast shadow falls below it, passes the below-umbra test (the umbra's colour, darker) and delimits the
   outline. The shadow-side split then rarely gives it back: the dark cars' columns are shadow-like from roof
   to bumper with no sure change in them (every other column in the pictures: the stripes), so the walk back
   along the learned direction meets no change and returns nothing for those columns.
10. **The texture evidence straddles** (finding 7, measured per swept pixel by its truth): on seed 18, of the
   swept pixels that are truly shadow 1150 read "object" and 301 "cast"; of those truly object, 1328 "object"
   and 165 "cast". A window restricted to the shadow-like pixels (the side of the boundary the pixel is on)
   reads 222 / 286 and 184 / 261: the straddling was most of the false "object" readings, but the simulator's
   ground is too weakly textured for the evidence to tell the two apart (85-90 % of swept pixels flat either
   way); what it changes is the scene's share (:class:`~noise_shadow_ros.core.scene.attached.SweptShare`),
   which on seed 18 rises from 0.15 to 0.56, so its flat swept pixels go back to the shadow.

What was tried (choose half, rows as in the tables above; every variant with the learned error):

| variant | F | shadow->change | both |
|---|---|---|---|
| round 2's default (hull + scene-share evidence) | 0.840 | 13.0 % | 10 |
| region evidence (pooled texture, else contact with the scene), contact 0.3 / 0.5 / 0.7 | 0.797 / 0.815 / 0.835 | 10.4 / 12.0 / 13.2 % | 9 / 10 / 10 |
| between fill instead of the hull (rows/columns), scene-share / no evidence / no enclosed fill | 0.798 / 0.798 / 0.796 | 6.7 / 7.3 / 6.7 % | 11 / 11 / 11 |
| edge-aware object / cast / region 0.5 evidence | 0.782 / 0.839 / 0.814 | 6.3 / 13.6 / 10.3 % | 10 / 11 / 11 |
| **edge-aware scene-share evidence** | **0.838** | 11.4 % | **12** |
| edge-aware scene-share, side band 3 / 6 / 10 / 16 px | 0.837 / 0.838 / 0.839 / 0.839 | 11.6 / 11.7 / 11.7 / 11.8 % | 12 / 12 / 12 / 12 |

The rule picks **edge-aware scene-share evidence** (12 of 16, against 10 for every earlier variant, the no-hull
one included): it keeps the hull, so the default is the rule's pick again and round 1-2's departure is resolved
-- the hull's sweep is now undone where the scene's own textured evidence says its swept pixels are mostly cast
shadow, and kept where it says they are mostly the objects' (highway's share: 0.08, measured with the plain
windows). The between fill (11 of 16, shadow->change 6.7 %) is not picked; on highway it would take F to 0.63
(stride 4: the dark cars' faces reach the road, so nothing bounds them). The side band (for finding 9)
does not matter on the choose half by bench_cdnet's criterion (no target flips, F within 0.002, shadow->change
within 0.4 points of the band-free variant, which the rule would take by those 0.4 points); a setting that does
not matter here was chosen on CDnet highway's first half by bench_cdnet's rule (the smallest shadow share with
F above every peer there): at stride 1, band 0 / 6 / 10 / 16 px give first-half F 0.838 / 0.847 / 0.851 /
0.856 with 18.9 / 14.8 / 14.0 / 13.6 %, and 24 / 32 px 0.858 / 0.861 with 14.0 / 14.5 %: 16 px. This tie-break was written after seeing both results (it is
stated so that it can be judged). Cost at 640x480 (2 shared cores, load 3-8, interleaved): the edge-aware
windows add 17-24 % to the evidence step on CDnet highway frames upscaled to 640x480 (16-25k swept pixels;
15.8 -> 19.6 ms and 30.8 -> 35.9 ms in two runs at that load: the masked sums over the swept pixels' boxes, the
means at the swept pixels only); the band 0.25 ms (0.87 -> 1.12 ms for the side step, 200 interleaved repeats:
one cv2.dilate on the candidates' box). The whole frame (``process``, same frames, the two configurations
alternately): paired differences of 0.0 / 3.1 / 5.8 ms (medians of 100 frames, three runs) on 61-120 ms frames.

Report run (``python bench/bench_generalise.py --json``, 2 shared cores at load 5-8, 337 s): report half, ours
0.794 / 14.6 % (round 2: 0.789 / 14.6 %), both targets on 7 of 16 (F above every peer on 14, shadow below every
peer on 9); choose half 0.839 / 11.8 %, 12 of 16. The choose half's gain (10 -> 12) did not carry over to the
report half: seed 15 (high sun, people: 47.8 % against 2.2 % without the hull) and seed 23 (sodium + filmic:
97 %, off the line, as every peer) dominate its mean. Without the hull 0.693 / 6.4 %, 7 of 16; MOG2 / KNN /
Cucchiara 0.594 / 34.0 %, 0.621 / 36.1 %, 0.542 / 35.7 %. CDnet highway (its own split): first half 0.855 /
13.7 %, second half 0.875 / 16.0 %, whole **0.866 / 15.1 %** (round 2: 0.850 / 21.3 %); without the hull 0.593 /
0.3 %; KNN 0.818 / 60.9 %. ISTD 114-5: 30.2 % of its shadow as change (round 2: 30.3 %).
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
sys.path.insert(0, str(ROOT / "bench"))

from noise_shadow_ros.core.scene.baselines import CucchiaraHSV  # noqa: E402
from noise_shadow_ros.core.scene.cdnet import ChangeCounts, count_change  # noqa: E402
from noise_shadow_ros.core.scene.pipeline import VideoPipeline  # noqa: E402

SIZE = (160, 120)
FRAMES = 150
WARMUP = 40
SEEDS = list(range(32))
PEERS = ("MOG2", "KNN", "Cucchiara")
DEFAULT_CACHE = ROOT / "bench_output" / "generalise_cache"
DATA = ROOT.parent / "shared" / "data"

def _former_prior() -> tuple[np.ndarray, np.ndarray]:
    """The former default prior: the simulator's outdoor sun/sky pair on the ColorChecker, handed to the model."""
    from noise_shadow_ros.sim import prior_surfaces

    ambient, lit, _ = prior_surfaces("outdoor")
    return ambient, lit


#: candidate variants of ours for ``--choose`` (pipeline options on top of the defaults)
CHOICE_GRID: dict[str, dict] = {
    "former shadow model": {"attached_evidence": False,
                            "shadow_options": {"prior": _former_prior(), "umbra": "quantile",
                                               "chroma_tolerance_unlearned": 0.0}},
    "scene model, hull only": {"attached_evidence": False},
    "scene model, hull + cast evidence": {"attached_evidence": "cast"},
    "scene model, hull + object evidence r2": {"attached_evidence": "object", "attached_radius": 2},
    "scene model, hull + object evidence r3": {"attached_evidence": "object", "attached_radius": 3},
    "scene model, hull + object evidence r3, forgetting 0.03": {"attached_evidence": "object",
                                                                "shadow_options": {"forgetting": 0.03}},
    "scene model, hull + scene-share evidence": {"attached_evidence": "scene"},
    "scene model, no hull": {"hull": False},
    "scene model, no hull, no enclosed fill": {"hull": False, "enclosed_fraction": 0.0},
    # the line's error from the spread the scene's umbra shows
    "learned error": {"shadow_options": {"learned_error": True}},
    "learned error, no hull, no enclosed fill": {"shadow_options": {"learned_error": True}, "hull": False,
                                                 "enclosed_fraction": 0.0},
    "learned error, hull + object evidence": {"shadow_options": {"learned_error": True},
                                              "attached_evidence": "object"},
    "learned error, hull + object evidence, no enclosed fill": {"shadow_options": {"learned_error": True},
                                                                "attached_evidence": "object",
                                                                "enclosed_fraction": 0.0},
    "learned error, hull, no enclosed fill": {"shadow_options": {"learned_error": True}, "enclosed_fraction": 0.0},
    # round 3: region-level evidence on the swept pixels (texture pooled over the region, else its contact with
    # the scene beyond the object)
    "region evidence, contact 0.3": {"attached_evidence": "region", "attached_contact": 0.3},
    "region evidence, contact 0.5": {"attached_evidence": "region", "attached_contact": 0.5},
    "region evidence, contact 0.7": {"attached_evidence": "region", "attached_contact": 0.7},
    # edge-aware windows: each over the shadow-like pixels only
    "edge-aware scene-share evidence": {"attached_evidence": "scene", "attached_edge_aware": True},
    "edge-aware object evidence": {"attached_evidence": "object", "attached_edge_aware": True},
    "edge-aware cast evidence": {"attached_evidence": "cast", "attached_edge_aware": True},
    "edge-aware region evidence, contact 0.5": {"attached_evidence": "region", "attached_contact": 0.5,
                                                "attached_edge_aware": True},
    # the outline along rows and columns instead of the convex hull (steps.between_fill)
    "between fill, scene-share evidence": {"hull": "between"},
    "between fill, no evidence": {"hull": "between", "attached_evidence": False},
    "between fill, no enclosed fill": {"hull": "between", "enclosed_fraction": 0.0},
    # edge-aware scene-share evidence, the object's sure change behind a pixel looked for in a band across the
    # shadow axis (side_band px)
    **{f"edge-aware scene-share, side band {b}": {"attached_edge_aware": True, "side_band": b}
       for b in (3, 6, 10, 16)},
}

# the entries before the learned error (its default since round 2) are scored as they were: without it
for _name, _options in CHOICE_GRID.items():
    if not _name.startswith(("learned error", "region", "edge-aware", "between")):
        _options["shadow_options"] = {"learned_error": False, **_options.get("shadow_options", {})}


#: what the report run scores: the defaults, and the choose half's pick by the rule where it was not adopted
REPORTED = {"ours": {}, "ours-nohull": {"hull": False, "enclosed_fraction": 0.0}}


def split_of(seed: int) -> str:
    return "choose" if seed % 2 == 0 else "report"


# -- videos ----------------------------------------------------------------------------------------------------
def load_video(seed: int, cache: Path) -> tuple[np.ndarray, np.ndarray, dict]:
    """(frames (T, H, W, 3) uint8, labels (T, H, W) uint8, settings) of sequence ``seed``, cached as .npz."""
    from noise_shadow_ros.sim.street import random_street

    path = cache / f"street_{seed:03d}_{SIZE[0]}x{SIZE[1]}_{FRAMES}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as z:
            return z["frames"], z["labels"], json.loads(str(z["settings"]))
    scene, settings = random_street(seed, size=SIZE, frames=FRAMES)
    frames, labels = zip(*(scene.frame(k) for k in range(FRAMES)))
    frames, labels = np.stack(frames), np.stack(labels)
    cache.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, frames=frames, labels=labels, settings=json.dumps(settings))
    tmp.replace(path)
    return frames, labels, settings


def describe(settings: dict) -> str:
    light = settings["light"]
    kind = light["kind"]
    if kind == "sun_sky":
        kind += f" el{light['elevation_deg']:.0f} T{light['turbidity']:.1f}"
    return (f"{kind} d/a {light['direct_to_ambient']:.1f}, {settings['camera']} x{settings['noise_scale']:.1f}, "
            f"{settings['response']}, jpeg {settings['jpeg_quality']}, {settings['objects']} "
            f"x{settings['n_objects']}, pen {settings['penumbra_px']:.1f}"
            + (", AE" if settings["exposure_steps"] else ""))


# -- methods ---------------------------------------------------------------------------------------------------
def opencv_subtractor(kind: str):
    if kind == "MOG2":
        return cv2.createBackgroundSubtractorMOG2(detectShadows=True)
    return cv2.createBackgroundSubtractorKNN(detectShadows=True)


def run_sequence(frames: np.ndarray, labels: np.ndarray, variants: dict, keep: bool = False) -> dict:
    """Every variant of ours and the three peers on one video: per method the CDnet counts over the scored
    frames (and, with ``keep``, per frame the counts and the masks, for pictures)."""
    warm = list(frames[:WARMUP])
    out: dict = {}
    per_frame: dict = {}
    masks_kept: dict = {}
    reference = None
    for name, options in variants.items():
        pipe = VideoPipeline(transfer="srgb", **options)
        pipe.calibrate(warm)
        if reference is None:
            reference = np.round(pipe.transfer.encode(pipe.background.background, 255.0)).astype(np.uint8)
        counts = ChangeCounts()
        rows = []
        for k in range(WARMUP, len(frames)):
            lab = pipe.process(frames[k])
            c = count_change(lab == 255, labels[k])
            counts += c
            if keep:
                rows.append((k, c))
                masks_kept.setdefault(name, {})[k] = lab
        out[name] = counts
        per_frame[name] = rows
    subtractors = {k: opencv_subtractor(k) for k in ("MOG2", "KNN")}
    for f in warm:
        for sub in subtractors.values():
            sub.apply(np.ascontiguousarray(f[..., ::-1]))
    cucchiara = CucchiaraHSV()
    cucchiara.set_reference(reference)
    counts = {k: ChangeCounts() for k in PEERS}
    rows = {k: [] for k in PEERS}
    for k in range(WARMUP, len(frames)):
        masks = {name: sub.apply(np.ascontiguousarray(frames[k][..., ::-1])) == 255
                 for name, sub in subtractors.items()}
        masks["Cucchiara"] = cucchiara.classify(frames[k]) == 255
        for name, m in masks.items():
            c = count_change(m, labels[k])
            counts[name] += c
            if keep:
                rows[name].append((k, c))
                masks_kept.setdefault(name, {})[k] = np.where(m, 255, 0).astype(np.uint8)
    out.update(counts)
    per_frame.update(rows)
    return {"counts": out, "per_frame": per_frame, "masks": masks_kept}


def _score(c: ChangeCounts) -> dict:
    d = c.as_dict()
    return {"f": d["f_measure"], "shadow_as_change": d["shadow_as_change"], "precision": d["precision"],
            "recall": d["recall"], "shadow_pixels": d["shadow_pixels"]}


def targets_met(row: dict, ours: str) -> dict:
    """Per-sequence targets: F above the best peer's, shadow->change below the lowest peer's."""
    best_f = max(np.nan_to_num(row[p]["f"], nan=0.0) for p in PEERS)
    low_s = min(np.nan_to_num(row[p]["shadow_as_change"], nan=1.0) for p in PEERS)
    f = np.nan_to_num(row[ours]["f"], nan=0.0)
    s = np.nan_to_num(row[ours]["shadow_as_change"], nan=0.0)
    return {"f_above_peers": bool(f > best_f), "shadow_below_peers": bool(s < low_s),
            "both": bool(f > best_f and s < low_s), "best_peer_f": best_f, "lowest_peer_shadow": low_s}


# -- pictures --------------------------------------------------------------------------------------------------
def _scored(frame, gt, mask):
    out = (frame // 3).astype(np.uint8)
    positive = gt == 255
    out[mask & positive] = (255, 255, 255)
    out[mask & (gt == 0)] = (255, 0, 0)
    out[mask & (gt == 50)] = (255, 160, 0)
    out[~mask & positive] = (0, 120, 255)
    return out


def _labels_rgb(labels):
    out = np.zeros(labels.shape + (3,), np.uint8)
    out[labels == 50] = (0, 200, 0)
    out[labels == 170] = (120, 120, 120)
    out[labels == 255] = (255, 255, 255)
    return out


def contact_sheet(frames, labels, result, row: dict, path: Path, title: str, ours: str = "ours", rows: int = 3):
    """The worst frames of ours (most shadow->change pixels plus errors), each row: input, truth, ours scored,
    ours' labels, the best peer scored (white found, red false alarm, orange shadow called change, blue missed)."""
    per = result["per_frame"][ours]
    worst = sorted(per, key=lambda kc: -(kc[1].shadow_as_change * 2 + kc[1].fp + kc[1].fn))[:rows]
    best_peer = max(PEERS, key=lambda p: np.nan_to_num(row[p]["f"], nan=0.0))
    tiles = []
    for k, c in sorted(worst):
        lab = result["masks"][ours][k]
        gt = labels[k]
        t = [frames[k], np.repeat(gt[..., None], 3, axis=2), _scored(frames[k], gt, lab == 255), _labels_rgb(lab),
             _scored(frames[k], gt, result["masks"][best_peer][k] == 255)]
        tile = np.hstack(t)
        cv2.putText(tile, f"{k}", (2, 10), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 0), 1)
        cv2.putText(tile, best_peer, (4 * frames.shape[2] + 2, 10), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 0), 1)
        tiles.append(tile)
    sheet = np.vstack(tiles)
    head = np.zeros((14, sheet.shape[1], 3), np.uint8)
    cv2.putText(head, title[:140], (2, 10), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (255, 255, 255), 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.vstack([head, sheet])[..., ::-1])
    return path


# -- the real sequences ----------------------------------------------------------------------------------------
def run_highway(stride: int) -> dict | None:
    seq_dir = DATA / "cdnet2014" / "highway"
    if not (seq_dir / "input").is_dir():
        print(f"CDnet highway skipped: {seq_dir} is absent", file=sys.stderr)
        return None
    import bench_cdnet
    from noise_shadow_ros.core.scene.cdnet import CDnetSequence

    results, per_frame, *_rest = bench_cdnet.run(CDnetSequence(seq_dir), stride=stride,
                                                 variants={"ours": {}, **{k: v for k, v in REPORTED.items()
                                                                           if k != "ours"}})
    labelled = _rest[3]
    halves = bench_cdnet.split_results(per_frame, labelled, _rest[4])
    pick = lambda d: {"f": d["f_measure"], "shadow_as_change": d["shadow_as_change"]}  # noqa: E731
    return {part: {m: pick(v) for m, v in halves[part].items() if m != "frames"} for part in halves} | {
        "stride": stride}


def run_istd() -> dict | None:
    import bench_istd

    paths = bench_istd.find_triplet()
    if paths is None:
        print(f"ISTD skipped: the triplet is absent from {bench_istd.DEFAULT_DATA}", file=sys.stderr)
        return None
    result = bench_istd.run_istd(paths)
    m = result["methods"]
    return {"ours": {"shadow_as_change": m["ours (learned)"]["shadow_as_change"],
                     "shadow_recall": m["ours (learned)"]["recall"]},
            "Cucchiara": {"shadow_as_change": m["Cucchiara"]["shadow_as_change"],
                          "shadow_recall": m["Cucchiara"]["recall"]}}


# -- convergence ---------------------------------------------------------------------------------------------------
class _ConstantNoise:
    """Temporal noise of ``sigma`` DN on every channel and value (``TemporalNoise``)."""

    def __init__(self, sigma: float):
        self.sigma = float(sigma)

    def sigma_temporal(self, channel, value):
        return np.full(np.shape(value), self.sigma)


CONVERGENCE_LIGHTS = {"sodium-lit (blue shadow)": (0.12, 0.25, 0.55), "sun and sky": (0.17, 0.22, 0.30),
                      "overcast (shallow, grey)": (0.65, 0.66, 0.68), "tungsten-lit": (0.45, 0.30, 0.18)}


def convergence(areas=(25, 100, 400, 1600), frames: int = 60, tolerance: float = 0.1, seed: int = 0) -> dict:
    """Frames the scene shadow model needs, from its neutral prior, until its ratio of the background colour is
    within ``tolerance`` (relative, every channel) of the truth and stays there: a 120x160 textured ground, one
    shadow of ``area`` px a frame (a 1.5 px penumbra) at a random place, and as many px of dark objects of random
    colours and depths (the distraction), camera noise 1.5 DN. None: not within ``frames``."""
    out = {}
    for light, truth in CONVERGENCE_LIGHTS.items():
        truth = np.asarray(truth)
        row = {}
        for area in areas:
            rng = np.random.default_rng([seed, area])
            from noise_shadow_ros.core.scene.scene_shadow import SceneShadowModel

            model = SceneShadowModel()
            grain = 1.0 + 0.05 * cv2.GaussianBlur(rng.standard_normal((120, 160)).astype(np.float32), (0, 0), 1.0)
            bg = (np.array([150.0, 140.0, 120.0], np.float32) * grain[..., None]).astype(np.float32)
            side = max(2, int(round(np.sqrt(area))))
            first_ok = None
            for k in range(frames):
                occ = np.zeros((120, 160), np.float32)
                y, x = rng.integers(0, 120 - side), rng.integers(0, 160 - side)
                occ[y:y + side, x:x + side] = 1.0
                occ = cv2.GaussianBlur(occ, (0, 0), 0.75)
                img = bg * (truth[None, None] + (1 - occ[..., None]) * (1 - truth[None, None]))
                y, x = rng.integers(0, 120 - side), rng.integers(0, 160 - side)
                img[y:y + side, x:x + side] = rng.uniform(5, 120, 3)          # a dark object
                img = (img + rng.normal(0, 1.5, img.shape)).astype(np.float32)
                model.update(img, bg, _ConstantNoise(1.5))
                ok = np.all(np.abs(model.shadow_ratio(bg[60, 80]) / truth - 1) < tolerance)
                first_ok = (k + 1 if first_ok is None else first_ok) if ok else None
            row[area] = first_ok
        out[light] = row
    return out


# -- the run ---------------------------------------------------------------------------------------------------
def evaluate(seeds, variants: dict, cache: Path, pictures: Path | None = None, ours: str = "ours",
             progress: bool = True) -> dict:
    rows = {}
    for seed in seeds:
        t0 = time.perf_counter()
        frames, labels, settings = load_video(seed, cache)
        result = run_sequence(frames, labels, variants, keep=pictures is not None)
        row = {name: _score(c) for name, c in result["counts"].items()}
        row["split"] = split_of(seed)
        row["settings"] = describe(settings)
        for name in variants:
            row[f"targets:{name}"] = targets_met(row, name)
        rows[seed] = row
        if pictures is not None:
            t = row[f"targets:{ours}"]
            title = (f"seed {seed} ({row['split']}) {row['settings']} | ours F {row[ours]['f']:.3f} "
                     f"s->c {row[ours]['shadow_as_change']:.1%} | peers best F {t['best_peer_f']:.3f} "
                     f"lowest s->c {t['lowest_peer_shadow']:.1%}")
            contact_sheet(frames, labels, result, row, pictures / f"street_{seed:03d}.png", title, ours)
        if progress:
            print(f"  seed {seed:2d} {row['split']:6s} " + "  ".join(
                f"{m} {row[m]['f']:.3f}/{row[m]['shadow_as_change']:.1%}" for m in [*variants, *PEERS])
                + f"  ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return rows


def summary(rows: dict, methods) -> dict:
    out = {}
    for part in ("choose", "report"):
        sel = [r for r in rows.values() if r["split"] == part]
        if not sel:
            continue
        out[part] = {m: {"mean_f": float(np.nanmean([r[m]["f"] for r in sel])),
                         "mean_shadow_as_change": float(np.nanmean([r[m]["shadow_as_change"] for r in sel]))}
                     for m in methods}
        for m in methods:
            if f"targets:{m}" in sel[0]:
                out[part][m]["sequences"] = len(sel)
                for key in ("f_above_peers", "shadow_below_peers", "both"):
                    out[part][m][key] = int(sum(r[f"targets:{m}"][key] for r in sel))
    return out


def choose(rows: dict, variants) -> str:
    """The rule of the docstring, on the choose half only."""
    sel = [r for r in rows.values() if r["split"] == "choose"]

    def key(name):
        both = sum(r[f"targets:{name}"]["both"] for r in sel)
        return (-both, float(np.nanmean([r[name]["shadow_as_change"] for r in sel])),
                -float(np.nanmean([r[name]["f"] for r in sel])))
    return min(variants, key=key)


def print_rows(rows: dict, methods) -> None:
    print("| seed | half | scene | " + " | ".join(f"{m} F / s->c" for m in methods) + " | targets |")
    print("|---|---|---|" + "---|" * (len(methods) + 1))
    for seed, r in rows.items():
        t = r["targets:" + methods[0]]
        flag = "yes" if t["both"] else ("F" if not t["f_above_peers"] else "") + (
            " s" if not t["shadow_below_peers"] else "")
        print(f"| {seed} | {r['split']} | {r['settings']} | " + " | ".join(
            f"{r[m]['f']:.3f} / {r[m]['shadow_as_change']:.1%}" for m in methods) + f" | {flag.strip()} |")


def parse_seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-31")
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    ap.add_argument("--pictures", type=Path, default=None, help="write contact sheets of worst frames here")
    ap.add_argument("--choose", action="store_true", help="run the choice grid on the choose half and choose")
    ap.add_argument("--only", default=None, help="with --choose: these grid entries only (separated by ;)")
    ap.add_argument("--no-real", action="store_true", help="skip CDnet highway and ISTD")
    ap.add_argument("--highway-stride", type=int, default=1)
    ap.add_argument("--convergence", action="store_true",
                    help="frames the shadow model needs from its neutral prior, by shadow area and light")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    t0 = time.perf_counter()
    if args.convergence:
        result = convergence()
        areas = list(next(iter(result.values())))
        print("| light (umbra ratio) | " + " | ".join(f"{a} px/frame" for a in areas) + " |")
        print("|---|" + "---|" * len(areas))
        for light, row in result.items():
            print(f"| {light} {CONVERGENCE_LIGHTS[light]} | " + " | ".join(
                "not in 60" if row[a] is None else f"{row[a]} frames" for a in areas) + " |")
        if args.json:
            print(json.dumps({"convergence": result}))
        return 0
    if args.choose:
        seeds = [s for s in seeds if split_of(s) == "choose"]
        grid = CHOICE_GRID if args.only is None else {k: CHOICE_GRID[k] for k in args.only.split(";")}
        rows = evaluate(seeds, grid, args.cache)
        chosen = choose(rows, grid)
        summ = summary(rows, list(grid))
        for name in grid:
            s = summ["choose"][name]
            print(f"{name:40s} both targets {s['both']}/{s['sequences']}  mean F {s['mean_f']:.3f}  "
                  f"mean s->c {s['mean_shadow_as_change']:.1%}")
        print(f"chosen: {chosen}")
        if args.json:
            print(json.dumps({"choose": summ["choose"], "chosen": chosen}))
        return 0
    rows = evaluate(seeds, REPORTED, args.cache, args.pictures)
    methods = [*REPORTED, *PEERS]
    print_rows(rows, methods)
    summ = summary(rows, methods)
    for part, s in summ.items():
        for name in REPORTED:
            o = s[name]
            print(f"{part} half ({o['sequences']} sequences): {name} meets both targets on {o['both']} "
                  f"(F above peers {o['f_above_peers']}, shadow below peers {o['shadow_below_peers']})")
        print(f"{part} half means F / s->c: "
              + ", ".join(f"{m} {s[m]['mean_f']:.3f} / {s[m]['mean_shadow_as_change']:.1%}" for m in methods))
    out = {"sequences": {str(k): v for k, v in rows.items()}, "summary": summ}
    if not args.no_real:
        hw = run_highway(args.highway_stride)
        if hw is not None:
            for part in ("first_half", "second_half", "whole"):
                w = hw[part]
                print(f"CDnet highway ({part}, F / s->c): " + ", ".join(
                    f"{m} {w[m]['f']:.3f} / {w[m]['shadow_as_change']:.1%}" for m in methods))
            out["highway"] = hw
        istd = run_istd()
        if istd is not None:
            print("ISTD 114-5 (shadow->change / shadow recall): " + ", ".join(
                f"{m} {v['shadow_as_change']:.1%} / {v['shadow_recall']:.3f}" for m, v in istd.items()))
            out["istd"] = istd
    out["seconds"] = time.perf_counter() - t0
    print(f"{out['seconds']:.0f} s", file=sys.stderr)
    if args.json:
        print(json.dumps(out, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
