"""The simulated arm's response (dpc_sim.dynamics and its use in the sim robot): step
responses against the analytic ones, the mode's frequency, the backlash dead band,
consumed ≠ arrived, ringing after gross moves, ``ideal`` = the arm without dynamics,
and the validation of ``dynamics:``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from dpc_sim.dynamics import OffsetResponse, ResponseChain
from dpc_sim.robot import SimRobotConfig, make_sim_robot
from pydantic import ValidationError
from scipy import signal

from dpc.clock import SimClock
from dpc.devices import DeviceContext
from dpc.records import Correction
from dpc.response import RobotResponse
from dpc.spatial import pose_from_xyzwpr

ITP = 0.008
ABOVE_CUBE = pose_from_xyzwpr([300.0, 300.0, 250.0, 180.0, 0.0, 0.0])


def step_response(response: RobotResponse, times: np.ndarray, k_step: int = 10) -> np.ndarray:
    """x-axis output of the offset response to a unit step commanded at ITP ``k_step``."""
    off = OffsetResponse(ResponseChain(response, ITP), 0.0)
    off.push(k_step, np.array([[1.0, 0, 0, 0, 0, 0]]))
    return np.array([off.deviation(t)[0] + 1.0 for t in times])


def test_first_order_plus_dead_time_step_is_exact():
    r = RobotResponse(dead_time_s=0.019, servo_lag_s=0.033)
    t = np.arange(0.0, 0.5, 0.0017)
    t_start = 10 * ITP + 0.019
    expected = np.where(t > t_start, 1.0 - np.exp(-(t - t_start) / 0.033), 0.0)
    np.testing.assert_allclose(step_response(r, t), expected, atol=1e-9)


def test_mode_step_is_the_base_excited_oscillator():
    f, z = 9.0, 0.04
    w, wd = 2 * math.pi * f, 2 * math.pi * f * math.sqrt(1 - z * z)
    r = RobotResponse(mode_hz=f, mode_damping=z)
    t = np.arange(0.0, 1.0, 0.0031)
    tau = np.clip(t - 10 * ITP, 0.0, None)
    expected = np.where(
        tau > 0,
        1 - np.exp(-z * w * tau) * (np.cos(wd * tau) - z * w / wd * np.sin(wd * tau)),
        0.0,
    )
    np.testing.assert_allclose(step_response(r, t), expected, atol=1e-9)


@pytest.mark.parametrize("preset", ["nominal", "pessimistic"])
def test_full_chain_step_matches_the_transfer_function(preset):
    from dpc.response import ROBOT_PRESETS

    r = ROBOT_PRESETS[preset].model_copy(update={"backlash_mm": 0.0})
    tau, w, z = r.servo_lag_s, 2 * math.pi * r.mode_hz, r.mode_damping
    num = [2 * z * w, w * w]
    den = np.polymul([tau, 1.0], [1.0, 2 * z * w, w * w])
    tt = np.linspace(0.0, 1.5, 3001)
    _, y_tf = signal.step(signal.TransferFunction(num, den), T=tt)
    t_start = 10 * ITP + r.dead_time_s
    times = t_start + tt
    np.testing.assert_allclose(step_response(r, times), y_tf, atol=2e-6)
    # the ringing period is the damped mode's
    y = step_response(r, times) - 1.0
    crossings = tt[1:][np.diff(np.sign(y)) != 0]
    period = float(np.median(np.diff(crossings))) * 2
    assert period == pytest.approx(1 / (r.mode_hz * math.sqrt(1 - z * z)), rel=0.02)


def test_backlash_is_a_dead_band_on_reversal():
    off = OffsetResponse(ResponseChain(RobotResponse(backlash_mm=0.04), ITP), 0.0)
    seen = []
    for k, u in enumerate([0.1, 0.07, 0.05, 0.06, 0.1, 0.12], start=1):
        off.push(k, np.array([[u, 0, 0, 0, 0, 0]]))
        seen.append(off.deviation(k * ITP + 1e-6)[0] + u)
    np.testing.assert_allclose(seen, [0.1, 0.1, 0.09, 0.09, 0.1, 0.12], atol=1e-12)
    # rotations have no play
    off.push(10, np.array([[0.12, 0, 0, 0.01, 0, 0]]))
    off.push(11, np.array([[0.12, 0, 0, 0.0, 0, 0]]))
    assert off.deviation(11 * ITP + 1e-6)[3] == pytest.approx(0.0, abs=1e-12)


def robot(dynamics, **overrides):
    ctx = DeviceContext(clock=SimClock(), seed=3)
    kw = dict(kinematic_error_mm=0.0, repeatability_mm=0.0, true_tcp=(0, 0, 200, 0, 0, 0))
    kw.update(overrides)
    r = make_sim_robot(SimRobotConfig(dynamics=dynamics, **kw), ctx)
    return r, ctx


def test_consumed_is_not_arrived():
    r, ctx = robot({"preset": "nominal", "backlash_mm": 0.0})
    r.move_to(ABOVE_CUBE)
    ctx.clock.sleep(3.0)  # let the move's ringing die out
    r.start_tracking()
    x0 = r.true_tool2uframe()[0, 3]
    r.apply(Correction(0.3, 0, 0, 0, 0, 0))
    while any(abs(v) > 1e-12 for v in r.pending()):
        ctx.clock.sleep(ITP)
    assert r.pose()[0, 3] - ABOVE_CUBE[0, 3] == pytest.approx(0.3, abs=1e-9)
    assert r.true_tool2uframe()[0, 3] - x0 < 0.05  # consumed, the arm has hardly started
    ctx.clock.sleep(3.0)
    # 10 nm: what is left of the gross move's tail at x0 (3 nm measured with min_jerk)
    assert r.true_tool2uframe()[0, 3] - x0 == pytest.approx(0.3, abs=1e-5)


def test_gross_moves_ring_and_settle():
    r, ctx = robot("nominal")
    r.move_to(ABOVE_CUBE)
    dev = []
    for _ in range(400):
        dev.append(np.linalg.norm(r.true_tool2uframe()[:3, 3] - r.pose()[:3, 3]))
        ctx.clock.sleep(0.0025)
    dev = np.array(dev)
    assert dev[:40].max() > 0.005  # visible ringing right after the move
    assert dev[-40:].max() < 0.3 * dev[:40].max()  # decaying (ζω = 3.1 s⁻¹)
    ctx.clock.sleep(20.0)
    assert np.linalg.norm(r.true_tool2uframe()[:3, 3] - r.pose()[:3, 3]) < 1e-6


def test_ideal_is_the_arm_without_dynamics():
    """The ideal preset and a response so fast it is ideal within float tolerance give
    the same true poses through gross moves and DPM offsets."""
    a, ctx_a = robot("ideal")
    b, ctx_b = robot({"servo_lag_s": 1e-7})
    assert a._offsets is None and b._offsets is not None
    for rob, ctx in ((a, ctx_a), (b, ctx_b)):
        rob.move_to(ABOVE_CUBE)
        rob.start_tracking()
        rob.apply(Correction(1.0, -0.5, 0.2, 0.1, 0.0, -0.05))
        ctx.clock.sleep(0.1)
    np.testing.assert_allclose(a.true_tool2uframe(), b.true_tool2uframe(), atol=1e-6)
    np.testing.assert_allclose(a.pose(), b.pose(), atol=1e-9)


@pytest.mark.parametrize(
    ("dynamics", "words"),
    [
        ({"dead_time_s": -0.01}, "dead_time_s"),
        ({"servo_lag": 0.03}, "servo_lag"),
        ({"mode_damping": 1.0}, "mode_damping"),
        ({"mode_hz": float("nan")}, "mode_hz"),
        ({"preset": "nominal", "mode_hz": 62.5}, "Nyquist"),
        ("wobbly", "unknown preset"),
    ],
)
def test_bad_dynamics_are_named(dynamics, words):
    with pytest.raises(ValidationError, match=words):
        SimRobotConfig(dynamics=dynamics)


def test_a_mapping_starts_from_a_preset():
    c = SimRobotConfig(dynamics={"preset": "pessimistic", "backlash_mm": 0.0})
    assert c.response.dead_time_s == 0.040 and c.response.backlash_mm == 0.0


def test_a_bad_dynamics_value_is_a_recipe_error(cli):
    from conftest import assert_no_traceback, recipe

    res = cli(
        "validate",
        recipe("moving_cube_pose"),
        "--set",
        "devices.robot.config.dynamics={preset: nominal, mode_hz: 70}",
    )
    assert res.code == 2
    assert "dynamics → mode_hz" in res.err and "Nyquist" in res.err
    assert_no_traceback(res.err)


# ---------------------------------------------------------------- the tracker's side


def sim_cell(robot_dynamics, tracker_dynamics, **tracker):
    from dpc_sim.tracker import SimTrackerConfig, make_sim_tracker

    from dpc.recipe.loader import load_part

    part = load_part(Path(__file__).resolve().parents[1] / "recipes" / "parts" / "thesis_cube.yaml")
    ctx = DeviceContext(clock=SimClock(), seed=5, part=part)
    kw = dict(kinematic_error_mm=0.0, repeatability_mm=0.0, true_tcp=(0, 0, 200, 0, 0, 0))
    r = make_sim_robot(SimRobotConfig(dynamics=robot_dynamics, **kw), ctx)
    t = make_sim_tracker(
        SimTrackerConfig(dynamics=tracker_dynamics, dropout_prob=0.0, **tracker), ctx
    )
    r.connect()
    t.connect()
    return r, t, ctx


def test_tracker_latency_is_a_pipeline_delay_and_it_sees_the_ringing_arm():
    r, t, _ctx = sim_cell("nominal", "nominal", noise_scale=0.0)
    r.move_to(ABOVE_CUBE)
    frames = [t.read(1.0) for _ in range(30)]
    for f in frames:
        assert f.received - f.timestamp == pytest.approx(0.050, abs=1e-9)
    # each frame is the true (ringing) tool at its exposure time: a twin cell queried
    # at those instants sees the same poses
    r2, _, ctx2 = sim_cell("nominal", "nominal", noise_scale=0.0)
    r2.move_to(ABOVE_CUBE)
    s2w_inv = np.linalg.inv(r2.world.sensor2world)
    after = [f for f in frames if f.timestamp >= ctx2.clock.now()]
    assert len(after) > 20
    for f in after:
        ctx2.clock.sleep_until(f.timestamp)
        np.testing.assert_allclose(f.poses["tool"], s2w_inv @ r2.true_tool2world(), atol=1e-9)
    z = [f.poses["tool"][:3, 3] for f in after]
    assert np.ptp(np.array(z), axis=0).max() > 0.005  # it rings


def test_tracker_noise_is_ar1_with_the_static_sigma():
    r, t, _ctx = sim_cell("ideal", {"preset": "nominal", "latency_s": 0.02})
    assert t.latency_s == 0.02
    r.move_to(ABOVE_CUBE)
    z = []
    truth = (np.linalg.inv(r.world.sensor2world) @ r.true_tool2world())[:3, 3]
    for _ in range(3000):
        f = t.read(1.0)
        if "tool" in f.poses:
            z.append(f.poses["tool"][:3, 3] - truth)
    z = np.array(z)
    np.testing.assert_allclose(z.std(axis=0), (0.011, 0.009, 0.021), rtol=0.12)
    for i in range(3):
        assert np.corrcoef(z[:-1, i], z[1:, i])[0, 1] == pytest.approx(0.43, abs=0.06)


def test_explicit_latency_overrides_the_preset_and_bad_keys_are_named():
    from dpc_sim.tracker import SimTrackerConfig

    assert SimTrackerConfig().response.latency_s == 0.015
    assert SimTrackerConfig(dynamics="pessimistic", latency_s=0.03).response.latency_s == 0.03
    with pytest.raises(ValidationError, match="noise_correlation"):
        SimTrackerConfig(dynamics={"noise_correlation": 1.2})
    with pytest.raises(ValidationError, match="lag_s"):
        SimTrackerConfig(dynamics={"lag_s": 0.01})


# ---------------------------------------------------------------- the emulators' side


def test_ctrack_emulator_takes_the_tracker_dynamics():
    from dpc_ctrack.config import EmulatorConfig
    from dpc_ctrack.emulator import Emulator
    from dpc_ctrack.noise_model import CTrackNoise

    cfg = EmulatorConfig(dynamics="nominal")
    emu = Emulator(cfg, lambda: (0.0, {}), ["tool"], rng=np.random.default_rng(0))
    assert emu.latency_s == 0.050 and emu.noise.correlated.rho == 0.43
    assert EmulatorConfig().response.latency_s == 0.015  # ideal: as before
    assert EmulatorConfig(dynamics="nominal", latency_s=0.03).response.latency_s == 0.03
    with pytest.raises(ValidationError, match="noise_correlation"):
        EmulatorConfig(dynamics={"noise_correlation": -0.1})
    noise = CTrackNoise(np.random.default_rng(2), correlation=0.43)
    z = np.array([noise.perturb(np.eye(4), "tool", k)[2, 3] for k in range(3000)])
    assert np.corrcoef(z[:-1], z[1:])[0, 1] == pytest.approx(0.43, abs=0.06)


def test_fanuc_emulator_takes_the_robot_dynamics():
    from dpc_fanuc.config import EmulatorConfig
    from dpc_fanuc.emulator import make_standalone

    cfg = EmulatorConfig(robot={"jog_s": 0.5}, dynamics="pessimistic")
    assert cfg.robot_config == {"jog_s": 0.5, "dynamics": "pessimistic"}
    with pytest.raises(ValidationError, match="mode_hz"):
        EmulatorConfig(dynamics={"mode_hz": 100.0})
    # the $INI_OFS hand-over is the first 2 ITPs (16 ms) of the dead time: the arm behind
    # it gets the rest
    emu = make_standalone(robot={"dynamics": "nominal"})
    assert emu.robot.response.dead_time_s == pytest.approx(0.0, abs=1e-12)
    assert emu.robot.response.servo_lag_s == pytest.approx(0.033) and emu.robot._offsets is not None
    pessimistic = make_standalone(robot={"dynamics": "pessimistic"})
    assert pessimistic.robot.response.dead_time_s == pytest.approx(0.040 - 2 * 0.008)
