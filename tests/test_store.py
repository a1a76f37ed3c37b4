"""The clip file and the clip library: exact round trips, atomic writes, dedupe, edits."""

from __future__ import annotations

import dataclasses
import sqlite3
from pathlib import Path

import numpy as np
import pytest

import expert_db.clip_file as clip_file
from capture.clip import ClipMetadata, MotionClip
from capture.frames import KINECT_V2_DEPTH, SensorInfo
from capture.mirror import STANDARD_PLANE, mirror_clip, mirrored_label_ids
from capture.recording.writer import RecordingWriter
from capture.skeleton import MIRROR, Joint
from expert_db.clip_file import ClipFileError, is_clip_file, read_clip_file, write_clip_file
from expert_db.errors import LibraryWarning
from expert_db.store import (
    ClipDetails,
    ClipEditError,
    ClipNotFoundError,
    ClipStore,
    DuplicateClipError,
    StoreError,
    content_sha256,
    default_data_dir,
    derive_clip,
    frame_range,
)


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint8)


def _same_clip(a: MotionClip, b: MotionClip) -> None:
    """Bit-equal arrays (NaN payloads included), equal rate and metadata."""
    assert a.positions_m.dtype == b.positions_m.dtype == np.float32
    assert np.array_equal(_bits(a.positions_m), _bits(b.positions_m))
    assert np.array_equal(a.tracking, b.tracking) and a.tracking.dtype == b.tracking.dtype
    assert a.fps == b.fps
    assert a.metadata == b.metadata


@pytest.fixture()
def odd_clip(precog_kicks: MotionClip) -> MotionClip:
    """A real clip with awkward values: a NaN with a payload, -0.0, an odd fps, unicode."""
    pos = precog_kicks.positions_m.copy()
    raw = pos.view(np.uint32)
    raw[3, Joint.ThumbLeft, 0] = 0x7FC0_1234  # a NaN with a payload
    pos[4, Joint.Head, 2] = -0.0
    meta = dataclasses.replace(
        precog_kicks.metadata,
        title='Kicks — ✓ "quoted" \n line',
        performer="Ana Núñez",
        warnings=("first", "second"),
    )
    return MotionClip(pos, 29.970029970029973, precog_kicks.tracking.copy(), meta)


def _details(title: str = "kicks", style: str = "taekwondo", **kw: object) -> ClipDetails:
    return ClipDetails(title=title, style=style, performer="p1", source_name="Seq3_1.csv", **kw)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- clip file


def test_clip_file_round_trip_is_exact(tmp_path: Path, odd_clip: MotionClip) -> None:
    path = tmp_path / "clip.mcap"
    extra = {"source_sha256": "ab" * 32, "note": "ünï"}
    source = odd_clip.sliced(0, 50)
    write_clip_file(path, odd_clip, extra, source=source)
    back = read_clip_file(path)
    _same_clip(back.clip, odd_clip)
    assert back.source is not None
    _same_clip(back.source, source)
    assert back.extra == extra
    assert back.clip.metadata.labels == odd_clip.metadata.labels
    assert back.clip.metadata.label_names[3] == "front right kick"
    assert is_clip_file(path)
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left


def test_clip_file_without_labels_or_source(tmp_path: Path, salsa_follow: MotionClip) -> None:
    clip = salsa_follow.sliced(0, 30)
    path = tmp_path / "salsa.mcap"
    write_clip_file(path, clip)
    back = read_clip_file(path)
    _same_clip(back.clip, clip)
    assert back.clip.metadata.labels is None and back.source is None and back.extra == {}


def test_clip_file_never_overwrites_unless_asked(tmp_path: Path, odd_clip: MotionClip) -> None:
    path = tmp_path / "clip.mcap"
    write_clip_file(path, odd_clip)
    with pytest.raises(ClipFileError, match="already exists"):
        write_clip_file(path, odd_clip.sliced(0, 5))
    write_clip_file(path, odd_clip.sliced(0, 5), overwrite=True)
    assert read_clip_file(path).clip.frame_count == 5


