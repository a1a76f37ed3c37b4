"""Each node's clock offset from the server's, estimated from ping exchanges (NTP style).

The server stamps a ping with its send time ``t0``; the node stamps the ping's arrival
``t1`` and the pong's send time ``t2`` on its own clock; the server stamps the pong's
arrival ``t3``. Then

    offset = ((t0 - t1) + (t3 - t2)) / 2      (server clock - node clock)
    delay  = (t3 - t0) - (t2 - t1)            (the round trip, less the node's own time)

and the offset's error is at most half the delay's asymmetry. Exchanges that queued
somewhere have long delays, so, as NTP's clock filter does, the estimate is the offset of
the exchange with the shortest delay among the recent ones. Before any exchange the
one-way bound from ordinary messages (``arrival - send >= offset``, latency being
positive) gives a first estimate. Pure: times in, numbers out.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

# Recent exchanges kept: at two pings a second, the last eight seconds. Long enough to find
# one unqueued exchange, short enough to follow a clock that drifts (50 ppm: 0.4 ms in 8 s).
WINDOW = 16
# An exchange whose delay is negative by more than this is impossible (clocks stepped).
NEGATIVE_DELAY_TOLERANCE_NS = 100_000


@dataclass(frozen=True)
class OffsetSample:
    offset_ns: int  # server clock - node clock
    delay_ns: int  # round-trip delay of the exchange
    at_ns: int  # server clock when it completed (t3)


def exchange_sample(t0: int, t1: int, t2: int, t3: int) -> OffsetSample | None:
    """One exchange's offset and delay; ``None`` if its times are impossible."""
    delay = (t3 - t0) - (t2 - t1)
    if delay < -NEGATIVE_DELAY_TOLERANCE_NS or t2 < t1:
        return None
    return OffsetSample(((t0 - t1) + (t3 - t2)) // 2, max(delay, 0), t3)


class ClockOffsetEstimator:
    """The offset of one node's clock, from its exchanges and its one-way messages."""

    def __init__(self, window: int = WINDOW) -> None:
        self._samples: deque[OffsetSample] = deque(maxlen=window)
        self._one_way_bound_ns: int | None = None

    def add_exchange(self, t0: int, t1: int, t2: int, t3: int) -> OffsetSample | None:
        sample = exchange_sample(t0, t1, t2, t3)
        if sample is not None:
            self._samples.append(sample)
        return sample

    def add_one_way(self, node_send_ns: int, server_arrival_ns: int) -> None:
        """A message's send and arrival: the offset is at most their difference."""
        bound = server_arrival_ns - node_send_ns
        if self._one_way_bound_ns is None or bound < self._one_way_bound_ns:
            self._one_way_bound_ns = bound

    def reset(self) -> None:
        """A new node session (its process restarted): its clock may be another one."""
        self._samples.clear()
        self._one_way_bound_ns = None

    @property
    def best(self) -> OffsetSample | None:
        return min(self._samples, key=lambda s: s.delay_ns) if self._samples else None

    @property
    def offset_ns(self) -> int | None:
        best = self.best
        if best is not None:
            return best.offset_ns
        return self._one_way_bound_ns

    @property
    def round_trip_ns(self) -> int | None:
        best = self.best
        return None if best is None else best.delay_ns

    def to_server_ns(self, node_ns: int) -> int | None:
        """A node-clock time on the server's clock (``None`` before any estimate)."""
        offset = self.offset_ns
        return None if offset is None else node_ns + offset
