"""``dresscapture demo-synthetic``: the headless pipeline end to end, on real files."""

from __future__ import annotations

import numpy as np
from matplotlib.image import imread

from dresscapture.cli import main
from dresscapture.policy import BimanualPolicy


def test_demo_synthetic_writes_policy_path_and_figure(tmp_path, capsys):
    out = tmp_path / "run"
    status = main(["demo-synthetic", "--out", str(out), "--k-max", "4", "--psi", "133"])
    assert status == 0
    printed = capsys.readouterr().out
    assert "generated 8 synthetic demonstrations" in printed
    assert "gmm1 (psi, phi1) -> (r1, theta1): K = " in printed
    assert "held-out" in printed and "BIC" in printed
    assert str(out / "policy.npz") in printed and str(out / "synthetic.png") in printed

    policy = BimanualPolicy.load(out / "policy.npz")
    assert policy.report.k_range == (1, 2, 3, 4)
    assert all(m.held_out is not None for m in policy.report.models)
    with np.load(out / "path.npz", allow_pickle=False) as path:
        assert path["positions"].shape == (2, 200, 3)
        assert np.all(np.isfinite(path["position_covariances"]))
    image = imread(out / "synthetic.png")
    assert image.ndim == 3 and image.shape[1] > 1500 and image.shape[0] > 700
    assert image[..., :3].std() > 0.05  # something was drawn


def test_demo_synthetic_reports_an_out_of_range_posture(tmp_path, capsys):
    status = main(
        ["demo-synthetic", "--out", str(tmp_path), "--k-max", "3", "--no-held-out", "--psi", "160"]
    )
    assert status == 0
    assert "warning: elbow angle 160.0 deg is outside the trained range" in capsys.readouterr().out


def test_demo_synthetic_bad_output_directory_is_a_clear_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    status = main(["demo-synthetic", "--out", str(blocker / "sub"), "--k-max", "2"])
    assert status == 2
    assert "cannot create the output directory" in capsys.readouterr().err
