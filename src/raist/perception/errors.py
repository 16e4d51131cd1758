"""Typed errors of the perception front end; the CLI turns each into a one-line message."""

from __future__ import annotations


class PerceptionError(Exception):
    """Base class: a user-facing problem with a video, a model or its weights."""


class VideoError(PerceptionError, ValueError):
    """A video file is missing, unreadable, empty or too short; the message says which and why."""


class WeightsNotFoundError(PerceptionError, FileNotFoundError):
    """Model weights are not available (not cached, not downloadable, or a wrong path)."""


class IntrinsicsError(PerceptionError, ValueError):
    """Camera intrinsics could not be read or are invalid."""
