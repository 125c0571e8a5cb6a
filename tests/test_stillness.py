"""The teach steps wait until the arm is still, judged from tracker frames
(:mod:`dpc.steps.stillness`): the window test on noise, ringing and drift; waiting out a
decaying ringing on a fake tracker; the timeout's teach error; and a quick jog on the
simulated nominal arm, taught with and without waiting."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import installed

from dpc.clock import SimClock
from dpc.errors import TeachError
from dpc.job import Job
from dpc.recipe.loader import load_recipe
from dpc.records import Measurement
from dpc.spatial import make_transform, matrix_from_rotvec
from dpc.steps.stillness import StillSpec, measure_still, window_motion

ROOT = Path(__file__).resolve().parents[1]
SIGMA_MM = np.array([0.0092, 0.0077, 0.0185])  # C-Track, thesis §3.4
RATE_HZ = 29.0


def ar1(rng: np.random.Generator, n: int, rho: float, sigma: np.ndarray) -> np.ndarray:
    """n AR(1) samples per axis with marginal σ ``sigma`` and correlation ``rho``."""
    z = np.empty((n, len(sigma)))
    z[0] = rng.normal(size=len(sigma))
    for i in range(1, n):
        z[i] = rho * z[i - 1] + math.sqrt(1 - rho * rho) * rng.normal(size=len(sigma))
    return z * sigma


def poses(positions: np.ndarray, rotvecs_deg: np.ndarray | None = None) -> list[np.ndarray]:
    rv = np.zeros_like(positions) if rotvecs_deg is None else rotvecs_deg
    return [
        make_transform(matrix_from_rotvec(np.radians(r)), p)
        for p, r in zip(positions, rv, strict=True)
    ]


def test_tracker_noise_of_tool_and_part_passes_almost_always():
    """The tool relative to the part: two noisy models, correlated noise (nominal ρ 0.43)."""
    rng = np.random.default_rng(3)
    spec = StillSpec()
    passed = 0
    for _ in range(300):
        p = ar1(rng, 30, 0.43, SIGMA_MM) - ar1(rng, 30, 0.43, SIGMA_MM)
        r = ar1(rng, 30, 0.43, np.full(3, 0.003)) * math.sqrt(2)
        passed += window_motion(poses(p, r)).still(spec)
    assert passed >= 0.9 * 300


@pytest.mark.parametrize(
    ("amplitude_mm", "drift_mm", "ring_deg", "still"),
    [
        (0.0, 0.0, 0.0, True),
        (0.2, 0.0, 0.0, False),  # ringing: spread
        (0.0, 0.15, 0.0, False),  # creep: the half-window means differ
        (0.0, 0.0, 0.2, False),  # rotational ringing
    ],
)
def test_ringing_and_drift_are_seen(amplitude_mm, drift_mm, ring_deg, still):
    rng = np.random.default_rng(5)
    t = np.arange(30) / RATE_HZ
    p = ar1(rng, 30, 0.43, SIGMA_MM)
    p[:, 2] += amplitude_mm * np.sin(2 * np.pi * 10 * t) + drift_mm * t / t[-1]
    r = np.zeros((30, 3))
    r[:, 0] = ring_deg * np.sin(2 * np.pi * 10 * t)
    assert window_motion(poses(p, r)).still(StillSpec()) is still


class RingingTracker:
    """A 29 Hz tracker on a simulated clock: the tool rings after a jog (10 Hz, ζ 0.05,
    ``a0_mm`` along X) around ``rest`` with tracker noise; the part is fixed."""

    def __init__(self, clock: SimClock, a0_mm: float, damping: float = 0.05) -> None:
        self.clock, self.a0, self.zeta = clock, a0_mm, damping
        self.rng = np.random.default_rng(11)
        self.rest = np.array([10.0, 20.0, 1000.0])
        self.t_jog = clock.now()

    def offset_mm(self, t: float) -> float:
        w = 2 * np.pi * 10.0
        s = t - self.t_jog
        return (
            self.a0 * math.exp(-self.zeta * w * s) * math.cos(w * math.sqrt(1 - self.zeta**2) * s)
        )

    def read(self, timeout_s: float) -> Measurement:
        self.clock.sleep(1 / RATE_HZ)
        t = self.clock.now()
        p = self.rest + self.rng.normal(size=3) * SIGMA_MM
        p[0] += self.offset_mm(t)
        part = make_transform(np.eye(3), np.array([0.0, 0.0, 1100.0]))
        return Measurement(timestamp=t, poses={"tool": make_transform(np.eye(3), p), "cube": part})


def fake_ctx(tracker: RingingTracker) -> SimpleNamespace:
    safety = SimpleNamespace(tracking_timeout_s=1.0)
    return SimpleNamespace(
        clock=tracker.clock, tracker=tracker, recipe=SimpleNamespace(safety=safety)
    )


def test_the_mean_is_taken_once_the_ringing_has_decayed():
    clock = SimClock()
    tracker = RingingTracker(clock, a0_mm=2.0)
    rest = measure_still(
        fake_ctx(tracker), ["tool", "cube"], 30, StillSpec(), watch="tool", relative_to="cube"
    )
    # the envelope 2 mm·e^(−t/0.32 s) falls to the spread limit after ≈ 1 s; a window
    # of 30 frames more
    assert 1.2 < rest.waited_s < 3.5 and rest.frames_skipped > 0
    assert abs(rest.poses["tool"][0, 3] - tracker.rest[0]) < 0.01
    assert rest.motion.still(StillSpec())
    # the first 30 frames after the jog ring by millimetres: not still
    first = np.array([[tracker.offset_mm(k / RATE_HZ), 0.0, 0.0] for k in range(1, 31)])
    assert window_motion(poses(first)).spread_mm > 0.3


def test_an_arm_that_never_comes_to_rest_is_a_teach_error():
    clock = SimClock()
    tracker = RingingTracker(clock, a0_mm=0.5, damping=0.0)
    with pytest.raises(TeachError) as exc:
        measure_still(
            fake_ctx(tracker),
            ["tool"],
            20,
            StillSpec(timeout_s=2.0),
            watch="tool",
            what="teach_uframe point A",
        )
    assert exc.value.exit_code == 3
    text = str(exc.value)
    assert "teach_uframe point A: tool did not come to rest in the sensor frame within 2 s" in text
    assert "spread" in text and "still.timeout_s" in text
    assert 2.0 <= clock.now() < 2.2


def test_bad_still_values_are_recipe_errors():
    from dpc.errors import RecipeError

    recipe = ROOT / "recipes" / "moving_cube_pose.yaml"
    for key, value in (
        ("spread_mm", "-1"),
        ("min_frames", "2"),
        ("timeout_s", "0"),
        ("bogus", "1"),
    ):
        with pytest.raises(RecipeError, match="still"):
            load_recipe(
                recipe, [f"steps.2.teach_approach.still.{key}={value}"], manager=installed()
            )


@pytest.mark.parametrize("still", [True, False])
def test_a_quick_jog_on_the_nominal_arm_is_taught_once_still(tmp_path, still):
    """The sim cell on nominal, an operator jogging in 0.3 s: the arm still rings by
    tenths of a millimetre when the jog ends. Waiting for it, the taught approach is
    where the jog put the tool (the part's approach pose, where the tool comes to rest);
    without, it is the mean of a ringing arm, a pose the tool never rests in."""
    overrides = [
        "devices.robot.config.jog_s=0.3",
        "steps.2.teach_approach.holes=[H1]",
        "steps.2.teach_approach.samples=60",  # the figures below are for 60 frames
        "steps.3.insert.holes=[H1]",
    ]
    if not still:
        overrides.append("steps.2.teach_approach.still=null")
    loaded = load_recipe(ROOT / "recipes" / "moving_cube_pose.yaml", overrides, manager=installed())
    outcome = Job(loaded, tmp_path, plots=False, manager=installed()).run()
    assert outcome.status == "completed", outcome.error
    report = json.loads((tmp_path / "report.json").read_text())
    approach = report["meta"]["teach"]["approach"]["H1"]
    taught = np.array(approach["approach2part"][:3])
    at_rest = loaded.part.approach2part("H1", 5.0)[:3, 3]  # where the jog put the true tool
    off_mm = float(np.max(np.abs(taught - at_rest)))
    hole = report["rounds"][0]["holes"][0]
    if still:
        assert off_mm <= 0.03
        assert max(abs(hole["final_error_true"][a]) for a in "xyz") <= 0.03
        assert approach["still_after_s"] > 60 / RATE_HZ + 0.3  # beyond its 60 samples
        assert all(s > 0 for s in report["meta"]["teach"]["uframe"]["still_after_s"])
    else:
        assert off_mm > 0.05
        assert "still_after_s" not in approach
