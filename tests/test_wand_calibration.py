"""Wand calibration: tip detection in depth images, clock sync and latency alignment of the
tip tracks, and the extrinsic solve, on synthetic data and end to end on the simulator."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from capture.arrays import FloatArray
from capture.calibration.extrinsics import ExtrinsicsResult, path_spread_m, solve_extrinsics
from capture.calibration.wand_detect import (
    CUBE_SURFACE_TO_CENTRE_FACTOR,
    WAND_CUBE_EDGE_M,
    detect_wand_tip,
    expected_surface_offset_m,
)
from capture.calibration.wand_sync import (
    DEFAULT_SAMPLES,
    SAMPLE_PERIOD_S,
    SensorTrack,
    build_track,
    common_sample_times,
    estimate_time_offset,
)
from capture.camera import project_points
from capture.clock_fit import fit_clock
from capture.errors import CalibrationError
from capture.frames import KINECT_V2_DEPTH, Intrinsics, SkeletonFrame
from capture.geometry import invert_pose, transform_points
from capture.layout import load_layout, look_at_pose
from capture.rigid import pose_difference, random_pose
from capture.sim.depth import (
    DEFAULT_ROOM,
    DepthRender,
    apply_kinect_noise,
    background_depth,
    render_depth,
)
from capture.sim.studio import SimulatedStudio, SimulationConfig
from capture.sim.wand import WandPose
from expert_db.readers import read_clip

CLIP = Path(__file__).resolve().parents[1] / "assets" / "clips" / "Seq1_1.csv"
K = KINECT_V2_DEPTH
# A front sensor 2.5 m out at 1.1 m, looking at the studio centre (as in layout "four").
FRONT = look_at_pose(np.array([0.0, 1.1, 2.5]), np.array([0.0, 0.85, 0.0]))
FPS = 30.0


def _to_sensor(pose: FloatArray, point_in_world: FloatArray) -> FloatArray:
    return np.asarray(transform_points(invert_pose(pose), point_in_world[None])[0])


def _random_wand(rng: np.random.Generator, centre: FloatArray, spread_m: float) -> WandPose:
    """A wand near ``centre`` with the stick leaning down in a random heading."""
    heading = rng.uniform(0.0, 2.0 * np.pi)
    down = rng.uniform(0.3, 0.9)
    side = np.sqrt(1.0 - down * down)
    stick = np.array([side * np.cos(heading), -down, side * np.sin(heading)])
    return WandPose(centre + rng.uniform(-spread_m, spread_m, 3), stick)


# --- detection ------------------------------------------------------------------------------


def test_expected_offset_is_the_mean_of_the_surface_centroid_offset() -> None:
    rng = np.random.default_rng(0)
    d = rng.normal(size=(200_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    factor = np.mean(1.0 / np.abs(d).sum(axis=1))
    assert factor == pytest.approx(CUBE_SURFACE_TO_CENTRE_FACTOR, abs=0.001)
    assert 1.0 / np.sqrt(3.0) < CUBE_SURFACE_TO_CENTRE_FACTOR < 1.0
    assert expected_surface_offset_m() == pytest.approx(0.5 * WAND_CUBE_EDGE_M * factor, abs=1e-4)


@pytest.mark.parametrize("stick", [[0.0, -1.0, 0.0], [0.3, -0.8, 0.5], [-0.6, -0.5, 0.2]])
def test_surface_mean_of_a_rendered_cube_lies_where_the_formula_says(stick: list[float]) -> None:
    # Noise-free, cube only: the pixel mean of the visible surface lies (a/2) / |d|_1 in front
    # of the centre, d the viewing direction in the cube's axes (face-on: a/2).
    pose = look_at_pose(np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 0.0]))
    wand = WandPose(np.array([0.0, 1.0, 0.0]), np.array(stick), stick_length_m=0.0)
    render = render_depth(pose, K, None, wand, None)
    rows, cols = np.nonzero(render.depth_m > 0)
    z = render.depth_m[rows, cols].astype(np.float64)
    points = np.stack([(K.cx - cols) * z / K.fx, (K.cy - rows) * z / K.fy, z], axis=1)
    centre = _to_sensor(pose, wand.tip_in_world)
    view = wand.cube_axes().T @ (wand.tip_in_world - pose[:3, 3])
    expected = 0.5 * WAND_CUBE_EDGE_M / float(np.abs(view / np.linalg.norm(view)).sum())
    offset = float(np.linalg.norm(centre) - np.linalg.norm(points.mean(axis=0)))
    assert offset == pytest.approx(expected, abs=0.001)


def test_detected_cube_centre_is_within_a_few_mm_at_two_to_three_metres() -> None:
    rng = np.random.default_rng(2)
    background = background_depth(FRONT, K, DEFAULT_ROOM, rng)
    errors, along, along_mean_only, misses = [], [], [], 0
    for _ in range(30):
        # Centres 2-3 m from the sensor, around the studio centre.
        wand = _random_wand(rng, np.array([0.0, 1.0, 0.0]), 0.45)
        depth = apply_kinect_noise(render_depth(FRONT, K, None, wand, DEFAULT_ROOM), K, rng)
        true = _to_sensor(FRONT, wand.tip_in_world)
        assert 1.9 < np.linalg.norm(true) < 3.1
        found = detect_wand_tip(depth, background, K)
        plain = detect_wand_tip(depth, background, K, face_fit=False)
        if found is None or plain is None:
            misses += 1
            continue
        ray = true / np.linalg.norm(true)
        errors.append(np.linalg.norm(found.tip_in_sensor - true))
        along.append((found.tip_in_sensor - true) @ ray)
        along_mean_only.append((plain.tip_in_sensor - true) @ ray)
        assert found.face_fit and found.pixel_count > 20
        assert found.mean_depth_m == pytest.approx(found.surface_mean_in_sensor[2])
    errors_mm = 1000 * np.array(errors)
    assert misses <= 2
    assert np.median(errors_mm) < 3.0
    assert np.percentile(errors_mm, 90) < 6.0
    # No bias along the viewing ray (which would not average out in a calibration) ...
    assert abs(1000 * np.mean(along)) < 1.0
    # ... which the plain surface mean has: it loses the rim and sits nearer the sensor.
    assert -8.0 < 1000 * np.mean(along_mean_only) < -2.0


def test_the_stick_is_ignored() -> None:
    rng = np.random.default_rng(3)
    background = background_depth(FRONT, K, DEFAULT_ROOM, rng)
    tip = np.array([0.2, 1.0, 0.1])
    to_sensor = FRONT[:3, 3] - tip
    to_sensor /= np.linalg.norm(to_sensor)
    # Sideways and down, across the image, and leaning toward the sensor (nearer, wider).
    for direction in ([1.0, -0.3, 0.0], [0.0, -1.0, 0.0], 0.7 * to_sensor + [0.0, -0.7, 0.0]):
        wand = WandPose(tip, np.array(direction))
        depth = apply_kinect_noise(render_depth(FRONT, K, None, wand, DEFAULT_ROOM), K, rng)
        found = detect_wand_tip(depth, background, K)
        assert found is not None
        assert np.linalg.norm(found.tip_in_sensor - _to_sensor(FRONT, tip)) < 0.006
        # The stick's 50 cm would add well over a hundred pixels; the cube is ~70-130.
        assert found.pixel_count < 160
    # A stick without its cube is no detection.
    stick_only = WandPose(tip, np.array([1.0, -0.3, 0.0]), cube_edge_m=0.002)
    depth = apply_kinect_noise(render_depth(FRONT, K, None, stick_only, DEFAULT_ROOM), K, rng)
    assert detect_wand_tip(depth, background, K) is None


def _nearest(a: DepthRender, b: DepthRender) -> DepthRender:
    """Two renders of one camera merged as a z-buffer would."""
    closer = (b.depth_m > 0) & ((a.depth_m == 0) | (b.depth_m < a.depth_m))
    return DepthRender(
        np.where(closer, b.depth_m, a.depth_m),
        np.where(closer, b.incidence_rad, a.incidence_rad),
        np.where(closer, b.label, a.label),
        np.where(closer, b.surface_id, a.surface_id),
    )


def test_no_wand_or_two_cubes_give_no_detection() -> None:
    rng = np.random.default_rng(4)
    empty = render_depth(FRONT, K, None, None, DEFAULT_ROOM)
    background = apply_kinect_noise(empty, K, rng)
    assert detect_wand_tip(apply_kinect_noise(empty, K, rng), background, K) is None
    one = WandPose(np.array([-0.4, 1.0, 0.0]), np.array([0.0, -1.0, 0.2]))
    two = WandPose(np.array([0.4, 1.2, 0.0]), np.array([0.0, -1.0, -0.2]))
    renders = [_nearest(empty, render_depth(FRONT, K, None, w, None)) for w in (one, two)]
    for render in renders:  # each alone is a clear cube ...
        assert detect_wand_tip(apply_kinect_noise(render, K, rng), background, K) is not None
    both = _nearest(renders[0], render_depth(FRONT, K, None, two, None))
    # ... together they are ambiguous.
    assert detect_wand_tip(apply_kinect_noise(both, K, rng), background, K) is None
    with pytest.raises(ValueError, match="depth image"):
        detect_wand_tip(np.zeros((10, 10), np.uint16), background, K)


# --- clocks and tracks -------------------------------------------------------------------------


def _sensor_frames(
    rng: np.random.Generator, seconds: float, latency_s: float, drift: float = 25e-6
) -> tuple[FloatArray, npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """True capture times, device and host times of a free-running 30 fps sensor with
    receive jitter and late frames (held up, and the ones behind them)."""
    n = np.arange(int(seconds * FPS))
    phase = rng.uniform(0.0, 1.0 / FPS)
    device_s = 1234.5 + phase + n / FPS
    capture_s = (device_s - 1234.5) / (1.0 + drift)
    delay = latency_s + rng.normal(0.0, 0.003, n.size)
    delay += (rng.random(n.size) < 0.02) * rng.uniform(0.02, 0.06, n.size)
    host_s = np.maximum.accumulate(capture_s + delay)
    return (
        capture_s,
        np.round(device_s * 1e9).astype(np.int64),
        np.round(host_s * 1e9).astype(np.int64),
    )


def test_clock_fit_ignores_late_frames_where_least_squares_does_not() -> None:
    rng = np.random.default_rng(5)
    capture_s, device_ns, host_ns = _sensor_frames(rng, 20.0, latency_s=0.060)
    clock = fit_clock(device_ns, host_ns, "front")
    mapped_s = clock.host_time_ns(device_ns) * 1e-9
    error_ms = 1000 * (mapped_s - capture_s - 0.060)
    assert abs(np.mean(error_ms)) < 0.3 and np.std(error_ms) < 0.2
    # 3 ms of jitter over 20 s pin the rate to ~20 ppm: enough, since the mapping is what
    # counts (above), and that stays within a fraction of a millisecond.
    assert clock.rate == pytest.approx(1.0 / (1.0 + 25e-6), abs=4e-5)
    assert 2.5 < clock.residual_sd_ns * 1e-6 < 3.5  # the receive jitter
    plain = np.polyfit((device_ns - device_ns[0]) * 1e-9, (host_ns - host_ns[0]) * 1e-9, 1)
    plain_ms = 1000 * (np.polyval(plain, (device_ns - device_ns[0]) * 1e-9) + host_ns[0] * 1e-9)
    assert np.mean(plain_ms - 1000 * capture_s - 60.0) > 0.5  # late frames pull it late
    with pytest.raises(CalibrationError, match="sensor left"):
        fit_clock(device_ns[:5], host_ns[:5], "left")


def test_clock_fit_on_the_simulator_recovers_capture_time_plus_latency() -> None:
    studio = SimulatedStudio(
        read_clip(CLIP), load_layout("four"), SimulationConfig(seconds=10, seed=8)
    )
    for sensor_id, run in studio.runs.items():
        s = run.schedule
        clock = fit_clock(s.device_time_ns, s.host_time_ns, sensor_id)
        error_ms = 1000 * (clock.host_time_ns(s.device_time_ns) * 1e-9 - s.capture_time_s)
        error_ms -= 1000 * run.clock.latency_s
        # 3 ms of receive jitter over ~230 frames leaves ~0.2 ms on the mean (and the late
        # frames, trimmed, would add several ms).
        assert abs(np.mean(error_ms)) < 1.0, sensor_id
        assert np.std(error_ms) < 1.0, sensor_id  # the 0.5 ms capture jitter, mostly


def _path(t_s: FloatArray) -> FloatArray:
    """A smooth tip path sweeping about 1.6 x 1.4 x 1.6 m at hand speeds (up to ~1 m/s)."""
    t = np.asarray(t_s, dtype=np.float64)[:, None]
    freq = np.array([0.09, 0.13, 0.07])
    amplitude = np.array([0.8, 0.7, 0.8])
    return np.asarray(
        np.array([0.0, 1.1, 0.0])
        + amplitude * np.sin(2 * np.pi * freq * t + [0.3, 1.1, 2.0])
        + 0.1 * np.sin(2 * np.pi * 3.1 * freq * t)
    )


def test_track_interpolates_one_missing_frame_but_not_two() -> None:
    t_s = np.arange(0.0, 4.0, 1.0 / FPS)
    keep = np.ones(t_s.size, dtype=bool)
    keep[40] = False  # one missed frame
    keep[80:82] = False  # two in a row
    times_ns = np.round(t_s[keep] * 1e9).astype(np.int64)
    track = SensorTrack("s", times_ns, _path(t_s[keep]), max_gap_ns=round(2.5e9 / FPS))
    missing = np.round(t_s[[40, 80, 81]] * 1e9).astype(np.int64)
    assert track.covered(missing).tolist() == [True, False, False]
    bridged = track.positions_at(missing[:1])
    assert np.linalg.norm(bridged - _path(t_s[[40]])) < 0.0005
    assert np.isnan(track.positions_at(missing[1:])).all()
    between = np.round((t_s[10:60] + 0.4 / FPS) * 1e9).astype(np.int64)
    expected = _path(between.astype(np.float64) * 1e-9)
    assert np.abs(track.positions_at(between) - expected).max() < 0.0005
    outside = np.array([times_ns[0] - 1, times_ns[-1] + 1])
    assert not track.covered(outside).any()


def test_common_sample_times_every_50_ms_inside_every_track() -> None:
    a = SensorTrack("a", np.arange(0, 20_000_000_000, 33_000_000), np.zeros((607, 3)), 90_000_000)
    b = SensorTrack(
        "b", np.arange(3_000_000_000, 25_000_000_000, 33_000_000), np.zeros((667, 3)), 90_000_000
    )
    times = common_sample_times([a, b])
    assert times.size == DEFAULT_SAMPLES
    assert np.all(np.diff(times) == round(SAMPLE_PERIOD_S * 1e9))
    assert times[0] >= b.start_ns and times[-1] <= a.end_ns
    assert common_sample_times([a, b], max_samples=None).size == 17_000_000_000 // 50_000_000
    late = SensorTrack("c", np.arange(30, 40) * 1_000_000_000, np.zeros((10, 3)), 2_000_000_000)
    assert common_sample_times([a, late]).size == 0


def _synthetic_tracks(
    rng: np.random.Generator,
    latencies_s: dict[str, float],
    ref_from_sensor: dict[str, FloatArray],
    seconds: float = 16.0,
    noise_m: float = 0.002,
    visible: dict[str, Callable[[FloatArray], npt.NDArray[np.bool_]]] | None = None,
    path: Callable[[FloatArray], FloatArray] = _path,
) -> dict[str, SensorTrack]:
    """Each sensor's tip track built from its frames' device/host times and noisy tip
    positions in its own camera space (the path is given in the reference's space)."""
    tracks = {}
    for sensor_id, latency in latencies_s.items():
        capture_s, device_ns, host_ns = _sensor_frames(
            rng, seconds, latency, rng.uniform(-4e-5, 4e-5)
        )
        seen = np.ones(capture_s.size, dtype=bool)
        if visible is not None and sensor_id in visible:
            seen = visible[sensor_id](capture_s)
        tips = transform_points(invert_pose(ref_from_sensor[sensor_id]), path(capture_s[seen]))
        tips += rng.normal(0.0, noise_m, tips.shape)
        tracks[sensor_id] = build_track(sensor_id, device_ns, host_ns, device_ns[seen], tips)
    return tracks


def test_latency_offset_is_recovered_and_fixes_the_pairing() -> None:
    rng = np.random.default_rng(6)
    poses = {"ref": np.eye(4), "other": random_pose(rng)}
    tracks = _synthetic_tracks(rng, {"ref": 0.035, "other": 0.082}, poses)
    times = common_sample_times(list(tracks.values()))
    found = estimate_time_offset(tracks["ref"], tracks["other"], times)
    # Each clock fit carries ~0.3 ms of its own (3 ms receive jitter over 480 frames), so the
    # tracks' offset is the latency difference to within about a millisecond.
    assert found.offset_ms == pytest.approx(47.0, abs=1.5)
    assert not found.at_limit and found.pairs > 250
    aligned = solve_extrinsics(tracks, "ref")["other"]
    raw = solve_extrinsics(tracks, "ref", align_time=False)["other"]
    assert aligned.time_offset_ms == pytest.approx(47.0, abs=1.5)
    assert raw.time_offset_ms == 0.0
    rot, trans = pose_difference(aligned.ref_from_sensor, poses["other"])
    raw_rot, raw_trans = pose_difference(raw.ref_from_sensor, poses["other"])
    assert rot < 0.05 and trans < 1.5
    # The noise of the two tracks, 2 mm per axis each: at most sqrt(3 * 8) = 4.9 mm (less,
    # since interpolation averages neighbouring samples).
    assert aligned.residual_rms_mm < 5.0
    # Unaligned, 47 ms at up to ~1 m/s leave centimetres between the pairs, and a rotation
    # off by most of a degree (about 3 cm at 2.5 m).
    assert raw.residual_rms_mm > 20.0
    assert raw_rot > 0.3 and raw_rot > 20 * rot and raw_trans > 3.0


# --- the solve -------------------------------------------------------------------------------


def test_solve_recovers_every_sensor_and_trims_false_detections() -> None:
    rng = np.random.default_rng(7)
    ids = ["front", "left", "back", "right"]
    poses = {"front": np.eye(4), **{s: random_pose(rng) for s in ids[1:]}}
    latencies = {s: float(rng.uniform(0.03, 0.09)) for s in ids}
    tracks = _synthetic_tracks(rng, latencies, poses)
    # One sensor mistakes something else for the cube now and then: 3% of its samples.
    bad = tracks["left"]
    tips = bad.tip_in_sensor.copy()
    wrong = np.asarray(rng.random(tips.shape[0]) < 0.03)
    tips[wrong] += rng.normal(0.0, 0.15, (int(np.count_nonzero(wrong)), 3))
    tracks["left"] = SensorTrack("left", bad.time_ns, tips, bad.max_gap_ns, bad.clock)
    result = solve_extrinsics(tracks, "front")
    assert isinstance(result, ExtrinsicsResult) and result.reference == "front"
    assert np.allclose(result.ref_from_sensor("front"), np.eye(4))
    for s in ids[1:]:
        e = result[s]
        rot, trans = pose_difference(e.ref_from_sensor, poses[s])
        assert rot < 0.05 and trans < 1.5, s
        assert e.time_offset_ms == pytest.approx(
            1000 * (latencies[s] - latencies["front"]), abs=1.5
        )
        assert e.chained_through == []
        assert e.residual_rms_mm < 5.0
    # Outliers (and the interpolated samples next to them) were dropped, little else.
    assert 200 < result["left"].samples_used < result["back"].samples_used


def test_a_sensor_that_misses_the_reference_is_chained_through_a_neighbour() -> None:
    rng = np.random.default_rng(9)
    poses = {"front": np.eye(4), "left": random_pose(rng), "back": random_pose(rng)}
    latencies = {"front": 0.040, "left": 0.075, "back": 0.055}
    visible = {
        "front": lambda t: t < 8.0,  # the reference sees the first half ...
        "back": lambda t: t > 9.0,  # ... the back sensor the second; left sees it all
    }
    tracks = _synthetic_tracks(rng, latencies, poses, visible=visible)
    result = solve_extrinsics(tracks, "front")
    assert result["left"].chained_through == []
    assert result["back"].chained_through == ["left"]
    rot, trans = pose_difference(result["back"].ref_from_sensor, poses["back"])
    assert rot < 0.1 and trans < 3.0
    assert result["back"].time_offset_ms == pytest.approx(15.0, abs=1.5)


def test_errors_name_the_sensor_and_say_what_to_do() -> None:
    rng = np.random.default_rng(10)
    poses = {"front": np.eye(4), "left": random_pose(rng), "back": random_pose(rng)}
    latencies = {"front": 0.040, "left": 0.075, "back": 0.055}
    tracks = _synthetic_tracks(rng, latencies, poses, seconds=12.0)

    never = dict(tracks)
    never["back"] = SensorTrack("back", np.zeros(0, np.int64), np.zeros((0, 3)), 90_000_000)
    with pytest.raises(CalibrationError, match="never seen by sensor back"):
        solve_extrinsics(never, "front")

    few = _synthetic_tracks(
        rng, latencies, poses, seconds=12.0, visible={"left": lambda t: t < 2.0}
    )
    with pytest.raises(CalibrationError, match="too few wand samples from sensor left"):
        solve_extrinsics(few, "front")

    apart = _synthetic_tracks(
        rng,
        latencies,
        poses,
        seconds=12.0,
        visible={"front": lambda t: t < 5.0, "left": lambda t: t < 5.0, "back": lambda t: t > 6.0},
    )
    with pytest.raises(CalibrationError, match="sensor back saw the wand at times no other"):
        solve_extrinsics(apart, "front")

    with pytest.raises(CalibrationError, match="reference sensor top"):
        solve_extrinsics(tracks, "top")


def _flat_path(t_s: FloatArray) -> FloatArray:
    """The path squashed to 4 mm of height: a horizontal sheet."""
    p = _path(t_s)
    p[:, 1] = 1.1 + 0.002 * np.sin(7.0 * t_s)
    return p


def _straight_path(t_s: FloatArray) -> FloatArray:
    """Back and forth along one line."""
    return np.asarray(
        np.array([0.0, 1.1, 0.0]) + np.sin(0.6 * t_s)[:, None] * np.array([0.8, 0.1, 0.3])
    )


@pytest.mark.parametrize(
    ("path", "words"),
    [
        (_flat_path, r"sensor left .* nearly a plane .* x [0-9]+ mm\).* up and down"),
        (_straight_path, r"sensor left .* nearly a line"),
    ],
)
def test_degenerate_paths_are_refused(path: Callable[[FloatArray], FloatArray], words: str) -> None:
    rng = np.random.default_rng(11)
    # The left sensor looks along the reference's x axis: its own y is still up.
    left = np.eye(4)
    left[:3, :3] = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    left[:3, 3] = [2.5, 0.0, 2.5]
    tracks = _synthetic_tracks(
        rng, {"front": 0.04, "left": 0.07}, {"front": np.eye(4), "left": left}, 12.0, path=path
    )
    with pytest.raises(CalibrationError, match=words):
        solve_extrinsics(tracks, "front")


def test_path_spread_reports_principal_extents() -> None:
    rng = np.random.default_rng(12)
    box = rng.uniform(-0.5, 0.5, (2000, 3)) * [2.0, 1.0, 0.01]
    extents, axes = path_spread_m(box @ random_pose(rng)[:3, :3].T)
    assert extents[0] == pytest.approx(1.92, abs=0.05)
    assert extents[1] == pytest.approx(0.96, abs=0.05)
    assert extents[2] < 0.011
    assert axes.shape == (3, 3)


# --- end to end on the simulator --------------------------------------------------------------

WAND_SECONDS = 8.0  # 160 samples at 50 ms: a unit test; the paper's 300 are an evaluation
CROP_PAD_PX = 4  # pixels around the wand's projection rendered (noise looks 1 px around)


def _wand_depth(
    studio: SimulatedStudio,
    sensor_id: str,
    index: int,
    room_frame: npt.NDArray[np.uint16],
    rng: np.random.Generator,
) -> npt.NDArray[np.uint16]:
    """Frame ``index`` of a sensor as the simulator renders it, ray cast only around the
    wand: the empty room elsewhere is a separately noised frame (the exact render costs
    ~35 ms a frame; this ~1 ms). The same functions render the window, with the
    intrinsics shifted to it."""
    run = studio.runs[sensor_id]
    intr = run.info.intrinsics
    pose = studio.true_world_from_sensor[sensor_id]
    assert studio.wand_path is not None
    wand = studio.wand_path.pose_at(float(run.schedule.capture_time_s[index]))
    reach = wand.cube_edge_m  # beyond the cube's half diagonal and the stick's radius
    signs = np.array(list(np.ndindex(2, 2, 2)), dtype=np.float64) * 2.0 - 1.0
    ends = np.stack([wand.tip_in_world, wand.hand_in_world])
    corners = (ends[:, None, :] + reach * signs[None]).reshape(-1, 3)
    in_sensor = transform_points(invert_pose(pose), corners)
    frame = room_frame.copy()
    if np.min(in_sensor[:, 2]) < 0.1:
        return frame
    uv = project_points(in_sensor, intr)
    c0 = int(np.clip(np.floor(uv[:, 0].min()) - CROP_PAD_PX, 0, intr.width))
    c1 = int(np.clip(np.ceil(uv[:, 0].max()) + CROP_PAD_PX + 1, 0, intr.width))
    r0 = int(np.clip(np.floor(uv[:, 1].min()) - CROP_PAD_PX, 0, intr.height))
    r1 = int(np.clip(np.ceil(uv[:, 1].max()) + CROP_PAD_PX + 1, 0, intr.height))
    if c1 - c0 < 3 or r1 - r0 < 3:
        return frame
    window: Intrinsics = dataclasses.replace(
        intr, cx=intr.cx - c0, cy=intr.cy - r0, width=c1 - c0, height=r1 - r0
    )
    render = render_depth(pose, window, None, wand, studio.room)
    frame[r0:r1, c0:c1] = apply_kinect_noise(render, window, rng)
    return frame


@dataclasses.dataclass
class _Calibration:
    studio: SimulatedStudio
    tracks: dict[str, SensorTrack]
    aligned: ExtrinsicsResult
    raw: ExtrinsicsResult
    detected_share: dict[str, float]

    def errors(self, result: ExtrinsicsResult) -> dict[str, tuple[float, float]]:
        ref = result.reference
        world = self.studio.true_world_from_sensor
        return {
            s: pose_difference(e.ref_from_sensor, invert_pose(world[ref]) @ world[s])
            for s, e in result.sensors.items()
        }

    def true_offset_ms(self, sensor_id: str) -> float:
        runs = self.studio.runs
        return 1000.0 * (
            runs[sensor_id].clock.latency_s - runs[self.aligned.reference].clock.latency_s
        )


def _calibrate(seed: int, wand_seconds: float, layout_name: str = "four") -> _Calibration:
    """The simulated studio's wand phase through detection, sync and the solve."""
    layout = load_layout(layout_name)
    config = SimulationConfig(
        seconds=0.5,
        depth="none",  # depth is rendered below, only around the wand
        wand=True,
        wand_seconds=wand_seconds,
        calibration_pose_seconds=0.0,
        seed=seed,
    )
    studio = SimulatedStudio(read_clip(CLIP), layout, config)
    times: dict[str, tuple[list[int], list[int]]] = {s: ([], []) for s in studio.runs}
    for frame in studio.frames():
        assert isinstance(frame, SkeletonFrame)
        times[frame.sensor_id][0].append(frame.device_time_ns)
        times[frame.sensor_id][1].append(frame.host_time_ns)
    tracks, share = {}, {}
    for k, (sensor_id, run) in enumerate(studio.runs.items()):
        rng = np.random.default_rng([seed, k])
        pose = studio.true_world_from_sensor[sensor_id]
        background = background_depth(pose, run.info.intrinsics, studio.room, rng)
        rooms = [background_depth(pose, run.info.intrinsics, studio.room, rng) for _ in range(2)]
        device, tips = [], []
        wand_frames = np.flatnonzero(run.schedule.capture_time_s <= wand_seconds)
        for i in wand_frames:
            depth = _wand_depth(studio, sensor_id, int(i), rooms[i % 2], rng)
            found = detect_wand_tip(depth, background, run.info.intrinsics)
            if found is not None:
                device.append(int(run.schedule.device_time_ns[i]))
                tips.append(found.tip_in_sensor)
        share[sensor_id] = len(device) / wand_frames.size
        tracks[sensor_id] = build_track(
            sensor_id, times[sensor_id][0], times[sensor_id][1], device, np.reshape(tips, (-1, 3))
        )
    return _Calibration(
        studio=studio,
        tracks=tracks,
        aligned=solve_extrinsics(tracks, layout.reference_sensor),
        raw=solve_extrinsics(tracks, layout.reference_sensor, align_time=False),
        detected_share=share,
    )


@pytest.fixture(scope="module")
def calibration() -> _Calibration:
    # Seed 3: sensor latencies 45-86 ms, up to 30 ms apart from the reference's.
    return _calibrate(seed=3, wand_seconds=WAND_SECONDS)


def test_windowed_render_matches_the_simulators_own_frames(calibration: _Calibration) -> None:
    studio = calibration.studio
    sensor_id = "left"
    run = studio.runs[sensor_id]
    rng = np.random.default_rng(13)
    pose = studio.true_world_from_sensor[sensor_id]
    background = background_depth(pose, run.info.intrinsics, studio.room, rng)
    room = background_depth(pose, run.info.intrinsics, studio.room, rng)
    assert studio.wand_path is not None
    for index in (20, 110):
        exact = studio.render_depth(sensor_id, index, rng)
        windowed = _wand_depth(studio, sensor_id, index, room, rng)
        true_tip = _to_sensor(
            pose, studio.wand_path.tip_positions([run.schedule.capture_time_s[index]])[0]
        )
        for depth in (exact, windowed):
            found = detect_wand_tip(depth, background, run.info.intrinsics)
            assert found is not None
            assert np.linalg.norm(found.tip_in_sensor - true_tip) < 0.008
        # The same wand pixels light up in both.
        lit_exact = (exact > 0) & (exact < background.astype(np.int32) - 100)
        lit_window = (windowed > 0) & (windowed < background.astype(np.int32) - 100)
        assert abs(int(lit_exact.sum()) - int(lit_window.sum())) < 0.2 * lit_exact.sum()


def test_end_to_end_calibration_on_the_simulator(calibration: _Calibration) -> None:
    assert min(calibration.detected_share.values()) > 0.85
    errors = calibration.errors(calibration.aligned)
    for sensor_id, (rot, trans) in errors.items():
        e = calibration.aligned[sensor_id]
        assert rot < 0.3 and trans < 5.0, (sensor_id, rot, trans)
        assert e.time_offset_ms == pytest.approx(calibration.true_offset_ms(sensor_id), abs=2.0)
        assert e.chained_through == []
        assert e.residual_rms_mm < 6.0
        assert e.samples_used > 120


def test_without_latency_alignment_the_calibration_is_off_by_centimetres(
    calibration: _Calibration,
) -> None:
    aligned = calibration.errors(calibration.aligned)
    raw = calibration.errors(calibration.raw)
    # The sensor farthest in latency from the reference (~30 ms: ~2 cm of wand travel).
    worst = max(
        (s for s in raw if s != calibration.aligned.reference),
        key=lambda s: abs(calibration.true_offset_ms(s)),
    )
    assert abs(calibration.true_offset_ms(worst)) > 25.0
    assert raw[worst][1] > 10.0 and raw[worst][1] > 4 * aligned[worst][1]
    assert raw[worst][0] > 2 * aligned[worst][0]
    assert calibration.raw[worst].residual_rms_mm > 2 * calibration.aligned[worst].residual_rms_mm
