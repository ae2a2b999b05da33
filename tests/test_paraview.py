"""ParaView's own XDMF reader opens a finished run: dolfinx_pearl/paraview/render_pearls.py, and
render_flow.py (a flow run's membrane and streamlines).

Runs when pvpython is installed (`./run.sh test` installs paraview, python3-paraview and xvfb)
and there is a display or xvfb-run; skipped with the reason otherwise.
"""
import itertools
import json
import os
import shutil
import subprocess
import time

import numpy as np
import pytest

from conftest import ROOT, finished_run, short_tube, summary
from dolfinx_pearl import runio

SCRIPT = ROOT / "dolfinx_pearl" / "paraview" / "render_pearls.py"
FLOW_SCRIPT = SCRIPT.with_name("render_flow.py")
PVPYTHON = shutil.which("pvpython")
XVFB = shutil.which("xvfb-run")
_CALLS = itertools.count()

pytestmark = [
    pytest.mark.skipif(PVPYTHON is None, reason="pvpython not installed (Debian: apt-get install "
                       "paraview python3-paraview xvfb xauth; ./run.sh test does it)"),
    pytest.mark.skipif(PVPYTHON is not None and not os.environ.get("DISPLAY") and XVFB is None,
                       reason="no DISPLAY and no xvfb-run for ParaView's X rendering "
                              "(apt-get install xvfb xauth)"),
]


def pvpython(*args, timeout=300, script=SCRIPT):
    cmd = [PVPYTHON, str(script), *map(str, args)]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    if os.environ.get("DISPLAY"):
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    for attempt in range(5):
        # -a alone starts every caller at display 99: concurrent suites race for it; start the
        # search at a number of this process's own and of this call's.  A fresh Xvfb now and
        # then refuses ParaView (5.11: 'bad X server connection', about one call in three at
        # load ~18; 5.13: a SIGABRT in vtkOpenGLRenderWindow::SupportsOpenGL): the script exits
        # 0, 1 or 2 itself, so any other code is the X server's or OpenGL's: try again.
        display = 100 + os.getpid() % 800 + 1000 * next(_CALLS)
        p = subprocess.run([XVFB, "-a", "-n", str(display), "-s", "-screen 0 1600x1200x24"] + cmd,
                           capture_output=True, text=True, timeout=timeout, env=env)
        if p.returncode in (0, 1, 2):
            break
        time.sleep(2.0 * (attempt + 1))  # three SIGABRTs in a row were seen at load ~5 (5.13)
    return p


