"""Bring every sensor's wand-tip positions to common times.

Sensors are free-running: each stamps its frames with its own device clock, and the host
stamps them again on arrival, after a per-sensor delivery latency (body tracking and the
network: 30-90 ms, different for every sensor) plus jitter and the odd late frame. So:

1. :func:`fit_clock` maps a sensor's device clock to the host clock from all its frames,
   robustly (late frames only ever add delay);
2. :func:`build_track` puts the tip samples on the host clock and interpolates them
   (cubic Hermite, never across a gap of more than about two frames): a
   :class:`SensorTrack`;
3. :func:`common_sample_times` gives the paper's sample instants, every 50 ms;
4. the mapped tracks are still shifted by each sensor's unknown mean latency, which no
   sensor's own timestamps reveal. :func:`estimate_time_offset` finds, for a pair of
   sensors, the time shift that makes their tip paths rigidly congruent: the Kabsch
   residual between the reference track at ``t`` and the other track at ``t + delta`` is
   least at the true latency difference.

Times are integer nanoseconds on the host clock unless a name says ``_s``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.interpolate import CubicHermiteSpline
from scipy.optimize import minimize_scalar

from capture.arrays import BoolArray, FloatArray, IntArray
from capture.clock_fit import ClockMap, fit_clock
from capture.errors import CalibrationError
from capture.rigid import DegenerateGeometryError, kabsch

# --- sampling (the paper: the tip's position every 50 ms, 300 samples) -------------------------
SAMPLE_PERIOD_S = 0.05


DEFAULT_SAMPLES = 300


# --- the tip track -----------------------------------------------------------------------------
# A track interpolates between tip samples at most this many frame periods apart: one missed
# frame (2 periods) is bridged, two (3 periods) are not. At hand speeds of up to 1 m/s the
# wand turns noticeably within 100 ms, which a cubic through the neighbours cannot follow.
MAX_GAP_FRAMES = 2.5


# --- the latency offset search -----------------------------------------------------------------
# Sensors' latencies differ by up to 60 ms (30-90 ms each); +-150 ms leaves a wide margin.
MAX_OFFSET_S = 0.150


# Coarse grid step: the residual is smooth over a few frame periods, so 5 ms finds the right
# valley; the refinement then goes to OFFSET_TOLERANCE_S (at 1 m/s, 0.2 ms is 0.2 mm).
OFFSET_GRID_STEP_S = 0.005


OFFSET_TOLERANCE_S = 0.0002


# The offset search's robust cost: residuals well above this (a false detection, centimetres
# off) weigh only logarithmically. Good pairs leave ~3-5 mm (two tips' noise), so 1 cm
# keeps their quadratic pull; a few Cauchy-reweighted fits keep the outliers out of the
# rigid transform itself.
OFFSET_ROBUST_SCALE_M = 0.01


OFFSET_ROBUST_ITERATIONS = 3


# Fewest pairs for a candidate offset's residual to count (a rigid fit of a handful of
# points always fits well, which must not win the search).
MIN_OFFSET_PAIRS = 20


@dataclass(frozen=True, eq=False)
class SensorTrack:
    """One sensor's wand-tip path on the host clock, interpolable between samples.

    ``time_ns``: ``(N,) int64`` increasing host-clock times of the tip samples;
    ``tip_in_sensor``: ``(N, 3) float64`` tip positions in the sensor's camera space;
    ``max_gap_ns``: samples further apart than this are not interpolated between.
    """

    sensor_id: str
    time_ns: IntArray
    tip_in_sensor: FloatArray
    max_gap_ns: int
    clock: ClockMap | None = None
    _spline: CubicHermiteSpline | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        times = np.array(self.time_ns, dtype=np.int64).ravel()  # own copies, made read-only
        tips = np.array(self.tip_in_sensor, dtype=np.float64)
        if tips.shape != (times.size, 3):
            raise ValueError(
                f"sensor {self.sensor_id}: tip positions must be ({times.size}, 3), "
                f"got {tips.shape}"
            )
        if np.any(np.diff(times) <= 0):
            raise ValueError(f"sensor {self.sensor_id}: tip times must be strictly increasing")
        if not np.isfinite(tips).all():
            raise ValueError(f"sensor {self.sensor_id}: tip positions must be finite")
        if self.max_gap_ns <= 0:
            raise ValueError(f"sensor {self.sensor_id}: max_gap_ns must be positive")
        times.setflags(write=False)
        tips.setflags(write=False)
        object.__setattr__(self, "time_ns", times)
        object.__setattr__(self, "tip_in_sensor", tips)
        object.__setattr__(self, "_spline", _hermite(times, tips, self.max_gap_ns))

    @property
    def sample_count(self) -> int:
        return int(self.time_ns.size)

    @property
    def start_ns(self) -> int:
        return int(self.time_ns[0]) if self.time_ns.size else 0

    @property
    def end_ns(self) -> int:
        return int(self.time_ns[-1]) if self.time_ns.size else 0

    def covered(self, times_ns: npt.ArrayLike) -> BoolArray:
        """Where the track can be interpolated: inside an interval between two samples at
        most ``max_gap_ns`` apart."""
        t = np.asarray(times_ns, dtype=np.int64)
        if self.time_ns.size < 2:
            return np.zeros(t.shape, dtype=bool)
        i = np.clip(np.searchsorted(self.time_ns, t, side="right") - 1, 0, self.time_ns.size - 2)
        inside = (t >= self.time_ns[0]) & (t <= self.time_ns[-1])
        short = (self.time_ns[i + 1] - self.time_ns[i]) <= self.max_gap_ns
        return np.asarray(inside & short)

    def positions_at(self, times_ns: npt.ArrayLike) -> FloatArray:
        """``(M, 3)`` interpolated tip positions, NaN where the track does not cover."""
        t = np.asarray(times_ns, dtype=np.int64).ravel()
        out = np.full((t.size, 3), np.nan)
        ok = self.covered(t)
        if self._spline is not None and ok.any():
            out[ok] = self._spline((t[ok] - self.time_ns[0]).astype(np.float64) * 1e-9)
        return out


def _hermite(times: IntArray, tips: FloatArray, max_gap_ns: int) -> CubicHermiteSpline | None:
    """Cubic Hermite spline through the samples, slopes by finite differences within each
    run of samples (no slope looks across a gap)."""
    if times.size < 2:
        return None
    t_s = (times - times[0]).astype(np.float64) * 1e-9
    slopes = np.zeros_like(tips)
    breaks = np.flatnonzero(np.diff(times) > max_gap_ns) + 1
    for run in np.split(np.arange(times.size), breaks):
        if run.size >= 2:
            slopes[run] = np.gradient(tips[run], t_s[run], axis=0)
    return CubicHermiteSpline(t_s, tips, slopes, axis=0, extrapolate=False)


def build_track(
    sensor_id: str,
    frame_device_ns: npt.ArrayLike,
    frame_host_ns: npt.ArrayLike,
    tip_device_ns: npt.ArrayLike,
    tip_in_sensor: npt.ArrayLike,
    max_gap_frames: float = MAX_GAP_FRAMES,
) -> SensorTrack:
    """A sensor's tip track on the host clock.

    ``frame_device_ns`` / ``frame_host_ns``: both times of ALL the sensor's frames (its
    skeleton frames carry both), for the clock fit; ``tip_device_ns`` / ``tip_in_sensor``:
    device times and ``(N, 3)`` positions of the frames where the tip was detected.
    """
    clock = fit_clock(frame_device_ns, frame_host_ns, sensor_id)
    device = np.asarray(tip_device_ns, dtype=np.int64).ravel()
    tips = np.asarray(tip_in_sensor, dtype=np.float64).reshape(-1, 3)
    if tips.shape[0] != device.size:
        raise ValueError(
            f"sensor {sensor_id}: {device.size} tip times but {tips.shape[0]} tip positions"
        )
    order = np.argsort(device, kind="stable")
    device, tips = device[order], tips[order]
    if np.any(np.diff(device) == 0):
        raise CalibrationError(
            f"sensor {sensor_id}: two tip samples share a device time; give one per frame"
        )
    return SensorTrack(
        sensor_id=sensor_id,
        time_ns=clock.host_time_ns(device),
        tip_in_sensor=tips,
        max_gap_ns=max(1, round(max_gap_frames * clock.frame_period_ns)),
        clock=clock,
    )


def common_sample_times(
    tracks: Sequence[SensorTrack],
    period_s: float = SAMPLE_PERIOD_S,
    max_samples: int | None = DEFAULT_SAMPLES,
) -> IntArray:
    """Sample times every ``period_s`` over the span all ``tracks`` cover (first to last
    sample of each), at most ``max_samples`` of them, centred in the span.

    Empty when the spans do not overlap. A track may still have gaps inside the span: use
    :meth:`SensorTrack.covered` on the result.
    """
    if not tracks or any(t.sample_count < 2 for t in tracks):
        return np.zeros(0, dtype=np.int64)
    start = max(t.start_ns for t in tracks)
    end = min(t.end_ns for t in tracks)
    period_ns = round(period_s * 1e9)
    if end < start or period_ns <= 0:
        return np.zeros(0, dtype=np.int64)
    count = (end - start) // period_ns + 1
    first = start
    if max_samples is not None and count > max_samples:
        first = start + ((count - max_samples) // 2) * period_ns
        count = max_samples
    return np.asarray(first + period_ns * np.arange(count, dtype=np.int64), dtype=np.int64)


def paired_positions(
    reference: SensorTrack, other: SensorTrack, times_ns: npt.ArrayLike, offset_ns: int = 0
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Reference positions at ``t``, the other's at ``t + offset_ns``, and where both exist."""
    t = np.asarray(times_ns, dtype=np.int64).ravel()
    a = reference.positions_at(t)
    b = other.positions_at(t + offset_ns)
    return a, b, np.asarray(np.isfinite(a[:, 0]) & np.isfinite(b[:, 0]))


