"""Recordings: one studio session in an MCAP file (layouts in ``docs/recording.md``).

A recording holds, per sensor, a skeleton channel and a depth channel, the studio's sensor
list, the recording's metadata and, for simulated sessions, the ground truth on channels
of its own that only evaluation reads. Every message is a small versioned little-endian
binary layout; depth images are compressed per message (LZ4 over byte planes), MCAP chunks
are left uncompressed so that reading skeletons never decompresses depth.

Writing goes to ``<name>.partial`` and is renamed to ``<name>`` only by a clean ``close()``,
so a half-written file never carries the final name. Reading checks every schema version,
and reads what is complete of a truncated file (with a :class:`RecordingWarning`).
"""

from __future__ import annotations

import heapq
import io
import json
import os
import struct
import tempfile
import warnings
from collections.abc import Collection, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Final

import lz4.frame
import numpy as np
import numpy.typing as npt
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from capture.frames import (
    DepthFrame,
    Intrinsics,
    SensorFrame,
    SensorInfo,
    SkeletonFrame,
    TruthFrame,
)
from capture.skeleton import JOINT_COUNT

# --- names ---------------------------------------------------------------------------------

SKELETON: Final = "skeleton"
DEPTH: Final = "depth"
FRAME_KINDS: Final = frozenset({SKELETON, DEPTH})

TRUTH_JOINTS_TOPIC: Final = "/truth/joints"
TRUTH_POSES_TOPIC: Final = "/truth/sensor_poses"
STUDIO_SENSORS_TOPIC: Final = "/studio/sensors"
METADATA_NAME: Final = "dojo.recording"  # the MCAP metadata record holding the user's keys

SKELETON_SCHEMA: Final = "dojo.SkeletonFrame"
DEPTH_SCHEMA: Final = "dojo.DepthFrame"
TRUTH_SCHEMA: Final = "dojo.TruthFrame"
POSES_SCHEMA: Final = "dojo.SensorPoses"
SENSORS_SCHEMA: Final = "dojo.StudioSensors"

# The layout version this module writes and the only one it reads, per schema.
SCHEMA_VERSIONS: Final[Mapping[str, int]] = {
    SKELETON_SCHEMA: 1,
    DEPTH_SCHEMA: 1,
    TRUTH_SCHEMA: 1,
    POSES_SCHEMA: 1,
    SENSORS_SCHEMA: 1,
}
MESSAGE_ENCODING: Final = "dojo.binary"  # custom MCAP message encoding (docs/recording.md)
SCHEMA_ENCODING: Final = "dojo.layout+json"  # schema data: JSON naming version and layout
LIBRARY: Final = "dojo-studio capture.recording"  # MCAP header library string
PARTIAL_SUFFIX: Final = ".partial"

# --- sizes and limits ----------------------------------------------------------------------

# Chunks end at 1 MiB (mcap's default) or after 1 s of log time, whichever comes first, so a
# writer killed without closing loses at most about a second of frames.
CHUNK_SIZE_BYTES: Final = 1024 * 1024
CHUNK_SPAN_NS: Final = 1_000_000_000
U64_MASK: Final = (1 << 64) - 1
U32_MASK: Final = (1 << 32) - 1
MCAP_MAGIC: Final = b"\x89MCAP0\r\n"
RECORD_PREFIX: Final = struct.Struct("<BQ")  # every MCAP record: opcode, length
FOOTER_RECORD_SIZE: Final = RECORD_PREFIX.size + 8 + 8 + 4  # summary start, offset start, crc

FLAG_BODY_TRACKED: Final = 0x1
FLAG_BACKGROUND: Final = 0x1
FLAG_HAS_WAND: Final = 0x1

# version, flags, joint count, frame index, device time, host time
SKELETON_HEADER: Final = struct.Struct("<HHIqqq")
# version, flags, width, height, frame index, device time, host time, codec, (pad), payload size
DEPTH_HEADER: Final = struct.Struct("<HHHHqqqB3xI")
# version, flags, joint count, true time
TRUTH_HEADER: Final = struct.Struct("<HHIq")
# version, reserved, entry count (sensor list and sensor poses)
LIST_HEADER: Final = struct.Struct("<HHI")
ID_LENGTH: Final = struct.Struct("<H")
# fx, fy, cx, cy, width, height, min range, max range, nominal fps
SENSOR_ENTRY: Final = struct.Struct("<ddddIIddd")
POSE_VALUES: Final = 16  # a 4x4 float64 matrix, row-major


class DepthCodec(IntEnum):
    """How a depth message's pixels are stored (the ``codec`` byte of ``dojo.DepthFrame``)."""

    NONE = 0  # raw little-endian uint16, row-major
    LZ4 = 1  # lz4.frame of the raw bytes
    LZ4_PLANES = 2  # lz4.frame of all low bytes, then all high bytes (the default)


DEFAULT_DEPTH_CODEC: Final = DepthCodec.LZ4_PLANES


class RecordingError(Exception):
    """A recording cannot be written or read; the message names the file and what was wrong."""


class RecordingWarning(UserWarning):
    """A recording is incomplete: its writer was killed, or an error ended the recording."""


class _DecodeError(ValueError):
    """A message does not match its layout (wrapped into RecordingError with file and channel)."""


class OutputPathError(RecordingError):
    """An output path that cannot be used: a folder, an input of the same run, unwritable."""


