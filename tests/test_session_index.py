"""The store's index: thousands of sessions listed without reading the recordings."""

from __future__ import annotations

import datetime as dt
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from dresscapture.session.index import INDEX_NAME, refresh_index
from dresscapture.session.records import EndReason
from dresscapture.session.store import SessionFilter, SessionStore, resolve_store
from tests.session_files import keypoints, write_session

N_SESSIONS = 2000
DAY0 = dt.datetime(2025, 3, 1, tzinfo=dt.UTC)


def _bulk_dir() -> Path:
    # Bulk files go to tmpfs when there is one: the index does not care, and fsync is free there.
    shm = Path("/dev/shm")
    if shm.is_dir():
        try:
            return Path(tempfile.mkdtemp(prefix="dresscapture-index-", dir=shm))
        except OSError:
            pass
    return Path(tempfile.mkdtemp(prefix="dresscapture-index-"))


@pytest.fixture(scope="module")
def big_store():
    root = _bulk_dir()
    plan = []
    for i in range(N_SESSIONS):
        created = DAY0 + dt.timedelta(hours=i)
        name = f"{created:%Y%m%dT%H%M%SZ}-{i:06x}"
        garment = "tight" if i % 3 else "loose"
        ended = EndReason.BACKEND_ERROR if i % 50 == 7 else EndReason.COMPLETED
        write_session(
            root / f"{name}.mcap",
            n=5,
            seed=i % 40,
            garment=garment,
            ended=ended,
            created_ns=int(created.timestamp() * 1e9),
        )
        plan.append(
            {
                "id": name,
                "garment": garment,
                "psi": keypoints(i % 40).psi,
                "created": created,
                "ended": ended,
            }
        )
    (root / "empty.mcap").write_bytes(b"")
    (root / "notes.mcap").write_text("not a recording")
    cut = (root / f"{plan[0]['id']}.mcap").read_bytes()
    (root / "cut.mcap").write_bytes(cut[: len(cut) // 2])
    yield root, plan
    shutil.rmtree(root, ignore_errors=True)


def _timed(func):
    start = time.perf_counter()
    result = func()
    return result, time.perf_counter() - start


def test_thousands_of_sessions_list_from_the_index_without_reading_files(big_store, capsys):
    root, _plan = big_store
    (root / INDEX_NAME).unlink(missing_ok=True)
    cold, cold_s = _timed(lambda: refresh_index(root))
    warm, warm_s = _timed(lambda: refresh_index(root))
    with capsys.disabled():
        print(
            f"\n[index] {len(cold.entries)} files: cold refresh {cold_s:.2f} s "
            f"(read {cold.files_read} files), warm {warm_s * 1e3:.0f} ms "
            f"(read {warm.files_read})"
        )
    assert cold.files_read == N_SESSIONS + 3
    assert warm.files_read == 0 and warm.annotations_read == 0
    assert warm.entries == cold.entries
    broken = {e.file: e.broken for e in warm.entries if e.broken}
    assert broken == {"empty.mcap": "empty", "notes.mcap": "not_mcap", "cut.mcap": "truncated"}


def test_filters_select_by_garment_kept_psi_and_date(big_store):
    root, plan = big_store
    store = SessionStore(root)
    loose = store.list(SessionFilter(garment="loose")).sessions
    assert {e.session_id for e in loose} == {p["id"] for p in plan if p["garment"] == "loose"}
    lo, hi = np.deg2rad(125.0), np.deg2rad(135.0)
    in_range = store.list(SessionFilter(psi_min=lo, psi_max=hi)).sessions
    assert {e.session_id for e in in_range} == {p["id"] for p in plan if lo <= p["psi"] <= hi}
    assert 0 < len(in_range) < N_SESSIONS
    since, until = DAY0 + dt.timedelta(days=10), DAY0 + dt.timedelta(days=20)
    dated = store.list(SessionFilter(since=since, until=until)).sessions
    assert {e.session_id for e in dated} == {
        p["id"] for p in plan if since <= p["created"] <= until
    }
    not_kept = store.list(SessionFilter(kept=False)).sessions
    assert {e.session_id for e in not_kept} == {
        p["id"] for p in plan if p["ended"] is EndReason.BACKEND_ERROR
    }, "an abnormal ending is not kept unless someone keeps it"
    listing = store.list(SessionFilter(garment="tight"))
    assert {e.file for e in listing.broken} == {"empty.mcap", "notes.mcap", "cut.mcap"}


def test_an_annotation_or_a_changed_file_rereads_only_that_one(big_store):
    root, plan = big_store
    store = SessionStore(root)
    refresh_index(root)
    target = plan[5]["id"]
    store.discard(target)
    after = refresh_index(root)
    assert (after.files_read, after.annotations_read) == (0, 1)
    assert not next(e for e in after.entries if e.session_id == target).kept
    store.restore(target)
    path = root / f"{plan[6]['id']}.mcap"
    data = path.read_bytes()
    path.unlink()
    write_session(path, n=30, seed=1, garment="loose")
    assert path.read_bytes() != data
    again = refresh_index(root)
    assert again.files_read == 1
    assert next(e for e in again.entries if e.file == path.name).garment == "loose"


def test_a_missing_or_damaged_index_is_rebuilt(big_store):
    root, _ = big_store
    reference = refresh_index(root).entries
    (root / INDEX_NAME).write_text("{ damaged")
    rebuilt = refresh_index(root)
    assert rebuilt.files_read == len(reference) and rebuilt.entries == reference
    assert refresh_index(root).files_read == 0, "and written back"


def test_the_store_folder_comes_from_the_flag_then_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("DRESSCAPTURE_STORE", raising=False)
    assert resolve_store(None) == Path("sessions")
    monkeypatch.setenv("DRESSCAPTURE_STORE", str(tmp_path))
    assert resolve_store(None) == tmp_path
    assert resolve_store("elsewhere") == Path("elsewhere")