def robust_rigid_cost_m2(source: FloatArray, target: FloatArray) -> tuple[float, float]:
    """How badly the best rigid fit of ``source`` onto ``target`` leaves them apart, robust
    to a few pairs far off: (Cauchy cost in m^2, RMS residual in m of the pairs within
    :data:`OFFSET_ROBUST_SCALE_M`). ``inf`` where the points fix no rigid transform.

    The fit is reweighted :data:`OFFSET_ROBUST_ITERATIONS` times with Cauchy weights
    ``1 / (1 + (r / s)^2)``; the cost is ``s^2 mean(log(1 + (r / s)^2))``, which is the
    mean squared residual for small ``r`` but grows only logarithmically for a false
    detection, and stays smooth in the time offset.
    """
    scale = OFFSET_ROBUST_SCALE_M
    weights = np.ones(source.shape[0])
    residual = np.zeros(source.shape[0])
    for _ in range(OFFSET_ROBUST_ITERATIONS):
        try:
            target_from_source = kabsch(source, target, weights)
        except (DegenerateGeometryError, ValueError):
            return float("inf"), float("inf")
        moved = source @ target_from_source[:3, :3].T + target_from_source[:3, 3]
        residual = np.linalg.norm(moved - target, axis=1)
        weights = 1.0 / (1.0 + (residual / scale) ** 2)
    cost = float(scale**2 * np.mean(np.log1p((residual / scale) ** 2)))
    near = residual <= scale
    rms = float(np.sqrt(np.mean(residual[near] ** 2))) if near.any() else float("inf")
    return cost, rms


