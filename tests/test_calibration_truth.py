import numpy as np

from capture.calibration.truth import errors_against_truth
from capture.geometry import yaw_rotation
from capture.layout import load_layout


def test_heading_and_floor_origin_are_not_errors_but_height_and_relative_poses_are() -> None:
    truth = {s.sensor_id: s.world_from_sensor() for s in load_layout("four").sensors}
    gauge = np.eye(4)
    gauge[:3, :3] = yaw_rotation(0.7)
    gauge[:3, 3] = [0.3, 0.0, -0.2]
    estimated = {k: gauge @ v for k, v in truth.items()}
    errors = errors_against_truth(estimated, truth, "front")
    assert all(e.rotation_deg < 1e-6 and e.translation_mm < 1e-6 for e in errors.values())

    estimated["left"] = estimated["left"].copy()
    estimated["left"][:3, 3] += gauge[:3, :3] @ np.array([0.004, 0.0, 0.0])
    lifted = {k: v.copy() for k, v in estimated.items()}
    for v in lifted.values():
        v[1, 3] += 0.01  # the floor 1 cm off: every sensor 10 mm too high
    errors = errors_against_truth(estimated, truth, "front")
    assert abs(errors["left"].translation_mm - 4.0) < 1e-6 and errors["back"].translation_mm < 1e-6
    lifted_errors = errors_against_truth(lifted, truth, "front")
    assert abs(lifted_errors["front"].translation_mm - 10.0) < 1e-6
