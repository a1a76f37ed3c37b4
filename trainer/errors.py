"""The trainer's error root, and the one place where the command line turns any package's
error into a one-line message rather than a traceback."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Final

from capture.errors import CaptureError
from content.errors import ContentError
from expert_db.errors import ExpertDbError
from scoring.errors import ScoringError
from trainer.extras import missing_extra_message


class TrainerError(Exception):
    """The root of the trainer's own errors (sessions, the progress store, session files)."""


class UserError(TrainerError):
    """Something the user can fix: a bad file, a bad flag, a missing input."""


# What the command line reports as one ``dojo: error:`` line: each package's error root.
ERROR_ROOTS: Final = (TrainerError, CaptureError, ExpertDbError, ContentError, ScoringError)


# Exit statuses, as Unix tools use them: 2 is argparse's for a command line it cannot parse
# (an unknown flag, a bad value); a command that ran and failed (a file that is not what
# it should be, a routine that is not there, a sensor that never answered) exits 1.
EXIT_FAILED: Final = 1
EXIT_USAGE: Final = 2


def call_command(args: argparse.Namespace) -> int:
    """Run the parsed command; what the user can fix becomes one ``dojo: error:`` line
    and ``EXIT_FAILED``."""
    try:
        code: int = args.func(args)
    except ERROR_ROOTS as exc:
        print(f"dojo: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except ModuleNotFoundError as exc:
        message = missing_extra_message(exc)
        if message is None:
            raise
        print(f"dojo: error: {message}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("dojo: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (``dojo score ... | head``): not an error of ours. Point
        # stdout at /dev/null so the interpreter's final flush does not fail again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell tool reports
    return code
