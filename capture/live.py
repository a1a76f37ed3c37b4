"""The live capture chain: sensor frames in, one fused world skeleton per instant out.

:class:`LiveCapture` joins the pieces a live session needs, frame by frame: the bounded-delay
sync (:class:`capture.sync.LiveSync`, with the calibration's latency offsets), the mapping of
every sensor to the world (the calibration's poses), the reference model measured from a
T-pose, and a fuser (:func:`capture.reconstruct.make_fuser`). It also keeps track of which
sensors have gone quiet, so the session can say which one is missing while it keeps fusing
the others. No I/O: frames are pushed in, results are returned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from capture.calibration_file import Calibration
from capture.frames import SkeletonFrame
from capture.fusion import FusedFrame, ReferenceModel, SensorView
from capture.reconstruct import ReconstructionError, WorldSequence, make_fuser, reference_for
from capture.sync import LIVE_MAX_WAIT_S, LiveSync

Array = npt.NDArray[np.float64]

# A sensor with no frame for this long (host time) is reported missing: five frames at
# 30 fps, longer than any late frame or short drop a working sensor produces.
MISSING_AFTER_S = 0.17


@dataclass(frozen=True)
class WorldInstant:
    """One synced instant of every sensor, mapped to the world frame."""

    time_ns: int
    joints: Array  # (S, 25, 3), sensor order of :attr:`LiveCapture.sensor_ids`
    tracking: npt.NDArray[np.uint8]  # (S, 25)


class LiveCapture:
    """Sync, map and fuse a studio's skeleton frames as they arrive.

    ``push(frame)`` returns the instants that became ready; ``fuse(instant)`` gives the
    fused skeleton once :meth:`set_reference` (or :meth:`reference_from`) has been called.
    ``max_wait_s``: how long after an instant a late sensor is waited for before the
    instant is fused without it (see :class:`capture.sync.LiveSync`).
    """

    def __init__(
        self,
        calibration: Calibration,
        method: str = "robust",
        max_wait_s: float = LIVE_MAX_WAIT_S,
    ) -> None:
        ref = calibration.reference_sensor
        self.sensor_ids: tuple[str, ...] = (
            ref,
            *sorted(s for s in calibration.sensor_ids if s != ref),
        )
        self.method = method
        offsets = {s.sensor_id: round(s.time_offset_ms * 1e6) for s in calibration.sensors}
        self.sync = LiveSync(self.sensor_ids, ref, offsets, max_wait_s)
        poses = np.array([calibration.world_from_sensor(s) for s in self.sensor_ids])
        self._rotation = poses[:, :3, :3]
        self._translation = poses[:, :3, 3]
        self.sensor_positions = self._translation.copy()
        self.sensor_forward = self._rotation[:, :, 2].copy()
        self.fuser = make_fuser(method)
        self.reference: ReferenceModel | None = None
        self._last_host_ns: dict[str, int] = {}
        self._latest_host_ns = 0

    def push(self, frame: SkeletonFrame) -> list[WorldInstant]:
        """Feed one frame (a frame of a sensor the calibration does not know is an error)."""
        self._last_host_ns[frame.sensor_id] = frame.host_time_ns
        self._latest_host_ns = max(self._latest_host_ns, frame.host_time_ns)
        self.sync.push(frame)
        out = []
        for t_ns, joints, states in self.sync.pop_ready():
            world = np.einsum("sij,snj->sni", self._rotation, joints)
            world += self._translation[:, None, :]
            out.append(WorldInstant(t_ns, world, states))
        return out

    def missing_sensors(self) -> tuple[str, ...]:
        """Sensors that have sent nothing for ``MISSING_AFTER_S`` (or nothing yet)."""
        limit = self._latest_host_ns - round(MISSING_AFTER_S * 1e9)
        return tuple(s for s in self.sensor_ids if self._last_host_ns.get(s, -(2**62)) < limit)

    def reference_from(self, instants: list[WorldInstant]) -> ReferenceModel:
        """Measure the performer's reference model from T-pose instants and use it.

        Raises :class:`ReconstructionError` when the front sensor never saw the whole body.
        """
        if not instants:
            raise ReconstructionError("no frames arrived during the T-pose")
        sequence = WorldSequence(
            np.array([i.time_ns for i in instants], dtype=np.int64),
            self.sensor_ids,
            np.stack([i.joints for i in instants]),
            np.stack([i.tracking for i in instants]),
            self.sensor_positions,
            self.sensor_forward,
        )
        reference = reference_for(self.method, sequence)
        self.set_reference(reference)
        return reference

    def set_reference(self, reference: ReferenceModel) -> None:
        self.reference = reference
        self.fuser.reset(reference)

    def fuse(self, instant: WorldInstant) -> FusedFrame:
        if self.reference is None:
            raise ReconstructionError("fusing needs the reference model: measure the T-pose first")
        view = SensorView(
            instant.time_ns / 1e9,
            instant.joints,
            instant.tracking,
            self.sensor_positions,
            self.sensor_forward,
        )
        return self.fuser.step(view)
