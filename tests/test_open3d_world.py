"""The open3d registrar on scans as integrators store them (issue 14): in a cell frame
that is not the scanner's (no viewpoint given), merged multi-view scans, clutter (a
table, a fixture, a second object, 10 % outliers), uneven density; and the bad
input: a cloud with no cube, a cloud with two cubes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from dpc_open3d.errors import RegistrationError
from dpc_open3d.synth import WORLD_KINDS, make_scene, world_scene
from test_open3d import PART, check_against_truth, registrar


@pytest.mark.parametrize("kind", WORLD_KINDS)
def test_scan_in_a_cell_frame_registers_without_a_viewpoint(kind: str) -> None:
    for seed in range(20):  # the first scene of this kind with two holes seen
        sc = world_scene(
            PART, np.random.default_rng([14, WORLD_KINDS.index(kind), seed]), kind, 30000
        )
        if len(sc.visible_holes()) >= 2:
            break
    assert np.linalg.norm(sc.part2cloud[:3, 3]) > 100 or kind == "clutter"  # not at the origin
    reg = registrar().register(sc.points, PART)
    check_against_truth(reg, PART, sc.part2cloud, sc.visible_holes())


def test_an_explicit_viewpoint_is_used() -> None:
    from dpc_open3d.config import RegistrarConfig
    from dpc_open3d.register import Open3dRegistrar

    sc = make_scene(PART, np.random.default_rng(3), 15000, 0.04)
    reg = Open3dRegistrar(RegistrarConfig(viewpoint=(0.0, 0.0, 0.0))).register(sc.points, PART)
    check_against_truth(reg, PART, sc.part2cloud, sc.visible_holes())


def test_a_cloud_with_no_cube_is_refused() -> None:
    rng = np.random.default_rng(5)
    table = np.column_stack([rng.uniform(-300, 300, (30000, 2)), rng.normal(0, 0.05, 30000)])
    ball = rng.normal(size=(8000, 3))
    ball = 60 * ball / np.linalg.norm(ball, axis=1, keepdims=True) + (0, 0, 60)
    with pytest.raises(RegistrationError) as exc:
        registrar().register(np.vstack([table, ball]), PART)
    assert exc.value.exit_code == 3


def test_a_cloud_of_two_cubes_is_refused() -> None:
    sc = make_scene(PART, np.random.default_rng(7), 15000, 0.04)
    shift = sc.part2cloud[:3, :3] @ np.array([1.0, 0.0, 0.0]) * 160.0
    twin = sc.points + shift  # a second, identical cube beside the first
    with pytest.raises(RegistrationError) as exc:
        registrar().register(np.vstack([sc.points, twin]), PART)
    assert exc.value.exit_code == 3 and "two objects" in exc.value.message
    assert math.isfinite(exc.value.details["candidates"][0][0])


# --- issue 17 item 9: the cloud reader is bounded and says what is wrong -------------------


def _ply(tmp_path, name: str, header_count: int, pts: np.ndarray, cut: float = 1.0):
    body = np.ascontiguousarray(pts, dtype="<f4").tobytes()
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {header_count}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    ).encode()
    path = tmp_path / name
    path.write_bytes(head + body[: int(len(body) * cut)])
    return path


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("truncated", "truncated: the header declares"),
        ("declares_a_billion", "more than the"),
        ("declares_20M", "truncated: the header declares 20,000,000 vertices"),
        ("ascii_short", "truncated"),
        ("not_ply", "not a PLY file"),
    ],
)
def test_bad_ply_files_are_refused_before_reading(tmp_path, case: str, message: str) -> None:
    from dpc_open3d.cloud import read_cloud
    from dpc_open3d.errors import CloudError

    pts = make_scene(PART, np.random.default_rng(2), 8000, 0.04).points
    if case == "truncated":
        path = _ply(tmp_path, "t.ply", len(pts), pts, cut=0.5)
    elif case == "declares_a_billion":
        path = _ply(tmp_path, "b.ply", 999_999_999, pts)
    elif case == "declares_20M":
        path = _ply(tmp_path, "m.ply", 20_000_000, pts)
    elif case == "ascii_short":
        path = tmp_path / "a.ply"
        path.write_text(
            "ply\nformat ascii 1.0\nelement vertex 5000\nproperty float x\nproperty float y\n"
            "property float z\nend_header\n" + "".join(f"{i} 0 0\n" for i in range(100))
        )
    else:
        path = tmp_path / "n.ply"
        path.write_text("hello\n")
    with pytest.raises(CloudError) as exc:
        read_cloud(path)
    assert (
        exc.value.exit_code == 2 and message in exc.value.message and str(path) in exc.value.message
    )


def test_a_cloud_with_stray_points_at_1e30_registers(tmp_path) -> None:
    sc = make_scene(PART, np.random.default_rng(3), 15000, 0.04)
    pts = sc.points.copy()
    pts[:40] = 1e30
    pts[40:60] = -3e29
    path = _ply(tmp_path, "far.ply", len(pts), pts)
    reg = registrar().register(path, PART)
    check_against_truth(reg, PART, sc.part2cloud, sc.visible_holes())
    assert reg.details["far_points_dropped"] == 60


def test_register_batch_and_viewpoint_options(capsys) -> None:
    """``dpc register --cloud A B``: one process, one JSON line per cloud; the exit code
    says the worst outcome; ``--viewpoint`` is accepted."""
    import json

    from test_open3d import CLOUDS

    from dpc.cli import main

    good = CLOUDS / "cube101_a.ply"
    code = main(["register", "--cloud", str(good), str(CLOUDS / "nope.ply"), "--part",
                 str(CLOUDS / "parts" / "cube101.yaml"), "--json", "--viewpoint", "0", "0", "0"])  # fmt: skip
    out, err = capsys.readouterr()
    lines = [json.loads(x) for x in out.strip().splitlines()]
    assert code == 2 and "no such file" in err
    assert "part2cloud" in lines[0] and lines[1]["exit_code"] == 2
