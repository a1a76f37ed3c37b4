"""A session as the progress store keeps it, and where its files go in the data folder."""

from __future__ import annotations

import re
from datetime import datetime
from pathlib import Path

import numpy as np

from expert_db.private_paths import make_private_folder
from scoring.features import FEATURE_NAMES
from scoring.scorers import scorer_named
from trainer.errors import UserError
from trainer.progress.store import MoveRecord, SessionEntry, WorstMomentRecord
from trainer.session.engine import SessionOutcome, SessionPlan

# Session recordings: <data folder>/sessions/<student slug>/<start>-<routine slug>.mcap
SESSIONS_FOLDER = "sessions"


def name_slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:40] or "student"


def joints_list(joints: np.ndarray | None) -> list[list[float]]:
    if joints is None:
        return [[float("nan")] * 3 for _ in range(25)]
    return [[float(v) for v in row] for row in np.asarray(joints, dtype=np.float64)]


def session_entry(
    student: str,
    plan: SessionPlan,
    outcome: SessionOutcome,
    mirror: bool,
    recording: Path | None,
) -> SessionEntry:
    score = outcome.score
    per_limb: dict[str, float | None] = dict.fromkeys(FEATURE_NAMES)
    if score is not None:
        per_limb = {
            k: (float(v) if np.isfinite(v) else None) for k, v in score.per_limb_pct.items()
        }
    return SessionEntry(
        student=student,
        routine_id=plan.timeline.routine_id,
        routine_title=plan.timeline.title,
        started_at=outcome.started_at,
        ended_at=outcome.ended_at,
        complete=outcome.complete,
        overall_pct=None if score is None else float(score.overall_pct),
        per_limb_pct=per_limb,
        lag_ms=None if score is None else float(score.lag_ms),
        timing_score_pct=None if score is None else float(score.timing_score_pct),
        tempo_ratio=None if score is None else float(score.tempo_ratio),
        mirror=mirror,
        practice_tempo=plan.timeline.practice_tempo,
        scorer=scorer_named(plan.method).label,
        moves=tuple(
            MoveRecord(
                v.name,
                v.start_s,
                v.end_s,
                v.overall_pct if np.isfinite(v.overall_pct) else None,
                {k: (p if np.isfinite(p) else None) for k, p in v.per_limb_pct.items()},
                v.weakest_limb,
            )
            for v in outcome.moves
        ),
        recording=None if recording is None else str(recording),
        worst_moments=tuple(
            WorstMomentRecord(
                m.start_s,
                m.end_s,
                m.limb,
                m.similarity_pct,
                joints_list(m.expert_joints),
                joints_list(m.student_joints),
            )
            for m in outcome.worst
        ),
        timeline=outcome.timeline_pct,
    )


def session_path(data_dir: Path, student: str, routine_id: str, when: datetime) -> Path:
    """A new, unused file name for a session recording."""
    # Recordings hold a student's motion: the data and sessions folders the program makes
    # are owner-only, like the progress store.
    folder = data_dir / SESSIONS_FOLDER / name_slug(student)
    try:
        make_private_folder(data_dir)
        make_private_folder(data_dir / SESSIONS_FOLDER)
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{folder}: cannot create the sessions folder ({exc})") from exc
    base = f"{when.strftime('%Y%m%d-%H%M%S')}-{name_slug(routine_id)}"
    path = folder / f"{base}.mcap"
    n = 2
    while path.exists() or path.with_name(path.name + ".partial").exists():
        path = folder / f"{base}-{n}.mcap"
        n += 1
    return path
