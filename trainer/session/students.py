"""Simulated students: someone else's real recording, played out along a routine.

In the simulated studio the student is a real recording of another performer doing the
same moves (``assets/students.toml``): another PRECOG performer for a Taekwondo strike,
another take for salsa or the walk. :func:`student_motion` lays that performance along a
routine's timeline the way a student following the screen would do it: each repetition of
a segment is the student's own version of the stretch, at the routine's tempo, joined like
the expert's, after a countdown spent in the ready stance and a reaction time.
"""

from __future__ import annotations

import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from capture.arrays import FloatArray
from capture.clip import MotionClip, clip_from_positions
from capture.mirror import mirror_clip
from expert_db.errors import ClipReadWarning
from expert_db.importer import clean_labels
from scoring.features import SCORING_FPS
from trainer.errors import UserError
from trainer.motion_input import load_motion
from trainer.paths import ASSETS
from trainer.session.timeline import Timeline, transition

STUDENTS_FILE = ASSETS / "students.toml"
# A student following a screen starts a move about a quarter of a second after the
# expert (visual reaction time to a cue is 0.2-0.3 s).
REACTION_S = 0.25


@dataclass(frozen=True)
class StudentSource:
    """Who stands in for the expert of one library clip, and how their time maps onto it."""

    clip: str
    performer: str
    file: Path
    fps: float | None = None
    action: int | None = None
    anchors: tuple[tuple[float, float], ...] = ()


def _field(entry: dict[str, Any], key: str, kind: type, where: str) -> Any:
    value = entry.get(key)
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise UserError(f"{where}: field {key!r} must be a {kind.__name__}, got {value!r}")
    return value


def load_students(path: Path = STUDENTS_FILE) -> dict[str, StudentSource]:
    """The simulated students, by the library clip they stand in for."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise UserError(f"{path}: cannot read the simulated students ({exc})") from exc
    out: dict[str, StudentSource] = {}
    for i, entry in enumerate(data.get("student", [])):
        where = f"{path}: student {i + 1}"
        clip = _field(entry, "clip", str, where)
        anchors = tuple((float(a), float(b)) for a, b in entry.get("anchors", []))
        action = entry.get("action")
        if (action is None) == (not anchors):
            raise UserError(f"{where} ({clip}): give exactly one of 'action' and 'anchors'")
        out[clip] = StudentSource(
            clip,
            _field(entry, "performer", str, where),
            path.parent / _field(entry, "file", str, where),
            float(entry["fps"]) if "fps" in entry else None,
            None if action is None else int(action),
            anchors,
        )
    return out


def _first_run(labels: list[int], action: int) -> tuple[int, int] | None:
    start = None
    for i, label in enumerate([*labels, -1]):
        if label == action and start is None:
            start = i
        elif label != action and start is not None:
            return start, i
    return None


class StudentPerformance:
    """A student's recordings, loaded once, giving their version of any expert stretch."""

    def __init__(self, students: dict[str, StudentSource]) -> None:
        self.students = students
        self._clips: dict[Path, MotionClip] = {}

    def performer(self, clip: str) -> str:
        return self._source(clip).performer

    def _source(self, clip: str) -> StudentSource:
        if clip not in self.students:
            raise UserError(
                f"no simulated student for library clip {clip!r}: add one to {STUDENTS_FILE}"
            )
        return self.students[clip]

    def _load(self, source: StudentSource) -> MotionClip:
        if source.file not in self._clips:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ClipReadWarning)
                self._clips[source.file] = load_motion(source.file, source.fps)
        return self._clips[source.file]

    def student_times(
        self, clip: str, expert_clip_s: FloatArray, expert_duration_s: float
    ) -> FloatArray:
        """Student-file times (s) for moments of the expert clip ``clip``."""
        source = self._source(clip)
        recording = self._load(source)
        if source.action is not None:
            labels = recording.metadata.labels
            run = None if labels is None else _first_run(clean_labels(labels), source.action)
            if run is None:
                raise UserError(f"{source.file}: no strike labelled {source.action}")
            a, b = run[0] / recording.fps, (run[1] - 1) / recording.fps
            return np.asarray(a + (b - a) * expert_clip_s / max(expert_duration_s, 1e-9))
        e = np.array([p[0] for p in source.anchors])
        s = np.array([p[1] for p in source.anchors])
        t = np.interp(expert_clip_s, e, s)
        t = np.where(expert_clip_s < e[0], s[0] + expert_clip_s - e[0], t)
        t = np.where(expert_clip_s > e[-1], s[-1] + expert_clip_s - e[-1], t)
        return np.asarray(np.clip(t, 0.0, recording.duration_s))

    def positions_at(self, clip: str, student_s: FloatArray, mirror: bool) -> FloatArray:
        recording = self._load(self._source(clip))
        if mirror:
            recording = mirror_clip(recording)
        f = np.clip(student_s * recording.fps, 0.0, recording.frame_count - 1)
        lo = np.floor(f).astype(np.int64)
        hi = np.minimum(lo + 1, recording.frame_count - 1)
        w = (f - lo)[:, None, None]
        pos = recording.positions_m.astype(np.float64)
        return np.asarray((1.0 - w) * pos[lo] + w * pos[hi])


def student_motion(
    timeline: Timeline,
    performance: StudentPerformance,
    expert_clips: dict[str, MotionClip],
    segment_bounds: list[tuple[float, float]],
    lead_in_s: float,
    tail_s: float = 0.0,
    fps: float = SCORING_FPS,
) -> MotionClip:
    """The student's whole practice: ``lead_in_s`` in the ready stance, the reaction time,
    then every repetition of the timeline done their way, and the last pose held ``tail_s``.

    ``segment_bounds``: each segment's ``(start_s, end_s)`` in its expert clip;
    ``expert_clips``: the expert clips by name (for their durations).
    """
    pieces: list[FloatArray] = []
    for part in timeline.parts:
        start_s, end_s = segment_bounds[part.segment_index]
        count = round((part.end_s - part.start_s) * fps) + 1
        expert_s = np.minimum(start_s + np.arange(count) / fps * part.tempo, end_s)
        times = performance.student_times(part.clip, expert_s, expert_clips[part.clip].duration_s)
        one = performance.positions_at(part.clip, times, part.mirror)
        if pieces:
            pieces.append(transition(pieces[-1][-1], one[0], fps))
        pieces.append(one)
    body = np.concatenate(pieces)
    hold = np.repeat(body[:1], max(1, round((lead_in_s + REACTION_S) * fps)), axis=0)
    tail = np.repeat(body[-1:], round(tail_s * fps), axis=0)
    return clip_from_positions(np.concatenate([hold, body, tail]), fps)
