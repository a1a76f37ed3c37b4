"""The feet and ankles of a take corrected with the foot IMUs (the method: ``docs/imu.md``).

Inputs are what a studio has: the depth-fused skeleton (on the skeleton clock), the
reference model's bone lengths, and each foot IMU's samples (on the host clock). Per IMU:

1. **Attitude** from the gyroscope and accelerometer, started from the quiet T-pose
   (``capture.imu.orientation``).
2. **Mount and lag**: the IMU's shank follows the skeleton's shank once three unknowns are
   fitted over the take: the lag between the clocks, the heading, the strap's axis.
3. **Legs**: each IMU is on a known foot, so where the skeleton's legs disagree with both
   IMUs' shanks in the swapped way, the skeleton's legs are swapped back (a front/back
   confusion that survived the depth fusion).
4. **Track**: the point under the strap follows the IMU's acceleration (gravity removed in
   the fitted world), anchored by three measurements each skeleton frame: the skeleton's
   ankle, the skeleton's foot less its usual offset (step 5), and the skeleton's knee plus
   the IMU's shank direction at the shank's length (the knee is tracked better than the
   ankle during a kick). The fused ankle's and foot's uncertainty is each frame's own: how
   far the sensors that tracked the joint lie from it (:func:`joint_sigma`), which grows by
   itself in a raised or fast leg. A first pass gives the ankle's height, which gives the
   kicks (``capture.imu.kicks``); in the second pass the knee chain counts for less inside
   a kick (the tracker's raised-leg and fast-limb errors, ``capture/sim/tracker.py``), so
   the IMU carries the foot through it.
5. **Foot joint**: the corrected ankle plus the foot's usual offset from it in the body's
   heading frame (measured over the take from the sensors' own skeletons), moved 40 % of
   the way toward the fused foot: the offset cannot follow the foot turning at the ankle,
   the fused foot can but with the tracker's error, and the two errors are about as large
   and largely independent.

Lengths and offsets come from the sensors' own skeletons when they are given
(:class:`SensorSkeletons`): the shank's length as the median of knee-minus-ankle along the
IMU's shank axis (noise across the axis cannot lengthen it), and the clock lag against the
reference sensor (the fused skeleton runs early in fast moves: its filter predicts).

Inside each kick (padded) the ankles and feet of both legs are replaced by the tracks,
blended in and out at the edges; elsewhere the skeleton is left as it is (apart from step 3).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.errors import CaptureError
from capture.fusion.model import ReferenceModel
from capture.geometry import facing_direction
from capture.imu.kicks import Kick, detect_kicks
from capture.imu.orientation import (
    OrientationError,
    ShankMount,
    attitude,
    best_lag,
    fit_shank_mount,
    lag_cost,
    lag_grid,
    rotations_at,
    still_start,
)
from capture.imu.series import GRAVITY_M_S2, SIDES, ImuSeries
from capture.imu.smoother import ACCEL_NOISE_Q, OFFSET_WALK_Q, track_point
from capture.skeleton import MIRROR, TRACKED
from capture.skeleton import Joint as J

UP = np.array([0.0, 1.0, 0.0])
LEGS: dict[str, tuple[J, J, J, J]] = {
    "left": (J.HipLeft, J.KneeLeft, J.AnkleLeft, J.FootLeft),
    "right": (J.HipRight, J.KneeRight, J.AnkleRight, J.FootRight),
}
OTHER = {"left": "right", "right": "left"}
# Where the strap sits on the shank (the fitting instructions in docs/imu.md): 10 cm above
# the ankle joint, 4 cm in front of the bone's axis.
STRAP_UP_M = 0.10
STRAP_FORWARD_M = 0.04
# The body's heading for the foot's offset is smoothed over this long.
HEADING_SMOOTH_S = 0.5
# Without any skeleton foot to measure: a Kinect foot joint sits about this far forward of
# and below the ankle.
FOOT_FORWARD_M = 0.08
FOOT_DROP_M = 0.04
# A fused ankle or foot's uncertainty, when the sensors' own skeletons are at hand, is how
# far the sensors that tracked it lie from it (their median distance), never below this
# floor; one that no sensor tracked (inferred everywhere) counts for this little.
SPREAD_FLOOR_M = 0.03
UNTRACKED_SIGMA_M = 0.30


@dataclass(frozen=True)
class FusionSettings:
    # Measurement sigmas (m) outside kicks: the fused ankle and foot (Kinect ankles and feet
    # are the worst-tracked joints, several cm; used without the sensors' own skeletons,
    # which give each frame its own, see joint_sigma) and knee + IMU shank (knee error
    # plus the reference length's mismatch).
    ankle_sigma_m: float = 0.06
    chain_sigma_m: float = 0.05
    # Inside a kick the tracker's errors grow (raised leg, fast limb): the sigmas times these.
    # The fused foot, the track's third measurement, counts as the fused ankle does.
    kick_ankle_gain: float = 3.0
    kick_chain_gain: float = 1.5
    # The foot joint: the corrected ankle plus the foot's usual offset, moved this share of
    # the way toward the fused foot (the offset misses how the foot turns at the ankle; the
    # fused foot sees it, with the tracker's error).
    foot_blend: float = 0.4
    # The correction starts this long before a kick's onset and ends this long after its end
    # (the wind-up and the landing are tracked badly too), blended in over blend_s.
    kick_pad_s: float = 0.35
    blend_s: float = 0.2
    # Swap the skeleton's legs when the IMUs' shanks fit them swapped by more than this
    # (radians, summed over both legs, averaged over swap_window_s); back below minus it.
    swap_margin_rad: float = 0.35
    swap_window_s: float = 0.5
    smooth: bool = True  # False: forward pass only (what a live session has at each instant)
    fused_lag: bool = True  # place the fused joints at their own apparent lag
    accel_q: float = ACCEL_NOISE_Q  # the track's process noise (capture.imu.smoother)
    offset_q: float = OFFSET_WALK_Q


@dataclass(frozen=True)
class StrapPrior:
    """What an earlier run learned about a strap, for a window without the T-pose in it
    (a live session): the gyro's offset and the accelerometer's 1 g from the session's
    T-pose, the strap's axis on the shank, and the two clock lags (the depth pipeline's
    latency does not change within a session; a short window measures it poorly)."""

    gyro_bias_rad_s: FloatArray
    gravity_norm_m_s2: float
    axis_in_sensor: FloatArray
    lag_s: float
    measure_lag_s: float


@dataclass(frozen=True)
class FootTrack:
    side: str
    mount: ShankMount
    prior: StrapPrior
    ankle: FloatArray  # (T, 3) skeleton clock
    foot: FloatArray
    height_pass1_m: FloatArray  # (T,) ankle height from the first pass (what the kicks come from)
    kicks: tuple[Kick, ...]


@dataclass(frozen=True)
class ImuCorrection:
    joints: FloatArray  # (T, 25, 3)
    active: npt.NDArray[np.bool_]  # frames whose ankles and feet were replaced
    legs_swapped: npt.NDArray[np.bool_]  # frames whose legs were swapped back
    kicks: tuple[Kick, ...]
    tracks: dict[str, FootTrack] = field(default_factory=dict)


class ImuFusionError(CaptureError, ValueError):
    """The IMUs and the skeleton cannot be brought together (no overlap, no still start)."""


def _unit(v: FloatArray) -> FloatArray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True))


def _angle(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


@dataclass(frozen=True)
class _Imu:
    series: ImuSeries
    attitude: FloatArray  # (N, 3, 3) at the IMU's times, arbitrary heading
    gravity_norm: float
    mount: ShankMount
    measure_lag_s: float  # the lag at which the fused skeleton's joints fit the IMU best
    prior: StrapPrior

    def world_from_sensor_at(
        self, skeleton_t: FloatArray, lag_s: float | None = None
    ) -> FloatArray:
        lag = self.mount.lag_s if lag_s is None else lag_s
        att = rotations_at(skeleton_t - lag, self.series.time_s, self.attitude)
        return self.mount.world_from_sensor(att)

    def lever_in_sensor(self) -> FloatArray:
        axis = self.mount.axis_in_sensor
        x = np.array([1.0, 0.0, 0.0]) - axis * axis[0]
        return np.asarray(STRAP_UP_M * axis + STRAP_FORWARD_M * x / np.linalg.norm(x))


def _shank_up(joints: FloatArray, side: str) -> FloatArray:
    _, knee, ankle, _ = LEGS[side]
    return _unit(joints[:, knee] - joints[:, ankle])


def _prepare(
    series: Mapping[str, ImuSeries],
    times_s: FloatArray,
    joints: FloatArray,
    timing_joints: FloatArray,
    priors: Mapping[str, StrapPrior],
) -> dict[str, _Imu]:
    """Attitudes, one lag for all IMUs (one host clock), and each strap's mount."""
    starts = {}
    axes = {}
    for side, s in series.items():
        start = still_start(s)
        prior = priors.get(side)
        if prior is not None:  # the window's quiet second starts the attitude, no more
            start = replace(
                start,
                gyro_bias_rad_s=prior.gyro_bias_rad_s,
                gravity_norm_m_s2=prior.gravity_norm_m_s2,
            )
        starts[side] = start
        axes[side] = start.gravity_in_sensor if prior is None else prior.axis_in_sensor
    attitudes = {side: attitude(s, starts[side]) for side, s in series.items()}
    known = list(priors.values())
    if known:
        lag = float(np.mean([p.lag_s for p in known]))
        measure_lag = float(np.mean([p.measure_lag_s for p in known]))
    else:
        lags = lag_grid()
        cost = np.zeros(lags.size)
        cost_fused = np.zeros(lags.size)
        for side, s in series.items():
            att, axis = attitudes[side], axes[side]
            cost += lag_cost(s.time_s, att, axis, times_s, _shank_up(timing_joints, side), lags)
            cost_fused += lag_cost(s.time_s, att, axis, times_s, _shank_up(joints, side), lags)
        lag = best_lag(lags, cost)
        measure_lag = best_lag(lags, cost_fused)
    out = {}
    for side, s in series.items():
        mount = fit_shank_mount(
            s.time_s,
            attitudes[side],
            times_s,
            _shank_up(joints, side),
            axes[side],
            lag_s=lag,
        )
        start = starts[side]
        prior = StrapPrior(
            start.gyro_bias_rad_s, start.gravity_norm_m_s2, mount.axis_in_sensor, lag, measure_lag
        )
        out[side] = _Imu(s, attitudes[side], start.gravity_norm_m_s2, mount, measure_lag, prior)
    return out


