"""The count and the beat: the tempo from a routine file or from the motion, the beats on
the timeline at each part's tempo, the count-in, the session's sound cues, and the sound
output on SDL's dummy audio driver (a real mixer, nothing heard)."""

from __future__ import annotations

import math
import wave
from pathlib import Path

import numpy as np
import pytest

from capture.clip import clip_from_positions
from capture.poses import standing_pose
from capture.skeleton import Joint as J
from content.check import routine_problems
from content.errors import ContentError
from content.formats import parse_routine, routine_to_toml
from content.model import Routine
from trainer.session.beat import (
    COUNT_IN_BEATS,
    DEFAULT_BPM,
    LATE_CLICK_S,
    Beat,
    BeatClock,
    count_in,
    motion_bpm,
    part_beats,
)
from trainer.session.sound_cues import SessionSound
from trainer.session.timeline import build_timeline
from trainer.ui.snapshots import Cue

FPS = 30.0


def _stepping(seconds: float, steps_per_min: float, fps: float = FPS) -> np.ndarray:
    """A standing body whose feet step in place: each foot rises in turn, one step a beat."""
    base = standing_pose(1.75).astype(np.float64)
    t = np.arange(round(seconds * fps)) / fps
    phase = 2.0 * math.pi * t * steps_per_min / 60.0 / 2.0  # a left and a right per cycle
    pos = np.repeat(base[None], t.size, axis=0)
    left = 0.12 * np.maximum(0.0, np.sin(phase))
    right = 0.12 * np.maximum(0.0, -np.sin(phase))
    for joints, lift in (((J.AnkleLeft, J.FootLeft), left), ((J.AnkleRight, J.FootRight), right)):
        for j in joints:
            pos[:, j, 1] += lift
    return pos


def _clip(pos: np.ndarray, fps: float = FPS):
    return clip_from_positions(pos, fps)


def test_the_beat_is_found_from_a_motion_that_keeps_one() -> None:
    for bpm in (72.0, 96.0, 120.0):
        found = motion_bpm(_stepping(20.0, bpm), FPS)
        assert found is not None and found == pytest.approx(bpm, rel=0.03), (bpm, found)
    # A slow figure (one step each 1.5 s) is counted in halves, into the counting range.
    slow = motion_bpm(_stepping(30.0, 40.0), FPS)
    assert slow is not None and slow == pytest.approx(80.0, rel=0.03)
    # A held pose and a clip too short to tell have no beat.
    still = np.repeat(standing_pose(1.75)[None].astype(np.float64), 600, axis=0)
    assert motion_bpm(still, FPS) is None
    assert motion_bpm(_stepping(2.0, 96.0), FPS) is None


def test_beats_of_a_part_and_the_count_in() -> None:
    beats = part_beats(10.0, 13.0, 0.75)
    assert [b.time_s for b in beats] == pytest.approx([10.0, 10.75, 11.5, 12.25, 13.0])
    assert [b.number for b in beats] == [1, 2, 3, 4, 1]
    assert [b.accent for b in beats] == [True, False, False, False, True]
    full = count_in(0.5, 3.0)
    assert [b.time_s for b in full] == pytest.approx([-2.0, -1.5, -1.0, -0.5])
    assert [b.number for b in full] == [1, 2, 3, 4] and all(b.count_in for b in full)
    # A beat that fits three times counts its last three ("2, 3, 4").
    three = count_in(1.0, 3.0)
    assert [b.time_s for b in three] == pytest.approx([-3.0, -2.0, -1.0])
    assert [b.number for b in three] == [2, 3, 4]
    # One too slow for three to fit (a half-speed start) is counted in at twice its rate.
    halves = count_in(2.0, 3.0)
    assert [b.time_s for b in halves] == pytest.approx([-3.0, -2.0, -1.0])


