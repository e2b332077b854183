"""The detection session: what decides a label for each frame, whichever calibration source (no ROS here).

One frame path for ``detection_node`` (live), ``noise-shadow replay`` (offline, :mod:`noise_shadow_ros.ros.replay`)
and scripts: the ROS shell turns a message into an array, a session decides the labels, the shell turns the
result into messages (:mod:`noise_shadow_ros.ros.detection_outputs`).

Two calibration sources (:data:`~noise_shadow_ros.core.detect.parameters.CALIBRATION_SOURCES`) give the detector its
noise model, shadow-line model and reference:

``lab`` (:class:`DetectionSession`)
    a noise profile and an illuminant profile (a parameter set); the reference is ``reference_image`` or the mean
    of the first ``reference_frames`` frames (the detector is then run once on the last of them with the result
    dropped: the warm-up builds the method's tables); while a new reference is collected
    (:meth:`DetectionSession.start_reference`, the node's ``~/set_reference``) frames are still processed against
    the old one (a frame of another size than those collected so far starts the collection again: a stray first
    frame never becomes the reference); every later frame is :meth:`Detector.process
    <noise_shadow_ros.core.detect.Detector.process>`, and when ``reference_frames`` frames of one other size than
    the reference come in a row a new reference is taken (the old one came from stray frames, or the camera
    changed mode).
``scene`` (:class:`SceneSession`)
    the scene learners of :mod:`noise_shadow_ros.core.scene` (:class:`~noise_shadow_ros.core.scene.pipeline.
    VideoPipeline`): the camera's ``transfer``, a warm-up on the first ``warmup_frames`` frames (scene noise from
    static pixels, the temporal-median reference, shadow lines from the scene's darkenings), then detection that
    keeps learning (the self-updating shadow-free background, the shadow lines, the noise curves); or a saved
    ``calibration_state`` (:func:`~noise_shadow_ros.core.scene.state.save_scene_state`) to resume without a warm-up.

Both skip frames they cannot use with a :class:`FrameSkipped` whose ``cause`` the node counts in ``/diagnostics``
(``unsupported_encoding``: no colour; ``camera_mismatch``: another bit depth than the profiles' camera;
``wrong_size``; ``bad_image``), and both honour a region of interest (``roi_mask``: outside it nothing is labelled
change or shadow, nothing is learned, and the statistics count only the pixels inside).

:class:`DetectionConfig` applies the node's parameter semantics (:mod:`noise_shadow_ros.core.detect.parameters`:
each rule in one place) to a mapping of parameters, as a params file gives them.
"""
from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from noise_shadow_ros.core.detect.common import LABEL_CHANGE, LABEL_SHADOW, LABEL_UNCHANGED, LABEL_UNKNOWN
from noise_shadow_ros.core.detect.parameters import CALIBRATION_SOURCES, RULES, RUNTIME_SETTINGS, split_items

__all__ = ["FrameSkipped", "DetectionSession", "SceneSession", "DetectionConfig", "RUNTIME_SETTINGS",
           "PARAMETER_DEFAULTS", "SCENE_DEFAULTS", "open_session", "bit_depth_mismatch", "load_roi", "apply_roi",
           "detection_defaults"]

#: The detection settings' defaults of the scene calibration without a parameter set (the chart-free pipeline's
#: own: ``noise-shadow video``, chosen on CDnet highway's first half, ``bench/bench_cdnet.py``).
SCENE_DEFAULTS = {"confidence": 2.0, "change_confidence": 4.0, "postfilter": True}

#: The detection node's parameters that matter offline, with the node's defaults (``None``: the parameter
#: set's value, or the detection settings' default without a set).
PARAMETER_DEFAULTS: dict[str, Any] = {name: rule.default for name, rule in RULES.items()}
PARAMETER_DEFAULTS["image_topic"] = "image_raw"
PARAMETER_DEFAULTS["compressed"] = False


def detection_defaults(calibration_source: str = "lab", parameter_set=None) -> dict:
    """The defaults of the detection settings (:data:`RUNTIME_SETTINGS`): a parameter set's, else the scene
    calibration's own (:data:`SCENE_DEFAULTS`) or :class:`~noise_shadow_ros.core.parameter_sets.DetectionSettings`'.
    ``change_confidence`` None means "the same as confidence"."""
    from noise_shadow_ros.core import parameter_sets

    settings = parameter_set.detection if parameter_set is not None else parameter_sets.DetectionSettings()
    values = {name: getattr(settings, name) for name in RUNTIME_SETTINGS}
    if calibration_source == "scene" and parameter_set is None:
        values.update(SCENE_DEFAULTS)
    return values


