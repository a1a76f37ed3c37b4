"""A session that ran is never lost: a disk that fills or turns read-only, a progress store
that cannot be written, a process killed mid-session (issue 19, items 3 and 5).

Faults are injected where this machine cannot make them for real (the tests run as root,
for whom a folder's mode is no barrier): an ``ENOSPC`` from the recording's writes, an
``EROFS`` from opening the recording, SQLite's own "readonly database" error. The killed
session is a real ``dojo train`` process killed by its pid.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import sqlite3
import stat
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from test_session import SHORT_ROUTINE

from capture.recording import writer as recording_writer
from capture.recording.writer import RecordingWriter
from expert_db.readers import read_clip
from trainer.cli import main
from trainer.progress.store import ProgressStore
from trainer.session import recover
from trainer.session.file import SessionWriter, is_being_written
from trainer.session.service import SimulatedStudioOptions, TrainRequest, TrainResult, train_once

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def data_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "data"
    (folder / "content" / "routines").mkdir(parents=True)
    (folder / "content" / "routines" / "one_kick.toml").write_text(SHORT_ROUTINE)
    # Three kicks: about 6 s of practice after the 5 s T-pose and countdown.
    three = SHORT_ROUTINE.replace("test-one-kick", "test-three-kicks").replace(
        "repetitions = 1", "repetitions = 3"
    )
    (folder / "content" / "routines" / "three_kicks.toml").write_text(three)
    # The temporary folder's fallback for kept sessions, here inside the test's own folder.
    monkeypatch.setattr(recover.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    return folder


def _train(data_dir: Path, calibration: Path, logs: list[str], record: bool = True) -> TrainResult:
    return train_once(
        TrainRequest("Kim", "test-one-kick", data_dir, calibration_file=calibration, record=record),
        SimulatedStudioOptions("four"),
        log=logs.append,
    )


def _sessions(data_dir: Path) -> list[Any]:
    with ProgressStore.open(data_dir) as store:
        return store.sessions()


def test_a_disk_that_fills_mid_session_stops_the_recording_not_the_session(
    data_dir: Path, four_calibration: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write = RecordingWriter.write
    calls = {"n": 0}

    def filling(self: RecordingWriter, frame: object) -> None:
        calls["n"] += 1
        if calls["n"] > 300:  # a few seconds in, during the practice
            raise OSError(errno.ENOSPC, "No space left on device")
        write(self, frame)  # type: ignore[arg-type]

    monkeypatch.setattr(RecordingWriter, "write", filling)
    logs: list[str] = []
    with pytest.warns(UserWarning, match="frames written so far are kept in"):
        result = _train(data_dir, four_calibration, logs)
    assert result.outcome.complete and result.outcome.score is not None  # scored in full
    assert result.session_id is not None
    assert result.recording is not None and result.recording.name.endswith(".mcap.partial")
    assert result.recording.is_file()
    assert any("the recording stopped during the session" in line for line in logs)
    (entry,) = _sessions(data_dir)
    assert entry.complete and entry.recording == str(result.recording)
    assert entry.overall_pct == pytest.approx(result.outcome.score.overall_pct)


def test_a_store_that_cannot_take_the_session_keeps_it_for_the_next_run(
    data_dir: Path, four_calibration: Path, monkeypatch: pytest.MonkeyPatch, capsys: Any
) -> None:
    def read_only(self: ProgressStore, entry: object) -> int:
        raise sqlite3.OperationalError("attempt to write a readonly database")

    monkeypatch.setattr(ProgressStore, "add_session", read_only)
    (data_dir / recover.PENDING_FOLDER).parent.mkdir(parents=True, exist_ok=True)
    (data_dir / recover.PENDING_FOLDER).write_text("in the way\n")  # the data folder's is blocked
    logs: list[str] = []
    first = _train(data_dir, four_calibration, logs, record=False)
    out = capsys.readouterr().out
    assert first.session_id is None and first.outcome.score is not None
    assert f"overall {first.outcome.score.overall_pct:5.1f} %" in out  # the score is shown
    (line,) = [x for x in logs if "could not take this session" in x]
    assert "attempt to write a readonly database" in line
    kept = Path(line.split("it is kept in ")[1].split(", and the next")[0])
    assert kept.parent.parent.name == f"dojo-pending-{os.getuid()}" and kept.is_file()
    assert stat.S_IMODE(kept.stat().st_mode) == 0o600
    assert stat.S_IMODE(kept.parent.stat().st_mode) == 0o700
    assert json.loads(kept.read_text())["student"] == "Kim"

    monkeypatch.undo()
    monkeypatch.setattr(recover.tempfile, "gettempdir", lambda: str(kept.parent.parent.parent))
    logs.clear()
    second = _train(data_dir, four_calibration, logs, record=False)
    sessions = _sessions(data_dir)
    assert [s.session_id for s in sessions] == [1, 2] and second.session_id == 2
    assert sessions[0].started_at == first.outcome.started_at
    assert sessions[0].overall_pct == pytest.approx(first.outcome.score.overall_pct)
    assert any("taken into the progress store: Kim's session" in x for x in logs)
    assert not kept.exists()


def test_a_recording_that_cannot_be_opened_stops_before_the_session_in_one_line(
    data_dir: Path, four_calibration: Path, monkeypatch: pytest.MonkeyPatch, capsys: Any
) -> None:
    def read_only_open(path: object, mode: str = "r", *args: object, **kw: object) -> Any:
        if "x" in mode or "w" in mode:
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return open(path, mode, *args, **kw)  # type: ignore[call-overload]

    monkeypatch.setattr(recording_writer, "open", read_only_open, raising=False)
    argv = ["train", "--student", "Kim", "--routine", "test-one-kick", "--headless", "--fast"]
    argv += ["--data-dir", str(data_dir), "--calibration", str(four_calibration)]
    assert main([*argv, "--layout", "four"]) == 1
    err = capsys.readouterr().err
    (line,) = [x for x in err.splitlines() if "error" in x]
    assert line.startswith("dojo: error: ") and "Traceback" not in err
    assert "Read-only file system" in line and "--no-record" in line
    assert _sessions(data_dir) == []


def test_a_session_killed_mid_way_is_recovered_by_the_next(
    data_dir: Path, four_calibration: Path, tmp_path: Path
) -> None:
    argv = [sys.executable, "-m", "trainer.cli", "train", "--student", "Kim"]
    argv += ["--routine", "test-three-kicks", "--headless", "--data-dir", str(data_dir)]
    argv += ["--calibration", str(four_calibration), "--layout", "four"]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        partial: list[Path] = []
        while time.monotonic() < deadline and proc.poll() is None and not partial:
            partial = list((data_dir / "sessions").glob("*/*.mcap.partial"))
            time.sleep(0.05)
        time.sleep(8.5)  # at real-time pace: into the second kick of the practice
        assert proc.poll() is None and partial, "the session did not get going"
        assert is_being_written(partial[0])  # its writer holds the lock
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.communicate()
    assert not is_being_written(partial[0])  # the lock went with the process
    assert _sessions(data_dir) == []

    logs: list[str] = []
    with pytest.warns(UserWarning, match="does not end with an MCAP footer"):
        result = _train(data_dir, four_calibration, logs)
    killed, this = _sessions(data_dir)
    assert this.session_id == result.session_id and this.complete
    assert not killed.complete and killed.recording == str(partial[0])
    assert killed.overall_pct is not None  # the score of what was recorded
    assert killed.started_at < this.started_at
    assert any("incomplete, scored" in x for x in logs)
    # The recovered session is a session like any other: its report opens by recording.
    out = tmp_path / "reports"
    assert main(["report", str(partial[0]), "--out", str(out), "--data-dir", str(data_dir)]) == 0
    assert any(out.glob("session-*/index.html"))


def test_a_recording_being_written_beside_is_left_alone(data_dir: Path, tmp_path: Path) -> None:
    clip = read_clip(ROOT / "assets" / "clips" / "61_01_scaled.bvh", fps=60.0)
    folder = data_dir / "sessions" / "kim"
    folder.mkdir(parents=True)
    writer = SessionWriter(folder / "running.mcap", (), {"student": "Kim"}, clip, 0)
    try:
        with ProgressStore.open(data_dir) as store:
            assert recover.killed_recordings(store, data_dir) == []
    finally:
        with pytest.warns(UserWarning, match="kept in"):
            writer.abort(RuntimeError("test over"))
    with ProgressStore.open(data_dir) as store:
        assert recover.killed_recordings(store, data_dir) == [folder / "running.mcap.partial"]


def test_an_earlier_session_that_cannot_be_taken_in_never_costs_this_one(
    data_dir: Path, four_calibration: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = data_dir / "sessions" / "kim"
    folder.mkdir(parents=True)
    (folder / "cut-off.mcap.partial").write_bytes(b"\x89MCAP0\r\n")  # killed at its start

    def broken(path: Path) -> object:
        raise RuntimeError("an error nobody foresaw")

    monkeypatch.setattr(recover, "recovered_entry", broken)
    logs: list[str] = []
    result = _train(data_dir, four_calibration, logs, record=False)
    assert result.session_id is not None and [s.session_id for s in _sessions(data_dir)] == [1]
    assert any("earlier sessions could not be taken in now (an error nobody" in x for x in logs)
    assert (folder / "cut-off.mcap.partial").exists()  # left for a later run
