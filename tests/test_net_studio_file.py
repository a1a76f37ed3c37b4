"""The networked studio file: parsed once, round-tripped, and refused with a clear reason."""

from __future__ import annotations

from pathlib import Path

import pytest

from capture.net.keys import generate_studio_keys
from capture.net.studio_file import (
    StudioFileError,
    is_loopback,
    load_studio_file,
    parse_studio_file,
    studio_file_to_toml,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "network_example.toml"
KEY = "rq:rM>}U?@Lns47E1%kR.o@n%FcmmsL/@{H8]yf7"  # a valid Z85 text (40 characters)


def parse(text: str, base: Path) -> object:
    import tomllib

    return parse_studio_file(tomllib.loads(text), "studio.toml", base)


def test_bundled_example_loads_and_round_trips(tmp_path: Path) -> None:
    studio = load_studio_file(EXAMPLE)
    assert studio.layout.name == "eight" and len(studio.nodes) == 8
    assert studio.secure and all(n.public_key for n in studio.nodes)
    text = studio_file_to_toml(studio, EXAMPLE.parent)
    again = parse(text, EXAMPLE.parent)
    assert again == studio.__class__(**{**studio.__dict__, "path": None})


def test_defaults_inline_layout_and_round_trip(tmp_path: Path) -> None:
    studio = parse(
        'name = "two"\nreference_sensor = "a"\n'
        '[[sensor]]\nid = "a"\nposition_m = [0, 1, 2.5]\ntarget_m = [0, 0.9, 0]\n'
        '[[sensor]]\nid = "b"\nposition_m = [0, 1, -2.5]\ntarget_m = [0, 0.9, 0]\n',
        tmp_path,
    )
    assert studio.node_ids == ("a", "b")  # every sensor is a node
    assert studio.server.bind == "tcp://127.0.0.1:5555" and not studio.secure
    assert parse(studio_file_to_toml(studio, tmp_path), tmp_path) == studio


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('layout = "eight"\n[server]\nbind = "tcp://0.0.0.0:5555"\n', "loopback only"),
        ('layout = "eight"\n[server]\nbind = "tcp://10.1.2.3:5555"\n', "no keys"),
        ('layout = "eight"\n[server]\nbind = "tcp://127.0.0.1"\n', "needs a port"),
        ('layout = "eight"\n[[node]]\nid = "kitchen"\n', "not a sensor of layout 'eight'"),
        ('layout = "eight"\n[[node]]\nid = "front"\n[[node]]\nid = "front"\n', "unique"),
        ('layout = "eight"\n[[node]]\nid = "front"\npublic_key = "short"\n', "40 Z85"),
        (
            'layout = "eight"\n[server]\nsecret_key_file = "s"\nbind = "tcp://0.0.0.0:1"\n'
            f'[[node]]\nid = "front"\npublic_key = "{KEY}"\n[[node]]\nid = "back"\n',
            r"every node needs a public_key; missing for \['back'\]",
        ),
        ('layout = "nowhere"\n', "unknown layout"),
        ("[server]\n", "missing 'name'"),
    ],
)
def test_bad_files_are_refused_with_the_reason(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(StudioFileError, match=message):
        parse(text, tmp_path)


def test_keys_snippet_makes_a_secure_studio(tmp_path: Path) -> None:
    keys = generate_studio_keys(tmp_path / "keys", ["front", "back"])
    studio = parse('layout = "four"\n' + keys.studio_toml(), tmp_path)
    assert studio.secure and studio.server.bind == "tcp://0.0.0.0:5555"
    assert studio.node("back").public_key == keys.node_public["back"]
    assert studio.server.secret_key_file == tmp_path / "keys" / "server.key_secret"


def test_loopback_names() -> None:
    assert is_loopback("tcp://127.0.0.1:1") and is_loopback("tcp://[::1]:1")
    assert is_loopback("tcp://localhost:0")
    assert not is_loopback("tcp://0.0.0.0:1") and not is_loopback("tcp://studio-server:1")
