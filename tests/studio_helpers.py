"""Test helpers for the simulated studio."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from capture.calibration.file import Calibration, SensorCalibration
from capture.sim.studio import SimulatedStudio
from trainer.session.service import SimulatedStudioOptions, TrainRequest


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


def simulated_session(
    data_dir: Path, calibration: Path, routine_toml: str, routine_id: str, **kw: Any
) -> Any:
    """One fast, headless session of a routine given as TOML, in the four-sensor studio
    calibrated by ``calibration``, stored in ``data_dir``: ``train_once``'s result."""
    from trainer.session.service import train_once

    routines = data_dir / "content" / "routines"
    routines.mkdir(parents=True, exist_ok=True)
    (routines / f"{routine_id}.toml").write_text(routine_toml)
    return train_once(
        TrainRequest("Kim", routine_id, data_dir, calibration_file=calibration),
        SimulatedStudioOptions("four"),
        log=lambda _text: None,
        **kw,
    )
