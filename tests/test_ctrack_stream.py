"""The ctrack tracker over TCP (a scripted fake bridge on loopback) and over a
controllable clock: fresh frames, stale data within two frame periods, bad lines,
reconnection, clear errors, per-model visibility, dynamic referencing."""

from __future__ import annotations

import logging
import socket
import time

import numpy as np
import pytest
from dpc_ctrack.config import CTrackConfig
from dpc_ctrack.protocol import Frame, Hello, ModelSample
from dpc_ctrack.recording import Recording, ReplaySource
from dpc_ctrack.stream import HelloError, SlidingMin
from dpc_ctrack.testing import CLOSE, CUBE_XYZWPR, TOOL_XYZWPR, FakeBridge, frame_line, hello_line
from dpc_ctrack.tracker import CTrackTracker, make_ctrack_tracker

from dpc.clock import RealClock, SimClock
from dpc.devices import DeviceContext, GroundTruth, Tracker
from dpc.errors import ConfigError, DeviceError, TrackingLost
from dpc.spatial import invert, pose_from_xyzwpr

pytestmark = pytest.mark.realtime  # wall-clock timing: run serially by scripts/test.sh

PERIOD = 1.0 / 29.0


def tracker_for(port: int, **cfg) -> CTrackTracker:
    cfg.setdefault("connect_timeout_s", 1.0)
    config = CTrackConfig(port=port, **cfg)
    return make_ctrack_tracker(config, DeviceContext(clock=RealClock()))


def stream(n: int, *, t0: float = 0.0, dt: float = PERIOD, start: int = 0) -> list:
    return [(dt if k else 0.0, frame_line(start + k, t0 + k * dt)) for k in range(n)]


def read_fresh(tr: CTrackTracker, n: int, timeout_s: float = 1.0) -> list:
    out = []
    deadline = time.monotonic() + 5.0
    while len(out) < n and time.monotonic() < deadline:
        m = tr.read(timeout_s)
        if not m.stale:
            out.append(m)
    return out


def test_live_stream_gives_poses_rate_and_latency() -> None:
    with FakeBridge([hello_line(rate_hz=25.0), *stream(15, t0=500.0, dt=0.04)]) as bridge:
        tr = tracker_for(bridge.port)
        assert isinstance(tr, Tracker) and not isinstance(tr, GroundTruth)
        tr.connect()
        got = read_fresh(tr, 12)
        tr.close()
    assert len(got) == 12
    m = got[-1]
    assert np.allclose(m.pose("tool"), pose_from_xyzwpr(TOOL_XYZWPR), atol=1e-5)
    assert np.allclose(m.pose("cube"), pose_from_xyzwpr(CUBE_XYZWPR), atol=1e-5)
    assert m.residual_mm["tool"] == pytest.approx(0.01)
    assert tr.rate_hz == 25.0  # from the hello
    assert tr.stats.rate_hz == pytest.approx(25.0, rel=1e-3)  # from the device times
    # offset clock: the device's t (500 s…) is mapped onto the job's clock
    assert m.received is not None and 0.0 <= m.received - m.timestamp < 0.25
    assert tr.latency_s is not None and tr.latency_s < 0.25
    assert tr.visibility() == {"tool": None, "cube": None}
    assert tr.stats.invalid_lines == 0 and tr.stats.connects == 1


def test_stale_detected_within_two_frame_periods_on_loopback() -> None:
    """The bridge goes silent (connection open): the first stale measurement comes
    1.5 periods after the last frame (+ scheduling slack on a busy machine)."""
    with FakeBridge([hello_line(), *stream(8)]) as bridge:
        tr = tracker_for(bridge.port)
        tr.connect()
        last_fresh = None
        delay = None
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            m = tr.read(1.0)
            if not m.stale:
                last_fresh = m
            elif last_fresh is not None and tr.stats.frames >= 8:
                delay = m.received - last_fresh.received
                assert m.poses == {}  # a stale measurement carries no pose
                break
        tr.close()
    assert delay is not None
    assert 1.5 * PERIOD - 1e-3 <= delay <= 2 * PERIOD + 0.15, delay  # slack: a loaded machine


