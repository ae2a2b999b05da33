#!/usr/bin/env bash
# dolfinx_pearl launcher: installs what is missing (Debian packages + a venv that sees them),
# then runs the main job, the test suite, or any CLI command.
#
#   ./run.sh                 main job: mpirun -n 2 python -m dolfinx_pearl (default scene)
#   ./run.sh test [ARGS]     the test suite (serial, then MPI tests under mpirun -n 2); ARGS: pytest's
#   ./run.sh bench           benchmark of the default run -> results/benchmark/
#   ./run.sh py ARGS...      python -m dolfinx_pearl ARGS... (serial)
#   ./run.sh mpi N ARGS...   mpirun -n N python -m dolfinx_pearl ARGS...
#   ./run.sh exec CMD...     any command in the project's environment (venv, MPI variables)
#   ./run.sh sweep SCENE KEY V1 V2 ... [--grid KEY2 W1 ...] [--ranks N] [--jobs J] [-- RUN OPTIONS]
#   ./run.sh on-debian R CMD...   any of the above on Debian release R (12 or 13), in a cached
#                            debootstrap root that sees this checkout at the same path (root only)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cd "$here"

debs=(python3-dolfinx python3-petsc4py python3-mpi4py python3-gmsh python3-h5py
      python3-matplotlib python3-pytest python3-venv python3-setuptools python3-wheel openmpi-bin)
paraview_debs=(paraview python3-paraview xvfb xauth libgl1-mesa-dri)

ensure_env() {
  # setuptools builds the editable install below; before 70.1 it needs the wheel package for that
  if ! /usr/bin/python3 -c "import dolfinx, petsc4py, mpi4py, gmsh, h5py, matplotlib, pytest, setuptools
int(setuptools.__version__.split('.')[0]) >= 71 or __import__('wheel')" 2>/dev/null \
     || ! command -v mpirun >/dev/null; then
    echo "run.sh: installing Debian packages: ${debs[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >&2
    apt-get install -y -q --no-install-recommends "${debs[@]}" >&2
  fi
  # One venv per Debian release: on-debian runs another release's Python in the same tree.
  local venv="${PEARL_VENV:-.venv}"
  if [ -x "$venv/bin/python" ] && ! "$venv/bin/python" -c "import dolfinx" 2>/dev/null; then
    rm -rf "$venv"  # made by another release's Python (or broken): make it anew
  fi
  if [ ! -x "$venv/bin/python" ]; then
    /usr/bin/python3 -m venv --system-site-packages "$venv" >&2
  fi
  # The package itself, editable (this tree): once per venv, again when pyproject.toml changes.
  # No dependencies (Debian's FEniCS is the system packages), no index, no network.
  local pth
  pth=$(compgen -G "$venv/lib/python3*/site-packages/__editable__.dolfinx_pearl-*.pth" | head -n 1 || true)
  if [ -z "$pth" ] || [ pyproject.toml -nt "$pth" ]; then
    "$venv/bin/python" -m pip install -q --no-deps --no-build-isolation --no-index \
      --disable-pip-version-check -e "$here" >&2
  fi
  # shellcheck disable=SC1091
  source "$venv/bin/activate"
  # Open MPI refuses root unless told; CI and containers run as root (4.1 and 5.0 alike).
  export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
  # More ranks than cores allowed: Open MPI 4 reads the first variable, 5 (PRRTE) the second.
  export OMPI_MCA_rmaps_base_oversubscribe=1 PRTE_MCA_rmaps_default_mapping_policy=:oversubscribe
  export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
  # one machine: Open MPI 5 otherwise warns once per rank that TCP finds no pairing of interfaces
  export OMPI_MCA_btl_tcp_if_include="${OMPI_MCA_btl_tcp_if_include:-lo}"
  # mpirun on SIGTERM/SIGINT: SIGCONT to the ranks, wait this many seconds, SIGTERM, wait as
  # long again, SIGKILL.  The default 1 s is too short for the ranks to finish the step and
  # write the checkpoint and summary.
  export OMPI_MCA_odls_base_sigkill_timeout="${OMPI_MCA_odls_base_sigkill_timeout:-10}"
  # form-compiler cache inside the tree, so concurrent users do not share a stale one
  export XDG_CACHE_HOME="${XDG_CACHE_HOME:-$here/.cache}"
}

