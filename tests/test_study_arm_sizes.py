"""``dresscapture study arm-sizes`` at a reduced size (the smallest and the largest subject of
the ANSUR II grid, both arms and arm 1 alone), and the same rows from the Ray executor as from
local worker processes.
"""

from __future__ import annotations

import matplotlib.image
import numpy as np
import pytest

from dresscapture.cli import main
from dresscapture.studies.armsizes import CIRCUMFERENCE_M, FOREARM_M, UPPER_ARM_M
from tests.study_support import (
    N_DEMOS,
    cache_with_demos,
    cache_with_gmr,
    read_study,
    run_full_size,
)

ARGS = ["study", "arm-sizes", "--demos", str(N_DEMOS), "--workers", "2"]
KEYS = {"forearm_m", "upper_arm_m", "circumference_m", "shoulder", "psi_deg", "arms",
        "effectiveness"}  # fmt: skip


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("arm-sizes")
    cache_with_gmr(out / "cache")  # the demonstrations and the policy, shared with `motion`
    assert main([*ARGS, "--trials", "2", "--out", str(out)]) == 0
    return out


@pytest.mark.timeout(1800)
def test_rows_cover_the_smallest_and_largest_subject_with_one_and_two_arms(local_run):
    document = read_study(local_run)
    assert document["study"] == "arm-sizes"
    assert document["run"]["computed"] == 4  # the replays; the policy came from the cache
    rows = document["rows"]
    assert len(rows) == 4 and all(set(r) >= KEYS for r in rows)
    smallest = (FOREARM_M[0], UPPER_ARM_M[0], CIRCUMFERENCE_M[0])
    largest = (FOREARM_M[-1], UPPER_ARM_M[-1], CIRCUMFERENCE_M[-1])
    sizes = [(r["forearm_m"], r["upper_arm_m"], r["circumference_m"]) for r in rows]
    assert sizes == [smallest, smallest, largest, largest]
    assert [r["arms"] for r in rows] == ["dual", "single"] * 2
    assert all(r["shoulder"] == "nominal" for r in rows)
    for first, second in (rows[0:2], rows[2:4]):
        assert first["psi_deg"] == second["psi_deg"] and 120.0 <= first["psi_deg"] <= 150.0
    for r in rows:
        assert np.isfinite(r["effectiveness"])
        if r["fell_off"]:
            assert r["effectiveness"] == 0.0
        # On the arm: from the fingertips (negative, the forearm's side of the elbow) to a
        # little past the shoulder.
        assert -2.0 < r["effectiveness"] < 1.5
    assert "ANSUR II" in document["meta"]["source"]
    assert document["meta"]["demonstrations"]["subject"]["upper_arm_length"] == 0.30
    report = (local_run / "report.md").read_text()
    assert "![arm_sizes](arm_sizes.png)" in report and "nominal subject only" in report
    for name in ("arm_sizes.png", "shoulders.png"):
        image = matplotlib.image.imread(local_run / name)
        assert image.shape[0] > 200 and image[..., :3].std() > 0.05


@pytest.mark.timeout(1800)
def test_the_ray_executor_gives_the_same_rows_as_local_workers(local_run, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    cache_with_demos(out / "cache")  # the policy and every replay computed afresh, on Ray
    assert main([*ARGS, "--trials", "1", "--out", str(out), "--executor", "ray"]) == 0
    document = read_study(out)
    assert document["run"]["executor"] == "ray" and document["run"]["computed"] == 3
    ray_rows = document["rows"]
    local_rows = read_study(local_run)["rows"][: len(ray_rows)]
    assert len(ray_rows) == 2
    # Bit-exact: the same code on the same inputs, one BLAS thread in every worker, rows built
    # in task order — nothing may depend on which process ran a task or when it finished.
    assert ray_rows == local_rows


@pytest.mark.full
@pytest.mark.timeout(7200)
def test_arm_sizes_at_full_size(tmp_path):
    _, rows = run_full_size(tmp_path, "arm-sizes")
    assert len(rows) == 2 * 30
