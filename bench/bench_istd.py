#!/usr/bin/env python3
"""ISTD triplet 114-5 (real data): a smoke test and a small benchmark of chart-free shadow detection and removal.

ONE triplet is a smoke test, not a score: one outdoor scene, one cast shadow, one exposure pair. The figures say
whether the chart-free machinery does something sensible on a real sRGB photograph, not how good it is.

The pair, as a user would run it (J. Wang, X. Li, J. Yang, CVPR 2018, ISTD): reference = the shadow-free
original, comparison = the shadow image, both sRGB-encoded 8-bit (assumed sRGB, not fitted), linearised with
:mod:`noise_shadow_ros.core.scene.transfer`. The shadow-free original was captured darker (a known ISTD
property), so:

- **gain** -- the global per-channel gain ``I / B`` (linear) is estimated WITHOUT the truth mask, the two ways
  :meth:`VideoPipeline.compensate_gain` offers: ``median`` (``gain_estimate="median"``, the median of ``I / B``
  over well-exposed pixels; biased low when a large share of the image is in shadow: 38 % here) and the default
  ``lit mode`` (:func:`~noise_shadow_ros.core.scene.background.lit_gain`: a cast shadow only darkens, so the lit
  population is the mode of the green log ratio at or above its median; per channel the median ratio of the
  pixels within 0.1 of the mode; reported under the key ``lit_mode``). Both are reported
  against the gain measured with the truth mask (median ratio over non-shadow pixels). The reference is multiplied
  by the chosen gain (so the shadow image keeps its own exposure and noise).
- **noise** -- there is no calibration and only two frames (different exposures, a shadow between them), so the
  scene noise estimator (:mod:`.scene_noise`, windows of >= 4 frames of a static scene) cannot run. Assumed: a
  constant temporal noise of ``--sigma-encoded`` DN (default 2.0) per channel on the 8-bit encoded values (a
  consumer camera at low ISO after JPEG-like processing), carried to the linear domain through the sRGB slope
  (:class:`~.transfer.LinearisedNoise`). The robust spread of the encoded pair difference on the lit pixels (the
  lit-mode selection, no mask) is printed as a check: it includes misalignment and compression, not just
  noise.
- **shadow lines** -- :class:`~.scene_shadow.SceneShadowModel`: ``ours (prior)`` is a model handed the
  simulator's outdoor sun/sky pair as its prior (``sim.prior_surfaces``) and nothing learned; ``ours (learned)``
  starts from the default neutral prior and learns from the pair's own shadow candidates (mask-free, as
  :meth:`VideoPipeline.calibrate` does from its frames).
- **classification** -- :meth:`VideoPipeline.process` with the pipeline's defaults (``classify_scene``: change
  test at 4 sigma, shadow test at 2 sigma, below-umbra test, size filter, enclosed holes, outline hull), gain
  compensation off (done above). ``ours (median gain)`` repeats ``ours (learned)`` with the pipeline's own median
  gain, to show what that bias does.
- **shadow-free output** -- our shadow pixels relit by the fitted attenuation, ``I / (r + n (1 - r))`` (a
  below-umbra pixel: ``I / (a r)``), encoded back to sRGB; other pixels keep the shadow image. (The project's
  ``Detector`` writes the reference pixel into its shadow-free image instead; scored against that reference it
  would be exact by construction, so it is not scored.) Cucchiara's shadow pixels are relit by their value
  ratio, ``I * B_V / I_V`` (one scalar a pixel, like ``n``).
- **Cucchiara** -- :class:`~.baselines.CucchiaraHSV` (defaults) on the encoded images, reference = the
  gain-compensated original encoded back to sRGB.

Scores against the truth mask (255 = shadow; everything else is unchanged background): precision, recall and
IoU of the pixels labelled shadow; the share of true shadow pixels labelled change, and of non-shadow pixels
labelled change; inside the true shadow, the median absolute error (encoded DN, all channels) of the shadow-free
output against the gain-compensated original, next to the shadow image's own (``MAE in``), and over the pixels
each method labelled shadow only (``MAE relit``).

    python bench/bench_istd.py [--data DIR] [--sigma-encoded 2.0] [--pictures DIR] [--json]

Measured (``python bench/bench_istd.py``, this machine). Gain I/B (linear R G B): median 1.750 1.734 1.599
(-15 / -11 / -10 % off the mask-measured 2.055 1.949 1.766), lit mode (the pipeline's default) 1.976 1.875 1.676
(-3.8 / -3.8 / -5.1 %). Pair spread on the lit selection 4.4 / 3.3 / 3.9 DN (the assumed 2 DN is too low for
this pair).

| method | shadow P | R | IoU | shadow->change | bg->change | MAE in shadow: output / input | MAE relit |
|---|---|---|---|---|---|---|---|
| ours (prior) | 0.857 | 0.750 | 0.666 | 17.8 % | 55.8 % | 2.8 / 63.8 | 2.0 |
| ours (learned) | 0.831 | 0.632 | 0.560 | 30.3 % | 55.6 % | 6.1 / 63.8 | 2.6 |
| ours (learned, pair noise) | 0.885 | 0.666 | 0.613 | 24.6 % | 41.9 % | 6.1 / 63.8 | 3.0 |
| ours (median gain) | 0.896 | 0.448 | 0.426 | 49.3 % | 64.2 % | 17.2 / 56.3 | 3.0 |
| Cucchiara | 0.870 | 0.165 | 0.161 | 74.2 % | 5.8 % | 59.9 / 63.8 | 6.5 |

(The learned rows with the scene shadow model of issue #17: neutral prior, umbra at the histogram's peak, the
line's error learned from the umbra's spread. With the former sun/sky prior and 5 % quantile umbra the pair-noise
row was 7.0 % shadow->change: this pair's shadow spreads deeper than its typical depth, which the peak takes;
``bench/bench_generalise.py``'s finding 8 says why that costs here. Not fixed.)

What fails and why: (1) the lit background is reported as change (41-66 %): this pair is NOT sRGB plus one global
gain -- on the mask's non-shadow pixels (diagnostic only) the apparent linear green gain falls from 3.9 at dark
references to 1.5 at bright ones (the two shots went through different tone curves, or the response is not sRGB),
so no global gain fits and the noise-bounded change test sees the residual. (2) That background change is one
blob around the whole scene, and the post-filter (enclosed holes, outline hull) then turns shadow into change:
with the assumed 2 DN, of the true shadow reported as change (31-32 %) about 84 % had passed the shadow test and
was swept in by the post-filter, 16 % failed the shadow test itself (mostly ``n`` clipped at 1: barely darker).
With the pair's own spread (misalignment, compression) as the noise, 7 % of the true shadow is reported as
change. (3) The pipeline's median gain is biased by the 38 % of the image in shadow and halves the recall. (4) Cucchiara with its
default thresholds passes the value and saturation tests on 90 % / 98 % of the true shadow but the hue test
(60 degrees) on 23 % only: the shadowed board is near-white, its hue is unstable.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from noise_shadow_ros.core.image_io import read_image, read_rgb  # noqa: E402
from noise_shadow_ros.core.scene.baselines import CucchiaraHSV, hsv  # noqa: E402
from noise_shadow_ros.core.scene.pipeline import (  # noqa: E402
    LABEL_CHANGE,
    LABEL_SHADOW,
    LABEL_UNKNOWN,
    VideoPipeline,
)
from noise_shadow_ros.core.scene.scene_shadow import SceneShadowModel  # noqa: E402
from noise_shadow_ros.core.scene.transfer import LinearisedNoise, TabulatedNoise, transfer_from_name  # noqa: E402

NAME = "114-5"
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "istd"
FILES = {"shadow": "_shadow.png", "free": "_shadow_free_original.png", "mask": "_shadow_mask.png"}


def outdoor_prior(max_value: float = 255.0) -> tuple[np.ndarray, np.ndarray]:
    """The simulator's outdoor sun/sky pair on the ColorChecker, handed to the shadow model as its prior."""
    from noise_shadow_ros.sim import prior_surfaces

    ambient, lit, _ = prior_surfaces("outdoor", max_value=max_value)
    return ambient, lit


