"""``dresscapture study policies`` end to end at a reduced size: killed mid-run, resumed without
recomputing what had finished (the Ray executor's rows: tests/test_study_arm_sizes.py).

Reduced size: three demonstrations (recorded once for all study tests, tests/study_support.py),
one held-out posture, every policy — six trainings and six twin replays. ``-m full`` runs the
full size (eight demonstrations, six postures, the learning curve over 2, 4 and 8).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import matplotlib.image
import numpy as np
import pytest

from dresscapture.cli import main
from dresscapture.studies.named_policies import POLICY_NAMES
from tests.study_support import N_DEMOS, cache_with_demos, read_study, run_full_size

ARGS = ["study", "policies", "--trials", "1", "--demos", str(N_DEMOS)]
KEYS = {"policy", "psi_deg", "held_out_rms_mm", "effectiveness", "train_s", "generate_ms"}


def _entries(cache):
    return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in cache.iterdir()}


def _trial_entries(cache) -> int:
    count = 0
    for path in cache.glob("*.json"):
        if '"generate_ms"' in path.read_text():
            count += 1
    return count


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory):
    """Run the reduced study as a process, SIGKILL it (and its worker) once its first replay is
    cached, then run it again in this process.

    The killed run has one worker: its first replay ends no sooner with two (it needs its
    training first), and a second worker's task in flight would only be thrown away."""
    out = tmp_path_factory.mktemp("policies")
    cache = cache_with_demos(out / "cache")
    command = [sys.executable, "-m", "dresscapture", *ARGS, "--workers", "1", "--out", str(out)]
    process = subprocess.Popen(
        command, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    try:
        # Waits for the study's own progress, never for a fixed time: the guard is the hang.
        deadline = time.monotonic() + 900
        while _trial_entries(cache) < 1:
            assert process.poll() is None, process.stderr.read().decode()
            assert time.monotonic() < deadline, "no replay finished in 900 s"
            time.sleep(0.2)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    before = _entries(cache)
    assert (out / "study.json").exists() is False
    assert main([*ARGS, "--workers", "2", "--out", str(out)]) == 0
    return out, before


@pytest.mark.timeout(1800)
def test_a_killed_study_resumes_without_recomputing_finished_trials(killed_and_resumed):
    out, before = killed_and_resumed
    after = _entries(out / "cache")
    for name, entry in before.items():
        assert after[name] == entry, f"{name} was rewritten on resume"
    run = read_study(out)["run"]
    finished = sum(1 for name in before if name.endswith(".json"))
    assert run["cached"] == finished and run["computed"] == run["tasks"] - finished
    assert run["computed"] > 0


@pytest.mark.timeout(1800)
def test_rows_compare_every_policy_on_the_same_held_out_posture(killed_and_resumed):
    out, _ = killed_and_resumed
    document = read_study(out)
    assert document["study"] == "policies"
    rows = document["rows"]
    assert sorted(r["policy"] for r in rows) == sorted(POLICY_NAMES)
    assert all(set(r) >= KEYS for r in rows)
    assert len({r["psi_deg"] for r in rows}) == 1 and 120.0 <= rows[0]["psi_deg"] <= 150.0
    for r in rows:
        assert r["n_demos"] == N_DEMOS
        assert r["train_s"] > 0 and r["generate_ms"] > 0
        assert np.isfinite(r["effectiveness"])
        if r["fell_off"]:
            assert r["effectiveness"] == 0.0
        if r["policy"] == "gmr":
            # Leaving one of three out leaves two: too few for the GMMs, so no error, said so.
            assert r["held_out_rms_mm"] is None
        else:
            # Neighbouring demonstrations' paths lie centimetres apart: an error of metres (or
            # zero) would mean the measure compares the wrong things.
            assert 1.0 < r["held_out_rms_mm"] < 100.0, r
    by_policy = {r["policy"]: r for r in rows}
    # The paper's policy, trained on three expert demonstrations, dresses the tight garment.
    assert by_policy["gmr"]["effectiveness"] >= 0.85
    meta = document["meta"]["demonstrations"]
    assert meta["garment"] == "tight" and meta["arms"] == "dual" and len(meta["psi_deg"]) == 3
    csv_lines = (out / "study.csv").read_text().strip().splitlines()
    assert len(csv_lines) == 1 + len(rows) and "held_out_rms_mm" in csv_lines[0]
    report = (out / "report.md").read_text()
    assert "| gmr |" in report and "![policies](policies.png)" in report
    assert "What it found" in report and "nominal subject" in report
    image = matplotlib.image.imread(out / "policies.png")
    assert image.shape[0] > 400 and image[..., :3].std() > 0.05


@pytest.mark.full
@pytest.mark.timeout(7200)
def test_policies_at_full_size(tmp_path):
    _, rows = run_full_size(tmp_path, "policies")
    assert {r["n_demos"] for r in rows} == {2, 4, 8}
    assert all(r["held_out_rms_mm"] is not None for r in rows if r["n_demos"] == 8)
