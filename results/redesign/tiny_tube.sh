#!/bin/bash
# results/redesign/tiny_tube.sh SRC OUT [RANKS]: the tests' tiny tube (progress line on) run from
# the checkout SRC (a worktree, or `git archive main | tar -x -C DIR`) into OUT, on RANKS ranks
# (default 1), with SRC's own venv (`SRC/run.sh exec true` makes it: the package installed
# editable from SRC); then compare two OUTs with compare_history.py.
# mpi2-tiny-tube-repeat.txt: main twice and this branch once, RANKS = 2.
set -e
src=$(realpath "$1"); out=$(realpath -m "$2"); ranks=${3:-1}
here=$(cd "$(dirname "$0")/../.." && pwd)
[ -x "$src/.venv/bin/python" ] || "$src/run.sh" exec true
py="$src/.venv/bin/python"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$py" - "$here/tests/conftest.py" "$work/tube.toml" <<'PY'
import importlib.util, sys
spec = importlib.util.spec_from_file_location("conftest", sys.argv[1])
conftest = importlib.util.module_from_spec(spec)
spec.loader.exec_module(conftest)
open(sys.argv[2], "w").write(conftest.TINY_TUBE.replace("progress = false", "progress = true"))
PY
cd "$work"  # not a checkout: python -m puts the current folder first on sys.path
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMP_NUM_THREADS=1
rm -rf "$out"
mpirun -n "$ranks" --oversubscribe "$py" -m dolfinx_pearl run tube.toml --out "$out"
