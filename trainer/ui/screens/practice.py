"""The practice screen: the expert and the student, live per-limb colours, the meter."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from trainer.ui._pygame import pygame
from trainer.ui.skeleton_view import draw_skeleton, line_width
from trainer.ui.snapshots import FAIR_PCT, GOOD_PCT, LIMBS, PracticeSnapshot, limb_level
from trainer.ui.theme import (
    BACKGROUND,
    BANNER,
    DIM_TEXT,
    EXPERT,
    TEXT,
    Theme,
    level_colour,
)
from trainer.ui.widgets import (
    LimbRow,
    badge,
    bar,
    beat_dots,
    draw_limb_rows,
    fmt_lag,
    fmt_pct,
    frame_rects,
    limb_rows,
    move_line,
    panel,
    tempo_text,
)

# The left part of the body holds the skeletons, the right part the numbers: at 1920x1080
# a standing student is drawn 56 % of the window's height (55 % is the goal for a student
# 2-3 m away), the numbers' column is wide enough for "Right arm" and "100 %" in labels
# of 24 px capitals.
SKELETON_SHARE = 0.72
CONTEXT_FRAC = 0.055  # the row under the header: what is being practised
TIME_BAR_FRAC = 0.012
OVERLAY_EXPERT_WIDTH = 1.8  # the expert is a wide grey band behind the student in overlay
NEXT_INSET_SHARE = (0.36, 0.46)  # the coming move's inset, of the expert panel's width, height


@dataclass(frozen=True)
class PracticeLayout:
    """Where everything on the practice screen goes, for one window size and layout.

    ``expert_panel`` and ``student_panel`` are the areas the skeletons are fitted to (the
    same area in the overlay layout; the whole panel, its caption drawn over the room
    left above the head); pass them to ``skeleton_view.project`` to know where a joint is
    drawn. ``banner`` is the row under the header: the context, and a lost sensor's
    warning on its right half.
    """

    header: pygame.Rect
    time_bar: pygame.Rect
    banner: pygame.Rect
    expert_frame: pygame.Rect
    student_frame: pygame.Rect
    expert_panel: pygame.Rect
    student_panel: pygame.Rect
    meter_label: pygame.Rect
    meter: pygame.Rect
    limbs: dict[str, LimbRow]
    lag: pygame.Rect
    help: pygame.Rect


def practice_layout(size: tuple[int, int], layout: str = "beside") -> PracticeLayout:
    if layout not in ("beside", "overlay"):
        raise ValueError(f"practice layout must be 'beside' or 'overlay', got {layout!r}")
    w, h = size
    frame = frame_rects(size)
    m = frame.margin
    banner = pygame.Rect(m, frame.header.bottom, w - 2 * m, round(CONTEXT_FRAC * h))
    time_bar = pygame.Rect(m, banner.bottom, w - 2 * m, max(3, round(TIME_BAR_FRAC * h)))
    top = time_bar.bottom + m
    bottom = frame.help.top - m
    left_w = round(w * SKELETON_SHARE) - m
    main = pygame.Rect(m, top, left_w, bottom - top)
    if layout == "beside":
        half = (main.width - m) // 2
        expert_frame = pygame.Rect(main.left, main.top, half, main.height)
        student_frame = pygame.Rect(main.right - half, main.top, half, main.height)
    else:
        expert_frame = student_frame = main.copy()

    right = pygame.Rect(main.right + 2 * m, top, w - main.right - 3 * m, bottom - top)
    meter_label = pygame.Rect(right.left, right.top, right.width, round(0.20 * h))
    meter = pygame.Rect(right.left, meter_label.bottom, right.width, round(0.055 * h))
    rows_top = meter.bottom + round(0.045 * h)
    row_h = round(0.062 * h)
    rows = limb_rows(pygame.Rect(right.left, rows_top, right.width, row_h * 5), row_h)
    lag = pygame.Rect(right.left, rows_top + 5 * row_h, right.width, bottom - rows_top - 5 * row_h)
    return PracticeLayout(
        header=frame.header,
        time_bar=time_bar,
        banner=banner,
        expert_frame=expert_frame,
        student_frame=student_frame,
        expert_panel=expert_frame.copy(),
        student_panel=student_frame.copy(),
        meter_label=meter_label,
        meter=meter,
        limbs=rows,
        lag=lag,
        help=frame.help,
    )


def student_colours(limb_pct: dict[str, float]) -> dict[str, tuple[int, int, int]]:
    """Each limb's colour from its live level (unknown where no number)."""
    return {limb: level_colour(limb_pct.get(limb, math.nan)) for limb in LIMBS}


def warning_limbs(limb_pct: dict[str, float]) -> frozenset[str]:
    return frozenset(
        limb for limb in LIMBS if limb_level(limb_pct.get(limb, math.nan)) == "warning"
    )


