"""``dojo imu list|monitor|simulate``, and the foot IMUs of a live session (``FootImus``).

The API for ``dojo train --imu left=PORT,right=PORT`` (documented in ``docs/imu.md``)::

    imus = FootImus(parse_imu_spec(args.imu))
    imus.start()                                   # one reader thread per foot
    for each fused frame (skeleton clock = host monotonic seconds, as capture.net.server):
        imus.add_frame(time_s, joints, view.joints, view.tracking)   # the last two optional
        joints = imus.correct(time_s, joints)      # corrected once a correction covers it
    imus.stop()

Corrections are recomputed on a worker thread over the last :data:`LIVE_WINDOW_S` every
:data:`LIVE_UPDATE_S`; a frame is corrected once a run that covers it has finished (about
one to two seconds after it was taken), so a live view shows the depth skeleton first and
the corrected feet in replays, scores and recordings.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np

from capture.imu.driver import (
    DEFAULT_BAUD,
    DriverStats,
    ImuDriver,
    ImuDriverError,
    TimedSample,
)
from capture.imu.series import SIDES
from trainer.arg_types import (
    MOTION_HELP,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
)
from trainer.errors import UserError

# USB vendor ids of the boards and USB-serial chips hobby IMU boards use.
KNOWN_VENDORS = {
    0x2341: "Arduino",
    0x2A03: "Arduino",
    0x1A86: "CH340 USB-serial",
    0x10C4: "CP210x USB-serial",
    0x0403: "FTDI USB-serial",
    0x303A: "Espressif",
    0x239A: "Adafruit",
}


# The info frame carries the rate as 16 bits.
MAX_RATE_HZ = 65535


def rate_hz(text: str) -> int:
    """A sample rate for ``--rate``: an integer of 1 to :data:`MAX_RATE_HZ`."""
    value = positive_int(text)
    if value > MAX_RATE_HZ:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_RATE_HZ} Hz, got {text!r}")
    return value


# ----------------------------------------------------------------------------- commands
def list_ports() -> list[tuple[str, str, str]]:
    """(device, description, what it looks like) for every serial port of this computer."""
    from serial.tools import list_ports as lp

    out = []
    for p in sorted(lp.comports(), key=lambda p: p.device):
        kind = KNOWN_VENDORS.get(p.vid or -1, "")
        ids = f"{p.vid:04x}:{p.pid:04x}" if p.vid is not None and p.pid is not None else ""
        note = f"{kind} ({ids})" if kind else ids
        out.append((p.device, p.description or "", note))
    return out


def run_imu_list(args: argparse.Namespace) -> int:
    ports = list_ports()
    if args.json:
        keys = ("device", "description", "note")
        print(json.dumps([dict(zip(keys, port, strict=True)) for port in ports], indent=2))
        return 0
    if not ports:
        print("no serial ports found")
        return 0
    for device, description, note in ports:
        likely = "  <- a USB board" if note and note[0].isalpha() else ""
        print(f"{device:24s} {description:32s} {note}{likely}")
    return 0


def _format_stats(s: DriverStats, last: TimedSample | None) -> str:
    state = "connected" if s.connected else f"waiting ({s.last_error or 'not open'})"
    line = (
        f"{s.url}: {state}; {s.rate_hz:6.1f} Hz, {s.frames} frames, {s.dropped} dropped, "
        f"{s.crc_errors} bad CRC, {s.reconnects} reconnects"
    )
    if last is not None:
        sample = last.sample
        a, g = np.array(sample.accel_g), np.array(sample.gyro_dps)
        line += (
            f"\n  accel g [{a[0]:+6.3f} {a[1]:+6.3f} {a[2]:+6.3f}] |a| {np.linalg.norm(a):5.3f}"
            f"   gyro dps [{g[0]:+8.2f} {g[1]:+8.2f} {g[2]:+8.2f}]"
        )
    return line


def run_imu_monitor(args: argparse.Namespace) -> int:
    driver = ImuDriver(
        args.port,
        baudrate=args.baud,
        rate_hz=args.rate,
        text_mode=args.text,
        configure=not args.no_config,
    )
    deadline = None if args.seconds is None else time.monotonic() + args.seconds
    next_print = time.monotonic() + args.interval
    last = None
    try:
        if not driver.open():
            print(
                f"{args.port}: not there yet ({driver.stats().last_error}); waiting",
                file=sys.stderr,
            )
        while deadline is None or time.monotonic() < deadline:
            got = driver.poll()
            if got:
                last = got[-1]
            elif not driver.connected:
                time.sleep(0.05)
            if time.monotonic() >= next_print:
                print(_format_stats(driver.stats(), last), flush=True)
                next_print += args.interval
    except ImuDriverError as exc:
        raise UserError(str(exc)) from exc
    except KeyboardInterrupt:
        pass
    finally:
        driver.close()
    s = driver.stats()
    info = f", device {s.info.name or s.info.chip} at {s.info.rate_hz} Hz" if s.info else ""
    print(f"{args.port}: {s.frames} frames, {s.dropped} dropped, {s.crc_errors} bad CRC{info}")
    return 0


@contextlib.contextmanager
def _interrupt_on_sigterm() -> Iterator[None]:
    """A terminate signal stops the command as Ctrl-C does, so its link is removed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_imu_simulate(args: argparse.Namespace) -> int:
    """Play a simulated foot IMU on a pty, for ``dojo imu monitor`` or a session to read."""
    from capture.imu.pty import PtyDevice, PtyLinkError, check_link_path, play
    from capture.imu.sim import byte_stream, simulate_foot_imu
    from capture.placement import standardize
    from capture.sim.studio import TrueMotion, centre_path
    from trainer.motion_input import load_motion

    if sys.platform == "win32":
        raise UserError("dojo imu simulate needs pseudo-terminals (Linux or macOS)")
    if args.link is not None:
        try:
            check_link_path(args.link)  # before the simulation's seconds of work
        except PtyLinkError as exc:
            raise UserError(f"--link: {exc}") from exc
    clip = centre_path(standardize(load_motion(args.motion, args.fps)))
    motion = TrueMotion(clip, 0.0, tpose_s=args.tpose)
    rng = np.random.default_rng(args.seed)
    try:
        rec = simulate_foot_imu(
            motion.positions, motion.fps, motion.start_s, args.side, rng, args.rate
        )
    except ValueError as exc:
        raise UserError(f"{args.motion}: {exc}") from exc
    frames = byte_stream(rec, rng)
    try:
        device = PtyDevice(args.link)
    except PtyLinkError as exc:
        raise UserError(f"--link: {exc}") from exc
    with device, _interrupt_on_sigterm():
        print(
            f"simulated {args.side} foot IMU on {device.path} ({rec.seq.size} samples, "
            f"{motion.end_s:.1f} s at {args.speed:g}x)",
            flush=True,
        )
        sent = 0
        try:
            for _ in range(args.repeat):
                sent += play(device, frames, speed=args.speed)
        except KeyboardInterrupt:
            return 0
    # Frames due while nobody read the port (its buffer full) are lost, as from a board.
    due = len(frames) * args.repeat
    lost = f"; {due - sent} lost while nobody read the port" if sent < due else ""
    print(f"{device.path}: {sent} of {due} frames sent{lost}")
    return 0


