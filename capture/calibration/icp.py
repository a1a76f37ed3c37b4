"""Point-to-point ICP (Besl and McKay 1992), trimmed against outliers, on a KD tree.

:func:`icp` is the one the pipeline uses: the target's KD tree (``scipy.spatial.cKDTree``)
is built once; each iteration transforms the source, finds every source point's nearest
target point, keeps the best ``1 - trim_fraction`` of the pairs (the trimmed ICP of
Chetverikov et al., ICPR 2002) and any pair within ``max_correspondence_m``, solves the
rigid step with :func:`capture.rigid.kabsch` (never a reflection) and composes it.

What makes it fast, none of it changing what a converged run returns:

- Coarse to fine: it first iterates on evenly strided subsets of the source
  (:data:`ICP_LEVELS`) and finishes on all of it; the small sets do the long walk from
  the initial guess, the full set only the last fraction of a millimetre.
- Besl and McKay's own acceleration on the coarse levels: when successive steps keep
  pointing the same way, the registration state is pushed further along them (a line
  and a parabola fitted to the mean square error against the distance travelled); a
  push that leaves the pairs worse than the plain step is undone.
- Cached neighbours: a point whose nearest target is ``d1`` away and second nearest
  ``d2`` keeps that neighbour while it moves less than ``(d2 - d1) / 2`` (every distance
  changes by at most the move), so once the steps are small only the few points that
  moved that far are queried again; the neighbours stay exact.

The textbook loop it is measured against, and the benchmark, are in
:mod:`capture.bench.icp`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from capture.arrays import FloatArray, IndexArray
from capture.geometry import invert_pose
from capture.rigid import DegenerateGeometryError, kabsch

# --- ICP parameters ----------------------------------------------------------------------------
# Point-to-point ICP converges linearly; from ~20 degrees and ~20 cm off, body clouds
# settle in 25-50 iterations over all levels, so 100 is a budget that only a failing
# alignment exhausts.
ICP_MAX_ITERATIONS = 100


# Share of pairs dropped each iteration: trimming should drop about what does not
# overlap (Chetverikov et al.). Body clouds of sensors 45 degrees apart overlap by ~85%
# (benchmark clouds: 84% of points within 1 cm of the other cloud), plus a few stray
# flying pixels; on those clouds trimming 10% / 20% / 30% leaves 3.2 / 0.13 / 0.19 mm.
ICP_TRIM_FRACTION = 0.2


# Stop when the last step moved no source point by more than this (metres): 50 um is
# 40 times below the sensor's noise at 2.5 m; on the benchmark clouds stopping at 10 um
# instead changes the result by under 0.05 mm and 0.005 degrees and costs 15% more time.
ICP_TOLERANCE_M = 5e-5


# Coarse levels, coarsest first: (about this many source points, stop when a step moves
# no point more than this many metres). 500 points spread over a body fix the transform
# to a fraction of a degree at a quarter of a millisecond per query; 3,000 bring it
# within a fraction of a millimetre of the full cloud's optimum, so the full cloud's own
# iterations are few and, with cached neighbours, mostly cheap.
ICP_LEVELS: tuple[tuple[int, float], ...] = ((500, 1e-3), (3000, 2e-4))


# Besl-McKay acceleration: when the last three increments of the registration state turn
# by less than this, the state is extrapolated along them. Their paper uses 10 degrees;
# on body clouds with trimming the increments wander more: over 10 seeded benchmark
# pairs, 10 / 20 / 30 / 45 degrees needed 55k / 41k / 40k / 39k neighbour queries on
# average (142k / 89k / 56k / 56k at worst) for the same final accuracy.
ICP_ALIGNED_DEG = 30.0


# ... by at most this many times the last increment (Besl and McKay's value).
ICP_MAX_EXTRAPOLATION = 25.0


# An extrapolation that leaves the new nearest pairs worse than the plain step's pairs
# is undone (the error has a floor set by noise and sampling, which the line and the
# parabola cannot see, so they can overshoot), and the cap shrinks by this factor for the
# rest of the level: halving backs off fast yet still allows useful jumps.
ICP_REJECTED_REACH_SCALE = 0.5


# Below this many query points, threads cost more than they save (on 2 cores: 1.5 ms on
# one worker against 2.3 ms on all for 2,000 points).
ICP_PARALLEL_MIN_POINTS = 5000


@dataclass(frozen=True, eq=False)
class IcpResult:
    """Outcome of an ICP run.

    ``target_from_source`` 4x4; ``rms_m`` the RMS distance of the pairs kept in the last
    iteration, under the returned transform; ``iterations`` the number of iterations run
    (all levels); ``converged`` whether the last step was below the tolerance;
    ``kept_fraction`` the share of source points paired in the last iteration.
    """

    target_from_source: FloatArray
    rms_m: float
    iterations: int
    converged: bool
    kept_fraction: float


def _check_cloud(name: str, points: npt.ArrayLike) -> FloatArray:
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must be (N, 3), got shape {p.shape}")
    if p.shape[0] < 3:
        raise ValueError(f"{name} needs at least 3 points, got {p.shape[0]}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} has non-finite coordinates: drop them before ICP")
    return p


def _check_pose(initial: npt.ArrayLike | None) -> FloatArray:
    if initial is None:
        return np.eye(4)
    pose = np.array(initial, dtype=np.float64)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise ValueError(f"initial must be a finite 4x4 transform, got shape {pose.shape}")
    return pose


def _angle(rot: FloatArray) -> float:
    return float(np.arccos(np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0)))


def _log_rotation(rot: FloatArray) -> FloatArray:
    """Rotation vector (axis x angle) of a 3x3 rotation."""
    angle = _angle(rot)
    skew = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if angle < 1e-9:
        return np.asarray(0.5 * skew)
    if angle < np.pi - 1e-3:
        return np.asarray(skew * (angle / (2.0 * np.sin(angle))))
    return np.asarray(Rotation.from_matrix(rot).as_rotvec())  # near a half turn


def _exp_rotation(vector: FloatArray) -> FloatArray:
    """3x3 rotation of a rotation vector (Rodrigues)."""
    angle = float(np.linalg.norm(vector))
    if angle < 1e-12:
        return np.eye(3)
    k = vector / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.asarray(np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx))


@dataclass(frozen=True)
class _Frame:
    """Coordinates for the registration state of one level: a correction ``X`` applied
    after the level's starting pose, as (rotation vector x ``radius``, move of ``centre``),
    both in metres. Relative to the start, the state stays small (no wrap at a half turn)
    and rotation and translation are not coupled through a far origin."""

    start: FloatArray
    centre: FloatArray
    radius: float

    def state(self, pose: FloatArray) -> FloatArray:
        x = pose @ invert_pose(self.start)
        rot = x[:3, :3]
        return np.concatenate(
            [self.radius * _log_rotation(rot), rot @ self.centre + x[:3, 3] - self.centre]
        )

    def pose(self, state: FloatArray) -> FloatArray:
        rot = _exp_rotation(state[:3] / self.radius)
        x = np.eye(4)
        x[:3, :3] = rot
        x[:3, 3] = state[3:] + self.centre - rot @ self.centre
        return np.asarray(x @ self.start)


def _step_size_m(step: FloatArray, centre: FloatArray, radius: float) -> float:
    """Bound on how far a rigid step moved any point within ``radius`` of ``centre``."""
    moved_centre = float(np.linalg.norm(step[:3, :3] @ centre + step[:3, 3] - centre))
    return moved_centre + 2.0 * float(np.sin(0.5 * _angle(step[:3, :3]))) * radius


def _extrapolation(steps: tuple[float, float], errors: list[float], reach: float) -> float:
    """Besl-McKay's distance to move along the last increment (0: none).

    ``steps`` are the lengths of the last two increments (newest first), ``errors`` the
    mean square errors at the last three states (newest first). Against the distance
    travelled, a line through the errors gives its zero crossing ``v1`` and a parabola its
    vertex ``v2``; the smaller positive one is taken, capped at ``reach`` times the last
    increment.
    """
    v = np.array([0.0, -steps[0], -steps[0] - steps[1]])
    d = np.asarray(errors, dtype=np.float64)
    a1, b1 = np.polyfit(v, d, 1)
    a2, b2, _ = np.polyfit(v, d, 2)
    candidates = [x for x in (-b1 / a1 if a1 > 0 else 0.0, -b2 / (2.0 * a2) if a2 > 0 else 0.0)]
    candidates = [x for x in candidates if x > 0.0]
    if not candidates:
        return 0.0
    return float(min(min(candidates), reach * steps[0]))


def _accelerated(states: list[FloatArray], errors: list[float], reach: float) -> FloatArray | None:
    """The extrapolated state when the last three increments of ``states`` turn by less
    than :data:`ICP_ALIGNED_DEG` (else ``None``); ``errors`` are the mean square errors
    at the states after the first, ``reach`` the cap in last increments."""
    if len(states) < 4:
        return None
    d1, d2, d3 = states[-1] - states[-2], states[-2] - states[-3], states[-3] - states[-4]
    l1, l2, l3 = (float(np.linalg.norm(x)) for x in (d1, d2, d3))
    cos_aligned = np.cos(np.radians(ICP_ALIGNED_DEG))
    if min(l1, l2, l3) <= 0.0:
        return None
    if float(d1 @ d2) <= cos_aligned * l1 * l2 or float(d2 @ d3) <= cos_aligned * l2 * l3:
        return None
    v = _extrapolation((l1, l2), errors[-1:-4:-1], reach)
    if v <= 0.0:
        return None
    return np.asarray(states[-1] + v * d1 / l1)


class _Neighbours:
    """Nearest target point of each source point, re-queried only where it may have
    changed (see the module docstring); one cache for all levels, since the coarse
    levels' points are source points too."""

    def __init__(self, target: FloatArray, count: int, limit: float) -> None:
        self.tree = cKDTree(target)
        self.target = target
        self.limit = limit
        self.queried_at = np.zeros((count, 3))
        self.index = np.zeros(count, dtype=np.intp)
        self.margin = np.full(count, -1.0)  # negative: query on next use

    def match(self, which: slice, moved: FloatArray) -> tuple[FloatArray, IndexArray]:
        """Distance to and index of the nearest target of source points ``which`` (a
        slice, so the cache is used through views) now at ``moved`` (distance inf where
        nothing lies within the limit)."""
        margin, queried_at, index = self.margin[which], self.queried_at[which], self.index[which]
        drift = np.sum((moved - queried_at) ** 2, axis=1)
        stale = np.flatnonzero(~(drift < margin * np.abs(margin)))
        if stale.size:
            workers = -1 if stale.size >= ICP_PARALLEL_MIN_POINTS else 1
            dist, found_index = self.tree.query(
                moved[stale], k=2, workers=workers, distance_upper_bound=self.limit
            )
            d1, d2 = dist[:, 0], np.minimum(dist[:, 1], self.limit)
            found = np.isfinite(d1)
            # Views: these write through to the cache.
            margin[stale] = np.where(found, 0.5 * (d2 - d1), -1.0)
            index[stale] = np.where(found, found_index[:, 0], 0)
            queried_at[stale] = moved[stale]
        dist = np.sqrt(np.sum((moved - self.target[index]) ** 2, axis=1))
        dist[margin < 0] = np.inf
        return dist, index.copy()


