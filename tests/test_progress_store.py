"""The progress store: round trips, private files, best per day, errors, sessions kept."""

from __future__ import annotations

import math
import os
import sqlite3
import stat
import threading
from dataclasses import replace
from datetime import UTC, date, datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest

from capture.poses import t_pose_joints
from capture.skeleton import Joint as J
from scoring.features import FEATURE_NAMES
from trainer.progress.store import (
    DB_NAME,
    MAX_NAME_CHARS,
    STORE_VERSION,
    InvalidSessionError,
    ProgressError,
    ProgressStore,
    SessionEntry,
    SessionNotFoundError,
    UnknownStudentError,
    WorstMomentRecord,
    best_by_day,
    clean_student_name,
)

T0 = datetime(2024, 5, 6, 17, 0, tzinfo=UTC)  # a Monday


def entry(
    student: str = "Kim",
    routine: str = "taegeuk-1",
    start: datetime = T0,
    overall: float | None = 90.0,
    complete: bool = True,
    **changes: object,
) -> SessionEntry:
    base = SessionEntry(
        student=student,
        routine_id=routine,
        routine_title=f"Routine {routine}",
        started_at=start,
        ended_at=start + timedelta(seconds=95),
        complete=complete,
        overall_pct=overall,
        per_limb_pct={k: (overall or 80.0) - i for i, k in enumerate(FEATURE_NAMES)},
        lag_ms=180.0,
        timing_score_pct=92.0,
        tempo_ratio=0.97,
        mirror=False,
        practice_tempo=1.0,
        recording="/data/sessions/kim.mcap",
    )
    return replace(base, **changes)  # type: ignore[arg-type]


def moment(start_s: float = 3.0) -> WorstMomentRecord:
    expert = t_pose_joints()
    student = expert.copy()
    student[J.WristLeft] += (0.0, -0.3, 0.1)
    student[J.HandTipLeft] = np.nan  # not seen
    return WorstMomentRecord(
        start_s=start_s,
        end_s=start_s + 1.0,
        limb="left_arm",
        similarity_pct=81.5,
        expert_joints=expert.tolist(),
        student_joints=student.tolist(),
    )


@pytest.fixture()
def store(tmp_path: Path) -> ProgressStore:
    with ProgressStore.open(tmp_path / "data") as s:
        yield s  # type: ignore[misc]


# ----------------------------------------------------------------------------- files


def test_creates_a_private_folder_and_file(tmp_path: Path) -> None:
    data = tmp_path / "new" / "dojo"
    with ProgressStore.open(data) as s:
        s.add_session(entry())
        assert s.warnings == ()
    assert stat.S_IMODE(data.stat().st_mode) == 0o700
    assert stat.S_IMODE((data / DB_NAME).stat().st_mode) == 0o600


def test_an_existing_open_folder_is_left_alone_with_a_warning(tmp_path: Path) -> None:
    data = tmp_path / "shared"
    data.mkdir()
    os.chmod(data, 0o755)
    with ProgressStore.open(data) as s:
        assert len(s.warnings) == 1 and "0755" in s.warnings[0] and str(data) in s.warnings[0]
    assert stat.S_IMODE(data.stat().st_mode) == 0o755
    assert stat.S_IMODE((data / DB_NAME).stat().st_mode) == 0o600
    os.chmod(data, 0o700)
    with ProgressStore.open(data) as s:
        assert s.warnings == ()


def test_a_loose_database_file_is_made_private(tmp_path: Path) -> None:
    with ProgressStore.open(tmp_path) as s:
        s.add_session(entry())
    os.chmod(tmp_path / DB_NAME, 0o644)
    with ProgressStore.open(tmp_path) as s:
        assert len(s.sessions()) == 1
    assert stat.S_IMODE((tmp_path / DB_NAME).stat().st_mode) == 0o600


