"""A pseudo-terminal that plays a simulated IMU's bytes, so the real driver reads them.

The device's port is a stable path (a symbolic link to the current pty), like the
``/dev/serial/by-id/...`` link of a real board: :meth:`PtyDevice.unplug` closes the pty (the
reader gets an I/O error, as when a cable is pulled) and :meth:`PtyDevice.replug` makes a
new one behind the same path. POSIX only.

The link never replaces anything of the user's: a path that exists is refused unless it
is a dangling symbolic link to a pty (what a killed earlier run leaves behind).
"""

from __future__ import annotations

import math
import os
import select
import tempfile
import threading
import time
import tty
from collections.abc import Iterable
from pathlib import Path

from capture.errors import CaptureError

# Where pseudo-terminals live: Linux /dev/pts/N, macOS /dev/ttysNNN.
PTY_PREFIXES = ("/dev/pts/", "/dev/ttys")
# How long a frame the pty took in part may wait for the reader to take the rest (s):
# several frame periods of a 100-200 Hz board.
PARTIAL_FRAME_WAIT_S = 0.05


class PtyLinkError(CaptureError, ValueError):
    """A link path that cannot be the device's port; the message names it."""


def _link_target(path: Path) -> str | None:
    """Where a symbolic link points (``None``: not a link)."""
    try:
        return os.readlink(path)
    except OSError:
        return None


def is_stale_link(path: str | Path) -> bool:
    """A symbolic link to a pty that no longer exists: left by an earlier run that was killed."""
    target = _link_target(Path(path))
    return target is not None and target.startswith(PTY_PREFIXES) and not os.path.exists(target)


def check_link_path(path: str | Path) -> Path:
    """``path`` if the port's link may be made there: nothing is there, or a stale pty link."""
    p = Path(path)
    target = _link_target(p)
    if target is None and p.is_dir():
        raise PtyLinkError(f"{p}: is a folder; give a file name")
    if target is not None and is_stale_link(p):
        return p
    if target is not None and target.startswith(PTY_PREFIXES):
        raise PtyLinkError(
            f"{p}: links to {target}, a pty still open (another simulated IMU?); give another path"
        )
    if target is not None or p.exists():
        raise PtyLinkError(
            f"{p} exists; give a new path for the port's link (only a dangling link to a pty, "
            "left by an earlier run, is replaced)"
        )
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise PtyLinkError(f"{p}: {parent} is not a folder")
            break
    return p


class PtyDevice:
    """A fake serial device: bytes written here come out of :attr:`path` for a reader.

    ``link_path`` must be free (see :func:`check_link_path`, :class:`PtyLinkError`); missing
    folders above it are made.
    """

    def __init__(self, link_path: str | Path | None = None) -> None:
        if link_path is None:
            self._tmp: tempfile.TemporaryDirectory[str] | None = tempfile.TemporaryDirectory(
                prefix="dojo-imu-"
            )
            link_path = Path(self._tmp.name) / "imu"
        else:
            self._tmp = None
            link_path = check_link_path(link_path)
            try:
                link_path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise PtyLinkError(
                    f"{link_path}: cannot make its folder ({exc.strerror or exc})"
                ) from exc
        self.path = Path(link_path)
        self._target: str | None = None  # the pty our link points to
        self._master: int | None = None
        self._slave: int | None = None
        self._lock = threading.Lock()
        self.replug()

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def replug(self) -> None:
        """A fresh pty behind :attr:`path` (a no-op while plugged)."""
        with self._lock:
            if self._master is not None:
                return
            if self._target is not None and _link_target(self.path) != self._target:
                # Not our link any more (the user put something there): leave it be.
                check_link_path(self.path)
            master, slave = os.openpty()
            # Raw from the start: a cooked pty would buffer lines, echo, and eat control bytes
            # of binary frames written before the reader sets its own mode.
            tty.setraw(slave)
            target = os.ttyname(slave)
            try:
                self._link(target)
            except OSError as exc:
                os.close(master)
                os.close(slave)
                raise PtyLinkError(f"{self.path}: cannot make the link ({exc})") from exc
            # The pty keeps its slave end open so bytes queue up until a reader opens it.
            os.set_blocking(master, False)
            self._master, self._slave, self._target = master, slave, target

    def _link(self, target: str) -> None:
        """Point :attr:`path` at ``target`` in one step (a reader never sees it missing)."""
        for n in range(100):
            # A name of our own beside the link, so nothing of the user's is touched.
            tmp_link = self.path.with_name(f".{self.path.name}.{os.getpid()}-{n}.new")
            try:
                tmp_link.symlink_to(target)
            except FileExistsError:
                continue
            try:
                os.replace(tmp_link, self.path)
            except OSError:
                tmp_link.unlink()
                raise
            return
        raise FileExistsError(f"no free temporary name beside {self.path}")

    def unplug(self) -> None:
        """Close the pty: a reader's next read fails as on a pulled cable."""
        with self._lock:
            for fd in (self._master, self._slave):
                if fd is not None:
                    os.close(fd)
            self._master = self._slave = None

    def write(self, data: bytes) -> bool:
        """Send bytes; False (nothing sent) while unplugged, or while nobody reads and the
        pty's buffer is full: a board streaming to a port nobody reads loses its frames
        too, and the sender must not stall (``dojo imu simulate`` before a reader opens)."""
        with self._lock:
            if self._master is None:
                return False
            view = memoryview(data)
            try:
                view = view[os.write(self._master, view) :]
            except BlockingIOError:
                return False
            # A frame half taken: give the reader a moment for the rest. If it does not
            # come, the frame is cut, as on a real link, and the reader resyncs.
            deadline = time.monotonic() + PARTIAL_FRAME_WAIT_S
            while view and (left := deadline - time.monotonic()) > 0:
                select.select([], [self._master], [], left)
                try:
                    view = view[os.write(self._master, view) :]
                except BlockingIOError:
                    continue
            return True

    def read_commands(self) -> bytes:
        """Whatever the reader wrote to the device (its configuration commands)."""
        with self._lock:
            if self._master is None:
                return b""
            out = b""
            while select.select([self._master], [], [], 0)[0]:
                chunk = os.read(self._master, 4096)
                if not chunk:
                    break
                out += chunk
            return out

    def close(self) -> None:
        self.unplug()
        if self._target is not None and _link_target(self.path) == self._target:
            self.path.unlink()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> PtyDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def play(
    device: PtyDevice,
    frames: Iterable[tuple[float, bytes]],
    speed: float = 1.0,
    stop: threading.Event | None = None,
) -> int:
    """Write timed frames ``(seconds, bytes)`` at their times (``speed`` times real time);
    returns how many were written (frames due while unplugged are lost, as on a real link)."""
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a finite number above 0, got {speed!r}")
    start = time.monotonic()
    first: float | None = None
    written = 0
    for t_s, data in frames:
        if stop is not None and stop.is_set():
            break
        if first is None:
            first = t_s
        wait = (t_s - first) / speed - (time.monotonic() - start)
        if wait > 0:
            time.sleep(wait)
        if device.write(data):
            written += 1
    return written
