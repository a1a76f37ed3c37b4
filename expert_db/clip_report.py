"""What a clip holds, for an instructor deciding whether to use it: a report and a preview.

:func:`clip_report` is pure: duration and rate, how often each joint is tracked, inferred
or missing, the median bone lengths with left/right asymmetry, and glitches (a joint moving
faster than a body can, see :data:`DISTAL_SPEED_LIMIT_M_S`). :func:`render_preview` draws
key poses as stick figures from the front and the side into a PNG (matplotlib's Agg
renderer: no display needed).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from capture.atomic import write_atomically
from capture.clip import MotionClip
from capture.skeleton import (
    BONES,
    INFERRED,
    JOINT_COUNT,
    JOINT_NAMES,
    LEFT_JOINTS,
    MIRROR,
    NOT_TRACKED,
    TRACKED,
    bone_lengths,
)
from capture.skeleton import Joint as J

F64 = npt.NDArray[np.float64]

# Speed limits for glitches: faster than a body part moves. The fastest motions in our two
# styles are Taekwondo kicks, whose published peak foot speeds are mostly 10-16 m/s, and
# punches (the fist at 8-13 m/s); frame differences at 30-120 fps only lower those peaks.
# So 15 m/s for hands and feet: the CMU salsa pops (at the takes' true 60 fps: 17 m/s in
# 60_11, 26 in 60_10, 37 in 60_09) are over it, the follow's takes never reach 12. An elite
# kick can come near the limit, so a foot just over it in a kicking clip deserves a look
# rather than a verdict. Elbows and knees move at about half their hand's or foot's speed
# and the trunk and head slower still (an elite sprinter's pelvis reaches 10-12 m/s, never
# in a studio): 10 m/s for every other joint.
DISTAL_SPEED_LIMIT_M_S = 15.0
BODY_SPEED_LIMIT_M_S = 10.0
DISTAL_JOINTS: frozenset[int] = frozenset(
    int(J[f"{part}{side}"])
    for part in ("Wrist", "Hand", "HandTip", "Thumb", "Ankle", "Foot")
    for side in ("Left", "Right")
)
# Over-limit steps of one joint closer together than this are one glitch: a marker that
# pops away and back (CMU 60_09's left foot: 383-394) is one event, not two.
GLITCH_MERGE_S = 0.25
# Bones shorter than this are not compared left to right (a ratio of near zeros says nothing).
MIN_ASYMMETRY_BONE_M = 0.01

# Preview: figure size per pose column (inches) and resolution.
PREVIEW_COLUMN_IN = 2.2
PREVIEW_ROW_IN = 3.0
PREVIEW_DPI = 100
# A frame shows a body when at least this share of the joints is present.
BODY_FRAME_SHARE = 0.5
LEFT_COLOUR = "tab:blue"
RIGHT_COLOUR = "tab:red"
CENTRE_COLOUR = "black"


@dataclass(frozen=True)
class JointCoverage:
    """Shares of the frames in which a joint is tracked, inferred or missing (0..1)."""

    joint: str
    tracked: float
    inferred: float
    missing: float


@dataclass(frozen=True)
class BoneLength:
    """Median length of one bone over the frames where both its joints are present."""

    bone: str  # "Parent->Child"
    median_m: float | None
    frames: int


@dataclass(frozen=True)
class BoneAsymmetry:
    """A left bone against its right counterpart (``difference_m`` = left - right)."""

    left: str
    right: str
    left_m: float
    right_m: float
    difference_m: float
    asymmetry_pct: float  # |left - right| / mean, in percent


@dataclass(frozen=True)
class Glitch:
    """A joint moving faster than ``limit_m_s`` between ``first_frame`` and ``last_frame``."""

    joint: str
    first_frame: int
    last_frame: int
    peak_speed_m_s: float
    peak_frame: int
    limit_m_s: float


@dataclass(frozen=True)
class ClipReport:
    title: str
    source_path: str
    naming: str
    fps: float
    frames: int
    duration_s: float
    body_frames: int
    coverage: tuple[JointCoverage, ...]
    bones: tuple[BoneLength, ...]
    asymmetry: tuple[BoneAsymmetry, ...]
    glitches: tuple[Glitch, ...]
    labels: dict[str, int]  # action name -> frames, where the clip has labels
    warnings: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (no NaN: unknown values are None)."""
        out = asdict(self)
        out["limits_m_s"] = {"distal": DISTAL_SPEED_LIMIT_M_S, "body": BODY_SPEED_LIMIT_M_S}
        ready: dict[str, Any] = _json_ready(out)
        return ready

    def to_text(self) -> str:
        lines = [f"{self.title or '(untitled)'}"]
        if self.source_path:
            lines.append(
                f"  source: {self.source_path}" + (f" ({self.naming})" if self.naming else "")
            )
        lines.append(
            f"  {self.frames} frames at {self.fps:g} fps, {self.duration_s:.2f} s; "
            f"a body in {self.body_frames} frames"
        )
        if self.labels:
            lines.append("  labels: " + ", ".join(f"{k} {v}" for k, v in self.labels.items()))
        lines.append("")
        lines.append("Coverage (share of frames)   tracked  inferred  missing")
        for c in self.coverage:
            lines.append(f"  {c.joint:<26} {c.tracked:7.1%}  {c.inferred:8.1%}  {c.missing:7.1%}")
        lines.append("")
        lines.append("Bone lengths (median, m)")
        for b in self.bones:
            value = "-" if b.median_m is None else f"{b.median_m:.3f}"
            lines.append(f"  {b.bone:<30} {value:>6}")
        if self.asymmetry:
            lines.append("")
            lines.append("Left/right asymmetry          left    right    diff")
            for a in self.asymmetry:
                lines.append(
                    f"  {a.left:<26} {a.left_m:7.3f}  {a.right_m:7.3f}  "
                    f"{a.difference_m:+.3f} m ({a.asymmetry_pct:.1f}%)"
                )
        lines.append("")
        lines.append(
            f"Glitches (faster than {DISTAL_SPEED_LIMIT_M_S:g} m/s for hands and feet, "
            f"{BODY_SPEED_LIMIT_M_S:g} m/s for other joints): {len(self.glitches) or 'none'}"
        )
        for g in self.glitches:
            t0, t1 = g.first_frame / self.fps, g.last_frame / self.fps
            lines.append(
                f"  {g.joint:<14} frames {g.first_frame}-{g.last_frame} "
                f"({t0:.2f}-{t1:.2f} s), peak {g.peak_speed_m_s:.1f} m/s at frame {g.peak_frame}"
            )
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines) + "\n"


