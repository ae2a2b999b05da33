"""What is left O(N) on one rank in a run's per-step work (issue 15 §3, second bullet).

    ./run.sh exec python results/scaling/gather_cost.py [--h 1.0 0.5 0.25 0.125]

For the default scene's domain (tip-pearling) at each mesh.h, serial and under mpirun -n 2, with
a pearled phi (three pearls) set on the mesh, every per-step operation of the time loop outside
the solve is timed (the best of REPEAT, barrier to barrier, so the slowest rank counts), with
what rank 0 receives:
  pearls           the pearl analysis as it runs now: each rank's membrane to rank 0 (pearls.py)
  pearls_gathered  as it ran before: the whole phi gathered to rank 0 (fieldio.gather_phi)
  checkpoint       checkpoint.save as now: every rank writes its part, rank 0 the index
  checkpoint_gathered  as before: every field gathered to rank 0, one file written there
  xdmf_step        one step of fields.xdmf (phi, mu): dolfinx's collective writer
  history_row      observers.measure (energy, area, volume: parallel assembly) + one CSV row
  end_gather       the end of the run (once): the whole phi to rank 0 for shape.png
  end_shape_png    plots.plot_shape of it on rank 0
Writes gather_cost.csv here (one row per operation, h and rank count).  And, at h = 1 serial,
xdmf_index.csv: the time of one XDMF step against the steps already in the file (every step
rewrites the XML index, which grows with the run).
"""
import argparse
import csv
import io
import json
import pathlib
import pickle
import shutil
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
REPEAT = 3
FIELDS = ["unknowns", "ranks", "h", "operation", "seconds", "bytes_to_rank0"]


def timed(comm, fn):
    best = float("inf")
    for _ in range(REPEAT):
        comm.barrier()
        t0 = time.perf_counter()
        fn()
        comm.barrier()
        best = min(best, time.perf_counter() - t0)
    return best


class Stepper:
    """What checkpoint.save asks of the stepper."""
    step = 1

    def state_dict(self):
        return dict(t=1.0, step=1, dt=1.0)


def gathered_checkpoint(comm, run_dir, model):
    """The checkpoint as written before issue 15: every field to rank 0, one file there."""
    import h5py
    import numpy as np

    from dolfinx_pearl import checkpoint
    functions, arrays = model.state_functions(), {}
    for name, i, V_sub, dofs, keys, xy in checkpoint._layout(model):
        own = checkpoint._owned(V_sub, dofs)
        parts = comm.gather((keys[own], functions[name].x.array[dofs[own]], xy[own]), root=0)
        if comm.rank == 0:
            k = np.concatenate([p[0] for p in parts])
            order = np.argsort(k, kind="stable")
            arrays[f"functions/{name}/{i}"] = np.concatenate([p[1] for p in parts])[order]
            arrays.setdefault("vertex/key", k[order])
            arrays.setdefault("vertex/xy", np.concatenate([p[2] for p in parts])[order])
    if comm.rank == 0:
        image = io.BytesIO()
        with h5py.File(image, "w") as f:
            for path, values in arrays.items():
                f[path] = values
        checkpoint._write_bytes(run_dir / "gathered.h5", image)  # fsync'd as the parts are
        return sum(a.nbytes for a in arrays.values())
    return 0


def build(h, work, comm):
    """(scene, coordinates, model with a pearled phi, a fresh run folder) at mesh.h = h."""
    import math

    import numpy as np

    from dolfinx_pearl import coordinates, domain, scenes
    from dolfinx_pearl.model import MembraneModel
    scene = scenes.load("tip-pearling", [f"mesh.h={h}"])
    coords = coordinates.of_scene(scene)
    mesh, tags = domain.build_mesh(comm, scene, coords)
    model = MembraneModel(mesh, tags, scene, coords)
    g = scene.geometry

    def pearled(x):
        z, r = coords.axial(x), coords.radial(x)
        d = np.maximum(r - g.radius * (1.0 + 0.3 * np.cos(6.0 * math.pi * z / g.length)), z - g.length)
        return np.tanh(d / (math.sqrt(2.0) * scene.model.eps))
    model.set_initial(pearled)
    run_dir = pathlib.Path(work)
    if comm.rank == 0:
        shutil.rmtree(run_dir, ignore_errors=True)
        run_dir.mkdir(parents=True)
    comm.barrier()
    return scene, coords, model, run_dir


