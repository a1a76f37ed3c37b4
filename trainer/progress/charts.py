"""The PNG charts of the reports, drawn with matplotlib's Agg renderer (no display needed).

Each function draws one chart into ``path`` and returns it. They are honest with little
data: one point is drawn as a point (no line to imply a trend), a day without a session
is a gap, and the similarity axis says where it starts. Callers decide when there is too
little to draw at all and say so in the page's text instead.

Text from people (names, titles) is drawn as plain text: ``$`` would otherwise start
matplotlib's mathtext.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Mapping, Sequence
from datetime import date, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from capture.skeleton import BONES, PARENTS, SCORING_SEGMENTS
from capture.skeleton import Joint as J
from trainer.progress.html import UNKNOWN_COLOUR, level_colour, limb_label
from trainer.score_levels import GOOD, WORK, picture_x_sign, shown_pct

DPI = 100
FONT_SIZE = 13
# Routine and limb lines (colour-blind-safe order of matplotlib's tab10).
SERIES_COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#7f7f7f",
    "#bcbd22",
    "#d62728",
)
LIMB_COLOURS = dict(
    zip(
        (name for name, _, _ in SCORING_SEGMENTS),
        ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#5f6368"),
        strict=True,
    )
)
WORST_SPAN_COLOUR = "#f4c7c3"
EXPERT_COLOUR = "#1f4e8c"
STUDENT_COLOUR = "#333333"
HIGHLIGHT_COLOUR = WORK.page_hex  # the limb that matched least: the "work on it" colour
MAX_LABEL_CHARS = 40

Point = tuple[date, float]


def plain(text: str) -> str:
    """Text matplotlib draws as written (no mathtext, not hidden from the legend)."""
    short = text if len(text) <= MAX_LABEL_CHARS else text[: MAX_LABEL_CHARS - 3] + "..."
    short = short.replace("$", r"\$")
    return " " + short if short.startswith("_") else short


@contextlib.contextmanager
def _figure(path: Path, width_in: float, height_in: float) -> Iterator[Any]:
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with matplotlib.rc_context({"font.size": FONT_SIZE, "axes.titlesize": FONT_SIZE + 2}):
        fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        yield fig
        fig.savefig(path, format="png")


def _pct_axis(ax: Any, values: Sequence[float]) -> None:
    """0-100 would flatten eq. 10's high scores; start at a round number below the data."""
    finite = [v for v in values if v is not None and math.isfinite(v)]
    low = min(finite) if finite else 80.0
    bottom = max(0.0, min(80.0, math.floor((low - 3.0) / 10.0) * 10.0))
    ax.set_ylim(bottom, 100.5)
    ax.set_ylabel(f"score % (axis from {bottom:.0f})")
    ax.grid(True, axis="y", alpha=0.35)


def _date_axis(ax: Any, first: date, last: date) -> None:
    """Days as ordinals from ``first`` to ``last``, ticks at whole days."""
    days = (last - first).days + 1
    ax.set_xlim(first.toordinal() - 0.6, last.toordinal() + 0.6)
    step = max(1, math.ceil(days / 10))
    ticks = [first + timedelta(days=i) for i in range(0, days, step)]
    fmt = "%a %d %b" if days <= 8 else "%d %b"
    ax.set_xticks([d.toordinal() for d in ticks], [d.strftime(fmt) for d in ticks])
    for label in ax.get_xticklabels():
        label.set_rotation(30)
        label.set_horizontalalignment("right")


def _date_nums(days: Sequence[date]) -> Any:
    return np.asarray([d.toordinal() for d in days], dtype=np.float64)


def _series(ax: Any, points: Sequence[Point], colour: str, label: str) -> None:
    """A line through the points (a marker only where there is one point)."""
    xs = _date_nums([d for d, _ in points])
    ys = [p for _, p in points]
    ax.plot(xs, ys, marker="o", markersize=7, linewidth=2.2, color=colour, label=plain(label))


# ----------------------------------------------------------------------------- session


def limb_bars(path: Path, per_limb: Mapping[str, float | None]) -> Path:
    """Horizontal bars, one per limb, coloured by level; a limb not measured says so."""
    limbs = list(per_limb)
    with _figure(path, 8.0, 3.6) as fig:
        ax = fig.add_subplot(1, 1, 1)
        ys = np.arange(len(limbs))[::-1]
        values = [per_limb[k] for k in limbs]
        known = [v for v in values if v is not None and math.isfinite(v)]
        for y, value in zip(ys, values, strict=True):
            if value is None or not math.isfinite(value):
                ax.text(1, y, "not measured", va="center", color=UNKNOWN_COLOUR)
                continue
            ax.barh(y, value, color=level_colour(value), height=0.65)
            ax.text(value + 0.8, y, shown_pct(value), va="center")
        ax.set_yticks(ys, [limb_label(k) for k in limbs])
        ax.set_xlim(0, 112)
        if known:
            ax.axvline(GOOD.min_pct, color="#999", linestyle=":", linewidth=1)
        ax.set_xlabel(f"score % (dotted: {GOOD.min_pct:g}, where 'good' begins)")
        ax.set_title("score per limb")
    return path