def _replay(frames: list[Frame], clock: SimClock, **cfg) -> CTrackTracker:
    rec = Recording(
        path=__import__("pathlib").Path("scripted"),
        header=Hello("dpc-ctrack/1", 29.0, ["tool"]),
        frames=frames,
    )
    config = CTrackConfig(source="replay", replay={"path": "scripted"}, **cfg)
    return CTrackTracker(config, clock, ReplaySource(rec, clock), shared_clock=True)


def _frames(times: list[float]) -> list[Frame]:
    T = pose_from_xyzwpr(TOOL_XYZWPR)
    return [
        Frame(t, {"tool": ModelSample("tool", True, T, 8, 0.01)}, k) for k, t in enumerate(times)
    ]


@pytest.mark.parametrize("stale_periods", [1.0, 1.5, 2.0])
def test_stale_time_is_exact_with_a_controllable_clock(stale_periods: float) -> None:
    clock = SimClock()
    times = [k * PERIOD for k in range(10)] + [10.0]  # then a 9.7 s silence
    tr = _replay(_frames(times), clock, stale_periods=stale_periods)
    tr.connect()
    fresh = [tr.read(1.0) for _ in range(10)]
    assert all(not m.stale for m in fresh)
    t_last = fresh[-1].received
    m = tr.read(1.0)
    assert m.stale and m.poses == {}
    assert m.received == pytest.approx(t_last + stale_periods * PERIOD, abs=1e-9)
    assert m.received - t_last <= 2 * PERIOD + 1e-9
    # repeated every stale period while silent, then tracking is lost
    m2 = tr.read(1.0)
    assert m2.stale and m2.received == pytest.approx(m.received + stale_periods * PERIOD, abs=1e-9)
    with pytest.raises(TrackingLost, match="no fresh frame"):
        for _ in range(100):
            tr.read(0.5 * stale_periods * PERIOD)
    assert tr.stats.stale_events >= 2


def test_jitter_below_the_stale_time_is_not_stale() -> None:
    clock = SimClock()
    rng = np.random.default_rng(0)
    times = np.cumsum(PERIOD + rng.uniform(-0.01, 0.01, 200))
    tr = _replay(_frames(list(times)), clock)
    tr.connect()
    assert not any(tr.read(1.0).stale for _ in range(200))


def test_malformed_lines_nan_and_unknown_models(caplog) -> None:
    script = [
        hello_line(),
        frame_line(0, 0.00),
        (0.03, "this is not json\n"),
        (
            0.03,
            '{"t": 0.07, "models": [{"name": "tool", "visible": true, "pos": [NaN, 0, 0], "wpr": [0, 0, 0]}]}\n',
        ),
        (
            0.03,
            frame_line(
                2, 0.10, poses={"tool": TOOL_XYZWPR, "cube": CUBE_XYZWPR, "stranger": CUBE_XYZWPR}
            ),
        ),
        (0.03, frame_line(3, 0.05)),  # time goes back: dropped
        (0.03, frame_line(4, 0.14)),
    ]
    caplog.set_level(logging.WARNING, logger="dpc.ctrack")
    with FakeBridge(script) as bridge:
        tr = tracker_for(bridge.port, models=["tool", "cube"])
        tr.connect()
        got = []
        deadline = time.monotonic() + 5.0
        while tr.stats.frames < 4 and time.monotonic() < deadline:
            m = tr.read(1.0)
            if not m.stale:
                got.append((m, tr.visibility()))
        tr.close()
    assert tr.stats.invalid_lines == 1 and "not JSON" in caplog.text
    assert tr.stats.out_of_order == 1
    nan_frames = [(m, v) for m, v in got if not m.visible("tool")]
    assert nan_frames, "the NaN frame must come through with the tool invisible"
    assert "non-finite" in nan_frames[0][1]["tool"]
    assert all(np.all(np.isfinite(p)) for m, _ in got for p in m.poses.values())
    assert all("stranger" not in m.poses for m, _ in got)
    assert tr.stats.ignored_models == 1 and "ignoring model 'stranger'" in caplog.text


