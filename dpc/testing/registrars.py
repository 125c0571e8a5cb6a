"""Registrars: :func:`check_registrar_type` — a well-formed rigid ``part2cloud`` in
mm, the part where the cloud is, close to a known truth, the same when repeated."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel

from dpc.devices import DeviceContext, Registration
from dpc.plugin import RegistrarType
from dpc.spatial import rotation_angle_deg
from dpc.testing._checker import ConformanceReport, _Checker
from dpc.testing._devices import _begin, _build, _check_protocol, _close_twice, _quiet_close
from dpc.testing.poses import _rigid_problem, check_rigid_mm
from dpc.testing.schema import _check_bad_configs


def check_registrar_type(
    record: RegistrarType,
    config: Mapping[str, Any] | BaseModel | None = None,
    context: DeviceContext | None = None,
    *,
    cloud: Any,
    part: Any,
    cloud_points: Any = None,
    truth: Any = None,
    tolerance: tuple[float, float] = (1.0, 1.0),
    repeat: bool = True,
    bad_configs: Iterable[Mapping[str, Any]] = (),
) -> ConformanceReport:
    """Check a registrar plugin on one ``cloud`` (what the engine passes: a file path;
    mm) and ``part`` (a :class:`dpc.part.PartSpec`): the record and schema; the device
    satisfies :class:`dpc.devices.Registrar`; ``register(cloud, part)`` returns a
    :class:`dpc.devices.Registration` with a rigid ``part2cloud`` (mm), a finite
    ``rmse_mm`` ≥ 0, ``fitness`` in [0, 1] and ``ambiguity`` None or ≥ 0; the part
    origin lies in the cloud's bounding box grown by the part's size (``cloud_points``,
    N×3 mm, or the cloud itself if it is an array); within ``tolerance`` (mm, deg) of
    ``truth`` (part2cloud) if given; the same result when repeated (``repeat``);
    ``close()`` twice if it has one; ``bad_configs`` fail with a ValidationError or a
    ConfigError.
    """
    ck, cfg, ctx = _begin(record, "registrar", config, context)
    registrar = _build(ck, record, cfg, ctx)
    try:
        _check_protocol(ck, registrar, "registrar")
        with ck.rule("registrar.result", "in register(cloud, part)"):
            reg = registrar.register(cloud, part)
        T = _check_registration(ck, reg)
        pts = cloud_points
        if pts is None and not isinstance(cloud, str | Path):
            pts = getattr(cloud, "points", cloud)
        _check_in_cloud(ck, T, pts, part)
        if truth is not None:
            G = check_rigid_mm(truth, "truth (part2cloud)")
            dmm = float(np.linalg.norm(T[:3, 3] - G[:3, 3]))
            ddeg = rotation_angle_deg(T[:3, :3] @ G[:3, :3].T)
            ck.require(
                dmm <= tolerance[0] and ddeg <= tolerance[1],
                "registrar.truth",
                f"part2cloud is {dmm:.3f} mm / {ddeg:.3f}° from the truth (tolerance "
                f"{tolerance[0]:g} mm / {tolerance[1]:g}°)",
            )
            ck.ok("registrar.truth")
        else:
            ck.skip("registrar.truth", "no truth given")
        if repeat:
            with ck.rule("registrar.deterministic", "in a second register(cloud, part)"):
                again = registrar.register(cloud, part)
            T2 = _check_registration(ck, again)
            ck.require(
                float(np.max(np.abs(T2 - T))) <= 1e-6,
                "registrar.deterministic",
                "the same cloud and part registered twice gave different part2cloud "
                f"(max difference {float(np.max(np.abs(T2 - T))):.3g}): seed any randomness",
            )
            ck.ok("registrar.deterministic")
        _close_twice(ck, registrar, "registrar", "registrar.close")
    finally:
        _quiet_close(registrar)
    _check_bad_configs(ck, record, bad_configs, ctx, _quiet_close)
    return ck.report


def _check_registration(ck: _Checker, reg: Any) -> np.ndarray:
    rule = "registrar.result"
    ck.require(
        isinstance(reg, Registration),
        rule,
        f"register() returned {type(reg).__name__}, expected dpc.devices.Registration",
    )
    problem = _rigid_problem(reg.part2cloud, 1e-6)
    ck.require(problem is None, rule, f"part2cloud {problem}")
    ck.require(
        isinstance(reg.rmse_mm, int | float) and math.isfinite(reg.rmse_mm) and reg.rmse_mm >= 0,
        rule,
        f"rmse_mm {reg.rmse_mm!r} is not a finite length ≥ 0 (mm)",
    )
    ck.require(
        isinstance(reg.fitness, int | float) and 0.0 <= reg.fitness <= 1.0,
        rule,
        f"fitness {reg.fitness!r} is not a fraction in [0, 1]",
    )
    ck.require(
        reg.ambiguity is None
        or (
            isinstance(reg.ambiguity, int | float)
            and math.isfinite(reg.ambiguity)
            and reg.ambiguity >= 0
        ),
        rule,
        f"ambiguity {reg.ambiguity!r} is neither None nor a finite number ≥ 0",
    )
    ck.require(
        isinstance(reg.details, dict), rule, f"details is {type(reg.details).__name__}, not a dict"
    )
    return np.asarray(reg.part2cloud, dtype=float)


def _check_in_cloud(ck: _Checker, T: np.ndarray, points: Any, part: Any) -> None:
    rule = "registrar.units_mm"
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        pts = None
    if pts is None or pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        ck.skip(rule, "no cloud_points (N×3, mm) to compare the part position with")
        return
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    size = float(max(getattr(part, "size", (0.0,)) or (0.0,)))
    lo, hi = pts.min(axis=0) - size, pts.max(axis=0) + size
    t = T[:3, 3]
    ck.require(
        bool(np.all((t >= lo) & (t <= hi))),
        rule,
        f"the part origin {t.round(3).tolist()} lies outside the cloud's bounding box "
        f"{lo.round(1).tolist()}–{hi.round(1).tolist()} mm grown by the part size: wrong units "
        "or the inverse transform (cloud2part)?",
    )
    ck.ok(rule)