def timeline(
    path: Path, points: Sequence[tuple[float, float]], spans: Sequence[tuple[float, float]] = ()
) -> Path:
    """Similarity over the session (time in seconds); the worst moments shaded."""
    with _figure(path, 10.0, 3.8) as fig:
        ax = fig.add_subplot(1, 1, 1)
        for start, end in spans:
            ax.axvspan(start, end, color=WORST_SPAN_COLOUR, zorder=0)
        ts = np.asarray([t for t, _ in points], dtype=np.float64)
        ps = np.asarray([p for _, p in points], dtype=np.float64)
        ax.plot(ts, ps, marker="o" if len(points) < 3 else None, color="#1f4e8c", linewidth=2)
        _pct_axis(ax, list(ps))
        ax.set_xlabel("time in the routine (s); shaded: the worst moments")
        ax.set_title("score through the session")
        if len(ts):
            lo, hi = float(np.min(ts)), float(np.max(ts))
            ax.set_xlim(lo - 0.5, hi + 0.5)
    return path


def _limb_bones(limb: str) -> set[tuple[int, int]]:
    """The bones from a scoring segment's start joint to its end joint."""
    for name, start, end in SCORING_SEGMENTS:
        if name == limb:
            bones: set[tuple[int, int]] = set()
            joint = int(end)
            while joint != int(start) and PARENTS[joint] >= 0:
                bones.add((PARENTS[joint], joint))
                joint = PARENTS[joint]
            return bones
    return set()


def _draw_skeleton(
    ax: Any, joints: Any, colour: str, highlight: set[tuple[int, int]], reflect: bool = False
) -> bool:
    """Front view, centred on the pelvis, drawn the way the window draws a body
    (``trainer.score_levels.picture_x_sign``); False when no joint is seen."""
    pos = np.asarray(joints, dtype=np.float64)
    seen = np.all(np.isfinite(pos), axis=1)
    if not seen.any():
        return False
    centre_x = pos[J.SpineBase, 0] if seen[J.SpineBase] else float(np.nanmean(pos[seen, 0]))
    xs = picture_x_sign(reflect) * (pos[:, 0] - centre_x)
    ys = pos[:, 1]
    for a, b in BONES:
        if seen[a] and seen[b]:
            hot = (a, b) in highlight
            ax.plot(
                [xs[a], xs[b]],
                [ys[a], ys[b]],
                color=HIGHLIGHT_COLOUR if hot else colour,
                linewidth=5 if hot else 3,
                solid_capstyle="round",
            )
    ax.plot(xs[seen], ys[seen], "o", color=colour, markersize=3)
    return True


def skeleton_pair(path: Path, expert: Any, student: Any, limb: str, mirror: bool = False) -> Path:
    """Expert and student side by side, seen from the front; the limb in the warning colour.

    Drawn as the training window draws them: as the student sees themself in a mirror
    (their left on the left of the picture), the expert reflected in a mirror-mode
    session. Joints not seen are left out.
    """
    hot = _limb_bones(limb)
    both = [np.asarray(a, dtype=np.float64) for a in (expert, student)]
    finite_y = [a[np.all(np.isfinite(a), axis=1), 1] for a in both]
    heights = np.concatenate(finite_y) if any(len(y) for y in finite_y) else np.zeros(1)
    top = float(np.max(heights)) + 0.15
    bottom = min(0.0, float(np.min(heights))) - 0.05
    with _figure(path, 4.6, 2.8) as fig:
        for i, (joints, colour, name) in enumerate(
            zip(both, (EXPERT_COLOUR, STUDENT_COLOUR), ("expert", "you"), strict=True)
        ):
            ax = fig.add_subplot(1, 2, i + 1)
            if not _draw_skeleton(ax, joints, colour, hot, reflect=mirror and i == 0):
                ax.text(0.5, 0.5, "not seen", ha="center", va="center", transform=ax.transAxes)
            ax.set_xlim(-1.0, 1.0)
            ax.set_ylim(bottom, top)
            ax.set_aspect("equal")
            ax.set_title(name)
            ax.set_xticks([])
            ax.set_yticks([])
    return path


