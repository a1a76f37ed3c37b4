"""Sync and fusion frame by frame, as the frames arrive: the server's pipeline.

:class:`LiveFusion` pushes each skeleton frame into :class:`~capture.sync.LiveSync`, maps
every instant it releases to the world with the calibration, and fuses it with a method
(:func:`capture.reconstruct.make_fuser`). The reference model comes from the performer's
T-pose in front of the reference sensor at the start, as in ``dojo reconstruct``: until it
is known the instants are kept, then fused in one go.

Sensors come and go. A sensor silent for :data:`DROP_AFTER_S` of host time leaves the set
that sync waits for (so the instants after it are not each held back by
``LIVE_MAX_WAIT_S``), and rejoins with its next frame; if the timeline sensor goes, the
next live sensor takes over. Each change rebuilds the sync from the frames kept, and no
instant is emitted twice or out of order. The fuser always sees every sensor of the studio
(reference first), with NaN for those without a value.

Deterministic: the output depends only on the frames and their order, never on the wall
clock, so the same frames give the same fused skeletons in any process.
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from capture.calibration_file import Calibration
from capture.frames import SkeletonFrame
from capture.fusion import FusedFrame, ReferenceModel, SensorView
from capture.reconstruct import (
    MIN_TPOSE_FRAMES,
    TPOSE_WINDOW_S,
    ReconstructionError,
    WorldSequence,
    make_fuser,
    reference_for,
)
from capture.skeleton import JOINT_COUNT, RECONSTRUCTION_JOINTS, TRACKED
from capture.sync import LIVE_BUFFER_FRAMES, LIVE_MAX_WAIT_S, LiveSync

Array = npt.NDArray[np.float64]

# A sensor silent this long (host time) is left out of sync until it sends again: beyond
# LIVE_MAX_WAIT_S (after which sync stops waiting for it anyway) by a few frame periods.
DROP_AFTER_S = 0.3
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
        ids = list(calibration.sensor_ids if sensor_ids is None else sensor_ids)
        missing = sorted(set(ids) - set(calibration.sensor_ids))
        if missing:
            raise ReconstructionError(
                f"the calibration has no pose for sensors {missing}; it calibrates "
                f"{list(calibration.sensor_ids)}"
            )
        ref = calibration.reference_sensor
        if ref not in ids:
            raise ReconstructionError(f"the reference sensor {ref!r} is not among {ids}")
        self.calibration = calibration
        self.sensor_ids = (ref, *sorted(s for s in ids if s != ref))
        self.method = method
        self.max_wait_s = max_wait_s
        self._index = {sid: i for i, sid in enumerate(self.sensor_ids)}
        poses = np.array([calibration.world_from_sensor(s) for s in self.sensor_ids])
        self._rot, self._trans = poses[:, :3, :3], poses[:, :3, 3]
        self._forward = self._rot[:, :, 2].copy()
        self._offsets = {s.sensor_id: round(s.time_offset_ms * 1e6) for s in calibration.sensors}
        self._fuser = make_fuser(method)
        self.reference = reference
        if reference is not None:
            self._fuser.reset(reference)
        self._kept: dict[str, deque[SkeletonFrame]] = {
            sid: deque(maxlen=LIVE_BUFFER_FRAMES) for sid in self.sensor_ids
        }
        self._last_host: dict[str, int] = {}
        self._last_device: dict[str, int] = {}
        self._latest_host = 0
        self._active: tuple[str, ...] = ()
        self._sync: LiveSync | None = None
        self._last_emitted_ns: int | None = None
        self._waiting: list[tuple[int, Array, npt.NDArray[np.uint8]]] = []
        self.dropped_out_of_order = 0
        self.rebuilds = 0

    @property
    def fusing(self) -> bool:
        """True once the reference model is known (before: waiting for the T-pose)."""
        return self.reference is not None

    @property
    def active_sensors(self) -> tuple[str, ...]:
        return self._active

    def push(self, frame: SkeletonFrame) -> list[LiveResult]:
        sid = frame.sensor_id
        if sid not in self._index:
            return []  # a sensor this studio does not fuse
        last = self._last_device.get(sid)
        if last is not None and frame.device_time_ns <= last:
            self.dropped_out_of_order += 1
            return []
        self._last_device[sid] = frame.device_time_ns
        self._last_host[sid] = frame.host_time_ns
        self._latest_host = max(self._latest_host, frame.host_time_ns)
        self._kept[sid].append(frame)
        active = self._live_set()
        if active != self._active or self._sync is None:
            self._active = active
            self._rebuild()
        else:
            self._sync.push(frame)
        assert self._sync is not None
        return self._emit(self._sync.pop_ready())

    # ----- sensors coming and going -----
    def _live_set(self) -> tuple[str, ...]:
        horizon = self._latest_host - round(DROP_AFTER_S * 1e9)
        return tuple(
            s for s in self.sensor_ids if s in self._last_host and self._last_host[s] >= horizon
        )

    def _rebuild(self) -> None:
        """A new sync over the live sensors, fed the frames kept (instants already out are
        skipped when they come again)."""
        self.rebuilds += 1
        timeline = self.sensor_ids[0] if self.sensor_ids[0] in self._active else self._active[0]
        self._sync = LiveSync(
            list(self._active),
            timeline,
            {s: self._offsets.get(s, 0) for s in self._active},
            self.max_wait_s,
        )
        streams = [list(self._kept[s]) for s in self._active]
        for f in heapq.merge(*streams, key=lambda f: (f.host_time_ns, f.sensor_id)):
            self._sync.push(f)

    # ----- instants out -----
    def _emit(self, ready: list[tuple[int, Array, npt.NDArray[np.uint8]]]) -> list[LiveResult]:
        out: list[LiveResult] = []
        for t_ns, joints, states in ready:
            if self._last_emitted_ns is not None and t_ns <= self._last_emitted_ns:
                continue
            self._last_emitted_ns = t_ns
            world, full_states = self._to_world(joints, states)
            if self.reference is None:
                self._waiting.append((t_ns, world, full_states))
                if len(self._waiting) > MAX_WAITING_INSTANTS:
                    self._waiting.pop(0)
                out += self._try_reference()
            else:
                out.append(self._fuse(t_ns, world, full_states))
        return out

    def _to_world(
        self, joints: Array, states: npt.NDArray[np.uint8]
    ) -> tuple[Array, npt.NDArray[np.uint8]]:
        """Rows of the live set to every studio sensor's row, in the world frame."""
        full = np.full((len(self.sensor_ids), JOINT_COUNT, 3), np.nan)
        full_states = np.zeros((len(self.sensor_ids), JOINT_COUNT), dtype=np.uint8)
        rows = [self._index[s] for s in self._active]
        full[rows], full_states[rows] = joints, states
        world = np.einsum("sij,snj->sni", self._rot, full) + self._trans[:, None, :]
        return world, full_states

    def _view(self, t_ns: int, world: Array, states: npt.NDArray[np.uint8]) -> SensorView:
        return SensorView(t_ns / 1e9, world, states, self._trans, self._forward)

    def _fuse(self, t_ns: int, world: Array, states: npt.NDArray[np.uint8]) -> LiveResult:
        view = self._view(t_ns, world, states)
        return LiveResult(t_ns, self._fuser.step(view), view, self.sensor_ids)

    def _try_reference(self) -> list[LiveResult]:
        """Build the reference model once the T-pose window is in; then fuse what waited."""
        times = np.array([w[0] for w in self._waiting], dtype=np.int64)
        ref_joints = np.array([w[1][0] for w in self._waiting])
        ref_states = np.array([w[2][0] for w in self._waiting])
        body = list(RECONSTRUCTION_JOINTS)
        tracked = (ref_states[:, body] == TRACKED).all(axis=1)
        tracked &= np.isfinite(ref_joints[:, body]).all(axis=(1, 2))
        if tracked.sum() < MIN_TPOSE_FRAMES:
            return []
        first_ns = times[int(np.flatnonzero(tracked)[0])]
        if times[-1] - first_ns < TPOSE_WINDOW_S * 1e9:
            return []
        sequence = WorldSequence(
            times,
            self.sensor_ids,
            np.array([w[1] for w in self._waiting]),
            np.array([w[2] for w in self._waiting]),
            self._trans,
            self._forward,
        )
        try:
            reference = reference_for(self.method, sequence)
        except ReconstructionError:
            return []
        self.reference = reference
        self._fuser.reset(reference)
        waiting, self._waiting = self._waiting, []
        return [self._fuse(t, w, s) for t, w, s in waiting]
