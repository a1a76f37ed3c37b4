"""What the screens draw, checked on the pixels (SDL needs no display for plain surfaces)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import numpy as np
import pytest

from capture.clip import MotionClip
from capture.poses import standing_pose, t_pose_joints
from capture.skeleton import Joint as J
from trainer.ui import screens, theme
from trainer.ui._pygame import pygame
from trainer.ui.screens.practice import practice_layout
from trainer.ui.screens.progress import summary_line
from trainer.ui.screens.results import comparison_lines, results_layout
from trainer.ui.skeleton_view import BONE_LIMB, DRAWN_BONES, body_height_m, project
from trainer.ui.snapshots import (
    LIMBS,
    CalibrationSnapshot,
    CountdownSnapshot,
    MenuSnapshot,
    MomentView,
    PracticeSnapshot,
    ProgressSnapshot,
    ResultsSnapshot,
    SensorStatus,
    Snapshot,
    TPoseSnapshot,
)
from trainer.ui.widgets import fmt_lag, fmt_pct, frame_rects

SIZE = (1280, 720)
Colour = tuple[int, int, int]


@pytest.fixture(scope="module", autouse=True)
def _fonts() -> Iterator[None]:
    pygame.font.init()
    yield


def _surface(size: tuple[int, int] = SIZE) -> pygame.Surface:
    return pygame.Surface(size)


def _practice(**kw: object) -> PracticeSnapshot:
    base: dict[str, object] = dict(
        routine_title="Taegeuk Il Jang",
        time_s=12.0,
        duration_s=48.0,
        expert_joints=standing_pose(1.8),
        student_joints=t_pose_joints(1.65, root_xz_m=(0.4, -0.3)),
        limb_pct=dict.fromkeys(LIMBS, 95.0),
        similarity_pct=88.0,
        lag_ms=240.0,
        paused=False,
        mirror=False,
        tempo=1.0,
    )
    base.update(kw)
    return PracticeSnapshot(**base)  # type: ignore[arg-type]


def _colour_at(surface: pygame.Surface, xy: tuple[float, float]) -> Colour:
    c = surface.get_at((round(xy[0]), round(xy[1])))
    return (c.r, c.g, c.b)


def _bone_colours(
    surface: pygame.Surface, joints: np.ndarray, rect: pygame.Rect, a: int, b: int, **kw: bool
) -> set[Colour]:
    """Colours on the middle stretch of the bone a->b as the screen projects it."""
    pts = project(joints, rect, **kw)
    out = set()
    for f in np.linspace(0.3, 0.7, 5):
        out.add(_colour_at(surface, tuple(pts[a] + f * (pts[b] - pts[a]))))
    return out


def _region(surface: pygame.Surface, rect: pygame.Rect) -> np.ndarray:
    return pygame.surfarray.array3d(surface.subsurface(rect)).copy()


# --- the skeleton projection ---------------------------------------------------------------


def test_mirror_view_puts_the_students_left_on_the_left() -> None:
    rect = (0, 0, 400, 600)
    pts = project(t_pose_joints(), rect)
    assert pts[J.WristLeft, 0] < pts[J.SpineBase, 0] < pts[J.WristRight, 0]
    assert pts[J.Head, 1] < pts[J.SpineBase, 1] < pts[J.AnkleLeft, 1]  # v grows downward
    reflected = project(t_pose_joints(), rect, reflect=True)
    assert reflected[J.WristLeft, 0] > reflected[J.WristRight, 0]


def test_projection_ignores_where_the_body_stands_and_its_size() -> None:
    rect = (10, 20, 400, 600)
    here = project(t_pose_joints(1.75), rect)
    there = project(t_pose_joints(1.75, root_xz_m=(1.2, -0.8)), rect)
    np.testing.assert_allclose(here, there, atol=1e-9)
    small = project(t_pose_joints(1.50), rect)
    tall = project(t_pose_joints(1.95), rect)
    # Scaled from each body's height (the foot joints sit at a fixed 4 cm in capture.poses).
    body = [j for j in range(25) if j not in (J.FootLeft, J.FootRight)]
    np.testing.assert_allclose(small[body], tall[body], atol=1.0)
    assert here[:, 0].min() >= 10 and here[:, 0].max() <= 410  # fits the panel
    assert here[:, 1].min() >= 20 and here[:, 1].max() <= 620


def test_body_height_from_bones_not_pose() -> None:
    assert body_height_m(t_pose_joints(1.62)) == pytest.approx(1.62, rel=1e-6)
    assert body_height_m(standing_pose(1.62)) == pytest.approx(1.62, rel=1e-6)
    crouch = standing_pose(1.8)
    crouch[:, 1] *= 0.6  # squashed: bones shorter, but the fallback keeps a sane size
    assert 0.8 < body_height_m(crouch) < 1.8


def test_missing_joints_project_to_nan() -> None:
    joints = t_pose_joints()
    joints[J.WristLeft] = np.nan
    pts = project(joints, (0, 0, 300, 300))
    assert np.isnan(pts[J.WristLeft]).all()
    assert np.isfinite(pts[J.ElbowLeft]).all()


def test_bones_belong_to_the_scoring_limbs() -> None:
    assert BONE_LIMB[(J.ElbowLeft, J.WristLeft)] == "left_arm"
    assert BONE_LIMB[(J.ShoulderRight, J.ElbowRight)] == "right_arm"
    assert BONE_LIMB[(J.KneeLeft, J.AnkleLeft)] == "left_leg"
    assert BONE_LIMB[(J.AnkleRight, J.FootRight)] == "right_leg"
    assert BONE_LIMB[(J.SpineShoulder, J.ShoulderLeft)] == "torso"
    assert BONE_LIMB[(J.SpineBase, J.HipRight)] == "torso"
    assert BONE_LIMB[(J.Neck, J.Head)] == "torso"
    assert {BONE_LIMB[bone] for bone in DRAWN_BONES} == set(LIMBS)  # every limb is drawn


# --- the practice screen ---------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["beside", "overlay"])
def test_far_off_limb_is_drawn_in_the_warning_colour(layout: str) -> None:
    pct = dict.fromkeys(LIMBS, 95.0)
    pct["left_arm"] = 40.0
    pct["right_leg"] = 80.0
    pct["torso"] = math.nan
    snap = _practice(limb_pct=pct, layout=layout)
    surface = _surface()
    screens.draw(surface, snap)
    student = snap.student_joints
    assert student is not None
    rect = practice_layout(SIZE, layout).student_panel
    for a, b in ((J.ShoulderLeft, J.ElbowLeft), (J.ElbowLeft, J.WristLeft)):
        assert _bone_colours(surface, student, rect, a, b) == {theme.WARNING}
    for a, b in ((J.ShoulderRight, J.ElbowRight), (J.ElbowRight, J.WristRight)):
        assert _bone_colours(surface, student, rect, a, b) == {theme.GOOD}
    assert _bone_colours(surface, student, rect, J.HipLeft, J.KneeLeft) == {theme.GOOD}
    assert _bone_colours(surface, student, rect, J.HipRight, J.KneeRight) == {theme.FAIR}
    assert _bone_colours(surface, student, rect, J.SpineMid, J.SpineShoulder) == {theme.UNKNOWN}


def test_levels_follow_the_numbers() -> None:
    """The same bone changes colour as its limb's number crosses the thresholds."""
    rect = practice_layout(SIZE).student_panel
    seen = []
    for value in (97.0, 82.0, 40.0):
        snap = _practice(limb_pct={**dict.fromkeys(LIMBS, 95.0), "right_arm": value})
        surface = _surface()
        screens.draw(surface, snap)
        assert snap.student_joints is not None
        colours = _bone_colours(surface, snap.student_joints, rect, J.ElbowRight, J.WristRight)
        seen.append(colours)
    assert seen == [{theme.GOOD}, {theme.FAIR}, {theme.WARNING}]


