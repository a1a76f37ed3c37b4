"""``dojo bench live``: does the live loop keep up with eight sensors at 30 fps?

A whole session (the salsa basic routine, about 20 s) runs at real-time pace in the
simulated eight-sensor studio: every sensor frame released when its host time comes, then
sync, world mapping, fusion, live scoring, the session recording and the drawing of the
practice screen (headless, 30 times a second), exactly as ``dojo train`` does it. Figures:

- CPU share: the process's CPU time over the wall time of the session loop (one core =
  100 %); the simulated sensors' frames are made before the loop starts, so what is
  counted is what a studio server does with frames that arrive;
- delay to the screen: per drawn practice picture, from the release of the sensor frame
  that completed its instant to the end of the drawing (what the pipeline adds), and from
  the release of the reference sensor's frame of that instant (the sync's wait for the
  other sensors included, at most ``SYNC_WAIT_S``);
- drawing: the median time of one practice picture.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from capture.live import LiveCapture
from capture.sync import LIVE_MAX_WAIT_S
from trainer.bench.writer import write_bench_section
from trainer.session.engine import (
    SYNC_WAIT_S,
    SessionEngine,
    SessionPlan,
    live_capture,
)
from trainer.session.file import SessionWriter
from trainer.session.run import RunOptions, run_session
from trainer.session.setup import prepare_simulated_session, studio_layout

ROUTINE = "salsa-basic"
CPU_SHARE_TARGET_PCT = 50.0
DELAY_TARGET_MS = 50.0


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def bench_live(
    data_dir: Path, layout_name: str = "eight", calibration: Path | None = None
) -> dict[str, Any]:
    prepared = prepare_simulated_session(
        ROUTINE,
        data_dir,
        layout_name=layout_name,
        calibration_file=calibration,
        log=lambda text: print(text, file=sys.stderr),
    )
    timeline, cal, capture = prepared.timeline, prepared.calibration, prepared.capture
    layout = studio_layout(layout_name)
    from trainer.ui.window import Window

    frames = list(capture.frames())  # made before the loop: a server receives them
    plan = SessionPlan("bench", timeline)
    scratch = tempfile.TemporaryDirectory()
    writer = SessionWriter(
        Path(scratch.name) / "session.mcap",
        capture.sensors(),
        {"student": "bench"},
        timeline.clip,
        0,
    )
    engine = SessionEngine(plan, live_capture(cal.calibration), writer)
    with Window(headless=True) as window:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        outcome, stats = run_session(
            engine, frames, window, RunOptions(fast=False, log=lambda _t: None)
        )
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    writer.finish(outcome.result_dict())
    # The same frames with the sync waiting the full LIVE_MAX_WAIT_S for every late sensor
    # (no pacing needed: the sync runs on host times), to see what the shorter wait costs.
    patient = SessionEngine(plan, LiveCapture(cal.calibration, "robust", LIVE_MAX_WAIT_S))
    full_wait, _ = run_session(patient, frames, None, RunOptions(fast=True, log=lambda _t: None))
    scratch.cleanup()
    delay_ms = [1000.0 * d for d in stats.draw_delay_s]
    age_ms = [1000.0 * d for d in stats.instant_age_s]
    return {
        "layout": layout.name,
        "sensors": len(layout.sensors),
        "routine": ROUTINE,
        "session_s": round(wall, 2),
        "sensor_frames": stats.frames,
        "fused_frames": stats.fused,
        "draws": stats.draws,
        "sync_wait_ms": round(1000.0 * SYNC_WAIT_S),
        "score_pct": None if outcome.score is None else round(outcome.score.overall_pct, 2),
        "score_full_wait_pct": (
            None if full_wait.score is None else round(full_wait.score.overall_pct, 2)
        ),
        "full_wait_ms": round(1000.0 * LIVE_MAX_WAIT_S),
        "complete": outcome.complete,
        "cpu_share_pct": round(100.0 * cpu / wall, 1),
        "draw_ms_median": round(1000.0 * stats.draw_s / max(1, stats.draws), 2),
        "delay_ms_median": round(_pct(delay_ms, 50), 2),
        "delay_ms_p99": round(_pct(delay_ms, 99), 2),
        "instant_age_ms_median": round(_pct(age_ms, 50), 2),
        "instant_age_ms_p99": round(_pct(age_ms, 99), 2),
    }


def bench_text(r: dict[str, Any]) -> str:
    ok_cpu = r["cpu_share_pct"] <= CPU_SHARE_TARGET_PCT
    ok_delay = r["delay_ms_p99"] <= DELAY_TARGET_MS
    ok_age = r["instant_age_ms_p99"] <= DELAY_TARGET_MS
    return "\n".join(
        [
            f"live loop, '{r['layout']}' studio ({r['sensors']} sensors at 30 fps), routine "
            f"{r['routine']} at real-time pace, headless drawing at 30 Hz, recording on",
            f"  session: {r['session_s']} s wall, {r['sensor_frames']} sensor frames, "
            f"{r['fused_frames']} fused, {r['draws']} pictures drawn "
            f"({'complete' if r['complete'] else 'INCOMPLETE'})",
            f"  CPU share of one core: {r['cpu_share_pct']:.1f} %   "
            f"(target <= {CPU_SHARE_TARGET_PCT:g} %)  {'PASS' if ok_cpu else 'FAIL'}",
            f"  frame -> drawn: median {r['delay_ms_median']:.1f} ms, p99 "
            f"{r['delay_ms_p99']:.1f} ms   (target <= {DELAY_TARGET_MS:g} ms)  "
            f"{'PASS' if ok_delay else 'FAIL'}",
            f"  reference frame -> drawn (the sync's wait for the other sensors included): "
            f"median {r['instant_age_ms_median']:.1f} ms, p99 {r['instant_age_ms_p99']:.1f} ms  "
            f"{'PASS' if ok_age else 'FAIL'}",
            f"  one practice picture: {r['draw_ms_median']:.2f} ms (mean)",
            f"  session score with the session's {r['sync_wait_ms']} ms sync wait: "
            f"{r['score_pct']} %; waiting up to {r['full_wait_ms']} ms for late sensors: "
            f"{r['score_full_wait_pct']} %",
        ]
    )


def run_bench_live(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        data_dir = Path(args.data_dir) if args.data_dir else Path(tmp)
        result = bench_live(
            data_dir, args.layout, Path(args.calibration) if args.calibration else None
        )
    text = bench_text(result)
    print(text)
    if not args.no_doc:
        write_bench_section(Path(args.doc), "live", "Live session loop", text)
    return 0


def add_bench_live(bench_sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    bench = bench_sub.add_parser(
        "live", help="the live session loop at real-time pace: CPU share and delay to the screen"
    )
    bench.add_argument("--layout", default="eight", choices=("four", "eight"))
    bench.add_argument(
        "--calibration", help="the studio's calibration (default: calibrate the simulated one)"
    )
    bench.add_argument(
        "--data-dir", help="a data folder to use (default: a temporary one; calibrates anew)"
    )
    bench.add_argument("--doc", default="BENCHMARKS.md", help="benchmark document to update")
    bench.add_argument("--no-doc", action="store_true", help="print only; leave the document alone")
    bench.set_defaults(func=run_bench_live)
