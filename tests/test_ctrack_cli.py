"""End to end over loopback: the emulator (in-process and ``dpc emulate ctrack``),
``dpc record``, and a recipe running with ``tracker: ctrack``."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import installed
from dpc_ctrack.config import CTrackConfig, EmulatorConfig
from dpc_ctrack.emulator import Emulator
from dpc_ctrack.recording import load_recording
from dpc_ctrack.tracker import make_ctrack_tracker
from dpc_sim.sharing import CellLock, serialise_robot

from dpc.clock import RealClock
from dpc.devices import DeviceContext
from dpc.errors import TrackingLost
from dpc.spatial import pose_from_xyzwpr

ROOT = Path(__file__).resolve().parents[1]
TOOL = pose_from_xyzwpr((100.0, -20.0, 2400.0, 179.0, 1.0, -90.0))


def _emulator(clock: RealClock, **cfg) -> Emulator:
    config = EmulatorConfig(dropout_prob=0.0, **cfg)
    return Emulator(
        config,
        lambda: (clock.now(), {"tool": TOOL}),
        ["tool"],
        clock=clock,
        rng=np.random.default_rng(1),
        duration_s=10.0,
    )


def _tracker(port: int, clock: RealClock, **cfg):
    return make_ctrack_tracker(
        CTrackConfig(port=port, connect_timeout_s=1.0, **cfg), DeviceContext(clock=clock)
    )


def test_emulator_noise_rate_and_fault_injection() -> None:
    clock = RealClock()
    emu = _emulator(clock, faults={"garbage_every": 7, "nan_every": 5})
    port = emu.start()
    tr = _tracker(port, clock)
    try:
        tr.connect()
        got = []
        while len(got) < 40:
            m = tr.read(1.0)
            if not m.stale:
                got.append(m)
    finally:
        tr.close()
        emu.stop()
    assert not emu.running
    visible = [m.pose("tool")[:3, 3] for m in got if m.visible("tool")]
    assert len(visible) < len(got)  # NaN frames: the tool invisible, never a NaN pose
    spread = np.std(np.array(visible), axis=0)
    assert np.all(spread < 0.05) and spread[2] > spread[0]  # C-Track noise, Z the largest
    assert np.allclose(np.mean(visible, axis=0), TOOL[:3, 3], atol=0.02)
    assert tr.stats.invalid_lines >= 4 and tr.stats.seq_gaps >= 4  # every 7th line was garbage
    assert tr.stats.rate_hz == pytest.approx(29.0 * 6 / 7, rel=0.1)


def test_emulator_stream_stop_and_disconnect() -> None:
    clock = RealClock()
    emu = _emulator(clock, faults={"stop_after_s": 0.3})
    tr = _tracker(emu.start(), clock)
    try:
        tr.connect()
        with pytest.raises(TrackingLost, match="no fresh frame"):
            for _ in range(200):
                tr.read(0.4)
    finally:
        tr.close()
        emu.stop()
    assert tr.stats.stale_events >= 1 and tr.stats.frames >= 3
    emu = _emulator(clock, faults={"disconnect_after_s": 0.2})
    tr = _tracker(emu.start(), clock, reconnect_interval_s=0.05)
    try:
        tr.connect()
        t_end = clock.now() + 0.8
        while clock.now() < t_end:
            tr.read(1.0)
    finally:
        tr.close()
        emu.stop()
    assert tr.stats.connects >= 2 and tr.stats.disconnects >= 1


def test_cell_lock_is_released_while_the_robot_sleeps() -> None:
    class Robot:
        def __init__(self) -> None:
            self.clock = RealClock()
            self.state = 0

        def move(self) -> None:
            self.state = 1
            self.clock.sleep(0.2)
            self.state = 2

        def read(self) -> int:
            return self.state

    lock = CellLock()
    robot = Robot()
    serialise_robot(robot, lock)
    seen = []
    t = threading.Thread(target=robot.move)
    t.start()
    time.sleep(0.05)
    with lock:  # not blocked by the move: its sleep released the lock
        seen.append(robot.read())
    t.join()
    assert seen == [1] and robot.read() == 2


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_dpc_emulate_and_dpc_record(tmp_path: Path, capsys) -> None:
    """Both commands through dpc's CLI, in this process: the emulator in a thread."""
    from dpc.cli import main

    port = _free_port()
    codes: list[int] = []
    emu = threading.Thread(
        target=lambda: codes.append(
            main(
                [
                    "emulate",
                    "ctrack",
                    "--port",
                    str(port),
                    "--duration",
                    "30",
                    "--frames",
                    "100",
                    "--reference",
                ]
            )
        )
    )
    emu.start()
    try:
        out = tmp_path / "rec.jsonl"
        code = main(
            [
                "record",
                "--tracker",
                "ctrack",
                "--set",
                f"port={port}",
                "--set",
                "connect_timeout_s=10",
                "--set",
                "reference=ref",
                "--frames",
                "30",
                "--out",
                str(out),
            ]
        )
    finally:
        emu.join(30)  # the emulator stops by itself (--frames)
    assert code == 0 and codes == [0] and not emu.is_alive()
    text = capsys.readouterr().out
    assert f"listening on 127.0.0.1:{port}" in text and "dpc record: 30 frames" in text
    rec = load_recording(out)
    assert rec.models == ["tool", "cube", "ref"] and len(rec.frames) == 30
    assert rec.header.info["source"].startswith("dpc record --tracker ctrack")
    assert rec.end["stats"]["frames"] >= 30
    assert all(f.models["tool"].targets == 8 for f in rec.frames if f.models["tool"].visible)


