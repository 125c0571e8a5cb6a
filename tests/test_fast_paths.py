"""The loop's fast paths against the plain loops they replace: the vectorised
``KalmanEstimator.predicted_crossing`` and ``ArmPredictor.motion_many`` (closed form
after the queue empties), the batched tail transitions, the phasor's variance, the
Python-float ``uframe_error`` kernel and the arm predictor's ITP step — each equal to a
reference written the straightforward way, on random inputs."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dpc.correction import FixedTarget
from dpc.estimator import KalmanEstimator
from dpc.recipe.schema import EstimatorSpec, FilterSpec, Tolerance
from dpc.response import ROBOT_PRESETS, TRACKER_PRESETS, RobotResponse
from dpc.response_model import ArmPredictor, cancelling_increments, shaped_increments
from dpc.spatial import matrix_to_wpr, pose_from_xyzwpr, uframe_error, uframe_error_array

ITP = 0.008

RESPONSES = [
    ROBOT_PRESETS["ideal"],
    ROBOT_PRESETS["nominal"],
    ROBOT_PRESETS["pessimistic"],
    RobotResponse(dead_time_s=0.024, servo_lag_s=0.02, mode_hz=12.0, mode_damping=0.08),
    RobotResponse(dead_time_s=0.008, servo_lag_s=0.0, mode_hz=9.0, mode_damping=0.04),
    RobotResponse(dead_time_s=0.016, servo_lag_s=0.04, mode_hz=0.0, mode_damping=0.05),
]

vec6 = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6).map(np.array)


def _estimator(resp: RobotResponse, t0: float) -> KalmanEstimator:
    return KalmanEstimator(
        EstimatorSpec(kind="kalman", min_frames=1),
        FilterSpec(),
        Tolerance(),
        resp,
        TRACKER_PRESETS["nominal"],
        np.eye(4),
        FixedTarget(np.eye(4)),
        "tool",
        None,
        ITP,
        t0,
        False,
    )


def _reference_crossing(est: KalmanEstimator, pieces: np.ndarray, t_s: float) -> np.ndarray:
    """The loop ``predicted_crossing`` was: the fork stepped and asked once per ITP."""
    pred = est.predictor.fork()
    for k, piece in enumerate(pieces):
        pred.command(t_s + k * ITP, piece * est.mask)
    period = 2.0 * math.pi / est.mode_w if est.mode_w > 0 else 0.0
    span = len(pieces) * ITP + pred.response.dead_time_s + 1.5 * period + 3.0 * est.tail.tau
    worst = np.zeros(6)
    sign = None
    for t in t_s + np.arange(0.0, span + 1e-9, ITP):
        tail = est._tail_at(float(t))
        e = (est._b_delta - pred.motion_at(float(t)) + tail[:, 0] + tail[:, 1]) * est.mask
        if sign is None:
            sign = np.sign(e)
        worst = np.maximum(worst, -e * sign)
    return worst


@settings(max_examples=40, deadline=None)
@given(
    which=st.integers(0, len(RESPONSES) - 1),
    t0=st.floats(0.0, 5.0),
    before=st.lists(vec6, min_size=0, max_size=3),
    corr=vec6,
    ring=vec6,
    tail=st.lists(st.floats(-0.3, 0.3), min_size=18, max_size=18),
    b=vec6,
    lag=st.floats(0.0, 0.1),
    cancel=st.booleans(),
)
def test_predicted_crossing_equals_the_loop_over_itps(
    which, t0, before, corr, ring, tail, b, lag, cancel
) -> None:
    resp = RESPONSES[which]
    est = _estimator(resp, t0)
    # offsets already on their way (some larger than one ITP: a queue), a tail, an error
    t = t0 + 0.003
    for off in before:
        est.commanded(t, off * 2.0)
        t += 0.011
    est.last_t = t - lag
    est.x[:, 2:] = np.reshape(tail, (6, 3))
    est._b_delta = b
    if cancel and resp.mode_hz > 0:
        pieces = cancelling_increments(resp, ITP, t, corr, ring * 0.05 + 0.02j * ring)
    else:
        pieces = shaped_increments(resp, ITP, "zv", corr)
    ref = _reference_crossing(est, pieces, t)
    fast = est.predicted_crossing(pieces, t, ITP)
    np.testing.assert_allclose(fast, ref, rtol=1e-9, atol=1e-11)


@settings(max_examples=40, deadline=None)
@given(
    which=st.integers(0, len(RESPONSES) - 1),
    t0=st.floats(0.0, 3.0),
    offs=st.lists(vec6, min_size=1, max_size=4),
    span=st.floats(0.0, 2.5),
    n=st.integers(1, 60),
)
def test_motion_many_equals_motion_at_per_time(which, t0, offs, span, n) -> None:
    pred = ArmPredictor(RESPONSES[which], ITP, t0)
    t = t0
    for off in offs:
        pred.command(t, off)
        t += 0.013
    ts = t + np.sort(np.random.default_rng(n).uniform(-0.05, span, n))
    ref_pred = pred.fork()
    ref = np.array([ref_pred.motion_at(float(u)) for u in ts])
    np.testing.assert_allclose(pred.fork().motion_many(ts), ref, rtol=1e-9, atol=1e-12)


def test_motion_many_of_a_predictor_at_rest_and_of_no_time() -> None:
    pred = ArmPredictor(ROBOT_PRESETS["nominal"], ITP, 0.0)
    assert pred.motion_many(np.array([])).shape == (0, 6)
    np.testing.assert_allclose(
        pred.motion_many(np.array([-1.0, 0.0, 0.5])), 0.0, rtol=1e-12, atol=1e-15
    )
    pred.command(0.0, np.array([0.1, 0, 0, 0, 0, 0]))
    far = pred.fork().motion_many(np.array([30.0, 31.0]))
    np.testing.assert_allclose(far[:, 0], 0.1, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(which=st.integers(1, len(RESPONSES) - 1), dts=st.lists(st.floats(0.0, 3.0), max_size=20))
def test_tail_steps_many_equals_step_each(which, dts) -> None:
    est = _estimator(RESPONSES[which], 0.0)
    many = est.tail.steps_many(dts)
    for dt, F in zip(dts, many, strict=True):
        np.testing.assert_allclose(F, est.tail.step(dt), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(est.tail.step_t(dt), est.tail.step(dt).T, rtol=1e-12, atol=1e-15)


@settings(max_examples=30, deadline=None)
@given(which=st.integers(1, len(RESPONSES) - 1), seed=st.integers(0, 10_000))
def test_phasor_sigma_is_the_complex_quadratic_form(which, seed) -> None:
    est = _estimator(RESPONSES[which], 0.0)
    tail = est.tail
    if tail.mode_index is None:
        return
    rng = np.random.default_rng(seed)
    L = rng.normal(size=(6, 3, 3))
    P = L @ L.transpose(0, 2, 1)  # covariances
    g = np.zeros(3, dtype=complex)
    g[tail._idx] = 2.0 * tail._HV[tail.mode_index] * tail._Vinv[tail.mode_index]
    ref = np.sqrt(np.einsum("i,aij,j->a", g, P, g.conj()).real)
    np.testing.assert_allclose(tail.phasor_sigma(P), ref, rtol=1e-12)


pose6 = st.tuples(
    st.floats(-800, 800),
    st.floats(-800, 800),
    st.floats(-800, 800),
    st.floats(-180, 180),
    st.floats(-89.9, 89.9),
    st.floats(-180, 180),
)


@settings(max_examples=200, deadline=None)
@given(tool=pose6, desired=pose6, uframe=pose6)
def test_uframe_error_kernel_equals_the_matrix_formula(tool, desired, uframe) -> None:
    T, D, U = pose_from_xyzwpr(tool), pose_from_xyzwpr(desired), pose_from_xyzwpr(uframe)
    R_u = U[:3, :3]
    dp = (D[:3, 3] - T[:3, 3]) @ R_u
    wpr = matrix_to_wpr(R_u.T @ (D[:3, :3] @ T[:3, :3].T) @ R_u)
    ref = np.array([*dp, *wpr])
    fast = uframe_error_array(T, D, U)
    # angles near ±180° may wrap: compare the rotations they stand for
    np.testing.assert_allclose(fast[:3], ref[:3], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(
        pose_from_xyzwpr([0, 0, 0, *fast[3:]]), pose_from_xyzwpr([0, 0, 0, *ref[3:]]), atol=1e-9
    )
    np.testing.assert_allclose(fast, uframe_error(T, D, U).as_array(), rtol=1e-12, atol=1e-15)


class _PlainPredictor(ArmPredictor):
    """The ITP step as it was first written (two products per tick, np.all)."""

    def _tick(self) -> None:
        self._interpolate()
        if self._at_rest or not len(self._x):
            arm_start = arm_end = self._cmd
        else:
            arm_start = self._Cv @ self._x + self._Dv * self._cmd
            self._x = self._phi @ self._x + self._gamma[:, None] * self._cmd
            arm_end = self._Cv @ self._x + self._Dv * self._cmd
            if not self._queued and np.all(np.abs(arm_end - self._cmd) < 1e-12):
                if np.all(np.abs(arm_start - self._cmd) < 1e-12):
                    self._at_rest = True
        self._arm[-1] = arm_start
        self._executed[-1] = self._cmd
        self._k += 1
        self._arm.append(arm_end)
        self._executed.append(self._cmd)


@settings(max_examples=30, deadline=None)
@given(
    which=st.integers(0, len(RESPONSES) - 1),
    offs=st.lists(vec6, min_size=1, max_size=5),
    gaps=st.lists(st.floats(0.0, 0.2), min_size=5, max_size=5),
)
def test_arm_predictor_equals_the_plain_one_itp_by_itp(which, offs, gaps) -> None:
    """The kept C·x, the at-rest test, the batched free ITPs: the same arm as stepping
    each ITP with two products (to rounding; exactly where it snaps to rest)."""
    resp = RESPONSES[which]
    fast, plain = ArmPredictor(resp, ITP, 0.001), _PlainPredictor(resp, ITP, 0.001)
    t = 0.001
    for off, gap in zip(offs, gaps, strict=False):
        for p in (fast, plain):
            p.command(t, off)
        t += gap
    for u in np.linspace(0.0, t + 1.0, 97):
        np.testing.assert_allclose(
            fast.motion_at(float(u)), plain.motion_at(float(u)), rtol=1e-12, atol=1e-14
        )
        np.testing.assert_allclose(
            fast.executed_at(float(u)), plain.executed_at(float(u)), rtol=1e-12, atol=1e-15
        )
    np.testing.assert_allclose(fast.ringing(t + 1.0), plain.ringing(t + 1.0), atol=1e-14)


def test_arm_predictor_snaps_to_rest_where_the_plain_one_does() -> None:
    resp = ROBOT_PRESETS["nominal"]
    fast, plain = ArmPredictor(resp, ITP, 0.0), _PlainPredictor(resp, ITP, 0.0)
    for p in (fast, plain):
        p.command(0.0, np.array([0.3, -0.1, 0.05, 0.01, 0, 0]))
    for u in np.arange(0.0, 40.0, 0.137):  # batches of ~17 ITPs, until both are at rest
        fast.advance(float(u))
        plain.advance(float(u))
        assert fast._at_rest == plain._at_rest
        assert fast._k == plain._k
    assert fast._at_rest
    np.testing.assert_allclose(fast.motion_at(40.0), plain.motion_at(40.0), rtol=1e-12, atol=1e-15)


@settings(max_examples=30, deadline=None)
@given(
    which=st.integers(0, len(RESPONSES) - 1),
    offs=st.lists(vec6, min_size=1, max_size=4),
    t=st.floats(0.0, 2.0),
    tail=st.lists(st.floats(-0.3, 0.3), min_size=18, max_size=18),
)
def test_list_forms_and_ringing_equal_the_array_formulas(which, offs, t, tail) -> None:
    resp = RESPONSES[which]
    est = _estimator(resp, 0.0)
    for k, off in enumerate(offs):
        est.commanded(0.002 + 0.03 * k, off)
    pred = est.predictor
    for u in (t, t + 0.004, t + 0.3):
        assert pred.motion_list(u) == pred.motion_at(u).tolist()
        assert pred.executed_list(u) == pred.executed_at(u).tolist()
    # the phasors, against the matrix formulas they are written out from
    chain = pred._chain
    j = chain.mode_index
    T = t + 0.5
    pred.advance(T)
    if j is None:
        np.testing.assert_allclose(pred.ringing(T), 0.0, rtol=1e-12, atol=1e-15)
        return
    eta = chain.Vinv[j] @ (pred._x - np.multiply.outer(chain.x_rest, pred._cmd))
    ref = 2.0 * chain.CV[j] * eta * np.exp(chain.lam[j] * (T - pred._k * ITP - pred._dead))
    np.testing.assert_allclose(pred.ringing(T), ref, rtol=1e-12, atol=1e-15)
    est.last_t = t
    est.x[:, 2:] = np.reshape(tail, (6, 3))
    tm = est.tail
    mine = (tm._c2 * (est.x[:, 2:] @ tm._vinv_j)) * np.exp(tm._lam_j * (T - t))
    np.testing.assert_allclose(est.ringing(T), mine - pred.ringing(T), rtol=1e-12, atol=1e-15)


def _reference_ramp_phasor(response, itp_s, t_s, ramp_s, n):
    """``_unit_ramp_phasor`` as it was: a predictor without rate limits."""
    pred = ArmPredictor(response, itp_s, t_s, 1e9, 1e9)
    t = np.arange(n + 1) * itp_s
    prof = np.clip(t / ramp_s, 0.0, 1.0)
    prof[-1] = 1.0
    for k, d in enumerate(np.diff(prof)):
        pred.command(t_s + k * itp_s, np.array([d, 0, 0, 0, 0, 0]))
    t_ref = t_s + (n + 1) * itp_s + response.dead_time_s + 8.0 * max(response.servo_lag_s, itp_s)
    h = 1e-3
    q = pred.motion_at(t_ref)[0] - 1.0
    qd = (pred.motion_at(t_ref + h)[0] - pred.motion_at(t_ref - h)[0]) / (2 * h)
    z, w = response.mode_damping, 2.0 * math.pi * response.mode_hz
    return complex(q, -(qd + z * w * q) / (w * math.sqrt(1.0 - z * z))), t_ref


@settings(max_examples=60, deadline=None)
@given(
    which=st.sampled_from([1, 2, 3, 4]),
    t_s=st.floats(0.0, 20.0),
    ramp_s=st.floats(0.024, 0.5),
)
def test_unit_ramp_phasor_equals_the_predictor(which, t_s, ramp_s) -> None:
    from dpc.response_model import _unit_ramp_phasor

    resp = RESPONSES[which]
    n = max(1, math.ceil((ramp_s + 0.06) / ITP - 1e-9))
    fast, t_ref = _unit_ramp_phasor(resp, ITP, t_s, ramp_s, n)
    ref, ref_t = _reference_ramp_phasor(resp, ITP, t_s, ramp_s, n)
    assert t_ref == ref_t
    assert abs(fast - ref) <= 1e-10 * abs(ref) + 1e-13
