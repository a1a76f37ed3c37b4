"""The session service: one whole training session, from a :class:`TrainRequest`, in the
simulated studio or with a studio of networked capture nodes.

The flow: the studio's calibration (loaded and its verdict shown, or made from the wand in
the simulated studio), a T-pose to measure the student, a countdown, the routine with live
feedback, and the results, stored in the progress store beside the session recording.
Without sensors the same flow runs on the simulated studio, with a real recording of
someone other than the expert as the student.
"""

from __future__ import annotations

import json
import re
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from capture.calibration.file import calibration_to_toml
from capture.frames import SkeletonFrame
from expert_db.private_paths import make_private_folder
from scoring.features import FEATURE_NAMES
from scoring.scorers import DEFAULT_SCORER, scorer_named
from trainer.errors import UserError
from trainer.progress.store import (
    MoveRecord,
    ProgressStore,
    SessionEntry,
    WorstMomentRecord,
    clean_student_name,
)
from trainer.session.engine import (
    SessionEngine,
    SessionOutcome,
    SessionPlan,
    live_capture,
    move_result,
)
from trainer.session.file import SessionWriter
from trainer.session.run import SENSORS_LOST_S, RunOptions, RunStats, run_session
from trainer.session.setup import (
    StudioCalibration,
    check_output_folder,
    file_calibration,
    load_timeline,
    prepare_simulated_session,
)
from trainer.ui.snapshots import (
    MomentView,
    ProgressSnapshot,
    ResultsSnapshot,
)

# A networked session starts once every node has said hello, or after this long.
NODES_WAIT_S = 10.0


SESSIONS_FOLDER = "sessions"


CALIBRATION_PNG = "000-calibration.png"


RESULTS_PNG = "results.png"
PROGRESS_PNG = "progress.png"


def log_line(text: str) -> None:
    print(text, file=sys.stderr)


def name_slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:40] or "student"


def session_path(data_dir: Path, student: str, routine_id: str, when: datetime) -> Path:
    """A new, unused file name for a session recording."""
    # Recordings hold a student's motion: the data and sessions folders the program makes
    # are owner-only, like the progress store.
    folder = data_dir / SESSIONS_FOLDER / name_slug(student)
    try:
        make_private_folder(data_dir)
        make_private_folder(data_dir / SESSIONS_FOLDER)
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{folder}: cannot create the sessions folder ({exc})") from exc
    base = f"{when.strftime('%Y%m%d-%H%M%S')}-{name_slug(routine_id)}"
    path = folder / f"{base}.mcap"
    n = 2
    while path.exists() or path.with_name(path.name + ".partial").exists():
        path = folder / f"{base}-{n}.mcap"
        n += 1
    return path


def open_window(headless: bool) -> Any:
    from trainer.ui.window import Window

    return Window(headless=headless)


def joints_list(joints: np.ndarray | None) -> list[list[float]]:
    if joints is None:
        return [[float("nan")] * 3 for _ in range(25)]
    return [[float(v) for v in row] for row in np.asarray(joints, dtype=np.float64)]


def session_entry(
    student: str,
    plan: SessionPlan,
    outcome: SessionOutcome,
    mirror: bool,
    recording: Path | None,
) -> SessionEntry:
    score = outcome.score
    per_limb: dict[str, float | None] = dict.fromkeys(FEATURE_NAMES)
    if score is not None:
        per_limb = {
            k: (float(v) if np.isfinite(v) else None) for k, v in score.per_limb_pct.items()
        }
    return SessionEntry(
        student=student,
        routine_id=plan.timeline.routine_id,
        routine_title=plan.timeline.title,
        started_at=outcome.started_at,
        ended_at=outcome.ended_at,
        complete=outcome.complete,
        overall_pct=None if score is None else float(score.overall_pct),
        per_limb_pct=per_limb,
        lag_ms=None if score is None else float(score.lag_ms),
        timing_score_pct=None if score is None else float(score.timing_score_pct),
        tempo_ratio=None if score is None else float(score.tempo_ratio),
        mirror=mirror,
        practice_tempo=plan.timeline.practice_tempo,
        scorer=scorer_named(plan.method).label,
        moves=tuple(
            MoveRecord(
                v.name,
                v.start_s,
                v.end_s,
                v.overall_pct if np.isfinite(v.overall_pct) else None,
                {k: (p if np.isfinite(p) else None) for k, p in v.per_limb_pct.items()},
                v.weakest_limb,
            )
            for v in outcome.moves
        ),
        recording=None if recording is None else str(recording),
        worst_moments=tuple(
            WorstMomentRecord(
                m.start_s,
                m.end_s,
                m.limb,
                m.similarity_pct,
                joints_list(m.expert_joints),
                joints_list(m.student_joints),
            )
            for m in outcome.worst
        ),
        timeline=outcome.timeline_pct,
    )