def _nearest_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file (also through links and ``..``, or when neither
    exists yet)."""
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def check_output_path(
    path: str | os.PathLike[str],
    *,
    suffix: str | None = None,
    inputs: Iterable[str | os.PathLike[str]] = (),
) -> Path:
    """Refuse an output that cannot be written, before any long work; returns it as a Path.

    Refused: a name without ``suffix`` (``".mcap"``), an existing folder, the same file as
    one of ``inputs`` (even when replacing is allowed: the input would be lost), and a place
    where no file can be created (checked by creating and removing a probe file in the
    nearest existing folder). Whether an existing file may be replaced is the caller's rule.
    """
    out = Path(path)
    if out.is_dir():
        raise OutputPathError(f"{out}: is a folder; give a file name")
    if suffix is not None and out.suffix.lower() != suffix:
        raise OutputPathError(f"{out}: expected a {suffix} file name, got {out.name!r}")
    for source in inputs:
        src = Path(source)
        if same_file(src, out):
            raise OutputPathError(f"{out}: is the input {src}; write the output to another file")
    folder = _nearest_existing(out.parent)
    if not folder.is_dir():
        raise OutputPathError(f"{out}: cannot write ({folder} is a file, not a folder)")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".probe", dir=folder)
    except OSError as exc:
        raise OutputPathError(f"{out}: cannot write ({exc.strerror or exc})") from exc
    os.close(fd)
    os.unlink(probe)
    return out


def make_parent_folders(path: Path) -> None:
    """Create the missing folders above an output (an error names the output)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(f"{path}: cannot write ({exc.strerror or exc})") from exc


def skeleton_topic(sensor_id: str) -> str:
    return f"/sensor/{sensor_id}/skeleton"


def depth_topic(sensor_id: str) -> str:
    return f"/sensor/{sensor_id}/depth"


def partial_path_for(path: str | os.PathLike[str]) -> Path:
    """Where a recording is written until it is closed cleanly: ``<name>.partial``."""
    p = Path(path)
    return p.with_name(p.name + PARTIAL_SUFFIX)


# --- message layouts -----------------------------------------------------------------------

_SCHEMA_LAYOUTS: Final[Mapping[str, str]] = {
    SKELETON_SCHEMA: "header <HHIqqq (version, flags bit0=body_tracked, joint_count, "
    "frame_index, device_time_ns, host_time_ns); float32[joint_count*3] joints_in_sensor "
    "(metres, NaN where not tracked); uint8[joint_count] tracking (0,1,2)",
    DEPTH_SCHEMA: "header <HHHHqqqB3xI (version, flags bit0=is_background, width, height, "
    "frame_index, device_time_ns, host_time_ns, codec 0=raw 1=lz4 2=lz4 of byte planes, "
    "pad, payload_size); payload_size bytes of uint16 millimetres, row-major",
    TRUTH_SCHEMA: "header <HHIq (version, flags bit0=has_wand, joint_count, time_ns); "
    "float32[joint_count*3] joints_in_world; float32[3] wand_tip_in_world (NaN if absent)",
    POSES_SCHEMA: "header <HHI (version, reserved, count); count x (uint16 id length, "
    "utf-8 sensor id, float64[16] world_from_sensor row-major)",
    SENSORS_SCHEMA: "header <HHI (version, reserved, count); count x (uint16 id length, "
    "utf-8 sensor id, <ddddIIddd fx fy cx cy width height min_range_m max_range_m "
    "nominal_fps)",
}


def _schema_data(name: str) -> bytes:
    doc = {
        "name": name,
        "version": SCHEMA_VERSIONS[name],
        "byte_order": "little",
        "layout": _SCHEMA_LAYOUTS[name],
        "docs": "docs/recording.md",
    }
    return json.dumps(doc, sort_keys=True).encode()


def _check_version(kind: str, version: int) -> None:
    expected = SCHEMA_VERSIONS[kind]
    if version != expected:
        raise _DecodeError(
            f"{kind} message has layout version {version}; this program reads version {expected}"
        )


def _check_size(kind: str, data: bytes, expected: int) -> None:
    if len(data) != expected:
        raise _DecodeError(f"{kind} message is {len(data)} bytes, its layout says {expected}")


def _unpack_header(kind: str, header: struct.Struct, data: bytes) -> tuple[Any, ...]:
    if len(data) < header.size:
        raise _DecodeError(f"{kind} message is {len(data)} bytes, shorter than its header")
    return header.unpack_from(data, 0)


def encode_skeleton(frame: SkeletonFrame) -> bytes:
    joints = np.ascontiguousarray(frame.joints_in_sensor, dtype="<f4")
    tracking = np.ascontiguousarray(frame.tracking, dtype=np.uint8)
    flags = FLAG_BODY_TRACKED if frame.body_tracked else 0
    header = SKELETON_HEADER.pack(
        SCHEMA_VERSIONS[SKELETON_SCHEMA],
        flags,
        JOINT_COUNT,
        int(frame.frame_index),
        int(frame.device_time_ns),
        int(frame.host_time_ns),
    )
    return b"".join((header, joints.tobytes(), tracking.tobytes()))


def decode_skeleton(data: bytes, sensor_id: str) -> SkeletonFrame:
    version, flags, count, index, device_ns, host_ns = _unpack_header(
        SKELETON_SCHEMA, SKELETON_HEADER, data
    )
    _check_version(SKELETON_SCHEMA, version)
    if count != JOINT_COUNT:
        raise _DecodeError(f"skeleton message has {count} joints, expected {JOINT_COUNT}")
    _check_size(SKELETON_SCHEMA, data, SKELETON_HEADER.size + count * 13)
    offset = SKELETON_HEADER.size
    joints = np.frombuffer(data, "<f4", count * 3, offset).reshape(count, 3).astype(np.float32)
    tracking = np.frombuffer(data, np.uint8, count, offset + count * 12).copy()
    return SkeletonFrame(
        sensor_id, index, device_ns, host_ns, bool(flags & FLAG_BODY_TRACKED), joints, tracking
    )


