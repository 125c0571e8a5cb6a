"""Recordings: the self-describing JSONL format, replay timing, importing CSV
exports through a column mapping, and clear errors for bad files."""

from __future__ import annotations

import json
import math
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from dpc_ctrack.config import ColumnMapping, CTrackConfig
from dpc_ctrack.protocol import Frame, ModelSample
from dpc_ctrack.recording import (
    RecordingError,
    RecordingWriter,
    frame_from_measurement,
    load_recording,
)
from dpc_ctrack.testing import CUBE_XYZWPR, TOOL_XYZWPR, frame_line, hello_line
from dpc_ctrack.tracker import make_ctrack_tracker

from dpc.clock import SimClock
from dpc.devices import DeviceContext
from dpc.errors import TrackingLost
from dpc.records import Measurement
from dpc.spatial import pose_from_xyzwpr

PERIOD = 1.0 / 29.0


def write_recording(path: Path, n: int = 20, dt: float = PERIOD, t0: float = 50.0) -> Path:
    tool, cube = pose_from_xyzwpr(TOOL_XYZWPR), pose_from_xyzwpr(CUBE_XYZWPR)
    with RecordingWriter(path, rate_hz=29.0, models=["tool", "cube"], source="test") as w:
        for k in range(n):
            cube_seen = k % 5 != 4
            w.write(
                Frame(
                    t0 + k * dt,
                    {
                        "tool": ModelSample("tool", True, tool, 8, 0.01),
                        "cube": ModelSample(
                            "cube",
                            cube_seen,
                            cube if cube_seen else None,
                            18 if cube_seen else 2,
                            None,
                            None if cube_seen else "2 targets seen, fewer than 3",
                        ),
                    },
                    seq=k,
                    received=t0 + k * dt + 0.02,
                )
            )
    return path


def test_round_trip_and_header(tmp_path: Path) -> None:
    p = write_recording(tmp_path / "r.jsonl")
    lines = p.read_text().splitlines()
    header, end = json.loads(lines[0]), json.loads(lines[-1])
    assert header["format"] == "dpc-ctrack-recording" and header["protocol"] == "dpc-ctrack/1"
    assert header["models"] == ["tool", "cube"] and header["rate_hz"] == 29.0
    assert header["units"]["position"] == "mm" and "W,P,R" in header["units"]["orientation"]
    assert (
        end["type"] == "end"
        and end["frames"] == 20
        and end["rate_hz"] == pytest.approx(29.0, rel=1e-4)
    )
    rec = load_recording(p)
    assert len(rec.frames) == 20 and rec.models == ["tool", "cube"] and rec.rate_hz == 29.0
    f = rec.frames[4]
    assert np.allclose(f.models["tool"].pose, pose_from_xyzwpr(TOOL_XYZWPR), atol=1e-6)
    assert not f.models["cube"].visible and f.models["cube"].targets == 2
    assert rec.end is not None and rec.end["frames"] == 20


def test_replay_original_timing_on_a_simulated_clock(tmp_path: Path) -> None:
    p = write_recording(tmp_path / "r.jsonl", n=10, dt=0.05)
    clock = SimClock(start_s=7.0)
    tr = make_ctrack_tracker(
        CTrackConfig(source="replay", replay={"path": str(p)}), DeviceContext(clock=clock)
    )
    assert tr.rate_hz == 29.0
    tr.connect()
    got = [tr.read(1.0) for _ in range(10)]
    assert [m.timestamp for m in got] == pytest.approx([7.0 + 0.05 * k for k in range(10)])
    assert clock.now() == pytest.approx(7.45)
    assert [m.visible("cube") for m in got[:5]] == [True, True, True, True, False]
    with pytest.raises(TrackingLost, match="end of the recording"):
        tr.read(1.0)


def test_replay_speed_fast_and_loop(tmp_path: Path) -> None:
    p = write_recording(tmp_path / "r.jsonl", n=10, dt=0.1)
    clock = SimClock()
    tr = make_ctrack_tracker(
        CTrackConfig(source="replay", replay={"path": str(p), "speed": 2.0}),
        DeviceContext(clock=clock),
    )
    for _ in range(10):
        tr.read(1.0)
    assert clock.now() == pytest.approx(0.45)
    clock = SimClock()
    fast = make_ctrack_tracker(
        CTrackConfig(source="replay", replay={"path": str(p), "timing": "fast"}),
        DeviceContext(clock=clock),
    )
    ts = [fast.read(1.0).timestamp for _ in range(10)]
    assert clock.now() == 0.0 and all(b > a for a, b in pairwise(ts))
    clock = SimClock()
    p29 = write_recording(tmp_path / "r29.jsonl", n=10)
    loop = make_ctrack_tracker(
        CTrackConfig(source="replay", replay={"path": str(p29), "loop": True}),
        DeviceContext(clock=clock),
    )
    got = [loop.read(1.0) for _ in range(25)]
    ts = [m.timestamp for m in got]
    assert not any(m.stale for m in got) and loop.source.loops == 2
    assert all(b - a == pytest.approx(PERIOD, abs=1e-5) for a, b in pairwise(ts))


