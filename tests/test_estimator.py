"""Unit tests of the correction loop's model-based parts: the arm predictor and the
input shaper (dpc.response_model), the Kalman estimator (dpc.estimator), the frame
gate and the tracking context manager (dpc.correction), the true-overshoot metric,
and the response-tuned controllers (pid simc, predictive)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import installed
from hypothesis import given, settings
from hypothesis import strategies as st

from dpc.clock import SimClock
from dpc.correction import Actuator, FixedTarget, FrameGate, GateTimeout, LoopSettings, tracking
from dpc.errors import AbortError, TrackingLost
from dpc.estimator import AUTO_CANCEL_AFTER_S, KalmanEstimator
from dpc.recipe.schema import EstimatorSpec, FilterSpec, Safety, Tolerance, WaitSpec
from dpc.records import Correction, Measurement, PoseError
from dpc.report.metrics import overshoot_true
from dpc.response import ROBOT_PRESETS, TRACKER_PRESETS, RobotResponse
from dpc.response_model import (
    ArmPredictor,
    ResponseChain,
    cancelling_increments,
    shaped_increments,
)
from dpc.spatial import make_transform

ITP = 0.008


def _response_of(pred_response: RobotResponse, plant: RobotResponse, inc: np.ndarray, t0: float):
    pred = ArmPredictor(plant, ITP, t0)
    for k, d in enumerate(inc):
        pred.command(t0 + k * ITP, d)
    ts = np.arange(t0, t0 + 2.0, 0.002)
    return ts, np.array([pred.motion_at(t) for t in ts])


def test_ideal_arm_follows_the_rate_limited_queue() -> None:
    pred = ArmPredictor(ROBOT_PRESETS["ideal"], ITP, 0.0)
    pred.command(0.0, np.array([1.0, 0, 0, 0, 0, 0]))
    # 0.2 mm per ITP: 5 ITPs, then in place and still
    assert pred.motion_at(3 * ITP)[0] == pytest.approx(0.6, abs=0.21)
    assert pred.motion_at(0.1)[0] == pytest.approx(1.0, abs=1e-9)
    assert pred.queue_ticks() == 0


def test_nominal_arm_lags_by_the_dead_time_and_settles_on_the_command() -> None:
    resp = ROBOT_PRESETS["nominal"]
    pred = ArmPredictor(resp, ITP, 0.0)
    pred.command(0.0, np.array([0.1, 0, 0, 0, 0, 0]))
    assert abs(pred.motion_at(resp.dead_time_s)[0]) < 1e-9  # nothing before the dead time
    assert 0.0 < pred.motion_at(0.06)[0] < 0.1
    assert pred.motion_at(3.0)[0] == pytest.approx(0.1, abs=1e-4)


@settings(max_examples=25, deadline=None)
@given(
    mag=st.floats(0.02, 4.0),
    rot=st.floats(0.0, 0.5),
    kind=st.sampled_from(["zv", "zvd"]),
    preset=st.sampled_from(["nominal", "pessimistic"]),
)
def test_shaped_move_sums_to_the_correction_within_limits_and_leaves_no_ringing(
    mag, rot, kind, preset
) -> None:
    resp = ROBOT_PRESETS[preset]
    u = np.array([mag, -0.3 * mag, 0.0, rot, 0.0, 0.0])
    inc = shaped_increments(resp, ITP, kind, u)
    np.testing.assert_allclose(inc.sum(axis=0), u, atol=1e-12)
    assert np.all(np.linalg.norm(inc[:, :3], axis=1) <= 0.2 + 1e-12)
    assert np.all(np.linalg.norm(inc[:, 3:], axis=1) <= 0.05 + 1e-12)
    ts, m = _response_of(resp, resp, inc, 0.0013)
    _, m0 = _response_of(resp, resp, shaped_increments(resp, ITP, "none", u), 0.0013)
    late = ts > len(inc) * ITP + 0.4  # the lag's own transient has decayed
    shaped = np.abs(m[late, 0] - u[0]).max()
    plain = np.abs(m0[late, 0] - u[0]).max()
    # a tenth of the unshaped ringing, or (where a ramp happens to last a whole number
    # of periods and rings little itself) a few µm per mm of move
    assert shaped <= max(0.12 * plain, 0.003 * mag) + 1e-4


def test_cancelling_move_removes_ringing_already_there() -> None:
    resp = ROBOT_PRESETS["nominal"]
    w = 2 * math.pi * resp.mode_hz
    z = resp.mode_damping
    p = complex(-z * w, w * math.sqrt(1 - z * z))
    ring = np.array([0.1 + 0.05j, 0, 0, 0, 0, 0])  # the arm rings 0.1 mm now
    t0 = 0.0013
    inc = cancelling_increments(resp, ITP, t0, np.zeros(6), ring)
    ts, m = _response_of(resp, resp, inc, t0)
    tail = np.real(ring[0] * np.exp(p * (ts - t0)))
    late = ts > t0 + 0.4
    assert np.abs(m[late, 0] + tail[late]).max() < 0.1 * np.abs(tail[late]).max()


def test_predicted_crossing_is_how_far_the_error_would_swing_past_zero() -> None:
    """An error of 0.3 mm on x: a 0.6 mm correction would carry it 0.3 mm past zero (and
    its ringing further), a shaped 0.2 mm none; an axis that starts inside the tolerance
    is judged too (y: 0.01 mm, sent 0.5 mm: 0.49 past zero, the overshoot report.json
    counts); the what-if leaves the estimator's own predictor untouched."""
    resp = ROBOT_PRESETS["pessimistic"]
    est = _kalman_on(resp)
    est.last_t = 0.0
    est.x[:, 2:] = 0.0  # no tail
    est._b_delta = np.array([0.3, 0.01, 0, 0, 0, 0])
    over = shaped_increments(resp, ITP, "zv", np.array([0.6, 0.5, 0, 0, 0, 0]))
    short = shaped_increments(resp, ITP, "zv", np.array([0.2, 0, 0, 0, 0, 0]))
    crossing = est.predicted_crossing(over, 0.0, ITP)
    assert crossing[0] == pytest.approx(0.3, abs=0.05)
    assert crossing[1] == pytest.approx(0.49, abs=0.05)  # y started inside the band
    assert est.predicted_crossing(short, 0.0, ITP)[0] == pytest.approx(0.0, abs=1e-3)
    assert not est.predictor.sent.any()


