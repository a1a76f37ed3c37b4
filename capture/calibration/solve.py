"""Calibration of a whole studio from one recording: the wand, the T-pose, the floor.

The chain (each step's own module does the math):

1. For every depth frame of the wand phase (no body in the room), the tip cube's centre
   (:mod:`capture.calibration.wand_detect`), against the sensor's empty-room background frame.
2. Each sensor's tip track on the host clock (:mod:`capture.calibration.wand_sync`), the latency
   difference to the reference found from the wand's motion, and each sensor's pose
   relative to the reference by Kabsch on 300 samples 50 ms apart, chained through
   neighbours where a sensor does not overlap the reference (:mod:`capture.calibration.extrinsics`).
3. Optionally (``use_icp``), a trimmed ICP refinement on the user's T-pose point clouds
   (:mod:`capture.calibration.pointcloud`, :mod:`capture.calibration.icp`), the body-plane
   pre-rotation R_N
   reported for comparison; the refinement is kept only when it stays within
   :data:`ICP_MAX_CORRECTION_DEG` / :data:`ICP_MAX_CORRECTION_M` of the wand solution.
4. The world frame from the reference sensor's floor (its background frame): up is the
   floor normal, y = 0 the floor, the reference on the +z axis looking toward the origin,
   the origin under the centre of the sensors.

Reading the recording (:func:`gather_calibration_data`) is the only I/O; :func:`calibrate`
is pure.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.calibration.extrinsics import solve_extrinsics
from capture.calibration.file import Calibration, SensorCalibration
from capture.calibration.icp import icp
from capture.calibration.pointcloud import body_cloud, fit_floor_plane, plane_normal_rotation
from capture.calibration.wand_detect import TipDetection, detect_wand_tip
from capture.calibration.wand_sync import DEFAULT_SAMPLES, build_track
from capture.camera import depth_to_points
from capture.errors import CalibrationError
from capture.frames import DepthFrame, Intrinsics, SkeletonFrame
from capture.geometry import invert_pose
from capture.rigid import DegenerateGeometryError, pose_difference, rotation_angle_deg
from capture.skeleton import Joint as J

# Verdicts. The wand residual is the RMS distance between paired tip samples after the fit:
# with Kinect v2 depth noise and the cube-centre estimate it is 3-4 mm when all is well
# (measured in the simulated studios at 2.5-2.75 m);
# beyond 5 mm something (a bumped sensor, a bad sync) is worth a look; beyond 10 mm the
# fused skeletons will visibly disagree. Too few samples make the fit fragile.
GOOD_RESIDUAL_MM = 5.0
CHECK_RESIDUAL_MM = 10.0
GOOD_SAMPLES = 200
CHECK_SAMPLES = 100
# The T-pose frame used for ICP: the first body frame this long after the body appears
# (the user has settled into the pose).
TPOSE_PICK_DELAY_S = 0.8
# ICP may correct the wand solution by at most this much; a larger jump means the clouds
# overlap too little to be trusted and the wand solution is kept.
ICP_MAX_CORRECTION_DEG = 2.0
ICP_MAX_CORRECTION_M = 0.03
# After a calibration from the body, ICP only between sensors whose views lie this close,
# so that both see mostly the same surfaces: 45 degrees apart it took body starts of
# 5-15 mm to 2-4 mm, 90 degrees apart it slid them 15-20 mm within the guard above
# (docs/calibration.md, "From the body").
ICP_BODY_MAX_VIEW_DEG = 60.0
# The floor fit accepts planes tilted up to this much from the sensor's own up axis.
FLOOR_RANSAC_SEED = 0


@dataclass
class SensorData:
    """What calibration needs from one sensor's frames."""

    sensor_id: str
    intrinsics: Intrinsics
    background_mm: npt.NDArray[np.uint16] | None = None
    frame_device_ns: list[int] = field(default_factory=list)
    frame_host_ns: list[int] = field(default_factory=list)
    tip_device_ns: list[int] = field(default_factory=list)
    tips_in_sensor: list[FloatArray] = field(default_factory=list)
    wand_frames: int = 0  # depth frames of the wand phase looked at
    tpose_depth_mm: npt.NDArray[np.uint16] | None = None
    tpose_skeleton: SkeletonFrame | None = None
    depth_frames: int = 0