def results_snapshot(
    plan: SessionPlan, outcome: SessionOutcome, earlier: list[SessionEntry]
) -> ResultsSnapshot:
    score = outcome.score
    nan = float("nan")
    scored = [e.overall_pct for e in earlier if e.complete and e.overall_pct is not None]
    return ResultsSnapshot(
        routine_title=plan.timeline.title,
        complete=outcome.complete,
        overall_pct=nan if score is None else score.overall_pct,
        per_limb_pct=dict.fromkeys(FEATURE_NAMES, nan) if score is None else score.per_limb_pct,
        lag_ms=0.0 if score is None else score.lag_ms,
        timing_score_pct=nan if score is None else score.timing_score_pct,
        # Where the routine has moves the cards show the weakest of them, else the worst
        # stretches.
        worst=outcome.move_moments
        or tuple(
            MomentView(
                m.start_s, m.end_s, m.limb, m.similarity_pct, m.expert_joints, m.student_joints
            )
            for m in outcome.worst
        ),
        earlier_pct=tuple(float(v) for v in scored),
        previous_best_pct=max(scored) if scored else None,
        moves=tuple(move_result(v) for v in outcome.moves),
    )


def outcome_text(plan: SessionPlan, outcome: SessionOutcome, earlier: list[SessionEntry]) -> str:
    lines = [
        f"{plan.student}: {plan.timeline.title} "
        f"({'complete' if outcome.complete else 'incomplete: ' + outcome.reason})"
    ]
    if outcome.score is None:
        lines.append("  too little was captured to score")
    else:
        lines += ["  " + line for line in outcome.score.to_text().splitlines()]
    best = [e.overall_pct for e in earlier if e.complete and e.overall_pct is not None]
    if best and outcome.score is not None:
        lines.append(
            f"  earlier sessions of this routine: {len(best)}, best {max(best):.1f} % "
            f"({outcome.score.overall_pct - max(best):+.1f} points today)"
        )
    elif outcome.score is not None:
        lines.append("  the first session of this routine")
    return "\n".join(lines)


@dataclass(frozen=True)
class TrainResult:
    """What a session left behind (used by the demo and the tests)."""

    session_id: int
    recording: Path | None
    outcome: SessionOutcome
    stats: RunStats
    results_png: Path | None
    results: ResultsSnapshot
    progress: ProgressSnapshot


@dataclass
class FootImuSetup:
    """The session's foot IMUs: the live readers, and the simulated boards feeding ptys."""

    live: Any  # trainer.session.imus.FootImus
    simulated: Any = None  # trainer.session.setup.SimulatedFootImus

    def start(self) -> None:
        self.live.start()
        if self.simulated is not None:
            self.simulated.start()

    def stop(self) -> None:
        if self.simulated is not None:
            self.simulated.stop()
        self.live.stop()


def is_port_path(port: str) -> bool:
    """A port given as a filesystem path (``/dev/ttyACM0``, ``COM3`` is not): URLs such as
    ``loop://`` or ``socket://host:port`` are left to the serial driver."""
    return "://" not in port and ("/" in port or "\\" in port)


def check_imu_ports(spec: str | None) -> str | None:
    """Refuse, before the session starts, ``--imu`` ports that are paths to nothing."""
    if not spec:
        return spec
    from trainer.session.imus import parse_imu_spec

    items = [i.strip() for i in spec.split(",") if i.strip()]
    real = ",".join(i for i in items if i.partition("=")[2].strip().lower() != "sim")
    for side, port in (parse_imu_spec(real) if real else {}).items():
        if is_port_path(port) and not Path(port).exists():
            raise UserError(
                f"--imu {side}={port}: no such port (nothing at that path; is the board "
                "plugged in? 'dojo imu list' shows the serial ports)"
            )
    return spec


def imu_end_line(kicks: int, corrected_frames: int, live: Any) -> str:
    """The session's last word on its foot IMUs, naming every port that sent no frame."""
    line = (
        f"foot IMUs: {kicks} kicks detected, ankles and feet corrected in "
        f"{corrected_frames} practice frames"
    )
    silent = [
        f"the {side} foot's port {stats.url} sent no data"
        for side, stats in live.status().items()
        if stats.frames == 0
    ]
    notes = silent + ([live.last_error] if live.last_error else [])
    return line + (f" ({'; '.join(notes)})" if notes else "")