def test_default_folder_follows_the_data_dir_variable(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("DOJO_DATA_DIR", str(tmp_path / "env"))
    with ProgressStore.open() as s:
        assert s.path == tmp_path / "env" / DB_NAME
    assert (tmp_path / "env" / DB_NAME).is_file()


def test_open_without_create_makes_nothing(tmp_path: Path) -> None:
    with pytest.raises(ProgressError, match="no progress store"):
        ProgressStore.open(tmp_path / "none", create=False)
    assert not (tmp_path / "none").exists()


def test_unknown_version_and_foreign_files_are_refused(tmp_path: Path) -> None:
    with ProgressStore.open(tmp_path / "a") as s:
        s.add_session(entry())
    db = sqlite3.connect(tmp_path / "a" / DB_NAME)
    db.execute(f"PRAGMA user_version = {STORE_VERSION + 1}")
    db.commit()
    db.close()
    with pytest.raises(ProgressError, match=f"version {STORE_VERSION + 1}"):
        ProgressStore.open(tmp_path / "a")

    (tmp_path / "b").mkdir()
    other = sqlite3.connect(tmp_path / "b" / DB_NAME)
    other.execute("CREATE TABLE something (x)")
    other.commit()
    other.close()
    with pytest.raises(ProgressError, match="not a progress store"):
        ProgressStore.open(tmp_path / "b")

    (tmp_path / "c").mkdir()
    (tmp_path / "c" / DB_NAME).write_bytes(b"this is not sqlite at all" * 40)
    with pytest.raises(ProgressError, match="not a usable progress store"):
        ProgressStore.open(tmp_path / "c")


# ----------------------------------------------------------------------------- round trip


def test_round_trip_keeps_every_field(store: ProgressStore) -> None:
    original = entry(
        worst_moments=(moment(3.0), moment(7.5)),
        timeline=((0.0, 95.0), (1.0, math.nan), (2.0, 88.25)),
        per_limb_pct={"left_arm": 81.0, "right_arm": None, "torso": 97.5},
        lag_ms=None,
        mirror=True,
        practice_tempo=0.75,
        recording=None,
    )
    sid = store.add_session(original)
    back = store.session(sid)
    assert back.session_id == sid
    assert back.started_at == original.started_at and back.started_at.tzinfo is not None
    assert back.per_limb_pct == {
        "left_arm": 81.0,
        "right_arm": None,
        "left_leg": None,
        "right_leg": None,
        "torso": 97.5,
    }
    assert (back.lag_ms, back.mirror, back.practice_tempo, back.recording) == (
        None,
        True,
        0.75,
        None,
    )
    assert back.timeline[0] == (0.0, 95.0) and math.isnan(back.timeline[1][1])
    assert back.timeline[2] == (2.0, 88.25)
    assert len(back.worst_moments) == 2
    m = back.worst_moments[0]
    want = moment(3.0)
    assert (m.start_s, m.end_s, m.limb, m.similarity_pct) == (3.0, 4.0, "left_arm", 81.5)
    np.testing.assert_array_equal(np.array(m.student_joints), np.array(want.student_joints))
    assert math.isnan(m.student_joints[J.HandTipLeft][0])
    compare = replace(back, session_id=None, worst_moments=(), timeline=())
    assert compare == replace(
        original, worst_moments=(), timeline=(), per_limb_pct=back.per_limb_pct
    )


def test_times_in_another_zone_are_stored_as_utc(store: ProgressStore) -> None:
    seoul = timezone(timedelta(hours=9))
    start = datetime(2024, 5, 7, 2, 30, tzinfo=seoul)  # 2024-05-06 17:30 UTC
    sid = store.add_session(entry(start=start))
    back = store.session(sid)
    assert back.started_at == start and back.started_at.utcoffset() == timedelta(0)
    assert back.started_at.date() == date(2024, 5, 6)


def test_numpy_numbers_are_accepted(store: ProgressStore) -> None:
    sid = store.add_session(entry(overall=np.float64(91.25), lag_ms=np.float32(-40.0)))
    back = store.session(sid)
    assert back.overall_pct == 91.25 and back.lag_ms == -40.0


def test_ids_rise_and_a_stored_entry_cannot_be_added_again(store: ProgressStore) -> None:
    ids = [store.add_session(entry(start=T0 + timedelta(minutes=i))) for i in range(3)]
    assert ids == sorted(ids) and len(set(ids)) == 3
    with pytest.raises(InvalidSessionError, match=f"already stored as session {ids[0]}"):
        store.add_session(store.session(ids[0]))
    assert len(store.sessions()) == 3


def test_sessions_are_never_changed_or_deleted(tmp_path: Path) -> None:
    with ProgressStore.open(tmp_path) as s:
        sid = s.add_session(entry())
    db = sqlite3.connect(tmp_path / DB_NAME)
    with pytest.raises(sqlite3.DatabaseError, match="never changed or deleted"):
        db.execute("UPDATE sessions SET overall_pct = 100 WHERE id = ?", (sid,))
    with pytest.raises(sqlite3.DatabaseError, match="never changed or deleted"):
        db.execute("DELETE FROM sessions")
    db.close()
    with ProgressStore.open(tmp_path) as s:
        assert s.session(sid).overall_pct == 90.0


def test_a_failed_write_leaves_nothing_behind(store: ProgressStore) -> None:
    store.add_session(entry())
    with pytest.raises(InvalidSessionError):
        store.add_session(entry(student="Newcomer", overall=140.0))
    assert store.students() == ["Kim"]
    assert len(store.sessions()) == 1


def test_writers_in_several_threads_keep_every_session(tmp_path: Path) -> None:
    ProgressStore.open(tmp_path).close()
    errors: list[BaseException] = []

    def write(worker: int) -> None:
        try:
            with ProgressStore.open(tmp_path) as s:
                for i in range(5):
                    s.add_session(entry(student=f"s{worker}", start=T0 + timedelta(minutes=i)))
        except BaseException as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(w,)) for w in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    with ProgressStore.open(tmp_path) as s:
        assert len(s.sessions()) == 20
        assert len({e.session_id for e in s.sessions()}) == 20


