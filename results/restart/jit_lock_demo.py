"""What a killed form compile does to ffcx's JIT cache, and that dolfinx_pearl's lock handles it.

    .venv/bin/python results/restart/jit_lock_demo.py     (from the repo root; ~20 s)

In a fresh cache: compile a small form; remove its ready mark (<module>.c.cached), which is
exactly the state a compile killed between ffcx's lock (<module>.c) and the mark leaves; then
compile the same form again (1) plainly and (2) inside jitcache.compile_lock.
Writes jit_lock_demo.json here.
"""
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent
SNIPPET = """
import sys, time
from mpi4py import MPI
import ufl
from dolfinx import fem, mesh
from dolfinx_pearl import compat
m = mesh.create_unit_square(MPI.COMM_WORLD, 2, 2)


def build():  # what JIT-compiles: the element of the space, then the form
    V = compat.scalar_space(m, 1)
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    fem.form(ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx)


t0 = time.perf_counter()
if sys.argv[1] == "locked":
    from dolfinx_pearl import jitcache
    with jitcache.compile_lock(MPI.COMM_WORLD) as cleared:
        build()
    print("cleared", len(cleared))
else:
    build()
print("seconds", time.perf_counter() - t0)
"""


def attempt(cache, mode):
    env = dict(os.environ, XDG_CACHE_HOME=str(cache), PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", SNIPPET, mode], capture_output=True, text=True, env=env)
    last = (p.stderr.strip().splitlines() or [""])[-1]
    return {"mode": mode, "exit": p.returncode, "wall_s": round(time.perf_counter() - t0, 2),
            "stdout": p.stdout.strip(), "error": last if p.returncode else ""}


def main():
    with tempfile.TemporaryDirectory() as tmp:
        cache = pathlib.Path(tmp)
        steps = [attempt(cache, "plain")]
        marks = list((cache / "fenics").glob("*.c.cached"))
        for m in marks:
            m.unlink()
        steps.append({"removed_ready_marks": len(marks)})
        steps.append(attempt(cache, "plain"))
        steps.append(attempt(cache, "locked"))
    (HERE / "jit_lock_demo.json").write_text(json.dumps(steps, indent=1) + "\n")
    print(json.dumps(steps, indent=1))


if __name__ == "__main__":
    main()