def _frame(t: float, tool2sensor: np.ndarray) -> Measurement:
    return Measurement(timestamp=t, poses={"tool": tool2sensor}, received=t)


def _estimator(rho: float, spec: EstimatorSpec | None = None) -> KalmanEstimator:
    target = FixedTarget(np.eye(4))
    return KalmanEstimator(
        spec or EstimatorSpec(kind="kalman", min_frames=1),
        FilterSpec(),
        Tolerance(),
        ROBOT_PRESETS["ideal"],
        TRACKER_PRESETS["nominal"].model_copy(update={"noise_correlation": rho}),
        np.eye(4),
        target,
        "tool",
        None,
        ITP,
        0.0,
        False,
    )


def _ar1(rng: np.random.Generator, n: int, rho: float, sigma: float) -> np.ndarray:
    out = np.zeros(n)
    out[0] = rng.normal(0, sigma)
    for i in range(1, n):
        out[i] = rho * out[i - 1] + rng.normal(0, sigma * math.sqrt(1 - rho * rho))
    return out


def test_kalman_settled_error_and_its_sigma_account_for_correlated_noise() -> None:
    rng = np.random.default_rng(3)
    sig = {}
    for rho in (0.0, 0.6):
        est = _estimator(rho)
        noise = _ar1(rng, 40, rho, 0.021)
        last = None
        for i in range(40):
            t = (i + 1) / 29.0
            tool = make_transform(translation_mm=(-0.3 - noise[i], 0.0, 0.0))
            last = est.add(_frame(t, tool), t)
        assert last is not None
        assert last.settled[0] == pytest.approx(0.3, abs=5 * last.sigma_settled[0])
        sig[rho] = last.sigma_settled[0]
    # correlated frames count as fewer samples: (1 + ρ)/(1 − ρ) = 4 → about twice the σ
    assert sig[0.6] > 1.6 * sig[0.0]


