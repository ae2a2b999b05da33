#!/usr/bin/env bash
# dolfinx_pearl launcher: installs what is missing (Debian packages + a venv that sees them),
# then runs the main job, the test suite, or any CLI command.
#
#   ./run.sh                 main job: mpirun -n 2 python -m dolfinx_pearl (default scene)
#   ./run.sh test            the whole test suite (serial, then MPI tests under mpirun -n 2)
#   ./run.sh bench           benchmark of the default run -> results/benchmark/
#   ./run.sh py ARGS...      python -m dolfinx_pearl ARGS... (serial)
#   ./run.sh mpi N ARGS...   mpirun -n N python -m dolfinx_pearl ARGS...
#   ./run.sh sweep SCENE KEY V1 V2 ... [--grid KEY2 W1 ...] [--ranks N] [--jobs J] [-- RUN OPTIONS]
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cd "$here"

debs=(python3-dolfinx python3-petsc4py python3-mpi4py python3-gmsh python3-h5py
      python3-matplotlib python3-pytest python3-venv openmpi-bin)

ensure_env() {
  if ! /usr/bin/python3 -c "import dolfinx, petsc4py, mpi4py, gmsh, h5py, matplotlib, pytest" 2>/dev/null \
     || ! command -v mpirun >/dev/null; then
    echo "run.sh: installing Debian packages: ${debs[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >&2
    apt-get install -y -q --no-install-recommends "${debs[@]}" >&2
  fi
  if [ ! -x .venv/bin/python ]; then
    /usr/bin/python3 -m venv --system-site-packages .venv >&2
  fi
  # shellcheck disable=SC1091
  source .venv/bin/activate
  export PYTHONPATH="$here${PYTHONPATH:+:$PYTHONPATH}"
  # Open MPI refuses root unless told; CI and containers run as root.
  export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
  # two ranks on two cores: no oversubscription noise, no hyperthread binding
  export OMPI_MCA_rmaps_base_oversubscribe=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
  # mpirun on SIGTERM/SIGINT: SIGCONT to the ranks, wait this many seconds, SIGTERM, wait as
  # long again, SIGKILL.  The default 1 s is too short for the ranks to finish the step and
  # write the checkpoint and summary.
  export OMPI_MCA_odls_base_sigkill_timeout="${OMPI_MCA_odls_base_sigkill_timeout:-10}"
  # form-compiler cache inside the tree, so concurrent users do not share a stale one
  export XDG_CACHE_HOME="${XDG_CACHE_HOME:-$here/.cache}"
}

# ParaView for the XDMF viewing check (tests/test_paraview.py), only on the test path: Debian's
# pvpython renders through X, so xvfb-run (xvfb + xauth) stands in for a display.
ensure_paraview() {
  if command -v pvpython >/dev/null && { [ -n "${DISPLAY:-}" ] || command -v xvfb-run >/dev/null; }; then
    return
  fi
  echo "run.sh: installing ParaView for the XDMF check: paraview python3-paraview xvfb xauth libgl1-mesa-dri" >&2
  export DEBIAN_FRONTEND=noninteractive
  { apt-get update -q && apt-get install -y -q --no-install-recommends \
      paraview python3-paraview xvfb xauth libgl1-mesa-dri; } >&2 \
    || echo "run.sh: could not install ParaView; tests/test_paraview.py will be skipped" >&2
}

cmd="${1:-main}"
[ $# -gt 0 ] && shift
ensure_env
case "$cmd" in
  main)  exec mpirun -n 2 python -m dolfinx_pearl "$@" ;;
  test)
    ensure_paraview
    python -m pytest -q -m "not mpi" tests "$@"
    mpirun -n 2 python -m pytest -q -m mpi -p no:cacheprovider tests "$@"
    ;;
  bench) exec python results/benchmark/benchmark.py "$@" ;;
  py)    exec python -m dolfinx_pearl "$@" ;;
  sweep) exec python -m dolfinx_pearl.sweep "$@" ;;
  mpi)   n="$1"; shift; exec mpirun -n "$n" python -m dolfinx_pearl "$@" ;;
  *)     echo "run.sh: unknown command '$cmd' (main | test | bench | py | mpi N | sweep)" >&2; exit 2 ;;
esac
