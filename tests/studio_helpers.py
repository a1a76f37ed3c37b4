"""Test helpers for the simulated studio."""

from __future__ import annotations

from capture.calibration_file import Calibration, SensorCalibration
from capture.sim.studio import SimulatedStudio


def true_pose_calibration(sim: SimulatedStudio) -> Calibration:
    """The studio calibrated perfectly: every sensor's true pose and clock offset (for tests
    of what comes after calibration)."""
    ref = sim.layout.reference_sensor
    ref_latency = sim.runs[ref].clock.latency_s
    return Calibration(
        ref,
        "2026-01-01T00:00:00Z",
        "test",
        tuple(
            SensorCalibration(
                sid,
                sim.true_world_from_sensor[sid],
                0.0,
                0,
                (r.clock.latency_s - ref_latency) * 1e3,
            )
            for sid, r in sim.runs.items()
        ),
    )
