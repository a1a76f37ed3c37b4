"""A session's foot IMUs: ``--imu`` parsed, the readers and buffers, and the live correction
of the fused feet from the IMUs' kicks (docs/imu.md).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.fusion.model import ReferenceModel
from capture.imu.driver import (
    DEFAULT_BAUD,
    DriverStats,
    ImuDriver,
    ImuDriverError,
    Opener,
    TimedSample,
)
from capture.imu.fusion import (
    FusionSettings,
    ImuCorrection,
    ImuFusionError,
    SensorSkeletons,
    StrapPrior,
    correct_feet,
)
from capture.imu.kicks import Kick
from capture.imu.series import SIDES, ImuSeries, ImuSeriesError
from trainer.errors import UserError

LIVE_WINDOW_S = 10.0


LIVE_UPDATE_S = 1.0


# A correction needs this much of a session (the T-pose hold and some motion).
LIVE_MIN_S = 4.0


def parse_imu_spec(text: str) -> dict[str, str]:
    """``left=PORT,right=PORT`` (either or both) as ``{"left": PORT, "right": PORT}``."""
    out: dict[str, str] = {}
    for item in (p.strip() for p in text.split(",")):
        if not item:
            continue
        side, eq, port = item.partition("=")
        side, port = side.strip().lower(), port.strip()
        if not eq or side not in SIDES or not port:
            raise UserError(
                f"--imu: {item!r} is not SIDE=PORT with SIDE left or right "
                "(e.g. left=/dev/ttyACM0,right=/dev/ttyACM1)"
            )
        if side in out:
            raise UserError(f"--imu: the {side} foot is given twice")
        out[side] = port
    if not out:
        raise UserError("--imu: give at least one foot, e.g. left=/dev/ttyACM0")
    if len(set(out.values())) < len(out):
        raise UserError("--imu: both feet name the same port")
    return out


@dataclass(frozen=True)
class LiveCorrection:
    """The latest correction run: corrected joints for the frames of its window."""

    times_s: FloatArray
    joints: FloatArray
    active: npt.NDArray[np.bool_]
    kicks: tuple[Kick, ...]


@dataclass
class RecentFrames:
    times: deque[float] = field(default_factory=deque)
    joints: deque[FloatArray] = field(default_factory=deque)
    sensor_joints: deque[FloatArray | None] = field(default_factory=deque)
    sensor_tracking: deque[npt.NDArray[np.uint8] | None] = field(default_factory=deque)


class FootImus:
    """The session's foot IMUs: readers, buffers, and corrections of the fused frames."""

    def __init__(
        self,
        ports: Mapping[str, str],
        reference: ReferenceModel | None = None,
        *,
        baudrate: int = DEFAULT_BAUD,
        rate_hz: int | None = None,
        settings: FusionSettings | None = None,
        opener: Opener | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        window_s: float = LIVE_WINDOW_S,
    ) -> None:
        self.drivers = {
            side: ImuDriver(
                port, baudrate=baudrate, rate_hz=rate_hz, opener=opener, clock_ns=clock_ns
            )
            for side, port in ports.items()
        }
        self.reference = reference
        self.settings = settings or FusionSettings()
        self.window_s = window_s
        self._samples: dict[str, deque[TimedSample]] = {s: deque() for s in self.drivers}
        # Every sample of the session, for the whole-session pass at its end.
        self._history: dict[str, list[TimedSample]] = {s: [] for s in self.drivers}
        self._frames = RecentFrames()
        self._lock = threading.Lock()
        self._latest: LiveCorrection | None = None
        # Runs whose window still starts at the session's first frame (the T-pose) learn
        # the straps; later windows start from what the last of them found.
        self._priors: dict[str, StrapPrior] = {}
        self._first_time: float | None = None
        self._kicks: list[Kick] = []
        self.last_error = ""
        self._stop = threading.Event()
        self._worker: threading.Thread | None = None

    # ----- lifecycle -----
    def start(self) -> None:
        """Reader threads for every foot and the correction worker."""
        try:
            for d in self.drivers.values():
                d.start()
        except ImuDriverError as exc:
            raise UserError(str(exc)) from exc
        self._stop.clear()
        self._worker = threading.Thread(target=self._run, name="foot imus", daemon=True)
        self._worker.start()

    def stop(self) -> None:
        self._stop.set()
        if self._worker is not None:
            self._worker.join(timeout=5.0)
            self._worker = None
        for d in self.drivers.values():
            d.close()

    def _run(self) -> None:
        while not self._stop.wait(LIVE_UPDATE_S):
            self.update()

    def pump(self) -> int:
        """Read every port once (for a caller's own loop instead of :meth:`start`)."""
        n = 0
        for d in self.drivers.values():
            while got := d.poll():
                n += len(got)
        return n

    def status(self) -> dict[str, DriverStats]:
        return {side: d.stats() for side, d in self.drivers.items()}

    # ----- data in -----
    def add_frame(
        self,
        time_s: float,
        joints: FloatArray,
        sensor_joints: FloatArray | None = None,
        sensor_tracking: npt.NDArray[np.uint8] | None = None,
    ) -> None:
        """One fused frame ``(25, 3)`` at ``time_s`` on the skeleton clock (host monotonic
        seconds); the sensors' own world-frame joints ``(S, 25, 3)`` and states if at hand."""
        with self._lock:
            f = self._frames
            if self._first_time is None:
                self._first_time = float(time_s)
            f.times.append(float(time_s))
            f.joints.append(np.asarray(joints, dtype=np.float64))
            f.sensor_joints.append(None if sensor_joints is None else np.asarray(sensor_joints))
            f.sensor_tracking.append(sensor_tracking)
            while f.times and f.times[-1] - f.times[0] > self.window_s:
                f.times.popleft()
                f.joints.popleft()
                f.sensor_joints.popleft()
                f.sensor_tracking.popleft()

    def _collect_samples(self) -> None:
        for side, d in self.drivers.items():
            buf = self._samples[side]
            got = d.drain()
            buf.extend(got)
            self._history[side].extend(got)
            while buf and (buf[-1].host_time_ns - buf[0].host_time_ns) / 1e9 > self.window_s + 1:
                buf.popleft()

    # ----- corrections -----
    def update(self) -> LiveCorrection | None:
        """Recompute the correction over the window now (the worker calls this)."""
        self._collect_samples()
        with self._lock:
            f = self._frames
            if len(f.times) < 30 or f.times[-1] - f.times[0] < LIVE_MIN_S:
                return None
            times = np.array(f.times)
            joints = np.stack(list(f.joints))
            sensors = None
            if all(s is not None for s in f.sensor_joints) and all(
                s is not None for s in f.sensor_tracking
            ):
                shapes = {s.shape for s in f.sensor_joints if s is not None}
                if len(shapes) == 1:
                    sensors = SensorSkeletons(
                        np.stack([s for s in f.sensor_joints if s is not None]),
                        np.stack([s for s in f.sensor_tracking if s is not None]),
                    )
        series = {}
        for side, buf in self._samples.items():
            if len(buf) < 100:
                continue
            try:
                series[side] = ImuSeries.from_samples(side, list(buf))
            except ImuSeriesError as exc:
                self.last_error = str(exc)
        if not series:
            return None
        reference = self.reference or ReferenceModel.from_t_pose(joints[0])
        from_start = times[0] == self._first_time
        priors = {} if from_start else self._priors
        try:
            result = correct_feet(times, joints, reference, series, self.settings, sensors, priors)
        except ImuFusionError as exc:
            self.last_error = str(exc)
            return None
        if from_start:
            self._priors = {side: track.prior for side, track in result.tracks.items()}
        live = LiveCorrection(times, result.joints, result.active, result.kicks)
        with self._lock:
            self._latest = live
            for k in result.kicks:
                if not any(
                    abs(k.peak_s - old.peak_s) < 0.2 and k.side == old.side for old in self._kicks
                ):
                    self._kicks.append(k)
        self.last_error = ""
        return live

    def correct(self, time_s: float, joints: FloatArray) -> FloatArray:
        """The frame at ``time_s`` with its feet and ankles corrected, if the latest run
        covers it and it lies in a kick; otherwise ``joints`` unchanged."""
        live = self._latest
        if live is None or live.times_s.size == 0:
            return joints
        i = int(np.argmin(np.abs(live.times_s - time_s)))
        if abs(live.times_s[i] - time_s) > 1e-3 or not live.active[i]:
            return joints
        return np.asarray(live.joints[i])

    def correct_session(
        self,
        times_s: FloatArray,
        joints: FloatArray,
        sensor_joints: FloatArray | None = None,
        sensor_tracking: npt.NDArray[np.uint8] | None = None,
    ) -> ImuCorrection | None:
        """The whole session at once (``(T, 25, 3)`` frames from the T-pose on, at
        ``times_s`` on the skeleton clock), with the forward and backward passes over all
        of it: what the session's final score uses. None when no foot sent enough."""
        with self._lock:
            self._collect_samples()
            history = {side: list(samples) for side, samples in self._history.items()}
        series = {}
        for side, samples in history.items():
            if len(samples) < 100:
                continue
            try:
                series[side] = ImuSeries.from_samples(side, samples)
            except ImuSeriesError as exc:
                self.last_error = str(exc)
        if not series or len(times_s) < 30:
            return None
        sensors = None
        if sensor_joints is not None and sensor_tracking is not None:
            sensors = SensorSkeletons(sensor_joints, sensor_tracking)
        reference = self.reference or ReferenceModel.from_t_pose(joints[0])
        try:
            return correct_feet(times_s, joints, reference, series, self.settings, sensors)
        except ImuFusionError as exc:
            self.last_error = str(exc)
            return None

    def kicks(self) -> list[Kick]:
        """Kicks detected so far in the session (skeleton clock)."""
        with self._lock:
            return sorted(self._kicks, key=lambda k: k.onset_s)