@dataclass(frozen=True)
class DepthHeader:
    """The fixed part of a depth message: everything but the pixels (read without them)."""

    version: int
    is_background: bool
    width: int
    height: int
    frame_index: int
    device_time_ns: int
    host_time_ns: int
    codec: int
    payload_size: int


def read_depth_header(data: bytes) -> DepthHeader:
    """Decode a depth message's header only (cheap: no decompression)."""
    version, flags, width, height, index, device_ns, host_ns, codec, size = _unpack_header(
        DEPTH_SCHEMA, DEPTH_HEADER, data
    )
    _check_version(DEPTH_SCHEMA, version)
    return DepthHeader(
        version,
        bool(flags & FLAG_BACKGROUND),
        width,
        height,
        index,
        device_ns,
        host_ns,
        codec,
        size,
    )


def encode_depth(frame: DepthFrame, codec: DepthCodec = DEFAULT_DEPTH_CODEC) -> bytes:
    depth = np.ascontiguousarray(frame.depth_mm, dtype="<u2")
    if depth.ndim != 2:
        raise ValueError(f"depth must be a 2-D image, got shape {depth.shape}")
    height, width = depth.shape
    if codec == DepthCodec.NONE:
        payload = depth.tobytes()
    elif codec == DepthCodec.LZ4:
        payload = lz4.frame.compress(depth.tobytes())
    elif codec == DepthCodec.LZ4_PLANES:
        planes = np.ascontiguousarray(depth.view(np.uint8).reshape(-1, 2).T)
        payload = lz4.frame.compress(planes.tobytes())
    else:
        raise ValueError(f"unknown depth codec {codec!r}")
    header = DEPTH_HEADER.pack(
        SCHEMA_VERSIONS[DEPTH_SCHEMA],
        FLAG_BACKGROUND if frame.is_background else 0,
        width,
        height,
        int(frame.frame_index),
        int(frame.device_time_ns),
        int(frame.host_time_ns),
        int(codec),
        len(payload),
    )
    return header + payload


def decode_depth(data: bytes, sensor_id: str) -> DepthFrame:
    h = read_depth_header(data)
    _check_size(DEPTH_SCHEMA, data, DEPTH_HEADER.size + h.payload_size)
    payload = memoryview(data)[DEPTH_HEADER.size :]
    pixels = h.width * h.height
    try:
        if h.codec == DepthCodec.NONE:
            raw = bytes(payload)
        elif h.codec in (DepthCodec.LZ4, DepthCodec.LZ4_PLANES):
            raw = lz4.frame.decompress(payload)
        else:
            raise _DecodeError(f"depth message has unknown codec {h.codec}")
    except RuntimeError as exc:  # what lz4.frame raises on damaged data
        raise _DecodeError(f"depth pixels do not decompress ({exc})") from exc
    if len(raw) != pixels * 2:
        raise _DecodeError(f"depth pixels are {len(raw)} bytes, expected {pixels * 2}")
    if h.codec == DepthCodec.LZ4_PLANES:
        planes = np.frombuffer(raw, np.uint8).reshape(2, pixels)
        depth = np.ascontiguousarray(planes.T).view("<u2").reshape(h.height, h.width)
        depth = depth.astype(np.uint16, copy=False)
    else:
        depth = np.frombuffer(raw, "<u2").reshape(h.height, h.width).astype(np.uint16)
    return DepthFrame(
        sensor_id, h.frame_index, h.device_time_ns, h.host_time_ns, depth, h.is_background
    )


def encode_truth(frame: TruthFrame) -> bytes:
    joints = np.ascontiguousarray(frame.joints_in_world, dtype="<f4")
    if joints.shape != (JOINT_COUNT, 3):
        raise ValueError(f"truth joints must be ({JOINT_COUNT}, 3), got {joints.shape}")
    if frame.wand_tip_in_world is None:
        flags, tip = 0, np.full(3, np.nan, dtype="<f4")
    else:
        flags, tip = FLAG_HAS_WAND, np.ascontiguousarray(frame.wand_tip_in_world, dtype="<f4")
        if tip.shape != (3,):
            raise ValueError(f"wand tip must be (3,), got {tip.shape}")
    header = TRUTH_HEADER.pack(
        SCHEMA_VERSIONS[TRUTH_SCHEMA], flags, JOINT_COUNT, int(frame.time_ns)
    )
    return b"".join((header, joints.tobytes(), tip.tobytes()))


def decode_truth(data: bytes) -> TruthFrame:
    version, flags, count, time_ns = _unpack_header(TRUTH_SCHEMA, TRUTH_HEADER, data)
    _check_version(TRUTH_SCHEMA, version)
    if count != JOINT_COUNT:
        raise _DecodeError(f"truth message has {count} joints, expected {JOINT_COUNT}")
    _check_size(TRUTH_SCHEMA, data, TRUTH_HEADER.size + (count + 1) * 12)
    offset = TRUTH_HEADER.size
    joints = np.frombuffer(data, "<f4", count * 3, offset).reshape(count, 3).astype(np.float32)
    tip = None
    if flags & FLAG_HAS_WAND:
        tip = np.frombuffer(data, "<f4", 3, offset + count * 12).astype(np.float32)
    return TruthFrame(time_ns, joints, tip)


def _pack_id(sensor_id: str) -> bytes:
    raw = sensor_id.encode()
    return ID_LENGTH.pack(len(raw)) + raw


def _unpack_id(data: bytes, offset: int) -> tuple[str, int]:
    (length,) = ID_LENGTH.unpack_from(data, offset)
    start = offset + ID_LENGTH.size
    if start + length > len(data):
        raise _DecodeError("a sensor id runs past the end of its message")
    return data[start : start + length].decode(), start + length


