"""Live fusion as frames arrive: steady output through a sensor's (or the reference's) outage."""

from __future__ import annotations

import numpy as np
import pytest

from capture.calibration.file import Calibration
from capture.clip import MotionClip
from capture.frames import SkeletonFrame
from capture.layout import load_layout
from capture.live import DROP_AFTER_S
from capture.net.bench import true_calibration
from capture.net.live_fusion import LiveFusion, LiveResult
from capture.sim.studio import SimulatedStudio, SimulationConfig
from capture.sync import LIVE_MAX_WAIT_S

PERIOD_NS = 1e9 / 30
OUTAGE_NS = (2_000_000_000, 3_000_000_000)


@pytest.fixture(scope="module")
def studio(precog_kicks: MotionClip) -> SimulatedStudio:
    return SimulatedStudio(
        precog_kicks, load_layout("four"), SimulationConfig(seconds=4.0, seed=2, tpose_seconds=1.0)
    )


@pytest.fixture(scope="module")
def calibration(studio: SimulatedStudio) -> Calibration:
    return true_calibration("front", studio.true_world_from_sensor)


@pytest.fixture(scope="module")
def frames(studio: SimulatedStudio) -> list[SkeletonFrame]:
    return [f for f in studio.frames(kinds=("skeleton",)) if isinstance(f, SkeletonFrame)]


def run(
    calibration: Calibration, frames: list[SkeletonFrame]
) -> tuple[LiveFusion, list[tuple[LiveResult, int]]]:
    """Results, each with the host time of the frame that released it."""
    fusion = LiveFusion(calibration)
    out = [(r, f.host_time_ns) for f in frames for r in fusion.push(f)]
    return fusion, out


def without(frames: list[SkeletonFrame], sensor: str) -> list[SkeletonFrame]:
    lo, hi = OUTAGE_NS
    return [f for f in frames if not (f.sensor_id == sensor and lo <= f.host_time_ns < hi)]


def test_fuses_after_the_tpose_in_order_and_deterministically(
    calibration: Calibration, frames: list[SkeletonFrame]
) -> None:
    fusion, out = run(calibration, frames)
    assert fusion.fusing and fusion.reference is not None
    times = np.array([r.time_ns for r, _ in out])
    assert np.all(np.diff(times) > 0)  # every instant once, in order
    assert len(out) > 0.9 * 30 * 4  # about every frame of the timeline sensor
    assert out[0][1] > 1.5e9  # the first results wait for the T-pose window
    assert all(np.isfinite(r.fused.joints[0]).all() for r, _ in out[5:])
    _, again = run(calibration, frames)
    assert all(
        np.array_equal(a.fused.joints, b.fused.joints, equal_nan=True)
        for (a, _), (b, _) in zip(out, again, strict=True)
    )


@pytest.mark.parametrize("sensor", ["left", "front"])
def test_a_sensor_outage_never_stalls_the_output(
    calibration: Calibration, frames: list[SkeletonFrame], sensor: str
) -> None:
    fusion, out = run(calibration, without(frames, sensor))
    times = np.array([r.time_ns for r, _ in out])
    lag = np.array([h - r.time_ns for r, h in out])
    lo, hi = OUTAGE_NS
    inside = (times > lo + 0.1e9) & (times < hi - 0.1e9)
    assert np.diff(times[inside]).max() < 2.5 * PERIOD_NS  # instants keep coming at 30 Hz
    # Once the sensor has been silent DROP_AFTER_S, sync stops waiting for it at all.
    settled = inside & (times > lo + (DROP_AFTER_S + 0.1) * 1e9)
    assert lag[settled].max() < LIVE_MAX_WAIT_S * 1e9 / 2
    row = fusion.sensor_ids.index(sensor)
    assert all(
        np.isnan(r.view.joints[row]).all() for r, _ in out if lo + 0.1e9 < r.time_ns < hi - 0.2e9
    )
    after = [r for r, _ in out if r.time_ns > hi + 0.5e9]
    assert after and np.isfinite(after[-1].view.joints[row]).any()  # back in the fusion
    assert sensor in fusion.active_sensors and fusion.rebuilds >= 2


def test_foreign_and_out_of_order_frames_are_ignored(
    calibration: Calibration, frames: list[SkeletonFrame]
) -> None:
    fusion = LiveFusion(calibration)
    first = frames[0]
    stranger = SkeletonFrame("kitchen", 0, 1, 1, False, first.joints_in_sensor, first.tracking)
    assert fusion.push(stranger) == []
    fusion.push(first)
    fusion.push(first)
    assert fusion.dropped_out_of_order == 1
