"""Names of the session file's metadata records, the backend record, and the clock mapping."""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from dresscapture import __version__
from dresscapture.robots.base import BackendInfo
from dresscapture.session import schemas

#: Metadata record names (the file format).
META_SESSION = "dresscapture.session"
META_TRIAL = "dresscapture.trial"
META_BACKEND = "dresscapture.backend"
META_KEYPOINTS = "dresscapture.keypoints"
META_RECORDING = "dresscapture.recording"
META_RECOVERY = "dresscapture.recovery"


@dataclass(frozen=True)
class ClockOrigin:
    """Maps the backend clock to MCAP log times (nanoseconds since the Unix epoch)."""

    backend_time: float
    unix_ns: int

    def log_time(self, backend_time: float) -> int:
        return self.unix_ns + round((backend_time - self.backend_time) * 1e9)


def backend_metadata(info: BackendInfo) -> dict[str, str]:
    """The ``dresscapture.backend`` record of a backend."""
    data = {
        "kind": info.kind,
        "control_rate_hz": repr(info.control_rate_hz),
        "library": info.library,
        "can_guide_by_targets": str(info.can_guide_by_targets).lower(),
        "arms": str(len(info.arms)),
    }
    for i, arm in enumerate(info.arms):
        data[f"arm{i}_name"] = arm.name
        data[f"arm{i}_serial"] = arm.serial or ""
        data[f"arm{i}_version"] = arm.version or ""
        data[f"arm{i}_base_pose"] = json.dumps(np.asarray(arm.base_pose).ravel().tolist())
    for key, value in info.extra.items():
        data[f"extra_{key}"] = str(value)
    return data


def backend_warnings(data: Mapping[str, str]) -> list[str]:
    """The warnings in a ``dresscapture.backend`` record: the backend's facts named
    ``*.warning`` (e.g. ``extra_validation.warning``, the real pair's missing, failed or old
    validation report). The writer logs them when a session starts; the record keeps them."""
    return [value for key, value in data.items() if key.endswith(".warning") and value]


def session_metadata(session_id: str, origin: ClockOrigin) -> dict[str, str]:
    """The ``dresscapture.session`` record: format, identity, software, clock origin."""
    created = dt.datetime.fromtimestamp(origin.unix_ns / 1e9, dt.UTC)
    return {
        "format_version": str(schemas.FORMAT_VERSION),
        "schema_package": schemas.PACKAGE,
        "session_id": session_id,
        "software_version": __version__,
        "created_at": created.isoformat(),
        "clock_origin_unix_ns": str(origin.unix_ns),
        "clock_origin_backend_s": repr(origin.backend_time),
    }