def _levels(count: int, tolerance: float) -> list[tuple[slice, float]]:
    """Source points (a strided slice) and stopping tolerance of each level, coarsest
    first; each level's stride is a multiple of the next one's, so coarse points are
    fine points too and share their cached neighbours."""
    out: list[tuple[slice, float]] = [(slice(None), tolerance)]
    finer_stride = 1
    for points, level_tolerance in reversed(ICP_LEVELS):
        stride = (count // points) // finer_stride * finer_stride
        if stride > finer_stride:
            out.insert(0, (slice(None, None, stride), max(level_tolerance, tolerance)))
            finer_stride = stride
    return out


def icp(
    source: npt.ArrayLike,
    target: npt.ArrayLike,
    initial: npt.ArrayLike | None = None,
    max_iterations: int = ICP_MAX_ITERATIONS,
    trim_fraction: float = ICP_TRIM_FRACTION,
    tolerance: float = ICP_TOLERANCE_M,
    max_correspondence_m: float | None = None,
) -> IcpResult:
    """Trimmed point-to-point ICP: ``target_from_source`` aligning ``source`` to ``target``.

    ``initial`` (default identity) is the starting ``target_from_source``. Each iteration
    pairs every (current) source point with its nearest target point, keeps the
    ``1 - trim_fraction`` closest pairs that are also within ``max_correspondence_m``
    (``None``: no limit), and composes the Kabsch step of those pairs (on the coarse
    levels accelerated as Besl and McKay do; see the module docstring). It stops when a
    step on the full source moves no point more than ``tolerance`` metres
    (``converged``) or after ``max_iterations`` over all levels. Raises
    :class:`capture.rigid.DegenerateGeometryError` when the kept pairs do not fix a
    transform (fewer than 3, or on a line).
    """
    src = _check_cloud("source", source)
    dst = _check_cloud("target", target)
    pose = _check_pose(initial)
    if not 0.0 <= trim_fraction < 1.0:
        raise ValueError(f"trim_fraction must be in [0, 1), got {trim_fraction}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be at least 1, got {max_iterations}")
    if max_correspondence_m is not None and not max_correspondence_m > 0:
        raise ValueError(f"max_correspondence_m must be positive, got {max_correspondence_m}")
    limit = np.inf if max_correspondence_m is None else float(max_correspondence_m)

    neighbours = _Neighbours(dst, src.shape[0], limit)
    levels = _levels(src.shape[0], tolerance)
    iterations = 0
    moved_kept = matched_kept = np.empty((0, 3))
    step = np.eye(4)
    kept_fraction = 0.0
    converged = False
    for level, (which, level_tolerance) in enumerate(levels):
        last = level == len(levels) - 1
        points = src[which]
        n = points.shape[0]
        centre = points.mean(axis=0)
        radius = max(float(np.sqrt(np.max(np.sum((points - centre) ** 2, axis=1)))), 1e-9)
        keep_count = max(3, int(np.ceil((1.0 - trim_fraction) * n)))
        frame = _Frame(pose, centre, radius)
        states = [np.zeros(6)]
        errors: list[float] = []
        reach = ICP_MAX_EXTRAPOLATION
        before_jump: tuple[FloatArray, float] | None = None
        # The full set always gets at least one iteration, whatever the coarse ones used.
        budget = max(1, max_iterations - iterations) if last else max_iterations - iterations
        for _ in range(budget):
            moved = points @ pose[:3, :3].T + pose[:3, 3]
            dist, index = neighbours.match(which, moved)
            chosen = (
                np.argpartition(dist, keep_count - 1)[:keep_count]
                if keep_count < n
                else np.arange(n)
            )
            chosen = chosen[np.isfinite(dist[chosen])]  # inf: nothing within the limit
            iterations += 1
            if before_jump is not None:
                # The extrapolation must not leave the pairs worse than the plain step did.
                pose_before, error_before = before_jump
                before_jump = None
                if chosen.size < 3 or float(np.mean(dist[chosen] ** 2)) > error_before:
                    pose = pose_before
                    states, errors = [frame.state(pose)], []
                    reach *= ICP_REJECTED_REACH_SCALE
                    continue
            if chosen.size < 3:
                raise DegenerateGeometryError(
                    f"only {chosen.size} source points have a target point within "
                    f"max_correspondence_m = {limit} m: start closer or allow more"
                )
            moved_kept = moved[chosen]
            matched_kept = dst[index[chosen]]
            step = kabsch(moved_kept, matched_kept)
            pose = step @ pose
            kept_fraction = chosen.size / n
            if _step_size_m(step, pose[:3, :3] @ centre + pose[:3, 3], radius) < level_tolerance:
                converged = last
                break
            residual = moved_kept @ step[:3, :3].T + step[:3, 3] - matched_kept
            errors.append(float(np.mean(np.sum(residual**2, axis=1))))
            states.append(frame.state(pose))
            # Only the coarse levels jump: on the full cloud the steps are already small
            # and a jump moves points past their cached neighbours (a 5,000-point
            # re-query on the benchmark for a step worth a fraction of a millimetre).
            jump = None if last else _accelerated(states, errors, reach)
            if jump is not None:
                before_jump = (pose, errors[-1])
                pose = frame.pose(jump)
                states, errors = [jump], []  # a fresh history from the extrapolated state
        if before_jump is not None:
            pose = before_jump[0]  # the budget ran out before the jump could be checked
    # The kept pairs of the last iteration, under the transform after its step.
    residual = moved_kept @ step[:3, :3].T + step[:3, 3] - matched_kept
    rms = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    return IcpResult(pose, rms, iterations, converged, kept_fraction)
