"""The paper's experiment on the twin: expert demonstrations → policy → replays, measured.

The default suite runs it at a reduced size through the CLI (three demonstration postures, two
trials per condition); ``-m full`` runs the paper's size at the paper's own postures
(8 demonstrations, 12/12/8/8 trials) against the issue's criteria, at the twin's force bound and
at half and twice it.
"""

from __future__ import annotations

import json

import matplotlib.image
import numpy as np
import pytest

from dresscapture.cli import main
from dresscapture.sim.garment import GarmentSpec
from dresscapture.sim.paper import CONDITIONS, PAPER_MEANS, PAPER_STDS, PAPER_TABLE
from dresscapture.sim.physical import ARM_FORCE_LIMIT
from dresscapture.sim.subject import SubjectArm

KEYS = {"garment", "arms", "psi_deg", "effectiveness", "sides", "force_limit_n"}


def _means(rows: list[dict]) -> dict[tuple[str, str], float]:
    out = {}
    for garment, arms, _ in CONDITIONS:
        values = [r["effectiveness"] for r in rows if (r["garment"], r["arms"]) == (garment, arms)]
        out[(garment, arms)] = float(np.mean(values))
    return out


def _on_the_arm(row: dict) -> tuple[float, float]:
    """The effectiveness a garment still on the subject's arm can show: from the fingertips
    (the hand's end, where the armscye starts out) to the armscye's radius past the shoulder.
    Beyond either end the garment is off the arm and must have been scored 0 as fallen off."""
    psi = np.deg2rad(row["psi_deg"])
    arm = SubjectArm(psi=psi)
    fingertips = (arm.forearm_length + arm.hand_length) * np.cos(psi) / arm.upper_arm_length
    radius = GarmentSpec.named(row["garment"]).armscye_circumference / (2 * np.pi)
    return fingertips, 1.0 + radius / arm.upper_arm_length


def _check_files(out, counts) -> list[dict]:
    rows = json.loads((out / "evaluation.json").read_text())
    assert isinstance(rows, list) and all(set(r) >= KEYS for r in rows)
    for (garment, arms, _), n in zip(CONDITIONS, counts, strict=True):
        mine = [r for r in rows if (r["garment"], r["arms"]) == (garment, arms)]
        assert len(mine) == n
    for r in rows:
        assert r["garment"] in ("tight", "loose") and r["arms"] in ("dual", "single")
        assert 120.0 <= r["psi_deg"] <= 150.0
        assert len(r["sides"]) == 2 and r["force_limit_n"] > 0
        if r["fell_off"]:
            assert r["effectiveness"] == 0.0 and r["sides"] == [0.0, 0.0]
        else:
            # The mean of the ring lies between its sides' extremes (up to the other half's
            # points, which lie between the sides on the arm).
            assert min(r["sides"]) - 0.15 < r["effectiveness"] < max(r["sides"]) + 0.15, r
            low, high = _on_the_arm(r)
            assert low < r["effectiveness"] < high, (r, low, high)
    image = matplotlib.image.imread(out / "evaluation.png")
    assert image.shape[0] > 300 and image.shape[1] > 600 and image[..., :3].std() > 0.05
    assert "paper mean ± sd" in (out / "table.txt").read_text()
    return rows


