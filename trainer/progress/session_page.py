"""The session report: one page a student can keep (``dojo report SESSION``).

The routine and the day, the overall similarity, each limb (bars coloured by level, the
level also in words), the timing offset and score, the similarity through the session,
the worst moments with the expert's and the student's skeletons side by side, and how the
session compares with the student's earlier sessions of the routine (the report is made
as of the session: later sessions are not shown, so a report made again later reads the
same).
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from pathlib import Path

from trainer.progress import charts
from trainer.progress.files import report_folder, write_page
from trainer.progress.html import (
    change_text,
    esc,
    figure,
    lag_text,
    limb_label,
    limb_order,
    note,
    page,
    pct_html,
    pct_text,
    table,
    when_text,
)
from trainer.progress.stats import best_of, scored
from trainer.progress.store import ProgressStore, SessionEntry, best_by_day
from trainer.score_levels import shown_pct


def _finite(value: float | None) -> bool:
    return value is not None and math.isfinite(value)


def _heading(entry: SessionEntry) -> list[str]:
    title = entry.routine_title or entry.routine_id
    minutes, seconds = divmod(round(entry.duration_s), 60)
    details = [
        f"{esc(entry.student)}",
        esc(when_text(entry.started_at)),
        f"{minutes} min {seconds:02d} s",
    ]
    if entry.mirror:
        details.append("mirrored")
    if not math.isclose(entry.practice_tempo, 1.0):
        details.append(f"practice tempo {entry.practice_tempo:.2f}x")
    parts = [
        f"<h1>{esc(title)}</h1>",
        f'<p class="sub">{" &middot; ".join(details)}</p>',
    ]
    if not entry.complete:
        parts.append(
            '<p><span class="badge work">stopped early</span> The session ended before the '
            "routine did; the scores cover the part that was done, and it does not count "
            "toward the best of the day.</p>"
        )
    parts.append(f'<p class="big">{pct_html(entry.overall_pct)}</p>')
    parts.append("<p>overall score against the expert</p>")
    return parts


def _limbs(entry: SessionEntry, folder: Path) -> list[str]:
    parts = ["<h2>Each limb</h2>"]
    per_limb = {limb: entry.per_limb_pct.get(limb) for limb in limb_order()}
    if not any(_finite(v) for v in per_limb.values()):
        return [*parts, note("No limb could be scored in this session.")]
    rows = [[esc(limb_label(k)), pct_html(v)] for k, v in per_limb.items()]
    parts.append(table(["limb", "score"], rows))
    charts.limb_bars(folder / "limbs.png", per_limb)
    alt = "; ".join(f"{limb_label(k)} {pct_text(v)}" for k, v in per_limb.items())
    parts.append(figure("limbs.png", f"score per limb: {alt}"))
    return parts


def _timing(entry: SessionEntry) -> list[str]:
    rows = [
        ["timing offset", esc(lag_text(entry.lag_ms))],
        ["timing score", pct_html(entry.timing_score_pct)],
        [
            "tempo",
            "not measured"
            if not _finite(entry.tempo_ratio)
            else esc(f"{entry.tempo_ratio:.2f} x the expert's speed"),
        ],
    ]
    return ["<h2>Timing</h2>", table(["", ""], rows)]


def _timeline(entry: SessionEntry, folder: Path) -> list[str]:
    parts = ["<h2>Through the session</h2>"]
    points = [(t, p) for t, p in entry.timeline if math.isfinite(p)]
    if not points:
        return [*parts, note("No score was recorded during this session.")]
    spans = [(m.start_s, m.end_s) for m in entry.worst_moments]
    charts.timeline(folder / "timeline.png", points, spans)
    low = min(points, key=lambda tp: tp[1])
    alt = (
        f"score through the session: {len(points)} points, lowest "
        f"{shown_pct(low[1])} at {low[0]:.0f} s"
    )
    parts.append(figure("timeline.png", alt))
    if len(points) == 1:
        parts.append(note("Only one point was recorded: there is no curve to show."))
    return parts


def _moments(entry: SessionEntry, folder: Path) -> list[str]:
    parts = ["<h2>Worst moments</h2>"]
    if not entry.worst_moments:
        return [*parts, note("No worst moments were found (the session was too short).")]
    parts.append(
        "<p>Where you matched the expert least, in the expert's time. The limb that matched "
        "least is drawn highlighted: the expert on the left, you on the right, both as you "
        "see yourself in a mirror (your left side on the left of the picture), as the "
        "training window shows them.</p>"
    )
    parts.append('<div class="moments">')
    for i, m in enumerate(entry.worst_moments, start=1):
        name = f"moment-{i}.png"
        charts.skeleton_pair(
            folder / name, m.expert_joints, m.student_joints, m.limb, mirror=entry.mirror
        )
        text = (
            f"{i}. {m.start_s:.1f} to {m.end_s:.1f} s: {pct_text(m.similarity_pct)}, "
            f"weakest limb {limb_label(m.limb)}"
        )
        alt = f"the expert and you at {m.start_s:.1f} s, {limb_label(m.limb)} in red"
        parts.append(figure(name, alt, text))
    parts.append("</div>")
    return parts


def _history(store: ProgressStore, entry: SessionEntry, folder: Path) -> list[str]:
    parts = ["<h2>Compared with your earlier sessions</h2>"]
    earlier = [
        e
        for e in store.sessions(
            entry.student, entry.routine_id, until=entry.started_at, scorer=entry.scorer
        )
        if e.session_id != entry.session_id
    ]
    done = [e for e in earlier if scored(e)]
    if not earlier:
        return [*parts, note("This is your first session of this routine.")]
    if not done:
        count = len(earlier)
        return [
            *parts,
            note(
                f"Your {count} earlier session{'s' if count > 1 else ''} of this routine "
                "ended early, so there is no earlier score to compare with."
            ),
        ]
    best = best_of(done)
    last = done[-1]
    assert best is not None and best.overall_pct is not None and last.overall_pct is not None
    days = best_by_day(done)
    now = entry.overall_pct if _finite(entry.overall_pct) else None
    rows = [
        ["earlier sessions", f"{len(earlier)} ({len(done)} complete, on {len(days)} days)"],
        [
            "your best before",
            f"{pct_html(best.overall_pct)} on {esc(best.started_at.date().isoformat())}",
        ],
        [
            "your last before",
            f"{pct_html(last.overall_pct)} on {esc(last.started_at.date().isoformat())}",
        ],
        ["this session", pct_html(now)],
        [
            "against your best",
            esc(change_text(None if now is None else now - best.overall_pct)),
        ],
    ]
    parts.append(table(["", ""], rows))
    points = [(b.day, b.best.overall_pct) for b in days if b.best.overall_pct is not None]
    current = None if now is None else (entry.started_at.astimezone(UTC).date(), now)
    charts.routine_history(folder / "history.png", points, current)
    parts.append(
        figure(
            "history.png",
            f"this routine day by day: {len(points)} earlier days, best "
            f"{pct_text(best.overall_pct)}; this session {pct_text(now)}",
        )
    )
    if len(points) == 1:
        parts.append(note("One earlier day so far: not yet a trend."))
    return parts


def _moves(entry: SessionEntry) -> list[str]:
    """Each move's verdict, where the routine has moves (else the worst moments do)."""
    if not entry.moves:
        return []
    rows = [
        [
            esc(m.name),
            esc(f"{m.start_s:.1f} to {m.end_s:.1f} s"),
            pct_html(m.overall_pct),
            esc(limb_label(m.weakest_limb)) if m.weakest_limb else "-",
        ]
        for m in entry.moves
    ]
    return [
        "<h2>Each move</h2>",
        "<p>How each move of the routine went, on the same scale as the session, and the "
        "limb that was furthest from the expert's in it.</p>",
        table(["move", "when", "score", "weakest limb"], rows),
    ]


def session_page(store: ProgressStore, entry: SessionEntry, folder: Path) -> str:
    """The page's HTML; its charts are written into ``folder``."""
    title = entry.routine_title or entry.routine_id
    body = [
        *_heading(entry),
        *_limbs(entry, folder),
        *_timing(entry),
        *_timeline(entry, folder),
        *_moves(entry),
        *_moments(entry, folder),
        *_history(store, entry, folder),
    ]
    made = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    footer = esc(f"dojo session report, session {entry.session_id}; made {made}. Times in UTC.")
    return page(f"{title}: {entry.student}, {entry.started_at.date().isoformat()}", body, footer)


def write_session_report(store: ProgressStore, session_id: int, out_dir: Path) -> Path:
    """Write the report of a stored session into a new folder of ``out_dir``; its page."""
    entry = store.session(session_id)
    with report_folder(out_dir, f"session-{session_id}") as folder:
        return write_page(folder, session_page(store, entry, folder))