@dataclass(frozen=True)
class CalibrationData:
    sensors: dict[str, SensorData]
    source: str  # the recording's name


def gather_calibration_data(
    sensors: Iterable[tuple[str, Intrinsics]],
    skeleton_frames: Iterable[SkeletonFrame],
    depth_frames: Iterable[DepthFrame],
    source: str,
) -> CalibrationData:
    """Collect tips, clocks, backgrounds and T-pose frames (two passes over the frames)."""
    data = {sid: SensorData(sid, k) for sid, k in sensors}
    body: dict[tuple[str, int], SkeletonFrame] = {}
    first_body_ns: dict[str, int] = {}
    for f in skeleton_frames:
        d = data.get(f.sensor_id)
        if d is None:
            continue
        d.frame_device_ns.append(f.device_time_ns)
        d.frame_host_ns.append(f.host_time_ns)
        if f.body_tracked:
            body[(f.sensor_id, f.frame_index)] = f
            first_body_ns.setdefault(f.sensor_id, f.host_time_ns)
    for frame in depth_frames:
        d = data.get(frame.sensor_id)
        if d is None:
            continue
        d.depth_frames += 1
        if frame.is_background:
            d.background_mm = frame.depth_mm
            continue
        skeleton = body.get((frame.sensor_id, frame.frame_index))
        if skeleton is None:
            if d.background_mm is None:
                continue
            d.wand_frames += 1
            tip = detect_wand_tip(frame.depth_mm, d.background_mm, d.intrinsics)
            if tip is not None:
                d.tip_device_ns.append(frame.device_time_ns)
                d.tips_in_sensor.append(tip.tip_in_sensor)
        elif d.tpose_depth_mm is None:
            start = first_body_ns.get(frame.sensor_id, frame.host_time_ns)
            if frame.host_time_ns - start >= TPOSE_PICK_DELAY_S * 1e9:
                d.tpose_depth_mm = frame.depth_mm
                d.tpose_skeleton = skeleton
    return CalibrationData(data, source)


class LiveGatherer:
    """:func:`gather_calibration_data` as a studio's frames come, skeletons and depth in any
    order (``dojo calibrate --studio``): a depth frame of the wand phase is handed back to be
    detected (:meth:`depth` says which), its tip given in later (:meth:`tip`), so the tips
    are found while the wand still moves. Without a T-pose: ICP reads the recording.

    For the same frames (each sensor's in its own order) :meth:`data` holds the same tips,
    clocks and backgrounds as :func:`gather_calibration_data` (a test holds it to that).
    """

    def __init__(self, sensors: Iterable[tuple[str, Intrinsics]], source: str) -> None:
        self._data = {sid: SensorData(sid, k) for sid, k in sensors}
        self._source = source
        self._body: set[tuple[str, int]] = set()
        self._wand: list[tuple[str, int, int]] = []  # (sensor, frame index, device time)
        self._tips: dict[tuple[str, int], TipDetection | None] = {}

    def skeleton(self, f: SkeletonFrame) -> None:
        d = self._data.get(f.sensor_id)
        if d is None:
            return
        d.frame_device_ns.append(f.device_time_ns)
        d.frame_host_ns.append(f.host_time_ns)
        if f.body_tracked:
            self._body.add((f.sensor_id, f.frame_index))

    def depth(self, frame: DepthFrame) -> npt.NDArray[np.uint16] | None:
        """Take a depth frame; the sensor's background to detect its tip against, or None
        when there is nothing to detect (a background, an unknown sensor, no background
        yet)."""
        d = self._data.get(frame.sensor_id)
        if d is None:
            return None
        d.depth_frames += 1
        if frame.is_background:
            d.background_mm = frame.depth_mm
            return None
        if d.background_mm is None:
            return None
        self._wand.append((frame.sensor_id, frame.frame_index, frame.device_time_ns))
        return d.background_mm

    def tip(self, sensor_id: str, frame_index: int, found: TipDetection | None) -> None:
        self._tips[(sensor_id, frame_index)] = found

    @property
    def pending(self) -> int:
        """Depth frames handed out whose tip has not come back."""
        return sum(1 for s, i, _ in self._wand if (s, i) not in self._tips)

    def data(self) -> CalibrationData:
        """What was gathered, once every frame handed out has its tip."""
        if self.pending:
            raise CalibrationError(f"{self.pending} depth frames still wait for their wand tip")
        for sid, index, device_ns in self._wand:
            if (sid, index) in self._body:
                continue  # a body in the room: not the wand phase
            d = self._data[sid]
            d.wand_frames += 1
            found = self._tips[(sid, index)]
            if found is not None:
                d.tip_device_ns.append(device_ns)
                d.tips_in_sensor.append(found.tip_in_sensor)
        self._wand.clear()
        return CalibrationData(self._data, self._source)


