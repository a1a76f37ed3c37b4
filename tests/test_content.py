"""Routines, programs and the bundled clip catalog: loading, round trips, validation, checks,
the starter content against its source files, and ``dojo content``."""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import re
from dataclasses import replace
from pathlib import Path

import pytest

from capture.clip import MotionClip
from content import (
    BUNDLED_CATALOG,
    BUNDLED_CONTENT,
    LEVELS,
    STYLES,
    Catalog,
    ContentError,
    Routine,
    Segment,
    catalog_to_toml,
    load_catalog,
    load_folders,
    load_program,
    load_routine,
    parse_catalog,
    parse_program,
    parse_routine,
    program_problems,
    program_to_toml,
    routine_problems,
    routine_to_toml,
)
from content.model import TEMPO_MAX, TEMPO_MIN, TIME_TOLERANCE_S
from expert_db.store import StoreError
from trainer import library
from trainer.commands import content as commands_content
from trainer.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"
DATA = ROOT.parent / "shared" / "data"
CMU_ACKNOWLEDGEMENT = (
    "The data used in this project was obtained from mocap.cs.cmu.edu. The database was "
    "created with funding from NSF EIA-0196217."
)


@pytest.fixture(scope="module")
def bundled() -> tuple[tuple[Routine, ...], Catalog]:
    content = load_folders([BUNDLED_CONTENT])
    assert content.errors == ()
    return content.routines, load_catalog()


# ---------------------------------------------------------------- bundled content


def test_bundled_paths_come_from_the_package_location() -> None:
    assert BUNDLED_CATALOG == ASSETS / "library" / "catalog.toml"
    assert BUNDLED_CONTENT == ASSETS / "content"


def test_every_bundled_routine_and_program_loads_and_checks_clean() -> None:
    content = load_folders([BUNDLED_CONTENT])
    assert content.errors == ()
    ids = {r.id for r in content.routines}
    required = {
        "salsa-basic",
        "salsa-basic-slow",
        "styled-walk",
        "tkd-front-kick",
        "tkd-side-kick",
        "tkd-punch-combination",
    }
    assert required <= ids
    files = sorted((BUNDLED_CONTENT / "routines").glob("*.toml"))
    assert len(files) == len(content.routines)
    resolve = load_catalog().resolver()
    for routine in content.routines:
        assert routine.style in STYLES and routine.level in LEVELS
        assert routine.description
        assert routine_problems(routine, resolve) == [], routine.id
    assert {r.level for r in content.routines} == set(LEVELS)
    slow = content.routine("salsa-basic-slow")
    assert slow is not None and min(s.tempo for s in slow.segments) == TEMPO_MIN
    walk = content.routine("styled-walk")
    assert walk is not None and any(s.mirror for s in walk.segments)
    assert {s.clip for s in walk.segments} == {"cmu131-styled-walk-01"}
    salsa = content.routine("salsa-basic")
    assert salsa is not None and {s.clip for s in salsa.segments} == {"cmu60-salsa-lead-01"}
    for tkd in ("tkd-front-kick", "tkd-side-kick", "tkd-punch-combination"):
        r = content.routine(tkd)
        assert r is not None and r.style == "taekwondo"
        assert all(c.endswith("-p3") for c in r.clip_names)

    assert len(content.programs) >= 1
    for program in content.programs:
        assert program_problems(program, content.routine_ids) == [], program.id
        # The paper's study: five days, five to ten sessions a day.
        assert len(program.days) == 5
        assert all(5 <= d.sessions <= 10 for d in program.days)
    assert {p.style for p in content.programs} == set(STYLES)


def test_durations_add_up_repetitions_and_tempo() -> None:
    routine = load_routine(BUNDLED_CONTENT / "routines" / "salsa_basic_slow.toml")
    # 3 x 3.25 s at half speed, 3 at three-quarter speed, 2 at full speed.
    assert routine.duration_s == pytest.approx(3.25 * (3 / 0.5 + 3 / 0.75 + 2))
    assert routine.clip_names == ("cmu60-salsa-lead-01",)


# ---------------------------------------------------------------- round trips


