"""The store out for spreadsheets and scripts: `dojo sessions`, `dojo students`, and
`dojo progress --csv` / `dojo dashboard --csv`, read back with the csv and json modules."""

from __future__ import annotations

import csv
import io
import json
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from tests.test_progress_store import entry
from trainer.cli import main
from trainer.progress.store import ProgressStore
from trainer.progress.table import COLUMN_NAMES

NOW = datetime.now(UTC).replace(microsecond=0)


@pytest.fixture()
def data_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "data"
    with ProgressStore.open(folder) as store:
        store.add_session(entry("Kim", "taegeuk-1", NOW - timedelta(days=1), 81.25))
        store.add_session(entry("Kim", "taegeuk-1", NOW - timedelta(hours=1), None, complete=False))
        # A title with a comma and quotes, a name with an accent: quoted, not split.
        store.add_session(
            entry("Zoë", "salsa", NOW - timedelta(days=40), 70.0, routine_title='Salsa, "basic"')
        )
    return folder


def _csv(text: str) -> list[dict[str, str]]:
    rows = list(csv.DictReader(io.StringIO(text)))
    return rows


def test_sessions_list_as_text_csv_and_json(
    data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sessions", "--data-dir", str(data_dir)]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[0].split()[:3] == ["id", "started", "(UTC)"] and len(text) == 4
    assert "(incomplete)" in text[-1] and "81.2 %" in "".join(text)

    assert main(["sessions", "--csv", "--data-dir", str(data_dir)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].split(",") == list(COLUMN_NAMES)
    rows = _csv(out)
    assert [r["student"] for r in rows] == ["Zoë", "Kim", "Kim"]  # oldest first
    assert rows[0]["routine_title"] == 'Salsa, "basic"'
    assert rows[1]["overall_pct"] == "81.25" and rows[1]["complete"] == "true"
    assert rows[2]["overall_pct"] == "" and rows[2]["complete"] == "false"  # not measured
    assert float(rows[1]["left_arm_pct"]) == 81.25 and rows[1]["scorer"]

    assert main(["sessions", "--json", "--student", "kim", "--data-dir", str(data_dir)]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [r["session_id"] for r in listed] == [1, 2] and listed[1]["overall_pct"] is None

    assert main(["sessions", "--student", "nobody", "--data-dir", str(data_dir)]) == 1
    assert "no student 'nobody'" in capsys.readouterr().err


def test_students_list(data_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["students", "--json", "--data-dir", str(data_dir)]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["student"], r["sessions"], r["complete_sessions"]) for r in rows] == [
        ("Kim", 2, 1),
        ("Zoë", 1, 1),
    ]
    assert main(["students", "--data-dir", str(data_dir)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("Kim") and "2 sessions (1 complete)" in lines[0]
    assert "1 session (1 complete)" in lines[1]


def test_progress_and_dashboard_as_csv(data_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["progress", "--student", "KIM", "--csv", "--data-dir", str(data_dir)]) == 0
    rows = _csv(capsys.readouterr().out)
    assert [r["session_id"] for r in rows] == ["1", "2"]
    # Zoë's session was 40 days ago: outside the default 4 weeks, inside 8.
    assert main(["progress", "--student", "zoë", "--csv", "--data-dir", str(data_dir)]) == 0
    assert _csv(capsys.readouterr().out) == []
    args = ["progress", "--student", "zoë", "--csv", "--weeks", "8", "--data-dir", str(data_dir)]
    assert main(args) == 0
    assert [r["student"] for r in _csv(capsys.readouterr().out)] == ["Zoë"]

    monday = (NOW - timedelta(days=NOW.weekday())).date()
    week = f"{monday.isocalendar()[0]}-W{monday.isocalendar()[1]:02d}"
    assert main(["dashboard", "--csv", "--week", week, "--data-dir", str(data_dir)]) == 0
    in_week = _csv(capsys.readouterr().out)
    expected = [
        str(i)
        for i, start in ((1, NOW - timedelta(days=1)), (2, NOW - timedelta(hours=1)))
        if start.date() >= monday
    ]
    assert [r["session_id"] for r in in_week] == expected
    # Nothing was written: --csv prints instead of making a page.
    assert not (data_dir / "reports").exists()
