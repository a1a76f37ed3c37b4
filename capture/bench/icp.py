"""The ICP benchmark: :func:`icp_baseline` (the textbook loop, kept only as the yardstick),
body-shaped clouds seen by two neighbouring sensors, and :func:`time_icp`, which times
:func:`capture.calibration.icp.icp` and the baseline side by side on them.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from capture.arrays import FloatArray
from capture.calibration.icp import IcpResult, _check_cloud, _check_pose, _exp_rotation, icp
from capture.geometry import invert_pose, transform_points
from capture.poses import t_pose_joints
from capture.rigid import kabsch, pose_difference
from capture.sim.body import body_capsules

# --- benchmark clouds ------------------------------------------------------------------------
# Body surface seen by two sensors 45 degrees apart (neighbours in the eight-sensor
# studio), 2.5 m from the centre at chest height.
BENCH_SENSOR_DISTANCE_M = 2.5


BENCH_SENSOR_HEIGHT_M = 1.2


BENCH_SENSOR_ANGLE_DEG = 45.0


# Kinect v2 axial noise at 2.5 m is about 2 mm (capture.sim.depth).
BENCH_NOISE_M = 0.002


# The initial guess is off by this rotation and translation (a wand calibration is off
# by a degree or two and a few centimetres before refinement; this is harder).
BENCH_ROTATION_ERROR_DEG = 10.0


BENCH_TRANSLATION_ERROR_M = 0.10


# The baseline runs a fixed number of iterations: by 30 the plain loop has settled on
# the benchmark clouds (60 or 200 move its result by under 0.05 mm); where it settles is
# off by ~0.4 degrees and ~1 cm, pulled by the parts only one sensor sees.
BENCH_BASELINE_ITERATIONS = 30


def icp_baseline(
    source: npt.ArrayLike,
    target: npt.ArrayLike,
    initial: npt.ArrayLike | None = None,
    iterations: int = BENCH_BASELINE_ITERATIONS,
) -> IcpResult:
    """Textbook point-to-point ICP, kept only as a benchmark yardstick for :func:`icp`.

    Each of a fixed number of iterations rebuilds the target's KD tree, pairs every source
    point with its nearest target point (no trimming, no distance limit), solves the
    Kabsch step and composes it. Do not use it in the pipeline.
    """
    src = _check_cloud("source", source)
    dst = _check_cloud("target", target)
    pose = _check_pose(initial)
    if iterations < 1:
        raise ValueError(f"iterations must be at least 1, got {iterations}")
    index = np.zeros(src.shape[0], dtype=np.intp)
    for _ in range(iterations):
        moved = transform_points(pose, src)
        _, index = cKDTree(dst).query(moved, workers=-1)
        pose = kabsch(moved, dst[index]) @ pose
    moved = transform_points(pose, src)
    rms = float(np.sqrt(np.mean(np.sum((moved - dst[index]) ** 2, axis=1))))
    return IcpResult(pose, rms, iterations, False, 1.0)


def sample_body_surface(
    joints: FloatArray, count: int, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """Points ``(N, 3)`` uniform on the outer surface of the body capsules of a pose, and
    their outward unit normals (for benchmarks and tests).

    ``count`` points are drawn (area-weighted over the capsules); those inside another
    capsule are dropped, so N is somewhat less than ``count``.
    """
    caps = body_capsules(joints)
    axis = caps.b - caps.a
    length = np.linalg.norm(axis, axis=1)
    r = caps.radius
    area_side, area_ends = 2.0 * np.pi * r * length, 4.0 * np.pi * r * r
    area = area_side + area_ends
    which = rng.choice(len(caps), size=count, p=area / area.sum())
    w = np.where(length[:, None] > 1e-9, axis / np.maximum(length, 1e-9)[:, None], [0.0, 1.0, 0.0])
    e1 = np.cross(w, np.where(np.abs(w[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]]))
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(w, e1)
    wi, e1i, e2i = w[which], e1[which], e2[which]
    phi = rng.uniform(0.0, 2.0 * np.pi, count)[:, None]
    side_normal = np.cos(phi) * e1i + np.sin(phi) * e2i
    side_point = caps.a[which] + rng.uniform(0.0, 1.0, count)[:, None] * axis[which]
    end_normal = rng.normal(size=(count, 3))
    end_normal /= np.linalg.norm(end_normal, axis=1, keepdims=True)
    toward_b = np.einsum("nj,nj->n", end_normal, wi) > 0
    end_point = np.where(toward_b[:, None], caps.b[which], caps.a[which])
    on_side = rng.uniform(0.0, 1.0, count) < (area_side / area)[which]
    normal = np.where(on_side[:, None], side_normal, end_normal)
    point = np.where(on_side[:, None], side_point, end_point) + r[which][:, None] * normal
    # Drop points inside another capsule (one capsule at a time: (N, 3) arrays only).
    inside = np.zeros(count, dtype=bool)
    for j in range(len(caps)):
        rel = point - caps.a[j]
        span = max(float(axis[j] @ axis[j]), 1e-18)
        along = np.clip(rel @ axis[j] / span, 0.0, 1.0)
        gap = np.sum((rel - along[:, None] * axis[j]) ** 2, axis=1)
        inside |= (gap < (r[j] - 1e-6) ** 2) & (which != j)
    outer = ~inside
    return point[outer], normal[outer]


def _seen_from(
    points: FloatArray, normals: FloatArray, eye: FloatArray, count: int, rng: np.random.Generator
) -> FloatArray:
    """``count`` of the points whose surface faces ``eye`` (all of them if fewer), with
    sensor-like noise."""
    facing = np.einsum("nj,nj->n", normals, eye - points) > 0
    seen = points[facing]
    pick = rng.choice(seen.shape[0], size=min(count, seen.shape[0]), replace=False)
    return np.asarray(seen[pick] + rng.normal(0.0, BENCH_NOISE_M, (pick.size, 3)))


def benchmark_clouds(
    n_points: int = 15_000, seed: int = 0
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(source, target, target_from_source)``: a T-pose body seen by two sensors
    :data:`BENCH_SENSOR_ANGLE_DEG` apart, ``n_points`` each, the source moved off by a
    known rigid transform (:data:`BENCH_ROTATION_ERROR_DEG`, :data:`BENCH_TRANSLATION_ERROR_M`)."""
    rng = np.random.default_rng(seed)
    points, normals = sample_body_surface(t_pose_joints(), 6 * n_points, rng)
    angle = np.radians(BENCH_SENSOR_ANGLE_DEG)
    d, h = BENCH_SENSOR_DISTANCE_M, BENCH_SENSOR_HEIGHT_M
    target = _seen_from(points, normals, np.array([0.0, h, d]), n_points, rng)
    other = _seen_from(
        points, normals, np.array([d * np.sin(angle), h, d * np.cos(angle)]), n_points, rng
    )
    axis = rng.normal(size=3)
    shift = rng.normal(size=3)
    truth = np.eye(4)
    truth[:3, :3] = _exp_rotation(
        np.radians(BENCH_ROTATION_ERROR_DEG) * axis / np.linalg.norm(axis)
    )
    truth[:3, 3] = BENCH_TRANSLATION_ERROR_M * shift / np.linalg.norm(shift)
    source = transform_points(invert_pose(truth), other)  # other = truth(source)
    return np.asarray(source), target, truth