def bit_depth_mismatch(dtype, camera: Mapping[str, Any] | None, what: str = "") -> str | None:
    """Why frames of ``dtype`` cannot come from the profiles' ``camera``, or None.

    A profile belongs to a camera and its settings (thesis 3.7): an 8-bit profile's noise table is wrong for
    16-bit data and the other way round. The check compares the container size: ``bit_depth <= 8`` needs 8-bit
    data, ``9..16`` needs 16-bit data. ``what`` names the frames (an encoding) in the message.
    """
    if not camera:
        return None
    depth = camera.get("bit_depth")
    if depth is None:
        return None
    container = int(np.dtype(dtype).itemsize * 8)
    expected = 8 if int(depth) <= 8 else 16 if int(depth) <= 16 else 32
    if container != expected:
        return (f"frames are {what or np.dtype(dtype).name} ({container}-bit values) but the profiles are for camera "
                f"'{camera.get('name', '?')}' with {int(depth)}-bit output")
    return None


def load_roi(path: str | os.PathLike) -> np.ndarray:
    """A region-of-interest image as a boolean (H, W) mask: non-zero (in any channel) = watched, as CDnet's
    ``ROI.bmp`` (a JPEG, as some CDnet sequences ship, is thresholded at half scale). Raises ``ValueError`` naming
    the file."""
    from noise_shadow_ros.core.image_io import read_image

    path = Path(os.path.expanduser(os.fspath(path)))
    if not path.is_file():
        raise ValueError(f"roi_mask {str(path)!r} does not exist")
    try:
        image = read_image(path)
    except (ValueError, OSError) as exc:
        raise ValueError(f"roi_mask {str(path)!r}: {exc}") from None
    if path.suffix.lower() in (".jpg", ".jpeg"):  # lossy: compression noise around the edges is not "watched"
        image = image >= (128 if image.dtype == np.uint8 else 32768)
    mask = image.any(axis=2) if image.ndim == 3 else image != 0
    if not mask.any():
        raise ValueError(f"roi_mask {str(path)!r} watches no pixel (all zero)")
    return mask


def apply_roi(result, roi: np.ndarray | None, rgb: np.ndarray):
    """``result`` (a :class:`~noise_shadow_ros.core.detect.DetectionResult` of ``rgb``) with nothing labelled outside
    ``roi`` (its shadow-free image the input there) and its fractions and pixel count taken inside it."""
    if roi is None:
        return result
    if roi.shape != result.labels.shape:
        raise FrameSkipped("wrong_size", f"frame {result.labels.shape[1]}x{result.labels.shape[0]} differs from the "
                                         f"roi_mask's {roi.shape[1]}x{roi.shape[0]}")
    outside = ~roi
    result.labels[outside] = LABEL_UNCHANGED
    result.change_mask[outside] = False
    result.shadow_mask[outside] = False
    np.copyto(result.shadow_free, rgb, where=outside[..., None])
    _label_stats(result.stats, result.labels, roi)
    return result


def _label_stats(stats: dict, labels: np.ndarray, roi: np.ndarray | None) -> None:
    """The label fractions (of the watched pixels) and the watched pixel count into ``stats``."""
    watched = labels if roi is None else labels[roi]
    total = max(int(watched.size), 1)
    stats["pixels_watched"] = int(watched.size)
    if roi is not None:
        stats["pixels"] = int(watched.size)
    stats["fraction_change"] = float(np.count_nonzero(watched == LABEL_CHANGE)) / total
    stats["fraction_shadow"] = float(np.count_nonzero(watched == LABEL_SHADOW)) / total
    stats["fraction_unknown"] = float(np.count_nonzero(watched == LABEL_UNKNOWN)) / total


def changed_settings(config: Any, changes: Mapping[str, Any]) -> dict:
    """The entries of ``changes`` that differ from ``config``'s run-time settings (:data:`RUNTIME_SETTINGS`);
    a name that is not a run-time setting is a ValueError naming it."""
    unknown = sorted(set(changes) - set(RUNTIME_SETTINGS))
    if unknown:
        raise ValueError(f"apply_settings: not run-time settings: {', '.join(unknown)} "
                         f"(expected some of {', '.join(RUNTIME_SETTINGS)})")
    return {k: v for k, v in changes.items() if getattr(config, k) != v}


