"""``noise-shadow noise measure`` / ``plot`` on small simulated image folders."""
from __future__ import annotations

import json

import cv2
import pytest

from noise_shadow_ros.cli import main
from noise_shadow_ros.core.noise.profile import NoiseProfile


def _write_levels(root):
    from noise_shadow_ros.sim import camera_preset, flat_scene

    cam = camera_preset("i400_ccd", black_level_dn=8)
    scene = flat_scene(cam, levels=4, frames=8, size=(160, 120), seed=1)  # enough pixels for the 6 % bound
    dirs = []
    for i, lv in enumerate(scene.levels):
        d = root / f"lit{i}"
        d.mkdir()
        for k, f in enumerate(lv.frames):
            cv2.imwrite(str(d / f"{k:03d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
        dirs.append(str(d))
    dark = root / "dark"
    dark.mkdir()
    for k, f in enumerate(scene.dark[-1].frames):  # dark frames at the nominal exposure
        cv2.imwrite(str(dark / f"{k:03d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    return cam, dirs, str(dark)


def test_measure_and_plot(tmp_path, capsys):
    cam, lit, dark = _write_levels(tmp_path)
    out = tmp_path / "profile.yaml"
    code = main(["noise", "measure", *lit, "--dark", dark, "--out", str(out), "--regions", "4,4,156,116",
                 "--camera-name", "sim", "--temperature", "29", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    k_true = cam.truth()["emva1288"]["K_dn_per_e"]
    for c, name in enumerate("RGB"):
        assert summary["system_gain_dn_per_e"][name] == pytest.approx(k_true[c], rel=0.06)
    assert summary["frames_used"] == [8] * 5 and summary["frames_needed"] > 8
    prof = NoiseProfile.load(out)
    assert prof.camera["name"] == "sim" and prof.temperature_c == 29.0
    fig = tmp_path / "fig.png"
    assert main(["noise", "plot", str(out), "--out", str(fig)]) == 0
    image = cv2.imread(str(fig))
    assert image is not None and image.shape[0] > 400


def test_measure_errors(tmp_path, capsys):
    cam, lit, dark = _write_levels(tmp_path)
    assert main(["noise", "measure", *lit, "--out", str(tmp_path / "p.yaml")]) == 2
    assert "--dark" in capsys.readouterr().err
    assert main(["noise", "measure", lit[0], "--dark", dark, "--out", str(tmp_path / "p.yaml"),
                 "--regions", "1,2,3"]) == 2
    assert "--regions" in capsys.readouterr().err
