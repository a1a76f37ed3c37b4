"""What a recording holds: sensors, frame counts, drops, phases, tracking quality, truth.

``inspect_recording(path)`` reads the skeleton frames and the depth headers (never the
depth pixels) once and returns a :class:`RecordingSummary`, printable as text
(:meth:`~RecordingSummary.to_text`) or JSON (:meth:`~RecordingSummary.to_dict`).

Timing figures come from host times and frame indices only, never from device clocks
(those have their own offsets). Per sensor, a least-squares line
``host_time ≈ a + b · frame_index`` over its skeleton frames (its depth frames if it has
none) gives the frame period ``b`` (so the measured fps), the jitter (RMS of the residuals)
and the capture phase ``a``; fitting against the frame index makes it immune to dropped
frames. A sensor's phase offset is how long after the reference sensor's latest frame it
captures, from the fitted lines at the middle of the recording: a value in
``[0, period)``. The reference is the ``reference_sensor`` metadata key if it names a sensor,
else the first sensor listed. Offsets include the difference in mean network delay.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from capture.recording.format import (
    DEPTH,
    SKELETON,
    TRUTH_JOINTS_TOPIC,
    RecordingError,
    decode_skeleton,
    read_depth_header,
)
from capture.recording.reader import RawMessage, Recording
from capture.skeleton import INFERRED, NOT_TRACKED, TRACKED

NS_PER_S = 1e9
NS_PER_MS = 1e6
REFERENCE_METADATA_KEY = "reference_sensor"
MIN_FRAMES_FOR_TIMING = 2  # frames a line through (index, host time) needs


@dataclass(frozen=True)
class SensorSummary:
    """One sensor's figures. Timing fields are None where it has too few frames."""

    sensor_id: str
    nominal_fps: float
    skeleton_frames: int
    depth_frames: int  # not counting background frames
    background_frames: int
    dropped_frames: int | None  # missing skeleton frame indices (None: no skeleton frames)
    measured_fps: float | None
    jitter_ms: float | None  # RMS of host times about the fitted frame clock
    phase_offset_ms: float | None  # after the reference sensor's latest frame, [0, period)
    frames_without_body: int
    # Shares of joint states over the frames with a body (None: no such frame).
    tracked_share: float | None
    inferred_share: float | None
    not_tracked_share: float | None


@dataclass(frozen=True)
class RecordingSummary:
    path: str
    size_bytes: int
    truncated: bool
    metadata: dict[str, str]
    reference_sensor: str
    sensors: tuple[SensorSummary, ...]
    start_host_time_ns: int | None  # first and last sensor frame (background frames aside)
    end_host_time_ns: int | None
    duration_s: float
    truth_frames: int
    has_true_sensor_poses: bool
    message_counts: dict[str, int] = field(default_factory=dict)

    @property
    def has_truth(self) -> bool:
        return self.truth_frames > 0 or self.has_true_sensor_poses

    def sensor(self, sensor_id: str) -> SensorSummary:
        for s in self.sensors:
            if s.sensor_id == sensor_id:
                return s
        raise KeyError(sensor_id)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready values (NaN-free: missing figures are None)."""
        out = asdict(self)
        out["sensors"] = [asdict(s) for s in self.sensors]
        out["has_truth"] = self.has_truth
        return out

    def to_text(self) -> str:
        lines = [
            f"recording  {self.path} ({self.size_bytes / 1e6:.1f} MB)"
            + ("  TRUNCATED: read up to the cut" if self.truncated else "")
        ]
        for key, value in self.metadata.items():
            lines.append(f"  {key} = {value}")
        lines.append(
            f"time span  {self.duration_s:.3f} s of host time, {len(self.sensors)} sensors, "
            f"reference {self.reference_sensor}"
        )
        truth = []
        if self.truth_frames:
            truth.append(f"{self.truth_frames} joint frames")
        if self.has_true_sensor_poses:
            truth.append("sensor poses")
        lines.append("truth      " + (", ".join(truth) if truth else "none"))
        header = (
            f"{'sensor':12s}{'skeleton':>9s}{'depth':>7s}{'bg':>4s}{'dropped':>9s}"
            f"{'fps':>8s}{'jitter':>9s}{'phase':>9s}{'tracked':>9s}{'inferred':>9s}"
            f"{'not':>7s}{'no body':>9s}"
        )
        lines += ["", header]
        for s in self.sensors:
            lines.append(
                f"{s.sensor_id:12s}{s.skeleton_frames:9d}{s.depth_frames:7d}"
                f"{s.background_frames:4d}{_num(s.dropped_frames, '{:d}'):>9s}"
                f"{_num(s.measured_fps, '{:.2f}'):>8s}{_num(s.jitter_ms, '{:.2f}ms'):>9s}"
                f"{_num(s.phase_offset_ms, '{:.2f}ms'):>9s}{_num(s.tracked_share, '{:.1%}'):>9s}"
                f"{_num(s.inferred_share, '{:.1%}'):>9s}{_num(s.not_tracked_share, '{:.1%}'):>7s}"
                f"{s.frames_without_body:9d}"
            )
        lines.append(
            "(phase: ms after the reference sensor's latest frame; joint shares over "
            "frames with a body)"
        )
        return "\n".join(lines)


def _num(value: float | int | None, fmt: str) -> str:
    return "-" if value is None else fmt.format(value)


@dataclass
class _Acc:
    """What one pass over a sensor's frames collects."""

    indices: list[int] = field(default_factory=list)
    host_ns: list[int] = field(default_factory=list)
    depth_indices: list[int] = field(default_factory=list)
    depth_host_ns: list[int] = field(default_factory=list)
    backgrounds: int = 0
    without_body: int = 0
    states: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(3, np.int64))


