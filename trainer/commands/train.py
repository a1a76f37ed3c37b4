"""``dojo train`` (a live session) and ``dojo replay`` (a recorded one, re-scored).

The flow of a session: the studio's calibration (loaded and its verdict shown, or made
from the wand in the simulated studio), a T-pose to measure the student, a countdown, the
routine with live feedback, and the results, stored in the progress store beside the
session recording. Without sensors the same flow runs on the simulated studio, with a
real recording of someone other than the expert as the student.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, cast

import numpy as np

from capture.calibration.file import calibration_to_toml, parse_calibration
from capture.frames import SkeletonFrame
from content.loader import BUNDLED_CONTENT, load_folders
from expert_db.private_paths import make_private_folder
from scoring.features import FEATURE_NAMES
from scoring.scorers import DEFAULT_SCORER, SCORERS, scorer_named
from trainer.arg_types import add_scorer_argument, non_negative_int
from trainer.errors import UserError
from trainer.library import data_dir_from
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
from trainer.session.file import SessionFileError, SessionWriter, read_session
from trainer.session.moves import Move
from trainer.session.run import SENSORS_LOST_S, RunOptions, RunStats, run_session
from trainer.session.setup import (
    USER_CONTENT_FOLDER,
    StudioCalibration,
    check_output_folder,
    file_calibration,
    load_timeline,
    prepare_simulated_session,
)
from trainer.session.timeline import PRACTICE_TEMPO_MAX, PRACTICE_TEMPO_MIN
from trainer.ui.snapshots import (
    Command,
    MenuSnapshot,
    MomentView,
    ProgressSnapshot,
    ResultsSnapshot,
)

SLOW_TEMPO = 0.75
# A networked session starts once every node has said hello, or after this long.
NODES_WAIT_S = 10.0
SESSIONS_FOLDER = "sessions"
CALIBRATION_PNG = "000-calibration.png"
RESULTS_PNG = "results.png"
PROGRESS_PNG = "progress.png"


def _tempo(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"tempo must be a number, got {text!r}") from None
    if not PRACTICE_TEMPO_MIN <= value <= PRACTICE_TEMPO_MAX:
        raise argparse.ArgumentTypeError(
            f"tempo must be within {PRACTICE_TEMPO_MIN:g}..{PRACTICE_TEMPO_MAX:g}, got {value:g}"
        )
    return value


def _data_dir_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data-dir",
        help="the data folder holding the library, the progress store and the sessions "
        "(default: $DOJO_DATA_DIR, else $XDG_DATA_HOME/dojo, else ~/.local/share/dojo)",
    )


def add_train_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    train = sub.add_parser(
        "train",
        help="a training session: follow a routine's expert with live feedback",
        description="Check the studio's calibration, measure the student in a T-pose, count "
        "down, play the routine's expert with live per-limb feedback and a similarity meter, "
        "then show and store the results. Keys: space pause, m mirror, s slow practice, "
        "r restart, q or Esc quit. With --studio sim (the default) the sensors are "
        "simulated and the student is a real recording of another performer.",
    )
    train.add_argument(
        "--student", required=True, help="the student's name (as in the progress store)"
    )
    train.add_argument(
        "--routine",
        help="routine id (see 'dojo content list'); without it a menu on screen lists them "
        "(needs a display)",
    )
    train.add_argument(
        "--studio",
        default="sim",
        help="'sim' for the simulated studio (default), or a networked studio's file (TOML, "
        "docs/network.md): the server listens for its capture nodes ('dojo node') and the "
        "session starts once they have all said hello (or after 10 s)",
    )
    train.add_argument(
        "--layout",
        default="eight",
        choices=("four", "eight"),
        help="the simulated studio's layout (default eight sensors)",
    )
    train.add_argument(
        "--calibration",
        help="the studio's calibration (TOML from 'dojo calibrate'); without it the simulated "
        "studio is calibrated from its wand once and the result kept in the data folder",
    )
    train.add_argument(
        "--mirror",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="compare against the expert's mirror image (the usual way facing a screen)",
    )
    train.add_argument(
        "--tempo",
        type=_tempo,
        default=1.0,
        help=f"practice speed, {PRACTICE_TEMPO_MIN:g}..{PRACTICE_TEMPO_MAX:g} (default 1.0)",
    )
    train.add_argument(
        "--headless", action="store_true", help="no window (frames can be saved with --frames-dir)"
    )
    train.add_argument(
        "--frames-dir", help="save the screen as PNG at each phase and every few seconds here"
    )
    train.add_argument(
        "--record",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="record the session (every sensor's frames, the fused skeleton, the scores) "
        "as MCAP in the data folder (default on)",
    )
    train.add_argument(
        "--fast", action="store_true", help="run as fast as the machine can, not at real-time pace"
    )
    train.add_argument(
        "--imu",
        help="foot IMUs on serial ports: left=PORT,right=PORT (either or both; docs/imu.md); "
        "in the simulated studio a port may be 'sim' (a simulated board on a pty). Their "
        "kick detection corrects the ankles and feet for the final score; needs real-time "
        "pace (not --fast)",
    )
    train.add_argument(
        "--seed",
        type=non_negative_int,
        default=0,
        help="the simulated student's seed, 0 or more (default 0)",
    )
    train.add_argument(
        "--studio-seed",
        type=non_negative_int,
        default=0,
        help="which simulated installation (sensor placement) to use, 0 or more (default 0)",
    )
    _data_dir_arg(train)
    add_scorer_argument(train, "live meter and the session's score")
    train.set_defaults(func=run_train)

    replay = sub.add_parser(
        "replay",
        help="replay a recorded session through the pipeline and score it again",
        description="Play a session recording's sensor frames through sync, fusion and live "
        "scoring as they were captured, show it (or save frames with --frames-dir), and "
        "compare the new score with the recorded one.",
    )
    replay.add_argument("session", help="a session recording (.mcap) written by 'dojo train'")
    replay.add_argument("--headless", action="store_true", help="no window")
    replay.add_argument("--fast", action="store_true", help="as fast as possible")
    replay.add_argument("--frames-dir", help="save the screen as PNG here")
    replay.add_argument("--json", action="store_true", help="print the comparison as JSON")
    replay.add_argument(
        "--method",
        choices=tuple(SCORERS),
        help="score with this scorer instead of the one that scored the recording (a "
        "recording from before scorers had names was scored by 'paper')",
    )
    replay.set_defaults(func=run_replay)


# ----------------------------------------------------------------------------- helpers


def _log(text: str) -> None:
    print(text, file=sys.stderr)


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:40] or "student"


def session_path(data_dir: Path, student: str, routine_id: str, when: datetime) -> Path:
    """A new, unused file name for a session recording."""
    # Recordings hold a student's motion: the data and sessions folders the program makes
    # are owner-only, like the progress store.
    folder = data_dir / SESSIONS_FOLDER / _slug(student)
    try:
        make_private_folder(data_dir)
        make_private_folder(data_dir / SESSIONS_FOLDER)
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{folder}: cannot create the sessions folder ({exc})") from exc
    base = f"{when.strftime('%Y%m%d-%H%M%S')}-{_slug(routine_id)}"
    path = folder / f"{base}.mcap"
    n = 2
    while path.exists() or path.with_name(path.name + ".partial").exists():
        path = folder / f"{base}-{n}.mcap"
        n += 1
    return path


def _window(headless: bool) -> Any:
    from trainer.ui.window import Window

    return Window(headless=headless)


def _joints_list(joints: np.ndarray | None) -> list[list[float]]:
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
                _joints_list(m.expert_joints),
                _joints_list(m.student_joints),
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

    live: Any  # trainer.commands.imu.FootImus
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


def check_imu_ports(spec: str | None) -> None:
    """Refuse, before the session starts, ``--imu`` ports that are paths to nothing."""
    if not spec:
        return
    from trainer.commands.imu import parse_imu_spec

    items = [i.strip() for i in spec.split(",") if i.strip()]
    real = ",".join(i for i in items if i.partition("=")[2].strip().lower() != "sim")
    for side, port in (parse_imu_spec(real) if real else {}).items():
        if is_port_path(port) and not Path(port).exists():
            raise UserError(
                f"--imu {side}={port}: no such port (nothing at that path; is the board "
                "plugged in? 'dojo imu list' shows the serial ports)"
            )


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
    from trainer.commands.imu import FootImus, parse_imu_spec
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


def train_once(
    *,
    student: str,
    routine_id: str,
    data_dir: Path,
    layout_name: str = "eight",
    calibration_file: Path | None = None,
    mirror: bool = False,
    tempo: float = 1.0,
    headless: bool = True,
    frames_dir: Path | None = None,
    record: bool = True,
    fast: bool = True,
    seed: int = 0,
    studio_seed: int = 0,
    window: Any = None,
    log: Any = _log,
    imu: str | None = None,
    method: str = DEFAULT_SCORER,
) -> TrainResult:
    """One whole session in the simulated studio (see :func:`run_train`)."""
    if imu and fast:
        raise UserError("--imu runs at real-time pace: the IMUs send in real time (drop --fast)")
    check_output_folder(frames_dir, "--frames-dir")
    check_imu_ports(imu)
    name = clean_student_name(student)
    prepared = prepare_simulated_session(
        routine_id,
        data_dir,
        layout_name=layout_name,
        calibration_file=calibration_file,
        tempo=tempo,
        studio_seed=studio_seed,
        seed=seed,
        log=log,
    )
    routine, timeline = prepared.routine, prepared.timeline
    cal, capture = prepared.calibration, prepared.capture
    layout_label = f"sim:{layout_name}#{studio_seed}"
    own_window = window is None
    screen = _window(headless) if own_window else window
    try:
        log(f"{name}: {routine.title}; the simulated student is {capture.performer}")
        return _run_and_store(
            name,
            timeline,
            cal,
            capture,
            mirror=mirror,
            data_dir=data_dir,
            screen=screen,
            record=record,
            fast=fast,
            frames_dir=frames_dir,
            extra={"studio": layout_label, "student_source": capture.performer},
            log=log,
            imus=foot_imu_setup(imu, capture, seed),
            method=method,
        )
    finally:
        if own_window:
            screen.close()


def _run_and_store(
    name: str,
    timeline: Any,
    cal: StudioCalibration,
    capture: Any,
    *,
    mirror: bool,
    data_dir: Path,
    screen: Any,
    record: bool,
    fast: bool,
    frames_dir: Path | None,
    extra: dict[str, str],
    log: Any,
    imus: FootImuSetup | None = None,
    method: str = DEFAULT_SCORER,
) -> TrainResult:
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


def run_train(args: argparse.Namespace) -> int:
    data_dir = data_dir_from(args)
    frames_dir = Path(args.frames_dir) if args.frames_dir else None
    check_output_folder(frames_dir, "--frames-dir")
    check_imu_ports(args.imu)
    if args.studio != "sim":
        return run_train_networked(args, data_dir)
    tempo = args.tempo
    mirror = args.mirror
    window = _window(args.headless)
    try:
        routine_id = args.routine or _choose_routine(window, args.student, data_dir)
        if routine_id is None:
            return 0
        while True:
            result = train_once(
                student=args.student,
                routine_id=routine_id,
                data_dir=data_dir,
                layout_name=args.layout,
                calibration_file=Path(args.calibration) if args.calibration else None,
                mirror=mirror,
                tempo=tempo,
                frames_dir=frames_dir,
                record=args.record,
                fast=args.fast,
                seed=args.seed,
                studio_seed=args.studio_seed,
                window=window,
                imu=args.imu,
                method=args.method,
            )
            again = result.stats.restart
            if again is None and not window.headless:
                again = _results_then_progress(window, result)
            if again is None:
                break
            if again == "slow":
                tempo = SLOW_TEMPO if tempo > SLOW_TEMPO else 1.0
            print(f"restarting ({again}, tempo {tempo:g})", file=sys.stderr)
    finally:
        window.close()
    return 0


def _choose_routine(window: Any, student: str, data_dir: Path) -> str | None:
    """The menu screen: arrows to move, Enter to start, Q to leave (None)."""
    if window.headless:
        raise UserError("give --routine: the routine menu needs a display")
    content = load_folders([BUNDLED_CONTENT, data_dir / USER_CONTENT_FOLDER])
    routines = sorted(content.routines, key=lambda r: (r.style, r.title))
    if not routines:
        raise UserError("no routines to choose from (see 'dojo content list')")
    items = tuple(f"{r.title}  ({r.style}, {r.duration_s:.0f} s)" for r in routines)
    selected = 0
    while True:
        window.draw(MenuSnapshot("Choose a routine", items, selected, student))
        command = _next_command(window)
        if command is None or command is Command.QUIT:
            return None
        if command is Command.UP:
            selected = (selected - 1) % len(items)
        elif command is Command.DOWN:
            selected = (selected + 1) % len(items)
        elif command is Command.CONFIRM:
            return routines[selected].id


def _next_command(window: Any, timeout_s: float = 600.0) -> Command | None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        commands = window.commands()
        if commands:
            return cast(Command, commands[0])
        time.sleep(0.05)
    return None


def _results_then_progress(window: Any, result: TrainResult) -> str | None:
    """The results stay on screen until a key: Enter shows the progress screen, R (or S)
    practises again, Q leaves. Returns "restart"/"slow" to go again, None to stop."""
    window.draw(result.results)
    command = _next_command(window)
    if command is Command.CONFIRM:
        window.draw(result.progress)
        command = _next_command(window)
    if command in (Command.RESTART, Command.SLOW):
        return str(command.value)
    return None


# ----------------------------------------------------------------------------- network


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
    *,
    student: str,
    routine_id: str,
    data_dir: Path,
    studio_file: Any,
    calibration_file: Path | None,
    mirror: bool = False,
    tempo: float = 1.0,
    window: Any,
    frames_dir: Path | None = None,
    record: bool = True,
    bind: str | None = None,
    wait_for_nodes_s: float = NODES_WAIT_S,
    on_listening: Any = None,
    log: Any = _log,
    imu: str | None = None,
    method: str = DEFAULT_SCORER,
) -> TrainResult:
    """One session with a studio of capture nodes (``dojo node``) sending over the network.

    ``on_listening(endpoint)`` is called once the server listens (tests start their nodes
    there). The session clock starts when every node has said hello, or after
    ``wait_for_nodes_s``; a node that never comes is reported missing on screen.
    """
    from capture.net.server import NetworkStudio

    check_output_folder(frames_dir, "--frames-dir")
    check_imu_ports(imu)
    name = clean_student_name(student)
    cal_path = calibration_file or studio_file.calibration
    if cal_path is None:
        raise UserError(
            "a networked studio needs its calibration: give --calibration, or name it in the "
            "studio file (make one with 'dojo calibrate --studio STUDIO.toml')"
        )
    cal = file_calibration(Path(cal_path), studio_file.node_ids)
    _, timeline, _ = load_timeline(routine_id, data_dir, tempo)
    with NetworkStudio(studio_file, bind=bind, wait_for_nodes_s=wait_for_nodes_s) as net:
        log(f"listening on {net.endpoint} for nodes {', '.join(studio_file.node_ids)}")
        if on_listening is not None:
            on_listening(net.endpoint)
        capture = NetworkCapture(net)
        # Frames arrive at the sensors' own pace: nothing to pace (fast=True).
        return _run_and_store(
            name,
            timeline,
            cal,
            capture,
            mirror=mirror,
            data_dir=data_dir,
            screen=window,
            record=record,
            fast=True,
            frames_dir=frames_dir,
            extra={"studio": f"network:{studio_file.name}", "student_source": "live"},
            log=log,
            imus=foot_imu_setup(imu, capture, 0),
            method=method,
        )


def run_train_networked(args: argparse.Namespace, data_dir: Path) -> int:
    from capture.net.studio_file import StudioFileError, load_studio_file

    try:
        studio_file = load_studio_file(Path(args.studio))
    except (StudioFileError, OSError) as exc:
        text = str(exc).removeprefix(f"{args.studio}: ").removeprefix(f"{Path(args.studio)}: ")
        raise UserError(f"--studio {args.studio}: {text}") from exc
    window = _window(args.headless)
    try:
        routine_id = args.routine or _choose_routine(window, args.student, data_dir)
        if routine_id is None:
            return 0
        result = train_networked_once(
            student=args.student,
            routine_id=routine_id,
            data_dir=data_dir,
            studio_file=studio_file,
            calibration_file=Path(args.calibration) if args.calibration else None,
            mirror=args.mirror,
            tempo=args.tempo,
            window=window,
            frames_dir=Path(args.frames_dir) if args.frames_dir else None,
            record=args.record,
            imu=args.imu,
            method=args.method,
        )
        if not window.headless:
            _results_then_progress(window, result)
    finally:
        window.close()
    return 0


# ----------------------------------------------------------------------------- replay


def recorded_moves(info: dict[str, Any], session: str) -> tuple[Move, ...]:
    """The routine's moves a session recording names (none in older recordings)."""
    text = info.get("moves")
    if text is None:
        return ()
    try:
        return tuple(Move(str(n), float(a), float(b)) for n, a, b in json.loads(str(text)))
    except (ValueError, TypeError) as exc:
        raise UserError(f"{session}: its 'moves' are not a list of [name, start, end]") from exc


