"""The udp_tracker over loopback UDP: poses, timestamps, visibility, validation,
ordering, staleness, rate, lifecycle and configuration errors."""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import pytest
from dpc.clock import RealClock, SimClock
from dpc.devices import DeviceContext, Tracker
from dpc.errors import ConfigError, DeviceError, TrackingLost
from dpc.records import Measurement
from pydantic import ValidationError

from conftest import CUBE, TOOL, free_udp_port, pose
from dpc_udp_tracker.config import UdpTrackerConfig
from dpc_udp_tracker.tracker import UdpTracker, make_udp_tracker


def test_poses_and_timestamps(make_tracker) -> None:
    tracker, sender = make_tracker(latency_s=0.004)
    assert isinstance(tracker, Tracker)
    before = tracker.clock.now()
    sender.frame(1)
    m = tracker.read(timeout_s=1.0)
    after = tracker.clock.now()
    assert isinstance(m, Measurement) and not m.stale
    assert set(m.poses) == {"tool", "cube"}
    assert np.max(np.abs(m.pose("tool") - TOOL)) < 1e-3  # printed to 0.001 mm / 1e-6
    assert np.max(np.abs(m.pose("cube") - CUBE)) < 1e-3
    # stamped on the job clock when it arrived; timestamp = received − latency_s
    assert before <= m.received <= after
    assert m.timestamp == pytest.approx(m.received - 0.004)
    assert tracker.visibility() == {"tool": None, "cube": None}
    assert tracker.last_frame.frame == 1


def test_frames_are_stamped_when_they_arrive_not_when_read(make_tracker) -> None:
    tracker, sender = make_tracker()
    sent = tracker.clock.now()
    sender.frame(1)
    time.sleep(0.1)
    reading = tracker.clock.now()
    m = tracker.read(timeout_s=1.0)
    assert m.received - sent < 0.02  # loopback: well under a millisecond, typically
    assert reading - m.received > 0.08


def test_the_manual_example_over_the_wire(make_tracker) -> None:
    from test_dtrack import MANUAL

    tracker, sender = make_tracker(bodies={0: "tool"})
    sender.raw(MANUAL)
    T = tracker.read(timeout_s=1.0).pose("tool")
    assert np.allclose(T[:3, 3], [326.848, -187.216, 109.503])
    assert np.allclose(T[:3, 0], [-0.940508, -0.339238, -0.019025], atol=2e-6)


def test_unconfigured_bodies_are_ignored_with_one_warning(make_tracker, caplog) -> None:
    tracker, sender = make_tracker(bodies={1: "cube"})
    with caplog.at_level(logging.WARNING, logger="dpc.udp_tracker"):
        for fr in (1, 2):
            sender.frame(fr)
            m = tracker.read(timeout_s=1.0)
            assert set(m.poses) == {"cube"}
    assert tracker.stats.ignored_bodies == 2
    assert sum("ignoring DTrack body 0" in r.getMessage() for r in caplog.records) == 1


def test_missing_low_quality_and_invalid_bodies_are_invisible(make_tracker) -> None:
    tracker, sender = make_tracker(bodies={0: "tool", 1: "cube", 2: "ref"}, min_quality=0.5)
    bad = TOOL.copy()
    bad[1, 3] = np.nan
    sender.frame(1, [(0, 1.0, bad), (1, 0.2, CUBE)])
    m = tracker.read(timeout_s=1.0)
    assert m.poses == {}
    why = tracker.visibility()
    assert "NaN" in why["tool"]
    assert "quality 0.2 below min_quality 0.5" in why["cube"]
    assert why["ref"] == "body 2 not tracked (DTrack has 2 calibrated bodies)"
    assert tracker.stats.invalid_bodies == 1
    sender.frame(2, [(0, 1.0, TOOL), (1, 0.9, CUBE)])
    assert set(tracker.read(timeout_s=1.0).poses) == {"tool", "cube"}


def test_a_datagram_without_a_6d_line_says_so(make_tracker) -> None:
    tracker, sender = make_tracker()
    sender.raw(b"fr 1\r\nts 10.0\r\n")
    assert tracker.read(timeout_s=1.0).poses == {}
    assert "select the 6d output" in tracker.visibility()["tool"]


