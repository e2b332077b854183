"""The scene calibration source of the detection session (core/detect/session.py), the region of interest, saving and
resuming what was learned, the settings' rules, compressed input and the overlay."""
from __future__ import annotations

import numpy as np
import pytest

from noise_shadow_ros.core.detect.session import DetectionConfig, FrameSkipped, SceneSession, open_session

WARMUP = 8


def scene_frames(n=24, seed=0, size=(64, 48)):
    """A textured static scene (8-bit, sRGB-like values) with camera noise; from frame 12 a red object moves right
    and a cast shadow (the same surface at 45 % of its value, every channel alike) moves left. Returns the frames and
    the object's and the shadow's masks per frame."""
    import cv2

    w, h = size
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.uniform(70, 200, (h, w, 3)).astype(np.float32), (0, 0), 2)
    frames, objects, shadows = [], [], []
    for k in range(n):
        f = base + rng.normal(0, 1.5, base.shape)
        obj = np.zeros((h, w), bool)
        sha = np.zeros((h, w), bool)
        if k >= 12:
            x = 3 + 2 * (k - 12)
            sha[30:44, w - 22 - x: w - 6 - x] = True
            f[sha] = f[sha] * 0.45
            obj[6:22, x:x + 14] = True
            f[obj] = (200, 30, 30)
        frames.append(np.clip(np.round(f), 0, 255).astype(np.uint8))
        objects.append(obj)
        shadows.append(sha)
    return frames, objects, shadows


def _config(**changes):
    parameters = {"calibration_source": "scene", "warmup_frames": WARMUP, **changes}
    return DetectionConfig.from_parameters(parameters)


def test_scene_config_needs_no_profile_and_takes_the_scene_defaults():
    config = _config()
    assert config.noise_profile is None and config.illuminant_profile is None
    assert (config.confidence, config.change_confidence, config.postfilter) == (2.0, 4.0, True)
    assert isinstance(open_session(config), SceneSession)
    with pytest.raises(ValueError, match="'transfer'"):
        open_session(_config(transfer="gamma:-1"))
    with pytest.raises(ValueError, match="'warmup_frames'"):
        _config(warmup_frames=4)
    with pytest.raises(ValueError, match="'calibration_source'"):
        _config(calibration_source="chart")
    with pytest.raises(ValueError, match="no profiles"):
        DetectionConfig.from_parameters({"calibration_source": "lab"})


def test_scene_session_warms_up_then_tells_objects_from_shadows():
    frames, objects, shadows = scene_frames()
    session = open_session(_config())
    results = [session.add(f) for f in frames]
    assert all(r is None for r in results[:WARMUP]) and all(r is not None for r in results[WARMUP:])
    assert session.diagnostics()["learning"] == "learning"
    for k in range(16, len(frames)):
        labels = results[k].labels
        assert np.mean(labels[objects[k]] == 255) > 0.9, k
        assert np.mean(labels[shadows[k]] == 255) < 0.1, k        # the cast shadow is not reported as change
        assert np.mean(labels[shadows[k]] == 50) > 0.8, k
        assert np.mean(labels[~objects[k] & ~shadows[k]] == 255) < 0.02, k
        # shadow-free (4.20): inside the shadow close to the frame without it
        assert np.abs(results[k].shadow_free[shadows[k]].astype(float) - frames[5][shadows[k]]).mean() < 12
    # a frame of another size is skipped with its cause, and the session goes on
    with pytest.raises(FrameSkipped) as info:
        session.add(frames[0][:40])
    assert info.value.cause == "wrong_size"
    with pytest.raises(FrameSkipped) as info:
        session.add(frames[0][..., 0])
    assert info.value.cause == "unsupported_encoding"
    assert session.add(frames[-1]) is not None


