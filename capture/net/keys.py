"""CURVE keys for the studio network, and the server's gatekeeper (a ZAP handler).

``dojo studio keys`` makes one key pair for the server and one per node, as ZeroMQ
certificate files (``NAME.key`` public, ``NAME.key_secret`` secret, readable by the owner
only). The server holds its secret file and the public key of every node it accepts (in
the studio file); each node holds its own secret file and the server's public key. A peer
whose public key is not in the studio file is refused during the CURVE handshake, before
any of its messages reach the server, and the refusal is reported.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import tomli_w
import zmq
import zmq.auth
from zmq.utils import z85

from capture.atomic import write_text_atomically
from capture.errors import CaptureError

SERVER_KEY_NAME = "server"
PUBLIC_SUFFIX = ".key"
SECRET_SUFFIX = ".key_secret"
Z85_KEY_LENGTH = 40  # a 32-byte CURVE key in Z85 text
ZAP_ENDPOINT = "inproc://zeromq.zap.01"  # fixed by the ZAP specification (RFC 27)
ZAP_DOMAIN = b"dojo"
_NODE_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class KeyFileError(CaptureError, ValueError):
    """A key file or key text that cannot be used; the message names it."""


def check_node_id(node_id: str) -> str:
    """Node ids name files and appear in logs: letters, digits, ``_ . -``, at most 64."""
    if not _NODE_ID.match(node_id) or node_id == SERVER_KEY_NAME:
        raise KeyFileError(
            f"node id {node_id!r} must be 1-64 letters, digits, '_', '.' or '-' (starting with "
            f"a letter or digit) and not {SERVER_KEY_NAME!r}"
        )
    return node_id


def curve_available() -> bool:
    return bool(zmq.has("curve"))


def check_z85_key(text: str, where: str) -> bytes:
    """A Z85 key as the 40 ASCII bytes ZeroMQ takes."""
    raw = text.strip().encode("ascii", errors="replace")
    if len(raw) != Z85_KEY_LENGTH:
        raise KeyFileError(
            f"{where}: a CURVE key is {Z85_KEY_LENGTH} Z85 characters, got {len(raw)}"
        )
    try:
        decoded = z85.decode(raw)
    except (ValueError, KeyError, IndexError) as exc:
        raise KeyFileError(f"{where}: not a Z85 key ({exc})") from exc
    if len(decoded) != 32:
        raise KeyFileError(f"{where}: not a 32-byte CURVE key")
    return raw


def load_public_key(text_or_path: str | Path) -> bytes:
    """A public key from Z85 text or from a certificate file (public or secret)."""
    text = str(text_or_path)
    path = Path(text)
    if len(text.strip()) == Z85_KEY_LENGTH and not path.exists():
        return check_z85_key(text, "public key")
    try:
        public, _secret = zmq.auth.load_certificate(path)
    except (OSError, ValueError) as exc:
        raise KeyFileError(f"{path}: cannot read a CURVE key file ({exc})") from exc
    if not public:
        raise KeyFileError(f"{path}: holds no public key")
    return check_z85_key(public.decode("ascii"), str(path))


def load_secret_pair(path: str | Path) -> tuple[bytes, bytes]:
    """``(public, secret)`` from a ``.key_secret`` certificate file."""
    p = Path(path)
    try:
        public, secret = zmq.auth.load_certificate(p)
    except (OSError, ValueError) as exc:
        raise KeyFileError(f"{p}: cannot read a CURVE key file ({exc})") from exc
    if not secret:
        raise KeyFileError(f"{p}: holds no secret key; pass the {SECRET_SUFFIX} file")
    return check_z85_key(public.decode("ascii"), str(p)), check_z85_key(
        secret.decode("ascii"), str(p)
    )


@dataclass(frozen=True)
class StudioKeys:
    """What ``dojo studio keys`` wrote: the folder and each party's public key."""

    folder: Path
    server_public: str
    node_public: Mapping[str, str]

    def studio_toml(self) -> str:
        """The ``[server]`` and ``[[node]]`` lines to put in a studio file."""
        secret = (self.folder / (SERVER_KEY_NAME + SECRET_SUFFIX)).as_posix()
        server = {"bind": "tcp://0.0.0.0:5555", "secret_key_file": secret}
        nodes = [{"id": node_id, "public_key": key} for node_id, key in self.node_public.items()]
        return tomli_w.dumps({"server": server, "node": nodes})


def _public_text(path: Path) -> str:
    return load_public_key(path).decode("ascii")