# ----------------------------------------------------------------------------- checks


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"overall_pct": 101.0}, "overall_pct must be a percentage"),
        ({"overall_pct": math.inf}, "overall_pct must be finite"),
        ({"timing_score_pct": -1.0}, "timing_score_pct"),
        ({"per_limb_pct": {"left_wing": 90.0}}, "unknown limb"),
        ({"started_at": datetime(2024, 5, 6, 17, 0)}, "timezone-aware"),
        ({"ended_at": T0 - timedelta(seconds=1)}, "before started_at"),
        ({"practice_tempo": 0.0}, "practice_tempo must be above 0"),
        ({"tempo_ratio": -1.0}, "tempo_ratio"),
        ({"routine_id": "  "}, "routine_id"),
        ({"timeline": ((1.0, 90.0), (0.5, 90.0))}, "times must rise"),
        ({"timeline": ((1.0,),)}, "timeline\\[0\\]"),
        ({"overall_pct": "90"}, "must be a number"),
    ],
)
def test_bad_fields_are_refused_with_their_name(
    store: ProgressStore, changes: dict[str, object], message: str
) -> None:
    with pytest.raises(InvalidSessionError, match=message):
        store.add_session(replace(entry(), **changes))  # type: ignore[arg-type]
    assert store.sessions() == []