def test_interrupted_clip_write_keeps_the_old_file(
    tmp_path: Path, odd_clip: MotionClip, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "clip.mcap"
    write_clip_file(path, odd_clip)
    before = path.read_bytes()
    real = clip_file._write_mcap

    def crash(f, *args, **kwargs):  # type: ignore[no-untyped-def]
        real(f, *args, **kwargs)
        f.truncate(100)  # half a file under the temporary name, then the crash
        raise KeyboardInterrupt

    monkeypatch.setattr(clip_file, "_write_mcap", crash)
    with pytest.raises(KeyboardInterrupt):
        write_clip_file(path, odd_clip.sliced(0, 5), overwrite=True)
    assert path.read_bytes() == before
    assert list(tmp_path.iterdir()) == [path]


def test_damaged_clip_files_give_clear_errors(
    tmp_path: Path, odd_clip: MotionClip, precog_kicks: MotionClip
) -> None:
    good = tmp_path / "good.mcap"
    write_clip_file(good, odd_clip)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    text = tmp_path / "notes.mcap"
    text.write_text("hello")
    rec = tmp_path / "rec.mcap"
    with RecordingWriter(rec, [SensorInfo("front", KINECT_V2_DEPTH)]):
        pass
    for path, why in (
        (cut, "damaged"),
        (text, "not an MCAP file"),
        (rec, "no /clip message"),
        (tmp_path / "missing.mcap", "no such clip file"),
    ):
        with pytest.raises(ClipFileError, match=why) as info:
            read_clip_file(path)
        assert str(path) in str(info.value)
    assert not is_clip_file(text) and not is_clip_file(rec)


# ----------------------------------------------------------------------------- editing


def test_mirror_reflects_and_swaps(precog_kicks: MotionClip) -> None:
    clip = derive_clip(precog_kicks)
    m = mirror_clip(clip, STANDARD_PLANE)
    for j in Joint:
        k = MIRROR[j]
        assert np.allclose(m.positions_m[:, j, 0], -clip.positions_m[:, k, 0], equal_nan=True)
        assert np.allclose(m.positions_m[:, j, 1:], clip.positions_m[:, k, 1:], equal_nan=True)
        assert np.array_equal(m.tracking[:, j], clip.tracking[:, k])
    swap = mirrored_label_ids(clip.metadata.label_names)
    assert swap == {0: 0, 1: 2, 2: 1, 3: 4, 4: 3, 5: 6, 6: 5, 7: 7, 8: 8}
    assert m.metadata.labels == tuple(swap[x] for x in clip.metadata.labels or ())
    _same_clip(mirror_clip(m, STANDARD_PLANE), clip)  # mirroring twice gives the clip back exactly


def test_trim_range_errors_name_the_limits(precog_kicks: MotionClip) -> None:
    assert frame_range(precog_kicks, 1.0, 2.0) == (30, 60)
    assert frame_range(precog_kicks, None, None) == (0, precog_kicks.frame_count)
    for start, end, why in ((-1, None, "start -1 s is outside"), (None, 99, "end 99 s"),
                            (3.0, 2.0, "no frame"), (float("nan"), None, "number")):  # fmt: skip
        with pytest.raises(ClipEditError, match=why):
            frame_range(precog_kicks, start, end)


# ----------------------------------------------------------------------------- the store


def test_store_round_trip_and_index(tmp_path: Path, precog_kicks: MotionClip) -> None:
    clip = derive_clip(precog_kicks)
    with ClipStore(tmp_path / "lib") as store:
        clip_id = store.add(clip, _details(naming="kinect_v1_precog"), source=precog_kicks)
        assert len(clip_id) == 10 and content_sha256(clip).startswith(clip_id)
        back, info = store.get(clip_id)
        assert np.array_equal(_bits(back.positions_m), _bits(clip.positions_m))
        assert np.array_equal(back.tracking, clip.tracking) and back.fps == clip.fps
        assert back.metadata.labels == clip.metadata.labels
        assert back.metadata.title == "kicks" and back.metadata.performer == "p1"
        _same_clip(store.get_source(clip_id), precog_kicks)
        assert (info.frames, info.fps, info.style, info.naming) == (
            clip.frame_count,
            30.0,
            "taekwondo",
            "kinect_v1_precog",
        )
        assert info.duration_s == pytest.approx(clip.duration_s)
        assert info.file_name == f"{clip_id}.mcap"
        assert (tmp_path / "lib" / "clips" / f"{clip_id}.mcap").is_file()
        assert (tmp_path / "lib" / "library.sqlite").is_file()
        extra = read_clip_file(store.path_of(clip_id)).extra
        assert extra["library.id"] == clip_id and extra["library.style"] == "taekwondo"
    with ClipStore(tmp_path / "lib") as again:  # a second opening sees the same
        assert [i.id for i in again.list()] == [clip_id]
        assert again.resolve_id(clip_id[:5].upper()) == clip_id


def test_same_content_is_stored_once(tmp_path: Path, precog_kicks: MotionClip) -> None:
    clip = derive_clip(precog_kicks)
    with ClipStore(tmp_path) as store:
        first = store.add(clip, _details("one"))
        renamed = dataclasses.replace(clip, metadata=ClipMetadata(title="other"))
        with pytest.raises(DuplicateClipError) as info:
            store.add(renamed, _details("two", style="dance"))
        assert info.value.existing_id == first and first in str(info.value)
        assert len(store) == 1
        assert sorted(p.name for p in store.clips_dir.iterdir()) == [f"{first}.mcap"]
        # Different motion (a mirror) is a different clip.
        store.add(mirror_clip(clip, STANDARD_PLANE), _details("mirrored", mirrored=True))
        assert len(store) == 2


def test_interrupted_add_leaves_nothing(
    tmp_path: Path, precog_kicks: MotionClip, monkeypatch: pytest.MonkeyPatch
) -> None:
    clip = derive_clip(precog_kicks)
    store = ClipStore(tmp_path)

    def crash(self: ClipStore, info: object) -> None:
        raise KeyboardInterrupt  # after the clip file is in place, before the row

    monkeypatch.setattr(ClipStore, "_insert_row", crash)
    with pytest.raises(KeyboardInterrupt):
        store.add(clip, _details())
    monkeypatch.undo()
    assert store.list() == [] and list(store.clips_dir.iterdir()) == []
    # A process killed after placing a clip file (written whole, then renamed) and before
    # its row, or while writing one: the next opening deletes both and keeps what is
    # indexed.
    kept = store.add(clip, _details())
    info = store.get(kept)[1]
    orphan = dataclasses.replace(info, id="0123456789", file_name="0123456789.mcap")
    store._place_file(orphan.file_name, clip, orphan, None)
    store.close()
    clips = tmp_path / "clips"
    (clips / ".0123456789.mcap.abcdef.tmp").write_bytes(b"half")
    with ClipStore(tmp_path) as reopened:
        assert [p.name for p in clips.iterdir()] == [f"{kept}.mcap"]
        assert reopened.get(kept)[1].id == kept


def test_the_library_never_deletes_a_file_it_did_not_write(
    tmp_path: Path, precog_kicks: MotionClip
) -> None:
    clip = derive_clip(precog_kicks)
    with ClipStore(tmp_path) as store:
        kept = store.add(clip, _details())
    clips = tmp_path / "clips"
    backup = clips / "my-backup.mcap"  # the user's copy of a library clip, renamed
    backup.write_bytes((clips / f"{kept}.mcap").read_bytes())
    (clips / "0123456789.mcap").write_bytes(b"not even a clip")
    (clips / "notes.txt").write_text("front kicks, take 2\n")
    (clips / ".hidden.tmp").write_text("someone else's temporary file\n")
    before = {p.name: p.read_bytes() for p in clips.iterdir()}
    with pytest.warns(LibraryWarning) as caught, ClipStore(tmp_path) as reopened:
        assert [i.id for i in reopened.list()] == [kept]
    assert {p.name: p.read_bytes() for p in clips.iterdir()} == before
    said = sorted(str(w.message) for w in caught)
    assert len(said) == 3  # the hidden file is left without a word
    for name in ("0123456789.mcap", "my-backup.mcap", "notes.txt"):
        assert any(
            m.startswith(f"{clips / name}: not in the clip library's index; left as it is")
            for m in said
        )


def test_update_title_style_and_trim(tmp_path: Path, precog_kicks: MotionClip) -> None:
    clip = derive_clip(precog_kicks)
    with ClipStore(tmp_path) as store:
        clip_id = store.add(clip, _details(), source=precog_kicks)
        info = store.update(clip_id, title="Front kicks", style="dance")
        assert (info.id, info.title, info.style, info.revision) == (
            clip_id,
            "Front kicks",
            "dance",
            2,
        )
        assert info.content_sha256 == content_sha256(clip)
        assert [p.name for p in store.clips_dir.iterdir()] == [f"{clip_id}.r2.mcap"]
        assert store.get(clip_id)[0].metadata.title == "Front kicks"

        info = store.update(clip_id, trim=(1.0, 3.0))
        back, _ = store.get(clip_id)
        assert back.frame_count == info.frames == 60
        assert (info.trim_start_s, info.trim_end_s) == (1.0, 3.0)
        expected = derive_clip(precog_kicks, start_s=1.0, end_s=3.0)
        assert np.array_equal(_bits(back.positions_m), _bits(expected.positions_m))

        info = store.update(clip_id, mirror=True, trim=(None, None))
        assert info.mirrored and info.frames == precog_kicks.frame_count
        assert np.array_equal(
            _bits(store.get(clip_id)[0].positions_m),
            _bits(mirror_clip(clip, STANDARD_PLANE).positions_m),
        )
        assert [i.id for i in store.list(style="dance")] == [clip_id]
        assert store.list(style="taekwondo") == []
        with pytest.raises(StoreError, match="style 'ballet'"):
            store.update(clip_id, style="ballet")


def test_failed_update_keeps_the_old_clip(
    tmp_path: Path, precog_kicks: MotionClip, monkeypatch: pytest.MonkeyPatch
) -> None:
    clip = derive_clip(precog_kicks)
    with ClipStore(tmp_path) as store:
        clip_id = store.add(clip, _details(), source=precog_kicks)
        before = store.info(clip_id)

        def crash(self: ClipStore, info: object) -> None:
            raise sqlite3.OperationalError("database or disk is full")

        monkeypatch.setattr(ClipStore, "_update_row", crash)
        with pytest.raises(StoreError, match="disk is full"):
            store.update(clip_id, title="new", trim=(1.0, 2.0))
        monkeypatch.undo()
        assert store.info(clip_id) == before
        assert [p.name for p in store.clips_dir.iterdir()] == [before.file_name]
        _same_clip(store.get(clip_id)[0], dataclasses.replace(clip, metadata=dataclasses.replace(
            clip.metadata, title="kicks", performer="p1")))  # fmt: skip
        # A trim out of range fails before anything is written.
        with pytest.raises(ClipEditError, match="outside the clip"):
            store.update(clip_id, trim=(0.0, 60.0))
        assert store.info(clip_id) == before


def test_update_into_a_duplicate_is_refused(tmp_path: Path, precog_kicks: MotionClip) -> None:
    with ClipStore(tmp_path) as store:
        whole = store.add(derive_clip(precog_kicks), _details("whole"), source=precog_kicks)
        part_clip = derive_clip(precog_kicks, start_s=1.0, end_s=2.0)
        part = store.add(
            part_clip, _details("part", trim_start_s=1.0, trim_end_s=2.0), source=precog_kicks
        )
        with pytest.raises(DuplicateClipError) as info:
            store.update(whole, trim=(1.0, 2.0))
        assert info.value.existing_id == part
        assert store.info(whole).frames == precog_kicks.frame_count


def test_remove(tmp_path: Path, precog_kicks: MotionClip) -> None:
    with ClipStore(tmp_path) as store:
        clip_id = store.add(derive_clip(precog_kicks), _details())
        removed = store.remove(clip_id)
        assert removed.id == clip_id
        assert len(store) == 0 and list(store.clips_dir.iterdir()) == []
        for call in (store.get, store.remove, store.info, store.resolve_id):
            with pytest.raises(ClipNotFoundError, match=clip_id):
                call(clip_id)
        # Removed content may be added again.
        assert store.add(derive_clip(precog_kicks), _details()) == clip_id


def test_store_refuses_bad_input(tmp_path: Path, precog_kicks: MotionClip) -> None:
    with ClipStore(tmp_path) as store:
        with pytest.raises(StoreError, match="style"):
            store.add(derive_clip(precog_kicks), _details(style="ballet"))
        with pytest.raises(StoreError, match="title"):
            store.add(derive_clip(precog_kicks), _details(title=" "))
        with pytest.raises(ClipNotFoundError, match="at least 4"):
            store.resolve_id("ab")
        assert len(store) == 0
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "library.sqlite").write_text("not a database" * 100)
    with pytest.raises(StoreError, match=r"library\.sqlite"):
        ClipStore(bad)
    newer = tmp_path / "newer"
    newer.mkdir()
    db = sqlite3.connect(newer / "library.sqlite")
    db.execute("PRAGMA user_version = 99")
    db.close()
    with pytest.raises(StoreError, match="version 99"):
        ClipStore(newer)


