"""The live 3D view: what is logged, on which timelines, read back from saved recordings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import rerun.chunk as rc

from capture.clip import MotionClip
from capture.layout import load_layout
from capture.net.bench import true_calibration
from capture.net.live_fusion import LiveFusion, LiveResult
from capture.net.wire import PointCloudFrame
from capture.sim.studio import SimulatedStudio, SimulationConfig
from capture.view import APPLICATION_ID, FRAME_TIMELINE, HOST_TIMELINE, ViewError, open_studio_view

LAYOUT = load_layout("four")


@pytest.fixture(scope="module")
def results(precog_kicks: MotionClip) -> tuple[SimulatedStudio, list[LiveResult]]:
    studio = SimulatedStudio(
        precog_kicks, LAYOUT, SimulationConfig(seconds=1.0, seed=4, tpose_seconds=1.0)
    )
    fusion = LiveFusion(true_calibration("front", studio.true_world_from_sensor))
    out = [r for f in studio.frames(kinds=("skeleton",)) for r in fusion.push(f)]  # type: ignore[arg-type]
    assert out
    return studio, out[:20]


def chunks_of(path: Path) -> dict[str, list[rc.Chunk]]:
    by_path: dict[str, list[rc.Chunk]] = {}
    for chunk in rc.RrdReader(path).stream().to_chunks():
        by_path.setdefault(chunk.entity_path, []).append(chunk)
    return by_path


def column(chunks: list[rc.Chunk], name: str) -> list[object]:
    values: list[object] = []
    for c in chunks:
        values += c.to_record_batch().column(name).to_pylist()
    return values


def test_saved_view_holds_sensors_skeletons_fused_and_points(
    tmp_path: Path, results: tuple[SimulatedStudio, list[LiveResult]]
) -> None:
    studio, out = results
    calibration = true_calibration("front", studio.true_world_from_sensor)
    path = tmp_path / "view.rrd"
    view = open_studio_view(LAYOUT, calibration, save_path=path)
    for i, r in enumerate(out):
        view.log_result(r, i)
    points = np.array([[0.0, 0.0, 2.0], [0.1, 0.2, 2.5]], np.float32)
    view.log_points_from(PointCloudFrame("left", 3, 4, 500_000_000, points))
    view.log_event("sensor 'left' is missing")
    view.close()

    got = chunks_of(path)
    for sid in LAYOUT.sensor_ids:
        assert f"/world/sensors/{sid}" in got and f"/world/sensors/{sid}/frustum" in got
        assert sum(c.num_rows for c in got[f"/world/skeletons/{sid}"]) == len(out)
    fused = got["/world/fused"]
    assert all({HOST_TIMELINE, FRAME_TIMELINE} <= set(c.timeline_names) for c in fused)
    assert sorted(column(fused, FRAME_TIMELINE)) == list(range(len(out)))
    last = out[-1].fused
    tracked = np.flatnonzero(last.tracking > 0)
    assert column(fused, "Points3D:keypoint_ids")[-1] == tracked.tolist()
    logged = np.array(column(fused, "Points3D:positions")[-1], dtype=np.float64)
    assert np.allclose(logged, last.joints[tracked], atol=1e-6)
    # The cloud is placed by the sensor's pose: camera space to the world.
    pose = calibration.world_from_sensor("left")
    cloud = np.array(column(got["/world/points/left"], "Points3D:positions")[0])
    assert np.allclose(cloud, points @ pose[:3, :3].T + pose[:3, 3], atol=1e-5)
    assert "/events" in got


def test_memory_recording_and_no_display(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    stream = rr.RecordingStream(APPLICATION_ID)
    memory = stream.memory_recording()
    view = open_studio_view(LAYOUT, stream=stream)
    view.set_time(0, 0)
    view.log_fused(np.zeros((25, 3)), np.full(25, 2, np.uint8))
    stream.flush()
    data = memory.drain_as_bytes()
    (tmp_path / "m.rrd").write_bytes(data)
    assert "/world/fused" in chunks_of(tmp_path / "m.rrd")
    monkeypatch.setattr("capture.view.has_display", lambda: False)  # never spawn in tests
    with pytest.raises(ViewError, match="--view-save"):
        open_studio_view(LAYOUT)


def test_display_detection(monkeypatch: pytest.MonkeyPatch) -> None:
    from capture.view import has_display

    monkeypatch.setattr("sys.platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert not has_display()
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert has_display()
