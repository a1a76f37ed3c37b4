"""Point-cloud steps of the capture method, on synthetic arrays and rendered depth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from capture.calibration.pointcloud import (
    BACKGROUND_THRESHOLD_MM,
    EDGE_THRESHOLD_MM,
    FLOOR_MARGIN_M,
    FOOT_JOINT_ABOVE_FLOOR_M,
    body_cloud,
    edge_noise_mask,
    fit_floor_plane,
    fit_plane_lstsq,
    floor_height_from_feet,
    foreground_mask,
    level_cloud,
    plane_normal_rotation,
    remove_floor,
    rotation_between,
    up_rotation,
    voxel_downsample,
    voxel_downsample_size,
    voxel_size_for_count,
)
from capture.camera import depth_to_points
from capture.frames import KINECT_V2_DEPTH
from capture.geometry import invert_pose, transform_points
from capture.layout import look_at_pose
from capture.poses import t_pose_joints
from capture.rigid import DegenerateGeometryError
from capture.sim.body import Capsules, body_capsules
from capture.sim.depth import (
    DEFAULT_ROOM,
    LABEL_BODY,
    LABEL_ROOM,
    SURFACE_FLOOR,
    DepthRender,
    apply_kinect_noise,
    background_depth,
    edge_pixels,
    render_depth,
)
from capture.skeleton import Joint as J

K = KINECT_V2_DEPTH
FEET = [J.FootLeft, J.FootRight, J.AnkleLeft, J.AnkleRight]


@dataclass(frozen=True)
class Scene:
    """A T-pose 2.5 m in front of a tilted sensor: exact render, noisy frame, background."""

    world_from_sensor: np.ndarray
    capsules: Capsules
    joints_in_sensor: np.ndarray
    render: DepthRender
    depth_mm: np.ndarray
    background_mm: np.ndarray

    @property
    def up_in_sensor(self) -> np.ndarray:
        return np.asarray(self.world_from_sensor[:3, :3].T @ np.array([0.0, 1.0, 0.0]))

    def to_world(self, points: np.ndarray) -> np.ndarray:
        return transform_points(self.world_from_sensor, points)


@pytest.fixture(scope="module")
def scene() -> Scene:
    rng = np.random.default_rng(2017)
    # A front sensor 1.2 m high looking at the body's middle: tilted down ~8 degrees.
    pose = look_at_pose(np.array([0.0, 1.2, 2.5]), np.array([0.0, 0.85, 0.0]), roll_deg=2.0)
    joints = t_pose_joints()
    caps = body_capsules(joints)
    render = render_depth(pose, K, caps, None, DEFAULT_ROOM)
    return Scene(
        world_from_sensor=pose,
        capsules=caps,
        joints_in_sensor=transform_points(invert_pose(pose), joints),
        render=render,
        depth_mm=apply_kinect_noise(render, K, rng),
        background_mm=background_depth(pose, K, DEFAULT_ROOM, rng),
    )


def surface_gap_m(points_in_world: np.ndarray, caps: Capsules) -> np.ndarray:
    """Signed distance of each point to the body surface (negative inside)."""
    gap = np.full(points_in_world.shape[0], np.inf)
    for a, b, radius in zip(caps.a, caps.b, caps.radius, strict=True):
        ab = b - a
        t = np.clip((points_in_world - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        dist = np.linalg.norm(points_in_world - (a + t[:, None] * ab), axis=1) - radius
        gap = np.minimum(gap, dist)
    return gap


# --- background subtraction -------------------------------------------------------------------


def test_foreground_rules_on_single_pixels() -> None:
    background = np.array([[3000, 3000, 3000, 3000, 0, 0]], dtype=np.uint16)
    depth = np.array([[2000, 3000 - BACKGROUND_THRESHOLD_MM, 3100, 0, 1500, 0]], dtype=np.uint16)
    np.testing.assert_array_equal(
        foreground_mask(depth, background), [[True, False, False, False, True, False]]
    )
    # The threshold is strict: nearer by exactly t_B is still background.
    assert foreground_mask(depth, background, t_b_mm=BACKGROUND_THRESHOLD_MM - 1)[0, 1]
    with pytest.raises(ValueError, match="same size"):
        foreground_mask(depth, background[:, :3])


def test_foreground_holds_the_body_and_almost_no_room(scene: Scene) -> None:
    fg = foreground_mask(scene.depth_mm, scene.background_mm)
    returns = scene.depth_mm > 0
    body = (scene.render.label == LABEL_BODY) & returns
    room = (scene.render.label == LABEL_ROOM) & returns & ~edge_pixels(scene.render)
    assert (fg & body).sum() > 0.99 * body.sum()
    # What leaks is far floor at grazing incidence (noise 20-30 mm) ...
    assert (fg & room).sum() < 0.015 * room.sum()
    # ... and, nearer, only pixels where the saved background had a dropout.
    near = room & (scene.depth_mm < 2500)
    leaked = fg & near
    assert leaked.sum() < 0.005 * near.sum()
    assert np.all(scene.background_mm[leaked] == 0)
    # Both kinds are isolated specks: the edge-noise step removes them.
    kept = edge_noise_mask(np.where(fg, scene.depth_mm, 0))
    assert (kept & room).sum() < 1e-3 * room.sum()


# --- edge noise -------------------------------------------------------------------------------


def test_a_flying_pixel_and_a_speck_go_their_neighbours_stay() -> None:
    depth = np.zeros((9, 9), dtype=np.uint16)
    depth[1:6, 1:6] = 2500  # a flat patch
    depth[3, 3] = 3400  # a mixed pixel in its middle
    depth[7, 7] = 2500  # a lone speck
    keep = edge_noise_mask(depth)
    assert not keep[3, 3] and not keep[7, 7]
    patch = np.zeros_like(keep)
    patch[1:6, 1:6] = True
    patch[3, 3] = False
    np.testing.assert_array_equal(keep, patch)  # the flying pixel's neighbours survive it
    # A slanted surface (depth steps under t_N per pixel) is kept whole inside.
    ramp = np.tile(2000 + (EDGE_THRESHOLD_MM - 5) * np.arange(8, dtype=np.uint16), (6, 1))
    assert edge_noise_mask(ramp)[1:-1, 1:-1].all()


def test_edge_rejection_removes_flying_pixels_and_keeps_the_body(scene: Scene) -> None:
    fg = foreground_mask(scene.depth_mm, scene.background_mm)
    masked = np.where(fg, scene.depth_mm, 0)
    keep = edge_noise_mask(masked)
    truth_mm = scene.render.depth_m.astype(np.float64) * 1000.0
    off_surface = fg & (np.abs(scene.depth_mm - truth_mm) > 30.0)
    on_body = fg & (scene.render.label == LABEL_BODY) & ~off_surface
    assert off_surface.sum() > 500  # the silhouette really has flying pixels
    assert (keep & off_surface).sum() < 0.05 * off_surface.sum()
    assert (keep & on_body).sum() > 0.9 * on_body.sum()


# --- floor removal ----------------------------------------------------------------------------


def test_floor_points_near_the_feet_are_removed(scene: Scene) -> None:
    # All returns (no background subtraction), so the floor around the feet is there.
    points = depth_to_points(scene.depth_mm, K).astype(np.float64)
    rows, cols = np.nonzero(scene.depth_mm)
    # Floor pixels off the depth edges (edge pixels may be mixed: between foot and floor).
    is_floor = (scene.render.surface_id == SURFACE_FLOOR) & ~edge_pixels(scene.render)
    is_floor = is_floor[rows, cols]
    is_body = scene.render.label[rows, cols] == LABEL_BODY
    feet = scene.joints_in_sensor[FEET]
    world = scene.to_world(points)
    near_feet = np.linalg.norm(world[:, [0, 2]], axis=1) < 0.5
    kept = remove_floor(points, scene.up_in_sensor, foot_joints=feet)
    kept_world = scene.to_world(kept)
    assert np.all(kept_world[:, 1] >= FLOOR_MARGIN_M - 1e-6)
    kept_set = {tuple(p) for p in np.round(kept, 9)}
    survived = np.array([tuple(p) in kept_set for p in np.round(points, 9)])
    assert (near_feet & is_floor).sum() > 100
    assert not np.any(survived & near_feet & is_floor)
    assert np.all(survived[is_body & (world[:, 1] > 0.05)])


def test_floor_height_from_the_feet_and_refusals() -> None:
    up = np.array([0.0, 1.0, 0.0])
    feet = np.array([[0.1, 0.05, 0.0], [-0.1, 0.07, 0.0], [np.nan, np.nan, np.nan]])
    assert floor_height_from_feet(feet, up) == pytest.approx(0.05 - FOOT_JOINT_ABOVE_FLOOR_M)
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.5, 0.0]])
    np.testing.assert_array_equal(remove_floor(points, up, floor_height_m=0.0), points[1:])
    with pytest.raises(ValueError, match="exactly one"):
        remove_floor(points, up)
    with pytest.raises(ValueError, match="no finite foot joint"):
        remove_floor(points, up, foot_joints=np.full((2, 3), np.nan))


# --- voxel sampling ---------------------------------------------------------------------------


def test_voxel_sampling_reaches_the_target_count(scene: Scene) -> None:
    dense = depth_to_points(scene.depth_mm, K).astype(np.float64)  # the whole room
    assert dense.shape[0] > 5 * 15_000
    sampled = voxel_downsample(dense)
    assert abs(sampled.shape[0] - 15_000) <= 1_500
    for target in (2_000, 40_000):
        assert abs(voxel_downsample(dense, target).shape[0] - target) <= 0.1 * target
    few = dense[:100]
    np.testing.assert_array_equal(voxel_downsample(few, 1000), few)


def test_each_sampled_point_is_its_voxel_mean() -> None:
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.5, 0.5, (3000, 3)) * np.array([1.0, 2.0, 0.3])
    edge = 0.1
    out = voxel_downsample_size(points, edge)
    cells: dict[tuple[int, ...], list[np.ndarray]] = {}
    for p, c in zip(points, np.floor((points - points.min(axis=0)) / edge), strict=True):
        cells.setdefault(tuple(c.astype(int)), []).append(p)
    want = np.array(sorted(np.mean(v, axis=0).tolist() for v in cells.values()))
    assert out.shape == want.shape
    np.testing.assert_allclose(np.array(sorted(out.tolist())), want, atol=1e-12)
    # The searched edge gives the same points as asking for that edge directly.
    edge_for_500 = voxel_size_for_count(points, 500)
    np.testing.assert_array_equal(
        voxel_downsample(points, 500), voxel_downsample_size(points, edge_for_500)
    )


# --- rotations and planes ---------------------------------------------------------------------


def test_up_rotation_puts_the_spine_on_plus_y() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        base = rng.normal(size=3)
        mid = base + rng.normal(size=3)
        rot = up_rotation(base, mid)
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
        assert np.linalg.det(rot) == pytest.approx(1.0)
        spine = (mid - base) / np.linalg.norm(mid - base)
        np.testing.assert_allclose(rot @ spine, [0.0, 1.0, 0.0], atol=1e-12)
    # Upside down: a half turn, still a rotation.
    rot = up_rotation([0.0, 1.0, 0.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(rot @ [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation_between([1.0, 0.0, 0.0], [1.0, 0.0, 0.0]), np.eye(3))


def test_levelling_a_tilted_sensors_cloud(scene: Scene) -> None:
    base, mid = scene.joints_in_sensor[J.SpineBase], scene.joints_in_sensor[J.SpineMid]
    rot = up_rotation(base, mid)
    # The T-pose spine is vertical, so the sensor's view of world up goes onto +y.
    np.testing.assert_allclose(rot @ scene.up_in_sensor, [0.0, 1.0, 0.0], atol=1e-9)
    levelled = level_cloud(scene.joints_in_sensor, base, mid)
    np.testing.assert_allclose(levelled, scene.joints_in_sensor @ rot.T)
    heights = levelled[:, 1] - levelled[J.FootLeft, 1]
    world_heights = t_pose_joints()[:, 1] - t_pose_joints()[J.FootLeft, 1]
    np.testing.assert_allclose(heights, world_heights, atol=1e-9)


def test_least_squares_plane_recovers_a_known_plane() -> None:
    rng = np.random.default_rng(5)
    xy = rng.uniform(-0.5, 0.5, (2000, 2))
    a, b, c = 0.3, -0.2, 2.5
    z = a * xy[:, 0] + b * xy[:, 1] + c + rng.normal(0.0, 0.002, 2000)
    plane = fit_plane_lstsq(np.column_stack([xy, z]))
    fitted_a, fitted_b, fitted_c = plane
    assert fitted_a == pytest.approx(a, abs=0.002)
    assert fitted_b == pytest.approx(b, abs=0.002)
    assert fitted_c == pytest.approx(c, abs=0.001)
    normal = plane.normal
    assert np.linalg.norm(normal) == pytest.approx(1.0)
    np.testing.assert_allclose(np.cross(normal, [a, b, -1.0]), 0.0, atol=0.005)
    assert normal[2] < 0  # toward a sensor at the origin
    with pytest.raises(DegenerateGeometryError):
        fit_plane_lstsq(np.outer(np.arange(5.0), [1.0, 1.0, 0.0]))


def test_plane_normal_rotation_aligns_the_normals() -> None:
    rng = np.random.default_rng(6)

    def patch(normal: np.ndarray, centre: np.ndarray) -> np.ndarray:
        e1 = np.cross(normal, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(normal, e1)
        uv = rng.uniform(-0.4, 0.4, (800, 2))
        return np.asarray(centre + uv[:, :1] * e1 + uv[:, 1:] * e2)

    # Each patch faces its own sensor (at the origin) but tilted differently.
    n_source = np.array([0.3, 0.1, -1.0]) / np.linalg.norm([0.3, 0.1, -1.0])
    n_target = np.array([-0.4, -0.2, -1.0]) / np.linalg.norm([-0.4, -0.2, -1.0])
    source = patch(n_source, np.array([0.1, 0.0, 2.5]))
    target = patch(n_target, np.array([-0.2, 0.1, 2.2]))
    rot = plane_normal_rotation(source, target)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(rot @ n_source, n_target, atol=1e-9)
    # Minimal: it turns about the axis perpendicular to both normals, by their angle.
    angle = np.degrees(np.arccos(n_source @ n_target))
    assert np.degrees(np.arccos((np.trace(rot) - 1.0) / 2.0)) == pytest.approx(angle)
    # The normals' signs do not depend on which side of the plane the points' order gives.
    np.testing.assert_allclose(plane_normal_rotation(source[::-1], target), rot, atol=1e-9)


def test_floor_plane_of_a_rendered_empty_room(scene: Scene) -> None:
    points = depth_to_points(scene.background_mm, K).astype(np.float64)
    normal, offset = fit_floor_plane(points, [0.0, 1.0, 0.0], np.random.default_rng(7))
    assert np.linalg.norm(normal) == pytest.approx(1.0)
    normal_w = scene.world_from_sensor[:3, :3] @ normal
    offset_w = offset + normal_w @ scene.world_from_sensor[:3, 3]
    assert np.degrees(np.arccos(min(1.0, normal_w[1]))) < 0.5
    assert abs(offset_w) < 0.01
    # The sensor's height above the floor is the negative offset.
    assert -offset == pytest.approx(scene.world_from_sensor[1, 3], abs=0.01)
    with pytest.raises(DegenerateGeometryError, match="up hint"):
        fit_floor_plane(points, [1.0, 0.0, 0.0], np.random.default_rng(7), max_tilt_deg=1.0)


# --- the whole per-sensor pipeline ------------------------------------------------------------


def test_body_cloud_lies_on_the_body(scene: Scene) -> None:
    cloud = body_cloud(scene.depth_mm, scene.background_mm, K)
    assert 8_000 < cloud.shape[0] <= 15_000  # one sensor sees fewer than 15,000 pixels
    gap = surface_gap_m(scene.to_world(cloud), scene.capsules)
    assert np.mean(np.abs(gap) < 0.02) > 0.995


def test_body_cloud_with_feet_spine_and_sampling(scene: Scene) -> None:
    feet = scene.joints_in_sensor[FEET]
    spine = (scene.joints_in_sensor[J.SpineBase], scene.joints_in_sensor[J.SpineMid])
    cloud = body_cloud(
        scene.depth_mm, scene.background_mm, K, feet, scene.up_in_sensor, target_count=5_000
    )
    assert abs(cloud.shape[0] - 5_000) <= 500
    assert np.all(scene.to_world(cloud)[:, 1] >= FLOOR_MARGIN_M - 1e-6)
    levelled = body_cloud(
        scene.depth_mm, scene.background_mm, K, feet, target_count=5_000, spine_in_sensor=spine
    )
    # Up taken from the spine, then rotated to it: the same cloud, levelled.
    np.testing.assert_allclose(levelled, level_cloud(cloud, *spine), atol=1e-9)