def recorded_scorer(info: dict[str, Any]) -> str:
    """The scorer a session recording was scored by: its ``scorer`` (recordings from before
    there were two scorers hold none and were scored by the paper's)."""
    name = str(info.get("scorer", "paper"))
    if name not in SCORERS:
        raise UserError(
            f"the recording was scored by {name!r}, which this program does not know "
            f"(known: {', '.join(SCORERS)}); give --method"
        )
    return name


def run_replay(args: argparse.Namespace) -> int:
    import json

    frames_dir = Path(args.frames_dir) if args.frames_dir else None
    check_output_folder(frames_dir, "--frames-dir")
    try:
        session = read_session(args.session)
    except SessionFileError as exc:
        raise UserError(str(exc)) from exc
    info = session.info
    try:
        calibration = parse_calibration(
            tomllib.loads(str(info["calibration_toml"])), f"{args.session} (calibration)"
        )
    except (KeyError, ValueError) as exc:
        raise UserError(
            f"{args.session}: the session holds no readable calibration ({exc})"
        ) from exc
    from trainer.session.timeline import Timeline

    timeline = Timeline(
        str(info.get("routine_id", "")),
        str(info.get("routine_title", "")),
        session.expert,
        (),
        float(info.get("practice_tempo", 1.0)),
        recorded_moves(info, args.session),
    )
    plan = SessionPlan(
        str(info.get("student", "")),
        timeline,
        bool(info.get("mirror", False)),
        float(info.get("tpose_s", 2.0)),
        float(info.get("countdown_s", 3.0)),
        method=args.method or recorded_scorer(info),
    )
    engine = SessionEngine(plan, live_capture(calibration))
    screen = _window(args.headless)
    try:
        outcome, stats = run_session(
            engine,
            session.sensor_frames(),
            screen,
            RunOptions(fast=args.fast, frames_dir=frames_dir),
        )
        screen.draw(results_snapshot(plan, outcome, []))
    finally:
        screen.close()
    recorded = (session.result or {}).get("score") or {}
    new = outcome.score.to_dict() if outcome.score is not None else {}
    report = {
        "session": str(args.session),
        "recorded_complete": (session.result or {}).get("complete"),
        "recorded_scorer": recorded_scorer(info),
        "replayed_scorer": plan.method,
        "recorded_overall_pct": recorded.get("overall_pct"),
        "replayed_overall_pct": new.get("overall_pct"),
        "recorded_per_limb_pct": recorded.get("per_limb_pct"),
        "replayed_per_limb_pct": new.get("per_limb_pct"),
        "recorded_moves": (session.result or {}).get("moves", []),
        "replayed_moves": [m.to_dict() for m in outcome.moves],
        "frames": stats.frames,
        "fused": stats.fused,
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        rec_pct = report["recorded_overall_pct"]
        new_pct = report["replayed_overall_pct"]
        print(f"replayed {args.session}: {stats.frames} sensor frames, {stats.fused} fused")
        print(
            f"  recorded score: {'-' if rec_pct is None else f'{rec_pct:.1f} %'} "
            f"({report['recorded_scorer']})"
        )
        print(
            f"  replayed score: {'-' if new_pct is None else f'{new_pct:.1f} %'} "
            f"({report['replayed_scorer']})"
        )
    return 0
