"""The paper's posture reconstruction: each stage on constructed cases, then a real clip."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from capture.arrays import FloatArray
from capture.fusion.model import Fuser, MeanFuser, ReferenceModel, SensorView
from capture.fusion.paper import (
    TORSO_INLIER_RADIUS_M,
    TRIANGLE_TOLERANCE,
    PaperFuser,
    PaperFuserError,
    assign_sides,
    choose_center,
    least_rotation,
    robust_mean,
    triangle_sides,
    two_means,
)
from capture.layout import load_layout
from capture.poses import standing_pose, t_pose_with_bones
from capture.sim.synced import synced_views
from capture.skeleton import (
    BONES,
    INFERRED,
    JOINT_COUNT,
    NOT_TRACKED,
    RECONSTRUCTION_JOINTS,
    TRACKED,
    bone_lengths,
    mirror_joints,
)
from capture.skeleton import Joint as J
from expert_db.readers import read_clip

CLIPS = Path(__file__).resolve().parents[1] / "assets" / "clips"
RECON = list(RECONSTRUCTION_JOINTS)
EXTRA = [j for j in range(JOINT_COUNT) if j not in RECONSTRUCTION_JOINTS]
RECON_BONES = [
    i for i, (p, c) in enumerate(BONES) if p in RECONSTRUCTION_JOINTS and c in RECONSTRUCTION_JOINTS
]
LIMBS = [
    J.ElbowLeft,
    J.ElbowRight,
    J.WristLeft,
    J.WristRight,
    J.HandLeft,
    J.HandRight,
    J.KneeLeft,
    J.KneeRight,
    J.AnkleLeft,
    J.AnkleRight,
]


def make_view(
    skeletons: Sequence[npt.NDArray[np.floating[Any]]],
    states: npt.NDArray[np.uint8] | None = None,
    time_s: float = 0.0,
) -> SensorView:
    """A view of ``len(skeletons)`` sensors; every joint tracked unless ``states`` says."""
    joints = np.stack([np.asarray(s, dtype=np.float64) for s in skeletons])
    n = len(skeletons)
    if states is None:
        states = np.full((n, JOINT_COUNT), TRACKED, dtype=np.uint8)
    joints = np.where((states == NOT_TRACKED)[..., None], np.nan, joints)
    angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    positions = np.stack([2.5 * np.sin(angles), np.full(n, 1.2), 2.5 * np.cos(angles)], axis=1)
    forward = -positions / np.linalg.norm(positions, axis=1, keepdims=True)
    return SensorView(time_s, joints, states, positions, forward)


def rotate_about(
    point: FloatArray, pivot: FloatArray, axis: FloatArray, angle_rad: float
) -> FloatArray:
    """``point`` turned about ``pivot`` by ``angle_rad`` around ``axis`` (Rodrigues)."""
    k = axis / np.linalg.norm(axis)
    v = point - pivot
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.asarray(pivot + v * c + np.cross(k, v) * s + k * (k @ v) * (1 - c))


def angle_between(a: FloatArray, b: FloatArray) -> float:
    return float(np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1, 1)))


@pytest.fixture()
def pose() -> FloatArray:
    return standing_pose(1.75)


@pytest.fixture()
def fuser(pose: FloatArray) -> PaperFuser:
    f = PaperFuser()
    f.reset(ReferenceModel.from_t_pose(pose))
    return f


# -- centre -----------------------------------------------------------------------------------


def test_triangle_choice_rejects_a_bad_center_candidate(pose: FloatArray) -> None:
    center = pose[[J.SpineBase, J.HipLeft, J.HipRight]]
    reference_sides = triangle_sides(center[None])[0]
    good_a = center + np.array([0.01, 0.0, 0.0])
    good_b = center + np.array([-0.01, 0.005, 0.0])
    bad = center.copy()
    bad[1] += np.array([0.0, -0.15, 0.08])  # the left hip 17 cm off: sides far from the reference
    axis = pose[J.HipLeft] - pose[J.HipRight]

    chosen, accepted = choose_center(np.stack([good_a, bad, good_b]), axis, reference_sides)

    assert accepted.tolist() == [True, False, True]
    np.testing.assert_allclose(chosen, 0.5 * (good_a + good_b), atol=1e-12)
    sides = triangle_sides(bad[None])[0]
    assert np.abs(sides / reference_sides - 1).max() > TRIANGLE_TOLERANCE


def test_triangle_candidates_are_put_in_the_previous_left_right_order(pose: FloatArray) -> None:
    center = pose[[J.SpineBase, J.HipLeft, J.HipRight]]
    swapped = center[[0, 2, 1]]  # a sensor seeing the back reports the hips swapped
    axis = pose[J.HipLeft] - pose[J.HipRight]
    chosen, accepted = choose_center(np.stack([center, swapped]), axis, np.ones(3) * 0.1)
    assert accepted.sum() >= 1
    np.testing.assert_allclose(chosen, center, atol=1e-12)


def test_fuser_center_ignores_the_sensor_with_a_bad_triangle(
    fuser: PaperFuser, pose: FloatArray
) -> None:
    bad = pose.copy()
    bad[J.SpineBase] += np.array([0.0, 0.12, 0.05])
    frame = fuser.step(make_view([pose, pose, bad]))
    np.testing.assert_allclose(frame.joints[J.SpineBase], pose[J.SpineBase], atol=1e-9)
    np.testing.assert_allclose(frame.joints[J.HipLeft], pose[J.HipLeft], atol=1e-9)


# -- torso chain ------------------------------------------------------------------------------


def test_torso_mean_ignores_a_far_candidate_and_keeps_bone_length(
    fuser: PaperFuser, pose: FloatArray
) -> None:
    rng = np.random.default_rng(3)
    skeletons = [pose.copy() for _ in range(5)]
    offsets = rng.normal(0.0, 0.01, (4, 3))
    for s, off in zip(skeletons[:4], offsets, strict=True):
        s[J.SpineMid] += off
    skeletons[4][J.SpineMid] += np.array([0.25, 0.0, 0.0])  # an outlier, 25 cm out

    estimate, count = robust_mean(
        np.stack(skeletons)[:, [J.SpineMid]], np.ones((5, 1), dtype=np.bool_)
    )
    inliers = pose[J.SpineMid] + offsets
    np.testing.assert_allclose(estimate[0], inliers.mean(axis=0), atol=1e-12)
    assert count[0] == 5
    assert np.linalg.norm(skeletons[4][J.SpineMid] - estimate[0]) > TORSO_INLIER_RADIUS_M

    frame = fuser.step(make_view(skeletons))
    spine_base = frame.joints[J.SpineBase]
    length = np.linalg.norm(pose[J.SpineMid] - pose[J.SpineBase])
    direction = inliers.mean(axis=0) - spine_base
    expected = spine_base + length * direction / np.linalg.norm(direction)
    np.testing.assert_allclose(frame.joints[J.SpineMid], expected, atol=1e-9)
    assert np.linalg.norm(frame.joints[J.SpineMid] - spine_base) == pytest.approx(length)


def test_shoulders_of_a_swapped_sensor_are_reordered(fuser: PaperFuser, pose: FloatArray) -> None:
    views = [pose, pose, mirror_joints(pose), mirror_joints(pose), mirror_joints(pose)]
    frame = fuser.step(make_view(views))
    np.testing.assert_allclose(frame.joints[J.ShoulderLeft], pose[J.ShoulderLeft], atol=1e-9)
    np.testing.assert_allclose(frame.joints[J.ShoulderRight], pose[J.ShoulderRight], atol=1e-9)


# -- limbs: k-means, eq. 8, eq. 9 -------------------------------------------------------------


def test_two_means_splits_a_left_and_a_right_cluster() -> None:
    rng = np.random.default_rng(5)
    left = np.array([0.35, 1.0, 0.0]) + rng.normal(0, 0.03, (6, 3))
    right = np.array([-0.35, 1.0, 0.0]) + rng.normal(0, 0.03, (6, 3))
    points = np.concatenate([left[:3], right[:3], left[3:], right[3:]])[None]  # labels mixed
    mask = np.ones((1, 12), dtype=np.bool_)
    mask[0, 11] = False  # a missing candidate takes no part
    points[0, 11] = 99.0

    in_second, centroids, counts = two_means(points, mask)

    is_left = np.array([1, 1, 1, 0, 0, 0, 1, 1, 1, 0, 0, 0], dtype=bool)
    groups = in_second[0, :11]
    assert (groups == is_left[:11]).all() or (groups == ~is_left[:11]).all()
    assert sorted(counts[0].tolist()) == [5, 6]
    left_cluster = 1 if groups[0] else 0
    np.testing.assert_allclose(centroids[0, left_cluster], left.mean(axis=0), atol=1e-12)


def test_eq8_gives_each_cluster_the_side_of_the_nearer_previous_parents() -> None:
    prev_parents = np.array([[[0.2, 1.4, 0.0], [-0.2, 1.4, 0.0]]])  # left, right shoulder
    centroids = np.array([[[-0.22, 1.1, 0.05], [0.25, 1.1, 0.0]]])  # cluster 0 is on the right
    assert assign_sides(centroids, np.array([[4, 4]]), prev_parents).tolist() == [True]
    assert assign_sides(centroids[:, ::-1], np.array([[4, 4]]), prev_parents).tolist() == [False]


def test_eq8_assigns_sides_by_the_previous_parents_when_sensors_swap(
    fuser: PaperFuser, pose: FloatArray
) -> None:
    rng = np.random.default_rng(11)
    fuser.step(make_view([pose + rng.normal(0, 0.01, pose.shape) for _ in range(5)]))
    moved = pose.copy()
    moved[[J.ElbowLeft, J.WristLeft, J.HandLeft]] = [
        rotate_about(moved[j], moved[J.ShoulderLeft], np.array([0.0, 0.0, 1.0]), 0.15)
        for j in (J.ElbowLeft, J.WristLeft, J.HandLeft)
    ]
    noisy = [moved + rng.normal(0, 0.01, pose.shape) for _ in range(5)]
    # Three of five sensors see the back and report the sides swapped (still tracked):
    # a majority, so the plain mean mixes the sides.
    skeletons = noisy[:2] + [mirror_joints(s) for s in noisy[2:]]
    view = make_view(skeletons, time_s=1 / 30)

    frame = fuser.step(view)
    mean = MeanFuser().step(view)

    for j in LIMBS:
        assert np.linalg.norm(frame.joints[j] - moved[j]) < 0.03, J(j).name
    assert np.linalg.norm(mean.joints[J.WristLeft] - moved[J.WristLeft]) > 0.2


def test_eq9_least_rotation_index() -> None:
    prev_bone = np.array([0.0, -0.3, 0.0])
    bones = np.array(
        [
            [
                rotate_about(prev_bone, np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.6),
                rotate_about(prev_bone, np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.1) * 1.3,
                rotate_about(prev_bone, np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.05),
            ]
        ]
    )
    assert least_rotation(bones, np.array([[True, True, True]]), prev_bone[None]).tolist() == [2]
    assert least_rotation(bones, np.array([[True, True, False]]), prev_bone[None]).tolist() == [1]


def test_eq9_picks_the_candidate_with_the_least_rotation(
    fuser: PaperFuser, pose: FloatArray
) -> None:
    fuser.step(make_view([pose] * 4))
    shoulder = pose[J.ShoulderLeft]
    axis = np.array([0.0, 0.0, 1.0])
    slight = rotate_about(pose[J.ElbowLeft], shoulder, axis, np.radians(5))
    large = rotate_about(pose[J.ElbowLeft], shoulder, axis, np.radians(30))
    skeletons = [pose.copy() for _ in range(4)]
    skeletons[0][J.ElbowLeft] = large
    skeletons[1][J.ElbowLeft] = slight
    skeletons[2][J.ElbowLeft] = large
    skeletons[3][J.ElbowLeft] = large  # the majority turned more: eq. 9 still takes the least

    frame = fuser.step(make_view(skeletons, time_s=1 / 30))

    np.testing.assert_allclose(frame.joints[J.ElbowLeft], slight, atol=1e-9)
    prev_bone = pose[J.ElbowLeft] - shoulder
    assert angle_between(frame.joints[J.ElbowLeft] - shoulder, prev_bone) == pytest.approx(
        np.radians(5)
    )


# -- gaps -------------------------------------------------------------------------------------


def test_a_joint_nobody_tracks_is_blended_from_the_two_previous_frames(
    fuser: PaperFuser, pose: FloatArray
) -> None:
    axis = np.array([0.0, 0.0, 1.0])
    frames = []
    for k in range(3):
        p = pose.copy()
        p[[J.WristLeft, J.HandLeft]] = [
            rotate_about(p[j], p[J.ElbowLeft], axis, 0.1 * k) for j in (J.WristLeft, J.HandLeft)
        ]
        frames.append(p)
    out0 = fuser.step(make_view([frames[0]] * 3, time_s=0.0)).joints
    out1 = fuser.step(make_view([frames[1]] * 3, time_s=1 / 30)).joints
    states = np.full((3, JOINT_COUNT), TRACKED, dtype=np.uint8)
    states[:, J.WristLeft] = INFERRED  # only the SDK's guess: nobody tracks it
    states[0, J.WristLeft] = NOT_TRACKED
    guess = frames[2].copy()
    guess[J.WristLeft] += np.array([0.0, 0.2, 0.0])
    frame = fuser.step(make_view([guess] * 3, states, time_s=2 / 30))

    rel1 = out1[J.WristLeft] - out1[J.ElbowLeft]
    rel0 = out0[J.WristLeft] - out0[J.ElbowLeft]
    direction = 2 * rel1 - rel0
    length = np.linalg.norm(pose[J.WristLeft] - pose[J.ElbowLeft])
    expected = frame.joints[J.ElbowLeft] + length * direction / np.linalg.norm(direction)
    np.testing.assert_allclose(frame.joints[J.WristLeft], expected, atol=1e-9)
    assert frame.tracking[J.WristLeft] == INFERRED
    assert frame.tracking[J.ElbowLeft] == TRACKED
    # Turning at a steady 0.1 rad a frame, the extrapolation lands near the true wrist.
    assert np.linalg.norm(frame.joints[J.WristLeft] - frames[2][J.WristLeft]) < 0.01


def test_the_root_is_extrapolated_when_nobody_tracks_the_center(
    fuser: PaperFuser, pose: FloatArray
) -> None:
    step = np.array([0.02, 0.0, 0.01])
    out0 = fuser.step(make_view([pose] * 3, time_s=0.0)).joints
    out1 = fuser.step(make_view([pose + step] * 3, time_s=0.1)).joints
    states = np.full((3, JOINT_COUNT), TRACKED, dtype=np.uint8)
    states[:, J.HipLeft] = NOT_TRACKED  # no complete triangle anywhere
    # Half the time step: the extrapolation scales with time.
    frame = fuser.step(make_view([pose + 1.5 * step] * 3, states, time_s=0.15))
    expected = out1[J.SpineBase] + 0.5 * (out1[J.SpineBase] - out0[J.SpineBase])
    np.testing.assert_allclose(frame.joints[J.SpineBase], expected, atol=1e-12)
    assert (frame.tracking[[J.SpineBase, J.HipLeft, J.HipRight]] == INFERRED).all()


# -- the frame as a whole ---------------------------------------------------------------------


def test_output_contract(fuser: PaperFuser, pose: FloatArray) -> None:
    as_protocol: Fuser = fuser  # the type checker holds it to the Fuser protocol
    assert as_protocol.name == "paper"
    frame = fuser.step(make_view([pose] * 2, time_s=0.5))
    assert frame.time_s == 0.5
    assert frame.joints.shape == (JOINT_COUNT, 3)
    assert np.isnan(frame.joints[EXTRA]).all()
    assert (frame.tracking[EXTRA] == NOT_TRACKED).all()
    assert np.isfinite(frame.joints[RECON]).all()
    np.testing.assert_allclose(frame.joints[RECON], pose[RECON], atol=1e-9)


def test_no_root_before_any_frame_gives_an_empty_frame(fuser: PaperFuser, pose: FloatArray) -> None:
    states = np.zeros((2, JOINT_COUNT), dtype=np.uint8)
    frame = fuser.step(make_view([pose] * 2, states))
    assert (frame.tracking == NOT_TRACKED).all()
    assert np.isnan(frame.joints).all()


def test_a_view_without_sensors_blends_everything(fuser: PaperFuser, pose: FloatArray) -> None:
    first = fuser.step(make_view([pose] * 2, time_s=0.0))
    nobody = SensorView(
        0.1,
        np.zeros((0, JOINT_COUNT, 3)),
        np.zeros((0, JOINT_COUNT), np.uint8),
        np.zeros((0, 3)),
        np.zeros((0, 3)),
    )
    frame = fuser.step(nobody)
    assert (frame.tracking[RECON] == INFERRED).all()
    np.testing.assert_allclose(frame.joints[RECON], first.joints[RECON], atol=1e-9)


def test_step_before_reset_raises(pose: FloatArray) -> None:
    with pytest.raises(PaperFuserError, match="reset"):
        PaperFuser().step(make_view([pose]))


# -- a real clip through the simulated sensors ------------------------------------------------


@pytest.fixture(scope="module")
def salsa_views() -> tuple[list[SensorView], FloatArray]:
    clip = read_clip(CLIPS / "61_01_scaled.bvh", fps=60.0)
    return synced_views(clip, load_layout("eight"), seconds=10.0, seed=0)


def _fuse(
    fuser: PaperFuser | MeanFuser, views: list[SensorView], reference: ReferenceModel
) -> FloatArray:
    fuser.reset(reference)
    return np.array([fuser.step(v).joints for v in views])


def test_real_clip_bone_lengths_equal_the_reference(
    salsa_views: tuple[list[SensorView], FloatArray],
) -> None:
    views, truth = salsa_views
    reference = ReferenceModel.from_t_pose(
        t_pose_with_bones(np.nanmedian(bone_lengths(truth), axis=0))
    )
    fused = _fuse(PaperFuser(), views, reference)
    assert np.isfinite(fused[:, RECON]).all()
    lengths = bone_lengths(fused)[:, RECON_BONES]
    np.testing.assert_allclose(
        lengths, np.broadcast_to(reference.bone_lengths_m[RECON_BONES], lengths.shape), atol=1e-9
    )


def test_real_clip_is_more_accurate_than_the_mean_baseline(
    salsa_views: tuple[list[SensorView], FloatArray],
) -> None:
    views, truth = salsa_views
    reference = ReferenceModel.from_t_pose(
        t_pose_with_bones(np.nanmedian(bone_lengths(truth), axis=0))
    )
    errors = {}
    for fuser in (MeanFuser(), PaperFuser()):
        fused = _fuse(fuser, views, reference)
        errors[fuser.name] = np.linalg.norm(fused[:, RECON] - truth[:, RECON], axis=-1)
    paper, mean = errors["paper"], errors["mean"]
    # Measured (10 s, seed 0): paper 42 / 98 mm mean / p95 against the mean's 77 / 182 mm;
    # the sides swapped by sensors behind the dancer are what the plain mean cannot undo.
    assert paper.mean() < 0.7 * mean.mean()
    assert np.percentile(paper, 95) < 0.7 * np.percentile(mean, 95)
    assert paper.mean() < 0.06
