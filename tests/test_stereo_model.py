"""dpc_stereo models: the model file and its errors, epipolar ambiguities kept
(not guessed) and resolved by the model, correspondence with only some targets
seen and extra points present, symmetric models reported as ambiguous, the
origin offset, and the pose covariance against Monte Carlo. Synthetic centres
(no images) so that every case is exact and fast."""

from __future__ import annotations

import numpy as np
import pytest
from dpc_stereo.errors import ModelNotFound, StereoInputError
from dpc_stereo.matching import match_and_triangulate
from dpc_stereo.model import LocateParams, TargetModel, load_model, locate_model
from dpc_stereo.render import RigSpec
from dpc_stereo.scenes import cube_model, tool_model
from dpc_stereo.targets import Blobs

from dpc.spatial import invert, pose_from_xyzwpr, rotation_angle_deg

RIG = RigSpec(
    image_size=(1280, 1024), focal_mm=12.0, pixel_um=5.0, baseline_mm=400.0, toe_in_deg=7.0
)
GEOM = RIG.calibration().geometry()


def _blobs(uv: np.ndarray, diam_px: np.ndarray) -> Blobs:
    n = len(uv)
    return Blobs(
        np.asarray(uv, float).reshape(-1, 2),
        np.column_stack([diam_px, diam_px * 0.8]),
        np.zeros(n),
        np.full(n, 50.0),
        np.full(n, 5000.0),
        np.full(n, 200.0),
    )


def _observe(
    points: np.ndarray,
    diameters: np.ndarray,
    sigma_px: float,
    rng: np.random.Generator,
    extra_left: np.ndarray | None = None,
    extra_right: np.ndarray | None = None,
):
    """Centres of 3-D points (left frame) in both images, noisy, shuffled independently."""
    uvl, uvr = GEOM.project(points)
    uvl = uvl + rng.normal(0, sigma_px, uvl.shape)
    uvr = uvr + rng.normal(0, sigma_px, uvr.shape)
    dl = diameters * GEOM.left.f_mean / np.linalg.norm(points, axis=1)
    dr = diameters * GEOM.right.f_mean / np.linalg.norm(points - GEOM.right_center, axis=1)
    if extra_left is not None:
        uvl, dl = np.vstack([uvl, extra_left]), np.concatenate([dl, np.full(len(extra_left), 12.0)])
    if extra_right is not None:
        uvr, dr = (
            np.vstack([uvr, extra_right]),
            np.concatenate([dr, np.full(len(extra_right), 12.0)]),
        )
    pl, pr = rng.permutation(len(uvl)), rng.permutation(len(uvr))
    return _blobs(uvl[pl], dl[pl]), _blobs(uvr[pr], dr[pr])


def _in_front(T_xyzwpr) -> np.ndarray:
    return RIG.sensor2left() @ pose_from_xyzwpr(T_xyzwpr)


def _pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    E = invert(T_true) @ T_est
    return float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])), rotation_angle_deg(E[:3, :3])


# --------------------------------------------------------------------------- model files


def _write_model(tmp_path, text: str):
    p = tmp_path / "model.yaml"
    p.write_text(text)
    return p


GOOD = """name: plate
units: mm
target_diameter: 6
targets:
  - [0, 0, 0]
  - [80, 0, 0]
  - [0, 60, 0]
  - [50, 40, 20]
origin_offset: [10, 0, -50, 180, 0, 0]
"""


def test_model_file_loads(tmp_path) -> None:
    m = load_model(_write_model(tmp_path, GOOD))
    assert m.name == "plate" and len(m) == 4 and m.diameter == 6.0
    assert np.allclose(m.offset2targets, pose_from_xyzwpr([10, 0, -50, 180, 0, 0]))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("  - [50, 40, 20]\n", ""), "at least 4 targets"),
        (lambda t: t.replace("[50, 40, 20]", "[80, 0, 0]"), "targets 1 and 3 are duplicates"),
        (lambda t: t.replace("[50, 40, 20]", "[82, 1, 0]"), "overlap"),
        (lambda t: t.replace("units: mm", "units: m"), "units must be mm"),
        (lambda t: t.replace("target_diameter: 6\n", ""), "target_diameter"),
        (
            lambda t: t.replace("[0, 60, 0]", "[40, 0, 0]").replace("[50, 40, 20]", "[120, 0, 0]"),
            "collinear",
        ),
        (lambda t: t + "colour: red\n", "colour"),
    ],
)
def test_model_file_errors_name_file_and_problem(tmp_path, edit, message) -> None:
    path = _write_model(tmp_path, edit(GOOD))
    with pytest.raises(StereoInputError) as exc:
        load_model(path)
    assert str(path) in exc.value.message
    assert message in exc.value.message


