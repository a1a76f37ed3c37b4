"""The session report, the progress page and the dashboard: pages, charts, privacy, CLI."""

from __future__ import annotations

import json
import math
import re
import stat
from dataclasses import replace
from datetime import UTC, date, datetime, timedelta
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from capture.poses import t_pose_joints
from capture.skeleton import Joint as J
from scoring.features import FEATURE_NAMES
from trainer.cli import main
from trainer.errors import UserError
from trainer.progress.dashboard import write_dashboard
from trainer.progress.files import PAGE_NAME, claim_folder, slug
from trainer.progress.html import esc
from trainer.progress.progress_page import write_progress_report
from trainer.progress.session_page import write_session_report
from trainer.progress.stats import parse_week, weakest_limb, week_label
from trainer.progress.store import (
    ProgressStore,
    SessionEntry,
    SessionNotFoundError,
    UnknownStudentError,
    WorstMomentRecord,
)
from trainer.score_levels import UNKNOWN, level_of, shown_pct

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
NASTY = '<b>Kim & "Lee"</b>'
# The week the synthetic data lives in: Monday 2024-05-06 to Sunday 2024-05-12.
MONDAY = date(2024, 5, 6)
TODAY = date(2024, 5, 12)


def _moment(rng: np.random.Generator, start_s: float, limb: str) -> WorstMomentRecord:
    expert = t_pose_joints(1.72)
    student = t_pose_joints(1.65) + rng.normal(0.0, 0.02, (25, 3))
    student[J.WristLeft] += (0.1, -0.35, 0.1)  # the left arm hangs low
    student[J.ThumbRight] = np.nan
    return WorstMomentRecord(
        start_s, start_s + 1.0, limb, 78.0 + start_s / 10, expert.tolist(), student.tolist()
    )


def make_entry(
    rng: np.random.Generator,
    student: str,
    routine: tuple[str, str],
    start: datetime,
    level: float,
    complete: bool = True,
) -> SessionEntry:
    """A plausible session: limbs scattered about ``level``, the left arm weakest."""
    limbs = {
        k: float(np.clip(level + rng.normal(0, 1.5) - (6 if k == "left_arm" else 0), 0, 100))
        for k in FEATURE_NAMES
    }
    length = 60 if complete else 25
    timeline = tuple(
        (float(t), float(np.clip(level + 4 * math.sin(t / 7) + rng.normal(0, 1), 0, 100)))
        for t in range(length)
    )
    return SessionEntry(
        student=student,
        routine_id=routine[0],
        routine_title=routine[1],
        started_at=start,
        ended_at=start + timedelta(seconds=length + 5),
        complete=complete,
        overall_pct=float(np.mean(list(limbs.values()))),
        per_limb_pct=limbs,
        lag_ms=float(rng.normal(200, 60)),
        timing_score_pct=float(np.clip(rng.normal(88, 5), 0, 100)),
        tempo_ratio=float(rng.normal(1.0, 0.04)),
        mirror=False,
        practice_tempo=1.0,
        recording=None,
        worst_moments=tuple(_moment(rng, s, "left_arm") for s in (4.0, 11.0, 20.0)),
        timeline=timeline,
    )


TAEGEUK = ("taegeuk-1", "Taegeuk Il Jang")
SALSA = ("salsa-basic", "Salsa basic step")


