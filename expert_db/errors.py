"""The expert library's error root, and the exceptions raised when a clip file cannot be read.

Every message starts with the file (and the line where one applies), then says what was
found and what was expected, so it can be shown to an instructor as it is.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path


class ExpertDbError(Exception):
    """The root of every error the expert library raises at its boundary (reading, storing,
    exporting clips)."""


class ClipReadError(ExpertDbError, ValueError):
    """A clip file could not be read into a :class:`capture.clip.MotionClip`."""

    def __init__(self, path: str | Path, message: str, *, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.detail = message
        where = self.path if line is None else f"{self.path}, line {line}"
        super().__init__(f"{where}: {message}")


class UnknownFormatError(ClipReadError):
    """The file is of no format the readers know."""


class MalformedFileError(ClipReadError):
    """The file's structure is broken: a missing keyword, a bad token, a truncated file."""


class ChannelCountError(MalformedFileError):
    """A frame line holds the wrong number of values."""

    def __init__(self, path: str | Path, *, line: int, expected: int, found: int) -> None:
        self.expected = expected
        self.found = found
        super().__init__(
            path,
            f"expected {expected} values on this frame line, found {found}",
            line=line,
        )


class NonFiniteValueError(MalformedFileError):
    """A value is NaN or infinite where a number is required."""

    def __init__(self, path: str | Path, *, line: int, where: str, value: str) -> None:
        self.where = where
        super().__init__(path, f"non-finite value {value!r} in {where}", line=line)


class UnknownSkeletonError(ClipReadError):
    """The skeleton's joint names match no known naming scheme and no map was given."""

    def __init__(
        self,
        path: str | Path,
        *,
        missing_kinect_joints: Iterable[str],
        unmapped_file_joints: Iterable[str],
        known_namings: Iterable[str],
        reason: str = "the skeleton's joint names match no known naming scheme",
    ) -> None:
        self.missing_kinect_joints = tuple(missing_kinect_joints)
        self.unmapped_file_joints = tuple(unmapped_file_joints)
        src = self.unmapped_file_joints[0] if self.unmapped_file_joints else "<file joint>"
        dst = self.missing_kinect_joints[0] if self.missing_kinect_joints else "<Kinect joint>"
        example = f"{src!r}: {dst!r}, ..."
        message = (
            f"{reason} (known: {', '.join(known_namings)}). "
            f"Kinect joints with no source: {', '.join(self.missing_kinect_joints) or 'none'}. "
            f"File joints not mapped: {', '.join(self.unmapped_file_joints) or 'none'}. "
            "Pass joint_map, a dict from file joint names to Kinect v2 joint names, "
            f"e.g. joint_map={{{example}}}; an End Site is named '<parent joint>/End'."
        )
        super().__init__(path, message)


class LibraryWarning(UserWarning):
    """The clip library found something it leaves alone but the user should know of."""


class ClipReadWarning(UserWarning):
    """A clip was read, but something in it needs attention (e.g. no body in any frame)."""
