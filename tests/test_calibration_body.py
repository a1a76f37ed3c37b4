"""Calibration from the body: a simulated studio's sensors found from half a minute of a
real salsa take, no wand; time offsets of seconds found too; each sensor levelled on the
floor its depth shows where the recording has depth; bad input named."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from capture.calibration.body import (
    BodyFrames,
    SensorFloor,
    body_frames,
    calibrate_from_body,
    sensor_floors,
    solve_from_body,
)
from capture.calibration.solve import CalibrationOutcome
from capture.calibration.truth import errors_against_truth
from capture.errors import CalibrationError
from capture.frames import SkeletonFrame
from capture.geometry import invert_pose
from capture.layout import load_layout
from capture.rigid import pose_difference, yaw_of_covariance
from capture.sim.studio import SimulatedStudio, SimulationConfig
from trainer.cli import main
from trainer.motion_input import load_motion
from trainer.paths import DEMO_CLIP, DEMO_CLIP_FPS


@pytest.fixture(scope="module")
def studio() -> SimulatedStudio:
    clip = load_motion(str(DEMO_CLIP), DEMO_CLIP_FPS)
    config = SimulationConfig(seconds=32.0, seed=2, tpose_seconds=2.0)
    return SimulatedStudio(clip, load_layout("four"), config)


def frames_of(studio: SimulatedStudio) -> dict[str, BodyFrames]:
    return body_frames(f for f in studio.frames(("skeleton",)) if isinstance(f, SkeletonFrame))


def floors_of(studio: SimulatedStudio) -> dict[str, SensorFloor]:
    infos = studio.sensors()
    backgrounds = [studio.background_frame(s.sensor_id) for s in infos]
    return sensor_floors(backgrounds, {s.sensor_id: s.intrinsics for s in infos})


def test_the_turn_about_the_vertical_alone() -> None:
    rng = np.random.default_rng(3)
    p = rng.normal(size=(200, 3))
    angle = np.radians(37.0)
    yaw = np.array(
        [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    )
    q = p @ yaw.T + rng.normal(scale=0.01, size=p.shape)
    np.testing.assert_allclose(yaw_of_covariance(p.T @ q), yaw, atol=2e-3)
    # A tilt in the data cannot leak in: the result turns about +y only.
    tilt = np.array([[1, 0, 0], [0, np.cos(0.2), -np.sin(0.2)], [0, np.sin(0.2), np.cos(0.2)]])
    r = yaw_of_covariance(p.T @ (q @ tilt.T))
    np.testing.assert_array_equal(r[1], [0.0, 1.0, 0.0])
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


def test_every_sensor_levelled_on_the_floor_its_depth_shows(studio: SimulatedStudio) -> None:
    truth = studio.true_world_from_sensor
    floors = floors_of(studio)
    assert set(floors) == set(truth)
    for sid, floor in floors.items():
        true_up = invert_pose(truth[sid])[:3, :3] @ np.array([0.0, 1.0, 0.0])
        assert np.degrees(np.arccos(min(1.0, floor.normal @ true_up))) < 0.05, sid
        assert abs(-floor.offset - truth[sid][1, 3]) < 0.005, sid  # the sensor's height
    frames = frames_of(studio)
    levelled = calibrate_from_body(frames, "front", floors=floors)
    feet = calibrate_from_body(frames, "front")
    assert (levelled.floor_from, feet.floor_from) == ("every sensor's depth", "the feet")

    def worst(outcome: CalibrationOutcome) -> tuple[float, float]:
        errors = errors_against_truth(
            {s.sensor_id: s.world_from_sensor for s in outcome.sensors}, truth, "front"
        )
        return max(e.rotation_deg for e in errors.values()), max(
            e.translation_mm for e in errors.values()
        )

    # Regression bounds (measured 0.23 deg, 11.5 mm levelled; 1.07 deg, 33.9 mm from the feet).
    rot, trans = worst(levelled)
    assert rot < 0.5 and trans < 20.0, (rot, trans)
    assert worst(feet)[0] > 2 * rot
    # Levelled, each sensor keeps the floor: its up is the reference's up.
    for s in levelled.sensors:
        sensor_up = s.world_from_sensor[:3, :3] @ floors[s.sensor_id].normal
        np.testing.assert_allclose(sensor_up, [0.0, 1.0, 0.0], atol=1e-9)


def test_poses_and_time_offsets_from_the_body(studio: SimulatedStudio) -> None:
    truth = studio.true_world_from_sensor
    latency = {sid: run.clock.latency_s for sid, run in studio.runs.items()}
    solved = solve_from_body(frames_of(studio), "front")
    for sid, s in solved.items():
        true_rel = invert_pose(truth["front"]) @ truth[sid]
        rot, trans = pose_difference(s.ref_from_sensor, true_rel)
        # Regression bounds, looser than the goals dojo eval calibration --from-body reports.
        assert rot < 1.5 and trans < 60.0, (sid, rot, trans)
        assert abs(s.time_offset_ms - 1e3 * (latency[sid] - latency["front"])) < 10.0, sid
    assert solved["back"].swapped_share > 0.5  # the back sensor sees the back: labels crossed


def test_a_file_started_seconds_late_is_found(studio: SimulatedStudio) -> None:
    frames = frames_of(studio)
    late = frames["left"]
    frames["left"] = replace(late, host_ns=late.host_ns + 1_300_000_000)
    solved = solve_from_body(frames, "front")
    latency = {sid: run.clock.latency_s for sid, run in studio.runs.items()}
    true_ms = 1300.0 + 1e3 * (latency["left"] - latency["front"])
    assert abs(solved["left"].time_offset_ms - true_ms) < 10.0


def test_the_calibration_file_and_the_verdicts(
    studio: SimulatedStudio, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from capture.recording.writer import RecordingWriter

    rec = tmp_path / "body.mcap"
    with RecordingWriter(
        rec, studio.sensors(), true_sensor_poses=studio.true_world_from_sensor
    ) as w:
        for f in studio.frames(("skeleton",)):
            w.write(f)
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--from-body", str(rec), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "verdict (from the body)" in text and out.is_file()
    assert "(the floor from the feet)" in text  # skeletons only: no depth to level on
    outcome = calibrate_from_body(frames_of(studio), "front")
    assert {s.verdict for s in outcome.sensors} == {"good"}
    assert 0.8 < outcome.sensor_height_m < 1.6


def test_a_sensor_that_never_sees_a_body_is_named(studio: SimulatedStudio) -> None:
    frames = frames_of(studio)
    blind = frames["right"]
    frames["right"] = replace(blind, states=np.zeros_like(blind.states))
    with pytest.raises(CalibrationError, match="sensor right never tracked a body"):
        solve_from_body(frames, "front")


def test_a_recording_with_depth_levels_every_sensor(
    studio: SimulatedStudio, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from capture.recording.writer import RecordingWriter

    rec = tmp_path / "body_depth.mcap"
    truth = studio.true_world_from_sensor
    with RecordingWriter(rec, studio.sensors(), true_sensor_poses=truth) as w:
        for s in studio.sensors():
            w.write(studio.background_frame(s.sensor_id))
        for f in studio.frames(("skeleton",)):
            w.write(f)
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--from-body", str(rec), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["floor_from"] == "every sensor's depth"
    assert max(s["truth_rotation_deg"] for s in report["sensors"]) < 0.5


def test_a_depth_floor_that_is_not_under_the_feet_is_not_used(studio: SimulatedStudio) -> None:
    floors = floors_of(studio)
    table = floors["left"]  # a table top 0.7 m up, taken for the floor
    floors["left"] = SensorFloor(table.normal, table.offset + 0.7)
    outcome = calibrate_from_body(frames_of(studio), "front", floors=floors)
    assert outcome.floor_from.startswith("the reference's depth; left's depth floor lies 0.6")
    assert outcome.floor_from.endswith("m above its feet, not used")


def test_icp_after_the_body_only_between_sensors_that_see_the_same_surfaces(
    studio: SimulatedStudio, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from capture.frames import DepthFrame
    from capture.recording.writer import RecordingWriter

    rec = tmp_path / "body_icp.mcap"
    with RecordingWriter(
        rec, studio.sensors(), true_sensor_poses=studio.true_world_from_sensor
    ) as w:
        for s in studio.sensors():
            w.write(studio.background_frame(s.sensor_id))
        for f in studio.frames(("skeleton",)):
            w.write(f)
            # One depth frame of the T-pose hold per sensor, 1 s in: the cloud ICP needs.
            if f.frame_index == 30:
                rng = np.random.default_rng(0)
                image = studio.render_depth(f.sensor_id, 30, rng)
                w.write(DepthFrame(f.sensor_id, 30, f.device_time_ns, f.host_time_ns, image))
    out = tmp_path / "cal.toml"
    argv = ["calibrate", "--from-body", "--icp", str(rec), "--out", str(out), "--json"]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    icp = {s["sensor"]: s.get("icp") for s in report["sensors"]}
    assert icp["front"] is None  # the reference
    # The four sensors stand 90 degrees apart: none sees enough of another's surfaces.
    for sid in ("left", "back", "right"):
        assert not icp[sid]["applied"] and "deg apart" in icp[sid]["reason"], icp[sid]


def test_icp_after_the_body_refines_a_neighbour_45_degrees_away() -> None:
    from capture.calibration.solve import (
        CalibrationData,
        CalibrationOutcome,
        SensorData,
        SensorOutcome,
        refine_body_with_icp,
    )

    clip = load_motion(str(DEMO_CLIP), DEMO_CLIP_FPS)
    eight = SimulatedStudio(
        clip, load_layout("eight"), SimulationConfig(seconds=0.5, seed=0, tpose_seconds=1.0)
    )
    truth = eight.true_world_from_sensor
    skeletons = {
        f.sensor_id: f
        for f in eight.frames(("skeleton",))
        if isinstance(f, SkeletonFrame) and f.frame_index == 15  # half a second in
    }
    data = {}
    for s in eight.sensors():
        sid = s.sensor_id
        tpose = None
        if sid in ("front", "front_left"):  # the T-pose clouds of these two only
            tpose = eight.render_depth(sid, 15, np.random.default_rng(1))
        data[sid] = SensorData(
            sid,
            s.intrinsics,
            background_mm=eight.background_frame(sid).depth_mm,
            tpose_depth_mm=tpose,
            tpose_skeleton=skeletons[sid] if tpose is not None else None,
        )
    # A body calibration 12 mm off for every sensor but the reference.
    shifted = {sid: pose.copy() for sid, pose in truth.items()}
    for sid, pose in shifted.items():
        if sid != "front":
            pose[:3, 3] += [0.012, 0.0, 0.0]
    outcome = CalibrationOutcome(
        "front",
        tuple(
            SensorOutcome(sid, pose, 80.0, 600, 0.0, (), "good", None)
            for sid, pose in shifted.items()
        ),
        1.1,
        0.0,
        "every sensor's depth",
    )
    result = refine_body_with_icp(outcome, CalibrationData(data, "t"))
    refined = {s.sensor_id: s for s in result.sensors}
    before = pose_difference(shifted["front_left"], truth["front_left"])[1]
    after = pose_difference(refined["front_left"].world_from_sensor, truth["front_left"])[1]
    icp = refined["front_left"].icp
    assert icp is not None and icp.applied and after < before / 2, (before, after, icp)
    # 45 degrees on the other side, but no T-pose cloud: kept, and said why.
    kept = refined["front_right"]
    assert kept.icp is not None and not kept.icp.applied and "T-pose" in kept.icp.reason
    np.testing.assert_array_equal(kept.world_from_sensor, shifted["front_right"])
    left = refined["left"].icp  # 90 degrees: kept without trying
    assert left is not None and not left.applied and left.reason.startswith("views 90 deg")
