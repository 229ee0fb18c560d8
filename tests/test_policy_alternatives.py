"""The policies the study compares: each trains, generates both arms' paths for a posture near
its demonstrations, saves and loads without pickle to the same paths, and refuses bad files.

On synthetic demonstrations (:mod:`dresscapture.synthetic`): a physical picture of the sleeve's
path, not any policy's model, so every policy has the same thing to learn.
"""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from dresscapture.errors import LearningError, ModelFileError
from dresscapture.learning.alternatives.holdout import rms, squared_path_errors
from dresscapture.learning.evaluation import interior_folds
from dresscapture.studies.named_policies import POLICY_NAMES, load_policy, train_policy
from dresscapture.synthetic import synthetic_demonstrations

ANGLES = (121.0, 128.0, 134.0, 140.0, 147.0)


@pytest.fixture(scope="module")
def demos():
    return synthetic_demonstrations(ANGLES, seed=3)


@pytest.fixture(scope="module")
def trained(demos):
    train = [d for i, d in enumerate(demos) if i != 2]
    # One BLAS thread, as in a study's workers (the GP's Cholesky factorisations crawl when
    # BLAS threads fight other processes for two cores); a short BIC sweep for the GMR.
    with threadpool_limits(limits=1):
        return {
            name: train_policy(
                name, train, seed=0, **({"k_range": range(1, 5)} if name == "gmr" else {})
            )
            for name in POLICY_NAMES
        }


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_each_policy_generates_a_held_out_posture_close_to_its_demonstration(name, demos, trained):
    held_out = demos[2]
    error = 1e3 * rms([squared_path_errors(trained[name], held_out, (np.pi / 2, -np.pi / 2))])
    # The synthetic sleeve paths of neighbouring postures differ by a few centimetres; a policy
    # that interpolates between them lands within that, one that ignores the posture does not.
    assert np.isfinite(error) and error < 25.0, error
    path = trained[name].generate(held_out.wrist, held_out.elbow, held_out.shoulder, n=50)
    assert path.positions.shape == (2, 50, 3)
    single = trained[name].generate(
        held_out.wrist, held_out.elbow, held_out.shoulder, n=50, single_arm=True
    )
    assert single.positions.shape == (1, 50, 3)
    np.testing.assert_allclose(single.positions[0], path.positions[0], atol=1e-12)


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_each_policy_round_trips_through_its_file_without_pickle(name, demos, trained, tmp_path):
    file = trained[name].save(tmp_path / f"{name}.npz")
    with zipfile.ZipFile(file) as archive:
        assert "metadata.json" in archive.namelist()
        for member in archive.namelist():
            if member.endswith(".npy"):
                with archive.open(member) as handle:
                    np.lib.format.read_magic(handle)
                    header = np.lib.format.read_array_header_1_0(handle)
                    assert header[2] != np.dtype(object), member
    loaded = load_policy(file)
    d = demos[2]
    before = trained[name].generate(d.wrist, d.elbow, d.shoulder, n=40).positions
    after = loaded.generate(d.wrist, d.elbow, d.shoulder, n=40).positions
    # GP: refitted with the saved hyper-parameters, the same predictor up to rounding.
    np.testing.assert_allclose(after, before, atol=1e-9)


def test_a_corrupt_or_foreign_file_is_refused_with_a_clear_error(tmp_path, trained):
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"not a zip file")
    with pytest.raises(ModelFileError, match="not a readable model file"):
        load_policy(broken)
    with pytest.raises(ModelFileError, match="does not exist"):
        load_policy(tmp_path / "missing.npz")
    good = trained["gp"].save(tmp_path / "gp.npz")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ModelFileError):
        load_policy(truncated)


def test_too_few_demonstrations_or_an_unknown_policy_is_an_error(demos):
    with pytest.raises(LearningError, match="at least 3"):
        train_policy("gmr", demos[:2])
    with pytest.raises(LearningError, match="unknown policy"):
        train_policy("lstm", demos)
    with pytest.raises(LearningError, match="one elbow angle"):
        train_policy("gp", [demos[0], demos[0]])


def test_the_gp_generalises_between_demonstrations_better_than_replaying_the_nearest():
    """Each synthetic demonstration varies on its own (as the expert's do from one recording to
    the next). The GP must learn the mapping they share, not explain one demonstration's
    deviation with a short length scale over ψ and predict the mean between them: a kernel
    without a term for each demonstration's own deviation does that (13.9 mm here, the nearest
    demonstration 11.5 mm; 63 mm against 13 mm on the twin's eight)."""
    demos = synthetic_demonstrations(tuple(np.linspace(121.0, 148.0, 6)), seed=4)
    sweep = (np.pi / 2, -np.pi / 2)
    errors: dict[str, list[np.ndarray]] = {"gp": [], "nearest": []}
    with threadpool_limits(limits=1):
        for fold in interior_folds([d.psi for d in demos]):
            others = [d for i, d in enumerate(demos) if i != fold]
            for name, squared in errors.items():
                policy = train_policy(name, others, seed=0)
                squared.append(squared_path_errors(policy, demos[fold], sweep))
    gp, nearest = 1e3 * rms(errors["gp"]), 1e3 * rms(errors["nearest"])
    assert gp < nearest, (gp, nearest)