def build_store(data_dir: Path) -> dict[str, int]:
    """Three students over two weeks (the week of MONDAY and the one before), one idle.

    Returns named session ids.
    """
    rng = np.random.default_rng(7)
    ids: dict[str, int] = {}
    with ProgressStore.open(data_dir) as store:
        # Kim: taegeuk every day of the previous week and this one, improving; salsa twice.
        for day in range(-7, 5):
            start = datetime.combine(MONDAY + timedelta(days=day), datetime.min.time(), UTC)
            start += timedelta(hours=17)
            level = 84.0 + 0.8 * (day + 7)
            sid = store.add_session(make_entry(rng, "Kim", TAEGEUK, start, level))
            ids[f"kim-{day}"] = sid
            if day in (1, 3):
                store.add_session(
                    make_entry(rng, "Kim", TAEGEUK, start + timedelta(hours=1), level - 3)
                )
                store.add_session(
                    make_entry(rng, "Kim", SALSA, start + timedelta(hours=2), 86.0 + day)
                )
        ids["kim-stopped"] = store.add_session(
            make_entry(rng, "Kim", TAEGEUK, start + timedelta(hours=3), 70.0, complete=False)
        )
        # The awkward name: one session this week only (one point everywhere).
        start = datetime(2024, 5, 8, 10, 0, tzinfo=UTC)
        ids["nasty"] = store.add_session(make_entry(rng, NASTY, SALSA, start, 88.0))
        # Lee: sessions only in the previous week; idle this week.
        start = datetime(2024, 5, 1, 9, 0, tzinfo=UTC)
        ids["lee"] = store.add_session(make_entry(rng, "Lee", TAEGEUK, start, 90.0))
    return ids


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, int]]:
    data = tmp_path_factory.mktemp("reports") / "data"
    return data, build_store(data)


@pytest.fixture()
def store(built: tuple[Path, dict[str, int]]) -> ProgressStore:
    with ProgressStore.open(built[0]) as s:
        yield s  # type: ignore[misc]


