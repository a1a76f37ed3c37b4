"""Importing expert clips into the library: any supported file, one clip or one per action.

``import_file`` reads a file (BVH, Kinect v2 or PRECOG CSV, C3D, a fused studio recording
or a clip file), trims it, brings it to the standard form (25 joints, floor at y = 0,
centred, facing +z at its first frame: :func:`expert_db.store.derive_clip`), mirrors it if
asked and stores it with where it came from: the file's name and SHA-256, its format, the
joint naming, the units and each joint's source. ``import_folder`` does that for every
supported file in a folder, and one bad file never stops the rest. ``seed_from`` imports
the bundled starter clips once.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from capture.clip import ClipMetadata, MotionClip
from capture.frames import SkeletonFrame
from capture.mirror import mirrored_label_ids
from capture.recording.format import FUSED_SENSOR_ID, RecordingError
from capture.recording.reader import Recording
from capture.skeleton import JOINT_NAMES
from expert_db.bvh import known_true_fps, load_bvh, snap_fps
from expert_db.c3d import load_c3d
from expert_db.clip_file import LIBRARY_EXTRA_PREFIX, is_clip_file, read_clip_file
from expert_db.errors import ClipReadError, UnknownFormatError
from expert_db.kinect_csv import load_kinect_v2_csv
from expert_db.plausibility import check_plausible
from expert_db.precog_csv import V1_TO_V2, load_precog_csv
from expert_db.readers import sniff_format
from expert_db.store import (
    STYLES,
    ClipDetails,
    ClipEditError,
    ClipStore,
    DuplicateClipError,
    StoreError,
    derive_clip,
    file_sha256,
    frame_range,
)

SUPPORTED_SUFFIXES = (".bvh", ".csv", ".c3d", ".mcap")
# Formats told by their suffix rather than their first line.
SUFFIX_FORMATS = ("C3D (.c3d)", "dojo clip files and fused recordings (.mcap)")
# Label runs of at most this many frames are stray (PRECOG labels flicker for 1-2 frames
# at the edges of actions): a gap that short between runs of one action is joined, and a
# run that short is no action of its own.
STRAY_FRAMES = 2
# Context kept before and after each labelled action (PRECOG actions last 33-40 frames;
# 0.2 s = 6 frames at 30 fps shows the start of the wind-up and the recovery).
SEGMENT_CONTEXT_S = 0.2
SEGMENT_TITLE_SEPARATOR = " — "
# The library remembers the fingerprint of what it was last seeded from under this key.
SEED_FINGERPRINT_KEY = "seed_fingerprint"

Progress = Callable[[int, int, Path, str], None]


class ClipImportError(ClipReadError):
    """A file cannot be imported as asked (the message names the file)."""


# ----------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class LoadedFile:
    """A file read into a world-frame clip, and how it was mapped."""

    clip: MotionClip
    source_format: str
    naming: str
    units: str
    joint_sources: dict[str, str]


def _precog_sources() -> dict[str, str]:
    from_v1 = {j.name: v1 for v1, j in V1_TO_V2.items()}
    return {name: from_v1.get(name, "missing") for name in JOINT_NAMES}


def _fused_recording(path: Path, fps: float | None) -> LoadedFile:
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            rec = Recording(path)
            if FUSED_SENSOR_ID not in rec.sensor_ids:
                raise ClipImportError(
                    path,
                    f"the recording has no '{FUSED_SENSOR_ID}' sensor (it has "
                    f"{', '.join(rec.sensor_ids) or 'none'}); its skeletons are in each "
                    "sensor's own space. Run `dojo reconstruct` on it and import the result",
                )
            frames = list(rec.frames(kinds={"skeleton"}, sensor_ids={FUSED_SENSOR_ID}))
        except RecordingError as exc:  # its message names the file already
            raise ClipImportError(path, str(exc).removeprefix(f"{path}: ")) from exc
    notes += [str(w.message) for w in caught]
    skeletons = [f for f in frames if isinstance(f, SkeletonFrame)]
    if not skeletons:
        raise ClipImportError(path, f"the '{FUSED_SENSOR_ID}' sensor holds no skeleton frames")
    positions = np.stack([f.joints_in_sensor for f in skeletons]).astype(np.float32)
    tracking = np.stack([f.tracking for f in skeletons]).astype(np.uint8)
    nominal = next(s.nominal_fps for s in rec.sensors if s.sensor_id == FUSED_SENSOR_ID)
    clip_fps = nominal
    times = np.array([f.host_time_ns for f in skeletons], dtype=np.int64)
    steps = np.diff(times)
    if steps.size and np.all(steps > 0):
        clip_fps = snap_fps(1e9 / float(np.median(steps)))
    if fps is not None:
        clip_fps = float(fps)
    meta = ClipMetadata(
        source_path=str(path),
        skeleton_naming="fused",
        title=path.stem,
        warnings=tuple(notes),
    )
    clip = MotionClip(positions, clip_fps, tracking, meta)
    return LoadedFile(clip, "fused recording", "fused", "m", {n: "fused" for n in JOINT_NAMES})


def load_source(
    path: str | Path,
    *,
    fps: float | None = None,
    joint_map: Mapping[str, str] | None = None,
) -> LoadedFile:
    """Read any supported file into a world-frame clip (not yet standardized), once it is
    known to be a person's motion (:func:`expert_db.plausibility.check_plausible`)."""
    loaded = _load_source(path, fps, joint_map)
    check_plausible(loaded.clip, path)
    return loaded


