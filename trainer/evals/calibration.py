"""``dojo eval calibration`` and ``dojo bench calibration``: accuracy and speed of calibration.

The evaluation simulates the wand phase in a studio layout for several seeds (no files),
calibrates from the simulated depth alone, and compares every sensor's pose with the
truth. The benchmark times the solve for eight sensors, the tip detection per depth frame,
and ICP on two 15,000-point clouds beside a straightforward implementation.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from capture.bench.icp import time_icp
from capture.calibration.solve import calibrate, gather_calibration_data
from capture.calibration.truth import errors_against_truth
from capture.calibration.wand_detect import detect_wand_tip
from capture.frames import DepthFrame, SkeletonFrame
from capture.geometry import invert_pose
from capture.layout import load_layout
from capture.rigid import pose_difference
from capture.sim.studio import SimulatedStudio, SimulationConfig
from trainer.arg_types import seed_list
from trainer.bench.writer import write_bench_section
from trainer.errors import UserError
from trainer.evals.accuracy import layout_names
from trainer.motion_input import load_motion
from trainer.paths import DEMO_CLIP, DEMO_CLIP_FPS, SHARED_DATA, WAND_CLIP
from trainer.progress_bar import ProgressBar
from trainer.wand_phase import wand_phase_data

EVAL_CLIP = WAND_CLIP
# The real clips calibration from the body is evaluated on (path, frame-rate override).
# PRECOG takes are 5-14 s: a performer's six sequences are played one after the other.
BODY_CLIPS = ("salsa", "precog")
PRECOG_PERFORMER = 3
# The calibration targets, printed beside the measurements.
TARGET_ROTATION_DEG = 0.3
TARGET_TRANSLATION_MM = 5.0
TARGET_SOLVE_S = 3.0
TARGET_ICP_MS = 90.0


def simulate_and_calibrate(
    layout_name: str, seed: int, use_icp: bool = False, error_model: str = "kinect2"
) -> dict[str, Any]:
    layout = load_layout(layout_name)
    clip = load_motion(EVAL_CLIP)
    config = SimulationConfig(
        seconds=0.5,
        seed=seed,
        depth="calibration",
        wand=True,
        tpose_seconds=2.0 if use_icp else 0.0,
        calibration_pose_seconds=0.0,
        error_model=error_model,
    )
    studio = SimulatedStudio(clip, layout, config)
    start = time.perf_counter()
    data = wand_phase_data(EVAL_CLIP, layout, config, "simulated", progress=False)
    gathered = time.perf_counter() - start
    outcome = calibrate(data, layout.reference_sensor, use_icp=use_icp)
    errors = errors_against_truth(
        {s.sensor_id: s.world_from_sensor for s in outcome.sensors},
        studio.true_world_from_sensor,
        layout.reference_sensor,
    )
    return {
        "seed": seed,
        "render_and_detect_s": gathered,
        "solve_s": outcome.solve_s,
        "sensors": {
            s.sensor_id: {
                "rotation_deg": errors[s.sensor_id].rotation_deg,
                "translation_mm": errors[s.sensor_id].translation_mm,
                "residual_mm": s.residual_rms_mm,
                "samples": s.samples,
                "verdict": s.verdict,
            }
            for s in outcome.sensors
        },
    }


# Calibration from the body: a minute of a real clip's motion after the T-pose (or the
# whole clip where it is shorter), and the goals it is held to.
BODY_SECONDS = 60.0
BODY_TPOSE_S = 2.0
BODY_TARGET_ROTATION_DEG = 1.0
BODY_TARGET_TRANSLATION_MM = 20.0
BODY_TARGET_OFFSET_MS = 5.0


def _body_clip(name: str) -> Any:
    from capture.clip import clip_from_positions

    if name == "salsa":
        return load_motion(str(DEMO_CLIP), DEMO_CLIP_FPS)
    folder = SHARED_DATA / "precog_fight"
    takes = [load_motion(str(folder / f"Seq{k}_{PRECOG_PERFORMER}.csv")) for k in range(1, 7)]
    positions = np.concatenate([t.positions_m for t in takes])
    return clip_from_positions(positions, takes[0].fps)


def body_calibration_run(
    clip_name: str,
    layout_name: str,
    seed: int,
    error_model: str = "kinect2",
    floor: str = "depth",
) -> dict[str, Any]:
    """Simulate ``clip_name``'s motion in a studio, calibrate from the body alone, and
    compare every sensor's pose and time offset with the truth."""
    from capture.calibration.body import body_frames, calibrate_from_body, sensor_floors

    layout = load_layout(layout_name)
    config = SimulationConfig(
        seconds=BODY_SECONDS, seed=seed, tpose_seconds=BODY_TPOSE_S, error_model=error_model
    )
    studio = SimulatedStudio(_body_clip(clip_name), layout, config)
    skeletons = (f for f in studio.frames(("skeleton",)) if isinstance(f, SkeletonFrame))
    # The floor from each sensor's empty-room frame, as a recording with depth has it, or
    # from the feet alone, as imported body-tracking files must.
    infos = studio.sensors()
    floors = None
    if floor == "depth":
        backgrounds = [studio.background_frame(s.sensor_id) for s in infos]
        floors = sensor_floors(backgrounds, {s.sensor_id: s.intrinsics for s in infos})
    outcome = calibrate_from_body(body_frames(skeletons), layout.reference_sensor, floors=floors)
    errors = errors_against_truth(
        {s.sensor_id: s.world_from_sensor for s in outcome.sensors},
        studio.true_world_from_sensor,
        layout.reference_sensor,
    )
    # The pose solve apart from the floor: each sensor against the reference.
    ref = layout.reference_sensor
    world = {s.sensor_id: s.world_from_sensor for s in outcome.sensors}
    relative = {
        sid: pose_difference(
            invert_pose(world[ref]) @ world[sid],
            invert_pose(studio.true_world_from_sensor[ref]) @ studio.true_world_from_sensor[sid],
        )
        for sid in world
    }
    # The truth of a time offset: the difference of the two sensors' delivery latencies.
    latency = {sid: run.clock.latency_s for sid, run in studio.runs.items()}
    ref_latency = latency[layout.reference_sensor]
    return {
        "clip": clip_name,
        "layout": layout_name,
        "seed": seed,
        "seconds": studio.end_s,
        "solve_s": outcome.solve_s,
        "floor_from": outcome.floor_from,
        "sensors": {
            s.sensor_id: {
                "rotation_deg": errors[s.sensor_id].rotation_deg,
                "translation_mm": errors[s.sensor_id].translation_mm,
                "offset_error_ms": s.time_offset_ms - 1e3 * (latency[s.sensor_id] - ref_latency),
                "relative_rotation_deg": relative[s.sensor_id][0],
                "relative_translation_mm": relative[s.sensor_id][1],
                "samples": s.samples,
                "verdict": s.verdict,
            }
            for s in outcome.sensors
        },
    }


