"""Studio layouts: where the sensors stand, read from TOML into frozen dataclasses."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import tomli_w

from assets import ASSETS_DIR
from capture.errors import CaptureError
from capture.frames import KINECT_V2_DEPTH, Intrinsics
from capture.toml_file import TomlFileError, read_toml_file, unknown_key_message

LAYOUTS_DIR = ASSETS_DIR / "studios"


class LayoutError(CaptureError, ValueError):
    """A studio layout file is missing a field or has a bad value."""


@dataclass(frozen=True)
class SensorPlacement:
    """One sensor: its id, where it stands and the point it looks at (world, metres)."""

    sensor_id: str
    position_m: tuple[float, float, float]
    target_m: tuple[float, float, float]
    roll_deg: float = 0.0

    def world_from_sensor(self) -> npt.NDArray[np.float64]:
        return look_at_pose(np.array(self.position_m), np.array(self.target_m), self.roll_deg)


@dataclass(frozen=True)
class StudioLayout:
    name: str
    description: str
    reference_sensor: str
    sensors: tuple[SensorPlacement, ...]
    intrinsics: Intrinsics = KINECT_V2_DEPTH
    nominal_fps: float = 30.0

    @property
    def sensor_ids(self) -> tuple[str, ...]:
        return tuple(s.sensor_id for s in self.sensors)


def look_at_pose(
    position: npt.NDArray[np.float64], target: npt.NDArray[np.float64], roll_deg: float = 0.0
) -> npt.NDArray[np.float64]:
    """``world_from_sensor`` for a Kinect at ``position`` looking at ``target``.

    Kinect camera space: z forward (away from the sensor), y up, x to the sensor's left.
    """
    z = target - position
    z = z / np.linalg.norm(z)
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)
    if np.linalg.norm(x) < 1e-9:
        raise LayoutError("a sensor cannot look straight up or down")
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.radians(roll_deg)
    c, s = np.cos(r), np.sin(r)
    x, y = c * x + s * y, -s * x + c * y
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, position
    return pose


def _vec3(value: object, where: str) -> tuple[float, float, float]:
    if not (isinstance(value, list) and len(value) == 3):
        raise LayoutError(f"{where}: expected a list of 3 numbers, got {value!r}")
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise LayoutError(f"{where}: expected numbers, got {value!r}") from exc
    if not all(np.isfinite(out)):
        raise LayoutError(f"{where}: values must be finite, got {value!r}")
    return out  # type: ignore[return-value]


def _finite(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise LayoutError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def parse_layout(data: dict[str, object], source: str) -> StudioLayout:
    """Build a layout from parsed TOML; errors name ``source`` and the field."""
    try:
        name = str(data["name"])
        raw_sensors = data["sensor"]
    except KeyError as exc:
        raise LayoutError(f"{source}: missing field {exc.args[0]!r}") from exc
    if not isinstance(raw_sensors, list) or not raw_sensors:
        raise LayoutError(f"{source}: expected at least one [[sensor]] table")
    sensors = []
    for i, raw in enumerate(raw_sensors):
        where = f"{source}: sensor[{i}]"
        if not isinstance(raw, dict) or "id" not in raw:
            raise LayoutError(f"{where}: expected a table with an 'id'")
        for key in ("position_m", "target_m"):
            if key not in raw:
                raise LayoutError(f"{where} ({raw['id']}): missing field {key!r}")
        sensors.append(
            SensorPlacement(
                sensor_id=str(raw["id"]),
                position_m=_vec3(raw["position_m"], f"{where}.position_m"),
                target_m=_vec3(raw["target_m"], f"{where}.target_m"),
                roll_deg=_finite(raw.get("roll_deg", 0.0), f"{where}.roll_deg"),
            )
        )
    ids = [s.sensor_id for s in sensors]
    if len(set(ids)) != len(ids):
        raise LayoutError(f"{source}: sensor ids must be unique, got {ids}")
    reference = str(data.get("reference_sensor", ids[0]))
    if reference not in ids:
        raise LayoutError(f"{source}: reference_sensor {reference!r} is not one of {ids}")
    for s in sensors:
        if np.allclose(s.position_m, s.target_m):
            raise LayoutError(f"{source}: sensor {s.sensor_id!r}: target_m is its position_m")
        try:
            s.world_from_sensor()  # validates the geometry now, not deep inside the simulator
        except LayoutError as exc:
            raise LayoutError(f"{source}: sensor {s.sensor_id!r}: {exc}") from exc
    nominal_fps = _finite(data.get("nominal_fps", 30.0), f"{source}: nominal_fps")
    if nominal_fps <= 0:
        raise LayoutError(f"{source}: nominal_fps must be above 0, got {nominal_fps!r}")
    return StudioLayout(
        name=name,
        description=str(data.get("description", "")),
        reference_sensor=reference,
        sensors=tuple(sensors),
        nominal_fps=nominal_fps,
    )


def layout_to_toml(layout: StudioLayout) -> str:
    """The TOML text of a layout (round-trips through :func:`parse_layout`)."""
    return tomli_w.dumps(layout_data(layout))


def layout_data(layout: StudioLayout) -> dict[str, Any]:
    """The layout as TOML data: its keys, then a ``sensor`` table per sensor."""
    return {
        "name": layout.name,
        "description": layout.description,
        "reference_sensor": layout.reference_sensor,
        "nominal_fps": float(layout.nominal_fps),
        "sensor": [
            {
                "id": s.sensor_id,
                "position_m": [float(v) for v in s.position_m],
                "target_m": [float(v) for v in s.target_m],
                "roll_deg": float(s.roll_deg),
            }
            for s in layout.sensors
        ],
    }


def load_layout(name_or_path: str | Path) -> StudioLayout:
    """Load a bundled layout by name (``four``, ``eight``) or a TOML file by path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = LAYOUTS_DIR / f"{name_or_path}.toml"
        if not path.exists():
            known = sorted(p.stem for p in LAYOUTS_DIR.glob("*.toml"))
            raise LayoutError(f"unknown layout {name_or_path!r}; bundled layouts: {known}")
    try:
        data = read_toml_file(path, "layout file")
    except TomlFileError as exc:
        raise LayoutError(str(exc)) from exc
    _check_keys(data, LAYOUT_KEYS, f"{path}: top level")
    sensors = data.get("sensor")
    for i, raw in enumerate(sensors if isinstance(sensors, list) else []):
        if isinstance(raw, dict):
            _check_keys(raw, SENSOR_KEYS, f"{path}: [[sensor]] {i + 1}")
    return parse_layout(data, str(path))


# The keys a layout file may hold; a misspelt one (``rol_deg``) is refused, not ignored.
LAYOUT_KEYS = ("name", "description", "reference_sensor", "nominal_fps", "sensor")
SENSOR_KEYS = ("id", "position_m", "target_m", "roll_deg")


def _check_keys(raw: dict[str, object], known: tuple[str, ...], where: str) -> dict[str, object]:
    message = unknown_key_message(raw, known, where)
    if message:
        raise LayoutError(message)
    return raw