def add_imu_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    imu = sub.add_parser("imu", help="foot IMUs on serial ports: list, monitor, simulate")
    isub = imu.add_subparsers(dest="imu_command", metavar="ACTION", required=True)
    lst = isub.add_parser("list", help="the serial ports of this computer")
    lst.add_argument("--json", action="store_true", help="print the ports as JSON")
    lst.set_defaults(func=run_imu_list)
    mon = isub.add_parser(
        "monitor",
        help="live readout of one foot IMU: rate, dropped frames, last sample",
        description="Open a foot IMU's port (a device, a pty, or a pyserial URL such as "
        "loop:// or socket://host:port), configure it, and print its rate, frame counts and "
        "last reading every interval; reconnects if it is unplugged. Ctrl-C stops.",
    )
    mon.add_argument("port", help="serial port or pyserial URL")
    mon.add_argument(
        "--baud",
        type=positive_int,
        default=DEFAULT_BAUD,
        help=f"baud rate (default {DEFAULT_BAUD})",
    )
    mon.add_argument(
        "--rate",
        type=rate_hz,
        help=f"ask the device for this sample rate, 1-{MAX_RATE_HZ} Hz (default: its own)",
    )
    mon.add_argument("--text", action="store_true", help="ask for the text variant")
    mon.add_argument("--no-config", action="store_true", help="send no commands; just listen")
    mon.add_argument(
        "--interval",
        type=positive_float,
        default=1.0,
        metavar="SECONDS",
        help="print a readout (rate, frame counts, last sample) every this many seconds "
        "(default 1)",
    )
    mon.add_argument(
        "--seconds", type=positive_float, help="stop after this long (default: Ctrl-C)"
    )
    mon.set_defaults(func=run_imu_monitor)
    sim = isub.add_parser(
        "simulate",
        help="play a simulated foot IMU on a pseudo-terminal",
        description="Simulate an MPU-6050 on one ankle strap from a motion clip (a T-pose "
        "first) and play its frames on a pty in real time; prints the port to open.",
    )
    sim.add_argument("--motion", required=True, help=MOTION_HELP)
    sim.add_argument("--side", choices=SIDES, default="left", help="which foot (default left)")
    sim.add_argument(
        "--rate", type=rate_hz, default=200, help=f"sample rate, 1-{MAX_RATE_HZ} Hz (default 200)"
    )
    sim.add_argument(
        "--speed", type=positive_float, default=1.0, help="times real time (default 1)"
    )
    sim.add_argument(
        "--repeat",
        type=positive_int,
        default=1,
        metavar="N",
        help="play the take N times in a row, each from its T-pose, then stop (default 1)",
    )
    sim.add_argument(
        "--tpose",
        type=non_negative_float,
        default=2.0,
        help="seconds of T-pose first (default 2)",
    )
    sim.add_argument(
        "--link",
        help="path of the port's link, a symbolic link to the pty, made for the run and "
        "removed at its end (default: in a temp folder); it must not exist, except as a "
        "dangling link to a pty left by an earlier run that was killed, which is replaced",
    )
    sim.add_argument("--fps", type=positive_float, help="override the motion file's frame rate")
    sim.add_argument("--seed", type=non_negative_int, default=0, help="random seed (default 0)")
    sim.set_defaults(func=run_imu_simulate)
