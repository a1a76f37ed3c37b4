"""The simulated studio end to end on real clips: determinism, clocks, swaps, depth, truth."""

from __future__ import annotations

import numpy as np
import pytest

from capture.camera import project_points
from capture.clip import MotionClip
from capture.frames import DepthFrame, SkeletonFrame
from capture.geometry import invert_pose, transform_points
from capture.layout import load_layout
from capture.sim.error_model import pooled_errors, studio_errors
from capture.sim.studio import SimulatedStudio, SimulationConfig
from capture.skeleton import J


def _skeletons(studio: SimulatedStudio) -> list[SkeletonFrame]:
    return [f for f in studio.frames() if isinstance(f, SkeletonFrame)]


def test_same_seed_same_frames_other_seed_differs(precog_kicks: MotionClip) -> None:
    layout = load_layout("four")
    a = _skeletons(SimulatedStudio(precog_kicks, layout, SimulationConfig(seconds=2, seed=4)))
    b = _skeletons(SimulatedStudio(precog_kicks, layout, SimulationConfig(seconds=2, seed=4)))
    c = _skeletons(SimulatedStudio(precog_kicks, layout, SimulationConfig(seconds=2, seed=5)))
    assert [f.host_time_ns for f in a] == [f.host_time_ns for f in b]
    assert all(
        np.array_equal(x.joints_in_sensor, y.joints_in_sensor, equal_nan=True)
        for x, y in zip(a, b, strict=True)
    )
    assert [f.host_time_ns for f in a] != [f.host_time_ns for f in c]


def test_sensors_free_running_with_own_phase_and_hidden_true_poses(
    salsa_follow: MotionClip,
) -> None:
    layout = load_layout("eight")
    studio = SimulatedStudio(salsa_follow, layout, SimulationConfig(seconds=10, seed=2))
    phases = []
    for placement in layout.sensors:
        run = studio.runs[placement.sensor_id]
        rate = (run.schedule.frame_index.size - 1) / np.ptp(run.schedule.capture_time_s)
        assert 28.0 < rate <= 30.1  # 30 fps less dropped frames
        phases.append(run.clock.phase_s)
        offset = studio.true_world_from_sensor[placement.sensor_id][:3, 3] - placement.position_m
        assert 0.0 < np.linalg.norm(offset) < 0.3  # installed near, never exactly at, nominal
    assert len(set(np.round(phases, 4))) == 8


def test_back_sensor_swaps_left_and_right_front_does_not(precog_kicks: MotionClip) -> None:
    studio = SimulatedStudio(precog_kicks, load_layout("four"), SimulationConfig(seed=1))
    errors = {e.sensor_id: e for e in studio_errors(studio)}
    assert errors["front"].swapped_share < 0.05
    assert errors["back"].swapped_share > 0.8
    assert errors["front"].facing_share["front"] > 0.8
    assert errors["back"].facing_share["back"] > 0.8


def test_reported_joints_are_near_truth_in_front_view(salsa_follow: MotionClip) -> None:
    studio = SimulatedStudio(salsa_follow, load_layout("eight"), SimulationConfig(seconds=10))
    front = pooled_errors(studio)["front"]
    assert 1.5 < front["torso"].rms_cm < 7.0
    assert front["ankles_feet"].rms_cm > front["torso"].rms_cm
    # And the reported joints are in the sensor's own camera space, not the world's.
    run = studio.runs["front"]
    tracked = run.tracker.tracking[:, J.SpineMid] == 2
    z = run.tracker.joints_in_sensor[tracked, J.SpineMid, 2]
    assert 1.8 < np.median(z) < 3.3


def test_kicks_tracked_worse_than_standing(precog_kicks: MotionClip) -> None:
    studio = SimulatedStudio(precog_kicks, load_layout("eight"), SimulationConfig(seed=0))
    run = studio.runs["front"]
    truth = run.true_joints_in_world
    world = transform_points(studio.true_world_from_sensor["front"], run.tracker.joints_in_sensor)
    err = np.linalg.norm(world - truth, axis=-1)[:, J.AnkleRight]
    raised = truth[:, J.AnkleRight, 1] - truth[:, J.AnkleLeft, 1]
    kicking = raised > 0.45  # the right foot high in a kick
    standing = np.abs(raised) < 0.05
    assert kicking.sum() > 5 and standing.sum() > 30
    assert np.nanmedian(err[kicking]) > 1.5 * np.nanmedian(err[standing])