def test_the_beat_clock_hands_out_each_beat_once_and_drops_late_ones() -> None:
    clock = BeatClock([Beat(t, False) for t in (0.0, 0.5, 1.0, 1.5)])
    assert [b.time_s for b in clock.due(0.01)] == [0.0]
    assert clock.due(0.2) == []
    # A stall: 0.5 is long past (more than LATE_CLICK_S) when the clock reaches 1.05.
    assert LATE_CLICK_S < 1.05 - 0.5
    assert [b.time_s for b in clock.due(1.05)] == [1.0]
    last = clock.last(1.2)
    assert last is not None and last.time_s == 1.0 and clock.last(-0.1) is None


ROUTINE = """
id = "steps"
title = "Steps"
style = "dance"
level = "beginner"
{extra}

[[segment]]
clip = "steps"
start_s = 0.0
end_s = 8.0
tempo = {tempo}
"""


def _routine(extra: str = "", tempo: float = 1.0, source: str = "<text>") -> Routine:
    return parse_routine(ROUTINE.format(extra=extra, tempo=tempo), source)


def test_a_routine_file_states_its_beat_and_music(tmp_path: Path) -> None:
    routine = _routine('bpm = 96\nmusic = "music/steps.ogg"\nmusic_offset_s = 1.5')
    assert (routine.bpm, routine.music, routine.music_offset_s) == (96.0, "music/steps.ogg", 1.5)
    assert parse_routine(routine_to_toml(routine)) == routine
    assert _routine().bpm is None and _routine().music == ""
    with pytest.raises(ContentError, match=r"bpm.*30.*300"):
        _routine("bpm = 500")
    with pytest.raises(ContentError, match=r"music: expected an audio file"):
        _routine('music = "steps.txt"')
    # The music is found beside the routine file; one that is not there is a problem.
    source = tmp_path / "steps.toml"
    with_music = _routine('music = "steps.wav"', source=str(source))
    assert with_music.music_path() == tmp_path / "steps.wav"
    problems = routine_problems(with_music, lambda name: 10.0)
    assert [p.field for p in problems] == ["music"] and "steps.wav" in problems[0].message
    (tmp_path / "steps.wav").write_bytes(b"RIFF")
    assert routine_problems(with_music, lambda name: 10.0) == []


def test_the_timeline_beats_follow_each_part_and_slow_practice() -> None:
    clips = {"steps": _clip(_stepping(10.0, 96.0))}
    stated = build_timeline(_routine("bpm = 90"), clips)
    assert (stated.bpm, stated.bpm_source) == (90.0, "routine")
    gaps = np.diff([b.time_s for b in stated.beats])
    assert gaps == pytest.approx(60.0 / 90.0)
    # Half speed: the same beat at half the rate; slow practice on top.
    slow = build_timeline(_routine("bpm = 90", tempo=0.5), clips, practice_tempo=0.75)
    assert np.diff([b.time_s for b in slow.beats]) == pytest.approx(60.0 / 90.0 / 0.375)
    assert slow.count_in_interval_s == pytest.approx(60.0 / 90.0 / 0.375)
    found = build_timeline(_routine(), clips)
    assert found.bpm_source == "motion" and found.bpm == pytest.approx(96.0, rel=0.03)
    still = {"steps": _clip(np.repeat(standing_pose(1.75)[None].astype(float), 300, axis=0))}
    none = build_timeline(_routine(), still)
    assert (none.bpm, none.bpm_source) == (DEFAULT_BPM, "default")


def test_music_plays_at_full_speed_only(tmp_path: Path) -> None:
    clips = {"steps": _clip(_stepping(10.0, 96.0))}
    source = str(tmp_path / "steps.toml")
    full = build_timeline(_routine('music = "a.ogg"', source=source), clips)
    assert full.music == tmp_path / "a.ogg" and full.music_note == ""
    slow = build_timeline(_routine('music = "a.ogg"', source=source), clips, practice_tempo=0.75)
    assert slow.music is None and "full speed" in slow.music_note


