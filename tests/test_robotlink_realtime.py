"""The real-time helpers of the streaming robots (:mod:`dpc_robotlink.realtime`) and the
RSI emulator's reply window: a reply is judged by when it *arrived* (the kernel's stamp),
within one cycle of the datagram's send — not by when the emulator's thread got to read
it. Deadlines here have tens of milliseconds of slack."""

from __future__ import annotations

import gc
import itertools
import socket
import time

import pytest
from dpc_kuka_rsi import protocol as R
from dpc_kuka_rsi.config import RsiEmulatorConfig
from dpc_kuka_rsi.emulator import make_standalone
from dpc_robotlink.realtime import enable_stamps, keep_gc_out_of_the_cycle, recv_stamped

FAST = {"settle_s": 0.02, "jog_s": 0.05}


@pytest.fixture
def pair():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    yield rx, tx
    rx.close()
    tx.close()


def test_a_datagram_carries_its_arrival_not_its_reading_time(pair):
    rx, tx = pair
    assert enable_stamps(rx)  # Linux: granted
    rx.settimeout(1.0)
    for _ in range(40):  # the kernel turns stamping on a moment later (a deferred work item)
        t_sent = time.monotonic()
        tx.sendto(b"x", rx.getsockname())
        time.sleep(0.05)  # read 50 ms after it arrived
        data, addr, arrived = recv_stamped(rx, 64)
        read = time.monotonic()
        if arrived < read - 0.02:
            break
    assert data == b"x" and addr == tx.getsockname()
    assert t_sent - 0.005 <= arrived <= t_sent + 0.03  # the kernel's stamp (slack for load)
    assert read - arrived >= 0.02


def test_without_stamps_the_arrival_is_the_reading_time(pair):
    rx, tx = pair
    tx.sendto(b"y", rx.getsockname())
    time.sleep(0.02)
    rx.settimeout(1.0)
    _, _, arrived = recv_stamped(rx, 64)
    assert time.monotonic() - 0.01 <= arrived <= time.monotonic()


def test_the_collector_is_kept_out_of_the_cycle():
    try:
        keep_gc_out_of_the_cycle()
        assert gc.get_freeze_count() > 1000  # what the process holds at start-up
    finally:
        gc.unfreeze()


@pytest.fixture
def emulator_and_sensor():
    sensor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sensor.bind(("127.0.0.1", 0))
    emu = make_standalone(RsiEmulatorConfig(robot=FAST), sensor_port=sensor.getsockname()[1])
    yield emu, sensor
    emu.stop()
    sensor.close()


def _reply(sensor: socket.socket, emu, ipoc: int) -> None:
    sensor.sendto(R.encode_sen(R.SenReply(ipoc, (0.0,) * 6, "ImFree")), emu.rsi_address)


def _wait_for_stamps(emu, sensor: socket.socket) -> None:
    """Until the kernel stamps the emulator's datagrams at arrival (it turns stamping on
    a moment after a socket asks; before, a stamp is the reading time)."""
    for _ in range(40):
        _reply(sensor, emu, 4)
        time.sleep(0.03)
        emu._udp.settimeout(1.0)
        _, _, arrived = recv_stamped(emu._udp, 4096)
        if arrived < time.monotonic() - 0.02:
            return
    pytest.fail("the kernel never stamped a datagram at arrival")


def test_a_reply_that_arrived_in_time_counts_though_the_emulator_read_it_late(
    emulator_and_sensor,
):
    emu, sensor = emulator_and_sensor
    assert emu.stamped
    _wait_for_stamps(emu, sensor)
    deadline = time.monotonic() + 0.05
    _reply(sensor, emu, 1000)
    time.sleep(0.1)  # the emulator's thread kept from running past the deadline
    reply = emu._await_reply(1000, deadline)
    assert reply is not None and reply.ipoc == 1000


def test_a_reply_that_arrived_after_the_cycle_is_late_even_when_read_at_once(
    emulator_and_sensor,
):
    emu, sensor = emulator_and_sensor
    deadline = time.monotonic()
    time.sleep(0.02)
    _reply(sensor, emu, 1000)
    time.sleep(0.02)
    assert emu._await_reply(1000, deadline) is None
    assert emu.rejected == {"reply after the cycle": 1}


