"""The results: overall and per-limb similarity, timing, the worst moments, the history."""

from __future__ import annotations

import math
from dataclasses import dataclass

from trainer.score_levels import LEVELS, level_of, shown_pct
from trainer.ui._pygame import pygame
from trainer.ui.skeleton_view import draw_skeleton
from trainer.ui.snapshots import LIMB_LABELS, LIMBS, MomentView, MoveResult, ResultsSnapshot
from trainer.ui.theme import (
    DIM_TEXT,
    EXPERT,
    GOOD,
    PANEL,
    TEXT,
    WARNING,
    Colour,
    Theme,
    level_colour,
)
from trainer.ui.widgets import (
    LimbRow,
    badge,
    chart_axes,
    draw_limb_rows,
    fmt_lag,
    fmt_pct,
    frame_rects,
    header,
    limb_rows,
    panel,
    value_y,
)

MAX_MOMENTS = 3
MAX_HISTORY_BARS = 20  # the latest sessions shown in the history chart
MIN_HISTORY_SLOTS = 6  # room for this many bars at least
STUDENT_PLAIN: Colour = TEXT  # the student in a moment render where no level is known


@dataclass(frozen=True)
class ResultsLayout:
    overall_label: pygame.Rect
    limbs: dict[str, LimbRow]
    timing: pygame.Rect
    moments: tuple[pygame.Rect, ...]
    history: pygame.Rect
    comparison: pygame.Rect


def results_layout(size: tuple[int, int]) -> ResultsLayout:
    h = size[1]
    frame = frame_rects(size)
    body, m = frame.body, frame.margin
    left = pygame.Rect(body.left, body.top, round(body.width * 0.34), body.height)
    overall = pygame.Rect(left.left, left.top, left.width, round(0.24 * h))
    row_h = round(0.058 * h)
    rows = limb_rows(pygame.Rect(left.left, overall.bottom, left.width, 5 * row_h), row_h)
    timing = pygame.Rect(
        left.left, overall.bottom + 5 * row_h, left.width, left.bottom - overall.bottom - 5 * row_h
    )
    right = pygame.Rect(left.right + 2 * m, body.top, body.right - left.right - 2 * m, body.height)
    moments_h = round(right.height * 0.56)
    card_w = (right.width - (MAX_MOMENTS - 1) * m) // MAX_MOMENTS
    moments = tuple(
        pygame.Rect(right.left + i * (card_w + m), right.top, card_w, moments_h)
        for i in range(MAX_MOMENTS)
    )
    lower_top = right.top + moments_h + m
    history = pygame.Rect(right.left, lower_top, round(right.width * 0.6), right.bottom - lower_top)
    comparison = pygame.Rect(
        history.right + m, lower_top, right.right - history.right - m, history.height
    )
    return ResultsLayout(
        overall_label=overall,
        limbs=rows,
        timing=timing,
        moments=moments,
        history=history,
        comparison=comparison,
    )


def comparison_lines(overall_pct: float, previous_best_pct: float | None) -> tuple[str, ...]:
    """What this session means against the student's best before it."""
    if previous_best_pct is None:
        return ("First session", "of this routine")
    if not math.isfinite(overall_pct):
        return (f"Best before: {shown_pct(previous_best_pct)}",)
    diff = overall_pct - previous_best_pct
    if abs(diff) < 0.05:  # the same to the tenth shown: not "-0.0 points below it"
        return (f"Best: {shown_pct(previous_best_pct)}", "level with your best")
    if diff > 0:
        return ("New best!", f"+{diff:.1f} points", f"(best was {shown_pct(previous_best_pct)})")
    return (f"Best: {shown_pct(previous_best_pct)}", f"{-diff:.1f} points below it")


def draw(surface: pygame.Surface, snap: ResultsSnapshot, theme: Theme) -> None:
    frame = frame_rects(surface.get_size())
    lay = results_layout(surface.get_size())
    m = frame.margin
    header(surface, theme, frame, f"Results: {snap.routine_title}")
    if not snap.complete:
        badge(
            surface,
            theme,
            "Incomplete: stopped early",
            "small",
            True,
            midright=(frame.header.right - m, frame.header.centery),
        )

    r = lay.overall_label
    theme.text(surface, "Score", "body", TEXT, topleft=r.topleft)
    theme.text(
        surface,
        fmt_pct(snap.overall_pct, 1),
        "huge",
        level_colour(snap.overall_pct),
        bottomleft=(r.left, r.bottom - m),
    )
    draw_limb_rows(surface, theme, lay.limbs, snap.per_limb_pct)
    t = lay.timing
    line_h = theme.font("body").get_linesize()
    theme.text(
        surface, f"Timing: {fmt_lag(snap.lag_ms)}", "body", TEXT, topleft=(t.left, t.top + m)
    )
    theme.text(
        surface,
        f"Timing score: {fmt_pct(snap.timing_score_pct)}",
        "body",
        TEXT,
        topleft=(t.left, t.top + m + line_h),
    )
    if snap.moves:
        theme.text(
            surface,
            moves_summary(snap.moves),
            "small",
            TEXT,
            max_width=t.width,
            topleft=(t.left, t.top + m + 2 * line_h),
        )

    for rect, moment in zip(lay.moments, snap.worst[:MAX_MOMENTS], strict=False):
        _draw_moment(surface, theme, rect, moment)
    if not snap.worst:
        theme.text(surface, "No moments to show", "body", DIM_TEXT, topleft=lay.moments[0].topleft)
    _draw_history(surface, theme, lay.history, snap)
    y = lay.comparison.top + m
    for i, line in enumerate(comparison_lines(snap.overall_pct, snap.previous_best_pct)):
        colour = GOOD if line == "New best!" else TEXT
        theme.text(
            surface,
            line,
            "body" if i == 0 else "small",
            colour,
            max_width=lay.comparison.width,
            topleft=(lay.comparison.left, y),
        )
        y += line_h


