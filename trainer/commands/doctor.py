"""``dojo doctor``: what this PC can capture with, and whether a session could run on it."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from typing import Any

from trainer.arg_types import positive_float


def add_doctor_command(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    doctor = sub.add_parser(
        "doctor",
        help="check this PC's sensors: drivers, SDKs, devices and a short capture from each",
        description="Say which device drivers can load here and what they found (with the "
        "install line for each SDK that is missing), how many devices each sees, and capture "
        "a few seconds from every device: frame rate, bodies seen, depth valid. The exit "
        "status is 0 only when at least one device delivers body-tracked frames at its rate, "
        "that is, when a node here could run a session.",
    )
    doctor.add_argument(
        "--seconds", type=positive_float, default=2.0, help="length of each test capture (2 s)"
    )
    doctor.add_argument(
        "--no-capture", action="store_true", help="only look for SDKs and devices; capture nothing"
    )
    doctor.add_argument("--json", action="store_true", help="print JSON instead of text")
    doctor.set_defaults(func=run_doctor)


def _drivers_for(name: str, devices: int | None) -> list[tuple[int, Any]]:
    """A driver per device to test (a Kinect v2 runtime cannot count: its one device)."""
    if name == "azure":
        from capture.drivers.azure import AzureKinectDriver

        return [(k, AzureKinectDriver(f"azure{k}", device_index=k)) for k in range(devices or 0)]
    if name == "kinect2":
        from capture.drivers.kinect2 import Kinect2Driver

        return [(0, Kinect2Driver("kinect2"))]
    from capture.drivers.orbbec import OrbbecDriver

    return [(k, OrbbecDriver(f"orbbec{k}", device_index=k)) for k in range(devices or 0)]


def run_doctor(args: argparse.Namespace) -> int:
    from capture.drivers.probe import check_drivers, test_capture

    drivers = check_drivers()
    captures = []
    if not args.no_capture:
        for d in drivers:
            if d.loads:
                captures += [
                    test_capture(driver, d.driver, k, args.seconds)
                    for k, driver in _drivers_for(d.driver, d.devices)
                ]
    ready = any(c.ok for c in captures)
    if args.json:
        report = {
            "drivers": [asdict(d) for d in drivers],
            "captures": [{**asdict(c), "ok": c.ok} for c in captures],
            "session_possible": ready,
        }
        print(json.dumps(report, indent=2))
        return 0 if ready else 1
    for d in drivers:
        count = "" if d.devices is None else f", {d.devices} device(s) attached"
        if d.loads:
            print(f"{d.driver:8s} loads: {d.found}{count}")
        else:
            print(f"{d.driver:8s} cannot load: {d.found}\n{'':9s}install: {d.install}")
    for c in captures:
        head = f"{c.driver} device {c.device}:"
        if c.error:
            print(f"{head} {c.error}")
            continue
        print(
            f"{head} {c.skeleton_frames} frames in {c.seconds:g} s ({c.fps:.1f} fps of "
            f"{c.nominal_fps:g}), {c.body_frames} with a body, {c.depth_frames} depth frames "
            f"({100 * c.depth_valid_share:.0f}% of pixels valid)  {'OK' if c.ok else 'NOT OK'}"
        )
        for note in c.notes:
            print(f"{'':4s}{note}")
    if args.no_capture:
        print("no capture made (--no-capture): run without it to test the devices")
        return 1
    print(
        "a session can run here"
        if ready
        else "no device here delivers body-tracked frames at "
        "its rate: a node on this PC could not run a session"
    )
    return 0 if ready else 1
