"""What the study tests share: the expert demonstrations and the paper's GMR trained on them,
computed once per test session.

The studies' demonstrations and trainings are tasks like any other
(:mod:`dresscapture.studies.demos`, :mod:`dresscapture.studies.replays`), cached by their full
key: computed once here into a cache directory, then copied into each test's own ``--cache``,
every study of the same seed finds them there and runs only its own trials.
"""

from __future__ import annotations

import atexit
import json
import shutil
import tempfile
from pathlib import Path

from dresscapture.studies.cache import ResultCache
from dresscapture.studies.demos import demo_tasks
from dresscapture.studies.replays import train_task
from dresscapture.studies.runner import run_tasks

#: The reduced studies' demonstrations: three of the paper's elbow angles, seed 0.
N_DEMOS = 3
SEED = 0

_computed: dict[str, Path] = {}


def _cache_of(name: str, tasks) -> Path:
    """A session-wide cache directory holding ``tasks``' results (computed on first use)."""
    if name not in _computed:
        directory = Path(tempfile.mkdtemp(prefix=f"dresscapture-study-{name}-"))
        atexit.register(shutil.rmtree, directory, ignore_errors=True)
        if name != "demos":  # what is already computed is copied, never computed again
            shutil.copytree(_cache_of("demos", demo_tasks(SEED, N_DEMOS)), directory,
                            dirs_exist_ok=True)  # fmt: skip
        run_tasks(tasks, ResultCache(directory), workers=2)
        _computed[name] = directory
    return _computed[name]


def recorded_demos() -> Path:
    """A cache directory holding the reduced studies' demonstrations (recorded on first use)."""
    return _cache_of("demos", demo_tasks(SEED, N_DEMOS))


def trained_gmr() -> Path:
    """A cache directory holding the demonstrations and the paper's GMR trained on all of them
    (the training ``arm-sizes`` and ``motion`` plan, trained on first use)."""
    demos = demo_tasks(SEED, N_DEMOS)
    training = train_task("gmr", demos, list(range(len(demos))), SEED, held_out=False)
    return _cache_of("gmr", [training])


def cache_with_demos(target: Path) -> Path:
    """A fresh cache directory at ``target`` holding only the demonstrations."""
    shutil.copytree(recorded_demos(), target)
    return target


def cache_with_gmr(target: Path) -> Path:
    """A fresh cache directory at ``target`` holding the demonstrations and the trained GMR."""
    shutil.copytree(trained_gmr(), target)
    return target


def read_study(out: Path) -> dict:
    return json.loads((out / "study.json").read_text())


def run_full_size(tmp_path: Path, name: str) -> tuple[Path, list[dict]]:
    """``dresscapture study NAME`` at its full size into ``tmp_path / NAME``: that directory and
    the rows of its ``study.json``."""
    from dresscapture.cli import main

    out = tmp_path / name
    assert main(["study", name, "--out", str(out)]) == 0
    return out, read_study(out)["rows"]
