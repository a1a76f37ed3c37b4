"""``dojo score``, ``dojo eval scoring`` and ``dojo bench scoring``.

``dojo score EXPERT STUDENT`` compares any two performances: a motion file (BVH, Kinect
v2 CSV, PRECOG CSV), a library clip file or a library clip id or name, or a fused
recording written by ``dojo reconstruct``. The scoring itself is ``scoring.session``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from capture.clip import ClipError, ClipMetadata, MotionClip
from capture.frames import SkeletonFrame
from capture.recording.format import FUSED_SENSOR_ID
from capture.recording.reader import Recording
from expert_db.clip_file import is_clip_file, read_clip_file
from trainer.arg_types import add_scorer_argument
from trainer.bench.writer import write_bench_section
from trainer.errors import UserError
from trainer.library import open_store
from trainer.motion_input import library_clip, load_motion

MCAP_MAGIC = b"\x89MCAP0\r\n"
# An argument with one of these endings, or with a folder in it, names a file; anything
# else that is not a file is looked up in the library as a clip id or name.
FILE_SUFFIXES = frozenset({".bvh", ".csv", ".c3d", ".mcap"})
# A fused recording needs a few frames to have a frame interval and anything to score.
MIN_RECORDING_FRAMES = 2
# The rate scoring works at (scoring.features.SCORING_FPS), for the benchmark's wording.
SCORING_RATE_FPS = 30.0
# The live scorer's budget per update, and a 5,400-frame session's (issue figures).
LIVE_UPDATE_TARGET_US = 100.0
SESSION_TARGET_MS = 100.0


@dataclass(frozen=True)
class ScoreInput:
    """A clip to score and what it was read from (shown in the report)."""

    clip: MotionClip
    kind: str  # "motion file", "library clip file", "library clip", "fused recording"
    source: str


def add_score_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``dojo score`` under the top-level sub-parsers."""
    score = sub.add_parser(
        "score",
        help="score a student's performance against an expert's, limb by limb",
        description="Compare two performances: each is a motion file (BVH, Kinect v2 CSV, "
        "PRECOG CSV), a library clip (file, id or name) or a fused recording from "
        "'dojo reconstruct'. Prints the overall and per-limb score (0-100; with the default "
        "pose scorer, how far each limb was from the expert's on the student's scale; with "
        "--method paper, the paper's eq. 10), the timing offset and score, and the worst "
        "moments. See docs/scoring.md.",
    )
    score.add_argument("expert", help="the expert: motion file, library clip id or name, or .mcap")
    score.add_argument("student", help="the student: same kinds as EXPERT")
    score.add_argument(
        "--mirror",
        action="store_true",
        help="the student mirrors the expert (faces them): compare with the expert's mirror "
        "image, left and right swapped",
    )
    score.add_argument("--json", action="store_true", help="print JSON instead of text")
    score.add_argument(
        "--fps-expert", type=float, metavar="N", help="override the expert motion file's rate"
    )
    score.add_argument(
        "--fps-student", type=float, metavar="N", help="override the student motion file's rate"
    )
    score.add_argument(
        "--data-dir",
        metavar="D",
        help="the library folder, for clip ids and names (default: as 'dojo expert')",
    )
    add_scorer_argument(score)
    score.set_defaults(func=run_score)