def test_expert_is_neutral_and_reflected_when_mirrored() -> None:
    expert = standing_pose(1.8)
    expert[J.ElbowLeft] = expert[J.ShoulderLeft] + (0.3, 0.0, 0.0)  # left arm out, right down
    expert[J.WristLeft] = expert[J.ShoulderLeft] + (0.55, 0.0, 0.0)
    expert[J.HandLeft] = expert[J.ShoulderLeft] + (0.6, 0.0, 0.0)
    rect = practice_layout(SIZE).expert_panel
    for mirror in (False, True):
        surface = _surface()
        snap = _practice(expert_joints=expert, mirror=mirror)
        screens.draw(surface, snap)
        drawn = _bone_colours(surface, expert, rect, J.ElbowLeft, J.WristLeft, reflect=mirror)
        other = _bone_colours(surface, expert, rect, J.ElbowLeft, J.WristLeft, reflect=not mirror)
        assert drawn == {theme.EXPERT}
        assert theme.EXPERT not in other


def test_missing_joint_leaves_its_bone_undrawn() -> None:
    student = t_pose_joints()
    full = _practice(student_joints=student)
    student_gap = student.copy()
    student_gap[J.WristLeft] = np.nan
    gap = _practice(student_joints=student_gap)
    rect = practice_layout(SIZE).student_panel
    s_full, s_gap = _surface(), _surface()
    screens.draw(s_full, full)
    screens.draw(s_gap, gap)
    assert _bone_colours(s_full, student, rect, J.ElbowLeft, J.WristLeft) == {theme.GOOD}
    assert _bone_colours(s_gap, student, rect, J.ElbowLeft, J.WristLeft) == {theme.PANEL}
    assert _bone_colours(s_gap, student, rect, J.ShoulderLeft, J.ElbowLeft) == {theme.GOOD}