def test_missing_model_file(tmp_path) -> None:
    with pytest.raises(StereoInputError, match="no such file"):
        load_model(tmp_path / "absent.yaml")


def test_model_yaml_round_trip(tmp_path) -> None:
    import yaml

    m = tool_model()
    p = tmp_path / "tool.yaml"
    p.write_text(yaml.safe_dump(m.to_yaml_dict()))
    back = load_model(p)
    assert np.allclose(back.points, m.points) and np.allclose(back.normals, m.normals, atol=1e-6)
    assert np.allclose(back.offset2targets, m.offset2targets, atol=1e-9)


# --------------------------------------------------------------------------- locating


@pytest.mark.parametrize("seed", range(4))
def test_locate_with_missing_targets_and_extra_points(seed: int) -> None:
    """Only 4–6 of the cube's 18 targets, plus another model's points and ghosts."""
    rng = np.random.default_rng(seed)
    cube = cube_model()
    T = _in_front(
        [
            rng.uniform(-50, 50),
            rng.uniform(-50, 50),
            rng.uniform(1200, 1800),
            *rng.uniform(-180, 180, 3),
        ]
    )
    seen = rng.choice(len(cube), size=int(rng.integers(4, 7)), replace=False)
    X = cube.points[seen] @ T[:3, :3].T + T[:3, 3]
    tool = tool_model()
    T2 = _in_front([-250, 30, 1500, 180, 10, 30])
    X2 = tool.points @ T2[:3, :3].T + T2[:3, 3]
    ghosts = T[:3, 3] + rng.normal(0, 80, (3, 3))
    pts_all = np.vstack([X, X2, ghosts])
    diam = np.concatenate([np.full(len(X), 9.0), np.full(len(X2), 6.0), np.full(3, 9.0)])
    bl, br = _observe(pts_all, diam, 0.03, rng)
    pts = match_and_triangulate(bl, br, GEOM)
    pose = locate_model(cube, pts, GEOM)
    assert sorted(pose.used.tolist()) == sorted(seen.tolist())
    dp, da = _pose_error(pose.pose, T)
    assert dp < 0.2 and da < 0.05
    assert np.isnan(pose.targets[np.setdiff1d(np.arange(len(cube)), seen)]).all()
    # the tool is found in the same points, and the cube's points are not used for it
    tp = locate_model(tool, pts, GEOM)
    assert len(tp.used) == len(tool)
    assert _pose_error(tp.pose, T2 @ tool.offset2targets)[0] < 0.2


def test_fewer_than_four_targets_is_not_found() -> None:
    rng = np.random.default_rng(1)
    cube = cube_model()
    T = _in_front([0, 0, 1500, 30, 20, 10])
    X = cube.points[:3] @ T[:3, :3].T + T[:3, 3]
    bl, br = _observe(X, np.full(3, 9.0), 0.03, rng)
    with pytest.raises(ModelNotFound, match="at least 4 needed") as exc:
        locate_model(cube, match_and_triangulate(bl, br, GEOM), GEOM)
    assert exc.value.exit_code == 3


def test_symmetric_model_is_ambiguous_not_guessed() -> None:
    """A square of four targets fits after a 90° turn as well: reported, not guessed."""
    square = TargetModel(
        "square", np.array([[0, 0, 0], [100, 0, 0], [100, 100, 0], [0, 100, 0.0]]), 6.0
    )
    T = _in_front([0, 0, 1500, 180, 0, 0])
    X = square.points @ T[:3, :3].T + T[:3, 3]
    bl, br = _observe(X, np.full(4, 6.0), 0.02, np.random.default_rng(2))
    with pytest.raises(ModelNotFound, match="ambiguous"):
        locate_model(square, match_and_triangulate(bl, br, GEOM), GEOM)