def test_bundled_files_round_trip(bundled: tuple[tuple[Routine, ...], Catalog]) -> None:
    routines, catalog = bundled
    for routine in routines:
        again = parse_routine(routine_to_toml(routine), "again")
        assert again == routine
        assert routine_to_toml(again) == routine_to_toml(routine)
    for path in sorted((BUNDLED_CONTENT / "programs").glob("*.toml")):
        program = load_program(path)
        assert parse_program(program_to_toml(program)) == program
    assert parse_catalog(catalog_to_toml(catalog)) == catalog
    assert len(catalog.clips) == len(parse_catalog(catalog_to_toml(catalog)).clips)


def test_awkward_values_round_trip() -> None:
    routine = Routine(
        id="a-1",
        title='Say "hi" \\ back\tslash',
        style="dance",
        level="advanced",
        description="two\nlines, é, \x7f, \x01 and 日本",
        segments=(
            Segment("c-1", 0.1 + 0.2, 1e-3 + 1.0, repetitions=7, tempo=2 / 3, mirror=True),
            Segment("c-2", 0.0, 12345.678901234567),
        ),
    )
    text = routine_to_toml(routine)
    assert parse_routine(text) == routine
    assert "\x7f" not in text and "\x01" not in text


# ---------------------------------------------------------------- validation

GOOD_ROUTINE = """\
id = "tkd-front-kick"
title = "Front kick"
style = "taekwondo"
level = "beginner"
description = "test"

[[segment]]
clip = "precog-front-kick-p3"
start_s = 0.0
end_s = 1.5

[[segment]]
clip = "precog-front-kick-p3"
start_s = 0.0
end_s = 1.5
repetitions = 3
tempo = 0.75
mirror = false
"""


ROUTINE_ERRORS = [
    ("tempo = 0.75", "tempo = 1.5", "segment[1].tempo: expected a number in 0.5..1.0, got 1.5"),
    ("tempo = 0.75", "tempo = 0.25", "segment[1].tempo: expected a number in 0.5..1.0, got 0.25"),
    ("tempo = 0.75", 'tempo = "fast"', "segment[1].tempo: expected a number in 0.5..1.0"),
    ("tempo = 0.75", "tempo = true", "segment[1].tempo: expected a number in 0.5..1.0, got true"),
    ("tempo = 0.75", "tempo = nan", "segment[1].tempo: expected a number in 0.5..1.0, got nan"),
    ("repetitions = 3", "repetitions = 0", "segment[1].repetitions: expected an integer in 1..100"),
    ("repetitions = 3", "repetitions = 2.5", "segment[1].repetitions: expected an integer"),
    ("mirror = false", 'mirror = "yes"', "segment[1].mirror: expected true or false, got 'yes'"),
    ("mirror = false", "mirorr = true", "segment[1].mirorr: unknown field; expected one of"),
    ('level = "beginner"', 'level = "expert"', "level: expected one of 'beginner'"),
    ('style = "taekwondo"', 'style = "ballet"', "style: expected one of 'dance', 'taekwondo'"),
    ('id = "tkd-front-kick"', 'id = "Front Kick"', "id: expected a routine id (lower-case"),
    ('title = "Front kick"\n', "", "title: missing; expected a non-empty string"),
    ('title = "Front kick"', 'title = "  "', "title: expected a non-empty string, got '  '"),
    ('clip = "precog-front-kick-p3"\n', "", "segment[0].clip: missing; expected a clip name"),
    ("end_s = 1.5", "end_s = 0.0", "segment[0].end_s: expected a time after start_s (0.0 s)"),
    ("start_s = 0.0", "start_s = -1.0", "segment[0].start_s: expected a number >= 0.0, got -1.0"),
    ("[[segment]]", "[[segments]]", "segments: unknown field; expected one of"),
]