def test_wand_phase_depth_shows_the_wand_against_the_background(
    precog_kicks: MotionClip,
) -> None:
    config = SimulationConfig(seconds=0.5, seed=1, depth="calibration", wand=True, wand_seconds=1)
    studio = SimulatedStudio(precog_kicks, load_layout("four"), config)
    frames = [f for f in studio._sensor_frames("front") if isinstance(f, DepthFrame)]
    background, first = frames[0], frames[1]
    assert background.is_background and not first.is_background
    assert background.depth_mm.shape == (424, 512) and background.depth_mm.dtype == np.uint16
    run = studio.runs["front"]
    assert studio.wand_path is not None
    tip = studio.wand_path.tip_positions(np.array([run.schedule.capture_time_s[0]]))
    tip_in_sensor = transform_points(invert_pose(studio.true_world_from_sensor["front"]), tip)
    u, v = np.round(project_points(tip_in_sensor, run.info.intrinsics)[0]).astype(int)
    window = (slice(v - 2, v + 3), slice(u - 2, u + 3))
    # The back wall is beyond the 4.5 m range (no return) or far behind the cube.
    room = background.depth_mm[window].astype(float)
    room[room == 0] = 1e9
    assert np.median(room - first.depth_mm[window]) > 300
    assert abs(np.median(first.depth_mm[window]) - 1000 * tip_in_sensor[0, 2]) < 40
    # No body during the wand phase; the motion starts after it.
    assert not run.tracker.body_tracked[run.schedule.capture_time_s < 1.0].any()
    assert run.tracker.body_tracked[run.schedule.capture_time_s > 1.05].any()


def test_tpose_hold_after_the_wand_with_the_clips_own_bones(precog_kicks: MotionClip) -> None:
    from capture.skeleton import bone_lengths

    config = SimulationConfig(seconds=1, wand=True, wand_seconds=1.0, tpose_seconds=1.5)
    studio = SimulatedStudio(precog_kicks, load_layout("four"), config)
    motion = studio.motion
    hold = motion.joints_at(np.linspace(1.05, 2.45, 20))
    assert np.allclose(hold, hold[0], atol=1e-9)  # standing still
    pose = hold[0]
    assert pose[J.WristLeft, 0] > pose[J.ShoulderLeft, 0] + 0.3  # arms out, left at +x
    assert abs(pose[J.WristLeft, 1] - pose[J.ShoulderLeft, 1]) < 0.1
    clip_frames = motion.positions[round(1.5 * motion.fps) + round(0.5 * motion.fps) :]
    clip_bones = np.nanmedian(bone_lengths(clip_frames), axis=0)
    assert np.allclose(bone_lengths(pose), clip_bones, atol=0.005)
    assert motion.clip_start_s == pytest.approx(1.0 + 1.5 + 0.5)
    assert np.isnan(motion.joints_at(np.array([0.5]))).all()  # nobody during the wand phase


def test_a_motion_without_hands_is_simulated_with_hands_along_the_forearm(
    precog_kicks: MotionClip,
) -> None:
    from capture.clip import clip_from_positions
    from capture.placement import HAND_FROM_FOREARM, complete_skeleton

    pos = np.array(precog_kicks.positions_m[:120], dtype=np.float64)
    pos[:, [J.HandLeft, J.HandRight]] = np.nan  # a rig whose arms end at the wrist
    filled = complete_skeleton(pos)
    for side in ("Left", "Right"):
        wrist, elbow = pos[:, J[f"Wrist{side}"]], pos[:, J[f"Elbow{side}"]]
        np.testing.assert_allclose(
            filled[:, J[f"Hand{side}"]], wrist + HAND_FROM_FOREARM * (wrist - elbow)
        )
    clip = clip_from_positions(pos, precog_kicks.fps)
    config = SimulationConfig(seconds=3, seed=3, placement_seed=0, tpose_seconds=2)
    frames = SimulatedStudio(clip, load_layout("four"), config).frames(("skeleton",))
    skeletons = [f for f in frames if isinstance(f, SkeletonFrame)]
    assert np.mean([f.body_tracked for f in skeletons]) > 0.8


def test_a_motion_lacking_a_joint_that_cannot_be_derived_is_refused_by_name(
    precog_kicks: MotionClip,
) -> None:
    from capture.clip import clip_from_positions
    from capture.sim.studio import SimulationError

    pos = np.array(precog_kicks.positions_m[:60], dtype=np.float64)
    pos[:, [J.Head, J.KneeLeft]] = (
        np.nan
    )  # and so the Neck, placed from the Head (Kinect v1 has none)
    clip = clip_from_positions(pos, precog_kicks.fps)
    with pytest.raises(
        SimulationError, match=r"the motion has no Neck, Head, KneeLeft in any frame"
    ):
        SimulatedStudio(clip, load_layout("four"), SimulationConfig(seconds=1, placement_seed=0))
