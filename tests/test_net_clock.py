"""Clock offsets from ping exchanges: exact for symmetric delays, the shortest exchange wins."""

from __future__ import annotations

import numpy as np

from capture.net.clock import ClockOffsetEstimator, exchange_sample

OFFSET_NS = 7_654_321_000  # server clock - node clock


def exchange(t0: int, d1: int, proc: int, d2: int) -> tuple[int, int, int, int]:
    """Times of one exchange with delays d1 (to the node) and d2 (back), in ns."""
    t1 = t0 + d1 - OFFSET_NS
    t2 = t1 + proc
    return t0, t1, t2, t2 + OFFSET_NS + d2


def test_symmetric_exchange_gives_the_exact_offset_and_delay() -> None:
    s = exchange_sample(*exchange(10**9, 300_000, 50_000, 300_000))
    assert s is not None
    assert s.offset_ns == OFFSET_NS and s.delay_ns == 600_000


def test_asymmetric_delay_errs_by_half_the_asymmetry_and_the_shortest_exchange_wins() -> None:
    rng = np.random.default_rng(4)
    est = ClockOffsetEstimator()
    t0 = 0
    for _ in range(16):
        t0 += 500_000_000
        # Queued exchanges: one leg waits up to 20 ms somewhere.
        est.add_exchange(*exchange(t0, 200_000 + int(rng.integers(0, 20_000_000)), 30_000, 200_000))
    est.add_exchange(*exchange(t0 + 1, 210_000, 30_000, 190_000))  # the quiet one
    assert est.offset_ns is not None
    assert abs(est.offset_ns - OFFSET_NS) <= 10_000  # half of its 20 us asymmetry
    assert est.round_trip_ns == 400_000
    assert est.to_server_ns(5) == est.offset_ns + 5


def test_one_way_bound_before_any_exchange_and_impossible_exchanges() -> None:
    est = ClockOffsetEstimator()
    assert est.offset_ns is None and est.to_server_ns(0) is None
    for latency in (900_000, 400_000, 700_000):
        est.add_one_way(1_000, 1_000 + OFFSET_NS + latency)
    assert est.offset_ns == OFFSET_NS + 400_000  # the smallest latency bounds it
    t0, t1, t2, t3 = exchange(0, 100_000, 10_000, 100_000)
    assert est.add_exchange(t0, t1, t2, t0 - 10**6) is None  # arrives before it was sent
    assert est.add_exchange(t0, t1, t1 - 1, t3) is None  # node replied before receiving
    assert est.offset_ns == OFFSET_NS + 400_000
    est.reset()
    assert est.offset_ns is None
