"""The T-pose: the student holds still, arms out, while their bone lengths are measured."""

from __future__ import annotations

import math

from trainer.ui._pygame import pygame
from trainer.ui.skeleton_view import draw_skeleton
from trainer.ui.snapshots import TPoseSnapshot
from trainer.ui.theme import DIM_TEXT, GOOD, TEXT, Theme
from trainer.ui.widgets import bar, frame_rects, header, panel

MAX_BONES_SHOWN = 12


def draw(surface: pygame.Surface, snap: TPoseSnapshot, theme: Theme) -> None:
    frame = frame_rects(surface.get_size())
    header(surface, theme, frame, "T-pose")
    body = frame.body
    m = frame.margin
    left = pygame.Rect(body.left, body.top, round(body.width * 0.45), body.height)
    inner = panel(surface, theme, left, "You")
    if snap.student_joints is None:
        theme.text(surface, "Step into the studio", "body", DIM_TEXT, center=inner.center)
    else:
        draw_skeleton(surface, snap.student_joints, inner, GOOD)

    right = pygame.Rect(left.right + 2 * m, body.top, body.right - left.right - 2 * m, body.height)
    y = right.top
    line_h = theme.font("body").get_linesize()
    for line in theme.wrap(snap.message, "body", right.width):
        theme.text(surface, line, "body", TEXT, topleft=(right.left, y))
        y += line_h
    seconds = max(0, math.ceil(snap.seconds_left)) if math.isfinite(snap.seconds_left) else 0
    big = theme.text(surface, f"{seconds} s", "huge", TEXT, topleft=(right.left, y + m))
    track = pygame.Rect(right.left, big.bottom + m, right.width, theme.px(0.05))
    bar(surface, track, snap.progress, GOOD)
    y = track.bottom + m
    if snap.accepted is not None:
        status = "Pose accepted" if snap.accepted else "Hold it: not all of you is seen yet"
        colour = GOOD if snap.accepted else DIM_TEXT
        theme.text(surface, status, "large", colour, topleft=(right.left, y))
        y += theme.font("large").get_linesize()
    y += m
    if snap.bone_lengths_m:
        theme.text(surface, "Measured bones", "body", TEXT, topleft=(right.left, y))
        y += line_h
        small_h = theme.font("small").get_linesize()
        items = list(snap.bone_lengths_m.items())[:MAX_BONES_SHOWN]
        col_w = right.width // 2
        rows = math.ceil(len(items) / 2)
        for i, (name, length) in enumerate(items):
            col, row = divmod(i, rows)
            top = y + row * small_h
            if top + small_h > right.bottom:
                continue
            value = f"{100 * length:.1f} cm" if math.isfinite(length) else "--"
            theme.text(
                surface,
                f"{name}: {value}",
                "small",
                DIM_TEXT,
                max_width=col_w - m,
                topleft=(right.left + col * col_w, top),
            )