def routine_history(path: Path, points: Sequence[Point], current: Point | None) -> Path:
    """The best per day of one routine, this session marked."""
    with _figure(path, 9.0, 3.6) as fig:
        ax = fig.add_subplot(1, 1, 1)
        if points:
            _series(ax, points, "#1f4e8c", "best of the day")
        days = [d for d, _ in points] + ([current[0]] if current else [])
        if current is not None:
            x = _date_nums([current[0]])
            ax.plot(
                x,
                [current[1]],
                marker="*",
                markersize=18,
                linestyle="none",
                color=HIGHLIGHT_COLOUR,
                label="this session",
            )
        _pct_axis(ax, [p for _, p in points] + ([current[1]] if current else []))
        if days:
            _date_axis(ax, min(days), max(days))
        ax.legend(loc="lower right")
        ax.set_title("this routine, day by day")
    return path


# ----------------------------------------------------------------------------- progress


def daily_best(
    path: Path, series: Mapping[str, Sequence[Point]], first: date, last: date, title: str
) -> Path:
    """One line per routine: the best complete session of each day."""
    with _figure(path, 10.0, 3.8) as fig:
        ax = fig.add_subplot(1, 1, 1)
        values: list[float] = []
        for i, (label, points) in enumerate(series.items()):
            _series(ax, points, SERIES_COLOURS[i % len(SERIES_COLOURS)], label)
            values.extend(p for _, p in points)
        _pct_axis(ax, values)
        _date_axis(ax, first, last)
        ax.legend(loc="lower left", fontsize=FONT_SIZE - 2)
        ax.set_title(plain(title))
    return path


def limb_trends(
    path: Path,
    days: Sequence[date],
    per_limb: Mapping[str, Sequence[float | None]],
    first: date,
    last: date,
    title: str,
) -> Path:
    """One line per limb over the days (the day's best session's per-limb scores)."""
    with _figure(path, 10.0, 4.0) as fig:
        ax = fig.add_subplot(1, 1, 1)
        values: list[float] = []
        for limb, limb_values in per_limb.items():
            points = [
                (d, v)
                for d, v in zip(days, limb_values, strict=True)
                if v is not None and math.isfinite(v)
            ]
            if points:
                _series(ax, points, LIMB_COLOURS.get(limb, "#333"), limb_label(limb))
                values.extend(v for _, v in points)
        _pct_axis(ax, values)
        _date_axis(ax, first, last)
        ax.legend(loc="lower left", fontsize=FONT_SIZE - 2, ncols=5)
        ax.set_title(plain(title))
    return path


def sessions_per_day(
    path: Path, days: Sequence[date], complete: Sequence[int], incomplete: Sequence[int]
) -> Path:
    """Stacked bars: finished and stopped sessions per day."""
    with _figure(path, 10.0, 3.6) as fig:
        ax = fig.add_subplot(1, 1, 1)
        xs = _date_nums(days)
        ax.bar(xs, complete, width=0.8, color="#1f4e8c", label="complete")
        ax.bar(xs, incomplete, width=0.8, bottom=complete, color="#c7c7c7", label="stopped early")
        _date_axis(ax, days[0], days[-1])
        top = max([c + i for c, i in zip(complete, incomplete, strict=True)] + [1])
        ax.set_ylim(0, top + 0.5)
        ax.yaxis.get_major_locator().set_params(integer=True)
        ax.set_ylabel("sessions")
        ax.legend(loc="upper left")
        ax.set_title("sessions per day")
    return path


# ----------------------------------------------------------------------------- dashboard


def sessions_per_student(
    path: Path, names: Sequence[str], complete: Sequence[int], incomplete: Sequence[int]
) -> Path:
    """Horizontal stacked bars, one per student."""
    height = 1.4 + 0.45 * max(1, len(names))
    with _figure(path, 9.0, height) as fig:
        ax = fig.add_subplot(1, 1, 1)
        ys = np.arange(len(names))[::-1]
        ax.barh(ys, complete, color="#1f4e8c", label="complete", height=0.65)
        ax.barh(ys, incomplete, left=complete, color="#c7c7c7", label="stopped early", height=0.65)
        ax.set_yticks(ys, [plain(n) for n in names])
        totals = [c + i for c, i in zip(complete, incomplete, strict=True)]
        for y, total in zip(ys, totals, strict=True):
            ax.text(total + 0.1, y, str(total), va="center")
        right = max([*totals, 1])
        ax.set_xlim(0, right + 0.5)
        ax.xaxis.get_major_locator().set_params(integer=True)
        ax.set_xlabel("sessions this week")
        ax.legend(loc="lower right")
        ax.set_title("sessions per student")
    return path
