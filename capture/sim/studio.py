"""The simulated studio: a real motion clip captured by simulated Kinect v2 sensors.

It is one :class:`~capture.source.SensorSource`: skeleton frames (and depth frames where
asked) of every sensor, merged in the order the server would receive them, plus the
ground truth (true joints, true sensor poses) that only evaluation reads.

Time: true time is the host clock, zero at the start of the recording. With a wand phase,
the wand is waved through the empty studio first and the motion starts after it.
"""

from __future__ import annotations

import heapq
import zlib
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from capture.arrays import FloatArray
from capture.clip import MotionClip
from capture.errors import CaptureError
from capture.frames import DepthFrame, SensorFrame, SensorInfo, SkeletonFrame, TruthFrame
from capture.geometry import invert_pose
from capture.layout import StudioLayout
from capture.placement import complete_skeleton, standardize
from capture.poses import t_pose_with_bones
from capture.sim.body import body_capsules, joint_occlusion
from capture.sim.clocks import FrameSchedule, SensorClock, frame_schedule, sample_clock
from capture.sim.depth import (
    Room,
    apply_kinect_noise,
    background_depth,
    render_depth,
    with_range_error,
)
from capture.sim.tracker import TrackerOutput, simulate_tracker
from capture.sim.tracker_models import TRACKER_MODELS
from capture.sim.wand import WandPath, scripted_wand_path
from capture.skeleton import JOINT_NAMES, bone_lengths
from capture.skeleton import Joint as J

DepthMode = Literal["none", "calibration", "all"]

# Installation error of each sensor against its layout position: a tripod placed by hand
# is off by a few centimetres and degrees; the pipeline never sees the true pose.
PLACEMENT_POSITION_SIGMA_M = 0.05
PLACEMENT_ANGLE_SIGMA_DEG = 2.0
# Stream id mixed into a placement seed (keeps it apart from other uses of the same number).
PLACEMENT_STREAM = 7_000_001
# The wand phase: 300 samples every 50 ms (the paper) need 15 s; one more second of margin.
WAND_SECONDS = 16.0
# With depth "calibration", depth frames cover the wand phase and the first seconds of the
# motion (the user standing for the body-cloud ICP and the ground normal).
CALIBRATION_POSE_SECONDS = 2.0
# With the wand, the performer then steps in and holds a T-pose for this long (the paper's
# calibration pose: body clouds for ICP, bone lengths), and moves into the clip's first
# frame over TPOSE_BLEND_S.
TPOSE_SECONDS = 2.0
TPOSE_BLEND_S = 0.5
# Ground truth is written at this rate (above the sensors' 30 fps, below mocap's 120).
TRUTH_FPS = 60.0


class SimulationError(CaptureError, ValueError):
    """A simulation that cannot run: a bad configuration value, or too little time."""


def _finite(value: float) -> bool:
    return bool(np.isfinite(value))


@dataclass(frozen=True)
class SimulationConfig:
    seconds: float | None = None  # of motion; None plays the whole clip
    seed: int = 0
    placement_seed: int | None = None  # the studio's installation; None: drawn from seed
    depth: DepthMode = "none"
    wand: bool = False
    wand_seconds: float = WAND_SECONDS
    calibration_pose_seconds: float = CALIBRATION_POSE_SECONDS
    tpose_seconds: float = 0.0  # a T-pose hold before the motion (after the wand phase)
    error_model: str = "kinect2"  # the trackers' errors (capture.sim.tracker_models)

    def __post_init__(self) -> None:
        # Checked here, not deep inside numpy (a negative seed) or as an empty recording.
        if self.seconds is not None and not (_finite(self.seconds) and self.seconds > 0):
            raise SimulationError(f"seconds of motion must be above 0, got {self.seconds!r}")
        for name, seed in (("seed", self.seed), ("placement_seed", self.placement_seed)):
            if seed is not None and seed < 0:
                raise SimulationError(f"{name} must be an integer of 0 or more, got {seed!r}")
        if self.error_model not in TRACKER_MODELS:
            raise SimulationError(
                f"error model must be one of {', '.join(TRACKER_MODELS)}, got {self.error_model!r}"
            )
        if self.depth not in ("none", "calibration", "all"):
            raise SimulationError(f"depth must be none, calibration or all, got {self.depth!r}")
        if self.wand and not (_finite(self.wand_seconds) and self.wand_seconds > 0):
            raise SimulationError(f"wand_seconds must be above 0, got {self.wand_seconds!r}")
        for name, hold in (
            ("tpose_seconds", self.tpose_seconds),
            ("calibration_pose_seconds", self.calibration_pose_seconds),
        ):
            if not (_finite(hold) and hold >= 0):
                raise SimulationError(f"{name} must be 0 or more, got {hold!r}")


