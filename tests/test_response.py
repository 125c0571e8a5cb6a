"""dpc.response: presets, the dynamics parser, the response file, and the nominal
tracker noise correlation against thesis §3.4."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from dpc_sim.noise import CorrelatedNoise, window_wander_ratio
from hypothesis import given, settings
from hypothesis import strategies as st

from dpc.errors import ConfigError
from dpc.response import (
    ROBOT_PRESETS,
    TRACKER_PRESETS,
    ResponseFile,
    RobotResponse,
    TrackerResponse,
    load_response_file,
    parse_dynamics,
    save_response_file,
)


def test_presets_are_the_issue_figures():
    n, p = ROBOT_PRESETS["nominal"], ROBOT_PRESETS["pessimistic"]
    assert (n.dead_time_s, n.servo_lag_s, n.mode_hz, n.mode_damping, n.backlash_mm) == (
        0.016,
        0.033,
        10.0,
        0.05,
        0.02,
    )
    assert (p.dead_time_s, p.servo_lag_s, p.mode_hz, p.mode_damping, p.backlash_mm) == (
        0.040,
        0.050,
        8.0,
        0.03,
        0.04,
    )
    assert ROBOT_PRESETS["ideal"].is_ideal and not n.is_ideal
    assert TRACKER_PRESETS["ideal"] == TrackerResponse(latency_s=0.015, noise_correlation=0.0)
    assert TRACKER_PRESETS["nominal"].latency_s == 0.050
    assert TRACKER_PRESETS["pessimistic"].latency_s == 0.070


def test_parse_names_mappings_and_instances():
    assert parse_dynamics("nominal", ROBOT_PRESETS) is ROBOT_PRESETS["nominal"]
    r = parse_dynamics({"preset": "nominal", "mode_hz": 12.0}, ROBOT_PRESETS)
    assert r.mode_hz == 12.0 and r.dead_time_s == 0.016
    assert parse_dynamics({"servo_lag_s": 0.02}, ROBOT_PRESETS).dead_time_s == 0.0  # from ideal
    inst = RobotResponse(dead_time_s=0.01)
    assert parse_dynamics(inst, ROBOT_PRESETS) is inst
    t = parse_dynamics({"preset": "nominal", "latency_s": 0.04}, TRACKER_PRESETS)
    assert t == TrackerResponse(latency_s=0.04, noise_correlation=0.43)


@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        ("fast", "unknown preset 'fast'"),
        ({"preset": "fast"}, "preset: unknown preset"),
        ({"dead_time": 0.01}, "dead_time"),
        ({"servo_lag_s": -0.01}, "servo_lag_s"),
        ({"mode_hz": math.inf}, "mode_hz"),
        ({"mode_damping": 1.0}, "mode_damping"),
        ({"dead_time_s": True}, "dead_time_s"),
        ({"mode_hz": "10"}, "mode_hz"),
        (3, "expected a preset name or a mapping"),
    ],
)
def test_parse_errors_name_the_key(spec, needle):
    with pytest.raises(ConfigError, match=needle) as exc:
        parse_dynamics(spec, ROBOT_PRESETS, "devices → robot → dynamics")
    assert "devices → robot → dynamics" in str(exc.value)


def test_response_file_round_trip(tmp_path):
    f = ResponseFile(
        cell="sim-m20ia-abc",
        robot=ROBOT_PRESETS["nominal"],
        axes={"x": ROBOT_PRESETS["pessimistic"]},
        tracker=TRACKER_PRESETS["nominal"],
        fit={"rms_mm": 0.001},
    )
    path = save_response_file(f, tmp_path / "cell.json")
    assert load_response_file(path) == f
    assert load_response_file(path, cell="sim-m20ia-abc") == f
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (None, "not found"),
        ("{", "not a readable JSON"),
        ('{"format": "other"}', "not a dpc response file"),
        ('{"format": "dpc-response", "version": 9}', "version 9"),
        ('{"format": "dpc-response", "version": 1}', "robot"),
        (
            '{"format": "dpc-response", "version": 1, "robot": {"mode_damping": 2}}',
            "mode_damping",
        ),
    ],
)
def test_bad_response_files_are_config_errors(tmp_path, content, needle):
    path = tmp_path / "r.json"
    if content is not None:
        path.write_text(content, encoding="utf-8")
    with pytest.raises(ConfigError, match=needle):
        load_response_file(path)


def test_a_file_of_another_cell_is_refused(tmp_path):
    path = save_response_file(
        ResponseFile(cell="robot-a", robot=RobotResponse()), tmp_path / "a.json"
    )
    with pytest.raises(ConfigError, match="robot-a"):
        load_response_file(path, cell="robot-b")
    assert json.loads(path.read_text())["cell"] == "robot-a"


def test_nominal_correlation_reproduces_the_wander_of_10_frame_means():
    """Thesis §3.4: 10-frame RMS values (non-overlapping windows of 100 static frames,
    Fig. 3.14) wander ≈ 0.03 mm in Z; white noise of σ 0.021 mm predicts ≈ 0.020 mm.
    AR(1) with ρ = 0.43 makes the means 1.5× as wide — analytically and by Monte Carlo
    on the peak-to-peak of the ten window means."""
    rho = TRACKER_PRESETS["nominal"].noise_correlation
    assert window_wander_ratio(rho, 10) == pytest.approx(1.5, abs=0.01)
    assert window_wander_ratio(0.0, 10) == pytest.approx(1.0)

    def pp_of_means(correlation: float) -> float:
        noise = CorrelatedNoise(np.random.default_rng(7), correlation)
        runs = []
        for trial in range(300):
            z = np.array([noise.draw(f"t{trial}", 0.021, k, size=1)[0] for k in range(100)])
            runs.append(np.ptp(z.reshape(10, 10).mean(axis=1)))
        return float(np.mean(runs))

    assert pp_of_means(0.0) == pytest.approx(0.020, abs=0.002)
    assert pp_of_means(rho) == pytest.approx(0.030, abs=0.0025)


@settings(max_examples=20, deadline=None)
@given(st.floats(0.0, 0.95))
def test_ar1_keeps_the_marginal_sigma_and_has_the_lag_one_correlation(rho):
    noise = CorrelatedNoise(np.random.default_rng(1), rho)
    z = np.array([noise.draw("k", 2.0, k, size=1)[0] for k in range(4000)])
    assert z.std() == pytest.approx(2.0, rel=0.25)
    assert np.corrcoef(z[:-1], z[1:])[0, 1] == pytest.approx(rho, abs=0.12)
