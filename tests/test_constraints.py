"""A closed tube with exact global area and closed volume holds C0 V/A, the paper's C0 lambda,
while its shape changes (issue 13, section 3; results/constraints/ runs the paper's scenes so)."""
import numpy as np

from conftest import cli, history, short_tube, summary

# a short capped tube, radius perturbed so that the shape moves from t = 0; closed base
CLOSED_TUBE = short_tube("closed-tube", """
t_end = 2.0e3
dt = 1.0
dt_max = 500.0
""").replace('base = "reservoir"', 'base = "closed"') + """
[initial]
perturbation = 0.1
modes = 3
seed = 5
"""


def column(rows, name):
    return np.array([float(r[name]) for r in rows])


def test_c0_lambda_constant_to_1e6_under_exact_global_area_and_closed_volume(tmp_path):
    scene = tmp_path / "closed-tube.toml"
    scene.write_text(CLOSED_TUBE)
    out = {}
    for kind in ("global", "none"):
        out[kind] = tmp_path / kind
        cli("run", scene, "--out", out[kind], "--set", f"model.area_constraint={kind}")
        assert summary(out[kind])["status"] == "completed"
    held, free = history(out["global"]), history(out["none"])
    c0l = column(held, "c0_lambda")
    assert len(held) > 5 and np.max(np.abs(c0l - c0l[0])) < 1e-6
    assert np.max(np.abs(column(held, "area_drift"))) < 1e-6
    assert np.max(np.abs(column(held, "volume_drift"))) < 1e-10
    # the shape moved under the constraint: its energy fell, and without the area constraint the
    # same run loses area, so C0 V/A drifts far beyond the tolerance
    energy = column(held, "energy_helfrich")
    assert energy[-1] < 0.9 * energy[0]
    free_c0l = column(free, "c0_lambda")
    assert np.max(np.abs(free_c0l - free_c0l[0])) > 1e-4
