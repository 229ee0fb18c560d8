"""``replay`` refuses bad arguments at once: before it loads a policy or builds the twin."""

from __future__ import annotations

import numpy as np
import pytest

from dresscapture.cli import main
from dresscapture.cli.replay import describe
from dresscapture.replay import EndReason
from dresscapture.replay.runner import ReplayResult


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--backend", "sim", "--psi", "300"], "outside the twin's range"),
        (["--backend", "sim", "--speed", "0.5"], "exceeds the hard maximum"),
        (["--backend", "sim", "--speed", "-1"], "speed_cap must be a positive number"),
        (["--backend", "sim", "--points", "1"], "--points must be at least 2"),
        (["--backend", "sim", "--padding", "0"], "--padding must be a positive number"),
        (["--backend", "sim", "--armscye", "5"], "--armscye: armscye circumference"),
        (["--backend", "sim", "--keypoints", "/nonexistent/k.json"], "no keypoints file"),
        (["--backend", "real", "--psi", "130", "--seed", "3"], "--psi, --seed set up the twin"),
    ],
)
def test_bad_arguments_are_refused_before_any_work(tmp_path, capsys, extra, message):
    # The store holds no policy: had the replay got as far as loading one (or building the
    # twin), it would have failed on that instead.
    status = main(["replay", "--store", str(tmp_path), "--run", *extra])
    err = capsys.readouterr().err
    assert status == 2 and message in err, err
    assert "policy" not in err
    assert len(err.strip().splitlines()) == 1


def test_the_run_summary_gives_each_arms_lag_behind_the_schedule_where_it_is_known():
    def result(max_lag):
        return ReplayResult(
            reason=EndReason.COMPLETED,
            message="the path ran to its end",
            times=np.linspace(0.0, 12.5, 5),
            seq=np.arange(5),
            positions=np.zeros((2, 5, 3)),
            arms=(0, 1),
            peak_speed=np.array([0.07, 0.068]),
            max_deviation=np.array([0.002, 0.004]),
            stop_latency=None,
            max_lag=max_lag,
        )

    lines = describe(result(np.array([0.28, 1.5])))
    assert lines[2] == (
        "arm 1: peak measured speed 0.070 m/s, largest deviation from the path 0.2 cm, "
        "at most 0.28 s behind the schedule"
    )
    assert lines[3].endswith("0.4 cm, at most 1.50 s behind the schedule")
    for unknown in (None, np.zeros(2)):  # the twin keeps the schedule
        assert all("behind" not in line for line in describe(result(unknown)))
