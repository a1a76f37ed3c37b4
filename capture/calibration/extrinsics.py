"""Each sensor's pose relative to the reference sensor, from the calibration wand's path.

The paper's calibration: the wand's tip is sampled every 50 ms (300 samples); each
sensor's rigid transform to the reference (front) sensor is the SVD (Kabsch) solution on
the paired tip positions. Here the pairs are first brought to common times
(:mod:`capture.calibration.wand_sync`: clock mapping, interpolation and the per-sensor latency
offset), the fit is trimmed against outliers (a false detection, a bad frame), and a sensor
that does not see the wand together with the reference is chained through neighbours.

Transforms are ``target_from_source`` 4x4 matrices: ``ref_from_sensor`` maps points in the
sensor's camera space to the reference sensor's.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.calibration.wand_sync import (
    DEFAULT_SAMPLES,
    MAX_OFFSET_S,
    SAMPLE_PERIOD_S,
    SensorTrack,
    common_sample_times,
    estimate_time_offset,
    paired_positions,
)
from capture.errors import CalibrationError
from capture.rigid import DegenerateGeometryError, kabsch

# --- how many samples -----------------------------------------------------------------------
# Fewest paired 50 ms samples to solve a sensor against another: 3 s of sweeping. With
# a few mm of noise per sample, 60 samples spread over a metre fix the rotation to a few
# hundredths of a degree and leave enough pairs after outlier trimming; fewer than that and
# the latency search has too little motion to lock onto.
DEFAULT_MIN_SAMPLES = 60

# --- outlier trimming -----------------------------------------------------------------------
# After a first fit, pairs whose residual exceeds TRIM_FACTOR x the median residual (and at
# least TRIM_FLOOR_MM, so that an almost perfect fit is not trimmed into noise) are dropped
# and the fit repeated. For Gaussian residuals (the 3-D distance has its median at 1.54
# sigma per axis) 3 x the median is 4.6 sigma: almost no honest pair goes, while a
# mis-detected tip, centimetres off, does.
TRIM_FACTOR = 3.0
TRIM_FLOOR_MM = 3.0
TRIM_ITERATIONS = 3

# The latency offset is searched this many times, each time without the samples the trimmed
# fit at the previous offset rejected: the search's cost is already robust, but the few
# false detections still pull the offset by up to a millisecond when left in.
OFFSET_ROUNDS = 2

# --- degenerate wand paths ------------------------------------------------------------------
# The path's extent along its principal axes is measured between these percentiles of the
# samples' projections (so one stray sample does not make a flat sweep look thick).
SPREAD_PERCENTILES = (2.0, 98.0)
# A path narrower than this across its main direction is "nearly a line": the rotation
# about the line is then fixed only by centimetres of spread against millimetres of noise.
MIN_PATH_WIDTH_M = 0.20
# A path thinner than this is "nearly a plane". A plane still fixes a rigid transform, but
# the performer moves through a volume about 2 m tall and 1-2 m deep: a calibration sampled
# in a sheet extrapolates its rotation error everywhere off the sheet, and any error of the
# tip's depth estimate, which differs per sensor, tilts the fit about the sheet's axes.
MIN_PATH_THICKNESS_M = 0.10


@dataclass(frozen=True, eq=False)
class SensorExtrinsics:
    """One sensor's solved pose.

    ``ref_from_sensor``: 4x4, the sensor's camera space to the reference sensor's;
    ``residual_rms_mm``: RMS distance of its paired tip samples after the fit (against the
    sensor it was solved against); ``samples_used``: pairs kept after trimming (for the
    reference: the sample instants its own track covers);
    ``time_offset_ms``: how much later this sensor's host-clock track shows an instant than
    the reference's (its latency minus the reference's); ``chained_through``: the sensors
    between the reference and this one, ``[]`` when solved against the reference directly.
    """

    sensor_id: str
    ref_from_sensor: FloatArray
    residual_rms_mm: float
    samples_used: int
    time_offset_ms: float
    chained_through: list[str]


@dataclass(frozen=True, eq=False)
class ExtrinsicsResult:
    """Every sensor's pose relative to ``reference`` (which maps to itself by identity)."""

    reference: str
    sensors: dict[str, SensorExtrinsics]

    def __getitem__(self, sensor_id: str) -> SensorExtrinsics:
        return self.sensors[sensor_id]

    def ref_from_sensor(self, sensor_id: str) -> FloatArray:
        return self.sensors[sensor_id].ref_from_sensor


