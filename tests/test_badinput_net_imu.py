"""Bad input to the studio network and foot IMU commands: a clear refusal, nothing lost.

``dojo node``, ``dojo studio keys|serve``, ``dojo calibrate --studio``, ``dojo imu
monitor|simulate`` and ``dojo eval imu``: bad flags are refused by argparse (exit 2, naming
the flag), bad files and outputs with one ``dojo: error:`` line, and nothing a user made is
overwritten or deleted.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from capture import atomic
from capture.frames import KINECT_V2_DEPTH, SensorInfo
from capture.net.studio_file import StudioFileError, load_studio_file
from capture.recording.writer import RecordingWriter
from trainer.cli import main

ROOT = Path(__file__).resolve().parents[1]
CLIP = str(ROOT / "assets/clips/Seq1_1.csv")
needs_pty = pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals are POSIX")
STUDIO = (
    'name = "four-net"\nlayout = "four"\n\n[server]\nbind = "tcp://127.0.0.1:0"\n'
    "heartbeat_timeout_s = 1.0\n"
)


def refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """argparse's refusal of a flag value: exit 2 and its message."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


def error_of(argv: list[str], capsys: pytest.CaptureFixture[str], code: int = 1) -> str:
    assert main(argv) == code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


@pytest.fixture
def studio(tmp_path: Path) -> Path:
    path = tmp_path / "studio.toml"
    path.write_text(STUDIO)
    return path


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if p.suffix in (".tmp", ".partial", ".new"))


