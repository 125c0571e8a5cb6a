"""Frame-to-frame correlated measurement noise of a simulated optical tracker.

A stereo CMM's pose noise is not white: air turbulence, thermal drift of the camera
bar and the target-extraction of overlapping exposures make consecutive frames err
alike. Thesis §3.4 shows it: the 10-frame means of a static tool still wander by
≈ 0.03 mm in Z, where white noise of the same σ (0.021 mm) predicts ≈ 0.020 mm. The
simplest process with that property is AR(1) per axis,

    n_k = ρ n_{k−1} + √(1 − ρ²) σ ε_k,     ε_k ~ N(0, 1),

whose marginal σ is that of white noise (so the static p-p of §3.4 is unchanged) and
whose lag-one correlation is ρ. Frames not exposed (an occlusion) still let the
process run: after m frames, ``n = ρᵐ n_prev + √(1 − ρ²ᵐ) σ ε``. With ρ = 0 the draws
are exactly those of white noise (the same random stream as before this model).

:func:`window_wander_ratio` gives the wander of N-frame means relative to white noise
(√ of the variance factor of an AR(1) mean); ρ = 0.43 gives 1.50 for N = 10, which is
the ``nominal`` preset of :data:`dpc.response.TRACKER_PRESETS`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, Field, Strict, model_validator

from dpc.errors import ConfigError
from dpc.response import TRACKER_PRESETS, TrackerResponse, parse_dynamics


class CorrelatedNoise:
    """AR(1) noise streams (one per key, e.g. ``"tool:pos"``) with a given marginal σ."""

    def __init__(self, rng: np.random.Generator, correlation: float) -> None:
        if not 0.0 <= correlation < 1.0:
            raise ValueError(f"noise correlation {correlation} outside [0, 1)")
        self.rng = rng
        self.rho = float(correlation)
        self._state: dict[str, tuple[int, np.ndarray]] = {}

    def draw(self, key: str, sigma: np.ndarray | float, frame: int, size: int = 3) -> np.ndarray:
        """The noise of stream ``key`` at frame index ``frame`` (monotonic per key):
        shape ``size``, marginal standard deviation ``sigma`` (per component)."""
        e = self.rng.normal(0.0, 1.0, size)
        if self.rho == 0.0:
            return e * sigma
        prev = self._state.get(key)
        if prev is None:
            z = e
        else:
            m = max(frame - prev[0], 1)
            a = self.rho**m
            z = a * prev[1] + math.sqrt(1.0 - a * a) * e
        self._state[key] = (frame, z)
        return z * sigma


def window_wander_ratio(correlation: float, frames: int) -> float:
    """Standard deviation of the mean of ``frames`` consecutive AR(1) samples divided by
    that of white noise with the same σ: √(1 + 2 Σₖ (1 − k/N) ρᵏ)."""
    k = np.arange(1, frames)
    return math.sqrt(1.0 + 2.0 * float(np.sum((1.0 - k / frames) * correlation**k)))


def tracker_response(
    dynamics: str | Mapping[str, Any], latency_s: float | None, where: str = "dynamics"
) -> TrackerResponse:
    """The tracker response of a ``dynamics`` value (preset or mapping), with an explicit
    ``latency_s`` (when not None) taking precedence over the preset's latency."""
    response = parse_dynamics(dynamics, TRACKER_PRESETS, where)
    if latency_s is not None:
        response = response.model_copy(update={"latency_s": float(latency_s)})
    return response


def check_tracker_dynamics(dynamics: str | Mapping[str, Any], latency_s: float | None) -> None:
    """For pydantic validators: a bad ``dynamics`` value as a ValueError naming the key."""
    try:
        tracker_response(dynamics, latency_s)
    except ConfigError as exc:
        raise ValueError(str(exc)) from None


class TrackerDynamicsConfig(BaseModel):
    """The config keys of a simulated tracker's latency and noise colour (the ``sim``
    tracker, the C-Track emulator): ``dynamics`` and an overriding ``latency_s``."""

    latency_s: Annotated[float, Strict()] | None = Field(
        None,
        ge=0,
        le=1.0,
        description="delay from exposure to delivery (s); overrides the latency of `dynamics` "
        "(default: the preset's, 15 ms for ideal)",
    )
    dynamics: str | dict[str, Any] = Field(
        "ideal",
        description="pipeline latency and noise colour: a preset (ideal: 15 ms, white noise; "
        "nominal: 50 ms, frame-to-frame correlation 0.43 — the wander of 10-frame means of "
        "thesis §3.4; pessimistic: 70 ms, 0.6) or a mapping of latency_s, noise_correlation "
        "that may start from `preset: NAME`",
    )

    @model_validator(mode="after")
    def _check_tracker_dynamics(self) -> TrackerDynamicsConfig:
        check_tracker_dynamics(self.dynamics, self.latency_s)
        return self

    @property
    def response(self) -> TrackerResponse:
        """Latency and noise colour (:class:`dpc.response.TrackerResponse`)."""
        return tracker_response(self.dynamics, self.latency_s)