def banner_text(missing: tuple[str, ...]) -> str:
    names = ", ".join(missing)
    noun = "Sensor" if len(missing) == 1 else "Sensors"
    return f"{noun} lost: {names}. Keep going."


def draw(surface: pygame.Surface, snap: PracticeSnapshot, theme: Theme) -> None:
    lay = practice_layout(surface.get_size(), snap.layout)
    m = theme.px(0.02)
    _draw_header(surface, snap, theme, lay, m)
    frac = min(1.0, snap.time_s / snap.duration_s) if snap.duration_s > 0 else math.nan
    bar(surface, lay.time_bar, frac, DIM_TEXT)
    # The banner row: what is being practised, always; a lost sensor's warning beside it.
    context = lay.banner
    if snap.missing_sensors:
        warn = pygame.Rect(
            lay.banner.centerx, lay.banner.top, lay.banner.width // 2, lay.banner.height
        )
        context = pygame.Rect(
            lay.banner.left, lay.banner.top, lay.banner.width // 2 - m, lay.banner.height
        )
        pygame.draw.rect(surface, BANNER, warn, border_radius=theme.px(0.01))
        theme.text(
            surface,
            banner_text(snap.missing_sensors),
            "body",
            BACKGROUND,
            max_width=warn.width - 2 * m,
            center=warn.center,
        )
    if snap.context:
        theme.text(
            surface,
            snap.context,
            "body",
            TEXT,
            max_width=context.width,
            midleft=(context.left, context.centery),
        )

    # Skeletons.
    colours = student_colours(snap.limb_pct)
    thick = warning_limbs(snap.limb_pct)
    view = snap.view
    side = " - side view" if view == "side" else ""
    # The captions are drawn first, the skeletons over them (only arms raised overhead
    # reach that high); the expert's leaves room for the coming move's inset.
    caption_w = lay.expert_frame.width - _inset_rect(lay.expert_frame, m).width - 2 * m
    if snap.layout == "overlay":
        panel(surface, theme, lay.expert_frame, f"Expert (grey) and you{side}", caption_w)
        width = line_width(lay.student_panel)
        draw_skeleton(
            surface,
            snap.expert_joints,
            lay.expert_panel,
            EXPERT,
            width=round(width * OVERLAY_EXPERT_WIDTH),
            reflect=snap.mirror,
            view=view,
        )
    else:
        expert = "Expert (mirrored)" if snap.mirror else "Expert"
        panel(surface, theme, lay.expert_frame, expert + side, caption_w)
        panel(surface, theme, lay.student_frame, "You" + side, lay.student_frame.width - 2 * m)
        draw_skeleton(
            surface, snap.expert_joints, lay.expert_panel, EXPERT, reflect=snap.mirror, view=view
        )
    draw_skeleton(surface, snap.student_joints, lay.student_panel, colours, thick=thick, view=view)
    _draw_coming(surface, snap, theme, lay.expert_frame, m)
    if snap.student_joints is None or not _any_finite(snap.student_joints):
        theme.text(surface, "Looking for you...", "body", DIM_TEXT, center=lay.student_panel.center)
    _draw_pause(surface, snap, theme, lay)

    # The meter and the numbers.
    colour = level_colour(snap.similarity_pct)
    theme.text(surface, "Score", "body", TEXT, topleft=lay.meter_label.topleft)
    theme.text(
        surface,
        fmt_pct(snap.similarity_pct),
        "huge",
        colour,
        bottomleft=(lay.meter_label.left, lay.meter_label.bottom),
    )
    bar(surface, lay.meter, snap.similarity_pct / 100.0, colour)
    _threshold_ticks(surface, lay.meter, theme)
    draw_limb_rows(surface, theme, lay.limbs, snap.limb_pct)
    # The move that just ended, in its level's colour, for a while; else the timing.
    move = snap.last_move
    text = f"Timing: {fmt_lag(snap.lag_ms)}" if move is None else move_line(move)
    colour = DIM_TEXT if move is None else level_colour(move.overall_pct)
    line_h = theme.font("small").get_linesize()
    lines = theme.wrap(text, "small", lay.lag.width)[: max(1, lay.lag.height // line_h)]
    y = lay.lag.centery - line_h * len(lines) // 2
    for line in lines:
        theme.text(
            surface, line, "small", colour, max_width=lay.lag.width, topleft=(lay.lag.left, y)
        )
        y += line_h


def _inset_rect(frame: pygame.Rect, m: int) -> pygame.Rect:
    """The coming move's inset, in the expert panel's top right corner."""
    w, h = round(frame.width * NEXT_INSET_SHARE[0]), round(frame.height * NEXT_INSET_SHARE[1])
    return pygame.Rect(frame.right - w - m // 2, frame.top + m // 2, w, h)


def coming_lines(snap: PracticeSnapshot) -> tuple[str, str]:
    """The inset's caption: ("Next in 2.4 s", "front kick, left leg"), or ("Coming up", "")."""
    if not snap.next_name:
        return "Coming up", ""
    soon = f" in {snap.next_in_s:.1f} s" if math.isfinite(snap.next_in_s) else ""
    return f"Next{soon}", snap.next_name


def _draw_coming(
    surface: pygame.Surface, snap: PracticeSnapshot, theme: Theme, frame: pygame.Rect, m: int
) -> None:
    """An inset in the expert panel's top corner: the coming move's key pose, its name."""
    if snap.next_joints is None or snap.finished:
        return
    inset = _inset_rect(frame, m)
    pygame.draw.rect(surface, BACKGROUND, inset, border_radius=theme.px(0.008))
    when, name = coming_lines(snap)
    y = inset.top + m // 4
    line_h = theme.font("small").get_linesize()
    for k, line in enumerate([when, *theme.wrap(name, "small", inset.width - m)][:3]):
        colour = TEXT if k == 0 else DIM_TEXT
        theme.text(
            surface, line, "small", colour, max_width=inset.width - m, midtop=(inset.centerx, y)
        )
        y += line_h
    body = pygame.Rect(inset.left, y, inset.width, inset.bottom - y)
    draw_skeleton(
        surface,
        snap.next_joints,
        body.inflate(-m, -m // 2),
        EXPERT,
        reflect=snap.mirror,
        view=snap.view,
    )


def pause_lines(snap: PracticeSnapshot) -> tuple[str, ...]:
    """What the pause badge and the gesture say: how to go on, or how far a raised hand
    has got toward pausing."""
    if snap.paused:
        return ("PAUSED", "Raise a hand above your head for 2 s to go on")
    if snap.gesture_progress > 0.0:
        return (f"Hand up: pausing ({snap.gesture_progress:.0%})",)
    return ()


def _draw_pause(
    surface: pygame.Surface, snap: PracticeSnapshot, theme: Theme, lay: PracticeLayout
) -> None:
    lines = pause_lines(snap)
    if not lines:
        return
    main = lay.expert_frame.union(lay.student_frame)
    if snap.paused:
        box = badge(surface, theme, lines[0], "title", True, center=main.center)
        how = theme.render(lines[1], "body", TEXT, max_width=main.width)
        backing = how.get_rect(midtop=(main.centerx, box.bottom)).inflate(theme.px(0.02), 0)
        pygame.draw.rect(surface, BACKGROUND, backing)
        surface.blit(how, how.get_rect(center=backing.center))
        top = backing.bottom
    else:
        box = theme.text(surface, lines[0], "body", TEXT, midtop=lay.student_panel.midtop)
        top = box.bottom
    if snap.gesture_progress > 0.0:
        track = pygame.Rect(0, 0, lay.student_panel.width // 2, theme.px(0.015))
        track.midtop = (main.centerx if snap.paused else lay.student_panel.centerx, top)
        bar(surface, track, snap.gesture_progress, TEXT)


def _any_finite(joints: object) -> bool:
    return bool(np.isfinite(np.asarray(joints)).any())


def _draw_header(
    surface: pygame.Surface, snap: PracticeSnapshot, theme: Theme, lay: PracticeLayout, m: int
) -> None:
    r = lay.header
    # The clock stops at the routine's end (the session runs a moment longer for the record).
    time_text = f"{min(max(0.0, snap.time_s), snap.duration_s):.1f} / {snap.duration_s:.1f} s"
    rect = theme.text(surface, time_text, "large", TEXT, midright=(r.right - m, r.centery))
    x = rect.left - m
    # The beat: the bar's dots and the tempo, always in view (the clicks say it too).
    if not snap.finished:
        tempo = tempo_text(snap.bpm, snap.muted)
        if tempo:
            x = theme.text(surface, tempo, "small", DIM_TEXT, midright=(x, r.centery)).left - m
        x = beat_dots(surface, theme, snap.beat, midright=(x, r.centery)).left - m
    flags = []
    if snap.tempo < 1.0:
        flags.append((f"tempo x{snap.tempo:.2f}".rstrip("0"), False))
    if snap.mirror:
        flags.append(("MIRROR", False))
    if snap.paused:
        flags.append(("PAUSED", True))
    if snap.finished:
        flags.append(("FINISHED", True))
    for text, filled in flags:
        box = badge(surface, theme, text, "small", filled, midright=(x, r.centery))
        x = box.left - m
    theme.text(
        surface,
        snap.routine_title,
        "title",
        TEXT,
        max_width=max(10, x - 2 * m),
        midleft=(r.left + m, r.centery),
    )


def _threshold_ticks(surface: pygame.Surface, meter: pygame.Rect, theme: Theme) -> None:
    """Marks under the meter where fair and good begin, so the goal is visible."""
    tick_h = theme.px(0.015)
    for pct in (FAIR_PCT, GOOD_PCT):
        x = meter.left + round(meter.width * pct / 100.0)
        pygame.draw.line(surface, TEXT, (x, meter.bottom), (x, meter.bottom + tick_h), 2)