# ----------------------------------------------------------------- 1. imu simulate --link
@needs_pty
def test_simulate_never_replaces_a_file_given_as_link(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import capture.imu.pty

    monkeypatch.setattr(capture.imu.pty, "play", lambda *a, **k: 0)  # no reader in a test
    take = tmp_path / "take.bvh"
    take.write_text("HIERARCHY\nmy own take\n")
    err = error_of(["imu", "simulate", "--motion", CLIP, "--link", str(take)], capsys)
    assert f"--link: {take} exists" in err
    assert take.read_text() == "HIERARCHY\nmy own take\n" and not take.is_symlink()
    folder = tmp_path / "folder"
    folder.mkdir()
    err = error_of(["imu", "simulate", "--motion", CLIP, "--link", str(folder)], capsys)
    assert f"{folder}: is a folder; give a file name" in err
    under_file = take / "x"
    err = error_of(["imu", "simulate", "--motion", CLIP, "--link", str(under_file)], capsys)
    assert f"{take} is not a folder" in err
    assert leftovers(tmp_path) == []


@needs_pty
def test_link_folders_are_made_and_only_a_stale_pty_link_is_replaced(tmp_path: Path) -> None:
    from capture.imu.pty import PtyDevice, PtyLinkError

    deep = tmp_path / "no" / "such" / "imu"
    beside = tmp_path / "no" / "such" / "imu.new"  # a user's file where a temp link could go
    with PtyDevice(deep) as device:
        assert deep.is_symlink() and os.path.exists(os.readlink(deep))
        beside.write_text("keep")
        device.unplug()
        device.replug()  # a new pty behind the same path
        assert os.path.exists(os.readlink(deep))
        # A second device may not take a link to a pty still open.
        other = tmp_path / "other"
        other.symlink_to(os.readlink(deep))
        with pytest.raises(PtyLinkError, match="still open"):
            PtyDevice(other)
        assert other.is_symlink()
    assert not deep.exists() and not deep.is_symlink()  # removed at the end
    assert beside.read_text() == "keep"
    stale = tmp_path / "stale"
    stale.symlink_to("/dev/pts/987654")  # what a killed run leaves
    with PtyDevice(stale):
        assert os.readlink(stale) != "/dev/pts/987654"
    assert not stale.is_symlink()
    assert leftovers(tmp_path) == ["imu.new"]  # only the user's own file


def test_simulate_help_says_what_link_and_repeat_do(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["imu", "simulate", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "dangling link to a pty" in out
    assert "play the take N times in a row" in out and "(default 1)" in out
    with pytest.raises(SystemExit):
        main(["imu", "monitor", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "print a readout (rate, frame counts, last sample) every this many seconds" in out
    assert "(default 1)" in out


# ------------------------------------------------------ 5./6. imu simulate / monitor flags
@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--rate", "0"),
        ("--rate", "-200"),
        ("--rate", "70000"),
        ("--speed", "0"),
        ("--speed", "-1"),
        ("--repeat", "0"),
        ("--repeat", "-1"),
        ("--seed", "-1"),
        ("--tpose", "-1"),
    ],
)
def test_simulate_refuses_bad_numbers(
    flag: str, value: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import capture.imu.pty

    monkeypatch.setattr(capture.imu.pty, "play", lambda *a, **k: 0)
    err = refused(["imu", "simulate", "--motion", CLIP, flag, value], capsys)
    assert f"argument {flag}:" in err and repr(value) in err


@pytest.mark.parametrize(
    ("flag", "value"),
    [("--rate", "-5"), ("--seconds", "-1"), ("--interval", "0"), ("--interval", "-1")],
)
def test_monitor_refuses_bad_numbers(
    flag: str, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    err = refused(["imu", "monitor", "loop://", "--seconds", "0.2", flag, value], capsys)
    assert f"argument {flag}:" in err


def test_imu_parts_refuse_bad_numbers_themselves() -> None:
    import numpy as np

    from capture.imu.driver import ImuDriver, ImuDriverError
    from capture.imu.pty import play
    from capture.imu.sim import draw_imu

    with pytest.raises(ImuDriverError, match="sample rate"):
        ImuDriver("loop://", rate_hz=-5)
    with pytest.raises(ValueError, match="sample rate"):
        draw_imu("left", np.random.default_rng(0), 0)
    with pytest.raises(ValueError, match="speed"):
        play(None, [(0.0, b"x")], speed=-1.0)  # type: ignore[arg-type]


# ------------------------------------------------------------------------- 7. dojo node
@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--server", "tcp://127.0.0.1:99999"),
        ("--server", "tcp://127.0.0.1:0"),
        ("--server", "tcp://127.0.0.1"),
        ("--duration", "-1"),
        ("--fps", "0"),
        ("--seconds", "0"),
        ("--seed", "-1"),
        ("--studio-seed", "-1"),
    ],
)
def test_node_refuses_bad_flags(flag: str, value: str, capsys: pytest.CaptureFixture[str]) -> None:
    server = ["--server", "tcp://127.0.0.1:5555", "--duration", "0.2"]
    argv = ["node", "--driver", "sim:0", *server, flag, value]
    err = refused(argv, capsys)
    assert f"argument {flag}:" in err


def test_node_replay_of_several_sensors_asks_for_id(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "two.mcap"
    with RecordingWriter(path, [SensorInfo(s, KINECT_V2_DEPTH) for s in ("a", "b")]):
        pass
    argv = ["node", "--driver", f"replay:{path}", "--server", "tcp://127.0.0.1:5555"]
    err = error_of(argv, capsys)
    assert "holds sensors ['a', 'b']; pick one with --id" in err and "--sensor" not in err


def test_a_node_says_when_its_server_cannot_be_found(capsys: pytest.CaptureFixture[str]) -> None:
    # ZeroMQ would retry an unknown host in silence for ever, and the node exit 0.
    server = "tcp://studio-pc.invalid:5555"  # .invalid never resolves (RFC 6761)
    argv = ["node", "--driver", "sim:0", "--id", "front", "--server", server, "--duration", "1"]
    err = error_of(argv, capsys)
    assert f"server {server!r}: cannot find host 'studio-pc.invalid'" in err


def test_a_node_that_never_joined_exits_with_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    # Nothing listens on this port: the node runs its time, then says it never got in.
    argv = ["node", "--driver", "sim:0", "--id", "front", "--duration", "0.5"]
    err = error_of([*argv, "--server", "tcp://127.0.0.1:9"], capsys)
    assert "node front never joined the studio at tcp://127.0.0.1:9 (no answer)" in err


# ---------------------------------------------------------------------- 4. studio keys
def test_keys_refuse_bad_ids_before_making_anything(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for nodes, message in (
        ("", "--nodes: expected comma-separated node ids"),
        ("a,,b", "--nodes: expected comma-separated node ids"),
        ("a,a", "given more than once: ['a']"),
        ("a b,c", "node id 'a b'"),
    ):
        out = tmp_path / "keys"
        err = error_of(["studio", "keys", "--out", str(out), "--nodes", nodes], capsys)
        assert message in err
        assert not out.exists()  # no empty key folder left behind


def test_keys_say_what_is_wrong_with_out(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine")
    err = error_of(["studio", "keys", "--out", str(a_file), "--layout", "four"], capsys)
    assert f"{a_file}: is a file; --out needs a folder" in err
    err = error_of(["studio", "keys", "--out", str(a_file / "k"), "--layout", "four"], capsys)
    assert "lies under" in err and str(a_file) in err
    assert a_file.read_text() == "mine"

    def read_only(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied")

    # A folder that refuses new files (root ignores modes, so the refusal is made where the
    # key files are created).
    monkeypatch.setattr(atomic.tempfile, "mkstemp", read_only)
    out = tmp_path / "ro"
    err = error_of(["studio", "keys", "--out", str(out), "--layout", "four"], capsys)
    assert f"{out}: cannot write the key files (Permission denied)" in err
    assert list(out.iterdir()) == []


# ----------------------------------------------------------------- 3. the studio file
def test_a_studio_file_that_is_not_text(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "garbage.toml"
    bad.write_bytes(b'name = "x"\n\xff\xfe\x00rest')
    with pytest.raises(StudioFileError, match=r"not UTF-8 text \(byte 11\)"):
        load_studio_file(bad)
    err = error_of(["studio", "serve", str(bad), "--seconds", "0"], capsys)
    assert f"{bad}: not UTF-8 text (byte 11)" in err
    out = tmp_path / "cal.toml"
    err = error_of(["calibrate", "--studio", str(bad), "--out", str(out)], capsys)
    assert "not UTF-8 text (byte 11)" in err and not out.exists()
    data = tmp_path / "data"
    err = error_of(
        ["train", "--student", "ana", "--studio", str(bad), "--data-dir", str(data)], capsys
    )
    assert "not UTF-8 text (byte 11)" in err
    with pytest.raises(StudioFileError, match="is a folder"):
        load_studio_file(tmp_path)


@pytest.mark.parametrize(
    ("text", "key", "table", "known"),
    [
        (STUDIO.replace("heartbeat_timeout_s", "heartbeat_timout_s"), "heartbeat_timout_s",
         "[server]", "heartbeat_timeout_s"),
        ('calibraton = "c.toml"\n' + STUDIO, "calibraton", "top level", "calibration"),
        (STUDIO + '[[node]]\nid = "front"\npubic_key = "x"\n', "pubic_key", "node 'front'",
         "public_key"),
        ('name = "two"\n[[sensor]]\nid = "a"\nposition_m = [0, 1, 2.5]\ntarget_m = [0, 0.9, 0]\n'
         "rol_deg = 3\n", "rol_deg", "[[sensor]] 1", "roll_deg"),
    ],
)  # fmt: skip
def test_unknown_keys_in_the_studio_file_are_refused(
    tmp_path: Path, text: str, key: str, table: str, known: str
) -> None:
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(StudioFileError) as exc:
        load_studio_file(path)
    message = str(exc.value)
    assert f"unknown key {key!r}" in message and table in message and known in message


# ------------------------------------------------------------------ 2./8. studio serve
def test_serve_refuses_one_file_for_both_recordings(
    tmp_path: Path, studio: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = tmp_path / "rec" / "plain.mcap"
    rec.parent.mkdir()
    rec.write_bytes(b"a recording of mine")
    same = tmp_path / "rec" / ".." / "rec" / "plain.mcap"
    argv = ["studio", "serve", str(studio), "--seconds", "0", "--overwrite"]
    err = error_of([*argv, "--record", str(rec), "--fused", str(same)], capsys)
    assert "--record and --fused are the same file" in err
    assert rec.read_bytes() == b"a recording of mine"
    err = error_of([*argv, "--record", str(rec.parent)], capsys)
    assert f"{rec.parent}: is a folder; give a file name" in err
    assert leftovers(tmp_path) == [] and rec.read_bytes() == b"a recording of mine"
    view = tmp_path / "view.rrd"
    view.write_bytes(b"a view of mine")
    err = error_of(
        ["studio", "serve", str(studio), "--seconds", "0", "--view-save", str(view)], capsys
    )
    assert f"{view} exists" in err and "--overwrite" in err  # the saved view is kept
    err = error_of([*argv, "--record", str(view), "--view-save", str(view)], capsys)
    assert "--record and --view-save are the same file" in err
    assert view.read_bytes() == b"a view of mine"


def test_serve_makes_folders_and_fails_when_no_node_came(
    tmp_path: Path, studio: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = tmp_path / "new" / "deep" / "r.mcap"
    err = error_of(["studio", "serve", str(studio), "--seconds", "0", "--record", str(rec)],
                   capsys, code=1)  # fmt: skip
    assert "no node ever connected" in err
    assert rec.is_file() and leftovers(tmp_path) == []


def test_serve_flags(studio: Path, capsys: pytest.CaptureFixture[str]) -> None:
    serve = ["studio", "serve", str(studio), "--seconds", "0"]
    assert "argument --seconds:" in refused([*serve, "--seconds", "-1"], capsys)
    assert "argument --wait-for-nodes:" in refused([*serve, "--wait-for-nodes", "-1"], capsys)
    err = refused([*serve, "--method", "best"], capsys)
    assert "invalid choice: 'best' (choose from 'single', 'mean', 'paper', 'robust')" in err
    with pytest.raises(SystemExit):
        main(["studio", "serve", "--help"])
    assert "{single,mean,paper,robust}" in capsys.readouterr().out
    err = error_of([*serve, "--backgrounds"], capsys)
    assert "--backgrounds records the nodes' empty-room frames: give --record" in err


# ------------------------------------------------------------------- 9. calibrate --studio
def test_calibrate_studio_flags_and_no_node(
    tmp_path: Path, studio: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cal.toml"
    base = ["calibrate", "--studio", str(studio), "--out", str(out)]
    base += ["--wait-for-nodes", "0.3", "--record-seconds", "0.5"]
    assert "argument --record-seconds:" in refused([*base, "--record-seconds", "-5"], capsys)
    assert "argument --wait-for-nodes:" in refused([*base, "--wait-for-nodes", "-1"], capsys)
    err = error_of(base, capsys)
    assert "no node connected within 0.3 s; start the nodes with 'dojo node" in err
    assert not out.exists() and not (tmp_path / "cal-wand.mcap").exists()
    taken = tmp_path / "taken"
    taken.mkdir()
    err = error_of([*base, "--save-recording", str(taken), "--force"], capsys)
    assert f"{taken}: is a folder; give a file name" in err


# ------------------------------------------------------------------------ 10. eval imu
@pytest.mark.parametrize("value", ["0", "-1"])
def test_eval_imu_limit_must_be_positive(
    value: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import trainer.evals.imu

    monkeypatch.setattr(trainer.evals.imu, "calibrated_studios", lambda *a: [])  # no real run
    err = refused(["eval", "imu", "--limit", value], capsys)
    assert "argument --limit:" in err and "1 or more" in err