@dataclass(frozen=True)
class TimeOffset:
    """How much later the other sensor's track shows the same instant (``offset_ns``), the
    RMS rigid residual there of the pairs within :data:`OFFSET_ROBUST_SCALE_M`
    (``residual_rms_mm``), the pairs it used, and whether the search found its minimum at
    the edge of its window (``at_limit``: the offset is not trusted)."""

    offset_ns: int
    residual_rms_mm: float
    pairs: int
    at_limit: bool

    @property
    def offset_ms(self) -> float:
        return self.offset_ns * 1e-6


def estimate_time_offset(
    reference: SensorTrack,
    other: SensorTrack,
    times_ns: npt.ArrayLike,
    max_offset_s: float = MAX_OFFSET_S,
    grid_step_s: float = OFFSET_GRID_STEP_S,
    tolerance_s: float = OFFSET_TOLERANCE_S,
) -> TimeOffset:
    """The time shift ``delta`` minimising the rigid residual (robust:
    :func:`robust_rigid_cost_m2`) between ``reference`` at ``times_ns`` and ``other`` at
    ``times_ns + delta``.

    A coarse grid over ``+-max_offset_s`` (the rigid transform solved at each candidate),
    then a bounded golden-section/Brent refinement to ``tolerance_s`` within one grid step
    of the best candidate, on the pairs valid over that whole bracket (so the sample set
    does not change while the minimum is refined).
    """
    t = np.asarray(times_ns, dtype=np.int64).ravel()
    step_ns = round(grid_step_s * 1e9)
    half = int(np.ceil(max_offset_s / grid_step_s))
    grid = step_ns * np.arange(-half, half + 1, dtype=np.int64)
    ref_points = reference.positions_at(t)
    ref_ok = np.isfinite(ref_points[:, 0])
    costs = np.full(grid.size, np.inf)
    for k, delta in enumerate(grid):
        b = other.positions_at(t + delta)
        ok = ref_ok & np.isfinite(b[:, 0])
        if np.count_nonzero(ok) >= MIN_OFFSET_PAIRS:
            costs[k] = robust_rigid_cost_m2(b[ok], ref_points[ok])[0]
    if not np.isfinite(costs).any():
        return TimeOffset(0, float("nan"), 0, at_limit=True)
    best = int(np.argmin(costs))
    at_limit = best in (0, grid.size - 1)
    lo, hi = int(grid[best] - step_ns), int(grid[best] + step_ns)
    ok = ref_ok & other.covered(t + lo) & other.covered(t + hi)
    if np.count_nonzero(ok) < MIN_OFFSET_PAIRS:
        return TimeOffset(int(grid[best]), float("nan"), int(np.count_nonzero(ok)), at_limit)
    t_ok, target = t[ok], ref_points[ok]

    def cost(delta_ns: float) -> float:
        return robust_rigid_cost_m2(other.positions_at(t_ok + round(delta_ns)), target)[0]

    found = minimize_scalar(
        cost, bounds=(lo, hi), method="bounded", options={"xatol": tolerance_s * 1e9}
    )
    offset = round(float(found.x))
    rms = robust_rigid_cost_m2(other.positions_at(t_ok + offset), target)[1]
    return TimeOffset(offset, rms * 1e3, int(t_ok.size), at_limit)
