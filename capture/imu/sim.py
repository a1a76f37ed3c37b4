"""A simulated foot IMU: an MPU-6050 on an ankle strap, driven by the true motion of a clip.

What it measures comes from the performer's true joints (``capture.sim.studio.TrueMotion``):

- **Motion.** The clip is a recording (PRECOG's are Kinect v1 skeletons, quantized to 1 cm),
  so its joints jitter by centimetres from frame to frame; differentiated twice that jitter
  would be tens of m/s^2 on a standing foot. The IMU therefore sees the clip low-passed at
  :data:`MOTION_LOWPASS_HZ` (zero-phase Butterworth, the usual cut-off for human movement
  data, Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed., ch. 2).
  The ground truth that errors are measured against stays the clip itself.
- **Mounting.** The strap sits on the front of the shin just above the ankle
  (:data:`NOMINAL_LEVER_M` in the shank frame), turned on the leg by a few degrees. The
  sensor rotates with the shank (knee to ankle); the shank's twist about its own axis, which
  no joint of the clip shows, follows the pelvis's heading as far as the shank stands upright.
  A clip's foot joint is too noisy to give the foot's orientation (a standing PRECOG foot
  "turns" at about 100 degrees per second), which is why the strap is on the shank.
- **Sensor.** Specific force (acceleration minus gravity) and angular rate in the sensor's
  frame, with the MPU-6050's datasheet errors (PS-MPU-6000A-00 rev. 3.4, sections 6.1-6.2),
  each chip drawn within the stated tolerance: zero-g offsets, zero-rate offsets, sensitivity
  and cross-axis errors, noise densities, the zero-rate drift with temperature, full scales;
  the digital low-pass filter's delay.
- **Clock.** The board samples on its own resonator, which runs fast or slow by up to
  :data:`CLOCK_DRIFT_MAX`, stamps ``micros()`` from its power-up, and the samples reach the
  host over USB after a variable latency; now and then a frame is lost or corrupted.

Everything is seeded; nothing here reads the depth sensors or the fusion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.interpolate import CubicSpline
from scipy.signal import butter, filtfilt
from scipy.spatial.transform import Rotation, RotationSpline

from capture.arrays import FloatArray
from capture.geometry import facing_direction
from capture.imu.protocol import (
    DEVICE_TIME_MODULO_US,
    SEQ_MODULO,
    DeviceInfo,
    ImuSample,
    encode_info,
    encode_sample,
)
from capture.skeleton import Joint as J

GRAVITY_M_S2 = 9.80665
UP = np.array([0.0, 1.0, 0.0])
SIDES = ("left", "right")
LEG_JOINTS: dict[str, tuple[J, J, J, J]] = {
    "left": (J.HipLeft, J.KneeLeft, J.AnkleLeft, J.FootLeft),
    "right": (J.HipRight, J.KneeRight, J.AnkleRight, J.FootRight),
}

# --- the motion the IMU sees ---------------------------------------------------------
MOTION_LOWPASS_HZ = 6.0
# --- the MPU-6050 (PS-MPU-6000A-00 rev. 3.4) -------------------------------------------
ACCEL_RANGE_G = 16  # AFS_SEL=3: 2048 LSB/g
GYRO_RANGE_DPS = 2000  # FS_SEL=3: 16.4 LSB/(deg/s)
ACCEL_NOISE_G_RTHZ = 400e-6  # power spectral density at 10 Hz
GYRO_NOISE_DPS_RTHZ = 0.005  # rate noise spectral density at 10 Hz
# DLPF_CFG=2: accelerometer 94 Hz, gyroscope 98 Hz bandwidth, about 3 ms delay (register
# map, register 26). The datasheet's total RMS gyro noise at this setting, 0.05 deg/s, is
# the density times the square root of the bandwidth, as modelled.
ACCEL_BANDWIDTH_HZ = 94.0
GYRO_BANDWIDTH_HZ = 98.0
DLPF_DELAY_S = 0.003
ACCEL_ZERO_G_TOL_G = (0.050, 0.050, 0.080)  # initial calibration tolerance X, Y, Z
GYRO_ZRO_TOL_DPS = 20.0  # initial zero-rate output tolerance
SENSITIVITY_TOL = 0.03  # both: +-3 %
CROSS_AXIS_TOL = 0.02  # both: +-2 %
GYRO_G_SENSITIVITY_DPS_PER_G = 0.1  # linear acceleration sensitivity
# Zero-rate drift: +-20 deg/s over -40..85 C is 0.16 deg/s per C; a strap warming on the skin
# by about half a degree per minute (our assumption) moves it by up to 1.3e-3 deg/s per s.
GYRO_ZRO_DRIFT_DPS_PER_S = 0.16 * 0.5 / 60.0
# --- the strap --------------------------------------------------------------------------
NOMINAL_LEVER_M = (0.04, 0.0, 0.10)  # in the shank frame: forward, left, up from the ankle
LEVER_SIGMA_M = 0.01
MOUNT_TILT_SIGMA_DEG = 3.0
MOUNT_TWIST_SIGMA_DEG = 10.0
# --- the board and the link -------------------------------------------------------------
DEFAULT_RATE_HZ = 200
# A ceramic resonator (Arduino Uno, Nano) holds +-0.5 %; ESP32 crystals do far better.
CLOCK_DRIFT_MAX = 0.005
POWER_ON_S_RANGE = (5.0, 900.0)  # micros() counts from power-up
SAMPLE_JITTER_S = 50e-6  # loop() jitter of the sampling instants
# USB: a full-speed frame every millisecond, then the USB-serial chip's buffering and the OS.
USB_BASE_LATENCY_S = 0.001
USB_EXTRA_LATENCY_MEAN_S = 0.002
USB_HICCUP_PROB = 0.01
USB_HICCUP_S_RANGE = (0.005, 0.020)
FRAME_LOSS_PROB = 0.002  # a UART overrun
FRAME_CORRUPT_PROB = 0.001  # a flipped byte (the CRC catches it)


@dataclass(frozen=True)
class ImuChip:
    """One drawn MPU-6050's errors (device units: g and deg/s)."""

    accel_bias_g: FloatArray  # (3,)
    accel_matrix: FloatArray  # (3, 3): sensitivity and cross-axis
    gyro_bias_dps: FloatArray
    gyro_drift_dps_per_s: FloatArray
    gyro_matrix: FloatArray
    gyro_g_sensitivity: FloatArray  # (3, 3) deg/s per g


