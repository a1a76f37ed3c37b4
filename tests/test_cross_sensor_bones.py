"""Short bones measured across sensors: tracker noise does not lengthen them."""

from __future__ import annotations

import numpy as np
from studio_helpers import true_pose_calibration

from capture.frames import SkeletonFrame
from capture.fusion.cross_sensor_bones import cross_sensor_bone_lengths
from capture.layout import load_layout
from capture.poses import t_pose_joints
from capture.reconstruct import reference_for, streams_from_frames, to_world
from capture.sim.studio import SimulatedStudio, SimulationConfig
from capture.skeleton import BONES, INFERRED, MIRROR, TRACKED, bone_lengths
from capture.skeleton import Joint as J
from trainer.motion_input import load_motion

FOOT = next(b for b, (_, child) in enumerate(BONES) if child == J.FootLeft)
HAND = next(b for b, (_, child) in enumerate(BONES) if child == J.HandRight)


def noisy_views(
    sensors: int, frames: int, sigma_m: float, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A T-pose seen by several sensors, each with its own offset and per-frame noise."""
    rng = np.random.default_rng(seed)
    pose = t_pose_joints(1.75)
    offsets = rng.normal(0.0, sigma_m * np.sqrt(0.4), (1, sensors, 25, 3))
    jitter = rng.normal(0.0, sigma_m * np.sqrt(0.6), (frames, sensors, 25, 3))
    views = pose[None, None] + offsets + jitter
    return views, np.full(views.shape[:3], TRACKED), bone_lengths(pose)


def test_the_median_length_is_too_long_and_the_cross_products_are_not() -> None:
    views, states, truth = noisy_views(sensors=8, frames=45, sigma_m=0.05)
    median = np.median(bone_lengths(views.reshape(-1, 25, 3)), axis=0)
    crossed = cross_sensor_bone_lengths(views, states)
    assert median[FOOT] > 1.3 * truth[FOOT]  # what a median of lengths gives
    assert abs(crossed[FOOT] - truth[FOOT]) < 0.25 * truth[FOOT]
    long = truth > 0.3
    np.testing.assert_allclose(crossed[long], truth[long], rtol=0.1)


def test_a_sensor_with_swapped_labels_is_put_right() -> None:
    views, states, truth = noisy_views(sensors=4, frames=30, sigma_m=0.02)
    views[:, 2] = views[:, 2][:, list(MIRROR)]  # the sensor behind reports left as right
    crossed = cross_sensor_bone_lengths(views, states)
    np.testing.assert_allclose(crossed[HAND], truth[HAND], rtol=0.25)
    arm = next(b for b, (_, child) in enumerate(BONES) if child == J.ElbowLeft)
    np.testing.assert_allclose(crossed[arm], truth[arm], rtol=0.1)


def test_bones_fewer_than_two_sensors_track_are_unknown() -> None:
    views, states, _ = noisy_views(sensors=3, frames=20, sigma_m=0.02)
    states[:, 1:, J.FootLeft] = INFERRED
    crossed = cross_sensor_bone_lengths(views, states)
    assert np.isnan(crossed[FOOT])
    assert np.isfinite(np.delete(crossed, FOOT)).all()


def test_the_robust_reference_has_feet_near_their_true_length() -> None:
    clip = load_motion("assets/clips/Seq1_1.csv")
    layout = load_layout("eight")
    sim = SimulatedStudio(clip, layout, SimulationConfig(seed=0, tpose_seconds=2.0, seconds=4))
    frames = [f for f in sim.frames(("skeleton",)) if isinstance(f, SkeletonFrame)]
    sequence = to_world(streams_from_frames(frames), true_pose_calibration(sim))
    truth = np.nanmedian(bone_lengths(sim.motion.positions), axis=0)
    robust = reference_for("robust", sequence).bone_lengths_m
    # The median of every sensor's measured lengths over the T-pose: 15-24 cm feet.
    tpose = sequence.times_ns <= sequence.times_ns[0] + 1.5e9
    measured = bone_lengths(sequence.joints[tpose]).reshape(-1, len(BONES))
    for child in (J.FootLeft, J.FootRight):
        b = next(i for i, (_, c) in enumerate(BONES) if c == child)
        assert abs(robust[b] - truth[b]) < 0.04, (robust[b], truth[b])
        assert np.nanmedian(measured[:, b]) > truth[b] + 0.04