class FrameSkipped(ValueError):
    """A frame the node skips: ``cause`` is the node's diagnostics cause, the message says why.

    ``result`` is the frame's :class:`~noise_shadow_ros.core.detect.DetectionResult` when it was processed
    against the old reference but could not go into the new one (the node publishes it and counts the skip).
    """

    def __init__(self, cause: str, message: str, result: Any = None):
        super().__init__(message)
        self.cause = cause
        self.result = result


class DetectionSession:
    """What ``detection_node`` does with each frame: reference from the first frames, then
    :meth:`Detector.process <noise_shadow_ros.core.detect.Detector.process>`.

    Parameters
    ----------
    noise, illuminant
        The profiles (:meth:`noise_shadow_ros.replay.DetectionConfig.load_profiles`).
    config : DetectionConfig
        The settings (:class:`noise_shadow_ros.replay.DetectionConfig`: ``method``, ``confidence``,
        ``change_confidence``, ``lines``, ``postfilter``, ``change_test``, ``change_min_area``,
        ``reference_frames``, ``reference_image``).
    camera : dict, optional
        The profiles' camera block (default ``noise.camera``): frames of another bit depth are skipped.

    Raises
    ------
    ValueError, OSError
        ``config.reference_image`` cannot be read or does not suit the detector.
    """

    source = "lab"

    def __init__(self, noise: Any, illuminant: Any, config: Any, camera: Mapping | None = None):
        self.noise, self.illuminant, self.config = noise, illuminant, config
        self.roi = load_roi(config.roi_mask) if getattr(config, "roi_mask", "") else None
        self.camera = dict(getattr(noise, "camera", {}) if camera is None else camera)
        self.detector = None
        self._detector_frames: int | None = None
        self._reference_sum: np.ndarray | None = None
        self.reference_count = 0
        self.reference_source = "none"
        self._other_shape: tuple | None = None  # frames of another size than the reference, in a row
        self._other_count = 0
        self._build_detector(config.reference_frames)
        if config.reference_image:
            from noise_shadow_ros.core.image_io import load_image_file

            image = load_image_file(config.reference_image)
            self.detector.set_reference(image)
            depth = int(self.camera.get("bit_depth", 8) or 8)
            self._warm_up(np.clip(np.rint(image), 0, 2 ** depth - 1).astype(np.uint8 if depth <= 8 else np.uint16))
            self.reference_target = 0
            self.reference_source = f"file {config.reference_image}"
        else:
            self.reference_target = int(config.reference_frames)

    def _build_detector(self, frames: int) -> None:
        from noise_shadow_ros.core.detect import Detector

        c = self.config
        self.detector = Detector(self.noise, self.illuminant, method=c.method, confidence=c.confidence,
                                 change_confidence=c.change_confidence, lines=c.lines, postfilter=c.postfilter,
                                 reference_frames=frames, change_test=c.change_test,
                                 change_min_area=c.change_min_area,
                                 steps=split_items(getattr(c, "decision_steps", "")))
        self._detector_frames = int(frames)

    # -- settings and reference -----------------------------------------------------------------------------
    def settings(self) -> dict:
        """The run-time settings now (:data:`RUNTIME_SETTINGS`)."""
        return {name: getattr(self.config, name) for name in RUNTIME_SETTINGS}

    def apply_settings(self, **changes: Any) -> bool:
        """Change run-time settings (:data:`RUNTIME_SETTINGS`; ``change_confidence`` None: the same as
        ``confidence``) before the next frame. Another ``lines`` rebuilds the detector and keeps its reference;
        the others are set on the detector (which validates them). Returns True if anything changed."""
        changed = changed_settings(self.config, changes)
        if not changed:
            return False
        self.config = dataclasses.replace(self.config, **changed)
        if "lines" in changed:
            reference = self.detector.reference
            self._build_detector(self._detector_frames)
            if reference is not None:
                self.detector.set_reference(reference)
        else:
            for name, value in changed.items():
                setattr(self.detector, name, value)
        return True

    @property
    def collecting_reference(self) -> bool:
        return bool(self.reference_target)

    @property
    def reference(self) -> np.ndarray | None:
        """The detector's reference (None before the first is ready)."""
        return self.detector.reference

    def start_reference(self, frames: int | None = None) -> int:
        """Take a new reference from the next ``frames`` frames (default ``config.reference_frames``), as the
        node's ``~/set_reference`` does: meanwhile frames are still processed against the old reference."""
        target = int(self.config.reference_frames if frames is None else frames)
        if target < 1:
            raise ValueError(f"start_reference: frames must be >= 1, got {frames!r}")
        self.reference_target = target
        self._reference_sum = None
        self.reference_count = 0
        return self.reference_target

    # -- frames ---------------------------------------------------------------------------------------------
    def check_frame(self, rgb: np.ndarray, encoding: str) -> None:
        """Raise :class:`FrameSkipped` for a frame the node skips (no colour, another camera's bit depth)."""
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise FrameSkipped("unsupported_encoding", f"{encoding} images have no colour (band ratios need R, G, B)")
        if rgb.shape[0] == 0 or rgb.shape[1] == 0:
            raise FrameSkipped("bad_image", f"the frame has no pixels ({rgb.shape[1]}x{rgb.shape[0]})")
        mismatch = bit_depth_mismatch(rgb.dtype, self.camera, encoding)
        if mismatch:
            raise FrameSkipped("camera_mismatch", mismatch)

    def add(self, rgb: np.ndarray, encoding: str = "rgb8"):
        """One frame: a :class:`~noise_shadow_ros.core.detect.DetectionResult`, or None while it went into
        the reference (with no reference to process it against). Raises :class:`FrameSkipped` for a frame the
        node skips."""
        self.check_frame(rgb, encoding)
        reference = self.detector.reference
        if self.reference_target:
            result = None
            if reference is not None and rgb.shape == reference.shape:
                result = self._process(rgb)
            try:
                self._add_reference_frame(rgb)
            except FrameSkipped as exc:
                exc.result = result
                raise
            return result
        if reference is None:
            return None
        if rgb.shape != reference.shape:
            # As many frames of one other size in a row as a reference takes: the camera's size is that one
            # (the reference came from stray frames, or the camera changed mode): take a new reference.
            same = self._other_shape == rgb.shape
            self._other_shape, self._other_count = rgb.shape, (self._other_count + 1 if same else 1)
            message = (f"frame {rgb.shape[1]}x{rgb.shape[0]} differs from the reference's "
                       f"{reference.shape[1]}x{reference.shape[0]}")
            if self._other_count >= max(1, int(self.config.reference_frames)):
                self._other_shape, self._other_count = None, 0
                self.start_reference()
                message += f"; {rgb.shape[1]}x{rgb.shape[0]} frames keep coming: taking a new reference from them"
            raise FrameSkipped("wrong_size", message)
        self._other_shape, self._other_count = None, 0
        return self._process(rgb)

    def _process(self, rgb: np.ndarray):
        try:
            result = self.detector.process(rgb)
        except ValueError as exc:
            raise FrameSkipped("bad_image", str(exc)) from None
        return apply_roi(result, self.roi, rgb)

    def diagnostics(self) -> dict[str, str]:
        """Where the calibration stands, for ``/diagnostics``."""
        return {"calibration_source": "lab"}

    def _add_reference_frame(self, rgb: np.ndarray) -> None:
        if self._reference_sum is not None and rgb.shape != self._reference_sum.shape:
            # The frames so far are not the camera's (one bad first frame, or the size changed): the reference
            # starts again from this frame, so that a stray frame never fixes the size of every later one.
            self._reference_sum = None
            self.reference_count = 0
        if self._reference_sum is None:
            self._reference_sum = np.zeros(rgb.shape, np.float64)
        self._reference_sum += rgb
        self.reference_count += 1
        if self.reference_count >= self.reference_target:
            frames = self.reference_count
            mean = self._reference_sum / frames
            self._reference_sum = None
            self.reference_target = 0
            if self._detector_frames != frames:
                self._build_detector(frames)
            try:
                self.detector.set_reference(mean)
            except ValueError as exc:  # the node reports it and collects a new reference
                self.start_reference(frames)
                raise FrameSkipped("reference_failed", f"{exc}; collecting a new reference") from None
            self._warm_up(rgb)
            self.reference_source = f"mean of {frames} frames"

    def _warm_up(self, sample: np.ndarray) -> None:
        """Run the detector once on a frame (result dropped) when a reference is ready: the first call builds
        the method's tables, which would otherwise delay the first published frame. Results of later frames do
        not depend on it."""
        try:
            self.detector.process(sample)
        except ValueError:
            pass



