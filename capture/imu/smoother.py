"""A point's path from the IMU's acceleration, anchored by the depth skeleton's positions.

Per axis a three-state Kalman filter, position, velocity and a slowly wandering
acceleration offset (what is left of the accelerometer's bias and of the tilt error after
gravity is taken out), driven by the IMU's world-frame acceleration at its own rate and
corrected by the skeleton's measurements of the point whenever a skeleton frame arrives,
each with its own uncertainty. A Rauch-Tung-Striebel pass backwards then gives every instant
the benefit of the measurements after it too (a take, or a window of one, after the fact);
the forward pass alone is what a live session has at that instant.

The three axes share the model and the measurement uncertainty, so one covariance serves
all three.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capture.arrays import FloatArray

# White-acceleration density (m^2/s^3) for what the IMU's acceleration gets wrong beyond
# the offset: its noise and the gravity leak of the attitude's error during fast turns
# (0.1: a metre per second squared of error over a tenth of a second).
ACCEL_NOISE_Q = 0.1
# Random walk of the acceleration offset ((m/s^2)^2 per s), and its initial spread (the
# MPU-6050's zero-g tolerance of 50-80 mg is 0.5-0.8 m/s^2).
OFFSET_WALK_Q = 0.05
OFFSET_SIGMA0 = 0.5
VELOCITY_SIGMA0 = 1.0


@dataclass(frozen=True)
class Track:
    """Positions ``(M, 3)`` at the measurement times: smoothed and forward-only."""

    smoothed: FloatArray
    filtered: FloatArray


def track_point(
    imu_t: FloatArray,
    accel_world: FloatArray,
    meas_t: FloatArray,
    meas: FloatArray,
    meas_sigma: FloatArray,
    accel_q: float = ACCEL_NOISE_Q,
    offset_q: float = OFFSET_WALK_Q,
    out_t: FloatArray | None = None,
) -> Track:
    """The point's path at ``out_t`` (default ``meas_t``) from acceleration ``(N, 3)``
    (gravity removed) at ``imu_t`` and measurements ``(M, 3)`` (rows with NaN are skipped)
    of sigma ``(M,)`` metres at ``meas_t``."""
    out_t = meas_t if out_t is None else out_t
    if meas_t.size == 0 or out_t.size == 0:
        return Track(np.zeros((out_t.size, 3)), np.zeros((out_t.size, 3)))
    times = np.union1d(np.union1d(imu_t, meas_t), out_t)
    acc = np.stack([np.interp(times, imu_t, accel_world[:, i]) for i in range(3)], axis=1)
    slot = np.searchsorted(times, meas_t)
    meas_at = np.full(times.size, -1, dtype=np.int64)
    meas_at[slot] = np.arange(meas_t.size)
    valid = np.isfinite(meas).all(axis=1) & np.isfinite(meas_sigma)
    first = int(np.flatnonzero(valid)[0]) if valid.any() else -1
    x = np.zeros((3, 3))  # rows: p, v, offset; columns: axes
    if first >= 0:
        x[0] = meas[first]
        p = np.diag([float(meas_sigma[first]) ** 2, VELOCITY_SIGMA0**2, OFFSET_SIGMA0**2])
    else:
        p = np.diag([1e4, VELOCITY_SIGMA0**2, OFFSET_SIGMA0**2])
    n = times.size
    xs = np.empty((n, 3, 3))
    xp = np.empty((n, 3, 3))
    ps = np.empty((n, 3, 3))
    pp = np.empty((n, 3, 3))
    fs = np.empty((n, 3, 3))
    for k in range(n):
        if k:
            dt = float(times[k] - times[k - 1])
            f = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
            b = np.array([0.5 * dt * dt, dt, 0.0])
            q = accel_q * np.array(
                [[dt**3 / 3, dt**2 / 2, 0.0], [dt**2 / 2, dt, 0.0], [0.0, 0.0, 0.0]]
            )
            q[2, 2] = offset_q * dt
            x = f @ x + np.outer(b, acc[k - 1])
            p = f @ p @ f.T + q
        else:
            f = np.eye(3)
        fs[k], xp[k], pp[k] = f, x, p
        m = meas_at[k]
        if m >= 0 and valid[m]:
            s = p[0, 0] + float(meas_sigma[m]) ** 2
            gain = p[:, 0] / s
            x = x + np.outer(gain, meas[m] - x[0])
            p = p - np.outer(gain, p[0])
        xs[k], ps[k] = x, p
    filtered = xs[:, 0, :].copy()
    smooth = xs.copy()
    for k in range(n - 2, -1, -1):
        c = ps[k] @ fs[k + 1].T @ np.linalg.inv(pp[k + 1])
        smooth[k] = xs[k] + c @ (smooth[k + 1] - xp[k + 1])
    at = np.searchsorted(times, out_t)
    return Track(smooth[at, 0, :], filtered[at])