def test_reconnects_after_the_bridge_drops_the_connection() -> None:
    script = [
        hello_line(),
        *stream(5, t0=100.0),
        CLOSE,
        hello_line(),
        *stream(10, t0=0.0),
    ]  # device clock restarts
    with FakeBridge(script) as bridge:
        tr = tracker_for(bridge.port, reconnect_interval_s=0.05)
        tr.connect()
        got = read_fresh(tr, 12, timeout_s=2.0)
        tr.close()
    assert len(got) == 12
    assert tr.stats.connects == 2 and tr.stats.disconnects == 1
    assert tr.stats.out_of_order == 0


def test_connection_refused_is_a_clear_device_error() -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    tr = tracker_for(port, connect_timeout_s=0.2)
    with pytest.raises(
        DeviceError, match=f"cannot connect to the C-Track bridge at 127.0.0.1:{port}"
    ) as exc:
        tr.connect()
    assert "dpc emulate ctrack" in exc.value.hint


def test_silent_bridge_ends_in_tracking_lost_with_the_reason() -> None:
    with FakeBridge([hello_line(), frame_line(0, 0.0), "garbage\n"]) as bridge:
        tr = tracker_for(bridge.port)
        tr.connect()
        stale = 0
        with pytest.raises(TrackingLost) as exc:
            for _ in range(100):
                stale += tr.read(0.3).stale
        tr.close()
    assert stale >= 1
    text = str(exc.value)
    assert "no fresh frame from the C-Track bridge" in text and "not JSON" in text


def test_wrong_protocol_version_is_fatal() -> None:
    with FakeBridge(
        ['{"type": "hello", "protocol": "dpc-ctrack/2", "models": []}\n', *stream(3)]
    ) as bridge:
        tr = tracker_for(bridge.port)
        tr.connect()
        with pytest.raises(HelloError, match="unsupported protocol version"):
            for _ in range(50):
                tr.read(0.5)
        tr.close()


def test_frames_that_waited_too_long_are_not_used() -> None:
    """Shared clock: frames exposed a second before they arrive describe the past."""
    clock = RealClock()
    now = clock.now()
    lines = [frame_line(k, now - 1.0 + k * PERIOD) for k in range(5)]
    with FakeBridge([hello_line(), *[(PERIOD, ln) for ln in lines]]) as bridge:
        config = CTrackConfig(port=bridge.port, device_clock="shared", connect_timeout_s=1.0)
        tr = make_ctrack_tracker(config, DeviceContext(clock=clock))
        tr.connect()
        with pytest.raises(TrackingLost, match="before it was read"):
            for _ in range(100):
                assert tr.read(0.5).stale
        tr.close()
    assert tr.stats.late_frames >= 1


def test_seq_gaps_are_counted() -> None:
    with FakeBridge(
        [
            hello_line(),
            frame_line(0, 0.0),
            (PERIOD, frame_line(3, 3 * PERIOD)),
            (PERIOD, frame_line(4, 4 * PERIOD)),
        ]
    ) as bridge:
        tr = tracker_for(bridge.port)
        tr.connect()
        read_fresh(tr, 2)
        deadline = time.monotonic() + 2
        while tr.stats.frames < 3 and time.monotonic() < deadline:
            tr.read(0.5)
        tr.close()
    assert tr.stats.seq_gaps == 2


def test_simulated_clock_is_refused_for_a_live_stream() -> None:
    with pytest.raises(ConfigError, match="runs in real time") as exc:
        make_ctrack_tracker(CTrackConfig(), DeviceContext(clock=SimClock()))
    assert "clock: real" in exc.value.hint


def test_config_checks() -> None:
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="needs 'replay"):
        CTrackConfig(source="replay")
    with pytest.raises(ValidationError, match="loopback"):
        CTrackConfig(host="10.0.0.5", emulator={})
    with pytest.raises(ValidationError, match="port 0"):
        CTrackConfig(port=0)
    with pytest.raises(ValidationError, match="extra"):
        CTrackConfig(prot=5)


# -- dynamic referencing -----------------------------------------------------------------