class SceneSession:
    """The scene calibration source: warm up on the first frames, then detect and keep learning.

    Parameters
    ----------
    config : DetectionConfig
        ``transfer``, ``warmup_frames``, ``calibration_state``, ``roi_mask``, ``confidence``,
        ``change_confidence`` (None: the same as confidence), ``postfilter``, ``reference_frames``.
    options : dict, optional
        Further :class:`~noise_shadow_ros.core.scene.pipeline.VideoPipeline` options (for tests and benches).

    The warm-up is :meth:`VideoPipeline.calibrate <noise_shadow_ros.core.scene.pipeline.VideoPipeline.calibrate>`
    on the first ``warmup_frames`` frames (they get no labels, as the lab path's reference frames); every later
    frame is :meth:`VideoPipeline.process`, whose learners update from it. The full scale (255 or 65535) comes from
    the first frame's type. With ``calibration_state`` the learned state is read at construction (an error names
    the file) and detection starts at the first frame.
    """

    source = "scene"

    def __init__(self, config: Any, options: Mapping | None = None):
        from noise_shadow_ros.core.scene.transfer import transfer_from_name

        self.config = config
        self.options = dict(options or {})
        try:
            self.transfer = transfer_from_name(config.transfer)
        except (ValueError, OSError) as exc:
            raise ValueError(f"parameter 'transfer': {exc}") from None
        self.roi = load_roi(config.roi_mask) if config.roi_mask else None
        self.pipeline = None
        self._warmup: list[np.ndarray] = []
        self.frames = 0
        self.noise_refreshes = 0
        self.last_refresh_frame: int | None = None
        self.resumed_from = ""
        self.reference_target = 0
        self.reference_count = 0
        self._reference_frames: list[np.ndarray] = []
        self.reference_source = "none"
        if config.calibration_state:
            from noise_shadow_ros.core.scene.state import STATE_FILE, load_scene_state

            state = Path(config.calibration_state) / STATE_FILE
            try:
                with np.load(state, allow_pickle=False) as data:
                    max_value = float(data["max_value"])
            except Exception as exc:
                raise ValueError(f"calibration_state {str(config.calibration_state)!r}: cannot read {state.name} "
                                 f"({exc})") from None
            self._build(max_value)
            load_scene_state(self.pipeline, config.calibration_state)
            self.resumed_from = str(config.calibration_state)
            self.reference_source = f"resumed from {self.resumed_from}"

    def _build(self, max_value: float) -> None:
        from noise_shadow_ros.core.scene.pipeline import VideoPipeline

        c = self.config
        self.pipeline = VideoPipeline(transfer=self.transfer, max_value=max_value, confidence=c.confidence,
                                      change_confidence=c.change_confidence, postfilter=c.postfilter,
                                      **self.options)
        self.pipeline.set_roi(self.roi)

    # -- settings and reference ---------------------------------------------------------------------------
    def settings(self) -> dict:
        return {name: getattr(self.config, name) for name in RUNTIME_SETTINGS}

    def apply_settings(self, **changes: Any) -> bool:
        """Change run-time settings before the next frame; the scene detector uses ``confidence``,
        ``change_confidence`` and ``postfilter`` (the others belong to the lab detector's methods and are kept
        for a later switch). Returns True if anything changed."""
        changed = changed_settings(self.config, changes)
        if not changed:
            return False
        for name in ("confidence", "change_confidence", "postfilter"):
            if name in changed:
                RULES[name].check(0.0 if name == "change_confidence" and changed[name] is None else changed[name])
        self.config = dataclasses.replace(self.config, **changed)
        if self.pipeline is not None:
            self.pipeline.confidence = float(self.config.confidence)
            self.pipeline.change_confidence = self.config.change_confidence
            self.pipeline.postfilter = bool(self.config.postfilter)
            self.pipeline._detector = None
        return True

    @property
    def calibrated(self) -> bool:
        return self.pipeline is not None and self.pipeline.calibrated

    @property
    def warming_up(self) -> bool:
        return not self.calibrated

    @property
    def collecting_reference(self) -> bool:
        return self.warming_up or bool(self.reference_target)

    @property
    def reference(self) -> np.ndarray | None:
        """The current shadow-free background (linear), None while warming up."""
        return self.pipeline.background.background if self.calibrated else None

    def start_reference(self, frames: int | None = None) -> int:
        """Re-initialise the shadow-free background from the temporal median of the next ``frames`` frames
        (default ``reference_frames``), keeping the learned noise and shadow lines (``~/set_reference``); while
        warming up the warm-up takes the reference anyway."""
        target = int(self.config.reference_frames if frames is None else frames)
        if target < 1:
            raise ValueError(f"start_reference: frames must be >= 1, got {frames!r}")
        if self.warming_up:
            return int(self.config.warmup_frames) - len(self._warmup)
        self.reference_target = target
        self.reference_count = 0
        self._reference_frames = []
        return target

    # -- frames ---------------------------------------------------------------------------------------------
    def check_frame(self, rgb: np.ndarray, encoding: str) -> None:
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise FrameSkipped("unsupported_encoding", f"{encoding} images have no colour (band ratios need R, G, B)")
        if rgb.shape[0] == 0 or rgb.shape[1] == 0:
            raise FrameSkipped("bad_image", f"the frame has no pixels ({rgb.shape[1]}x{rgb.shape[0]})")
        if not (np.issubdtype(rgb.dtype, np.integer) and rgb.dtype.itemsize <= 2):
            raise FrameSkipped("unsupported_encoding", f"{encoding}: the scene calibration reads 8- or 16-bit frames")
        if self.roi is not None and self.roi.shape != rgb.shape[:2]:
            raise FrameSkipped("wrong_size", f"frame {rgb.shape[1]}x{rgb.shape[0]} differs from the roi_mask's "
                                             f"{self.roi.shape[1]}x{self.roi.shape[0]}")

    def add(self, rgb: np.ndarray, encoding: str = "rgb8"):
        """One frame: a :class:`~noise_shadow_ros.core.detect.DetectionResult`, or None while it went into the
        warm-up. Raises :class:`FrameSkipped` for a frame the session skips."""
        self.check_frame(rgb, encoding)
        if not self.calibrated:
            return self._warm_up(rgb)
        background = self.pipeline.background.background
        if rgb.shape != background.shape:
            raise FrameSkipped("wrong_size", f"frame {rgb.shape[1]}x{rgb.shape[0]} differs from the reference's "
                                             f"{background.shape[1]}x{background.shape[0]}")
        if self.pipeline.max_value != (65535.0 if rgb.dtype == np.uint16 else 255.0):
            raise FrameSkipped("camera_mismatch", f"frames are {encoding} but the scene calibration was learned "
                                                  f"on {'16' if self.pipeline.max_value > 255 else '8'}-bit frames")
        result = self._process(rgb)
        if self.reference_target:
            self._reference_frames.append(self.pipeline.linear(self.pipeline.encoded(rgb)))
            self.reference_count += 1
            if self.reference_count >= self.reference_target:
                self.pipeline.background.initialise(self._reference_frames)
                self.reference_source = f"median of {self.reference_count} frames (scene noise and shadow lines kept)"
                self._reference_frames, self.reference_target, self.reference_count = [], 0, 0
        return result

    def _warm_up(self, rgb: np.ndarray):
        if self._warmup and rgb.shape != self._warmup[0].shape:
            raise FrameSkipped("wrong_size", f"warm-up frame {rgb.shape[1]}x{rgb.shape[0]} differs from the earlier "
                                             f"ones' {self._warmup[0].shape[1]}x{self._warmup[0].shape[0]}")
        if self._warmup and rgb.dtype != self._warmup[0].dtype:
            raise FrameSkipped("camera_mismatch", f"warm-up frame of {rgb.dtype} after {self._warmup[0].dtype} ones")
        self._warmup.append(np.array(rgb, copy=True))
        if len(self._warmup) < int(self.config.warmup_frames):
            return None
        frames, self._warmup = self._warmup, []
        self._build(65535.0 if frames[0].dtype == np.uint16 else 255.0)
        try:
            self.pipeline.calibrate(frames)
        except ValueError as exc:  # e.g. no static pixels: warm up again on the next frames
            self.pipeline = None
            raise FrameSkipped("warmup_failed", f"scene calibration failed ({exc}); warming up again") from None
        self.reference_source = f"median of {len(frames)} warm-up frames"
        return None

    def _process(self, rgb: np.ndarray):
        from noise_shadow_ros.core.detect.detector import DetectionResult

        pipeline = self.pipeline
        t0 = time.perf_counter()
        pipeline.keep_shadow_reference = True   # the reference at the shadow pixels only, not a full copy
        noise_before = pipeline.encoded_noise
        try:
            labels = pipeline.process(rgb)
        except ValueError as exc:
            raise FrameSkipped("bad_image", str(exc)) from None
        self.frames += 1
        if pipeline.encoded_noise is not noise_before:
            self.noise_refreshes += 1
            self.last_refresh_frame = self.frames
        change = labels == LABEL_CHANGE
        shadow = labels == LABEL_SHADOW
        shadow_free = np.array(rgb, copy=True)
        if np.any(shadow):
            # the shadow-free value in the frame's exposure: the reference times the frame's gain, encoded (4.20)
            lit = pipeline.transfer.encode(pipeline.last_shadow_reference * np.asarray(pipeline.last_gain, np.float32),
                                           pipeline.max_value)
            info = np.iinfo(rgb.dtype)
            shadow_free[shadow] = np.clip(np.rint(lit), info.min, info.max).astype(rgb.dtype)
        stats: dict = {}
        _label_stats(stats, labels, self.roi)
        stats["time_total_ms"] = 1e3 * (time.perf_counter() - t0)
        stats["confidence"] = float(pipeline.confidence)
        stats["change_confidence"] = float(pipeline.confidence if pipeline.change_confidence is None
                                           else pipeline.change_confidence)
        return DetectionResult(labels=labels, change_mask=change, shadow_mask=shadow, shadow_free=shadow_free,
                               stats=stats)

    # -- learning state -------------------------------------------------------------------------------------
    def diagnostics(self) -> dict[str, str]:
        """Where learning stands, for ``/diagnostics``: warming up or learning, the noise bins filled per channel,
        the shadow lines learned, the last noise refresh, the learned gain."""
        out = {"calibration_source": "scene", "transfer": self.transfer.name}
        if not self.calibrated:
            out["learning"] = f"warming up {len(self._warmup)}/{int(self.config.warmup_frames)}"
            return out
        pipeline = self.pipeline
        out["learning"] = f"resumed from {self.resumed_from}, learning" if self.resumed_from else "learning"
        estimator = pipeline.noise_estimator
        filled = (estimator._w >= estimator.min_count).sum(axis=1)
        noise = pipeline.encoded_noise
        out["noise_bins_filled"] = " ".join(
            f"{name} {int(filled[c])}/{estimator.bins}" for c, name in enumerate(estimator.channels))
        out["noise_model_bins"] = " ".join(f"{name} {len(noise.centres[c])}" for c, name in enumerate(noise.channels))
        out["noise_windows"] = str(estimator.windows)
        summary = pipeline.shadow.summary()
        out["shadow_lines_learned"] = str(summary["populated_bins"])
        out["shadow_updates"] = str(summary["updates"])
        out["shadow_ratio_grey"] = " ".join(f"{v:.3f}" for v in summary["ratio_grey"])
        out["last_noise_refresh"] = ("none yet" if self.last_refresh_frame is None else
                                     f"frame {self.last_refresh_frame} ({self.noise_refreshes} refreshes)")
        out["gain"] = " ".join(f"{g:.3f}" for g in np.asarray(pipeline.last_gain, float))
        out["frames_detected"] = str(self.frames)
        return out

    def save(self, folder: str | os.PathLike, camera: Mapping | None = None) -> dict:
        """Write the learned noise and illuminant profiles (``scene-estimated``) and the state to resume from
        (:func:`~noise_shadow_ros.core.scene.state.save_scene_state`, each file atomically)."""
        from noise_shadow_ros.core.scene.state import save_scene_state

        if not self.calibrated:
            raise ValueError(f"nothing learned yet: warming up ({len(self._warmup)}/{int(self.config.warmup_frames)} "
                             f"frames)")
        return save_scene_state(self.pipeline, folder, dict(camera) if camera else None)


