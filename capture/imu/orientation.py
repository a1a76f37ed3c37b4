"""The strap's attitude from its gyroscope and accelerometer, and how it sits on the shank.

- :func:`still_start`: the quiet second at the start of a take (the calibration T-pose), from
  which the gyroscope's zero-rate offset and the accelerometer's reading of gravity come.
- :func:`attitude`: world-from-sensor rotations by integrating the gyroscope, with the tilt
  pulled gently toward the accelerometer's gravity whenever it reads about 1 g (a Mahony
  complementary filter). The heading is arbitrary here: no magnetometer.
- :func:`fit_shank_mount`: the three things the IMU cannot know alone, fitted against the
  depth skeleton's shank over the take: the time offset between the IMU clock and the
  skeleton clock (the depth pipeline's latency), the heading of the IMU's world, and the
  shank's axis in the sensor frame (the strap is never on straight).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation, Slerp

from capture.arrays import FloatArray
from capture.errors import CaptureError
from capture.imu.series import GRAVITY_M_S2, ImuSeries

UP = np.array([0.0, 1.0, 0.0])

# The take starts with the performer holding the T-pose; the quietest STILL_WINDOW_S of its
# first STILL_SEARCH_S gives the gyro offset and gravity.
STILL_SEARCH_S = 3.0
STILL_WINDOW_S = 1.0
# Mahony gain (rad/s per unit of tilt error): a time constant of about two seconds, slow
# enough to ride out a kick's accelerations, fast enough to hold the gyro's drift.
TILT_GAIN = 0.5
# The accelerometer counts as gravity only within this share of 1 g.
GRAVITY_BAND = 0.1
# Lags searched between the IMU and the skeleton clock: the skeleton's common clock runs
# behind the capture by the reference sensor's latency (30-90 ms), the IMU's by its USB
# delivery (a few ms).
LAG_SEARCH_S = (-0.05, 0.25)
LAG_STEP_S = 0.005
# Robust scale of the direction residuals (unit vectors): about 10 degrees.
DIRECTION_SCALE = 0.17


class OrientationError(CaptureError, ValueError):
    """The IMU series is too short or never still enough to start from."""


@dataclass(frozen=True)
class StillStart:
    gyro_bias_rad_s: FloatArray
    gravity_in_sensor: FloatArray  # unit vector, the accelerometer's "up" at rest
    gravity_norm_m_s2: float  # what the accelerometer reads for 1 g
    end_s: float


def still_start(series: ImuSeries) -> StillStart:
    """The quietest second at the start of the take (the T-pose hold)."""
    t = series.time_s
    if series.size < 10:
        raise OrientationError(f"{series.side}: only {series.size} samples")
    rate = (series.size - 1) / max(t[-1] - t[0], 1e-9)
    win = max(5, round(STILL_WINDOW_S * rate))
    search = int(np.searchsorted(t, t[0] + STILL_SEARCH_S))
    search = max(min(search, series.size), min(win, series.size))
    g = series.gyro_rad_s[:search]
    a = series.accel_m_s2[:search]
    if search <= win:
        best = 0
        win = search
    else:
        # Rolling variance of the gyro over windows: the stillest window wins.
        c1 = np.cumsum(np.vstack([np.zeros(3), g]), axis=0)
        c2 = np.cumsum(np.vstack([np.zeros(3), g * g]), axis=0)
        s1 = c1[win:] - c1[:-win]
        s2 = c2[win:] - c2[:-win]
        var = (s2 - s1 * s1 / win).sum(axis=1) / win
        best = int(np.argmin(var))
    gw, aw = g[best : best + win], a[best : best + win]
    mean_a = aw.mean(axis=0)
    norm = float(np.linalg.norm(mean_a))
    if not 0.5 * GRAVITY_M_S2 < norm < 1.5 * GRAVITY_M_S2:
        raise OrientationError(
            f"{series.side}: the accelerometer reads {norm:.1f} m/s^2 at rest, not about 1 g; "
            "check the full-scale setting"
        )
    return StillStart(gw.mean(axis=0), mean_a / norm, norm, float(t[best + win - 1]))


def _rodrigues(w: FloatArray, dt: float) -> FloatArray:
    angle = float(np.linalg.norm(w)) * dt
    if angle < 1e-12:
        return np.eye(3)
    k = w / np.linalg.norm(w)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.asarray(np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx))


def initial_attitude(gravity_in_sensor: FloatArray) -> FloatArray:
    """A world-from-sensor rotation that puts the measured gravity up (heading arbitrary:
    the sensor's x axis, made horizontal, faces world +z)."""
    up_s = gravity_in_sensor / np.linalg.norm(gravity_in_sensor)
    helper = np.array([1.0, 0.0, 0.0]) if abs(up_s[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x_s = helper - up_s * float(np.dot(helper, up_s))
    x_s /= np.linalg.norm(x_s)
    y_s = np.cross(up_s, x_s)
    sensor_axes = np.stack([x_s, y_s, up_s], axis=1)  # columns: the frame in sensor coords
    world_axes = np.stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], UP], axis=1)
    return np.asarray(world_axes @ sensor_axes.T)


