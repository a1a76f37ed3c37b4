"""Calibration from the body, no wand: each sensor's time offset and pose from what it and the
reference sensor see of one person at once (a T-pose, then free movement).

1. Each sensor's tracked joints become tracks on the host clock, one per joint (the clock
   fit of :func:`capture.calibration.wand_sync.build_track`; inferred joints are left out).
2. For each sensor against its parent (the reference, or a neighbour chained to it, as for
   the wand, :func:`capture.calibration.extrinsics.chain_parents`):
   - the coarse time offset from the torso's speed, which no rigid transform changes: the
     cross-correlation of the two speed curves over +-``COARSE_OFFSET_S``;
   - the fine offset, near it, from the rigid residual of the joints whose labels cannot be
     swapped (spine, neck, head), as the wand's offset is found from its tip;
   - a first pose from those joints (trimmed Kabsch);
   - left and right: per sample, the source's paired joints as labelled or crossed,
     whichever lies nearer the target's under that pose (a sensor that sees the back
     reports them swapped; two sensors that both see it swapped agree, which is all a rigid
     fit needs);
   - the pose again from every joint both track, labels resolved, trimmed against outliers.
3. The floor. Where every sensor's depth shows it (each sensor's floor plane from its
   empty-room frame, :class:`SensorFloor`), each sensor is first levelled on it, so that
   every pair shares its up axis and its floor: the pose of step 2 is then a turn about the
   vertical and a horizontal shift only, and the world's floor is the reference's. Without
   depth (imported body-tracking files), the floor from the feet: every sensor's lower foot
   of each frame, in the reference's space, a plane by trimmed total least squares, its
   normal up, lowered by the foot joint's height. The world frame then follows the wand
   calibration's conventions (:func:`capture.calibration.solve.world_from_floor`).

Everything here is pure: the frames come in as arrays.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
from scipy.optimize import minimize_scalar

from capture.arrays import BoolArray, FloatArray, IntArray
from capture.calibration.extrinsics import chain_parents, parents_first, trimmed_kabsch
from capture.calibration.pointcloud import rotation_between
from capture.calibration.solve import (
    CalibrationOutcome,
    SensorOutcome,
    floor_from_depth,
    world_from_floor,
)
from capture.calibration.wand_sync import SensorTrack, build_track
from capture.errors import CalibrationError
from capture.frames import DepthFrame, Intrinsics, SkeletonFrame
from capture.geometry import invert_pose, transform_points
from capture.rigid import DegenerateGeometryError, rotation_of_covariance, yaw_of_covariance
from capture.skeleton import JOINT_COUNT, MIRROR, TRACKED
from capture.skeleton import Joint as J

# Joints whose left/right labels a tracker cannot swap: the coarse offset, the fine offset
# and the first pose rest on them.
LABEL_FREE: tuple[int, ...] = (J.SpineBase, J.SpineMid, J.SpineShoulder, J.Neck, J.Head)
# Paired joints on the left side (their mirrors are the right side's).
LEFT_JOINTS: tuple[int, ...] = tuple(j for j in range(JOINT_COUNT) if MIRROR[j] > j)
# Samples every 21.3 ms, 0.639 of a 30 fps frame: more than one a frame, so that every
# frame's motion counts, and in no simple ratio to the frame, so that the samples fall
# evenly over its phases. A sample between two frames is interpolated, which averages their
# noise by an amount that depends on where in the frame it falls: at 50 ms (1.5 frames) the
# samples fell at two phases only and the offset search preferred offsets putting them
# mid-frame, up to 8 ms from the truth (docs/calibration.md, "From the body").
SAMPLE_PERIOD_S = 0.0213
# The coarse offset is searched this far either way: files of sensors started by hand, or
# delivery latencies; the speed curves are sampled every COARSE_STEP_S for it.
COARSE_OFFSET_S = 3.0
COARSE_STEP_S = 0.01
# The speed curves are smoothed over this before they are compared, and this many of their
# best correlation peaks, at least PEAK_SEPARATION_S apart, are tried by the rigid fit.
SPEED_SMOOTHING_S = 0.1
COARSE_CANDIDATES = 5
PEAK_SEPARATION_S = 0.2
# Each candidate's neighbourhood, +-CANDIDATE_WINDOW_S every COARSE_STEP_S, is searched by
# the rigid fit: a speed curve's peak can lie a couple of hundred ms from the true offset.
CANDIDATE_WINDOW_S = 0.3
# The fine offset, around the coarse one: a grid +-FINE_WINDOW_S every FINE_STEP_S, then a
# bounded refinement to FINE_TOLERANCE_S.
FINE_WINDOW_S = 0.06
FINE_STEP_S = 0.005
FINE_TOLERANCE_S = 0.0002
# The offset's cost is robust beyond this residual (m): about a tracker's joint error.
OFFSET_COST_SCALE_M = 0.05
# Fewest common samples of the torso for a pair to be solved: 20 s.
MIN_COMMON_S = 20.0
MIN_COMMON_SAMPLES = round(MIN_COMMON_S / SAMPLE_PERIOD_S)
# Rounds of label resolution and refit.
LABEL_ROUNDS = 2
# The final fit (centred_fit): a joint needs this many samples seen by both sensors to take
# part; rounds of reweighting and trimming; pairs beyond TRIM_FACTOR times their joint's
# median residual are dropped (as for the wand: 4.6 sigma of a Gaussian 3-D distance, whose
# median is MEDIAN_PER_SIGMA sigma per axis).
MIN_JOINT_SAMPLES = 50
CENTRED_ROUNDS = 4
TRIM_FACTOR = 3.0
MEDIAN_PER_SIGMA = 1.54
# The floor: the lower foot of each frame of every sensor, in the reference's space; a plane
# trimmed to the points within FLOOR_TRIM x the median distance, FLOOR_ROUNDS times.
FLOOR_JOINTS: tuple[int, ...] = (J.FootLeft, J.FootRight)
FLOOR_TRIM = 2.5
FLOOR_ROUNDS = 5
MIN_FLOOR_POINTS = 100
# A standing person's foot joint lies this far above the floor: the median of the lower
# foot's height in the CMU salsa takes 60_01, 60_02 and 60_03 (3.2, 3.0 and 3.0 cm); in
# 61_01 it is 4.2 cm, in PRECOG Seq1_1, Seq1_2 and Seq1_10 7.2, 1.3 and 2.3 cm.
FOOT_ABOVE_FLOOR_M = 0.03
# A depth floor whose plane lies farther than this from where the feet put it is not the
# floor the person stands on (a table or a stage edge seen as the largest level plane);
# the foot joint's own height varies by centimetres, a wrong plane by tens of them.
FLOOR_CHECK_M = 0.25
# Verdict: 30 s of common view is good, the minimum (20 s) a check.
GOOD_BODY_SAMPLES = round(30.0 / SAMPLE_PERIOD_S)
BODY_VERDICT_RULE = (
    "verdict (from the body): good = 30 s or more seen with its parent sensor; check = "
    "20-30 s; the residual is the trackers' own joint error, not the calibration's"
)


@dataclass(frozen=True)
class BodyFrames:
    """One sensor's skeleton frames as arrays: ``device_ns``, ``host_ns`` ``(T,)``,
    ``joints`` ``(T, 25, 3)`` in its camera space, ``states`` ``(T, 25)``."""

    sensor_id: str
    device_ns: IntArray
    host_ns: IntArray
    joints: FloatArray
    states: npt.NDArray[np.uint8]


@dataclass(frozen=True)
class SensorFloor:
    """The floor in one sensor's own space, from its depth: ``normal . p = offset``, the
    normal up (:func:`capture.calibration.solve.floor_from_depth`)."""

    normal: FloatArray
    offset: float

    def levelled_from_sensor(self) -> FloatArray:
        """``(4, 4)``: the least turn taking the normal to +y, then the floor to y = 0 (the
        sensor's heading about the vertical is kept as it is)."""
        out = np.eye(4)
        out[:3, :3] = rotation_between(self.normal, (0.0, 1.0, 0.0))
        out[1, 3] = -self.offset
        return out


@dataclass(frozen=True)
class BodyPairSolution:
    target: str
    source: str
    target_from_source: FloatArray
    offset_ns: int
    coarse_offset_ns: int
    residual_rms_mm: float
    samples: int  # common samples of the torso
    points_used: int  # joint pairs the final fit kept
    swapped_share: float  # of the samples, those with the source's labels crossed


@dataclass(frozen=True)
class BodySensorSolution:
    sensor_id: str
    ref_from_sensor: FloatArray
    time_offset_ms: float
    residual_rms_mm: float
    samples: int
    chained_through: tuple[str, ...]
    swapped_share: float


def joint_tracks(frames: BodyFrames) -> dict[int, SensorTrack]:
    """Per joint, its tracked positions as a track on the host clock (joints tracked in
    fewer than two frames are left out)."""
    out = {}
    for j in range(JOINT_COUNT):
        ok = (frames.states[:, j] == TRACKED) & np.isfinite(frames.joints[:, j]).all(axis=1)
        if np.count_nonzero(ok) >= 2:
            out[j] = build_track(
                frames.sensor_id,
                frames.device_ns,
                frames.host_ns,
                frames.device_ns[ok],
                frames.joints[ok, j],
            )
    return out


def _positions(tracks: Mapping[int, SensorTrack], joints: Sequence[int], t: IntArray) -> FloatArray:
    """``(T, len(joints), 3)``: each joint's track at ``t``, NaN where it has none."""
    out = np.full((t.size, len(joints), 3), np.nan)
    for k, j in enumerate(joints):
        if j in tracks:
            out[:, k] = tracks[j].positions_at(t)
    return out


def _torso_centre(tracks: Mapping[int, SensorTrack], t: IntArray) -> FloatArray:
    """``(T, 3)``: the mean of the label-free joints known at each time (NaN if none)."""
    p = _positions(tracks, LABEL_FREE, t)
    known = np.isfinite(p[..., 0])
    count = known.sum(axis=1)
    total = np.where(known[..., None], p, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count[:, None] > 0, total / count[:, None], np.nan)


def _span(tracks: Mapping[int, SensorTrack]) -> tuple[int, int]:
    return min(t.start_ns for t in tracks.values()), max(t.end_ns for t in tracks.values())


def _speed(tracks: Mapping[int, SensorTrack], t: IntArray) -> FloatArray:
    centre = _torso_centre(tracks, t)
    return np.asarray(np.linalg.norm(np.gradient(centre, axis=0), axis=1))


def coarse_offsets_ns(
    target: Mapping[int, SensorTrack], source: Mapping[int, SensorTrack]
) -> list[int]:
    """Candidate shifts of ``source``'s clock against ``target``'s, best first: the peaks of
    the normalised cross-correlation of the two torso speed curves over +-COARSE_OFFSET_S
    (a rhythmic dance has several, a beat apart; the rigid fit tells them apart), and 0."""
    step = round(COARSE_STEP_S * 1e9)
    (t0, t1), (s0, s1) = _span(target), _span(source)
    lag = round(COARSE_OFFSET_S / COARSE_STEP_S)
    times = np.arange(min(t0, s0) - lag * step, max(t1, s1) + lag * step, step, dtype=np.int64)
    a, b = _smoothed(_speed(target, times)), _smoothed(_speed(source, times))
    scores = np.full(2 * lag + 1, -np.inf)
    for k in range(-lag, lag + 1):
        bb = np.roll(b, -k)  # source at t + k steps
        ok = np.isfinite(a) & np.isfinite(bb)
        if k > 0:
            ok[-k:] = False
        elif k < 0:
            ok[:-k] = False
        if np.count_nonzero(ok) < MIN_COMMON_SAMPLES:
            continue
        x, y = a[ok] - a[ok].mean(), bb[ok] - bb[ok].mean()
        denom = float(np.sqrt((x * x).sum() * (y * y).sum()))
        if denom > 0:
            scores[k + lag] = float((x * y).sum()) / denom
    peaks = [
        k for k in range(1, scores.size - 1)
        if np.isfinite(scores[k]) and scores[k] >= scores[k - 1] and scores[k] >= scores[k + 1]
    ]  # fmt: skip
    peaks.sort(key=lambda k: -scores[k])
    chosen: list[int] = []
    for k in peaks:
        if all(abs(k - c) * COARSE_STEP_S >= PEAK_SEPARATION_S for c in chosen):
            chosen.append(k)
        if len(chosen) == COARSE_CANDIDATES:
            break
    candidates = [(k - lag) * step for k in chosen]
    return candidates + ([0] if 0 not in candidates else [])


def _smoothed(x: FloatArray) -> FloatArray:
    """A moving mean over SPEED_SMOOTHING_S (NaN stays NaN): the trackers' jitter out."""
    width = max(1, round(SPEED_SMOOTHING_S / COARSE_STEP_S))
    known = np.isfinite(x)
    kernel = np.ones(width)
    total = np.convolve(np.where(known, x, 0.0), kernel, mode="same")
    count = np.convolve(known.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(known & (count > 0), total / count, np.nan)


@dataclass(frozen=True)
class _AboutJointMeans:
    """Two sensors' joints ``(T, J, 3)`` where both know them (0 elsewhere), each joint
    taken about its own mean over those samples (``p`` the source's, ``q`` the target's)."""

    p: FloatArray
    q: FloatArray
    mean_source: FloatArray  # (J, 3)
    mean_target: FloatArray


def _about_joint_means(
    source: FloatArray, target: FloatArray, valid: BoolArray
) -> _AboutJointMeans:
    count = np.maximum(valid.sum(axis=0), 1)[:, None]
    src, tgt = np.where(valid[..., None], source, 0.0), np.where(valid[..., None], target, 0.0)
    mean_s, mean_t = src.sum(axis=0) / count, tgt.sum(axis=0) / count
    return _AboutJointMeans(src - mean_s, tgt - mean_t, mean_s, mean_t)


def _uncrossed(joints: FloatArray, swapped: BoolArray) -> FloatArray:
    """``(T, 25, 3)`` joints with left and right exchanged in the samples ``swapped``."""
    return np.where(swapped[:, None, None], joints[:, list(MIRROR)], joints)


def _centred_cost(a: FloatArray, b: FloatArray) -> float:
    """The robust cost of fitting ``b`` onto ``a`` (``(T, J, 3)``, NaN where unknown), each
    joint about its own mean (a tracker's constant joint offsets do not count); ``inf``
    with too few pairs. Levelled or not, the rotation is free here: restricting it to a
    turn about the vertical moved no time offset (measured on salsa, eight sensors)."""
    valid = np.isfinite(a[..., 0]) & np.isfinite(b[..., 0])
    if np.count_nonzero(valid) < MIN_COMMON_SAMPLES:
        return float("inf")
    c = _about_joint_means(b, a, valid)
    p, q = c.p[valid], c.q[valid]
    rotation, _ = rotation_of_covariance(p.T @ q)
    r = np.linalg.norm(p @ rotation.T - q, axis=1)
    scale = OFFSET_COST_SCALE_M
    return float(scale**2 * np.mean(np.log1p((r / scale) ** 2)))


def _cost_at(
    target: Mapping[int, SensorTrack],
    source: Mapping[int, SensorTrack],
    joints: Sequence[int],
    t: IntArray,
    delta: int,
    swapped: BoolArray | None = None,
) -> float:
    """:func:`_centred_cost` of ``joints`` with the source at ``t + delta`` (its labels
    crossed where ``swapped``; ``joints`` then every joint, in order)."""
    b = _positions(source, joints, t + delta)
    if swapped is not None:
        b = _uncrossed(b, swapped)
    return _centred_cost(_positions(target, joints, t), b)


def _label_free_cost(
    target: Mapping[int, SensorTrack], source: Mapping[int, SensorTrack], t: IntArray, delta: int
) -> float:
    return _cost_at(target, source, LABEL_FREE, t, delta)


def _refine(cost: Callable[[int], float], around: int, half_window_ns: int) -> int:
    """The minimum of ``cost`` within ``around`` +- ``half_window_ns`` (bounded search)."""
    found = minimize_scalar(
        lambda d: cost(round(d)),
        bounds=(float(around - half_window_ns), float(around + half_window_ns)),
        method="bounded",
        options={"xatol": FINE_TOLERANCE_S * 1e9},
    )
    return round(float(found.x))


def fine_offset_ns(
    target: Mapping[int, SensorTrack], source: Mapping[int, SensorTrack], t: IntArray, around: int
) -> int:
    """The offset near ``around`` with the least centred cost of the label-free joints."""
    step = round(FINE_STEP_S * 1e9)
    half = round(FINE_WINDOW_S / FINE_STEP_S)
    grid = around + step * np.arange(-half, half + 1)
    costs = [_label_free_cost(target, source, t, int(d)) for d in grid]
    k = int(np.argmin(costs))
    if not np.isfinite(costs[k]):
        return around
    return _refine(lambda d: _label_free_cost(target, source, t, d), int(grid[k]), step)


def _swapped(moved: FloatArray, target: FloatArray) -> BoolArray:
    """Per sample ``(T,)``: do the source's paired joints (``moved`` into the target's space,
    ``(T, 25, 3)``) lie nearer the target's crossed than as labelled?"""
    left, right = list(LEFT_JOINTS), [MIRROR[j] for j in LEFT_JOINTS]

    def dist(a: FloatArray, b: FloatArray) -> FloatArray:
        d = np.linalg.norm(a - b, axis=-1)
        return np.where(np.isfinite(d), d, 0.0)

    both = (
        np.isfinite(moved[:, left, 0]) & np.isfinite(moved[:, right, 0])
        & np.isfinite(target[:, left, 0]) & np.isfinite(target[:, right, 0])
    )  # fmt: skip
    direct = (
        (dist(moved[:, left], target[:, left]) + dist(moved[:, right], target[:, right])) * both
    ).sum(axis=1)
    crossed = (
        (dist(moved[:, left], target[:, right]) + dist(moved[:, right], target[:, left])) * both
    ).sum(axis=1)
    return np.asarray(crossed < direct)


@dataclass(frozen=True)
class CentredFit:
    target_from_source: FloatArray
    residual_rms_mm: float  # of the kept pairs, each joint about its own mean
    points_used: int


def centred_fit(source: FloatArray, target: FloatArray, levelled: bool = False) -> CentredFit:
    """``target_from_source`` from two sensors' joints ``(T, 25, 3)`` (NaN where unknown),
    each joint free to carry its own constant offset between the two trackers.
    ``levelled``: both are in frames levelled on one floor (:class:`SensorFloor`), so the
    fit is a turn about +y and a horizontal shift only.

    A tracker's joint centres are not the anatomical ones, and two trackers place them
    differently: a constant offset per joint, which a plain fit of all points turns into a
    tilt (the head is always high and the feet low). Here each joint is taken about its own
    mean over the samples, so the rotation rests on the joints' motion only; each joint
    counts with the inverse of its residual variance (robust: from the median), which the
    data give, and pairs beyond TRIM_FACTOR times their joint's median residual are
    dropped, a few rounds. The translation is the weighted mean of the joints' own ones.
    """
    valid = np.isfinite(source[..., 0]) & np.isfinite(target[..., 0])
    enough = valid.sum(axis=0) >= MIN_JOINT_SAMPLES
    valid &= enough[None, :]
    if np.count_nonzero(enough) < 3:
        raise DegenerateGeometryError("fewer than three joints seen by both often enough")
    c = _about_joint_means(source, target, valid)
    p, q = c.p, c.q
    weight = enough.astype(np.float64)
    keep = valid
    rotation = np.eye(3)
    residual = np.zeros(valid.shape)
    for _ in range(CENTRED_ROUNDS):
        w = np.where(keep, weight[None, :], 0.0)[..., None]
        cov = (p * w).reshape(-1, 3).T @ q.reshape(-1, 3)
        rotation = yaw_of_covariance(cov) if levelled else rotation_of_covariance(cov)[0]
        residual = np.where(valid, np.linalg.norm(p @ rotation.T - q, axis=2), np.nan)
        spread = np.full(JOINT_COUNT, np.inf)
        spread[enough] = np.nanmedian(residual[:, enough], axis=0)  # each has samples
        weight = np.where(enough, 1.0 / (spread / MEDIAN_PER_SIGMA) ** 2, 0.0)
        keep = valid & (residual <= TRIM_FACTOR * spread[None, :])
    if not np.isfinite(rotation).all() or weight.sum() <= 0:
        raise DegenerateGeometryError("the joints' motion fixes no rotation")
    shifts = c.mean_target - c.mean_source @ rotation.T
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = (shifts * weight[:, None]).sum(axis=0) / weight.sum()
    if levelled:
        out[1, 3] = 0.0  # both floors are y = 0: the depth places them, not the joints
    kept = residual[keep]
    rms = float(np.sqrt(np.mean(kept**2)) * 1e3) if kept.size else float("inf")
    return CentredFit(out, rms, int(np.count_nonzero(keep)))


def _best_coarse(
    target_id: str,
    target: Mapping[int, SensorTrack],
    source_id: str,
    source: Mapping[int, SensorTrack],
    period: int,
) -> int:
    """The offset near the coarse candidates whose label-free joints fit best (to 10 ms)."""
    best, best_cost = None, np.inf
    t0, t1 = _span(target)
    t = np.arange(t0, t1, period, dtype=np.int64)
    step = round(COARSE_STEP_S * 1e9)
    half = round(CANDIDATE_WINDOW_S / COARSE_STEP_S)
    for candidate in coarse_offsets_ns(target, source):
        for d in candidate + step * np.arange(-half, half + 1):
            cost = _label_free_cost(target, source, t, int(d))
            if cost < best_cost:
                best, best_cost = int(d), cost
    if best is None:
        raise CalibrationError(
            f"sensors {target_id} and {source_id} never see the body move at the same time"
        )
    return best


def solve_body_pair(
    target_id: str,
    target: Mapping[int, SensorTrack],
    source_id: str,
    source: Mapping[int, SensorTrack],
    period_s: float = SAMPLE_PERIOD_S,
    levelled: bool = False,
) -> BodyPairSolution:
    """``target_from_source`` and the time offset of one pair of sensors (steps 2 above;
    both track the torso: :func:`solve_from_body` checks). ``levelled``: both tracks are
    in frames levelled on the floor (:func:`centred_fit`)."""
    period = round(period_s * 1e9)
    coarse = _best_coarse(target_id, target, source_id, source, period)
    t0, t1 = _span(target)
    s0, s1 = _span(source)
    start, end = max(t0, s0 - coarse), min(t1, s1 - coarse)
    if end - start < MIN_COMMON_SAMPLES * period:
        raise CalibrationError(
            f"sensors {target_id} and {source_id} see the body together for only "
            f"{max(0, end - start) / 1e9:.1f} s, need {MIN_COMMON_S:.0f} s"
        )
    t = np.arange(start, end, period, dtype=np.int64)
    offset = fine_offset_ns(target, source, t, coarse)
    a_free = _positions(target, LABEL_FREE, t).reshape(-1, 3)
    b_free = _positions(source, LABEL_FREE, t + offset).reshape(-1, 3)
    ok = np.isfinite(a_free[:, 0]) & np.isfinite(b_free[:, 0])
    samples = int(np.count_nonzero(np.isfinite(a_free.reshape(t.size, -1, 3)[:, 1, 0])))
    if np.count_nonzero(ok) < MIN_COMMON_SAMPLES:
        raise CalibrationError(
            f"sensors {target_id} and {source_id} track the torso together in only "
            f"{np.count_nonzero(ok)} samples, need {MIN_COMMON_SAMPLES}"
        )
    try:
        transform, _, _ = trimmed_kabsch(b_free[ok], a_free[ok])
        every = list(range(JOINT_COUNT))
        a_all = _positions(target, every, t)
        b_all = _positions(source, every, t + offset)
        swapped = np.zeros(t.size, dtype=bool)
        for _ in range(LABEL_ROUNDS):
            swapped = _swapped(transform_points(transform, b_all), a_all)
            fit = centred_fit(_uncrossed(b_all, swapped), a_all, levelled)
            transform = fit.target_from_source
        # The offset once more, on every joint now that the labels are known; then the pose.
        step = round(FINE_STEP_S * 1e9)
        offset = _refine(lambda d: _cost_at(target, source, every, t, d, swapped), offset, step)
        b_all = _positions(source, every, t + offset)
        fit = centred_fit(_uncrossed(b_all, swapped), a_all, levelled)
        transform = fit.target_from_source
    except DegenerateGeometryError as exc:
        raise CalibrationError(
            f"the body's path seen by {source_id} and {target_id} fixes no rigid transform "
            f"({exc}); move about the whole space"
        ) from exc
    return BodyPairSolution(
        target=target_id,
        source=source_id,
        target_from_source=transform,
        offset_ns=offset,
        coarse_offset_ns=coarse,
        residual_rms_mm=fit.residual_rms_mm,
        samples=samples,
        points_used=fit.points_used,
        swapped_share=float(np.mean(swapped)),
    )


def _common_torso_samples(
    a: Mapping[int, SensorTrack], b: Mapping[int, SensorTrack], period_ns: int
) -> int:
    """Samples where both see the torso at equal host times (for choosing the chain)."""
    (a0, a1), (b0, b1) = _span(a), _span(b)
    start, end = max(a0, b0), min(a1, b1)
    if end <= start:
        return 0
    t = np.arange(start, end, period_ns, dtype=np.int64)
    return int(
        np.count_nonzero(
            np.isfinite(_torso_centre(a, t)[:, 0]) & np.isfinite(_torso_centre(b, t)[:, 0])
        )
    )


def sensor_floors(
    depth: Iterable[DepthFrame], intrinsics: Mapping[str, Intrinsics]
) -> dict[str, SensorFloor]:
    """Each sensor's floor from the first of its depth frames given (its empty-room frame,
    best; a person standing in it leaves the floor the largest plane). A sensor whose frame
    shows no floor is left out: the floor then comes from the feet, and the outcome's
    ``floor_from`` says so."""
    out: dict[str, SensorFloor] = {}
    for frame in depth:
        sid = frame.sensor_id
        if sid in out or sid not in intrinsics:
            continue
        try:
            normal, offset = floor_from_depth(frame.depth_mm, intrinsics[sid], sid)
        except CalibrationError:
            continue
        out[sid] = SensorFloor(normal, offset)
    return out


def _every_floor(
    frames: Mapping[str, BodyFrames], floors: Mapping[str, SensorFloor] | None
) -> bool:
    """Does every sensor have its floor (so that all are levelled)?"""
    return floors is not None and all(sid in floors for sid in frames)


def _levelling(
    frames: Mapping[str, BodyFrames], floors: Mapping[str, SensorFloor] | None
) -> dict[str, FloatArray] | None:
    """Each sensor's ``levelled_from_sensor`` where every sensor has its floor, else None."""
    if floors is None or not _every_floor(frames, floors):
        return None
    return {sid: floors[sid].levelled_from_sensor() for sid in frames}


def solve_from_body(
    frames: Mapping[str, BodyFrames],
    reference: str,
    period_s: float = SAMPLE_PERIOD_S,
    on_sensor: Callable[[int, int], None] | None = None,
    floors: Mapping[str, SensorFloor] | None = None,
) -> dict[str, BodySensorSolution]:
    """Every sensor's ``ref_from_sensor`` and time offset from the body (steps 1 and 2).
    ``on_sensor(done, total)`` after each sensor is solved (a progress line's). With the
    floor of every sensor (``floors``), each is levelled on it first (step 3)."""
    if reference not in frames:
        raise CalibrationError(f"reference sensor {reference} is not among {', '.join(frames)}")
    level = _levelling(frames, floors)
    if level is not None:
        frames = {
            sid: replace(f, joints=transform_points(level[sid], f.joints))
            for sid, f in frames.items()
        }
    tracks = {sid: joint_tracks(f) for sid, f in frames.items()}
    for sid, t in tracks.items():
        if not any(j in t for j in LABEL_FREE):
            raise CalibrationError(
                f"sensor {sid} never tracked a body: calibration from the body needs every "
                "sensor to see the person (a driver without a body tracker cannot take part)"
            )
    period = round(period_s * 1e9)
    ids = list(frames)
    counts = {}
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            counts[(a, b)] = counts[(b, a)] = _common_torso_samples(tracks[a], tracks[b], period)
    # The coarse offsets can be seconds (files started by hand): chain on overlap of spans.
    parents = chain_parents(ids, reference, counts, MIN_COMMON_SAMPLES)
    lost = [s for s in ids if s != reference and s not in parents]
    if lost:
        raise CalibrationError(
            f"sensors {', '.join(lost)} see the body together with no chain of sensors "
            f"reaching {reference} for {MIN_COMMON_S:.0f} s: move where "
            "neighbouring sensors see you at once"
        )
    out = {
        reference: BodySensorSolution(
            reference, np.eye(4), 0.0, 0.0, len(frames[reference].host_ns), (), 0.0
        )
    }
    offsets = {reference: 0}
    order = parents_first(parents, reference)
    for done, sid in enumerate(order, start=1):
        p = parents[sid]
        pair = solve_body_pair(p, tracks[p], sid, tracks[sid], period_s, level is not None)
        if on_sensor is not None:
            on_sensor(done, len(order))
        offsets[sid] = offsets[p] + pair.offset_ns
        chain = (*out[p].chained_through, p) if p != reference else ()
        out[sid] = BodySensorSolution(
            sid,
            out[p].ref_from_sensor @ pair.target_from_source,
            offsets[sid] * 1e-6,
            pair.residual_rms_mm,
            pair.samples,
            chain,
            pair.swapped_share,
        )
    if level is not None:  # back from the levelled frames to the sensors' own
        ref_from_levelled = invert_pose(level[reference])
        out = {
            sid: replace(s, ref_from_sensor=ref_from_levelled @ s.ref_from_sensor @ level[sid])
            for sid, s in out.items()
        }
    return {s: out[s] for s in ids}


def lower_feet(frames: BodyFrames) -> FloatArray:
    """``(N, 3)``: per frame, the lower of the sensor's tracked feet (along its own y)."""
    feet = frames.joints[:, list(FLOOR_JOINTS)]
    ok = (frames.states[:, list(FLOOR_JOINTS)] == TRACKED) & np.isfinite(feet).all(axis=2)
    height = np.where(ok, feet[..., 1], np.inf)
    k = np.argmin(height, axis=1)
    rows = np.flatnonzero(np.isfinite(height.min(axis=1)))
    return np.asarray(feet[rows, k[rows]])


def floor_from_feet(points: FloatArray, up_hint: FloatArray) -> tuple[FloatArray, float]:
    """The floor through foot points (every sensor's, in one space): ``(normal, offset)``
    with ``normal . p = offset``, the normal along ``up_hint``. A plane by total least
    squares, trimmed to the points within FLOOR_TRIM x the median distance a few rounds (a
    foot lifted in a step is not on the floor), then lowered by FOOT_ABOVE_FLOOR_M."""
    p = points[np.isfinite(points).all(axis=1)]
    if p.shape[0] < MIN_FLOOR_POINTS:
        raise CalibrationError(
            f"the feet were tracked in only {p.shape[0]} frames; the floor from the body "
            f"needs {MIN_FLOOR_POINTS}: keep the whole body in the sensors' view"
        )
    keep = np.ones(p.shape[0], dtype=bool)
    normal, centre = np.asarray(up_hint, dtype=np.float64), p.mean(axis=0)
    for _ in range(FLOOR_ROUNDS):
        centre = p[keep].mean(axis=0)
        _, _, vt = np.linalg.svd(p[keep] - centre, full_matrices=False)
        normal = vt[2] if vt[2] @ up_hint >= 0 else -vt[2]
        distance = np.abs((p - centre) @ normal)
        keep = distance <= FLOOR_TRIM * float(np.median(distance[keep]))
    return normal, float(normal @ centre) - FOOT_ABOVE_FLOOR_M


def _floors_under_the_feet(
    frames: Mapping[str, BodyFrames], floors: Mapping[str, SensorFloor] | None
) -> tuple[dict[str, SensorFloor] | None, str]:
    """The floors that lie under the person's feet, and a note naming any that do not (a
    table or a platform taken for the floor): the median height of a sensor's lower foot
    above its depth floor must be within FLOOR_CHECK_M of a foot joint's usual height."""
    if floors is None:
        return None, ""
    kept, doubted = {}, []
    for sid, floor in floors.items():
        feet = lower_feet(frames[sid]) if sid in frames else np.zeros((0, 3))
        height = float(np.median(feet @ floor.normal - floor.offset)) if feet.size else None
        if height is None or abs(height - FOOT_ABOVE_FLOOR_M) <= FLOOR_CHECK_M:
            kept[sid] = floor  # no feet seen: nothing to doubt it by
        else:
            where = f"{height:.2f} m below" if height > 0 else f"{-height:.2f} m above"
            doubted.append(f"{sid}'s depth floor lies {where} its feet, not used")
    return kept, "; ".join(doubted)


def calibrate_from_body(
    frames: Mapping[str, BodyFrames],
    reference: str,
    on_sensor: Callable[[int, int], None] | None = None,
    floors: Mapping[str, SensorFloor] | None = None,
) -> CalibrationOutcome:
    """Every sensor's ``world_from_sensor`` from the body (see the module docstring), as
    the wand calibration reports it; ``on_sensor`` as :func:`solve_from_body`'s; ``floors``
    each sensor's floor from its depth, where the recording has it."""
    start = time.perf_counter()
    floors, doubted = _floors_under_the_feet(frames, floors)
    solved = solve_from_body(frames, reference, on_sensor=on_sensor, floors=floors)
    if floors is not None and reference in floors:
        normal, offset = floors[reference].normal, floors[reference].offset
        floor_from = (
            "every sensor's depth" if _every_floor(frames, floors) else "the reference's depth"
        )
    else:
        feet = [
            transform_points(solved[sid].ref_from_sensor, lower_feet(f))
            for sid, f in frames.items()
        ]
        normal, offset = floor_from_feet(np.concatenate(feet), np.array([0.0, 1.0, 0.0]))
        floor_from = "the feet"
    if doubted:
        floor_from += f"; {doubted}"
    positions = {sid: s.ref_from_sensor[:3, 3] for sid, s in solved.items()}
    world_from_ref, height = world_from_floor(normal, offset, positions)
    sensors = tuple(
        SensorOutcome(
            sensor_id=sid,
            world_from_sensor=world_from_ref @ s.ref_from_sensor,
            residual_rms_mm=s.residual_rms_mm,
            samples=s.samples,
            time_offset_ms=s.time_offset_ms,
            chained_through=s.chained_through,
            verdict="good" if sid == reference else body_verdict(s.samples),
            icp=None,
        )
        for sid, s in solved.items()
    )
    return CalibrationOutcome(reference, sensors, height, time.perf_counter() - start, floor_from)


def body_verdict(samples: int) -> str:
    """``good`` or ``check`` from the common samples. The residual says little here: it is
    the trackers' own joint error (8-9 cm RMS in the simulated studio, both sensors'
    together), not the calibration's."""
    return "good" if samples >= GOOD_BODY_SAMPLES else "check"


def body_frames(skeletons: Iterable[SkeletonFrame]) -> dict[str, BodyFrames]:
    """Skeleton frames grouped per sensor as :class:`BodyFrames` (frames without a body
    count for the clock fit)."""
    by: dict[str, list[SkeletonFrame]] = {}
    for f in skeletons:
        by.setdefault(f.sensor_id, []).append(f)
    return {
        sid: BodyFrames(
            sid,
            np.array([f.device_time_ns for f in fs], dtype=np.int64),
            np.array([f.host_time_ns for f in fs], dtype=np.int64),
            np.stack([f.joints_in_sensor for f in fs]).astype(np.float64),
            np.stack([f.tracking for f in fs]),
        )
        for sid, fs in by.items()
    }
