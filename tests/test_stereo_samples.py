"""The committed stereo samples: every pair locates to its truth, the sample
calibration images calibrate back, the generator reproduces the files, and the
``dpc stereo`` commands keep their JSON contract and their bad-input errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from dpc_stereo.calibfile import load_calibration
from dpc_stereo.model import load_model
from dpc_stereo.pipeline import StereoLocator
from dpc_stereo.scenes import seen_in_both

from dpc.spatial import invert, rotation_angle_deg

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples" / "stereo"
CONV = SAMPLES / "converging"
PAR = SAMPLES / "parallel"


def _truth(ds: Path) -> dict:
    return json.loads((ds / "truth.json").read_text())


def _err(T_est, T_true) -> tuple[float, float]:
    E = invert(np.asarray(T_true)) @ T_est
    return float(np.linalg.norm(E[:3, 3])), rotation_angle_deg(E[:3, :3])


@pytest.fixture(scope="module")
def located():
    """Every sample pair processed with each calibration: {(dataset, calib, k): FrameResult}."""
    out = {}
    for ds, cals in ((CONV, ("calib_true.yml", "calib.yml")), (PAR, ("calib_true.yml",))):
        models = [load_model(ds / "models" / "tool.yaml"), load_model(ds / "models" / "cube.yaml")]
        for c in cals:
            loc = StereoLocator(load_calibration(ds / c), models, threads=1)
            for k, p in enumerate(_truth(ds)["pairs"]):
                out[(ds.name, c, k)] = loc.process_files(ds / p["left"], ds / p["right"])
    return out


def test_samples_are_small_and_complete() -> None:
    size = sum(f.stat().st_size for f in SAMPLES.rglob("*") if f.is_file())
    assert size < 5_000_000
    for ds in (CONV, PAR):
        t = _truth(ds)
        for p in t["pairs"]:
            assert (ds / p["left"]).is_file() and (ds / p["right"]).is_file()
    assert (
        len(list((CONV / "calib").glob("left_*.png")))
        == len(list((CONV / "calib").glob("right_*.png")))
        >= 5
    )


@pytest.mark.parametrize(("ds", "k"), [(CONV, k) for k in range(5)] + [(PAR, k) for k in range(2)])
def test_sample_pairs_locate_to_truth(located, ds: Path, k: int) -> None:
    truth = _truth(ds)["pairs"][k]
    result = located[(ds.name, "calib_true.yml", k)]
    for model in ("tool", "cube"):
        seen = truth["seen_in_both"][model]
        assert len(seen) >= 4
        pose = result.poses[model]
        drawn = seen_in_both(
            truth, model, min_minor_px=0.0
        )  # including slivers seen nearly edge-on
        assert (
            set(seen) <= set(pose.used.tolist()) <= set(drawn)
        )  # every target seen, none invented
        dp, da = _err(pose.pose, truth["poses"][model])
        noisy = truth["imaging"]["read_noise"] > 1.5
        assert dp < (0.06 if noisy else 0.04), (model, dp)
        assert da < (0.02 if noisy else 0.015), (model, da)
        assert pose.residual_mm < 0.15
        # the hidden targets are reported as not seen
        for i in truth["hidden"].get(model, {}):
            if int(i) not in seen:
                assert np.isnan(pose.targets[int(i)]).all()


def test_sample_pairs_with_the_estimated_calibration(located) -> None:
    """With calib.yml (5 views) the absolute pose carries the calibration's error
    (≈ 1 mm, 0.06°), but the tool relative to the cube stays accurate."""
    for k, truth in enumerate(_truth(CONV)["pairs"]):
        r = located[("converging", "calib.yml", k)]
        rel = invert(r.poses["cube"].pose) @ r.poses["tool"].pose
        rel_true = invert(np.array(truth["poses"]["cube"])) @ np.array(truth["poses"]["tool"])
        dp, da = _err(rel, rel_true)
        assert dp < 0.25 and da < 0.03, (k, dp, da)
        assert _err(r.poses["cube"].pose, truth["poses"]["cube"])[0] < 3.0


def test_sample_calibration_recovers_the_rig() -> None:
    from dpc_stereo.calibrate import calibrate_stereo
    from dpc_stereo.render import BoardSpec

    left = sorted((CONV / "calib").glob("left_*.png"))
    right = sorted((CONV / "calib").glob("right_*.png"))
    board = BoardSpec(
        **{
            k: v
            for k, v in json.loads((CONV / "calib" / "truth.json").read_text())["board"].items()
        }
    )
    rep = calibrate_stereo(left, right, board, dist_coeffs=4)
    true = load_calibration(CONV / "calib_true.yml")
    cal = rep.calibration
    assert (
        abs(cal.M1[0, 0] / true.M1[0, 0] - 1) < 1e-3
        and abs(cal.M2[0, 0] / true.M2[0, 0] - 1) < 1e-3
    )
    assert abs(cal.baseline_mm - true.baseline_mm) < 0.1
    # the committed calibration comes out again, to what matters physically (OpenCV is
    # not pinned and its solvers change in the last digits between versions): focal
    # lengths to 0.01 %, principal points to 0.1 px, the baseline vector to 0.01 mm,
    # the rotation to 0.001°
    committed = load_calibration(CONV / "calib.yml")
    for a, b in ((committed.M1, cal.M1), (committed.M2, cal.M2)):
        assert np.allclose(np.diag(a)[:2], np.diag(b)[:2], rtol=1e-4)
        assert np.allclose(a[:2, 2], b[:2, 2], atol=0.1)
    assert np.allclose(committed.T, cal.T, atol=0.01)
    assert rotation_angle_deg(committed.R.T @ cal.R) < 1e-3


def test_generator_reproduces_the_samples(tmp_path) -> None:
    """The generator is deterministic: the parallel rig's pairs come out again (to one
    grey level and 1e-9 mm: float kernels differ between CPUs)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("stereo_generate", SAMPLES / "generate.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    from dpc_stereo.dataset import PairSpec, write_dataset

    write_dataset(
        tmp_path,
        gen.PARALLEL,
        [PairSpec((700.0, 1100.0)) for _ in range(2)],
        imaging=gen.IMAGING,
        seed=23,
    )
    for p in _truth(PAR)["pairs"]:
        for side in ("left", "right"):
            a = cv2.imread(str(PAR / p[side]), cv2.IMREAD_UNCHANGED)
            b = cv2.imread(str(tmp_path / p[side]), cv2.IMREAD_UNCHANGED)
            # rendering rounds to 8 bits: a pixel may flip by one grey level where the
            # poses differ in the last float digits (BLAS kernels differ between CPUs)
            diff = np.abs(a.astype(np.int32) - b.astype(np.int32))
            assert a.shape == b.shape and diff.max() <= 1 and np.mean(diff > 0) < 1e-3
    made = json.loads((tmp_path / "truth.json").read_text())["pairs"][0]["poses"]
    committed = _truth(PAR)["pairs"][0]["poses"]
    assert made.keys() == committed.keys()
    for name, pose in committed.items():
        assert np.allclose(np.asarray(made[name], float), np.asarray(pose, float), atol=1e-9)


# --------------------------------------------------------------------------- the commands


PAIR = (CONV / "pairs" / "00_left.png", CONV / "pairs" / "00_right.png")


def test_locate_json_contract(cli) -> None:
    r = cli(
        "stereo",
        "locate",
        "--calib",
        CONV / "calib_true.yml",
        "--model",
        CONV / "models" / "cube.yaml",
        *PAIR,
        "--json",
    )
    assert r.code == 0, r.err
    data = json.loads(r.out)
    assert set(data) >= {"pose", "targets", "residual_mm", "used"}
    pose = np.array(data["pose"])
    assert pose.shape == (4, 4) and np.allclose(pose[3], [0, 0, 0, 1])
    model = load_model(CONV / "models" / "cube.yaml")
    assert len(data["targets"]) == len(model)
    seen = [t for t in data["targets"] if t is not None]
    assert len(seen) == data["used"] and all(len(t) == 3 for t in seen)
    assert isinstance(data["residual_mm"], float) and isinstance(data["used"], int)
    truth = _truth(CONV)["pairs"][0]
    assert _err(pose, truth["poses"]["cube"])[0] < 0.04
    # the targets are in the left camera frame, in model order
    X = np.array(truth["targets2left"]["cube"])
    for i, t in enumerate(data["targets"]):
        if t is not None:
            assert np.linalg.norm(np.array(t) - (X[:3, :3] @ model.points[i] + X[:3, 3])) < 0.2


def test_locate_human_output(cli) -> None:
    r = cli(
        "stereo",
        "locate",
        "--calib",
        CONV / "calib.yml",
        "--model",
        CONV / "models" / "tool.yaml",
        *PAIR,
    )
    assert r.code == 0 and r.out.startswith("tool: X ") and "residual" in r.out


def test_locate_not_found_exit_3(cli, tmp_path) -> None:
    far = tmp_path / "far.yaml"
    far.write_text(
        "name: far\nunits: mm\ntarget_diameter: 6\ntargets: [[0,0,0],[500,0,0],[0,400,0],[300,300,250]]\n"
    )
    r = cli("stereo", "locate", "--calib", CONV / "calib_true.yml", "--model", far, *PAIR, "--json")
    assert r.code == 3
    assert "far" in r.err and "dpc: error:" in r.err
    data = json.loads(r.out)
    assert data["pose"] is None and data["targets"] == [None] * 4 and data["used"] == 0


def test_triangulate_json_contract(cli) -> None:
    r = cli("stereo", "triangulate", "--calib", CONV / "calib_true.yml", *PAIR, "--json")
    assert r.code == 0, r.err
    data = json.loads(r.out)
    pts = np.array(data["points"])
    assert pts.ndim == 2 and pts.shape[1] == 3 and len(pts) >= 15
    truth = _truth(CONV)["pairs"][0]
    real = []
    for name, model in (("tool", "tool.yaml"), ("cube", "cube.yaml")):
        T = np.array(truth["targets2left"][name])
        m = load_model(CONV / "models" / model)
        real += [T[:3, :3] @ m.points[i] + T[:3, 3] for i in truth["seen_in_both"][name]]
    d = np.linalg.norm(pts[:, None] - np.array(real)[None], axis=2).min(axis=1)
    assert (
        np.sum(d < 0.3) >= len(real) - 2
    )  # every seen target, triangulated (ambiguous ones left out)
    assert len(data["ambiguous"]) >= 0 and "reprojection_px" in data


def test_detect_command(cli) -> None:
    r = cli("stereo", "detect", PAIR[0], "--json")
    assert r.code == 0
    data = json.loads(r.out)
    assert len(data["targets"]) >= 15 and {"uv", "axes_px", "area"} <= set(data["targets"][0])
    assert data["rejected"] and all(
        {"uv", "area", "reason"} <= set(x) for x in data["rejected"]
    )  # the crescent


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("missing_image", "no such image file"),
        ("not_an_image", "cannot read the image"),
        ("wrong_size", "image is 400×300 but the calibration"),
        ("calib_lacks_keys", "calibration lacks T, image_size"),
        ("calib_in_metres", "looks like metres"),
        ("model_three_targets", "at least 4 targets"),
        ("model_duplicates", "are duplicates"),
        ("missing_calib", "no such calibration file"),
    ],
)
def test_bad_input_names_the_file(cli, tmp_path, case: str, message: str) -> None:
    calib = CONV / "calib_true.yml"
    model = CONV / "models" / "cube.yaml"
    left, right = PAIR
    culprit: Path
    if case == "missing_image":
        left = culprit = tmp_path / "nope.png"
    elif case == "not_an_image":
        left = culprit = tmp_path / "text.png"
        left.write_text("not a png")
    elif case == "wrong_size":
        left = culprit = tmp_path / "small.png"
        cv2.imwrite(str(left), cv2.imread(str(PAIR[0]), cv2.IMREAD_UNCHANGED)[:300, :400])
    elif case == "calib_lacks_keys":
        calib = culprit = tmp_path / "partial.yml"
        fs = cv2.FileStorage(str(calib), cv2.FILE_STORAGE_WRITE)
        src = load_calibration(CONV / "calib_true.yml")
        for key in ("M1", "D1", "M2", "D2", "R"):
            fs.write(key, getattr(src, key))
        fs.release()
    elif case == "calib_in_metres":
        calib = culprit = tmp_path / "metres.yml"
        text = (CONV / "calib_true.yml").read_text()
        src = load_calibration(CONV / "calib_true.yml")
        fs = cv2.FileStorage(str(calib), cv2.FILE_STORAGE_WRITE)
        for key in ("M1", "D1", "M2", "D2", "R"):
            fs.write(key, getattr(src, key))
        fs.write("T", src.T.reshape(3, 1) / 1000.0)
        fs.write("image_size", np.array([[800, 600]], dtype=np.int32))
        fs.release()
        assert "T:" in text
    elif case == "model_three_targets":
        model = culprit = tmp_path / "three.yaml"
        model.write_text(
            "name: m\nunits: mm\ntarget_diameter: 6\ntargets: [[0,0,0],[50,0,0],[0,50,0]]\n"
        )
    elif case == "model_duplicates":
        model = culprit = tmp_path / "dup.yaml"
        model.write_text(
            "name: m\nunits: mm\ntarget_diameter: 6\ntargets: [[0,0,0],[50,0,0],[0,50,0],[50,0,0]]\n"
        )
    else:
        calib = culprit = tmp_path / "absent.yml"
    r = cli("stereo", "locate", "--calib", calib, "--model", model, left, right, "--json")
    assert r.code == 2, (r.code, r.err)
    assert str(culprit) in r.err and message in r.err, r.err
    assert "Traceback" not in r.err


def test_render_command(cli, tmp_path) -> None:
    out = tmp_path / "ds"
    r = cli(
        "stereo",
        "render",
        "--out",
        out,
        "--pairs",
        "1",
        "--width",
        "640",
        "--height",
        "480",
        "--focal-mm",
        "6",
        "--pixel-um",
        "5",
        "--baseline-mm",
        "250",
        "--toe-in-deg",
        "5",
        "--distance-mm",
        "1100",
        "1300",
        "--seed",
        "4",
    )
    assert r.code == 0, r.err
    truth = json.loads((out / "truth.json").read_text())
    assert (out / truth["pairs"][0]["left"]).is_file() and (out / "calib_true.yml").is_file()
    r = cli(
        "stereo",
        "locate",
        "--calib",
        out / "calib_true.yml",
        "--model",
        out / "models" / "cube.yaml",
        out / truth["pairs"][0]["left"],
        out / truth["pairs"][0]["right"],
        "--json",
    )
    if len(truth["pairs"][0]["seen_in_both"]["cube"]) >= 4:
        assert r.code == 0, r.err
        assert (
            _err(np.array(json.loads(r.out)["pose"]), truth["pairs"][0]["poses"]["cube"])[0] < 0.3
        )
    shutil.rmtree(out)
