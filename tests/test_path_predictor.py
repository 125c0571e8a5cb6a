"""The tracker-rate predictor of follow_path: the arm's lag behind a known path, the
window estimate and its extrapolation, and latency compensation in a closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dpc.pathfollow.predictor import PathLag, PathPredictor
from dpc.response import ROBOT_PRESETS, TRACKER_PRESETS, RobotResponse
from dpc.response_model import ArmPredictor

ITP = 0.008
NOMINAL = ROBOT_PRESETS["nominal"]


def _ramp_rows(v_mm_s: float, seconds: float) -> np.ndarray:
    n = int(seconds / ITP) + 1
    rows = np.zeros((n, 6))
    rows[:, 0] = v_mm_s * ITP * np.arange(n)
    return rows


def test_an_ideal_arm_has_no_lag():
    lag = PathLag(ROBOT_PRESETS["ideal"], ITP, 0.0, _ramp_rows(20.0, 1.0))
    for t in (0.0, 0.1, 0.5, 0.99, 2.0):
        np.testing.assert_allclose(lag.at(t), 0.0, atol=1e-3)


@pytest.mark.parametrize("v", [10.0, 20.0, 50.0])
def test_lag_of_a_constant_speed_is_speed_times_dead_time_and_servo_lag(v):
    resp = RobotResponse(dead_time_s=0.016, servo_lag_s=0.033)
    lag = PathLag(resp, ITP, 0.0, _ramp_rows(v, 2.0))
    expected = -v * (0.016 + 0.033)
    # after the start transient; within one ITP of travel (the model's interpolation)
    for t in (0.5, 1.0, 1.5):
        assert lag.at(t)[0] == pytest.approx(expected, abs=v * ITP)
        np.testing.assert_allclose(lag.at(t)[1:], 0.0, atol=1e-12)
    # once the path stops the arm catches up
    assert abs(lag.at(3.0)[0]) < 1e-3 * v


def test_the_structural_mode_rings_after_the_path_starts_and_decays():
    lag = PathLag(NOMINAL, ITP, 0.0, _ramp_rows(50.0, 3.0))
    x = np.array([lag.at(t)[0] for t in np.arange(0.0, 3.0, 0.002)])
    steady = -50.0 * (NOMINAL.dead_time_s + NOMINAL.servo_lag_s)
    early = x[(np.arange(len(x)) * 0.002 > 0.05) & (np.arange(len(x)) * 0.002 < 0.5)]
    late = x[np.arange(len(x)) * 0.002 > 2.5]
    assert np.ptp(early - steady) > 0.05  # the step in speed excites the mode
    assert np.ptp(late - steady) < 0.05 * np.ptp(early - steady)


def test_the_window_estimate_extrapolates_a_ramp():
    pred = PathPredictor(NOMINAL, TRACKER_PRESETS["nominal"], ITP, 0.0, None)
    beta = lambda t: np.array([0.5 + 2.0 * t, -0.3, 0.1 * t, 0.01, 0.0, -0.02 * t])  # noqa: E731
    for k in range(20):
        t = k / 29.0
        pred.add(t, beta(t))  # no offsets sent: the error is β
    now = 19 / 29.0 + 0.05
    np.testing.assert_allclose(pred.target(now), beta(now + pred.lead_s), atol=1e-9)
    assert pred.lead_s == pytest.approx(ITP + 0.016 + 0.033 + 0.5 / 29.0)


def _closed_loop(lead: bool, drift_mm_s: float = 2.0, seed: int = 3) -> np.ndarray:
    """A bias β = 1 mm + drift·t on x, seen at 29 Hz with 50 ms latency and 0.02 mm noise
    through a plant that is the model itself; returns |β − arm| over 1–3 s."""
    rng = np.random.default_rng(seed)
    pred = PathPredictor(NOMINAL, TRACKER_PRESETS["nominal"], ITP, 0.0, None)
    if not lead:
        pred.lead_s = 0.0
    plant = ArmPredictor(NOMINAL, ITP, 0.0)
    beta = lambda t: 1.0 + drift_mm_s * t  # noqa: E731
    errs = []
    for k in range(int(3.0 * 29)):
        t_e = k / 29.0
        now = t_e + 0.05
        e = np.zeros(6)
        e[0] = beta(t_e) - plant.motion_at(t_e)[0] + rng.normal(0.0, 0.02)
        pred.add(t_e, e)
        delta = pred.target(now) - pred.sent
        pred.command(now, delta)
        plant.command(now, delta)
        if t_e > 1.0:
            errs.append(abs(beta(t_e) - plant.motion_at(t_e)[0]))
    return np.array(errs)


def test_latency_compensation_keeps_up_with_a_drifting_error():
    with_lead = _closed_loop(lead=True)
    without = _closed_loop(lead=False)
    # compensated: on target within the noise; uncompensated: behind by drift × lead
    assert float(np.sqrt(np.mean(with_lead**2))) < 0.03
    # behind by drift × (ITP + dead time + servo lag) ≈ 2 mm/s × 0.057 s
    assert float(np.mean(without)) > 0.1
    assert float(np.mean(with_lead)) < 0.5 * float(np.mean(without))


def test_no_overshoot_of_a_step_seen_late():
    """A 1 mm error seen at once: the arm (with its 10 Hz mode) goes there without
    ringing past it by more than a few hundredths — the offsets follow the estimate's
    steps, which the DPM rate limit and the servo smooth."""
    errs = _closed_loop(lead=True, drift_mm_s=0.0)
    assert errs.max() < 0.06
    assert math.isfinite(errs.mean())


@pytest.mark.parametrize("extra_s", [0.0, 0.04])
def test_a_cell_slower_than_its_model_has_its_extra_lag_estimated_and_left_alone(extra_s):
    # the tool starts moving at 20 mm/s at t = 0.3 s and stops at 1.3 s; the cell lags
    # extra_s more than the model: beta = c + extra_s * v(t) (+ tracker noise)
    rows = np.zeros((1, 6))
    run = _ramp_rows(20.0, 1.0)
    rows = np.vstack([run, np.repeat(run[-1:], 100, axis=0)])
    lag = PathLag(NOMINAL, ITP, 0.3, rows)
    rng = np.random.default_rng(5)
    c = np.array([0.5, -0.3, 0.2, 0.0, 0.0, 0.0])
    preds = {
        on: PathPredictor(NOMINAL, TRACKER_PRESETS["nominal"], ITP, 0.0, lag, extra_lag=on)
        for on in (False, True)
    }
    seen = {False: [], True: []}
    for k in range(60):  # 29 Hz for ~2 s
        t = k / 29.0
        beta = c + extra_s * lag.velocity(t) + rng.normal(0.0, 0.005, 6) * [1, 1, 1, 0, 0, 0]
        for on, pred in preds.items():
            # the error the tracker sees: beta - L - M (no offsets sent: M = 0)
            pred.add(t, beta - lag.at(t))
            if 0.9 < t < 1.6:  # cruise, the stop and after it
                seen[on].append(pred.target(t)[0] - c[0])
    assert preds[True].extra_lag_s == pytest.approx(extra_s, abs=0.004)
    assert preds[False].extra_lag_s == 0.0
    # with the estimate the offsets are the constant error only; without, they carry
    # the extra lag along the path (20 mm/s × 40 ms = 0.8 mm) and past the stop
    assert max(abs(x) for x in seen[True]) < 0.05
    if extra_s:
        assert max(abs(x) for x in seen[False]) > 0.5


def _residual_ringing_mm(profile, mode_hz: float, damping: float) -> float:
    """Peak of a structural mode (x'' + 2ζω x' + ω² x = −s''(t)) after the schedule's
    end, driven by the schedule's acceleration (mm)."""
    from scipy.signal import lsim

    w = 2.0 * math.pi * mode_hz
    t = np.arange(0.0, profile.duration_s + 1.0, 1e-4)
    s = np.asarray(profile.s(t), dtype=float)
    accel = np.gradient(np.gradient(s, t), t)
    _, x, _ = lsim(([-1.0], [1.0, 2.0 * damping * w, w * w]), accel, t)
    return float(np.max(np.abs(x[t > profile.duration_s])))


@pytest.mark.parametrize(("mode_hz", "speed"), [(10.0, 20.0), (8.0, 50.0), (15.0, 10.0)])
def test_mode_safe_ramps_stop_the_path_without_ringing(mode_hz, speed):
    from dpc.pathfollow.geometry import SpeedProfile
    from dpc.pathfollow.loop import mode_safe_accel

    response = RobotResponse(mode_hz=mode_hz, mode_damping=0.05)
    accel = mode_safe_accel(500.0, speed, response)
    assert accel < 500.0
    quick = _residual_ringing_mm(SpeedProfile(60.0, speed, 500.0), mode_hz, 0.05)
    safe = _residual_ringing_mm(SpeedProfile(60.0, speed, accel), mode_hz, 0.05)
    # exactly nulled without damping; ζ = 0.05 leaves a little (most at 50 mm/s, where
    # the 500 mm/s² ramp is 1.26 periods long already)
    assert safe < 0.25 * quick and safe < 0.03, (quick, safe)


def test_mode_safe_ramps_leave_a_cell_without_a_mode_alone():
    from dpc.pathfollow.loop import mode_safe_accel

    assert mode_safe_accel(500.0, 20.0, RobotResponse()) == 500.0
    slow = mode_safe_accel(50.0, 20.0, RobotResponse(mode_hz=10.0, mode_damping=0.05))
    assert slow == 50.0  # already gentler than the mode needs


@pytest.mark.parametrize("v", [20.0, 50.0])
def test_the_lag_leaves_a_line_never_and_a_circle_inward_by_the_first_order_cut(v):
    resp = RobotResponse(dead_time_s=0.016, servo_lag_s=0.033)
    line = PathLag(resp, ITP, 0.0, _ramp_rows(v, 2.0))
    for t in (0.3, 1.0, 1.9, 2.5):  # along the line and once it stopped: on the path
        np.testing.assert_allclose(line.off_path(t), 0.0, atol=1e-6)
    r, seconds = 40.0, 4.0
    w = v / r
    t = ITP * np.arange(int(seconds / ITP) + 1)
    rows = np.zeros((len(t), 6))
    rows[:, 0], rows[:, 1] = r * np.sin(w * t), r * (1.0 - np.cos(w * t))  # centre (0, r)
    circle = PathLag(resp, ITP, 0.0, rows)
    for tq in (1.0, 2.0, 3.0):
        d = circle.off_path(tq)
        k = round(tq / ITP)
        inward = (np.array([0.0, r]) - rows[k, :2]) / r
        # a first-order lag of a circular motion runs on a circle smaller by the factor
        # 1/√(1 + (ωτ)²); the dead time is a delay along it
        cut = r * (1.0 - 1.0 / math.sqrt(1.0 + (w * 0.033) ** 2))
        assert float(d[:2] @ inward) == pytest.approx(cut, rel=0.15, abs=2e-4)
        assert abs(float(np.linalg.norm(d[:2]) - d[:2] @ inward)) < 0.2 * cut + 1e-4
