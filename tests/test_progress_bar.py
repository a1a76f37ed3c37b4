"""The progress line: drawn in place on a terminal, with the time left; silent elsewhere."""

from __future__ import annotations

import io

import pytest

from trainer import progress_bar
from trainer.progress_bar import ProgressBar, bar_line


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_line_says_how_far_and_how_long_is_left() -> None:
    line = bar_line("wand phase", 5.0, 10.0, elapsed_s=4.0, unit="s")
    assert line.startswith("wand phase [############............]  50%")
    assert "5.0 of 10.0 s" in line and line.endswith(", 4 s left")
    # No guess before a second of work, none at the end; long waits in minutes.
    assert "left" not in bar_line("x", 1, 10, elapsed_s=0.5)
    assert "left" not in bar_line("x", 10, 10, elapsed_s=30.0)
    assert bar_line("x", 1, 10, elapsed_s=20.0).endswith(", 3 min 00 s left")
    assert "100%" in bar_line("x", 12, 10, elapsed_s=2.0)  # never past the end


def test_a_terminal_sees_one_line_redrawn_and_a_log_sees_nothing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    now = [0.0]
    out = Terminal()
    monkeypatch.setattr(progress_bar.sys, "stdout", Terminal())
    with ProgressBar("simulating", 4.0, "s", stream=out, clock=lambda: now[0]) as bar:
        assert bar.enabled
        for step in range(1, 5):
            now[0] = float(step)
            bar.update(float(step))
        bar.update(4.0)  # within the redraw interval: not drawn again
    text = out.getvalue()
    assert text.count("\r") == 5 and text.endswith("\n")  # four updates and the close
    assert "simulating [" in text and "3.0 of 4.0 s" in text and "s left" in text
    # Piped or logged (no terminal), or under --json: nothing at all.
    log = io.StringIO()
    with ProgressBar("simulating", 4.0, stream=log) as quiet:
        assert not quiet.enabled
        quiet.update(2.0)
    assert log.getvalue() == ""
    off = Terminal()
    with ProgressBar("x", 1.0, stream=off, enabled=False) as bar:
        bar.update(0.5)
    assert off.getvalue() == ""
    assert list(ProgressBar("x", 3.0, stream=log).over([1, 2, 3], float)) == [1, 2, 3]


def test_a_note_goes_above_the_bar_on_a_terminal_and_is_a_plain_line_in_a_log(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(progress_bar.sys, "stdout", Terminal())
    out = Terminal()
    bar = ProgressBar("importing", 2.0, stream=out, clock=lambda: 5.0)
    bar.update(1.0)
    bar.note("[1/2] a.bvh: imported")
    lines = out.getvalue().split("\r")
    # The bar, wiped, the note on its own line, the bar drawn again under it.
    assert lines[1].startswith("importing [") and lines[2].strip() == ""
    assert lines[3].startswith("[1/2] a.bvh: imported\n") and lines[4].startswith("importing [")
    log = io.StringIO()
    ProgressBar("importing", 2.0, stream=log).note("[1/2] a.bvh: imported")
    assert log.getvalue() == "[1/2] a.bvh: imported\n"
