"""Diagnosis of the thesis's noise-limited method (5.1-5.6) on the simulator's ``shadows`` scenes (issue 9).

Which true-shadow pixels does ``noise_limited`` report as scene change, and why? Counts over every frame of
each scene, for the 19 chart lines and the 131 interpolated ones, split by shadow depth ``n`` (umbra
``n < 0.02``, penumbra), by surface (chart colour / off-chart), by the reference pixel's ``P_G``, and by
whether the nearest line (by its ``n = 1`` point, 5.6) is the surface's own chart line. Then the same
pixels decided by the exact union of 2-sigma ellipses (no look-up table) in four variants, to separate the
causes: the nearest line or the surface's TRUE line, with the noise at the reference's ``P_G`` (the thesis,
5.1-5.2) or at the shadowed intensity along the line. ``LUT`` vs ``exact nearest/ref`` checks the tables.

    source scripts/dev-env.sh && python bench/bench_noise_limited.py [--cameras i400_ccd cmos]
        [--seeds 0 1] [--frames 8] [--direct-to-ambient R] [--light-radius DEG] [--json]

Measured (i400_ccd + cmos, indoor, seeds 0 1, 8 frames, after the fixes of this issue; 62374 shadow pixels):
reported as change 28.2 % (19 lines) / 27.2 % (131); umbra 47.9 / 45.1 %; chart surfaces 26.9 / 26.8 %,
off-chart 31.3 / 28.3 %. Exact union, nearest line, noise at the reference's P_G: 28.4 / 27.4 % (the
tables agree with it on 99.3-99.4 % of pixels). With the surface's TRUE line instead: 27.5 % -- the line is
not the cause. With the noise at the shadowed intensity: 12.8 / 11.9 %, umbra 19.3 / 16.1 % -- the thesis's
approximation (noise at the reference's brighter P_G) is; what remains is near the 13.5 % that a 2-D
ellipse of 2-sigma semi-axes leaves out (its coverage is 86.5 %, not 95.45 %).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

try:
    import noise_shadow_ros  # noqa: F401
except ModuleNotFoundError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from noise_shadow_ros.core.detect import Detector

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_detection import profiles  # noqa: E402  (true noise, illuminant calibrated from chart frames)

DEPTHS = [("umbra n<0.02", 0.0, 0.02), ("n 0.02-0.3", 0.02, 0.3), ("n 0.3-0.6", 0.3, 0.6), ("n 0.6-0.9", 0.6, 0.9)]
GREENS = [0.0, 10.0, 30.0, 60.0, 120.0, 250.0, 1000.0, 4096.0]
VARIANTS = {"nearest/ref": ("nearest", "reference"), "true/ref": ("true", "reference"),
            "nearest/shadowed": ("nearest", "shadowed"), "true/shadowed": ("true", "shadowed")}


def exact_inside(table, ref, img, ambient, lit, k=2.0, noise_at="reference", samples=201):
    """The union of ``k``-sigma ellipses (5.1-5.2) along the line ``ambient``-``lit`` shifted to ``ref``'s
    band ratios, decided exactly (no table) per pixel, with the darker-than-reference test. ``noise_at``:
    ``"reference"`` (the thesis: P_G of the reference all along the line) or ``"shadowed"`` (the green the
    shadowed pixel would have at each n)."""
    n = np.linspace(0.0, 1.0, samples)
    rgb = ambient[:, None, :] + n[None, :, None] * (lit - ambient)[:, None, :]
    x, y = rgb[..., 0] / rgb[..., 1], rgb[..., 2] / rgb[..., 1]
    cx, cy = x - x[:, -1:], y - y[:, -1:]
    g = np.repeat(np.maximum(ref[:, 1:2], 0.5), samples, axis=1)
    if noise_at == "shadowed":
        g = g * rgb[..., 1] / rgb[:, -1:, 1]
    sx = x * np.sqrt(table.lookup_channel(0, x * g) / np.maximum(x * g, 1e-6) ** 2 + table.lookup_channel(1, g) / g ** 2)
    sy = y * np.sqrt(table.lookup_channel(2, y * g) / np.maximum(y * g, 1e-6) ** 2 + table.lookup_channel(1, g) / g ** 2)
    gi = np.maximum(img[:, 1], 0.25)
    qx = img[:, 0] / gi - ref[:, 0] / np.maximum(ref[:, 1], 0.5)
    qy = img[:, 2] / gi - ref[:, 2] / np.maximum(ref[:, 1], 0.5)
    d2 = ((qx[:, None] - cx) / (k * sx)) ** 2 + ((qy[:, None] - cy) / (k * sy)) ** 2
    return (d2.min(axis=1) <= 1.0) & (img.sum(axis=1) < ref.sum(axis=1))


def _chart_name(name: str) -> str:
    return name.split(":", 1)[-1].split(" (")[0].strip().lower()


def collect(camera, illumination, seeds, frames, size, scene_options, direct_to_ambient):
    from noise_shadow_ros.sim import shadows_scene

    noise, illuminant = profiles(camera, illumination, direct_to_ambient)
    out = {lines: [] for lines in ("chart", "interpolated")}
    for seed in seeds:
        scene = shadows_scene(camera, illumination, frames=frames, size=size, seed=seed,
                              direct_to_ambient=direct_to_ambient, **scene_options)
        names = scene.surface_names
        kinds = np.array([scene.truth["surfaces"][n]["kind"] for n in names])
        offset = np.asarray(scene.truth["offset_dn"], float)
        true_amb = np.array([np.asarray(scene.truth["surfaces"][n]["ambient_rgb"]) - offset for n in names])
        true_lit = np.array([np.asarray(scene.truth["surfaces"][n]["lit_rgb"]) - offset for n in names])
        reference = scene.background(16).astype(np.float64).mean(axis=0)
        detectors = {}
        for lines in out:
            det = Detector(noise, illuminant, method="noise_limited", lines=lines, reference_frames=16)
            det.set_reference(reference)
            detectors[lines] = det
        for frame in scene.frames():
            index = np.flatnonzero(frame.labels.reshape(-1) == 50)
            for lines, det in detectors.items():
                classifier, state = det.classifier(), det._state()
                line_set = classifier.lines
                line_names = [str(s).lower() for s in getattr(line_set, "names", [])]
                line = state["line"][index]
                surf = frame.surface_labels.reshape(-1)[index]
                own = np.array([bool(line_names) and line_names[l] == _chart_name(names[s])
                                or ("neutral" in names[s] and line_names[l].startswith(("white", "neutral")))
                                for l, s in zip(line, surf)])
                out[lines].append({
                    "n": frame.n_map.reshape(-1)[index], "kind": kinds[surf], "surface": surf,
                    "green": det.reference.reshape(-1, 3)[index, 1],
                    "label": det.process(frame.image).labels.reshape(-1)[index],
                    "own_line": own,
                    "ref": det.reference.reshape(-1, 3)[index],
                    "img": frame.image.reshape(-1, 3)[index].astype(np.float64) - det.black_level,
                    "line_ambient": np.asarray(line_set.ambient, float)[line],
                    "line_lit": np.asarray(line_set.lit, float)[line],
                    "true_ambient": true_amb[surf], "true_lit": true_lit[surf],
                    "table": det.noise_table,
                })
    return out


def _exact_per_record(record, which, noise_at):
    """Exact decision of the changed pixels of one record (one camera's noise table)."""
    changed = (record["label"] == 255) | (record["label"] == 50)
    idx = np.flatnonzero(changed)
    amb = record["line_ambient" if which == "nearest" else "true_ambient"][idx]
    lit = record["line_lit" if which == "nearest" else "true_lit"][idx]
    inside = np.zeros(changed.size, bool)
    inside[idx] = exact_inside(record["table"], record["ref"][idx], record["img"][idx], amb, lit, noise_at=noise_at)
    return inside


def analyse(records):
    cat = {k: np.concatenate([r[k] for r in records]) for k in records[0] if k != "table"}
    change = cat["label"] == 255
    changed = change | (cat["label"] == 50)
    result = {"shadow_pixels": int(change.size), "as_change": float(change.mean()), "breakdown": {}}
    b = result["breakdown"]
    for name, lo, hi in DEPTHS:
        m = (cat["n"] >= lo) & (cat["n"] < hi)
        b[name] = (int(m.sum()), float(change[m].mean()) if m.any() else float("nan"))
    for kind in ("chart", "off_chart"):
        m = cat["kind"] == kind
        b[f"surface {kind}"] = (int(m.sum()), float(change[m].mean()) if m.any() else float("nan"))
    for lo, hi in zip(GREENS[:-1], GREENS[1:]):
        m = (cat["green"] >= lo) & (cat["green"] < hi)
        if m.any():
            b[f"P_G {lo:g}-{hi:g}"] = (int(m.sum()), float(change[m].mean()))
    chart = cat["kind"] == "chart"
    for own, label in ((True, "chart surface, own line nearest"), (False, "chart surface, another line nearest")):
        m = chart & (cat["own_line"] == own)
        if m.any():
            b[label] = (int(m.sum()), float(change[m].mean()))
    # exact decisions on the changed pixels (the others are unchanged: correct whatever the classifier)
    idx = np.flatnonzero(changed)
    exact = {}
    for name, (which, noise_at) in VARIANTS.items():
        inside = np.concatenate([_exact_per_record(r, which, noise_at) for r in records])
        as_change = changed & ~inside
        umbra = cat["n"] < 0.02
        exact[name] = {"as_change": float(as_change.mean()), "umbra_as_change": float(as_change[umbra].mean()),
                       "agree_with_lut": float(np.mean(as_change[idx] == change[idx]))}
    result["exact"] = exact
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cameras", nargs="+", default=["i400_ccd", "cmos"])
    parser.add_argument("--illumination", default="indoor")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--size", default="320x240")
    parser.add_argument("--direct-to-ambient", type=float, default=None, help="override the pair's ratio")
    parser.add_argument("--light-radius", type=float, default=None, help="angular radius of the light (deg)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    options = {} if args.light_radius is None else {"light_radius_deg": args.light_radius}
    merged = {"chart": [], "interpolated": []}
    for camera in args.cameras:
        got = collect(camera, args.illumination, args.seeds, args.frames, (w, h), options, args.direct_to_ambient)
        for k in merged:
            merged[k] += got[k]
    results = {lines: analyse(records) for lines, records in merged.items()}
    print(f"noise_limited on shadows scenes: {args.illumination}, cameras {args.cameras}, seeds {args.seeds}, "
          f"{args.frames} frames, direct/ambient {args.direct_to_ambient or 'default'}")
    print("true-shadow pixels reported as scene change (%), by group [pixels]:")
    keys = list(results["chart"]["breakdown"])
    print(f"  {'group':38s} {'19 lines':>16s} {'131 lines':>16s}")
    print(f"  {'all':38s} {100 * results['chart']['as_change']:8.1f} [{results['chart']['shadow_pixels']:5d}]"
          f" {100 * results['interpolated']['as_change']:8.1f}")
    for key in keys:
        row = [results[l]["breakdown"].get(key, (0, float("nan"))) for l in ("chart", "interpolated")]
        print(f"  {key:38s} {100 * row[0][1]:8.1f} [{row[0][0]:5d}] {100 * row[1][1]:8.1f} [{row[1][0]:5d}]")
    print("exact union of 2-sigma ellipses (no table), line x noise evaluated at:")
    for name in VARIANTS:
        e = [results[l]["exact"][name] for l in ("chart", "interpolated")]
        print(f"  {name:18s} all {100 * e[0]['as_change']:5.1f} / {100 * e[1]['as_change']:5.1f}   umbra "
              f"{100 * e[0]['umbra_as_change']:5.1f} / {100 * e[1]['umbra_as_change']:5.1f}   agreement with the "
              f"tables {100 * e[0]['agree_with_lut']:5.1f} / {100 * e[1]['agree_with_lut']:5.1f} %  (19 / 131 lines)")
    if args.json:
        print(json.dumps({"settings": vars(args), "results": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
