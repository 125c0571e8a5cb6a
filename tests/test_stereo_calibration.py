"""dpc_stereo calibration: ChArUco and chessboard pairs rendered from a known rig
are calibrated back (OpenCV 5: CharucoDetector, matchImagePoints, stereoCalibrate),
and the command writes a calibration the tracker reads. Also bad calibration input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from dpc_stereo.calibfile import load_calibration
from dpc_stereo.calibrate import calibrate_stereo, detect_board
from dpc_stereo.dataset import write_calibration_set
from dpc_stereo.errors import StereoInputError
from dpc_stereo.render import BoardSpec, RigSpec

RIG = RigSpec(
    image_size=(800, 600),
    focal_mm=8.0,
    pixel_um=5.0,
    baseline_mm=300.0,
    toe_in_deg=8.0,
    distortion_left=(-0.12, 0.15, 2e-4, -3e-4, 0.0),
    distortion_right=(-0.11, 0.13, -2e-4, 1.5e-4, 0.0),
)
CHARUCO = BoardSpec("charuco", cols=11, rows=8, square_mm=30.0, marker_mm=18.0, margin_mm=12.0)
CHESS = BoardSpec("chessboard", cols=10, rows=7, square_mm=30.0, margin_mm=30.0)


@pytest.fixture(scope="module")
def charuco_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("charuco")
    return write_calibration_set(out, RIG, CHARUCO, 6, seed=3, distance_mm=(800.0, 1300.0))


def _check(cal, f_tol: float, b_tol_mm: float) -> None:
    true = RIG.calibration()
    for est, ref in ((cal.M1, true.M1), (cal.M2, true.M2)):
        assert abs(est[0, 0] / ref[0, 0] - 1) < f_tol
        assert abs(est[1, 1] / ref[1, 1] - 1) < f_tol
    assert abs(cal.baseline_mm - true.baseline_mm) < b_tol_mm


def test_charuco_calibration_recovers_the_rig(charuco_set) -> None:
    left, right = charuco_set
    rep = calibrate_stereo(left, right, CHARUCO, dist_coeffs=4)
    assert len(rep.pairs_used) == 6 and not rep.skipped
    assert rep.rms_left < 0.1 and rep.rms_right < 0.1 and rep.rms_stereo < 0.1
    _check(rep.calibration, f_tol=1e-3, b_tol_mm=0.25)
    assert rep.calibration.extra["units"] == "mm"


def test_charuco_corners_are_subpixel(charuco_set) -> None:
    """Detected corners against their true projections (the refinement stays
    inside the white gap between square corner and marker)."""
    import json

    left, _ = charuco_set
    truth = json.loads((left[0].parent / "truth.json").read_text())
    cam = RIG.cameras()[0]
    errs = []
    for k, path in enumerate(left[:4]):
        obj, uv, _ = detect_board(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), CHARUCO)
        B = RIG.sensor2left() @ np.array(truth["board2sensor"][k])
        errs.append(uv - cam.project(obj @ B[:3, :3].T + B[:3, 3]))
    e = np.linalg.norm(np.vstack(errs), axis=1)
    assert np.sqrt(np.mean(e**2)) < 0.08 and e.max() < 0.4


def test_chessboard_calibration(tmp_path) -> None:
    left, right = write_calibration_set(
        tmp_path, RIG, CHESS, 5, seed=8, distance_mm=(900.0, 1300.0)
    )
    rep = calibrate_stereo(left, right, CHESS, dist_coeffs=4)
    assert len(rep.pairs_used) == 5
    _check(rep.calibration, f_tol=2e-3, b_tol_mm=0.3)


def test_calibrate_command_writes_a_usable_file(charuco_set, tmp_path, cli) -> None:
    import json

    left, right = charuco_set
    out = tmp_path / "calib.yml"
    r = cli(
        "stereo",
        "calibrate",
        "--left",
        *left,
        "--right",
        *right,
        "--squares",
        "11x8",
        "--square-mm",
        "30",
        "--marker-mm",
        "18",
        "--dist-coeffs",
        "4",
        "--out",
        out,
        "--json",
    )
    assert r.code == 0, r.err
    data = json.loads(r.out)
    for key in ("rms_left_px", "rms_right_px", "rms_stereo_px", "baseline_mm", "focal_left_px"):
        assert key in data
    cal = load_calibration(out)
    _check(cal, f_tol=1e-3, b_tol_mm=0.25)
    r = cli("stereo", "info", "--calib", out)
    assert r.code == 0 and "baseline" in r.out and "800×600" in r.out


def test_calibration_bad_input(charuco_set, tmp_path) -> None:
    left, right = charuco_set
    with pytest.raises(StereoInputError, match="3 left images but 2 right images"):
        calibrate_stereo(left[:3], right[:2], CHARUCO)
    with pytest.raises(StereoInputError, match="no such image file"):
        calibrate_stereo([*left[:3], tmp_path / "missing.png"], right[:4], CHARUCO)
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.imread(str(left[0]))[:300, :400])
    with pytest.raises(StereoInputError, match="image is 400×300"):
        calibrate_stereo([*left[:3], small], right[:4], CHARUCO)
    with pytest.raises(StereoInputError, match="found in only"):
        calibrate_stereo(left[:4], right[:4], BoardSpec("charuco", 7, 5, 30.0, 18.0))
