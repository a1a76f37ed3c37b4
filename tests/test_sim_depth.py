"""Depth rendering, the Kinect v2 noise model and the calibration wand of the simulator."""

from __future__ import annotations

import numpy as np
import pytest

from capture.camera import depth_to_points, project_points
from capture.frames import KINECT_V2_DEPTH
from capture.layout import look_at_pose
from capture.poses import t_pose_joints
from capture.sim.body import Capsules, body_capsules
from capture.sim.depth import (
    DEFAULT_ROOM,
    GRAZING_LIMIT_RAD,
    LABEL_BODY,
    LABEL_ROOM,
    LABEL_WAND,
    Room,
    apply_kinect_noise,
    axial_noise_sigma_mm,
    background_depth,
    edge_pixels,
    render_depth,
)
from capture.sim.wand import (
    WandPose,
    WandVolume,
    scripted_wand_path,
)
from capture.skeleton import Joint as J

K = KINECT_V2_DEPTH


def sphere(centre: tuple[float, float, float], radius: float) -> Capsules:
    c = np.array([centre], dtype=np.float64)
    return Capsules(c, c.copy(), np.array([radius]), ((),), ("sphere",))


def facing_wall_pose(distance_m: float) -> tuple[np.ndarray, Room]:
    """A sensor at the centre of a room whose -z wall is ``distance_m`` in front of it."""
    pose = look_at_pose(np.array([0.0, 1.5, 0.0]), np.array([0.0, 1.5, -1.0]))
    return pose, Room(half_size_m=distance_m)


def to_sensor(world_from_sensor: np.ndarray, points: np.ndarray) -> np.ndarray:
    inv = np.linalg.inv(world_from_sensor)
    return points @ inv[:3, :3].T + inv[:3, 3]


# --- projection -----------------------------------------------------------------------------


def test_projection_left_is_left_and_up_is_up() -> None:
    uv = project_points(np.array([[0.5, 0.0, 2.0], [-0.5, 0.0, 2.0], [0.0, 0.4, 2.0]]), K)
    assert uv[0, 0] < K.width / 2 < uv[1, 0]  # sensor's left -> left half of the image
    assert uv[2, 1] < K.height / 2  # above the axis -> upper half
    assert uv[0, 0] == pytest.approx(K.cx - K.fx * 0.25)
    assert uv[2, 1] == pytest.approx(K.cy - K.fy * 0.2)


def test_rendered_sphere_on_the_left_is_in_the_left_half() -> None:
    render = render_depth(np.eye(4), K, sphere((0.6, 0.0, 2.0), 0.15), None, room=None)
    cols = np.nonzero(render.label == LABEL_BODY)[1]
    assert cols.size > 100
    assert cols.max() < K.width / 2


def test_depth_to_points_inverts_the_projection() -> None:
    depth = np.zeros((K.height, K.width), dtype=np.uint16)
    depth[10, 20] = 1234
    depth[400, 500] = 4321
    points = depth_to_points(depth, K)
    assert points.dtype == np.float32 and points.shape == (2, 3)
    np.testing.assert_allclose(points[:, 2], [1.234, 4.321], atol=1e-6)
    np.testing.assert_allclose(project_points(points, K), [[20, 10], [500, 400]], atol=1e-3)
    with pytest.raises(ValueError, match="depth image"):
        depth_to_points(np.zeros((10, 10), dtype=np.uint16), K)


# --- rendering ------------------------------------------------------------------------------


def test_sphere_depth_at_its_centre_pixel_is_exact() -> None:
    pose = look_at_pose(np.array([0.3, 1.2, 2.4]), np.array([0.0, 1.0, 0.0]))
    row, col, distance, radius = 205, 255, 2.3, 0.12
    ray = np.array([(K.cx - col) / K.fx, (K.cy - row) / K.fy, 1.0])
    centre_in_sensor = distance * ray / np.linalg.norm(ray)  # on that pixel's ray
    centre = pose[:3, :3] @ centre_in_sensor + pose[:3, 3]
    render = render_depth(pose, K, sphere(tuple(centre), radius), None, DEFAULT_ROOM)
    expected_z = (distance - radius) / np.linalg.norm(ray)
    assert render.label[row, col] == LABEL_BODY
    assert abs(float(render.depth_m[row, col]) - expected_z) < 1e-3
    assert float(render.incidence_rad[row, col]) < 1e-3  # the ray meets the sphere head-on