def _load_source(
    path: str | Path, fps: float | None, joint_map: Mapping[str, str] | None
) -> LoadedFile:
    p = Path(path)
    if not p.is_file():
        raise ClipImportError(p, "no such file")
    suffix = p.suffix.lower()
    if suffix == ".c3d":
        c3d = load_c3d(p, fps=fps, joint_map=joint_map)
        return LoadedFile(c3d.clip, "c3d", c3d.marker_set, c3d.units, c3d.joint_sources)
    if suffix == ".mcap":
        if joint_map:
            raise ClipImportError(p, "joint_map does not apply to recordings or clip files")
        if is_clip_file(p):
            stored = read_clip_file(p)
            clip = stored.clip if fps is None else replace(stored.clip, fps=float(fps))
            sources = json.loads(
                stored.extra.get(f"{LIBRARY_EXTRA_PREFIX}joint_sources", "{}") or "{}"
            )
            return LoadedFile(
                clip,
                "dojo clip file",
                clip.metadata.skeleton_naming,
                stored.extra.get(f"{LIBRARY_EXTRA_PREFIX}units", "m") or "m",
                {str(k): str(v) for k, v in sources.items()},
            )
        return _fused_recording(p, fps)
    try:
        kind = sniff_format(p)
    except UnknownFormatError as exc:  # the readers name the text formats; add the others
        raise UnknownFormatError(
            p, f"{exc.detail}; and by their suffix: {'; '.join(SUFFIX_FORMATS)}", line=exc.line
        ) from None
    if kind == "bvh":
        bvh = load_bvh(p, fps=fps if fps is not None else known_true_fps(p), joint_map=joint_map)
        return LoadedFile(bvh.clip, "bvh", bvh.naming, bvh.units, dict(bvh.joint_sources))
    if joint_map:
        raise ClipImportError(
            p, "joint_map applies to BVH and C3D files; this CSV has fixed joints"
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an empty body is refused below, with its reason
        if kind == "precog_csv":
            pre = load_precog_csv(p, fps=fps)
            return LoadedFile(pre.clip, "precog_csv", "kinect_v1_precog", "m", _precog_sources())
        kin = load_kinect_v2_csv(p, fps=fps)
    return LoadedFile(kin.clip, "kinect_v2_csv", "kinect_v2", "m", {n: n for n in JOINT_NAMES})


# ----------------------------------------------------------------------------- segments


@dataclass(frozen=True)
class Segment:
    """One labelled action: frames ``[first, stop)`` with context, ``[core_first, core_stop)``
    labelled."""

    label: int
    name: str
    first: int
    stop: int
    core_first: int
    core_stop: int


def _runs(labels: Sequence[int]) -> list[tuple[int, int, int]]:
    out: list[tuple[int, int, int]] = []
    start = 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            out.append((labels[start], start, i))
            start = i
    return out


def clean_labels(labels: Sequence[int]) -> list[int]:
    """Labels with stray runs removed: a gap of at most :data:`STRAY_FRAMES` frames between
    two runs of one action joins them, and a run of an action that short becomes 0."""
    out = list(labels)
    runs = _runs(out)
    for k in range(1, len(runs) - 1):
        label, a, b = runs[k]
        before, after = runs[k - 1][0], runs[k + 1][0]
        if b - a <= STRAY_FRAMES and before == after and before != 0:
            out[a:b] = [before] * (b - a)
    for label, a, b in _runs(out):
        if label != 0 and b - a <= STRAY_FRAMES:
            out[a:b] = [0] * (b - a)
    return out


def label_segments(
    labels: Sequence[int], label_names: Mapping[int, str], fps: float
) -> list[Segment]:
    """The actions in a labelled clip, in order, each padded with context frames."""
    context = round(SEGMENT_CONTEXT_S * fps)
    cleaned = clean_labels(labels)
    count: dict[int, int] = {}
    out: list[Segment] = []
    for label, a, b in _runs(cleaned):
        if label == 0:
            continue
        count[label] = count.get(label, 0) + 1
        name = label_names.get(label, f"action {label}")
        if count[label] > 1:
            name = f"{name} {count[label]}"
        first, stop = max(0, a - context), min(len(cleaned), b + context)
        out.append(Segment(label, name, first, stop, a, b))
    return out


# ----------------------------------------------------------------------------- importing


@dataclass(frozen=True)
class ImportResult:
    """One clip an import made, or found already in the library (``status='duplicate'``)."""

    path: Path
    status: str  # "imported" or "duplicate"
    clip_id: str
    title: str
    frames: int
    duration_s: float
    segment_name: str = ""
    existing_title: str = ""

    def describe(self) -> str:
        if self.status == "duplicate":
            return f"already in the library as {self.clip_id} ({self.existing_title!r})"
        return (
            f"imported {self.clip_id} {self.title!r}: {self.frames} frames, {self.duration_s:.1f} s"
        )


def _require_valid_options(path: Path, style: str, fps: float | None) -> None:
    if style not in STYLES:
        raise ClipImportError(path, f"style {style!r} is not one of {', '.join(STYLES)}")
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise ClipImportError(path, f"fps must be a positive number, got {fps}")


def _seconds(frame: int, fps: float) -> float:
    return frame / fps


def import_file(
    store: ClipStore,
    path: str | Path,
    title: str,
    style: str,
    performer: str | None = None,
    fps: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    mirror: bool = False,
    segment_by_label: bool = False,
    joint_map: Mapping[str, str] | None = None,
    *,
    name: str = "",
    action: int | None = None,
) -> list[ImportResult]:
    """Import one file: one clip, or one per labelled action with ``segment_by_label``.

    ``title`` defaults (when empty) to the file's stem, ``performer`` (when None or empty) to
    the one the file names, if any. ``start_s``/``end_s`` trim, in the file's seconds.
    ``name`` gives the clip a stable name (bundled clips); ``action`` records which of the
    source's action labels the trimmed stretch is. Content already in the library is not
    stored again: its result has status ``'duplicate'`` and the existing id.
    """
    p = Path(path)
    _require_valid_options(p, style, fps)
    loaded = load_source(p, fps=fps, joint_map=joint_map)
    clip = loaded.clip
    if clip.tracked_frame_count == 0:
        raise ClipImportError(
            p,
            f"no frame of its {clip.frame_count} has a tracked body (the performer was never "
            "seen); nothing to import",
        )
    title = title.strip() or p.stem
    who = performer if performer else clip.metadata.performer
    base = ClipDetails(
        title=title,
        style=style,
        performer=who,
        source_name=p.name,
        source_sha256=file_sha256(p),
        source_format=loaded.source_format,
        naming=loaded.naming,
        units=loaded.units,
        joint_sources=dict(loaded.joint_sources),
        mirrored=mirror,
        name=name,
    )
    if action is not None:
        names = clip.metadata.label_names
        label = mirrored_label_ids(names).get(action, action) if mirror else action
        base = replace(base, segment_label=label, segment_name=names.get(label, ""))
    try:
        first, stop = frame_range(clip, start_s, end_s)
    except ClipEditError as exc:
        raise ClipImportError(p, str(exc).removeprefix(f"{p}: ")) from exc
    if not segment_by_label:
        jobs = [(replace(base, trim_start_s=start_s, trim_end_s=end_s), start_s, end_s)]
    else:
        if name:
            raise ClipImportError(p, "a name is for one clip; it cannot go with segment_by_label")
        jobs = _segment_jobs(p, clip, base, first, stop)
    results: list[ImportResult] = []
    for details, a_s, b_s in jobs:
        try:
            stored = derive_clip(clip, start_s=a_s, end_s=b_s, mirror=mirror)
        except ClipEditError as exc:
            raise ClipImportError(p, str(exc).removeprefix(f"{p}: ")) from exc
        try:
            clip_id = store.add(stored, details, source=clip)
        except DuplicateClipError as dup:
            results.append(
                ImportResult(
                    p,
                    "duplicate",
                    dup.existing_id,
                    details.title,
                    stored.frame_count,
                    stored.duration_s,
                    details.segment_name,
                    dup.existing_title,
                )
            )
            continue
        results.append(
            ImportResult(
                p,
                "imported",
                clip_id,
                details.title,
                stored.frame_count,
                stored.duration_s,
                details.segment_name,
            )
        )
    return results


def _segment_jobs(
    path: Path, clip: MotionClip, base: ClipDetails, first: int, stop: int
) -> list[tuple[ClipDetails, float | None, float | None]]:
    labels = clip.metadata.labels
    if labels is None:
        raise ClipImportError(
            path, "has no per-frame action labels, so it cannot be split by label"
        )
    names = clip.metadata.label_names
    swap = mirrored_label_ids(names) if base.mirrored else {}
    segments = label_segments(labels[first:stop], names, clip.fps)
    if not segments:
        raise ClipImportError(path, "no labelled action (every frame is labelled 0, 'none')")
    jobs: list[tuple[ClipDetails, float | None, float | None]] = []
    for seg in segments:
        label = swap.get(seg.label, seg.label)
        name = seg.name
        if label != seg.label:
            name = name.replace(names.get(seg.label, ""), names.get(label, ""), 1)
        a_s = _seconds(first + seg.first, clip.fps)
        b_s = _seconds(first + seg.stop, clip.fps)
        details = replace(
            base,
            title=f"{base.title}{SEGMENT_TITLE_SEPARATOR}{name}",
            trim_start_s=a_s,
            trim_end_s=b_s,
            segment_label=label,
            segment_name=name,
        )
        jobs.append((details, a_s, b_s))
    return jobs


@dataclass
class ImportSummary:
    """What a folder import did: clips imported, duplicates skipped, files that failed."""

    imported: list[ImportResult] = field(default_factory=list)
    duplicates: list[ImportResult] = field(default_factory=list)
    failed: list[tuple[Path, str]] = field(default_factory=list)
    skipped: list[tuple[Path, str]] = field(default_factory=list)  # e.g. seeded before
    # A folder import that found no file to import: the folder, so the summary says so.
    empty_folder: Path | None = None

    @property
    def no_files(self) -> bool:
        return self.empty_folder is not None

    def add(self, results: Iterable[ImportResult]) -> None:
        for r in results:
            (self.imported if r.status == "imported" else self.duplicates).append(r)

    def to_text(self) -> str:
        if self.empty_folder is not None:
            return (
                f"{self.empty_folder}: holds no supported motion files "
                f"({', '.join(SUPPORTED_SUFFIXES)}); nothing imported"
            )
        lines = [
            f"{len(self.imported)} imported, {len(self.duplicates)} already in the library, "
            f"{len(self.failed)} failed"
        ]
        lines += [f"  failed: {p}: {why}" for p, why in self.failed]
        return "\n".join(lines)


def supported_files(folder: str | Path) -> list[Path]:
    """Files with a supported suffix under ``folder`` (recursively, hidden ones left out)."""
    root = Path(folder)
    out = []
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).parts
        if any(part.startswith(".") for part in rel):
            continue
        if p.is_file() and p.suffix.lower() in SUPPORTED_SUFFIXES:
            out.append(p)
    return out


