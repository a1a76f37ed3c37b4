"""Errors the command line reports as a message rather than a traceback."""

from __future__ import annotations

import argparse
import os
import sys

from trainer.extras import missing_extra_message


class UserError(Exception):
    """Something the user can fix: a bad file, a bad flag, a missing input."""


def call_command(args: argparse.Namespace) -> int:
    """Run the parsed command; what the user can fix becomes one ``dojo: error:`` line."""
    try:
        code: int = args.func(args)
    except UserError as exc:
        print(f"dojo: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        message = missing_extra_message(exc)
        if message is None:
            raise
        print(f"dojo: error: {message}", file=sys.stderr)
        return 2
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
