"""Trimmed point-to-point ICP: seeded property checks on body-shaped clouds."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial import cKDTree

from capture.bench.icp import benchmark_clouds, icp_baseline, sample_body_surface, time_icp
from capture.calibration.icp import IcpResult, _Neighbours, icp
from capture.geometry import invert_pose, transform_points
from capture.poses import t_pose_joints
from capture.rigid import DegenerateGeometryError, pose_difference, random_pose

FRONT_EYE = np.array([0.0, 1.2, 2.5])
# A second sensor 45 degrees round (the neighbour in the eight-sensor studio).
SIDE_EYE = np.array([2.5 * np.sin(np.pi / 4), 1.2, 2.5 * np.cos(np.pi / 4)])


def assert_rigid(pose: np.ndarray) -> None:
    rot = pose[:3, :3]
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-9)
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_array_equal(pose[3], [0.0, 0.0, 0.0, 1.0])


def displacement_mm(estimate: np.ndarray, truth: np.ndarray, points: np.ndarray) -> float:
    """RMS distance (mm) between the points mapped by the estimate and by the truth: the
    error that matters for the cloud, free of the lever arm of a far-away origin."""
    gap = transform_points(estimate, points) - transform_points(truth, points)
    return float(np.sqrt(np.mean(np.sum(gap**2, axis=1))) * 1000.0)


def rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.asarray(np.eye(3) + np.sin(angle_rad) * kx + (1.0 - np.cos(angle_rad)) * (kx @ kx))


def near(rng: np.random.Generator, pose: np.ndarray, max_deg: float, max_m: float) -> np.ndarray:
    """``pose`` moved by a random rotation up to ``max_deg`` and translation up to ``max_m``."""
    off = np.eye(4)
    off[:3, :3] = rotation_about(rng.normal(size=3), np.radians(rng.uniform(0.5, 1.0) * max_deg))
    shift = rng.normal(size=3)
    off[:3, 3] = rng.uniform(0.5, 1.0) * max_m * shift / np.linalg.norm(shift)
    return np.asarray(off @ pose)


def two_views(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Front-sensor body cloud (``count`` points, world) and the part of it the side
    sensor also sees: a partial overlap in which every point has an exact partner."""
    points, normals = sample_body_surface(t_pose_joints(), 6 * count, rng)
    front = np.einsum("nj,nj->n", normals, FRONT_EYE - points) > 0
    pick = rng.choice(np.flatnonzero(front), size=count, replace=False)
    both = np.einsum("nj,nj->n", normals[pick], SIDE_EYE - points[pick]) > 0
    return points[pick], points[pick][both]