def import_folder(
    store: ClipStore,
    folder: str | Path,
    *,
    style: str,
    title: str | None = None,
    performer: str | None = None,
    fps: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    mirror: bool = False,
    segment_by_label: bool = False,
    joint_map: Mapping[str, str] | None = None,
    progress: Progress | None = None,
) -> ImportSummary:
    """Import every supported file (.bvh, .csv, .c3d, .mcap) in a folder.

    Each clip is titled by its file's stem (after ``title`` and a dash when given).
    ``progress(done, total, path, outcome)`` is called after each file. A failing file is
    listed in the summary with the reason, and the import goes on.
    """
    root = Path(folder)
    if not root.is_dir():
        raise ClipImportError(root, "is not a folder")
    _require_valid_options(root, style, fps)
    files = supported_files(root)
    summary = ImportSummary(empty_folder=None if files else root)
    for done, p in enumerate(files, 1):
        clip_title = p.stem if not title else f"{title}{SEGMENT_TITLE_SEPARATOR}{p.stem}"
        try:
            results = import_file(
                store,
                p,
                clip_title,
                style,
                performer,
                fps,
                start_s,
                end_s,
                mirror,
                segment_by_label,
                joint_map,
            )
        except (ClipReadError, StoreError) as exc:
            summary.failed.append((p, _reason(p, exc)))
            outcome = f"failed: {_reason(p, exc)}"
        except Exception as exc:  # one bad file never stops the rest
            summary.failed.append((p, f"{type(exc).__name__}: {exc}"))
            outcome = f"failed: {type(exc).__name__}: {exc}"
        else:
            summary.add(results)
            outcome = "; ".join(r.describe() for r in results)
        if progress is not None:
            progress(done, len(files), p, outcome)
    return summary


