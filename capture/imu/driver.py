"""The foot-IMU driver on pyserial: one device on one port (a COM port, a tty, a pty or any
``serial_for_url`` URL such as ``loop://``).

It opens the port, configures the device (``MODE BIN``, ``RATE``, ``INFO``, ``START``; a
device that ignores commands and just streams is fine), decodes frames as they come
(:class:`capture.imu.protocol.StreamDecoder` resynchronizes after garbage and partial
frames), counts frames lost from the gaps in the sequence numbers, maps device time to host
time (:class:`capture.imu.clock.DeviceClock`), and when the port goes away (the cable is
pulled) keeps trying to open it again without stopping the session. :meth:`ImuDriver.poll`
does one read (for a caller's own loop); :meth:`ImuDriver.start` runs the same loop on a
thread and :meth:`ImuDriver.drain` hands over what it has read.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import serial

from capture.errors import CaptureError
from capture.imu.clock import DeviceClock
from capture.imu.protocol import (
    SEQ_MODULO,
    DeviceInfo,
    ImuSample,
    StreamDecoder,
    command_bytes,
)

DEFAULT_BAUD = 115200
READ_TIMEOUT_S = 0.02
RECONNECT_S = 0.5
# A forward jump in the sequence number of at most this many frames is frames lost on the
# way; a larger one (or a step back) is the device restarting its count.
MAX_GAP_FRAMES = 2000
# The measured rate is over the receive times of the last this many seconds.
RATE_WINDOW_S = 2.0
# Samples kept for :meth:`ImuDriver.drain` when nobody drains (a minute at 200 Hz).
MAX_QUEUED = 12_000


class SerialPort(Protocol):
    """What the driver needs of a pyserial port."""

    @property
    def in_waiting(self) -> int: ...

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes, /) -> int | None: ...

    def close(self) -> None: ...


Opener = Callable[..., Any]


class ImuDriverError(CaptureError, RuntimeError):
    """The port cannot be used at all (a bad URL); a device that is unplugged is no error."""


@dataclass(frozen=True)
class TimedSample:
    """A sample with its device time unwrapped and mapped to the host clock."""

    sample: ImuSample
    device_us: int
    host_time_ns: int
    receive_ns: int


@dataclass
class DriverStats:
    url: str
    connected: bool = False
    frames: int = 0
    dropped: int = 0
    crc_errors: int = 0
    bad_lines: int = 0
    discarded_bytes: int = 0
    reconnects: int = 0
    clock_resets: int = 0
    rate_hz: float = 0.0
    info: DeviceInfo | None = None
    last_error: str = ""
    log: list[str] = field(default_factory=list)


class ImuDriver:
    """One serial foot IMU."""

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = DEFAULT_BAUD,
        rate_hz: int | None = None,
        text_mode: bool = False,
        opener: Opener | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        reconnect_s: float = RECONNECT_S,
        configure: bool = True,
    ) -> None:
        if rate_hz is not None and (isinstance(rate_hz, bool) or not rate_hz >= 1):
            raise ImuDriverError(f"{url}: the sample rate must be 1 Hz or more, got {rate_hz!r}")
        if not baudrate >= 1:
            raise ImuDriverError(f"{url}: the baud rate must be 1 or more, got {baudrate!r}")
        self.url = url
        self.baudrate = baudrate
        self.rate_hz = rate_hz
        self.text_mode = text_mode
        self._opener: Opener = opener or serial.serial_for_url
        self._clock_ns = clock_ns
        self.reconnect_s = reconnect_s
        self.configure = configure
        self._port: SerialPort | None = None
        self._decoder = StreamDecoder()
        self._clock = DeviceClock()
        self._last_seq: int | None = None
        self._last_attempt_ns: int | None = None
        self._receive_times: deque[int] = deque()
        self._queue: deque[TimedSample] = deque(maxlen=MAX_QUEUED)
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._stats = DriverStats(url)
        self._ever_connected = False

    # ----- connection -----
    @property
    def connected(self) -> bool:
        return self._port is not None

    def open(self) -> bool:
        """Open and configure the port; False (and the reason in the stats) if it is absent."""
        self._last_attempt_ns = self._clock_ns()
        try:
            port = self._opener(self.url, baudrate=self.baudrate, timeout=READ_TIMEOUT_S)
        except ValueError as exc:  # a malformed URL: no point retrying
            raise ImuDriverError(f"{self.url}: {exc}") from exc
        except (serial.SerialException, OSError) as exc:
            self._stats.last_error = str(exc)
            return False
        self._port = port
        if self._ever_connected:
            self._stats.reconnects += 1
        self._ever_connected = True
        self._stats.connected = True
        self._stats.last_error = ""
        # A replugged board starts again: its sequence numbers and clock with it.
        self._last_seq = None
        self._clock = DeviceClock()
        if self.configure:
            try:
                for cmd in self._commands():
                    port.write(command_bytes(cmd))
            except (serial.SerialException, OSError) as exc:
                self._lost(exc)
                return False
        return True

    def _commands(self) -> list[str]:
        cmds = ["MODE TEXT" if self.text_mode else "MODE BIN"]
        if self.rate_hz:
            cmds.append(f"RATE {int(self.rate_hz)}")
        return [*cmds, "INFO", "START"]

    def _lost(self, exc: BaseException) -> None:
        self._stats.last_error = str(exc) or type(exc).__name__
        self._close_port()

    def _close_port(self) -> None:
        port, self._port = self._port, None
        self._stats.connected = False
        self._decoder.reset()
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()

    def close(self) -> None:
        self.stop()
        self._close_port()

    # ----- reading -----
    def poll(self) -> list[TimedSample]:
        """One read: the samples it completed (reconnecting first if the port is gone)."""
        if self._port is None:
            now = self._clock_ns()
            due = self._last_attempt_ns is None or (
                now - self._last_attempt_ns >= self.reconnect_s * 1e9
            )
            if not (due and self.open()):
                return []
        port = self._port
        assert port is not None
        try:
            data = port.read(port.in_waiting or 1)
        except (serial.SerialException, OSError) as exc:
            self._lost(exc)
            return []
        if not data:
            return []
        receive_ns = self._clock_ns()
        pending: list[tuple[ImuSample, int]] = []
        for message in self._decoder.feed(data):
            if isinstance(message, ImuSample):
                pending.append((message, self._register(message, receive_ns)))
            elif isinstance(message, DeviceInfo):
                self._stats.info = message
            else:
                self._stats.log = [*self._stats.log[-19:], message.text]
        # Mapped after the whole read is in the clock: in a burst the later samples show how
        # late the earlier ones were delivered.
        out = [TimedSample(m, d, self._clock.host_time_ns(d), receive_ns) for m, d in pending]
        self._sync_decoder_stats()
        if out:
            with self._lock:
                self._queue.extend(out)
        return out

    def _register(self, sample: ImuSample, receive_ns: int) -> int:
        """Count the sample (gaps, rate) and feed the clock; its unwrapped device time."""
        if self._last_seq is not None:
            gap = (sample.seq - self._last_seq - 1) % SEQ_MODULO
            if 0 < gap <= MAX_GAP_FRAMES:
                self._stats.dropped += gap
        self._last_seq = sample.seq
        device_us = self._clock.unwrap(sample.device_time_us)
        self._clock.add(device_us, receive_ns)
        self._stats.frames += 1
        self._stats.clock_resets = self._clock.resets
        with self._lock:
            self._receive_times.append(receive_ns)
            while receive_ns - self._receive_times[0] > RATE_WINDOW_S * 1e9:
                self._receive_times.popleft()
        return device_us

    def _sync_decoder_stats(self) -> None:
        d = self._decoder.stats
        self._stats.crc_errors = d.crc_errors
        self._stats.bad_lines = d.bad_lines
        self._stats.discarded_bytes = d.discarded_bytes

    def stats(self) -> DriverStats:
        """A snapshot of the counters (the rate over the last :data:`RATE_WINDOW_S`)."""
        with self._lock:
            times = list(self._receive_times)
        rate = 0.0
        if len(times) >= 2 and times[-1] > times[0]:
            rate = (len(times) - 1) / ((times[-1] - times[0]) / 1e9)
        return replace(self._stats, rate_hz=rate, log=list(self._stats.log))

    # ----- the background thread -----
    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"imu {self.url}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.poll() and self._port is None:
                self._stop.wait(min(self.reconnect_s, 0.05))

    def stop(self) -> None:
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stop.set()
            thread.join(timeout=2.0)

    def drain(self) -> list[TimedSample]:
        """Every sample read since the last call, oldest first."""
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out