def foot_imu_setup(spec: str | None, capture: Any, seed: int) -> FootImuSetup | None:
    """``--imu left=PORT,right=PORT``; in the simulated studio a port may be ``sim``: a
    simulated board strapped to the simulated student, on a pty the real driver reads."""
    if not spec:
        return None
    from trainer.session.imus import FootImus, parse_imu_spec
    from trainer.session.setup import SimulatedCapture, SimulatedFootImus

    items = [i.strip() for i in spec.split(",") if i.strip()]
    is_sim = [i.partition("=")[2].strip().lower() == "sim" for i in items]
    pairs = list(zip(items, is_sim, strict=True))
    sim_sides = [i.partition("=")[0].strip().lower() for i, s in pairs if s]
    real = ",".join(i for i, s in pairs if not s)
    ports = parse_imu_spec(real) if real else {}
    for side in sim_sides:
        if side not in ("left", "right") or side in ports or sim_sides.count(side) > 1:
            raise UserError(f"--imu: {side!r} is not a foot given once (left or right)")
    simulated = None
    if sim_sides:
        if not isinstance(capture, SimulatedCapture):
            raise UserError("--imu SIDE=sim needs the simulated studio (--studio sim)")
        simulated = SimulatedFootImus(capture, sim_sides, seed)
        ports = {**ports, **simulated.ports}
    return FootImuSetup(FootImus(ports), simulated)


@dataclass(frozen=True)
class TrainRequest:
    """One session as the student asked for it: who, which routine, how it is played and
    scored, where its files go. The same for a simulated and a networked studio."""

    student: str
    routine_id: str
    data_dir: Path
    calibration_file: Path | None = None  # a saved calibration (else the studio's own)
    mirror: bool = False
    tempo: float = 1.0
    frames_dir: Path | None = None  # where each screen is saved as a PNG, if anywhere
    record: bool = True  # keep the session recording
    imu: str | None = None  # ``--imu``: foot IMUs, ``left=PORT,right=PORT`` or ``SIDE=sim``
    method: str = DEFAULT_SCORER


@dataclass(frozen=True)
class SimulatedStudioOptions:
    """The simulated studio a session runs in: its layout, its seed (sensor poses and
    errors), the simulated student's seed, and whether frames are paced in real time."""

    layout_name: str = "eight"
    studio_seed: int = 0
    seed: int = 0
    fast: bool = True  # as fast as the machine goes, not at the sensors' real-time pace


def train_once(
    request: TrainRequest,
    studio: SimulatedStudioOptions = SimulatedStudioOptions(),
    *,
    headless: bool = True,
    window: Any = None,
    log: Any = log_line,
) -> TrainResult:
    """One whole session in the simulated studio (``dojo train``)."""
    if request.imu and studio.fast:
        raise UserError("--imu runs at real-time pace: the IMUs send in real time (drop --fast)")
    check_output_folder(request.frames_dir, "--frames-dir")
    check_imu_ports(request.imu)
    name = clean_student_name(request.student)
    prepared = prepare_simulated_session(
        request.routine_id,
        request.data_dir,
        layout_name=studio.layout_name,
        calibration_file=request.calibration_file,
        tempo=request.tempo,
        studio_seed=studio.studio_seed,
        seed=studio.seed,
        log=log,
    )
    routine, timeline = prepared.routine, prepared.timeline
    cal, capture = prepared.calibration, prepared.capture
    layout_label = f"sim:{studio.layout_name}#{studio.studio_seed}"
    own_window = window is None
    screen = open_window(headless) if own_window else window
    try:
        log(f"{name}: {routine.title}; the simulated student is {capture.performer}")
        return run_and_store(
            request,
            name,
            timeline,
            cal,
            capture,
            screen=screen,
            fast=studio.fast,
            extra={"studio": layout_label, "student_source": capture.performer},
            log=log,
            imus=foot_imu_setup(request.imu, capture, studio.seed),
        )
    finally:
        if own_window:
            screen.close()


