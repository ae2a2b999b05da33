"""Serial and mpirun -n 2 runs of the same short scene agree in every history column."""
import numpy as np
import pytest

from conftest import cli, history, summary

COMPARED = ["step", "t", "dt", "newton_its", "energy_helfrich", "area", "volume", "sigma"]


TUBE = ["--set", "geometry.radius=6", "--set", "geometry.length=30", "--set", "geometry.domain_length=40",
        "--set", "geometry.domain_radius=14", "--set", "mesh.h=1.0", "--set", "time.t_end=500",
        "--set", "initial.perturbation=0.15"]


@pytest.mark.parametrize("case", ["sphere-none", "sphere-global", "tube-none"])
def test_serial_and_two_ranks_agree(sphere_scene, tmp_path, case):
    shape, constraint = case.split("-")
    args = [sphere_scene] if shape == "sphere" else ["tip-pearling"] + TUBE
    outs = {}
    for ranks in (1, 2):
        outs[ranks] = tmp_path / f"n{ranks}"
        cli("run", *args, "--out", outs[ranks], "--set", f"model.area_constraint={constraint}",
            ranks=ranks)
    assert summary(outs[2])["ranks"] == 2
    h1, h2 = history(outs[1]), history(outs[2])
    assert len(h1) == len(h2)
    compared = COMPARED + (["n_pearls", "min_neck"] if shape == "tube" else [])
    if shape == "tube":  # the pearl analysis sees the whole membrane whatever the partition
        assert float(h1[-1]["min_neck"]) > 0
        assert np.allclose(summary(outs[1])["necks"], summary(outs[2])["necks"], rtol=1e-8, atol=0)
    for col in compared:
        a = np.array([float(r[col]) if r[col] != "" else 0.0 for r in h1])
        b = np.array([float(r[col]) if r[col] != "" else 0.0 for r in h2])
        scale = np.maximum(np.abs(a), 1e-300)
        rel = np.max(np.abs(a - b) / scale) if col != "sigma" else np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300)
        assert rel < 1e-8, (col, rel)


@pytest.mark.mpi
def test_collective_run_in_process(tmp_path_factory):
    """Under mpirun -n 2: the run is collective, conserves volume, and every rank agrees."""
    from mpi4py import MPI
    from dolfinx_pearl import run, scenes
    from conftest import SPHERE
    comm = MPI.COMM_WORLD
    base = comm.bcast(str(tmp_path_factory.mktemp("mpi")) if comm.rank == 0 else None, root=0)
    import pathlib
    scene = pathlib.Path(base) / "sphere.toml"
    if comm.rank == 0:
        scene.write_text(SPHERE)
    comm.barrier()
    p = scenes.load(scene, ["time.t_end=5", "output.progress=false"])
    s = run.run(p, pathlib.Path(base) / "out", comm=comm)
    assert s["ranks"] == comm.size
    assert s["status"] == "completed"
    assert abs(s["volume_drift"]) < 1e-10
    energies = comm.allgather(s["energy_helfrich"])
    assert all(e == energies[0] for e in energies)


@pytest.mark.mpi
def test_the_mesh_is_split_by_coordinate_bisection():
    """Each rank owns exactly the cells coordinate bisection of all centroids gives it, on both
    dolfinx versions: the split is a function of the mesh alone, not of the run."""
    from mpi4py import MPI
    from dolfinx_pearl import compat, coordinates, domain, partition, scenes
    comm = MPI.COMM_WORLD
    scene = scenes.load("tip-pearling", ["mesh.h=2.0", "mesh.h_far=4.0"])
    mesh, _ = domain.build_mesh(comm, scene, coordinates.of_scene(scene))
    owned = mesh.topology.index_map(mesh.topology.dim).size_local
    centroids = mesh.geometry.x[compat.cell_nodes(mesh)[:owned]].mean(axis=1)[:, :2]
    everyone = comm.allgather(centroids)
    parts = partition.coordinate_bisection(np.concatenate(everyone), comm.size)
    mine = np.split(parts, np.cumsum([len(c) for c in everyone])[:-1])[comm.rank]
    assert owned > 0 and np.all(mine == comm.rank)


# The factorisation gathered on one rank: MUMPS' parallel factorisation schedules its fronts by
# the ranks' load at run time, so on 2 ranks it sums in a different order from run to run
# (Debian 12 and 13 alike; docs/robustness.md).  Everything else in the run stays parallel.
SERIAL_LU = ["-pc_type", "telescope", "-pc_telescope_reduction_factor", "2",
             "-telescope_ksp_type", "preonly", "-telescope_pc_type", "lu",
             "-telescope_pc_factor_mat_solver_type", "mumps", "-telescope_mat_mumps_icntl_14", "200"]


def test_two_parallel_runs_are_the_same_bit_for_bit(tmp_path):
    """The mesh is split by coordinate bisection on rank 0 (partition.py), not by a graph
    partitioner that splits differently from run to run: two mpirun -n 2 runs of one scene
    write the same history.csv in every column but the wall clock."""
    rows = []
    for name in ("first", "second"):
        cli("run", "tip-pearling", *TUBE, "--out", tmp_path / name, *SERIAL_LU, ranks=2)
        rows.append([{k: v for k, v in r.items() if k != "wall_s"} for r in history(tmp_path / name)])
    assert len(rows[0]) > 5 and rows[0] == rows[1]