def test_capsule_side_is_hit_with_the_right_depth_and_normal() -> None:
    # A vertical capsule straight ahead: the ray through the image centre meets its side.
    caps = Capsules(
        np.array([[0.0, -0.5, 2.0]]), np.array([[0.0, 0.5, 2.0]]), np.array([0.1]), ((),), ("c",)
    )
    render = render_depth(np.eye(4), K, caps, None, room=None)
    row, col = round(K.cy), round(K.cx)
    x = (K.cx - col) / K.fx  # the ray's slope is tiny: the hit is ~0.1 m before the axis
    assert float(render.depth_m[row, col]) == pytest.approx(1.9, abs=2e-3)
    assert float(render.incidence_rad[row, col]) < 0.05 + abs(x) * 20
    rows = np.nonzero(render.label[:, col] == LABEL_BODY)[0]
    # 1.0 m long plus the caps, seen at 1.9-2.0 m: about 1.2 / 2 * fy rows.
    assert 0.55 * K.fy < rows.size < 0.65 * K.fy


def test_room_floor_and_walls_are_where_they_should_be() -> None:
    pose, room = facing_wall_pose(3.0)
    render = render_depth(pose, K, None, None, room)
    centre = render.depth_m[round(K.cy), round(K.cx)]
    assert float(centre) == pytest.approx(3.0, abs=1e-4)
    assert (render.label == LABEL_ROOM).all()
    # The bottom rows see the floor, 1.5 m down: z = 1.5 fy / (row - cy).
    row = K.height - 1
    assert float(render.depth_m[row, round(K.cx)]) == pytest.approx(
        1.5 * K.fy / (row - K.cy), rel=1e-5
    )
    assert render.surface_id[row, round(K.cx)] != render.surface_id[round(K.cy), round(K.cx)]


