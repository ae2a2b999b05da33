"""Bad input (issue 11, classes 5-10): exit 2, exactly one line `dolfinx_pearl: error: ...`, no
traceback, and the file system exactly as it was (no run folder, no .run.lock, nothing).

The table runs in-process through the CLI's entry function with PETSc made unimportable: each
case must be refused before MPI, PETSc or dolfinx are loaded (a case that got further would
fail on the import instead of exiting 2).  A handful go through real subprocesses, and so do
the cases that need MPI (the output folder is checked by rank 0) and the sweep's."""
import fcntl
import hashlib
import os
import subprocess
import sys

import pytest

from conftest import ROOT, cli

from dolfinx_pearl import cli as C
from dolfinx_pearl import coordinates, scenes

S = "tip-pearling"

# (id, argv); "{tmp}" is the test's folder.  Every entry is a distinct way to get it wrong.
CASES = [
    # command line
    ("unknown-scene", ["run", "no-such-scene"]),
    ("missing-toml", ["run", "{tmp}/missing.toml"]),
    ("toml-is-a-folder", ["run", "{tmp}/folder.toml"]),
    ("unknown-flag", ["run", S, "--bogus"]),
    ("set-without-value", ["run", S, "--set"]),
    ("set-without-equals", ["run", S, "--set", "model.eps"]),
    ("set-no-section", ["run", S, "--set", "eps=1"]),
    ("set-three-parts", ["run", S, "--set", "model.eps.x=1"]),
    ("set-empty-section", ["run", S, "--set", ".eps=1"]),
    ("unknown-section", ["run", S, "--set", "nosuch.eps=1"]),
    ("unknown-key", ["run", S, "--set", "model.nope=1"]),
    ("petsc-flag-swallows-scene", ["run", "-snes_converged_reason", "onset"]),
    ("petsc-flag-swallows-scene-implicit-run", ["-snes_monitor", "onset"]),
    ("petsc-flag-swallows-toml", ["run", "-snes_view", "{tmp}/scene.toml"]),
    ("restart-with-scene", ["run", S, "--restart", "{tmp}/run"]),
    ("restart-not-a-run", ["run", "--restart", "{tmp}/nothing-here"]),
    ("restart-changes-mesh", ["run", "--restart", "{tmp}/run", "--set", "mesh.h=1"]),
    ("show-without-scene", ["show"]),
    ("show-unknown-scene", ["show", "nope"]),
    # types (every kind of key)
    ("float-word", ["run", S, "--set", "model.eps=abc"]),
    ("float-bool", ["run", S, "--set", "model.eps=true"]),
    ("float-string", ["run", S, "--set", 'model.eps="1"']),
    ("float-list", ["run", S, "--set", "model.eps=[1]"]),
    ("float-nan", ["run", S, "--set", "model.eps=nan"]),
    ("float-inf", ["run", S, "--set", "model.eps=inf"]),
    ("float-minus-inf", ["run", S, "--set", "time.t_end=-inf"]),
    ("mobility-nan", ["run", S, "--set", "model.mobility=nan"]),
    ("c0-polymer-inf", ["run", S, "--set", "model.c0_polymer=inf"]),
    ("int-float", ["run", S, "--set", "model.degree=1.5"]),
    ("int-bool", ["run", S, "--set", "model.degree=true"]),
    ("int-string", ["run", S, "--set", "initial.modes=many"]),
    ("int-beyond-c-int", ["run", S, "--set", "solver.max_it=4294967296"]),
    ("int-beyond-c-int-negative", ["run", S, "--set", "time.max_steps=-9999999999"]),
    ("bool-int", ["run", S, "--set", "geometry.cap=1"]),
    ("bool-string", ["run", S, "--set", 'geometry.cap="yes"']),
    ("bool-word", ["run", S, "--set", "mesh.structured=maybe"]),
    ("str-number", ["run", S, "--set", "model.area_constraint=1"]),
    ("choice-constraint", ["run", S, "--set", "model.area_constraint=maybe"]),
    ("choice-base", ["run", S, "--set", "boundary.base=leaky"]),
    ("choice-scheme", ["run", S, "--set", "time.scheme=rk4"]),
    ("choice-adaptive", ["run", S, "--set", "time.adaptive=sometimes"]),
    ("choice-linear", ["run", S, "--set", "solver.linear=cg"]),
    ("choice-reuse", ["run", S, "--set", "solver.jacobian_reuse=always"]),
    ("choice-shape", ["run", S, "--set", "geometry.shape=cube"]),
    ("choice-density", ["run", S, "--set", "model.density=everywhere"]),
    ("choice-kind", ["run", S, "--set", "scene.kind=other"]),
    # c0 expressions
    ("c0-bad-number", ["run", S, "--set", 'model.c0="1e/lambda"']),
    ("c0-nan-lambda", ["run", S, "--set", 'model.c0="nan/lambda"']),
    ("c0-inf-lambda", ["run", S, "--set", 'model.c0="inf/lambda"']),
    ("c0-two-slashes", ["run", S, "--set", 'model.c0="0.5/lambda/2"']),
    ("c0-times-lambda", ["run", S, "--set", 'model.c0="0.5*lambda"']),
    ("c0-no-number", ["run", S, "--set", 'model.c0="/lambda"']),
    ("c0-other-unit", ["run", S, "--set", 'model.c0="0.5/radius"']),
    ("c0-nan", ["run", S, "--set", "model.c0=nan"]),
    ("c0-bool", ["run", S, "--set", "model.c0=true"]),
    ("c0-list", ["run", S, "--set", "model.c0=[0.5]"]),
    # lists
    ("fields-number", ["run", S, "--set", "output.fields=[1]"]),
    ("fields-nested", ["run", S, "--set", "output.fields=[[1]]"]),
    ("fields-repeated", ["run", S, "--set", 'output.fields=["phi","phi"]']),
    ("fields-unknown", ["run", S, "--set", 'output.fields=["nope"]']),
    ("fields-not-list", ["run", S, "--set", 'output.fields="phi"']),
    ("fields-sigma-without-local", ["run", S, "--set", 'output.fields=["sigma"]']),
    ("fields-rho-uniform", ["run", S, "--set", 'output.fields=["rho"]']),
    ("fields-velocity-without-flow", ["run", S, "--set", 'output.fields=["velocity"]']),
    ("output-times-nan", ["run", S, "--set", "time.output_times=[nan]"]),
    ("output-times-inf", ["run", S, "--set", "time.output_times=[inf]"]),
    ("output-times-negative", ["run", S, "--set", "time.output_times=[-1]"]),
    ("output-times-beyond-t-end", ["run", S, "--set", "time.output_times=[1e3,1e99]"]),
    ("output-times-word", ["run", S, "--set", 'time.output_times=["a"]']),
    ("output-times-bool", ["run", S, "--set", "time.output_times=[true]"]),
    ("output-times-scalar", ["run", S, "--set", "time.output_times=1"]),
    # ranges and relations
    ("t-end-negative", ["run", S, "--set", "time.t_end=-5"]),
    ("dt-zero", ["run", S, "--set", "time.dt=0"]),
    ("dt-above-dt-max", ["run", S, "--set", "time.dt=10", "--set", "time.dt_max=5"]),
    ("grow-below-1", ["run", S, "--set", "time.grow=0.5"]),
    ("shrink-1", ["run", S, "--set", "time.shrink=1"]),
    ("dt-levels-1", ["run", S, "--set", "time.dt_levels=1"]),
    ("dt-levels-without-error-control", ["run", S, "--set", "time.dt_levels=2"]),
    ("factor-reuse-with-global-area", ["run", S, "--set", 'solver.jacobian_reuse="factor"',
                                       "--set", "model.area_constraint=global"]),
    ("factor-reuse-with-block-solver", ["run", S, "--set", 'solver.jacobian_reuse="factor"',
                                        "--set", 'solver.linear="gmres-fprime"']),
    ("reuse-max-krylov-0", ["run", S, "--set", "solver.reuse_max_krylov=0"]),
    ("grow-its-above-shrink-its", ["run", S, "--set", "time.grow_below_its=9"]),
    ("reuse-contraction-1", ["run", S, "--set", "solver.reuse_contraction=1"]),
    ("reuse-dt-ratio-below-1", ["run", S, "--set", "solver.reuse_dt_ratio=0.5"]),
    ("max-it-zero", ["run", S, "--set", "solver.max_it=0"]),
    ("every-zero", ["run", S, "--set", "output.every=0"]),
    ("checkpoint-every-negative", ["run", S, "--set", "checkpoint.every=-1"]),
    ("checkpoint-minutes-negative", ["run", S, "--set", "checkpoint.minutes=-1"]),
    ("eps-zero", ["run", S, "--set", "model.eps=0"]),
    ("eps-negative", ["run", S, "--set", "model.eps=-1"]),
    ("degree-zero", ["run", S, "--set", "model.degree=0"]),
    ("modes-zero", ["run", S, "--set", "initial.modes=0"]),
    ("modes-huge", ["run", S, "--set", "initial.modes=100000"]),
    ("seed-negative", ["run", S, "--set", "initial.seed=-1"]),
    ("perturbation-negative", ["run", S, "--set", "initial.perturbation=-0.1"]),
    ("relax-mobility-negative", ["run", S, "--set", "model.flow=stokes", "--set", "initial.relax_mobility=-1"]),
    ("relax-mobility-without-flow", ["run", S, "--set", "initial.relax_mobility=1"]),
    ("density-length-zero", ["run", S, "--set", "model.density_length=0"]),
    ("density-unknown", ["run", S, "--set", "model.density=moving"]),
    ("dynamic-density-zero", ["run", S, "--set", "model.density=dynamic"]),
    ("dynamic-density-one", ["run", "tip-application", "--set", "model.density_value=1"]),
    ("density-diffusion-zero", ["run", "tip-application", "--set", "model.density_diffusion=0"]),
    ("density-entropy-zero", ["run", "tip-application", "--set", "model.density_entropy=0"]),
    ("density-source-unknown", ["run", "tip-application", "--set", "model.density_source=bath"]),
    ("density-source-no-rate", ["run", "tip-application", "--set", "model.density_source_rate=0"]),
    ("density-source-no-window", ["run", "global-application", "--set", "model.density_source_duration=0"]),
    ("density-with-gmres", ["run", "tip-application", "--set", "solver.linear=gmres-fprime"]),
    ("flow-unknown", ["run", S, "--set", "model.flow=navier-stokes"]),
    ("viscosity-zero", ["run", S, "--set", "model.flow=stokes", "--set", "model.viscosity=0"]),
    ("viscosity-negative", ["run", S, "--set", "model.viscosity=-1"]),
    ("walls-unknown", ["run", S, "--set", "boundary.walls=sticky"]),
    ("revolved-in-2d", ["run", S, "--set", "mesh.revolved=true"]),
    ("flow-in-3d", ["run", S, "--set", "model.flow=stokes", "--set", "geometry.coordinates=3d"]),
    ("flow-with-gmres", ["run", S, "--set", "model.flow=stokes", "--set", "solver.linear=gmres-fprime"]),
    ("flow-with-noise", ["run", S, "--set", "model.flow=stokes", "--set", "model.kT=0.01",
                         "--set", "time.adaptive=fixed"]),
    ("inextensible-without-flow", ["run", S, "--set", "model.inextensible=true"]),
    ("inextensible-with-global", ["run", S, "--set", "model.flow=stokes", "--set", "model.inextensible=true",
                                  "--set", "model.area_constraint=global"]),
    ("dilational-viscosity-zero", ["run", S, "--set", "model.dilational_viscosity=0"]),
    ("tension-negative", ["run", S, "--set", "model.tension=-0.1"]),
    ("tension-with-global", ["run", S, "--set", "model.tension=0.24", "--set", "model.area_constraint=global"]),
    ("tension-with-local", ["run", S, "--set", "model.tension=0.24", "--set", "model.area_constraint=local"]),
    ("tension-with-inextensible", ["run", S, "--set", "model.tension=0.24", "--set", "model.flow=stokes",
                                   "--set", "model.inextensible=true"]),
    ("radius-does-not-fit", ["run", S, "--set", "geometry.radius=50"]),
    ("length-below-radius", ["run", S, "--set", "geometry.length=5"]),
    ("sphere-with-reservoir", ["run", S, "--set", "geometry.shape=sphere"]),
    ("radii-without-spheres", ["run", S, "--set", "geometry.radii=[5, 5]"]),
    ("spheres-without-radii", ["run", "chain-static", "--set", "geometry.radii=[]"]),
    ("spheres-radius-negative", ["run", "chain-static", "--set", "geometry.radii=[5, -5]"]),
    ("fine-band-without-spheres", ["run", S, "--set", "geometry.fine_band=2"]),
    ("fine-band-negative", ["run", "chain-static", "--set", "geometry.fine_band=-1"]),
    ("fine-band-below-eps", ["run", "chain-static", "--set", "geometry.fine_band=0.5", "--set", "mesh.h_far=4"]),
    ("spheres-gap-overlapping", ["run", "chain-static", "--set", "geometry.gap=2"]),
    ("neck-without-spheres", ["run", S, "--set", "geometry.neck=3"]),
    ("neck-not-below-smallest-radius", ["run", "chain-static", "--set", "geometry.neck=12"]),
    ("spheres-do-not-fit", ["run", "chain-static", "--set", "geometry.domain_length=100"]),
    ("spheres-with-reservoir", ["run", "chain-static", "--set", "boundary.base=reservoir"]),
    ("gmres-block-with-local", ["run", S, "--set", "solver.linear=gmres-block",
                                "--set", "model.area_constraint=local"]),
    ("gmres-amg-with-degree-2", ["run", S, "--set", "solver.linear=gmres-amg", "--set", "model.degree=2"]),
    # mesh sizes that cannot work
    ("h-negative", ["run", S, "--set", "mesh.h=-1"]),
    ("h-zero", ["run", S, "--set", "mesh.h=0"]),
    ("h-above-h-far", ["run", S, "--set", "mesh.h=3", "--set", "mesh.h_far=1"]),
    ("h-tiny-memory", ["run", S, "--set", "mesh.h=1e-6"]),
    ("h-huge-unresolved", ["run", S, "--set", "mesh.h=100", "--set", "mesh.h_far=100"]),
    ("h-just-above-2-eps", ["run", S, "--set", "mesh.h=2.1", "--set", "mesh.h_far=4"]),
    ("h-fine-for-larger-eps-only", ["run", S, "--set", "mesh.h=1", "--set", "model.eps=0.4"]),
    ("h-far-tiny-memory", ["run", S, "--set", "mesh.h=1e-3", "--set", "mesh.h_far=1e-3"]),
    ("memory-guard-set-low", ["run", S, "--set", "mesh.max_memory_mb=100"]),
    ("memory-guard-negative", ["run", S, "--set", "mesh.max_memory_mb=-1"]),
    ("membrane-outside-fine-mesh", ["run", S, "--set", "geometry.fine_radius=10",
                                    "--set", "mesh.h_far=4"]),
    ("structured-too-fine", ["run", S, "--set", "mesh.structured=true", "--set", "mesh.h=1e-3"]),
    ("eps-1e-300", ["run", S, "--set", "model.eps=1e-300"]),
    ("degree-huge-memory", ["run", S, "--set", "model.degree=60"]),
    # scene names that would escape results/runs/ (no --out)
    ("name-dotdot-path", ["run", S, "--set", 'scene.name="../../x"']),
    ("name-empty", ["run", S, "--set", 'scene.name=""']),
    ("name-blank", ["run", S, "--set", 'scene.name="  "']),
    ("name-slash", ["run", S, "--set", 'scene.name="a/b"']),
    ("name-absolute", ["run", S, "--set", 'scene.name="/tmp/x"']),
    ("name-dotdot", ["run", S, "--set", 'scene.name=".."']),
    ("name-dot", ["run", S, "--set", 'scene.name="."']),
    ("name-hidden", ["run", S, "--set", 'scene.name=".hidden"']),
    ("name-backslash", ["run", S, "--set", 'scene.name="a\\\\b"']),
    ("name-newline", ["run", S, "--set", 'scene.name="a\\nb"']),
    ("name-escape-char", ["run", S, "--set", 'scene.name="a\\u001bb"']),
    ("name-number", ["run", S, "--set", "scene.name=1"]),
    ("description-control-char", ["run", S, "--set", 'scene.description="x\\u0007"']),
    ("show-name-escapes", ["show", S, "--set", 'scene.name="../x"']),
    # [solver.petsc]
    ("petsc-table-list", ["run", S, "--set", "solver.petsc={ksp_type=[1]}"]),
    ("petsc-table-dash", ["run", S, "--set", 'solver.petsc={"-ksp_type"="gmres"}']),
    ("petsc-table-nested", ["run", S, "--set", "solver.petsc={a={b=1}}"]),
    ("petsc-table-nan", ["run", S, "--set", "solver.petsc={snes_rtol=nan}"]),
    ("petsc-table-space", ["run", S, "--set", 'solver.petsc={"ksp type"="gmres"}']),
    ("petsc-not-a-table", ["run", S, "--set", "solver.petsc=1"]),
    # scene files
    ("toml-syntax", ["run", "{tmp}/syntax.toml"]),
    ("toml-wrong-type", ["run", "{tmp}/wrong-type.toml"]),
    ("toml-unknown-section", ["run", "{tmp}/unknown-section.toml"]),
    ("toml-section-not-table", ["run", "{tmp}/section-value.toml"]),
    ("toml-name-escapes", ["run", "{tmp}/escaping-name.toml"]),
    # the energetics scene
    ("energetics-range-reversed", ["run", "energetics", "--set", "energetics.n_range=[5,2]"]),
    ("energetics-range-float", ["run", "energetics", "--set", "energetics.n_range=[2.5,8]"]),
    ("energetics-range-length", ["run", "energetics", "--set", "energetics.n_range=[2,4,8]"]),
    ("energetics-points-1", ["run", "energetics", "--set", "energetics.n_points=1"]),
    ("energetics-spheres-0", ["run", "energetics", "--set", "energetics.n_spheres=0"]),
    ("energetics-pde-section", ["run", "energetics", "--set", "model.eps=1"]),
]