def test_epipolar_ambiguity_kept_then_resolved_by_the_model() -> None:
    """Two targets on one epipolar line: the matcher keeps both hypotheses of each
    (flagged as one ambiguity group) instead of guessing; the model picks the real ones."""
    cube = cube_model()
    T = _in_front([0, 0, 1500, 200, 30, -20])
    X = cube.points @ T[:3, :3].T + T[:3, 3]
    # a ghost on the epipolar line of target 0, at another depth (so it reprojects onto target 0's ray)
    ray = X[0] / np.linalg.norm(X[0])
    ghost = ray * (np.linalg.norm(X[0]) + 35.0)
    _, uvr_g = GEOM.project(ghost[None])
    # seen only in the right image: a second right blob on target 0's epipolar line
    rng = np.random.default_rng(3)
    visible = [i for i in range(len(cube)) if np.dot(cube.normals[i] @ T[:3, :3].T, -X[i]) > 0]
    bl, br = _observe(X[visible], np.full(len(visible), 9.0), 0.02, rng, extra_right=uvr_g)
    pts = match_and_triangulate(bl, br, GEOM)
    assert (pts.group >= 0).sum() >= 2  # the hypotheses are kept and flagged
    unique_pts = pts.X[pts.unique]
    assert not np.any(np.linalg.norm(unique_pts - ghost, axis=1) < 1.0)  # never guessed
    pose = locate_model(cube, pts, GEOM)
    dp, da = _pose_error(pose.pose, T)
    assert dp < 0.1 and da < 0.03
    used_points = pts.X[pose.point_index]
    assert not np.any(np.linalg.norm(used_points - ghost, axis=1) < 1.0)


def test_origin_offset_is_applied() -> None:
    base = tool_model()  # without normals: the synthetic centres are plain projections
    tool = TargetModel("tool", base.points, base.diameter, None, base.offset2targets)
    T = _in_front([30, -20, 1400, 175, 5, 60])
    X = tool.points @ T[:3, :3].T + T[:3, 3]
    bl, br = _observe(X, np.full(len(X), 6.0), 0.0, np.random.default_rng(4))
    pose = locate_model(tool, match_and_triangulate(bl, br, GEOM), GEOM)
    assert np.allclose(pose.targets2camera, T, atol=1e-6)
    assert np.allclose(pose.pose, T @ tool.offset2targets, atol=1e-6)
    assert pose.residual_mm < 1e-6


def test_covariance_matches_monte_carlo() -> None:
    tool = tool_model()
    T = _in_front([0, 0, 1600, 170, 10, 20])
    X = tool.points @ T[:3, :3].T + T[:3, 3]
    truth = T @ tool.offset2targets
    errs, sig = [], []
    rng = np.random.default_rng(5)
    for _ in range(60):
        bl, br = _observe(X, np.full(len(X), 6.0), 0.05, rng)
        p = locate_model(tool, match_and_triangulate(bl, br, GEOM), GEOM, LocateParams())
        errs.append(p.pose[:3, 3] - truth[:3, 3])
        sig.append(p.sigma_position_mm)
    std = np.std(np.array(errs), axis=0)
    predicted = np.mean(np.array(sig), axis=0)
    assert np.all(predicted / std > 0.6) and np.all(predicted / std < 1.6), (predicted, std)


def test_outlier_target_dropped() -> None:
    """A target whose blob is displaced by 2 px (a partly covered target) is dropped."""
    cube = cube_model()
    T = _in_front([0, 20, 1500, 200, 30, -20])
    vis = [
        i
        for i in range(len(cube))
        if np.dot(cube.normals[i] @ T[:3, :3].T, -(cube.points[i] @ T[:3, :3].T + T[:3, 3])) > 0
    ]
    X = cube.points[vis] @ T[:3, :3].T + T[:3, 3]
    uvl, uvr = GEOM.project(X)
    uvl[0] += [0.0, 1.0]  # off the epipolar line by 1 px... still matched with tolerance
    uvr[0] += [2.0, 0.0]  # and 2 px along it: a wrong depth
    d = np.full(len(X), 9.0 * GEOM.left.f_mean / 1500)
    pts = match_and_triangulate(_blobs(uvl, d), _blobs(uvr, d), GEOM)
    pose = locate_model(cube, pts, GEOM)
    assert vis[0] not in pose.used.tolist() or pose.dropped
    assert _pose_error(pose.pose, T)[0] < 0.05
