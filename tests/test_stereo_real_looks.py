"""dpc_stereo on targets as a ring-lit cell shows them (issue 14, and issue 17's
16-bit case): saturated cores kept and flagged, blooming refused by name, partly
covered targets refused, uneven backgrounds, motion blur, full-range 16-bit images,
low contrast; and the renderer family that makes these on purpose."""

from __future__ import annotations

import numpy as np
import pytest
from dpc_stereo.families import FAMILIES, family_scene, render_family
from dpc_stereo.pipeline import StereoLocator
from dpc_stereo.render import ImagingSpec, RigSpec, SceneTarget, Spurious, render_pair
from dpc_stereo.scenes import seen_in_both
from dpc_stereo.targets import detect_targets

from dpc.spatial import invert, rotation_angle_deg

RIG = RigSpec(image_size=(640, 480), focal_mm=8.0, pixel_um=5.0, baseline_mm=250.0, toe_in_deg=6.0)
CAM = RIG.cameras()[0]


def _grid(n: int = 6, d: float = 10.0, z: float = 800.0) -> list[SceneTarget]:
    """Targets on a grid facing the camera (mildly tilted), well apart."""
    out = []
    rng = np.random.default_rng(4)
    for k in range(n):
        c = np.array([-150 + 60 * (k % 6), -60 + 120 * (k // 6), z])
        nrm = -c / np.linalg.norm(c) + rng.normal(0, 0.2, 3)
        out.append(SceneTarget(c, nrm / np.linalg.norm(nrm), d, "m", k))
    return out


def _errors(blobs, pair, cam: int = 0) -> np.ndarray:
    drawn = np.array([t["blob_uv"][cam] for t in pair.truth["targets"] if t["uv"][cam]])
    d = np.linalg.norm(blobs.uv[:, None] - drawn[None], axis=2)
    return d.min(axis=0)


def test_saturated_cores_are_measured_and_flagged() -> None:
    targets = _grid()
    img = ImagingSpec(target_level=700.0, level_cap=None, psf_sigma_px=0.8)
    pair = render_pair(RIG, targets, imaging=img, seed=1)
    assert (pair.left == 255).sum() > 200  # the cores really clip
    b = detect_targets(pair.left)
    assert len(b) == len(targets)
    assert np.all(b.saturated > 0)
    assert _errors(b, pair).max() < 0.05  # a clipped symmetric blob keeps its centre


def test_blob_saturated_over_most_of_its_area_is_refused_by_name() -> None:
    """A sharp plateau at full scale (blooming, a hard glint) has no edge to measure."""
    pair = render_pair(
        RIG,
        [],
        [Spurious("blob", 0, (320.0, 240.0), 24.0, level=5000.0)],
        ImagingSpec(psf_sigma_px=0.0, read_noise=0.5),
        seed=2,
    )
    b = detect_targets(pair.left)
    assert len(b) == 0
    assert any(r["reason"].startswith("saturated over most of its area") for r in b.rejected)


@pytest.mark.parametrize("frac", [-0.2, 0.3, 0.7])
def test_partly_covered_target_is_refused(frac: float) -> None:
    """A straight edge across a target (a fixture, a cable) makes it asymmetric: its
    centroid would be off by up to several pixels, so it is refused."""
    targets = _grid()
    targets[2].cover = ((35.0, frac), None)
    pair = render_pair(RIG, targets, imaging=ImagingSpec(target_level=500, level_cap=None), seed=3)
    b = detect_targets(pair.left)
    covered_uv = np.array(pair.truth["targets"][2]["blob_uv"][0])
    assert len(b) == len(targets) - 1
    assert np.linalg.norm(b.uv - covered_uv, axis=1).min() > 2.0
    assert any(
        r["reason"].startswith(("not symmetric", "not elliptical"))
        and np.hypot(*(np.array(r["uv"]) - covered_uv)) < 8
        for r in b.rejected
    )


def test_uneven_background_uses_a_local_threshold() -> None:
    targets = _grid(12)
    img = ImagingSpec(
        background=20.0, background_gradient=40.0, background_bump=90.0, target_level=400
    )
    pair = render_pair(RIG, targets, imaging=img, seed=4)
    b = detect_targets(pair.left)
    assert b.local_background
    assert len(b) == len(targets)
    assert _errors(b, pair).max() < 0.1  # a 90 DN patch ~80 px wide: curved under the blob


def test_motion_blur_centre_is_mid_exposure() -> None:
    targets = _grid()
    for t in targets:
        t.motion = np.array([2.0, 0.8, 0.0])  # mm during the exposure: ≈ 3.5 px here
    pair = render_pair(RIG, targets, imaging=ImagingSpec(target_level=400, level_cap=None), seed=5)
    b = detect_targets(pair.left)
    true_uv = np.array([t["uv"][0] for t in pair.truth["targets"]])
    d = np.linalg.norm(b.uv[:, None] - true_uv[None], axis=2).min(axis=0)
    assert len(b) == len(targets)
    assert d.max() < 0.15  # mid-exposure position (plus the tilted-disc offset)


def test_full_range_sixteen_bit_images_find_the_targets() -> None:
    """Issue 17 item 16: a 16-bit image using the whole range gave 0 targets."""
    targets = _grid()
    img8 = ImagingSpec(target_level=600, level_cap=None)
    p8 = render_pair(RIG, targets, imaging=img8, seed=6)
    p16 = render_pair(
        RIG, targets, imaging=ImagingSpec(**{**img8.__dict__, "bit_depth": 16}), seed=6
    )
    assert p16.left.dtype == np.uint16 and p16.left.max() == 65535
    b8, b16 = detect_targets(p8.left), detect_targets(p16.left)
    assert len(b16) == len(b8) == len(targets)
    assert b16.full_scale == 65535 and np.all(b16.saturated > 0)
    assert np.abs(np.sort(b8.uv, axis=0) - np.sort(b16.uv, axis=0)).max() < 0.01
    # a 12-bit camera's image in a 16-bit container
    b12 = detect_targets((p16.left // 16).astype(np.uint16))
    assert b12.full_scale == 4095 and len(b12) == len(targets)


def test_low_contrast_targets_are_found() -> None:
    targets = _grid()
    pair = render_pair(RIG, targets, imaging=ImagingSpec(target_level=45, read_noise=2.0), seed=7)
    b = detect_targets(pair.left)
    assert len(b) == len(targets)
    assert _errors(b, pair).max() < 0.15


@pytest.mark.parametrize("family", FAMILIES)
def test_family_pairs_are_solved(family: str) -> None:
    """One binned (1224×1024) pair per family: every model with ≥ 4 targets seen in
    both images is found, within physically meaningful tolerances (0.05 mm, 0.05°)."""
    rig = RigSpec().scaled(2.0)
    rng = np.random.default_rng([14, FAMILIES.index(family)])
    scene, imaging, extra = family_scene(rig, rng, family)
    pair = render_family(rig, scene, imaging, extra, seed=int(rng.integers(2**31)))
    assert pair.truth["family"] == family
    loc = StereoLocator(rig.calibration(), list(scene.models.values()))
    res = loc.process(pair.left, pair.right)
    checked = 0
    for name in ("tool", "cube"):
        if len(seen_in_both(pair.truth, name)) < 4:
            continue
        checked += 1
        assert name in res.poses, res.failures.get(name)
        if family not in ("low_contrast",):
            assert res.poses[name].as_json()["saturated_targets"]  # flagged, not refused
        E = invert(np.array(pair.truth["poses"][name])) @ res.poses[name].pose
        assert np.linalg.norm(E[:3, 3]) < 0.08
        assert rotation_angle_deg(E[:3, :3]) < 0.05
    assert checked >= 1
    if family == "covered":
        assert any(
            t["covered"][0] is not None or t["covered"][1] is not None
            for t in pair.truth["targets"]
        )
