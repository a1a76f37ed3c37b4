"""dojo studio keys: CURVE key pairs on disk, secret files private, never silently replaced."""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path

import pytest

from capture.net.keys import (
    KeyFileError,
    check_node_id,
    generate_studio_keys,
    load_public_key,
    load_secret_pair,
)
from trainer.cli import main


def test_generate_load_and_refuse_to_replace(tmp_path: Path) -> None:
    keys = generate_studio_keys(tmp_path, ["front", "left"])
    public, secret = load_secret_pair(tmp_path / "front.key_secret")
    assert public.decode() == keys.node_public["front"] and len(secret) == 40
    assert load_public_key(tmp_path / "front.key") == public
    assert load_public_key(keys.server_public) == keys.server_public.encode()
    assert stat.S_IMODE((tmp_path / "left.key_secret").stat().st_mode) == 0o600
    assert keys.node_public["front"] != keys.node_public["left"]
    with pytest.raises(FileExistsError, match=r"keys for \['front'\] exist"):
        generate_studio_keys(tmp_path, ["front"])
    server_before = keys.server_public
    again = generate_studio_keys(tmp_path, ["front", "back"], overwrite=True)
    assert again.server_public == server_before  # the server's pair is kept
    assert again.node_public["front"] != keys.node_public["front"]


def test_secret_keys_are_owner_only_from_the_first_byte(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # With a wide-open umask and chmod doing nothing, a key written with the umask's mode
    # and narrowed afterwards would stay readable by everyone: these must not be.
    old = os.umask(0)
    try:
        with monkeypatch.context() as m:
            m.setattr(os, "chmod", lambda *a, **k: None)
            generate_studio_keys(tmp_path / "keys", ["front"])
    finally:
        os.umask(old)
    folder = tmp_path / "keys"
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    for name in ("server.key_secret", "front.key_secret"):
        assert stat.S_IMODE((folder / name).stat().st_mode) == 0o600, name
    assert sorted(p.name for p in folder.iterdir()) == [
        "front.key",
        "front.key_secret",
        "server.key",
        "server.key_secret",
    ]
    assert load_secret_pair(folder / "front.key_secret")[0] == load_public_key(folder / "front.key")


def test_bad_ids_and_files() -> None:
    for bad in ("", "server", "a/b", "-x", "x" * 65):
        with pytest.raises(KeyFileError):
            check_node_id(bad)
    with pytest.raises(KeyFileError, match="cannot read"):
        load_secret_pair("/nonexistent/x.key_secret")


def test_cli_prints_the_studio_lines(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["studio", "keys", "--out", str(tmp_path), "--layout", "four"]) == 0
    out = capsys.readouterr().out
    # What it prints for the studio file is TOML a studio file takes as it is.
    studio = tomllib.loads(out.partition("# for the studio file:\n")[2])
    assert len(studio["node"]) == 4 and studio["server"]["secret_key_file"].endswith("secret")
    assert all(set(n) == {"id", "public_key"} for n in studio["node"])
    assert main(["studio", "keys", "--out", str(tmp_path), "--nodes", "front"]) == 1
    assert "exist" in capsys.readouterr().err


def test_serve_refuses_a_studio_it_cannot_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    open_net = tmp_path / "open.toml"
    open_net.write_text('layout = "four"\n[server]\nbind = "tcp://0.0.0.0:5555"\n')
    assert main(["studio", "serve", str(open_net), "--seconds", "0"]) == 1
    assert "loopback only" in capsys.readouterr().err
    no_key = tmp_path / "nokey.toml"
    key = "rq:rM>}U?@Lns47E1%kR.o@n%FcmmsL/@{H8]yf7"
    no_key.write_text(
        'layout = "four"\n[server]\nsecret_key_file = "missing.key_secret"\n'
        f'[[node]]\nid = "front"\npublic_key = "{key}"\n'
    )
    assert main(["studio", "serve", str(no_key), "--seconds", "0"]) == 1
    assert "missing.key_secret" in capsys.readouterr().err