def test_bad_worst_moments_are_refused(store: ProgressStore) -> None:
    short = replace(moment(), expert_joints=[[0.0, 0.0, 0.0]] * 19)
    with pytest.raises(InvalidSessionError, match=r"worst_moments\[0\].expert_joints.*\(25, 3\)"):
        store.add_session(entry(worst_moments=(short,)))
    wrong_limb = replace(moment(), limb="tail")
    with pytest.raises(InvalidSessionError, match="limb 'tail'"):
        store.add_session(entry(worst_moments=(wrong_limb,)))
    backwards = replace(moment(), start_s=5.0, end_s=4.0)
    with pytest.raises(InvalidSessionError, match="start_s <= end_s"):
        store.add_session(entry(worst_moments=(backwards,)))


def test_nan_scores_are_stored_as_not_measured(store: ProgressStore) -> None:
    sid = store.add_session(entry(per_limb_pct=dict.fromkeys(FEATURE_NAMES, math.nan)))
    assert set(store.session(sid).per_limb_pct.values()) == {None}


# ----------------------------------------------------------------------------- names


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("", "must not be empty"),
        ("   ", "must not be empty"),
        ("Kim\nLee", "control character"),
        ("Kim\x00", "control character"),
        ("Kim\u202eeeL", "control character"),
        ("x" * (MAX_NAME_CHARS + 1), f"at most {MAX_NAME_CHARS}"),
    ],
)
def test_bad_names_are_refused(store: ProgressStore, name: str, message: str) -> None:
    with pytest.raises(ProgressError, match=message):
        store.add_session(entry(student=name))


def test_names_keep_case_and_match_without_it(store: ProgressStore) -> None:
    assert clean_student_name("  Kim Lee ") == "Kim Lee"
    assert clean_student_name("x" * MAX_NAME_CHARS) == "x" * MAX_NAME_CHARS
    store.add_session(entry(student="Kim Lee"))
    store.add_session(entry(student="KIM LEE", start=T0 + timedelta(hours=1)))
    store.add_session(entry(student="Ånne", start=T0 + timedelta(hours=2)))
    store.add_session(entry(student="ånne", start=T0 + timedelta(hours=3)))
    assert store.students() == ["Kim Lee", "Ånne"]
    assert [e.student for e in store.sessions("kim lee")] == ["Kim Lee", "Kim Lee"]
    assert store.student_name("  kIM lEE") == "Kim Lee"
    assert len(store.sessions("ÅNNE")) == 2


def test_unknown_student_and_session_are_clear(store: ProgressStore) -> None:
    with pytest.raises(SessionNotFoundError, match="no sessions yet"):
        store.session(1)
    sid = store.add_session(entry())
    with pytest.raises(SessionNotFoundError, match=f"no session {sid + 1} .*up to {sid}"):
        store.session(sid + 1)
    with pytest.raises(UnknownStudentError, match=r"no student 'Lee'.*students: Kim"):
        store.student_name("Lee")
    assert store.sessions("Lee") == []
    assert store.previous_best("Lee", "taegeuk-1", T0) is None


# ----------------------------------------------------------------------------- queries


def test_sessions_filter_by_student_routine_and_time(store: ProgressStore) -> None:
    for day in range(4):
        for routine in ("a", "b"):
            store.add_session(entry(routine=routine, start=T0 + timedelta(days=day)))
    store.add_session(entry(student="Lee", routine="a"))
    assert len(store.sessions()) == 9
    assert len(store.sessions("Kim", "a")) == 4
    window = store.sessions("Kim", since=T0 + timedelta(days=1), until=T0 + timedelta(days=3))
    assert [e.started_at for e in window] == [T0 + timedelta(days=d) for d in (1, 1, 2, 2)]
    starts = [e.started_at for e in store.sessions()]
    assert starts == sorted(starts)


