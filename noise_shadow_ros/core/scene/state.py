"""What the scene learners have learned, written to a folder and read back (save / resume without a warm-up).

:func:`save_scene_state` writes, each file atomically:

- ``noise_profile.yaml``: the scene noise as a :class:`~noise_shadow_ros.core.noise.profile.NoiseProfile`
  (``provenance.source: scene-estimated``; the noise of the *encoded* frames, as a lab profile is);
- ``scene_noise.yaml``: the same curves as the scene estimator keeps them (what :func:`load_scene_state` reads);
- ``illuminant_profile.yaml``: the learned shadow lines as an
  :class:`~noise_shadow_ros.core.illuminant.profile.IlluminantProfile` (one line per chromaticity bin of the
  scene shadow model, ``provenance.source: scene-estimated``; in linear DN, as the model sees them);
- ``scene_state.npz``: the arrays a resumed pipeline needs (the shadow-free background, each pixel's own extra
  variance, the shadow model's histograms, the shadow direction, the attached step's counts, the shake estimate), plain arrays only
  (``allow_pickle=False`` on reading).

:func:`load_scene_state` puts them back into a :class:`~noise_shadow_ros.core.scene.pipeline.VideoPipeline` built
with the same options, which then detects from its first frame on.
"""
from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

__all__ = ["save_scene_state", "load_scene_state", "scene_illuminant_profile", "STATE_FILE"]

STATE_FILE = "scene_state.npz"
_STATE_VERSION = 1


def scene_illuminant_profile(shadow, camera: dict, transfer: str = ""):
    """The scene shadow model's lines as an :class:`IlluminantProfile` marked ``scene-estimated``: the bins that
    have learned (``lines``), a line at every bin (``interpolated``) and a linear continuous model fitted to them."""
    from noise_shadow_ros.core.illuminant.lines import lines_from_arrays
    from noise_shadow_ros.core.illuminant.model import fit_shadow_line_model
    from noise_shadow_ros.core.illuminant.profile import IlluminantProfile
    from noise_shadow_ros.core.profile_io import provenance

    learned, every = shadow.lines, shadow.interpolated
    lines = lines_from_arrays(learned.names, learned.ambient, learned.lit)
    interpolated = lines_from_arrays(every.names, every.ambient, every.lit)
    model = fit_shadow_line_model(interpolated, "linear")
    summary = shadow.summary()
    return IlluminantProfile(
        camera=dict(camera), illumination="scene", lines=lines, interpolated=interpolated, model=model,
        max_value=float(shadow.max_value), selection="scene", interpolation={"levels": 0, "space": "lbr"},
        provenance=provenance(source="scene-estimated", method="shadow ratios learned from the scene's darkenings",
                              transfer=transfer, prior=summary["prior_source"], updates=summary["updates"],
                              umbra_samples=summary["umbra_samples"]))


def save_scene_state(pipeline, folder: str | os.PathLike, camera: dict | None = None) -> dict[str, Path]:
    """Write what ``pipeline`` (calibrated) has learned into ``folder`` (created); returns the files by kind."""
    from noise_shadow_ros.core.profile_io import atomic_write_bytes, camera_identity, save_yaml

    if not pipeline.calibrated or pipeline.encoded_noise is None:
        raise ValueError("save_scene_state: nothing learned yet (the scene calibration is still warming up)")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    camera = dict(camera) if camera else camera_identity("scene")
    camera.setdefault("bit_depth", 16 if pipeline.max_value > 255 else 8)
    written = {}
    written["scene_noise"] = save_yaml(folder / "scene_noise.yaml", pipeline.encoded_noise.to_document(camera))
    profile = pipeline.encoded_noise.to_noise_profile(camera)
    written["noise_profile"] = profile.save(folder / "noise_profile.yaml")
    written["illuminant_profile"] = scene_illuminant_profile(pipeline.shadow, camera,
                                                            pipeline.transfer.name).save(
        folder / "illuminant_profile.yaml")
    arrays = {
        "version": np.array(_STATE_VERSION),
        "transfer": np.array(pipeline.transfer.name),
        "max_value": np.array(pipeline.max_value),
        "background": pipeline.background.background,
        "pixel_variance": (pipeline.pixel_variance if pipeline.pixel_variance is not None
                           else np.zeros((0,), np.float32)),
        "reference_frames": np.array(pipeline.reference_frames),
        "jitter_px": np.array(pipeline.jitter_px),
        "last_gain": np.asarray(pipeline.last_gain, dtype=np.float64),
        **pipeline.shadow.state_arrays(),
        **pipeline.shadow_direction.state_arrays(),
    }
    if pipeline.attached_share is not None:
        arrays.update(pipeline.attached_share.state_arrays())   # the attached step's running counts
    arrays.update(pipeline.comparison_state())   # the change test's noise, refreshed a band per frame
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    written["state"] = atomic_write_bytes(folder / STATE_FILE, buffer.getvalue())
    return written


def load_scene_state(pipeline, folder: str | os.PathLike) -> None:
    """Resume ``pipeline`` (built with the same transfer and full scale) from a folder of
    :func:`save_scene_state`. Raises ``ValueError`` naming the file and what does not fit."""
    from noise_shadow_ros.core.profile_io import load_yaml

    from .scene_noise import SceneNoise
    from .transfer import LinearisedNoise, TabulatedNoise

    folder = Path(folder)
    state_path, noise_path = folder / STATE_FILE, folder / "scene_noise.yaml"
    for path in (state_path, noise_path):
        if not path.is_file():
            raise ValueError(f"calibration state {str(folder)!r}: no {path.name} (write one with ~/save_calibration)")
    try:
        with np.load(state_path, allow_pickle=False) as data:
            state = {k: data[k] for k in data.files}
    except Exception as exc:
        raise ValueError(f"calibration state {str(state_path)!r}: not readable ({exc})") from None
    if int(state.get("version", -1)) != _STATE_VERSION:
        raise ValueError(f"calibration state {str(state_path)!r}: version {state.get('version')} "
                         f"(this version reads {_STATE_VERSION})")
    if str(state["transfer"]) != pipeline.transfer.name or float(state["max_value"]) != pipeline.max_value:
        raise ValueError(f"calibration state {str(folder)!r} was learned with transfer {state['transfer']} and full "
                         f"scale {float(state['max_value']):g}, not {pipeline.transfer.name} / {pipeline.max_value:g}")
    noise = SceneNoise.from_document(load_yaml(noise_path, what="scene noise"), source=str(noise_path))
    # first of what changes the pipeline: it checks its grid before it changes anything, so a state that does not
    # fit leaves the pipeline as it was
    pipeline.shadow.restore_state(state, str(state_path))
    pipeline.encoded_noise = noise
    pipeline.noise = TabulatedNoise(LinearisedNoise(noise, pipeline.transfer), pipeline.max_value)
    pipeline.background.background = np.asarray(state["background"], dtype=np.float32).copy()
    variance = state["pixel_variance"]
    pipeline.pixel_variance = variance.astype(np.float32).copy() if variance.size else None
    pipeline.reference_frames = float(state["reference_frames"])
    pipeline.jitter_px = float(state["jitter_px"])
    pipeline.last_gain = np.asarray(state["last_gain"], dtype=np.float64)
    pipeline.shadow_direction.restore_state(state)
    if pipeline.attached_share is not None:
        pipeline.attached_share.restore_state(state)   # absent (an older state): the counts start afresh
    pipeline.restore_comparison_state(state)     # absent (an older state): computed whole at the next frame
    pipeline._detector = None