def test_malformed_datagrams_are_counted_and_skipped(make_tracker, caplog) -> None:
    tracker, sender = make_tracker()
    with caplog.at_level(logging.WARNING, logger="dpc.udp_tracker"):
        sender.raw(b"#garbage {")
        sender.raw(b"6d 1 [0 1.000][1 2 3]")
        sender.frame(7)
        m = tracker.read(timeout_s=1.0)
    assert set(m.poses) == {"tool", "cube"} and tracker.last_frame.frame == 7
    assert tracker.stats.malformed == 2 and tracker.stats.datagrams == 3
    assert "1 bodies announced but 2 blocks" in tracker.stats.last_malformed
    assert any("malformed datagram" in r.getMessage() for r in caplog.records)


def test_a_5000_digit_frame_counter_does_not_kill_the_receiver(make_tracker) -> None:
    tracker, sender = make_tracker()
    sender.raw(b"fr " + b"9" * 5000 + b"\r\n6d 0\r\n")
    sender.frame(8)
    m = tracker.read(timeout_s=1.0)
    assert set(m.poses) == {"tool", "cube"} and tracker.last_frame.frame == 8
    assert tracker.stats.malformed == 1 and "5000 digits" in tracker.stats.last_malformed


def test_only_garbage_is_tracking_lost_with_the_reason(make_tracker) -> None:
    tracker, sender = make_tracker()
    sender.raw(b"\x00\xff")
    with pytest.raises(TrackingLost) as info:
        tracker.read(timeout_s=0.3)
    msg = str(info.value)
    assert f"127.0.0.1:{tracker.port}" in msg and "1 malformed" in msg and "not ASCII" in msg


def test_silence_is_tracking_lost_after_the_timeout(make_tracker) -> None:
    tracker, _ = make_tracker()
    t0 = time.monotonic()
    with pytest.raises(TrackingLost, match="nothing received since connecting") as info:
        tracker.read(timeout_s=0.3)
    assert 0.29 <= time.monotonic() - t0 < 1.0
    assert f"127.0.0.1:{tracker.port}" in str(info.value)


def test_a_stream_that_stops_is_tracking_lost(make_tracker) -> None:
    tracker, sender = make_tracker()

    def stream() -> None:
        for fr in range(20):
            sender.frame(fr)
            time.sleep(0.01)

    thread = threading.Thread(target=stream)
    thread.start()
    frames = 0
    with pytest.raises(TrackingLost, match=r"last datagram 0\.\d\d s ago"):
        while True:
            tracker.read(timeout_s=0.25)
            frames += 1
    thread.join()
    assert frames >= 5
    deadline = time.monotonic() + 2.0
    while tracker.stats.frames < 20 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert tracker.stats.frames == 20


def test_the_newest_of_a_burst_is_returned_once(make_tracker) -> None:
    tracker, sender = make_tracker()
    for fr in (1, 2, 3):
        sender.frame(fr, [(0, 1.0, pose(fr, 0, 1000))])
    time.sleep(0.1)
    m = tracker.read(timeout_s=1.0)
    assert tracker.last_frame.frame == 3 and m.pose("tool")[0, 3] == pytest.approx(3.0)
    assert tracker.stats.superseded == 2
    with pytest.raises(TrackingLost):  # never the same frame twice
        tracker.read(timeout_s=0.2)


def test_late_and_restarted_frame_counters(make_tracker) -> None:
    tracker, sender = make_tracker()
    sender.frame(5000)
    tracker.read(timeout_s=1.0)
    sender.frame(4990)  # arrived out of order: dropped
    with pytest.raises(TrackingLost, match="1 out of order"):
        tracker.read(timeout_s=0.2)
    sender.frame(3)  # far behind: DTrack restarted
    tracker.read(timeout_s=1.0)
    assert tracker.last_frame.frame == 3
    assert (tracker.stats.out_of_order, tracker.stats.restarts) == (1, 1)
    sender.frame(6)
    tracker.read(timeout_s=1.0)
    assert tracker.stats.frames_lost == 2


