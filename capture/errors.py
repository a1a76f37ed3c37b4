"""The capture package's one error root, and the errors shared by several of its stages.

Every error capture raises at its boundary derives from :class:`CaptureError`, so a caller
catches one type. Each also keeps the builtin base it always had (``ValueError``,
``RuntimeError``), so code that caught those still does.
"""

from __future__ import annotations


class CaptureError(Exception):
    """A capture stage cannot go on; the message names the file, sensor or field, and what
    was expected."""


class CalibrationError(CaptureError, ValueError):
    """The calibration cannot be solved from what the sensors saw; the message names the
    sensor, what was expected and what to do."""
