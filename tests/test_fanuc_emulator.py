"""The fanuc_dpm client against the loopback emulator: motions, DPM stationary
tracking in real time ($INI_OFS consumed and zeroed, ≤ 0.2 mm per ITP, the sync
signal, DPMO-005), clamping, the stale-link and stale-tracker gates, alarms, the
heartbeat and watchdog, reconnection; every fault the emulator injects; bad input
sent to the emulator from a raw socket (rejected with a clear code, never applied).

Every test starts its own emulator on 127.0.0.1 (ephemeral port) and leaves no
thread and no socket behind (checked)."""

from __future__ import annotations

import math
import os
import socket
import threading
import time

import numpy as np
import pytest
from dpc_fanuc import protocol as P
from dpc_fanuc.client import CommandRejected, ControllerAlarm, FanucDpmRobot, LinkError
from dpc_fanuc.config import FanucDpmConfig
from dpc_fanuc.emulator import FanucDpmEmulator, make_standalone

from dpc.clock import RealClock
from dpc.devices import JogTarget, Robot
from dpc.errors import ConfigError, DeviceError
from dpc.records import Correction
from dpc.spatial import invert, pose_from_xyzwpr, xyzwpr_from_pose

pytestmark = pytest.mark.realtime  # wall-clock timing: run serially by scripts/test.sh

FAST_ROBOT = dict(
    kinematic_error_mm=0.0,
    repeatability_mm=0.0,
    settle_s=0.01,
    jog_s=0.02,
    speed_mm_s=5000.0,
    speed_deg_s=900.0,
    joint_speed_deg_s=1500.0,
)
ROBUST = dict(reply_timeout_s=1.0, stale_link_s=2.0, connect_attempts=2, retry_backoff_s=0.05)
"""Client settings that a loaded test machine cannot trip."""
ABOVE = pose_from_xyzwpr([300.0, 300.0, 250.0, 180.0, 0.0, 0.0])


def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.fixture(autouse=True)
def nothing_left_behind():
    threads, fds = set(threading.enumerate()), _fds()
    yield
    deadline = time.monotonic() + 3.0
    while True:
        extra = [t for t in threading.enumerate() if t not in threads and t.is_alive()]
        if (not extra and _fds() <= fds) or time.monotonic() > deadline:
            break
        time.sleep(0.01)
    assert not extra, f"threads left behind: {extra}"
    assert _fds() <= fds, "sockets or files left open"


@pytest.fixture
def emulator():
    emu = make_standalone(seed=1, robot=FAST_ROBOT, idle_timeout_s=30, max_runtime_s=60).start()
    yield emu
    emu.stop()
    assert not emu.running


def make_robot(emu: FanucDpmEmulator, **cfg) -> FanucDpmRobot:
    options = {**ROBUST, **cfg}
    robot = FanucDpmRobot(FanucDpmConfig(port=emu.port, **options), RealClock())
    robot.connect()
    return robot


@pytest.fixture
def robot(emulator):
    r = make_robot(emulator)
    yield r
    r.close()


def tracking(robot: FanucDpmRobot) -> None:
    robot.move_to(ABOVE)
    robot.start_tracking()


def wait_consumed(robot: FanucDpmRobot, timeout_s: float = 3.0) -> float:
    t0 = time.monotonic()
    while True:
        p = robot.pending()
        if p.position_mm == 0.0 and p.orientation_deg == 0.0:
            return time.monotonic() - t0
        assert time.monotonic() - t0 < timeout_s, f"still pending: {p}"
        time.sleep(0.002)


def offsets_received(emu: FanucDpmEmulator, after: float = -math.inf) -> list:
    return [r for r in emu.rx_log if r.type == "OFFSET" and r.t > after]


