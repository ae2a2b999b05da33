"""Shared helpers: run the CLI in a subprocess (serial or under mpirun) and read its outputs."""
import csv
import json
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent


def pytest_configure(config):
    config.addinivalue_line("markers", "mpi: run under mpirun -n 2 (./run.sh test does)")


def cli(*args, ranks=1, check=True, timeout=600, cwd=None):
    """python -m dolfinx_pearl ARGS, returning the CompletedProcess."""
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1",
               OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "dolfinx_pearl", *map(str, args)]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), "--oversubscribe"] + cmd
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout, cwd=cwd or ROOT)
    if check and p.returncode != 0:
        raise AssertionError(f"exit {p.returncode}\nstdout:\n{p.stdout[-3000:]}\nstderr:\n{p.stderr[-3000:]}")
    return p


def summary(out):
    return json.loads((pathlib.Path(out) / "summary.json").read_text())


def history(out):
    with open(pathlib.Path(out) / "history.csv") as f:
        return list(csv.DictReader(f))


def stored_frames(out, field="phi"):
    """Every stored step of ``field`` as runio Frames (each on the mesh it was written on)."""
    from dolfinx_pearl import runio
    return list(runio.RunOutput(out).frames(field))


SPHERE = """
[scene]
name = "small-sphere"
[geometry]
shape = "sphere"
radius = 6.0
domain_length = 20.0
domain_radius = 10.0
[mesh]
h = 0.5
h_far = 1.0
[model]
eps = 1.0
c0 = 0.1
[time]
t_end = 20.0
dt = 0.5
"""


@pytest.fixture
def sphere_scene(tmp_path):
    f = tmp_path / "sphere.toml"
    f.write_text(SPHERE)
    return f


# A capped tube with a reservoir base that pearls (two pearls, first neck pinched) in ~6 s:
# the finished run that the analyze and ParaView tests read.  Every 3rd step is stored, so the
# stored times are a strict subset of history.csv (plus the last step).
TINY_TUBE = """
[scene]
name = "tiny-tube"
[geometry]
shape = "tube"
radius = 5.0
length = 50.0
domain_length = 60.0
domain_radius = 14.0
fine_radius = 9.0
[mesh]
h = 1.0
h_far = 2.0
[model]
eps = 1.0
c0 = "0.68/lambda"
[boundary]
base = "reservoir"
[time]
t_end = 2.0e4
dt = 1.0
dt_max = 2.0e3
[output]
every = 3
progress = false
"""


def short_tube(name, time_section, model="", output=""):
    """A shorter capped tube than TINY_TUBE (30 long, reservoir base: Dirichlet dofs split off,
    no pearl analysis), with the caller's name and [time] section (and more [model] and [output]
    lines): the linear-solver tests' case."""
    return f"""
[scene]
name = "{name}"
[geometry]
shape = "tube"
radius = 5.0
length = 30.0
domain_length = 40.0
domain_radius = 10.0
fine_radius = 8.0
[mesh]
h = 1.0
h_far = 2.0
[model]
eps = 1.0
c0 = "0.68/lambda"
{model.strip()}
[boundary]
base = "reservoir"
[time]
{time_section.strip()}
[output]
progress = false
pearls = false
{output.strip()}
"""


def finished_run(tmp_path_factory, name, scene_text):
    """Folder of a finished serial run of the scene SCENE_TEXT, in a fresh temporary folder."""
    base = tmp_path_factory.mktemp(name)
    scene = base / f"{name}.toml"
    scene.write_text(scene_text)
    cli("run", scene, "--out", base / "run")
    return base / "run"


@pytest.fixture(scope="session")
def tiny_tube_run(tmp_path_factory):
    """Folder of a finished TINY_TUBE run (serial), shared by the whole session: read only."""
    return finished_run(tmp_path_factory, "tiny-tube", TINY_TUBE)


# A capped tube in the quarter domain (1 160 vertices, 3 480 unknowns): ~15 s serial.
TINY_TUBE_3D = """
[scene]
name = "tiny-tube-3d"
[geometry]
coordinates = "3d"
symmetry = "quarter"
shape = "tube"
radius = 4.0
length = 16.0
domain_length = 20.0
domain_radius = 8.0
[mesh]
h = 1.0
h_far = 2.0
[model]
eps = 1.0
c0 = "0.68/lambda"
[boundary]
base = "reservoir"
[initial]
perturbation = 0.1
[time]
t_end = 100.0
dt = 1.0
[output]
progress = false
"""


@pytest.fixture(scope="session")
def tiny_tube_3d(tmp_path_factory):
    """Folder of a finished TINY_TUBE_3D run (serial), shared by the whole session: read only."""
    return finished_run(tmp_path_factory, "tiny-tube-3d", TINY_TUBE_3D)


# The short capped tube of short_tube in a Stokes fluid, its velocity stored: the capped end
# relaxing and the tube starting to pearl drive a flow (the ParaView flow renderer's case).
TINY_FLOW = short_tube("tiny-flow", 't_end = 20.0\ndt = 5.0\ndt_max = 5.0\nadaptive = "fixed"',
                       model='flow = "stokes"', output='fields = ["phi", "velocity"]\nevery = 2')


@pytest.fixture(scope="session")
def tiny_flow_run(tmp_path_factory):
    """Folder of a finished TINY_FLOW run (serial), shared by the whole session: read only."""
    return finished_run(tmp_path_factory, "tiny-flow", TINY_FLOW)
