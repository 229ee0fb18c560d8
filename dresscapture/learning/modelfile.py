"""Model files: named numpy arrays plus JSON metadata in one zip, never pickle.

A model file is an ``.npz`` archive — one ``<name>.npy`` member per array, written with
``allow_pickle=False`` — plus a plain ``metadata.json`` member (``unzip -p model.npz
metadata.json`` shows it). The metadata carries ``format`` and ``format_version``; readers check
both before touching the arrays. Files are written to a temporary name in the same directory
and renamed into place, so a crash or a full disk never leaves a half-written model behind.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import ModelFileError

METADATA_MEMBER = "metadata.json"


def write_model_file(
    path: str | os.PathLike[str], arrays: Mapping[str, NDArray[Any]], metadata: Mapping[str, Any]
) -> Path:
    """Write ``arrays`` and ``metadata`` (JSON-serialisable) to ``path`` atomically.

    Raises
    ------
    ModelFileError
        If the file cannot be written (missing directory, permissions, full disk).
    """
    target = Path(path)
    temporary = target.with_name(f".{target.name}.tmp-{os.getpid()}")
    try:
        text = json.dumps(metadata, indent=2, sort_keys=True, allow_nan=False)
        with zipfile.ZipFile(temporary, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for name, array in arrays.items():
                with archive.open(f"{name}.npy", "w") as member:
                    np.lib.format.write_array(member, np.asarray(array), allow_pickle=False)
            archive.writestr(METADATA_MEMBER, text)
        with open(temporary, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(temporary, target)
    except (OSError, ValueError, TypeError) as error:
        temporary.unlink(missing_ok=True)
        raise ModelFileError(
            f"could not write the model file {target}: {error} — check that the directory "
            "exists, is writable and has free space"
        ) from error
    return target


def read_model_file(
    path: str | os.PathLike[str], *, expected_format: str, version: int
) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """Read a model file written by :func:`write_model_file`.

    Parameters
    ----------
    expected_format : str
        Required value of ``metadata["format"]``.
    version : int
        The format version this reader understands; any other is rejected.

    Returns
    -------
    arrays : dict of name to ndarray
    metadata : dict

    Raises
    ------
    ModelFileError
        If the file is missing, not a model file, corrupt or truncated, of another format, or of
        another format version.
    """
    source = Path(path)
    if not source.is_file():
        raise ModelFileError(f"model file {source} does not exist — train a policy first")
    try:
        with np.load(source, allow_pickle=False) as archive:
            if METADATA_MEMBER not in archive.files:
                raise ModelFileError(f"{source} has no {METADATA_MEMBER}; it is not a model file")
            raw = archive[METADATA_MEMBER]
            metadata = json.loads(bytes(raw).decode("utf-8"))
            arrays = {name: archive[name] for name in archive.files if name != METADATA_MEMBER}
    except ModelFileError:
        raise
    except (
        OSError,
        ValueError,
        EOFError,
        KeyError,
        zipfile.BadZipFile,
        UnicodeDecodeError,
    ) as error:
        raise ModelFileError(
            f"{source} is not a readable model file ({type(error).__name__}: {error}); it may be "
            "truncated or corrupt — retrain, or restore it from a backup"
        ) from error
    if not isinstance(metadata, dict) or metadata.get("format") != expected_format:
        found = metadata.get("format") if isinstance(metadata, dict) else None
        raise ModelFileError(f"{source} is a {found!r} file, not a {expected_format!r} file")
    found_version = metadata.get("format_version")
    if found_version != version:
        raise ModelFileError(
            f"{source} has format version {found_version!r}; this dresscapture reads version "
            f"{version} — retrain the policy with this version, or use the dresscapture that "
            "wrote it"
        )
    return arrays, metadata