@dataclass(frozen=True)
class IcpOutcome:
    applied: bool
    correction_deg: float
    correction_mm: float
    rms_mm: float
    plane_rotation_deg: float  # angle of R_N (the body-plane pre-rotation) after the wand fit
    reason: str


@dataclass(frozen=True)
class SensorOutcome:
    sensor_id: str
    world_from_sensor: FloatArray
    residual_rms_mm: float
    samples: int
    time_offset_ms: float
    chained_through: tuple[str, ...]
    verdict: str
    icp: IcpOutcome | None


@dataclass(frozen=True)
class CalibrationOutcome:
    reference: str
    sensors: tuple[SensorOutcome, ...]
    sensor_height_m: float  # the reference sensor above its floor
    solve_s: float  # time of the solve (after tip detection)
    floor_from: str = "the reference's depth"  # what placed the floor, for the report

    def to_calibration(self, source: str) -> Calibration:
        return Calibration(
            reference_sensor=self.reference,
            made_at=datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            recording=source,
            sensors=tuple(
                SensorCalibration(
                    s.sensor_id,
                    s.world_from_sensor,
                    s.residual_rms_mm,
                    s.samples,
                    s.time_offset_ms,
                    s.chained_through,
                )
                for s in self.sensors
            ),
        )


def verdict(residual_mm: float, samples: int) -> str:
    """``good``, ``check`` or ``redo`` (thresholds in the module constants)."""
    if residual_mm > CHECK_RESIDUAL_MM or samples < CHECK_SAMPLES:
        return "redo"
    if residual_mm > GOOD_RESIDUAL_MM or samples < GOOD_SAMPLES:
        return "check"
    return "good"


def world_from_reference(
    background_mm: npt.NDArray[np.uint16],
    intrinsics: Intrinsics,
    sensor_positions_in_ref: Mapping[str, FloatArray],
    reference: str,
) -> tuple[FloatArray, float]:
    """The world frame from the reference's floor; returns ``world_from_ref`` and its height."""
    normal, offset = floor_from_depth(background_mm, intrinsics, reference)
    return world_from_floor(normal, offset, sensor_positions_in_ref)