FILES = {
    "syntax.toml": "[model]\neps = 1.0\nc0 = = 0.1\n",
    "wrong-type.toml": '[model]\neps = "one"\n',
    "unknown-section.toml": "[modle]\neps = 1.0\n",
    "section-value.toml": "model = 1\n",
    "escaping-name.toml": '[scene]\nname = "../../outside"\n',
}


def test_the_table_has_at_least_80_distinct_cases():
    ids = [c[0] for c in CASES]
    argvs = [tuple(c[1]) for c in CASES]
    assert len(set(ids)) == len(ids) and len(set(argvs)) == len(argvs)
    assert len(CASES) >= 80, len(CASES)


def tree(root):
    """{relative path: file content digest or 'dir'}: what the file system holds under root."""
    out = {}
    for d, dirs, files in os.walk(root):
        for name in dirs:
            out[os.path.relpath(os.path.join(d, name), root)] = "dir"
        for name in files:
            path = os.path.join(d, name)
            with open(path, "rb") as f:
                out[os.path.relpath(path, root)] = hashlib.sha1(f.read()).hexdigest()
    return out


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """tmp/work/a/b as the current folder (a default results/runs/<name> lands inside tmp),
    the scene files of the table, and a finished-looking run folder for --restart."""
    for name, text in FILES.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "folder.toml").mkdir()
    (tmp_path / "scene.toml").write_text("[scene]\nname = \"x\"\n")
    run = tmp_path / "run"
    run.mkdir()
    (run / "scene.toml").write_text(scenes.to_toml(scenes.load(S)))
    cwd = tmp_path / "work" / "a" / "b"
    cwd.mkdir(parents=True)
    monkeypatch.chdir(cwd)
    return tmp_path


