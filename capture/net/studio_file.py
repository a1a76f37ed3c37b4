"""The networked studio file: a studio layout plus the server and its nodes (TOML).

A studio file names its layout (a bundled name, or a path relative to the file) or holds
the layout's ``[[sensor]]`` tables itself, and adds::

    calibration = "calibration.toml"        # optional, relative to this file

    [server]
    bind = "tcp://0.0.0.0:5555"             # where the server listens
    secret_key_file = "keys/server.key_secret"   # CURVE on; without it: loopback only
    heartbeat_timeout_s = 1.0

    [[node]]                                 # one per sensor PC; ids are layout sensor ids
    id = "front"
    public_key = "..."                       # Z85, from dojo studio keys
    host = "10.0.0.11"                       # optional, for the operator

Without ``[[node]]`` tables every sensor of the layout is a node. With a secret key every
node needs a public key; without one the server binds loopback addresses only.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import tomli_w

from capture.errors import CaptureError
from capture.layout import LayoutError, StudioLayout, layout_data, load_layout, parse_layout
from capture.net.keys import KeyFileError, check_node_id, check_z85_key
from capture.toml_file import TomlFileError, read_toml_file, unknown_key_message

DEFAULT_PORT = 5555
DEFAULT_BIND = f"tcp://127.0.0.1:{DEFAULT_PORT}"
DEFAULT_HEARTBEAT_TIMEOUT_S = 1.0
LOOPBACK_NAMES = ("localhost",)


class StudioFileError(CaptureError, ValueError):
    """A studio file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class ServerConfig:
    bind: str = DEFAULT_BIND
    secret_key_file: Path | None = None
    heartbeat_timeout_s: float = DEFAULT_HEARTBEAT_TIMEOUT_S


@dataclass(frozen=True)
class NodeEntry:
    node_id: str
    public_key: str | None = None  # Z85
    host: str | None = None


@dataclass(frozen=True)
class StudioFile:
    name: str
    layout: StudioLayout
    server: ServerConfig
    nodes: tuple[NodeEntry, ...]
    layout_ref: str | None = None  # as written in the file; None: the layout is inline
    calibration: Path | None = None
    description: str = ""
    path: Path | None = None

    @property
    def node_ids(self) -> tuple[str, ...]:
        return tuple(n.node_id for n in self.nodes)

    @property
    def secure(self) -> bool:
        return self.server.secret_key_file is not None

    def node(self, node_id: str) -> NodeEntry:
        for n in self.nodes:
            if n.node_id == node_id:
                return n
        raise KeyError(f"no node {node_id!r} in the studio; it has {list(self.node_ids)}")


def endpoint_host(endpoint: str) -> str:
    """The host part of ``tcp://HOST:PORT`` (``[v6]`` brackets removed)."""
    parts = urlsplit(endpoint)
    if parts.scheme != "tcp" or parts.hostname is None:
        raise StudioFileError(f"expected an endpoint like tcp://HOST:PORT, got {endpoint!r}")
    return parts.hostname


def is_loopback(endpoint: str) -> bool:
    host = endpoint_host(endpoint)
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_bind(bind: str, secure: bool, where: str) -> str:
    """Without keys the server may only listen where no other machine can reach it."""
    try:
        loopback = is_loopback(bind)
        port = urlsplit(bind).port
    except ValueError as exc:
        raise StudioFileError(f"{where}: bad endpoint {bind!r} ({exc})") from exc
    if port is None and not bind.endswith(":*"):
        raise StudioFileError(f"{where}: endpoint {bind!r} needs a port (tcp://HOST:PORT)")
    if not secure and not loopback:
        raise StudioFileError(
            f"{where}: bind = {bind!r} but the server has no keys; without keys it listens "
            "on loopback only (tcp://127.0.0.1:PORT). Make keys with 'dojo studio keys' and "
            "set [server] secret_key_file to listen on the studio network"
        )
    return bind


# The keys each table may hold; any other is refused (a misspelt key would be ignored).
STUDIO_KEYS = ("name", "layout", "description", "calibration", "server", "node")
INLINE_LAYOUT_KEYS = ("reference_sensor", "nominal_fps", "sensor")
SERVER_KEYS = ("bind", "secret_key_file", "heartbeat_timeout_s")
NODE_KEYS = ("id", "public_key", "host")
SENSOR_KEYS = ("id", "position_m", "target_m", "roll_deg")


def _check_keys(raw: dict[str, object], known: tuple[str, ...], where: str) -> dict[str, object]:
    message = unknown_key_message(raw, known, where)
    if message:
        raise StudioFileError(message)
    return raw


def _str(raw: dict[str, object], key: str, where: str) -> str | None:
    value = raw.get(key)
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise StudioFileError(f"{where}: {key!r} must be a non-empty string, got {value!r}")
    return value


