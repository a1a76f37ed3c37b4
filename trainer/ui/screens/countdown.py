"""The countdown: a giant number, the student now, and the expert's start pose to get into."""

from __future__ import annotations

from trainer.ui._pygame import pygame
from trainer.ui.skeleton_view import draw_skeleton
from trainer.ui.snapshots import CountdownSnapshot
from trainer.ui.theme import EXPERT, GOOD, TEXT, Theme
from trainer.ui.widgets import badge, beat_dots, frame_rects, header, panel, tempo_text


def draw(surface: pygame.Surface, snap: CountdownSnapshot, theme: Theme) -> None:
    frame = frame_rects(surface.get_size())
    header(surface, theme, frame, snap.routine_title)
    body = frame.body
    m = frame.margin
    centre = body
    if snap.expert_joints is not None:
        side = pygame.Rect(0, 0, round(body.width * 0.3), body.height)
        side.topright = body.topright
        inner = panel(surface, theme, side, "Start pose")
        draw_skeleton(surface, snap.expert_joints, inner, EXPERT)
        centre = pygame.Rect(body.left, body.top, side.left - m - body.left, body.height)
        if snap.student_joints is not None:
            # The student beside it, to check their start pose against the expert's.
            you = pygame.Rect(0, 0, side.width, body.height)
            you.topright = (side.left - m, body.top)
            draw_skeleton(surface, snap.student_joints, panel(surface, theme, you, "You"), GOOD)
            centre = pygame.Rect(body.left, body.top, you.left - m - body.left, body.height)
    ready = theme.text(surface, "Get ready", "title", TEXT, midtop=centre.midtop)
    number = str(max(0, int(snap.seconds_left)))
    shown = theme.text(
        surface,
        number,
        "giant",
        TEXT,
        center=(centre.centerx, (ready.bottom + centre.bottom) // 2),
    )
    # The count-in: heard as clicks, seen as the bar's dots filling up to the start.
    dots = beat_dots(surface, theme, snap.count, midtop=(centre.centerx, shown.bottom))
    tempo = tempo_text(snap.bpm, False)
    if tempo:
        theme.text(
            surface, f"Count-in, {tempo}", "small", TEXT, midtop=(centre.centerx, dots.bottom)
        )
    if snap.paused:
        badge(surface, theme, "PAUSED", "title", True, center=centre.center)