def test_dpc_emulate_ctrack_command_line() -> None:
    """The installed command: bad options are clear errors (exit 2) before anything listens."""
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "dpc.cli",
            "emulate",
            "ctrack",
            "--set",
            "rate_hz=-1",
            "--port",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "rate_hz" in proc.stderr


def test_dpc_record_from_a_recipe_and_from_a_replay(tmp_path: Path, capsys) -> None:
    from dpc.cli import main

    out = tmp_path / "sim.jsonl"
    assert (
        main(
            [
                "record",
                "--recipe",
                str(ROOT / "recipes" / "moving_cube_pose.yaml"),
                "--frames",
                "40",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    rec = load_recording(out)
    assert len(rec.frames) == 40 and {"tool", "cube"} <= set(rec.models)
    again = tmp_path / "again.jsonl"
    args = [
        "record",
        "--tracker",
        "ctrack",
        "--clock",
        "simulated",
        "--set",
        "source=replay",
        "--set",
        f"replay.path={out}",
        "--frames",
        "25",
        "--out",
        str(again),
    ]
    assert main(args) == 0
    rec2 = load_recording(again)
    assert len(rec2.frames) == 25
    assert np.allclose(
        rec2.frames[3].models["tool"].pose, rec.frames[3].models["tool"].pose, atol=1e-5
    )
    capsys.readouterr()
    assert (
        main(
            [
                "record",
                "--tracker",
                "ctrack",
                "--set",
                "prot=1",
                "--frames",
                "1",
                "--out",
                str(again),
            ]
        )
        == 2
    )
    assert "prot" in capsys.readouterr().err


@pytest.mark.slow
def test_recipe_runs_with_tracker_ctrack_over_loopback(tmp_path: Path) -> None:
    """moving_cube_ctrack: the sim robot, the ctrack tracker reading the in-process
    emulator of the same cell over 127.0.0.1, real time; one hole, short teaching."""
    from dpc.job import Job
    from dpc.recipe.loader import load_recipe

    overrides = [
        "steps.0.teach_uframe.samples=8",
        "steps.1.teach_approach.holes=[H1]",
        "steps.1.teach_approach.samples=15",
        "steps.2.insert.holes=[H1]",
    ]
    loaded = load_recipe(
        ROOT / "recipes" / "moving_cube_ctrack.yaml", overrides, manager=installed()
    )
    assert loaded.recipe.clock == "real" and loaded.recipe.devices.tracker.plugin == "ctrack"
    before = {t.name for t in threading.enumerate()}
    outcome = Job(loaded, tmp_path / "run", plots=False, manager=installed()).run()
    assert outcome.status == "completed", outcome.error
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    hole = report["rounds"][0]["holes"][0]
    assert hole["status"] == "inserted"
    assert all(abs(v) <= 0.05 for v in hole["final_error_measured"].values())
    assert all(
        math_ok(v) for v in hole["final_error_true"].values()
    )  # ground truth from the loopback cell
    assert report["meta"]["tracker"] == "ctrack"
    time.sleep(0.2)
    assert not [
        t
        for t in threading.enumerate()
        if t.name.startswith("ctrack-emulator") and t.name not in before
    ]


def math_ok(v: float) -> bool:
    return isinstance(v, float) and abs(v) < 0.3
