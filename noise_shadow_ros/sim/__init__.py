"""Physically based scene and camera simulator with exact ground truth.

Light and surfaces are spectral (colour-science's data): camera RGB is the integral of illuminant x
reflectance x camera sensitivity (4.1), under dual illumination ``E(n) = E_a + n E_d`` (4.12).  The camera
is the thesis's forward model (:mod:`noise_shadow_ros.core.noise.model`, CCD 3.16 and CMOS 3.35).
Scenes are named, seeded generators: ``flat`` (noise calibration), ``chart`` (illuminant calibration),
``shadows`` (detection), ``street`` (video of people and cars under any light pair, camera response, JPEG and
auto-exposure, for generalisation: :mod:`noise_shadow_ros.sim.street`), each with its ground truth.

Example::

    from noise_shadow_ros import sim
    scene = sim.shadows_scene("i400_ccd", "indoor", frames=30, size=(320, 240), seed=0)
    reference = scene.background(30).mean(axis=0)
    for frame in scene.frames():
        frame.image, frame.labels, frame.n_map, frame.shadow_free   # DN frame and its exact truth
    {n: s["shadow_ratio"] for n, s in scene.truth["surfaces"].items()}  # P(0)/P(1) per channel (4.13)

From the shell: ``noise-shadow simulate shadows --out DIR --contact-sheet`` (see
:mod:`noise_shadow_ros.sim.writer` for the layouts); as a ROS camera: ``camera_sim_node``.
"""
from noise_shadow_ros.core.noise.model import CAMERA_PRESETS, CameraModel, camera_preset
from noise_shadow_ros.sim.chart import ChartScene, chart_scene
from noise_shadow_ros.sim.flat import FlatLevel, FlatScene, flat_scene
from noise_shadow_ros.sim.shadows import ShadowsFrame, ShadowsScene, shadows_scene
from noise_shadow_ros.sim.street import StreetScene, random_street, street_scene
from noise_shadow_ros.sim.spectra import (
    ILLUMINATION_PAIRS,
    LIGHT_KINDS,
    WAVELENGTHS,
    IlluminationPair,
    SurfaceRGB,
    camera_sensitivities,
    colorchecker_reflectances,
    exposure_for_level,
    illumination_pair,
    light_pair,
    make_illumination_pair,
    random_light_pair,
    metamer,
    prior_surfaces,
    random_reflectances,
    render_surfaces,
)

__all__ = [
    "CameraModel",
    "CAMERA_PRESETS",
    "camera_preset",
    "FlatLevel",
    "FlatScene",
    "flat_scene",
    "ILLUMINATION_PAIRS",
    "WAVELENGTHS",
    "IlluminationPair",
    "SurfaceRGB",
    "camera_sensitivities",
    "colorchecker_reflectances",
    "exposure_for_level",
    "illumination_pair",
    "make_illumination_pair",
    "prior_surfaces",
    "metamer",
    "random_reflectances",
    "render_surfaces",
    "ChartScene",
    "chart_scene",
    "ShadowsFrame",
    "ShadowsScene",
    "shadows_scene",
    "LIGHT_KINDS",
    "light_pair",
    "random_light_pair",
    "StreetScene",
    "street_scene",
    "random_street",
]
