"""The serial driver on real pyserial ports: ``loop://`` and a pty, with an unplug."""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
import serial

from capture.imu.clock import WRAP_US, DeviceClock
from capture.imu.driver import ImuDriver, TimedSample
from capture.imu.protocol import DeviceInfo, ImuSample, encode_info, encode_sample

INFO = DeviceInfo(rate_hz=200, name="test")


def frames(first: int, count: int, t0_us: int = 5_000_000) -> bytes:
    return b"".join(
        encode_sample(ImuSample(i, t0_us + 5000 * i, (0.0, 0.0, 1.0), (0.5 * i, 0.0, -1.0)), INFO)
        for i in range(first, first + count)
    )


def poll_until(
    driver: ImuDriver, want: int, timeout_s: float = 3.0, out: list[TimedSample] | None = None
) -> list[TimedSample]:
    got = [] if out is None else out
    end = time.monotonic() + timeout_s
    while len(got) < want and time.monotonic() < end:
        got += driver.poll()
    return got


def wait_for(cond: Callable[[], bool], timeout_s: float = 3.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


class LoopCable:
    """``loop://`` ports behind a cable that can be pulled: while pulled, opening fails and
    the open port's reads fail, as pyserial reports a vanished USB device."""

    def __init__(self) -> None:
        self.plugged = True
        self.port: Any = None
        self.opens = 0

    def open(self, url: str, **kwargs: Any) -> Any:
        if not self.plugged:
            raise serial.SerialException(f"could not open port {url}: no such device")
        self.opens += 1
        cable = self
        inner = serial.serial_for_url("loop://", timeout=kwargs.get("timeout", 0.02))

        class Port:
            @property
            def in_waiting(self) -> int:
                return int(inner.in_waiting)

            def read(self, size: int = 1) -> bytes:
                if not cable.plugged:
                    raise serial.SerialException("device disconnected")
                return bytes(inner.read(size))

            def write(self, data: bytes) -> int | None:
                return inner.write(data)  # type: ignore[no-any-return]

            def close(self) -> None:
                inner.close()

        self.port = Port()
        self.inner = inner
        return self.port


def test_loop_good_frames_and_commands() -> None:
    cable = LoopCable()
    driver = ImuDriver("loop://", opener=cable.open, rate_hz=100)
    assert driver.open()
    cable.inner.write(encode_info(INFO) + frames(0, 8))
    got = poll_until(driver, 8)
    assert [s.sample.seq for s in got] == list(range(8))
    stats = driver.stats()
    assert stats.dropped == 0 and stats.crc_errors == 0 and stats.info == INFO
    # The configuration went out on the port (a loop echoes it back as log lines).
    assert {"MODE BIN", "RATE 100", "INFO", "START"} <= set(stats.log)
    # Device time maps onto the host clock: 5 ms apart on the device, 5 ms apart on the host.
    assert got[1].host_time_ns - got[0].host_time_ns == pytest.approx(5e6, abs=1e3)


def test_loop_corrupted_bytes_count_as_dropped() -> None:
    cable = LoopCable()
    driver = ImuDriver("loop://", opener=cable.open, configure=False)
    assert driver.open()
    stream = bytearray(frames(0, 6))
    frame_len = len(stream) // 6
    stream[2 * frame_len + 8] ^= 0x10  # frame 2 damaged
    cable.inner.write(b"\x00\x13" + bytes(stream))
    got = poll_until(driver, 5)
    assert [s.sample.seq for s in got] == [0, 1, 3, 4, 5]
    stats = driver.stats()
    assert stats.crc_errors == 1 and stats.dropped == 1 and stats.discarded_bytes > 2


def test_loop_partial_frame_at_the_end() -> None:
    cable = LoopCable()
    driver = ImuDriver("loop://", opener=cable.open, configure=False)
    assert driver.open()
    stream = frames(0, 3)
    cable.inner.write(stream[:-7])  # the last frame is cut short
    got = poll_until(driver, 2)
    time.sleep(0.05)
    got += driver.poll()
    assert [s.sample.seq for s in got] == [0, 1]
    cable.inner.write(stream[-7:])
    assert [s.sample.seq for s in poll_until(driver, 1)] == [2]


def test_loop_unplug_and_replug_keeps_the_session() -> None:
    cable = LoopCable()
    driver = ImuDriver("loop://", opener=cable.open, configure=False, reconnect_s=0.05)
    driver.start()
    try:
        assert wait_for(lambda: cable.port is not None)
        cable.inner.write(frames(0, 5))
        assert wait_for(lambda: driver.stats().frames == 5)
        cable.plugged = False
        assert wait_for(lambda: not driver.stats().connected)
        time.sleep(0.15)  # it keeps trying while the cable is out
        cable.plugged = True
        assert wait_for(lambda: driver.stats().connected and cable.opens == 2)
        # The board restarted: its count starts again at 0, which is no gap.
        cable.inner.write(frames(0, 4, t0_us=100_000))
        assert wait_for(lambda: driver.stats().frames == 9)
    finally:
        driver.close()
    stats = driver.stats()
    assert stats.reconnects == 1 and stats.dropped == 0
    assert [s.sample.seq for s in driver.drain()] == [0, 1, 2, 3, 4, 0, 1, 2, 3]


needs_pty = pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals are POSIX")


@needs_pty
def test_pty_frames_commands_and_gaps() -> None:
    from capture.imu.pty import PtyDevice

    with PtyDevice() as device:
        driver = ImuDriver(str(device.path), rate_hz=200)
        assert driver.open()
        stream = frames(0, 4) + frames(7, 3)  # frames 4-6 lost on the way
        device.write(b"#hello\n" + stream[:-5])
        got = poll_until(driver, 6)
        device.write(stream[-5:])
        got = poll_until(driver, 7, out=got)
        assert [s.sample.seq for s in got] == [0, 1, 2, 3, 7, 8, 9]
        stats = driver.stats()
        assert stats.dropped == 3 and "#hello" in stats.log
        assert device.read_commands() == b"MODE BIN\nRATE 200\nINFO\nSTART\n"
        driver.close()


@needs_pty
def test_pty_with_no_reader_drops_frames_instead_of_blocking() -> None:
    from capture.imu.pty import PtyDevice

    device = PtyDevice()
    frame = frames(0, 1)
    sent: list[bool] = []
    # Far more than a pty holds, in a thread: the writes blocked forever before.
    writer = threading.Thread(
        target=lambda: sent.extend(device.write(frame) for _ in range(20_000)), daemon=True
    )
    writer.start()
    writer.join(timeout=10.0)
    if writer.is_alive():  # the device's lock is held for good: leave it, do not close
        pytest.fail("writing with no reader blocked")
    try:
        assert sent[0] and not all(sent)
        # A reader that comes later gets the frames from then on.
        driver = ImuDriver(str(device.path), configure=False)
        assert driver.open()
        end = time.monotonic() + 5.0
        latest = False
        while not latest and time.monotonic() < end:
            device.write(frames(5, 1))
            latest = any(s.sample.seq == 5 for s in driver.poll())
        driver.close()
        assert latest
    finally:
        device.close()


@needs_pty
def test_pty_unplug_and_replug() -> None:
    from capture.imu.pty import PtyDevice

    with PtyDevice() as device:
        driver = ImuDriver(str(device.path), configure=False, reconnect_s=0.05)
        driver.start()
        try:
            assert wait_for(lambda: driver.stats().connected)
            device.write(frames(0, 10))
            assert wait_for(lambda: driver.stats().frames == 10)
            device.unplug()
            assert wait_for(lambda: not driver.stats().connected)
            assert not device.write(frames(10, 5))  # nobody there: lost
            device.replug()
            assert wait_for(lambda: driver.stats().connected)
            device.write(frames(0, 10, t0_us=200_000))
            assert wait_for(lambda: driver.stats().frames == 20)
        finally:
            driver.close()
        stats = driver.stats()
        assert stats.reconnects == 1
        assert "Input/output" in stats.last_error or stats.last_error == ""
        assert len(driver.drain()) == 20


def test_device_clock_drift_wrap_and_reset() -> None:
    clock = DeviceClock()
    drift = 0.004  # a resonator 0.4 % fast
    errors = []
    start_us = WRAP_US - 3_000_000  # wraps three seconds in
    for k in range(200 * 12):
        true_s = k / 200.0
        device_raw = int(start_us + true_s * (1 + drift) * 1e6) % WRAP_US
        latency_ns = 1_000_000 + (k * 7919 % 4000) * 1000  # 1-5 ms, never less than 1 ms
        device_us = clock.unwrap(device_raw)
        clock.add(device_us, round(true_s * 1e9) + latency_ns)
        if true_s > 3.0:
            errors.append(clock.host_time_ns(device_us) - round(true_s * 1e9))
    assert clock.rate == pytest.approx(1 / (1 + drift), rel=2e-4)
    # Mapped onto the soonest delivery (1 ms) within a fraction of a millisecond.
    assert max(errors) < 1.6e6 and min(errors) > 0.4e6
    # A reboot (device time back to zero) starts a new mapping.
    clock.unwrap(1000)
    assert clock.resets == 1