def xdmf_index(work, steps=1000, every=100):
    """Seconds of one fields.xdmf step (phi, mu) after k steps, k = 0, every, 2 every, ..."""
    from mpi4py import MPI

    from dolfinx_pearl import fieldio
    comm = MPI.COMM_WORLD
    _, _, model, run_dir = build(1.0, work, comm)
    writer = fieldio.FieldWriter(comm, run_dir / "fields.xdmf", model, ["phi", "mu"])
    rows = []
    for k in range(steps + 1):
        t0 = time.perf_counter()
        writer.write(float(k))
        if k % every == 0:
            rows.append(dict(steps_in_file=k, seconds=time.perf_counter() - t0,
                             index_bytes=(run_dir / "fields.xdmf").stat().st_size))
    with open(HERE / "xdmf_index.csv", "w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    shutil.rmtree(run_dir, ignore_errors=True)


def measure(h, work):
    """One rank count's rows (run under mpirun for 2 ranks)."""
    from mpi4py import MPI

    from dolfinx_pearl import analysis, checkpoint, fieldio, observers, output, pearls, plots
    comm = MPI.COMM_WORLD
    _, coords, model, run_dir = build(h, work, comm)
    unknowns = sum(model.unknowns_per_field().values())
    writer = fieldio.FieldWriter(comm, run_dir / "fields.xdmf", model, ["phi", "mu"])
    history = output.History(comm, run_dir / "history.csv", [])
    base = observers.Baseline(time.perf_counter(), area0=1.0, volume0=1.0, energy0=1.0)
    info = dict(step=1, t=1.0, dt=1.0, newton_its=1, linear_its=0, snes_fnorm=0.0)
    sizes, steps = {}, iter(range(1, 100))

    points, phi, cells, _ = fieldio.local_phi(model)  # what each rank sends in "pearls" (and its axis)
    sizes["pearls"] = comm.reduce(len(pickle.dumps(analysis.membrane_part(points, phi, cells, 0.0, coords))))

    def pearls_now():
        profile = pearls.membrane_profile(model)
        if profile is not None:
            analysis.find_pearls(profile)

    def pearls_before():
        points, phi, cells = fieldio.gather_phi(model)
        if points is not None:
            sizes["pearls_gathered"] = points.nbytes + phi.nbytes + cells.nbytes
            analysis.analyse(points, phi, cells=cells, coords=coords)

    def end_shape():
        if comm.rank == 0:
            plots.plot_shape(run_dir / "shape.png", *end[:2], "shape")
    ops = [("pearls", pearls_now), ("pearls_gathered", pearls_before),
           ("checkpoint", lambda: checkpoint.save(comm, run_dir, model, Stepper(), {"wall_s": 0.0})),
           ("checkpoint_gathered", lambda: sizes.__setitem__(
               "checkpoint_gathered", gathered_checkpoint(comm, run_dir, model))),
           ("xdmf_step", lambda: writer.write(next(steps))),
           ("history_row", lambda: history.append(observers.measure(model, info, base))),
           ("end_gather", lambda: end.__setitem__(slice(None), fieldio.gather_phi(model)))]
    end = [None, None, None]
    rows = [dict(unknowns=unknowns, ranks=comm.size, h=h, operation=name, seconds=timed(comm, fn))
            for name, fn in ops]
    rows.append(dict(unknowns=unknowns, ranks=comm.size, h=h, operation="end_shape_png",
                     seconds=timed(comm, end_shape)))
    history.close()
    sizes["end_gather"] = sizes.get("pearls_gathered")
    for row in rows:
        row["bytes_to_rank0"] = sizes.get(row["operation"], "")
    if comm.rank == 0:
        print(json.dumps(rows))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--h", type=float, nargs="+", default=[1.0, 0.5, 0.25, 0.125])
    ap.add_argument("--measure", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--work", help=argparse.SUPPRESS)
    ap.add_argument("--xdmf-index", action="store_true", help="only xdmf_index.csv")
    args = ap.parse_args()
    if args.measure is not None:
        return measure(args.measure, args.work)
    if args.xdmf_index:
        return xdmf_index(HERE / "gather-work-xdmf")
    rows = []
    for h in args.h:
        for ranks in (1, 2):
            cmd = [sys.executable, __file__, "--measure", str(h), "--work", str(HERE / "gather-work")]
            if ranks > 1:
                cmd = ["mpirun", "-n", str(ranks), "--oversubscribe"] + cmd
            p = subprocess.run(cmd, capture_output=True, text=True, check=True)
            got = json.loads(p.stdout.strip().splitlines()[-1])
            rows += got
            print(f"h={h} ranks={ranks} unknowns={got[0]['unknowns']}: "
                  + ", ".join(f"{r['operation']} {r['seconds']:.3g}s" for r in got), flush=True)
            with open(HERE / "gather_cost.csv", "w", newline="") as f:
                w = csv.DictWriter(f, FIELDS)
                w.writeheader()
                w.writerows(rows)
    shutil.rmtree(HERE / "gather-work", ignore_errors=True)


if __name__ == "__main__":
    main()