def _meter_fill(pct: float) -> int:
    surface = _surface()
    screens.draw(surface, _practice(similarity_pct=pct))
    meter = practice_layout(SIZE).meter
    row = _region(surface, meter)[:, meter.height // 2]
    return int((row != np.array(theme.TRACK)).any(axis=1).sum())


def test_meter_fill_grows_with_the_similarity() -> None:
    width = practice_layout(SIZE).meter.width
    fills = [_meter_fill(p) for p in (0.0, 30.0, 60.0, 95.0)]
    assert fills[0] == 0
    assert fills == sorted(fills) and len(set(fills)) == 4
    for pct, fill in zip((30.0, 60.0, 95.0), fills[1:], strict=True):
        assert fill == pytest.approx(width * pct / 100.0, abs=1.5)
    assert _meter_fill(math.nan) == 0


def test_meter_colour_is_the_level() -> None:
    meter = practice_layout(SIZE).meter
    for pct, colour in ((95.0, theme.GOOD), (80.0, theme.FAIR), (40.0, theme.WARNING)):
        surface = _surface()
        screens.draw(surface, _practice(similarity_pct=pct))
        assert _colour_at(surface, (meter.left + 3, meter.centery)) == colour


def test_banner_only_when_sensors_are_missing() -> None:
    banner = practice_layout(SIZE).banner
    quiet, lost = _surface(), _surface()
    screens.draw(quiet, _practice())
    screens.draw(lost, _practice(missing_sensors=("left-2", "back-1")))
    quiet_px = _region(quiet, banner).reshape(-1, 3)
    lost_px = _region(lost, banner).reshape(-1, 3)
    assert not (quiet_px == np.array(theme.BANNER)).all(axis=1).any()
    banner_share = (lost_px == np.array(theme.BANNER)).all(axis=1).mean()
    # The warning's colour on the banner's right half, with its text on it; the context
    # line keeps the left half.
    assert 0.3 < banner_share < 0.5


def test_help_bar_is_drawn_at_the_bottom() -> None:
    help_rect = frame_rects(SIZE).help
    with_help, without = _surface(), _surface()
    screens.draw(with_help, _practice(), show_help=True)
    screens.draw(without, _practice(), show_help=False)
    shown = _region(with_help, help_rect)
    assert (_region(without, help_rect) == np.array(theme.BACKGROUND)).all()
    key_caps = (shown.reshape(-1, 3) == np.array(theme.TEXT)).all(axis=1).sum()
    assert key_caps > 500  # five light key caps and the words beside them
    above = pygame.Rect(0, 0, SIZE[0], help_rect.top)
    assert (_region(with_help, above) == _region(without, above)).all()


def test_paused_flag_changes_the_header() -> None:
    header = frame_rects(SIZE).header
    running, paused = _surface(), _surface()
    screens.draw(running, _practice())
    screens.draw(paused, _practice(paused=True))
    assert (_region(running, header) != _region(paused, header)).any()


# --- every screen -----------------------------------------------------------------------------


def _all_snapshots(real: MotionClip) -> list[Snapshot]:
    expert = real.positions_m[40]
    student = real.positions_m[60]
    moments = (
        MomentView(3.3, 4.3, "left_arm", 72.5, expert, student),
        MomentView(5.1, 6.1, "right_leg", 81.0, expert, None, dict.fromkeys(LIMBS, 70.0)),
    )
    return [
        MenuSnapshot("Choose a routine", tuple(f"Routine {i}" for i in range(30)), 17, "Mina"),
        MenuSnapshot("Choose a routine", (), 0, "", "No routines in the library."),
        CalibrationSnapshot(
            "Calibration good",
            True,
            tuple(SensorStatus(f"s{i}", i != 2, f"{i} mm") for i in range(8)),
            "Wave the wand through the whole space.",
            0.35,
        ),
        CalibrationSnapshot("No calibration", False, (), "", None),
        TPoseSnapshot(t_pose_joints(), 0.4, 2.2, "Arms out", {"upper_arm_left": 0.3}),
        TPoseSnapshot(None, 0.0, math.nan, ""),
        CountdownSnapshot("Front kicks", 3, expert),
        CountdownSnapshot("Front kicks", 0),
        _practice(expert_joints=expert, student_joints=student, mirror=True, tempo=0.75),
        _practice(
            student_joints=None,
            similarity_pct=math.nan,
            limb_pct={},
            lag_ms=math.nan,
            layout="overlay",
            paused=True,
            missing_sensors=("front",),
        ),
        ResultsSnapshot(
            "Front kicks",
            True,
            86.2,
            dict.fromkeys(LIMBS, 86.0),
            -120.0,
            64.0,
            moments,
            (70.0, 75.5, 82.0),
            82.0,
        ),
        ResultsSnapshot("Front kicks", False, math.nan, {}, math.nan, math.nan, (), (), None),
        ProgressSnapshot(
            "Mina", "Front kicks", tuple((f"2024-05-{d:02d}", 70.0 + d) for d in range(1, 29))
        ),
        ProgressSnapshot("Mina", "Front kicks", (("2024-05-01", 80.0),)),
        ProgressSnapshot("Mina", "Front kicks", ()),
    ]


@pytest.mark.parametrize("size", [(1280, 720), (640, 360), (1920, 1080)])
def test_every_screen_draws(precog_kicks: MotionClip, size: tuple[int, int]) -> None:
    for snap in _all_snapshots(precog_kicks):
        surface = _surface(size)
        screens.draw(surface, snap)
        mapped = pygame.surfarray.array2d(surface)  # one int per pixel: cheap to count
        background = surface.map_rgb(theme.BACKGROUND)
        assert (mapped != background).mean() > 0.02, type(snap).__name__
        assert len(np.unique(mapped)) > 10, type(snap).__name__  # text and shapes


def test_real_kick_frame_is_drawn_inside_its_panel(precog_kicks: MotionClip) -> None:
    frame = precog_kicks.positions_m[precog_kicks.frame_count // 2]
    rect = practice_layout(SIZE).student_panel
    pts = project(frame, rect)
    known = np.isfinite(pts).all(axis=1)
    assert known.sum() >= 19
    assert (pts[known, 0] >= rect.left).all() and (pts[known, 0] <= rect.right).all()
    assert (pts[known, 1] >= rect.top).all() and (pts[known, 1] <= rect.bottom).all()


def test_unknown_snapshot_type_is_refused() -> None:
    with pytest.raises(TypeError, match="no screen draws"):
        screens.draw(_surface(), object())  # type: ignore[arg-type]


def test_results_limb_bars_are_in_level_colours() -> None:
    pct = {"left_arm": 40.0, "right_arm": 80.0, "left_leg": 95.0, "right_leg": 95.0}
    snap = ResultsSnapshot("r", True, 85.0, pct, 100.0, 70.0, (), (80.0,), 80.0)
    surface = _surface()
    screens.draw(surface, snap)
    rows = results_layout(SIZE).limbs
    expected = {
        "left_arm": theme.WARNING,
        "right_arm": theme.FAIR,
        "left_leg": theme.GOOD,
        "torso": theme.TRACK,  # unknown: an empty bar
    }
    for limb, colour in expected.items():
        bar = rows[limb].bar
        assert _colour_at(surface, (bar.left + 2, bar.centery)) == colour


def test_results_say_how_this_session_compares() -> None:
    assert comparison_lines(85.0, None)[0] == "First session"
    assert comparison_lines(85.0, 80.0)[:2] == ("New best!", "+5.0 points")
    assert comparison_lines(78.5, 80.0) == ("Best: 80.0 %", "1.5 points below it")
    assert comparison_lines(80.01, 80.0) == ("Best: 80.0 %", "level with your best")


def test_progress_summary() -> None:
    days = (("2024-05-01", 70.0), ("2024-05-02", 84.5), ("2024-05-03", 80.0))
    assert summary_line(days) == (
        "3 days   best 84.5 % on 2024-05-02   +10.0 points since the first day"
    )
    assert summary_line((("2024-05-01", math.nan),)) == "1 days, no score yet"
    one = summary_line((("2024-05-01", 70.0),))
    assert one.startswith("1 day   best 70") and "points" not in one


def test_numbers_read_as_their_level() -> None:
    assert fmt_pct(74.6) == "74 %"  # a warning never reads as 75
    assert fmt_pct(84.3, 1) == "84.3 %"
    assert fmt_pct(math.nan) == "--"
    assert fmt_lag(240.0) == "240 ms late"
    assert fmt_lag(-120.0) == "120 ms early"
    assert fmt_lag(5.0) == "on time"


def test_long_title_is_cut_to_fit() -> None:
    snap = dataclasses.replace(_practice(), routine_title="A very long routine name " * 10)
    surface = _surface()
    screens.draw(surface, snap)  # must not spill over the clock at the right
    header = frame_rects(SIZE).header
    clock = _region(surface, pygame.Rect(header.right - 200, 0, 200, header.height))
    assert (clock == np.array(theme.TEXT)).all(axis=2).any()


@pytest.mark.parametrize("size", [(1280, 720), (1920, 1080)])
def test_the_practice_screen_shows_the_context_and_stops_its_clock_at_the_end(
    size: tuple[int, int], monkeypatch: pytest.MonkeyPatch
) -> None:
    drawn = _texts_drawn(monkeypatch)
    context = "Part 2 of 3: front kick, left leg - other side - rep 2 of 3 - half speed"
    running = _practice(context=context, time_s=20.0, duration_s=34.6)
    screens.draw(_surface(size), running)
    assert context in drawn and "20.0 / 34.6 s" in drawn and "FINISHED" not in drawn
    drawn.clear()
    ended = _practice(context="Finished", time_s=35.6, duration_s=34.6, finished=True)
    screens.draw(_surface(size), ended)
    assert "34.6 / 34.6 s" in drawn and "FINISHED" in drawn  # no clock past the end
    assert not any(t.startswith("35.6") for t in drawn)
    drawn.clear()
    lost = _practice(context=context, missing_sensors=("left-2",))
    screens.draw(_surface(size), lost)
    assert context in drawn and any(t.startswith("Sensor lost: left-2") for t in drawn)


def test_the_history_chart_with_one_session_is_one_bar_and_promises_no_line(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from trainer.ui.screens.results import results_layout
    from trainer.ui.snapshots import ResultsSnapshot

    drawn = _texts_drawn(monkeypatch)
    first = ResultsSnapshot(
        "Kicks", True, 86.2, dict.fromkeys(LIMBS, 86.0), 0.0, 90.0, (), (), None
    )
    surface = _surface()
    screens.draw(surface, first)
    assert "Your first session" in drawn and not any("dashed" in t for t in drawn)
    history = _region(surface, results_layout(SIZE).history)
    bar = (history == np.array(theme.level_colour(86.2))).all(axis=2)  # (x, y)
    columns = np.flatnonzero(bar.any(axis=1))
    assert 0 < columns.size < history.shape[0] / 5  # one bar of six at least, not a wall


def _texts_drawn(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    drawn: list[str] = []
    real = theme.Theme.render

    def render(self: theme.Theme, text: str, *args: object, **kw: object) -> pygame.Surface:
        drawn.append(text)
        return real(self, text, *args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(theme.Theme, "render", render)
    return drawn


def test_the_tpose_screen_says_its_instruction_once_and_whether_the_pose_is_accepted(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from trainer.ui.snapshots import TPoseSnapshot

    drawn = _texts_drawn(monkeypatch)
    message = "Stand facing the screen, arms out to the sides"
    screens.draw(_surface(), TPoseSnapshot(t_pose_joints(1.7), 0.5, 1.0, message, None, False))
    assert "T-pose" in drawn and drawn.count(message) == 1
    assert "Hold it: not all of you is seen yet" in drawn and "Pose accepted" not in drawn
    drawn.clear()
    screens.draw(_surface(), TPoseSnapshot(t_pose_joints(1.7), 1.0, 0.0, message, None, True))
    assert "Pose accepted" in drawn


def test_the_countdown_shows_the_student_beside_the_start_pose(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from trainer.ui.snapshots import CountdownSnapshot

    drawn = _texts_drawn(monkeypatch)
    surface = _surface()
    snap = CountdownSnapshot("Kicks", 2, standing_pose(1.8), t_pose_joints(1.65))
    screens.draw(surface, snap)
    assert "You" in drawn and "Start pose" in drawn
    pixels = pygame.surfarray.array3d(surface).reshape(-1, 3)
    assert (pixels == np.array(theme.GOOD)).all(axis=1).sum() > 500  # the student drawn


def test_the_calibration_screen_names_sensors_as_people_read_them(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from trainer.ui.snapshots import CalibrationSnapshot, SensorStatus

    drawn = _texts_drawn(monkeypatch)
    sensors = (
        SensorStatus("front", True, "good: reference"),
        SensorStatus("front_left", True, "x"),
    )
    screens.draw(_surface(), CalibrationSnapshot("calibration good", True, sensors, ""))
    assert "Front left" in drawn and "front_left" not in drawn


def test_the_coming_move_is_shown_with_its_name_and_not_once_finished(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    drawn = _texts_drawn(monkeypatch)
    coming = dict(next_joints=t_pose_joints(1.8), next_name="front kick, left leg", next_in_s=2.4)
    screens.draw(_surface(), _practice(**coming))
    assert "Next in 2.4 s" in drawn and "front kick, left leg" in " ".join(drawn)
    drawn.clear()
    screens.draw(_surface(), _practice(**coming, finished=True))
    assert not any(t.startswith("Next") for t in drawn)
    drawn.clear()
    screens.draw(_surface(), _practice(next_joints=t_pose_joints(1.8), next_in_s=1.0))
    assert "Coming up" in drawn


def _cap_height_px(size_px: int) -> int:
    """The drawn height of a capital H in pygame's default font at ``size_px``."""
    glyph = pygame.font.Font(None, size_px).render("H", True, (255, 255, 255))
    rows = np.flatnonzero((pygame.surfarray.array3d(glyph)[..., 0] > 127).any(axis=0))
    return int(rows.max() - rows.min() + 1)


def test_every_label_has_capitals_of_24_px_at_1080p(
    precog_kicks: MotionClip, monkeypatch: pytest.MonkeyPatch
) -> None:
    used: set[int] = set()
    real = theme.Theme.render

    def render(
        self: theme.Theme, text: str, size: str, *args: object, **kw: object
    ) -> pygame.Surface:
        if text.strip():
            used.add(self.sizes[size])
        return real(self, text, size, *args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(theme.Theme, "render", render)
    snaps = [*_all_snapshots(precog_kicks), _practice(paused=True, gesture_progress=0.5)]
    for snap in snaps:
        screens.draw(_surface((1920, 1080)), snap)
    assert used and min(_cap_height_px(px) for px in used) >= 24, sorted(used)


@pytest.mark.parametrize("layout", ["beside", "overlay"])
@pytest.mark.parametrize("view", ["front", "side"])
def test_the_student_fills_55_percent_of_the_height_at_1080p(layout: str, view: str) -> None:
    from trainer.ui.skeleton_view import HEAD_RADIUS_M, fit

    rect = practice_layout((1920, 1080), layout).student_panel
    pose = standing_pose(1.75)
    pts = project(pose, rect, view=view)
    head_top = pts[J.Head, 1] - HEAD_RADIUS_M * fit(pose, rect, view=view)[0]
    drawn = np.nanmax(pts[:, 1]) - head_top
    assert drawn >= 0.55 * 1080
    # and all of it inside its panel
    assert head_top >= rect.top and np.nanmax(pts[:, 1]) <= rect.bottom
