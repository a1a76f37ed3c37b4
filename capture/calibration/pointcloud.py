"""The point-cloud steps of the capture method (Kim, Baek and Bae, ETRI Journal 2017).

Per sensor, in the paper's order: background subtraction against the saved empty-room
frame (threshold t_B), rejection of edge noise by comparing each pixel with its 8
neighbours (threshold t_N), removal of floor points below the foot joints, voxel sampling
to about 15,000 points, and the rotation to the ground normal from the SpineBase ->
SpineMid vector of an upright user. :func:`body_cloud` composes them. The calibration
helpers are here too: the least-squares plane ``z = Ax + By + C`` of the paper and the
body-plane pre-rotation it gives, and a robust floor-plane fit for the empty-room frame.

All functions are pure, on arrays. Depth images are ``(H, W) uint16`` millimetres with 0
for no return; point clouds are ``(N, 3)`` metres in whatever space they were given in
(Kinect camera space for clouds straight from a depth image).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from capture.arrays import BoolArray, FloatArray
from capture.camera import depth_to_points
from capture.frames import Intrinsics
from capture.rigid import DegenerateGeometryError

# --- background subtraction (t_B) ------------------------------------------------------------
# The Kinect v2's axial noise is about 4.3 mm (1 sigma) at 4 m facing the sensor, so the
# difference of two independent frames of a static surface has sigma ~6 mm there: 50 mm is
# 8 sigma, and walls and the near floor never leak into the foreground. It is also small
# against the gap between a body and what is behind it (metres for walls; only at the
# soles is the floor just centimetres behind the foot: on a rendered T-pose at 2.5 m,
# 0.6% of the body's pixels are lost). Far floor seen at grazing
# incidence (70-80 degrees, sigma 20-30 mm) still leaks ~0.3% of its pixels; those are
# isolated and the edge-noise support test and the floor cut remove them.
BACKGROUND_THRESHOLD_MM = 50

# --- edge noise (t_N) ------------------------------------------------------------------------
# Neighbouring pixels on one surface differ in depth by about pixel pitch x tan(incidence)
# plus noise: the pitch is 6.8 mm at 2.5 m and 11 mm at 4 m, so 30 mm lets surfaces up to
# ~77 degrees (2.5 m) or ~70 degrees (4 m) through, i.e. all of a body but its grazing rim.
# Mixed (flying) pixels lie anywhere between a body and the room behind it, almost always
# tens of centimetres from both, so they fail the test against their neighbours.
EDGE_THRESHOLD_MM = 30
# "All valid neighbours agree" would also drop every body pixel next to a flying pixel
# (on a rendered T-pose at 2.5 m: 88% of true body pixels kept); allowing one disagreeing
# neighbour keeps 95% while flying pixels, which disagree with most of their neighbours,
# still go (99% and 98% of off-surface points removed).
EDGE_MAX_DISAGREEING = 1
# A surface pixel inside any body part two or more pixels wide has at least 3 agreeing
# neighbours; isolated specks (background dropouts, leaked far-floor pixels, lone flying
# pixels) have 0-2 and are removed.
EDGE_MIN_AGREEING = 3

# --- floor removal ---------------------------------------------------------------------------
# The Kinect v2 foot joint sits about half a foot's height (~4 cm) above the floor and the
# ankle ~7 cm (capture.poses puts them at 4 cm and 0.039 H); the lowest joint given is
# taken to be a foot joint. Given only ankles the floor estimate is 3 cm high, which costs
# a little more of the foot but never keeps floor.
FOOT_JOINT_ABOVE_FLOOR_M = 0.04
# Points lower than this above the estimated floor are dropped: 2 cm clears the floor's
# depth noise projected on the up direction (a few mm even at grazing incidence) and the
# mixed pixels where foot meets floor, while keeping three quarters of a foot 8 cm high.
FLOOR_MARGIN_M = 0.02

# --- voxel sampling --------------------------------------------------------------------------
# The paper's per-sensor cloud size: enough for ICP to average the sensor noise, small
# enough to keep ICP and reconstruction within a frame's time.
VOXEL_TARGET_COUNT = 15_000
# The voxel edge is searched until the count is within this share of the target (the
# contract is ~10%; 3% leaves room for the count's jumps between nearby edges).
VOXEL_COUNT_TOLERANCE = 0.03
# Enough steps of the log-log secant/bisection search to reach the tolerance on any
# cloud seen in tests (4-6 are typical); after this the closest count found is returned.
VOXEL_MAX_SEARCH_STEPS = 40

# --- floor plane (empty-room frame) ----------------------------------------------------------
# Sensors are tilted down by up to ~20 degrees in the studio layouts (1.6 m high, looking
# at 0.85 m from 2.5 m: 17 degrees, plus 2 degrees of tripod error); candidate planes tilted
# more than this from the up hint are not the floor, and walls (90 degrees) are excluded.
FLOOR_MAX_TILT_DEG = 35.0
# Perpendicular inlier distance: the floor's depth noise projected on its normal is a few
# mm (the large axial noise at grazing incidence lies mostly along the floor), 2 cm keeps
# all floor points and no wall points more than 2 cm from the corner.
FLOOR_INLIER_M = 0.02
# With the floor a third of the points, a random triple is all floor with p ~ 0.04; 300
# tries miss it with probability (1 - 1/27)^300 ~ 1e-5.
FLOOR_RANSAC_TRIES = 300
# Candidates are scored on a random subset this large (the inlier share is estimated to
# ~1%, plenty to tell the floor from anything else), then refined on all points.
FLOOR_SCORE_POINTS = 4000
# Least-squares refinement rounds (inliers recomputed each round); two settle it.
FLOOR_REFINE_ROUNDS = 2


class ZPlane(NamedTuple):
    """The paper's least-squares plane ``z = a x + b y + c``."""

    a: float
    b: float
    c: float

    @property
    def normal(self) -> FloatArray:
        """Unit normal ``(a, b, -1) / |...|``: toward -z, i.e. toward a sensor in front."""
        n = np.array([self.a, self.b, -1.0])
        return np.asarray(n / np.linalg.norm(n))