def test_kalman_uses_frames_while_the_commanded_offset_is_executed() -> None:
    est = _estimator(0.0)
    t = 1 / 29.0
    est.add(_frame(t, make_transform(translation_mm=(-1.0, 0, 0))), t)
    est.commanded(t, np.array([1.0, 0, 0, 0, 0, 0]))  # the whole error, sent
    t2 = t + 0.02  # mid-move: the ideal arm has moved 0.4–0.6 mm
    moved = est.predictor.motion_at(t2)[0]
    e = est.add(_frame(t2, make_transform(translation_mm=(-1.0 + moved, 0, 0))), t2)
    assert e is not None
    assert abs(e.settled[0]) < 0.05  # the settled error knows what is on its way
    assert e.error[0] == pytest.approx(1.0 - est.predictor.motion_at(t2)[0], abs=0.05)


def _kalman_on(resp: RobotResponse, rho: float = 0.0) -> KalmanEstimator:
    return KalmanEstimator(
        EstimatorSpec(kind="kalman", min_frames=1),
        FilterSpec(),
        Tolerance(),
        resp,
        TRACKER_PRESETS["nominal"].model_copy(update={"noise_correlation": rho}),
        np.eye(4),
        FixedTarget(np.eye(4)),
        "tool",
        None,
        ITP,
        0.0,
        False,
    )


@pytest.mark.parametrize("preset", ["nominal", "pessimistic"])
def test_kalman_tells_the_gross_moves_tail_from_the_error(preset: str) -> None:
    """The arm still lags ~1 mm behind the end of the gross move and rings; frames of
    the error b + tail(t) (the chain's free response, in the chain's own coordinates)
    give b after a few frames, and the tail's ringing is what the estimator predicts."""
    resp = ROBOT_PRESETS[preset]
    chain = ResponseChain(resp, ITP)
    x0 = -chain.x_rest * 1.2  # the servo and the mode 1.2 mm behind the command
    rng = np.random.default_rng(5)
    b_true = 2.0
    est = _kalman_on(resp)
    last = None
    for i in range(8):
        t = 0.01 + i / 29.0
        tail = float(chain.C[0] @ chain.propagate(x0[:, None], np.zeros(1), t)[:, 0])
        y = b_true - tail + rng.normal(0, 0.021)  # the error: the arm behind → error larger
        last = est.add(_frame(t, make_transform(translation_mm=(-y, 0.0, 0.0))), t)
    assert last is not None
    assert last.settled[0] == pytest.approx(b_true, abs=0.04)
    # the ringing left matches the true free response once the lag has decayed
    t_now = 0.01 + 7 / 29.0
    c = est.ringing(t_now)[0]
    w, z = 2 * math.pi * resp.mode_hz, resp.mode_damping
    p = complex(-z * w, w * math.sqrt(1 - z * z))
    for t in (t_now + 0.3, t_now + 0.5):
        true_tail = -float(chain.C[0] @ chain.propagate(x0[:, None], np.zeros(1), t)[:, 0])
        assert (c * np.exp(p * (t - t_now))).real == pytest.approx(true_tail, abs=0.02)