def test_the_session_sound_counts_in_clicks_the_beat_and_plays_the_music(tmp_path: Path) -> None:
    clips = {"steps": _clip(_stepping(10.0, 96.0))}
    routine = _routine(
        'bpm = 120\nmusic = "a.ogg"\nmusic_offset_s = 2.0', source=str(tmp_path / "r.toml")
    )
    timeline = build_timeline(routine, clips)
    sound = SessionSound(timeline, countdown_s=3.0)
    cues: list[Cue] = []
    for k in range(-90, 60):  # the countdown's 3 s and the routine's first 2 s, at 30 fps
        t = k / 30.0
        sound.advance(t)
        if k == 30:
            sound.pause()
            sound.pause()  # twice is once
            sound.resume()
        cues += sound.cues()
    clicks = [c for c in cues if c.kind == "click"]
    assert len(sound.count_in) == COUNT_IN_BEATS
    # Four count-in clicks, then the beats of 0 .. 2 s at 0.5 s: five.
    assert len(clicks) == COUNT_IN_BEATS + 4
    assert [c.accent for c in clicks[:4]] == [True, False, False, False]
    kinds = [c.kind for c in cues if c.kind != "click"]
    assert kinds == ["music_start", "music_pause", "music_resume"]
    start = next(c for c in cues if c.kind == "music_start")
    assert start.position_s == pytest.approx(2.0) and start.path == str(tmp_path / "a.ogg")
    sound.stop()
    sound.stop()
    assert [c.kind for c in sound.cues()] == ["music_stop"]


def _wav(path: Path, seconds: float = 2.0) -> Path:
    rate = 22050
    t = np.arange(round(seconds * rate)) / rate
    samples = (0.2 * 32767 * np.sin(2 * math.pi * 440.0 * t)).astype(np.int16)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(samples.tobytes())
    return path


def test_the_sound_output_plays_cues_headless_without_waiting(tmp_path: Path) -> None:
    from trainer.ui._pygame import pygame
    from trainer.ui.sound import SoundOut

    out = SoundOut(headless=True)
    try:
        assert out.working and out.note == "no sound (headless)"
        out.play([Cue("click", True), Cue("click")], muted=False)
        assert out.played == 2
        # Handed to the mixer's own thread: still sounding when play() has returned (what
        # that costs the live loop is measured by `dojo bench live`, not asserted here).
        assert pygame.mixer.get_busy()
        music = _wav(tmp_path / "song.wav")
        out.play([Cue("music_start", position_s=0.0, path=str(music))], muted=False)
        assert pygame.mixer.music.get_busy()
        out.play([Cue("music_pause")], muted=True)
        assert pygame.mixer.music.get_volume() == 0.0
        out.play([Cue("music_resume")], muted=False)
        assert pygame.mixer.music.get_volume() > 0.5
        out.play([Cue("music_stop")], muted=False)
        assert not pygame.mixer.music.get_busy()
        # A file that will not play costs the music, with a note, never the session.
        bad = tmp_path / "broken.ogg"
        bad.write_bytes(b"not audio")
        out.play([Cue("music_start", path=str(bad))], muted=False)
        with pytest.raises(ValueError, match="unknown sound cue"):
            out.play([Cue("whistle")], muted=False)
    finally:
        out.close()


def test_a_slow_beat_shows_the_coming_move_two_beats_ahead() -> None:
    from trainer.session.engine import NEXT_MOVE_AHEAD_S, coming_lead_s

    clips = {"steps": _clip(_stepping(10.0, 96.0))}
    slow = build_timeline(_routine("bpm = 30", tempo=0.5), clips)  # 4 s a beat
    assert coming_lead_s(slow, 12.0) == pytest.approx(8.0)
    brisk = build_timeline(_routine("bpm = 120"), clips)  # 0.5 s a beat
    assert coming_lead_s(brisk, 4.0) == NEXT_MOVE_AHEAD_S
