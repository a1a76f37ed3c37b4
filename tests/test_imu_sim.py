"""The simulated foot IMU: datasheet-sized errors, physics of the strap, its clock."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from capture.clip import MotionClip
from capture.imu import sim
from capture.imu.protocol import ImuSample, StreamDecoder
from capture.placement import standardize
from capture.sim.studio import TrueMotion, centre_path

PERFECT = sim.ImuChip(np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3), np.eye(3), np.zeros((3, 3)))


@pytest.fixture(scope="module")
def motion(precog_kicks: MotionClip) -> TrueMotion:
    """Performer 1's Seq3 from the start to the end of the front left kick, after a T-pose."""
    clip = centre_path(standardize(precog_kicks.sliced(0, 70)))
    return TrueMotion(clip, 0.0, tpose_s=2.0)


def record(motion: TrueMotion, imu: sim.SimulatedImu, seed: int = 0) -> sim.ImuRecording:
    path = sim.sensor_motion(motion.positions, motion.fps, motion.start_s, imu)
    return sim.measure(path, imu, np.random.default_rng(seed))


def test_drawn_errors_stay_within_the_datasheet() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        imu = sim.draw_imu("left", rng)
        assert np.all(np.abs(imu.chip.accel_bias_g) <= sim.ACCEL_ZERO_G_TOL_G)
        assert np.all(np.abs(imu.chip.gyro_bias_dps) <= sim.GYRO_ZRO_TOL_DPS)
        for m in (imu.chip.accel_matrix, imu.chip.gyro_matrix):
            assert np.all(np.abs(np.diag(m) - 1) <= sim.SENSITIVITY_TOL)
            assert np.all(np.abs(m[~np.eye(3, dtype=bool)]) <= sim.CROSS_AXIS_TOL)
        assert abs(imu.clock.drift) <= sim.CLOCK_DRIFT_MAX
    with pytest.raises(ValueError, match="side"):
        sim.draw_imu("middle", rng)


def test_at_rest_it_reads_gravity_plus_its_offsets_with_datasheet_noise(
    motion: TrueMotion,
) -> None:
    imu = sim.draw_imu("right", np.random.default_rng(5))
    rec = record(motion, imu)
    hold = rec.true_time_s < 1.8  # the T-pose: nothing moves
    world_from_sensor = sim.sensor_motion(motion.positions, motion.fps, 0.0, imu).orientation(
        rec.true_time_s[hold]
    )
    gravity_in_sensor = world_from_sensor.inv().apply([0.0, 1.0, 0.0])
    expected = gravity_in_sensor @ imu.chip.accel_matrix.T + imu.chip.accel_bias_g
    assert np.allclose(rec.accel_g[hold].mean(axis=0), expected.mean(axis=0), atol=2e-3)
    # White noise at the density times the root of the bandwidth (3.9 mg, 0.05 deg/s).
    accel_sd = (rec.accel_g[hold] - expected).std(axis=0)
    assert np.allclose(accel_sd, sim.ACCEL_NOISE_G_RTHZ * np.sqrt(94.0), rtol=0.15)
    gyro = rec.gyro_dps[hold]
    assert np.allclose(gyro.mean(axis=0), imu.chip.gyro_bias_dps, atol=0.05)
    assert np.allclose(gyro.std(axis=0), 0.05, rtol=0.2)


def test_a_perfect_chip_measures_the_motion(motion: TrueMotion) -> None:
    imu = replace(sim.draw_imu("left", np.random.default_rng(1)), chip=PERFECT)
    path = sim.sensor_motion(motion.positions, motion.fps, 0.0, imu)
    rec = sim.measure(path, imu, np.random.default_rng(2))
    t = rec.true_time_s
    kick = (t > 3.4) & (t < 4.6)  # the front left kick, after the lead-in and the punch
    # The gyro integrated from the kick's start follows the true orientation all through it.
    idx = np.flatnonzero(kick)
    start = path.orientation(t[idx[0]])
    r = start
    swing, err = 0.0, 0.0
    for k in idx[1:]:
        w = np.radians(0.5 * (rec.gyro_dps[k - 1] + rec.gyro_dps[k]))
        r = r * Rotation.from_rotvec(w * (t[k] - t[k - 1]))
        true = path.orientation(t[k])
        swing = max(swing, float(np.degrees((start.inv() * true).magnitude())))
        err = max(err, float(np.degrees((r.inv() * true).magnitude())))
    assert swing > 30.0 and err < 1.5
    # Specific force turned into the world, plus gravity, is the sensor's acceleration.
    acc_world = path.orientation(t[idx]).apply(rec.accel_g[idx] * sim.GRAVITY_M_S2)
    acc_world -= np.array([0.0, sim.GRAVITY_M_S2, 0.0])
    assert np.abs(acc_world - path.position(t[idx], 2)).max() < 0.2
    assert np.abs(path.position(t[idx], 2)).max() > 10.0  # a kick: over 1 g of acceleration


def test_the_board_clock_and_the_link(motion: TrueMotion) -> None:
    imu = sim.draw_imu("left", np.random.default_rng(8))
    rec = record(motion, imu, seed=9)
    n = rec.seq.size - 1
    step_us = (rec.device_time_us[-1] - rec.device_time_us[0]) / n
    assert step_us == pytest.approx(1e6 / imu.rate_hz, abs=0.5)
    # The resonator is off: 200 device samples a second are 1 / (1 + drift) true seconds.
    true_step = (rec.true_time_s[-1] - rec.true_time_s[0]) / n
    assert true_step == pytest.approx(1 / (imu.rate_hz * (1 + imu.clock.drift)), rel=1e-4)
    delay = rec.receive_time_s - rec.true_time_s
    assert delay.min() >= sim.USB_BASE_LATENCY_S + sim.DLPF_DELAY_S - 1e-9
    assert np.all(np.diff(rec.receive_time_s) >= 0)
    stream = sim.byte_stream(rec, np.random.default_rng(1))
    decoder = StreamDecoder()
    got = [m for _, data in stream for m in decoder.feed(data) if isinstance(m, ImuSample)]
    assert len(got) == int((~rec.lost & ~rec.corrupt).sum())
    assert decoder.stats.crc_errors >= 1 or not (rec.corrupt & ~rec.lost).any()
    assert decoder.info.name == "sim-left"


def test_shank_frames_follow_the_shank(motion: TrueMotion) -> None:
    joints = sim.lowpassed(motion.positions, motion.fps)
    frames = sim.shank_frames(joints, "right")
    shank = joints[:, 17] - joints[:, 18]  # knee - ankle, right
    shank /= np.linalg.norm(shank, axis=1, keepdims=True)
    z_axis = frames.apply([0.0, 0.0, 1.0])
    assert np.allclose(z_axis, shank, atol=1e-6)
    # In the T-pose the sensor's x axis points the way the performer faces (+z).
    assert np.allclose(frames[0].apply([1.0, 0.0, 0.0]), [0.0, 0.0, 1.0], atol=0.05)