def test_predicted_ringing_is_the_modal_part_of_the_predicted_motion() -> None:
    resp = ROBOT_PRESETS["pessimistic"]
    pred = ArmPredictor(resp, ITP, 0.0)
    pred.command(0.0, np.array([1.0, 0, 0, 0, 0, 0]))
    c = pred.ringing(0.3)[0]
    w, z = 2 * math.pi * resp.mode_hz, resp.mode_damping
    p = complex(-z * w, w * math.sqrt(1 - z * z))
    for t in (0.5, 0.7, 0.9):  # the lag (50 ms) has decayed: only the mode is left
        ring = (c * np.exp(p * (t - 0.3))).real
        assert pred.motion_at(t)[0] - 1.0 == pytest.approx(ring, abs=0.05 * abs(c) + 1e-4)


def test_backlash_variance_grows_with_the_motion_after_a_reversal() -> None:
    resp = ROBOT_PRESETS["pessimistic"]  # 0.04 mm of play
    est = _kalman_on(resp)
    est.commanded(0.0, np.array([1.0, 0, 0, 0, 0, 0]))
    assert est.backlash_var[0] == 0.0
    est.commanded(0.1, np.array([-0.005, 0, 0, 0, 0, 0]))  # a small trim that reverses
    assert est.backlash_var[0] == pytest.approx(0.005**2)
    est.commanded(0.2, np.array([-1.0, 0, 0, 0, 0, 0]))  # the rest of the play, no more
    assert est.backlash_var[0] == pytest.approx(0.04**2)


def test_auto_shaping_cancels_only_a_long_lived_ringing() -> None:
    for preset, amp, long_lived in (("pessimistic", 0.25, True), ("nominal", 0.05, False)):
        est = _kalman_on(ROBOT_PRESETS[preset])
        est.last_t = 0.0
        est.x[0, 3] = amp  # the mode's displacement state of the tail, x axis
        assert (est.ringing_decay_s(0.0) > AUTO_CANCEL_AFTER_S) is long_lived


def test_a_correction_lands_short_of_the_target_by_the_ringing_left() -> None:
    """The controller is given the settled error less the ringing amplitude (at most half
    of the error, only where the ringing exceeds the goal); 0 turns it off."""
    settled = np.array([1.0, 0.015, -0.3, 0.02, 0.0, 0.0])
    ringing = np.array([0.2, 0.2, 0.002, 0.03, 0.0, 0.0])
    est = _estimator(0.0)  # goal: the tolerance, 0.05 mm / 0.05°
    estimate = est_of(settled, ringing)
    for standoff, want in (
        (1.0, [0.8, 0.0075, -0.3, 0.02, 0.0, 0.0]),  # x short by 0.2, y by half, z, w as is
        (0.0, settled),
    ):
        spec = EstimatorSpec(kind="kalman", ringing_standoff=standoff)
        settings = LoopSettings(
            "tool",
            None,
            FilterSpec(),
            WaitSpec(),
            Tolerance(goal_position_mm=0.01),
            Safety(),
            estimator=spec,
        )
        est.goal = np.array([0.01] * 3 + [0.05] * 3)
        act = Actuator(None, None, SimClock(), settings, est)  # type: ignore[arg-type]
        assert act._aim(estimate) == pytest.approx(want)


def test_a_trim_that_reverses_into_the_play_is_known_lost() -> None:
    est = _kalman_on(ROBOT_PRESETS["pessimistic"])  # 0.04 mm of play
    est.commanded(0.0, np.array([1.0, -0.5, 0, 0, 0, 0]))
    lost = est.lost_to_play(np.array([-0.01, -0.01, 0.01, 0.01, 0, 0]))
    # x reverses by less than the play; y continues; z had no motion yet; w has no play
    assert lost.tolist() == [True, False, False, False, False, False]
    assert not est.lost_to_play(np.array([-0.05, 0, 0, 0, 0, 0])).any()  # beyond the play
    assert not _kalman_on(ROBOT_PRESETS["ideal"]).lost_to_play(-np.ones(6)).any()