def test_replay_with_reference_and_record_option(tmp_path: Path) -> None:
    p = write_recording(tmp_path / "r.jsonl")
    out = tmp_path / "again.jsonl"
    cfg = CTrackConfig(source="replay", replay={"path": str(p)}, reference="cube", record=str(out))
    tr = make_ctrack_tracker(cfg, DeviceContext(clock=SimClock()))
    tr.connect()
    ms = [tr.read(1.0) for _ in range(10)]
    tr.close()
    expected = np.linalg.inv(pose_from_xyzwpr(CUBE_XYZWPR)) @ pose_from_xyzwpr(TOOL_XYZWPR)
    assert np.allclose(ms[0].pose("tool"), expected, atol=1e-5)
    assert ms[4].poses == {}  # the reference (cube) is not visible in frame 4
    again = load_recording(out)
    assert len(again.frames) == 10 and again.end["stats"]["frames"] == 10


def _write(tmp_path: Path, text: str, name: str = "bad.jsonl") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (frame_line(0, 0.0), ":1: bad header: expected a 'hello' line"),
        ("", "empty recording (no header line)"),
        ("x,y,z\n1,2,3\n", ":1: not a dpc-ctrack recording"),
        (
            '{"type": "hello", "protocol": "dpc-ctrack/7", "models": []}\n',
            ":1: bad header: hello: unsupported protocol version",
        ),
        (
            '{"type": "hello", "protocol": "dpc-ctrack/1", "format": "other"}\n'
            + frame_line(0, 0.0),
            ":1: bad header: format 'other'",
        ),
        (
            '{"type": "hello", "protocol": "dpc-ctrack/1", "format": "dpc-ctrack-recording", "version": 3}\n',
            "recording version 3",
        ),
        (
            '{"type": "hello", "protocol": "dpc-ctrack/1", "units": {"position": "m"}}\n'
            + frame_line(0, 0.0),
            "position unit 'm'",
        ),
        (hello_line(), "has a header but no frames"),
        (hello_line() + frame_line(0, 0.0) + "{oops\n", ":3: not JSON"),
        (
            hello_line() + frame_line(0, 1.0) + frame_line(1, 1.0),
            ":3: frame time 1.0 does not increase",
        ),
        (hello_line() + frame_line(0, 1.0) + hello_line(), ":3: a second header line"),
    ],
)
def test_bad_recordings_are_clear_errors(tmp_path: Path, text: str, message: str) -> None:
    p = _write(tmp_path, text)
    with pytest.raises(RecordingError, match=_re(message)):
        load_recording(p)


def _re(text: str) -> str:
    import re

    return re.escape(text)


def test_missing_file_and_binary(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="no such recording"):
        load_recording(tmp_path / "nope.jsonl")
    p = tmp_path / "bin.jsonl"
    p.write_bytes(b"{\xff\xfe")
    with pytest.raises(RecordingError, match="not UTF-8"):
        load_recording(p)


def test_bad_values_in_a_recording_make_the_model_invisible(tmp_path: Path) -> None:
    bad = '{"t": 1.0, "models": [{"name": "tool", "visible": true, "pos": [NaN, 1, 2], "wpr": [0, 0, 0]}]}\n'
    rec = load_recording(_write(tmp_path, hello_line() + frame_line(0, 0.0) + bad))
    assert (
        not rec.frames[1].models["tool"].visible
        and "non-finite" in rec.frames[1].models["tool"].problem
    )


# -- CSV import ---------------------------------------------------------------------------


