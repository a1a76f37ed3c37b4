"""Progress across days: the best similarity of each day, as a line chart."""

from __future__ import annotations

import math

from trainer.score_levels import shown_pct
from trainer.ui._pygame import pygame
from trainer.ui.snapshots import FAIR_PCT, GOOD_PCT, ProgressSnapshot
from trainer.ui.theme import DIM_TEXT, PANEL, TEXT, Theme, level_colour
from trainer.ui.widgets import chart_axes, frame_rects, header, value_y

MAX_VALUE_LABELS = 12  # with more days, only the last and the best are labelled
MAX_DATE_LABELS = 8


def summary_line(days: tuple[tuple[str, float], ...]) -> str:
    """``"12 days · best 91.2 % on 2024-05-10 · +8.4 points since the first day"``."""
    known = [(d, v) for d, v in days if math.isfinite(v)]
    if not known:
        return f"{len(days)} days, no score yet"
    best_day, best = max(known, key=lambda dv: dv[1])
    change = known[-1][1] - known[0][1]
    sign = "+" if change >= 0 else "-"
    noun = "day" if len(days) == 1 else "days"
    # One day scored has nothing to compare with yet: say so, not "+0.0 points".
    trend = (
        f"{sign}{abs(change):.1f} points since the first day"
        if len(known) > 1
        else "the first day: come back to see the trend"
    )
    return f"{len(days)} {noun}   best {shown_pct(best)} on {best_day}   {trend}"


def draw(surface: pygame.Surface, snap: ProgressSnapshot, theme: Theme) -> None:
    frame = frame_rects(surface.get_size())
    header(surface, theme, frame, f"Progress: {snap.student}", snap.routine_title)
    body, m = frame.body, frame.margin
    if not snap.days:
        theme.text(surface, "No sessions recorded yet.", "large", DIM_TEXT, center=body.center)
        return
    line_h = theme.font("body").get_linesize()
    theme.text(
        surface, summary_line(snap.days), "body", TEXT, max_width=body.width, topleft=body.topleft
    )
    area = pygame.Rect(body.left, body.top + line_h + m, body.width, body.height - line_h - m)
    pygame.draw.rect(surface, PANEL, area)
    date_h = theme.font("small").get_linesize()
    inner = pygame.Rect(
        area.left + m, area.top + m + date_h, area.width - 2 * m, area.height - 2 * m - 2 * date_h
    )
    values = [v for _, v in snap.days]
    finite = [v for v in values if math.isfinite(v)]
    y_min = max(0.0, math.floor((min(finite, default=50.0) - 10.0) / 10.0) * 10.0)
    y_min = min(y_min, 50.0)
    ticks = sorted({y_min, FAIR_PCT, GOOD_PCT, 100.0})
    plot = chart_axes(surface, theme, inner, y_min, 100.0, ticks)

    n = len(values)
    step = plot.width / max(1, n - 1) if n > 1 else 0.0
    xs = [round(plot.left + step * i) if n > 1 else plot.centerx for i in range(n)]
    points = [
        (x, value_y(plot, v, y_min, 100.0))
        for x, v in zip(xs, values, strict=True)
        if math.isfinite(v)
    ]
    if len(points) > 1:
        pygame.draw.lines(surface, TEXT, False, points, max(2, theme.px(0.006)))
    best_i = max(range(n), key=lambda i: values[i] if math.isfinite(values[i]) else -1.0)
    radius = max(3, theme.px(0.012))
    for i, (x, v) in enumerate(zip(xs, values, strict=True)):
        if not math.isfinite(v):
            continue
        y = value_y(plot, v, y_min, 100.0)
        pygame.draw.circle(surface, level_colour(v), (x, y), radius)
        if n <= MAX_VALUE_LABELS or i in (n - 1, best_i):
            theme.text(surface, f"{v:.0f}", "small", TEXT, midbottom=(x, y - radius - 2))
    every = max(1, math.ceil(n / MAX_DATE_LABELS))
    for i in range(0, n, every):
        day = snap.days[i][0]
        label = day if i == 0 else day[5:] if len(day) == 10 else day
        # Below the half line the lowest axis label hangs under the plot.
        y = plot.bottom + date_h // 2 + m // 2
        rect = theme.render(label, "small", DIM_TEXT).get_rect(midtop=(xs[i], y))
        rect.left = max(rect.left, plot.left - m)
        rect.right = min(rect.right, area.right - m // 2)
        surface.blit(theme.render(label, "small", DIM_TEXT), rect)