def test_roi_nothing_outside_is_labelled_learned_or_counted(tmp_path):
    import cv2

    frames, objects, shadows = scene_frames()
    roi = np.zeros(frames[0].shape[:2], np.uint8)
    roi[:, 32:] = 255                          # watch the right half only
    cv2.imwrite(str(tmp_path / "ROI.bmp"), roi)
    session = open_session(_config(roi_mask=str(tmp_path / "ROI.bmp")))
    whole = open_session(_config())
    for k, f in enumerate(frames):
        result, reference = session.add(f), whole.add(f)
        if result is None:
            continue
        assert not result.labels[:, :32].any() and not result.change_mask[:, :32].any()
        assert not result.shadow_mask[:, :32].any()
        assert np.array_equal(result.shadow_free[:, :32], f[:, :32])
        inside = result.labels[:, 32:]
        assert result.stats["pixels_watched"] == inside.size
        assert result.stats["fraction_change"] == pytest.approx(np.mean(inside == 255))
    # the background outside the ROI took no frame's values there (only the scene's global drift, seen inside)
    warm = open_session(_config(roi_mask=str(tmp_path / "ROI.bmp")))
    for f in frames[:WARMUP]:
        warm.add(f)
    left = (slice(None), slice(0, 32))
    np.testing.assert_allclose(session.pipeline.background.background[left], warm.pipeline.background.background[left],
                               rtol=2e-3)
    # the scene noise is learned inside only: with three quarters of the view far noisier, the ROI session still
    # finds the watched quarter's 1.5 DN while the whole-frame session's curve is pulled up
    rng = np.random.default_rng(5)
    noisy = []
    for f in frames[:WARMUP]:
        g = f.astype(np.float32)
        g[:, :48] += rng.normal(0, 8.0, g[:, :48].shape)
        noisy.append(np.clip(np.round(g), 0, 255).astype(np.uint8))
    quarter = np.zeros(frames[0].shape[:2], np.uint8)
    quarter[:, 48:] = 1
    cv2.imwrite(str(tmp_path / "quarter.png"), quarter)
    few = {"noise_options": {"min_count": 20}}   # a quarter of 64x48 fills few pixel-windows per value bin
    inside = open_session(_config(roi_mask=str(tmp_path / "quarter.png")), options=few)
    everywhere = open_session(_config(), options=few)
    for f in noisy:
        inside.add(f), everywhere.add(f)
    sigma_inside = float(inside.pipeline.encoded_noise.sigma_temporal(1, 130.0))
    sigma_everywhere = float(everywhere.pipeline.encoded_noise.sigma_temporal(1, 130.0))
    assert 1.0 < sigma_inside < 2.2 and sigma_everywhere > 4.0, (sigma_inside, sigma_everywhere)
    # the whole frame's labels inside the ROI agree with the ROI session's at most pixels (learning differs only
    # by what each saw)
    assert np.mean(whole.add(frames[-1]).labels[:, 40:] == session.add(frames[-1]).labels[:, 40:]) > 0.95
    with pytest.raises(ValueError, match="roi_mask"):
        open_session(_config(roi_mask=str(tmp_path / "missing.bmp")))


def test_save_and_resume_gives_the_labels_of_the_session_that_kept_going(tmp_path):
    from noise_shadow_ros.core.illuminant.profile import IlluminantProfile
    from noise_shadow_ros.core.noise.profile import NoiseProfile

    frames, _, _ = scene_frames(n=28)
    session = open_session(_config())
    with pytest.raises(ValueError, match="warming up"):
        session.save(tmp_path / "early")
    for f in frames[:16]:
        session.add(f)
    written = session.save(tmp_path / "state")
    assert set(written) == {"scene_noise", "noise_profile", "illuminant_profile", "state"}
    noise = NoiseProfile.load(written["noise_profile"])
    assert noise.provenance["source"] == "scene-estimated"
    illuminant = IlluminantProfile.load(written["illuminant_profile"])
    assert illuminant.provenance["source"] == "scene-estimated"
    grey = np.full(3, 128.0)
    np.testing.assert_allclose(illuminant.interpolated.ambient / illuminant.interpolated.lit,
                               session.pipeline.shadow.shadow_ratio(illuminant.interpolated.lit), rtol=1e-6)
    assert 0 < float(session.pipeline.shadow.shadow_ratio(grey)[1]) < 1
    resumed = open_session(_config(calibration_state=str(tmp_path / "state")))
    assert resumed.calibrated and "resumed" in resumed.diagnostics()["learning"]
    for name in ("attached_share", "shadow_direction", "shadow"):   # every learner's state came back
        for key, value in getattr(session.pipeline, name).state_arrays().items():
            np.testing.assert_array_equal(getattr(resumed.pipeline, name).state_arrays()[key], value, err_msg=key)
    for f in frames[16:]:
        a, b = session.add(f), resumed.add(f)
        assert b is not None
        np.testing.assert_array_equal(a.labels, b.labels)
        np.testing.assert_array_equal(a.shadow_free, b.shadow_free)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "scene_state.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="calibration_state"):
        open_session(_config(calibration_state=str(tmp_path / "broken")))
    with pytest.raises(ValueError, match="transfer"):
        open_session(_config(calibration_state=str(tmp_path / "state"), transfer="linear"))