def expand(argv, tmp):
    return [a.replace("{tmp}", str(tmp)) for a in argv]


def assert_refused(code, stderr, before, after):
    lines = stderr.splitlines()
    assert code == 2, stderr
    assert len(lines) == 1 and lines[0].startswith("dolfinx_pearl: error: "), stderr
    assert "Traceback" not in stderr
    assert after == before, "the refused run changed the file system"


@pytest.mark.parametrize("argv", [c[1] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_refused_at_the_door(workdir, argv, capsys, monkeypatch):
    # refused before PETSc (and so MPI and dolfinx) is imported: importing it would fail here
    monkeypatch.setitem(sys.modules, "petsc4py", None)
    before = tree(workdir)
    code = C.main(expand(argv, workdir))
    out, err = capsys.readouterr()
    assert_refused(code, err, before, tree(workdir))
    assert out == ""


SUBPROCESS_CASES = ["unknown-key", "c0-bad-number", "fields-nested", "output-times-nan",
                    "h-tiny-memory", "h-huge-unresolved", "name-dotdot-path",
                    "petsc-flag-swallows-scene"]


@pytest.mark.parametrize("case", SUBPROCESS_CASES)
def test_bad_input_through_a_real_process(workdir, case):
    argv = expand(dict(CASES)[case], workdir)
    before = tree(workdir)
    p = cli(*argv, check=False, cwd=os.getcwd())
    assert_refused(p.returncode, p.stderr, before, tree(workdir))


@pytest.mark.parametrize("argv", [["run", S, "--set", "model.c0=nan"],       # before MPI
                                  ["run", S, "--out", "{tmp}/a-file"]])       # by rank 0
def test_bad_input_under_mpirun_is_one_line(tmp_path, argv):
    """Two ranks refuse; only rank 0 prints (before MPI it knows its rank from mpirun's env)."""
    (tmp_path / "a-file").write_text("x")
    before = tree(tmp_path)
    p = cli(*expand(argv, tmp_path), ranks=2, check=False)
    ours = [line for line in p.stderr.splitlines() if line.startswith("dolfinx_pearl")]
    assert p.returncode == 2 and len(ours) == 1 and ours[0].startswith("dolfinx_pearl: error: ")
    assert "Traceback" not in p.stderr and tree(tmp_path) == before


def test_bad_input_under_mpirun_when_rank_0_is_last():
    """The race the door must not lose: rank 0 slower than the others (Open MPI 5 killed it
    before it had printed when another rank exited non-zero first)."""
    slow_rank_0 = ('[ "${OMPI_COMM_WORLD_RANK:-$PMIX_RANK}" = 0 ] && sleep 1; '
                   f'exec {sys.executable} -m dolfinx_pearl run {S} --set model.c0=nan')
    p = subprocess.run(["mpirun", "-n", "2", "--oversubscribe", "sh", "-c", slow_rank_0],
                       capture_output=True, text=True, timeout=120, cwd=ROOT,
                       env=dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1",
                                OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1"))
    ours = [line for line in p.stderr.splitlines() if line.startswith("dolfinx_pearl")]
    assert p.returncode == 2 and len(ours) == 1 and ours[0].startswith("dolfinx_pearl: error: ")


def test_refused_before_petsc_is_imported():
    code = ("import sys\nfrom dolfinx_pearl import cli\n"
            "rc = cli.main(['run', 'tip-pearling', '--set', 'model.c0=nan'])\n"
            "assert rc == 2 and not {'petsc4py', 'mpi4py', 'dolfinx', 'gmsh'} & set(sys.modules)\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT,
                   env=dict(os.environ), capture_output=True)


# -- output folders: checked by rank 0 once MPI is up, still before anything is written ------

def _folder_cases(tmp):
    blocker = tmp / "a-file"
    blocker.write_text("x")
    full = tmp / "full"
    full.mkdir()
    (full / "mine.txt").write_text("keep me")
    no_ckpt = tmp / "no-checkpoint"
    no_ckpt.mkdir()
    (no_ckpt / "scene.toml").write_text(scenes.to_toml(scenes.load(S)))
    return {
        "out-is-a-file": ["run", S, "--out", blocker],
        "out-under-a-file": ["run", S, "--out", blocker / "sub"],
        "out-not-empty": ["run", S, "--out", full],
        # PETSc is up by then: the option it never used must not be listed after the line
        "out-not-empty-with-a-petsc-option": ["run", S, "--out", full, "-ksp_rtol", "1e-6"],
        "restart-without-checkpoint": ["run", "--restart", no_ckpt],
    }


@pytest.mark.parametrize("case", ["out-is-a-file", "out-under-a-file", "out-not-empty",
                                  "out-not-empty-with-a-petsc-option", "restart-without-checkpoint"])
def test_output_folder_refused_and_left_as_it_was(tmp_path, case):
    argv = _folder_cases(tmp_path)[case]
    before = tree(tmp_path)
    p = cli(*argv, check=False)
    assert_refused(p.returncode, p.stderr, before, tree(tmp_path))
    assert p.stdout == ""  # nor anything on stdout (PETSc >= 3.19 lists unused options there)


def test_folder_in_use_is_refused_and_keeps_its_lock(tmp_path):
    """Another run holds the folder: refused, and neither its lock nor its files are touched."""
    out = tmp_path / "busy"
    out.mkdir()
    with open(out / ".run.lock", "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        before = tree(tmp_path)
        p = cli("run", S, "--out", out, "--overwrite", "--set", "time.t_end=0", check=False)
        assert_refused(p.returncode, p.stderr, before, tree(tmp_path))
        assert "in use by another run" in p.stderr


def test_a_lock_left_by_a_refusal_is_removed(tmp_path):
    """The lock is taken before the folder is (re)checked; when that check refuses (here: the
    folder filled after the CLI looked), what the lock created is removed again."""
    code = f"""
import pathlib
from mpi4py import MPI
from dolfinx_pearl import locks, output
out = pathlib.Path({str(tmp_path / 'new' / 'run')!r})
lock = locks.FolderLock(MPI.COMM_WORLD, out).acquire()
assert (out / output.LOCK_NAME).exists()
lock.abandon()
assert not out.parent.exists()
"""
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT,
                   env=dict(os.environ), capture_output=True)
    assert tree(tmp_path) == {}


# -- PETSc options and the scene name -----------------------------------------------------

@pytest.mark.parametrize("argv, cli_args, petsc_args", [
    (["run", "onset", "-snes_converged_reason"], ["run", "onset"], ["-snes_converged_reason"]),
    (["run", "onset", "-ksp_type", "gmres"], ["run", "onset"], ["-ksp_type", "gmres"]),
    (["run", "-ksp_type", "gmres", "onset"], ["run", "onset"], ["-ksp_type", "gmres"]),
    (["-pc_type", "lu"], [], ["-pc_type", "lu"]),
    (["run", "onset", "--out", "x", "-snes_monitor", "onset"], ["run", "onset", "--out", "x"],
     ["-snes_monitor", "onset"]),
])
def test_petsc_values_are_never_the_scene(argv, cli_args, petsc_args):
    assert C._split_petsc(argv) == (cli_args, petsc_args)


# -- mesh estimate against gmsh ------------------------------------------------------------

@pytest.mark.parametrize("scene, sets", [
    (S, ["mesh.h=2.0", "mesh.h_far=4.0"]),
    (S, ["mesh.h=1.0"]),
    (S, ["mesh.h=0.5"]),
    (S, ["mesh.h=1.0", "mesh.h_far=1.0"]),
    ("inhomogeneous", ["mesh.h=1.0", "mesh.h_far=3.0"]),
    (S, ["mesh.h=1.0", "mesh.structured=true"]),
    (S, ["geometry.shape=sphere", "boundary.base=closed", "geometry.radius=10",
         "geometry.domain_length=40", "geometry.domain_radius=20", "mesh.h=0.5"]),
    (S, ["mesh.h=1.0", 'geometry.coordinates="3d"', "mesh.revolved=true"]),
])
def test_node_estimate_matches_gmsh(scene, sets):
    """The guard's node count (no gmsh) is within 15 % of the mesh gmsh makes."""
    gmsh = pytest.importorskip("gmsh")
    from dolfinx_pearl import domain
    p = scenes.load(scene, sets)
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("estimate")
        coordinates.of_scene(p).build_gmsh(gmsh.model, domain.domains, p)
        nodes = len(gmsh.model.mesh.getNodes()[0])
    finally:
        gmsh.finalize()
    estimate = scenes.estimate_nodes(p)
    assert 1 / 1.15 < estimate / nodes < 1.15, (estimate, nodes)


def test_every_shipped_and_studied_setup_passes_the_guard():
    """The resolution rule h <= 2 eps admits the shipped scenes, the paper's h = eps and the
    coarsest case of the stability study (h = 2 eps, results/stability/)."""
    for name in scenes.available():
        scenes.load(name)
    scenes.load(S, ["mesh.h=1.0"])
    study = ROOT / "results" / "stability" / "scene.toml"
    scenes.load(study, ["mesh.h=2.0", "mesh.h_far=2.0"])
    scenes.load(study, ["geometry.radius=3.0", "geometry.domain_radius=8.0"])  # the thin tube
    # and the guard can be overridden
    p = scenes.load(S, ["mesh.h=0.01", "mesh.max_memory_mb=1e9"])
    assert p.mesh.h == 0.01


# -- the sweep ----------------------------------------------------------------------------

def sweep(*args, cwd):
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "dolfinx_pearl.sweep", *map(str, args)],
                          capture_output=True, text=True, env=env, cwd=cwd, timeout=120)


@pytest.mark.parametrize("args, fragment", [
    (["model.nope", "1", "2"], "unknown key 'model.nope'"),
    (["mesh.h", "1.0", "abc"], "mesh.h must be a number"),
    (["model.c0", "0.5/lambda", "1e/lambda"], "model.c0 must be a number"),
    (["mesh.h", "1.0", "--grid", "model.eps", "1.0", "0"], "model.eps must be > 0"),
    (["mesh.h", "1.0", "--", "--set", "time.dt=-1"], "time.dt must be > 0"),
    (["mesh.h", "1.0", "--", "--out", "elsewhere"], "cannot contain --out"),
    (["mesh.h", "1.0", "--", "stray-word"], "unrecognized arguments: stray-word"),
    (["model.eps", "1.0", "--grid", "time.scheme", "be", "rk4"], "time.scheme must be one of"),
])
def test_sweep_checks_every_planned_run_first(tmp_path, args, fragment):
    """Before: an unknown key exited 1 with an empty stderr and rows marked pending."""
    out = tmp_path / "sweep"
    before = tree(tmp_path)
    p = sweep(S, "--out", out, *args, cwd=tmp_path)
    assert_refused(p.returncode, p.stderr, before, tree(tmp_path))
    assert fragment in p.stderr and not out.exists()