def floor_from_depth(
    depth_mm: npt.NDArray[np.uint16], intrinsics: Intrinsics, sensor_id: str
) -> tuple[FloatArray, float]:
    """The floor in a sensor's own space from one of its depth frames (the empty room's,
    best): ``(normal, offset)`` with ``normal . p = offset``, the normal up."""
    points = depth_to_points(depth_mm, intrinsics).astype(np.float64)
    if points.shape[0] < 1000:
        raise CalibrationError(
            f"sensor {sensor_id}: its background frame shows too little of the room "
            f"({points.shape[0]} points) to find the floor"
        )
    try:
        return fit_floor_plane(
            points, np.array([0.0, 1.0, 0.0]), np.random.default_rng(FLOOR_RANSAC_SEED)
        )
    except DegenerateGeometryError as exc:
        raise CalibrationError(f"sensor {sensor_id}: no floor in its depth frame ({exc})") from exc


def world_from_floor(
    normal: npt.ArrayLike, offset: float, sensor_positions_in_ref: Mapping[str, FloatArray]
) -> tuple[FloatArray, float]:
    """The world frame from the floor in the reference's space (``normal . p = offset``,
    normal up): up is the normal, y = 0 the floor, the reference on the +z axis looking
    toward the origin, the origin under the centre of the sensors. Returns ``world_from_ref``
    and the reference's height."""
    n = np.asarray(normal, dtype=np.float64)
    height = -float(offset)
    forward = np.array([0.0, 0.0, 1.0]) - n[2] * n
    z_w = -forward / np.linalg.norm(forward)  # the reference looks toward -z of the world
    x_w = np.cross(n, z_w)
    ref_from_world_rot = np.column_stack([x_w, n, z_w])
    rot = ref_from_world_rot.T  # world_from_ref rotation
    horizontal = [rot @ p for p in sensor_positions_in_ref.values()]
    centre = np.mean(horizontal, axis=0)
    distance = -float(centre[2])  # the origin lies ahead of the reference, under the centre
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = [0.0, height, distance]
    return out, height


def _refine_with_icp(
    ref: SensorData, other: SensorData, ref_from_sensor: FloatArray, start: str = "wand"
) -> tuple[FloatArray, IcpOutcome]:
    def cloud(d: SensorData) -> FloatArray | None:
        if d.tpose_depth_mm is None or d.background_mm is None or d.tpose_skeleton is None:
            return None
        s = d.tpose_skeleton
        feet = s.joints_in_sensor[[J.AnkleLeft, J.AnkleRight, J.FootLeft, J.FootRight]]
        feet = feet[np.isfinite(feet).all(axis=1)].astype(np.float64)
        spine = s.joints_in_sensor[[J.SpineBase, J.SpineMid]].astype(np.float64)
        if not np.isfinite(spine).all() or not feet.size:
            return None
        # Up from the upright user's spine, for the floor cut only: the cloud stays in the
        # sensor's own space (levelling it would change the frame ICP solves in).
        up = spine[1] - spine[0]
        return body_cloud(
            d.tpose_depth_mm,
            d.background_mm,
            d.intrinsics,
            foot_joints_in_sensor=feet,
            up=up / np.linalg.norm(up),
        )

    source, target = cloud(other), cloud(ref)
    if source is None or target is None or len(source) < 500 or len(target) < 500:
        return ref_from_sensor, IcpOutcome(
            False, 0.0, 0.0, float("nan"), float("nan"), "no T-pose depth frame"
        )
    moved = source @ ref_from_sensor[:3, :3].T + ref_from_sensor[:3, 3]
    plane_deg = rotation_angle_deg(plane_normal_rotation(moved, target))
    result = icp(source, target, initial=ref_from_sensor)
    rot_deg, trans_mm = pose_difference(result.target_from_source, ref_from_sensor)
    ok = rot_deg <= ICP_MAX_CORRECTION_DEG and trans_mm <= ICP_MAX_CORRECTION_M * 1000
    outcome = IcpOutcome(
        ok,
        rot_deg,
        trans_mm,
        result.rms_m * 1000,
        plane_deg,
        "applied" if ok else f"correction too large: {start} solution kept",
    )
    return (result.target_from_source if ok else ref_from_sensor), outcome


