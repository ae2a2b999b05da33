"""`python -m dolfinx_pearl analyze RUN_DIR`: the analysis of a finished run from its files."""
import csv
import json
import math
import shutil

import h5py
import numpy as np
import pytest

from conftest import cli, history, stored_frames, summary
from dolfinx_pearl import analysis as an
from dolfinx_pearl import plots
from dolfinx_pearl import postprocess as pp


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def copy_run(src, dst):
    shutil.copytree(src, dst)
    for f in dst.glob("analysis.*"):
        f.unlink()
    return dst


@pytest.fixture(scope="module")
def analyzed(tiny_tube_run, tmp_path_factory):
    """The tiny tube run analysed once through the CLI into its own folder."""
    out = tmp_path_factory.mktemp("analyzed") / "a.json"
    p = cli("analyze", tiny_tube_run, "--out", out)
    return out, json.loads(out.read_text()), read_csv(out.with_suffix(".csv")), p


def test_outputs_and_stored_times(tiny_tube_run, analyzed):
    out, rep, rows, p = analyzed
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert not list(out.parent.glob("*.tmp"))
    assert "tip first" in p.stdout
    # the stored times are what the run wrote: every 3rd history row, plus the last one
    hist = history(tiny_tube_run)
    stored = [r for r in hist if int(r["step"]) % 3 == 0]
    if int(hist[-1]["step"]) % 3:
        stored.append(hist[-1])
    assert [float(r["t"]) for r in rows] == pytest.approx([float(r["t"]) for r in stored], rel=1e-12)
    assert [r["step"] for r in rows] == [r["step"] for r in stored]
    frames = stored_frames(tiny_tube_run)
    assert rep["stored_times"] == len(frames) == len(rows)
    assert rep["n_vertices"] == len(frames[-1].points)
    assert rep["t"] == pytest.approx(summary(tiny_tube_run)["t"])
    assert [int(r["n_pearls"]) for r in rows] == [s["n_pearls"] for s in rep["steps"]]


