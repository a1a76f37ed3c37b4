"""Sync and fusion frame by frame, as the frames arrive: the server's pipeline.

:class:`LiveFusion` runs the live capture chain (:class:`capture.live.LiveCapture`: sync
with the calibration's offsets, the world mapping, sensors dropping out and coming back)
and finds the reference model by itself: from the performer's T-pose in front of the
reference sensor at the start, as in ``dojo reconstruct``. Until it is known the instants
are kept, then fused in one go.

Deterministic: the output depends only on the frames and their order, never on the wall
clock, so the same frames give the same fused skeletons in any process.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from capture.calibration.file import Calibration
from capture.frames import SkeletonFrame
from capture.fusion.model import FusedFrame, ReferenceModel, SensorView
from capture.live import LiveCapture, WorldInstant
from capture.reconstruct import (
    MIN_TPOSE_FRAMES,
    TPOSE_WINDOW_S,
    ReconstructionError,
)
from capture.skeleton import RECONSTRUCTION_JOINTS, TRACKED
from capture.sync import LIVE_MAX_WAIT_S

# Instants kept while waiting for the T-pose (beyond this the oldest go).
MAX_WAITING_INSTANTS = 30 * 20


@dataclass(frozen=True)
class LiveResult:
    """One fused instant: the fused skeleton and every sensor's skeleton in the world."""

    time_ns: int
    fused: FusedFrame
    view: SensorView
    sensor_ids: tuple[str, ...]  # the rows of ``view`` (reference first)


class LiveFusion:
    """Frames in (any sensor order), fused instants out; see the module docstring."""

    def __init__(
        self,
        calibration: Calibration,
        sensor_ids: Sequence[str] | None = None,
        method: str = "robust",
        reference: ReferenceModel | None = None,
        max_wait_s: float = LIVE_MAX_WAIT_S,
    ) -> None:
        self.capture = LiveCapture(calibration, method, max_wait_s, sensor_ids, reference)
        self.calibration = calibration
        self.sensor_ids = self.capture.sensor_ids
        self.method = method
        self.max_wait_s = max_wait_s
        self._waiting: list[WorldInstant] = []

    @property
    def reference(self) -> ReferenceModel | None:
        return self.capture.reference

    @property
    def fusing(self) -> bool:
        """True once the reference model is known (before: waiting for the T-pose)."""
        return self.capture.reference is not None

    @property
    def active_sensors(self) -> tuple[str, ...]:
        return self.capture.active_sensors

    @property
    def rebuilds(self) -> int:
        return self.capture.rebuilds

    @property
    def dropped_out_of_order(self) -> int:
        return self.capture.dropped_out_of_order

    def push(self, frame: SkeletonFrame) -> list[LiveResult]:
        out: list[LiveResult] = []
        for instant in self.capture.push(frame):
            if self.capture.reference is None:
                self._waiting.append(instant)
                if len(self._waiting) > MAX_WAITING_INSTANTS:
                    self._waiting.pop(0)
                out += self._try_reference()
            else:
                out.append(self._fuse(instant))
        return out

    def _fuse(self, instant: WorldInstant) -> LiveResult:
        view = self.capture.view(instant)
        return LiveResult(
            instant.time_ns, self.capture.fuser.step(view), view, self.capture.sensor_ids
        )

    def _try_reference(self) -> list[LiveResult]:
        """Build the reference model once the T-pose window is in; then fuse what waited."""
        times = np.array([w.time_ns for w in self._waiting], dtype=np.int64)
        ref_joints = np.array([w.joints[0] for w in self._waiting])
        ref_states = np.array([w.tracking[0] for w in self._waiting])
        body = list(RECONSTRUCTION_JOINTS)
        tracked = (ref_states[:, body] == TRACKED).all(axis=1)
        tracked &= np.isfinite(ref_joints[:, body]).all(axis=(1, 2))
        if tracked.sum() < MIN_TPOSE_FRAMES:
            return []
        first_ns = times[int(np.flatnonzero(tracked)[0])]
        if times[-1] - first_ns < TPOSE_WINDOW_S * 1e9:
            return []
        try:
            self.capture.reference_from(self._waiting)
        except ReconstructionError:
            return []
        waiting, self._waiting = self._waiting, []
        return [self._fuse(w) for w in waiting]