def test_a_wrong_ipoc_echo_is_refused_and_the_right_one_still_taken(emulator_and_sensor):
    emu, sensor = emulator_and_sensor
    deadline = time.monotonic() + 0.5
    _reply(sensor, emu, 996)  # the answer to the last cycle, come late
    _reply(sensor, emu, 1000)
    reply = emu._await_reply(1000, deadline)
    assert reply is not None and reply.ipoc == 1000
    assert emu.rejected == {"wrong IPOC echo": 1}


def test_the_clock_runs_a_tick_reached_late_and_skips_only_a_whole_lost_period():
    """A cycle that runs into the next tick's period (a reply window ends one cycle after
    its send) does not cost that tick; one that outlasts it skips and counts. A 50 ms
    cycle, so that the load of a test run cannot turn one case into the other."""
    emu = make_standalone(RsiEmulatorConfig(robot={**FAST, "itp_s": 0.05}), sensor_port=9)
    ticks: list[float] = []
    waits = iter([0.065, 0.0, 0.16])  # into the next period; none; past two periods

    def one_cycle(deadline: float) -> None:
        ticks.append(deadline - emu.cycle_s)
        wait = next(waits, None)
        if wait is None:
            emu._stop.set()
        elif wait:
            time.sleep(wait)

    emu._one_cycle = one_cycle
    emu.start()
    try:
        assert emu.wait(5.0)
    finally:
        emu.stop()
    steps = [round((b - a) / emu.cycle_s) for a, b in itertools.pairwise(ticks)]
    assert steps[:2] == [1, 1]  # the tick after the long cycle ran, late, not skipped
    assert steps[2] >= 3 and emu.overruns == steps[2] - 1  # the lost periods, counted
    assert max(emu.wake_delays) >= 0.01


def test_a_thread_raised_to_real_time_gets_its_scheduling_back():
    import os
    import threading

    from dpc_robotlink.realtime import raise_thread_realtime

    seen: dict[str, object] = {}

    def worker() -> None:  # a thread of its own: the test runner's keeps its scheduling
        raised = raise_thread_realtime(1)
        seen["during"] = os.sched_getscheduler(0)
        seen["text"] = raised.text
        raised.restore()
        raised.restore()  # once only
        seen["after"] = os.sched_getscheduler(0)

    t = threading.Thread(target=worker)
    t.start()
    t.join(5.0)
    if "no permission" in str(seen["text"]):
        pytest.skip("no permission for SCHED_FIFO here")
    assert seen["text"] == "SCHED_FIFO 1" and seen["during"] == os.SCHED_FIFO
    assert seen["after"] == os.SCHED_OTHER


def test_a_realtime_robot_raises_the_thread_that_connects_and_gives_it_back_on_close():
    import os
    import sys
    import threading

    from dpc_kuka_rsi.client import KukaRsiRobot
    from dpc_kuka_rsi.config import KukaRsiConfig

    from dpc.clock import RealClock

    seen: dict[str, object] = {}

    def job_thread() -> None:
        robot = KukaRsiRobot(
            KukaRsiConfig(realtime=True),
            RealClock(),
            command=("127.0.0.1", 0),
            stream=("127.0.0.1", 0),
            robot_address="127.0.0.1",
        )
        emu = make_standalone(RsiEmulatorConfig(robot=FAST), sensor_port=robot.rsi_address[1])
        emu.start()
        try:
            robot.link.port = emu.command_port
            switch = sys.getswitchinterval()
            robot.connect()
            seen["text"] = robot.caller_scheduling
            seen["during"] = os.sched_getscheduler(0)
            seen["switch"] = sys.getswitchinterval()
            robot.close()
            seen["after"] = os.sched_getscheduler(0)
            seen["switch_after"], seen["switch_before"] = sys.getswitchinterval(), switch
        finally:
            robot.close()
            emu.stop()

    t = threading.Thread(target=job_thread)
    t.start()
    t.join(20.0)
    assert seen["switch"] <= 0.0005 + 1e-12
    assert seen["switch_after"] == seen["switch_before"]
    if "no permission" in str(seen["text"]):
        pytest.skip("no permission for SCHED_FIFO here")
    assert seen["text"] == "SCHED_FIFO 1" and seen["during"] == os.SCHED_FIFO
    assert seen["after"] == os.SCHED_OTHER