def evaluate_body(
    seeds: list[int],
    layouts: list[str],
    bar: ProgressBar,
    error_model: str = "kinect2",
    floor: str = "depth",
) -> dict[str, Any]:
    runs = []
    for clip_name in BODY_CLIPS:
        for layout_name in layouts:
            for seed in seeds:
                bar.note(f"  from the body: {clip_name}, {layout_name}, seed {seed} ...")
                runs.append(body_calibration_run(clip_name, layout_name, seed, error_model, floor))
                bar.step()
    keys = ("rotation_deg", "translation_mm", "offset_error_ms")
    worst = {
        key: max(abs(v[key]) for r in runs for v in r["sensors"].values())
        for key in (*keys, "relative_rotation_deg", "relative_translation_mm")
    }
    within = sum(
        v["rotation_deg"] <= BODY_TARGET_ROTATION_DEG
        and v["translation_mm"] <= BODY_TARGET_TRANSLATION_MM
        and abs(v["offset_error_ms"]) <= BODY_TARGET_OFFSET_MS
        for r in runs
        for v in r["sensors"].values()
    )
    total = sum(len(r["sensors"]) for r in runs)
    return {
        "floor": floor,
        "runs": runs,
        "worst": worst,
        "sensors_within_goals": within,
        "sensors": total,
    }


