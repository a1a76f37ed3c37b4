"""Bad input to the studio commands (simulate, calibrate, reconstruct, eval): one-line errors.

Every case runs ``dojo`` in-process on real files and checks the message, the exit status
and that nothing of the user's was lost or left behind (no ``.tmp`` / ``.partial``).
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import ASSETS

from capture import atomic
from capture.calibration.file import (
    Calibration,
    CalibrationFileError,
    SensorCalibration,
    load_calibration,
    write_calibration,
)
from capture.frames import KINECT_V2_DEPTH, SensorInfo
from capture.layout import LayoutError, load_layout
from capture.recording.format import RecordingError
from capture.recording.paths import check_output_path
from capture.recording.reader import Recording
from capture.recording.writer import RecordingWriter
from capture.sim.studio import SimulatedStudio, SimulationConfig, SimulationError
from trainer.cli import build_parser, main
from trainer.errors import UserError
from trainer.motion_input import load_motion

CLIP = str(ASSETS / "clips" / "Seq1_1.csv")
SIM = ["studio", "simulate", "--motion", CLIP, "--layout", "four"]
# Not UTF-8 at byte 12 (0xff never occurs in UTF-8).
NOT_UTF8 = b'format = "x"\xff\xfe rest\n'


@pytest.fixture(scope="module")
def studio_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A short four-sensor recording and a calibration of its studio (its true poses)."""
    folder = tmp_path_factory.mktemp("studio")
    rec_path = folder / "plain.mcap"
    assert main([*SIM, "--seconds", "2.5", "--out", str(rec_path)]) == 0
    poses = Recording(rec_path).true_sensor_poses
    assert poses is not None
    cal = Calibration(
        "front",
        "2026-01-01T00:00:00Z",
        "plain.mcap",
        tuple(SensorCalibration(sid, pose, 1.0, 300) for sid, pose in poses.items()),
    )
    cal_path = folder / "cal.toml"
    write_calibration(cal, cal_path)
    return rec_path, cal_path


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if p.suffix in (".tmp", ".partial", ".probe"))


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str], *expected: str) -> str:
    """``dojo argv`` exits 1 with one ``dojo: error:`` line holding every expected text."""
    assert main(argv) == 1
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("dojo: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for text in expected:
        assert text in lines[0], err
    return lines[0]


def _refused_by_argparse(argv: list[str], capsys: pytest.CaptureFixture[str], flag: str) -> str:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {flag}:" in err and "Traceback" not in err, err
    return err


# --- 1. an output that is the input ---------------------------------------------------------


def test_reconstruct_never_replaces_its_own_input(
    studio_files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec_path, cal_path = studio_files
    rec = tmp_path / "plain.mcap"
    shutil.copy(rec_path, rec)
    before = rec.read_bytes()
    (tmp_path / "sub").mkdir()
    link = tmp_path / "link.mcap"
    link.hardlink_to(rec)
    for out in (rec, tmp_path / "sub" / ".." / "plain.mcap", link):
        argv = ["reconstruct", str(rec), "--calibration", str(cal_path), "--out", str(out)]
        _fails([*argv, "--overwrite"], capsys, str(out), "is the input")
    assert rec.read_bytes() == before
    assert _leftovers(tmp_path) == []


# --- 2. an existing folder as the output ----------------------------------------------------


@pytest.mark.parametrize("name", ["outdir", "outdir.mcap", "outdir.toml"])
def test_a_folder_as_output_is_refused_before_any_work(
    name: str, studio_files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec_path, cal_path = studio_files
    out = tmp_path / name
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    runs = [
        ["calibrate", str(rec_path), "--out", str(out), "--force"],
        ["calibrate", str(rec_path), "--out", str(out)],
        ["reconstruct", str(rec_path), "--calibration", str(cal_path), "--out", str(out)],
        [*SIM, "--seconds", "0.5", "--out", str(out), "--overwrite"],
        [*SIM, "--seconds", "0.5", "--out", str(out)],
    ]
    runs.append([*runs[2], "--overwrite"])
    for argv in runs:
        line = _fails(argv, capsys, f"{out}: is a folder; give a file name")
        assert "calibrating" not in line
    assert (out / "keep.txt").read_text() == "mine"
    assert _leftovers(tmp_path) == []


def test_writers_refuse_a_folder_even_when_replacing(tmp_path: Path) -> None:
    folder = tmp_path / "x.mcap"
    folder.mkdir()
    with pytest.raises(RecordingError, match="is a folder; give a file name"):
        RecordingWriter(folder, [SensorInfo("front", KINECT_V2_DEPTH)], overwrite=True)
    with pytest.raises(CalibrationFileError, match="is a folder; give a file name"):
        write_calibration(_calibration(), folder, force=True)
    assert _leftovers(tmp_path) == [] and folder.is_dir()


def _calibration() -> Calibration:
    return Calibration("front", "", "r.mcap", (SensorCalibration("front", np.eye(4), 0.0, 1),))


# --- 3. calibration and layout files that are not text, or folders ---------------------------


def test_calibration_and_layout_that_are_not_utf8_or_are_folders(
    studio_files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec_path, _ = studio_files
    garbage = tmp_path / "garbage.toml"
    garbage.write_bytes(NOT_UTF8)
    out = str(tmp_path / "f.mcap")
    _fails(
        ["reconstruct", str(rec_path), "--calibration", str(garbage), "--out", out],
        capsys,
        f"{garbage}: not UTF-8 text (byte 12)",
    )
    _fails(
        ["reconstruct", str(rec_path), "--calibration", str(tmp_path), "--out", out],
        capsys,
        f"{tmp_path}: is a folder, not a calibration file",
    )
    _fails(
        [*SIM, "--layout", str(garbage), "--seconds", "0.5", "--out", out],
        capsys,
        f"{garbage}: not UTF-8 text (byte 12)",
    )
    with pytest.raises(CalibrationFileError, match=r"not UTF-8 text \(byte 12\)"):
        load_calibration(garbage)  # what dojo train reads --calibration with
    folder_layout = tmp_path / "layout.toml"
    folder_layout.mkdir()
    with pytest.raises(LayoutError, match="is a folder, not a layout file"):
        load_layout(folder_layout)
    assert not Path(out).exists()


def test_train_reads_a_bad_calibration_as_a_user_error(tmp_path: Path) -> None:
    from trainer.session.setup import file_calibration

    garbage = tmp_path / "garbage.toml"
    garbage.write_bytes(NOT_UTF8)
    for path, text in ((garbage, r"not UTF-8 text \(byte 12\)"), (tmp_path, "is a folder")):
        with pytest.raises(UserError, match=text) as info:
            file_calibration(path, ("front",))
        assert str(info.value).count(str(path)) == 1


# --- 4. where the output goes ---------------------------------------------------------------


def test_calibration_output_folders_are_made_and_an_unwritable_place_is_named(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    nested = tmp_path / "nodir" / "sub" / "c.toml"
    write_calibration(_calibration(), nested)
    assert load_calibration(nested).sensor_ids == ("front",)
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(CalibrationFileError, match=r"afile/c\.toml: cannot write"):
        write_calibration(_calibration(), afile / "c.toml")

    def refuse(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied")

    # A folder that refuses new files (root ignores modes, so the refusal is made), and one
    # that refuses the rename at the end: named, and nothing left behind.
    with monkeypatch.context() as m:
        m.setattr(atomic.tempfile, "mkstemp", refuse)
        with pytest.raises(CalibrationFileError, match=r"cannot write \(Permission denied\)"):
            write_calibration(_calibration(), tmp_path / "ro.toml")
    with monkeypatch.context() as m:
        m.setattr(atomic.os, "replace", refuse)
        with pytest.raises(CalibrationFileError, match=r"cannot write \(Permission denied\)"):
            write_calibration(_calibration(), tmp_path / "ro.toml")
    assert not (tmp_path / "ro.toml").exists()
    assert _leftovers(tmp_path) == []


def test_calibrate_checks_its_output_before_calibrating(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # Garbage as the recording: had calibrate read it first, the error would be about it.
    rec = tmp_path / "wand.mcap"
    rec.write_bytes(NOT_UTF8 * 100)
    afile = tmp_path / "afile"
    afile.write_text("x")
    for out in (afile / "c.toml", afile / "deeper" / "c.toml"):
        line = _fails(["calibrate", str(rec), "--out", str(out)], capsys, f"{out}: cannot write")
        assert "is a file, not a folder" in line
    missing = tmp_path / "nodir" / "sub" / "c.toml"
    _fails(["calibrate", str(rec), "--out", str(missing)], capsys, "not an MCAP file")

    def read_only(*args: object, **kwargs: object) -> None:
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    _fails(
        ["calibrate", str(rec), "--out", str(tmp_path / "c.toml")],
        capsys,
        "cannot write (Read-only file system)",
    )
    assert _leftovers(tmp_path) == []


def test_reconstruct_makes_the_missing_folders_of_its_output(
    studio_files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec_path, cal_path = studio_files
    out = tmp_path / "new" / "deep" / "fused.mcap"
    argv = ["reconstruct", str(rec_path), "--calibration", str(cal_path)]
    capsys.readouterr()
    assert main([*argv, "--out", str(out), "--json"]) == 0
    said = json.loads(capsys.readouterr().out)
    assert said["out"] == str(out) and said["frames"] > 0 and said["method"] == "robust"
    assert Recording(out).sensor_ids == ("fused",)
    assert _leftovers(tmp_path) == []
    blocked = tmp_path / "afile"
    blocked.write_text("x")
    target = blocked / "f.mcap"
    argv = ["reconstruct", str(rec_path), "--calibration", str(cal_path), "--out", str(target)]
    _fails(argv, capsys, f"{target}: cannot write")


def test_check_output_path_leaves_nothing_behind(tmp_path: Path) -> None:
    out = check_output_path(tmp_path / "a" / "b" / "x.mcap", suffix=".mcap")
    assert not out.parent.exists() and list(tmp_path.iterdir()) == []


# --- 5. seeds -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        ([*SIM, "--out", "x.mcap", "--seed", "-1"], "--seed"),
        ([*SIM, "--out", "x.mcap", "--studio-seed", "-1"], "--studio-seed"),
        (["studio", "error-model", "--motion", CLIP, "--seed", "-4"], "--seed"),
        (["eval", "accuracy", "--motion", CLIP, "--seed", "-2"], "--seed"),
    ],
)
def test_negative_seeds_are_refused_naming_the_flag(
    argv: list[str], flag: str, capsys: pytest.CaptureFixture[str]
) -> None:
    err = _refused_by_argparse(argv, capsys, flag)
    assert "expected an integer of 0 or more, got '-" in err


@pytest.mark.parametrize(
    ("seeds", "expected"),
    [
        ("-1", "expected an integer of 0 or more, got '-1'"),
        ("abc", "expected an integer, got 'abc'"),
        ("", "expected seeds like 0,1,2, got ''"),
        ("0,,1", "expected seeds like 0,1,2"),
    ],
)
def test_eval_calibration_seeds(
    seeds: str, expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["eval", "calibration", "--layout", "four", f"--seeds={seeds}"]
    try:
        code, expected_code = main(argv), 1  # the command ran and said why
    except SystemExit as exc:  # where the parser itself reads --seeds with seed_list
        code, expected_code = int(str(exc.code)), 2
    assert code == expected_code
    err = capsys.readouterr().err
    assert "argument --seeds:" in err and expected in err and "Traceback" not in err


def test_simulation_config_refuses_bad_values() -> None:
    for bad in (
        {"seed": -1},
        {"placement_seed": -3},
        {"seconds": 0.0},
        {"seconds": float("nan")},
        {"wand": True, "wand_seconds": 0.0},
        {"tpose_seconds": -2.0},
    ):
        with pytest.raises(SimulationError):
            SimulationConfig(**bad)


# --- 6. simulate's numbers --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("extra", "flag", "expected"),
    [
        (["--seconds", "nan"], "--seconds", "finite"),
        (["--seconds", "0"], "--seconds", "above 0"),
        (["--seconds", "-3"], "--seconds", "above 0"),
        (["--fps", "100000"], "--fps", "from 1 to 1000"),
        (["--fps", "0"], "--fps", "above 0"),
        (["--wand", "--wand-seconds", "0"], "--wand-seconds", "above 0"),
        (["--wand", "--wand-seconds", "-5"], "--wand-seconds", "above 0"),
        (["--tpose", "-2"], "--tpose", "0 or more"),
    ],
)
def test_simulate_refuses_bad_numbers(
    extra: list[str],
    flag: str,
    expected: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "x.mcap"
    err = _refused_by_argparse([*SIM, "--out", str(out), *extra], capsys, flag)
    assert expected in err
    assert list(tmp_path.iterdir()) == []


def test_simulate_refuses_wand_seconds_without_wand_and_too_short_a_studio(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "x.mcap"
    _fails([*SIM, "--out", str(out), "--wand-seconds", "3"], capsys, "--wand-seconds needs --wand")
    short = [*SIM, "--out", str(out), "--seconds", "0.01", "--fps", "1000"]
    _fails(short, capsys, "captures no frame", "Seq1_1.csv")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(SimulationError, match="captures no frame"):
        SimulatedStudio(
            load_motion(CLIP, 1000.0), load_layout("four"), SimulationConfig(seconds=0.01)
        )


def test_simulate_help_gives_the_fps_range(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main([*SIM[:2], "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "(1 to 1000 frames per second)" in help_text


def test_error_model_refuses_zero_seconds(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["studio", "error-model", "--motion", CLIP, "--seconds", "0"]
    assert "above 0" in _refused_by_argparse(argv, capsys, "--seconds")


# --- 7. messages ------------------------------------------------------------------------------


def test_a_wrong_format_says_what_was_expected_and_found(tmp_path: Path) -> None:
    for text, found in (
        ('format = ""\n', "found format = ''"),
        ('format = "dojo-layout"\n', "found format = 'dojo-layout'"),
        ("version = 1\n", "found no 'format' key"),
    ):
        path = tmp_path / "c.toml"
        path.write_text(text)
        with pytest.raises(CalibrationFileError) as info:
            load_calibration(path)
        message = str(info.value)
        assert message.startswith(f"{path}: not a calibration file: expected format = ")
        assert "'dojo-calibration'" in message and found in message


def test_reconstruct_names_the_calibration_that_lacks_a_sensor(
    studio_files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec_path, cal_path = studio_files
    full = load_calibration(cal_path)
    partial = Calibration(full.reference_sensor, "", "", full.sensors[:3])
    missing = tmp_path / "cal_missing_sensor.toml"
    write_calibration(partial, missing)
    lost = full.sensors[3].sensor_id
    argv = ["reconstruct", str(rec_path), "--calibration", str(missing)]
    _fails(
        [*argv, "--out", str(tmp_path / "f.mcap")],
        capsys,
        f"{missing}: the calibration has no pose for sensors ['{lost}']",
    )


def test_reconstruct_says_a_truncated_recording_is_cut_off(
    studio_files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec_path, cal_path = studio_files
    data = rec_path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    full = load_calibration(cal_path)
    # A calibration whose reference the recording lacks: for a whole recording that is
    # another studio, for a cut-off one the cut may be why.
    top = SensorCalibration("top", np.eye(4), 1.0, 300)
    other = tmp_path / "other.toml"
    write_calibration(Calibration("top", "", "", (*full.sensors, top)), other)
    out = str(tmp_path / "f.mcap")
    with pytest.warns(UserWarning):
        line = _fails(
            ["reconstruct", str(cut), "--calibration", str(other), "--out", out],
            capsys,
            f"{cut}: the recording is cut off",
            "reference sensor 'top' has no frames",
        )
    assert "another studio" not in line
    _fails(
        ["reconstruct", str(rec_path), "--calibration", str(other), "--out", out],
        capsys,
        f"{other}: ",
        "another studio",
    )
    assert not Path(out).exists()


# --- 8. suffixes ------------------------------------------------------------------------------


def test_outputs_need_their_suffix(
    studio_files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec_path, cal_path = studio_files
    txt = tmp_path / "x.txt"
    _fails(["calibrate", str(rec_path), "--out", str(txt)], capsys, "expected a .toml file name")
    sim_out = tmp_path / "sim" / "x.txt"
    _fails([*SIM, "--out", str(sim_out)], capsys, "expected a .mcap file name", "'x.txt'")
    argv = ["reconstruct", str(rec_path), "--calibration", str(cal_path), "--out", str(txt)]
    _fails(argv, capsys, "expected a .mcap file name")
    assert list(tmp_path.iterdir()) == []


# --- 9. eval accuracy's flags ---------------------------------------------------------------


def test_eval_accuracy_motion_and_suite_exclude_each_other(
    capsys: pytest.CaptureFixture[str],
) -> None:
    err = _refused_by_argparse(["eval", "accuracy", "--motion", CLIP, "--suite"], capsys, "--suite")
    assert "not allowed with argument --motion" in err


def test_eval_accuracy_seed_help_says_its_default_and_use() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    eval_parser = sub.choices["eval"]  # type: ignore[index]
    eval_sub = next(a for a in eval_parser._actions if a.dest == "eval_command")
    accuracy = eval_sub.choices["accuracy"]
    seed = next(a for a in accuracy._actions if a.dest == "seed")
    assert seed.default == 0 and "default 0" in seed.help
    assert "installation" in seed.help and "same seed" in seed.help


def test_an_output_whose_partial_is_left_over_names_the_flag(tmp_path: Path) -> None:
    from trainer.errors import UserError
    from trainer.studio_network import claim_output

    out = tmp_path / "session.mcap"
    (tmp_path / "session.mcap.partial").write_bytes(b"cut off")
    with pytest.raises(UserError) as info:
        claim_output(out, "--record", "--overwrite", False)
    text = str(info.value)
    assert "session.mcap.partial exists (a recording under this name was cut off)" in text
    assert "pass --overwrite" in text and "overwrite=True" not in text
    claim_output(out, "--record", "--overwrite", True)  # asked: it may go, once replaced
