"""Where the project's data files live (the twin's MJCF in the repository's ``resources/``).

``resources/`` sits beside the ``dresscapture`` package in a source checkout (the project is
installed editable by ``scripts/setup``). ``DRESSCAPTURE_RESOURCES`` points elsewhere when the
files were copied, e.g. into a packaged app.
"""

from __future__ import annotations

import os
from pathlib import Path

from dresscapture.errors import DresscaptureError


class ResourceError(DresscaptureError):
    """A data file the project ships (an MJCF model) that cannot be found."""


def resource_dir() -> Path:
    """The directory holding the project's resources."""
    override = os.environ.get("DRESSCAPTURE_RESOURCES")
    if override:
        return Path(override)
    return Path(__file__).resolve().parent.parent / "resources"


def resource_path(name: str) -> Path:
    """Path of the resource ``name`` (e.g. ``"fr3.xml"``); :class:`ResourceError` if absent."""
    path = resource_dir() / name
    if not path.is_file():
        raise ResourceError(
            f"resource {name!r} not found at {path}; run from a dresscapture source checkout "
            "(scripts/setup installs it editable) or set DRESSCAPTURE_RESOURCES to the directory "
            "that holds fr3.xml"
        )
    return path
