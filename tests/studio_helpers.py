"""Test helpers for the simulated studio."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from capture.calibration.file import Calibration, SensorCalibration
from capture.sim.studio import SimulatedStudio
from trainer.session.service import SimulatedStudioOptions, TrainRequest


def true_pose_calibration(sim: SimulatedStudio) -> Calibration:
    """The studio calibrated perfectly: every sensor's true pose and clock offset (for tests
    of what comes after calibration)."""
    ref = sim.layout.reference_sensor
    ref_latency = sim.runs[ref].clock.latency_s
    return Calibration(
        ref,
        "2026-01-01T00:00:00Z",
        "test",
        tuple(
            SensorCalibration(
                sid,
                sim.true_world_from_sensor[sid],
                0.0,
                0,
                (r.clock.latency_s - ref_latency) * 1e3,
            )
            for sid, r in sim.runs.items()
        ),
    )


def simulated_session(
    data_dir: Path, calibration: Path, routine_toml: str, routine_id: str, **kw: Any
) -> Any:
    """One fast, headless session of a routine given as TOML, in the four-sensor studio
    calibrated by ``calibration``, stored in ``data_dir``: ``train_once``'s result."""
    from trainer.session.service import train_once

    routines = data_dir / "content" / "routines"
    routines.mkdir(parents=True, exist_ok=True)
    (routines / f"{routine_id}.toml").write_text(routine_toml)
    return train_once(
        TrainRequest("Kim", routine_id, data_dir, calibration_file=calibration),
        SimulatedStudioOptions("four"),
        log=lambda _text: None,
        **kw,
    )


def session_with_node_processes(
    request: TrainRequest, node_arguments: dict[str, list[str]], window: Any
) -> Any:
    """A networked session (``train_networked_once``) on loopback whose nodes are real
    ``dojo node`` processes, one per sensor id with its own arguments (``--server`` and
    ``--id`` added), started once the server listens and stopped after: its result."""
    import subprocess
    import sys

    from capture.layout import load_layout
    from capture.net.studio_file import NodeEntry, ServerConfig, StudioFile
    from trainer.session.service import train_networked_once

    layout = load_layout("four")
    assert set(node_arguments) == set(layout.sensor_ids)
    studio = StudioFile(
        "four",
        layout,
        ServerConfig("tcp://127.0.0.1:0"),
        tuple(NodeEntry(s) for s in layout.sensor_ids),
    )
    root = Path(__file__).resolve().parents[1]
    procs: list[subprocess.Popen[bytes]] = []

    def start_nodes(endpoint: str) -> None:
        for sid, arguments in node_arguments.items():
            command = [sys.executable, "-m", "trainer.commands.node", "node", *arguments]
            procs.append(
                subprocess.Popen(
                    [*command, "--server", endpoint, "--id", sid],
                    cwd=root,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )

    try:
        return train_networked_once(
            request,
            studio,
            window=window,
            on_listening=start_nodes,
            wait_for_nodes_s=15.0,
            log=lambda _t: None,
        )
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=10)
