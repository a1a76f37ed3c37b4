"""A pseudo-terminal that plays a simulated IMU's bytes, so the real driver reads them.

The device's port is a stable path (a symbolic link to the current pty), like the
``/dev/serial/by-id/...`` link of a real board: :meth:`PtyDevice.unplug` closes the pty (the
reader gets an I/O error, as when a cable is pulled) and :meth:`PtyDevice.replug` makes a
new one behind the same path. POSIX only.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
import tty
from collections.abc import Iterable
from pathlib import Path


class PtyDevice:
    """A fake serial device: bytes written here come out of :attr:`path` for a reader."""

    def __init__(self, link_path: str | Path | None = None) -> None:
        if link_path is None:
            self._tmp: tempfile.TemporaryDirectory[str] | None = tempfile.TemporaryDirectory(
                prefix="dojo-imu-"
            )
            link_path = Path(self._tmp.name) / "imu"
        else:
            self._tmp = None
        self.path = Path(link_path)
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
            master, slave = os.openpty()
            # Raw from the start: a cooked pty would buffer lines, echo, and eat control bytes
            # of binary frames written before the reader sets its own mode.
            tty.setraw(slave)
            # The pty keeps its slave end open so bytes queue up until a reader opens it.
            self._master, self._slave = master, slave
            tmp_link = self.path.with_name(self.path.name + ".new")
            if tmp_link.is_symlink() or tmp_link.exists():
                tmp_link.unlink()
            tmp_link.symlink_to(os.ttyname(slave))
            os.replace(tmp_link, self.path)

    def unplug(self) -> None:
        """Close the pty: a reader's next read fails as on a pulled cable."""
        with self._lock:
            for fd in (self._master, self._slave):
                if fd is not None:
                    os.close(fd)
            self._master = self._slave = None

    def write(self, data: bytes) -> bool:
        """Send bytes; False (nothing sent) while unplugged."""
        with self._lock:
            if self._master is None:
                return False
            view = memoryview(data)
            while view:
                n = os.write(self._master, view)
                view = view[n:]
            return True

    def read_commands(self) -> bytes:
        """Whatever the reader wrote to the device (its configuration commands)."""
        import select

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
        if self.path.is_symlink():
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