def parse_studio_file(data: dict[str, object], source: str, base: Path) -> StudioFile:
    """A studio from parsed TOML; relative paths are taken from ``base`` (the file's folder)."""
    layout_ref = _str(data, "layout", source)
    if layout_ref is not None and "sensor" in data:
        raise StudioFileError(f"{source}: give either 'layout' or [[sensor]] tables, not both")
    inline = layout_ref is None
    _check_keys(data, STUDIO_KEYS + (INLINE_LAYOUT_KEYS if inline else ()), f"{source}: top level")
    raw_sensors = data.get("sensor")
    if inline and isinstance(raw_sensors, list):
        for i, raw in enumerate(raw_sensors):
            if isinstance(raw, dict):
                _check_keys(raw, SENSOR_KEYS, f"{source}: [[sensor]] {i + 1}")
    try:
        if layout_ref is not None:
            is_path = layout_ref.endswith(".toml") or "/" in layout_ref
            layout = load_layout(base / layout_ref if is_path else layout_ref)
        else:
            if "name" not in data:
                raise StudioFileError(f"{source}: missing 'name' (or a 'layout' to take it from)")
            layout = parse_layout(data, source)
    except LayoutError as exc:
        raise StudioFileError(f"{source}: layout: {exc}") from exc
    name = _str(data, "name", source) or layout.name

    raw_server = data.get("server", {})
    if not isinstance(raw_server, dict):
        raise StudioFileError(f"{source}: [server] must be a table")
    where = f"{source}: [server]"
    _check_keys(raw_server, SERVER_KEYS, where)
    secret = _str(raw_server, "secret_key_file", where)
    timeout = raw_server.get("heartbeat_timeout_s", DEFAULT_HEARTBEAT_TIMEOUT_S)
    if not isinstance(timeout, int | float) or isinstance(timeout, bool) or not timeout > 0:
        raise StudioFileError(f"{where}: 'heartbeat_timeout_s' must be a positive number")
    bind = _str(raw_server, "bind", where) or DEFAULT_BIND
    server = ServerConfig(
        check_bind(bind, secret is not None, where),
        None if secret is None else base / secret,
        float(timeout),
    )

    raw_nodes = data.get("node")
    if raw_nodes is None:
        nodes = tuple(NodeEntry(check_node_id(s)) for s in layout.sensor_ids)
    else:
        if not isinstance(raw_nodes, list) or not raw_nodes:
            raise StudioFileError(f"{source}: 'node' must be [[node]] tables")
        entries = []
        for i, raw in enumerate(raw_nodes):
            where = f"{source}: node[{i}]"
            if not isinstance(raw, dict) or not isinstance(raw.get("id"), str):
                raise StudioFileError(f"{where}: expected a table with an 'id'")
            node_id = raw["id"]
            where = f"{source}: node {node_id!r}"
            _check_keys(raw, NODE_KEYS, f"{where} ([[node]] {i + 1})")
            try:
                check_node_id(node_id)
                key = _str(raw, "public_key", where)
                entries.append(
                    NodeEntry(
                        node_id,
                        None if key is None else check_z85_key(key, where).decode(),
                        _str(raw, "host", where),
                    )
                )
            except KeyFileError as exc:
                raise StudioFileError(str(exc)) from exc
            if node_id not in layout.sensor_ids:
                raise StudioFileError(
                    f"{where}: not a sensor of layout {layout.name!r} ({list(layout.sensor_ids)})"
                )
        nodes = tuple(entries)
    ids = [n.node_id for n in nodes]
    if len(set(ids)) != len(ids):
        raise StudioFileError(f"{source}: node ids must be unique, got {ids}")
    if server.secret_key_file is not None:
        keyless = [n.node_id for n in nodes if n.public_key is None]
        if keyless:
            raise StudioFileError(
                f"{source}: the server has keys, so every node needs a public_key; missing for "
                f"{keyless} (make them with 'dojo studio keys')"
            )
    calibration = _str(data, "calibration", source)
    return StudioFile(
        name=name,
        layout=layout,
        server=server,
        nodes=nodes,
        layout_ref=layout_ref,
        calibration=None if calibration is None else base / calibration,
        description=str(data.get("description", layout.description)),
        path=None,
    )


def load_studio_file(path: str | Path) -> StudioFile:
    p = Path(path)
    try:
        data = read_toml_file(p, "studio file")
    except TomlFileError as exc:
        raise StudioFileError(str(exc)) from exc
    studio = parse_studio_file(data, str(p), p.resolve().parent)
    return StudioFile(**{**studio.__dict__, "path": p})


def _rel(path: Path, base: Path) -> str:
    try:
        return path.relative_to(base).as_posix()
    except ValueError:
        return path.as_posix()


def studio_file_to_toml(studio: StudioFile, base: Path) -> str:
    """The TOML text of a studio (round-trips through :func:`parse_studio_file` at ``base``)."""
    data: dict[str, Any] = {}
    if studio.layout_ref is not None:
        data |= {"name": studio.name, "layout": studio.layout_ref}
        if studio.description != studio.layout.description:
            data["description"] = studio.description
    else:
        data |= layout_data(studio.layout)  # the layout's own keys and its sensor tables
    if studio.calibration is not None:
        data["calibration"] = _rel(studio.calibration, base)
    server: dict[str, Any] = {"bind": studio.server.bind}
    if studio.server.secret_key_file is not None:
        server["secret_key_file"] = _rel(studio.server.secret_key_file, base)
    server["heartbeat_timeout_s"] = float(studio.server.heartbeat_timeout_s)
    data["server"] = server
    nodes = []
    for n in studio.nodes:
        node: dict[str, Any] = {"id": n.node_id}
        if n.public_key is not None:
            node["public_key"] = n.public_key
        if n.host is not None:
            node["host"] = n.host
        nodes.append(node)
    if nodes:
        data["node"] = nodes
    return tomli_w.dumps(data)