def test_the_play_is_taken_up_ahead_of_a_reversal_only_where_its_side_is_known() -> None:
    est = _kalman_on(ROBOT_PRESETS["pessimistic"])  # 0.04 mm of play
    est.commanded(0.0, np.array([1.0, -0.03, 0.02, 0, 0, 0]))
    up = est.play_take_up(np.array([-0.005, 0.005, -0.005, 0.01, 0, 0]))
    # x reverses after 1 mm: the play sits behind it; y, z were commanded less than the
    # play (the gross move may have left it on either side); w has none
    assert up.tolist() == pytest.approx([-0.04, 0, 0, 0, 0, 0])
    assert not est.play_take_up(np.array([0.01, 0, 0, 0, 0, 0])).any()  # no reversal
    est.backlash_var[:] = 0.0
    est.commanded(0.1, np.array([-0.005, 0, 0, 0, 0, 0]), taken_up=np.array([True, False, False]))
    assert est.backlash_var[0] == pytest.approx(0.0, abs=1e-15)  # the tool moves by all of it
    # the robot was commanded the play and 5 µm: the play is behind x again
    assert est.play_take_up(np.array([0.005, 0, 0, 0, 0, 0]))[0] == pytest.approx(0.04)
    assert not _kalman_on(ROBOT_PRESETS["ideal"]).play_take_up(-np.ones(6)).any()


def test_ringing_sigma_is_the_phasors_spread_also_from_the_velocity() -> None:
    """The phasor's 1σ is √E|δc|² over the whole tail state: a tail known in q but not
    in q̇ has an uncertain phase (the displacement's σ alone said 0)."""
    est = _kalman_on(ROBOT_PRESETS["pessimistic"])
    est.last_t = 0.0
    rng = np.random.default_rng(5)
    A = rng.normal(size=(3, 3)) * np.array([0.02, 0.05, 3.0])
    est.P[0, 2:, 2:] = A @ A.T
    est.P[1, 2:, 2:] = np.diag([0.0, 0.0, 4.0])
    est.P[2, 2:, 2:] = 0.0
    draws = rng.multivariate_normal(np.zeros(3), est.P[0, 2:, 2:], size=20000)
    x = np.zeros((6, 5))
    spread = []
    for d in draws[:4000]:
        x[0, 2:] = d
        est.x = x
        spread.append(est.tail.phasor(x[:, 2:], 0.0)[0])
    want = math.sqrt(np.mean(np.abs(np.array(spread)) ** 2))
    sig = est.ringing_sigma()
    assert sig[0] == pytest.approx(want, rel=0.1)
    assert sig[1] > 0.0  # velocity only
    assert sig[2] == 0.0


def _trim_loop(spec: EstimatorSpec):
    """A correction loop and actuator on the nominal Kalman estimator (goal 0.01)."""
    from dpc.correction import CorrectionLoop

    est = _kalman_on(ROBOT_PRESETS["nominal"])
    est.goal = np.array([0.01] * 3 + [0.01] * 3)
    settings = LoopSettings(
        "tool", None, FilterSpec(), WaitSpec(), Tolerance(), Safety(), estimator=spec
    )
    loop = CorrectionLoop(None, None, None, np.eye(4), settings, SimClock())  # type: ignore[arg-type]
    act = Actuator(None, None, SimClock(), settings, est)  # type: ignore[arg-type]
    return loop, act