def _smoothed(x: FloatArray, n: int) -> FloatArray:
    if n <= 1:
        return x
    kernel = np.ones(n) / n
    return np.convolve(np.nan_to_num(x), kernel, mode="same")


def legs_swapped(
    times_s: FloatArray,
    joints: FloatArray,
    imu_shank_up: Mapping[str, FloatArray],
    settings: FusionSettings,
) -> npt.NDArray[np.bool_]:
    """Frames where the skeleton's legs fit the IMUs' shanks better swapped (hysteresis)."""
    fused = {s: _unit(joints[:, LEGS[s][1]] - joints[:, LEGS[s][2]]) for s in SIDES}
    same = np.zeros(times_s.size)
    swap = np.zeros(times_s.size)
    for side, up in imu_shank_up.items():
        same += np.nan_to_num(_angle(up, fused[side]))
        swap += np.nan_to_num(_angle(up, fused[OTHER[side]]))
    period = float(np.median(np.diff(times_s))) if times_s.size > 1 else 1.0 / 30
    evidence = _smoothed(same - swap, max(1, round(settings.swap_window_s / period)))
    margin = settings.swap_margin_rad * len(imu_shank_up) / 2
    out = np.zeros(times_s.size, dtype=bool)
    state = False
    for i, e in enumerate(evidence):
        state = e > -margin if state else e > margin
        out[i] = state
    return out


