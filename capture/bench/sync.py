"""Speed of the live sync (``dojo bench reconstruct``): a frame pushed and its instants
popped, eight sensors, against the same sync interpolating from each sensor's whole buffer
(how it worked before; kept here as the baseline)."""

from __future__ import annotations

import time

import numpy as np

from capture.arrays import IntArray
from capture.clip import MotionClip
from capture.frames import SkeletonFrame
from capture.layout import load_layout
from capture.sim.studio import SimulatedStudio, SimulationConfig
from capture.sync import LiveSync

BENCH_SECONDS = 10.0


class WholeBufferSync(LiveSync):
    """The baseline: every buffered frame of a sensor goes into each interpolation."""

    def _frames_used(self, times: IntArray, t_ns: int) -> tuple[int, int]:
        return 0, int(times.size)


def _run(sync_type: type[LiveSync], frames: list[SkeletonFrame], ids: list[str]) -> float:
    """Seconds per instant for one pass over ``frames``."""
    sync = sync_type(ids, ids[0])
    instants = 0
    start = time.perf_counter()
    for frame in frames:
        sync.push(frame)
        instants += len(sync.pop_ready())
    return (time.perf_counter() - start) / max(1, instants)


def bench_sync(clip: MotionClip, repeats: int = 5, seed: int = 0) -> dict[str, float]:
    """Median microseconds per instant, frames around the instant and whole buffer."""
    studio = SimulatedStudio(
        clip, load_layout("eight"), SimulationConfig(seconds=BENCH_SECONDS, seed=seed)
    )
    frames = [f for f in studio.frames(("skeleton",)) if isinstance(f, SkeletonFrame)]
    ids = [s.sensor_id for s in studio.sensors()]
    near, whole = [], []
    for _ in range(max(1, repeats)):  # interleaved, so both see the same machine load
        near.append(_run(LiveSync, frames, ids))
        whole.append(_run(WholeBufferSync, frames, ids))
    return {
        "sync_near_8_us": 1e6 * float(np.median(near)),
        "sync_whole_8_us": 1e6 * float(np.median(whole)),
    }