def test_the_decision_trims_the_settled_error_once_then_waits_for_it() -> None:
    from dpc.correction import CorrectionLoop, _Run

    loop, act = _trim_loop(EstimatorSpec())
    run = _Run(1, "H1", 0.0)

    def at(settled: list[float], transit: float):
        e = est_of(np.array(settled), np.zeros(6))
        e.in_transit = np.full(6, transit)
        return e

    assert loop._final_trim(at([0.001, 0, 0, 0, 0, 0], 0.0), run, act) is None  # on zero
    assert loop._final_trim(at([0.006, 0, 0, 0, 0, 0], 0.0), run, act) == "send"
    run.trims = 1
    assert loop._final_trim(at([0.0, 0, 0, 0, 0, 0], 0.004), run, act) == "wait"
    assert loop._final_trim(at([0.006, 0, 0, 0, 0, 0], 0.001), run, act) is None  # once
    off = LoopSettings(
        "tool",
        None,
        FilterSpec(),
        WaitSpec(),
        Tolerance(),
        Safety(),
        estimator=EstimatorSpec(final_trim=None),
    )
    loop_off = CorrectionLoop(None, None, None, np.eye(4), off, SimClock())  # type: ignore[arg-type]
    assert loop_off._final_trim(at([0.006, 0, 0, 0, 0, 0], 0.0), _Run(1, "H1", 0.0), act) is None


def test_final_trims_sends_again_once_the_last_trim_arrived_up_to_its_count() -> None:
    from dpc.correction import _Run

    loop, act = _trim_loop(EstimatorSpec(final_trims=2))
    run = _Run(1, "H1", 0.0, trims=1)

    def at(settled: float, transit: float):
        e = est_of(np.array([settled, 0, 0, 0, 0, 0]), np.zeros(6))
        e.in_transit = np.full(6, transit)
        return e

    assert loop._final_trim(at(0.006, 0.004), run, act) == "wait"  # the first still moving
    assert loop._final_trim(at(0.006, 0.001), run, act) == "send"  # arrived, still off
    assert loop._final_trim(at(0.001, 0.001), run, act) is None  # arrived on zero
    run.trims = 2
    assert loop._final_trim(at(0.006, 0.001), run, act) is None  # no third


def est_of(settled: np.ndarray, ringing: np.ndarray):
    from dpc.estimator import Estimate

    return Estimate(settled, settled, np.eye(4), np.eye(4), 10, False, False, ringing=ringing)


# --- frame gate and tracking ------------------------------------------------------------


class _Tracker:
    def __init__(self, clock: SimClock, frames: list[Measurement | None]) -> None:
        self.clock, self.frames = clock, list(frames)

    def read(self, timeout_s: float) -> Measurement:
        self.clock.sleep(0.03)
        f = self.frames.pop(0) if self.frames else None
        if f is None:
            raise TrackingLost("no frame")
        return f


def test_gate_holds_bad_frames_and_times_out() -> None:
    clock = SimClock()
    nan = Measurement(timestamp=0.0, poses={"tool": np.full((4, 4), np.nan)}, received=0.0)
    good = _frame(0.1, np.eye(4))
    holds: list[str] = []
    gate = FrameGate(_Tracker(clock, [nan, nan, good]), clock, ["tool"], 1.0, holds.append)
    assert gate.next() is good
    assert holds == ["NaN in the pose of model 'tool'"]  # once per run of bad frames
    gate = FrameGate(_Tracker(clock, [nan] * 100), clock, ["tool"], 0.2)
    with pytest.raises(GateTimeout, match=r"tracking lost for more than 0\.2 s"):
        gate.next()


class _Robot:
    itp_s = ITP

    def __init__(self, clock: SimClock, pending_s: float = 0.0) -> None:
        self.clock, self.calls, self.until = clock, [], clock.now() + pending_s

    def start_tracking(self) -> None:
        self.calls.append("start")

    def pending(self) -> Correction:
        return Correction(0.1 if self.clock.now() < self.until else 0.0, 0, 0, 0, 0, 0)

    def stop_tracking(self, *, force: bool = False) -> None:
        self.calls.append(f"stop force={force}")


