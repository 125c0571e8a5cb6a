"""dpc's built-in feedback controllers (registered by :mod:`dpc_controllers.plugin`).

* :mod:`dpc_controllers.pid` — per-axis PID of thesis §4.2 (Table 4.2 gains).
* :mod:`dpc_controllers.direct` — the thesis's "without control algorithm": the offset
  is the error.
* :mod:`dpc_controllers.deadbeat` — adaptive deadbeat: one-step correction by an online
  (Kalman) estimate of the robot's response gain, guarded against overshoot.

Every controller satisfies :class:`dpc.devices.Controller`: ``reset()`` and
``update(error, dt_s) -> Correction``. They are deterministic pure functions of the
sequence of their inputs (no clock, no randomness) and refuse non-finite input with
:class:`ValueError`, so the engine can never send a NaN to a robot.

This module holds the few helpers the controllers share.
"""

from __future__ import annotations

import math

import numpy as np

from dpc.records import PoseError

POSITION = slice(0, 3)
"""Index range of x, y, z (mm) in a six-axis array."""
ROTATION = slice(3, 6)
"""Index range of w, p, r (deg) in a six-axis array."""


def error_array(error: PoseError, dt_s: float) -> np.ndarray:
    """The error as a float array of six, after checking it and ``dt_s``.

    :raises ValueError: a component of ``error`` is NaN or infinite, or ``dt_s`` is
        NaN, infinite or negative.
    """
    values = np.asarray(tuple(error), dtype=float)
    if values.shape != (6,):
        raise ValueError(f"pose error must have 6 components (x,y,z,w,p,r), got {values.shape}")
    if not np.isfinite(values).all():
        raise ValueError(f"pose error is not finite: {tuple(float(v) for v in values)}")
    dt = float(dt_s)
    if not math.isfinite(dt) or dt < 0.0:
        raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")
    return values


def saturate(
    step: np.ndarray, max_mm: float | None, max_deg: float | None
) -> tuple[np.ndarray, bool, bool]:
    """Limit one incremental step, keeping its direction.

    The position part is scaled so its length is at most ``max_mm``; the rotation
    part so its largest |w|,|p|,|r| is at most ``max_deg`` (None: no limit). Scaling
    a group as a whole keeps the tool moving along the error direction instead of
    bending the path as per-axis clipping would.

    :return: the limited step and whether the position / rotation group was limited.
    """
    out = np.array(step, dtype=float)
    pos_sat = rot_sat = False
    if max_mm is not None:
        length = math.hypot(*out[POSITION].tolist())
        if length > max_mm:
            out[POSITION] *= max_mm / length
            pos_sat = True
    if max_deg is not None:
        largest = float(np.abs(out[ROTATION]).max())
        if largest > max_deg:
            out[ROTATION] *= max_deg / largest
            rot_sat = True
    return out, pos_sat, rot_sat


def check_output(step: np.ndarray) -> np.ndarray:
    """Last line of defence: a step that is not finite is a bug, never sent."""
    if not np.isfinite(step).all():
        raise ValueError(f"controller produced a non-finite correction: {step.tolist()}")
    return step