def add_eval_scoring(eval_sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``dojo eval scoring``."""
    from scoring.scorers import DEFAULT_SCORER, SCORERS
    from trainer.evals.scoring import run_eval_scoring

    ev = eval_sub.add_parser(
        "scoring",
        help="does scoring rank real performances sensibly (self, lag, noise, PRECOG, salsa, "
        "through the capture stack)",
        description="The scoring evidence on the real clips in ../shared/data: a clip "
        "against itself, delayed and with noise; PRECOG strikes (same strike against "
        "different strikes, across performers); salsa takes against a walk; and a student "
        "captured by the simulated studio against the same student's ground truth. Every "
        "figure with PASS/FAIL against its threshold.",
    )
    ev.add_argument("--json", action="store_true", help="print JSON instead of text")
    ev.add_argument(
        "--quick",
        action="store_true",
        help="a short version (fewer pairs, shorter clips, the four-sensor studio)",
    )
    ev.add_argument(
        "--method",
        choices=("both", *SCORERS),
        default="both",
        help="which scorer to evaluate: both side by side (default; the verdict is the "
        f"default scorer's, {DEFAULT_SCORER}), or one",
    )
    ev.set_defaults(func=run_eval_scoring)


def add_bench_scoring(bench_sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``dojo bench scoring``."""
    bench = bench_sub.add_parser(
        "scoring", help="scoring speed: a whole session and one live update"
    )
    bench.add_argument("--repeats", type=int, default=5, help="runs per figure; the median is kept")
    bench.add_argument("--doc", default="BENCHMARKS.md", help="benchmark document to update")
    bench.add_argument("--no-doc", action="store_true", help="print only; leave the document alone")
    bench.set_defaults(func=run_bench_scoring)


# --- reading the two performances ---------------------------------------------------------


def clip_from_fused_recording(path: Path) -> MotionClip:
    """The fused skeleton of a ``dojo reconstruct`` recording as a clip (world frame).

    Frames are put on a regular grid at the median frame interval; a grid slot with no
    frame (a dropped reference frame) is left missing rather than squeezed out, so the
    clip's time stays the recording's.
    """
    rec = Recording(path)
    if FUSED_SENSOR_ID not in rec.sensor_ids:
        raise UserError(
            f"{path}: not a fused recording (sensors {', '.join(rec.sensor_ids) or 'none'}); "
            f"run 'dojo reconstruct' on it first"
        )
    frames = [
        f
        for f in rec.frames(kinds={"skeleton"}, sensor_ids={FUSED_SENSOR_ID})
        if isinstance(f, SkeletonFrame)
    ]
    if len(frames) < MIN_RECORDING_FRAMES:
        raise UserError(f"{path}: the fused recording holds {len(frames)} frames; nothing to score")
    times_ns = np.array([f.host_time_ns for f in frames], dtype=np.int64)
    step_ns = float(np.median(np.diff(times_ns)))
    if not step_ns > 0:
        raise UserError(f"{path}: the fused frames have no time between them")
    slots = np.rint((times_ns - times_ns[0]) / step_ns).astype(np.int64)
    count = int(slots[-1]) + 1
    positions = np.full((count, 25, 3), np.nan, dtype=np.float32)
    tracking = np.zeros((count, 25), dtype=np.uint8)
    for slot, frame in zip(slots, frames, strict=True):
        positions[slot] = frame.joints_in_sensor
        tracking[slot] = frame.tracking
    tracking[~np.isfinite(positions).all(axis=-1)] = 0
    meta = ClipMetadata(source_path=str(path), skeleton_naming="kinect_v2", title=path.stem)
    try:
        return MotionClip(positions, 1e9 / step_ns, tracking, meta)
    except ClipError as exc:
        raise UserError(f"{path}: {exc}") from exc


def _head(path: Path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from exc


def _is_mcap(path: Path) -> bool:
    return _head(path) == MCAP_MAGIC


def _not_mcap_error(path: Path) -> UserError | None:
    """For a file named .mcap (or starting like one) that is not MCAP: what it is not,
    rather than the list of text formats it is not either."""
    head = _head(path)
    truncated = len(head) < len(MCAP_MAGIC) and head and MCAP_MAGIC.startswith(head)
    if path.suffix.lower() != ".mcap" and not truncated:
        return None
    if not head:
        why = "it is empty"
    elif truncated:
        why = "it ends inside the MCAP magic bytes"
    else:
        why = "it lacks the MCAP magic bytes"
    return UserError(
        f"{path}: is not an MCAP file ({why}), so neither a dojo clip file nor a fused recording"
    )


def load_score_input(
    text: str, fps: float | None, args: argparse.Namespace, role: str
) -> ScoreInput:
    """Read EXPERT or STUDENT: a file if one exists at that path, else a library clip."""
    path = Path(text)
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise UserError(f"--fps-{role} must be a positive number, got {fps:g}")
    if path.is_file():
        if _is_mcap(path):
            if fps is not None:
                raise UserError(
                    f"--fps-{role} applies to motion files; {path} is an MCAP file "
                    "whose frames carry their own times"
                )
            if is_clip_file(path):
                return ScoreInput(read_clip_file(path).clip, "library clip file", str(path))
            return ScoreInput(clip_from_fused_recording(path), "fused recording", str(path))
        not_mcap = _not_mcap_error(path)
        if not_mcap is not None:
            raise not_mcap
        return ScoreInput(load_motion(path, fps), "motion file", str(path))
    if path.exists():
        raise UserError(f"{path}: is not a file")
    if path.suffix.lower() in FILE_SUFFIXES or len(path.parts) > 1:
        raise UserError(f"{path}: no such file")
    if fps is not None:
        raise UserError(f"--fps-{role} applies to motion files; {text!r} is not a file")
    try:
        store = open_store(args)
    except UserError as exc:
        raise UserError(f"{text!r} is no file, and the library cannot be opened: {exc}") from exc
    with store:
        clip_id, clip, info = library_clip(store, text)
    return ScoreInput(clip, "library clip", f"{clip_id} ({info.title})")


# --- dojo score ---------------------------------------------------------------------------


def score_text(expert: ScoreInput, student: ScoreInput, result: Any, mirror: bool) -> str:
    """The session report: what was compared, then the overall, limbs, timing, worst moments."""
    lines = [
        f"expert:  {expert.source} ({expert.kind}, {expert.clip.duration_s:.1f} s at "
        f"{expert.clip.fps:g} fps)",
        f"student: {student.source} ({student.kind}, {student.clip.duration_s:.1f} s at "
        f"{student.clip.fps:g} fps){'  [mirrored]' if mirror else ''}",
        "",
        f"scorer: {result.scorer} v{result.scorer_version}",
        f"overall similarity: {result.overall_pct:5.1f} %",
        "per limb:",
    ]
    for limb, pct in result.per_limb_pct.items():
        lines.append(f"  {limb:10s} {pct:5.1f} %")
    late = "late" if result.lag_ms >= 0 else "early"
    lines += [
        f"timing offset: {abs(result.lag_ms):.0f} ms {late} (student against expert)",
        f"timing score:  {result.timing_score_pct:5.1f} %   (tempo ratio "
        f"{result.tempo_ratio:.2f}, {result.aligned_frames} aligned frames)",
    ]
    if result.worst_moments:
        lines.append("worst moments (expert's time; all five limbs, and the weakest):")
        for m in result.worst_moments:
            lines.append(
                f"  {m.start_s:6.1f} - {m.end_s:6.1f} s  {m.similarity_pct:5.1f} %"
                f"   weakest: {m.limb}"
            )
    return "\n".join(lines)


def run_score(args: argparse.Namespace) -> int:
    from scoring.scorers import scorer_named

    scorer = scorer_named(args.method)
    expert = load_score_input(args.expert, args.fps_expert, args, "expert")
    student = load_score_input(args.student, args.fps_student, args, "student")
    try:
        result = scorer.score(expert.clip, student.clip, args.mirror)
    except ValueError as exc:  # the scoring core's refusals (no overlap, no tracked limb)
        raise UserError(f"cannot score {args.student} against {args.expert}: {exc}") from exc
    if args.json:
        out = {
            "expert": {"source": expert.source, "kind": expert.kind, "fps": expert.clip.fps},
            "student": {"source": student.source, "kind": student.kind, "fps": student.clip.fps},
            "mirror": bool(args.mirror),
            "score": result.to_dict(),
        }
        print(json.dumps(out, indent=2))
    else:
        print(score_text(expert, student, result, args.mirror))
    return 0


# --- dojo bench scoring -------------------------------------------------------------------


def bench_text(results: dict[str, dict[str, float]], repeats: int) -> str:
    """The benchmark's figures, one row per scorer and figure."""
    frames = int(next(iter(results.values()))["session_frames"])
    minutes = frames / SCORING_RATE_FPS / 60.0
    rows = []
    for name, r in results.items():
        session = f"{name}: session, {frames} frames ({minutes:.0f} min)"
        live = f"{name}: live update, one frame"
        rows += [
            f"{session:44s}{r['score_session_median_ms']:8.1f} ms"
            f"   (best {r['score_session_best_ms']:.1f} ms)",
            f"{live:44s}{r['live_update_median_us']:8.1f} us"
            f"   (99th percentile {r['live_update_p99_us']:.1f} us)",
        ]
    rows.append(
        f"(targets: a session <= {SESSION_TARGET_MS:g} ms, an update <= "
        f"{LIVE_UPDATE_TARGET_US:g} us; session: median of {repeats} runs, live: median of "
        "1,000 updates; all scorers in one run)"
    )
    return "\n".join(rows)


def run_bench_scoring(args: argparse.Namespace) -> int:
    if args.repeats < 1:
        raise UserError(f"--repeats must be at least 1, got {args.repeats}")
    from scoring.bench import time_scorers

    print(f"benchmarking scoring ({args.repeats} runs per figure) ...", file=sys.stderr)
    text = bench_text(time_scorers(repeats=args.repeats), args.repeats)
    print(text)
    if not args.no_doc:
        write_bench_section(Path(args.doc), "scoring", "Scoring", text)
    return 0
