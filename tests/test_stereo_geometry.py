"""dpc_stereo geometry: projection and undistortion against OpenCV, epipolar
distances, triangulation for parallel and converging rigs (thesis §3.1), and the
calibration file (FileStorage YAML, T in mm) with its error messages."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from dpc_stereo.calibfile import StereoCalibration, load_calibration, save_calibration
from dpc_stereo.errors import StereoInputError
from dpc_stereo.geometry import Camera
from dpc_stereo.render import RigSpec

RIGS = {
    "converging": RigSpec(
        image_size=(640, 480), focal_mm=6.0, pixel_um=5.0, baseline_mm=250.0, toe_in_deg=6.0
    ),
    "parallel": RigSpec(
        image_size=(640, 480),
        focal_mm=4.0,
        pixel_um=5.0,
        baseline_mm=120.0,
        toe_in_deg=0.0,
        misalign_deg=(0.0, 0.0, 0.0),
        vertical_offset_mm=0.0,
    ),
    "strong_toe_in": RigSpec(
        image_size=(800, 600),
        focal_mm=12.0,
        pixel_um=5.0,
        baseline_mm=900.0,
        toe_in_deg=15.0,
        distortion_left=(-0.25, 0.1, 0.001, -0.001, 0.02),
        distortion_right=(-0.2, 0.05, -0.001, 0.0005, 0.0),
    ),
}


def _points_in_view(rig: RigSpec, n: int, rng: np.random.Generator) -> np.ndarray:
    """Random points (left frame) seen by both cameras."""
    cams = rig.cameras()
    l2r = rig.left2right()
    w, h = rig.image_size
    out = []
    while len(out) < n:
        s = np.array([rng.uniform(-300, 300), rng.uniform(-200, 200), rng.uniform(800, 2500)])
        X = rig.sensor2left()[:3, :3] @ s + rig.sensor2left()[:3, 3]
        ok = True
        for cam, P in ((cams[0], X), (cams[1], l2r[:3, :3] @ X + l2r[:3, 3])):
            uv = cam.project(P[None])[0]
            ok &= bool(P[2] > 0 and 5 < uv[0] < w - 5 and 5 < uv[1] < h - 5)
        if ok:
            out.append(X)
    return np.array(out)


@pytest.mark.parametrize("ncoef", [4, 5, 8])
def test_projection_and_undistortion_match_opencv(ncoef: int) -> None:
    rng = np.random.default_rng(ncoef)
    K = np.array([[1500.0, 0.0, 410.0], [0.0, 1502.0, 290.0], [0.0, 0.0, 1.0]])
    D = np.array([-0.2, 0.08, 0.001, -0.0005, 0.01, 0.002, 0.001, 0.0005])[:ncoef]
    cam = Camera(K, D)
    X = np.column_stack(
        [rng.uniform(-300, 300, 200), rng.uniform(-200, 200, 200), rng.uniform(800, 2000, 200)]
    )
    ref, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, D)
    uv = cam.project(X)
    assert np.abs(uv - ref.reshape(-1, 2)).max() < 1e-9
    xy = cam.normalize(uv)
    assert np.abs(xy - X[:, :2] / X[:, 2:]).max() < 1e-11


def test_camera_rejects_unsupported_distortion() -> None:
    with pytest.raises(ValueError, match="12 distortion coefficients"):
        Camera(np.eye(3), np.zeros(12))


@pytest.mark.parametrize("name", sorted(RIGS))
def test_triangulation_is_exact_for_any_geometry(name: str) -> None:
    rig = RIGS[name]
    g = rig.calibration().geometry()
    X = _points_in_view(rig, 50, np.random.default_rng(1))
    uvl, uvr = g.project(X)
    xl, xr = g.left.normalize(uvl), g.right.normalize(uvr)
    assert g.epipolar_distance_px(xl, xr).diagonal().max() < 1e-7
    Xt, rep = g.triangulate(xl, xr)
    assert np.abs(Xt - X).max() < 1e-6
    assert rep.max() < 1e-8
    # noisy centres: the refined triangulation matches OpenCV's linear one closely
    noisy_l = uvl + np.random.default_rng(2).normal(0, 0.05, uvl.shape)
    noisy_r = uvr + np.random.default_rng(3).normal(0, 0.05, uvr.shape)
    Xn, _ = g.triangulate(g.left.normalize(noisy_l), g.right.normalize(noisy_r))
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([g.R, g.T[:, None]])
    H = cv2.triangulatePoints(P1, P2, g.left.normalize(noisy_l).T, g.right.normalize(noisy_r).T)
    Xcv = (H[:3] / H[3]).T
    assert np.abs(Xn - Xcv).max() < 0.5  # mm, both estimate the same points
    # errors agree with the predicted covariance (mean squared Mahalanobis ≈ 3)
    C = g.point_covariance(X, 0.05)
    e = Xn - X
    m2 = np.einsum("ni,nij,nj->n", e, np.linalg.inv(C), e)
    assert 1.5 < m2.mean() < 5.0


def test_parallel_rig_matches_thesis_eq_3_5() -> None:
    """An ideal parallel pair (no distortion, no misalignment) in the thesis's
    sensor frame (origin midway between the cameras): X = b(x_l + x_r)/(2(x_l − x_r)),
    Y = b y_l/(x_l − x_r), Z = b/(x_l − x_r)."""
    b = 200.0
    rig = RigSpec(
        image_size=(800, 600),
        focal_mm=6.0,
        pixel_um=5.0,
        aspect=1.0,
        principal_offset_px=(0, 0, 0, 0),
        distortion_left=(0, 0, 0, 0, 0),
        distortion_right=(0, 0, 0, 0, 0),
        focal_ratio_right=1.0,
        baseline_mm=b,
        toe_in_deg=0.0,
        misalign_deg=(0, 0, 0),
        vertical_offset_mm=0.0,
    )
    g = rig.calibration().geometry()
    X = _points_in_view(rig, 20, np.random.default_rng(4))
    uvl, uvr = g.project(X)
    xl, xr = g.left.normalize(uvl), g.right.normalize(uvr)
    # the thesis writes x_l = (X + b/2)/Z, i.e. the left camera at X = -b/2
    d = xl[:, 0] - xr[:, 0]
    thesis = np.column_stack([b * (xl[:, 0] + xr[:, 0]) / (2 * d), b * xl[:, 1] / d, b / d])
    Xt, _ = g.triangulate(xl, xr)
    sensor = Xt @ rig.left2sensor()[:3, :3].T + rig.left2sensor()[:3, 3]
    assert np.abs(sensor - thesis).max() < 1e-6


def test_convergence_and_baseline_of_the_rig() -> None:
    rig = RigSpec(misalign_deg=(0, 0, 0), vertical_offset_mm=0.0)
    g = rig.calibration().geometry()
    assert g.baseline_mm == pytest.approx(600.0)
    assert g.convergence_deg == pytest.approx(18.0)
    assert np.allclose(g.right_center, rig.left2sensor()[:3, :3].T @ np.array([600.0, 0, 0]))


# --------------------------------------------------------------------------- calibration file


def test_calibration_file_round_trip(tmp_path) -> None:
    cal = RIGS["converging"].calibration()
    cal.extra.update(rms_left=0.05, rms_stereo=0.07)
    path = tmp_path / "calib.yml"
    save_calibration(path, cal)
    text = path.read_text()
    for key in (
        "M1:",
        "D1:",
        "M2:",
        "D2:",
        "R:",
        "T:",
        "image_size:",
        "R1:",
        "P2:",
        "Q:",
        "units: mm",
    ):
        assert key in text
    back = load_calibration(path)
    for key in ("M1", "D1", "M2", "D2", "R", "T"):
        assert np.allclose(getattr(back, key), getattr(cal, key), atol=1e-12)
    assert back.image_size == (640, 480)
    assert back.extra["rms_stereo"] == pytest.approx(0.07)


def _write(path, **nodes) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for k, v in nodes.items():
        fs.write(k, v)
    fs.release()


def test_calibration_missing_keys_named(tmp_path) -> None:
    cal = RIGS["converging"].calibration()
    path = tmp_path / "part.yml"
    _write(path, M1=cal.M1, D1=cal.D1, R=cal.R)
    with pytest.raises(StereoInputError) as exc:
        load_calibration(path)
    assert str(path) in exc.value.message
    assert "lacks M2, D2, T, image_size" in exc.value.message


def test_calibration_in_metres_gets_a_hint(tmp_path) -> None:
    cal = RIGS["converging"].calibration()
    path = tmp_path / "metres.yml"
    save_calibration(
        path,
        StereoCalibration(cal.M1, cal.D1, cal.M2, cal.D2, cal.R, cal.T / 1000.0, cal.image_size),
    )
    with pytest.raises(StereoInputError) as exc:
        load_calibration(path)
    assert str(path) in exc.value.message and "too short for millimetres" in exc.value.message
    assert "looks like metres" in exc.value.hint and "multiply T by 1000" in exc.value.hint


def test_calibration_with_width_height_keys_and_bad_files(tmp_path) -> None:
    cal = RIGS["parallel"].calibration()
    path = tmp_path / "wh.yml"
    _write(
        path,
        M1=cal.M1,
        D1=cal.D1,
        M2=cal.M2,
        D2=cal.D2,
        R=cal.R,
        T=cal.T,
        image_width=640,
        image_height=480,
    )
    assert load_calibration(path).image_size == (640, 480)
    with pytest.raises(StereoInputError, match="no such calibration file"):
        load_calibration(tmp_path / "nope.yml")
    junk = tmp_path / "junk.yml"
    junk.write_text("this: [is not\n")
    with pytest.raises(StereoInputError, match=r"junk\.yml"):
        load_calibration(junk)
    bad_r = tmp_path / "bad_r.yml"
    _write(
        bad_r,
        M1=cal.M1,
        D1=cal.D1,
        M2=cal.M2,
        D2=cal.D2,
        R=cal.R * 2,
        T=cal.T,
        image_width=640,
        image_height=480,
    )
    with pytest.raises(StereoInputError, match="R is not a rotation"):
        load_calibration(bad_r)


def test_true_rig_calibration_is_consistent() -> None:
    rig = RIGS["strong_toe_in"]
    cal = rig.calibration()
    X = rig.left2right()
    assert np.allclose(cal.R, X[:3, :3]) and np.allclose(cal.T, X[:3, 3])
    # the right centre is at +baseline along the sensor X axis
    c = cal.geometry().right_center
    s = rig.left2sensor()[:3, :3] @ c + rig.left2sensor()[:3, 3]
    assert s == pytest.approx([450.0, 0.8, 0.0], abs=1e-9)
    assert math.isclose(cal.baseline_mm, math.hypot(900.0, 0.8), rel_tol=1e-12)
