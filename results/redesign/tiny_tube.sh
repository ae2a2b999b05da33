#!/bin/bash
# results/redesign/tiny_tube.sh SRC OUT [RANKS]: the tests' tiny tube (progress line on) run from
# the package tree SRC (a checkout, or `git archive main | tar -x -C DIR`) into OUT, on RANKS
# ranks (default 1), with the project's venv; then compare two OUTs with compare_history.py.
# mpi2-tiny-tube-repeat.txt: main twice and this branch once, RANKS = 2.
set -e
src=$(realpath "$1"); out=$(realpath -m "$2"); ranks=${3:-1}
here=$(cd "$(dirname "$0")/../.." && pwd)
py="$here/.venv/bin/python"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$py" -c "import sys; sys.path.insert(0, '$here/tests'); import conftest
open('$work/tube.toml', 'w').write(conftest.TINY_TUBE.replace('progress = false', 'progress = true'))"
cd "$work"  # not the checkout: python -m puts the current folder first on sys.path
export PYTHONPATH="$src" OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMP_NUM_THREADS=1
rm -rf "$out"
mpirun -n "$ranks" --oversubscribe -x PYTHONPATH "$py" -m dolfinx_pearl run tube.toml --out "$out"
