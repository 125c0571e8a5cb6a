#!/usr/bin/env python3
"""Regenerate the stereo samples (deterministic: the same files every run).

    .venv/bin/python samples/stereo/generate.py            # writes samples/stereo/{converging,parallel}

Two rigs, both rendered by ``dpc_stereo.render`` (see README.md here):

* ``converging/``: two 800×600 cameras (f = 1600 px), 300 mm apart, toed in 8° each,
  barrel distortion; 5 ChArUco calibration pairs with their true board poses, the
  calibration ``dpc stereo calibrate`` computes from them (``calib.yml``) next to
  the exact one (``calib_true.yml``), and 5 pairs of the tool and the cube at
  1.0–1.5 m with varied blur, noise, brightness, hidden targets and spurious blobs;
* ``parallel/``: a different rig (f = 1200 px, 200 mm baseline, parallel cameras,
  stronger distortion, different lens centres) with 2 pairs and its exact calibration.
"""

from __future__ import annotations

import sys
from pathlib import Path

from dpc_stereo.calibfile import save_calibration
from dpc_stereo.calibrate import calibrate_stereo
from dpc_stereo.dataset import PairSpec, write_calibration_set, write_dataset
from dpc_stereo.render import BoardSpec, ImagingSpec, RigSpec

HERE = Path(__file__).resolve().parent

CONVERGING = RigSpec(
    image_size=(800, 600),
    focal_mm=8.0,
    pixel_um=5.0,
    principal_offset_px=(2.3, -1.6, -1.2, 1.9),
    distortion_left=(-0.12, 0.15, 2.0e-4, -3.0e-4, 0.0),
    distortion_right=(-0.11, 0.13, -2.0e-4, 1.5e-4, 0.0),
    baseline_mm=300.0,
    toe_in_deg=8.0,
)
PARALLEL = RigSpec(
    image_size=(800, 600),
    focal_mm=6.0,
    pixel_um=5.0,
    aspect=0.9995,
    principal_offset_px=(-6.0, 4.0, 5.0, -3.0),
    distortion_left=(-0.21, 0.09, -3.0e-4, 2.0e-4, 0.0),
    distortion_right=(-0.19, 0.07, 1.0e-4, -1.0e-4, 0.0),
    focal_ratio_right=0.998,
    baseline_mm=200.0,
    toe_in_deg=0.0,
    misalign_deg=(-0.2, 0.3, -0.15),
    vertical_offset_mm=-0.5,
)
BOARD = BoardSpec(
    "charuco",
    cols=11,
    rows=8,
    square_mm=30.0,
    marker_mm=18.0,
    dictionary="DICT_5X5_100",
    margin_mm=12.0,
)
IMAGING = ImagingSpec(background=3.0, background_gradient=3.0, read_noise=0.5, shot_gain=0.03)
BOARD_IMAGING = ImagingSpec(psf_sigma_px=0.9, read_noise=0.5, shot_gain=0.015)


def main(out: Path = HERE) -> None:
    conv = out / "converging"
    pairs = [
        PairSpec((1000.0, 1500.0)),  # default: 1 hidden, 1–3 spurious
        PairSpec((1000.0, 1100.0), imaging={"psf_sigma_px": 1.4}),  # near, blurred
        PairSpec((1350.0, 1500.0), imaging={"read_noise": 2.0}),  # far, noisy
        PairSpec((1000.0, 1500.0), spurious=(3, 3), hide=2),  # more clutter, 2 hidden
        PairSpec((1000.0, 1500.0), imaging={"target_level": 110.0}),  # dim targets
    ]
    write_dataset(conv, CONVERGING, pairs, imaging=IMAGING, seed=11)
    left, right = write_calibration_set(
        conv, CONVERGING, BOARD, 5, seed=5, imaging=BOARD_IMAGING, distance_mm=(800.0, 1300.0)
    )
    rep = calibrate_stereo(left, right, BOARD, dist_coeffs=4)  # few views: k3 fixed at 0
    save_calibration(conv / "calib.yml", rep.calibration)
    print(
        f"converging: calibrated RMS {rep.rms_left:.3f}/{rep.rms_right:.3f}/{rep.rms_stereo:.3f} px, "
        f"baseline {rep.calibration.baseline_mm:.3f} mm (true {CONVERGING.baseline_mm})"
    )
    par = out / "parallel"
    write_dataset(
        par, PARALLEL, [PairSpec((700.0, 1100.0)) for _ in range(2)], imaging=IMAGING, seed=23
    )
    print(f"wrote {conv} and {par}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
