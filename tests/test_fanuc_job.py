"""The moving-cube job with ``robot: fanuc_dpm`` against the loopback emulator (real
time, in-process, 127.0.0.1): the shipped recipe inserts a hole; with a fault
injected mid-correction (disconnect, 200 ms stall, garbage answer) the client sends
nothing more, the step stops with a reason, and the log up to then is intact. Also
`dpc emulate fanuc-dpm` from the command line, and recipe/config errors."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import installed
from dpc_fanuc.client import FanucDpmRobot
from dpc_fanuc.config import FanucDpmConfig

from dpc.clock import RealClock
from dpc.errors import RecipeError
from dpc.job import Job
from dpc.manager import PluginManager, Provider
from dpc.plugin import hookimpl
from dpc.recipe.loader import load_recipe
from dpc.report.writer import log_column
from dpc.spatial import invert, pose_from_xyzwpr, xyzwpr_from_pose

pytestmark = pytest.mark.realtime  # wall-clock timing: run serially by scripts/test.sh

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "moving_cube_fanuc.yaml"
ONE_HOLE_QUICK = (
    "steps.0.teach_uframe.samples=6",
    "steps.2.teach_approach.holes=[H1]",
    "steps.3.insert.holes=[H1]",
    "devices.robot.config.emulator.robot.speed_mm_s=1500",
    "devices.robot.config.emulator.robot.joint_speed_deg_s=400",
    "devices.robot.config.emulator.robot.jog_s=0.1",
    "devices.robot.config.emulator.robot.settle_s=0.05",
)


def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.fixture(autouse=True)
def nothing_left_behind():
    before, fds = set(threading.enumerate()), _fds()
    yield
    deadline = time.monotonic() + 3.0
    while True:
        extra = [t for t in threading.enumerate() if t not in before and t.is_alive()]
        if (not extra and _fds() <= fds) or time.monotonic() > deadline:
            break
        time.sleep(0.01)
    assert not extra, f"threads left behind: {extra}"
    assert _fds() <= fds, "sockets or files left open"


def read_log(out: Path) -> list[dict[str, str]]:
    with open(out / "log.csv", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def run(path: Path, out: Path, overrides=(), manager: PluginManager | None = None) -> Job:
    manager = manager or installed()
    job = Job(load_recipe(path, list(overrides), manager=manager), out, manager, plots=False)
    job.outcome = job.run()  # type: ignore[attr-defined]
    return job


# --- the shipped recipe -------------------------------------------------------------------


@pytest.mark.slow
def test_recipe_inserts_a_hole_through_the_protocol(tmp_path):
    job = run(RECIPE, tmp_path, ONE_HOLE_QUICK)
    outcome = job.outcome  # type: ignore[attr-defined]
    assert outcome.status == "completed", outcome.error
    assert [h.status for h in outcome.holes] == ["inserted"]
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["meta"]["robot"] == "fanuc_dpm"
    hole = report["rounds"][0]["holes"][0]
    assert max(abs(hole["final_error_true"][a]) for a in "xyz") <= 0.05
    rows = read_log(tmp_path)
    assert any(r["state"] == "correct" for r in rows) and rows[-1]["state"] == "converged"
    robot = job.robot
    assert isinstance(robot, FanucDpmRobot) and robot.emulator is not None
    kinds = {kind for _, kind, _ in robot.sent}
    assert {
        "HELLO",
        "MOVE_TO",
        "JOG",
        "START_TRACKING",
        "OFFSET",
        "STOP_TRACKING",
        "MOVE_TOOL",
        "BYE",
    } <= kinds
    emu = robot.emulator
    assert not emu.running and emu.mailbox_writes == emu.mailbox_consumed > 0
    assert not robot.failures
    # offsets gated on fresh frames: the job told the robot when their data was measured
    assert robot.last_measured_at_s is not None and robot.last_measured_at_s <= robot.clock.now()


def test_recipe_validates_and_needs_a_real_clock(tmp_path):
    loaded = load_recipe(RECIPE, manager=installed())
    assert loaded.recipe.devices.robot.plugin == "fanuc_dpm" and loaded.recipe.clock == "real"
    job = run(RECIPE, tmp_path, ["clock=simulated"])
    assert job.outcome.exit_code == 2  # type: ignore[attr-defined]
    assert "needs `clock: real`" in job.outcome.error  # type: ignore[attr-defined]


def test_bad_emulator_robot_options_fail_at_load():
    with pytest.raises(RecipeError, match="emulator"):
        load_recipe(RECIPE, ["devices.robot.config.emulator.robot.bogus=1"], manager=installed())
    with pytest.raises(RecipeError, match="below max_offset_mm"):
        load_recipe(RECIPE, ["devices.robot.config.emulator.max_offset_mm=5"], manager=installed())


# --- faults mid-correction -------------------------------------------------------------------


def quick_recipe(tmp_path: Path) -> Path:
    """moving_cube_fanuc with the user frame and TCP given (no teaching), one hole."""
    from dpc_sim.robot import SimRobotConfig
    from dpc_sim.world import default_sensor2world

    data = yaml.safe_load(RECIPE.read_text())
    cfg = SimRobotConfig()
    uframe2sensor = invert(default_sensor2world()) @ pose_from_xyzwpr(cfg.uframe2world)
    data["uframe"] = [round(float(v), 6) for v in xyzwpr_from_pose(uframe2sensor)]
    data["tcp"] = list(cfg.true_tcp)
    data["part"] = str(ROOT / "recipes" / "parts" / "thesis_cube.yaml")
    data["devices"]["robot"]["config"]["reply_timeout_s"] = 0.1
    data["steps"] = [
        {"teach_approach": {"holes": ["H1"], "standoff_mm": 5, "samples": 8}},
        {"insert": {"holes": ["H1"], "depth_mm": 20, "control": "pose"}},
    ]
    path = tmp_path / "quick.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


class FaultAtFirstCorrection:
    """Arms a fault in the job's emulator right after the first correction is logged:
    it fires on the next command the client sends (mid-correction)."""

    def __init__(self, kind: str, duration_s: float = 0.2) -> None:
        self.kind, self.duration_s = kind, duration_s
        self.armed_at: float | None = None
        self.rows_at_fault: int | None = None

    @hookimpl
    def dpc_on_cycle(self, cycle, job) -> None:
        if cycle.state == "correct" and self.armed_at is None:
            job.robot.emulator.inject(self.kind, on="any", after=1, duration_s=self.duration_s)
            self.armed_at = time.monotonic()


def manager_with(plugin: object) -> PluginManager:
    m = PluginManager()
    m.load_entrypoints()
    m.register(plugin, Provider("fanuc-fault-test", "(test)", "", __name__))
    return m


@pytest.mark.slow
@pytest.mark.parametrize(
    ("kind", "reason"),
    [
        ("drop", "the controller closed the connection"),
        # the next command after the first correction is its next streamed piece (the
        # recipe's kalman loop streams one per ITP)
        ("stall", "no answer to OFFSET within 100 ms"),
        ("garbage", "bad answer to OFFSET: protocol: bad magic"),
    ],
)
def test_fault_mid_correction_stops_the_client_and_the_step(tmp_path, kind, reason):
    plugin = FaultAtFirstCorrection(kind, duration_s=0.2)
    out = tmp_path / "run"
    job = run(quick_recipe(tmp_path), out, manager=manager_with(plugin))
    outcome = job.outcome  # type: ignore[attr-defined]
    # the step stopped with a reason
    assert outcome.status == "failed" and outcome.exit_code == 4
    assert outcome.error.startswith("steps[1] insert: round 1 hole H1: fanuc_dpm: ")
    assert reason in outcome.error
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "failed" and reason in report["error"]
    # the hole that started is in the report, failed with the reason
    (hole,) = [h for rnd in report["rounds"] for h in rnd["holes"]]
    assert (hole["id"], hole["status"]) == ("H1", "failed") and reason in hole["reason"]
    # the fault fires on the next command after the first correction was logged: a piece
    # of it, or (when it was a single piece) the first piece of the next correction
    assert hole["cycles"] in (1, 2)
    # the log up to then is intact: the corrections before the fault, then the failing cycle
    rows = read_log(out)
    states = [r["state"] for r in rows]
    assert states[0] == "correct" and states[-1] == "failed"
    assert set(states[1:-1]) <= {"correct", "measure", "hold"}
    assert states.count("correct") == hole["cycles"] and rows[-1]["hole"] == "H1"
    assert all(np.isfinite(float(rows[0][log_column("corr", a)])) for a in "xyzwpr")
    # the client sent nothing after the faulty exchange began, and never reconnected
    robot = job.robot
    emu = robot.emulator
    fired = emu.fault_times()
    assert len(fired) == 1
    after = [(t - fired[0], k) for t, k, _ in robot.sent if t > fired[0]]
    assert not after, f"sent after the fault: {after}"
    assert not [r for r in emu.rx_log if r.t > fired[0]]
    assert emu.connections == 1 and robot.reconnects == 0
    assert not emu.running


# --- the command line -------------------------------------------------------------------------


def test_cli_emulator_serves_and_stops_by_itself():
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dpc.cli",
            "emulate",
            "fanuc-dpm",
            "--port",
            "0",
            "--idle-timeout",
            "0.5",
            "--duration",
            "20",
            "--robot",
            "kinematic_error_mm=0",
            "--robot",
            "settle_s=0.01",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("fanuc-dpm emulator on 127.0.0.1:"), line
        port = int(line.split("127.0.0.1:")[1].split()[0])
        robot = FanucDpmRobot(
            FanucDpmConfig(port=port, reply_timeout_s=2.0, stale_link_s=5.0), RealClock()
        )
        robot.connect()
        robot.move_to(pose_from_xyzwpr([300.0, 300.0, 250.0, 180.0, 0.0, 0.0]))
        assert np.allclose(xyzwpr_from_pose(robot.pose())[:3], [300, 300, 250], atol=1e-3)
        robot.close()
        out, err = proc.communicate(timeout=20)  # idle 0.5 s after the client left: it stops
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "ITP period" in out and "1 connection(s)" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--fault", "melt"], "--fault 'melt'"),
        (["--fault", "stall@x"], "expected KIND[@N][:SECONDS]"),
        (["--host", "192.168.1.1"], "loopback"),
        (["--robot", "bogus=1"], "--robot: bogus"),
    ],
)
def test_cli_emulator_rejects_bad_options(capsys, args, message):
    from dpc.cli import main

    code = main(["emulate", "fanuc-dpm", "--port", "0", "--duration", "0.1", *args])
    assert code == 2
    assert message in capsys.readouterr().err