def generate_studio_keys(
    folder: str | Path, node_ids: Iterable[str], overwrite: bool = False
) -> StudioKeys:
    """Key pairs for the server (kept if present) and each node, in ``folder``.

    An existing node key is never replaced without ``overwrite`` (the node's PC holds a copy).
    """
    if not curve_available():
        raise KeyFileError("this ZeroMQ build has no CURVE security; install pyzmq from its wheels")
    out = Path(folder)
    # Everything is checked before anything is made: a refused run leaves no folder behind.
    ids = [check_node_id(n) for n in node_ids]
    if not ids:
        raise KeyFileError("no node ids: give at least one node")
    if len(set(ids)) != len(ids):
        dupes = sorted({n for n in ids if ids.count(n) > 1})
        raise KeyFileError(f"node ids must be unique; given more than once: {dupes}")
    _check_folder(out)
    existing = [n for n in ids if (out / (n + SECRET_SUFFIX)).exists()]
    if existing and not overwrite:
        raise FileExistsError(
            f"{out}: keys for {existing} exist; pass --force to replace them (and copy the new "
            "secret files to those nodes)"
        )
    names = ([] if (out / (SERVER_KEY_NAME + SECRET_SUFFIX)).exists() else [SERVER_KEY_NAME]) + ids
    try:
        # A folder made here is the owner's only (0700); the secret files are 0600 from
        # their first byte either way (see _write_key_pair).
        out.mkdir(parents=True, exist_ok=True, mode=0o700)
        for name in names:
            _write_key_pair(out, name)
    except OSError as exc:
        raise KeyFileError(f"{out}: cannot write the key files ({exc.strerror or exc})") from exc
    return StudioKeys(
        out,
        _public_text(out / (SERVER_KEY_NAME + PUBLIC_SUFFIX)),
        {n: _public_text(out / (n + PUBLIC_SUFFIX)) for n in ids},
    )


def _certificate_text(kind: str, public: bytes, secret: bytes | None) -> str:
    """A ZeroMQ certificate file's text (what ``zmq.auth.load_certificate`` reads)."""
    lines = [
        f"#   ZeroMQ CURVE {kind} Certificate (dojo studio keys)",
        "",
        "metadata",
        "curve",
        f'    public-key = "{public.decode("ascii")}"',
    ]
    if secret is not None:
        lines.append(f'    secret-key = "{secret.decode("ascii")}"')
    return "\n".join(lines) + "\n"


def _write_key_pair(folder: Path, name: str) -> None:
    """``NAME.key`` (public, 0644) and ``NAME.key_secret`` (0600) in ``folder``.

    Each is written to a fresh temporary file, which the operating system creates 0600,
    then renamed into place: the secret key is never in a file another user can read, not
    even for an instant, whatever the umask (a key made 0644 and then changed to 0600 can
    be read in between).
    """
    public, secret = zmq.curve_keypair()
    public_file = folder / (name + PUBLIC_SUFFIX)
    write_text_atomically(public_file, _certificate_text("Public", public, None))
    os.chmod(public_file, 0o644)  # the public key is meant to be copied and read
    write_text_atomically(
        folder / (name + SECRET_SUFFIX), _certificate_text("**Secret**", public, secret)
    )


def _check_folder(out: Path) -> Path:
    """``out`` is a folder, or can become one (no file in the way)."""
    for place in (out, *out.parents):
        if place.is_dir():
            break
        if place.exists():
            what = "is a file" if place == out else f"lies under {place}, a file"
            raise KeyFileError(f"{out}: {what}; --out needs a folder for the key files")
    return out


class ZapHandler:
    """Answers the CURVE handshakes of one server: known public keys in, others out.

    It serves ZAP requests on ``context``'s inproc ZAP endpoint; the server polls
    :attr:`socket` in its own loop and calls :meth:`handle` when it is readable. An accepted
    peer's messages carry the node id as their ZAP user id, so the server can check that a
    node speaks only under its own name.
    """

    def __init__(
        self,
        context: zmq.Context[zmq.Socket[bytes]],
        accepted: Mapping[bytes, str],
        on_refused: Callable[[str, str], None],
    ) -> None:
        self.accepted = {z85.decode(k): node for k, node in accepted.items()}
        self.on_refused = on_refused
        self.socket: zmq.Socket[bytes] = context.socket(zmq.REP)
        self.socket.linger = 0
        self.socket.bind(ZAP_ENDPOINT)

    def handle(self) -> None:
        request = self.socket.recv_multipart()
        if len(request) < 6:
            self.socket.send_multipart([b"1.0", b"", b"500", b"bad request", b"", b""])
            return  # not a ZAP request; a REP socket must still answer it
        version, request_id, _domain, address, _identity, mechanism = request[:6]
        credentials = request[6:]
        user = ""
        if mechanism == b"CURVE" and credentials:
            user = self.accepted.get(credentials[0], "")
        if user:
            reply = [version, request_id, b"200", b"OK", user.encode(), b""]
        else:
            key = z85.encode(credentials[0]).decode() if credentials else "(none)"
            self.on_refused(address.decode(errors="replace"), key)
            reply = [version, request_id, b"400", b"unknown node key", b"", b""]
        self.socket.send_multipart(reply)

    def close(self) -> None:
        self.socket.close(linger=0)
