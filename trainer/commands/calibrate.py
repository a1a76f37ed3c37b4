"""``dojo calibrate``: every sensor's pose from a wand recording, with a plain verdict."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from capture.calibration.file import CalibrationFileError, write_calibration
from capture.calibration.solve import (
    CHECK_RESIDUAL_MM,
    CHECK_SAMPLES,
    GOOD_RESIDUAL_MM,
    GOOD_SAMPLES,
    CalibrationOutcome,
    calibrate,
    gather_calibration_data,
)
from capture.calibration.truth import errors_against_truth
from capture.errors import CalibrationError
from capture.frames import DepthFrame, SkeletonFrame
from capture.recording.paths import check_output_path
from capture.recording.reader import Recording
from trainer.errors import UserError
from trainer.progress_bar import ProgressBar

if TYPE_CHECKING:
    from trainer.studio_network import WandPhase

VERDICT_RULE = (
    f"verdict: good = residual <= {GOOD_RESIDUAL_MM:g} mm and >= {GOOD_SAMPLES} samples; "
    f"check = residual <= {CHECK_RESIDUAL_MM:g} mm and >= {CHECK_SAMPLES} samples; "
    "redo = worse"
)


def add_calibrate_command(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    cal = sub.add_parser(
        "calibrate",
        help="find every sensor's pose from a wand recording and write a calibration file",
        description="Find each sensor's world_from_sensor from the wand phase of a recording "
        "(record it with: dojo studio simulate ... --wand --depth calibration), print the "
        "residual, samples and a verdict per sensor, and write the calibration as TOML. "
        + VERDICT_RULE,
    )
    cal.add_argument("recording", nargs="?", help="an MCAP recording with the wand phase in depth")
    from trainer.studio_network import add_network_calibrate_arguments

    add_network_calibrate_arguments(cal)  # --studio: record the wand from the nodes first
    cal.add_argument("--out", required=True, help="calibration file to write (.toml)")
    cal.add_argument("--force", action="store_true", help="replace --out if it exists")
    cal.add_argument("--reference", help="the reference sensor (default: the recording's)")
    cal.add_argument(
        "--icp",
        action="store_true",
        help="refine each pose with ICP on the T-pose point clouds (off by default: "
        "see docs/calibration.md for why; with --from-body, only sensors whose view is "
        "within 60 degrees of the reference's)",
    )
    cal.add_argument(
        "--from-body",
        action="store_true",
        help="no wand: find each sensor's time offset and pose from what the sensors see of "
        "one person at once (a T-pose, then 20 s or more of free movement), each sensor "
        "levelled on the floor its empty-room depth frame shows, else the floor from the "
        "feet (docs/calibration.md, 'From the body')",
    )
    cal.add_argument("--json", action="store_true", help="print JSON instead of text")
    cal.set_defaults(func=run_calibrate)


def calibrate_recording(
    path: Path,
    reference: str | None = None,
    use_icp: bool = False,
    from_body: bool = False,
    progress: bool = False,
) -> tuple[CalibrationOutcome, Recording, float]:
    """Read, detect and solve; returns the outcome, the recording and the total seconds.
    ``progress``: the tip detection's progress line on a terminal."""
    from capture.calibration.body import body_frames, calibrate_from_body, sensor_floors
    from capture.calibration.solve import refine_body_with_icp

    start = time.perf_counter()
    rec = Recording(path)
    ref = reference or rec.metadata.get("reference_sensor") or rec.sensor_ids[0]
    sensors = [(s.sensor_id, s.intrinsics) for s in rec.sensors]
    skeletons = (f for f in rec.frames(kinds={"skeleton"}) if isinstance(f, SkeletonFrame))
    depths = (f for f in rec.frames(kinds={"depth"}) if isinstance(f, DepthFrame))
    total = sum(n for topic, n in rec.message_counts.items() if topic.endswith("/depth"))
    shown = None if progress else False
    bar = ProgressBar("reading depth" if from_body else "finding the wand", total, enabled=shown)
    counted = (f for _, f in bar.over(enumerate(depths, 1), lambda item: item[0]))
    try:
        if from_body:
            skeleton_frames = list(skeletons)
            frames = body_frames(skeleton_frames)
            # Each sensor's floor from its empty-room frame where the recording has one
            # (imported body-tracking files have none: the floor then comes from the feet).
            intrinsics = {s.sensor_id: s.intrinsics for s in rec.sensors}
            floors = sensor_floors(rec.background_frames().values(), intrinsics)
            others = max(1, len(frames) - 1)
            with ProgressBar("solving from the body, sensors", others, enabled=shown) as solving:
                outcome = calibrate_from_body(
                    frames, ref, lambda done, _: solving.update(done), floors or None
                )
            if use_icp:  # the T-pose clouds: the recording's depth frames read once
                data = gather_calibration_data(sensors, skeleton_frames, counted, path.name)
                outcome = refine_body_with_icp(outcome, data)
        else:
            data = gather_calibration_data(sensors, skeletons, counted, path.name)
            bar.close()
            outcome = calibrate(data, ref, use_icp=use_icp)
    except CalibrationError as exc:
        raise UserError(f"{path}: calibration failed: {exc}") from exc
    finally:
        bar.close()
    return outcome, rec, time.perf_counter() - start


def _calibrate_gathered(
    live: WandPhase, reference: str | None
) -> tuple[CalibrationOutcome, Recording, float]:
    """Solve from the data gathered while the wand moved (``dojo calibrate --studio``); the
    seconds are from the last frame recorded to the solution."""
    assert live.data is not None
    start = time.perf_counter()
    try:
        outcome = calibrate(live.data, reference or live.reference_sensor)
    except CalibrationError as exc:
        raise UserError(f"{live.recording}: calibration failed: {exc}") from exc
    rec = Recording(live.recording)
    return outcome, rec, live.ready_after_s + time.perf_counter() - start