def refine_body_with_icp(outcome: CalibrationOutcome, data: CalibrationData) -> CalibrationOutcome:
    """A calibration from the body refined by ICP on the T-pose clouds, against the
    reference, for the sensors whose view lies within ICP_BODY_MAX_VIEW_DEG of the
    reference's (the others keep their pose, and their report says why)."""
    world = {s.sensor_id: s.world_from_sensor for s in outcome.sensors}
    ref = outcome.reference
    refined = []
    for s in outcome.sensors:
        if s.sensor_id == ref:
            refined.append(s)
            continue
        ref_from_sensor = invert_pose(world[ref]) @ s.world_from_sensor
        view_deg = float(np.degrees(np.arccos(np.clip(ref_from_sensor[2, 2], -1.0, 1.0))))
        if view_deg > ICP_BODY_MAX_VIEW_DEG:
            reason = f"views {view_deg:.0f} deg apart: too little surface seen by both"
            nan = float("nan")
            refined.append(replace(s, icp=IcpOutcome(False, 0.0, 0.0, nan, nan, reason)))
            continue
        new, icp_outcome = _refine_with_icp(
            data.sensors[ref], data.sensors[s.sensor_id], ref_from_sensor, "body"
        )
        pose = world[ref] @ new if icp_outcome.applied else s.world_from_sensor
        refined.append(replace(s, world_from_sensor=pose, icp=icp_outcome))
    return replace(outcome, sensors=tuple(refined))


def calibrate(
    data: CalibrationData,
    reference: str,
    use_icp: bool = False,
    max_samples: int = DEFAULT_SAMPLES,
) -> CalibrationOutcome:
    """Every sensor's ``world_from_sensor`` from gathered data (see the module docstring)."""
    if reference not in data.sensors:
        raise CalibrationError(
            f"reference sensor {reference} is not in the recording (sensors: "
            f"{', '.join(data.sensors)})"
        )
    for sid, d in data.sensors.items():
        if d.depth_frames == 0:
            raise CalibrationError(
                f"sensor {sid}: the recording has no depth frames for it; record the "
                "calibration with depth (dojo studio simulate ... --wand --depth calibration)"
            )
        if d.background_mm is None:
            raise CalibrationError(
                f"sensor {sid}: no empty-room background frame in the recording; it is "
                "needed to find the wand and the floor"
            )
    start = time.perf_counter()
    tracks = {}
    for sid, d in data.sensors.items():
        tips = np.array(d.tips_in_sensor).reshape(-1, 3)
        tracks[sid] = build_track(sid, d.frame_device_ns, d.frame_host_ns, d.tip_device_ns, tips)
    solved = solve_extrinsics(tracks, reference, max_samples=max_samples)
    ref_from = {sid: solved.ref_from_sensor(sid) for sid in data.sensors}
    icp_outcomes: dict[str, IcpOutcome | None] = dict.fromkeys(data.sensors)
    if use_icp:
        for sid in data.sensors:
            if sid != reference:
                ref_from[sid], icp_outcomes[sid] = _refine_with_icp(
                    data.sensors[reference], data.sensors[sid], ref_from[sid]
                )
    ref = data.sensors[reference]
    assert ref.background_mm is not None
    world_from_ref, height = world_from_reference(
        ref.background_mm, ref.intrinsics, {s: p[:3, 3] for s, p in ref_from.items()}, reference
    )
    outcomes = []
    for sid in data.sensors:
        e = solved[sid]
        outcomes.append(
            SensorOutcome(
                sensor_id=sid,
                world_from_sensor=world_from_ref @ ref_from[sid],
                residual_rms_mm=e.residual_rms_mm,
                samples=e.samples_used,
                time_offset_ms=e.time_offset_ms,
                chained_through=tuple(e.chained_through),
                verdict="good" if sid == reference else verdict(e.residual_rms_mm, e.samples_used),
                icp=icp_outcomes[sid],
            )
        )
    return CalibrationOutcome(reference, tuple(outcomes), height, time.perf_counter() - start)