def test_a_datagram_older_than_max_age_is_not_used(make_tracker) -> None:
    tracker, sender = make_tracker(max_age_s=0.05)
    sender.frame(1)
    time.sleep(0.2)
    with pytest.raises(TrackingLost, match="older than max_age_s"):
        tracker.read(timeout_s=0.1)
    assert tracker.stats.late == 1
    sender.frame(2)
    assert tracker.read(timeout_s=1.0).poses


def test_rate_from_dtrack_timestamps_across_midnight(make_tracker) -> None:
    tracker, sender = make_tracker()
    for k in range(30):
        sender.frame(k, ts=(86399.8 + k / 100.0) % 86400.0)  # 100 Hz, midnight at k = 20
        time.sleep(0.002)
    deadline = time.monotonic() + 2.0
    while tracker.stats.frames < 30 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert tracker.stats.rate_hz == pytest.approx(100.0, rel=1e-3)


def test_rate_from_receive_times_without_ts(make_tracker) -> None:
    tracker, sender = make_tracker()
    t0 = time.monotonic()
    for k in range(41):  # 50 Hz on a fixed schedule: one late datagram barely matters
        time.sleep(max(0.0, t0 + k * 0.02 - time.monotonic()))
        sender.frame(k)
    time.sleep(0.05)
    assert tracker.stats.rate_hz == pytest.approx(50.0, rel=0.2)
    assert tracker.stats.parse_us is not None and tracker.stats.parse_us > 0


def test_close_is_idempotent_and_frees_the_port(make_tracker) -> None:
    tracker, _ = make_tracker()
    port = tracker.port
    tracker.close()
    tracker.close()
    again = UdpTracker(UdpTrackerConfig(port=port, bodies={0: "tool"}), RealClock())
    again.connect()
    again.connect()  # a second connect is a no-op
    again.close()
    never = UdpTracker(UdpTrackerConfig(port=port, bodies={0: "tool"}), RealClock())
    never.close()  # closing a tracker never connected


def test_a_busy_port_is_a_device_error(make_tracker) -> None:
    tracker, _ = make_tracker()
    other = UdpTracker(UdpTrackerConfig(port=tracker.port, bodies={0: "tool"}), RealClock())
    with pytest.raises(DeviceError, match=f"cannot receive on 127.0.0.1:{tracker.port}") as info:
        other.connect()
    assert "DTrack's output settings" in info.value.hint


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({}, "bodies"),
        ({"bodies": {}}, "at least 1"),
        ({"bodies": {0: "tool", 1: "tool"}}, "given to bodies 0 and 1"),
        ({"bodies": {-1: "tool"}}, "negative"),
        ({"bodies": {0: " "}}, "empty model name"),
        ({"bodies": {0: "tool"}, "port": 0}, "port 0"),
        ({"bodies": {0: "tool"}, "port": 70000}, "port"),
        ({"bodies": {0: "tool"}, "prot": 5000}, "prot"),
        ({"bodies": {0: "tool"}, "host": "10.1.2.3", "port": 0, "sender": {}}, "loopback"),
        ({"bodies": {0: "tool"}, "sender": {"nosie_mm": [0, 0, 0]}}, "nosie_mm"),
    ],
)
def test_config_errors_name_the_key(config: dict, message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        UdpTrackerConfig(**config)


def test_the_factory_refuses_a_simulated_clock() -> None:
    config = UdpTrackerConfig(port=free_udp_port(), bodies={0: "tool"})
    with pytest.raises(ConfigError, match="clock: real"):
        make_udp_tracker(config, DeviceContext(clock=SimClock()))
    tracker = make_udp_tracker(config, DeviceContext(clock=RealClock()))
    assert type(tracker) is UdpTracker
    tracker.close()


def test_ipv6_loopback(make_tracker) -> None:
    import socket

    if not socket.has_ipv6:
        pytest.skip("no IPv6")
    try:
        tracker, _ = make_tracker(host="::1")
    except DeviceError as exc:
        pytest.skip(f"IPv6 loopback unavailable: {exc}")
    with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
        s.sendto(b"fr 1\r\n6d 0\r\n", ("::1", tracker.port))
        assert tracker.read(timeout_s=1.0).poses == {}