def test_sensor_outside_the_room_is_an_error() -> None:
    pose = look_at_pose(np.array([0.0, 1.0, 5.0]), np.array([0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match="outside the room"):
        render_depth(pose, K, None, None, DEFAULT_ROOM)


def test_body_render_at_front_sensor() -> None:
    pose = look_at_pose(np.array([0.0, 1.1, 2.5]), np.array([0.0, 0.85, 0.0]))
    joints = t_pose_joints()
    render = render_depth(pose, K, body_capsules(joints), None, DEFAULT_ROOM)
    body = render.label == LABEL_BODY
    assert 5_000 < body.sum() < 30_000
    assert render.depth_m[body].min() > 2.2 and render.depth_m[body].max() < 2.7
    # The head is where the projection says it is.
    uv = project_points(to_sensor(pose, joints[[J.Head]]), K)[0]
    assert body[round(uv[1]), round(uv[0])]
    # The left hand (+x in the world) is on the image's right: the sensor faces the body.
    uv_left = project_points(to_sensor(pose, joints[[J.HandLeft]]), K)[0]
    assert uv_left[0] > K.cx


# --- noise ----------------------------------------------------------------------------------


def test_axial_noise_formula_matches_the_published_figures() -> None:
    sigma = axial_noise_sigma_mm(np.array([1.0, 2.0, 3.0, 4.0]), np.zeros(4))
    np.testing.assert_allclose(sigma, [1.3, 1.7, 2.7, 4.3], atol=1e-9)
    slanted = axial_noise_sigma_mm(2.0, np.deg2rad(60.0))
    assert float(slanted) == pytest.approx(1.7 + 0.1 * 2**1.5 * 4.0, rel=1e-6)


@pytest.mark.parametrize("distance_m", [1.0, 2.0, 3.0, 4.0])
def test_empirical_noise_on_a_facing_wall(distance_m: float) -> None:
    pose, room = facing_wall_pose(distance_m)
    render = render_depth(pose, K, None, None, room)
    noisy = apply_kinect_noise(render, K, np.random.default_rng(int(distance_m)))
    r0, c0 = round(K.cy), round(K.cx)
    win = (slice(r0 - 100, r0 + 100), slice(c0 - 100, c0 + 100))
    measured = noisy[win].astype(np.float64)
    truth_mm = render.depth_m[win].astype(np.float64) * 1000.0
    ok = measured > 0
    assert ok.mean() > 0.99  # only the random dropouts
    err = measured[ok] - truth_mm[ok]
    sigma = axial_noise_sigma_mm(render.depth_m[win], render.incidence_rad[win])
    expected = np.sqrt(np.mean(sigma**2))
    assert abs(float(np.mean(err))) < 0.1
    assert float(np.std(err)) == pytest.approx(float(expected), rel=0.15)
    assert float(expected) == pytest.approx(float(axial_noise_sigma_mm(distance_m, 0.0)), rel=0.03)


def test_no_return_at_grazing_incidence_or_out_of_range() -> None:
    # Low sensor looking almost along the floor of a big room.
    pose = look_at_pose(np.array([0.0, 0.4, 0.0]), np.array([0.0, 0.3, -3.0]))
    render = render_depth(pose, K, None, None, Room(half_size_m=6.0))
    noisy = apply_kinect_noise(render, K, np.random.default_rng(7))
    z = render.depth_m
    grazing = (z > 0) & (render.incidence_rad > GRAZING_LIMIT_RAD)
    assert grazing.sum() > 1000
    assert (noisy[grazing] == 0).all()
    far = z > K.max_range_m + 0.05
    assert far.sum() > 1000 and (noisy[far] == 0).all()
    fine = (z > 0.6) & (z < 4.4) & (render.incidence_rad < np.deg2rad(70.0)) & ~edge_pixels(render)
    assert fine.sum() > 10_000
    assert (noisy[fine] > 0).mean() > 0.99


def test_flying_pixels_at_a_body_edge_and_not_on_a_flat_wall() -> None:
    pose, room = facing_wall_pose(3.0)
    ball = sphere((0.0, 1.5, -1.5), 0.2)
    render = render_depth(pose, K, ball, None, room)
    edges = edge_pixels(render)
    noisy = apply_kinect_noise(render, K, np.random.default_rng(11)).astype(np.float64) / 1000
    # The sphere is 1.3-1.5 m away and the wall 3.0 m: depths in between are mixed pixels
    # (the floor, in the bottom rows, is left out: it does lie in between).
    sphere_or_wall = (render.label == LABEL_BODY) | (render.depth_m > 2.99)
    mixed = sphere_or_wall & (noisy > 1.6) & (noisy < 2.9)
    assert mixed.sum() > 50
    assert edges[mixed].all()
    assert 0.2 < mixed.sum() / edges.sum() < 0.6  # FLYING_PIXEL_PROB of the edge, less drops

    flat = render_depth(pose, K, None, None, room)
    assert not edge_pixels(flat).any()
    flat_noisy = apply_kinect_noise(flat, K, np.random.default_rng(11)).astype(np.float64)
    valid = flat_noisy > 0
    err = flat_noisy[valid] - flat.depth_m[valid] * 1000.0
    sigma = axial_noise_sigma_mm(flat.depth_m[valid], flat.incidence_rad[valid])
    assert np.abs(err / sigma).max() < 6.0  # noise only (6 sigma), no flying pixels


def test_noise_is_repeatable_with_the_same_seed() -> None:
    pose, room = facing_wall_pose(2.0)
    render = render_depth(pose, K, sphere((0.2, 1.4, -1.0), 0.1), None, room)
    a = apply_kinect_noise(render, K, np.random.default_rng(5))
    b = apply_kinect_noise(render, K, np.random.default_rng(5))
    c = apply_kinect_noise(render, K, np.random.default_rng(6))
    assert a.dtype == np.uint16 and a.shape == (K.height, K.width)
    np.testing.assert_array_equal(a, b)
    assert (a != c).any()


def test_background_frame_has_no_body() -> None:
    pose, room = facing_wall_pose(3.0)  # a wall within range behind the body
    body_caps = body_capsules(t_pose_joints(root_xz_m=(0.0, -1.5)))
    with_body = render_depth(pose, K, body_caps, None, room)
    empty = render_depth(pose, K, None, None, room)
    background = background_depth(pose, K, room, np.random.default_rng(2))
    np.testing.assert_array_equal(
        background, apply_kinect_noise(empty, K, np.random.default_rng(2))
    )
    body = (with_body.label == LABEL_BODY) & (background > 0)
    assert body.sum() > 5000
    room_mm = empty.depth_m[body].astype(np.float64) * 1000
    assert np.abs(background[body] - room_mm).max() < 30  # the room, up to noise
    body_mm = with_body.depth_m[body].astype(np.float64) * 1000
    assert (background[body] - body_mm).min() > 100  # nowhere near the body's depth


# --- the wand -------------------------------------------------------------------------------


def test_wand_cube_is_visible_at_its_tip() -> None:
    pose = look_at_pose(np.array([0.0, 1.2, 2.5]), np.array([0.0, 1.0, 0.0]))
    wand = WandPose(
        tip_in_world=np.array([0.2, 1.3, 0.3]), stick_direction=np.array([0.3, -1.0, -0.2])
    )
    render = render_depth(pose, K, None, wand, DEFAULT_ROOM)
    tip_in_sensor = to_sensor(pose, wand.tip_in_world[None])[0]
    u, v = project_points(tip_in_sensor[None], K)[0]
    row, col = round(v), round(u)
    assert render.label[row, col] == LABEL_WAND
    z = float(render.depth_m[row, col])
    half_diagonal = wand.cube_edge_m * np.sqrt(3) / 2
    assert tip_in_sensor[2] - half_diagonal - 1e-3 < z < tip_in_sensor[2]
    # About a 5 cm cube seen at ~2.2 m: 8 px across, so 50-200 px including the stick.
    wand_px = int((render.label == LABEL_WAND).sum())
    assert 50 < wand_px < 250
    # The stick runs down from the cube toward the hand.
    hand_uv = project_points(to_sensor(pose, wand.hand_in_world[None]), K)[0]
    mid = 0.5 * (np.array([u, v]) + hand_uv)
    r, c = round(mid[1]), round(mid[0])
    assert (render.label[r - 1 : r + 2, c - 1 : c + 2] == LABEL_WAND).any()


def test_wand_pose_normalises_and_has_an_orthonormal_cube() -> None:
    wand = WandPose(np.zeros(3), np.array([0.0, -2.0, 0.0]))
    np.testing.assert_allclose(wand.stick_direction, [0, -1, 0])
    axes = wand.cube_axes()
    np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(axes[:, 0], wand.stick_direction)
    np.testing.assert_allclose(wand.hand_in_world, [0, -wand.stick_length_m, 0])
    with pytest.raises(ValueError, match="finite"):
        WandPose(np.zeros(3), np.zeros(3))


def test_wand_path_is_seeded_smooth_and_sweeps_the_volume() -> None:
    duration = 15.0
    volume = WandVolume()
    path = scripted_wand_path(duration, np.random.default_rng(1))
    again = scripted_wand_path(duration, np.random.default_rng(1))
    other = scripted_wand_path(duration, np.random.default_rng(2))
    t = np.linspace(0.0, duration, int(duration * 120) + 1)
    tips = path.tip_positions(t)
    np.testing.assert_array_equal(tips, again.tip_positions(t))
    assert np.abs(tips - other.tip_positions(t)).max() > 0.1
    assert np.abs(tips[:, 0]).max() < volume.half_x_m and np.abs(tips[:, 2]).max() < volume.half_z_m
    assert tips[:, 1].min() > volume.y_min_m and tips[:, 1].max() < volume.y_max_m
    extent = tips.max(axis=0) - tips.min(axis=0)
    size = np.array([2 * volume.half_x_m, volume.y_max_m - volume.y_min_m, 2 * volume.half_z_m])
    assert (extent > 0.6 * size).all()
    speed = np.linalg.norm(np.diff(tips, axis=0), axis=1) * 120
    assert speed.max() < 1.05
    assert 0.4 < speed.mean() < 0.9
    assert np.percentile(speed, 10) > 0.25
    coarse = path.tip_positions(np.arange(0.0, duration, 1 / 30))
    accel = np.linalg.norm(np.diff(coarse, 2, axis=0), axis=1) * 30**2
    assert accel.max() < 15.0  # a waving arm, not a jerk
    pose = path.pose_at(4.2)
    np.testing.assert_allclose(pose.tip_in_world, path.tip_positions([4.2])[0])


def test_wand_stick_points_down_toward_the_hand_above_the_floor() -> None:
    path = scripted_wand_path(15.0, np.random.default_rng(4))
    t = np.linspace(0.0, 15.0, 601)
    tips = path.tip_positions(t)
    dirs = path.stick_directions(t)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    hands = tips + path.stick_length_m * dirs
    assert hands[:, 1].min() > 0.1
    high = tips[:, 1] > 1.0
    assert high.any() and (dirs[high, 1] < -0.5).all()
    # Outside the sweep the wand rests at its end poses.
    np.testing.assert_allclose(path.tip_positions([20.0]), path.tip_positions([15.0]))


def test_rendered_surfaces_back_project_onto_themselves() -> None:
    pose, room = facing_wall_pose(3.0)
    centre_world = np.array([0.3, 1.4, -1.8])
    radius = 0.15
    render = render_depth(pose, K, sphere(tuple(centre_world), radius), None, room)
    noisy = apply_kinect_noise(render, K, np.random.default_rng(9))
    clean = ~edge_pixels(render)  # leave out the mixed pixels of the silhouette

    on_sphere = np.where((render.label == LABEL_BODY) & clean, noisy, 0).astype(np.uint16)
    points = depth_to_points(on_sphere, K).astype(np.float64)
    assert points.shape[0] > 2000
    centre = to_sensor(pose, centre_world[None])[0]
    off = np.linalg.norm(points - centre, axis=1) - radius
    # Axial noise of ~2 mm moves a point along its ray, i.e. about as much off the surface
    # near the middle and less toward the rim.
    assert abs(float(np.median(off))) < 1e-3
    assert float(np.percentile(np.abs(off), 99)) < 0.01

    on_wall = np.where((render.depth_m > 2.99) & clean, noisy, 0).astype(np.uint16)
    wall = depth_to_points(on_wall, K).astype(np.float64)
    wall_world = wall @ pose[:3, :3].T + pose[:3, 3]
    sigma_m = float(axial_noise_sigma_mm(3.0, 0.0)) / 1000
    assert abs(float(np.mean(wall_world[:, 2])) + 3.0) < 1e-4
    assert float(np.std(wall_world[:, 2])) < 1.5 * sigma_m
