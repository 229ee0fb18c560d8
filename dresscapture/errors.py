"""The project's error hierarchy.

Every error the library raises on purpose derives from :class:`DresscaptureError`, so the CLI and
the app can catch one type and show its message. Messages say what went wrong *and* what to do
next; they are shown to operators as they are.

Errors that reject a bad argument also derive from :class:`ValueError`, so code that only knows
the standard library still catches them.
"""

from __future__ import annotations


class DresscaptureError(Exception):
    """Base of every error the project raises deliberately."""


class GeometryError(DresscaptureError, ValueError):
    """Keypoints or points that define no valid dressing frame (NaN, coincident, collinear)."""


class LearningError(DresscaptureError, ValueError):
    """Demonstrations or model parameters that cannot be learned from or used."""


class ModelFileError(DresscaptureError):
    """A policy or model file that is missing, corrupt, or of an unsupported format version."""


class SessionError(DresscaptureError):
    """A session file or session store that cannot be read or written."""


class BackendError(DresscaptureError):
    """A robot backend (the MuJoCo twin or the real arms) that failed or refused a command."""


class NotConnectedError(BackendError):
    """A backend used before ``connect()`` or after ``close()``."""


class SafetyError(DresscaptureError):
    """A motion refused or stopped by a safety check (limits, workspace, speed, guard band)."""
