"""Real body-tracking files in: one file per sensor, as a studio recording or a node's replay.

A file is the Azure Kinect Body Tracking SDK offline processor's JSON
(:mod:`expert_db.k4abt_json`) or a Kinect v2 CSV (:mod:`expert_db.kinect_csv`, camera
space). Each becomes one sensor's skeleton frames at its device times. Host times (the
studio recording's common clock) come from those device times: as they are when the files
share a clock (one PC's timestamps, or sensors on a sync cable); otherwise each file's
first frame is put at 1 s and the recording says ``clock = unsynced``, so that what reads it
knows the sensors' offsets are still to be found (calibration from the body does).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from capture.frames import AZURE_NFOV_CROPPED, KINECT_V2_DEPTH, SensorInfo, SkeletonFrame
from capture.net.keys import check_node_id
from capture.recording.writer import RecordingWriter
from capture.skeleton import NOT_TRACKED
from expert_db.errors import ClipReadError, UnknownFormatError
from expert_db.k4abt_json import BodyTrack, looks_like_k4abt_json, read_k4abt_json
from expert_db.kinect_csv import looks_like_kinect_v2_csv, parse_kinect_v2_csv_text

FORMATS = "the Body Tracking SDK offline processor's JSON or a Kinect v2 CSV"
CLOCK_KEY = "clock"
SHARED, UNSYNCED = "shared", "unsynced"
# Host times start here, not at 0: a clock fit's line through the first frames may put them
# a few ms earlier, and a recording's times cannot be negative.
HOST_START_NS = 1_000_000_000
# Characters a file name may keep in the sensor id made from it.
_ID_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


@dataclass(frozen=True)
class BodyFile:
    """One sensor's frames from one file, ``host_time_ns`` equal to the device times."""

    path: Path
    kind: str  # "k4abt json" or "kinect v2 csv"
    info: SensorInfo
    frames: list[SkeletonFrame]


def sensor_id_of(path: Path) -> str:
    """The sensor id a file's name gives (its stem, unsafe characters as '-')."""
    return _ID_UNSAFE.sub("-", path.stem).strip("-") or "sensor"


def read_body_file(path: str | Path, sensor_id: str | None = None) -> BodyFile:
    """One body-tracking file as a sensor's frames; the format is found from the content."""
    source = Path(path)
    sid = sensor_id or sensor_id_of(source)
    check_node_id(sid)
    try:
        with source.open(encoding="utf-8", errors="replace") as f:
            head = f.read(4096)
    except OSError as exc:
        raise ClipReadError(source, f"cannot read the file: {exc.strerror or exc}") from exc
    if looks_like_k4abt_json(head):
        track, kind, intrinsics = read_k4abt_json(source), "k4abt json", AZURE_NFOV_CROPPED
    elif looks_like_kinect_v2_csv(head.splitlines()[0] if head else ""):
        text = source.read_text(encoding="utf-8", errors="replace")
        track = BodyTrack(*parse_kinect_v2_csv_text(text, str(source)))
        kind, intrinsics = "kinect v2 csv", KINECT_V2_DEPTH
    else:
        raise UnknownFormatError(source, f"not a body-tracking file: expected {FORMATS}")
    steps = np.diff(track.times_ns)
    fps = 1e9 / float(np.median(steps)) if steps.size and (steps > 0).all() else 30.0
    if steps.size and (steps <= 0).any():
        k = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise ClipReadError(source, f"frame {k + 1}'s timestamp does not follow the one before")
    frames = [
        SkeletonFrame(
            sid,
            k,
            int(track.times_ns[k]),
            int(track.times_ns[k]),
            bool((track.states[k] != NOT_TRACKED).any()),
            track.joints[k].astype(np.float32),
            track.states[k],
        )
        for k in range(track.times_ns.size)
    ]
    return BodyFile(source, kind, SensorInfo(sid, intrinsics, round(fps, 3)), frames)


def on_host_clock(
    files: Sequence[BodyFile], shared_clock: bool, start_ns: int = HOST_START_NS
) -> list[SkeletonFrame]:
    """Every file's frames with host times from ``start_ns``, in host-time order: the device
    times as they are (less the earliest) on a shared clock, else each file's from its own
    start."""
    starts = [f.frames[0].device_time_ns for f in files]
    frames = []
    for body, start in zip(files, starts, strict=True):
        origin = min(starts) if shared_clock else start
        for fr in body.frames:
            frames.append(replace(fr, host_time_ns=fr.device_time_ns - origin + start_ns))
    frames.sort(key=lambda f: (f.host_time_ns, f.sensor_id))
    return frames


@dataclass(frozen=True)
class StudioImport:
    out: Path
    files: tuple[BodyFile, ...]
    clock: str
    frames: int


def import_studio(
    paths: Sequence[str | Path],
    out: str | Path,
    ids: Sequence[str] | None = None,
    shared_clock: bool = False,
    overwrite: bool = False,
) -> StudioImport:
    """Write one studio recording (MCAP) of the body-tracking files ``paths``, one sensor
    each, named by ``ids`` or the files' names; the first file's sensor is the reference."""
    if ids is not None and len(ids) != len(paths):
        raise ValueError(f"{len(ids)} sensor ids for {len(paths)} files; give one per file")
    files = tuple(read_body_file(p, None if ids is None else ids[k]) for k, p in enumerate(paths))
    names = [f.info.sensor_id for f in files]
    if len(set(names)) != len(names):
        raise ValueError(f"two files give the same sensor id ({', '.join(names)}); use --id")
    clock = SHARED if shared_clock else UNSYNCED
    frames = on_host_clock(files, shared_clock)
    metadata = {
        "source": "dojo studio import",
        CLOCK_KEY: clock,
        "reference_sensor": names[0],
        "files": "; ".join(f"{f.info.sensor_id}={f.path.name} ({f.kind})" for f in files),
    }
    with RecordingWriter(out, [f.info for f in files], metadata=metadata, overwrite=overwrite) as w:
        for frame in frames:
            w.write(frame)
    return StudioImport(Path(out), files, clock, len(frames))