def attitude(series: ImuSeries, start: StillStart, gain: float = TILT_GAIN) -> FloatArray:
    """World-from-sensor rotations ``(N, 3, 3)`` at the sample times."""
    n = series.size
    out = np.empty((n, 3, 3))
    r = initial_attitude(start.gravity_in_sensor)
    out[0] = r
    g_ref = start.gravity_norm_m_s2
    gyro = series.gyro_rad_s - start.gyro_bias_rad_s
    acc = series.accel_m_s2
    norms = np.linalg.norm(acc, axis=1)
    t = series.time_s
    for k in range(1, n):
        dt = float(t[k] - t[k - 1])
        w = 0.5 * (gyro[k] + gyro[k - 1])
        off = abs(norms[k] - g_ref) / (GRAVITY_BAND * g_ref)
        if off < 1.0:
            measured_up = acc[k] / norms[k]
            predicted_up = r.T @ UP
            w = w + gain * (1.0 - off) * np.cross(measured_up, predicted_up)
        r = r @ _rodrigues(w, dt)
        out[k] = r
    # Re-orthonormalize once at the end (the steps keep it orthonormal to rounding).
    u, _, vt = np.linalg.svd(out)
    return np.asarray(u @ vt)


def rotations_at(
    times_s: FloatArray, series_t: FloatArray, world_from_sensor: FloatArray
) -> FloatArray:
    """Slerp of the attitude to other times (clamped to the series' span)."""
    rot = Rotation.from_matrix(world_from_sensor)
    slerp = Slerp(series_t, rot)
    return np.asarray(slerp(np.clip(times_s, series_t[0], series_t[-1])).as_matrix())