def test_set_reference_in_the_scene_calibration_takes_a_new_background_and_keeps_the_noise():
    frames, _, _ = scene_frames(n=20)
    session = open_session(_config(reference_frames=3))
    for f in frames[:WARMUP]:
        session.add(f)
    noise = session.pipeline.encoded_noise
    assert session.start_reference() == 3 and session.collecting_reference
    for f in frames[WARMUP:WARMUP + 3]:
        assert session.add(f) is not None      # still detected against the old background meanwhile
    assert not session.collecting_reference and "median of 3" in session.reference_source
    assert session.pipeline.encoded_noise is noise


def test_runtime_settings_reach_the_scene_detector():
    frames, objects, _ = scene_frames()
    session = open_session(_config())
    for f in frames[:WARMUP]:
        session.add(f)
    assert session.apply_settings(confidence=3.0, change_confidence=None)
    assert session.pipeline.confidence == 3.0 and session.pipeline.change_confidence is None
    with pytest.raises(ValueError, match="confidence"):
        session.apply_settings(confidence=-1.0)
    with pytest.raises(ValueError, match="not run-time"):
        session.apply_settings(transfer="linear")


# ------------------------------------------------------------------------------------------ compressed input
def test_compressed_format_strings_as_image_transport_writes_them():
    from noise_shadow_ros.ros.image_conversion import compressed_format

    assert compressed_format("bgr8; jpeg compressed bgr8") == ("jpeg", "rgb8")
    assert compressed_format("rgb16; png compressed bgr16") == ("png", "rgb16")
    assert compressed_format("mono8; png compressed mono8") == ("png", "mono8")
    assert compressed_format("JPG") == ("jpeg", "")
    with pytest.raises(ValueError, match="format"):
        compressed_format("rgb8; theora compressed rgb8")