# ---- on-debian: the same command on another Debian release ---------------------------------
# A minimal root per release, built once with debootstrap under $PEARL_ROOTS (cached between
# runs and checkouts), the packages installed in it by this script itself; each call enters it in
# a private mount namespace (the mounts vanish with the call) with this checkout bound at the
# same path, and runs ./run.sh CMD there with its own venv and form cache.
roots="${PEARL_ROOTS:-/var/cache/dolfinx-pearl}"
codename() { case "$1" in 12) echo bookworm ;; 13) echo trixie ;; *) return 1 ;; esac; }
host_release() { (. /etc/os-release && echo "${VERSION_ID%%.*}"); }
need_mb=6000  # a root with FEniCS, MPI and ParaView is ~3.5 GB; room for apt's archives

build_root() {  # build_root R ROOT: exit 75 = no room (CI's one allowed skip)
  local release="$1" root="$2" dist tmp avail mirror
  dist="$(codename "$release")"
  avail=$(df -Pm "$roots" | awk 'NR==2{print $4}')
  if [ "$avail" -lt "$need_mb" ]; then
    echo "run.sh: NO ROOM for a Debian $release root: $avail MB free under $roots, $need_mb MB needed" >&2
    exit 75
  fi
  command -v debootstrap >/dev/null || {
    apt-get update -q >&2 && DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap >&2; }
  # the host's own Debian mirror (its apt sources), else debootstrap's default
  mirror=$(sed -n 's/^URIs: *\([^ ]*\/debian\)\/\?$/\1/p; s/^deb \+\(http[^ ]*\/debian\)\/\? .*/\1/p' \
             /etc/apt/sources.list.d/*.sources /etc/apt/sources.list 2>/dev/null | head -n 1 || true)
  tmp="$root.partial"
  rm -rf "$tmp"
  echo "run.sh: building a Debian $release ($dist) root in $root (first time only)" >&2
  debootstrap --variant=minbase "$dist" "$tmp" ${mirror:+"$mirror"} >&2
  cp /etc/resolv.conf "$tmp/etc/resolv.conf"
  in_root "$tmp" env DEBIAN_FRONTEND=noninteractive bash -c \
    "apt-get update -q && apt-get install -y -q --no-install-recommends ${debs[*]} ${paraview_debs[*]}" >&2
  in_root "$tmp" apt-get clean
  mv "$tmp" "$root"
}

in_root() {  # in_root ROOT CMD...: CMD inside ROOT, with /proc, /dev, /sys and this checkout
  local root="$1"; shift
  unshare --mount --propagation private bash -c '
    set -e; r="$1"; src="$2"; shift 2
    mount -t proc proc "$r/proc"; mount --rbind /sys "$r/sys"; mount --rbind /dev "$r/dev"
    mount -t tmpfs -o size=4g tmpfs "$r/dev/shm"
    mkdir -p "$r$src"; mount --bind "$src" "$r$src"
    exec chroot "$r" "$@"' in_root "$root" "$here" "$@"
}

on_debian() {
  local release="${1:-}"; [ $# -gt 0 ] && shift
  codename "$release" >/dev/null || { echo "run.sh: on-debian takes 12 or 13, not '$release'" >&2; exit 2; }
  if [ "$release" = "$(host_release)" ]; then exec "$here/run.sh" "$@"; fi
  [ "$(id -u)" = 0 ] || { echo "run.sh: on-debian needs root (debootstrap, chroot, mounts)" >&2; exit 2; }
  local root="$roots/debian-$release"
  mkdir -p "$roots"
  exec 9>"$roots/.lock"
  flock 9  # one builder at a time; later callers find the root ready
  [ -x "$root/usr/bin/python3" ] && [ -x "$root/usr/bin/mpirun" ] || build_root "$release" "$root"
  flock -u 9
  cp /etc/resolv.conf "$root/etc/resolv.conf"
  in_root "$root" /usr/bin/env -i PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    HOME=/root LANG=C.UTF-8 CI="${CI:-}" TERM="${TERM:-dumb}" \
    PEARL_VENV=".venv-debian$release" XDG_CACHE_HOME="$here/.cache/debian$release" \
    bash -c 'cd "$1" && shift && exec ./run.sh "$@"' on-debian "$here" "$@"
}

# ParaView for the XDMF viewing check (tests/test_paraview.py), only on the test path: Debian's
# pvpython renders through X, so xvfb-run (xvfb + xauth) stands in for a display.
ensure_paraview() {
  if command -v pvpython >/dev/null && { [ -n "${DISPLAY:-}" ] || command -v xvfb-run >/dev/null; }; then
    return
  fi
  echo "run.sh: installing ParaView for the XDMF check: ${paraview_debs[*]}" >&2
  export DEBIAN_FRONTEND=noninteractive
  { apt-get update -q && apt-get install -y -q --no-install-recommends "${paraview_debs[@]}"; } >&2 \
    || echo "run.sh: could not install ParaView; tests/test_paraview.py will be skipped" >&2
}

# mpirun for the main job and `mpi N`: Open MPI's banner ("Primary job terminated normally, but 1
# process returned a non-zero exit code ...") would wrap every one-line error, so it is off
# (4.1 reads the first variable, 5.0 the second). Quiet mode also drops its note when a rank dies
# on a signal, so that note is given here in one line. SIGTERM/SIGINT/SIGHUP to this script go
# to mpirun, which hands them to the ranks (they stop with a checkpoint: `status: interrupted`).
# Quiet mode does not cover every banner: when rank 0 exits 2 while another rank is still
# starting, Open MPI 5 prints "prterun detected that one or more processes exited with
# non-zero status ..." anyway (a race: seen in CI on Debian 13). So the job-end banners, each a
# block between dashed lines, are also dropped from mpirun's stderr; every other line passes.
mpi_banner_filter() {
  awk '
    /^-----------+$/ {
      if (inblock) {
        block = block $0 "\n"
        if (block !~ /Primary job|detected that one or more processes exited/) printf "%s", block
        inblock = 0; block = ""; fflush(); next
      }
      inblock = 1; block = $0 "\n"; next
    }
    inblock { block = block $0 "\n"; next }
    { print; fflush() }
    END { if (inblock) printf "%s", block }'
}

run_mpi() {
  local n="$1" pid rc; shift
  OMPI_MCA_orte_execute_quiet=1 PRTE_MCA_prte_execute_quiet=1 \
    mpirun -n "$n" python -m dolfinx_pearl "$@" 2> >(mpi_banner_filter >&2) &
  pid=$!
  trap 'kill -TERM "$pid" 2>/dev/null' TERM INT HUP
  while true; do  # wait returns early when a trapped signal arrives: wait again
    rc=0; wait "$pid" || rc=$?
    kill -0 "$pid" 2>/dev/null || break
  done
  trap - TERM INT HUP
  if [ "$rc" -gt 128 ]; then
    echo "run.sh: a process of mpirun -n $n ended on signal $((rc - 128)) ($(kill -l $((rc - 128)) 2>/dev/null || echo '?')), exit code $rc" >&2
  fi
  return "$rc"
}

cmd="${1:-main}"
[ $# -gt 0 ] && shift
if [ "$cmd" = on-debian ]; then on_debian "$@"; exit 0; fi  # (set -e: its failure exits first)
ensure_env
case "$cmd" in
  main)  run_mpi 2 "$@" ;;
  test)
    ensure_paraview
    # ./run.sh test [PYTEST ARGS]: the whole suite, or only the tests/files named in the args
    targets=(tests)
    for a in "$@"; do [ -e "${a%%::*}" ] && { targets=(); break; }; done
    # the whole suite also lists its slowest tests (the CI log shows where its time goes)
    durations=(); [ "${targets[*]}" = tests ] && durations=(--durations=15)
    python -m pytest -q -m "not mpi" "${durations[@]}" "${targets[@]}" "$@"
    # (rc 5 from collecting: the named tests hold no MPI test)
    if python -m pytest -q -m mpi -p no:cacheprovider --collect-only "${targets[@]}" "$@" >/dev/null; then
      mpirun -n 2 python -m pytest -q -m mpi -p no:cacheprovider "${targets[@]}" "$@"
    fi
    ;;
  bench) exec python results/benchmark/benchmark.py "$@" ;;
  py)    exec python -m dolfinx_pearl "$@" ;;
  sweep) exec python -m dolfinx_pearl.sweep "$@" ;;
  mpi)   n="$1"; shift; run_mpi "$n" "$@" ;;
  exec)  exec "$@" ;;
  *)     echo "run.sh: unknown command '$cmd' (main | test | bench | py | mpi N | sweep | exec CMD | on-debian R CMD)" >&2; exit 2 ;;
esac