def _json_ready(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return _json_ready(value.item())
    return value


# ----------------------------------------------------------------------------- report


def joint_speeds(clip: MotionClip) -> F64:
    """``(T-1, 25)`` speed of each joint from frame t to t+1 (m/s), NaN where either is missing."""
    pos = clip.positions_m.astype(np.float64)
    if clip.frame_count < 2:
        return np.zeros((0, JOINT_COUNT))
    return np.asarray(np.linalg.norm(np.diff(pos, axis=0), axis=-1) * clip.fps)


def speed_limit(joint: int) -> float:
    return DISTAL_SPEED_LIMIT_M_S if joint in DISTAL_JOINTS else BODY_SPEED_LIMIT_M_S


def find_glitches(clip: MotionClip) -> tuple[Glitch, ...]:
    """Runs of a joint moving faster than its limit, merged across short gaps.

    A step ``t`` is the motion from frame ``t`` to ``t + 1``; a glitch spans the frames of
    its first to its last over-limit step (``first_frame`` = first step, ``last_frame`` =
    last step + 1). Sorted by first frame, then joint order.
    """
    speeds = joint_speeds(clip)
    merge_steps = max(1, round(GLITCH_MERGE_S * clip.fps))
    out: list[Glitch] = []
    for j in range(JOINT_COUNT):
        limit = speed_limit(j)
        v = speeds[:, j]
        over = np.flatnonzero(np.nan_to_num(v, nan=0.0) > limit)
        if over.size == 0:
            continue
        breaks = np.flatnonzero(np.diff(over) > merge_steps)
        starts = np.concatenate([[0], breaks + 1])
        ends = np.concatenate([breaks, [over.size - 1]])
        for s, e in zip(starts, ends, strict=True):
            steps = over[s : e + 1]
            peak = int(steps[np.argmax(v[steps])])
            out.append(
                Glitch(
                    joint=JOINT_NAMES[j],
                    first_frame=int(steps[0]),
                    last_frame=int(steps[-1]) + 1,
                    peak_speed_m_s=float(v[peak]),
                    peak_frame=peak,
                    limit_m_s=limit,
                )
            )
    out.sort(key=lambda g: (g.first_frame, JOINT_NAMES.index(g.joint)))
    return tuple(out)


def _bone_name(parent: int, child: int) -> str:
    return f"{JOINT_NAMES[parent]}->{JOINT_NAMES[child]}"


def clip_report(clip: MotionClip) -> ClipReport:
    """Everything :class:`ClipReport` holds, computed from the clip alone."""
    t_count = clip.frame_count
    states = clip.tracking
    present = np.isfinite(clip.positions_m).all(axis=-1)
    denom = max(t_count, 1)
    coverage = tuple(
        JointCoverage(
            joint=JOINT_NAMES[j],
            tracked=float(np.sum(states[:, j] == TRACKED)) / denom,
            inferred=float(np.sum(states[:, j] == INFERRED)) / denom,
            missing=float(np.sum(states[:, j] == NOT_TRACKED)) / denom,
        )
        for j in range(JOINT_COUNT)
    )
    lengths = bone_lengths(clip.positions_m.astype(np.float64))
    medians: dict[tuple[int, int], float | None] = {}
    bones = []
    for i, (p, c) in enumerate(BONES):
        col = lengths[:, i]
        col = col[np.isfinite(col)]
        median = float(np.median(col)) if col.size else None
        medians[(p, c)] = median
        bones.append(BoneLength(bone=_bone_name(p, c), median_m=median, frames=int(col.size)))
    asymmetry = []
    for p, c in BONES:
        if c not in LEFT_JOINTS:
            continue
        mirror = (MIRROR[p], MIRROR[c])
        left, right = medians[(p, c)], medians.get(mirror)
        if left is None or right is None or min(left, right) < MIN_ASYMMETRY_BONE_M:
            continue
        mean = 0.5 * (left + right)
        asymmetry.append(
            BoneAsymmetry(
                left=_bone_name(p, c),
                right=_bone_name(*mirror),
                left_m=left,
                right_m=right,
                difference_m=left - right,
                asymmetry_pct=100.0 * abs(left - right) / mean,
            )
        )
    labels: dict[str, int] = {}
    if clip.metadata.labels is not None:
        ids, counts = np.unique(np.asarray(clip.metadata.labels), return_counts=True)
        for label, count in zip(ids, counts, strict=True):
            name = clip.metadata.label_names.get(int(label), f"label {int(label)}")
            labels[name] = int(count)
    body = present.mean(axis=1) >= BODY_FRAME_SHARE if t_count else np.zeros(0, dtype=bool)
    return ClipReport(
        title=clip.metadata.title,
        source_path=clip.metadata.source_path,
        naming=clip.metadata.skeleton_naming,
        fps=float(clip.fps),
        frames=t_count,
        duration_s=float(clip.duration_s),
        body_frames=int(body.sum()),
        coverage=coverage,
        bones=tuple(bones),
        asymmetry=tuple(asymmetry),
        glitches=find_glitches(clip),
        labels=labels,
        warnings=tuple(clip.metadata.warnings),
    )


# ----------------------------------------------------------------------------- preview


def key_frames(clip: MotionClip, n_poses: int) -> list[int]:
    """``n_poses`` frames showing the motion: the clip's body frames cut into that many
    stretches, from each the pose farthest from the clip's median pose (about SpineBase).

    Frames inside a glitch (:func:`find_glitches`) are passed over where a stretch has
    others: the farthest pose would otherwise be the fault rather than the motion.
    """
    if n_poses < 1:
        raise ValueError(f"n_poses must be at least 1, got {n_poses}")
    pos = clip.positions_m.astype(np.float64)
    present: npt.NDArray[np.bool_] = np.asarray(np.isfinite(pos).all(axis=-1))
    body = np.flatnonzero((present.mean(axis=1) >= BODY_FRAME_SHARE) & present[:, J.SpineBase])
    if body.size == 0:
        return []
    rel = pos[body] - pos[body, J.SpineBase][:, None, :]
    seen = present[body].any(axis=0)  # joints the clip has at all
    rel = rel[:, seen]
    median = np.nanmedian(rel, axis=0)
    score = np.nanmean(np.linalg.norm(rel - median, axis=-1), axis=1)
    faulty = np.zeros(clip.frame_count, dtype=bool)
    for g in find_glitches(clip):
        faulty[g.first_frame : g.last_frame + 1] = True
    # Glitch frames rank below every clean one, keeping their order among themselves.
    score = np.where(faulty[body], score - (np.nanmax(score) + 1.0), score)
    chunks = np.array_split(np.arange(body.size), min(n_poses, body.size))
    return [int(body[chunk[np.argmax(score[chunk])]]) for chunk in chunks if chunk.size]


def render_preview(
    clip: MotionClip, path: str | Path, n_poses: int = 6, *, overwrite: bool = False
) -> Path:
    """Draw ``n_poses`` key poses from the front (top row) and the side (bottom row) as a PNG.

    The clip is first standardized (floor at 0, facing +z at its start) when it can be;
    each pose is centred on its SpineBase. The front view looks at the performer (their
    left on the right), the side view from their right (forward to the right). Refuses an
    existing ``path`` unless ``overwrite``; written through a temporary file.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from capture.placement import PlacementError, standardize

    target = Path(path)
    if target.exists() and not overwrite:
        raise FileExistsError(f"{target}: exists; pass overwrite (--force) to replace it")
    try:
        shown = standardize(clip)
    except PlacementError:
        shown = clip
    frames = key_frames(shown, n_poses)
    pos = shown.positions_m.astype(np.float64)
    columns = max(1, len(frames))
    fig = Figure(figsize=(PREVIEW_COLUMN_IN * columns, 2 * PREVIEW_ROW_IN), dpi=PREVIEW_DPI)
    FigureCanvasAgg(fig)
    title = clip.metadata.title or Path(clip.metadata.source_path).stem or "clip"
    fig.suptitle(f"{title}: {clip.frame_count} frames, {clip.fps:g} fps")
    if not frames:
        ax = fig.add_subplot(1, 1, 1)
        ax.text(0.5, 0.5, "no frame shows a body", ha="center", va="center")
        ax.set_axis_off()
    else:
        poses = [
            pos[f] - np.array([pos[f, J.SpineBase, 0], 0.0, pos[f, J.SpineBase, 2]]) for f in frames
        ]
        stacked = np.stack(poses)
        half = float(np.nanmax(np.abs(stacked[..., [0, 2]]))) * 1.1 + 0.05
        low = min(0.0, float(np.nanmin(stacked[..., 1]))) - 0.05
        high = float(np.nanmax(stacked[..., 1])) + 0.1
        for col, (frame, pose) in enumerate(zip(frames, poses, strict=True)):
            for row, (axis, label) in enumerate(((0, "front"), (2, "side"))):
                ax = fig.add_subplot(2, columns, row * columns + col + 1)
                _draw_pose(ax, pose, axis)
                ax.set_xlim(-half, half)
                ax.set_ylim(low, high)
                ax.set_aspect("equal")
                ax.axhline(0.0, color="0.7", linewidth=0.8)
                ax.set_xticks([])
                ax.set_yticks([])
                if row == 0:
                    ax.set_title(f"frame {frame}\n{frame / clip.fps:.2f} s", fontsize=9)
                if col == 0:
                    ax.set_ylabel(label)
    fig.tight_layout()
    write_atomically(target, lambda fh: fig.savefig(fh, format="png"), overwrite=overwrite)
    return target


def _draw_pose(ax: Any, pose: F64, horizontal_axis: int) -> None:
    for parent, child in BONES:
        a, b = pose[parent], pose[child]
        if not (np.isfinite(a).all() and np.isfinite(b).all()):
            continue
        name = JOINT_NAMES[child]
        colour = (
            LEFT_COLOUR
            if name.endswith("Left")
            else RIGHT_COLOUR
            if name.endswith("Right")
            else CENTRE_COLOUR
        )
        ax.plot([a[horizontal_axis], b[horizontal_axis]], [a[1], b[1]], color=colour, linewidth=1.5)
    seen = np.isfinite(pose).all(axis=1)
    ax.plot(pose[seen, horizontal_axis], pose[seen, 1], "o", color="0.3", markersize=2)
