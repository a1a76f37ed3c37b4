"""The calibration wand and a scripted path of a person waving it through the studio.

The wand (the paper's calibration tool) is a small cube on the tip of a thin stick. The
path is what the pipeline's calibration samples: the tip's position every 50 ms for 300
samples, so a path of about 15 s that sweeps the capture volume.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray

# --- the wand -------------------------------------------------------------------------------
WAND_CUBE_EDGE_M = 0.05  # the paper's wand has a small cube at the tip: 5 cm
WAND_STICK_LENGTH_M = 0.5  # the paper's wand is about 50 cm long
WAND_STICK_RADIUS_M = 0.005  # a 1 cm dowel: under one depth pixel (~7 mm) at 2.5 m

# --- the volume it sweeps -------------------------------------------------------------------
# Around the studio centre: |x|, |z| < 1 m, heights 0.3-2.0 m (where a standing person can
# reach, and inside every sensor's field of view in the bundled layouts).
VOLUME_HALF_X_M = 1.0
VOLUME_HALF_Z_M = 1.0
VOLUME_Y_MIN_M = 0.3
VOLUME_Y_MAX_M = 2.0
# Fraction of each half-extent the path's amplitudes add up to (keeps a margin inside).
PATH_FILL = 0.9

# --- how it moves ---------------------------------------------------------------------------
# Speed of the tip follows the two-thirds power law of human hand movement (Lacquaniti,
# Terzuolo and Viviani, Acta Psychologica 54, 1983): speed = gain * curvature^(-1/3), so the
# hand slows in tight turns. The gain gives ~0.6 m/s on average over the path (bend radii
# ~0.3-0.5 m), a relaxed arm sweep.
TIP_SPEED_GAIN = 0.7  # m/s at a curvature of 1 / m
TIP_SPEED_MIN_M_S = 0.15  # floor at near-reversals (a hand never quite stops mid-sweep)
TIP_SPEED_MAX_M_S = 1.0  # cap on the straight stretches
# Shape of the path: per axis one main sinusoid and one smaller overtone (Lissajous-like).
# Frequencies are in cycles per unit of shape time (the speed is imposed afterwards); at the
# speeds above a 15 s sweep runs through about 1-2 main cycles on every axis, so it spans
# the whole volume.
SHAPE_BASE_FREQ_HZ = 0.1
SHAPE_AXIS_RATIO_RANGE = (0.7, 1.4)  # per-axis main frequency / base (incommensurate)
SHAPE_OVERTONE_RATIO_RANGE = (2.1, 3.3)  # overtone frequency / main frequency
SHAPE_OVERTONE_SHARE = 0.25  # overtone amplitude / (main + overtone)
SHAPE_SAMPLES_PER_S = 400  # arclength table resolution, in shape time
# Stick: from the tip toward the hand, leaning down by up to this vertical component, never
# with the hand lower than HAND_MIN_HEIGHT_M; its heading turns slowly (the wrist).
STICK_DOWN_COMPONENT = 0.7
HAND_MIN_HEIGHT_M = 0.15
STICK_HEADING_SWING_RAD = 0.8
STICK_HEADING_FREQ_RANGE_HZ = (0.05, 0.15)
_SMOOTH_MAX_WIDTH = 0.05  # width of the smooth maximum that keeps the hand off the floor


@dataclass(frozen=True, eq=False)
class WandPose:
    """The wand at one instant, in world metres.

    ``tip_in_world``: centre of the tip cube; ``stick_direction``: unit vector from the tip
    along the stick toward the hand (normalised on construction). The cube's edges are
    aligned with the stick and with :meth:`cube_axes`.
    """

    tip_in_world: FloatArray
    stick_direction: FloatArray
    cube_edge_m: float = WAND_CUBE_EDGE_M
    stick_length_m: float = WAND_STICK_LENGTH_M
    stick_radius_m: float = WAND_STICK_RADIUS_M

    def __post_init__(self) -> None:
        tip = np.asarray(self.tip_in_world, dtype=np.float64).reshape(3)
        direction = np.asarray(self.stick_direction, dtype=np.float64).reshape(3)
        norm = float(np.linalg.norm(direction))
        if not (np.isfinite(tip).all() and np.isfinite(norm) and norm > 1e-9):
            raise ValueError(f"wand needs a finite tip and stick direction, got {tip}, {direction}")
        object.__setattr__(self, "tip_in_world", tip)
        object.__setattr__(self, "stick_direction", direction / norm)

    @property
    def hand_in_world(self) -> FloatArray:
        """The far end of the stick (where it is held)."""
        return np.asarray(self.tip_in_world + self.stick_length_m * self.stick_direction)

    def cube_axes(self) -> FloatArray:
        """``(3, 3)`` rotation whose columns are the cube's edge directions (first: the stick)."""
        e1 = self.stick_direction
        helper = np.array([0.0, 1.0, 0.0]) if abs(e1[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        e2 = np.cross(helper, e1)
        e2 /= np.linalg.norm(e2)
        e3 = np.cross(e1, e2)
        return np.stack([e1, e2, e3], axis=1)


@dataclass(frozen=True)
class WandVolume:
    """The box the tip sweeps: ``|x - cx| < half_x``, ``|z - cz| < half_z``, ``y`` in range."""

    centre_xz_m: tuple[float, float] = (0.0, 0.0)
    half_x_m: float = VOLUME_HALF_X_M
    half_z_m: float = VOLUME_HALF_Z_M
    y_min_m: float = VOLUME_Y_MIN_M
    y_max_m: float = VOLUME_Y_MAX_M


DEFAULT_WAND_VOLUME = WandVolume()


@dataclass(frozen=True, eq=False)
class WandPath:
    """A seeded, smooth wand path over ``[0, duration_s]`` (see :func:`scripted_wand_path`).

    The tip follows a fixed Lissajous-like shape; ``table_time_s`` / ``table_shape_s`` map
    true time to the shape's parameter so that the speed obeys the two-thirds power law.
    """

    duration_s: float
    centre: FloatArray  # (3,)
    amplitudes: FloatArray  # (3, 2): per axis, main and overtone
    freqs_hz: FloatArray  # (3, 2)
    phases: FloatArray  # (3, 2)
    heading0: float
    heading_freq_hz: float
    heading_phase: float
    table_time_s: FloatArray
    table_shape_s: FloatArray
    cube_edge_m: float = WAND_CUBE_EDGE_M
    stick_length_m: float = WAND_STICK_LENGTH_M
    stick_radius_m: float = WAND_STICK_RADIUS_M

    def _clamp(self, times_s: npt.ArrayLike) -> FloatArray:
        """Times clamped to ``[0, duration_s]``: before and after the sweep the wand rests."""
        t = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
        return np.asarray(np.clip(t, 0.0, self.duration_s))

    def tip_positions(self, times_s: npt.ArrayLike) -> FloatArray:
        """``(N, 3)`` tip cube centres in world metres at the given times (clamped to the path)."""
        s = np.interp(self._clamp(times_s), self.table_time_s, self.table_shape_s)
        return _shape(np.asarray(s), self.centre, self.amplitudes, self.freqs_hz, self.phases)

    def stick_directions(self, times_s: npt.ArrayLike) -> FloatArray:
        """``(N, 3)`` unit vectors from the tip toward the hand."""
        t = self._clamp(times_s)
        tip_y = self.tip_positions(t)[:, 1]
        floor_limit = (HAND_MIN_HEIGHT_M - tip_y) / self.stick_length_m
        down = -STICK_DOWN_COMPONENT
        # Smooth maximum of the preferred lean and the limit that keeps the hand up.
        gap = down - floor_limit
        dy = 0.5 * (down + floor_limit + np.sqrt(gap * gap + _SMOOTH_MAX_WIDTH**2))
        dy = np.clip(dy, -1.0, STICK_DOWN_COMPONENT)
        heading = self.heading0 + STICK_HEADING_SWING_RAD * np.sin(
            2.0 * np.pi * self.heading_freq_hz * t + self.heading_phase
        )
        horizontal = np.sqrt(np.maximum(1.0 - dy * dy, 0.0))
        return np.stack([horizontal * np.cos(heading), dy, horizontal * np.sin(heading)], axis=1)

    def pose_at(self, t_s: float) -> WandPose:
        """The wand at one time."""
        return WandPose(
            tip_in_world=self.tip_positions([t_s])[0],
            stick_direction=self.stick_directions([t_s])[0],
            cube_edge_m=self.cube_edge_m,
            stick_length_m=self.stick_length_m,
            stick_radius_m=self.stick_radius_m,
        )


def scripted_wand_path(
    duration_s: float, rng: np.random.Generator, volume: WandVolume = DEFAULT_WAND_VOLUME
) -> WandPath:
    """A seeded, smooth path of the wand sweeping ``volume`` for ``duration_s`` seconds."""
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration must be positive, got {duration_s}")
    half = np.array([volume.half_x_m, 0.5 * (volume.y_max_m - volume.y_min_m), volume.half_z_m])
    if np.any(half <= 0):
        raise ValueError(f"wand volume must have positive extents, got {volume}")
    centre = np.array(
        [volume.centre_xz_m[0], 0.5 * (volume.y_min_m + volume.y_max_m), volume.centre_xz_m[1]]
    )
    total = PATH_FILL * half
    amplitudes = np.stack(
        [(1.0 - SHAPE_OVERTONE_SHARE) * total, SHAPE_OVERTONE_SHARE * total], axis=1
    )
    main = SHAPE_BASE_FREQ_HZ * rng.uniform(*SHAPE_AXIS_RATIO_RANGE, size=3)
    overtone = main * rng.uniform(*SHAPE_OVERTONE_RATIO_RANGE, size=3)
    freqs = np.stack([main, overtone], axis=1)
    phases = rng.uniform(0.0, 2.0 * np.pi, size=(3, 2))
    heading0 = float(rng.uniform(0.0, 2.0 * np.pi))
    heading_freq = float(rng.uniform(*STICK_HEADING_FREQ_RANGE_HZ))
    heading_phase = float(rng.uniform(0.0, 2.0 * np.pi))
    # Time table of the shape (time = integral of path length / speed), long enough.
    span = max(1.0, float(duration_s))
    while True:
        s = np.linspace(0.0, span, int(np.ceil(span * SHAPE_SAMPLES_PER_S)) + 1)
        times = _shape_times(s, amplitudes, freqs, phases)
        if times[-1] >= duration_s:
            break
        span *= 2.0
    return WandPath(
        duration_s=float(duration_s),
        centre=centre,
        amplitudes=amplitudes,
        freqs_hz=freqs,
        phases=phases,
        heading0=heading0,
        heading_freq_hz=heading_freq,
        heading_phase=heading_phase,
        table_time_s=times,
        table_shape_s=s,
    )


def _shape(
    s: FloatArray,
    centre: FloatArray,
    amplitudes: FloatArray,
    freqs: FloatArray,
    phases: FloatArray,
) -> FloatArray:
    """Points ``(N, 3)`` of the path's shape at shape times ``s``."""
    arg = 2.0 * np.pi * freqs[None] * s[:, None, None] + phases[None]
    return np.asarray(centre + np.sum(amplitudes[None] * np.sin(arg), axis=-1))


def _shape_times(
    s: FloatArray, amplitudes: FloatArray, freqs: FloatArray, phases: FloatArray
) -> FloatArray:
    """True time at each shape time ``s`` when the tip moves at the power-law speed."""
    w = 2.0 * np.pi * freqs[None]
    arg = w * s[:, None, None] + phases[None]
    vel = np.sum(amplitudes[None] * w * np.cos(arg), axis=-1)  # d shape / d s, (N, 3)
    acc = np.sum(-amplitudes[None] * w * w * np.sin(arg), axis=-1)
    rate = np.maximum(np.linalg.norm(vel, axis=1), 1e-9)  # metres per unit of s
    curvature = np.linalg.norm(np.cross(vel, acc), axis=1) / rate**3
    with np.errstate(divide="ignore"):
        speed = TIP_SPEED_GAIN * np.power(np.maximum(curvature, 1e-12), -1.0 / 3.0)
    speed = np.clip(speed, TIP_SPEED_MIN_M_S, TIP_SPEED_MAX_M_S)
    dt_ds = rate / speed
    steps = 0.5 * (dt_ds[1:] + dt_ds[:-1]) * np.diff(s)
    return np.concatenate([[0.0], np.cumsum(steps)])
