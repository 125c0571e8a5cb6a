"""Controllers: :func:`check_controller_type` — corrections finite, deterministic,
forgotten on ``reset()``, zero for a zero error and of the error's sign per axis."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from pydantic import BaseModel

from dpc.devices import DeviceContext
from dpc.plugin import ControllerType
from dpc.records import PoseError
from dpc.testing._checker import ConformanceReport, _Checker, _fresh
from dpc.testing._devices import (
    _begin,
    _build,
    _check_protocol,
    _close_twice,
    _quiet_close,
    _require_correction,
)
from dpc.testing.schema import _check_bad_configs

_ERRORS: tuple[tuple[float, ...], ...] = (
    (2.0, -1.0, 0.5, 0.3, -0.2, 0.1),
    (1.1, -0.55, 0.3, 0.16, -0.1, 0.05),
    (0.45, -0.2, 0.12, 0.06, -0.04, 0.02),
    (0.12, -0.06, 0.03, 0.02, -0.01, 0.006),
    (-0.03, 0.02, -0.01, -0.004, 0.003, -0.002),
    (0.011, -0.004, 0.006, 0.002, -0.001, 0.001),
    (3.0, 2.0, -1.5, -0.4, 0.3, 0.2),
    (1.4, 0.9, -0.7, -0.2, 0.12, 0.1),
    (0.3, 0.2, -0.15, -0.05, 0.03, 0.02),
    (0.02, 0.01, -0.01, -0.005, 0.002, 0.001),
)
"""A closed-loop-like error sequence (mm, deg): two approaches from a few mm and
tenths of a degree, overshoot, noise-level errors."""


_DTS: tuple[float, ...] = (0.0, 0.345, 0.345, 0.4, 0.3, 0.345, 0.0, 0.345, 0.5, 0.345)


_DISTURB: tuple[tuple[float, ...], ...] = (
    (-6.0, 4.0, 5.0, 1.5, -1.0, 0.8),
    (-0.07, 0.08, 0.09, 0.06, -0.07, 0.05),
    (-0.06, 0.07, 0.08, 0.05, -0.06, 0.04),
    (-0.05, 0.06, 0.07, 0.04, -0.05, 0.03),
)


def check_controller_type(
    record: ControllerType,
    config: Mapping[str, Any] | BaseModel | None = None,
    context: DeviceContext | None = None,
    *,
    errors: Sequence[tuple[Sequence[float], float]] | None = None,
    bad_configs: Iterable[Mapping[str, Any]] = (),
) -> ConformanceReport:
    """Check a controller plugin: the record and schema; the device satisfies
    :class:`dpc.devices.Controller`; every ``update(error, dt_s)`` returns a finite
    :class:`dpc.records.Correction` (mm, deg, uframe); it is deterministic (two
    instances fed the same ``errors`` — pairs of six error values (mm, deg) and dt (s)
    — give the same corrections, whatever a third one does meanwhile) and ``reset()``
    forgets everything (after other inputs, then reset, the same sequence gives the
    same corrections); after reset a zero error gives a zero correction and a
    single-axis error a correction of the same sign on that axis; ``close()`` twice if
    it has one; ``bad_configs`` fail with a ValidationError or a ConfigError.
    """
    ck, cfg, ctx = _begin(record, "controller", config, context)
    seq = (
        [(PoseError(*map(float, e)), float(dt)) for e, dt in errors]
        if errors is not None
        else [(PoseError(*e), dt) for e, dt in zip(_ERRORS, _DTS, strict=True)]
    )
    disturb = [(PoseError(*e), 0.345 if i else 0.0) for i, e in enumerate(_DISTURB)]
    first = _build(ck, record, cfg, ctx)
    second = _build(ck, record, cfg, _fresh(ctx))
    try:
        _check_protocol(ck, first, "controller")

        def run(c: Any, inputs: Sequence[tuple[PoseError, float]], what: str) -> np.ndarray:
            out = []
            for k, (e, dt) in enumerate(inputs):
                with ck.rule("controller.output", f"in update() #{k + 1} of {what}"):
                    u = c.update(e, dt)
                _require_correction(ck, "controller.output", f"update({tuple(e)}, {dt})", u)
                out.append(tuple(u))
            return np.array(out, dtype=float)

        with ck.rule("controller.reset", "in reset()"):
            first.reset()
            second.reset()
        a = run(first, seq, "the test sequence")
        run(first, disturb, "a disturbing sequence")
        b = run(second, seq, "the test sequence on a second instance")
        _same(ck, "controller.deterministic", a, b, "two instances fed the same errors")
        with ck.rule("controller.reset", "in reset()"):
            first.reset()
        c = run(first, seq, "the test sequence after reset()")
        _same(ck, "controller.reset", a, c, "the same errors after other inputs and reset()")
        with ck.rule("controller.reset", "in reset()"):
            first.reset()
        d = run(first, seq, "the test sequence after a second reset()")
        _same(ck, "controller.reset", a, d, "the same errors after reset() twice")
        _check_controller_response(ck, first)
        _close_twice(ck, first, "controller", "controller.close")
    finally:
        _quiet_close(second)
    _check_bad_configs(ck, record, bad_configs, ctx, _quiet_close)
    return ck.report


def _same(ck: _Checker, rule: str, a: np.ndarray, b: np.ndarray, what: str) -> None:
    if a.shape == b.shape and np.allclose(a, b, rtol=0.0, atol=1e-12):
        ck.ok(rule)
        return
    k = int(np.argmax(np.any(~np.isclose(a, b, rtol=0.0, atol=1e-12), axis=1)))
    ck.fail(
        rule,
        f"{what} gave different corrections: update #{k + 1} gave {a[k].tolist()} then "
        f"{b[k].tolist()} (hidden state not reset, shared between instances, or randomness)",
    )


def _check_controller_response(ck: _Checker, c: Any) -> None:
    with ck.rule("controller.zero", "in reset(), update(zero error, 0)"):
        c.reset()
        u = c.update(PoseError(0, 0, 0, 0, 0, 0), 0.0)
    ck.require(
        bool(np.allclose(tuple(u), 0.0, atol=1e-9)),
        "controller.zero",
        f"a zero error right after reset() gave the correction {tuple(u)}",
    )
    ck.ok("controller.zero")
    for axis in range(6):
        for sign in (1.0, -1.0):
            e = [0.0] * 6
            e[axis] = sign * (1.0 if axis < 3 else 0.2)
            with ck.rule("controller.direction", f"in reset(), update({e}, 0)"):
                c.reset()
                u = tuple(c.update(PoseError(*e), 0.0))
            ck.require(
                u[axis] * sign > 0.0,
                "controller.direction",
                f"the error {e} (mm, deg) right after reset() gave {list(u)}: the correction "
                "must move that axis toward the target (same sign as the error)",
            )
    with ck.rule("controller.reset", "in reset()"):
        c.reset()
    ck.ok("controller.direction")