def outcome_report(outcome: CalibrationOutcome, rec: Recording, total_s: float) -> dict[str, Any]:
    truth = rec.true_sensor_poses
    errors = None
    if truth:
        errors = errors_against_truth(
            {s.sensor_id: s.world_from_sensor for s in outcome.sensors}, truth, outcome.reference
        )
    sensors = []
    for s in outcome.sensors:
        row: dict[str, Any] = {
            "sensor": s.sensor_id,
            "residual_mm": round(s.residual_rms_mm, 3),
            "samples": s.samples,
            "verdict": s.verdict,
            "time_offset_ms": round(s.time_offset_ms, 2),
            "chained_through": list(s.chained_through),
        }
        if s.icp is not None:
            row["icp"] = {
                "applied": s.icp.applied,
                "correction_deg": round(s.icp.correction_deg, 3),
                "correction_mm": round(s.icp.correction_mm, 2),
                "reason": s.icp.reason,
            }
        if errors is not None:
            row["truth_rotation_deg"] = round(errors[s.sensor_id].rotation_deg, 4)
            row["truth_translation_mm"] = round(errors[s.sensor_id].translation_mm, 2)
        sensors.append(row)
    return {
        "reference": outcome.reference,
        "reference_height_m": round(outcome.sensor_height_m, 4),
        "floor_from": outcome.floor_from,
        "solve_s": round(outcome.solve_s, 3),
        "total_s": round(total_s, 3),
        "verdict_rule": VERDICT_RULE,
        "sensors": sensors,
    }


def report_text(report: dict[str, Any]) -> str:
    has_truth = "truth_rotation_deg" in report["sensors"][0]
    head = f"{'sensor':12s}{'residual':>10s}{'samples':>9s}{'verdict':>9s}{'offset':>10s}"
    head += "  chained" if not has_truth else f"{'rot err':>10s}{'pos err':>10s}  chained"
    lines = [head]
    for s in report["sensors"]:
        line = (
            f"{s['sensor']:12s}{s['residual_mm']:8.2f}mm{s['samples']:9d}{s['verdict']:>9s}"
            f"{s['time_offset_ms']:8.1f}ms"
        )
        if has_truth:
            line += f"{s['truth_rotation_deg']:8.3f}deg{s['truth_translation_mm']:8.2f}mm"
        line += "  " + (" -> ".join(s["chained_through"]) or "-")
        lines.append(line)
    for s in report["sensors"]:
        icp = s.get("icp")
        if icp is not None:
            lines.append(
                f"ICP {s['sensor']}: "
                + (
                    f"applied, moved {icp['correction_deg']:.3f} deg, {icp['correction_mm']:.1f} mm"
                    if icp["applied"]
                    else f"not applied ({icp['reason']})"
                )
            )
    lines.append(
        f"reference {report['reference']}, {report['reference_height_m']:.3f} m above the floor "
        f"(the floor from {report['floor_from']})"
    )
    lines.append(report["verdict_rule"])
    if has_truth:
        lines.append(
            "rot/pos err: against the recording's true poses (heading and origin aligned on "
            "the reference)"
        )
    if "ready_after_wand_s" in report:
        lines.append(
            f"solve {report['solve_s']:.2f} s; the tips found while the wand moved, the "
            f"verdict {report['ready_after_wand_s']:.2f} s after the last frame"
        )
    else:
        reading = "reading" if report.get("from_body") else "reading and tip detection"
        lines.append(
            f"solve {report['solve_s']:.2f} s, total with {reading} {report['total_s']:.1f} s"
        )
    return "\n".join(lines)


def run_calibrate(args: argparse.Namespace) -> int:
    inputs = [] if args.recording is None else [Path(args.recording)]
    out = check_output_path(args.out, suffix=".toml", inputs=inputs)
    if out.exists() and not args.force:
        raise UserError(f"{out} exists; pass --force to replace it")
    if args.from_body and args.studio:
        raise UserError("--from-body reads a recording of the body: give it, not --studio")
    live = None
    if args.studio:
        from trainer.studio_network import gather_wand_recording

        # The tips are found while the wand moves; ICP needs the T-pose: read back.
        live = gather_wand_recording(args, live=not args.icp)
        args.recording = str(live.recording)
    elif args.recording is None:
        raise UserError("give a wand recording, or --studio STUDIO.toml to record one live")
    if live is not None and live.data is not None:
        outcome, rec, total = _calibrate_gathered(live, args.reference)
    else:
        print(f"calibrating from {args.recording} ...", file=sys.stderr)
        outcome, rec, total = calibrate_recording(
            Path(args.recording), args.reference, args.icp, args.from_body, progress=not args.json
        )
    report = outcome_report(outcome, rec, total)
    if live is not None and live.data is not None:
        report["ready_after_wand_s"] = round(total, 3)
    if args.from_body:
        from capture.calibration.body import BODY_VERDICT_RULE

        report["verdict_rule"] = BODY_VERDICT_RULE
        report["from_body"] = True
    try:
        write_calibration(outcome.to_calibration(Path(args.recording).name), out, args.force)
    except (CalibrationFileError, FileExistsError) as exc:
        raise UserError(str(exc)) from exc
    report["written"] = str(out)
    print(json.dumps(report, indent=2) if args.json else report_text(report) + f"\nwrote {out}")
    return 0
