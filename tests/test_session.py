"""Training sessions: the routine played out, the engine's phases, the session file, the
loop's endings (finished, window closed, Ctrl-C), and `dojo train` / `dojo replay`."""

from __future__ import annotations

import itertools
import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from capture.calibration.file import SensorCalibration, load_calibration
from capture.clip import clip_from_positions
from capture.frames import SkeletonFrame
from capture.layout import load_layout
from capture.poses import standing_pose, t_pose_joints
from capture.reconstruct import error_model_of
from capture.skeleton import Joint as J
from content.model import Routine, Segment
from trainer.cli import main
from trainer.progress.store import ProgressStore
from trainer.session import setup as session_setup
from trainer.session.engine import SessionEngine, SessionPlan, live_capture
from trainer.session.entry import session_path
from trainer.session.file import read_session
from trainer.session.run import RunOptions, run_session
from trainer.session.service import SimulatedStudioOptions, TrainRequest, train_once
from trainer.session.setup import (
    StudioCalibration,
    load_routine,
    routine_clips,
    routine_timeline,
    simulated_student,
    studio_layout,
)
from trainer.session.timeline import TRANSITION_S, TimelineError, build_timeline
from trainer.ui.snapshots import Command, CountdownSnapshot, Cue, PracticeSnapshot

# A one-kick routine keeps a whole session (2 s T-pose, 3 s countdown, 1.6 s kick, 1 s
# tail) under 8 s of simulated time.
SHORT_ROUTINE = """
id = "test-one-kick"
title = "One front kick"
style = "taekwondo"
level = "beginner"

[[segment]]
clip = "precog-front-kick-p3"
start_s = 0.0
end_s = 1.567
repetitions = 1
tempo = 1.0
mirror = false
"""