def body_text(result: dict[str, Any]) -> str:
    lines = [
        "calibration from the body (no wand): "
        f"{BODY_SECONDS:g} s of motion after a {BODY_TPOSE_S:g} s T-pose (or the whole clip); "
        + (
            "each sensor levelled on the floor its depth shows"
            if result["floor"] == "depth"
            else "the floor from the feet"
        ),
        f"{'clip':8s}{'layout':>7s}{'seed':>5s}  {'worst rot':>9s}{'worst pos':>11s}"
        f"{'worst offset':>14s}  per sensor: rot deg / pos mm / offset ms",
    ]
    for r in result["runs"]:
        v = r["sensors"].values()
        per = ", ".join(
            f"{sid} {x['rotation_deg']:.2f}/{x['translation_mm']:.0f}/{x['offset_error_ms']:+.1f}"
            for sid, x in r["sensors"].items()
        )
        lines.append(
            f"{r['clip']:8s}{r['layout']:>7s}{r['seed']:5d}  "
            f"{max(x['rotation_deg'] for x in v):7.2f}deg"
            f"{max(x['translation_mm'] for x in v):9.1f}mm"
            f"{max(abs(x['offset_error_ms']) for x in v):12.1f}ms  {per}"
        )
    w = result["worst"]
    lines.append(
        f"against the reference alone (the floor apart): worst {w['relative_rotation_deg']:.2f} "
        f"deg, {w['relative_translation_mm']:.1f} mm"
    )
    lines.append(
        f"worst over every run: {w['rotation_deg']:.2f} deg, {w['translation_mm']:.1f} mm, "
        f"{w['offset_error_ms']:.1f} ms; goals {BODY_TARGET_ROTATION_DEG:g} deg, "
        f"{BODY_TARGET_TRANSLATION_MM:g} mm, {BODY_TARGET_OFFSET_MS:g} ms: "
        f"{result['sensors_within_goals']} of {result['sensors']} sensors within all three"
    )
    return "\n".join(lines)


def evaluate(
    layout_name: str,
    seeds: list[int],
    use_icp: bool,
    bar: ProgressBar,
    error_model: str = "kinect2",
) -> dict[str, Any]:
    runs = []
    for seed in seeds:
        bar.note(f"  {layout_name}: seed {seed} ...")
        runs.append(simulate_and_calibrate(layout_name, seed, use_icp, error_model))
        bar.step()
    sensors = list(runs[0]["sensors"])
    summary = {}
    for sid in sensors:
        rot = [r["sensors"][sid]["rotation_deg"] for r in runs]
        trans = [r["sensors"][sid]["translation_mm"] for r in runs]
        summary[sid] = {
            "median_rotation_deg": statistics.median(rot),
            "max_rotation_deg": max(rot),
            "median_translation_mm": statistics.median(trans),
            "max_translation_mm": max(trans),
        }
    worst_rot = max(v["median_rotation_deg"] for v in summary.values())
    worst_trans = max(v["median_translation_mm"] for v in summary.values())
    return {
        "layout": layout_name,
        "seeds": seeds,
        "icp": use_icp,
        "per_sensor": summary,
        "worst_median_rotation_deg": worst_rot,
        "worst_median_translation_mm": worst_trans,
        "meets_targets": worst_rot <= TARGET_ROTATION_DEG and worst_trans <= TARGET_TRANSLATION_MM,
        "runs": runs,
    }


def evaluation_text(result: dict[str, Any]) -> str:
    lines = [
        f"layout {result['layout']}, seeds {result['seeds']}, "
        f"ICP {'on' if result['icp'] else 'off'}",
        f"{'sensor':12s}{'rot median':>12s}{'rot max':>10s}{'pos median':>12s}{'pos max':>10s}",
    ]
    for sid, v in result["per_sensor"].items():
        lines.append(
            f"{sid:12s}{v['median_rotation_deg']:10.3f}deg{v['max_rotation_deg']:7.3f}deg"
            f"{v['median_translation_mm']:10.2f}mm{v['max_translation_mm']:8.2f}mm"
        )
    lines.append(
        f"worst sensor (median over seeds): {result['worst_median_rotation_deg']:.3f} deg, "
        f"{result['worst_median_translation_mm']:.2f} mm; targets {TARGET_ROTATION_DEG} deg, "
        f"{TARGET_TRANSLATION_MM} mm: {'met' if result['meets_targets'] else 'NOT met'}"
    )
    return "\n".join(lines)


def _seeds(value: str | list[int]) -> list[int]:
    """``--seeds``: already a list where the parser used seed_list, else its text."""
    if isinstance(value, list):
        return value
    try:
        return seed_list(value)
    except argparse.ArgumentTypeError as exc:
        raise UserError(f"argument --seeds: {exc}") from exc