class Raw:
    """A hand-rolled PC speaking (or not) the protocol."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=3.0)
        self.seq = 0

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def command(self, ctype: P.CommandType, **kw) -> P.Status:
        self.seq += 1
        self.send(P.encode_command(P.Command(ctype, self.seq, **kw)))
        return self.status()

    def status(self) -> P.Status:
        buf = b""
        while len(buf) < P.STATUS_SIZE:
            chunk = self.sock.recv(P.STATUS_SIZE - len(buf))
            assert chunk, "connection closed"
            buf += chunk
        return P.decode_status(buf)

    def closed_by_peer(self) -> bool:
        try:
            return self.sock.recv(1) == b""
        except ConnectionResetError:
            return True

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def raw(emulator):
    opened: list[Raw] = []

    def connect() -> Raw:
        r = Raw(emulator.port)
        opened.append(r)
        return r

    yield connect
    for r in opened:
        r.close()


def rejection(st: P.Status) -> tuple[str | None, int]:
    assert st.has(P.State.REJECTED)
    return st.alarm, st.detail


# --- the Robot protocol, motions ----------------------------------------------------------------


def test_robot_protocol_handshake_and_limits(robot):
    assert isinstance(robot, Robot)
    assert robot.itp_s == pytest.approx(0.008)
    assert robot.limits == P.Limits(10.0, 2.5, 0.2, 0.05, 0.008, P.FEATURE_PATH)
    assert robot.link_ok


def test_move_to_pose_flange_and_tcp(robot, emulator):
    robot.move_to(ABOVE)
    assert np.allclose(xyzwpr_from_pose(robot.pose()), [300, 300, 250, 180, 0, 0], atol=2e-4)
    tcp = robot.tcp()
    assert np.allclose(robot.flange_pose(), robot.pose() @ invert(tcp), atol=2e-4)
    new_tcp = pose_from_xyzwpr([0.5, -0.3, 210.0, 0.0, 0.0, 0.0])
    robot.set_tcp(new_tcp)
    assert np.allclose(robot.tcp(), new_tcp, atol=2e-4)
    before = robot.pose()
    offset = pose_from_xyzwpr([0, 0, 10.0, 0, 0, 0])
    robot.move_tool(offset)
    assert np.allclose(robot.pose(), before @ offset, atol=2e-4)


def test_unreachable_move_is_a_controller_alarm(robot):
    with pytest.raises(ControllerAlarm) as exc:
        robot.move_to(pose_from_xyzwpr([5000.0, 0.0, 0.0, 180.0, 0.0, 0.0]))
    assert exc.value.code == "MOTN-017"
    assert "MOTN-017" in str(exc.value)
    robot.reset()
    robot.move_to(ABOVE)


def test_jog_and_io(robot, emulator):
    robot.jog(
        JogTarget(
            kind="tip_on_point",
            description="touch",
            point_uframe=(200.0, 250.0, 260.0),
            wpr_deg=(180.0, 0.0, 0.0),
        )
    )
    tip = emulator.robot.true_tool2uframe()[:3, 3]
    assert np.allclose(tip, [200.0, 250.0, 260.0], atol=1e-3)
    robot.write_io("DO[3]", True)
    assert robot.io("DO[3]") and not robot.io("DO[1]") and not robot.io("DI[2]")
    robot.write_io("DO[3]", False)
    assert not robot.io("DO[3]")
    with pytest.raises(CommandRejected, match="DPC-014"):
        robot.write_io("DO[1]", True)
    with pytest.raises(DeviceError, match="unknown signal"):
        robot.io("RO[1]")


# --- DPM stationary tracking in real time -------------------------------------------------------------


def test_offsets_flow_through_ini_ofs_at_most_0_2_mm_per_itp(robot, emulator):
    tracking(robot)
    assert robot.io("DO[1]")
    before = robot.pose()
    robot.apply(Correction(2.0, 0.0, 0.0, 0.0, 0.0, 0.25))
    assert robot.pending().position_mm > 0
    took = wait_consumed(robot)
    assert took >= 9 * 0.008  # 2 mm at 0.2 mm per 8 ms ITP: at least 10 ITPs (one may have passed)
    moved = xyzwpr_from_pose(robot.pose()) - xyzwpr_from_pose(before)
    assert np.allclose(moved, [2.0, 0, 0, 0, 0, 0.25], atol=2e-4)
    pieces = [c for _, c in emulator.consumed]
    assert len(pieces) >= 10
    assert max(c.position_mm for c in pieces) <= 0.2 + 1e-9
    assert max(math.sqrt(c.w**2 + c.p**2 + c.r**2) for c in pieces) <= 0.05 + 1e-9
    assert emulator.mailbox_writes == emulator.mailbox_consumed
    assert emulator.ini_ofs is None  # consumed and zeroed
    robot.stop_tracking()
    assert not robot.io("DO[1]")


def test_mailbox_is_never_overwritten(robot, emulator):
    tracking(robot)
    before = robot.pose()
    for _ in range(3):  # faster than the ITP: queued, not overwritten
        robot.apply(Correction(0.1, 0.0, 0.0))
    wait_consumed(robot)
    assert robot.pose()[0, 3] - before[0, 3] == pytest.approx(0.3, abs=2e-4)
    assert emulator.mailbox_writes == emulator.mailbox_consumed == 3


def test_pending_reads_zero_only_when_everything_is_executed(robot, emulator):
    tracking(robot)
    start = robot.pose()
    robot.apply(Correction(0.3, 0.0, 0.0))
    robot.apply(Correction(-0.3, 0.0, 0.0))  # the net offset is zero, the pieces are not
    assert robot.pending().position_mm > 0
    wait_consumed(robot)
    robot.stop_tracking()  # zero meant done: the sync signal is accepted
    assert np.allclose(robot.pose(), start, atol=2e-4)


def test_sync_signal_refused_while_pending_unless_forced(robot, emulator):
    tracking(robot)
    start = robot.pose()
    robot.apply(Correction(0.0, 0.0, 8.0))
    with pytest.raises(CommandRejected, match=r"DPC-012.*pending"):
        robot.stop_tracking()
    assert robot.io("DO[1]")
    time.sleep(0.05)  # a few ITPs
    robot.stop_tracking(force=True)
    assert not robot.io("DO[1]") and robot.pending() == Correction()
    assert 0.0 < robot.pose()[2, 3] - start[2, 3] < 8.0  # the rest was discarded


def test_zero_distance_tracking_move_raises_dpmo_005(emulator):
    robot = make_robot(emulator, track_backoff_mm=0.0)
    try:
        robot.move_to(ABOVE)
        with pytest.raises(ControllerAlarm) as exc:
            robot.start_tracking()
        assert exc.value.code == "DPMO-005"
        assert "zero-distance" in str(exc.value)
        with pytest.raises(ControllerAlarm):  # every command reports it until RESET
            robot.pose()
        robot.reset()
        robot.config = robot.config.model_copy(update={"track_backoff_mm": 1.0})
        robot.start_tracking()
        assert robot.io("DO[1]")
        assert np.allclose(robot.pose(), ABOVE, atol=2e-4)  # back at the tracking point
    finally:
        robot.close()


def test_apply_outside_tracking_is_refused_and_not_sent(robot, emulator):
    with pytest.raises(DeviceError, match="outside stationary tracking"):
        robot.apply(Correction(0.1))
    assert not offsets_received(emulator)


def test_offsets_are_clamped_to_the_configured_limits(robot, emulator):
    tracking(robot)
    robot.apply(Correction(20.0, 0.0, 0.0))
    assert robot.last_offset == pytest.approx(Correction(8.6, 0.0, 0.0))
    robot.apply(Correction(0.0, 0.0, 0.0, 5.0, -1.0, 0.5))
    assert robot.last_offset == pytest.approx(Correction(0.0, 0.0, 0.0, 2.0, -0.4, 0.2))
    assert robot.clamped == 2
    robot.stop_tracking(force=True)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_offset_is_never_sent(robot, emulator, bad):
    tracking(robot)
    with pytest.raises(DeviceError, match="non-finite"):
        robot.apply(Correction(0.1, bad, 0.0))
    assert not offsets_received(emulator)
    assert robot.link_ok and robot.pending() == Correction()


def test_stale_tracker_data_is_never_sent(robot, emulator):
    tracking(robot)
    clock = robot.clock
    with pytest.raises(DeviceError, match="ms old"):
        robot.apply(Correction(0.1), measured_at_s=clock.now() - 1.0)
    with pytest.raises(DeviceError, match="not a number"):
        robot.apply(Correction(0.1), measured_at_s=math.nan)
    assert not offsets_received(emulator)
    robot.apply(Correction(0.1), measured_at_s=clock.now())
    assert len(offsets_received(emulator)) == 1
    robot.apply(Correction(0.1))  # unknown measurement time (outside a job): not gated
    assert len(offsets_received(emulator)) == 2


def test_stale_link_is_never_sent_on(emulator):
    robot = make_robot(emulator, heartbeat_s=5.0, stale_link_s=0.05)
    try:
        tracking(robot)
        time.sleep(0.1)
        with pytest.raises(LinkError, match="link stale"):
            robot.apply(Correction(0.1))
        assert not offsets_received(emulator)
        with pytest.raises(LinkError, match="no reconnection during stationary tracking"):
            robot.apply(Correction(0.1))
    finally:
        robot.close()


# --- link: heartbeat, watchdog, reconnect, handshake ---------------------------------------------------


def test_heartbeat_keeps_an_idle_link_alive(robot, emulator):
    time.sleep(0.7)  # longer than the 500 ms watchdog
    assert robot.link_ok
    assert not any("watchdog" in e for _, e in emulator.events)
    assert sum(1 for _, kind, _ in robot.sent if kind == "HEARTBEAT") >= 5
    robot.pose()


def test_watchdog_closes_a_silent_link_and_discards_offsets(raw, emulator):
    r = raw()
    assert not r.command(P.CommandType.HELLO, arg0=50).has(P.State.REJECTED)
    st = r.status()  # nothing sent for > 50 ms
    assert st.type == P.StatusType.FATAL and rejection(st)[0] == "DPC-015"
    assert r.closed_by_peer()
    assert any("watchdog" in e for _, e in emulator.events)


def test_reconnects_after_an_idle_failure(robot, emulator):
    emulator.inject("drop", on="any", after=1)  # the next command of this connection
    for _ in range(2):
        try:
            robot.pose()
            break
        except LinkError as exc:
            assert "closed the connection" in str(exc)
    robot.pose()
    assert robot.reconnects == 1 and emulator.connections == 2


def test_connect_gives_up_after_the_attempts(emulator):
    port = emulator.port
    emulator.stop()
    robot = FanucDpmRobot(FanucDpmConfig(port=port, **ROBUST), RealClock())
    with pytest.raises(LinkError, match=f"cannot connect to 127.0.0.1:{port} after 2 attempt"):
        robot.connect()
    robot.close()


def test_wrong_version_fails_the_handshake_at_once(emulator):
    emulator.inject("version", on="any", after=1)
    robot = FanucDpmRobot(FanucDpmConfig(port=emulator.port, **ROBUST), RealClock())
    with pytest.raises(LinkError, match="peer speaks protocol version 2, this side speaks 1"):
        robot.connect()
    robot.close()
    assert emulator.connections == 1  # no retry: another attempt cannot fix a version


def test_controller_limits_below_the_clamp_are_a_config_error():
    emu = make_standalone(seed=1, robot=FAST_ROBOT, max_offset_mm=5.0, max_runtime_s=30).start()
    try:
        robot = FanucDpmRobot(FanucDpmConfig(port=emu.port, **ROBUST), RealClock())
        with pytest.raises(ConfigError, match="exceed the controller's limits 5 mm"):
            robot.connect()
        robot.close()
    finally:
        emu.stop()


def test_the_emulator_binds_loopback_only():
    with pytest.raises(ConfigError, match="loopback"):
        make_standalone(seed=1, robot=FAST_ROBOT, host="0.0.0.0")


# --- faults: the client stops at once, with a reason ---------------------------------------------------


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("corrupt", "check word"),
        ("garbage", "bad magic"),
        ("short", "short packet: 48 of 96 bytes"),
        ("oversized", "oversized packet: declares 200 bytes"),
        ("version", "peer speaks protocol version 2"),
        ("seq_gap", "status sequence gap: expected"),
        ("drop", "closed the connection"),
    ],
)
def test_bad_answers_during_tracking_stop_the_client(emulator, kind, message):
    robot = make_robot(emulator, reply_timeout_s=0.3)
    try:
        tracking(robot)
        robot.apply(Correction(0.05))
        emulator.inject(kind, after=1, duration_s=0.5)
        with pytest.raises(LinkError, match=message):
            robot.apply(Correction(0.05))
        fired = emulator.fault_times()[0]
        assert not robot.link_ok
        with pytest.raises(LinkError, match="no reconnection during stationary tracking"):
            robot.apply(Correction(0.05))
        with pytest.raises(LinkError):
            robot.pending()
        time.sleep(0.05)
        later = [r for r in emulator.rx_log if r.t > fired]
        assert not later, f"sent after the fault: {later}"
        assert emulator.connections == 1
    finally:
        robot.close()


def test_stall_is_detected_without_sending_more(emulator):
    robot = make_robot(emulator, reply_timeout_s=0.1)
    try:
        tracking(robot)
        emulator.inject("stall", after=1, duration_s=0.2)
        t0 = time.monotonic()
        with pytest.raises(LinkError, match="no answer to OFFSET within 100 ms"):
            robot.apply(Correction(0.05))
        assert time.monotonic() - t0 < 0.2
        fired = emulator.fault_times()[0]
        time.sleep(0.3)
        assert not [r for r in emulator.rx_log if r.t > fired]
    finally:
        robot.close()


def test_alarm_is_reported_with_its_code(robot, emulator):
    tracking(robot)
    emulator.inject("alarm", after=1, alarm="SRVO-001")
    with pytest.raises(ControllerAlarm, match=r"SRVO-001.*E-stop") as exc:
        robot.apply(Correction(0.1))
    assert exc.value.code == "SRVO-001"
    assert emulator.pending() == Correction()  # the offset was not queued
    with pytest.raises(ControllerAlarm):
        robot.io("DO[1]")
    robot.reset()
    assert not robot.io("DO[1]")  # the alarm ended tracking


# --- bad input to the controller side (raw socket) ---------------------------------------------------


def test_server_rejects_bad_offsets_and_never_applies_them(raw, emulator):
    start_tracking_and_release(emulator)
    before = emulator.robot.pose()
    r = raw()
    assert r.command(P.CommandType.HELLO, arg0=2000).has(P.State.TRACKING)
    assert rejection(r.command(P.CommandType.OFFSET, values=(11.0, 0, 0, 0, 0, 0))) == (
        "DPC-007",
        1,
    )
    assert rejection(r.command(P.CommandType.OFFSET, values=(0, 0, 0, 0, 3.0, 0))) == ("DPC-007", 2)
    assert (
        rejection(r.command(P.CommandType.OFFSET, arg0=1, values=(0.1, 0, 0, 0, 0, 0)))[0]
        == "DPC-010"
    )
    r.seq += 1
    nan = bytearray(
        P.encode_command(P.Command(P.CommandType.OFFSET, r.seq, values=(0.1, 0, 0, 0, 0, 0)))
    )
    nan[28:32] = P.NAN_WORD.to_bytes(4, "big", signed=True)
    r.send(bytes(nan[:-4]) + P.check_word(bytes(nan[:-4])).to_bytes(4, "big"))
    assert rejection(r.status()) == ("DPC-008", 2)
    time.sleep(0.05)
    assert np.allclose(emulator.robot.pose(), before) and emulator.pending() == Correction()
    assert not emulator.consumed
    r.seq += 5  # a sequence gap is fatal
    st = r.command(P.CommandType.HEARTBEAT)
    assert st.type == P.StatusType.FATAL and rejection(st) == ("DPC-006", r.seq - 5)
    assert r.closed_by_peer()


def start_tracking_and_release(emulator: FanucDpmEmulator) -> None:
    """Bring the emulated robot into stationary tracking with a client, then let it go."""
    robot = make_robot(emulator)
    try:
        tracking(robot)
    finally:
        robot.close()


def _framed(data: bytes, **fields: int) -> bytes:
    b = bytearray(data)
    for name, off in (("version", 4), ("type", 6), ("length", 8)):
        if name in fields:
            b[off : off + 2] = fields[name].to_bytes(2, "big")
    return bytes(b[:-4]) + P.check_word(bytes(b[:-4])).to_bytes(4, "big")


HELLO1 = P.encode_command(P.Command(P.CommandType.HELLO, 1, arg0=2000))


@pytest.mark.parametrize(
    ("packet", "code", "detail"),
    [
        (b"GET / HTTP/1.1\r\nHost: robot\r\n\r\n" + bytes(34), "DPC-001", 0),
        (_framed(HELLO1, version=2), "DPC-002", 1),
        (_framed(HELLO1, length=80), "DPC-003", 64),
        (HELLO1[:20] + bytes([HELLO1[20] ^ 4]) + HELLO1[21:], "DPC-004", 0),
        (_framed(HELLO1, type=77), "DPC-005", 0),
        (
            P.encode_command(P.Command(P.CommandType.OFFSET, 1, values=(0.1, 0, 0, 0, 0, 0))),
            "DPC-013",
            0,
        ),
        (HELLO1[:40], "DPC-003", 64),  # short: 40 bytes, then silence
    ],
)
def test_server_rejects_malformed_packets_and_closes(raw, emulator, packet, code, detail):
    r = raw()
    r.send(packet)
    st = r.status()
    assert st.type == P.StatusType.FATAL
    assert rejection(st) == (code, detail)
    assert r.closed_by_peer()
    assert not emulator.consumed and emulator.pending() == Correction()


def test_oversized_packet_is_rejected(raw, emulator):
    r = raw()
    r.send(HELLO1 + b"\xff" * 8)  # 72 bytes: the extra bytes are not a packet
    assert not r.status().has(P.State.REJECTED)
    r.send(bytes(56))
    st = r.status()
    assert st.type == P.StatusType.FATAL and rejection(st)[0] == "DPC-001"


# --- real time -----------------------------------------------------------------------------------


def test_itp_ticks_every_8_ms(emulator):
    time.sleep(0.4)
    stats = emulator.itp_stats()
    # on the 8 ms grid: never faster, and on a loaded machine (other processes on both
    # cores) at most a skipped tick in the median; the jitter figures are the benchmark's
    assert stats["ticks"] >= 15
    assert 7.5 <= stats["period_p50_ms"] <= 16.5
    assert 7.5 <= stats["period_mean_ms"] <= 24.0
    assert stats["overruns"] <= stats["ticks"]


def _lag_at_consumption(emu, arm, x0: float, target_mm: float) -> float | None:
    """How far (mm, x) the arm still is from ``target_mm`` when the emulator's DPM side
    first reports nothing pending; None when this process was not scheduled closely
    enough to see that instant (a gap of more than 10 ms between two looks)."""
    last_busy = time.monotonic()
    deadline = last_busy + 3.0
    while time.monotonic() < deadline:
        busy = emu.pending().position_mm > 0.0
        x = arm.true_tool2uframe()[0, 3] - x0
        now = time.monotonic()
        if not busy:
            return None if now - last_busy > 0.010 else target_mm - x
        last_busy = now
        time.sleep(0.001)
    raise AssertionError("the offset was never consumed")


def test_a_nominal_arm_behind_the_protocol_arrives_after_consumption():
    """With the sim robot's nominal dynamics, the status's pending offset is the ITP
    task's side: zero before the arm is there (dead time + 33 ms lag + ringing).
    Looked at from this process in real time: a look delayed by the machine's load is
    not evidence either way, so the step is repeated until one is seen promptly."""
    emu = make_standalone(
        seed=1,
        robot={
            "kinematic_error_mm": 0.0,
            "repeatability_mm": 0.0,
            "settle_s": 0.01,
            "dynamics": {"preset": "nominal", "backlash_mm": 0.0},
        },
        idle_timeout_s=30,
        max_runtime_s=60,
    ).start()
    robot = make_robot(emu)
    arm = emu.robot.world.robot  # the cell's view: every call under the emulator's lock
    lags: list[float] = []
    try:
        tracking(robot)
        time.sleep(2.5)  # the move's ringing dies down (ζω ≈ 3 s⁻¹: e⁻⁸)
        x0 = arm.true_tool2uframe()[0, 3]
        target = 0.0
        for _ in range(4):
            target += 0.3
            robot.apply(Correction(0.3, 0.0, 0.0))
            lag = _lag_at_consumption(emu, arm, x0, target)
            wait_consumed(robot)
            time.sleep(0.5)  # the arm arrives before the next step
            if lag is not None:
                lags.append(lag)
                break
        time.sleep(1.5)
        arrived = arm.true_tool2uframe()[0, 3] - x0
        robot.stop_tracking()
    finally:
        robot.close()
        emu.stop()
    if not lags:
        pytest.skip("the machine's load never let this process look within 10 ms of consumption")
    assert lags[0] > 0.05  # consumed, not arrived
    assert arrived == pytest.approx(target, abs=0.01)