def _yaw(rad: float) -> FloatArray:
    c, s = np.cos(rad), np.sin(rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def yaw_fit(u: FloatArray, d: FloatArray, w: FloatArray) -> float:
    """The heading that best turns directions ``u`` onto ``d`` (weighted, about world y)."""
    sx = float(np.sum(w * (u[:, 0] * d[:, 0] + u[:, 2] * d[:, 2])))
    sz = float(np.sum(w * (u[:, 2] * d[:, 0] - u[:, 0] * d[:, 2])))
    return float(np.arctan2(sz, sx))


@dataclass(frozen=True)
class ShankMount:
    """How the IMU relates to the skeleton's shank (see :func:`fit_shank_mount`)."""

    lag_s: float  # skeleton-clock time minus IMU-clock time of one instant
    yaw_rad: float  # turns the attitude's arbitrary heading onto the skeleton's world
    axis_in_sensor: FloatArray  # unit vector along the shank (ankle to knee) in the sensor frame
    residual_deg: float  # median angle between the IMU's shank and the skeleton's

    def world_from_sensor(self, attitude_at: FloatArray) -> FloatArray:
        """Attitudes ``(N, 3, 3)`` with the fitted heading applied."""
        return np.asarray(np.einsum("ij,njk->nik", _yaw(self.yaw_rad), attitude_at))

    def shank_up(self, attitude_at: FloatArray) -> FloatArray:
        """Unit shank directions (ankle to knee) in the world for attitudes ``(N, 3, 3)``."""
        return np.asarray(self.world_from_sensor(attitude_at) @ self.axis_in_sensor)


def _tangent_basis(a: FloatArray) -> tuple[FloatArray, FloatArray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def lag_cost(
    series_t: FloatArray,
    world_from_sensor: FloatArray,
    axis: FloatArray,
    skeleton_t: FloatArray,
    shank_up: FloatArray,
    lags: FloatArray,
) -> FloatArray:
    """Robust misfit of the shank's tilt (IMU against skeleton) for each candidate lag.

    The tilt (the shank direction's vertical part) needs no heading, so it can be compared
    before anything else is fitted. Costs of several IMUs on one host clock add up.
    """
    ok = np.isfinite(shank_up).all(axis=1)
    t_sk, d = skeleton_t[ok], shank_up[ok]
    u = world_from_sensor @ (axis / np.linalg.norm(axis))
    cost = np.empty(lags.size)
    for i, lag in enumerate(lags):
        y = np.interp(t_sk - lag, series_t, u[:, 1])
        r = (y - d[:, 1]) / DIRECTION_SCALE
        cost[i] = np.sum(np.where(np.abs(r) < 1.0, 0.5 * r * r, np.abs(r) - 0.5))
    return cost


def lag_grid() -> FloatArray:
    return np.arange(LAG_SEARCH_S[0], LAG_SEARCH_S[1] + 1e-9, LAG_STEP_S)


def best_lag(lags: FloatArray, cost: FloatArray) -> float:
    """The grid's minimum, refined by a parabola through its neighbours."""
    best = int(np.argmin(cost))
    lag = float(lags[best])
    if 0 < best < lags.size - 1:
        c0, c1, c2 = cost[best - 1], cost[best], cost[best + 1]
        denom = c0 - 2 * c1 + c2
        if denom > 0:
            lag += 0.5 * float(lags[1] - lags[0]) * (c0 - c2) / denom
    return lag


def fit_shank_mount(
    series_t: FloatArray,
    world_from_sensor: FloatArray,
    skeleton_t: FloatArray,
    shank_up_depth: FloatArray,
    axis_guess: FloatArray,
    lag_s: float | None = None,
) -> ShankMount:
    """Heading and shank axis (and the lag, unless given) that make the IMU's shank follow
    the depth skeleton's.

    ``shank_up_depth`` ``(T, 3)`` are the skeleton's unit knee-minus-ankle directions (NaN
    where unknown). The lag comes first, from the tilt alone (:func:`lag_cost`); heading and
    axis are then a robust least-squares fit at that lag.
    """
    ok = np.isfinite(shank_up_depth).all(axis=1)
    if ok.sum() < 30:
        raise OrientationError("the skeleton shows the shank in fewer than 30 frames")
    t_sk, d = skeleton_t[ok], shank_up_depth[ok]
    axis0 = axis_guess / np.linalg.norm(axis_guess)
    if lag_s is None:
        lags = lag_grid()
        lag_s = best_lag(lags, lag_cost(series_t, world_from_sensor, axis0, t_sk, d, lags))
    lag = float(lag_s)
    rot = rotations_at(t_sk - lag, series_t, world_from_sensor)
    e1, e2 = _tangent_basis(axis0)

    def axis_of(p: FloatArray) -> FloatArray:
        a = axis0 + p[0] * e1 + p[1] * e2
        return np.asarray(a / np.linalg.norm(a))

    def residual(p: FloatArray) -> FloatArray:
        u = _yaw(p[2]) @ (rot @ axis_of(p)).T
        return np.asarray((u.T - d).ravel())

    psi0 = yaw_fit(rot @ axis0, d, np.ones(d.shape[0]))
    fit = least_squares(residual, [0.0, 0.0, psi0], loss="soft_l1", f_scale=DIRECTION_SCALE)
    axis = axis_of(fit.x)
    u = (_yaw(fit.x[2]) @ (rot @ axis).T).T
    angle = np.degrees(np.arccos(np.clip(np.sum(u * d, axis=1), -1.0, 1.0)))
    return ShankMount(lag, float(fit.x[2]), axis, float(np.median(angle)))