# ------------------------------------------------------------------------------------------ configuration
@dataclass
class DetectionConfig:
    """The detection node's settings after its parameter semantics: what a frame is processed with.

    ``change_confidence`` is None for "the same as ``confidence``" (the node's ``change_confidence: 0``).
    ``noise_profile`` / ``illuminant_profile`` are None in the scene calibration. ``ignored`` lists parameters of
    the file the node does not know (rclpy ignores undeclared parameters).
    """

    noise_profile: Path | None
    illuminant_profile: Path | None
    method: str
    confidence: float
    change_confidence: float | None
    lines: str
    postfilter: bool
    change_test: str
    change_min_area: int
    reference_frames: int = 10
    reference_image: str = ""
    image_topic: str = "image_raw"
    parameter_set: str = ""
    calibration_source: str = "lab"
    transfer: str = "srgb"
    warmup_frames: int = 100
    calibration_state: str = ""
    save_calibration_to: str = ""
    roi_mask: str = ""
    compressed: bool = False
    decision_steps: str = ""
    ignored: list = field(default_factory=list)

    #: Parameters of the node that have no meaning offline (accepted and ignored, as the node's DDS settings).
    LIVE_ONLY = frozenset({"autostart", "qos", "qos_depth", "output_qos", "output_qos_depth", "record",
                           "use_sim_time"})

    @classmethod
    def from_parameters(cls, parameters: Mapping[str, Any]) -> "DetectionConfig":
        """Apply the node's rules (:data:`~noise_shadow_ros.core.detect.parameters.RULES`) to ``parameters``.

        ``profile`` names a parameter set (a name in ``config/profiles`` or a path): its profiles and detection
        settings are the defaults; ``noise_profile`` / ``illuminant_profile`` and each detection setting given
        here win over the set's. With ``calibration_source: scene`` no profile is needed, and without a set the
        detection settings default to the scene calibration's own (:data:`SCENE_DEFAULTS`). Bad values raise
        ``ValueError`` naming the parameter.
        """
        from noise_shadow_ros.core import parameter_sets
        from noise_shadow_ros.core.detect import SHADOW_CLASSIFIERS

        values = {**PARAMETER_DEFAULTS, **{k: v for k, v in parameters.items() if k in PARAMETER_DEFAULTS}}
        ignored = sorted(k for k in parameters if k not in PARAMETER_DEFAULTS and k not in cls.LIVE_ONLY)

        def given(name: str) -> Any:
            return RULES[name].check(values[name])

        source = given("calibration_source")
        profile = given("profile")
        parameter_set = None
        if profile:
            parameter_set = parameter_sets.load_parameter_set(profile, methods=sorted(SHADOW_CLASSIFIERS))
        defaults = detection_defaults(source, parameter_set)

        def pick(name: str) -> Any:
            value = defaults[name] if values[name] is None else values[name]
            if name == "change_confidence" and value is None:
                value = 0.0
            return RULES[name].check(value)

        noise_path = illuminant_path = None
        if source == "lab":
            noise, illuminant = parameter_sets.resolve_profile_paths(
                parameter_set, given("noise_profile"), given("illuminant_profile"))
            noise_path, illuminant_path = Path(noise), Path(illuminant)
        change = pick("change_confidence")
        image_topic = values["image_topic"]
        if not isinstance(image_topic, str):
            raise ValueError(f"parameter 'image_topic': expected a string, got {image_topic!r}")
        compressed = values["compressed"]
        if not isinstance(compressed, bool):
            raise ValueError(f"parameter 'compressed': expected true or false, got {compressed!r}")
        return cls(
            noise_profile=noise_path, illuminant_profile=illuminant_path,
            method=pick("method"), confidence=pick("confidence"), change_confidence=change if change > 0 else None,
            lines=pick("lines"), postfilter=pick("postfilter"), change_test=pick("change_test"),
            change_min_area=pick("change_min_area"), reference_frames=given("reference_frames"),
            reference_image=given("reference_image"), image_topic=image_topic,
            parameter_set=parameter_set.name if parameter_set else "", calibration_source=source,
            transfer=given("transfer"), warmup_frames=given("warmup_frames"),
            calibration_state=given("calibration_state"), save_calibration_to=given("save_calibration_to"),
            roi_mask=given("roi_mask"), compressed=compressed, decision_steps=given("decision_steps"),
            ignored=ignored,
        )

    def load_profiles(self):
        """``(noise, illuminant)`` profiles, checked to belong to one camera (as the node's configure does)."""
        from noise_shadow_ros.core.illuminant.profile import IlluminantProfile
        from noise_shadow_ros.core.noise.profile import NoiseProfile
        from noise_shadow_ros.core.profile_io import same_camera

        if self.noise_profile is None or self.illuminant_profile is None:
            raise ValueError("the scene calibration has no profiles to load")
        noise = NoiseProfile.load(self.noise_profile)
        illuminant = IlluminantProfile.load(self.illuminant_profile)
        ok, reason = same_camera(illuminant.camera, noise.camera)
        if not ok:
            raise ValueError(f"the illuminant profile {str(self.illuminant_profile)!r} is for another camera than "
                             f"the noise profile {str(self.noise_profile)!r}: {reason}")
        return noise, illuminant

    def settings(self) -> dict:
        """The detection settings as a plain dict (for reports)."""
        out = dataclasses.asdict(self)
        for name in ("noise_profile", "illuminant_profile"):
            out[name] = "" if out[name] is None else str(out[name])
        return out


def open_session(config: DetectionConfig, noise: Any = None, illuminant: Any = None, camera: Mapping | None = None,
                 options: Mapping | None = None):
    """The session of ``config.calibration_source``: a :class:`SceneSession`, or a :class:`DetectionSession` on
    the given profiles (loaded from ``config`` when not given)."""
    if config.calibration_source not in CALIBRATION_SOURCES:
        raise ValueError(f"parameter 'calibration_source': must be one of {', '.join(CALIBRATION_SOURCES)}, got "
                         f"{config.calibration_source!r}")
    if config.calibration_source == "scene":
        return SceneSession(config, options)
    if noise is None or illuminant is None:
        noise, illuminant = config.load_profiles()
    return DetectionSession(noise, illuminant, config, camera)
