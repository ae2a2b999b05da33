#!/bin/bash
# results/redesign/before_tree.sh DIR: main before the redesign (117d98e, the last commit before
# the typed scene) exported into DIR, with this checkout's mesh partition (partition.py and
# compat.mesh_from_gmsh) put in, so that parallel runs of before and after split the mesh alike.
# The package has no pyproject there: its own run.sh puts DIR on the path.
set -e
here=$(cd "$(dirname "$0")/../.." && pwd)
dir=$(realpath -m "$1")
rm -rf "$dir" && mkdir -p "$dir"
git -C "$here" archive 117d98e | tar -x -C "$dir"
cp "$here/dolfinx_pearl/partition.py" "$dir/dolfinx_pearl/"
/usr/bin/python3 - "$here/dolfinx_pearl/compat.py" "$dir/dolfinx_pearl/compat.py" <<'PY'
import sys
new, path = open(sys.argv[1]).read(), sys.argv[2]
block = new[new.index("def mesh_from_gmsh"):new.index("def owned_size")]
old = open(path).read()
start = old.index("def mesh_from_gmsh")
end = old.index("def ", old.index("return out[0], out[1], out[2]"))
old = old[:start] + block + old[end:]
old = old.replace("import dolfinx\n", "import functools\n\nimport dolfinx\nimport numpy as np\n", 1)
old = old.replace("import ufl\n", "import ufl\n\nfrom . import partition\n", 1)
open(path, "w").write(old)
PY
echo "$dir: 117d98e + the coordinate-bisection partition"
