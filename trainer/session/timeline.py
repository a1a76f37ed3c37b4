"""A routine played out: its segments' clips, repeated, at their tempo, as one expert clip.

A routine (``content.model.Routine``) names stretches of library clips with a repetition
count, a tempo and a mirror flag. The student follows the expert's motion on screen, so the
session needs that motion as one continuous clip at the scoring rate: each repetition is the
stretch resampled at its tempo (times the session's practice tempo), mirrored where asked,
and consecutive repetitions are joined by a short linear transition (the performer stepping
back to the start), so the skeleton never jumps. Pure: the clips are handed in.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.arrays import FloatArray
from capture.clip import MotionClip, clip_from_positions
from capture.mirror import mirror_clip
from content.model import Routine, Segment
from scoring.features import SCORING_FPS
from trainer.errors import TrainerError
from trainer.session.beat import DEFAULT_BPM, Beat, beat_interval_s, motion_bpm, part_beats
from trainer.session.moves import Move, segment_moves
from trainer.session.views import FRONT, view_for

# The join between two repetitions: long enough that the step back to the start is a
# movement a tracker follows (about 0.6 m in 0.3 s at worst), short enough not to add a
# pause the student would wait through.
TRANSITION_S = 0.3
# The session's own slow-practice factor (on top of each segment's tempo).
PRACTICE_TEMPO_MIN = 0.5
PRACTICE_TEMPO_MAX = 1.0


class TimelineError(TrainerError, ValueError):
    """A routine cannot be played out (a clip missing, a stretch outside its clip)."""


@dataclass(frozen=True)
class TimelinePart:
    """One repetition of one segment, placed on the routine's timeline (seconds)."""

    segment_index: int
    repetition: int
    clip: str
    start_s: float
    end_s: float
    tempo: float
    mirror: bool
    repetitions: int = 1  # of its segment
    move: str = ""  # the segment's move, where the routine names it
    view: str = FRONT  # the view that shows it (trainer.session.views)


@dataclass(frozen=True)
class Timeline:
    """The routine as one clip at ``SCORING_FPS`` and where each repetition lies in it."""

    routine_id: str
    title: str
    clip: MotionClip
    parts: tuple[TimelinePart, ...]
    practice_tempo: float
    moves: tuple[Move, ...] = ()  # each with a verdict of its own (trainer.session.moves)
    # The beat of the clips at full speed, where it came from ("routine": the file says it;
    # "motion": found from the clips; "default"), and the beats as played (each part at
    # its own tempo).
    bpm: float = DEFAULT_BPM
    bpm_source: str = "default"
    beats: tuple[Beat, ...] = ()
    # The routine's music, when it plays (only at full speed: it is not stretched), and the
    # second of it heard at the routine's start; why it does not play, where it does not.
    music: Path | None = None
    music_offset_s: float = 0.0
    music_note: str = ""

    @property
    def duration_s(self) -> float:
        return self.clip.duration_s

    @property
    def count_in_interval_s(self) -> float:
        """The beat of the first part: the count-in's."""
        return beat_interval_s(self.bpm, self.parts[0].tempo if self.parts else self.practice_tempo)

    def part_at(self, time_s: float) -> TimelinePart | None:
        """The part playing at ``time_s``, else the next one (None once the motion ends)."""
        for part in self.parts:
            if time_s <= part.end_s:
                return part
        return self.parts[-1] if self.parts and time_s < self.duration_s else None

    def context_at(self, time_s: float) -> str:
        """What the student is practising at ``time_s``, in words for the screen: the part,
        its move (or clip), the side, the repetition and the speed; between two parts, the
        one coming; past the end, that the routine is finished."""
        if time_s >= self.duration_s:
            return "Finished"
        if not self.parts:
            return ""  # a recorded session played again: its routine's parts are not known
        segments = max(p.segment_index for p in self.parts) + 1
        for part in self.parts:
            if time_s < part.start_s or time_s <= part.end_s:
                head = "" if time_s >= part.start_s else "Next: "
                return head + part_words(part, segments, self._move_in(part))
        return "Finished"

    def _move_in(self, part: TimelinePart) -> str:
        """The part's name: the routine's for its segment, else the first labelled move
        inside it (a clip's own labels), else its clip."""
        if part.move:
            return part.move
        for move in self.moves:
            if part.start_s <= move.start_s <= part.end_s:
                return move.name
        return part.clip


def speed_words(tempo: float) -> str:
    """``tempo`` as a student says it: full, half or three-quarter speed, else a factor."""
    named = {1.0: "full speed", 0.5: "half speed", 0.75: "3/4 speed", 0.25: "1/4 speed"}
    return named.get(round(tempo, 3), f"x{tempo:.2f} speed".replace(".00 ", " "))


def part_words(part: TimelinePart, segments: int, name: str) -> str:
    """One part of the routine in words: "Part 2 of 3: front kick, left leg - other side -
    rep 1 of 3 - half speed"."""
    words = [f"Part {part.segment_index + 1} of {segments}: {name}"]
    if part.mirror:
        words.append("other side")
    if part.repetitions > 1:
        words.append(f"rep {part.repetition + 1} of {part.repetitions}")
    words.append(speed_words(part.tempo))
    return " - ".join(words)