# -- data ----------------------------------------------------------------------------------------------------------
def find_triplet(data: Path = DEFAULT_DATA, name: str = NAME) -> dict[str, Path] | None:
    """Paths of the triplet's three files in ``data`` or ``data/<name>`` (the README's layout), or None."""
    for folder in (Path(data) / name, Path(data)):
        paths = {k: folder / f"{name}{suffix}" for k, suffix in FILES.items()}
        if all(p.is_file() for p in paths.values()):
            return paths
    return None


def load_triplet(paths: dict[str, Path]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(shadow RGB uint8, shadow-free RGB uint8, truth shadow mask bool)."""
    shadow, free = read_rgb(paths["shadow"]), read_rgb(paths["free"])
    mask = read_image(paths["mask"])
    if mask.ndim == 3:
        mask = mask[..., 0]
    if shadow.shape != free.shape or shadow.shape[:2] != mask.shape:
        raise ValueError(f"triplet shapes differ: shadow {shadow.shape}, free {free.shape}, mask {mask.shape}")
    return shadow, free, mask > 127


# -- gain --------------------------------------------------------------------------------------------------------
def _well_exposed(reference: np.ndarray, image: np.ndarray, max_value: float) -> np.ndarray:
    return np.all((reference > 2.0) & (reference < 0.95 * max_value) & (image < 0.95 * max_value), axis=2)


def estimate_gain_lit_mode(linear: np.ndarray, reference: np.ndarray, max_value: float = 255.0,
                           width: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Global per-channel gain ``I / B`` without a shadow mask: :meth:`VideoPipeline.compensate_gain` with its
    default estimate (:func:`~noise_shadow_ros.core.scene.background.lit_gain`, which uses that a cast shadow only
    darkens). Returns ``(gain (3,), the lit selection (H, W))``: the well-exposed pixels whose green log ratio is
    within ``width`` of the gain's, the population the gain was taken from."""
    ok = _well_exposed(reference, linear, max_value)
    if np.count_nonzero(ok) < 100:
        raise ValueError(f"gain: only {np.count_nonzero(ok)} well-exposed pixels (need >= 100)")
    pipe = VideoPipeline(transfer="linear", max_value=max_value, gain_estimate="lit_mode")
    pipe.compensate_gain(linear.astype(np.float32), reference.astype(np.float32))
    gain = np.asarray(pipe.last_gain, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.log(np.maximum(linear[..., 1], 1e-3) / np.maximum(reference[..., 1], 1e-3))
    return gain, ok & (np.abs(g - np.log(gain[1])) <= width)


# -- noise -------------------------------------------------------------------------------------------------------
class ConstantEncodedNoise:
    """The assumed camera: temporal noise ``sigma`` DN on every encoded value and channel (``TemporalNoise``)."""

    def __init__(self, sigma=2.0, max_value: float = 255.0, channels=("R", "G", "B")):
        sigma = np.broadcast_to(np.asarray(sigma, dtype=np.float64), (len(channels),))
        if not (np.all(np.isfinite(sigma)) and np.all(sigma > 0)):
            raise ValueError(f"sigma_encoded must be positive numbers of DN (one or one a channel), got {sigma!r}")
        self.sigma, self.max_value, self.channels = sigma.copy(), float(max_value), tuple(channels)

    def sigma_temporal(self, channel, value):
        c = list(self.channels).index(channel) if isinstance(channel, str) else int(channel)
        return np.full(np.shape(value), self.sigma[c])


# -- shadow removal ----------------------------------------------------------------------------------------------
def relight(linear: np.ndarray, reference: np.ndarray, labels: np.ndarray, details: dict, model) -> np.ndarray:
    """Our shadow-free image (linear): shadow pixels divided by the fitted attenuation of the dual-illumination
    line (4.13), ``r + n (1 - r)`` with ``r`` the model's ratio of the reference colour and ``n`` the fit of
    ``classify_scene``; below-umbra pixels (``n`` clipped at 0 and off the line) by ``a r`` with ``a`` the
    least-squares level ``sum(I B r) / sum((B r)^2)``. Other pixels are returned unchanged."""
    out = np.array(linear, dtype=np.float32, copy=True)
    idx = np.flatnonzero((labels == LABEL_SHADOW).ravel())
    if idx.size == 0:
        return out
    b = reference.reshape(-1, 3)[idx].astype(np.float64)
    i = linear.reshape(-1, 3)[idx].astype(np.float64)
    r = np.asarray(model.shadow_ratio(b), dtype=np.float64)
    n = np.nan_to_num(details["n"].ravel()[idx].astype(np.float64), nan=1.0)
    attenuation = r + n[:, None] * (1.0 - r)
    occluded = details.get("occluded")
    if occluded is not None:
        deep = occluded.ravel()[idx]
        if np.any(deep):
            br = b[deep] * r[deep]
            a = np.clip(np.sum(i[deep] * br, axis=1) / np.maximum(np.sum(br * br, axis=1), 1e-12), 1e-3, 1.0)
            attenuation[deep] = a[:, None] * r[deep]
    out.reshape(-1, 3)[idx] = (i / np.maximum(attenuation, 1e-3)).astype(np.float32)
    return out


def relight_value(image_encoded: np.ndarray, reference_encoded: np.ndarray, labels: np.ndarray,
                  max_value: float = 255.0) -> np.ndarray:
    """Cucchiara's shadow-free image (encoded): its shadow pixels scaled by the value ratio ``B_V / I_V``."""
    out = np.asarray(image_encoded, dtype=np.float64).copy()
    sel = labels == LABEL_SHADOW
    vi = hsv(image_encoded, max_value)[..., 2]
    vb = hsv(reference_encoded, max_value)[..., 2]
    out[sel] *= (vb[sel] / np.maximum(vi[sel], 1e-6))[:, None]
    return np.clip(out, 0.0, max_value)


# -- scores ------------------------------------------------------------------------------------------------------
def score(labels: np.ndarray, truth: np.ndarray, output_encoded: np.ndarray, image_encoded: np.ndarray,
          target_encoded: np.ndarray) -> dict:
    """Shadow-mask precision / recall / IoU, shares reported as change, and removal errors inside the truth."""
    shadow = labels == LABEL_SHADOW
    change = labels == LABEL_CHANGE
    tp = int(np.count_nonzero(shadow & truth))
    fp = int(np.count_nonzero(shadow & ~truth))
    fn = int(np.count_nonzero(~shadow & truth))
    ratio = lambda a, b: float(a) / float(b) if b else float("nan")  # noqa: E731
    target = np.asarray(target_encoded, np.float64)
    err_out = np.abs(np.asarray(output_encoded, np.float64) - target)
    err_in = np.abs(np.asarray(image_encoded, np.float64) - target)
    relit = truth & shadow
    return {
        "precision": ratio(tp, tp + fp),
        "recall": ratio(tp, tp + fn),
        "iou": ratio(tp, tp + fp + fn),
        "shadow_as_change": ratio(np.count_nonzero(truth & change), np.count_nonzero(truth)),
        "background_as_change": ratio(np.count_nonzero(~truth & change), np.count_nonzero(~truth)),
        "unknown": ratio(np.count_nonzero(labels == LABEL_UNKNOWN), labels.size),
        "mae_output": float(np.median(err_out[truth])),
        "mae_input": float(np.median(err_in[truth])),
        "mae_relit": float(np.median(err_out[relit])) if np.any(relit) else float("nan"),
        "mae_relit_input": float(np.median(err_in[relit])) if np.any(relit) else float("nan"),
    }


# -- the run -----------------------------------------------------------------------------------------------------
def run_ours(shadow_u8, reference_linear, noise, model, transfer) -> tuple[np.ndarray, dict, float]:
    """:meth:`VideoPipeline.process` of the shadow image against ``reference_linear`` (pipeline defaults, gain
    compensation off). Returns (labels, classify_scene's details, seconds)."""
    pipe = VideoPipeline(transfer=transfer, gain_compensation=False, learn_shadows=False, background_rate=0.0)
    pipe.noise = noise
    pipe.shadow = model
    pipe.background.initialise([reference_linear])
    pipe.reference_frames = 1.0
    pipe.keep_details = True
    t0 = time.perf_counter()
    labels = pipe.process(shadow_u8)
    return labels, pipe.last_details, time.perf_counter() - t0


def run_istd(paths: dict[str, Path], sigma_encoded: float = 2.0, transfer_name: str = "srgb",
             keep_images: bool = False) -> dict:
    """All methods on the triplet; a dict of gains, noise check and per-method scores (and images if asked)."""
    shadow_u8, free_u8, truth = load_triplet(paths)
    max_value = 255.0
    transfer = transfer_from_name(transfer_name)
    shadow_lin = transfer.linearise(shadow_u8, max_value)
    free_lin = transfer.linearise(free_u8, max_value)

    # gain, never with the truth mask
    pipe = VideoPipeline(transfer=transfer, gain_estimate="median")
    pipe.compensate_gain(shadow_lin, free_lin)
    gain_median = np.asarray(pipe.last_gain, dtype=np.float64)
    gain_mode, lit = estimate_gain_lit_mode(shadow_lin, free_lin, max_value)
    ok = _well_exposed(free_lin, shadow_lin, max_value)
    gain_truth = np.median(shadow_lin[ok & ~truth] / free_lin[ok & ~truth], axis=0)

    # the pair's own spread on the lit selection (no mask): noise + misalignment + compression
    target_mode = transfer.encode(free_lin * gain_mode.astype(np.float32), max_value)
    spread = np.median(np.abs(shadow_u8[lit].astype(np.float64) - target_mode[lit]), axis=0) * 1.4826
    assumed = TabulatedNoise(LinearisedNoise(ConstantEncodedNoise(sigma_encoded, max_value), transfer), max_value)
    pair = TabulatedNoise(LinearisedNoise(ConstantEncodedNoise(spread, max_value), transfer), max_value)

    results: dict = {}
    images: dict = {}
    runs = (("ours (prior)", gain_mode, assumed), ("ours (learned)", gain_mode, assumed),
            ("ours (learned, pair noise)", gain_mode, pair), ("ours (median gain)", gain_median, assumed))
    for label, gain, noise in runs:
        reference = (free_lin * gain.astype(np.float32)).astype(np.float32)
        target = transfer.encode(reference, max_value)
        # "ours (prior)" is the shadow model before it has seen any shadow: the sun/sky prior (the default prior
        # is neutral, which knows nothing to test); the learned rows start from the default
        model = SceneShadowModel(max_value=max_value,
                                 **({"prior": outdoor_prior(max_value)} if label == "ours (prior)" else {}))
        candidates = 0
        if label != "ours (prior)":
            candidates = model.update(shadow_lin, reference, noise)
        labels, details, seconds = run_ours(shadow_u8, reference, noise, model, transfer)
        output = transfer.encode(relight(shadow_lin, reference, labels, details, model), max_value)
        results[label] = score(labels, truth, output, shadow_u8, target)
        results[label].update(seconds=seconds, shadow_candidates=int(candidates),
                              ratio_grey=model.summary()["ratio_grey"])
        images[label] = (labels, output)

    reference = (free_lin * gain_mode.astype(np.float32)).astype(np.float32)
    target = transfer.encode(reference, max_value)
    cucchiara = CucchiaraHSV(max_value=max_value)
    t0 = time.perf_counter()
    labels_c = cucchiara.classify(shadow_u8.astype(np.float32), target)
    seconds = time.perf_counter() - t0
    output_c = relight_value(shadow_u8, target, labels_c, max_value)
    results["Cucchiara"] = score(labels_c, truth, output_c, shadow_u8, target)
    results["Cucchiara"]["seconds"] = seconds
    images["Cucchiara"] = (labels_c, output_c)

    # diagnostic only (uses the truth mask): the apparent linear gain by reference level on non-shadow pixels
    levels = []
    for lo in range(0, 256, 32):
        sel = ok & ~truth & (free_u8[..., 1] >= lo) & (free_u8[..., 1] < lo + 32)
        if np.count_nonzero(sel) >= 200:
            levels.append([lo, lo + 32, int(np.count_nonzero(sel)),
                           round(float(np.median(shadow_lin[..., 1][sel] / free_lin[..., 1][sel])), 3)])
    out = {
        "triplet": NAME,
        "files": {k: str(v) for k, v in paths.items()},
        "transfer": transfer.describe(),
        "truth_shadow_share": float(truth.mean()),
        "gain": {"median": gain_median.round(4).tolist(), "lit_mode": gain_mode.round(4).tolist(),
                 "truth_mask": gain_truth.round(4).tolist(),
                 "median_error": (gain_median / gain_truth - 1).round(4).tolist(),
                 "lit_mode_error": (gain_mode / gain_truth - 1).round(4).tolist(),
                 "lit_mode_selected_share": float(lit.mean()),
                 "lit_mode_selected_in_truth_shadow": float((lit & truth).sum() / max(lit.sum(), 1))},
        "noise": {"assumed_sigma_encoded": float(sigma_encoded),
                  "pair_spread_encoded_lit": spread.round(3).tolist()},
        "diagnostic_green_gain_by_level": levels,
        "methods": results,
    }
    if keep_images:
        out["_images"] = dict(images=images, shadow=shadow_u8, free=free_u8, truth=truth, target=target)
    return out


# -- output ------------------------------------------------------------------------------------------------------
def contact_sheet(result: dict, directory: Path) -> Path:
    """A PNG: input, gain-compensated reference, truth, then per method its labels and its shadow-free output."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    im = result["_images"]
    methods = ["ours (learned)", "Cucchiara"]
    colours = np.zeros((256, 3), np.uint8)
    colours[LABEL_SHADOW] = (60, 60, 220)
    colours[LABEL_CHANGE] = (255, 255, 255)
    colours[LABEL_UNKNOWN] = (230, 140, 0)
    fig, axes = plt.subplots(len(methods) + 1, 3, figsize=(13, 3.6 * (len(methods) + 1)))
    panels = [(im["shadow"], "input (shadow image)"), (np.clip(im["target"], 0, 255).astype(np.uint8),
              "reference: shadow-free original x gain"), (im["truth"], "truth shadow mask")]
    for ax, (img, title) in zip(axes[0], panels):
        ax.imshow(img, cmap="gray" if img.ndim == 2 else None)
        ax.set_title(title, fontsize=9)
    for row, name in enumerate(methods, start=1):
        labels, output = im["images"][name]
        s = result["methods"][name]
        axes[row, 0].imshow(colours[labels])
        axes[row, 0].set_title(f"{name}: labels (blue shadow, white change)\nP {s['precision']:.2f} "
                               f"R {s['recall']:.2f} IoU {s['iou']:.2f}, shadow->change "
                               f"{100 * s['shadow_as_change']:.1f} %", fontsize=9)
        axes[row, 1].imshow(np.clip(output, 0, 255).astype(np.uint8))
        axes[row, 1].set_title(f"{name}: shadow-free output\nMAE in shadow {s['mae_output']:.1f} DN "
                               f"(input {s['mae_input']:.1f})", fontsize=9)
        err = np.abs(np.asarray(output, float) - im["target"]).mean(axis=2)
        axes[row, 2].imshow(err, cmap="magma", vmin=0, vmax=40)
        axes[row, 2].set_title(f"{name}: |output - reference| (0..40 DN)", fontsize=9)
    for ax in axes.ravel():
        ax.set_axis_off()
    fig.suptitle(f"ISTD {NAME} (one triplet: a smoke test, not a score)", fontsize=11)
    fig.tight_layout()
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"istd_{NAME}.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def print_table(result: dict) -> None:
    g = result["gain"]
    fmt = lambda v: " ".join(f"{x:.3f}" for x in v)  # noqa: E731
    print(f"ISTD {result['triplet']} (one triplet: a smoke test, not a score); transfer {result['transfer']}; "
          f"truth shadow {100 * result['truth_shadow_share']:.1f} % of the image")
    print(f"gain I/B (linear, R G B): pipeline median {fmt(g['median'])} | lit mode {fmt(g['lit_mode'])} | "
          f"with truth mask {fmt(g['truth_mask'])}")
    print(f"  error vs mask-measured: median {fmt(g['median_error'])}, lit mode {fmt(g['lit_mode_error'])}")
    n = result["noise"]
    print(f"noise: assumed {n['assumed_sigma_encoded']:.2f} DN encoded (constant); robust spread of the pair "
          f"difference on lit pixels {fmt(n['pair_spread_encoded_lit'])} DN (the 'pair noise' row)")
    print("diagnostic (truth mask): apparent green gain I/B by encoded reference level, non-shadow pixels: "
          + ", ".join(f"{lo}-{hi}: {g:.2f}" for lo, hi, _, g in result["diagnostic_green_gain_by_level"]))
    print()
    print("| method | shadow P | R | IoU | shadow->change | bg->change | MAE in shadow: output / input | "
          "MAE relit (own shadow px): output / input | s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, s in result["methods"].items():
        print(f"| {name} | {s['precision']:.3f} | {s['recall']:.3f} | {s['iou']:.3f} | "
              f"{100 * s['shadow_as_change']:.1f} % | {100 * s['background_as_change']:.1f} % | "
              f"{s['mae_output']:.1f} / {s['mae_input']:.1f} | {s['mae_relit']:.1f} / {s['mae_relit_input']:.1f} | "
              f"{s['seconds']:.2f} |")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder with the 114-5 triplet")
    parser.add_argument("--sigma-encoded", type=float, default=2.0,
                        help="assumed temporal noise (DN, encoded 8-bit, every channel)")
    parser.add_argument("--transfer", default="srgb", help="camera response of both images (default srgb)")
    parser.add_argument("--pictures", type=Path, default=None, help="write a contact sheet PNG to this folder")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = parser.parse_args(argv)
    paths = find_triplet(args.data)
    if paths is None:
        print(f"ISTD triplet {NAME} not found under {args.data} (nor {args.data / NAME})", file=sys.stderr)
        return 2
    result = run_istd(paths, args.sigma_encoded, args.transfer, keep_images=args.pictures is not None)
    print_table(result)
    if args.pictures is not None:
        print(f"contact sheet: {contact_sheet(result, args.pictures)}")
    result.pop("_images", None)
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