def test_import_long_layout_quaternions_metres_ms(tmp_path: Path) -> None:
    from scipy.spatial.transform import Rotation

    q = Rotation.from_euler("xyz", [5.0, -3.0, 60.0], degrees=True).as_quat()  # x y z w
    rows = ["Time;Body;Status;PX;PY;PZ;QW;QX;QY;QZ;Markers;Err"]
    for k in range(4):
        t = 1000 + 40 * k
        rows.append(f"{t};Tool-1;OK;0.1;-0.02;2.4;{q[3]};{q[0]};{q[1]};{q[2]};7;0.011")
        rows.append(
            f"{t};Cube;{'LOST' if k == 2 else 'OK'};0;0.05;2.5;1;0;0;0;{2 if k == 2 else 18};"
        )
    p = _write(tmp_path, "\n".join(rows) + "\n", "export.csv")
    m = ColumnMapping(
        delimiter=";",
        time="Time",
        time_unit="ms",
        model="Body",
        x="PX",
        y="PY",
        z="PZ",
        position_unit="m",
        orientation="quat",
        qw="QW",
        qx="QX",
        qy="QY",
        qz="QZ",
        visible="Status",
        targets="Markers",
        residual="Err",
        rename={"Tool-1": "tool", "Cube": "cube"},
    )
    rec = load_recording(p, m)
    assert len(rec.frames) == 4 and rec.models == ["tool", "cube"]
    assert rec.rate_hz == pytest.approx(25.0)
    T = rec.frames[0].models["tool"].pose
    assert np.allclose(T[:3, 3], [100.0, -20.0, 2400.0])
    assert np.allclose(T[:3, :3], Rotation.from_quat(q).as_matrix(), atol=1e-9)
    assert rec.frames[0].models["tool"].residual_mm == pytest.approx(0.011)
    assert not rec.frames[2].models["cube"].visible
    assert rec.frames[1].t == pytest.approx(1.04)


def test_import_wide_layout_and_euler(tmp_path: Path) -> None:
    rows = [
        "frame_time,tool X,tool Y,tool Z,tool A,tool B,tool C,ref X,ref Y,ref Z,ref A,ref B,ref C"
    ]
    for k in range(5):
        ref = "1,2,3,0,0,0" if k != 3 else ",,,,,"
        rows.append(f"{k * 0.0345},100,-20,2400,0.1,0.2,0.3,{ref}")
    p = _write(tmp_path, "\n".join(rows) + "\n", "wide.csv")
    m = ColumnMapping(
        layout="wide",
        models=["tool", "ref"],
        time="frame_time",
        x="{model} X",
        y="{model} Y",
        z="{model} Z",
        orientation="euler",
        euler="ZYX",
        angle_unit="rad",
        w="{model} A",
        p="{model} B",
        r="{model} C",
    )
    rec = load_recording(p, m)
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("ZYX", [0.1, 0.2, 0.3]).as_matrix()
    assert np.allclose(rec.frames[0].models["tool"].pose[:3, :3], R, atol=1e-9)
    assert (
        not rec.frames[3].models["ref"].visible
        and rec.frames[3].models["ref"].problem == "empty cells"
    )
    assert rec.frames[4].models["ref"].visible


def test_import_errors_name_file_line_and_columns(tmp_path: Path) -> None:
    p = _write(tmp_path, "t,name,x,y,z,w,p,r\n0,tool,1,2,3,0,0,0\nsoon,tool,1,2,3,0,0,0\n", "e.csv")
    with pytest.raises(
        RecordingError, match=_re("e.csv:3: column 't': expected a number, got 'soon'")
    ):
        load_recording(p, ColumnMapping(model="name"))
    with pytest.raises(RecordingError, match=_re("column(s) 'Body' not found")) as exc:
        load_recording(p, ColumnMapping(model="Body"))
    assert "'name'" in exc.value.hint
    p2 = _write(
        tmp_path, "t,name,x,y,z,w,p,r\n1,tool,1,2,3,0,0,0\n0,tool,1,2,3,0,0,0\n", "order.csv"
    )
    with pytest.raises(RecordingError, match="does not increase"):
        load_recording(p2, ColumnMapping(model="name"))
    with pytest.raises(RecordingError, match="column mapping"):
        load_recording(p2)  # a CSV without a mapping


def test_column_mapping_checks() -> None:
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="needs 'model'"):
        ColumnMapping()
    with pytest.raises(ValidationError, match="needs 'models'"):
        ColumnMapping(layout="wide")
    with pytest.raises(ValidationError, match="qw, qx, qy, qz"):
        ColumnMapping(model="n", orientation="quat")


def test_replay_of_a_csv_export_in_a_recipe_config(tmp_path: Path) -> None:
    rows = ["t,name,x,y,z,w,p,r"] + [f"{k / 29},tool,{100 + k},0,2000,0,0,0" for k in range(6)]
    p = _write(tmp_path, "\n".join(rows) + "\n", "x.csv")
    cfg = CTrackConfig(source="replay", replay={"path": str(p), "columns": {"model": "name"}})
    tr = make_ctrack_tracker(cfg, DeviceContext(clock=SimClock()))
    xs = [tr.read(1.0).pose("tool")[0, 3] for _ in range(6)]
    assert xs == pytest.approx([100, 101, 102, 103, 104, 105])


def test_frame_from_measurement_never_records_nan_as_visible() -> None:
    m = Measurement(1.0, {"tool": np.full((4, 4), math.nan), "cube": np.eye(4)}, received=1.01)
    f = frame_from_measurement(m, models=["tool", "cube", "ref"])
    assert not f.models["tool"].visible and f.models["cube"].visible and not f.models["ref"].visible