# Eight replays and a training on the twin: on a busy 2-core machine this outlasts the suite's
# 300 s default, which is a guard against a hang, not a speed claim.
@pytest.mark.timeout(1800)
def test_expert_demonstrations_train_a_policy_whose_replays_show_the_papers_pattern(
    tmp_path, capsys
):
    out = tmp_path / "eval"
    args = ["evaluate", "--out", str(out), "--trials", "2", "--demos", "3", "--workers", "2"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "tight dual" in printed and "evaluation.json" in printed
    rows = _check_files(out, (2, 2, 2, 2))
    means = _means(rows)
    # Two grippers dress both garments up to the shoulder, which stops the armscye (the paper's
    # dual cells lie in 84-100 %; the expert's own pull reaches 91-94 %). Three demonstrations
    # leave test postures outside their range, where the policy extrapolates: a loose dual
    # replay at psi 148 reached 76 % (the expert's pull there: 91 %). One gripper fails on the
    # tight garment. Small samples: the margins are the physics', not statistics.
    assert means[("tight", "dual")] >= 0.75
    assert means[("loose", "dual")] >= 0.75
    assert means[("tight", "single")] <= 0.75  # the bound for the pattern to hold
    assert means[("tight", "single")] < means[("tight", "dual")] - 0.1
    assert means[("loose", "single")] < means[("loose", "dual")]
    # The mechanism: with one gripper the far side of the armscye lags the pulled side.
    for garment in ("tight", "loose"):
        lead = [
            r["sides"][0] - r["sides"][1]
            for r in rows
            if (r["garment"], r["arms"]) == (garment, "single")
        ]
        assert np.mean(lead) >= 0.2, (garment, lead)


def _cells(rows: list[dict], garment: str, arms: str) -> list[dict]:
    return [r for r in rows if (r["garment"], r["arms"]) == (garment, arms)]


@pytest.mark.full
def test_table_one_at_the_papers_postures(tmp_path, capsys):
    """The issue's criteria at the paper's own postures and the twin's force bound."""
    out = tmp_path / "eval"
    assert main(["evaluate", "--out", str(out), "--paper-postures"]) == 0
    print(capsys.readouterr().out)  # the table, for the report
    rows = json.loads((out / "evaluation.json").read_text())
    assert [r["psi_deg"] for r in rows] == [
        psi for g, a, _ in CONDITIONS for psi, _ in PAPER_TABLE[(g, a)]
    ]
    means = _means(rows)
    for key in (("tight", "dual"), ("loose", "dual"), ("loose", "single")):
        assert abs(means[key] - PAPER_MEANS[key]) <= 0.10, (key, means[key])
    for r in _cells(rows, "tight", "dual") + _cells(rows, "loose", "dual"):
        assert abs(r["sides"][0] - r["sides"][1]) <= 0.10, r
    loose = _cells(rows, "loose", "single")
    assert np.mean([r["sides"][0] for r in loose]) >= 0.80
    assert np.mean([r["sides"][0] - r["sides"][1] for r in loose]) >= 0.20
    tight = _cells(rows, "tight", "single")
    assert np.mean([r["sides"][0] - r["sides"][1] for r in tight]) >= 0.20
    assert means[("tight", "single")] <= 0.75


@pytest.mark.full
@pytest.mark.xfail(
    strict=True,
    reason="the twin's tight single cell is bimodal: 7 of 12 paper postures jam with the far side "
    "caught just below the elbow (17-19 %, pulled side ~50 %), 4 show the paper's pattern "
    "(49-65 %), one falls off; mean 30.4 % against the paper's 58.9 %",
)
def test_tight_single_at_the_papers_postures_lies_within_ten_points_of_the_paper(tmp_path):
    out = tmp_path / "eval"
    assert main(["evaluate", "--out", str(out), "--paper-postures"]) == 0
    rows = json.loads((out / "evaluation.json").read_text())
    tight = _cells(rows, "tight", "single")
    assert abs(_means(rows)[("tight", "single")] - PAPER_MEANS[("tight", "single")]) <= 0.10
    assert np.mean([r["sides"][0] for r in tight]) >= 0.80


@pytest.mark.full
@pytest.mark.parametrize("force_limit", [0.5 * ARM_FORCE_LIMIT, 2.0 * ARM_FORCE_LIMIT])
def test_the_pattern_holds_from_half_to_twice_the_force_bound(tmp_path, force_limit):
    out = tmp_path / "eval"
    args = ["evaluate", "--out", str(out), "--paper-postures", "--force-limit", str(force_limit)]
    assert main(args) == 0
    rows = json.loads((out / "evaluation.json").read_text())
    assert all(r["force_limit_n"] == force_limit for r in rows)
    means = _means(rows)
    assert means[("tight", "single")] <= 0.75
    assert means[("tight", "dual")] >= 0.85


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--force-limit", "5"], "force-limit"),
        (["--force-limit", "nan"], "force-limit"),
        (["--trials", "2", "--paper-postures"], "exclude each other"),
    ],
)
def test_evaluate_refuses_bad_options_before_simulating(tmp_path, capsys, extra, message):
    assert main(["evaluate", "--out", str(tmp_path / "eval"), *extra]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "eval").exists()


def test_the_papers_table_is_the_papers():
    # Table I's own means and sample sds, as the issue quotes them.
    expected = {
        ("tight", "dual"): (92.9, 4.7),
        ("tight", "single"): (58.9, 20.3),
        ("loose", "dual"): (93.8, 4.5),
        ("loose", "single"): (63.9, 7.5),
    }
    for key, (mean, sd) in expected.items():
        assert 100 * PAPER_MEANS[key] == pytest.approx(mean, abs=0.05)
        assert 100 * PAPER_STDS[key] == pytest.approx(sd, abs=0.05)
    assert [len(PAPER_TABLE[(g, a)]) for g, a, _ in CONDITIONS] == [n for _, _, n in CONDITIONS]
