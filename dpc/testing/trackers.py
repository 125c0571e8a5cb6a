"""Trackers: :func:`check_tracker_type` and its checks of measurements, timestamps
and frame rate, ground truth and the hand probe; :data:`DEFAULT_RANGE_MM`."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from itertools import pairwise
from typing import Any

import numpy as np
from pydantic import BaseModel

from dpc.devices import DeviceContext, GroundTruth, Prober
from dpc.plugin import TrackerType
from dpc.records import Measurement
from dpc.spatial import rotation_angle_deg
from dpc.testing._checker import ConformanceReport, _Checker
from dpc.testing._devices import (
    _begin,
    _close_unconnected,
    _device_under_test,
    _positive_number,
    _quiet_close,
)
from dpc.testing.poses import _rigid_problem
from dpc.testing.schema import _check_bad_configs

DEFAULT_RANGE_MM: tuple[float, float] = (50.0, 20_000.0)
"""Plausible distance (mm) of a tracked model from the sensor origin: a tracker sees
nothing closer than 5 cm nor farther than 20 m. A tracker reporting metres gives
|t| < 20 for everything in a cell, micrometres give |t| > 20 000 000: both fail."""


def check_tracker_type(
    record: TrackerType,
    config: Mapping[str, Any] | BaseModel | None = None,
    context: DeviceContext | None = None,
    *,
    frames: int = 8,
    timeout_s: float | None = None,
    range_mm: tuple[float, float] = DEFAULT_RANGE_MM,
    probe_feature: str | None = None,
    probe_count: int = 3,
    truth_tolerance: tuple[float, float] = (5.0, 1.0),
    bad_configs: Iterable[Mapping[str, Any]] = (),
    rigid_tol: float = 1e-6,
) -> ConformanceReport:
    """Check a tracker plugin: the record and schema (:func:`check_record`), then a
    device from ``factory(config, context)``:

    - satisfies :class:`dpc.devices.Tracker` (``rate_hz`` a frame rate in Hz);
    - ``connect()`` then ``frames`` reads (each within ``timeout_s``, default
      max(2 s, 20 frame periods)) return :class:`dpc.records.Measurement` whose poses
      are proper rigid ``model2sensor`` transforms in mm, each at a distance from the
      sensor within ``range_mm`` (:data:`DEFAULT_RANGE_MM`); at least one model seen;
    - timestamps (s, the context clock) finite, never decreasing, strictly increasing
      for fresh frames, not after ``received`` nor after the clock's now; the median
      fresh-frame interval within 0.2–10 frame periods;
    - if the tracker offers :class:`dpc.devices.GroundTruth`: true poses are rigid mm
      transforms and the measured ones are within ``truth_tolerance`` (mm, deg) of
      them; if :class:`dpc.devices.Prober`: ``probe(probe_feature, probe_count)``
      gives ``probe_count``×3 finite points in mm (default feature:
      ``"<part name>/<first hole>"`` of ``context.part``, as the engine asks);
    - ``close()`` twice, also on an instance never connected; each of
      ``bad_configs`` fails with a ValidationError or a ConfigError.

    The default context is :func:`make_context` (simulated clock). Raises
    :class:`ConformanceError`; returns the report.
    """
    ck, cfg, ctx = _begin(record, "tracker", config, context)
    with _device_under_test(ck, record, cfg, ctx, "tracker") as tracker:
        rate = _positive_number(ck, "tracker.protocol", "rate_hz", tracker.rate_hz, 10_000.0)
        timeout = timeout_s if timeout_s is not None else max(2.0, 20.0 / rate)
        with ck.rule("tracker.connect", "in connect()"):
            tracker.connect()
        got: list[Measurement] = []
        for i in range(frames):
            with ck.rule("tracker.read", f"in read(timeout_s={timeout:g}) #{i + 1}"):
                m = tracker.read(timeout_s=timeout)
            now = ctx.clock.now()
            _check_measurement(ck, m, i, now, range_mm, rigid_tol)
            got.append(m)
        seen = sorted({name for m in got for name in m.poses})
        ck.require(
            bool(seen),
            "tracker.sees",
            f"no model visible in {frames} frames: units and frames cannot be checked "
            "(give a config or context in which the tracker sees something)",
        )
        ck.ok("tracker.sees")
        _check_timing(ck, got, rate)
        _check_ground_truth(ck, tracker, got[-1], range_mm, truth_tolerance, rigid_tol)
        feature = probe_feature
        part = ctx.part
        if feature is None and part is not None and getattr(part, "holes", None):
            feature = f"{part.name}/{part.holes[0].id}"
        _check_probe(ck, tracker, feature, probe_count, range_mm)
    _close_unconnected(ck, record, cfg, ctx, "tracker")
    _check_bad_configs(ck, record, bad_configs, ctx, _quiet_close)
    return ck.report


def _check_measurement(
    ck: _Checker,
    m: Any,
    index: int,
    now: float,
    range_mm: tuple[float, float],
    tol: float,
) -> None:
    where = f"frame #{index + 1}"
    ck.require(
        isinstance(m, Measurement),
        "tracker.measurement",
        f"read() returned {type(m).__name__}, expected dpc.records.Measurement",
    )
    ck.require(
        isinstance(m.poses, Mapping) and all(isinstance(k, str) for k in m.poses),
        "tracker.measurement",
        f"{where}: poses must map model names (str) to 4×4 arrays, got {m.poses!r}",
    )
    for name, value in dict(m.residual_mm).items():
        ck.require(
            isinstance(value, int | float) and math.isfinite(value) and value >= 0,
            "tracker.measurement",
            f"{where}: residual_mm[{name!r}] = {value!r} is not a finite length ≥ 0 (mm)",
        )
    ck.ok("tracker.measurement")
    for name, T in m.poses.items():
        problem = _rigid_problem(T, tol)
        ck.require(
            problem is None, "tracker.rigid", f"{where}: pose of {name!r} (model2sensor) {problem}"
        )
        d = float(np.linalg.norm(np.asarray(T, dtype=float)[:3, 3]))
        lo, hi = range_mm
        ck.require(
            lo <= d <= hi,
            "tracker.units_mm",
            f"{where}: model {name!r} is {d:.4g} from the sensor origin, outside the "
            f"plausible {lo:g}–{hi:g} mm"
            + (" — metres instead of millimetres?" if d < lo else "")
            + " (pass range_mm=... for an unusual cell)",
        )
    ck.ok("tracker.rigid")
    ck.ok("tracker.units_mm")
    t = m.timestamp
    ck.require(
        isinstance(t, int | float) and math.isfinite(t),
        "tracker.timestamps",
        f"{where}: timestamp {t!r} is not a finite time (s)",
    )
    if m.received is not None:
        ck.require(
            math.isfinite(m.received) and m.received >= t - 1e-9,
            "tracker.timestamps",
            f"{where}: received {m.received!r} s is before the exposure timestamp {t!r} s",
        )
    ck.require(
        t <= now + 1e-6,
        "tracker.timestamps",
        f"{where}: exposure timestamp {t:.6f} s is after the clock's now {now:.6f} s: "
        "timestamps must be on the job clock (context.clock) and frames must not come from the future",
    )


def _check_timing(ck: _Checker, got: Sequence[Measurement], rate: float) -> None:
    times = [m.timestamp for m in got]
    for i in range(1, len(times)):
        ck.require(
            times[i] >= times[i - 1],
            "tracker.timestamps",
            f"timestamps go backwards: frame #{i} at {times[i - 1]:.6f} s, "
            f"frame #{i + 1} at {times[i]:.6f} s",
        )
    fresh = [m.timestamp for m in got if not m.stale]
    for a, b in pairwise(fresh):
        ck.require(
            b > a,
            "tracker.timestamps",
            f"two fresh (not stale) frames share timestamp {a:.6f} s: mark a repeated frame stale",
        )
    ck.ok("tracker.timestamps")
    if len(fresh) < 3:
        ck.skip("tracker.rate", f"only {len(fresh)} fresh frames")
        return
    median = float(np.median(np.diff(fresh)))
    period = 1.0 / rate
    ck.require(
        0.2 * period <= median <= 10.0 * period,
        "tracker.rate",
        f"frames arrive every {median * 1e3:.4g} ms (median) but rate_hz = {rate:g} "
        f"says {period * 1e3:.4g} ms (timestamps in s? rate_hz in Hz?)",
    )
    ck.ok("tracker.rate")


def _check_ground_truth(
    ck: _Checker,
    tracker: Any,
    last: Measurement,
    range_mm: tuple[float, float],
    tolerance: tuple[float, float],
    tol: float,
) -> None:
    rule = "tracker.ground_truth"
    if not isinstance(tracker, GroundTruth):
        ck.not_applicable(rule, "no true_poses() (optional: simulated trackers)")
        return
    with ck.rule(rule, "in true_poses()"):
        truth = tracker.true_poses()
    ck.require(isinstance(truth, Mapping), rule, f"true_poses() returned {type(truth).__name__}")
    for name, T in truth.items():
        problem = _rigid_problem(T, tol)
        ck.require(problem is None, rule, f"true pose of {name!r} {problem}")
        d = float(np.linalg.norm(np.asarray(T, dtype=float)[:3, 3]))
        ck.require(
            range_mm[0] <= d <= range_mm[1],
            rule,
            f"true pose of {name!r} is {d:.4g} from the sensor, outside {range_mm} mm",
        )
    common = [n for n in last.poses if n in truth]
    ck.require(
        bool(common) or not last.poses,
        rule,
        f"measured models {sorted(last.poses)} have no true pose (true: {sorted(truth)})",
    )
    for name in common:
        M, T = np.asarray(last.poses[name], float), np.asarray(truth[name], float)
        dmm = float(np.linalg.norm(M[:3, 3] - T[:3, 3]))
        ddeg = rotation_angle_deg(M[:3, :3] @ T[:3, :3].T)
        ck.require(
            dmm <= tolerance[0] and ddeg <= tolerance[1],
            rule,
            f"measured {name!r} is {dmm:.3f} mm / {ddeg:.3f}° from its true pose (tolerance "
            f"{tolerance[0]:g} mm / {tolerance[1]:g}°): same frame and units as the measurements?",
        )


def _check_probe(
    ck: _Checker, tracker: Any, feature: str | None, count: int, range_mm: tuple[float, float]
) -> None:
    rule = "tracker.probe"
    if not isinstance(tracker, Prober):
        ck.not_applicable(rule, "no probe() (optional: trackers with a hand probe)")
        return
    if feature is None:
        ck.skip(rule, "no probe_feature given and no part with holes in the context")
        return
    with ck.rule(rule, f"in probe({feature!r}, {count})"):
        pts = np.asarray(tracker.probe(feature, count), dtype=float)
    ck.require(
        pts.shape == (count, 3),
        rule,
        f"probe({feature!r}, {count}) returned shape {pts.shape}, expected ({count}, 3)",
    )
    ck.require(np.all(np.isfinite(pts)), rule, "probed points contain NaN or infinity")
    d = np.linalg.norm(pts, axis=1)
    ck.require(
        bool(np.all((d >= range_mm[0]) & (d <= range_mm[1]))),
        rule,
        f"probed points lie {d.min():.4g}–{d.max():.4g} from the sensor origin, outside "
        f"{range_mm[0]:g}–{range_mm[1]:g} mm (metres?)",
    )