# --- image steps -----------------------------------------------------------------------------


def _check_image(name: str, image: npt.ArrayLike) -> npt.NDArray[np.int32]:
    arr = np.asarray(image)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be an (H, W) depth image in mm, got shape {arr.shape}")
    return arr.astype(np.int32)


def foreground_mask(
    depth_mm: npt.ArrayLike,
    background_mm: npt.ArrayLike,
    t_b_mm: float = BACKGROUND_THRESHOLD_MM,
) -> BoolArray:
    """Background subtraction: ``(H, W)`` bool, True where something stands in the room.

    A pixel is foreground when it has a return and is nearer than the empty-room frame by
    more than ``t_b_mm``, or when the empty-room frame had no return there but this frame
    does.
    """
    depth = _check_image("depth_mm", depth_mm)
    background = _check_image("background_mm", background_mm)
    if depth.shape != background.shape:
        raise ValueError(
            f"depth {depth.shape} and background {background.shape} must be the same size"
        )
    has_return = depth > 0
    nearer = (background > 0) & (background - depth > t_b_mm)
    return np.asarray(has_return & (nearer | (background == 0)))


def edge_noise_mask(
    depth_mm: npt.ArrayLike,
    t_n_mm: float = EDGE_THRESHOLD_MM,
    max_disagreeing: int = EDGE_MAX_DISAGREEING,
    min_agreeing: int = EDGE_MIN_AGREEING,
) -> BoolArray:
    """Edge-noise rejection: ``(H, W)`` bool, True for pixels to keep.

    Each pixel with a return is compared with its 8 neighbours that have a return (0 is
    no return, so pass the foreground-only depth: background pixels are then ignored
    rather than counted against the body's rim). It is kept when at most
    ``max_disagreeing`` of them differ by more than ``t_n_mm`` and at least
    ``min_agreeing`` are within it. This removes flying pixels at silhouettes and isolated
    specks. Vectorized over the image (8 shifted copies).
    """
    depth = _check_image("depth_mm", depth_mm)
    h, w = depth.shape
    padded = np.pad(depth, 1)
    valid = depth > 0
    agree = np.zeros((h, w), dtype=np.uint8)
    disagree = np.zeros((h, w), dtype=np.uint8)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            other = padded[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]
            other_valid = other > 0
            close = np.abs(other - depth) <= t_n_mm
            agree += other_valid & close
            disagree += other_valid & ~close
    return np.asarray(valid & (disagree <= max_disagreeing) & (agree >= min_agreeing))


