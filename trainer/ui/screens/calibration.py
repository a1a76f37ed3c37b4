"""The calibration check: the verdict, each sensor's state, progress while calibrating."""

from __future__ import annotations

import math

from trainer.ui._pygame import pygame
from trainer.ui.snapshots import CalibrationSnapshot
from trainer.ui.theme import DIM_TEXT, GOOD, TEXT, WARNING, Theme
from trainer.ui.widgets import bar, frame_rects, header

SENSOR_ROW_FRAC = 0.07


def sensor_name(sensor_id: str) -> str:
    """A sensor id as a student reads it: ``front_left`` -> "Front left"."""
    words = sensor_id.replace("_", " ").replace("-", " ").split()
    return " ".join(words).capitalize() if words else sensor_id


def draw(surface: pygame.Surface, snap: CalibrationSnapshot, theme: Theme) -> None:
    frame = frame_rects(surface.get_size())
    header(surface, theme, frame, "Calibration")
    body = frame.body
    m = frame.margin
    verdict = theme.text(
        surface,
        snap.verdict,
        "title",
        GOOD if snap.ok else WARNING,
        max_width=body.width,
        topleft=body.topleft,
    )
    y = verdict.bottom + m
    if snap.progress is not None:
        progress = snap.progress if math.isfinite(snap.progress) else 0.0
        track = pygame.Rect(body.left, y, round(body.width * 0.7), theme.px(0.05))
        bar(surface, track, progress, TEXT)
        theme.text(
            surface,
            f"{100 * min(1.0, max(0.0, progress)):.0f} %",
            "body",
            TEXT,
            midleft=(track.right + m, track.centery),
        )
        y = track.bottom + m

    # Sensors: two columns when more than four, each row a square, the id, OK/FAIL, detail.
    row_h = theme.px(SENSOR_ROW_FRAC)
    message_lines = theme.wrap(snap.message, "body", body.width) if snap.message else ()
    message_h = len(message_lines) * theme.font("body").get_linesize()
    columns = 2 if len(snap.sensors) > 4 else 1
    col_w = body.width // columns
    per_col = max(1, math.ceil(len(snap.sensors) / columns))
    square = round(row_h * 0.55)
    for i, sensor in enumerate(snap.sensors):
        col, row = divmod(i, per_col)
        top = y + row * row_h
        if top + row_h > body.bottom - message_h:
            continue
        x = body.left + col * col_w
        cy = top + row_h // 2
        colour = GOOD if sensor.ok else WARNING
        pygame.draw.rect(surface, colour, (x, cy - square // 2, square, square))
        name = theme.text(
            surface,
            sensor_name(sensor.sensor_id),
            "body",
            TEXT,
            max_width=round(col_w * 0.3),
            midleft=(x + square + m, cy),
        )
        state_x = x + square + m + round(col_w * 0.3) + m
        state = theme.text(
            surface, "OK" if sensor.ok else "FAIL", "body", colour, midleft=(state_x, cy)
        )
        detail_x = max(name.right, state.right) + m
        theme.text(
            surface,
            sensor.detail,
            "small",
            DIM_TEXT,
            max_width=max(10, x + col_w - detail_x - m),
            midleft=(detail_x, cy),
        )
    line_h = theme.font("body").get_linesize()
    for n, line in enumerate(message_lines):
        theme.text(
            surface, line, "body", TEXT, topleft=(body.left, body.bottom - message_h + n * line_h)
        )