def test_default_data_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(Path, "home", lambda: tmp_path)  # no data folder of an earlier version
    home = Path.home()
    assert default_data_dir({"DOJO_DATA_DIR": "/srv/dojo", "XDG_DATA_HOME": "/x"}) == Path(
        "/srv/dojo"
    )
    assert default_data_dir({"XDG_DATA_HOME": "/x"}) == Path("/x/dojo")
    assert default_data_dir({"XDG_DATA_HOME": "relative"}) == home / ".local/share/dojo"
    assert default_data_dir({}, "linux") == home / ".local/share/dojo"  # today's path kept
    # Each platform's own convention (what platformdirs' user_data_dir gives).
    local = {"LOCALAPPDATA": "C:/Users/kim/AppData/Local", "XDG_DATA_HOME": "/x"}
    assert default_data_dir(local, "win32") == Path("C:/Users/kim/AppData/Local/dojo")
    assert default_data_dir({}, "win32") == home / "AppData" / "Local" / "dojo"
    assert default_data_dir({}, "darwin") == home / "Library" / "Application Support" / "dojo"
    assert default_data_dir({"DOJO_DATA_DIR": "/srv/dojo"}, "win32") == Path("/srv/dojo")


def test_a_data_folder_of_an_earlier_version_stays_in_use(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(Path, "home", lambda: tmp_path)
    old = tmp_path / ".local" / "share" / "dojo"
    assert default_data_dir({}, "darwin") == tmp_path / "Library/Application Support/dojo"
    old.mkdir(parents=True)
    assert default_data_dir({}, "darwin") == old
    assert default_data_dir({"LOCALAPPDATA": str(tmp_path / "L")}, "win32") == old
    (tmp_path / "L" / "dojo").mkdir(parents=True)  # once the new one exists, it wins
    assert default_data_dir({"LOCALAPPDATA": str(tmp_path / "L")}, "win32") == tmp_path / "L/dojo"


def test_a_new_data_folder_is_private(tmp_path: Path) -> None:
    import stat

    from expert_db.store import ClipStore

    folder = tmp_path / "new" / "data"
    with ClipStore(folder):
        pass
    # It will also hold the progress store (students' names and records).
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
