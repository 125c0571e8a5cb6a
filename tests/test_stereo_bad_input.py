"""Bad input to ``dpc stereo`` (issue 14's list and issue 17 items 10): a named
refusal with exit 2, or exit 3 when nothing can be located — never a traceback."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from dpc_stereo.render import ImagingSpec, RigSpec, SceneTarget, render_pair
from dpc_stereo.targets import detect_targets

SAMPLES = Path(__file__).resolve().parents[1] / "samples" / "stereo"
CONV = SAMPLES / "converging"
PAIR = (CONV / "pairs" / "00_left.png", CONV / "pairs" / "00_right.png")


@pytest.mark.parametrize(
    ("text", "suffix", "message"),
    [
        ('{"a": 1}', ".json", "calibration lacks"),
        ("%YAML:1.0\n---\nM1: 3\n", ".yml", "not a stereo calibration"),
        ("%YAML:1.0\n---\nM1: {a: 1}\nimage_size: 3\n", ".yml", "not a stereo calibration"),
        ('{"M1": [[1, 2], [3]], "T": "x"}', ".json", "not a stereo calibration"),
    ],
)
@pytest.mark.parametrize("command", ["info", "locate"])
def test_calibration_that_is_not_opencv_matrices(
    cli, tmp_path, text: str, suffix: str, message: str, command: str
) -> None:
    calib = tmp_path / f"foreign{suffix}"
    calib.write_text(text)
    args = ["stereo", command, "--calib", calib]
    if command == "locate":
        args += ["--model", CONV / "models" / "cube.yaml", *PAIR]
    r = cli(*args)
    assert r.code == 2, (r.code, r.err)
    assert str(calib) in r.err and "Traceback" not in r.err
    assert message in r.err or "calibration lacks" in r.err or "not a matrix" in r.err, r.err


@pytest.mark.parametrize(
    ("option", "message"),
    [
        (["--squares", "0x0"], "at least 3×3 squares"),
        (["--squares", "axb"], "expected COLSxROWS"),
        (["--square-mm", "-40"], "must be a positive size"),
        (["--marker-mm", "45"], "smaller than the square"),
    ],
)
def test_calibrate_bad_board_options(cli, tmp_path, option: list[str], message: str) -> None:
    r = cli(
        "stereo",
        "calibrate",
        "--left",
        PAIR[0],
        "--right",
        PAIR[1],
        *option,
        "--out",
        tmp_path / "c.yml",
    )
    assert r.code == 2 and message in r.err and "Traceback" not in r.err, r.err


def test_render_to_an_unwritable_folder(cli) -> None:
    r = cli(
        "stereo", "render", "--out", "/proc/x", "--pairs", "1", "--width", "320", "--height", "240"
    )
    assert r.code == 2 and "cannot write the dataset there" in r.err, r.err


def test_pair_of_different_sizes(cli, tmp_path) -> None:
    right = tmp_path / "half.png"
    img = cv2.imread(str(PAIR[1]), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(right), img[::2, ::2])
    r = cli(
        "stereo", "locate", "--calib", CONV / "calib_true.yml", "--model",
        CONV / "models" / "cube.yaml", PAIR[0], right,
    )  # fmt: skip
    assert r.code == 2 and "the two images differ in size" in r.err and str(right) in r.err, r.err


def test_target_seen_beyond_75_degrees_is_refused() -> None:
    """A disc seen 80° off its normal is a sliver whose centre cannot be measured."""
    rig = RigSpec(image_size=(640, 480), focal_mm=8.0, pixel_um=5.0)
    c = np.array([0.0, 0.0, 400.0])
    view = -c / np.linalg.norm(c)
    side = np.array([1.0, 0.0, 0.0])
    n80 = np.cos(np.radians(80)) * view + np.sin(np.radians(80)) * side
    pair = render_pair(
        rig,
        [SceneTarget(c, n80, 20.0, "m", 0)],
        imaging=ImagingSpec(target_level=500, level_cap=None),
        max_view_angle_deg=85.0,
    )
    b = detect_targets(pair.left)
    assert len(b) == 0
    assert any("elongated" in r["reason"] or "too small" in r["reason"] for r in b.rejected)


def test_model_with_only_mostly_saturated_blobs_is_not_located(cli, tmp_path) -> None:
    """Blooming everywhere: no measurable target, exit 3 with the reason."""
    left = cv2.imread(str(PAIR[0]), cv2.IMREAD_UNCHANGED)
    right = cv2.imread(str(PAIR[1]), cv2.IMREAD_UNCHANGED)
    for img in (left, right):
        # every bright blob becomes a hard-edged flat plateau at full scale
        img[img > 40] = 255
    lp, rp = tmp_path / "l.png", tmp_path / "r.png"
    cv2.imwrite(str(lp), left)
    cv2.imwrite(str(rp), right)
    b = detect_targets(left)
    assert any(r["reason"].startswith("saturated over most of its area") for r in b.rejected)
    r = cli(
        "stereo", "locate", "--calib", CONV / "calib_true.yml", "--model",
        CONV / "models" / "cube.yaml", lp, rp,
    )  # fmt: skip
    assert r.code == 3 and "Traceback" not in r.err, (r.code, r.err)


def test_locate_batch_of_pairs(cli, tmp_path) -> None:
    """Several pairs in one call (imports and calibration paid once): one JSON line
    each; a bad pair is reported and sets the exit code, the others still come out."""
    import json

    bad = tmp_path / "missing.png"
    r = cli(
        "stereo", "locate", "--calib", CONV / "calib_true.yml", "--model",
        CONV / "models" / "cube.yaml", *PAIR, PAIR[0], bad, *PAIR, "--json",
    )  # fmt: skip
    lines = [json.loads(x) for x in r.out.strip().splitlines()]
    assert r.code == 2 and str(bad) in r.err
    assert [x["pose"] is not None for x in lines] == [True, False, True]
    assert lines[0]["left"] == str(PAIR[0]) and lines[0]["used"] >= 4
    r = cli("stereo", "locate", "--calib", CONV / "calib_true.yml", "--model",
            CONV / "models" / "cube.yaml", PAIR[0], "--json")  # fmt: skip
    assert r.code == 2 and "takes pairs" in r.err