@dataclass(frozen=True, eq=False)
class PairSolution:
    """``target_from_source`` from one pair of tracks (``source`` solved against ``target``)."""

    target: str
    source: str
    target_from_source: FloatArray
    offset_ns: int
    residual_rms_mm: float
    samples_used: int


def path_spread_m(points: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Extents (m, largest first) of a point set along its principal axes, and the axes
    (columns, in the points' space)."""
    p = np.asarray(points, dtype=np.float64)
    centred = p - p.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    projected = centred @ vt.T
    lo, hi = np.percentile(projected, SPREAD_PERCENTILES, axis=0)
    extents = np.asarray(hi - lo)
    order = np.argsort(-extents)
    return extents[order], np.asarray(vt.T[:, order])


_MOTION_WORDS = ("from side to side", "up and down", "toward and away from the sensor")


def _direction_words(axis: FloatArray) -> str:
    """How to move the wand along a camera-space direction, in the sensor's own terms."""
    return _MOTION_WORDS[int(np.argmax(np.abs(axis)))]


def _other_directions_words(axis: FloatArray) -> str:
    """The two ways of moving the wand that a path along ``axis`` lacks."""
    main = int(np.argmax(np.abs(axis)))
    return " and ".join(w for k, w in enumerate(_MOTION_WORDS) if k != main)


def _format_m(value: float) -> str:
    if value >= 1.0:
        return f"{value:.1f} m"
    return f"{value * 100:.0f} cm" if value >= 0.01 else f"{value * 1000:.0f} mm"


def check_path_spread(
    sensor_id: str, points_in_sensor: npt.ArrayLike, against: str
) -> npt.ArrayLike:
    """Raise :class:`CalibrationError` when the wand path seen by ``sensor_id`` (paired
    with ``against``) is nearly a line or a plane."""
    extents, axes = path_spread_m(points_in_sensor)
    spread = " x ".join(_format_m(float(e)) for e in extents)
    if extents[1] < MIN_PATH_WIDTH_M:
        raise CalibrationError(
            f"the wand path seen by sensor {sensor_id} together with {against} is nearly a "
            f"line (spread {spread}); expected at least {_format_m(MIN_PATH_WIDTH_M)} across "
            f"it: sweep the wand through the whole volume, also "
            f"{_other_directions_words(axes[:, 0])}"
        )
    if extents[2] < MIN_PATH_THICKNESS_M:
        raise CalibrationError(
            f"the wand path seen by sensor {sensor_id} together with {against} is nearly a "
            f"plane (spread {spread}); expected at least {_format_m(MIN_PATH_THICKNESS_M)} "
            f"of thickness: wave the wand {_direction_words(axes[:, 2])} as well"
        )
    return points_in_sensor


def trimmed_kabsch(
    source: npt.ArrayLike, target: npt.ArrayLike
) -> tuple[FloatArray, npt.NDArray[np.bool_], FloatArray]:
    """``target_from_source`` from pairs with outliers trimmed: (transform, kept mask,
    residuals of all pairs in metres under the final transform)."""
    p = np.asarray(source, dtype=np.float64)
    q = np.asarray(target, dtype=np.float64)
    keep = np.ones(p.shape[0], dtype=bool)
    transform = kabsch(p, q)
    residual = np.linalg.norm(p @ transform[:3, :3].T + transform[:3, 3] - q, axis=1)
    for _ in range(TRIM_ITERATIONS):
        limit = max(TRIM_FACTOR * float(np.median(residual[keep])), TRIM_FLOOR_MM * 1e-3)
        new_keep = residual <= limit
        if np.array_equal(new_keep, keep) or np.count_nonzero(new_keep) < 3:
            break
        keep = new_keep
        transform = kabsch(p[keep], q[keep])
        residual = np.linalg.norm(p @ transform[:3, :3].T + transform[:3, 3] - q, axis=1)
    return transform, keep, residual


def _require_pairs(source: SensorTrack, target: SensorTrack, pairs: int, needed: int) -> None:
    if pairs < needed:
        raise CalibrationError(
            f"sensor {source.sensor_id} shares only {pairs} wand samples with "
            f"{target.sensor_id}, need {needed}: wave the wand where both see it at once"
        )


def solve_pair(
    target: SensorTrack,
    source: SensorTrack,
    min_samples: int = DEFAULT_MIN_SAMPLES,
    align_time: bool = True,
    sample_period_s: float = SAMPLE_PERIOD_S,
    max_samples: int | None = DEFAULT_SAMPLES,
    max_offset_s: float = MAX_OFFSET_S,
) -> PairSolution:
    """``target_from_source`` from two sensors' tracks: latency offset (unless
    ``align_time`` is off; searched :data:`OFFSET_ROUNDS` times, dropping outliers), then a
    trimmed Kabsch fit on the samples both cover."""
    times = common_sample_times([target, source], sample_period_s, max_samples)
    _, source_points, ok = paired_positions(target, source, times)
    _require_pairs(source, target, int(np.count_nonzero(ok)), min_samples)
    # The path's shape does not depend on the time offset: check it first.
    check_path_spread(source.sensor_id, source_points[ok], target.sensor_id)
    offset_ns = 0
    search_times = times
    for round_index in range(OFFSET_ROUNDS if align_time else 0):
        offset = estimate_time_offset(target, source, search_times, max_offset_s)
        if round_index and offset.pairs < min_samples:
            break  # too few inliers to search again: keep the first round's offset
        _require_pairs(source, target, offset.pairs, min_samples)
        if offset.at_limit:
            raise CalibrationError(
                f"sensor {source.sensor_id}: its time offset against {target.sensor_id} "
                f"lies at or beyond the search limit of +-{max_offset_s * 1e3:.0f} ms; "
                "expected a delivery latency difference under that: check that both "
                "sensors' frames are stamped by the same host clock"
            )
        offset_ns = offset.offset_ns
        # Search again without the samples that fit no rigid transform at this offset.
        target_points, source_points, ok = paired_positions(target, source, times, offset_ns)
        _, keep, _ = trimmed_kabsch(source_points[ok], target_points[ok])
        search_times = times[ok][keep]
    target_points, source_points, ok = paired_positions(target, source, times, offset_ns)
    pairs = int(np.count_nonzero(ok))
    _require_pairs(source, target, pairs, min_samples)
    try:
        transform, keep, residual = trimmed_kabsch(source_points[ok], target_points[ok])
    except DegenerateGeometryError as exc:
        raise CalibrationError(
            f"the wand path seen by sensor {source.sensor_id} together with "
            f"{target.sensor_id} does not fix a rigid transform ({exc}); sweep the wand "
            "through the whole volume"
        ) from exc
    used = int(np.count_nonzero(keep))
    if used < min_samples:
        raise CalibrationError(
            f"sensor {source.sensor_id}: only {used} of {pairs} wand samples paired with "
            f"{target.sensor_id} agree with one rigid transform, need {min_samples}; check "
            "for a second bright object in its view and repeat the wand sweep"
        )
    return PairSolution(
        target=target.sensor_id,
        source=source.sensor_id,
        target_from_source=transform,
        offset_ns=offset_ns,
        residual_rms_mm=float(np.sqrt(np.mean(residual[keep] ** 2)) * 1e3),
        samples_used=used,
    )


def overlap_counts(
    tracks: Mapping[str, SensorTrack], sample_period_s: float = SAMPLE_PERIOD_S
) -> dict[tuple[str, str], int]:
    """For every pair of sensors (both orders), how many sample instants both tracks cover."""
    ids = list(tracks)
    counts: dict[tuple[str, str], int] = {}
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            times = common_sample_times([tracks[a], tracks[b]], sample_period_s, None)
            n = int(np.count_nonzero(tracks[a].covered(times) & tracks[b].covered(times)))
            counts[(a, b)] = counts[(b, a)] = n
    return counts


def chain_parents(
    sensor_ids: list[str], reference: str, counts: Mapping[tuple[str, str], int], min_samples: int
) -> dict[str, str]:
    """Parent of each sensor in the tree it is solved along: fewest hops from the reference
    over pairs with at least ``min_samples`` common samples; among equally short paths the
    one whose weakest overlap is largest. Sensors that cannot be reached are left out."""
    parent: dict[str, str] = {}
    bottleneck = {reference: np.inf}
    frontier = [reference]
    remaining = [s for s in sensor_ids if s != reference]
    while frontier and remaining:
        next_frontier: list[str] = []
        for s in remaining:
            best, best_parent = -1.0, None
            for p in frontier:
                n = counts.get((p, s), 0)
                if n >= min_samples and min(bottleneck[p], n) > best:
                    best, best_parent = min(bottleneck[p], n), p
            if best_parent is not None:
                parent[s] = best_parent
                bottleneck[s] = best
                next_frontier.append(s)
        remaining = [s for s in remaining if s not in parent]
        frontier = next_frontier
    return parent


def parents_first(parents: Mapping[str, str], reference: str) -> list[str]:
    """The sensors of a chain (:func:`chain_parents`) in an order that solves each after
    its parent: by depth in the tree."""

    def depth(s: str) -> int:
        return 0 if s == reference else 1 + depth(parents[s])

    return sorted(parents, key=depth)


def solve_extrinsics(
    tracks: Mapping[str, SensorTrack],
    reference: str,
    min_samples: int = DEFAULT_MIN_SAMPLES,
    align_time: bool = True,
    sample_period_s: float = SAMPLE_PERIOD_S,
    max_samples: int | None = DEFAULT_SAMPLES,
    max_offset_s: float = MAX_OFFSET_S,
) -> ExtrinsicsResult:
    """Every sensor's ``ref_from_sensor`` from the wand tracks of all sensors.

    Each sensor is solved against the reference when they share at least ``min_samples``
    sample instants (every ``sample_period_s``, at most ``max_samples``), else through a
    chain of neighbours (:func:`chain_parents`), composing the transforms and adding up the
    time offsets. ``align_time=False`` pairs the samples at equal host-clock times, without
    the latency offset (for comparison: it is wrong by centimetres).
    """
    if reference not in tracks:
        raise CalibrationError(
            f"reference sensor {reference} has no wand track (tracks for: "
            f"{', '.join(sorted(tracks)) or 'none'}); record the wand with it"
        )
    ids = list(tracks)
    own_samples: dict[str, int] = {}
    for sensor_id, track in tracks.items():
        if track.sample_count == 0:
            raise CalibrationError(
                f"the wand was never seen by sensor {sensor_id}: expected its tip cube in "
                "the depth images; check the sensor's view, its empty-room background frame, "
                "and sweep the wand through the space in front of it"
            )
        times = common_sample_times([track], sample_period_s, None)
        own = own_samples[sensor_id] = int(np.count_nonzero(track.covered(times)))
        if own < min_samples:
            raise CalibrationError(
                f"too few wand samples from sensor {sensor_id}: {own} at "
                f"{sample_period_s * 1e3:.0f} ms, need {min_samples}; sweep the wand longer "
                "in its view"
            )
    counts = overlap_counts(tracks, sample_period_s)
    parents = chain_parents(ids, reference, counts, min_samples)
    for sensor_id in ids:
        if sensor_id == reference or sensor_id in parents:
            continue
        others = sorted(((counts[(sensor_id, o)], o) for o in ids if o != sensor_id), reverse=True)
        linked = [o for n, o in others if n >= min_samples]
        if not linked:
            best = ", ".join(f"{o}: {n}" for n, o in others) or "no other sensors"
            raise CalibrationError(
                f"sensor {sensor_id} saw the wand at times no other sensor did (common "
                f"samples {best}; need {min_samples}): sweep the wand where it and its "
                "neighbours see it at once"
            )
        raise CalibrationError(
            f"sensor {sensor_id} shares the wand only with {', '.join(linked)}, which connect "
            f"to no chain of overlaps reaching the reference sensor {reference}: sweep the "
            f"wand where {sensor_id} or its neighbours and {reference}'s neighbours see it"
        )

    identity = np.eye(4)
    out: dict[str, SensorExtrinsics] = {
        reference: SensorExtrinsics(reference, identity, 0.0, own_samples[reference], 0.0, [])
    }
    offsets_ns: dict[str, int] = {reference: 0}

    for sensor_id in parents_first(parents, reference):
        p = parents[sensor_id]
        pair = solve_pair(
            tracks[p],
            tracks[sensor_id],
            min_samples,
            align_time,
            sample_period_s,
            max_samples,
            max_offset_s,
        )
        chain = [*out[p].chained_through, p] if p != reference else []
        offsets_ns[sensor_id] = offsets_ns[p] + pair.offset_ns
        out[sensor_id] = SensorExtrinsics(
            sensor_id=sensor_id,
            ref_from_sensor=out[p].ref_from_sensor @ pair.target_from_source,
            residual_rms_mm=pair.residual_rms_mm,
            samples_used=pair.samples_used,
            time_offset_ms=offsets_ns[sensor_id] * 1e-6,
            chained_through=chain,
        )
    return ExtrinsicsResult(reference=reference, sensors={s: out[s] for s in ids})