# --- cloud steps -----------------------------------------------------------------------------


def _check_points(points: npt.ArrayLike) -> FloatArray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got shape {p.shape}")
    return p


def _unit(vector: npt.ArrayLike, name: str) -> FloatArray:
    v = np.asarray(vector, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite 3-vector, got {vector!r}")
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise ValueError(f"{name} must not be zero")
    return np.asarray(v / norm)


def floor_height_from_feet(
    foot_joints: npt.ArrayLike,
    up: npt.ArrayLike,
    joint_above_floor_m: float = FOOT_JOINT_ABOVE_FLOOR_M,
) -> float:
    """Height of the floor along ``up``: the lowest finite foot joint minus its height.

    ``foot_joints`` are ``(K, 3)`` (Foot and/or Ankle joints, NaN where not tracked).
    """
    joints = np.asarray(foot_joints, dtype=np.float64).reshape(-1, 3)
    finite = np.all(np.isfinite(joints), axis=1)
    if not finite.any():
        raise ValueError("no finite foot joint: cannot place the floor (pass floor_height_m)")
    heights = joints[finite] @ _unit(up, "up")
    return float(heights.min() - joint_above_floor_m)


def remove_floor(
    points: npt.ArrayLike,
    up: npt.ArrayLike,
    *,
    foot_joints: npt.ArrayLike | None = None,
    floor_height_m: float | None = None,
    margin_m: float = FLOOR_MARGIN_M,
) -> FloatArray:
    """Drop points less than ``margin_m`` above the floor, heights measured along ``up``.

    The floor is either given (``floor_height_m``: the floor's coordinate along the unit
    ``up``, e.g. the offset of :func:`fit_floor_plane`) or placed below the foot joints
    (``foot_joints``, see :func:`floor_height_from_feet`). Exactly one must be given.
    """
    p = _check_points(points)
    direction = _unit(up, "up")
    if (foot_joints is None) == (floor_height_m is None):
        raise ValueError("give exactly one of foot_joints and floor_height_m")
    if floor_height_m is not None:
        floor = float(floor_height_m)
    else:
        assert foot_joints is not None
        floor = floor_height_from_feet(foot_joints, direction)
    return np.asarray(p[p @ direction >= floor + margin_m])


def _voxel_keys(points: FloatArray, voxel_m: float) -> npt.NDArray[np.int64]:
    """One int64 key per point naming its voxel (grid anchored at the cloud's minimum)."""
    cells = np.floor((points - points.min(axis=0)) / voxel_m).astype(np.int64)
    extent = cells.max(axis=0) + 1
    if float(extent[0]) * float(extent[1]) * float(extent[2]) >= 2.0**62:
        raise ValueError(f"voxel edge {voxel_m} m is too small for a cloud this large")
    return np.asarray((cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2])


def voxel_downsample_size(points: npt.ArrayLike, voxel_m: float) -> FloatArray:
    """One point per occupied cubic voxel of edge ``voxel_m``: the mean of its points.

    Output order is by voxel key (deterministic).
    """
    p = _check_points(points)
    if not voxel_m > 0:
        raise ValueError(f"voxel_m must be positive, got {voxel_m}")
    if p.shape[0] == 0:
        return p.copy()
    _, inverse, counts = np.unique(_voxel_keys(p, voxel_m), return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.stack(
        [np.bincount(inverse, weights=p[:, k], minlength=counts.size) for k in range(3)],
        axis=1,
    )
    return np.asarray(sums / counts[:, None])


def _voxel_count(points: FloatArray, voxel_m: float) -> int:
    return int(np.unique(_voxel_keys(points, voxel_m)).size)


def voxel_size_for_count(points: npt.ArrayLike, target_count: int = VOXEL_TARGET_COUNT) -> float:
    """Voxel edge (m) that leaves about ``target_count`` occupied voxels.

    The count falls roughly as a power of the edge (edge^-2 on a surface), so the search
    is a secant step in log-log space inside a bracket, with bisection as the fallback;
    it stops within :data:`VOXEL_COUNT_TOLERANCE` of the target or after
    :data:`VOXEL_MAX_SEARCH_STEPS` evaluations, returning the closest edge seen.
    """
    p = _check_points(points)
    n = p.shape[0]
    if target_count < 1:
        raise ValueError(f"target_count must be at least 1, got {target_count}")
    if n <= target_count:
        raise ValueError(f"the cloud has {n} points, no more than the target {target_count}")
    span = float(np.max(p.max(axis=0) - p.min(axis=0)))
    if span <= 0:
        raise ValueError("all points coincide: no voxel size gives more than one point")
    # A bracket [lo, hi] with count(lo) > target >= count(hi); hi = the whole cloud in
    # one or a few voxels, lo = a guess for a surface (area ~ span^2) shrunk until dense.
    hi, count_hi = 2.0 * span, _voxel_count(p, 2.0 * span)
    lo = span / np.sqrt(target_count)
    count_lo = _voxel_count(p, lo)
    best_edge, best_err = lo, abs(count_lo - target_count)
    steps = 2
    while count_lo <= target_count and steps < VOXEL_MAX_SEARCH_STEPS:
        hi, count_hi = lo, count_lo
        lo /= 2.0
        count_lo = _voxel_count(p, lo)
        steps += 1
        if abs(count_lo - target_count) < best_err:
            best_edge, best_err = lo, abs(count_lo - target_count)
    log_t = np.log(target_count)
    while best_err > VOXEL_COUNT_TOLERANCE * target_count and steps < VOXEL_MAX_SEARCH_STEPS:
        log_lo, log_hi = np.log(lo), np.log(hi)
        c_lo, c_hi = np.log(count_lo), np.log(max(count_hi, 1))
        edge = float(np.exp(0.5 * (log_lo + log_hi)))
        if c_lo > c_hi:
            guess = log_lo + (c_lo - log_t) * (log_hi - log_lo) / (c_lo - c_hi)
            # Keep secant guesses off the bracket ends so the bracket always shrinks.
            margin = 0.05 * (log_hi - log_lo)
            edge = float(np.exp(np.clip(guess, log_lo + margin, log_hi - margin)))
        count = _voxel_count(p, edge)
        steps += 1
        if abs(count - target_count) < best_err:
            best_edge, best_err = edge, abs(count - target_count)
        if count > target_count:
            lo, count_lo = edge, count
        else:
            hi, count_hi = edge, count
    return float(best_edge)


def voxel_downsample(points: npt.ArrayLike, target_count: int = VOXEL_TARGET_COUNT) -> FloatArray:
    """Voxel sampling to about ``target_count`` points (voxel means, edge found by search).

    A cloud of no more than ``target_count`` points is returned unchanged (as float64).
    """
    p = _check_points(points)
    if p.shape[0] <= target_count:
        return p.copy()
    return voxel_downsample_size(p, voxel_size_for_count(p, target_count))


# --- rotations -------------------------------------------------------------------------------


def rotation_between(a: npt.ArrayLike, b: npt.ArrayLike) -> FloatArray:
    """The minimal rotation (3x3) turning direction ``a`` onto direction ``b``.

    For opposite directions it is the half turn about an axis perpendicular to ``a``.
    """
    u, v = _unit(a, "a"), _unit(b, "b")
    axis = np.cross(u, v)
    cos = float(u @ v)
    if cos < -1.0 + 1e-12:
        # Any axis perpendicular to u: cross with the coordinate axis least aligned with it.
        perp = np.cross(u, np.eye(3)[int(np.argmin(np.abs(u)))])
        perp /= np.linalg.norm(perp)
        return np.asarray(2.0 * np.outer(perp, perp) - np.eye(3))
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.asarray(np.eye(3) + k + (k @ k) / (1.0 + cos))


def up_rotation(spine_base: npt.ArrayLike, spine_mid: npt.ArrayLike) -> FloatArray:
    """Rotation (3x3) turning an upright user's SpineBase -> SpineMid vector onto +y.

    The paper's rotation to the ground normal: applied to a sensor's cloud (and joints),
    it levels a tilted sensor's view so that y is the world's up.
    """
    base = np.asarray(spine_base, dtype=np.float64).reshape(-1)
    mid = np.asarray(spine_mid, dtype=np.float64).reshape(-1)
    return rotation_between(mid - base, (0.0, 1.0, 0.0))


def level_cloud(
    points: npt.ArrayLike, spine_base: npt.ArrayLike, spine_mid: npt.ArrayLike
) -> FloatArray:
    """The cloud rotated by :func:`up_rotation` about the sensor's origin (``R p``)."""
    p = _check_points(points)
    return np.asarray(p @ up_rotation(spine_base, spine_mid).T)


# --- planes ----------------------------------------------------------------------------------


def fit_plane_lstsq(points: npt.ArrayLike) -> ZPlane:
    """The paper's least-squares plane ``z = A x + B y + C`` through ``(N, 3)`` points.

    Unpacks as ``(A, B, C)``; ``.normal`` is its unit normal, toward -z (the sensor).
    """
    p = _check_points(points)
    if p.shape[0] < 3:
        raise DegenerateGeometryError(f"a plane needs at least 3 points, got {p.shape[0]}")
    design = np.column_stack([p[:, 0], p[:, 1], np.ones(p.shape[0])])
    coeffs, _, rank, _ = np.linalg.lstsq(design, p[:, 2], rcond=None)
    if rank < 3:
        raise DegenerateGeometryError(
            "the points do not fix z = Ax + By + C (collinear, or a plane seen edge-on)"
        )
    return ZPlane(float(coeffs[0]), float(coeffs[1]), float(coeffs[2]))


def plane_normal_rotation(source_points: npt.ArrayLike, target_points: npt.ArrayLike) -> FloatArray:
    """The body-plane pre-rotation R_N (3x3): source's fitted plane normal onto target's.

    Each cloud (in its own sensor's space) gets the least-squares plane of
    :func:`fit_plane_lstsq`; both normals are oriented toward their own sensor (the
    origin), and R_N is the minimal rotation between them.
    """
    normals = []
    for cloud in (_check_points(source_points), _check_points(target_points)):
        n = fit_plane_lstsq(cloud).normal
        if float(n @ cloud.mean(axis=0)) > 0:  # the sensor is at the origin: -centroid
            n = -n
        normals.append(n)
    return rotation_between(normals[0], normals[1])


def _plane_through(samples: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit normals ``(K, 3)`` (zero where degenerate) and offsets of planes through triples."""
    n = np.cross(samples[:, 1] - samples[:, 0], samples[:, 2] - samples[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(norm > 1e-12, n / np.maximum(norm, 1e-300), 0.0)
    return n, np.einsum("kj,kj->k", n, samples[:, 0])


def fit_floor_plane(
    points: npt.ArrayLike,
    up_hint: npt.ArrayLike,
    rng: np.random.Generator,
    *,
    max_tilt_deg: float = FLOOR_MAX_TILT_DEG,
    inlier_m: float = FLOOR_INLIER_M,
    tries: int = FLOOR_RANSAC_TRIES,
) -> tuple[FloatArray, float]:
    """The floor in an empty-room cloud: ``(normal, offset)`` with ``normal . p = offset``.

    RANSAC over planes through random point triples whose normal is within
    ``max_tilt_deg`` of ``up_hint`` (walls are excluded), scored by inliers within
    ``inlier_m``; then total least squares on the inliers, repeated
    :data:`FLOOR_REFINE_ROUNDS` times. The normal is unit and oriented along ``up_hint``,
    so ``normal . p - offset`` is a point's height above the floor.
    """
    p = _check_points(points)
    p = p[np.all(np.isfinite(p), axis=1)]
    hint = _unit(up_hint, "up_hint")
    if p.shape[0] < 3:
        raise DegenerateGeometryError(f"a floor needs at least 3 points, got {p.shape[0]}")
    samples = p[rng.integers(0, p.shape[0], size=(tries, 3))]
    normals, offsets = _plane_through(samples)
    flip = normals @ hint < 0
    normals[flip] *= -1.0
    offsets[flip] *= -1.0
    upright = normals @ hint >= np.cos(np.radians(max_tilt_deg))
    if not upright.any():
        raise DegenerateGeometryError(
            f"no plane within {max_tilt_deg} degrees of the up hint: is the floor in view?"
        )
    normals, offsets = normals[upright], offsets[upright]
    score_set = p[rng.choice(p.shape[0], size=min(FLOOR_SCORE_POINTS, p.shape[0]), replace=False)]
    inliers = np.abs(score_set @ normals.T - offsets[None, :]) <= inlier_m
    best = int(np.argmax(inliers.sum(axis=0)))
    normal, offset = normals[best], float(offsets[best])
    for _ in range(FLOOR_REFINE_ROUNDS):
        on_floor = p[np.abs(p @ normal - offset) <= inlier_m]
        if on_floor.shape[0] < 3:
            raise DegenerateGeometryError("the floor candidate has fewer than 3 inliers")
        centre = on_floor.mean(axis=0)
        _, _, vt = np.linalg.svd(on_floor - centre, full_matrices=False)
        normal = vt[2] if vt[2] @ hint >= 0 else -vt[2]
        offset = float(normal @ centre)
    return np.asarray(normal), offset


# --- the whole per-sensor pipeline -------------------------------------------------------------


def body_cloud(
    depth_mm: npt.ArrayLike,
    background_mm: npt.ArrayLike,
    intrinsics: Intrinsics,
    foot_joints_in_sensor: npt.ArrayLike | None = None,
    up: npt.ArrayLike | None = None,
    target_count: int = VOXEL_TARGET_COUNT,
    spine_in_sensor: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
) -> FloatArray:
    """The user's point cloud ``(N, 3)`` from one depth frame, in the paper's order.

    Background subtraction (:func:`foreground_mask`), edge-noise rejection on the
    foreground (:func:`edge_noise_mask`), back-projection to camera space, floor removal
    below ``foot_joints_in_sensor`` (skipped when ``None``; heights along ``up``, which
    defaults to the SpineBase -> SpineMid direction when ``spine_in_sensor`` is given and
    to the camera's +y otherwise), voxel sampling to ``target_count`` points, and, when
    ``spine_in_sensor = (spine_base, spine_mid)`` is given, the rotation to the ground
    normal (:func:`level_cloud`). Without that rotation the cloud is in camera space.
    """
    depth = np.asarray(depth_mm)
    foreground = np.where(foreground_mask(depth, background_mm), depth, 0)
    kept = np.where(edge_noise_mask(foreground), depth, 0).astype(np.uint16)
    points = depth_to_points(kept, intrinsics).astype(np.float64)
    if foot_joints_in_sensor is not None:
        if up is not None:
            direction = _unit(up, "up")
        elif spine_in_sensor is not None:
            base, mid = (np.asarray(j, dtype=np.float64).reshape(-1) for j in spine_in_sensor)
            direction = _unit(mid - base, "SpineBase -> SpineMid")
        else:
            direction = np.array([0.0, 1.0, 0.0])
        points = remove_floor(points, direction, foot_joints=foot_joints_in_sensor)
    points = voxel_downsample(points, target_count)
    if spine_in_sensor is not None:
        points = level_cloud(points, spine_in_sensor[0], spine_in_sensor[1])
    return points