def _swap_legs(joints: FloatArray, swapped: npt.NDArray[np.bool_]) -> FloatArray:
    out = joints.copy()
    left = np.array([int(j) for j in LEGS["left"]])
    right = np.array([int(j) for j in LEGS["right"]])
    out[np.ix_(swapped, left)] = joints[np.ix_(swapped, right)]
    out[np.ix_(swapped, right)] = joints[np.ix_(swapped, left)]
    return out


def _windows(times_s: FloatArray, kicks: list[Kick], pad_s: float) -> npt.NDArray[np.bool_]:
    inside = np.zeros(times_s.size, dtype=bool)
    for k in kicks:
        inside |= (times_s >= k.onset_s - pad_s) & (times_s <= k.end_s + pad_s)
    return inside


def _blend_weights(
    times_s: FloatArray, inside: npt.NDArray[np.bool_], blend_s: float
) -> FloatArray:
    """1 inside the windows, ramping to 0 over ``blend_s`` outside them."""
    if not inside.any():
        return np.zeros(times_s.size)
    t_in = times_s[inside]
    idx = np.clip(np.searchsorted(t_in, times_s), 1, t_in.size - 1) if t_in.size > 1 else None
    if idx is None:
        dist = np.abs(times_s - t_in[0])
    else:
        dist = np.minimum(np.abs(times_s - t_in[idx - 1]), np.abs(times_s - t_in[idx]))
    w = np.clip(1.0 - dist / max(blend_s, 1e-9), 0.0, 1.0)
    w[inside] = 1.0
    return np.asarray(w)