@dataclass(frozen=True)
class SensorRun:
    """Everything simulated for one sensor (kept for evaluation and diagnostics)."""

    info: SensorInfo
    clock: SensorClock
    schedule: FrameSchedule
    tracker: TrackerOutput
    true_joints_in_world: npt.NDArray[np.float32]  # (N, 25, 3) at the capture instants
    depth_indices: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))


def perturbed_pose(nominal: FloatArray, rng: np.random.Generator) -> FloatArray:
    """The true pose of a sensor installed near its nominal one."""
    angles = rng.normal(0.0, PLACEMENT_ANGLE_SIGMA_DEG, 3)
    pose = nominal.copy()
    pose[:3, :3] = nominal[:3, :3] @ Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
    pose[:3, 3] += rng.normal(0.0, PLACEMENT_POSITION_SIGMA_M, 3)
    return pose


def centre_path(clip: MotionClip) -> MotionClip:
    """Shift a clip on the floor so the middle of its SpineBase's path is the studio centre.

    A clip that travels (a walk, a salsa turn pattern) then stays as far inside the capture
    volume as it can, instead of walking out of it from a start at the centre.
    """
    path = clip.positions_m[:, J.SpineBase, :].astype(np.float64)
    path = path[np.isfinite(path).all(axis=1)]
    if path.size == 0:
        return clip
    middle = 0.5 * (path.min(axis=0) + path.max(axis=0))
    shift = np.array([middle[0], 0.0, middle[2]], dtype=np.float32)
    return clip.with_positions(clip.positions_m - shift)


class TrueMotion:
    """The performer's true joints at any instant (linear interpolation of the clip).

    With ``tpose_s`` the performer first holds the calibration T-pose (with the clip's own
    bone lengths, where the clip starts) and then moves into the clip's first frame over
    :data:`TPOSE_BLEND_S`; ``clip_start_s`` is when the clip itself begins.
    """

    def __init__(self, clip: MotionClip, start_s: float, tpose_s: float = 0.0) -> None:
        positions = complete_skeleton(clip.positions_m)
        never = ~np.isfinite(positions).all(axis=2).any(axis=0)
        if never.any():
            # The body surface and the tracker need every joint: say which the motion
            # lacks rather than simulate a body no sensor can track.
            names = ", ".join(JOINT_NAMES[j] for j in np.flatnonzero(never))
            raise SimulationError(
                f"the motion has no {names} in any frame, and they cannot be derived from "
                "its other joints; the simulated body needs every joint (map them when "
                "importing the clip: dojo expert import --joint-map)"
            )
        if tpose_s > 0:
            positions = _with_tpose_lead_in(positions, clip.fps, tpose_s)
        self.positions = positions
        self.fps = clip.fps
        self.start_s = start_s
        self.clip_start_s = start_s + (tpose_s + TPOSE_BLEND_S if tpose_s > 0 else 0.0)
        self.velocities = np.gradient(self.positions, 1.0 / clip.fps, axis=0)

    @property
    def end_s(self) -> float:
        return float(self.start_s + (self.positions.shape[0] - 1) / self.fps)

    def _interp(self, table: FloatArray, times_s: FloatArray) -> FloatArray:
        f = (times_s - self.start_s) * self.fps
        present = (f >= 0) & (f <= table.shape[0] - 1)
        i0 = np.clip(np.floor(f).astype(np.int64), 0, table.shape[0] - 1)
        i1 = np.clip(i0 + 1, 0, table.shape[0] - 1)
        w = (f - i0)[:, None, None]
        out = (1 - w) * table[i0] + w * table[i1]
        out[~present] = np.nan
        return np.asarray(out)

    def joints_at(self, times_s: FloatArray) -> FloatArray:
        return self._interp(self.positions, times_s)

    def velocities_at(self, times_s: FloatArray) -> FloatArray:
        return self._interp(self.velocities, times_s)


