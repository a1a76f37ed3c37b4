"""What each screen draws: read-only snapshots of the pipeline, one frozen dataclass a screen.

The session engine builds a snapshot per frame and hands it to ``Window.draw``; the UI never
reaches back into the pipeline. No pygame here: the engine imports this module.

Joint arrays are ``(25, 3)`` float64 in world metres (x left/right, y up, z toward the front
sensor; ``docs/conventions.md``), in ``capture.skeleton.Joint`` order, NaN where missing.
Each one is copied into a read-only array when the snapshot is made, so a snapshot cannot
change under the screen that draws it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import Enum

import numpy as np
import numpy.typing as npt

from capture.skeleton import JOINT_COUNT, SCORING_SEGMENTS
from trainer.score_levels import FAIR, GOOD, LevelKey, level_of

Joints = npt.NDArray[np.float64]
Level = LevelKey

# The five scoring limbs, in scoring.features.FEATURE_NAMES order (same source).
LIMBS: tuple[str, ...] = tuple(name for name, _, _ in SCORING_SEGMENTS)
LIMB_LABELS: dict[str, str] = {
    "left_arm": "Left arm",
    "right_arm": "Right arm",
    "left_leg": "Left leg",
    "right_leg": "Right leg",
    "torso": "Torso",
}

# The levels are the one scale's (trainer/score_levels.py).
GOOD_PCT = GOOD.min_pct
FAIR_PCT = FAIR.min_pct


def limb_level(pct: float | None) -> Level:
    """The feedback level of a score (NaN or None: nothing to compare)."""
    return level_of(pct).key


class Command(Enum):
    """What the student asked for, whichever key or window event it came from."""

    PAUSE = "pause"
    MIRROR = "mirror"
    SLOW = "slow"
    RESTART = "restart"
    QUIT = "quit"
    UP = "up"
    DOWN = "down"
    CONFIRM = "confirm"
    MUTE = "mute"
    VIEW = "view"


@dataclass(frozen=True)
class Cue:
    """A sound the session asks for (``trainer.ui.sound`` plays it): a click of the beat
    (``accent`` on the first of a bar), or the music started at ``position_s`` of its
    file, paused, resumed or stopped."""

    kind: str  # "click" | "music_start" | "music_pause" | "music_resume" | "music_stop"
    accent: bool = False
    position_s: float = 0.0
    path: str = ""  # music_start: the audio file


def _frozen_joints(owner: object, name: str, value: object) -> Joints | None:
    """A read-only float64 ``(25, 3)`` copy of ``value`` (None stays None)."""
    if value is None:
        return None
    arr = np.array(value, dtype=np.float64)
    if arr.shape != (JOINT_COUNT, 3):
        raise ValueError(
            f"{type(owner).__name__}.{name}: expected joints of shape ({JOINT_COUNT}, 3), "
            f"got {arr.shape}"
        )
    arr.flags.writeable = False
    return arr


class _FreezesJoints:
    """Copies every field whose name ends in ``joints`` into a read-only array.

    Snapshots holding arrays are ``eq=False``: an array has no single truth value, so
    identity is the only comparison that cannot raise.
    """

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            if f.name.endswith("joints"):
                value = getattr(self, f.name)
                object.__setattr__(self, f.name, _frozen_joints(self, f.name, value))


@dataclass(frozen=True)
class MenuSnapshot:
    title: str
    items: tuple[str, ...]
    selected: int
    student: str
    message: str = ""  # a line under the list (e.g. why a routine cannot start)


@dataclass(frozen=True)
class SensorStatus:
    sensor_id: str
    ok: bool
    detail: str


@dataclass(frozen=True)
class CalibrationSnapshot:
    verdict: str
    ok: bool
    sensors: tuple[SensorStatus, ...]
    message: str
    progress: float | None = None  # 0..1 while calibrating


@dataclass(frozen=True, eq=False)
class TPoseSnapshot(_FreezesJoints):
    student_joints: Joints | None
    progress: float  # 0..1 of the hold
    seconds_left: float
    message: str
    bone_lengths_m: dict[str, float] | None = None
    # Whether the front sensor has seen the whole body long enough for the measurement
    # (None: not known, as in a preview).
    accepted: bool | None = None


@dataclass(frozen=True, eq=False)
class CountdownSnapshot(_FreezesJoints):
    routine_title: str
    seconds_left: int
    expert_joints: Joints | None = None  # the expert's start pose
    student_joints: Joints | None = None  # the student now, to match it against
    count: int = 0  # the count-in's number just heard (1..4; 0 before the first)
    bpm: float = math.nan  # the first part's beat, as the count-in plays it
    paused: bool = False


@dataclass(frozen=True, eq=False)
class PracticeSnapshot(_FreezesJoints):
    """One live frame. ``expert_joints`` is the clip as recorded; with ``mirror`` on the
    screen draws it reflected, so that copying the picture is performing the mirror image.
    ``limb_pct`` keys are ``LIMBS`` (the student's own limbs), NaN where unknown."""

    routine_title: str
    time_s: float
    duration_s: float
    expert_joints: Joints | None
    student_joints: Joints | None
    limb_pct: dict[str, float]
    similarity_pct: float  # live meter, NaN before known
    lag_ms: float  # positive: the student is late
    paused: bool
    mirror: bool
    tempo: float  # 1.0 full speed, 0.75 slow practice
    missing_sensors: tuple[str, ...] = ()
    layout: str = "beside"  # or "overlay"
    last_move: MoveResult | None = None  # the verdict of the move that just ended
    # What is being practised now, in words ("Part 2 of 3: ... - rep 1 of 3 - half speed").
    context: str = ""
    finished: bool = False  # the routine's motion has ended (the clock stops at its end)
    # What comes next: the expert's key pose of the coming move (or of the motion a little
    # ahead), its name where the routine has moves, and how soon it starts (s).
    next_joints: Joints | None = None
    next_name: str = ""
    next_in_s: float = math.nan
    beat: int = 0  # the beat within its bar now (1..4; 0 before the first)
    bpm: float = math.nan  # the beat as played now (the part's tempo and slow practice in)
    muted: bool = False
    # The view of the skeletons: "front", or "side" for moves toward or away from the screen.
    view: str = "front"
    # What paused the session ("key" or "gesture"), and how far a raised hand has got
    # toward pausing or resuming (0..1; 0 when no hand is up).
    paused_by: str = ""
    gesture_progress: float = 0.0


@dataclass(frozen=True)
class MoveResult:
    """One move's verdict as the screens show it (``trainer.session.moves.MoveVerdict``)."""

    name: str
    start_s: float
    end_s: float
    overall_pct: float
    weakest_limb: str | None


@dataclass(frozen=True, eq=False)
class MomentView(_FreezesJoints):
    start_s: float
    end_s: float
    limb: str  # the weakest limb of the stretch
    similarity_pct: float
    expert_joints: Joints | None
    student_joints: Joints | None
    # Per-limb similarity of the stretch, when known: colours the small render by level;
    # without it only the weakest limb is marked (in the warning colour).
    limb_pct: dict[str, float] | None = None
    name: str = ""  # the move's name, where the card shows a move rather than a stretch


@dataclass(frozen=True)
class ResultsSnapshot:
    routine_title: str
    complete: bool
    overall_pct: float
    per_limb_pct: dict[str, float]
    lag_ms: float  # positive: the student was late
    timing_score_pct: float
    worst: tuple[MomentView, ...]
    earlier_pct: tuple[float, ...]  # the student's earlier sessions of this routine, oldest first
    previous_best_pct: float | None
    moves: tuple[MoveResult, ...] = ()  # each move's verdict, where the routine has moves


@dataclass(frozen=True)
class ProgressSnapshot:
    student: str
    routine_title: str
    days: tuple[tuple[str, float], ...]  # (ISO date, best %), oldest first


Snapshot = (
    MenuSnapshot
    | CalibrationSnapshot
    | TPoseSnapshot
    | CountdownSnapshot
    | PracticeSnapshot
    | ResultsSnapshot
    | ProgressSnapshot
)

# The screen name of each snapshot type (key help, dispatch, file names of saved frames).
SCREEN_NAMES: dict[type, str] = {
    MenuSnapshot: "menu",
    CalibrationSnapshot: "calibration",
    TPoseSnapshot: "tpose",
    CountdownSnapshot: "countdown",
    PracticeSnapshot: "practice",
    ResultsSnapshot: "results",
    ProgressSnapshot: "progress",
}


def screen_name(snapshot: Snapshot) -> str:
    """``"menu"``, ``"practice"``, ... for a snapshot."""
    try:
        return SCREEN_NAMES[type(snapshot)]
    except KeyError:
        raise TypeError(f"not a UI snapshot: {type(snapshot).__name__}") from None