def _heading(joints: FloatArray, times_s: FloatArray) -> FloatArray:
    """Unit horizontal facing ``(T, 3)`` of the skeleton, smoothed over half a second."""
    facing = facing_direction(joints)
    period = float(np.median(np.diff(times_s))) if times_s.size > 1 else 1.0 / 30
    n = max(1, round(HEADING_SMOOTH_S / period))
    sm = np.stack([_smoothed(facing[:, i], n) for i in range(3)], axis=1)
    sm[:, 1] = 0.0
    out = _unit(sm)
    bad = ~np.isfinite(out).all(axis=1)
    out[bad] = np.array([0.0, 0.0, 1.0])
    return out


@dataclass(frozen=True)
class SensorSkeletons:
    """Every sensor's own skeleton in the world, synchronized to the skeleton clock
    (``capture.reconstruct.WorldSequence``): ``joints`` ``(T, S, 25, 3)``, ``tracking``
    ``(T, S, 25)``, the reference sensor first."""

    joints: FloatArray
    tracking: npt.NDArray[np.uint8]

    def tracked(self, joint: int) -> FloatArray:
        """``(T, S, 3)`` positions of a joint where the sensor tracked it, NaN elsewhere."""
        keep = self.tracking[:, :, joint] == TRACKED
        return np.where(keep[..., None], self.joints[:, :, joint], np.nan)


def heading_frames(heading: FloatArray) -> FloatArray:
    """World-from-body rotations ``(T, 3, 3)``: columns lateral-left, up, forward."""
    left = np.cross(UP, heading)
    return np.stack([left, np.broadcast_to(UP, heading.shape), heading], axis=2)


def foot_offset(
    side: str, frames: FloatArray, joints: FloatArray, sensors: SensorSkeletons | None
) -> FloatArray:
    """The foot joint's offset from the ankle ``(T, 3)``: its median over the take in the
    body frames ``(T, 3, 3)`` (world-from-body), from the sensors' tracked joints if given."""
    _, _, ankle, foot = LEGS[side]
    if sensors is not None:
        vec = sensors.tracked(foot) - sensors.tracked(ankle)  # (T, S, 3)
    else:
        vec = (joints[:, foot] - joints[:, ankle])[:, None, :]
    local = np.einsum("tji,tsj->tsi", frames, vec).reshape(-1, 3)
    local = local[np.isfinite(local).all(axis=1)]
    if local.shape[0] < 10:
        median = np.array([0.0, -FOOT_DROP_M, FOOT_FORWARD_M])
    else:
        median = np.median(local, axis=0)
    return np.asarray(frames @ median)


def blended_foot(model: FloatArray, fused: FloatArray, share: float) -> FloatArray:
    """The model foot ``(T, 3)`` moved ``share`` of the way toward the fused foot where
    there is one."""
    have = np.isfinite(fused).all(axis=1)
    out = model.copy()
    out[have] += share * (fused[have] - model[have])
    return out


def sensor_spread(joints: FloatArray, sensors: SensorSkeletons, joint: int) -> FloatArray:
    """Per frame ``(T,)``, the median distance from the fused ``joint`` of the sensors that
    tracked it; NaN where none did. A sensor that sees the body from behind reports left
    and right swapped, so each tracked reading of the joint or its twin on the other side
    counts for whichever of the two fused joints it is nearer (the nearer reading, if a
    sensor has two for this one)."""
    fused = joints[:, joint][:, None, :]
    fused_twin = joints[:, MIRROR[joint]][:, None, :]
    near = np.full(sensors.tracking.shape[:2], np.inf)
    for j in (joint, MIRROR[joint]):
        reading = sensors.joints[:, :, j]
        d = np.linalg.norm(reading - fused, axis=-1)
        ours = d <= np.linalg.norm(reading - fused_twin, axis=-1)
        near = np.fmin(near, np.where((sensors.tracking[:, :, j] == TRACKED) & ours, d, np.inf))
    near[~np.isfinite(near)] = np.nan
    out = np.full(joints.shape[0], np.nan)
    some = np.isfinite(near).any(axis=1)
    out[some] = np.nanmedian(near[some], axis=1)
    return out