def time_icp(n_points: int = 15_000, repeats: int = 5, seed: int = 0) -> dict[str, float]:
    """Median wall time (ms) of :func:`icp` and :func:`icp_baseline` on the same clouds.

    Clouds from :func:`benchmark_clouds`; the baseline runs
    :data:`BENCH_BASELINE_ITERATIONS` iterations. Also returns both runs' pose errors
    against the known transform, the fast run's iteration count, and the speed-up.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be at least 1, got {repeats}")
    source, target, truth = benchmark_clouds(n_points, seed)

    def timed(run: Callable[[], IcpResult]) -> tuple[float, IcpResult]:
        times, results = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            results.append(run())
            times.append(time.perf_counter() - start)
        return float(np.median(times) * 1000.0), results[-1]

    fast_ms, fast = timed(lambda: icp(source, target))
    base_ms, base = timed(
        lambda: icp_baseline(source, target, iterations=BENCH_BASELINE_ITERATIONS)
    )
    fast_rot, fast_trans = pose_difference(fast.target_from_source, truth)
    base_rot, base_trans = pose_difference(base.target_from_source, truth)
    return {
        "points": float(source.shape[0]),
        "fast_ms": fast_ms,
        "baseline_ms": base_ms,
        "speedup": base_ms / fast_ms,
        "fast_iterations": float(fast.iterations),
        "baseline_iterations": float(base.iterations),
        "fast_rotation_error_deg": fast_rot,
        "fast_translation_error_mm": fast_trans,
        "baseline_rotation_error_deg": base_rot,
        "baseline_translation_error_mm": base_trans,
    }
