"""Write the golden files of ``tests/golden/``: one small instance of each on-disk format.

The project keeps three versioned formats on disk: recordings (``capture/recording/format.py``,
with the session recordings of ``trainer/session/file.py`` on top), the expert clip
library (``expert_db/store.py``: an SQLite index and MCAP clip files) and the progress
store (``trainer/progress/store.py``). This script wrote one small instance of each with
the code of its day; ``tests/test_golden.py`` checks that the current readers still read
them, value for value. What each file is: ``tests/golden/README.md``.

Run from a checkout, with the project's environment::

    .venv/bin/python -m tools.write_golden              # into tests/golden/ (done once)
    .venv/bin/python -m tools.write_golden --out DIR    # the same files elsewhere

It refuses to write into a folder that already holds any of its files: the golden files
are never regenerated or edited, since a later version of the program must read exactly
those bytes. A new format version gets new golden files next to the old ones, written
by a later version of this script (``recording_v2.mcap``, ``progress_v3.sqlite``, ...).
``--out`` to an empty folder shows what today's code writes, to compare.

Everything is written into a staging folder first and moved into place at the end, so a
failed run leaves nothing behind. The simulated frames are seeded, so the recordings come
out the same byte for byte on every run; the library and the progress store hold the time
they were written (``created_at``, ``stored_at``).

What goes in (all from ``assets/``, so that the script needs nothing outside the checkout):

- ``recording_v1.mcap``: 0.7 s of PRECOG performer 1's right punch (``Seq3_1.csv``) in a
  simulated three-sensor studio with depth images shrunk to 64 x 53 (the Kinect's
  intrinsics divided by 8), a 0.1 s wand phase first (truth frames with a wand tip, frames
  with no body), depth frames for the wand phase plus each sensor's background frame,
  ground truth and true sensor poses: what ``dojo studio simulate`` writes, small.
- ``session_v1.mcap``: a session recording of a condensed session (the practice phase
  only, no T-pose or countdown) of a two-sensor simulated studio: performer 1's punch
  against performer 3's (``Seq3_3.csv``), the simulator's true joints standing in for the
  fused skeleton, the live meter's values and the real final score of the pose scorer.
- ``library_v1/``: a library folder (``library.sqlite`` and ``clips/``) into which
  ``dojo expert import --no-builtin`` imported a 30-frame cut of the CMU styled walk BVH
  twice: trimmed to 0.2 s, and whole, then mirrored with ``dojo expert edit --mirror``
  (revision 2). The cut BVH is kept as ``sources/cmu131_01_frames240-269.bvh``.
- ``progress_v2.sqlite``: two students and five sessions, per-move rows included; the
  first is the session of ``session_v1.mcap`` as ``dojo train`` would store it.
- ``SHA256SUMS``: the SHA-256 of each file above, checked by the tests.

``tests/golden/README.md`` and ``tests/golden/.gitattributes`` are written by hand.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import math
import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import numpy.typing as npt

from capture.calibration.file import Calibration, SensorCalibration, calibration_to_toml
from capture.clip import MotionClip, clip_from_positions
from capture.frames import KINECT_V2_DEPTH, Intrinsics, SkeletonFrame
from capture.layout import StudioLayout, load_layout
from capture.placement import standardize
from capture.sim.studio import SimulatedStudio, SimulationConfig
from expert_db.readers import read_clip
from expert_db.store import ClipStore
from scoring.features import SCORING_FPS
from scoring.scorers import scorer_named
from trainer.cli import main as dojo
from trainer.commands.studio import simulate_to_file
from trainer.progress.store import (
    DB_NAME,
    MoveRecord,
    ProgressStore,
    SessionEntry,
    WorstMomentRecord,
)
from trainer.session.engine import LIVE_WINDOW_S, SessionOutcome, SessionPlan
from trainer.session.entry import session_entry
from trainer.session.file import SessionWriter
from trainer.session.moves import Move, session_verdicts
from trainer.session.timeline import Timeline
from trainer.ui.snapshots import MomentView

Array = npt.NDArray[np.float64]

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden"

RECORDING = "recording_v1.mcap"
SESSION = "session_v1.mcap"
LIBRARY = "library_v1"
SOURCE_BVH = "sources/cmu131_01_frames240-269.bvh"
PROGRESS = "progress_v2.sqlite"
SUMS = "SHA256SUMS"
WRITTEN = (RECORDING, SESSION, LIBRARY, SOURCE_BVH, PROGRESS, SUMS)

PERFORMER_1 = "assets/clips/Seq3_1.csv"  # PRECOG performer 1, kicks and punches
PERFORMER_3 = "assets/library/precog_fight/Seq3_3.csv"  # PRECOG performer 3, the same
WALK_BVH = "assets/library/cmu_131/scaled_131_01.bvh"  # CMU subject 131, styled walk
WALK_FRAMES = (240, 270)  # 0.25 s of the walk at 120 fps

COMMAND = "python -m tools.write_golden"
STUDIO_SEED = 5  # the simulated installation (true sensor poses) of both recordings
SESSION_START = datetime(2026, 1, 12, 18, 0, 0, tzinfo=UTC)


class GoldenError(Exception):
    """The golden files cannot be written (the message says why)."""


# ----------------------------------------------------------------------------- inputs


def small_layout(sensor_count: int, shrink: int = 1) -> StudioLayout:
    """The bundled four-sensor studio, its first ``sensor_count`` sensors, with depth
    images ``shrink`` times smaller each way (the same field of view)."""
    four = load_layout("four")
    k = KINECT_V2_DEPTH
    intrinsics = Intrinsics(
        fx=k.fx / shrink,
        fy=k.fy / shrink,
        cx=k.cx / shrink,
        cy=k.cy / shrink,
        width=k.width // shrink,
        height=k.height // shrink,
        min_range_m=k.min_range_m,
        max_range_m=k.max_range_m,
    )
    return replace(four, sensors=four.sensors[:sensor_count], intrinsics=intrinsics)


def clip_part(path: str, first: int, stop: int) -> MotionClip:
    """Frames ``[first, stop)`` of one of the bundled clips."""
    return read_clip(ROOT / path).sliced(first, stop)


def cut_bvh(source: Path, target: Path, first: int, stop: int) -> None:
    """A BVH file of frames ``[first, stop)`` of ``source``: its header, the frame count
    changed, and those frame lines as they are."""
    lines = source.read_text(encoding="utf-8").splitlines(keepends=True)
    motion = next(i for i, line in enumerate(lines) if line.strip() == "MOTION")
    if not lines[motion + 1].startswith("Frames:") or not lines[motion + 2].startswith("Frame"):
        raise GoldenError(f"{source}: no 'Frames:' and 'Frame Time:' after MOTION")
    frames = lines[motion + 3 :]
    if stop > len(frames):
        raise GoldenError(f"{source}: has {len(frames)} frames, fewer than {stop}")
    header = [*lines[: motion + 1], f"Frames: {stop - first}\n", lines[motion + 2]]
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text("".join(header + frames[first:stop]), encoding="utf-8")


# ----------------------------------------------------------------------------- recording


def write_recording(path: Path) -> None:
    """A studio recording as ``dojo studio simulate`` writes one (truth first, then every
    sensor's frames), of three sensors with small depth images."""
    motion = clip_part(PERFORMER_1, 6, 28)  # 0.7 s: the start of the right punch
    config = SimulationConfig(
        seed=11,
        placement_seed=STUDIO_SEED,
        depth="calibration",  # depth for the wand phase (no hold after it)
        wand=True,
        wand_seconds=0.1,
        calibration_pose_seconds=0.0,
    )
    studio = SimulatedStudio(motion, small_layout(3, shrink=8), config)
    metadata = {
        "motion": PERFORMER_1,
        "motion_frames": "6-27",
        "layout": "four (front, left, back; depth intrinsics / 8)",
        "reference_sensor": studio.layout.reference_sensor,
        "seed": str(config.seed),
        "depth": config.depth,
        "tpose_seconds": "0",
        "studio_seed": str(STUDIO_SEED),
        "wand": "True",
        "motion_fps": f"{motion.fps:g}",
        "command": COMMAND,
    }
    simulate_to_file(studio, path, metadata)


# ----------------------------------------------------------------------------- session


@dataclass(frozen=True)
class GoldenSession:
    """What the session recording holds, for the progress store's first entry."""

    plan: SessionPlan
    outcome: SessionOutcome


def _calibration(studio: SimulatedStudio) -> Calibration:
    """The studio calibrated perfectly (its true sensor poses and clock offsets)."""
    ref = studio.layout.reference_sensor
    ref_latency = studio.runs[ref].clock.latency_s
    return Calibration(
        ref,
        "2026-01-12T17:55:00+00:00",
        "wand.mcap",
        tuple(
            SensorCalibration(
                sid,
                studio.true_world_from_sensor[sid],
                1.5,
                300,
                (run.clock.latency_s - ref_latency) * 1e3,
            )
            for sid, run in studio.runs.items()
        ),
    )


def _moment_view(
    expert: MotionClip, student: MotionClip, start_s: float, end_s: float, limb: str, pct: float
) -> MomentView:
    """Both skeletons in the middle of a worst stretch (as the session engine shows it)."""
    mid = 0.5 * (start_s + end_s)
    e = int(np.clip(round(mid * expert.fps), 0, expert.frame_count - 1))
    s = int(np.clip(round(mid * student.fps), 0, student.frame_count - 1))
    return MomentView(
        start_s=start_s,
        end_s=end_s,
        limb=limb,
        similarity_pct=pct,
        expert_joints=np.asarray(expert.positions_m[e], dtype=np.float64),
        student_joints=np.asarray(student.positions_m[s], dtype=np.float64),
    )


def write_session(path: Path) -> GoldenSession:
    """A session recording as ``dojo train --record`` writes one, condensed to the
    practice: every sensor frame, the fused skeleton (here the simulator's truth at the
    reference sensor's frames), the live meter's values and the final result."""
    expert = standardize(clip_part(PERFORMER_3, 15, 46))  # 1 s: performer 3's punch
    timeline = Timeline(
        routine_id="golden-punch",
        title="Right punch (golden file)",
        clip=clip_from_positions(expert.positions_m, SCORING_FPS),
        parts=(),
        practice_tempo=1.0,
        moves=(Move("guard", 0.0, 0.3), Move("right punch", 0.3, 1.0)),
    )
    plan = SessionPlan("Kim", timeline, tpose_s=0.0, countdown_s=0.0)
    scorer = scorer_named(plan.method)
    config = SimulationConfig(seed=3, placement_seed=STUDIO_SEED)
    studio = SimulatedStudio(clip_part(PERFORMER_1, 6, 37), small_layout(2), config)
    info = {
        "student": plan.student,
        "routine_id": timeline.routine_id,
        "routine_title": timeline.title,
        "mirror": plan.mirror,
        "practice_tempo": timeline.practice_tempo,
        "method": "robust",
        "scorer": scorer.name,
        "scorer_version": scorer.version,
        "moves": json.dumps([[m.name, m.start_s, m.end_s] for m in timeline.moves]),
        "started_at": SESSION_START.isoformat(),
        "tpose_s": plan.tpose_s,
        "countdown_s": plan.countdown_s,
        "calibration_toml": calibration_to_toml(_calibration(studio)),
        "studio": f"sim:four#{STUDIO_SEED}",
        "student_source": "PRECOG performer 1",
    }
    writer = SessionWriter(path, studio.sensors(), info, timeline.clip, 0)
    reference = studio.layout.reference_sensor
    run = studio.runs[reference]
    truth = {int(n): run.true_joints_in_world[i] for i, n in enumerate(run.schedule.frame_index)}
    meter = scorer.live(timeline.clip, LIVE_WINDOW_S, plan.mirror)
    kept_t: list[float] = []
    kept: list[Array] = []
    t0: int | None = None
    for frame in studio.frames(kinds=("skeleton",)):
        assert isinstance(frame, SkeletonFrame)
        writer.write_frame(frame)
        if frame.sensor_id != reference:
            continue
        joints64 = truth[frame.frame_index].astype(np.float64)
        tracking = np.where(np.isfinite(joints64).all(axis=1), 2, 0).astype(np.uint8)
        writer.write_fused(frame.host_time_ns, joints64, tracking)
        t0 = frame.host_time_ns if t0 is None else t0
        pt = (frame.host_time_ns - t0) / 1e9
        live = meter.update(joints64, pt)
        values = {
            "time_s": pt,
            "similarity_pct": live.similarity_pct,
            "per_limb_pct": dict(live.per_limb_pct),
            "lag_ms": live.lag_ms,
        }
        writer.write_live(frame.host_time_ns, values)
        kept_t.append(pt)
        kept.append(joints64)
    slots = np.rint(np.array(kept_t) * SCORING_FPS).astype(np.int64)
    positions = np.full((int(slots.max()) + 1, 25, 3), np.nan)
    positions[slots] = np.array(kept)
    student = clip_from_positions(positions, SCORING_FPS)
    spans = tuple((m.start_s, m.end_s) for m in timeline.moves)
    score = scorer.score(timeline.clip, student, plan.mirror, spans)
    worst = tuple(
        _moment_view(timeline.clip, student, m.start_s, m.end_s, m.limb, m.similarity_pct)
        for m in score.worst_moments
    )
    outcome = SessionOutcome(
        complete=True,
        reason="completed",
        started_at=SESSION_START,
        ended_at=SESSION_START + timedelta(seconds=kept_t[-1]),
        score=score,
        student_clip=student,
        worst=worst,
        timeline_pct=score.timeline_pct,
        moves=session_verdicts(score, timeline.moves),
    )
    writer.finish(outcome.result_dict())
    return GoldenSession(plan, outcome)


# ----------------------------------------------------------------------------- library


def write_library(staging: Path) -> None:
    """The library as ``dojo expert import`` (without the bundled clips) and ``dojo expert
    edit`` leave it, in ``staging/library_v1``, from ``staging/sources/...bvh``."""
    cut_bvh(ROOT / WALK_BVH, staging / SOURCE_BVH, *WALK_FRAMES)
    library = staging / LIBRARY
    common = ["--style", "dance", "--performer", "CMU subject 131"]
    store_args = ["--no-builtin", "--data-dir", LIBRARY]
    quiet = io.StringIO()
    # Relative paths, so that the clips name their source as sources/<file>.bvh.
    with contextlib.chdir(staging), contextlib.redirect_stdout(quiet):
        first = ["expert", "import", SOURCE_BVH, "--title", "Styled walk, 0.2 s", *common]
        if dojo([*first, "--end", "0.2", *store_args]) != 0:
            raise GoldenError("dojo expert import (trimmed) failed")
        second = ["expert", "import", SOURCE_BVH, "--title", "Styled walk", *common]
        if dojo([*second, *store_args]) != 0:
            raise GoldenError("dojo expert import (whole) failed")
        with ClipStore(LIBRARY) as store:
            whole = next(i.id for i in store.list() if i.title == "Styled walk")
        edit = ["expert", "edit", whole, "--mirror", "--title", "Styled walk, mirrored"]
        if dojo([*edit, *store_args]) != 0:
            raise GoldenError("dojo expert edit --mirror failed")
    leftovers = [p.name for p in (library / "clips").iterdir() if p.name.startswith(".")]
    if leftovers:
        raise GoldenError(f"temporary files left in the library: {leftovers}")


# ----------------------------------------------------------------------------- progress


def _limbs(
    left_arm: float | None,
    right_arm: float | None,
    left_leg: float | None,
    right_leg: float | None,
    torso: float | None,
) -> dict[str, float | None]:
    return {
        "left_arm": left_arm,
        "right_arm": right_arm,
        "left_leg": left_leg,
        "right_leg": right_leg,
        "torso": torso,
    }


def _joints(clip: MotionClip, frame: int, *, unseen: Sequence[int] = ()) -> list[list[float]]:
    rows = [[float(v) for v in row] for row in clip.positions_m[frame]]
    for j in unseen:
        rows[j] = [math.nan, math.nan, math.nan]
    return rows


def write_progress(folder: Path, session: GoldenSession) -> None:
    """``folder/progress.sqlite``: Kim's three sessions of the golden punch (the first the
    recorded one), Léa's two salsa sessions (the paper's scorer, no moves)."""
    expert = session.plan.timeline.clip
    student = session.outcome.student_clip
    assert student is not None
    recorded = Path("sessions/kim/20260112-180000-golden-punch.mcap")
    day2 = datetime(2026, 1, 13, 17, 30, 0, tzinfo=UTC)
    day3 = datetime(2026, 1, 14, 9, 5, 30, 250000, tzinfo=UTC)
    salsa = datetime(2026, 1, 12, 19, 15, 0, tzinfo=UTC)
    entries = [
        session_entry("Kim", session.plan, session.outcome, False, recorded),
        SessionEntry(
            student="kim",  # the same student, typed in lower case
            routine_id="golden-punch",
            routine_title="Right punch (golden file)",
            started_at=day2,
            ended_at=day2 + timedelta(seconds=1.0),
            complete=True,
            overall_pct=88.25,
            per_limb_pct=_limbs(90.5, 84.0, 91.0, 89.75, 86.0),
            lag_ms=-35.0,
            timing_score_pct=97.5,
            tempo_ratio=1.05,
            mirror=False,
            practice_tempo=1.0,
            recording=None,
            worst_moments=(
                WorstMomentRecord(
                    0.4,
                    0.9,
                    "right_arm",
                    71.5,
                    _joints(expert, 20),
                    _joints(student, 20, unseen=(21, 22)),
                ),
            ),
            timeline=((0.5, 86.5), (1.5, math.nan)),
            scorer="pose v1",
            moves=(
                MoveRecord("guard", 0.0, 0.3, 93.0, _limbs(95.0, 92.0, None, 94.0, 91.0), "torso"),
                MoveRecord(
                    "right punch",
                    0.3,
                    1.0,
                    84.5,
                    _limbs(88.0, 72.25, 90.0, 89.0, 83.0),
                    "right_arm",
                ),
            ),
        ),
        SessionEntry(
            student="KIM",
            routine_id="golden-punch",
            routine_title="Right punch (golden file)",
            started_at=day3,
            ended_at=day3 + timedelta(seconds=0.7),
            complete=False,  # the window was closed half-way
            overall_pct=61.0,
            per_limb_pct=_limbs(70.0, 55.5, None, None, 64.0),
            lag_ms=120.0,
            timing_score_pct=80.0,
            tempo_ratio=0.9,
            mirror=True,
            practice_tempo=0.75,
            recording="sessions/kim/20260114-090530-golden-punch.mcap",
            scorer="pose v1",
            moves=(
                MoveRecord("guard", 0.0, 0.4, 61.0, _limbs(70.0, 55.5, None, None, 64.0), None),
            ),
        ),
        SessionEntry(
            student="Léa Martin",
            routine_id="salsa-basic",
            routine_title="Salsa basic step",
            started_at=salsa,
            ended_at=salsa + timedelta(seconds=42.5),
            complete=True,
            overall_pct=79.125,
            per_limb_pct=_limbs(80.0, 81.5, 77.0, 76.5, 80.625),
            lag_ms=210.0,
            timing_score_pct=66.0,
            tempo_ratio=None,
            mirror=True,
            practice_tempo=0.75,
            recording=None,
            timeline=((0.5, 78.0), (1.5, 80.25), (2.5, 79.0)),
            scorer="paper v1",
        ),
        SessionEntry(
            student=" LE\u0301A MARTIN ",  # the same student: spaces, case and NFD differ
            routine_id="salsa-basic",
            routine_title="Salsa basic step",
            started_at=salsa + timedelta(days=1),
            ended_at=salsa + timedelta(days=1, seconds=40),
            complete=True,
            overall_pct=None,  # nothing scored (the student was never seen)
            per_limb_pct=_limbs(None, None, None, None, None),
            lag_ms=None,
            timing_score_pct=None,
            tempo_ratio=None,
            mirror=False,
            practice_tempo=1.0,
            recording=None,
            scorer="paper v1",
        ),
    ]
    with ProgressStore.open(folder) as store:
        for entry in entries:
            store.add_session(entry)


# ----------------------------------------------------------------------------- all


def sha256_lines(folder: Path) -> str:
    """``<sha256>  <path>`` for every file under ``folder`` (sorted, ``/`` separated)."""
    lines = []
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            digest = hashlib.sha256(p.read_bytes()).hexdigest()
            lines.append(f"{digest}  {p.relative_to(folder).as_posix()}\n")
    return "".join(lines)


def existing_targets(out: Path) -> list[Path]:
    """The files and folders this script writes that are already in ``out``."""
    return [out / name for name in WRITTEN if (out / name).exists()]


def write_all(out: Path) -> list[Path]:
    """Write every golden file into ``out``; :class:`GoldenError` when any is there."""
    taken = existing_targets(out)
    if taken:
        names = ", ".join(str(p) for p in taken)
        raise GoldenError(
            f"refusing to overwrite {names}: golden files are never regenerated or edited "
            "(tests/golden/README.md); write a new version's files under new names"
        )
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".golden-", dir=out) as tmp:
        staging = Path(tmp)
        write_recording(staging / RECORDING)
        session = write_session(staging / SESSION)
        write_library(staging)
        progress = staging / "progress"
        write_progress(progress, session)
        (progress / DB_NAME).rename(staging / PROGRESS)
        shutil.rmtree(progress)
        sums = sha256_lines(staging)
        (staging / SUMS).write_text(sums, encoding="utf-8")
        taken = existing_targets(out)  # written meanwhile by someone else?
        if taken:
            raise GoldenError(f"{taken[0]} appeared while writing; nothing was moved")
        (out / "sources").mkdir(exist_ok=True)
        for name in WRITTEN:
            (staging / name).rename(out / name)
    return [out / name for name in WRITTEN]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m tools.write_golden",
        description="Write the golden files (tests/golden/README.md); refuses to overwrite.",
    )
    parser.add_argument(
        "--out", type=Path, default=GOLDEN, help=f"the folder to write into (default {GOLDEN})"
    )
    args = parser.parse_args(argv)
    try:
        written = write_all(args.out)
    except GoldenError as exc:
        print(f"write_golden: {exc}", file=sys.stderr)
        return 1
    for path in written:
        size = sum(p.stat().st_size for p in [path, *path.rglob("*")] if p.is_file())
        print(f"wrote {path} ({size:,} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
