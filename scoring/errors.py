"""The scoring package's one error root."""

from __future__ import annotations


class ScoringError(ValueError):
    """Two clips cannot be scored against each other (no body, no overlap, no scorer of
    that name)."""