def _with_tpose_lead_in(positions: FloatArray, fps: float, tpose_s: float) -> FloatArray:
    present = np.isfinite(positions).all(axis=(1, 2))
    if not present.any():
        return positions
    lengths = np.nanmedian(bone_lengths(positions[present]), axis=0)
    first = positions[int(np.flatnonzero(present)[0])]
    tpose = t_pose_with_bones(lengths)
    tpose[:, [0, 2]] += first[J.SpineBase, [0, 2]]
    hold = np.repeat(tpose[None], max(1, round(tpose_s * fps)), axis=0)
    w = np.linspace(0.0, 1.0, max(2, round(TPOSE_BLEND_S * fps)))[:, None, None]
    blend = (1 - w) * tpose + w * first
    return np.concatenate([hold, blend, positions[int(np.flatnonzero(present)[0]) :]])


class SimulatedStudio:
    """A studio layout, a motion and a seed: every sensor's frames, deterministically."""

    def __init__(self, motion: MotionClip, layout: StudioLayout, config: SimulationConfig) -> None:
        self.layout = layout
        self.config = config
        rng = np.random.default_rng(config.seed)
        clip = standardize(motion)
        if config.seconds is not None:
            clip = clip.sliced(0, max(2, round(config.seconds * clip.fps) + 1))
        clip = centre_path(clip)
        motion_start = config.wand_seconds if config.wand else 0.0
        self.motion = TrueMotion(clip, motion_start, config.tpose_seconds)
        self.end_s = self.motion.end_s
        self.wand_path: WandPath | None = (
            scripted_wand_path(config.wand_seconds, rng) if config.wand else None
        )
        self.room = Room()
        # The installation (true sensor poses) comes from its own seed when one is given,
        # so one calibration recording and many motion recordings share one studio.
        place_rng = (
            rng
            if config.placement_seed is None
            else np.random.default_rng([config.placement_seed, PLACEMENT_STREAM])
        )
        self.true_world_from_sensor = {
            s.sensor_id: perturbed_pose(s.world_from_sensor(), place_rng) for s in layout.sensors
        }
        self._depth_seed = int(rng.integers(2**63))
        self.runs = {s.sensor_id: self._simulate_sensor(s.sensor_id, rng) for s in layout.sensors}

    # ----- the source interface -----
    def sensors(self) -> tuple[SensorInfo, ...]:
        return tuple(run.info for run in self.runs.values())

    def frames(
        self,
        kinds: Collection[str] = ("skeleton", "depth"),
        sensor_ids: Collection[str] | None = None,
    ) -> Iterator[SensorFrame]:
        """All sensors' frames in host-time order; ``kinds`` picks skeleton and/or depth,
        ``sensor_ids`` the sensors (default all; the others' frames are never made)."""
        streams = [
            self._sensor_frames(sensor_id, "skeleton" in kinds, "depth" in kinds)
            for sensor_id in self.runs
            if sensor_ids is None or sensor_id in sensor_ids
        ]
        yield from heapq.merge(*streams, key=lambda f: (f.host_time_ns, f.sensor_id))

    def truth(self) -> Iterator[TruthFrame]:
        times = np.arange(0.0, self.end_s + 1e-9, 1.0 / TRUTH_FPS)
        joints = self.motion.joints_at(times).astype(np.float32)
        tips = None if self.wand_path is None else self.wand_path.tip_positions(times)
        for i, t in enumerate(times):
            tip = None
            if tips is not None and t <= self.config.wand_seconds:
                tip = tips[i].astype(np.float32)
            yield TruthFrame(round(t * 1e9), joints[i], tip)

    # ----- simulation -----
    def _simulate_sensor(self, sensor_id: str, rng: np.random.Generator) -> SensorRun:
        info = SensorInfo(sensor_id, self.layout.intrinsics, self.layout.nominal_fps)
        model = TRACKER_MODELS[self.config.error_model]
        clock = sample_clock(sensor_id, rng, self.layout.nominal_fps, model.latency_s_range)
        schedule = frame_schedule(clock, 0.0, self.end_s, rng)
        if schedule.frame_index.size == 0:
            raise SimulationError(
                f"sensor {sensor_id!r} captures no frame in {self.end_s:.3f} s of studio time "
                f"at {self.layout.nominal_fps:g} fps; play a longer stretch of the motion"
            )
        times = schedule.capture_time_s
        truth = self.motion.joints_at(times)
        pose = self.true_world_from_sensor[sensor_id]
        present = np.isfinite(truth[:, :, 0]).all(axis=1)
        occluded = np.zeros(truth.shape[:2], dtype=bool)
        if present.any():
            occluded[present] = joint_occlusion(truth[present], pose[None, :3, 3])[:, 0]
        filled = np.where(np.isfinite(truth), truth, 0.0)
        tracker = simulate_tracker(
            filled,
            np.nan_to_num(self.motion.velocities_at(times)),
            times,
            occluded,
            pose,
            self.layout.intrinsics,
            rng,
            model,
        )
        # No body in the studio (before the motion, or frames the clip itself lacks).
        lost = ~present
        tracker.joints_in_sensor[lost] = np.nan
        tracker.tracking[lost] = 0
        tracker.body_tracked[lost] = False
        tracker.swapped[lost] = False
        return SensorRun(
            info, clock, schedule, tracker, truth.astype(np.float32), self._depth_indices(times)
        )

    def _depth_indices(self, times: FloatArray) -> npt.NDArray[np.int64]:
        if self.config.depth == "all":
            return np.arange(times.size, dtype=np.int64)
        if self.config.depth == "calibration":
            # The T-pose hold when there is one, else the first seconds of the motion.
            hold = self.config.tpose_seconds or self.config.calibration_pose_seconds
            limit = self.motion.start_s + hold
            return np.flatnonzero(times < limit).astype(np.int64)
        return np.zeros(0, dtype=np.int64)

    def _sensor_frames(
        self, sensor_id: str, skeleton: bool = True, depth: bool = True
    ) -> Iterator[SensorFrame]:
        run = self.runs[sensor_id]
        s, t = run.schedule, run.tracker
        depth_at = set(run.depth_indices.tolist())
        rng = self._depth_rng(sensor_id)
        if depth_at and depth:
            yield self._background_frame(sensor_id, rng)
        for i in range(s.frame_index.size):
            if skeleton:
                yield SkeletonFrame(
                    sensor_id=sensor_id,
                    frame_index=int(s.frame_index[i]),
                    device_time_ns=int(s.device_time_ns[i]),
                    host_time_ns=int(s.host_time_ns[i]),
                    body_tracked=bool(t.body_tracked[i]),
                    joints_in_sensor=t.joints_in_sensor[i],
                    tracking=t.tracking[i],
                )
            if depth and i in depth_at:
                yield DepthFrame(
                    sensor_id,
                    int(s.frame_index[i]),
                    int(s.device_time_ns[i]),
                    int(s.host_time_ns[i]),
                    self.render_depth(sensor_id, i, rng),
                )

    def _depth_rng(self, sensor_id: str) -> np.random.Generator:
        return np.random.default_rng([self._depth_seed, _stable_hash(sensor_id)])

    def _background_frame(self, sensor_id: str, rng: np.random.Generator) -> DepthFrame:
        run = self.runs[sensor_id]
        image = background_depth(
            self.true_world_from_sensor[sensor_id],
            run.info.intrinsics,
            self.room,
            rng,
            self.range_error(sensor_id),
        )
        t_ns = int(run.schedule.device_time_ns[0]) - 1
        return DepthFrame(sensor_id, -1, t_ns, 0, image, True)

    def background_frame(self, sensor_id: str) -> DepthFrame:
        """The sensor's empty-room frame, as its depth stream starts with it (depth modes
        other than ``none``), whatever the depth mode."""
        return self._background_frame(sensor_id, self._depth_rng(sensor_id))

    def render_depth(
        self, sensor_id: str, index: int, rng: np.random.Generator
    ) -> npt.NDArray[np.uint16]:
        """The noisy depth image of one sensor's frame ``index``."""
        run = self.runs[sensor_id]
        t_s = float(run.schedule.capture_time_s[index])
        joints = run.true_joints_in_world[index].astype(np.float64)
        capsules = body_capsules(joints) if np.isfinite(joints).all() else None
        wand = None
        if self.wand_path is not None and t_s <= self.config.wand_seconds:
            wand = self.wand_path.pose_at(t_s)
        render = render_depth(
            self.true_world_from_sensor[sensor_id], run.info.intrinsics, capsules, wand, self.room
        )
        render = with_range_error(render, run.info.intrinsics, *self.range_error(sensor_id))
        return apply_kinect_noise(render, run.info.intrinsics, rng)

    def range_error(self, sensor_id: str) -> tuple[float, float]:
        """The sensor's systematic depth error (scale, offset m), as its skeletons have it."""
        t = self.runs[sensor_id].tracker
        return t.depth_scale_error, t.depth_offset_m

    def sensor_from_world(self, sensor_id: str) -> FloatArray:
        return invert_pose(self.true_world_from_sensor[sensor_id])


def _stable_hash(text: str) -> int:
    """A process-independent hash (Python's ``hash`` of a str is salted per process)."""
    return zlib.crc32(text.encode("utf-8"))
