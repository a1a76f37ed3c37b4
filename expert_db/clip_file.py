"""One expert clip in one MCAP file that reads back exactly.

A clip file holds the clip (channel ``/clip``), optionally the clip it was derived from
(channel ``/source``: what the reader gave before trimming, standardizing and mirroring,
so that an edit can be redone from it), and a string-to-string provenance map (MCAP
metadata record ``dojo.extra``). Each message is one ``dojo.ExpertClip`` (layout below),
so arrays come back bit for bit: NaN payloads, signed zeros and the ``fps`` double
included.

``dojo.ExpertClip`` version 1, little-endian, no padding:

| offset | type | field |
| --- | --- | --- |
| 0 | u16 | version = 1 |
| 2 | u16 | flags: bit 0 the clip has per-frame labels |
| 4 | u32 | joint count = 25 |
| 8 | u32 | frame count T |
| 12 | u32 | metadata length M in bytes |
| 16 | f64 | fps |
| 24 | M bytes | metadata: UTF-8 JSON of ``ClipMetadata`` (label ids as string keys) |
| 24 + M | f32[T][25][3] | positions, metres, world frame |
| ... | u8[T][25] | tracking states |
| ... | i64[T] | labels, only when flag bit 0 is set |

Writes are atomic: the file is written under a hidden temporary name in the target
folder, flushed and fsynced, then renamed over the final name, and the folder is fsynced.
A crash leaves either the old file or the new one, plus at most a ``.*.tmp`` leftover.
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from capture.atomic import write_atomically
from capture.clip import ClipError, ClipMetadata, MotionClip
from capture.skeleton import JOINT_COUNT
from expert_db.errors import ClipReadError

SCHEMA_NAME = "dojo.ExpertClip"
SCHEMA_VERSION = 1
SCHEMA_ENCODING = "dojo.layout+json"  # as the studio recordings (docs/recording.md)
MESSAGE_ENCODING = "dojo.binary"
CLIP_TOPIC = "/clip"
SOURCE_TOPIC = "/source"
EXTRA_METADATA_NAME = "dojo.extra"
# The clip library's provenance in a clip file's extra: "library.<field>" (expert_db.store).
LIBRARY_EXTRA_PREFIX = "library."
LIBRARY = "dojo-studio expert_db.clip_file"
# Clip messages are mostly float noise; LZ4 still halves the NaN-heavy joints (thumbs,
# hand tips) and costs little to read. One chunk per clip is the common case.
CHUNK_SIZE_BYTES = 4 * 1024 * 1024
FLAG_HAS_LABELS = 1
_HEADER = struct.Struct("<HHIIId")
# Temporary files are named ".<final name>.<random>.tmp" in the target folder.
TEMP_PREFIX = "."
TEMP_SUFFIX = ".tmp"

_METADATA_FIELDS = ("source_path", "performer", "skeleton_naming", "title")


class ClipFileError(ClipReadError):
    """A clip file cannot be written or read back."""


@dataclass(frozen=True)
class ClipFile:
    """What a clip file holds."""

    clip: MotionClip
    extra: dict[str, str]
    source: MotionClip | None = None


# ----------------------------------------------------------------------------- encoding


def _metadata_json(meta: ClipMetadata) -> bytes:
    doc: dict[str, Any] = {name: getattr(meta, name) for name in _METADATA_FIELDS}
    doc["label_names"] = {str(int(k)): v for k, v in meta.label_names.items()}
    doc["warnings"] = list(meta.warnings)
    return json.dumps(doc, ensure_ascii=False, sort_keys=True).encode("utf-8")


def _metadata_from_json(data: bytes) -> ClipMetadata:
    doc = json.loads(data.decode("utf-8"))
    if not isinstance(doc, dict):
        raise ValueError("the clip metadata is not a JSON object")
    for name in _METADATA_FIELDS:
        if not isinstance(doc.get(name, ""), str):
            raise ValueError(f"clip metadata field {name!r} is not a string")
    names = doc.get("label_names", {})
    warns = doc.get("warnings", [])
    if not isinstance(names, dict) or not all(isinstance(v, str) for v in names.values()):
        raise ValueError("clip metadata field 'label_names' is not a map of strings")
    if not isinstance(warns, list) or not all(isinstance(w, str) for w in warns):
        raise ValueError("clip metadata field 'warnings' is not a list of strings")
    return ClipMetadata(
        **{name: doc.get(name, "") for name in _METADATA_FIELDS},
        label_names={int(k): v for k, v in names.items()},
        warnings=tuple(warns),
    )


def encode_clip(clip: MotionClip) -> bytes:
    """One ``dojo.ExpertClip`` message (layout in the module docstring)."""
    labels = clip.metadata.labels
    meta = _metadata_json(clip.metadata)
    flags = FLAG_HAS_LABELS if labels is not None else 0
    header = _HEADER.pack(
        SCHEMA_VERSION, flags, JOINT_COUNT, clip.frame_count, len(meta), float(clip.fps)
    )
    parts = [
        header,
        meta,
        np.ascontiguousarray(clip.positions_m, dtype="<f4").tobytes(),
        np.ascontiguousarray(clip.tracking, dtype="u1").tobytes(),
    ]
    if labels is not None:
        parts.append(np.asarray(labels, dtype="<i8").tobytes())
    return b"".join(parts)


def decode_clip(data: bytes) -> MotionClip:
    """The clip in one ``dojo.ExpertClip`` message; ``ValueError`` when it does not fit."""
    if len(data) < _HEADER.size:
        raise ValueError(f"message of {len(data)} bytes is shorter than its header")
    version, flags, joints, frames, meta_len, fps = _HEADER.unpack_from(data)
    if version != SCHEMA_VERSION:
        raise ValueError(f"layout version {version}; this program reads version {SCHEMA_VERSION}")
    if joints != JOINT_COUNT:
        raise ValueError(f"{joints} joints per frame; expected {JOINT_COUNT}")
    has_labels = bool(flags & FLAG_HAS_LABELS)
    pos_bytes = frames * JOINT_COUNT * 3 * 4
    state_bytes = frames * JOINT_COUNT
    label_bytes = frames * 8 if has_labels else 0
    expected = _HEADER.size + meta_len + pos_bytes + state_bytes + label_bytes
    if len(data) != expected:
        raise ValueError(f"message of {len(data)} bytes; its header implies {expected}")
    offset = _HEADER.size
    meta = _metadata_from_json(data[offset : offset + meta_len])
    offset += meta_len
    positions = np.frombuffer(data, "<f4", frames * JOINT_COUNT * 3, offset)
    offset += pos_bytes
    tracking = np.frombuffer(data, "u1", state_bytes, offset)
    offset += state_bytes
    labels: tuple[int, ...] | None = None
    if has_labels:
        labels = tuple(int(v) for v in np.frombuffer(data, "<i8", frames, offset))
    meta = ClipMetadata(
        source_path=meta.source_path,
        performer=meta.performer,
        skeleton_naming=meta.skeleton_naming,
        title=meta.title,
        labels=labels,
        label_names=meta.label_names,
        warnings=meta.warnings,
    )
    return MotionClip(
        positions.reshape(frames, JOINT_COUNT, 3).astype(np.float32, copy=True),
        float(fps),
        tracking.reshape(frames, JOINT_COUNT).copy(),
        meta,
    )


def _schema_data() -> bytes:
    doc = {
        "name": SCHEMA_NAME,
        "version": SCHEMA_VERSION,
        "byte_order": "little",
        "layout": "u16 version, u16 flags (bit 0 labels), u32 joints, u32 frames, "
        "u32 metadata length M, f64 fps, M bytes JSON metadata, f32[T][J][3] positions, "
        "u8[T][J] tracking, i64[T] labels if flagged",
        "docs": "expert_db/clip_file.py, docs/library.md",
    }
    return json.dumps(doc, sort_keys=True).encode("utf-8")


# ----------------------------------------------------------------------------- writing


def _fsync_folder(folder: Path) -> None:
    # Makes the rename durable on POSIX; folders cannot be opened this way everywhere.
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(fd)
    finally:
        os.close(fd)


def is_temp_name(name: str) -> bool:
    """Whether a file name is one of this module's temporary names."""
    return name.startswith(TEMP_PREFIX) and name.endswith(TEMP_SUFFIX)