def test_each_time_is_the_field_stored_at_it(tiny_tube_run, analyzed):
    """Frame k is analysed from the step stored at time k."""
    _, rep, rows, _ = analyzed
    frames = stored_frames(tiny_tube_run)
    for k in (0, len(rows) // 2, len(rows) - 1):
        assert frames[k].t == float(rows[k]["t"])
        _, pa = an.analyse(frames[k].points, frames[k].values, cells=frames[k].cells)
        assert int(rows[k]["n_pearls"]) == pa.n_pearls
        got = np.array(rep["steps"][k]["pearls"], dtype=float).reshape(-1, 2)
        np.testing.assert_allclose(got, np.array(pa.pearls, dtype=float).reshape(-1, 2))


def test_pearls_order_and_pinch(tiny_tube_run, analyzed):
    """This run ends with two pearls from the tip, the first neck pinched off (phi > 0 on the
    axis between the pearls), the second neck open."""
    _, rep, rows, _ = analyzed
    assert rep["n_pearls"] == 2 and rep["max_pearls"] == 2
    zs = [p["z"] for p in rep["pearls"]]
    assert zs == sorted(zs, reverse=True)                     # listed from the tip
    assert rep["tip_first"] is True and len(rep["pearl_order"]) == 2
    d = [a["distance_from_tip"] for a in rep["pearl_order"]]
    assert d[0] < d[1]
    assert rep["largest_pearl_radius"] == max(p["r"] for p in rep["pearls"])
    assert rep["smallest_pearl_radius"] == min(p["r"] for p in rep["pearls"])
    assert rep["largest_pearl_radius"] > 5.0                  # wider than the r0 = 5 tube
    # pinch: check it on the raw axis values of the last stored phi, independently
    last = stored_frames(tiny_tube_run)[-1]
    pts, phi = last.points, last.values
    axis = pts[:, 1] < 1e-9
    order = np.argsort(pts[axis, 0])
    za, pa = pts[axis, 0][order], phi[axis][order]
    between = (za > zs[1]) & (za < zs[0])
    assert pa[between].max() > 0                               # outside on the axis: pinched
    assert rep["connected"] is False and rep["first_neck_pinched"] is True
    assert rep["first_pearl_neck_ratio"] is None               # inf in JSON
    assert rows[-1]["first_pearl_neck_ratio"] == "inf"
    assert rep["min_neck"] == 0.0
    assert len(rep["gaps"]) == 1 and zs[1] < rep["gaps"][0][0] <= rep["gaps"][0][1] < zs[0]
    assert rep["t_first_pinch"] is not None and rep["t_first_pearl"] < rep["t_first_pinch"]
    # the second neck (between the second pearl and the tube) is open
    assert len(rep["necks"]) == 2 and rep["necks"][1]["r"] > 1.0


def test_default_out_is_the_run_folder(tiny_tube_run, tmp_path):
    run = copy_run(tiny_tube_run, tmp_path / "run")
    cli("analyze", run)
    assert {f.name for f in run.glob("analysis.*")} == {"analysis.json", "analysis.csv",
                                                       "analysis.png"}


def test_under_mpirun_rank0_writes_once(tiny_tube_run, analyzed, tmp_path):
    out = tmp_path / "mpi.json"
    p = cli("analyze", tiny_tube_run, "--out", out, ranks=2)
    assert p.stdout.count("analyzed ") == 1
    a, b = json.loads(out.read_text()), analyzed[1]
    for rep in (a, b):
        rep.pop("wall_s")
        rep.pop("outputs")
    assert a == b


@pytest.mark.mpi
def test_collective_run_then_collective_analyze(tmp_path_factory):
    """Under mpirun -n 2: a tube run written by two ranks (its HDF5 in the writer's global
    vertex order) analysed in process by analyze_collective: every rank gets rank 0's report,
    the files are written once, and the pearls are those of the serial run at that time."""
    import pathlib
    from mpi4py import MPI
    from conftest import TINY_TUBE
    from dolfinx_pearl import run, scenes
    comm = MPI.COMM_WORLD
    base = pathlib.Path(comm.bcast(str(tmp_path_factory.mktemp("mpi_an")) if comm.rank == 0
                                   else None, root=0))
    if comm.rank == 0:
        (base / "tiny.toml").write_text(TINY_TUBE)
    comm.barrier()
    p = scenes.load(base / "tiny.toml", ["time.t_end=1000"])
    s = run.run(p, base / "run", comm=comm)
    assert s["status"] == "completed" and s["ranks"] == 2
    rep = pp.analyze_collective(comm, base / "run")
    reports = comm.allgather(json.dumps({k: v for k, v in rep.items() if k != "wall_s"}))
    assert reports[0] == reports[1]
    assert rep["stored_times"] == len(read_csv(base / "run" / "analysis.csv"))
    assert rep["t"] == pytest.approx(1000.0)
    assert rep["n_pearls"] == 2 and rep["tip_first"] and rep["connected"]
    with pytest.raises(pp.AnalysisError, match="does not exist"):
        pp.analyze_collective(comm, base / "nope")


# ------------------------------------------------------------------ bad input
def _h5_without_phi(run):
    """A run that stored mu only (output.fields = ['mu'])."""
    with h5py.File(run / "fields.h5", "a") as h5:
        h5.move("Function/phi", "Function/mu")
    text = (run / "fields.xdmf").read_text()
    (run / "fields.xdmf").write_text(text.replace('Name="phi"', 'Name="mu"').replace("/phi/", "/mu/"))


def _garbage_h5(run):
    (run / "fields.h5").write_bytes(b"not an HDF5 file\n" * 100)


def _truncated_h5(run):
    data = (run / "fields.h5").read_bytes()
    (run / "fields.h5").write_bytes(data[: len(data) // 3])


def _broken_xdmf(run):
    text = (run / "fields.xdmf").read_text()
    (run / "fields.xdmf").write_text(text[: len(text) // 2])


def _xdmf_missing_dataset(run):
    text = (run / "fields.xdmf").read_text()
    (run / "fields.xdmf").write_text(text.replace("/Function/phi/0<", "/Function/phi/nope<"))


def _dataset_not_yet_written(run):
    """What a reader sees while the run is still writing: the XDMF and the HDF5 group list a
    time step whose dataset cannot be opened (here: a dangling link in place of the last one)."""
    with h5py.File(run / "fields.h5", "a") as h5:
        g = h5["Function/phi"]
        last = sorted(g, key=lambda n: float(n.replace("_", ".")))[-1]
        del g[last]
        g[last] = h5py.SoftLink("/Function/phi/not-written-yet")


BREAKERS = {
    "no-phi": (_h5_without_phi, "has no phi field (fields stored: mu)"),
    "garbage-h5": (_garbage_h5, "cannot read"),
    "truncated-h5": (_truncated_h5, "cannot read"),
    "broken-xdmf": (_broken_xdmf, "cannot read"),
    "xdmf-missing-dataset": (_xdmf_missing_dataset, "does not have"),
    "dataset-not-yet-written": (_dataset_not_yet_written, "still being written"),
}


def _one_line_error(p, fragment, ranks=1):
    """Exit 2 and one error line (under mpirun, mpirun adds its own note about the exit code)."""
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    ours = [ln for ln in lines if ln.startswith("dolfinx_pearl: error: ")]
    assert len(ours) == 1 and fragment in ours[0], p.stderr
    if ranks == 1:
        assert len(lines) == 1, p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.parametrize("kind", BREAKERS)
def test_damaged_run_is_an_analysis_error(tiny_tube_run, tmp_path, kind):
    run = copy_run(tiny_tube_run, tmp_path / "run")
    breaker, fragment = BREAKERS[kind]
    breaker(run)
    with pytest.raises(pp.AnalysisError) as e:
        pp.analyze(run)
    assert fragment in str(e.value) and "\n" not in str(e.value)
    assert not list(run.glob("analysis.*"))


@pytest.mark.parametrize("ranks", [1, 2])
def test_bad_input_on_the_command_line(tiny_tube_run, tmp_path, ranks):
    _one_line_error(cli("analyze", tmp_path / "nope", check=False, ranks=ranks), "does not exist",
                    ranks)
    run = copy_run(tiny_tube_run, tmp_path / "run")
    _garbage_h5(run)
    _one_line_error(cli("analyze", run, check=False, ranks=ranks), "cannot read", ranks)
    assert not list(run.glob("analysis.*"))


def test_not_a_run_folder_or_bad_out(tiny_tube_run, tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "file").write_text("x")
    for where, fragment in [("empty", "is not a run folder (no fields.h5)"),
                            ("file", "is not a folder")]:
        with pytest.raises(pp.AnalysisError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
            pp.analyze(tmp_path / where)
    _one_line_error(cli("analyze", tiny_tube_run, "--out", tmp_path / "no" / "a.json", check=False),
                    "does not exist")
    with pytest.raises(pp.AnalysisError, match="is a folder"):
        pp.analyze(tiny_tube_run, tmp_path)


# ------------------------------------------------------------------ analysis detail
def test_pinch_narrower_than_the_station_spacing_is_seen(monkeypatch):
    """Two touching pearls whose outside gap on the axis (one vertex wide) falls between two
    regular stations: the stations added at axis pinches make the tube not connected."""
    nz, nr = 41, 11
    zz, rr = np.meshgrid(np.linspace(0, 40, nz), np.linspace(0, 10, nr))
    pts = np.column_stack([zz.ravel(), rr.ravel()])
    v = (np.arange(nr - 1)[:, None] * nz + np.arange(nz - 1)[None, :]).ravel()
    cells = np.concatenate([np.column_stack([v, v + 1, v + nz + 1]),
                            np.column_stack([v, v + nz + 1, v + nz])])
    d = np.minimum(np.hypot(pts[:, 0] - 9.8, pts[:, 1]) - 5.0,      # pearl ending at z = 14.8
                   np.hypot(pts[:, 0] - 20.3, pts[:, 1]) - 5.0)     # pearl starting at z = 15.3
    phi = np.tanh(d / math.sqrt(2.0))
    assert phi[(pts[:, 0] == 15.0) & (pts[:, 1] == 0.0)] > 0        # outside on the axis
    stations = np.linspace(0.0, 40.0, 61)                            # spacing 2/3: 14.67, 15.33
    coarse = an.find_pearls(an.membrane_profile(pts, phi, cells=cells, z_bins=stations))
    assert coarse.connected                                          # the premise: missed
    monkeypatch.setattr(an, "_stations", lambda *a: stations)
    fine = an.find_pearls(an.membrane_profile(pts, phi, cells=cells))
    assert not fine.connected and len(fine.gaps) == 1
    assert 14.8 < fine.gaps[0][0] <= fine.gaps[0][1] < 15.3
    assert fine.n_pearls == 2 and fine.first_pearl_neck_ratio == math.inf


def test_snapshot_frames_pick_first_appearances():
    snaps = [an.PearlAnalysis(n_pearls=n, t=float(k)) for k, n in
             enumerate([0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3])]
    frames = plots.snapshot_frames(snaps, max_frames=7)
    assert {0, 3, 7, 10, 19} <= set(frames) and len(frames) == 7
    assert plots.snapshot_frames(snaps[:2]) == [0, 1]
