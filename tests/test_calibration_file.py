from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from capture.calibration.file import (
    Calibration,
    CalibrationFileError,
    SensorCalibration,
    calibration_to_toml,
    load_calibration,
    parse_calibration,
    write_calibration,
)
from capture.rigid import random_pose


def _calibration(seed: int = 0) -> Calibration:
    rng = np.random.default_rng(seed)
    sensors = tuple(
        SensorCalibration(
            sid, random_pose(rng), 1.5 + i, 280 + i, 12.5 * i, () if i < 2 else ("left",)
        )
        for i, sid in enumerate(("front", "left", "back"))
    )
    return Calibration("front", "2026-12-14T16:00:00Z", "rec.mcap", sensors)


def test_round_trip_exact(tmp_path: Path) -> None:
    cal = _calibration()
    path = tmp_path / "calibration.toml"
    write_calibration(cal, path)
    again = load_calibration(path, known_sensors=["front", "left", "back"])
    assert again.reference_sensor == "front" and again.recording == "rec.mcap"
    for a, b in zip(cal.sensors, again.sensors, strict=True):
        assert a.sensor_id == b.sensor_id and a.samples == b.samples
        assert np.array_equal(a.world_from_sensor, b.world_from_sensor)
        assert a.residual_rms_mm == b.residual_rms_mm and a.chained_through == b.chained_through


def test_never_overwrites_without_force(tmp_path: Path) -> None:
    path = tmp_path / "calibration.toml"
    path.write_text("mine")
    with pytest.raises(FileExistsError, match="--force"):
        write_calibration(_calibration(), path)
    assert path.read_text() == "mine"
    write_calibration(_calibration(), path, force=True)
    assert load_calibration(path).sensor_ids == ("front", "left", "back")


def _data() -> dict[str, object]:
    return tomllib.loads(calibration_to_toml(_calibration()))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda s: s.__setitem__(
                "world_from_sensor", [[2.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
            ),
            "not a rotation",
        ),
        (
            lambda s: s.__setitem__(
                "world_from_sensor", [[-1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
            ),
            "reflection",
        ),
        (lambda s: s.__setitem__("world_from_sensor", [[1.0, 0, 0], [0, 1, 0], [0, 0, 1]]), "4x4"),
        (
            lambda s: s.__setitem__(
                "world_from_sensor",
                [[float("nan"), 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
            ),
            "finite",
        ),
        (lambda s: s.__setitem__("residual_rms_mm", "small"), "residual_rms_mm"),
        (lambda s: s.__setitem__("samples", -3), "samples"),
        (
            lambda s: s.__setitem__(
                "world_from_sensor", [[1.0, 0, 0, 1e12], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
            ),
            "sits 1e\\+12 m from the world origin; a studio is at most 100 m across",
        ),
        (
            lambda s: s.__setitem__("time_offset_ms", 86_400_000.0),
            "time_offset_ms = 8.64e\\+07; a sensor's latency offset is within \\+-2000 ms",
        ),
    ],
)
def test_bad_sensor_entries_name_the_sensor(change, message: str) -> None:  # type: ignore[no-untyped-def]
    data = _data()
    change(data["sensor"][1])  # type: ignore[index]
    with pytest.raises(CalibrationFileError, match=rf"sensor 'left'.*{message}"):
        parse_calibration(data, "cal.toml")


def test_known_sensors_must_match() -> None:
    with pytest.raises(CalibrationFileError, match=r"does not have: \['back'\]"):
        parse_calibration(_data(), "cal.toml", known_sensors=["front", "left"])
    with pytest.raises(
        CalibrationFileError, match=r"no calibration for studio sensors \['right'\]"
    ):
        parse_calibration(_data(), "cal.toml", known_sensors=["front", "left", "back", "right"])


def test_not_a_calibration_file(tmp_path: Path) -> None:
    bad = tmp_path / "x.toml"
    bad.write_text('name = "four"\n')
    with pytest.raises(CalibrationFileError, match="not a calibration file"):
        load_calibration(bad)
    with pytest.raises(CalibrationFileError, match="no such calibration file"):
        load_calibration(tmp_path / "missing.toml")


def test_a_rotation_rounded_by_hand_says_by_how_much() -> None:
    data = _data()
    sensor = data["sensor"][1]  # type: ignore[index]
    pose = sensor["world_from_sensor"]
    sensor["world_from_sensor"] = [[round(v, 4) for v in row] for row in pose]
    with pytest.raises(CalibrationFileError) as info:
        parse_calibration(data, "cal.toml")
    text = str(info.value)
    assert "sensor 'left'" in text and "R R^T differs from the identity by" in text
    assert "over the 1e-06 allowed (were its numbers rounded?" in text
