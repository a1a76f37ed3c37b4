"""A take starts facing the front: four sensors in a T-pose, first seen by one sensor."""

from __future__ import annotations

import pytest
from conftest import ASSETS
from studio_helpers import true_pose_calibration

from capture.frames import SkeletonFrame
from capture.fusion.robust_core import GUARD_FLIP_M, start_sign_evidence
from capture.geometry import facing_direction
from capture.layout import load_layout
from capture.reconstruct import (
    fuse_recording,
    fuse_sequence,
    make_fuser,
    reference_for,
    streams_from_frames,
    to_world,
)
from capture.sim.studio import SimulatedStudio, SimulationConfig
from trainer.motion_input import load_motion


def test_the_cue_decides_only_when_clear_and_seen_by_enough_sensors() -> None:
    clear = 2.5 * GUARD_FLIP_M
    assert start_sign_evidence(-clear, 4, 4, +1.0) == -clear  # clear, every sensor: the cue
    assert start_sign_evidence(-clear, 2, 4, +1.0) == -clear  # half the sensors suffice
    assert start_sign_evidence(-clear, 1, 4, +1.0) == +1.0  # one sensor alone: the front
    assert start_sign_evidence(-0.5 * GUARD_FLIP_M, 4, 4, +1.0) == +1.0  # weak: the front
    assert start_sign_evidence(-0.5 * GUARD_FLIP_M, 4, 4, 0.0) < 0  # no front known: the cue


# (clip, seed): takes whose first fused frames faced backward before the rule (the first
# frame seen by the back sensor alone, its noisy feet pointing back); 4 of 36 such starts
# over the bundled PRECOG clips and seeds 0-11, none since.
@pytest.mark.parametrize(("clip_name", "seed"), [("Seq1_1.csv", 5), ("Seq3_1.csv", 9)])
def test_a_four_sensor_take_faces_the_front_from_its_t_pose(clip_name: str, seed: int) -> None:
    clip = load_motion(ASSETS / "clips" / clip_name).sliced(0, 30)
    layout = load_layout("four")
    sim = SimulatedStudio(clip, layout, SimulationConfig(seed=seed, tpose_seconds=2.0))
    ref = layout.reference_sensor
    latency = sim.runs[ref].clock.latency_s
    calibration = true_pose_calibration(sim)  # this tests the fusion, not calibration
    frames = [f for f in sim.frames(("skeleton",)) if isinstance(f, SkeletonFrame)]
    sequence = to_world(streams_from_frames(frames), calibration)
    reference = reference_for("robust", sequence)
    truth = sim.motion.joints_at(sequence.times_ns / 1e9 - latency)
    true_facing = facing_direction(truth)[:60]  # the 2 s T-pose
    batch, _ = fuse_recording(sequence, "robust", reference)
    live, _ = fuse_sequence(sequence, make_fuser("robust"), reference)
    for fused in (batch, live):
        agree = (facing_direction(fused)[:60] * true_facing).sum(axis=-1)
        assert (agree > 0).all(), f"faces backward in {(agree <= 0).sum()} of 60 frames"