def test_tracking_waits_for_pending_offsets_or_discards_them() -> None:
    clock = SimClock()
    robot = _Robot(clock, pending_s=0.1)
    with tracking(robot, clock, 1.0):
        pass
    assert robot.calls == ["start", "stop force=False"] and clock.now() >= 0.1
    robot = _Robot(clock, pending_s=5.0)
    with pytest.raises(AbortError, match="offsets still pending"), tracking(robot, clock, 0.5):
        pass
    assert robot.calls[-1] == "stop force=True"
    robot = _Robot(clock)
    with pytest.raises(RuntimeError), tracking(robot, clock, 1.0):
        raise RuntimeError("boom")
    assert robot.calls == ["start", "stop force=True"]
    robot = _Robot(clock, pending_s=5.0)
    with tracking(robot, clock, 1.0) as session:
        session.discard()
    assert robot.calls == ["start", "stop force=True"]


# --- metric and controllers -------------------------------------------------------------


def test_true_overshoot_is_the_excursion_against_the_initial_sign() -> None:
    e = np.zeros((4, 6))
    e[:, 0] = [2.0, 0.5, -0.03, 0.0]  # x crosses zero by 0.03 mm
    e[:, 1] = [-1.0, -0.2, 0.01, 0.0]  # y by 0.01
    e[:, 4] = [0.3, -0.02, 0.0, 0.0]  # p by 0.02°
    mm, deg = overshoot_true(e)
    assert mm == pytest.approx(0.03) and deg == pytest.approx(0.02)
    assert overshoot_true(np.zeros((0, 6))) == (None, None)


def test_simc_gains_follow_the_rule() -> None:
    from dpc_controllers.pid import PidConfig, PidController, simc_gains

    robot, tracker = ROBOT_PRESETS["nominal"], TRACKER_PRESETS["nominal"]
    kp, ki, kd = simc_gains(robot, tracker, 0.345, 0.17)
    theta = 0.016 + 0.05 + 0.17 + 0.345 / 2 + 0.25 / 10
    kc, ti = 1 / (2 * theta), 8 * theta
    assert (kp, ki, kd) == pytest.approx((kc * (1 + 0.033 / ti), kc / ti, kc * 0.033))
    c = PidController(PidConfig(tuning="simc", response="pessimistic"))
    slower = c.update(PoseError(1, 0, 0, 0, 0, 0), 0.0).x
    assert (
        0
        < slower
        < PidController(PidConfig(tuning="simc")).update(PoseError(1, 0, 0, 0, 0, 0), 0.0).x
    )


def test_predictive_steps_what_is_not_yet_on_its_way() -> None:
    from dpc_controllers.predictive import PredictiveConfig, PredictiveController

    settled = PredictiveController(PredictiveConfig())
    step = settled.update(PoseError(2.0, 0.05, 0.001, 0, 0, 0), 0.0)
    assert step.x == pytest.approx(2.0 - 0.05)  # stands off on the near side
    assert step.y == pytest.approx(0.05)  # small: lands
    assert step.z == pytest.approx(0.0, abs=1e-12)  # noise: no step
    measured = PredictiveController(PredictiveConfig(input="measured", standoff_mm=0.0))
    assert measured.update(PoseError(1.0, 0, 0, 0, 0, 0), 0.0).x == pytest.approx(1.0)
    # 40 ms later the arm has barely moved in what the tracker saw: nothing more to send
    assert abs(measured.update(PoseError(1.0, 0, 0, 0, 0, 0), 0.04).x) < 0.05


def test_a_missing_response_file_is_a_config_error_before_anything_moves(tmp_path) -> None:
    from pathlib import Path

    from dpc.job import Job
    from dpc.recipe.loader import load_recipe
    from dpc.report import Progress

    root = Path(__file__).resolve().parents[1]
    loaded = load_recipe(
        root / "recipes" / "moving_cube_pose.yaml",
        ["estimator.response=nope.json"],
        manager=installed(),
    )
    out = Job(
        loaded, tmp_path / "out", progress=Progress(enabled=False), plots=False, manager=installed()
    ).run()
    assert out.exit_code == 2
    assert "nope.json: response file not found" in (out.error or "")
    assert out.holes == []
