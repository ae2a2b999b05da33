"""A run of an energetics scene (kind = "energetics"): the output folder, scene.toml and
summary.json of a run around energetics.py, without the FEM stack (no dolfinx, gmsh or PETSc:
the command line sends these scenes here, not to run.py)."""
import time

from . import energetics, output, runio


def run(p, out_dir, overwrite, comm, restart=False):
    """The sharp-interface calculation of the paper's Fig. 4c: no mesh, no PDE (``restart`` is
    accepted for the command line's sake: there is nothing to continue)."""
    wall0 = time.perf_counter()
    out_dir = output.prepare_dir(comm, out_dir, overwrite)
    summary = {"status": "running", "scene": p.scene.name, "parameters": p.to_dict()}
    if comm.rank == 0:
        (out_dir / "scene.toml").write_text(p.to_toml())
        runio.write_json_atomic(out_dir / "summary.json", summary)
        result = energetics.run_energetics(p.energetics, out_dir)
        summary.update(result)
        summary.update(status="completed", wall_s=time.perf_counter() - wall0)
        runio.write_json_atomic(out_dir / "summary.json", summary)
        print(f"{p.scene.name}: completed in {summary['wall_s']:.1f} s -> {out_dir}", flush=True)
    return comm.bcast(summary, root=0)