def _two_pose_clip(seconds: float, fps: float = 30.0):
    a = t_pose_joints().astype(np.float64)
    b = standing_pose().astype(np.float64)
    n = round(seconds * fps)
    return clip_from_positions(np.stack([a if i < n // 2 else b for i in range(n)]), fps)


def test_timeline_repeats_slows_and_joins_without_jumps() -> None:
    clip = _two_pose_clip(2.0)
    routine = Routine(
        "r",
        "R",
        "dance",
        "beginner",
        (Segment("c", 0.0, 1.0, repetitions=2, tempo=0.5), Segment("c", 0.0, 2.0, mirror=True)),
    )
    tl = build_timeline(routine, {"c": clip}, practice_tempo=1.0)
    assert [p.segment_index for p in tl.parts] == [0, 0, 1]
    # 1 s at half speed lasts 2 s; each join adds TRANSITION_S.
    first = tl.parts[0]
    assert first.end_s - first.start_s == pytest.approx(2.0, abs=0.04)
    assert tl.parts[1].start_s - tl.parts[0].end_s == pytest.approx(TRANSITION_S, abs=0.04)
    assert tl.duration_s == pytest.approx(2.0 + 2.0 + 2.0 + 2 * TRANSITION_S, abs=0.1)
    # No frame-to-frame jump larger than the clip's own single change of pose would make.
    steps = np.linalg.norm(np.diff(tl.clip.positions_m, axis=0), axis=-1).max(axis=1)
    own = np.linalg.norm(clip.positions_m[-1] - clip.positions_m[0], axis=-1).max()
    assert steps.max() <= own + 1e-9
    slower = build_timeline(routine, {"c": clip}, practice_tempo=0.5)
    assert slower.duration_s > 1.9 * (tl.duration_s - 2 * TRANSITION_S)


def test_the_timeline_says_what_is_practised_at_every_moment() -> None:
    clip = _two_pose_clip(2.0)
    segments = (
        Segment("c", 0.0, 1.0, repetitions=2, tempo=0.5, move="front kick, right leg"),
        Segment("c", 0.0, 2.0, mirror=True),
    )
    tl = build_timeline(Routine("r", "R", "tkd", "beginner", segments), {"c": clip})
    _, second, third = tl.parts
    assert tl.context_at(0.1) == "Part 1 of 2: front kick, right leg - rep 1 of 2 - half speed"
    assert tl.context_at(second.start_s + 0.1).endswith("rep 2 of 2 - half speed")
    # Between two parts, the one coming; past the end, the routine is finished.
    between = (second.end_s + third.start_s) / 2
    assert tl.context_at(between) == "Next: Part 2 of 2: c - other side - full speed"
    assert tl.context_at(tl.duration_s + 0.5) == "Finished"
    # A part the routine does not name takes the name of a labelled move inside it.
    from dataclasses import replace

    from trainer.session.moves import Move

    labelled = replace(tl, moves=(Move("spin", third.start_s + 0.1, third.start_s + 0.5),))
    assert labelled.context_at(third.start_s + 0.2).startswith("Part 2 of 2: spin - other side")
    slow = build_timeline(Routine("r", "R", "tkd", "beginner", segments[1:]), {"c": clip}, 0.75)
    assert slow.context_at(0.0).endswith("3/4 speed")


def test_timeline_rejects_bad_input() -> None:
    clip = _two_pose_clip(1.0)
    long = Routine("r", "R", "dance", "beginner", (Segment("c", 0.0, 5.0),))
    with pytest.raises(TimelineError, match=r"ends at 5\.000 s"):
        build_timeline(long, {"c": clip})
    with pytest.raises(TimelineError, match="not in the library"):
        build_timeline(long, {})
    with pytest.raises(TimelineError, match="outside"):
        build_timeline(long, {"c": clip}, practice_tempo=0.2)


@pytest.fixture()
def data_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "data"
    (folder / "content" / "routines").mkdir(parents=True)
    (folder / "content" / "routines" / "one_kick.toml").write_text(SHORT_ROUTINE)
    return folder


def _session_parts(data_dir: Path, calibration: Path, repetitions: int = 1):
    import argparse
    from dataclasses import replace

    from trainer.library import open_store

    routine = load_routine("test-one-kick", data_dir)
    routine = replace(routine, segments=(replace(routine.segments[0], repetitions=repetitions),))
    layout = studio_layout("four")
    with open_store(argparse.Namespace(data_dir=str(data_dir))) as store:
        get = routine_clips(store)
        timeline = routine_timeline(routine, get, 1.0)
        capture = simulated_student(routine, timeline, get, layout, 0, seed=1)
    cal = load_calibration(calibration)
    return timeline, capture, cal


class ScriptedScreen:
    """A screen that records what it is given and sends scripted commands."""

    def __init__(self, commands: dict[int, Command] | None = None) -> None:
        self.snapshots: list[object] = []
        self.cues: list[tuple[int, Cue, bool]] = []  # (snapshots drawn before it, cue, muted)
        self.calls = 0
        self.script = commands or {}

    def draw(self, snapshot: object) -> None:
        self.snapshots.append(snapshot)

    def commands(self) -> list[Command]:
        self.calls += 1
        command = self.script.get(self.calls)
        return [command] if command is not None else []

    def save_png(self, path: str | Path) -> Path:
        return Path(path)

    def play(self, cues: list[Cue], muted: bool) -> None:
        self.cues += [(len(self.snapshots), cue, muted) for cue in cues]


def _blind(frames: Iterator[SkeletonFrame], sensors: set[str]) -> Iterator[SkeletonFrame]:
    """The frames with ``sensors`` seeing no body (a driver without a body tracker)."""
    from dataclasses import replace

    from capture.drivers.shared import no_body

    for f in frames:
        if f.sensor_id in sensors:
            blank = no_body(f.sensor_id, f.frame_index, f.device_time_ns, f.host_time_ns)
            f = replace(blank)
        yield f


def test_the_coming_move_shows_before_it_starts(data_dir: Path, four_calibration: Path) -> None:
    from dataclasses import replace

    from trainer.session.moves import Move
    from trainer.ui.snapshots import PracticeSnapshot

    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    timeline = replace(timeline, moves=(Move("front kick", 1.2, 1.5),))
    engine = SessionEngine(SessionPlan("Kim", timeline), live_capture(cal))
    screen = ScriptedScreen()
    run_session(engine, capture.frames(), screen, RunOptions(fast=True))
    practice = [s for s in screen.snapshots if isinstance(s, PracticeSnapshot)]
    named = [s for s in practice if s.next_name == "front kick"]
    # From the practice's start (3 s ahead covers it) until the move starts.
    assert named and named[0].time_s < 0.7 and all(0 < s.next_in_s <= 3.0 for s in named)
    assert all(s.time_s < 1.2 for s in named)
    after = [s for s in practice if 1.3 < s.time_s < timeline.duration_s]
    assert after and all(s.next_name == "" and s.next_joints is not None for s in after)
    ended = [s for s in practice if s.time_s >= timeline.duration_s]
    assert ended and all(s.next_joints is None and s.finished for s in ended)


def test_the_tpose_screen_names_a_sensor_that_sees_no_body(
    data_dir: Path, four_calibration: Path
) -> None:
    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    engine = SessionEngine(SessionPlan("Kim", timeline), live_capture(cal))
    blind = engine.capture.sensor_ids[2]
    screen = ScriptedScreen()
    frames = _blind(capture.frames(), {blind})
    outcome, _ = run_session(engine, frames, screen, RunOptions(fast=True))
    messages = [s.message for s in screen.snapshots if type(s).__name__ == "TPoseSnapshot"]
    named = messages[-1].partition("(no body seen yet by ")[2].rstrip(")").split(", ")
    assert blind in named and engine.capture.sensor_ids[0] not in named
    assert "no body" not in messages[0]  # not before the trackers had a chance
    assert outcome.complete  # the others see the T-pose


def test_a_tpose_nobody_saw_names_the_blind_sensors(data_dir: Path, four_calibration: Path) -> None:
    from trainer.session.engine import SessionError

    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    engine = SessionEngine(SessionPlan("Kim", timeline), live_capture(cal))
    front, second = engine.capture.sensor_ids[:2]
    with pytest.raises(SessionError, match=rf"no body seen by {front}, {second}\)"):
        run_session(
            engine,
            _blind(capture.frames(), {front, second}),
            ScriptedScreen(),
            RunOptions(fast=True),
        )


def test_engine_runs_every_phase_and_scores_the_other_performer(
    data_dir: Path, four_calibration: Path
) -> None:
    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    engine = SessionEngine(SessionPlan("Kim", timeline), live_capture(cal))
    screen = ScriptedScreen()
    outcome, stats = run_session(engine, capture.frames(), screen, RunOptions(fast=True))
    phases = {type(s).__name__ for s in screen.snapshots}
    assert {"TPoseSnapshot", "CountdownSnapshot", "PracticeSnapshot"} <= phases
    tposes = [s for s in screen.snapshots if type(s).__name__ == "TPoseSnapshot"]
    assert tposes[0].accepted is False and tposes[-1].accepted is True  # type: ignore[attr-defined]
    countdowns = [s for s in screen.snapshots if type(s).__name__ == "CountdownSnapshot"]
    assert countdowns[-1].student_joints is not None  # type: ignore[attr-defined]
    assert outcome.complete and outcome.reason == "completed"
    assert engine.bone_lengths is not None
    # The thigh of a real adult, measured in the T-pose.
    assert 0.3 < engine.bone_lengths["HipLeft-KneeLeft"] < 0.6
    assert outcome.score is not None
    # Another performer's front kick: close, not identical.
    assert 80.0 < outcome.score.overall_pct < 99.5
    # The student follows the screen a reaction time late.
    assert 100.0 < outcome.score.lag_ms < 450.0
    live = [s for s in screen.snapshots if isinstance(s, PracticeSnapshot)]
    assert any(np.isfinite(s.similarity_pct) for s in live)
    assert stats.fused > 150


def test_window_closed_mid_session_is_saved_incomplete(
    data_dir: Path, four_calibration: Path
) -> None:
    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    path = session_path(data_dir, "Kim", timeline.routine_id, __import__("datetime").datetime.now())
    from trainer.session.file import SessionWriter

    writer = SessionWriter(path, capture.sensors(), {"student": "Kim"}, timeline.clip, 0)
    engine = SessionEngine(SessionPlan("Kim", timeline), live_capture(cal), writer)
    # Each sensor frame asks for commands once; quit after about 6 s of eight... four sensors.
    screen = ScriptedScreen({4 * 30 * 6: Command.QUIT})
    outcome, _ = run_session(engine, capture.frames(), screen, RunOptions(fast=True))
    writer.finish(outcome.result_dict())
    assert not outcome.complete and outcome.reason == "window closed"
    assert outcome.score is not None  # a second of practice was captured and scored
    session = read_session(path)
    assert session.result is not None and session.result["complete"] is False
    assert session.result["reason"] == "window closed"
    assert len(session.fused_frames()) > 60
    assert session.expert.frame_count == timeline.clip.frame_count
    # A second session at the same second gets its own file.
    again = session_path(
        data_dir, "Kim", timeline.routine_id, __import__("datetime").datetime.now()
    )
    assert again != path or not path.exists()


def _interrupting(frames: Iterator[SkeletonFrame], after: int) -> Iterator[SkeletonFrame]:
    for i, frame in enumerate(frames):
        if i == after:
            raise KeyboardInterrupt
        yield frame


def test_ctrl_c_keeps_what_was_captured(data_dir: Path, four_calibration: Path) -> None:
    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    engine = SessionEngine(SessionPlan("Kim", timeline), live_capture(cal))
    logged: list[str] = []
    outcome, stats = run_session(
        engine,
        _interrupting(capture.frames(), 4 * 30 * 3),
        None,
        RunOptions(fast=True, log=logged.append),
    )
    assert outcome.reason == "interrupted (Ctrl-C)" and not outcome.complete
    assert stats.frames == 4 * 30 * 3
    assert any("interrupted" in line for line in logged)


def test_sensors_that_stop_end_the_session(data_dir: Path, four_calibration: Path) -> None:
    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    engine = SessionEngine(SessionPlan("Kim", timeline), live_capture(cal))
    frames = itertools.islice(capture.frames(), 4 * 30 * 6)
    outcome, _ = run_session(engine, frames, None, RunOptions(fast=True))
    assert outcome.reason == "sensors stopped sending" and not outcome.complete


def test_missing_sensor_is_named_while_fusing_goes_on(
    data_dir: Path, four_calibration: Path
) -> None:
    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    engine = SessionEngine(SessionPlan("Kim", timeline), live_capture(cal))
    frames = (f for f in capture.frames() if not (f.sensor_id == "back" and f.host_time_ns > 5.5e9))
    screen = ScriptedScreen()
    outcome, _ = run_session(engine, frames, screen, RunOptions(fast=True))
    late = [s for s in screen.snapshots if isinstance(s, PracticeSnapshot) and s.time_s > 1.0]
    assert late and all(s.missing_sensors == ("back",) for s in late)
    assert outcome.complete and outcome.score is not None and outcome.score.overall_pct > 80


def test_train_and_replay_commands(
    data_dir: Path, four_calibration: Path, tmp_path: Path, capsys
) -> None:
    frames = tmp_path / "frames"
    result = train_once(
        TrainRequest(
            "Kim Lee",
            "test-one-kick",
            data_dir,
            calibration_file=four_calibration,
            frames_dir=frames,
        ),
        SimulatedStudioOptions("four"),
        log=lambda _text: None,
    )
    assert result.outcome.complete and result.recording is not None
    assert result.results_png is not None and result.results_png.stat().st_size > 1000
    assert len(list(frames.glob("*.png"))) >= 4
    with ProgressStore.open(data_dir) as store:
        entry = store.session(result.session_id)
    assert (
        entry.complete and entry.student == "Kim Lee" and entry.recording == str(result.recording)
    )
    assert entry.overall_pct == pytest.approx(result.outcome.score.overall_pct)
    assert len(entry.worst_moments) == len(result.outcome.worst) > 0
    # What the fusion learned of the sensors' errors is kept for the next session.
    kept = load_calibration(four_calibration)
    learned = error_model_of(kept, kept.sensor_ids)
    assert learned.count.sum() > 0
    capsys.readouterr()
    assert main(["replay", str(result.recording), "--headless", "--fast", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    # The same frames through the same pipeline: the same verdict.
    assert report["replayed_overall_pct"] == pytest.approx(report["recorded_overall_pct"], abs=0.05)


def test_train_json_is_the_result_alone_on_stdout(
    data_dir: Path, four_calibration: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["train", "--student", "Kim", "--routine", "test-one-kick", "--headless", "--fast"]
    argv += ["--layout", "four", "--calibration", str(four_calibration), "--json"]
    assert main([*argv, "--data-dir", str(data_dir)]) == 0
    out, err = capsys.readouterr()
    result = json.loads(out)  # nothing but the JSON
    assert result["complete"] and result["session_id"] == 1 and Path(result["recording"]).is_file()
    assert 0 < result["score"]["overall_pct"] <= 100 and set(result["score"]["per_limb_pct"]) == {
        "left_arm",
        "right_arm",
        "left_leg",
        "right_leg",
        "torso",
    }
    assert "Kim: One front kick (complete)" in err  # the text went to stderr


def test_train_refuses_bad_input(data_dir: Path, capsys) -> None:
    assert (
        main(
            [
                "train",
                "--student",
                "Kim",
                "--routine",
                "nope",
                "--headless",
                "--data-dir",
                str(data_dir),
            ]
        )
        == 1
    )
    assert "no routine 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--student", "Kim", "--routine", "x", "--tempo", "2"])
    assert "tempo must be within" in capsys.readouterr().err
    for bad, said in (
        ("800", "expected WIDTHxHEIGHT"),
        ("100x50", "expected a window of at least 160x120"),
    ):
        with pytest.raises(SystemExit):
            main(["train", "--student", "Kim", "--window", bad])
        assert f"argument --window: {said}" in capsys.readouterr().err
    not_a_session = data_dir / "x.mcap"
    not_a_session.write_bytes(b"nope")
    assert main(["replay", str(not_a_session), "--headless"]) == 1
    assert "not an MCAP file" in capsys.readouterr().err


class MenuWindow(ScriptedScreen):
    headless = False

    def __init__(self, commands: list[Command]) -> None:
        super().__init__(dict(enumerate(commands, start=1)))


def test_menu_picks_a_routine_with_the_arrow_keys(data_dir: Path) -> None:
    from content.loader import BUNDLED_CONTENT, load_folders
    from trainer.commands.train import _choose_routine
    from trainer.ui.snapshots import MenuSnapshot

    window = MenuWindow([Command.DOWN, Command.DOWN, Command.UP, Command.CONFIRM])
    chosen = _choose_routine(window, "Kim", data_dir)
    menus = [s for s in window.snapshots if isinstance(s, MenuSnapshot)]
    assert [m.selected for m in menus] == [0, 1, 2, 1]
    routines = load_folders([BUNDLED_CONTENT, data_dir / "content"]).routines
    assert chosen in {r.id for r in routines} and menus[-1].items[1].startswith(
        next(r.title for r in routines if r.id == chosen)
    )
    assert _choose_routine(MenuWindow([Command.QUIT]), "Kim", data_dir) is None


def test_a_session_over_the_network_with_four_node_processes(
    data_dir: Path, four_calibration: Path, tmp_path: Path
) -> None:
    from studio_helpers import session_with_node_processes

    layout = load_layout("four")
    root = Path(__file__).resolve().parents[1]
    # Each node plays its sensor of the simulated four-sensor studio (installation 0, the
    # calibration's): a 2 s T-pose, then a real PRECOG sequence.
    motion = str(root / "assets" / "clips" / "Seq1_1.csv")
    nodes = {
        sid: ["--driver", f"sim:{k}", "--layout", "four", "--seconds", "7", "--motion", motion]
        for k, sid in enumerate(layout.sensor_ids)
    }
    result = session_with_node_processes(
        TrainRequest("Kim", "test-one-kick", data_dir, calibration_file=four_calibration),
        nodes,
        ScriptedScreen(),
    )
    assert result.outcome.complete, result.outcome.reason
    assert result.outcome.score is not None
    # The nodes play performer 1's whole sequence, not the kick: scored, and not as one.
    assert 40.0 < result.outcome.score.overall_pct < 99.0
    session = read_session(result.recording)
    assert set(session.sensor_ids) == set(layout.sensor_ids)
    assert session.info["studio"] == "network:four"


def test_foot_imus_in_a_session_correct_the_kick(data_dir: Path, four_calibration: Path) -> None:
    """Simulated boards strapped to the simulated student, read over ptys by the real
    driver at real-time pace: the kick is found and the kicking leg's ankle and foot are
    replaced for the final score."""
    from trainer.session.service import foot_imu_setup
    from trainer.session.setup import prepare_simulated_session

    prep = prepare_simulated_session(
        "test-one-kick", data_dir, layout_name="four", calibration_file=four_calibration
    )
    imus = foot_imu_setup("left=sim,right=sim", prep.capture, 0)
    assert imus is not None and set(imus.live.drivers) == {"left", "right"}
    engine = SessionEngine(
        SessionPlan("Kim", prep.timeline),
        live_capture(prep.calibration.calibration),
        foot_imus=imus.live,
    )
    imus.start()
    try:
        outcome, _ = run_session(engine, prep.capture.frames(), None, RunOptions(fast=False))
    finally:
        imus.stop()
    assert outcome.complete and outcome.score is not None
    assert any(k.side == "right" for k in engine.imu_kicks)  # a front right kick
    assert engine.imu_corrected_frames > 10
    with pytest.raises(Exception, match="real-time pace"):
        train_once(TrainRequest("Kim", "test-one-kick", data_dir, imu="left=sim"))
    with pytest.raises(Exception, match="not a foot"):
        foot_imu_setup("middle=sim", prep.capture, 0)


def test_report_of_a_session_by_its_recording(
    data_dir: Path, four_calibration: Path, tmp_path: Path, capsys
) -> None:
    result = train_once(
        TrainRequest("Kim", "test-one-kick", data_dir, calibration_file=four_calibration),
        SimulatedStudioOptions("four"),
        log=lambda _text: None,
    )
    capsys.readouterr()
    out = tmp_path / "reports"
    argv = ["report", str(result.recording), "--data-dir", str(data_dir), "--out", str(out)]
    assert main(argv) == 0
    page = Path(capsys.readouterr().out.split("session report: ")[1].strip())
    assert page.exists() and f"session-{result.session_id}" in str(page)
    stray = tmp_path / "other.mcap"
    argv = ["report", str(stray), "--data-dir", str(data_dir), "--out", str(out)]
    assert main(argv) == 1
    assert "no stored session has this recording" in capsys.readouterr().err


def test_a_fast_session_lasts_as_long_as_the_sensors_saw(
    data_dir: Path, four_calibration: Path
) -> None:
    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    engine = SessionEngine(SessionPlan("Kim", timeline), live_capture(cal))
    outcome, _ = run_session(engine, capture.frames(), None, RunOptions(fast=True))
    length = (outcome.ended_at - outcome.started_at).total_seconds()
    plan = engine.plan
    # T-pose, countdown, routine and tail, however fast the machine ran them.
    assert length == pytest.approx(plan.total_s, abs=0.2)


def test_calibration_screen_headline_follows_the_sensor_verdicts(four_calibration: Path) -> None:
    from dataclasses import replace

    from trainer.session.setup import StudioCalibration

    cal = load_calibration(four_calibration)
    good = [replace(s, residual_rms_mm=3.0, samples=300) for s in cal.sensors]

    def headline(sensors: list[SensorCalibration]) -> tuple[str, bool, list[str]]:
        snap = StudioCalibration(replace(cal, sensors=tuple(sensors)), four_calibration, False)
        shot = snap.snapshot()
        return shot.verdict, shot.ok, [s.detail.split(":")[0] for s in shot.sensors]

    assert headline(good) == ("calibration good", True, ["good"] * len(good))
    shown = StudioCalibration(replace(cal, sensors=tuple(good)), four_calibration, False)
    details = {s.sensor_id: s.detail for s in shown.snapshot().sensors}
    assert (
        "reference" in details[cal.reference_sensor] and "mm" not in details[cal.reference_sensor]
    )
    few = [replace(good[0], samples=150), *good[1:]]  # 100-199 samples: "check"
    text, ok, verdicts = headline(few)
    assert ok and text == f"calibration usable: check 1 of {len(good)} sensors"
    assert verdicts[0] == "check"
    far = [*good[:-1], replace(good[-1], residual_rms_mm=12.0)]  # over 10 mm: "redo"
    assert headline(far)[:2] == ("calibrate again", False)


def test_sessions_started_at_once_share_one_calibration(
    tmp_path: Path, four_calibration: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Two first-time sessions in one data folder: one calibrates, the other waits and reads
    # the same file (it used to calibrate too, then die on the file the first had written).
    made = load_calibration(four_calibration)
    calls: list[int] = []

    def slow_calibration(layout: object, seed: int, error_model: str = "kinect2") -> object:
        calls.append(seed)
        time.sleep(0.5)
        return made

    monkeypatch.setattr(session_setup, "calibrate_simulated", slow_calibration)
    layout = load_layout("four")
    results: list[StudioCalibration] = []
    logs: list[str] = []
    threads = [
        threading.Thread(
            target=lambda: results.append(
                session_setup.simulated_calibration(layout, 0, tmp_path, logs.append)
            )
        )
        for _ in range(2)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert calls == [0] and len(results) == 2
    assert sorted(r.made_now for r in results) == [False, True]
    assert results[0].path == results[1].path and results[0].path.is_file()
    assert results[0].calibration.sensor_ids == results[1].calibration.sensor_ids
    assert any("another session is calibrating this studio" in line for line in logs)
    assert [p.name for p in results[0].path.parent.glob("*.toml")] == ["sim-four-0.toml"]


def test_saved_screens_show_the_tpose_at_its_end_too(
    data_dir: Path, four_calibration: Path, tmp_path: Path
) -> None:
    from trainer.ui.window import Window

    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    engine = SessionEngine(SessionPlan("Kim", timeline), live_capture(cal))
    with Window(headless=True) as window:
        _, stats = run_session(
            engine, capture.frames(), window, RunOptions(fast=True, frames_dir=tmp_path)
        )
    tposes = sorted(p.name for p in stats.saved if "-tpose-" in p.name)
    assert len(tposes) == 2 and tposes[0].endswith("-0000.0s.png")
    assert float(tposes[1].split("-")[-1][:-5]) >= 1.8  # 90 % of the 2 s hold


def _raising_a_hand(
    frames: Iterator[SkeletonFrame], cal, spans: list[tuple[float, float]]
) -> Iterator[SkeletonFrame]:
    """The frames with the student's right arm held straight up during ``spans`` of host
    time from the first: in each sensor's own frame (the world's up seen from it), on
    the arm that sensor labels as the one on the student's right (a sensor behind the
    student labels it as the left, as a tracker that takes a body to face it does)."""
    from dataclasses import replace

    poses = {s.sensor_id: np.asarray(s.world_from_sensor) for s in cal.sensors}
    right = (J.ShoulderRight, J.ElbowRight, J.WristRight, J.HandRight, J.HandTipRight)
    left = (J.ShoulderLeft, J.ElbowLeft, J.WristLeft, J.HandLeft, J.HandTipLeft)
    first: int | None = None
    for f in frames:
        first = f.host_time_ns if first is None else first
        t = (f.host_time_ns - first) / 1e9
        if f.body_tracked and any(a <= t < b for a, b in spans):
            pose = poses[f.sensor_id]
            up = pose[1, :3]
            world_x = f.joints_in_sensor.astype(np.float64) @ pose[0, :3] + pose[0, 3]
            # The student's right is world -x (docs/conventions.md).
            chain = right if world_x[J.ShoulderRight] < world_x[J.ShoulderLeft] else left
            # The whole arm straight up, its bones their own lengths (the fusion keeps them).
            joints = f.joints_in_sensor.copy()
            for parent, child in itertools.pairwise(chain):
                length = np.linalg.norm(f.joints_in_sensor[child] - f.joints_in_sensor[parent])
                joints[child] = joints[parent] + length * up
            f = replace(f, joints_in_sensor=joints)
        yield f


def test_a_raised_hand_pauses_and_resumes_the_routine_clock(
    data_dir: Path, four_calibration: Path
) -> None:
    timeline, capture, cal = _session_parts(data_dir, four_calibration, repetitions=4)
    plan = SessionPlan("Kim", timeline)
    engine = SessionEngine(plan, live_capture(cal))
    screen = ScriptedScreen()
    start = plan.tpose_s + plan.countdown_s
    spans = [(start + 0.5, start + 3.0), (start + 3.4, start + 6.0)]
    run_session(
        engine, _raising_a_hand(capture.frames(), cal, spans), screen, RunOptions(fast=True)
    )
    practice = [s for s in screen.snapshots if isinstance(s, PracticeSnapshot)]
    held = [s for s in practice if s.paused]
    assert held and all(s.paused_by == "gesture" for s in held)
    # The routine's clock stood still while paused, about 2 s in (the hold), and the
    # student was still shown; the second raise resumed it.
    assert max(s.time_s for s in held) - min(s.time_s for s in held) < 1e-9
    assert 1.9 < held[0].time_s < 2.8
    assert all(s.student_joints is not None for s in held)
    resumed = [s for s in practice[practice.index(held[-1]) :] if not s.paused]
    assert resumed and resumed[-1].time_s > held[0].time_s + 0.5
    rising = [s.gesture_progress for s in practice if 0 < s.gesture_progress < 1]
    assert rising and max(rising) > 0.5
    # The session stood still for the pause: the practice is not cut short by it.
    assert engine.routine_s > held[0].time_s + 0.5


def test_a_session_counts_in_and_clicks_the_beat(data_dir: Path, four_calibration: Path) -> None:
    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    plan = SessionPlan("Kim", timeline)
    engine = SessionEngine(plan, live_capture(cal))
    # The loop turns once a sensor frame (four sensors at 30 fps): N mutes after the
    # count-in (about 4.5 s in); Space pauses early in the practice and resumes.
    screen = ScriptedScreen({540: Command.MUTE, 700: Command.PAUSE, 760: Command.PAUSE})
    outcome, _ = run_session(engine, capture.frames(), screen, RunOptions(fast=True))
    assert outcome.complete
    clicks = [(i, cue, muted) for i, cue, muted in screen.cues if cue.kind == "click"]
    count_in = engine.sound.count_in
    # 60 bpm (the default: one kick has no beat of its own) fits three beats in 3 s.
    assert timeline.bpm_source == "default" and [b.number for b in count_in] == [2, 3, 4]
    # Every beat of the count-in and the routine clicked once, in order.
    assert len(clicks) == len(count_in) + len(timeline.beats)
    assert [c.accent for _, c, _ in clicks[:4]] == [False, False, False, True]
    assert any(muted for *_, muted in clicks) and not clicks[0][2]
    countdowns = [s for s in screen.snapshots if isinstance(s, CountdownSnapshot)]
    assert {s.count for s in countdowns} >= {2, 3, 4}
    practice = [s for s in screen.snapshots if isinstance(s, PracticeSnapshot)]
    assert {s.beat for s in practice} >= {1, 2}
    playing = [s for s in practice if not s.finished]
    assert playing and all(s.bpm == pytest.approx(timeline.bpm) for s in playing)
    assert any(s.muted for s in practice)
    paused = [s for s in practice if s.paused]
    assert paused and all(s.paused_by == "key" for s in paused)


def test_the_routines_music_starts_at_its_offset_and_stops_with_the_session(
    data_dir: Path, four_calibration: Path, tmp_path: Path
) -> None:
    from dataclasses import replace

    timeline, capture, cal = _session_parts(data_dir, four_calibration)
    song = tmp_path / "song.wav"
    song.write_bytes(b"RIFF")  # the engine only names it; the mixer is tested elsewhere
    timeline = replace(timeline, music=song, music_offset_s=1.5)
    engine = SessionEngine(SessionPlan("Kim", timeline), live_capture(cal))
    screen = ScriptedScreen()
    outcome, _ = run_session(engine, capture.frames(), screen, RunOptions(fast=True))
    assert outcome.complete
    music = [(drawn, cue) for drawn, cue, _ in screen.cues if cue.kind.startswith("music")]
    assert [cue.kind for _, cue in music] == ["music_start", "music_stop"]
    start = music[0][1]
    # Started as the routine starts (within a frame), at the offset, from the file.
    assert start.path == str(song) and 1.5 <= start.position_s < 1.5 + 0.05
    drawn_before = screen.snapshots[: music[0][0]]
    assert not any(isinstance(s, PracticeSnapshot) and s.time_s > 0.1 for s in drawn_before)


def _view_entities(path: Path) -> dict[str, int]:
    """Entity path -> rows logged, of a saved rerun view."""
    from test_view import chunks_of

    return {p: sum(c.num_rows for c in cs) for p, cs in chunks_of(path).items()}


def test_train_and_replay_save_the_3d_view(
    data_dir: Path, four_calibration: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    view = tmp_path / "views" / "train.rrd"
    result = train_once(
        TrainRequest(
            "Kim Lee",
            "test-one-kick",
            data_dir,
            calibration_file=four_calibration,
            record=True,
            view_save=view,
        ),
        SimulatedStudioOptions("four"),
        log=lambda _text: None,
    )
    assert result.outcome.complete and result.recording is not None
    trained = _view_entities(view)
    sensors = load_calibration(four_calibration).sensor_ids
    for sid in sensors:
        assert f"/world/sensors/{sid}" in trained and trained[f"/world/skeletons/{sid}"] > 30
    # the fused skeleton from the countdown on (not during the T-pose)
    fused = trained["/world/fused"]
    assert 0 < fused < trained[f"/world/skeletons/{sensors[0]}"]
    replayed_view = tmp_path / "replay.rrd"
    capsys.readouterr()
    argv = ["replay", str(result.recording), "--headless", "--fast", "--view-save"]
    assert main([*argv, str(replayed_view)]) == 0
    assert _view_entities(replayed_view)["/world/fused"] == fused
    # an earlier view is never replaced
    before = replayed_view.read_bytes()
    assert main([*argv, str(replayed_view)]) == 1
    assert "exists; choose another file name" in capsys.readouterr().err
    assert replayed_view.read_bytes() == before