def stretch(clip: MotionClip, start_s: float, end_s: float, tempo: float, fps: float) -> FloatArray:
    """Positions of ``clip`` between ``start_s`` and ``end_s`` played at ``tempo``, at ``fps``.

    Linear interpolation between the clip's frames; NaN (a joint not seen) stays NaN where
    either neighbour is.
    """
    length = end_s - start_s
    count = max(2, round(length / tempo * fps) + 1)
    src_t = start_s + np.arange(count) / fps * tempo
    src_t = np.minimum(src_t, end_s)
    f = np.clip(src_t * clip.fps, 0.0, clip.frame_count - 1)
    lo = np.floor(f).astype(np.int64)
    hi = np.minimum(lo + 1, clip.frame_count - 1)
    w = (f - lo)[:, None, None]
    pos = clip.positions_m.astype(np.float64)
    return np.asarray((1.0 - w) * pos[lo] + w * pos[hi])


def transition(
    a: FloatArray, b: FloatArray, fps: float, seconds: float = TRANSITION_S
) -> FloatArray:
    """Frames strictly between pose ``a`` and pose ``b`` ((25, 3) each), linearly blended."""
    n = max(0, round(seconds * fps) - 1)
    if n == 0:
        return np.empty((0, *a.shape))
    w = (np.arange(1, n + 1) / (n + 1))[:, None, None]
    # A joint unknown at either end is unknown through the blend.
    return np.asarray((1.0 - w) * a + w * b)


def check_segment(segment: Segment, clip: MotionClip, index: int) -> Segment:
    if segment.end_s > clip.duration_s + 1.0 / clip.fps + 1e-6:
        raise TimelineError(
            f"segment {index + 1} (clip {segment.clip!r}) ends at {segment.end_s:.3f} s, but "
            f"the clip lasts {clip.duration_s:.3f} s"
        )
    return segment


def build_timeline(
    routine: Routine,
    clips: Mapping[str, MotionClip] | Callable[[str], MotionClip],
    practice_tempo: float = 1.0,
    fps: float = SCORING_FPS,
) -> Timeline:
    """The routine's expert motion as one clip; ``clips`` gives each named clip.

    ``practice_tempo`` (``PRACTICE_TEMPO_MIN``..``PRACTICE_TEMPO_MAX``) slows the whole
    routine for practice, on top of each segment's own tempo.
    """
    if not PRACTICE_TEMPO_MIN <= practice_tempo <= PRACTICE_TEMPO_MAX:
        raise TimelineError(
            f"practice tempo {practice_tempo:g} is outside {PRACTICE_TEMPO_MIN:g}.."
            f"{PRACTICE_TEMPO_MAX:g}"
        )
    if not routine.segments:
        raise TimelineError(f"routine {routine.id!r} has no segments")
    get = clips if callable(clips) else _lookup(clips)
    pieces: list[FloatArray] = []
    parts: list[TimelinePart] = []
    moves: list[Move] = []
    frames = 0
    for index, segment in enumerate(routine.segments):
        clip = get(segment.clip)
        check_segment(segment, clip, index)
        source = mirror_clip(clip) if segment.mirror else clip
        tempo = segment.tempo * practice_tempo
        one = stretch(source, segment.start_s, segment.end_s, tempo, fps)
        view = view_for(one)
        for rep in range(segment.repetitions):
            if pieces:
                join = transition(pieces[-1][-1], one[0], fps)
                pieces.append(join)
                frames += join.shape[0]
            parts.append(
                TimelinePart(
                    index,
                    rep,
                    segment.clip,
                    frames / fps,
                    (frames + one.shape[0] - 1) / fps,
                    tempo,
                    segment.mirror,
                    segment.repetitions,
                    segment.move,
                    view,
                )
            )
            moves += segment_moves(segment, clip, frames / fps, tempo)
            pieces.append(one)
            frames += one.shape[0]
    positions = np.concatenate(pieces)
    bpm, bpm_source = routine_bpm(routine, get)
    beats = [
        b for p in parts for b in part_beats(p.start_s, p.end_s, beat_interval_s(bpm, p.tempo))
    ]
    music, note = routine.music_path(), ""
    if music is not None and any(p.tempo != 1.0 for p in parts):
        music, note = None, "the music plays at full speed only (this practice is slower)"
    return Timeline(
        routine.id,
        routine.title,
        clip_from_positions(positions, fps),
        tuple(parts),
        practice_tempo,
        tuple(moves),
        bpm,
        bpm_source,
        tuple(beats),
        music,
        routine.music_offset_s,
        note,
    )


def routine_bpm(routine: Routine, get: Callable[[str], MotionClip]) -> tuple[float, str]:
    """The routine's beat at full speed and where it came from: the file's ``bpm``; else
    the median of the beats found in its clips' whole motion; else ``DEFAULT_BPM``."""
    if routine.bpm is not None:
        return routine.bpm, "routine"
    found = []
    for name in dict.fromkeys(s.clip for s in routine.segments):
        clip = get(name)
        bpm = motion_bpm(np.asarray(clip.positions_m, dtype=np.float64), clip.fps)
        if bpm is not None:
            found.append(bpm)
    if found:
        return float(np.median(found)), "motion"
    return DEFAULT_BPM, "default"


def _lookup(clips: Mapping[str, MotionClip]) -> Callable[[str], MotionClip]:
    def get(name: str) -> MotionClip:
        if name not in clips:
            raise TimelineError(f"clip {name!r} is not in the library")
        return clips[name]

    return get