class _Page(HTMLParser):
    """The images, text and scripts of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[str] = []
        self.alts: list[str] = []
        self.scripts = 0
        self.text: list[str] = []
        self.tags: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        values = dict(attrs)
        if tag == "img":
            self.images.append(values["src"] or "")
            self.alts.append(values.get("alt") or "")
        if tag == "script":
            self.scripts += 1

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def parse(path: Path) -> _Page:
    p = _Page()
    p.feed(path.read_text(encoding="utf-8"))
    return p


def check_images(page_path: Path, parsed: _Page) -> None:
    """Every image is a plain file name beside the page and a PNG that decodes."""
    folder = page_path.parent
    for name in parsed.images:
        assert "/" not in name and name.endswith(".png")
        data = (folder / name).read_bytes()
        assert data.startswith(PNG_MAGIC)
        with Image.open(folder / name) as img:
            img.load()
            assert img.format == "PNG" and img.width >= 300 and img.height >= 200
            # A chart, not a blank canvas: more than a handful of colours.
            colours = img.convert("RGB").getcolors(maxcolors=1_000_000)
            assert colours is not None and len(colours) > 20
    pngs = sorted(p.name for p in folder.glob("*.png"))
    assert pngs == sorted(parsed.images), "every chart written is on the page"


# ----------------------------------------------------------------------------- session


def test_session_report_has_everything(store: ProgressStore, built, tmp_path: Path) -> None:
    ids = built[1]
    page_path = write_session_report(store, ids["kim-4"], tmp_path / "out")
    assert page_path == tmp_path / "out" / f"session-{ids['kim-4']}" / PAGE_NAME
    parsed = parse(page_path)
    text = " ".join(parsed.text)
    entry = store.session(ids["kim-4"])
    assert "Taegeuk Il Jang" in text and "Kim" in text
    assert shown_pct(entry.overall_pct) in text
    for limb in FEATURE_NAMES:
        assert shown_pct(entry.per_limb_pct[limb]) in text
    assert f"{abs(entry.lag_ms):.0f} ms late" in text  # type: ignore[arg-type]
    assert shown_pct(entry.timing_score_pct) in text
    assert sorted(parsed.images) == sorted(
        ["limbs.png", "timeline.png", "moment-1.png", "moment-2.png", "moment-3.png", "history.png"]
    )
    check_images(page_path, parsed)
    # Compared with the earlier sessions of the routine (not Lee's, not salsa).
    earlier = [e for e in store.sessions("Kim", "taegeuk-1") if e.started_at < entry.started_at]
    assert f"{len(earlier)} (" in text
    best_before = max(e.overall_pct for e in earlier if e.complete)  # type: ignore[type-var]
    assert shown_pct(best_before) in text
    assert f"{entry.overall_pct - best_before:+.1f} points" in text  # type: ignore[operator]
    assert stat.S_IMODE(page_path.parent.stat().st_mode) == 0o700


def test_first_session_and_stopped_session_say_so(store: ProgressStore, built, tmp_path) -> None:
    ids = built[1]
    first = write_session_report(store, ids["kim--7"], tmp_path)
    assert "first session of this routine" in first.read_text()
    assert "history.png" not in first.read_text()
    stopped = write_session_report(store, ids["kim-stopped"], tmp_path)
    assert "stopped early" in stopped.read_text()


def test_session_report_draws_what_is_there_only(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    with ProgressStore.open(tmp_path / "d") as s:
        bare = make_entry(rng, "Solo", TAEGEUK, datetime(2024, 5, 6, 9, tzinfo=UTC), 90.0)
        bare = replace(
            bare, worst_moments=(), timeline=(), per_limb_pct={}, overall_pct=None, lag_ms=None
        )
        sid = s.add_session(bare)
        page_path = write_session_report(s, sid, tmp_path / "out")
    parsed = parse(page_path)
    text = " ".join(parsed.text)
    assert parsed.images == []
    assert "No limb could be scored" in text and "No score was recorded" in text
    assert "No worst moments" in text and "not measured" in text


def test_unknown_session_is_a_clear_error(store: ProgressStore, tmp_path: Path) -> None:
    with pytest.raises(SessionNotFoundError, match="no session 999"):
        write_session_report(store, 999, tmp_path / "out")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_reports_are_never_overwritten(store: ProgressStore, built, tmp_path: Path) -> None:
    sid = built[1]["kim-0"]
    one = write_session_report(store, sid, tmp_path)
    first_bytes = one.read_bytes()
    two = write_session_report(store, sid, tmp_path)
    three = write_session_report(store, sid, tmp_path)
    assert [p.parent.name for p in (one, two, three)] == [
        f"session-{sid}",
        f"session-{sid}-2",
        f"session-{sid}-3",
    ]
    assert one.read_bytes() == first_bytes
    (tmp_path / "dashboard-2024-W19").write_text("a file of the user's")
    page_path = write_dashboard(store, tmp_path, week="2024-W19")
    assert page_path.parent.name == "dashboard-2024-W19-2"
    assert (tmp_path / "dashboard-2024-W19").read_text() == "a file of the user's"


def test_a_failed_report_leaves_no_folder(store: ProgressStore, built, tmp_path, monkeypatch):
    import trainer.progress.charts as charts

    def broken(*_a: object, **_k: object) -> None:
        raise RuntimeError("disk full")

    monkeypatch.setattr(charts, "timeline", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        write_session_report(store, built[1]["kim-2"], tmp_path)
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- escaping


def test_names_are_escaped_everywhere(store: ProgressStore, built, tmp_path: Path) -> None:
    pages = [
        write_session_report(store, built[1]["nasty"], tmp_path),
        write_progress_report(store, NASTY.upper(), tmp_path, weeks=2, today=TODAY),
        write_dashboard(store, tmp_path, week="2024-W19"),
    ]
    for page_path in pages:
        html_text = page_path.read_text()
        assert NASTY not in html_text and "<b>" not in html_text
        assert esc(NASTY) in html_text  # &lt;b&gt;Kim &amp; &quot;Lee&quot;&lt;/b&gt;
        parsed = parse(page_path)
        assert "b" not in parsed.tags and parsed.scripts == 1
        assert NASTY in " ".join(parsed.text)  # shown as typed
        check_images(page_path, parsed)
    assert pages[1].parent.name == "progress-b-kim-lee-b-2024-05-12"


def test_slug_and_levels() -> None:
    assert slug("Ånne-Marie O'Neil") == "anne-marie-o-neil"
    assert slug("金") == "student"
    assert [level_of(v).word for v in (95.0, 90.0, 85.0, 49.9)] == [
        "good",
        "good",
        "fair",
        "work on it",
    ]
    assert level_of(None) is UNKNOWN and level_of(math.nan) is UNKNOWN


# ----------------------------------------------------------------------------- progress


def test_progress_page(store: ProgressStore, tmp_path: Path) -> None:
    page_path = write_progress_report(store, "kim", tmp_path, weeks=2, today=TODAY)
    parsed = parse(page_path)
    text = " ".join(parsed.text)
    assert "Progress: Kim" in text and "2024-04-29 to 2024-05-12" in text
    assert sorted(parsed.images) == [
        "best-per-day.png",
        "limbs-1.png",
        "limbs-2.png",
        "sessions-per-day.png",
    ]
    check_images(page_path, parsed)
    kim = store.sessions("Kim")
    assert f"{len(kim)} sessions ({sum(e.complete for e in kim)} complete) on 12 days" in text
    # Taegeuk on 12 days: the first and latest day's best are in the routine table.
    bests = store.best_per_day("Kim", "taegeuk-1")
    assert len(bests) == 12
    assert shown_pct(bests[0].best.overall_pct) in text
    assert shown_pct(bests[-1].best.overall_pct) in text
    assert "left arm" in text  # the weakest limb by construction


def test_progress_with_one_session_and_with_none(store: ProgressStore, tmp_path: Path) -> None:
    one = write_progress_report(store, NASTY, tmp_path, weeks=1, today=TODAY)
    text = one.read_text()
    assert "Only one day with a complete session so far" in text
    check_images(one, parse(one))
    idle = write_progress_report(store, "Lee", tmp_path, weeks=1, today=TODAY)
    parsed = parse(idle)
    assert parsed.images == []
    assert "No sessions in these 1 weeks. The latest session was on 2024-05-01" in " ".join(
        parsed.text
    )


def test_progress_unknown_student(store: ProgressStore, tmp_path: Path) -> None:
    with pytest.raises(UnknownStudentError, match="no student 'Park'"):
        write_progress_report(store, "Park", tmp_path, today=TODAY)
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- dashboard


def test_dashboard_of_a_week(store: ProgressStore, tmp_path: Path) -> None:
    page_path = write_dashboard(store, tmp_path, week="2024-W19")
    parsed = parse(page_path)
    text = " ".join(parsed.text)
    assert "Week 2024-W19" in text and "Monday 06 May 2024" in text
    assert "3 students; " in text and "by 2 of them" in text
    assert sorted(parsed.images) == ["sessions.png", "student-1.png", "student-2.png"]
    check_images(page_path, parsed)
    week = store.sessions(
        "Kim",
        since=datetime(2024, 5, 6, tzinfo=UTC),
        until=datetime(2024, 5, 13, tzinfo=UTC),
    )
    assert f"{sum(e.complete for e in week)} of {len(week)}" in text
    # Taegeuk: this week's best against the best of the week before (W18).
    this = max(e.overall_pct for e in week if e.complete and e.routine_id == "taegeuk-1")
    before = store.sessions("Kim", "taegeuk-1", until=datetime(2024, 5, 6, tzinfo=UTC))
    then = max(e.overall_pct for e in before if e.complete)  # type: ignore[type-var]
    assert f"{this - then:+.1f} points since 2024-W18" in text  # type: ignore[operator]
    assert "first week" in text  # the awkward name's salsa
    weak = weakest_limb(week)
    assert weak is not None and weak.limb == "left_arm"
    assert shown_pct(weak.mean_pct) in text
    assert "no sessions" in text  # Lee, idle this week


def test_empty_week_and_empty_store(store: ProgressStore, tmp_path: Path) -> None:
    quiet = write_dashboard(store, tmp_path, week="2023-W02")
    parsed = parse(quiet)
    assert parsed.images == []
    assert "No sessions this week." in " ".join(parsed.text)
    with ProgressStore.open(tmp_path / "fresh") as fresh:
        empty = write_dashboard(fresh, tmp_path, today=TODAY)
        assert empty.parent.name == "dashboard-2024-W19"
        assert "No students in the progress store yet." in empty.read_text()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("2024-19", "expected an ISO week as YYYY-Www"),
        ("2024-W7", "expected an ISO week"),
        ("W19", "expected an ISO week"),
        ("2024-W53", "2024 has ISO weeks 01 to 52"),
        ("2024-W00", "2024 has ISO weeks 01 to 52"),
    ],
)
def test_bad_weeks(text: str, message: str) -> None:
    with pytest.raises(UserError, match=message):
        parse_week(text)


def test_weeks() -> None:
    assert parse_week("2020-W53") == date(2020, 12, 28)
    assert parse_week(" 2024-W01 ") == date(2024, 1, 1)
    assert week_label(date(2021, 1, 3)) == "2020-W53"


# ----------------------------------------------------------------------------- CLI


def test_cli_commands(built, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, ids = built
    out = tmp_path / "out"
    assert main(["report", str(ids["kim-3"]), "--data-dir", str(data), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    path = Path(re.search(r"session report: (\S+)", printed).group(1))  # type: ignore[union-attr]
    assert path.is_file() and path.parent.parent == out
    assert stat.S_IMODE(out.stat().st_mode) == 0o700

    assert main(["progress", "--student", "KIM", "--weeks", "1", "--data-dir", str(data)]) == 0
    printed = capsys.readouterr().out
    path = Path(re.search(r"progress page: (\S+)", printed).group(1))  # type: ignore[union-attr]
    assert path.parent.parent == data / "reports" and path.is_file()

    assert (
        main(["dashboard", "--week", "2024-W19", "--data-dir", str(data), "--out", str(out)]) == 0
    )
    assert "dashboard: " in capsys.readouterr().out
    # --json: where the page went, for scripts.
    argv = ["report", str(ids["kim-3"]), "--json", "--data-dir", str(data), "--out", str(out)]
    assert main(argv) == 0
    said = json.loads(capsys.readouterr().out)
    assert Path(said["page"]).is_file() and said["session_id"] == ids["kim-3"]
    argv = ["dashboard", "--week", "2024-W19", "--json", "--data-dir", str(data), "--out", str(out)]
    assert main(argv) == 0
    assert Path(json.loads(capsys.readouterr().out)["page"]).is_file()
    assert main(["dashboard", "--csv", "--json", "--data-dir", str(data)]) == 1
    assert "give one of them" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["report", "999"], "no session 999"),
        (["progress", "--student", "Nobody"], "no student 'Nobody'"),
        (["progress", "--student", "Kim", "--weeks", "0"], "--weeks 0"),
        (["dashboard", "--week", "2024/19"], "expected an ISO week as YYYY-Www"),
    ],
)
def test_cli_errors(built, argv: list[str], message: str, capsys) -> None:
    assert main([*argv, "--data-dir", str(built[0])]) == 1
    err = capsys.readouterr().err
    assert err.startswith("dojo: error: ") and message in err and err.count("\n") == 1


def test_cli_without_a_store_creates_nothing(tmp_path: Path, capsys) -> None:
    assert main(["dashboard", "--data-dir", str(tmp_path / "none")]) == 1
    assert "no progress store" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()


def test_cli_warns_about_an_open_data_folder(tmp_path: Path, capsys) -> None:
    data = tmp_path / "open"
    data.mkdir(mode=0o755)
    data.chmod(0o755)
    ProgressStore.open(data).close()
    assert main(["dashboard", "--data-dir", str(data), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert f"dojo: warning: {data} can be read by other users (mode 0755)" in err


def test_claim_folder_refuses_a_file_as_out(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(UserError, match="not a folder"):
        claim_folder(tmp_path / "file", "session-1")