def joint_sigma(joints: FloatArray, sensors: SensorSkeletons, joint: int) -> FloatArray:
    """The fused joint's measurement sigma per frame ``(T,)`` from the sensors' spread."""
    spread = sensor_spread(joints, sensors, joint)
    return np.where(np.isfinite(spread), np.maximum(spread, SPREAD_FLOOR_M), UNTRACKED_SIGMA_M)


def shank_length(
    side: str,
    reference: ReferenceModel,
    shank_up: FloatArray,
    sensors: SensorSkeletons | None,
) -> float:
    """The knee-to-ankle length along the IMU's shank axis (the reference's without sensors)."""
    _, knee, ankle, _ = LEGS[side]
    ref_len = reference.bone_length(knee, ankle)
    if sensors is None:
        return ref_len
    vec = sensors.tracked(knee) - sensors.tracked(ankle)  # (T, S, 3)
    along = np.sum(vec * shank_up[:, None, :], axis=-1)
    along = along[np.isfinite(along)]
    if along.size < 30:
        return ref_len
    return float(np.median(along))


def _track_ankle(
    imu: _Imu,
    times_s: FloatArray,
    joints: FloatArray,
    shank_len: float,
    foot_from_ankle: FloatArray,
    kick_mask: npt.NDArray[np.bool_],
    settings: FusionSettings,
    joint_sigmas: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """The ankle's track ``(T, 3)`` on the skeleton clock.

    Three measurements each skeleton frame: the fused ankle, the fused knee down the IMU's
    shank, and the fused foot less its usual offset (a separate joint with its own tracker
    error, so it adds to what the ankle says). ``joint_sigmas``: the fused ankle's and
    foot's own sigmas per frame (:func:`joint_sigma`), which replace the fixed ones;
    inside ``kick_mask`` the knee chain's sigma (and the fixed ones) are inflated.
    """
    _, knee, ankle, foot = LEGS[imu.series.side]
    s = imu.series
    att_world = imu.mount.world_from_sensor(imu.attitude)
    specific = s.accel_m_s2 * (GRAVITY_M_S2 / imu.gravity_norm)
    accel_world = np.einsum("nij,nj->ni", att_world, specific) - GRAVITY_M_S2 * UP
    lever = imu.lever_in_sensor()
    # The fused joints show the instants of their own apparent lag (they run early).
    m_lag = imu.measure_lag_s if settings.fused_lag else imu.mount.lag_s
    wfs_m = imu.world_from_sensor_at(times_s, m_lag)
    lever_m = wfs_m @ lever
    z_ankle = joints[:, ankle] + lever_m
    z_chain = joints[:, knee] - shank_len * (wfs_m @ imu.mount.axis_in_sensor) + lever_m
    z_foot = joints[:, foot] - foot_from_ankle + lever_m
    if joint_sigmas is None:
        s_ankle = settings.ankle_sigma_m * np.where(kick_mask, settings.kick_ankle_gain, 1.0)
        s_foot = s_ankle
    else:
        s_ankle, s_foot = joint_sigmas
    s_chain = settings.chain_sigma_m * np.where(kick_mask, settings.kick_chain_gain, 1.0)
    wsum = np.zeros(times_s.size)
    z = np.zeros((times_s.size, 3))
    for meas, sig in ((z_ankle, s_ankle), (z_chain, s_chain), (z_foot, s_foot)):
        w = np.where(np.isfinite(meas).all(axis=1), 1.0 / sig**2, 0.0)
        wsum += w
        z += np.nan_to_num(meas) * w[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        z = z / wsum[:, None]
        sigma = 1.0 / np.sqrt(wsum)
    z[wsum == 0] = np.nan
    out_t = times_s - imu.mount.lag_s  # the skeleton's instants on the IMU clock
    tr = track_point(
        s.time_s,
        accel_world,
        times_s - m_lag,
        z,
        sigma,
        settings.accel_q,
        settings.offset_q,
        out_t=out_t,
    )
    point = tr.smoothed if settings.smooth else tr.filtered
    return np.asarray(point - imu.world_from_sensor_at(times_s) @ lever)


def correct_feet(
    times_s: FloatArray,
    joints: FloatArray,
    reference: ReferenceModel,
    imus: Mapping[str, ImuSeries],
    settings: FusionSettings | None = None,
    sensors: SensorSkeletons | None = None,
    priors: Mapping[str, StrapPrior] | None = None,
) -> ImuCorrection:
    """The take's skeleton ``(T, 25, 3)`` at ``times_s`` (skeleton clock, seconds) with the
    feet and ankles corrected from the IMUs (``imus`` by side: ``left``, ``right``).

    ``sensors``: the sensors' own synchronized skeletons, where at hand (see the module
    docstring for what they are used for); without them the fused skeleton stands in.
    ``priors``: per side, what a run over the session's start learned (each track's
    ``prior``), for a window that does not start with the T-pose.
    """
    settings = settings or FusionSettings()
    unknown = sorted(set(imus) - set(SIDES))
    if unknown:
        raise ImuFusionError(f"IMU sides must be 'left' or 'right', got {unknown}")
    if not imus:
        raise ImuFusionError("no IMU series to correct with")
    joints = np.asarray(joints, dtype=np.float64)
    if joints.shape != (times_s.size, 25, 3):
        raise ImuFusionError(f"joints must be ({times_s.size}, 25, 3), got {joints.shape}")
    for side, series in imus.items():
        if series.side != side:
            raise ImuFusionError(f"the {side} IMU's series says it is the {series.side} one")
        overlap = (times_s >= series.time_s[0]) & (times_s <= series.time_s[-1] + 0.3)
        if overlap.sum() < 30:
            raise ImuFusionError(
                f"the {side} IMU overlaps the skeleton in {int(overlap.sum())} frames; are "
                "they from the same session?"
            )
    timing = joints if sensors is None else sensors.joints[:, 0]
    try:
        prepared = _prepare(imus, times_s, joints, timing, priors or {})
    except OrientationError as exc:
        raise ImuFusionError(str(exc)) from exc
    shank_up = {
        s: imu.world_from_sensor_at(times_s) @ imu.mount.axis_in_sensor
        for s, imu in prepared.items()
    }
    swapped = legs_swapped(times_s, joints, shank_up, settings)
    work = _swap_legs(joints, swapped)
    body_frames = heading_frames(_heading(work, times_s))
    lengths = {s: shank_length(s, reference, shank_up[s], sensors) for s in prepared}
    no_kicks = np.zeros(times_s.size, dtype=bool)
    kicks: list[Kick] = []
    heights: dict[str, FloatArray] = {}
    offsets = {s: foot_offset(s, body_frames, work, sensors) for s in prepared}
    sigmas: dict[str, tuple[FloatArray, FloatArray] | None] = {
        s: None
        if sensors is None
        else (joint_sigma(work, sensors, LEGS[s][2]), joint_sigma(work, sensors, LEGS[s][3]))
        for s in prepared
    }
    for side, imu in prepared.items():
        first = _track_ankle(
            imu, times_s, work, lengths[side], offsets[side], no_kicks, settings, sigmas[side]
        )
        heights[side] = first[:, 1]
        kicks += detect_kicks(times_s, first[:, 1], side)
    kicks.sort(key=lambda k: k.onset_s)
    inside = _windows(times_s, kicks, settings.kick_pad_s)
    weight = _blend_weights(times_s, inside, settings.blend_s)[:, None]
    out = work.copy()
    tracks: dict[str, FootTrack] = {}
    for side, imu in prepared.items():
        ankle = _track_ankle(
            imu, times_s, work, lengths[side], offsets[side], inside, settings, sigmas[side]
        )
        foot = blended_foot(ankle + offsets[side], work[:, LEGS[side][3]], settings.foot_blend)
        for j, est in ((LEGS[side][2], ankle), (LEGS[side][3], foot)):
            base = work[:, j]
            have = np.asarray(np.isfinite(base).all(axis=1), dtype=bool)
            mixed = (1 - weight) * np.nan_to_num(base) + weight * est
            mixed = np.where(have[:, None], mixed, est)
            use = (weight[:, 0] > 0) | ~have
            out[:, j] = np.where(use[:, None], mixed, base)
            out[~have & (weight[:, 0] == 0), j] = np.nan
        side_kicks = tuple(k for k in kicks if k.side == side)
        tracks[side] = FootTrack(side, imu.mount, imu.prior, ankle, foot, heights[side], side_kicks)
    return ImuCorrection(out, weight[:, 0] > 0, swapped, tuple(kicks), tracks)
