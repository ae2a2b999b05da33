"""The local area constraint (model.area_constraint = "local"), in-process on a small closed capped
tube (results/local-constraint/study.py has the full study): first-order convergence of phi and
sigma at fixed dt = 10, 20, 40 with a local part of sigma that stays as dt falls, and a prepared
local residual (reference raised at one place, lowered at another, total unchanged, so a global
constraint cannot see it) driven back in each place."""
import importlib.util
import pathlib

import numpy as np
import pytest

# the study's own functions, loaded from its file (results/ is no package)
_SPEC = importlib.util.spec_from_file_location(
    "local_constraint_study", pathlib.Path(__file__).resolve().parent.parent / "results" / "local-constraint" / "study.py")
study = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(study)


@pytest.mark.parametrize("penalty", [0.0, 1.0])  # plain first-order Lagrangian; augmented
def test_dt_convergence_first_order_with_a_local_multiplier(penalty):
    rows = study.convergence((10.0, 20.0, 40.0), t_end=400.0, relax=100.0, beta=1e-3, penalty=penalty)
    last = rows[-1]
    assert last["phi_ratio"] == pytest.approx(2.0, abs=0.3), rows
    assert last["sigma_ratio"] == pytest.approx(2.0, abs=0.3), rows
    local = np.array([r["sigma_local_rms"] for r in rows])  # dt = 10, 20, 40
    # the local part of sigma converges to a non-zero limit (the old target rescaled from the last
    # step made it O(dt)); it is far larger than its mean over the membrane
    assert np.all(np.diff(local) < 0) and local[0] > 0.002
    assert abs(local[0] - local[1]) < 0.05 * local[0]
    assert all(abs(r["sigma_mean"]) < 0.2 * r["sigma_local_rms"] for r in rows)


def test_prepared_patch_is_driven_back_locally():
    rows = study.patch(t_end=1200.0, dt=30.0)
    residual = {name: np.array([row[f"{name}_prepared"] for row in rows]) for name in study.REGIONS}
    assert residual["compressed"][0] < -5 and residual["stretched"][0] > 5  # as prepared
    for name, r in residual.items():  # each place on its own, not only the total
        assert np.sign(r[-1]) == np.sign(r[0]) and abs(r[-1]) < 0.85 * abs(r[0]), (name, r)
