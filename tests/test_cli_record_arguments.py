"""`dresscapture record` refuses arguments that do not fit the backend before anything records."""

from __future__ import annotations

import pytest

from dresscapture.cli import main


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--backend", "synthetic", "--guide", "1"], "use it with --backend real"),
        (["--backend", "sim", "--guide", "2"], "use it with --backend real"),
        (["--backend", "synthetic", "--psi", "130"], "use it with --backend sim"),
        (["--backend", "synthetic", "--trials", "0"], "--trials must be at least 1"),
    ],
)
def test_arguments_that_do_not_fit_are_refused_before_recording(tmp_path, capsys, extra, message):
    store = tmp_path / "sessions"
    assert main(["record", *extra, "--store", str(store), "--duration", "1"]) == 2
    assert message in capsys.readouterr().err
    assert not list(store.glob("**/*.mcap"))


def test_guide_takes_arm_1_or_2(capsys):
    with pytest.raises(SystemExit):
        main(["record", "--backend", "real", "--guide", "3"])
    assert "arms are 1 and 2, got '3'" in capsys.readouterr().err
