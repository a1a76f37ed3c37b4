"""Device time to host time for a serial IMU.

The device stamps each sample with its own microsecond counter (``micros()`` on an Arduino:
32 bits, wrapping after 71.6 minutes, running fast or slow by up to a few tenths of a
percent on a ceramic resonator). The host stamps the read that delivered it. Delivery only
ever adds delay (USB polling, the serial chip's latency timer, the OS), so the mapping is
the lower envelope of the (device, host) pairs: per chunk of device time the pair that came
soonest, and a least-squares line through those minima over a sliding window. What stays
unknown is the fastest delivery itself, a millisecond or two on USB; the fusion measures
the remaining offset to the skeleton clock from the motion (``capture.imu.orientation``).
"""

from __future__ import annotations

from collections import deque

import numpy as np

WRAP_US = 1 << 32
# The envelope takes one minimum per CHUNK_US of device time and fits a line through the
# minima of the last WINDOW_US: enough chunks to average the USB frame grid (1 ms), short
# enough to follow a crystal warming up.
CHUNK_US = 500_000
WINDOW_US = 20_000_000
MIN_CHUNKS_FOR_RATE = 4
# A device time that goes back by more than this (and is no wrap) means the board was
# reset: the mapping starts again.
RESET_BACK_US = 1_000_000


class DeviceClock:
    """Streaming map from one device's (wrapping) microseconds to host nanoseconds."""

    def __init__(self, chunk_us: int = CHUNK_US, window_us: int = WINDOW_US) -> None:
        self.chunk_us = chunk_us
        self.window_us = window_us
        self.resets = 0
        self._clear()

    def _clear(self) -> None:
        self._last_raw: int | None = None
        self._wraps = 0
        self._minima: deque[tuple[int, int]] = deque()
        self._chunk_start: int | None = None
        self._chunk_best: tuple[int, int] | None = None
        self._offset_ns = 0.0  # host_ns - device_ns at device_ref
        self._device_ref = 0
        self._rate = 1.0

    def unwrap(self, device_time_us: int) -> int:
        """The device time extended past its 32-bit wrap (a reset starts a new mapping)."""
        raw = int(device_time_us)
        if self._last_raw is not None:
            back = self._last_raw - raw
            if back > WRAP_US // 2:
                self._wraps += 1
            elif back > RESET_BACK_US:
                self.resets += 1
                self._clear()
        self._last_raw = raw
        return raw + self._wraps * WRAP_US

    def add(self, device_us: int, host_ns: int) -> None:
        """One (unwrapped device time, host receive time) pair."""
        pair = (int(device_us), int(host_ns))
        if self._chunk_start is None:
            self._chunk_start = pair[0]
        if self._chunk_best is None or _lag(pair) < _lag(self._chunk_best):
            self._chunk_best = pair
        if not self._minima:
            self._fit_to(self._chunk_best)
        if pair[0] - self._chunk_start >= self.chunk_us:
            self._minima.append(self._chunk_best)
            while self._minima and pair[0] - self._minima[0][0] > self.window_us:
                self._minima.popleft()
            self._chunk_start, self._chunk_best = pair[0], None
            self._refit()

    def _fit_to(self, best: tuple[int, int]) -> None:
        # Until the drift can be fitted: the soonest delivery so far, at rate 1.
        self._device_ref = best[0]
        self._offset_ns = float(best[1] - best[0] * 1000)
        self._rate = 1.0

    def _refit(self) -> None:
        if len(self._minima) < MIN_CHUNKS_FOR_RATE:
            self._fit_to(min(self._minima, key=_lag))
            return
        d = np.array([m[0] for m in self._minima], dtype=np.float64)
        h = np.array([m[1] for m in self._minima], dtype=np.float64)
        ref = d[-1]
        x = (d - ref) * 1e3  # ns of device time
        y = h - d * 1e3
        slope, intercept = np.polyfit(x, y, 1)
        # The line through the minima still sits above the fastest deliveries by their
        # scatter: move it down onto the lowest of them.
        intercept += float(np.min(y - (intercept + slope * x)))
        self._device_ref, self._offset_ns, self._rate = int(ref), float(intercept), 1.0 + slope

    @property
    def rate(self) -> float:
        """Host seconds per device second (1 + the device's drift)."""
        return self._rate

    def host_time_ns(self, device_us: int) -> int:
        """Host time of an unwrapped device time, by the current mapping."""
        dev_ns = (int(device_us) - self._device_ref) * 1000.0
        return round(self._device_ref * 1000.0 + self._offset_ns + dev_ns * self._rate)


def _lag(pair: tuple[int, int]) -> int:
    return pair[1] - pair[0] * 1000
