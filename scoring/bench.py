"""The scoring benchmark: each scorer's whole session and one live update, side by side.

``dojo bench scoring`` (``trainer.commands.score``) prints these figures and keeps them in
BENCHMARKS.md.
"""

from __future__ import annotations

import time

import numpy as np

from capture.clip import MotionClip, clip_from_positions
from capture.poses import t_pose_joints
from capture.skeleton import Joint as J
from scoring.features import SCORING_FPS, at_scoring_rate
from scoring.scorers import SCORERS, Scorer

# The benchmark's session: three minutes at the scoring rate.
BENCH_FRAMES = 5400
# Updates timed for the live figure (a median over this many is steady to a microsecond).
BENCH_LIVE_UPDATES = 1000
# The synthetic performer's moves: arms and legs swinging at these rates (Hz), each its
# own, so no two limbs move alike and no shift of a whole period matches by accident.
_SWING_HZ = (0.43, 0.61, 0.29, 0.37)
_SWING_RAD = 0.8  # about 45 degrees either way: a large, easily told-apart movement
_BENCH_STUDENT_LAG_S = 0.2
_BENCH_NOISE_M = 0.01


def _swinging_clip(frames: int, fps: float) -> MotionClip:
    """A T-pose whose arms and legs swing in their own rhythm, ``frames`` long.

    The arms rise and fall in the frontal plane (about z), the legs swing forward and
    back (about x).
    """
    base = t_pose_joints().astype(np.float64)
    t = np.arange(frames) / fps
    pos = np.repeat(base[None], frames, axis=0)
    limbs = (
        (J.ShoulderLeft, (J.ElbowLeft, J.WristLeft, J.HandLeft, J.HandTipLeft, J.ThumbLeft), 2),
        (
            J.ShoulderRight,
            (J.ElbowRight, J.WristRight, J.HandRight, J.HandTipRight, J.ThumbRight),
            2,
        ),
        (J.HipLeft, (J.KneeLeft, J.AnkleLeft, J.FootLeft), 0),
        (J.HipRight, (J.KneeRight, J.AnkleRight, J.FootRight), 0),
    )
    for (root, joints, axis), hz in zip(limbs, _SWING_HZ, strict=True):
        angle = _SWING_RAD * np.sin(2 * np.pi * hz * t)
        c, s = np.cos(angle), np.sin(angle)
        # The two coordinates that turn about ``axis``: (x, y) about z, (y, z) about x.
        a, b = (0, 1) if axis == 2 else (1, 2)
        for j in joints:
            rel = base[j] - base[root]
            pos[:, j, a] = base[root, a] + c * rel[a] - s * rel[b]
            pos[:, j, b] = base[root, b] + s * rel[a] + c * rel[b]
    return clip_from_positions(pos, fps)


def time_scoring(
    scorer: Scorer, repeats: int = 5, clip: MotionClip | None = None
) -> dict[str, float]:
    """Speed figures of one scorer: its session form on 5,400-frame clips and one update of
    its live form.

    The expert is ``clip`` tiled (repeated end to end) to ``BENCH_FRAMES`` at
    ``SCORING_FPS``, or a synthetic swinging performer; the student is the same motion
    200 ms late with 1 cm of seeded noise on every joint. Returns the median and best
    session time (ms) over ``repeats`` runs and the median and 99th-percentile live update
    time (us) over ``BENCH_LIVE_UPDATES`` updates.
    """
    rng = np.random.default_rng(0)
    if clip is None:
        expert = _swinging_clip(BENCH_FRAMES, SCORING_FPS)
    else:
        base = at_scoring_rate(clip)
        reps = -(-BENCH_FRAMES // base.frame_count)
        tiled = np.concatenate([base.positions_m] * reps)[:BENCH_FRAMES]
        expert = clip_from_positions(tiled, SCORING_FPS)
    lag = round(_BENCH_STUDENT_LAG_S * SCORING_FPS)
    late = np.concatenate([np.repeat(expert.positions_m[:1], lag, axis=0), expert.positions_m])
    late = late[:BENCH_FRAMES] + rng.normal(0.0, _BENCH_NOISE_M, late[:BENCH_FRAMES].shape)
    student = clip_from_positions(late, SCORING_FPS)

    scorer.score(expert, student, False)  # warm caches and the C extension once
    session_ms = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        scorer.score(expert, student, False)
        session_ms.append(1000.0 * (time.perf_counter() - t0))

    live = scorer.live(expert, 2.0, False)
    frames = student.positions_m.astype(np.float64)
    update_us = []
    for k in range(BENCH_LIVE_UPDATES):
        joints = frames[k % frames.shape[0]]
        t0 = time.perf_counter()
        live.update(joints, k / SCORING_FPS)
        update_us.append(1e6 * (time.perf_counter() - t0))
    return {
        "session_frames": float(BENCH_FRAMES),
        "score_session_median_ms": float(np.median(session_ms)),
        "score_session_best_ms": float(np.min(session_ms)),
        "live_update_median_us": float(np.median(update_us)),
        "live_update_p99_us": float(np.percentile(update_us, 99)),
    }


def time_scorers(repeats: int = 5, clip: MotionClip | None = None) -> dict[str, dict[str, float]]:
    """:func:`time_scoring` for every scorer, in one run (so their figures compare)."""
    return {name: time_scoring(scorer, repeats, clip) for name, scorer in SCORERS.items()}