def moves_summary(moves: tuple[MoveResult, ...]) -> str:
    """``"Moves: 4 good, 1 fair, 1 to work on"`` (the weakest are the cards below)."""
    counts = {level.key: 0 for level in LEVELS}
    for move in moves:
        key = level_of(move.overall_pct).key
        if key in counts:
            counts[key] += 1
    words = {"good": "good", "fair": "fair", "warning": "to work on"}
    return "Moves: " + ", ".join(f"{counts[k]} {words[k]}" for k in counts)


def _moment_colours(moment: MomentView) -> tuple[dict[str, Colour], frozenset[str]]:
    if moment.limb_pct is not None:
        colours = {limb: level_colour(moment.limb_pct.get(limb, math.nan)) for limb in LIMBS}
        thick = frozenset(limb for limb in LIMBS if colours[limb] == WARNING)
        return colours, thick
    colours = dict.fromkeys(LIMBS, STUDENT_PLAIN)
    colours[moment.limb] = WARNING
    return colours, frozenset({moment.limb})


def _draw_moment(
    surface: pygame.Surface, theme: Theme, rect: pygame.Rect, moment: MomentView
) -> None:
    """A card: when, how close, the weakest limb, and the expert beside the student."""
    pygame.draw.rect(surface, PANEL, rect)
    pad = theme.px(0.01)
    line_h = theme.font("small").get_linesize()
    when = moment.name or f"{moment.start_s:.1f}-{moment.end_s:.1f} s"
    theme.text(
        surface,
        f"{when}   {fmt_pct(moment.similarity_pct)}",
        "small",
        TEXT,
        max_width=rect.width - 2 * pad,
        topleft=(rect.left + pad, rect.top + pad),
    )
    theme.text(
        surface,
        LIMB_LABELS.get(moment.limb, moment.limb),
        "small",
        WARNING if moment.limb_pct is None else level_colour(moment.limb_pct.get(moment.limb)),
        max_width=rect.width - 2 * pad,
        topleft=(rect.left + pad, rect.top + pad + line_h),
    )
    top = rect.top + 2 * pad + 2 * line_h
    half = (rect.width - 3 * pad) // 2
    expert_rect = pygame.Rect(rect.left + pad, top, half, rect.bottom - top - pad)
    student_rect = pygame.Rect(expert_rect.right + pad, top, half, expert_rect.height)
    expert_inner = panel(surface, theme, expert_rect, "Expert")
    student_inner = panel(surface, theme, student_rect, "You")
    colours, thick = _moment_colours(moment)
    draw_skeleton(surface, moment.expert_joints, expert_inner, EXPERT)
    draw_skeleton(surface, moment.student_joints, student_inner, colours, thick=thick)


def _draw_history(
    surface: pygame.Surface, theme: Theme, rect: pygame.Rect, snap: ResultsSnapshot
) -> None:
    """Bars of the earlier sessions (grey) and this one (its level colour), best as a line."""
    pygame.draw.rect(surface, PANEL, rect)
    pad = theme.px(0.01)
    best = snap.previous_best_pct
    has_best = best is not None and math.isfinite(best)
    theme.text(
        surface,
        "Your sessions (dashed: best before)" if has_best else "Your first session",
        "small",
        DIM_TEXT,
        topleft=(rect.left + pad, rect.top + pad),
    )
    cap = theme.font("small").get_linesize() + pad
    area = pygame.Rect(
        rect.left + pad, rect.top + cap + pad, rect.width - 2 * pad, rect.height - cap - 2 * pad
    )
    values = [v for v in snap.earlier_pct[-(MAX_HISTORY_BARS - 1) :]] + [snap.overall_pct]
    finite = [v for v in values if math.isfinite(v)]
    y_min = max(0.0, math.floor((min(finite, default=50.0) - 10.0) / 10.0) * 10.0)
    y_min = min(y_min, 50.0)
    plot = chart_axes(surface, theme, area, y_min, 100.0, (y_min, (y_min + 100.0) / 2, 100.0))
    # At least MIN_HISTORY_SLOTS bars' room: one session is one bar, not a wall.
    slot = plot.width / max(len(values), MIN_HISTORY_SLOTS)
    bar_w = max(2, round(slot * 0.7))
    for i, value in enumerate(values):
        if not math.isfinite(value):
            continue
        last = i == len(values) - 1
        x = round(plot.left + slot * i + (slot - bar_w) / 2)
        top = value_y(plot, value, y_min, 100.0)
        colour = level_colour(value) if last else EXPERT
        pygame.draw.rect(surface, colour, (x, top, bar_w, plot.bottom - top))
    if best is not None and has_best:
        v = value_y(plot, best, y_min, 100.0)
        _dashed(surface, TEXT, (plot.left, v), plot.right, max(2, pad // 4))


def _dashed(
    surface: pygame.Surface, colour: Colour, start: tuple[int, int], right: int, width: int
) -> None:
    x, y = start
    dash = 3 * width + 4
    while x < right:
        pygame.draw.line(surface, colour, (x, y), (min(right, x + dash), y), width)
        x += 2 * dash
