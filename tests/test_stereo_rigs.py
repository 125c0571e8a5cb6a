"""End to end on rendered pairs from many rigs, not only the default one: focal
length, baseline, toe-in (parallel to strongly converging), distortion, distance,
target size, noise, blur, spurious blobs and hidden targets all vary. The tool and
the cube must be found whenever ≥ 4 of their targets are seen in both images, with
the pose within a few predicted standard deviations of the truth."""

from __future__ import annotations

import numpy as np
import pytest
from dpc_stereo.pipeline import StereoLocator
from dpc_stereo.render import ImagingSpec, RigSpec
from dpc_stereo.scenes import random_scene, render_scene, seen_in_both

from dpc.spatial import invert, rotation_angle_deg

VARIANTS = {
    # name: (rig, imaging, distance range, target diameters range)
    "parallel_wide": (
        RigSpec(
            image_size=(1024, 768),
            focal_mm=6.0,
            pixel_um=4.8,
            baseline_mm=250.0,
            toe_in_deg=0.0,
            distortion_left=(-0.25, 0.08, 0.0, 0.0, 0.0),
            distortion_right=(-0.24, 0.07, 0.0, 0.0, 0.0),
        ),
        ImagingSpec(),
        (1000.0, 1400.0),
        (7.0, 9.0),
    ),
    "converging_tele": (
        RigSpec(
            image_size=(1024, 768), focal_mm=16.0, pixel_um=8.0, baseline_mm=700.0, toe_in_deg=11.0
        ),
        ImagingSpec(psf_sigma_px=1.3, read_noise=1.5),
        (1700.0, 2200.0),
        (6.0, 9.0),
    ),
    "short_baseline_noisy": (
        RigSpec(
            image_size=(1024, 768), focal_mm=8.0, pixel_um=5.0, baseline_mm=150.0, toe_in_deg=3.0
        ),
        ImagingSpec(read_noise=2.5, shot_gain=0.08),
        (1100.0, 1500.0),
        (8.0, 9.0),
    ),
    "no_distortion_sharp": (
        RigSpec(
            image_size=(1024, 768),
            focal_mm=10.0,
            pixel_um=5.5,
            baseline_mm=450.0,
            toe_in_deg=7.0,
            distortion_left=(0, 0, 0, 0, 0),
            distortion_right=(0, 0, 0, 0, 0),
        ),
        ImagingSpec(psf_sigma_px=0.5),
        (1300.0, 1800.0),
        (6.0, 8.0),
    ),
    "strong_toe_in_dim": (
        RigSpec(
            image_size=(1024, 768),
            focal_mm=12.0,
            pixel_um=6.0,
            baseline_mm=900.0,
            toe_in_deg=16.0,
            misalign_deg=(0.8, -0.5, 1.2),
            distortion_left=(-0.15, 0.2, 0.001, -0.001, 0.0),
        ),
        ImagingSpec(target_level=120.0),
        (1400.0, 1900.0),
        (6.0, 9.0),
    ),
}


@pytest.mark.parametrize("name", sorted(VARIANTS))
@pytest.mark.parametrize("seed", [0, 1])
def test_rig_variant(name: str, seed: int) -> None:
    rig, imaging, dist, diam = VARIANTS[name]
    rng = np.random.default_rng([seed, len(name)])
    scene = random_scene(rig, rng, dist, diam, None, (1, 3), hide=1)
    pair = render_scene(rig, scene, imaging, seed=seed)
    loc = StereoLocator(rig.calibration(), list(scene.models.values()), threads=1)
    result = loc.process(pair.left, pair.right)
    truth = scene.poses()
    for model in ("tool", "cube"):
        seen = seen_in_both(pair.truth, model)  # measurably (not edge-on) in both images
        drawn = seen_in_both(pair.truth, model, min_minor_px=0.0)
        if len(seen) < 4:
            continue
        assert model in result.poses, (name, model, result.failures.get(model), len(seen))
        pose = result.poses[model]
        assert set(pose.used.tolist()) <= set(drawn)
        assert len(pose.used) >= len(seen) - 1  # at most one seen target dropped as an outlier
        E = invert(truth[model]) @ pose.pose
        dp = float(np.linalg.norm(E[:3, 3]))
        da = rotation_angle_deg(E[:3, :3])
        sp = float(np.linalg.norm(pose.sigma_position_mm))
        sr = float(np.linalg.norm(pose.sigma_rotation_deg))
        assert dp < max(0.03, 5 * sp), (name, model, dp, sp)
        assert da < max(0.01, 5 * sr), (name, model, da, sr)