def problem(
    seed: int, count: int = 3000, max_deg: float = 20.0, max_m: float = 0.2
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(source, target, true target_from_source, initial guess) for one seed."""
    rng = np.random.default_rng(seed)
    target, overlap = two_views(rng, count)
    truth = random_pose(rng, max_translation_m=2.0)
    source = transform_points(invert_pose(truth), overlap)
    return source, target, truth, near(rng, truth, max_deg, max_m)


# --- recovery ---------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_recovers_a_random_transform_on_noise_free_clouds(seed: int) -> None:
    source, target, truth, initial = problem(seed)
    assert pose_difference(initial, truth)[0] > 9.0  # really 10-20 degrees off
    result = icp(source, target, initial)
    assert_rigid(result.target_from_source)
    rot_err, trans_err = pose_difference(result.target_from_source, truth)
    assert rot_err < 0.1 and trans_err < 1.0, (rot_err, trans_err)
    assert result.converged
    assert result.rms_m < 1e-3
    assert result.kept_fraction == pytest.approx(0.8, abs=0.01)


@pytest.mark.parametrize("seed", range(4))
def test_recovers_a_random_transform_on_noisy_clouds(seed: int) -> None:
    source, target, truth, initial = problem(10 + seed)
    rng = np.random.default_rng(100 + seed)
    sigma = 0.003  # Kinect v2 axial noise at ~3.5 m, on both clouds
    noisy_source = source + rng.normal(0.0, sigma, source.shape)
    noisy_target = target + rng.normal(0.0, sigma, target.shape)
    result = icp(noisy_source, noisy_target, initial)
    assert_rigid(result.target_from_source)
    rot_err = pose_difference(result.target_from_source, truth)[0]
    err_mm = displacement_mm(result.target_from_source, truth, source)
    assert rot_err < 0.3 and err_mm < 3.0, (rot_err, err_mm)
    # Two independently noisy points lie sqrt(6) sigma apart (RMS, in 3-D); nearest
    # neighbours and trimming the worst fifth bring that down, but not below sigma.
    assert sigma < result.rms_m < np.sqrt(6.0) * sigma


@pytest.mark.parametrize("seed", range(3))
def test_trimming_ignores_twenty_percent_outliers_the_baseline_does_not(seed: int) -> None:
    source, target, truth, initial = problem(20 + seed, max_deg=10.0, max_m=0.1)
    rng = np.random.default_rng(200 + seed)
    count = source.shape[0] // 4  # 20% of the final cloud
    lo, hi = source.min(axis=0) - 0.2, source.max(axis=0) + 0.2
    polluted = np.concatenate([source, rng.uniform(lo, hi, (count, 3))])
    polluted = polluted[rng.permutation(polluted.shape[0])]

    trimmed = icp(polluted, target, initial, trim_fraction=0.25)
    assert_rigid(trimmed.target_from_source)
    rot_err, trans_err = pose_difference(trimmed.target_from_source, truth)
    assert rot_err < 0.1 and trans_err < 1.0, (rot_err, trans_err)

    plain = icp_baseline(polluted, target, initial, iterations=40)
    assert_rigid(plain.target_from_source)
    base_rot, base_trans = pose_difference(plain.target_from_source, truth)
    assert base_trans > 5.0 or base_rot > 0.5, (base_rot, base_trans)
    assert base_trans > 10.0 * trans_err


def test_max_correspondence_distance_drops_far_outliers_without_trimming() -> None:
    source, target, truth, initial = problem(30, max_deg=5.0, max_m=0.05)
    rng = np.random.default_rng(300)
    far = rng.uniform(-1.0, 1.0, (source.shape[0] // 4, 3)) + np.array([3.0, 0.0, 0.0])
    polluted = np.concatenate([source, transform_points(invert_pose(truth), far)])
    result = icp(polluted, target, initial, trim_fraction=0.0, max_correspondence_m=0.15)
    rot_err, trans_err = pose_difference(result.target_from_source, truth)
    assert rot_err < 0.1 and trans_err < 1.0
    assert result.kept_fraction == pytest.approx(0.8, abs=0.01)


def test_error_grows_gracefully_with_noise() -> None:
    sigmas_mm = (0.0, 2.0, 5.0, 10.0)
    errors = []
    for sigma_mm in sigmas_mm:
        per_seed = []
        for seed in range(3):
            source, target, truth, initial = problem(40 + seed, max_deg=10.0, max_m=0.1)
            rng = np.random.default_rng(400 + seed)
            noisy = source + rng.normal(0.0, sigma_mm / 1000.0, source.shape)
            result = icp(noisy, target + rng.normal(0.0, sigma_mm / 1000.0, target.shape), initial)
            per_seed.append(displacement_mm(result.target_from_source, truth, source))
        errors.append(float(np.mean(per_seed)))
    # Never collapses: the error stays a fraction of the noise (many points average it) ...
    for sigma_mm, err in zip(sigmas_mm, errors, strict=True):
        assert err < max(0.05, 0.5 * sigma_mm), (sigma_mm, err)
    # ... and grows with it (allowing a little non-monotone jitter between neighbours).
    assert errors[0] < errors[1] < errors[3]
    assert all(b > 0.7 * a for a, b in itertools.pairwise(errors))


# --- never a reflection -----------------------------------------------------------------------


def test_a_mirrored_cloud_gives_a_rotation_not_a_reflection() -> None:
    rng = np.random.default_rng(5)
    target, _ = two_views(rng, 2000)
    mirrored = target * np.array([-1.0, 1.0, 1.0])  # the best fit would be a reflection
    for initial in (None, random_pose(rng, 0.5)):
        result = icp(mirrored, target, initial, max_iterations=30)
        assert_rigid(result.target_from_source)
        plain = icp_baseline(mirrored, target, initial, iterations=10)
        assert_rigid(plain.target_from_source)


def test_planar_clouds_give_a_rotation_not_a_reflection() -> None:
    rng = np.random.default_rng(6)
    # An L-shaped planar patch (no symmetry), and its mirror image within the plane.
    grid = rng.uniform(0.0, 1.0, (1500, 2))
    grid = grid[(grid[:, 0] < 0.3) | (grid[:, 1] < 0.3)]
    patch = np.column_stack([grid, np.zeros(grid.shape[0])])
    mirror = patch * np.array([-1.0, 1.0, 1.0])
    for initial in (None, near(rng, np.eye(4), 20.0, 0.1)):
        result = icp(mirror, patch, initial)
        assert_rigid(result.target_from_source)
        assert result.rms_m > 0.005  # no rotation near these starts maps a mirror image
    # Within its plane a mirror image is a half turn about an in-plane axis: from near
    # that turn ICP finds it exactly, as a rotation.
    half_turn = np.diag([-1.0, 1.0, -1.0, 1.0])
    result = icp(mirror, patch, near(rng, half_turn, 10.0, 0.05))
    assert_rigid(result.target_from_source)
    assert result.rms_m < 1e-9
    assert pose_difference(result.target_from_source, half_turn)[0] < 1e-4


# --- the neighbour cache ----------------------------------------------------------------------


@pytest.mark.parametrize("limit", [np.inf, 0.05])
def test_cached_neighbours_are_exact_nearest_neighbours(limit: float) -> None:
    rng = np.random.default_rng(7)
    target, _ = two_views(rng, 3000)
    source = target[rng.choice(target.shape[0], 800, replace=False)] + rng.normal(0, 0.01, (800, 3))
    cache = _Neighbours(target, source.shape[0], limit)
    tree = cKDTree(target)
    which = slice(None)
    pose = np.eye(4)
    for k in range(12):
        # Big steps first, then small ones (where the cache skips most queries).
        pose = near(rng, np.eye(4), 3.0 * 0.5**k, 0.03 * 0.5**k) @ pose
        moved = transform_points(pose, source)
        dist, index = cache.match(which, moved)
        want_dist, want_index = tree.query(moved, distance_upper_bound=limit)
        found = np.isfinite(want_dist)
        np.testing.assert_array_equal(np.isfinite(dist), found)
        np.testing.assert_allclose(dist[found], want_dist[found], atol=1e-12)
        # Equal distances may name different points; the distances are what must agree.
        same = index[found] == want_index[found]
        assert same.mean() > 0.999


def test_coarse_points_reuse_the_full_cache() -> None:
    source, target, truth, initial = problem(8, count=15000, max_deg=5.0, max_m=0.05)
    result = icp(source, target, initial)
    assert result.converged
    assert pose_difference(result.target_from_source, truth)[1] < 1.0


# --- the baseline, inputs, timing ---------------------------------------------------------------


def test_baseline_recovers_a_small_offset_on_full_overlap() -> None:
    rng = np.random.default_rng(9)
    target, _ = two_views(rng, 2000)
    truth = random_pose(rng, 1.0)
    source = transform_points(invert_pose(truth), target)
    result = icp_baseline(source, target, near(rng, truth, 3.0, 0.03), iterations=40)
    assert isinstance(result, IcpResult)
    assert result.iterations == 40 and not result.converged and result.kept_fraction == 1.0
    rot_err, trans_err = pose_difference(result.target_from_source, truth)
    assert rot_err < 0.1 and trans_err < 1.0


def test_bad_inputs_are_refused_with_a_reason() -> None:
    cloud = np.random.default_rng(10).normal(size=(50, 3))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        icp(cloud[:, :2], cloud)
    with pytest.raises(ValueError, match="at least 3"):
        icp(cloud[:2], cloud)
    with pytest.raises(ValueError, match="non-finite"):
        icp(np.where(np.arange(50)[:, None] == 3, np.nan, cloud), cloud)
    with pytest.raises(ValueError, match="trim_fraction"):
        icp(cloud, cloud, trim_fraction=1.0)
    with pytest.raises(ValueError, match="4x4"):
        icp(cloud, cloud, initial=np.eye(3))
    with pytest.raises(ValueError, match="max_correspondence_m"):
        icp(cloud, cloud, max_correspondence_m=0.0)
    with pytest.raises(DegenerateGeometryError, match="max_correspondence_m"):
        icp(cloud, cloud + 5.0, max_correspondence_m=0.1)
    line = np.outer(np.linspace(0.0, 1.0, 30), [1.0, 2.0, 3.0])
    with pytest.raises(DegenerateGeometryError):
        icp(line, line)


def test_benchmark_clouds_and_timing() -> None:
    source, target, truth = benchmark_clouds(n_points=2000, seed=1)
    assert source.shape == target.shape == (2000, 3)
    assert pose_difference(truth, np.eye(4)) == pytest.approx((10.0, 100.0), rel=1e-6)
    out = time_icp(n_points=2000, repeats=1, seed=1)
    assert set(out) >= {"fast_ms", "baseline_ms", "speedup", "fast_iterations"}
    assert out["fast_ms"] > 0 and out["baseline_ms"] > 0
    assert out["speedup"] == pytest.approx(out["baseline_ms"] / out["fast_ms"])
    assert out["fast_rotation_error_deg"] < 0.2 and out["fast_translation_error_mm"] < 2.0