def _write_mcap(
    f: IO[bytes], clip: MotionClip, extra: Mapping[str, str], source: MotionClip | None
) -> None:
    writer = Writer(f, chunk_size=CHUNK_SIZE_BYTES, compression=CompressionType.LZ4)
    writer.start(profile="", library=LIBRARY)
    schema_id = writer.register_schema(
        name=SCHEMA_NAME, encoding=SCHEMA_ENCODING, data=_schema_data()
    )
    messages = [(CLIP_TOPIC, clip)] + ([(SOURCE_TOPIC, source)] if source is not None else [])
    for seq, (topic, item) in enumerate(messages):
        channel = writer.register_channel(
            topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=schema_id
        )
        writer.add_message(
            channel, log_time=0, data=encode_clip(item), publish_time=0, sequence=seq
        )
    writer.add_metadata(EXTRA_METADATA_NAME, dict(extra))
    writer.finish()  # type: ignore[no-untyped-call]


def write_clip_file(
    path: str | os.PathLike[str],
    clip: MotionClip,
    extra: Mapping[str, str] | None = None,
    *,
    source: MotionClip | None = None,
    overwrite: bool = False,
) -> None:
    """Write ``clip`` (and ``source``, ``extra``) to ``path`` atomically.

    An existing file is replaced only with ``overwrite=True``, and only once the new one
    is complete and on disk.
    """
    target = Path(path)
    extra = dict(extra or {})
    bad = [k for k, v in extra.items() if not isinstance(k, str) or not isinstance(v, str)]
    if bad:
        raise ClipFileError(target, f"extra must map strings to strings; bad keys {bad}")
    if not overwrite and target.exists():
        raise ClipFileError(target, "already exists; pass overwrite=True to replace it")
    try:
        write_atomically(
            target,
            lambda f: _write_mcap(f, clip, extra, source),
            durable=True,
            temp_prefix=TEMP_PREFIX,
            temp_suffix=TEMP_SUFFIX,
        )
    except OSError as exc:
        raise ClipFileError(target, f"cannot write the clip file: {exc}") from exc
    _fsync_folder(target.parent)