@dataclass(frozen=True)
class _Clock:
    start_ns: float  # fitted host time of frame index 0, relative to the origin
    period_ns: float
    jitter_ns: float


def _fit_clock(indices: list[int], host_ns: list[int], origin_ns: int) -> _Clock | None:
    if len(set(indices)) < MIN_FRAMES_FOR_TIMING:
        return None
    k = np.asarray(indices, dtype=np.float64)
    t = (np.asarray(host_ns, dtype=np.int64) - origin_ns).astype(np.float64)
    design = np.column_stack([np.ones_like(k), k])
    (start, period), *_ = np.linalg.lstsq(design, t, rcond=None)
    residuals = t - (start + period * k)
    if not period > 0:
        return None
    return _Clock(float(start), float(period), float(np.sqrt(np.mean(residuals**2))))


# Offsets this close to a whole period are read as zero (floating-point remainder).
PHASE_SNAP_NS = 1_000.0


def _phase_offset_ns(sensor: _Clock, reference: _Clock, at_ns: float) -> float:
    """Time from the reference's latest fitted frame at ``at_ns`` to the sensor's next one."""
    ref_frame = reference.start_ns + reference.period_ns * math.floor(
        (at_ns - reference.start_ns) / reference.period_ns
    )
    offset = float((sensor.start_ns - ref_frame) % sensor.period_ns)
    # Rounding puts a sensor that is in phase (the reference itself) a hair under a period.
    return 0.0 if sensor.period_ns - offset < PHASE_SNAP_NS else offset


def _dropped(indices: list[int]) -> int:
    ordered = np.sort(np.asarray(indices, dtype=np.int64))
    gaps = np.diff(ordered) - 1
    return int(gaps[gaps > 0].sum())


def _collect(acc: dict[str, _Acc], raw: RawMessage) -> None:
    if raw.sensor_id is None:
        return
    a = acc[raw.sensor_id]
    if raw.kind == SKELETON:
        frame = decode_skeleton(raw.data, raw.sensor_id)
        a.indices.append(frame.frame_index)
        a.host_ns.append(frame.host_time_ns)
        if frame.body_tracked:
            a.states += np.bincount(frame.tracking, minlength=3)[:3]
        else:
            a.without_body += 1
    elif raw.kind == DEPTH:
        header = read_depth_header(raw.data)
        if header.is_background:
            a.backgrounds += 1
        else:
            a.depth_indices.append(header.frame_index)
            a.depth_host_ns.append(header.host_time_ns)


def inspect_recording(path: str | os.PathLike[str]) -> RecordingSummary:
    """Summarise a recording (raises :class:`~capture.recording.format.RecordingError`)."""
    rec = Recording(path)
    acc = {s.sensor_id: _Acc() for s in rec.sensors}
    topics = [t for t in rec.message_counts if t.startswith("/sensor/")]
    for raw in rec.raw_messages(topics):
        try:
            _collect(acc, raw)
        except (ValueError, struct.error) as exc:
            raise RecordingError(f"{rec.path}: channel {raw.topic}: {exc}") from exc

    all_host = [t for a in acc.values() for t in (*a.host_ns, *a.depth_host_ns)]
    start_ns = min(all_host) if all_host else None
    end_ns = max(all_host) if all_host else None
    origin = start_ns or 0
    clocks = {
        sid: _fit_clock(a.indices, a.host_ns, origin)
        if len(a.indices) >= MIN_FRAMES_FOR_TIMING
        else _fit_clock(a.depth_indices, a.depth_host_ns, origin)
        for sid, a in acc.items()
    }
    reference = rec.metadata.get(REFERENCE_METADATA_KEY, "")
    if reference not in acc:
        reference = rec.sensors[0].sensor_id
    ref_clock = clocks[reference]
    mid_ns = 0.0 if start_ns is None or end_ns is None else (end_ns - start_ns) / 2

    sensors = []
    for info in rec.sensors:
        a, clock = acc[info.sensor_id], clocks[info.sensor_id]
        body_joints = int(a.states.sum())
        shares = [
            None if body_joints == 0 else float(a.states[s]) / body_joints
            for s in (TRACKED, INFERRED, NOT_TRACKED)
        ]
        phase = None
        if clock is not None and ref_clock is not None:
            phase = _phase_offset_ns(clock, ref_clock, mid_ns) / NS_PER_MS
        sensors.append(
            SensorSummary(
                sensor_id=info.sensor_id,
                nominal_fps=info.nominal_fps,
                skeleton_frames=len(a.indices),
                depth_frames=len(a.depth_indices),
                background_frames=a.backgrounds,
                dropped_frames=_dropped(a.indices) if a.indices else None,
                measured_fps=None if clock is None else NS_PER_S / clock.period_ns,
                jitter_ms=None if clock is None else clock.jitter_ns / NS_PER_MS,
                phase_offset_ms=phase,
                frames_without_body=a.without_body,
                tracked_share=shares[0],
                inferred_share=shares[1],
                not_tracked_share=shares[2],
            )
        )
    counts = rec.message_counts
    return RecordingSummary(
        path=str(rec.path),
        size_bytes=Path(rec.path).stat().st_size,
        truncated=rec.truncated,
        metadata=rec.metadata,
        reference_sensor=reference,
        sensors=tuple(sensors),
        start_host_time_ns=start_ns,
        end_host_time_ns=end_ns,
        duration_s=0.0 if start_ns is None or end_ns is None else (end_ns - start_ns) / NS_PER_S,
        truth_frames=counts.get(TRUTH_JOINTS_TOPIC, 0),
        has_true_sensor_poses=rec.true_sensor_poses is not None,
        message_counts=counts,
    )