@dataclass(frozen=True)
class StrapMount:
    """Where and how the sensor sits on the shank."""

    lever_m: FloatArray  # sensor origin from the ankle joint, shank frame
    misalignment: Rotation  # shank frame -> sensor frame


@dataclass(frozen=True)
class BoardClock:
    drift: float  # device seconds per true second, minus one
    power_on_s: float  # device time at true time zero


@dataclass(frozen=True)
class SimulatedImu:
    side: str
    chip: ImuChip
    mount: StrapMount
    clock: BoardClock
    rate_hz: int = DEFAULT_RATE_HZ

    @property
    def info(self) -> DeviceInfo:
        return DeviceInfo(
            chip="mpu6050",
            rate_hz=self.rate_hz,
            accel_range_g=ACCEL_RANGE_G,
            gyro_range_dps=GYRO_RANGE_DPS,
            name=f"sim-{self.side}",
        )


def _error_matrix(rng: np.random.Generator) -> FloatArray:
    m = np.diag(1.0 + rng.uniform(-SENSITIVITY_TOL, SENSITIVITY_TOL, 3))
    off = ~np.eye(3, dtype=bool)
    m[off] = rng.uniform(-CROSS_AXIS_TOL, CROSS_AXIS_TOL, 6)
    return m


def draw_imu(side: str, rng: np.random.Generator, rate_hz: int = DEFAULT_RATE_HZ) -> SimulatedImu:
    """A chip, a strap and a board clock, each within its stated tolerance."""
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, got {side!r}")
    if (
        isinstance(rate_hz, bool)
        or not isinstance(rate_hz, int | np.integer)
        or not 1 <= rate_hz <= 65535
    ):
        # The info frame carries the rate as 16 bits.
        raise ValueError(f"the sample rate must be an integer of 1 to 65535 Hz, got {rate_hz!r}")
    chip = ImuChip(
        accel_bias_g=rng.uniform(-1.0, 1.0, 3) * np.array(ACCEL_ZERO_G_TOL_G),
        accel_matrix=_error_matrix(rng),
        gyro_bias_dps=rng.uniform(-GYRO_ZRO_TOL_DPS, GYRO_ZRO_TOL_DPS, 3),
        gyro_drift_dps_per_s=rng.uniform(-1.0, 1.0, 3) * GYRO_ZRO_DRIFT_DPS_PER_S,
        gyro_matrix=_error_matrix(rng),
        gyro_g_sensitivity=rng.choice([-1.0, 1.0], (3, 3)) * GYRO_G_SENSITIVITY_DPS_PER_G / 3,
    )
    tilt = rng.normal(0.0, MOUNT_TILT_SIGMA_DEG, 2)
    twist = rng.normal(0.0, MOUNT_TWIST_SIGMA_DEG)
    mount = StrapMount(
        lever_m=np.array(NOMINAL_LEVER_M) + rng.normal(0.0, LEVER_SIGMA_M, 3),
        misalignment=Rotation.from_euler("xyz", [tilt[0], tilt[1], twist], degrees=True),
    )
    clock = BoardClock(
        drift=float(rng.uniform(-CLOCK_DRIFT_MAX, CLOCK_DRIFT_MAX)),
        power_on_s=float(rng.uniform(*POWER_ON_S_RANGE)),
    )
    return SimulatedImu(side, chip, mount, clock, rate_hz)


