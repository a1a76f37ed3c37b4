"""The keys each screen offers, as shown in its help bar (plain data, no pygame).

``trainer.ui.window`` maps the physical keys to :class:`Command`; this module says what a
screen tells the student about them, so the help and the bindings are read from one table.
"""

from __future__ import annotations

from trainer.ui.snapshots import Command, PracticeSnapshot, Snapshot, screen_name

# Key label shown on screen for each command (the bindings are in window.KEY_BINDINGS).
KEY_LABELS: dict[Command, str] = {
    Command.PAUSE: "Space",
    Command.MIRROR: "M",
    Command.SLOW: "S",
    Command.RESTART: "R",
    Command.QUIT: "Q",
    Command.UP: "Up/Down",
    Command.DOWN: "Up/Down",
    Command.CONFIRM: "Enter",
    Command.MUTE: "N",
    Command.VIEW: "V",
}

_LIVE: tuple[tuple[Command, str], ...] = (
    (Command.PAUSE, "pause"),
    (Command.MIRROR, "mirror"),
    (Command.SLOW, "slow practice"),
    (Command.MUTE, "sound off"),
    (Command.VIEW, "side view"),
    (Command.RESTART, "restart"),
    (Command.QUIT, "quit"),
)

# Per screen: (command, what it does there), in the order shown.
SCREEN_KEYS: dict[str, tuple[tuple[Command, str], ...]] = {
    "menu": ((Command.UP, "choose"), (Command.CONFIRM, "start"), (Command.QUIT, "quit")),
    "calibration": (
        (Command.CONFIRM, "continue"),
        (Command.RESTART, "calibrate again"),
        (Command.QUIT, "quit"),
    ),
    "tpose": ((Command.RESTART, "measure again"), (Command.QUIT, "quit")),
    "countdown": _LIVE,
    "practice": _LIVE,
    "results": (
        (Command.CONFIRM, "continue"),
        (Command.RESTART, "practise again"),
        (Command.QUIT, "quit"),
    ),
    "progress": ((Command.CONFIRM, "back"), (Command.QUIT, "quit")),
}


def key_help(snapshot: Snapshot) -> tuple[tuple[str, str], ...]:
    """The ``(key, action)`` pairs the snapshot's screen shows in its help bar.

    On the practice screen the toggles say what pressing them would do now (resume,
    full speed, mirror off, sound on, front view), so the bar also tells the state.
    """
    out: list[tuple[str, str]] = []
    for command, action in SCREEN_KEYS[screen_name(snapshot)]:
        if isinstance(snapshot, PracticeSnapshot):
            if command is Command.PAUSE and snapshot.paused:
                action = "resume"
            elif command is Command.SLOW and snapshot.tempo < 1.0:
                action = "full speed"
            elif command is Command.MIRROR and snapshot.mirror:
                action = "mirror off"
            elif command is Command.MUTE and snapshot.muted:
                action = "sound on"
            elif command is Command.VIEW and snapshot.view == "side":
                action = "front view"
        out.append((KEY_LABELS[command], action))
    return tuple(out)


def help_line(snapshot: Snapshot) -> str:
    """The help bar as one line of text: ``"Space pause   M mirror   ..."``."""
    return "   ".join(f"{key} {action}" for key, action in key_help(snapshot))
