"""How deep were the thesis's shadows? noise_limited's figures against the depth of the simulated shadows (issue 9).

The thesis reports noise_limited at 93.2 % object / 87.1 % shadow with 131 lines, 77.7 % shadow with 19, and
95.2 % / 95.6 % after the 5.7 post-filter (tables 5.1-5.3), on its own scenes, whose shadow depth it does
not state. noise_limited evaluates the noise at the REFERENCE pixel's P_G all along the shadow line
(5.1-5.2, SPEC section 3), so the deeper the shadow, the more its noise is underestimated and the more
shadow pixels fall outside the region (``bench/bench_noise_limited.py`` shows that this approximation is the
cause). This bench sweeps the indoor pair's direct / ambient ratio (the umbra keeps ``1 / (1 + ratio)`` of
the full light) and prints, at each depth, what the thesis's tables measure -- and one more figure that
tells the two kinds of miss apart:

* ``speckle``: the share of the missed shadow pixels that the post-filter recovers, ``(pf - raw) / (1 - raw)``.
  Misses that are noise at the edge of a correct region are isolated pixels, and the post-filter removes
  them; misses that come from a region that is too small for the shadow (deep shadow, noise underestimated)
  are whole areas of umbra, which it cannot remove. The thesis's post-filter recovered (95.61 - 87.13) /
  (100 - 87.13) = 66 % of its misses.

Object % is given without the metamer object (its lit colour is the shadowed rug's by construction; no pixel
test can separate it), as ``obj-mm``. ``shadow_likelihood`` (noise at the shadowed intensity) is shown for
comparison at each depth.

    source scripts/dev-env.sh && python bench/bench_shadow_depth.py [--ratios 0.35 0.5 1 2 4]
        [--floor mixed|off_chart] [--light-radius 5] [--figure PNG] [--cameras i400_ccd cmos] [--seeds 0 1] [--frames 4] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
try:
    import noise_shadow_ros  # noqa: F401
except ModuleNotFoundError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bench_detection as bd  # noqa: E402  (the detection bench's scenes, profiles and methods)
from noise_shadow_ros.core.evaluate import Confusion  # noqa: E402

THESIS = {"noise_limited_19": 0.7765, "noise_limited_131": 0.8713, "noise_limited_131_pf": 0.9561,
          "object_131": 0.9322, "object_131_pf": 0.9517}
METHODS = ("noise_limited_19", "noise_limited_131", "noise_limited_131_pf", "shadow_likelihood")


def speckle_share(raw: float, filtered: float) -> float:
    """Share of the shadow pixels missed before the post-filter that it recovers: ``(pf - raw) / (1 - raw)``."""
    return float("nan") if raw >= 1.0 else (filtered - raw) / (1.0 - raw)


def run_depth(ratio, light_radius, cameras, seeds, frames, size, floor="mixed"):
    """Summed confusions per method (with and without the metamer) at one direct / ambient ratio."""
    name = f"indoor@{ratio:g}/{light_radius:g}/{floor}"
    bd.SCENE_VARIANTS[name] = ("indoor", {"direct_to_ambient": float(ratio), "light_radius_deg": float(light_radius),
                                          "floor": floor})
    totals = {m: Confusion() for m in METHODS}
    no_metamer = {m: Confusion() for m in METHODS}
    for camera in cameras:
        for seed in seeds:
            _, scene_totals, scene_no_metamer = bd.score_scene(camera, name, seed, frames, size, methods=METHODS,
                                                               measured_methods=(), peer_names=())
            for m in METHODS:
                totals[m] = totals[m] + scene_totals[m]
                no_metamer[m] = no_metamer[m] + scene_no_metamer[m]
    return totals, no_metamer


def depth_figure(rows, path, floor="mixed", light_radius=5.0):
    """Shadow % against the share of the full light the umbra keeps, one line a method, the thesis's figures as
    dashed levels (their depth is not stated); written atomically as PNG."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from noise_shadow_ros.core.profile_io import atomic_write_bytes

    kept = [100 * r["ambient_share"] for r in rows]
    fig, ax = plt.subplots(figsize=(7.0, 4.4))
    styles = {"noise_limited_19": ("noise_limited, 19 lines", "tab:orange"),
              "noise_limited_131": ("noise_limited, 131 lines", "tab:red"),
              "noise_limited_131_pf": ("noise_limited, 131 + post-filter", "tab:purple"),
              "shadow_likelihood": ("shadow_likelihood (ours)", "tab:green")}
    for m, (label, colour) in styles.items():
        ax.plot(kept, [100 * r[m]["shadow"] for r in rows], "o-", color=colour, label=label)
    for key, colour, text in (("noise_limited_19", "tab:orange", "thesis, 19"), ("noise_limited_131", "tab:red",
                              "thesis, 131"), ("noise_limited_131_pf", "tab:purple", "thesis, 131 + filter")):
        ax.axhline(100 * THESIS[key], color=colour, ls="--", lw=0.8)
        ax.text(min(kept), 100 * THESIS[key] + 0.4, text, color=colour, fontsize=7)
    ax.axvline(100 / 3, color="grey", ls=":", lw=0.8)
    ax.text(100 / 3 + 0.5, ax.get_ylim()[0] + 1, "default indoor pair", color="grey", fontsize=7, rotation=90)
    ax.set_xlabel("light kept in the umbra (% of ambient + direct)")
    ax.set_ylabel("true shadow pixels not called change (%)")
    ax.set_title(f"Shadow % against shadow depth (indoor lamps, {floor} floor, {light_radius:g} deg lamp)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ratios", type=float, nargs="+", default=[0.25, 0.35, 0.5, 0.75, 1.0, 1.5, 2.0, 4.0],
                        help="direct / ambient illuminance ratios (the indoor pair's default is 2)")
    parser.add_argument("--light-radius", type=float, default=5.0, help="angular radius of the lamp (deg)")
    parser.add_argument("--floor", choices=("mixed", "off_chart"), default="mixed",
                        help="the scene's floor: chart and other surfaces, or none on the chart (as the thesis's "
                             "photographs and cloth)")
    parser.add_argument("--cameras", nargs="+", default=["i400_ccd", "cmos"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--size", default="320x240")
    parser.add_argument("--figure", metavar="PNG", help="also draw shadow %% against depth into this PNG")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    size = bd._parse_size(args.size)
    started = time.perf_counter()
    rows = []
    for ratio in args.ratios:
        totals, no_metamer = run_depth(ratio, args.light_radius, args.cameras, args.seeds, args.frames, size,
                                       args.floor)
        row = {"direct_to_ambient": ratio, "ambient_share": 1.0 / (1.0 + ratio)}
        for m in METHODS:
            row[m] = {"object_excluding_metamers": no_metamer[m].object, "object": totals[m].object,
                      "shadow": totals[m].shadow}
        row["speckle"] = speckle_share(row["noise_limited_131"]["shadow"], row["noise_limited_131_pf"]["shadow"])
        rows.append(row)
    elapsed = time.perf_counter() - started
    if args.figure:
        depth_figure(rows, args.figure, args.floor, args.light_radius)
    if args.json:
        print(json.dumps({"rows": rows, "thesis": THESIS, "light_radius_deg": args.light_radius, "floor": args.floor,
                          "cameras": args.cameras, "seeds": args.seeds, "frames": args.frames, "size": args.size,
                          "seconds": elapsed}))
        return 0
    print(f"indoor pair (FL2 ambient + A halogen), {args.floor} floor, lamp radius {args.light_radius:g} deg, {args.size}, cameras "
          f"{args.cameras}, seeds {args.seeds}, {args.frames} frames each; true noise, calibrated illuminant")
    print("cells: object % without the metamer / shadow %   (speckle: share of the 131-line misses the "
          "post-filter recovers)")
    print(f"{'direct/amb':>10s} {'umbra keeps':>11s} {'nl 19':>13s} {'nl 131':>13s} {'nl 131 + pf':>13s} "
          f"{'speckle':>8s} {'shadow_likelihood':>18s}")
    for r in rows:
        cells = [f"{100 * r[m]['object_excluding_metamers']:5.1f} / {100 * r[m]['shadow']:5.1f}" for m in METHODS]
        print(f"{r['direct_to_ambient']:10.2f} {100 * r['ambient_share']:10.0f}% {cells[0]:>13s} {cells[1]:>13s} "
              f"{cells[2]:>13s} {100 * r['speckle']:7.0f}% {cells[3]:>18s}")
    t = THESIS
    print(f"{'thesis':>10s} {'?':>11s} {'93.2 / ' + format(100 * t['noise_limited_19'], '.1f'):>13s} "
          f"{format(100 * t['object_131'], '.1f') + ' / ' + format(100 * t['noise_limited_131'], '.1f'):>13s} "
          f"{format(100 * t['object_131_pf'], '.1f') + ' / ' + format(100 * t['noise_limited_131_pf'], '.1f'):>13s} "
          f"{100 * speckle_share(t['noise_limited_131'], t['noise_limited_131_pf']):7.0f}%")
    print(f"({elapsed:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
