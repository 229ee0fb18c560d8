"""Annotations: sidecar edits that never touch the recording, atomic and reversible."""

from __future__ import annotations

import json

import pytest

from dresscapture.errors import SessionError
from dresscapture.session.annotations import load_annotation, sidecar_path, update_annotation
from dresscapture.session.store import SessionStore
from tests.session_files import write_session


@pytest.fixture
def session(tmp_path):
    path = tmp_path / "20250101T000000Z-aaaaaa.mcap"
    write_session(path, n=100)
    return path


def test_annotating_leaves_the_recording_byte_for_byte(session):
    before = session.read_bytes()
    store = SessionStore(session.parent)
    store.annotate(session.stem, outcome="partial", effectiveness=0.62, notes="sleeve caught")
    assert session.read_bytes() == before
    annotation = load_annotation(session)
    assert (annotation.outcome, annotation.effectiveness) == ("partial", 0.62)
    assert annotation.effectiveness_source == "typed" and annotation.notes == "sleeve caught"
    data = json.loads(sidecar_path(session).read_text())
    assert data["format_version"] == 1 and data["session_id"] == session.stem
    assert [p.name for p in session.parent.iterdir() if p.name.endswith(".tmp")] == []


def test_discard_is_reversible_and_the_history_shows_both(session):
    store = SessionStore(session.parent)
    assert store.entry(session.stem).kept, "a completed recording is kept by default"
    store.discard(session.stem, by="ana")
    assert not store.entry(session.stem).kept
    store.restore(session.stem, by="ben")
    assert store.entry(session.stem).kept
    history = load_annotation(session).history
    assert [(c.field, c.old, c.new, c.by) for c in history] == [
        ("kept", None, False, "ana"),
        ("kept", False, True, "ben"),
    ]


def test_only_the_given_fields_change(session):
    update_annotation(session, session.stem, outcome="success", notes="first")
    update_annotation(session, session.stem, effectiveness=0.9, effectiveness_source="measured")
    annotation = load_annotation(session)
    assert annotation.outcome == "success" and annotation.notes == "first"
    assert annotation.effectiveness == 0.9 and annotation.effectiveness_source == "measured"


def test_invalid_values_are_refused_and_change_nothing(session):
    update_annotation(session, session.stem, outcome="success")
    before = sidecar_path(session).read_bytes()
    with pytest.raises(SessionError, match="outcome"):
        update_annotation(session, session.stem, outcome="maybe")  # type: ignore[arg-type]
    with pytest.raises(SessionError, match="percentage"):
        update_annotation(session, session.stem, effectiveness=float("nan"))
    assert sidecar_path(session).read_bytes() == before


def test_a_damaged_sidecar_is_reported_with_what_to_do(session):
    sidecar_path(session).write_text("{not json")
    with pytest.raises(SessionError, match="delete it"):
        load_annotation(session)
    listed = SessionStore(session.parent).entry(session.stem)
    assert listed.kept, "listing still works and falls back to the default"