# ----------------------------------------------------------------------------- motion
def _filled(positions: FloatArray) -> FloatArray:
    """Frames without a body hold the nearest frame that has one (the person is still there)."""
    ok = np.isfinite(positions).all(axis=(1, 2))
    if not ok.any():
        raise ValueError("the motion has no frame with a whole body")
    valid = np.flatnonzero(ok)
    nearest = valid[np.clip(np.searchsorted(valid, np.arange(ok.size)), 0, valid.size - 1)]
    return np.asarray(positions[nearest], dtype=np.float64)


def lowpassed(
    positions: FloatArray, fps: float, cutoff_hz: float = MOTION_LOWPASS_HZ
) -> FloatArray:
    """Zero-phase low-pass of a joint sequence ``(T, 25, 3)`` (missing frames held)."""
    p = _filled(positions)
    if p.shape[0] < 16 or cutoff_hz >= fps / 2:
        return p
    b, a = butter(2, cutoff_hz / (fps / 2))
    return np.asarray(filtfilt(b, a, p, axis=0))


def _min_rotation(a: FloatArray, b: FloatArray) -> Rotation:
    v = np.cross(a, b)
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return Rotation.identity()
    return Rotation.from_rotvec(v / s * np.arctan2(s, float(np.dot(a, b))))


def shank_frames(joints: FloatArray, side: str) -> Rotation:
    """World-from-shank rotations ``(T,)``: z up the shank (ankle to knee), x forward.

    The shank's direction comes from the knee and ankle; its twist starts facing the way the
    body faces and then turns with the body's heading as far as the shank is upright (the
    smallest rotation that follows the shank otherwise).
    """
    _, knee, ankle, _ = LEG_JOINTS[side]
    axis = joints[:, knee] - joints[:, ankle]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    facing = facing_direction(joints)
    facing = np.where(np.isfinite(facing), facing, np.array([0.0, 0.0, 1.0]))
    yaw = np.unwrap(np.arctan2(facing[:, 0], facing[:, 2]))
    forward = facing[0] - np.dot(facing[0], axis[0]) * axis[0]
    forward /= np.linalg.norm(forward)
    frames = [Rotation.from_matrix(np.stack([forward, np.cross(axis[0], forward), axis[0]], 1))]
    for k in range(1, joints.shape[0]):
        turn = Rotation.from_rotvec(axis[k] * (yaw[k] - yaw[k - 1]) * axis[k][1])
        frames.append(turn * _min_rotation(axis[k - 1], axis[k]) * frames[-1])
    return Rotation.concatenate(frames)


@dataclass(frozen=True)
class SensorMotion:
    """The sensor's true pose over time, as splines of true time (seconds)."""

    orientation: RotationSpline  # world-from-sensor
    position: CubicSpline  # (3,) metres
    start_s: float
    end_s: float


def sensor_motion(
    positions: FloatArray, fps: float, start_s: float, imu: SimulatedImu
) -> SensorMotion:
    """The strapped sensor's path for a joint sequence sampled at ``fps`` from ``start_s``."""
    joints = lowpassed(positions, fps)
    times = start_s + np.arange(joints.shape[0]) / fps
    shank = shank_frames(joints, imu.side)
    world_from_sensor = shank * imu.mount.misalignment
    _, _, ankle, _ = LEG_JOINTS[imu.side]
    origin = joints[:, ankle] + shank.apply(imu.mount.lever_m)
    return SensorMotion(
        RotationSpline(times, world_from_sensor),
        CubicSpline(times, origin),
        float(times[0]),
        float(times[-1]),
    )


# ----------------------------------------------------------------------------- sampling
@dataclass(frozen=True)
class ImuRecording:
    """What a simulated IMU sent (in order of sending) and when the host received it."""

    imu: SimulatedImu
    true_time_s: FloatArray  # (N,) the instant each sample measured
    seq: npt.NDArray[np.int64]
    device_time_us: npt.NDArray[np.int64]
    accel_g: FloatArray  # (N, 3) as sent (saturated, not yet quantized)
    gyro_dps: FloatArray
    receive_time_s: FloatArray  # (N,) host receive time (true time plus the link's delay)
    lost: npt.NDArray[np.bool_]  # never arrived
    corrupt: npt.NDArray[np.bool_]  # arrived with a flipped byte

    def samples(self) -> list[ImuSample]:
        a, g = self.accel_g.tolist(), self.gyro_dps.tolist()
        return [
            ImuSample(int(self.seq[i]), int(self.device_time_us[i]), tuple(a[i]), tuple(g[i]))
            for i in range(self.seq.size)
        ]