def test_reference_expresses_poses_relative_to_it() -> None:
    tool2s = pose_from_xyzwpr(TOOL_XYZWPR)
    ref2s = pose_from_xyzwpr((300.0, 90.0, 2000.0, 10.0, -5.0, 30.0))
    frame = Frame(
        1.0,
        {
            "tool": ModelSample("tool", True, tool2s, 8, 0.01),
            "ref": ModelSample("ref", True, ref2s, 6, 0.02),
            "cube": ModelSample("cube", False, problem="2 targets seen, fewer than 3"),
        },
        received=1.01,
        timestamp=1.0,
    )
    tr = CTrackTracker(
        CTrackConfig(reference="ref", models=["tool", "cube", "probe"]), RealClock(), source=None
    )
    m = tr.measurement(frame)
    assert set(m.poses) == {"tool"}
    assert np.allclose(m.pose("tool"), invert(ref2s) @ tool2s, atol=1e-9)
    tr.last_frame = frame
    assert tr.visibility() == {
        "tool": None,
        "cube": "2 targets seen, fewer than 3",
        "probe": "not reported by the bridge",
    }
    # no reference in the frame: nothing is visible (never a pose in the wrong frame)
    frame.models["ref"] = ModelSample("ref", False)
    assert tr.measurement(frame).poses == {}
    assert tr.visibility()["tool"] == "reference 'ref' not visible"


def test_reference_removes_sensor_motion_on_the_emulated_cell() -> None:
    """The sensor drifts 40 mm/s; poses relative to the reference model stay put (§3.3)."""
    from dpc_ctrack.cli import _default_part

    context = DeviceContext(clock=RealClock(), seed=3, part=_default_part())
    cfg = {
        "models": ["cube", "ref"],
        "port": 0,
        "emulator": {
            "reference": {"name": "ref"},
            "sensor_motion": {"drift_mm_s": [40.0, 0.0, 0.0]},
            "dropout_prob": 0.0,
        },
    }
    raw = make_ctrack_tracker(CTrackConfig(**cfg), context)
    context2 = DeviceContext(clock=RealClock(), seed=3, part=_default_part())
    refd = make_ctrack_tracker(CTrackConfig(reference="ref", **cfg), context2)
    try:
        raw.connect()
        refd.connect()
        a_raw, a_ref = read_fresh(raw, 1)[0], read_fresh(refd, 1)[0]
        time.sleep(0.3)
        b_raw, b_ref = read_fresh(raw, 1)[0], read_fresh(refd, 1)[0]
        truth = refd.true_poses()
    finally:
        raw.close()
        refd.close()
    moved_raw = np.linalg.norm(b_raw.pose("cube")[:3, 3] - a_raw.pose("cube")[:3, 3])
    moved_ref = np.linalg.norm(b_ref.pose("cube")[:3, 3] - a_ref.pose("cube")[:3, 3])
    assert moved_raw > 8.0  # ≥ 0.3 s × 40 mm/s, minus scheduling
    assert moved_ref < 0.2  # noise only
    assert "ref" not in b_ref.poses and "cube" in truth
    assert np.linalg.norm(truth["cube"][:3, 3] - b_ref.pose("cube")[:3, 3]) < 0.2


def test_sliding_min() -> None:
    sm = SlidingMin(3)
    assert [sm.add(v) for v in [5, 3, 4, 6, 7, 8, 1]] == [5, 3, 3, 3, 4, 6, 1]


def test_a_short_read_between_frames_ends_at_its_deadline_not_as_lost() -> None:
    """The correction loop waits a few ms between the offsets it streams: the last frame
    10 ms ago is no lost track (a read that short does not judge silence)."""
    with FakeBridge([hello_line(), *stream(2, dt=0.01), (0.5, frame_line(9, 1.0))]) as bridge:
        tr = tracker_for(bridge.port)
        tr.connect()
        assert len(read_fresh(tr, 2)) == 2
        time.sleep(0.012)
        t0 = time.monotonic()
        with pytest.raises(TrackingLost):
            tr.read(0.006)
        assert time.monotonic() - t0 >= 0.006  # waited its time (no upper bound: load)
        tr.close()