def run_and_store(
    request: TrainRequest,
    name: str,
    timeline: Any,
    cal: StudioCalibration,
    capture: Any,
    *,
    screen: Any,
    fast: bool,
    extra: dict[str, str],
    log: Any,
    imus: FootImuSetup | None = None,
) -> TrainResult:
    mirror, data_dir, record = request.mirror, request.data_dir, request.record
    frames_dir, method = request.frames_dir, request.method
    screen.draw(cal.snapshot())
    if frames_dir is not None:
        screen.save_png(frames_dir / CALIBRATION_PNG)
    plan = SessionPlan(name, timeline, mirror, method=method)
    scorer = scorer_named(method)
    started = datetime.now(UTC)
    path = session_path(data_dir, name, timeline.routine_id, started) if record else None
    writer = None
    if path is not None:
        info = {
            "student": name,
            "routine_id": timeline.routine_id,
            "routine_title": timeline.title,
            "mirror": mirror,
            "practice_tempo": timeline.practice_tempo,
            "method": "robust",
            "scorer": scorer.name,
            "scorer_version": scorer.version,
            # The routine's moves, so a replay judges the same moves.
            "moves": json.dumps([[m.name, m.start_s, m.end_s] for m in timeline.moves]),
            "started_at": started.isoformat(),
            "tpose_s": plan.tpose_s,
            "countdown_s": plan.countdown_s,
            "calibration_toml": calibration_to_toml(cal.calibration),
            **extra,
        }
        writer = SessionWriter(path, capture.sensors(), info, timeline.clip, 0)
    engine = SessionEngine(
        plan, live_capture(cal.calibration), writer, foot_imus=None if imus is None else imus.live
    )
    try:
        if imus is not None:
            imus.start()
        outcome, stats = run_session(
            engine, capture.frames(), screen, RunOptions(fast=fast, frames_dir=frames_dir, log=log)
        )
    except BaseException as exc:
        if writer is not None:
            writer.abort(exc)
        raise
    finally:
        if imus is not None:
            imus.stop()
    if imus is not None:
        log(imu_end_line(len(engine.imu_kicks), engine.imu_corrected_frames, imus.live))
    if writer is not None:
        writer.finish(outcome.result_dict())
        log(f"session recorded: {path}")
    with ProgressStore.open(data_dir) as progress:
        for warning in progress.warnings:
            log(f"dojo: warning: {warning}")
        earlier = progress.sessions(
            student=name, routine_id=timeline.routine_id, scorer=scorer.label
        )
        session_id = progress.add_session(session_entry(name, plan, outcome, engine.mirror, path))
        days = progress.best_per_day(name, timeline.routine_id, scorer=scorer.label)
    snapshot = results_snapshot(plan, outcome, earlier)
    screen.draw(snapshot)
    png = None
    if frames_dir is not None:
        png = screen.save_png(frames_dir / RESULTS_PNG)
    progress_view = ProgressSnapshot(
        name,
        timeline.title,
        tuple((d.day.isoformat(), float(d.best.overall_pct or 0.0)) for d in days),
    )
    if frames_dir is not None:
        screen.draw(progress_view)
        screen.save_png(frames_dir / PROGRESS_PNG)
        screen.draw(snapshot)
    print(outcome_text(plan, outcome, earlier))
    print(f"  session {session_id} stored in {data_dir}")
    return TrainResult(session_id, path, outcome, stats, png, snapshot, progress_view)


@dataclass
class NetworkCapture:
    """A networked studio's skeleton frames as the session loop takes them: waits up to
    ``first_frame_s`` for the nodes to start sending, then ends once nothing has come for
    ``idle_timeout_s`` (the sensors are gone)."""

    studio: Any  # capture.net.server.NetworkStudio
    first_frame_s: float = NODES_WAIT_S + 10.0
    idle_timeout_s: float = SENSORS_LOST_S

    def sensors(self) -> tuple[Any, ...]:
        return tuple(self.studio.sensors())

    def frames(self) -> Iterator[SkeletonFrame]:
        limit = self.first_frame_s
        last = time.monotonic()
        while time.monotonic() - last < limit:
            batch = [f for f in self.studio.poll(0.05) if isinstance(f, SkeletonFrame)]
            if batch:
                last = time.monotonic()
                limit = self.idle_timeout_s
            yield from batch


def train_networked_once(
    request: TrainRequest,
    studio_file: Any,
    *,
    window: Any,
    bind: str | None = None,
    wait_for_nodes_s: float = NODES_WAIT_S,
    on_listening: Any = None,
    log: Any = log_line,
) -> TrainResult:
    """One session with a studio of capture nodes (``dojo node``) sending over the network.

    ``on_listening(endpoint)`` is called once the server listens (tests start their nodes
    there). The session clock starts when every node has said hello, or after
    ``wait_for_nodes_s``; a node that never comes is reported missing on screen.
    """
    from capture.net.server import NetworkStudio

    check_output_folder(request.frames_dir, "--frames-dir")
    check_imu_ports(request.imu)
    name = clean_student_name(request.student)
    cal_path = request.calibration_file or studio_file.calibration
    if cal_path is None:
        raise UserError(
            "a networked studio needs its calibration: give --calibration, or name it in the "
            "studio file (make one with 'dojo calibrate --studio STUDIO.toml')"
        )
    cal = file_calibration(Path(cal_path), studio_file.node_ids)
    _, timeline, _ = load_timeline(request.routine_id, request.data_dir, request.tempo)
    with NetworkStudio(studio_file, bind=bind, wait_for_nodes_s=wait_for_nodes_s) as net:
        log(f"listening on {net.endpoint} for nodes {', '.join(studio_file.node_ids)}")
        if on_listening is not None:
            on_listening(net.endpoint)
        capture = NetworkCapture(net)
        # Frames arrive at the sensors' own pace: nothing to pace (fast=True).
        return run_and_store(
            request,
            name,
            timeline,
            cal,
            capture,
            screen=window,
            fast=True,
            extra={"studio": f"network:{studio_file.name}", "student_source": "live"},
            log=log,
            imus=foot_imu_setup(request.imu, capture, 0),
        )
