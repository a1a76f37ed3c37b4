"""Frame types every sensor source yields (simulator, replay, network, real devices)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from capture.skeleton import JOINT_COUNT

DEPTH_WIDTH = 512
DEPTH_HEIGHT = 424


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole depth-camera intrinsics in pixels, and the sensor's valid range."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = DEPTH_WIDTH
    height: int = DEPTH_HEIGHT
    min_range_m: float = 0.5
    max_range_m: float = 4.5


# One Kinect v2 unit's depth intrinsics (docs/simulator.md, Depth images).
KINECT_V2_DEPTH = Intrinsics(fx=365.456, fy=365.456, cx=254.878, cy=205.395)
# An Azure Kinect's depth camera in the narrow unbinned mode (640x576, fx about 504 px),
# centre-cropped to 512x424 as the azure driver sends it: where a source has no factory
# calibration of its own (a body-tracking file).
AZURE_NFOV_CROPPED = Intrinsics(504.0, 504.0, 255.5, 211.5, min_range_m=0.5, max_range_m=3.86)


@dataclass(frozen=True)
class SensorInfo:
    """What a source says about one of its sensors."""

    sensor_id: str
    intrinsics: Intrinsics
    nominal_fps: float = 30.0
    # False for a driver without a body tracker (depth only: its frames never hold a body).
    tracks_bodies: bool = True
    # The sync cable: "standalone" (none), "master" (its captures trigger the others) or
    # "subordinate" (captures on the master's pulse, ``sync_delay_us`` after it).
    sync_role: str = "standalone"
    sync_delay_us: int = 0


@dataclass(frozen=True)
class SkeletonFrame:
    """One body-tracker frame of one sensor, in that sensor's Kinect camera space.

    ``joints_in_sensor``: ``(25, 3) float32`` metres, NaN where not tracked;
    ``tracking``: ``(25,) uint8`` (0 not tracked, 1 inferred, 2 tracked).
    """

    sensor_id: str
    frame_index: int
    device_time_ns: int
    host_time_ns: int
    body_tracked: bool
    joints_in_sensor: npt.NDArray[np.float32]
    tracking: npt.NDArray[np.uint8]

    def __post_init__(self) -> None:
        if self.joints_in_sensor.shape != (JOINT_COUNT, 3):
            raise ValueError(
                f"joints must be ({JOINT_COUNT}, 3), got {self.joints_in_sensor.shape}"
            )
        if self.tracking.shape != (JOINT_COUNT,):
            raise ValueError(f"tracking must be ({JOINT_COUNT},), got {self.tracking.shape}")


@dataclass(frozen=True)
class DepthFrame:
    """One depth image, ``(424, 512) uint16`` millimetres, 0 where there is no return.

    ``is_background`` marks the saved empty-room frame used for background subtraction.
    """

    sensor_id: str
    frame_index: int
    device_time_ns: int
    host_time_ns: int
    depth_mm: npt.NDArray[np.uint16]
    is_background: bool = False


SensorFrame = SkeletonFrame | DepthFrame


@dataclass(frozen=True)
class TruthFrame:
    """Ground truth at one instant of true time: only evaluation reads it."""

    time_ns: int
    joints_in_world: npt.NDArray[np.float32]
    wand_tip_in_world: npt.NDArray[np.float32] | None = None
