"""A short simulated take with foot IMUs, shared by the IMU tests."""

from __future__ import annotations

from typing import Any

import numpy as np
from studio_helpers import true_pose_calibration

from capture.clip import MotionClip
from capture.frames import SkeletonFrame
from capture.imu.fusion import SensorSkeletons
from capture.imu.sim import byte_stream, simulate_foot_imu
from capture.layout import load_layout
from capture.reconstruct import fuse_recording, reference_for, streams_from_frames, to_world
from capture.sim.studio import SimulatedStudio, SimulationConfig
from trainer.evals.imu import decoded_series, labelled_kicks


def simulated_take(precog_kicks: MotionClip) -> dict[str, Any]:
    """Performer 1's punch, front left kick and side left kick in a four-sensor studio
    calibrated perfectly (the true poses: the IMU tests test the IMUs, not calibration)."""
    clip = precog_kicks.sliced(0, 105)
    layout = load_layout("four")
    sim = SimulatedStudio(clip, layout, SimulationConfig(seed=4, tpose_seconds=2.0))
    ref = layout.reference_sensor
    ref_latency = sim.runs[ref].clock.latency_s
    calibration = true_pose_calibration(sim)
    frames = [f for f in sim.frames(("skeleton",)) if isinstance(f, SkeletonFrame)]
    seq = to_world(streams_from_frames(frames), calibration)
    reference = reference_for("robust", seq)
    fused, _ = fuse_recording(seq, "robust", reference)
    rng = np.random.default_rng(11)
    streams = {}
    for side in ("left", "right"):
        m = sim.motion
        rec = simulate_foot_imu(m.positions, m.fps, m.start_s, side, rng)
        streams[side] = byte_stream(rec, rng)
    times = seq.times_ns / 1e9
    return {
        "times": times,
        "fused": fused,
        "reference": reference,
        "streams": streams,
        "imus": {side: decoded_series(side, s) for side, s in streams.items()},
        "truth": sim.motion.joints_at(times - ref_latency),
        "kicks": labelled_kicks(
            list(clip.metadata.labels or []), sim.motion.clip_start_s, clip.fps, ref_latency
        ),
        "sensors": SensorSkeletons(seq.joints, seq.tracking),
    }