def run_eval_calibration(args: argparse.Namespace) -> int:
    seeds = _seeds(args.seeds)
    layouts = list(layout_names(args.layout))
    if args.body_floor is not None and not args.from_body:
        raise UserError("--body-floor goes with --from-body")
    runs = len(layouts) * len(seeds) * (1 + (len(BODY_CLIPS) if args.from_body else 0))
    with ProgressBar("evaluating", runs, enabled=False if args.json else None) as bar:
        results = [evaluate(name, seeds, args.icp, bar, args.error_model) for name in layouts]
        body = (
            evaluate_body(seeds, layouts, bar, args.error_model, args.body_floor or "depth")
            if args.from_body
            else None
        )
    if args.json:
        print(json.dumps(results if body is None else {"wand": results, "body": body}, indent=2))
    else:
        texts = [evaluation_text(r) for r in results] + ([body_text(body)] if body else [])
        print("\n\n".join(texts))
    return 0


def bench_calibration(repeats: int) -> dict[str, Any]:
    """Solve time for 8 sensors, tip detection per frame, ICP fast vs baseline."""
    layout = load_layout("eight")
    clip = load_motion(EVAL_CLIP)
    config = SimulationConfig(
        seconds=0.5, seed=0, depth="calibration", wand=True, calibration_pose_seconds=0.0
    )
    studio = SimulatedStudio(clip, layout, config)
    depth_frames = [f for f in studio.frames(("depth",)) if isinstance(f, DepthFrame)]
    skeletons = [f for f in studio.frames(("skeleton",)) if isinstance(f, SkeletonFrame)]
    sensors = [(s.sensor_id, s.intrinsics) for s in studio.sensors()]
    data = gather_calibration_data(sensors, skeletons, depth_frames, "bench")
    solve = []
    for _ in range(repeats):
        solve.append(calibrate(data, layout.reference_sensor).solve_s)
    background = {f.sensor_id: f.depth_mm for f in depth_frames if f.is_background}
    wand = [f for f in depth_frames if not f.is_background][:200]
    k = layout.intrinsics
    per_frame = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for f in wand:
            detect_wand_tip(f.depth_mm, background[f.sensor_id], k)
        per_frame.append((time.perf_counter() - t0) / len(wand) * 1000)
    wand_frames = sum(1 for f in depth_frames if not f.is_background)
    detect_ms = statistics.median(per_frame)
    icp_times = time_icp(n_points=15_000, repeats=repeats)
    return {
        "solve_8_sensors_s": statistics.median(solve),
        "detect_ms_per_frame": detect_ms,
        "wand_frames_8_sensors": wand_frames,
        "detect_total_s": detect_ms * wand_frames / 1000,
        "icp_fast_ms": icp_times["fast_ms"],
        "icp_baseline_ms": icp_times["baseline_ms"],
        "icp_speedup": icp_times["baseline_ms"] / icp_times["fast_ms"],
        "repeats": repeats,
    }


def bench_text(r: dict[str, Any]) -> str:
    frame_budget = 1000.0 / 30.0
    solve = r["solve_8_sensors_s"]
    detect = r["detect_ms_per_frame"]
    rows = [
        (
            "calibration solve, 8 sensors (tracks, sync, Kabsch, floor)",
            f"{solve:8.3f} s",
            f"target {TARGET_SOLVE_S:g} s: {solve / TARGET_SOLVE_S:.2f}x of it",
        ),
        (
            "wand tip detection per depth frame",
            f"{detect:8.2f} ms",
            f"{detect / frame_budget:.2f}x of a 33 ms frame period",
        ),
        (
            f"  all {r['wand_frames_8_sensors']} wand-phase frames of 8 sensors",
            f"{r['detect_total_s']:8.1f} s",
            "on one core; runs as the wand is waved",
        ),
        (
            "ICP, two 15,000-point clouds",
            f"{r['icp_fast_ms']:8.1f} ms",
            f"plain per-iteration version {r['icp_baseline_ms']:.0f} ms: "
            f"{r['icp_speedup']:.1f}x faster; target {TARGET_ICP_MS:g} ms",
        ),
    ]
    lines = [f"{name:60s}{value}   ({note})" for name, value, note in rows]
    lines.append(f"(medians of {r['repeats']} runs)")
    return "\n".join(lines)


def run_bench_calibration(args: argparse.Namespace) -> int:

    print(
        "benchmarking calibration (simulating an eight-sensor wand phase first) ...",
        file=sys.stderr,
    )
    result = bench_calibration(args.repeats)
    text = bench_text(result)
    print(text)
    if not args.no_doc:
        write_bench_section(Path(args.doc), "calibration", "Calibration", text)
    return 0
