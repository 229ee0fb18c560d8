"""Where a store keeps its policies: ``<store>/policies/policy-<UTC time>.npz``, newest active.

Training never overwrites: each run writes a new file (saved by
:meth:`dresscapture.policy.BimanualPolicy.save` with its provenance) and earlier ones stay, so an
operator can go back to any of them (``dresscapture replay --policy FILE``). ``dresscapture
train`` without ``--out``, ``dresscapture replay`` without ``--policy`` and the app use these
names.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

from dresscapture.errors import SessionError
from dresscapture.session.store import SessionStore

POLICY_FOLDER = "policies"


def policies_dir(store: SessionStore) -> Path:
    """The store's policy folder (it may not exist yet)."""
    return store.root / POLICY_FOLDER


def new_policy_path(store: SessionStore, now: dt.datetime | None = None) -> Path:
    """A fresh file name that sorts after every earlier policy of the store."""
    moment = (now or dt.datetime.now(dt.UTC)).astimezone(dt.UTC)
    return policies_dir(store) / f"policy-{moment:%Y%m%dT%H%M%S%fZ}.npz"


def latest_policy(store: SessionStore) -> Path | None:
    """The active (newest) policy file of the store, if any."""
    folder = policies_dir(store)
    files = sorted(folder.glob("policy-*.npz")) if folder.is_dir() else []
    return files[-1] if files else None


def require_latest_policy(store: SessionStore) -> Path:
    """:func:`latest_policy`, or a :class:`SessionError` that says how to make one."""
    path = latest_policy(store)
    if path is None:
        raise SessionError(
            f"{policies_dir(store)} holds no policy yet: train one "
            f"(`dresscapture train --store {store.root}`) or name a file with --policy"
        )
    return path