def test_best_per_day_keeps_the_best_complete_session(store: ProgressStore) -> None:
    day2 = T0 + timedelta(days=1)
    store.add_session(entry(start=T0, overall=85.0))
    best_1 = store.add_session(entry(start=T0 + timedelta(hours=1), overall=91.0))
    store.add_session(entry(start=T0 + timedelta(hours=2), overall=99.0, complete=False))
    store.add_session(entry(start=T0 + timedelta(hours=3), overall=91.0))  # a tie: later
    store.add_session(entry(start=T0, routine="other", overall=70.0))
    store.add_session(entry(start=day2, overall=None))
    best_2 = store.add_session(entry(start=day2 + timedelta(hours=1), overall=93.0))
    store.add_session(entry(start=day2 + timedelta(days=1), overall=97.0, complete=False))

    bests = store.best_per_day("kim", "taegeuk-1")
    assert [(b.day, b.trend.routine_id, b.best.session_id) for b in bests] == [
        (date(2024, 5, 6), "taegeuk-1", best_1),
        (date(2024, 5, 7), "taegeuk-1", best_2),
    ]
    everything = store.best_per_day("Kim")
    assert [(b.day, b.trend.routine_id) for b in everything] == [
        (date(2024, 5, 6), "other"),
        (date(2024, 5, 6), "taegeuk-1"),
        (date(2024, 5, 7), "taegeuk-1"),
    ]
    assert len(store.sessions("Kim")) == 8  # every session stays stored


def test_best_per_day_uses_utc_days_or_the_zone_given(store: ProgressStore) -> None:
    late = datetime(2024, 5, 6, 23, 30, tzinfo=UTC)
    store.add_session(entry(start=late, overall=88.0))
    store.add_session(entry(start=late + timedelta(hours=1), overall=92.0))
    assert [b.day for b in store.best_per_day("Kim")] == [date(2024, 5, 6), date(2024, 5, 7)]
    west = timezone(timedelta(hours=-5))  # both are the evening of the 6th there
    in_west = store.best_per_day("Kim", tz=west)
    assert [(b.day, b.best.overall_pct) for b in in_west] == [(date(2024, 5, 6), 92.0)]


def test_previous_best_is_before_the_time_given(store: ProgressStore) -> None:
    store.add_session(entry(start=T0, overall=80.0))
    store.add_session(entry(start=T0 + timedelta(days=1), overall=88.0))
    store.add_session(entry(start=T0 + timedelta(days=2), overall=95.0, complete=False))
    store.add_session(entry(start=T0 + timedelta(days=3), overall=84.0))
    store.add_session(entry(start=T0 + timedelta(days=1), routine="b", overall=99.0))
    best = store.previous_best("KIM", "taegeuk-1", T0 + timedelta(days=3))
    assert best is not None and best.overall_pct == 88.0
    assert store.previous_best("Kim", "taegeuk-1", T0) is None
    assert store.previous_best("Kim", "taegeuk-1", T0 + timedelta(seconds=1)).overall_pct == 80.0  # type: ignore[union-attr]


def test_best_by_day_works_on_new_entries_too() -> None:
    entries = [entry(overall=80.0), entry(overall=82.0, start=T0 + timedelta(minutes=5))]
    (only,) = best_by_day(entries)
    assert only.best.overall_pct == 82.0


# The layout of a version 1 store, as programs before the scorer column wrote it.
_V1_LIMBS = ", ".join(f"{limb}_pct REAL" for limb in FEATURE_NAMES)
_V1_SCHEMA = (
    "CREATE TABLE students (id INTEGER PRIMARY KEY, name TEXT NOT NULL, "
    "name_key TEXT NOT NULL UNIQUE, created_at TEXT NOT NULL)",
    "CREATE TABLE sessions (id INTEGER PRIMARY KEY AUTOINCREMENT, student_id INTEGER NOT "
    "NULL REFERENCES students (id), routine_id TEXT NOT NULL, routine_title TEXT NOT NULL, "
    "started_at TEXT NOT NULL, ended_at TEXT NOT NULL, complete INTEGER NOT NULL CHECK "
    f"(complete IN (0, 1)), overall_pct REAL, {_V1_LIMBS}, lag_ms REAL, timing_score_pct "
    "REAL, tempo_ratio REAL, mirror INTEGER NOT NULL CHECK (mirror IN (0, 1)), "
    "practice_tempo REAL NOT NULL, recording TEXT, worst_moments TEXT NOT NULL, timeline "
    "TEXT NOT NULL, stored_at TEXT NOT NULL)",
    "CREATE TRIGGER sessions_kept_update BEFORE UPDATE ON sessions BEGIN SELECT "
    "RAISE(ABORT, 'a stored session is never changed or deleted'); END",
)


