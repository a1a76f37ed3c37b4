import tomllib
from pathlib import Path

import numpy as np
import pytest

from capture.geometry import invert_pose, transform_points
from capture.layout import LAYOUTS_DIR, LayoutError, layout_to_toml, load_layout, parse_layout


@pytest.mark.parametrize("name,count", [("four", 4), ("eight", 8)])
def test_bundled_layouts(name: str, count: int) -> None:
    layout = load_layout(name)
    assert len(layout.sensors) == count
    assert layout.reference_sensor == "front"
    front = next(s for s in layout.sensors if s.sensor_id == "front")
    assert front.position_m[2] > 2.0 and abs(front.position_m[0]) < 1e-6  # on +z
    for s in layout.sensors:
        pose = s.world_from_sensor()
        r = pose[:3, :3]
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(r), 1.0)
        dist = np.linalg.norm(np.array(s.position_m)[[0, 2]])
        assert 2.0 <= dist <= 3.0
        forward = r[:, 2]
        assert forward[1] < -0.01  # tilted down toward the body
        # The studio centre at chest height is in front of the sensor, near the optical axis.
        centre = transform_points(invert_pose(pose), np.array([0.0, 0.85, 0.0]))
        assert centre[2] > 2.0 and abs(centre[0]) < 1e-6


def test_sensor_axes_follow_kinect_camera_space() -> None:
    front = load_layout("four").sensors[0].world_from_sensor()
    # The front sensor looks toward -z; its x axis (the sensor's left) is world -x.
    assert front[:3, 2] @ np.array([0, 0, -1.0]) > 0.99
    assert front[:3, 0] @ np.array([-1.0, 0, 0]) > 0.99


def test_round_trip() -> None:
    layout = load_layout("eight")
    again = parse_layout(tomllib.loads(layout_to_toml(layout)), "round-trip")
    assert again == layout


def test_errors_name_the_field(tmp_path) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[sensor]]\nid = "a"\nposition_m = [0, 1]\ntarget_m = [0, 1, 0]\n')
    with pytest.raises(
        LayoutError, match=r"bad.toml: sensor\[0\].position_m: expected a list of 3"
    ):
        load_layout(bad)
    with pytest.raises(LayoutError, match="unknown layout 'nine'"):
        load_layout("nine")
    bad.write_text("name = ")
    with pytest.raises(LayoutError, match="not valid TOML"):
        load_layout(bad)


def test_a_misspelt_key_in_a_layout_file_is_refused(tmp_path: Path) -> None:
    text = (LAYOUTS_DIR / "four.toml").read_text()
    bad = tmp_path / "studio.toml"
    bad.write_text(text.replace("roll_deg", "rol_deg", 1))  # in the first [[sensor]]
    with pytest.raises(LayoutError, match="unknown key 'rol_deg'; the known keys are"):
        load_layout(bad)
    top = tmp_path / "top.toml"
    top.write_text("nominal_fsp = 30\n" + text)
    with pytest.raises(LayoutError, match=r"top level: unknown key 'nominal_fsp'"):
        load_layout(top)
