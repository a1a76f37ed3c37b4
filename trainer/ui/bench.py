"""How long a practice frame takes to draw (for ``dojo bench live``; no timing in tests)."""

from __future__ import annotations

import math
import time

import numpy as np

from capture.poses import standing_pose, t_pose_joints
from capture.skeleton import Joint as J
from trainer.ui.snapshots import LIMBS, PracticeSnapshot
from trainer.ui.window import Window

DURATION_S = 60.0


def sample_practice(i: int, fps: float = 30.0, layout: str = "beside") -> PracticeSnapshot:
    """Frame ``i`` of a made-up practice: arms sweeping, scores and clock changing.

    Real body proportions (``capture.poses``); what changes from frame to frame (joint
    positions, numbers, the clock) changes as in a session, so text caching and line
    drawing cost what they cost live.
    """
    t = i / fps
    blend = 0.5 + 0.5 * math.sin(2 * math.pi * t / 2.0)
    expert = (1 - blend) * standing_pose() + blend * t_pose_joints()
    student = expert.copy()
    student[[J.ElbowLeft, J.WristLeft, J.HandLeft], 1] -= 0.25 * blend  # a lagging left arm
    student[:, 0] += 0.3  # standing off centre
    phase = np.arange(len(LIMBS))
    pct = 80.0 + 15.0 * np.sin(t + phase)
    return PracticeSnapshot(
        routine_title="Taegeuk Il Jang",
        time_s=t % DURATION_S,
        duration_s=DURATION_S,
        expert_joints=expert,
        student_joints=student,
        limb_pct={limb: float(p) for limb, p in zip(LIMBS, pct, strict=True)},
        similarity_pct=float(pct.mean()),
        lag_ms=240.0 + 30.0 * math.sin(t),
        paused=False,
        mirror=False,
        tempo=0.75,
        missing_sensors=("left-2",) if (i // 60) % 2 else (),
        layout=layout,
    )


def time_practice_draw(
    n: int, size: tuple[int, int] = (1280, 720), layout: str = "beside"
) -> list[float]:
    """Seconds taken by each of ``n`` practice frames drawn in a headless window.

    The snapshots are built beforehand, so only drawing is timed.
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    snapshots = [sample_practice(i, layout=layout) for i in range(n)]
    out = []
    window = Window(size, headless=True)
    try:
        for snap in snapshots:
            start = time.perf_counter()
            window.draw(snap)
            out.append(time.perf_counter() - start)
    finally:
        window.close()
    return out