def test_compressed_round_trip_and_a_corrupt_jpeg_gives_a_cause():
    pytest.importorskip("sensor_msgs")
    from noise_shadow_ros.ros.detection_outputs import input_to_rgb
    from noise_shadow_ros.ros.image_conversion import rgb_to_compressed

    frames, _, _ = scene_frames(n=1)
    rgb = frames[0]
    png = rgb_to_compressed(rgb, codec="png")
    assert png.format == "rgb8; png compressed bgr8"
    decoded, encoding = input_to_rgb(png)
    assert encoding == "rgb8" and np.array_equal(decoded, rgb)
    deep = (rgb.astype(np.uint16) * 257)
    decoded, encoding = input_to_rgb(rgb_to_compressed(deep, codec="png"))
    assert encoding == "rgb16" and np.array_equal(decoded, deep)
    jpeg = rgb_to_compressed(rgb, codec="jpeg", quality=95)
    decoded, encoding = input_to_rgb(jpeg)
    assert encoding == "rgb8" and np.abs(decoded.astype(int) - rgb).mean() < 3
    # truncated: no end-of-image marker; garbage: not decodable at all
    jpeg.data = bytes(jpeg.data)[: len(jpeg.data) // 2]
    with pytest.raises(ValueError, match="truncated"):
        input_to_rgb(jpeg)
    jpeg.data = b"\xff\xd8 this is not a jpeg \xff\xd9"
    with pytest.raises(ValueError, match="cannot decode"):
        input_to_rgb(jpeg)


def test_overlay_tints_change_red_and_shadow_blue_and_keeps_the_rest():
    from noise_shadow_ros.ros.detection_outputs import overlay_rgb

    rgb = np.full((4, 4, 3), 100, np.uint8)
    labels = np.zeros((4, 4), np.uint8)
    labels[0, 0], labels[1, 1], labels[2, 2] = 255, 50, 170
    out = overlay_rgb(rgb, labels)
    assert out.dtype == np.uint8 and out.shape == rgb.shape
    assert out[0, 0, 0] > 150 and out[0, 0, 2] < 60           # red
    assert out[1, 1, 2] > 150 and out[1, 1, 0] < 60           # blue
    assert np.array_equal(out[2, 2], rgb[2, 2]) and np.array_equal(out[3, 3], rgb[3, 3])
    assert overlay_rgb((rgb.astype(np.uint16) * 257), labels)[3, 3].tolist() == [100, 100, 100]


def test_decision_steps_reach_the_lab_detector_and_bad_names_are_refused():
    config = DetectionConfig.from_parameters({"profile": "indoor_halogen", "decision_steps": "hull, enclosed_holes"})
    session = open_session(config)
    assert session.detector.steps == ("enclosed_holes", "hull")
    with pytest.raises(ValueError, match="'decision_steps': below_umbra not among enclosed_holes, hull"):
        DetectionConfig.from_parameters({"profile": "indoor_halogen", "decision_steps": "below_umbra"})


def test_the_pipeline_keeps_the_reference_at_its_shadow_pixels_from_before_the_update():
    """The session's shadow-free image (4.20) reads the reference at the shadow pixels as it was before the frame's
    background update, kept by the pipeline at those pixels only (no full copy of the background a frame)."""
    from noise_shadow_ros.core.scene.pipeline import LABEL_SHADOW, VideoPipeline

    frames, _, shadows = scene_frames()
    pipeline = VideoPipeline(transfer="srgb")
    pipeline.calibrate(frames[:WARMUP])
    pipeline.process(frames[WARMUP])
    assert pipeline.last_shadow_reference is None          # off unless asked for
    pipeline.keep_shadow_reference = True
    seen = 0
    for k in range(WARMUP + 1, len(frames)):
        before = pipeline.background.background.copy()
        labels = pipeline.process(frames[k])
        shadow = labels == LABEL_SHADOW
        np.testing.assert_array_equal(pipeline.last_shadow_reference, before[shadow])
        seen += int(shadow.sum())
    assert seen > 100


def test_the_attached_steps_counts_are_saved_and_resumed(tmp_path):
    """The attached-shadow step's running counts (SweptShare: what a flat swept pixel in this scene usually is)
    are part of the saved scene state; a state written before they were saved resumes with fresh counts."""
    import zipfile

    from noise_shadow_ros.core.scene.pipeline import VideoPipeline
    from noise_shadow_ros.core.scene.state import STATE_FILE, load_scene_state, save_scene_state

    frames, _, _ = scene_frames()
    pipeline = VideoPipeline(transfer="srgb")
    pipeline.calibrate(frames[:WARMUP])
    pipeline.attached_share.cast, pipeline.attached_share.object = 123.5, 7.25
    assert pipeline.attached_share.flat_is_shadow() is False     # below min_evidence (200)
    pipeline.attached_share.update(150, 0)
    assert pipeline.attached_share.flat_is_shadow() is True
    expected = (pipeline.attached_share.cast, pipeline.attached_share.object)
    save_scene_state(pipeline, tmp_path / "state")
    resumed = VideoPipeline(transfer="srgb")
    load_scene_state(resumed, tmp_path / "state")
    assert (resumed.attached_share.cast, resumed.attached_share.object) == expected
    assert resumed.attached_share.flat_is_shadow() is True
    # an older state (no counts): resumes, with the counts of a fresh pipeline
    older = tmp_path / "older"
    older.mkdir()
    for f in (tmp_path / "state").iterdir():
        (older / f.name).write_bytes(f.read_bytes())
    with np.load(tmp_path / "state" / STATE_FILE, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if not k.startswith("attached_")}
    np.savez(older / STATE_FILE, **arrays)
    assert not any(n.startswith("attached_") for n in zipfile.ZipFile(older / STATE_FILE).namelist())
    fresh = VideoPipeline(transfer="srgb")
    load_scene_state(fresh, older)
    assert (fresh.attached_share.cast, fresh.attached_share.object) == (0.0, 0.0)