@pytest.mark.parametrize(("old", "new", "message"), ROUTINE_ERRORS)
def test_routine_errors_name_the_file_and_the_field(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    text = GOOD_ROUTINE.replace(old, new, 1) if "segment[1]" not in message else ""
    if not text:  # the field sits in the second segment: change it there only
        first, rest = GOOD_ROUTINE.split("[[segment]]", 1)
        i = rest.index("[[segment]]")
        assert old in rest[i:]
        text = first + "[[segment]]" + rest[:i] + rest[i:].replace(old, new, 1)
    assert text != GOOD_ROUTINE
    folder = tmp_path / "routines"
    folder.mkdir()
    path = folder / "front_kick.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ContentError) as caught:
        load_routine(path, source="routines/front_kick.toml")
    assert str(caught.value).startswith(f"routines/front_kick.toml: {message}"), caught.value
    assert "\n" not in str(caught.value)
    # Without a display name, the path itself is named.
    with pytest.raises(ContentError, match=re.escape(str(path))):
        load_routine(path)


def test_the_example_message_exactly() -> None:
    text = GOOD_ROUTINE.replace("tempo = 0.75", "tempo = 1.5")
    with pytest.raises(ContentError) as caught:
        parse_routine(text, "routines/front_kick.toml")
    assert str(caught.value) == (
        "routines/front_kick.toml: segment[1].tempo: expected a number in 0.5..1.0, got 1.5"
    )
    assert caught.value.field == "segment[1].tempo"
    assert caught.value.source == "routines/front_kick.toml"


def test_unreadable_files_are_named(tmp_path: Path) -> None:
    with pytest.raises(ContentError, match=r"nope\.toml: no such file"):
        load_routine(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text('id = "x"\ntitle = \n', encoding="utf-8")
    with pytest.raises(ContentError, match=r"bad\.toml: not valid TOML: .*line 2"):
        load_routine(bad)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"id = \xff\xfe\n")
    with pytest.raises(ContentError, match=r"binary\.toml: not UTF-8 text"):
        load_routine(binary)
    with pytest.raises(ContentError, match="segment: missing; expected at least one"):
        parse_routine(GOOD_ROUTINE.split("[[segment]]")[0], "x.toml")


GOOD_PROGRAM = """\
id = "week"
title = "A week"
style = "dance"
level = "beginner"

[[day]]
day = 1
sessions = 5
routines = ["salsa-basic"]

[[day]]
day = 2
sessions = 10
routines = ["salsa-basic", "styled-walk"]
"""

PROGRAM_ERRORS = [
    ("day = 2", "day = 8", "day[1].day: expected an integer in 1..7, got 8"),
    ("day = 2", "day = 1", "day[1].day: expected a day after day 1"),
    ("sessions = 10", "sessions = 0", "day[1].sessions: expected an integer in 1..20, got 0"),
    ("sessions = 10", "sessions = 50", "day[1].sessions: expected an integer in 1..20, got 50"),
    ('routines = ["salsa-basic", "styled-walk"]', "routines = []", "day[1].routines: expected"),
    ('"styled-walk"]', '"Styled Walk"]', "day[1].routines[1]: expected a routine id"),
    ("sessions = 5\n", "", "day[0].sessions: missing; expected an integer in 1..20"),
    ('level = "beginner"', "levl = 1", "levl: unknown field"),
]


@pytest.mark.parametrize(("old", "new", "message"), PROGRAM_ERRORS)
def test_program_errors_name_the_file_and_the_field(old: str, new: str, message: str) -> None:
    assert old in GOOD_PROGRAM
    if message.startswith("day[1]"):
        i = GOOD_PROGRAM.index("day = 2")
        text = GOOD_PROGRAM[:i] + GOOD_PROGRAM[i:].replace(old, new, 1)
    else:
        text = GOOD_PROGRAM.replace(old, new, 1)
    with pytest.raises(ContentError) as caught:
        parse_program(text, "programs/week.toml")
    assert str(caught.value).startswith(f"programs/week.toml: {message}"), caught.value


GOOD_CATALOG = """\
[[clip]]
name = "a-clip"
file = "library/x.csv"
title = "A"
style = "taekwondo"
performer = "someone"
start_s = 1.0
end_s = 2.0
attribution = "them"
"""

CATALOG_ERRORS = [
    ('file = "library/x.csv"', 'file = "../x.csv"', "clip[0].file: expected a '/'-separated"),
    ('file = "library/x.csv"', 'file = "/etc/x.csv"', "clip[0].file: expected a '/'-separated"),
    ('attribution = "them"', 'attribution = "them"\nfps = 0', "clip[0].fps: expected a number > 0"),
    ('attribution = "them"', 'attribution = "them"\naction = -1', "clip[0].action: expected an"),
    ("end_s = 2.0", "end_s = 1.0", "clip[0].end_s: expected a time after start_s"),
    ('performer = "someone"\n', "", "clip[0].performer: missing"),
]


@pytest.mark.parametrize(("old", "new", "message"), CATALOG_ERRORS)
def test_catalog_errors_name_the_file_and_the_field(old: str, new: str, message: str) -> None:
    with pytest.raises(ContentError) as caught:
        parse_catalog(GOOD_CATALOG.replace(old, new, 1), "library/catalog.toml")
    assert str(caught.value).startswith(f"library/catalog.toml: {message}"), caught.value


def test_catalog_names_are_unique() -> None:
    twice = GOOD_CATALOG + "\n" + GOOD_CATALOG
    with pytest.raises(ContentError, match=r"clip\[1\]\.name: .*'a-clip' \(also clip\[0\]\)"):
        parse_catalog(twice, "c.toml")


# ---------------------------------------------------------------- check


def test_check_reports_unknown_clips_and_segments_past_the_end() -> None:
    durations = {"kick": 2.0, "punch": 1.0}
    calls: list[str] = []

    def resolve(name: str) -> float | None:
        calls.append(name)
        return durations.get(name)

    routine = Routine(
        id="r",
        title="R",
        style="taekwondo",
        level="beginner",
        segments=(
            Segment("kick", 0.0, 2.0),  # exactly the clip
            Segment("kick", 0.5, 2.0 + TIME_TOLERANCE_S / 2),  # within rounding
            Segment("nothing", 0.0, 1.0),
            Segment("punch", 0.2, 1.5),  # ends past the clip
            Segment("punch", 1.2, 1.5),  # starts past it: one problem, not two
        ),
        source="routines/r.toml",
    )
    problems = routine_problems(routine, resolve)
    assert [(p.source, p.field) for p in problems] == [
        ("routines/r.toml", "segment[2].clip"),
        ("routines/r.toml", "segment[3].end_s"),
        ("routines/r.toml", "segment[4].start_s"),
    ]
    assert str(problems[0]) == "routines/r.toml: segment[2].clip: no clip named 'nothing'"
    assert "1.5 s is past the end of clip 'punch' (1.000 s long)" in str(problems[1])
    assert sorted(calls) == ["kick", "nothing", "punch"]  # each name resolved once


def test_check_program_reports_unknown_routines() -> None:
    program = parse_program(GOOD_PROGRAM, "programs/week.toml")
    problems = program_problems(program, {"salsa-basic"})
    assert [str(p) for p in problems] == [
        "programs/week.toml: day[1].routines[1]: no routine named 'styled-walk'"
    ]


# ---------------------------------------------------------------- catalog vs sources


def _frames_in(start_s: float, end_s: float, fps: float) -> range:
    """The frames a stretch covers, rounded to the nearest frame as the library trims."""
    return range(round(start_s * fps), round(end_s * fps))


def _label_runs(labels: tuple[int, ...]) -> list[tuple[int, int, int]]:
    runs, frame = [], 0
    for action, run in itertools.groupby(labels):
        n = len(list(run))
        runs.append((action, frame, frame + n))
        frame += n
    return runs


def test_catalog_files_exist_and_segments_lie_inside_their_source() -> None:
    from expert_db.readers import read_clip

    catalog = load_catalog()
    assert catalog.missing_files() == []
    assert catalog.assets_dir == ASSETS
    performers = {c.performer for c in catalog.clips if c.style == "taekwondo"}
    assert performers == {"PRECOG performer 3"}  # one expert for all Taekwondo clips
    clips_by_file: dict[str, MotionClip] = {}
    for entry in catalog.clips:
        path = catalog.file_path(entry)
        clip = clips_by_file.get(entry.file)
        if clip is None:
            clip = clips_by_file[entry.file] = read_clip(path, fps=entry.fps)
        frames = _frames_in(entry.start_s, entry.end_s, clip.fps)
        assert 0 <= frames.start < frames.stop <= clip.frame_count, entry.name
        if entry.action is None:  # a whole take
            assert (frames.start, frames.stop) == (0, clip.frame_count), entry.name
            continue
        labels = clip.metadata.labels
        assert labels is not None, entry.name
        assert all(labels[i] == entry.action for i in frames), entry.name
        # ... and it is the whole labelled run.
        (run,) = [
            (s, e) for a, s, e in _label_runs(labels) if a == entry.action and s <= frames[0] < e
        ]
        assert (frames.start, frames.stop) == run, entry.name
        # The title says what the label says ("front right kick": "Front kick, right leg").
        label_words = set(clip.metadata.label_names[entry.action].split())
        assert label_words <= set(re.findall(r"[a-z]+", entry.title.lower())), entry.name


def test_bundled_sources_are_byte_for_byte_and_not_duplicated() -> None:
    catalog = load_catalog()
    files = {catalog.file_path(c) for c in catalog.clips}
    if DATA.is_dir():
        for path in files:
            rel = path.relative_to(ASSETS)
            matches = list(DATA.rglob(path.name))
            assert matches, rel
            assert any(m.read_bytes() == path.read_bytes() for m in matches), rel
    digests: dict[str, Path] = {}
    for path in sorted((ASSETS / "clips").iterdir()) + sorted((ASSETS / "library").rglob("*")):
        if path.is_file() and path.suffix in {".bvh", ".csv"}:
            digest = hashlib.sha256(path.read_bytes()).hexdigest()
            assert digest not in digests, f"{path} duplicates {digests.get(digest)}"
            digests[digest] = path


def test_attribution_and_licence_are_bundled() -> None:
    attribution = (ASSETS / "library" / "ATTRIBUTION.md").read_text(encoding="utf-8")
    assert CMU_ACKNOWLEDGEMENT in " ".join(attribution.split())
    licence = (ASSETS / "library" / "precog_fight" / "LICENCE_MIT.txt").read_text("utf-8")
    assert "MIT License" in licence and "David Jardim" in licence
    for entry in load_catalog().clips:
        assert entry.attribution
        assert ("mocap.cs.cmu.edu" in entry.attribution) == entry.name.startswith("cmu")


def test_catalog_resolver_gives_durations() -> None:
    resolve = load_catalog().resolver()
    assert resolve("precog-front-kick-p3") == pytest.approx(6.8 - 5.233)
    assert resolve("no-such-clip") is None


# ---------------------------------------------------------------- dojo content


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dojo")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    commands_content.add_content_commands(sub)
    return parser


def _run(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    code: int = args.func(args)
    return code


def _user_routine(data_dir: Path, name: str, text: str) -> Path:
    folder = data_dir / "content" / "routines"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def test_cli_list_shows_bundled_and_user_content(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mine = GOOD_ROUTINE.replace('id = "tkd-front-kick"', 'id = "my-kicks"')
    _user_routine(tmp_path, "mine.toml", mine)
    assert _run(["content", "list", "--json", "--data-dir", str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out)
    origins = {r["id"]: r["from"] for r in report["routines"]}
    assert origins["my-kicks"] == "user" and origins["salsa-basic"] == "bundled"
    assert {p["id"] for p in report["programs"]} >= {"taekwondo-first-week"}
    assert report["problems"] == []
    assert report["folders"]["user"] == str(tmp_path / "content")

    assert _run(["content", "list", "--data-dir", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "my-kicks" in text and "tkd-side-kick" in text and "taekwondo-first-week" in text


def test_cli_list_names_bad_user_files_and_lists_the_rest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = _user_routine(tmp_path, "bad.toml", GOOD_ROUTINE.replace("tempo = 0.75", "tempo = 3"))
    dup = _user_routine(tmp_path, "dup.toml", GOOD_ROUTINE)  # id of a bundled routine
    assert _run(["content", "list", "--data-dir", str(tmp_path)]) == 1
    out, err = capsys.readouterr()
    assert f"{bad}: segment[1].tempo: expected a number in 0.5..1.0, got 3" in err
    assert f"{dup}: id: 'tkd-front-kick' is already used by" in err
    assert "salsa-basic" in out


def test_cli_show_routine_and_program(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["content", "show", "tkd-front-kick", "--data-dir", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "precog-front-kick-p3" in text and "Front kick, right leg" in text
    routine = load_routine(BUNDLED_CONTENT / "routines" / "front_kick.toml")
    assert f"total practice time: {routine.duration_s:.1f} s" in text

    assert _run(["content", "show", "tkd-front-kick", "--json", "--data-dir", str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["duration_s"] == pytest.approx(routine.duration_s, abs=1e-3)
    assert len(report["segments"]) == len(routine.segments)
    assert report["segments"][0]["tempo"] == routine.segments[0].tempo
    assert all(c["bundled"] for c in report["clips"])

    assert _run(["content", "show", "salsa-first-week", "--data-dir", str(tmp_path)]) == 0
    assert "day 5: 10 sessions" in capsys.readouterr().out

    with pytest.raises(UserError, match="no routine or program named 'nope'"):
        _run(["content", "show", "nope", "--data-dir", str(tmp_path)])


def test_cli_check_structure_only_when_the_library_cannot_be_opened(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(data_dir: Path) -> object:
        raise StoreError(f"{data_dir}: the library index is damaged")

    monkeypatch.setattr(library, "clip_resolver", broken)
    path = _user_routine(tmp_path, "x.toml", GOOD_ROUTINE)
    assert _run(["content", "check", str(path), "--data-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert f"{path}: ok: routine 'tkd-front-kick'" in out
    assert "cannot open the clip library" in out and "index is damaged" in out
    assert "checked the structure only" in out


def test_cli_check_resolves_clip_names_with_a_library(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[Path] = []

    def clip_resolver(data_dir: Path) -> object:
        seen.append(data_dir)
        return {"precog-front-kick-p3": 1.2}.get

    monkeypatch.setattr(library, "clip_resolver", clip_resolver)
    text = GOOD_ROUTINE.replace('clip = "precog-front-kick-p3"', 'clip = "ghost"', 1)
    path = _user_routine(tmp_path, "x.toml", text)
    assert _run(["content", "check", str(path), "--data-dir", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert f"{path}: segment[0].clip: no clip named 'ghost'" in out
    assert f"{path}: segment[1].end_s: 1.5 s is past the end of clip" in out
    assert "2 problems" in out and "checked against the library" in out
    assert seen == [tmp_path]
    # --json: the same findings for a script.
    assert _run(["content", "check", str(path), "--json", "--data-dir", str(tmp_path)]) == 1
    found = json.loads(capsys.readouterr().out)
    assert (found["kind"], found["ok"], len(found["problems"])) == ("routine", False, 2)
    assert found["problems"][0] == f"{path}: segment[0].clip: no clip named 'ghost'"


def test_cli_check_programs_catalogs_and_bad_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    program = tmp_path / "week.toml"
    program.write_text(GOOD_PROGRAM.replace('"styled-walk"', '"salsa-shines"'), "utf-8")
    assert _run(["content", "check", str(program), "--data-dir", str(tmp_path)]) == 1
    assert "day[1].routines[1]: no routine named 'salsa-shines'" in capsys.readouterr().out

    assert _run(["content", "check", str(BUNDLED_CATALOG), "--data-dir", str(tmp_path)]) == 0
    assert "ok: catalog" in capsys.readouterr().out
    library = tmp_path / "assets" / "library"
    library.mkdir(parents=True)
    (library / "catalog.toml").write_text(GOOD_CATALOG, "utf-8")
    assert _run(["content", "check", str(library / "catalog.toml"), "--data-dir", "x"]) == 1
    assert "file 'library/x.csv' not found" in capsys.readouterr().out

    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD_ROUTINE.replace("tempo = 0.75", "tempo = 1.5"), "utf-8")
    with pytest.raises(ContentError) as caught:  # the CLI prints it as one line
        _run(["content", "check", str(bad), "--data-dir", str(tmp_path)])
    assert str(caught.value) == f"{bad}: segment[1].tempo: expected a number in 0.5..1.0, got 1.5"
    with pytest.raises(ContentError, match="no such file"):
        _run(["content", "check", str(tmp_path / "missing.toml"), "--data-dir", str(tmp_path)])


@pytest.mark.parametrize("action", [[], ["list"], ["show"], ["check"]])
def test_cli_help(action: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as caught:
        _parser().parse_args(["content", *action, "--help"])
    assert caught.value.code == 0
    assert "usage: dojo content" in capsys.readouterr().out


def test_data_dir_is_the_flag_else_the_library_default(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert library.data_dir_from(argparse.Namespace(data_dir=str(tmp_path))) == tmp_path
    monkeypatch.setenv("DOJO_DATA_DIR", str(tmp_path / "d"))
    assert library.data_dir_from(argparse.Namespace()) == tmp_path / "d"


def test_frozen_and_equal_by_value() -> None:
    routine = parse_routine(GOOD_ROUTINE, "a.toml")
    assert routine == parse_routine(GOOD_ROUTINE, "b.toml")  # the source is not compared
    with pytest.raises(AttributeError):
        routine.id = "other"  # type: ignore[misc]
    assert replace(routine.segments[1], tempo=TEMPO_MAX).practice_s == pytest.approx(4.5)