def encode_sensors(sensors: Sequence[SensorInfo]) -> bytes:
    parts = [LIST_HEADER.pack(SCHEMA_VERSIONS[SENSORS_SCHEMA], 0, len(sensors))]
    for s in sensors:
        i = s.intrinsics
        parts.append(_pack_id(s.sensor_id))
        parts.append(
            SENSOR_ENTRY.pack(
                i.fx,
                i.fy,
                i.cx,
                i.cy,
                i.width,
                i.height,
                i.min_range_m,
                i.max_range_m,
                s.nominal_fps,
            )
        )
    return b"".join(parts)


def decode_sensors(data: bytes) -> tuple[SensorInfo, ...]:
    version, _, count = _unpack_header(SENSORS_SCHEMA, LIST_HEADER, data)
    _check_version(SENSORS_SCHEMA, version)
    offset, out = LIST_HEADER.size, []
    try:
        for _ in range(count):
            sensor_id, offset = _unpack_id(data, offset)
            fx, fy, cx, cy, w, h, lo, hi, fps = SENSOR_ENTRY.unpack_from(data, offset)
            offset += SENSOR_ENTRY.size
            out.append(SensorInfo(sensor_id, Intrinsics(fx, fy, cx, cy, w, h, lo, hi), fps))
    except struct.error as exc:
        raise _DecodeError(f"sensor list is cut short ({exc})") from exc
    _check_size(SENSORS_SCHEMA, data, offset)
    return tuple(out)


def encode_poses(poses: Mapping[str, npt.NDArray[np.float64]]) -> bytes:
    parts = [LIST_HEADER.pack(SCHEMA_VERSIONS[POSES_SCHEMA], 0, len(poses))]
    for sensor_id, pose in poses.items():
        parts.append(_pack_id(sensor_id))
        parts.append(np.ascontiguousarray(pose, dtype="<f8").tobytes())
    return b"".join(parts)


def decode_poses(data: bytes) -> dict[str, npt.NDArray[np.float64]]:
    version, _, count = _unpack_header(POSES_SCHEMA, LIST_HEADER, data)
    _check_version(POSES_SCHEMA, version)
    offset, out = LIST_HEADER.size, {}
    for _ in range(count):
        sensor_id, offset = _unpack_id(data, offset)
        if offset + POSE_VALUES * 8 > len(data):
            raise _DecodeError("sensor poses message is cut short")
        pose = np.frombuffer(data, "<f8", POSE_VALUES, offset).reshape(4, 4).astype(np.float64)
        out[sensor_id] = pose
        offset += POSE_VALUES * 8
    _check_size(POSES_SCHEMA, data, offset)
    return out


# --- writing -------------------------------------------------------------------------------


def _check_sensor_id(sensor_id: str) -> None:
    if not isinstance(sensor_id, str) or not sensor_id or "/" in sensor_id:
        raise RecordingError(f"sensor id {sensor_id!r} must be a non-empty string without '/'")


