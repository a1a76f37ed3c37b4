"""One foot IMU's samples as arrays on the host clock, in SI units."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from capture.arrays import FloatArray
from capture.errors import CaptureError
from capture.imu.driver import TimedSample

GRAVITY_M_S2 = 9.80665
SIDES = ("left", "right")


class ImuSeriesError(CaptureError, ValueError):
    """Samples that cannot form a series (none, or times that go backwards)."""


@dataclass(frozen=True)
class ImuSeries:
    """``time_s`` (N,) host-mapped seconds; ``accel_m_s2`` and ``gyro_rad_s`` (N, 3) in the
    sensor's frame (specific force: at rest the accelerometer reads +g upward)."""

    side: str
    time_s: FloatArray
    accel_m_s2: FloatArray
    gyro_rad_s: FloatArray

    def __post_init__(self) -> None:
        n = self.time_s.shape[0]
        if self.accel_m_s2.shape != (n, 3) or self.gyro_rad_s.shape != (n, 3):
            raise ImuSeriesError(f"{self.side}: arrays do not match {n} sample times")
        if n and np.any(np.diff(self.time_s) <= 0):
            raise ImuSeriesError(f"{self.side}: sample times must increase")

    @property
    def size(self) -> int:
        return int(self.time_s.shape[0])

    def window(self, start_s: float, end_s: float) -> ImuSeries:
        keep = (self.time_s >= start_s) & (self.time_s <= end_s)
        return ImuSeries(self.side, self.time_s[keep], self.accel_m_s2[keep], self.gyro_rad_s[keep])

    @staticmethod
    def from_samples(
        side: str, samples: Sequence[TimedSample], time_offset_ns: int = 0
    ) -> ImuSeries:
        """From the driver's samples (host times minus ``time_offset_ns``); repeated or
        backward host times (a clock remap after a reconnect) are dropped."""
        if not samples:
            raise ImuSeriesError(f"{side}: no samples")
        t = np.array([s.host_time_ns - time_offset_ns for s in samples], dtype=np.float64) / 1e9
        a = np.array([s.sample.accel_g for s in samples], dtype=np.float64) * GRAVITY_M_S2
        g = np.radians(np.array([s.sample.gyro_dps for s in samples], dtype=np.float64))
        keep = np.ones(t.size, dtype=bool)
        keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
        return ImuSeries(side, t[keep], a[keep], g[keep])
