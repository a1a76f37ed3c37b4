"""The batch form's facing sign: chosen over the whole take, not from half a second."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DATA
from studio_helpers import true_pose_calibration

from capture.frames import SkeletonFrame
from capture.fusion.batch import SIGN_START_PRIOR_M_S, _sign_path
from capture.geometry import facing_direction
from capture.layout import load_layout
from capture.reconstruct import fuse_recording, reference_for, streams_from_frames, to_world
from capture.sim.studio import SimulatedStudio, SimulationConfig
from trainer.motion_input import load_motion

DT = 1.0 / 30.0


def cue(*stretches: tuple[int, float]) -> np.ndarray:
    """Evidence per frame from (frames, cue in m per vector) stretches."""
    return np.concatenate([np.full(n, value * DT) for n, value in stretches])


def test_a_short_backward_stretch_keeps_the_sign() -> None:
    # Half a second of the cue at -3 cm per vector (noisy feet), in a forward take.
    evidence = cue((60, 0.04), (15, -0.03), (60, 0.04))
    assert (_sign_path(evidence.tolist(), [1.0] * evidence.size) == 1.0).all()


def test_a_long_backward_stretch_is_turned_where_it_began() -> None:
    evidence = cue((60, 0.04), (90, -0.04))
    signs = _sign_path(evidence.tolist(), [1.0] * evidence.size)
    assert (signs[:60] == 1.0).all()
    assert (signs[60:] == -1.0).all()


def test_a_start_prior_is_overturned_by_the_take_but_not_by_noise() -> None:
    link = np.ones(90)
    link[0] = 0.0  # a take's start
    weak = cue((90, -0.001))  # the whole take at -0.1 cm per vector: less than the prior
    weak[0] += SIGN_START_PRIOR_M_S
    assert (_sign_path(weak.tolist(), link.tolist()) == 1.0).all()
    strong = cue((90, -0.03))
    strong[0] += SIGN_START_PRIOR_M_S
    assert (_sign_path(strong.tolist(), link.tolist()) == -1.0).all()


def test_a_reacquired_body_keeps_facing_as_before_the_gap() -> None:
    # At frame 40 the axis restarted the other way round (link -1): the same facing is
    # the sign changing; with no cue after the gap, that is what is kept.
    evidence = cue((40, 0.04), (40, 0.0))
    link = np.ones(evidence.size)
    link[40] = -1.0
    signs = _sign_path(evidence.tolist(), link.tolist())
    assert (signs[:40] == 1.0).all()
    assert (signs[40:] == -1.0).all()


def test_takes_are_signed_apart() -> None:
    evidence = cue((40, 0.04), (40, -0.04))
    link = np.ones(evidence.size)
    link[[0, 40]] = 0.0
    signs = _sign_path(evidence.tolist(), link.tolist())
    assert (signs[:40] == 1.0).all()
    assert (signs[40:] == -1.0).all()


@pytest.mark.skipif(not DATA.is_dir(), reason=f"real data folder not found: {DATA}")
def test_four_sensors_do_not_turn_a_kicking_body_round() -> None:
    # PRECOG Seq6_1, seed 1: with the sign from the cue averaged over 0.5 s, the fused body
    # faced backward for 31 frames after the T-pose (noisy, often inferred feet from four
    # sensors); over the whole take the sign is clear.
    clip = load_motion(DATA / "precog_fight" / "Seq6_1.csv")
    layout = load_layout("four")
    sim = SimulatedStudio(clip, layout, SimulationConfig(seed=1, tpose_seconds=2.0))
    ref = layout.reference_sensor
    calibration = true_pose_calibration(sim)  # this tests the fusion, not calibration
    frames = [f for f in sim.frames(("skeleton",)) if isinstance(f, SkeletonFrame)]
    sequence = to_world(streams_from_frames(frames), calibration)
    truth = sim.motion.joints_at(sequence.times_ns / 1e9 - sim.runs[ref].clock.latency_s)
    fused, _ = fuse_recording(sequence, "robust", reference_for("robust", sequence))
    agree = (facing_direction(fused) * facing_direction(truth)).sum(axis=-1)
    known = np.isfinite(agree)
    assert known.sum() > 200
    assert (agree[known] > 0).all(), f"faces backward in {(agree[known] <= 0).sum()} frames"