def test_a_version_1_store_is_moved_forward_and_its_sessions_were_the_papers(
    tmp_path: Path,
) -> None:
    (tmp_path / "old").mkdir()
    db = sqlite3.connect(tmp_path / "old" / DB_NAME)
    for statement in _V1_SCHEMA:
        db.execute(statement)
    db.execute("INSERT INTO students VALUES (1, 'Kim', 'kim', '2024-05-06T10:00:00+00:00')")
    limbs = ", ".join("80.0" for _ in FEATURE_NAMES)
    db.execute(
        "INSERT INTO sessions VALUES (NULL, 1, 'taegeuk-1', 'Taegeuk 1', "
        "'2024-05-06T10:00:00+00:00', '2024-05-06T10:01:35+00:00', 1, 91.5, "
        f"{limbs}, 180.0, 92.0, 0.97, 0, 1.0, NULL, '[]', '[]', '2024-05-06T10:01:36+00:00')"
    )
    db.execute("PRAGMA user_version = 1")
    db.commit()
    db.close()
    with ProgressStore.open(tmp_path / "old") as store:
        (old,) = store.sessions("kim")
        assert old.scorer == "paper v1" and old.overall_pct == 91.5
        new_id = store.add_session(entry(start=T0 + timedelta(days=1), scorer="pose v1"))
        assert [e.scorer for e in store.sessions("kim")] == ["paper v1", "pose v1"]
        assert store.sessions("kim", scorer="pose v1")[0].session_id == new_id
    check = sqlite3.connect(tmp_path / "old" / DB_NAME)
    assert check.execute("PRAGMA user_version").fetchone()[0] == STORE_VERSION == 2
    check.close()


def test_two_scorers_are_two_trends(tmp_path: Path) -> None:
    with ProgressStore.open(tmp_path) as store:
        store.add_session(entry(start=T0, overall=91.0, scorer="paper v1"))
        store.add_session(entry(start=T0 + timedelta(hours=1), overall=60.0, scorer="pose v1"))
        store.add_session(entry(start=T0 + timedelta(days=1), overall=70.0, scorer="pose v1"))
        bests = store.best_per_day("kim", "taegeuk-1")
        assert [(b.day.day, b.trend.scorer, b.best.overall_pct) for b in bests] == [
            (6, "paper v1", 91.0),
            (6, "pose v1", 60.0),
            (7, "pose v1", 70.0),
        ]
        # The paper's 91 is no earlier best of the pose scorer's trend.
        before = store.previous_best("kim", "taegeuk-1", T0 + timedelta(days=2), "pose v1")
        assert before is not None and before.overall_pct == 70.0


def test_a_scorer_label_must_name_a_scorer_and_version(tmp_path: Path) -> None:
    with ProgressStore.open(tmp_path) as store, pytest.raises(ProgressError, match="scorer"):
        store.add_session(entry(scorer="pose"))


def test_routine_titles_name_the_scorer_only_where_two_are_shown() -> None:
    from trainer.progress.stats import routine_titles

    one = [entry(scorer="pose v1"), entry(routine="other", scorer="pose v1")]
    assert list(routine_titles(one).values()) == ["Routine taegeuk-1", "Routine other"]
    two = [entry(scorer="paper v1"), entry(scorer="pose v1")]
    assert list(routine_titles(two).values()) == [
        "Routine taegeuk-1 (paper v1)",
        "Routine taegeuk-1 (pose v1)",
    ]
