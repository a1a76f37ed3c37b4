"""Log lines about bad messages, limited per sender: a flood of garbage must not flood the
log (or the disk it goes to)."""

from __future__ import annotations

import logging
from collections.abc import Callable

# At most this many lines a second per sender; the rest are counted, and the count logged.
BAD_LOG_PER_S = 5


class BadMessageLog:
    """One warning per bad message, at most :data:`BAD_LOG_PER_S` a second per sender."""

    def __init__(self, log: logging.Logger, clock: Callable[[], int]) -> None:
        self._log = log
        self._clock = clock
        self._window: dict[str, tuple[int, int, int]] = {}  # who -> (start, lines, held)

    def __call__(self, who: str, reason: str) -> None:
        now = self._clock()
        start, lines, held = self._window.get(who, (now, 0, 0))
        if now - start >= 1_000_000_000:
            if held:
                self._log.warning("%s: %d more bad messages were not logged", who, held)
            start, lines, held = now, 0, 0
        if lines < BAD_LOG_PER_S:
            self._log.warning("dropped a message from %s: %s", who, reason)
            lines += 1
        else:
            held += 1
        self._window[who] = (start, lines, held)
