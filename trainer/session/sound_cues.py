"""The sounds of one session: the count-in's and the routine's clicks, and its music.

:class:`SessionSound` follows the session's practice clock (negative in the countdown,
frozen while paused) and queues :class:`trainer.ui.snapshots.Cue` values for the window
to play: a click for each beat as the clock passes it (a beat reached too late, after a
stalled frame, is dropped rather than played out of time), the music started at its
offset as the routine starts, paused and resumed with the session, stopped at its end.
Pure: no sound here (``trainer.ui.sound`` plays the cues).
"""

from __future__ import annotations

from trainer.session.beat import Beat, BeatClock, count_in, count_in_interval_s
from trainer.session.timeline import Timeline
from trainer.ui.snapshots import Cue


class SessionSound:
    def __init__(self, timeline: Timeline, countdown_s: float) -> None:
        self.count_in = tuple(count_in(timeline.count_in_interval_s, countdown_s))
        self.count_in_bpm = 60.0 / count_in_interval_s(timeline.count_in_interval_s, countdown_s)
        self._clock = BeatClock([*self.count_in, *timeline.beats])
        self._music = timeline.music
        self._music_offset_s = timeline.music_offset_s
        self._music_on = False  # started and not stopped
        self._music_paused = False
        self._pending: list[Cue] = []

    def advance(self, practice_s: float) -> None:
        """The practice clock reached ``practice_s``: the beats passed since, and the music
        once the routine has started."""
        self._pending += [Cue("click", beat.accent) for beat in self._clock.due(practice_s)]
        if self._music is not None and not self._music_on and practice_s >= 0.0:
            self._music_on = True
            self._pending.append(
                Cue(
                    "music_start",
                    position_s=self._music_offset_s + practice_s,
                    path=str(self._music),
                )
            )

    def pause(self) -> None:
        if self._music_on and not self._music_paused:
            self._music_paused = True
            self._pending.append(Cue("music_pause"))

    def resume(self) -> None:
        if self._music_on and self._music_paused:
            self._music_paused = False
            self._pending.append(Cue("music_resume"))

    def stop(self) -> None:
        if self._music_on:
            self._music_on = False
            self._music = None
            self._pending.append(Cue("music_stop"))

    def last_beat(self, practice_s: float) -> Beat | None:
        """The beat the student last heard (or would have, muted)."""
        return self._clock.last(practice_s)

    def cues(self) -> list[Cue]:
        """The cues queued since the last call, in order."""
        out, self._pending = self._pending, []
        return out