def measure(motion: SensorMotion, imu: SimulatedImu, rng: np.random.Generator) -> ImuRecording:
    """Sample the sensor over the motion at the board's rate, with every error above."""
    period_true = 1.0 / (imu.rate_hz * (1.0 + imu.clock.drift))
    n = int(np.floor((motion.end_s - motion.start_s - DLPF_DELAY_S) / period_true))
    if n < 2:
        raise ValueError("the motion is too short to sample")
    ticks = motion.start_s + DLPF_DELAY_S + np.arange(n) * period_true
    ticks = ticks + rng.normal(0.0, SAMPLE_JITTER_S, n)
    ticks = np.clip(ticks, motion.start_s + DLPF_DELAY_S, motion.end_s)
    sensed: FloatArray = np.asarray(ticks - DLPF_DELAY_S, dtype=np.float64)  # the filter's delay
    rot = motion.orientation(sensed)
    accel_world = motion.position(sensed, 2)
    specific_g = rot.inv().apply(accel_world + GRAVITY_M_S2 * UP) / GRAVITY_M_S2
    rate_dps = np.degrees(motion.orientation(sensed, 1))
    chip = imu.chip
    accel = specific_g @ chip.accel_matrix.T + chip.accel_bias_g
    accel += rng.normal(0.0, ACCEL_NOISE_G_RTHZ * np.sqrt(ACCEL_BANDWIDTH_HZ), accel.shape)
    bias = chip.gyro_bias_dps + (ticks - ticks[0])[:, None] * chip.gyro_drift_dps_per_s
    gyro = rate_dps @ chip.gyro_matrix.T + bias + specific_g @ chip.gyro_g_sensitivity.T
    gyro += rng.normal(0.0, GYRO_NOISE_DPS_RTHZ * np.sqrt(GYRO_BANDWIDTH_HZ), gyro.shape)
    accel = np.clip(accel, -ACCEL_RANGE_G, ACCEL_RANGE_G)
    gyro = np.clip(gyro, -GYRO_RANGE_DPS, GYRO_RANGE_DPS)
    device_us = np.round((imu.clock.power_on_s + ticks * (1.0 + imu.clock.drift)) * 1e6)
    delay = USB_BASE_LATENCY_S + rng.uniform(0.0, 0.001, n)
    delay += rng.exponential(USB_EXTRA_LATENCY_MEAN_S, n)
    delay += (rng.random(n) < USB_HICCUP_PROB) * rng.uniform(*USB_HICCUP_S_RANGE, n)
    receive = np.maximum.accumulate(ticks + delay)  # one ordered byte stream
    return ImuRecording(
        imu=imu,
        true_time_s=sensed,
        seq=np.arange(n, dtype=np.int64) % SEQ_MODULO,
        device_time_us=device_us.astype(np.int64) % DEVICE_TIME_MODULO_US,
        accel_g=accel,
        gyro_dps=gyro,
        receive_time_s=receive,
        lost=rng.random(n) < FRAME_LOSS_PROB,
        corrupt=rng.random(n) < FRAME_CORRUPT_PROB,
    )


def simulate_foot_imu(
    positions: FloatArray,
    fps: float,
    start_s: float,
    side: str,
    rng: np.random.Generator,
    rate_hz: int = DEFAULT_RATE_HZ,
) -> ImuRecording:
    """Draw a device for one foot and record it over a joint sequence (true motion)."""
    imu = draw_imu(side, rng, rate_hz)
    return measure(sensor_motion(positions, fps, start_s, imu), imu, rng)


# The firmware repeats its info frame this often (a reader that opens the port later, or
# flushes it on opening as pyserial does, learns the full-scale settings within a second).
INFO_EVERY_S = 1.0


def byte_stream(
    recording: ImuRecording, rng: np.random.Generator, with_info: bool = True
) -> list[tuple[float, bytes]]:
    """The frames as they reach the host: (receive time, bytes), lost ones left out and
    corrupted ones with one byte flipped; the device's info frame first and every second."""
    info_frame = encode_info(recording.imu.info)
    out: list[tuple[float, bytes]] = []
    next_info = -np.inf
    for i, sample in enumerate(recording.samples()):
        t = float(recording.receive_time_s[i])
        if with_info and t >= next_info:
            out.append((t, info_frame))
            next_info = t + INFO_EVERY_S
        if recording.lost[i]:
            continue
        frame = bytearray(encode_sample(sample, recording.imu.info))
        if recording.corrupt[i]:
            k = int(rng.integers(2, len(frame)))
            frame[k] ^= 1 << int(rng.integers(0, 8))
        out.append((t, bytes(frame)))
    return out