# ----------------------------------------------------------------------------- reading


def _messages(path: Path) -> Iterator[tuple[str, str, bytes]]:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for schema, channel, message in reader.iter_messages():
            yield channel.topic, schema.name if schema else "", message.data


def _extra(path: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    with open(path, "rb") as f:
        for record in make_reader(f, validate_crcs=True).iter_metadata():
            if record.name == EXTRA_METADATA_NAME:
                out.update(record.metadata)
    return out


def read_clip_file(path: str | os.PathLike[str]) -> ClipFile:
    """Read a clip file written by :func:`write_clip_file`; :class:`ClipFileError` else."""
    p = Path(path)
    if not p.is_file():
        raise ClipFileError(p, "no such clip file")
    clips: dict[str, MotionClip] = {}
    try:
        with open(p, "rb") as f:
            if f.read(8) != b"\x89MCAP0\r\n":
                raise ClipFileError(p, "is not an MCAP file (it lacks the MCAP magic bytes)")
        for topic, schema, data in _messages(p):
            if topic not in (CLIP_TOPIC, SOURCE_TOPIC):
                continue
            if schema != SCHEMA_NAME:
                raise ClipFileError(
                    p, f"channel {topic} has schema {schema!r}; expected {SCHEMA_NAME!r}"
                )
            try:
                clips[topic] = decode_clip(data)
            except (ValueError, ClipError, UnicodeDecodeError) as exc:
                raise ClipFileError(p, f"channel {topic}: {exc}") from exc
        extra = _extra(p)
    except ClipFileError:
        raise
    except (McapError, OSError, struct.error, EOFError, ValueError) as exc:
        raise ClipFileError(p, f"is damaged or not a clip file ({exc})") from exc
    if CLIP_TOPIC not in clips:
        raise ClipFileError(
            p, f"holds no {CLIP_TOPIC} message: it is not a clip file (a recording?)"
        )
    return ClipFile(clips[CLIP_TOPIC], extra, clips.get(SOURCE_TOPIC))


def library_file_name(path: str | os.PathLike[str]) -> str | None:
    """The file name the clip library gave this clip file (its provenance), or None when
    it has none or cannot be read."""
    try:
        return _extra(Path(path)).get(f"{LIBRARY_EXTRA_PREFIX}file_name")
    except (McapError, OSError, struct.error, EOFError, ValueError):
        return None


def is_clip_file(path: str | os.PathLike[str]) -> bool:
    """Whether an MCAP file has a ``dojo.ExpertClip`` schema (reads only the summary)."""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except (McapError, OSError, struct.error, EOFError, ValueError):
        return False
    if summary is None:
        return False
    return any(s.name == SCHEMA_NAME for s in summary.schemas.values())