def _reason(path: Path, exc: Exception) -> str:
    """The message without the file's name (the summary line names it)."""
    text = str(exc)
    return text.removeprefix(f"{path}: ").removeprefix(f"{path}, ")


# ----------------------------------------------------------------------------- seeding


@dataclass(frozen=True)
class SeedClip:
    """A bundled clip to import once, with the options to import it with.

    ``name`` is the clip's stable name (routines refer to it); ``action`` the source's
    action label the stretch covers, if any.
    """

    path: Path
    title: str
    style: str
    performer: str | None = None
    fps: float | None = None
    start_s: float | None = None
    end_s: float | None = None
    mirror: bool = False
    segment_by_label: bool = False
    name: str = ""
    action: int | None = None


def seed_key(item: SeedClip, file_digest: str) -> str:
    """What makes a seed entry the same one: the file's content and the import options."""
    options = {
        "file": file_digest,
        "name": item.name,
        "fps": item.fps,
        "start_s": item.start_s,
        "end_s": item.end_s,
        "mirror": item.mirror,
        "segment_by_label": item.segment_by_label,
    }
    return hashlib.sha256(json.dumps(options, sort_keys=True).encode()).hexdigest()


def seed_from(
    store: ClipStore, items: Iterable[SeedClip], *, fingerprint: str | None = None
) -> ImportSummary | None:
    """Import each entry once; an entry imported before is skipped even if its clip was
    removed since (a user's removal stands), and content already in the library counts as a
    duplicate. A file that fails is listed and the rest go on.

    ``fingerprint`` (e.g. the hash of the catalog the items came from): when the library
    last seeded from the same one, nothing is looked at and None is returned, so opening the
    library stays cheap.
    """
    if fingerprint is not None and store.meta_value(SEED_FINGERPRINT_KEY) == fingerprint:
        return None
    summary = ImportSummary()
    for item in items:
        try:
            key = seed_key(item, file_sha256(item.path))
        except OSError as exc:
            summary.failed.append((item.path, f"cannot read the file: {exc.strerror or exc}"))
            continue
        if store.was_seeded(key):
            summary.skipped.append((item.path, f"{item.name or item.title}: seeded before"))
            continue
        try:
            results = import_file(
                store,
                item.path,
                item.title,
                item.style,
                item.performer,
                item.fps,
                item.start_s,
                item.end_s,
                item.mirror,
                item.segment_by_label,
                name=item.name,
                action=item.action,
            )
        except (ClipReadError, StoreError) as exc:
            summary.failed.append((item.path, _reason(item.path, exc)))
            continue
        summary.add(results)
        store.mark_seeded(key, item.name or item.path.name)
    if fingerprint is not None and not summary.failed:
        store.set_meta_value(SEED_FINGERPRINT_KEY, fingerprint)
    return summary