def last_json(stdout):
    return json.loads(stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def rendered(tiny_tube_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("paraview")
    p = pvpython(tiny_tube_run, out / "pearls.png", "--json", out / "report.json")
    return p, out


def test_reader_sees_every_stored_step_and_array(tiny_tube_run, rendered):
    p, out = rendered
    assert p.returncode == 0, p.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text())
    assert rep == last_json(p.stdout)
    assert all(rep["checks"].values()), rep["checks"]
    stored = runio.RunOutput(tiny_tube_run)
    last = stored.read(stored.nearest(None))
    n_stored, fields = len(stored.steps()), stored.fields
    n_vertices, n_cells = len(last.points), len(last.cells)
    assert rep["n_times"] == rep["n_times_expected"] == n_stored
    assert rep["arrays"] == fields == ["phi"]
    assert (rep["n_points"], rep["n_cells"]) == (n_vertices, n_cells)   # one grid, no extra blocks
    assert rep["t_first"] == 0.0 and rep["t_last"] == pytest.approx(summary(tiny_tube_run)["t"])
    assert rep["t_rendered"] == rep["t_last"]
    lo, hi = rep["phi_range"]
    assert -1.05 < lo < -0.9 and 0.9 < hi < 1.05
    x0, x1, y0, y1 = rep["bounds_reflected"]
    assert y0 == pytest.approx(-y1) and y1 > 0                          # mirrored about r = 0
    assert rep["contour_points"] > 50


def test_picture_shows_the_mirrored_pearls(rendered):
    """Not blank: the blue inside, red outside and black membrane are there, and the picture
    is symmetric about its middle row (the axis) apart from the caption."""
    import matplotlib.image
    p, out = rendered
    img = matplotlib.image.imread(out / "pearls.png")[..., :3]
    h, w, _ = img.shape
    assert [w, h] == last_json(p.stdout)["image_size"]
    r, b = img[..., 0], img[..., 2]
    blue = (b > 0.5) & (r < 0.35)
    red = (r > 0.45) & (b < 0.25)
    black = img.max(axis=2) < 0.15
    assert blue.mean() > 0.03 and red.mean() > 0.2 and black.sum() > 1000, (
        blue.mean(), red.mean(), black.sum())
    band = img[45:h - 45]                                                # below the caption
    mismatch = np.abs(band - band[::-1]).max(axis=2) > 0.25
    assert mismatch.mean() < 0.03, mismatch.mean()
    # two pearls: along the middle row, the inside (blue) is cut twice by the outside
    mid = blue[h // 2]
    runs = np.flatnonzero(np.diff(mid.astype(int)) == 1).size + int(mid[0])
    assert runs >= 2


def test_mismatch_with_history_and_summary_fails(tiny_tube_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tiny_tube_run, run)
    s = json.loads((run / "summary.json").read_text())
    s["parameters"]["output"]["fields"] = ["phi", "mu"]
    (run / "summary.json").write_text(json.dumps(s))
    lines = (run / "history.csv").read_text().splitlines()
    (run / "history.csv").write_text("\n".join(lines[:-1]) + "\n")     # lose the last step
    p = pvpython(run, tmp_path / "x.png")
    assert p.returncode == 1, p.stderr[-2000:]
    checks = last_json(p.stdout)["checks"]
    assert not checks["times_match_history"] and not checks["arrays_match_summary"]
    assert "render_pearls: error: check(s) failed: times_match_history, arrays_match_summary" \
        in p.stderr
    assert (tmp_path / "x.png").exists()


# The short tube with phi and mu stored: two fields, each its own grid collection on the one mesh.
TWO_FIELDS = short_tube("two-fields", 't_end = 10.0\ndt = 5.0\ndt_max = 5.0\nadaptive = "fixed"',
                        output='fields = ["phi", "mu"]')


def test_a_run_with_two_fields_counts_its_mesh_once(tmp_path_factory, tmp_path):
    """ParaView returns one piece per stored field; the report counts the mesh's vertices and
    cells once (as the stored mesh has them), not once per field."""
    run = finished_run(tmp_path_factory, "two-fields", TWO_FIELDS)
    p = pvpython(run, tmp_path / "x.png")
    assert p.returncode == 0, p.stderr[-3000:]
    rep = last_json(p.stdout)
    stored = runio.RunOutput(run)
    last = stored.read(stored.nearest(None))
    assert rep["arrays"] == sorted(stored.fields) == ["mu", "phi"]
    assert (rep["n_points"], rep["n_cells"]) == (len(last.points), len(last.cells))
    assert rep["n_pieces"] == 2 and all(rep["checks"].values()), rep["checks"]


def test_not_a_run_folder(tmp_path):
    p = pvpython(tmp_path, tmp_path / "x.png")
    assert p.returncode == 2 and "is not a run folder" in p.stderr
    assert not (tmp_path / "x.png").exists()


def test_3d_run_renders_its_membrane_surface_mirrored_into_the_whole_tube(tiny_tube_3d, tmp_path):
    """A quarter-domain 3D run: ParaView reads its tetrahedra, the phi = 0 surface is mirrored
    about x = 0 and y = 0 into the whole tube (its bounds symmetric, radius ~4, length ~16, as
    the run's own averaged profile says), and the picture is not blank."""
    import matplotlib.image
    p = pvpython(tiny_tube_3d, tmp_path / "tube3d.png")
    assert p.returncode == 0, p.stderr[-3000:]
    rep = last_json(p.stdout)
    assert rep["coordinates"] == "3d" and rep["symmetry"] == "quarter" and all(rep["checks"].values())
    x0, x1, y0, y1, z0, z1 = rep["bounds_surface"]
    assert x0 == pytest.approx(-x1) and y0 == pytest.approx(-y1)
    assert 3.0 < x1 < 5.5 and 3.0 < y1 < 5.5 and z0 == pytest.approx(0.0, abs=1e-6)
    assert 15.0 < z1 < 17.0                                  # the cap near z = 16
    assert rep["contour_points"] > 4 * 300                   # four copies of the quarter's surface
    img = matplotlib.image.imread(tmp_path / "tube3d.png")[..., :3]
    assert [img.shape[1], img.shape[0]] == rep["image_size"]
    coloured = img.max(axis=2) - img.min(axis=2) > 0.2       # the viridis surface, not white/grey
    assert coloured.mean() > 0.2, coloured.mean()


# -- render_flow.py: a flow run's membrane and streamlines --------------------------------------
def stored_velocity(run, t):
    """(n, 2 or 3) velocity at the stored time t, read with h5py (not ParaView)."""
    import h5py
    with h5py.File(run / "fields.h5", "r") as f:
        group = f["Function/velocity"]
        key = min(group, key=lambda k: abs(float(k.replace("_", ".")) - t))
        return group[key][()]


@pytest.fixture(scope="module")
def flow_rendered(tiny_flow_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("paraview-flow")
    p = pvpython(tiny_flow_run, out / "flow.png", "--json", out / "report.json", script=FLOW_SCRIPT)
    return p, out


def test_flow_run_renders_streamlines_over_the_whole_tube(tiny_flow_run, flow_rendered):
    """The streamlines exist, fill the mirrored domain (z along the tube, r on both sides of
    the axis), and ParaView's |u| is the stored velocity's (read with h5py)."""
    p, out = flow_rendered
    assert p.returncode == 0, p.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text())
    assert rep == last_json(p.stdout) and all(rep["checks"].values()), rep["checks"]
    assert rep["arrays"] == ["phi", "velocity"] and rep["t_rendered"] == rep["t_last"]
    assert rep["velocity_unit"] == "kappa/(eta l^2)"
    x0, x1, y0, y1 = rep["bounds_reflected"]                  # the domain, mirrored
    assert (x0, x1) == pytest.approx((0.0, 40.0)) and (y0, y1) == pytest.approx((-10.0, 10.0))
    sx0, sx1, sy0, sy1 = rep["streamline_bounds"]             # traced in the half-plane r >= 0
    assert x0 - 1e-9 <= sx0 < sx1 <= x1 + 1e-9 and -1e-9 <= sy0 < sy1 <= y1 + 1e-9
    assert sx1 - sx0 > 0.8 * (x1 - x0) and sy1 - sy0 > 0.8 * y1  # they reach across the domain
    assert rep["streamline_bounds_mirrored"] == pytest.approx([sx0, sx1, -sy1, -sy0])
    assert rep["streamlines"] >= rep["seeds"] > 50 and rep["streamline_points"] > 20 * rep["seeds"]
    speed = np.linalg.norm(stored_velocity(tiny_flow_run, rep["t_rendered"]), axis=1)
    assert rep["speed_range"][1] == pytest.approx(speed.max(), rel=1e-6) and speed.max() > 0


def test_flow_picture_shows_streamlines_and_membrane(flow_rendered):
    """Not blank: the viridis streamlines and the black membrane are there, mirrored."""
    import matplotlib.image
    p, out = flow_rendered
    img = matplotlib.image.imread(out / "flow.png")[..., :3]
    h, w, _ = img.shape
    assert [w, h] == last_json(p.stdout)["image_size"]
    coloured = img.max(axis=2) - img.min(axis=2) > 0.3        # viridis, not the pale inside
    black = img.max(axis=2) < 0.15
    assert coloured.mean() > 0.02 and black.sum() > 1000, (coloured.mean(), black.sum())
    band = black[75:h - 75]                                    # between caption and colour bar
    assert (band & band[::-1]).sum() > 0.8 * band.sum()        # the membrane is mirrored


@pytest.mark.parametrize("case", ["not-a-flow-run", "no-such-time", "not-a-run", "no-such-out-folder"])
def test_flow_renderer_bad_input(case, tiny_tube_run, tiny_flow_run, tmp_path):
    args = {"not-a-flow-run": [tiny_tube_run],
            "no-such-time": [tiny_flow_run, "--time", "3.5"],
            "not-a-run": [tmp_path],
            "no-such-out-folder": [tiny_flow_run, "--json", tmp_path / "missing" / "r.json"]}[case]
    p = pvpython(args[0], tmp_path / "x.png", *args[1:], script=FLOW_SCRIPT)
    message = {"not-a-flow-run": "is not a flow run with its velocity stored",
               "no-such-time": "no stored time t = 3.5", "not-a-run": "is not a run folder",
               "no-such-out-folder": "missing/r.json': no such folder or not writable"}[case]
    assert p.returncode == 2 and p.stderr.startswith("render_flow: error: ") and message in p.stderr, \
        p.stderr[-2000:]
    assert len(p.stderr.strip().splitlines()) == 1 and not (tmp_path / "x.png").exists()