class RecordingWriter:
    """Writes one recording. Use it as a context manager::

        with RecordingWriter("session.mcap", source.sensors(), {"layout": "eight"}) as rec:
            for frame in source.frames():
                rec.write(frame)

    Frames go to ``session.mcap.partial``; a clean :meth:`close` (the end of the ``with``
    block) renames that to ``session.mcap``. If the block ends with an exception, the file is
    still finished (complete and readable) but keeps its ``.partial`` name, a
    :class:`RecordingWarning` says where it is, and the exception carries the same note.
    An existing recording (or leftover ``.partial``) is never replaced unless
    ``overwrite=True``, and even then only once the new recording is complete.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        sensors: Sequence[SensorInfo],
        metadata: Mapping[str, str] | None = None,
        true_sensor_poses: Mapping[str, npt.NDArray[np.float64]] | None = None,
        *,
        overwrite: bool = False,
        depth_codec: DepthCodec = DEFAULT_DEPTH_CODEC,
    ) -> None:
        self.path = Path(path)
        self.partial_path = partial_path_for(self.path)
        self._sensors = tuple(sensors)
        self._overwrite = overwrite
        self._depth_codec = DepthCodec(depth_codec)
        self._check_arguments(metadata, true_sensor_poses)
        self._poses = (
            None
            if true_sensor_poses is None
            else {k: np.array(v, dtype=np.float64) for k, v in true_sensor_poses.items()}
        )
        if self.path.is_dir():
            raise OutputPathError(f"{self.path}: is a folder; give a file name")
        if not overwrite:
            for existing in (self.path, self.partial_path):
                if existing.exists():
                    raise RecordingError(
                        f"{existing} already exists; choose another name, or pass "
                        "overwrite=True to replace it once the new recording is complete"
                    )
        make_parent_folders(self.path)
        try:
            self._file: IO[bytes] = open(self.partial_path, "wb" if overwrite else "xb")  # noqa: SIM115
        except OSError as exc:
            raise OutputPathError(
                f"{self.path}: cannot write ({exc.strerror or exc}: {self.partial_path})"
            ) from exc
        self._closed = False
        self._preamble_done = False
        self._chunk_first_log_ns: int | None = None
        self._mcap = Writer(
            self._file, chunk_size=CHUNK_SIZE_BYTES, compression=CompressionType.NONE
        )
        self._mcap.start(profile="", library=LIBRARY)
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        for s in self._sensors:
            meta = {"sensor_id": s.sensor_id}
            self._channels[(s.sensor_id, SKELETON)] = self._channel(
                skeleton_topic(s.sensor_id), SKELETON_SCHEMA, {**meta, "kind": SKELETON}
            )
            self._channels[(s.sensor_id, DEPTH)] = self._channel(
                depth_topic(s.sensor_id), DEPTH_SCHEMA, {**meta, "kind": DEPTH}
            )
        self._sensors_channel = self._channel(STUDIO_SENSORS_TOPIC, SENSORS_SCHEMA, {})
        self._poses_channel = (
            None if self._poses is None else self._channel(TRUTH_POSES_TOPIC, POSES_SCHEMA, {})
        )
        self._truth_channel: int | None = None  # registered by the first write_truth()
        self._own_topics: set[str] = set()  # add_channel's
        self._mcap.add_metadata(METADATA_NAME, dict(metadata or {}))

    def _check_arguments(
        self,
        metadata: Mapping[str, str] | None,
        poses: Mapping[str, npt.NDArray[np.float64]] | None,
    ) -> None:
        if not self._sensors:
            raise RecordingError(f"{self.path}: a recording needs at least one sensor")
        ids = [s.sensor_id for s in self._sensors]
        for sensor_id in ids:
            _check_sensor_id(sensor_id)
        if len(set(ids)) != len(ids):
            raise RecordingError(f"{self.path}: sensor ids must be unique, got {ids}")
        for key, value in (metadata or {}).items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise RecordingError(
                    f"{self.path}: metadata keys and values must be strings, got {key!r}: {value!r}"
                )
        for sensor_id, pose in (poses or {}).items():
            if sensor_id not in ids:
                raise RecordingError(f"{self.path}: true pose for unknown sensor {sensor_id!r}")
            if np.shape(pose) != (4, 4):
                raise RecordingError(
                    f"{self.path}: true pose of {sensor_id!r} must be 4x4, got {np.shape(pose)}"
                )

    def _channel(self, topic: str, schema: str, meta: dict[str, str]) -> int:
        if schema not in self._schema_ids:
            self._schema_ids[schema] = self._mcap.register_schema(
                schema, SCHEMA_ENCODING, _schema_data(schema)
            )
        return self._mcap.register_channel(topic, MESSAGE_ENCODING, self._schema_ids[schema], meta)

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is None:
            self.close()
        else:
            self.abort(exc)

    @property
    def closed(self) -> bool:
        return self._closed

    def write(self, frame: SensorFrame) -> None:
        """Append one skeleton or depth frame of a sensor given to the constructor."""
        if isinstance(frame, SkeletonFrame):
            kind, data = SKELETON, encode_skeleton(frame)
        elif isinstance(frame, DepthFrame):
            info = self._sensor_info(frame.sensor_id)
            expected = (info.intrinsics.height, info.intrinsics.width)
            if frame.depth_mm.shape != expected or frame.depth_mm.dtype != np.uint16:
                raise RecordingError(
                    f"{self.path}: depth of {frame.sensor_id!r} must be {expected} uint16, got "
                    f"{frame.depth_mm.shape} {frame.depth_mm.dtype}"
                )
            kind, data = DEPTH, encode_depth(frame, self._depth_codec)
        else:
            raise TypeError(f"expected a SkeletonFrame or DepthFrame, got {type(frame).__name__}")
        channel = self._channels.get((frame.sensor_id, kind))
        if channel is None:
            raise RecordingError(
                f"{self.path}: frame of unknown sensor {frame.sensor_id!r}; this recording has "
                f"{[s.sensor_id for s in self._sensors]}"
            )
        self._add(
            channel,
            int(frame.host_time_ns),
            int(frame.device_time_ns),
            data,
            int(frame.frame_index) & U32_MASK,
        )

    def write_truth(self, frame: TruthFrame) -> None:
        """Append one ground-truth frame (its ``time_ns`` is the MCAP log time)."""
        data = encode_truth(frame)
        if self._truth_channel is None:
            self._check_open()
            self._truth_channel = self._channel(TRUTH_JOINTS_TOPIC, TRUTH_SCHEMA, {})
        self._add(self._truth_channel, int(frame.time_ns), int(frame.time_ns), data, 0)

    def add_channel(self, topic: str, schema_name: str, encoding: str = "json") -> int:
        """A channel of the caller's own (scores, an expert clip): its id for
        :meth:`write_message`. Readers of studio recordings skip it; :meth:`Recording.raw_messages`
        gives its messages back."""
        self._check_open()
        if topic in self._own_topics or not topic.startswith("/session/"):
            raise RecordingError(
                f"{self.path}: channel {topic!r} exists already or is not under /session/"
            )
        schema_id = self._mcap.register_schema(schema_name, encoding, b"")
        self._own_topics.add(topic)
        return self._mcap.register_channel(topic, encoding, schema_id, {})

    def write_message(self, channel: int, log_ns: int, data: bytes) -> None:
        """One message on a channel made by :meth:`add_channel`."""
        self._check_open()
        self._add(channel, log_ns, log_ns, data, 0)

    def _sensor_info(self, sensor_id: str) -> SensorInfo:
        for s in self._sensors:
            if s.sensor_id == sensor_id:
                return s
        raise RecordingError(f"{self.path}: frame of unknown sensor {sensor_id!r}")

    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError(f"{self.path}: the recording is already closed")

    def _add(self, channel: int, log_ns: int, publish_ns: int, data: bytes, seq: int) -> None:
        self._check_open()
        if not 0 <= log_ns <= U64_MASK:
            raise RecordingError(f"{self.path}: log time {log_ns} ns is outside 0..2^64-1")
        if not self._preamble_done:
            self._write_preamble(log_ns)
        self._mcap.add_message(channel, log_ns, data, publish_ns & U64_MASK, seq)
        if self._chunk_first_log_ns is None:
            self._chunk_first_log_ns = log_ns
        elif abs(log_ns - self._chunk_first_log_ns) >= CHUNK_SPAN_NS:
            self._mcap.flush()  # type: ignore[no-untyped-call]
            self._chunk_first_log_ns = None

    def _write_preamble(self, log_ns: int) -> None:
        # The once-only messages take the first message's time (so the file's time range is
        # the session's), and go out in a chunk of their own so a killed writer keeps them.
        self._preamble_done = True
        self._mcap.add_message(self._sensors_channel, log_ns, encode_sensors(self._sensors), log_ns)
        if self._poses_channel is not None and self._poses is not None:
            self._mcap.add_message(self._poses_channel, log_ns, encode_poses(self._poses), log_ns)
        self._mcap.flush()  # type: ignore[no-untyped-call]

    def _finish(self) -> None:
        try:
            if not self._preamble_done:
                self._write_preamble(0)
            self._mcap.finish()  # type: ignore[no-untyped-call]
        finally:
            self._closed = True
            self._file.close()

    def close(self) -> None:
        """Finish the file and give it its final name (a no-op when already closed)."""
        if self._closed:
            return
        try:
            self._finish()
        except (OSError, McapError) as exc:
            raise RecordingError(
                f"{self.path}: could not finish the recording ({exc}); what was written is in "
                f"{self.partial_path}"
            ) from exc
        self._publish()

    def _publish(self) -> None:
        try:
            self._claim_final_name()
        except OSError as exc:  # the name became a folder, or the place unwritable, meanwhile
            raise RecordingError(
                f"{self.path}: cannot write ({exc.strerror or exc}); the new recording is "
                f"kept in {self.partial_path}"
            ) from exc

    def _claim_final_name(self) -> None:
        if self._overwrite:
            os.replace(self.partial_path, self.path)
            return
        try:
            os.link(self.partial_path, self.path)  # fails if the name was taken meanwhile
        except FileExistsError as exc:
            raise RecordingError(
                f"{self.path} appeared while recording; the new recording is kept in "
                f"{self.partial_path}"
            ) from exc
        except OSError:  # a file system without hard links
            if self.path.exists():
                raise RecordingError(
                    f"{self.path} appeared while recording; the new recording is kept in "
                    f"{self.partial_path}"
                ) from None
            os.replace(self.partial_path, self.path)
        else:
            os.unlink(self.partial_path)

    def abort(self, reason: BaseException | None = None) -> None:
        """End an interrupted recording: finish the file but keep its ``.partial`` name."""
        if self._closed:
            return
        note = (
            f"the recording was not completed; the frames written so far are kept in "
            f"{self.partial_path} (not under {self.path.name})"
        )
        try:
            self._finish()
        except (OSError, McapError) as exc:
            note += f"; finishing that file failed too ({exc}), it reads as truncated"
        warnings.warn(note, RecordingWarning, stacklevel=3)
        if reason is not None:
            reason.add_note(note)


# --- reading -------------------------------------------------------------------------------

# What reading a damaged file can raise from mcap, struct, lz4, numpy or the OS.
_READ_ERRORS: Final = (
    McapError,
    struct.error,
    ValueError,
    RuntimeError,
    EOFError,
    KeyError,
    OSError,
    UnicodeDecodeError,
)


@dataclass(frozen=True)
class RawMessage:
    """One message as stored, for tools that decode selectively (see :func:`read_depth_header`)."""

    topic: str
    kind: str | None  # "skeleton" or "depth" for sensor channels, else None
    sensor_id: str | None
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass(frozen=True)
class _ChannelInfo:
    topic: str
    schema: str | None  # one of ours, or None for a channel this module does not know
    kind: str | None
    sensor_id: str | None


@dataclass(frozen=True)
class _ChunkRef:
    offset: int  # of the chunk record's opcode byte
    start_ns: int
    end_ns: int
    channel_ids: frozenset[int]


@dataclass
class _Index:
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    counts: dict[int, int] | None
    metadata: dict[str, str]
    chunks: list[_ChunkRef] | None  # set only for a truncated file, read without its summary


def _is_complete(f: IO[bytes], size: int) -> bool:
    """Whether the file ends the way a finished MCAP file ends (footer, then magic)."""
    if size < 2 * len(MCAP_MAGIC) + FOOTER_RECORD_SIZE:
        return False
    f.seek(size - len(MCAP_MAGIC) - FOOTER_RECORD_SIZE)
    tail = f.read(FOOTER_RECORD_SIZE + len(MCAP_MAGIC))
    return tail[0] == Opcode.FOOTER and tail[-len(MCAP_MAGIC) :] == MCAP_MAGIC


def _index_from_summary(f: IO[bytes]) -> _Index | None:
    reader = make_reader(f)
    summary = reader.get_summary()
    if summary is None:
        return None
    metadata: dict[str, str] = {}
    for record in reader.iter_metadata():
        if record.name == METADATA_NAME:
            metadata = dict(record.metadata)
    stats = summary.statistics
    counts = None if stats is None else dict(stats.channel_message_counts)
    return _Index(dict(summary.schemas), dict(summary.channels), counts, metadata, None)


def _scan(f: IO[bytes], size: int) -> tuple[_Index, str]:
    """Walk a file without its summary, keeping every complete and intact chunk."""
    index = _Index({}, {}, {}, {}, [])
    pos = len(MCAP_MAGIC)
    stop = "it ends inside a record"
    while pos + RECORD_PREFIX.size <= size:
        f.seek(pos)
        opcode, length = RECORD_PREFIX.unpack(f.read(RECORD_PREFIX.size))
        end = pos + RECORD_PREFIX.size + length
        if end > size:
            break
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            stop = "its index is missing or damaged"
            break
        if opcode in (Opcode.CHUNK, Opcode.METADATA, Opcode.SCHEMA, Opcode.CHANNEL):
            try:
                _scan_record(index, opcode, f.read(length), pos)
            except _READ_ERRORS:
                stop = f"a damaged record at byte {pos}"
                break
        pos = end
    return index, stop


def _scan_record(index: _Index, opcode: int, body: bytes, pos: int) -> None:
    assert index.counts is not None and index.chunks is not None
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.METADATA:
        record = Metadata.read(stream)
        if record.name == METADATA_NAME:
            index.metadata = dict(record.metadata)
        return
    if opcode == Opcode.SCHEMA:
        schema = Schema.read(stream)
        index.schemas[schema.id] = schema
        return
    if opcode == Opcode.CHANNEL:
        channel = Channel.read(stream)
        index.channels[channel.id] = channel
        return
    chunk = Chunk.read(stream)
    records = breakup_chunk(chunk, validate_crc=True)
    ids = set()
    for r in records:
        if isinstance(r, Schema):
            index.schemas[r.id] = r
        elif isinstance(r, Channel):
            index.channels[r.id] = r
        elif isinstance(r, Message):
            index.counts[r.channel_id] = index.counts.get(r.channel_id, 0) + 1
            ids.add(r.channel_id)
    if ids:
        index.chunks.append(
            _ChunkRef(pos, chunk.message_start_time, chunk.message_end_time, frozenset(ids))
        )


def _scanned_messages(
    f: IO[bytes], chunks: list[_ChunkRef], channel_ids: set[int]
) -> Iterator[Message]:
    """Messages of the given channels from scanned chunks, merged in log-time order."""
    todo = sorted(
        (c for c in chunks if c.channel_ids & channel_ids), key=lambda c: (c.start_ns, c.offset)
    )
    heap: list[tuple[int, int, int, Message]] = []
    next_chunk = 0
    while next_chunk < len(todo) or heap:
        if next_chunk < len(todo) and (not heap or todo[next_chunk].start_ns <= heap[0][0]):
            ref = todo[next_chunk]
            next_chunk += 1
            f.seek(ref.offset + RECORD_PREFIX.size)
            chunk = Chunk.read(ReadDataStream(f))
            for i, r in enumerate(breakup_chunk(chunk)):
                if isinstance(r, Message) and r.channel_id in channel_ids:
                    heapq.heappush(heap, (r.log_time, ref.offset, i, r))
        else:
            yield heapq.heappop(heap)[3]


def _schema_version(schema: Schema) -> int | None:
    try:
        doc = json.loads(schema.data)
        version = doc["version"]
    except (ValueError, KeyError, TypeError):
        return None
    return version if isinstance(version, int) else None


class Recording:
    """A recording opened for reading: ``Recording(path)`` or ``Recording.open(path)``.

    Nothing stays open between calls: each iterator opens the file for as long as it runs,
    so several may run at once. A truncated file (a writer killed before closing) opens with
    a :class:`RecordingWarning`; :attr:`truncated` is then true and every complete chunk is
    read (up to about a second of frames before the cut is lost).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise RecordingError(f"{self.path}: no such recording")
        if not self.path.is_file():
            raise RecordingError(f"{self.path}: is not a file")
        self.truncated = False
        try:
            with open(self.path, "rb") as f:
                self._index = self._read_index(f)
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read ({exc})") from exc
        self._channels = self._check_channels()
        self._topic_ids: dict[str, int] = {c.topic: cid for cid, c in self._channels.items()}
        self.sensors = self._read_sensors()
        self.true_sensor_poses = self._read_poses()

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Recording:
        return cls(path)

    def _read_index(self, f: IO[bytes]) -> _Index:
        size = os.fstat(f.fileno()).st_size
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise RecordingError(
                f"{self.path}: is not an MCAP file (it lacks the MCAP magic bytes)"
            )
        problem = "it does not end with an MCAP footer: its writer did not finish"
        if _is_complete(f, size):
            f.seek(0)
            try:
                index = _index_from_summary(f)
            except _READ_ERRORS as exc:
                index, problem = None, f"its index is unreadable ({exc})"
            if index is not None:
                return index
        try:
            index, stop = _scan(f, size)
        except _READ_ERRORS as exc:
            raise RecordingError(f"{self.path}: is damaged and unreadable ({exc})") from exc
        self.truncated = True
        assert index.chunks is not None
        kept = sum(index.counts.values()) if index.counts else 0
        warnings.warn(
            f"{self.path}: {problem} ({stop}); reading the {kept} messages in its "
            f"{len(index.chunks)} complete chunks, the rest is lost",
            RecordingWarning,
            stacklevel=3,
        )
        return index

    def _check_channels(self) -> dict[int, _ChannelInfo]:
        out: dict[int, _ChannelInfo] = {}
        for cid, channel in self._index.channels.items():
            schema = self._index.schemas.get(channel.schema_id)
            name = schema.name if schema is not None else None
            if schema is None or name not in SCHEMA_VERSIONS:
                out[cid] = _ChannelInfo(channel.topic, None, None, None)  # not ours: skipped
                continue
            version = _schema_version(schema)
            if version != SCHEMA_VERSIONS[schema.name]:
                raise RecordingError(
                    f"{self.path}: channel {channel.topic} uses {schema.name} layout version "
                    f"{version}; this program reads version {SCHEMA_VERSIONS[schema.name]} "
                    "(a newer program wrote it, or the file is damaged)"
                )
            kind = {SKELETON_SCHEMA: SKELETON, DEPTH_SCHEMA: DEPTH}.get(schema.name)
            sensor_id = channel.metadata.get("sensor_id") if kind else None
            if kind and not sensor_id:
                raise RecordingError(
                    f"{self.path}: channel {channel.topic} has no 'sensor_id' in its metadata"
                )
            out[cid] = _ChannelInfo(channel.topic, schema.name, kind, sensor_id)
        return out

    def _once(self, topic: str) -> bytes | None:
        for raw in self.raw_messages([topic]):
            return raw.data
        return None

    def _read_sensors(self) -> tuple[SensorInfo, ...]:
        data = self._once(STUDIO_SENSORS_TOPIC)
        if data is None:
            raise RecordingError(
                f"{self.path}: has no {STUDIO_SENSORS_TOPIC} message: it is not a studio "
                "recording, or it was cut off before its first frame"
            )
        sensors: tuple[SensorInfo, ...] = self._decode(STUDIO_SENSORS_TOPIC, decode_sensors, data)
        ids = {s.sensor_id for s in sensors}
        for info in self._channels.values():
            if info.sensor_id is not None and info.sensor_id not in ids:
                raise RecordingError(
                    f"{self.path}: channel {info.topic} names sensor {info.sensor_id!r}, which "
                    f"{STUDIO_SENSORS_TOPIC} does not list"
                )
        return sensors

    def _read_poses(self) -> dict[str, npt.NDArray[np.float64]] | None:
        if TRUTH_POSES_TOPIC not in self._topic_ids:
            return None
        data = self._once(TRUTH_POSES_TOPIC)
        return None if data is None else self._decode(TRUTH_POSES_TOPIC, decode_poses, data)

    def _decode(self, topic: str, decode: Any, *args: Any) -> Any:
        try:
            return decode(*args)
        except (_DecodeError, struct.error, UnicodeDecodeError) as exc:
            raise RecordingError(f"{self.path}: channel {topic}: {exc}") from exc

    # -- what the file holds --

    @property
    def sensor_ids(self) -> tuple[str, ...]:
        return tuple(s.sensor_id for s in self.sensors)

    @property
    def metadata(self) -> dict[str, str]:
        return dict(self._index.metadata)

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages per channel topic (every channel, zero where it holds none)."""
        if self._index.counts is None:
            counts: dict[str, int] = {info.topic: 0 for info in self._channels.values()}
            for raw in self.raw_messages(list(counts)):
                counts[raw.topic] += 1
            self._index.counts = {self._topic_ids[t]: n for t, n in counts.items()}
        return {info.topic: self._index.counts.get(cid, 0) for cid, info in self._channels.items()}

    @property
    def has_truth(self) -> bool:
        """Whether the recording holds ground truth (true joints or true sensor poses)."""
        return self.true_sensor_poses is not None or self.truth_frame_count > 0

    @property
    def truth_frame_count(self) -> int:
        return self.message_counts.get(TRUTH_JOINTS_TOPIC, 0)

    # -- messages --

    def raw_messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Stored messages of the given topics (default: all), in log-time order."""
        wanted = set(self._topic_ids) if topics is None else set(topics) & set(self._topic_ids)
        if not wanted:
            return
        try:
            with open(self.path, "rb") as f:
                if self._index.chunks is None:
                    reader = make_reader(f, validate_crcs=True)  # chunk CRCs: catch damage
                    for _, channel, message in reader.iter_messages(topics=sorted(wanted)):
                        yield self._raw(channel.id, message)
                else:
                    ids = {self._topic_ids[t] for t in wanted}
                    for message in _scanned_messages(f, self._index.chunks, ids):
                        yield self._raw(message.channel_id, message)
        except _READ_ERRORS as exc:
            raise RecordingError(f"{self.path}: cannot read its messages ({exc})") from exc

    def _raw(self, channel_id: int, message: Message) -> RawMessage:
        info = self._channels[channel_id]
        return RawMessage(
            info.topic,
            info.kind,
            info.sensor_id,
            message.log_time,
            message.publish_time,
            message.data,
        )

    def _sensor_topics(
        self, kinds: Collection[str], sensor_ids: Collection[str] | None
    ) -> list[str]:
        unknown = set(kinds) - FRAME_KINDS
        if unknown:
            raise ValueError(f"unknown frame kinds {sorted(unknown)}; use {sorted(FRAME_KINDS)}")
        return [
            info.topic
            for info in self._channels.values()
            if info.kind in kinds and (sensor_ids is None or info.sensor_id in sensor_ids)
        ]

    def frames(
        self,
        kinds: Collection[str] = FRAME_KINDS,
        sensor_ids: Collection[str] | None = None,
    ) -> Iterator[SensorFrame]:
        """Skeleton and/or depth frames (background frames included) in host-time order."""
        for raw in self.raw_messages(self._sensor_topics(kinds, sensor_ids)):
            assert raw.sensor_id is not None
            decode = decode_skeleton if raw.kind == SKELETON else decode_depth
            frame: SensorFrame = self._decode(raw.topic, decode, raw.data, raw.sensor_id)
            yield frame

    def truth(self) -> Iterator[TruthFrame]:
        """Ground-truth frames in time order (none for a real studio's recording)."""
        for raw in self.raw_messages([TRUTH_JOINTS_TOPIC]):
            frame: TruthFrame = self._decode(raw.topic, decode_truth, raw.data)
            yield frame

    def background_frames(self) -> dict[str, DepthFrame]:
        """Each sensor's empty-room depth frame (the last one written), by sensor id."""
        out: dict[str, DepthFrame] = {}
        for raw in self.raw_messages(self._sensor_topics({DEPTH}, None)):
            assert raw.sensor_id is not None
            header: DepthHeader = self._decode(raw.topic, read_depth_header, raw.data)
            if header.is_background:
                out[raw.sensor_id] = self._decode(raw.topic, decode_depth, raw.data, raw.sensor_id)
        return out
