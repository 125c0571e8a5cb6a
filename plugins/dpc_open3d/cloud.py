"""Reading and checking point clouds before registration (units: mm)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dpc.part import PartSpec

from .errors import CloudError

READABLE = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts")


def read_cloud(cloud: Any) -> tuple[np.ndarray, str]:
    """Points (N×3 float64) of ``cloud`` — a file path, an N×3 array or an
    ``open3d.geometry.PointCloud`` — and a name for messages. Invalid (non-finite)
    points are dropped."""
    if isinstance(cloud, (str, Path)):
        path = Path(cloud)
        name = str(path)
        if not path.exists():
            raise CloudError(f"cloud {name}: no such file")
        if not path.is_file():
            raise CloudError(f"cloud {name}: not a file")
        if path.stat().st_size == 0:
            raise CloudError(f"cloud {name}: the file is empty")
        if path.suffix.lower() not in READABLE:
            raise CloudError(
                f"cloud {name}: unknown format {path.suffix or '(no extension)'!r}",
                hint=f"open3d reads {', '.join(READABLE)}",
            )
        import open3d as o3d

        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        try:
            pcd = o3d.io.read_point_cloud(str(path))
        except Exception as exc:  # open3d raises for some malformed files
            raise CloudError(f"cloud {name}: cannot read it: {exc}") from None
        pts = np.asarray(pcd.points, dtype=float)
        if len(pts) == 0:
            raise CloudError(
                f"cloud {name}: no points could be read",
                hint="the file is malformed or holds no vertices (a mesh without points?)",
            )
    elif isinstance(cloud, np.ndarray):
        name = "array"
        pts = np.asarray(cloud, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise CloudError(f"cloud array: expected N×3 points, got shape {pts.shape}")
    elif hasattr(cloud, "points"):
        name = "point cloud"
        pts = np.asarray(cloud.points, dtype=float)
    else:
        raise CloudError(
            f"cannot use a {type(cloud).__name__} as a point cloud",
            hint="pass a file path, an N×3 array or an open3d PointCloud",
        )
    finite = np.all(np.isfinite(pts), axis=1)
    return pts[finite], name


_UNITS = (
    (1000.0, "metres", "1000"),
    (100.0, "decimetres", "100"),
    (25.4, "inches", "25.4"),
    (10.0, "centimetres", "10"),
    (0.001, "micrometres", "0.001"),
)


def check_cloud(pts: np.ndarray, name: str, part: PartSpec, min_points: int) -> None:
    """Refuse clouds that cannot hold a scan of ``part``: too few points, or a size far
    from the part's (then say which unit would fit)."""
    if len(pts) == 0:
        raise CloudError(f"cloud {name}: no valid points")
    if len(pts) < min_points:
        raise CloudError(
            f"cloud {name}: {len(pts)} points, at least {min_points} are needed to register the part",
            hint="scan at a finer resolution, or lower min_points in the registrar config",
        )
    lo, hi = np.percentile(pts, [1, 99], axis=0)
    extent = float(np.max(hi - lo))
    size = np.asarray(part.size, dtype=float)
    smallest, diag = float(size.min()), float(np.linalg.norm(size))
    fits = 0.3 * smallest <= extent <= 100 * diag
    if fits:
        return
    for factor, unit, scale in _UNITS:
        if 0.3 * smallest <= extent * factor <= 3 * diag:
            raise CloudError(
                f"cloud {name}: it spans {extent:.4g} units, but the part {part.name!r} is "
                f"{' × '.join(f'{s:g}' for s in size)} mm: the cloud looks like it is in {unit}",
                hint=f"convert it to mm, or set the registrar's scale to {scale} (dpc register --scale {scale})",
            )
    if extent < 0.3 * smallest:
        raise CloudError(
            f"cloud {name}: it spans only {extent:.4g} mm, much smaller than the part {part.name!r} "
            f"({' × '.join(f'{s:g}' for s in size)} mm)",
            hint="is it the right cloud, and in mm?",
        )
    raise CloudError(
        f"cloud {name}: it spans {extent:.4g} mm, far larger than the part {part.name!r} "
        f"({' × '.join(f'{s:g}' for s in size)} mm)",
        hint="crop the cloud to the part's surroundings, and check it is in mm",
    )
