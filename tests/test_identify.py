"""dpc identify: the step-response model, and the command on the simulated cell
(recovers the response it was given; refuses when the tracker does not see the steps)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import assert_no_traceback, recipe
from scipy import signal

from dpc.identify import noise_correlation, step_response
from dpc.response import load_response_file


@pytest.mark.parametrize(("tau", "f", "z"), [(0.033, 10.0, 0.05), (0.05, 8.0, 0.03), (0.02, 0, 0)])
def test_step_response_is_the_transfer_functions(tau, f, z):
    t = np.linspace(0.0, 1.0, 501)
    if f:
        w = 2 * math.pi * f
        tf = signal.TransferFunction(
            [2 * z * w, w * w], np.polymul([tau, 1], [1, 2 * z * w, w * w])
        )
    else:
        tf = signal.TransferFunction([1.0], [tau, 1.0])
    _, y = signal.step(tf, T=t)
    np.testing.assert_allclose(step_response(t, tau, f, z), y, atol=1e-6)
    assert step_response(np.array([-0.1, 0.0]), tau, f, z).tolist() == [0.0, 0.0]


def test_noise_correlation_of_a_still_tool():
    rng = np.random.default_rng(4)
    rho, n = 0.5, 4000
    z = np.zeros((n, 3))
    for k in range(1, n):
        z[k] = rho * z[k - 1] + math.sqrt(1 - rho * rho) * rng.normal(size=3)
    assert noise_correlation([z[:1500], z[1600:]]) == pytest.approx(rho, abs=0.04)
    assert noise_correlation([rng.normal(size=(3000, 3))]) == pytest.approx(0.0, abs=0.04)


def test_identify_recovers_the_simulated_response(cli, tmp_path):
    """An untuned parameter set (not a preset): the fit finds it within the targets."""
    out = tmp_path / "cell.json"
    res = cli(
        "identify",
        recipe("moving_cube_pose"),
        "--set",
        "devices.robot.config.dynamics={dead_time_s: 0.024, servo_lag_s: 0.041, mode_hz: 12.5, "
        "mode_damping: 0.04, backlash_mm: 0.03}",
        "--set",
        "devices.tracker.config.dynamics=nominal",
        "--json",
        "--out",
        out,
    )
    assert res.code == 0, res.err
    got = json.loads(res.out)
    assert got["dead_time_s"] == pytest.approx(0.024, abs=0.008)
    assert got["servo_lag_s"] == pytest.approx(0.041, rel=0.2)
    assert got["mode_hz"] == pytest.approx(12.5, rel=0.1)
    assert 0.0 < got["mode_damping"] < 0.1
    assert got["backlash_mm"] == pytest.approx(0.03, abs=0.015)
    assert set(got["axes"]) == {"x", "y", "z", "w", "p", "r"}
    assert got["tracker"]["latency_s"] == pytest.approx(0.050, abs=1e-6)
    file = load_response_file(out)
    assert file.cell is not None and file.cell.startswith("sim-m20ia-")
    assert file.robot.dead_time_s == got["dead_time_s"]
    assert file.fit["residual_rms_steps"] < 0.2


def test_identify_refuses_steps_it_does_not_see(cli, tmp_path):
    out = tmp_path / "cell.json"
    res = cli(
        "identify",
        recipe("moving_cube_pose"),
        "--set",
        "devices.tracker.config.never_sees=[tool]",
        "--axes",
        "x",
        "--out",
        out,
    )
    assert res.code == 3
    assert "not seen" in res.err
    assert_no_traceback(res.err)
    assert not out.exists()


def test_identify_bad_options(cli):
    res = cli("identify", recipe("moving_cube_pose"), "--axes", "x,q")
    assert res.code == 2 and "unknown axis q" in res.err
    res = cli("identify", recipe("moving_cube_pose"), "--at", "1,2,3")
    assert res.code == 2 and "six finite numbers" in res.err
    res = cli("identify", recipe("moving_cube_pose"), "--step-mm", "-1")
    assert res.code == 2 and "--step-mm" in res.err
