"""The installed package: found from any working directory, `dolfinx-pearl` beside `python -m
dolfinx_pearl`, geometry/ scripts still run on their own, and nothing edits sys.path."""
import os
import pathlib
import re
import subprocess
import sys

from conftest import ROOT, cli, summary


def _outside_tree_env():
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def test_console_command_and_module_agree_from_another_directory(tmp_path):
    command = pathlib.Path(sys.executable).parent / "dolfinx-pearl"
    assert command.is_file(), "dolfinx-pearl not installed beside the venv's python (run.sh installs it)"
    via_module = subprocess.run([sys.executable, "-m", "dolfinx_pearl", "list"], cwd=tmp_path,
                                env=_outside_tree_env(), capture_output=True, text=True)
    via_command = subprocess.run([str(command), "list"], cwd=tmp_path, env=_outside_tree_env(),
                                 capture_output=True, text=True)
    assert via_module.returncode == 0 and via_command.returncode == 0, via_module.stderr + via_command.stderr
    assert via_module.stdout == via_command.stdout
    assert re.search(r"^tip-pearling\s", via_module.stdout, re.M)  # the scene TOMLs are found


def test_run_from_another_directory_finds_geometry(tmp_path):
    """A mesh is built (geometry/domains.py found by the package) with the cwd outside the tree."""
    cli("run", "tip-pearling", "--out", tmp_path / "run", "--set", "geometry.radius=5",
        "--set", "geometry.length=20", "--set", "geometry.domain_length=30",
        "--set", "geometry.domain_radius=10", "--set", "mesh.h=1", "--set", "mesh.h_far=2",
        "--set", "time.t_end=0", cwd=tmp_path)
    s = summary(tmp_path / "run")
    assert s["status"] == "completed" and s["unknowns_total"] > 0


def test_geometry_script_runs_on_its_own(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "geometry" / "domains.py"), "--help"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert p.returncode == 0 and "tube" in p.stdout, p.stderr


def test_no_sys_path_or_pythonpath_edits_in_the_tree():
    """The package is installed: no script or test puts the tree on sys.path by hand."""
    edits = re.compile(r"sys\.path\.(insert|append)|PYTHONPATH=")
    offenders = [f"{f.relative_to(ROOT)}:{i}" for f in [*ROOT.glob("*.sh"), *ROOT.glob("results/**/*.py"),
                                                        *ROOT.glob("results/**/*.sh"), *ROOT.glob("tests/*.py"),
                                                        *ROOT.glob("dolfinx_pearl/**/*.py")]
                 if f.name != "test_package.py"
                 for i, line in enumerate(f.read_text().splitlines(), 1) if edits.search(line)]
    assert offenders == []


def test_form_compiler_build_log_hidden_unless_verbose(tmp_path):
    """A first run (an empty form cache: every form is compiled) prints no compiler commands;
    ``-v`` shows them (cffi's distutils logger resets the root level, so a level would not hold)."""
    args = [sys.executable, "-m", "dolfinx_pearl", "run", "tip-pearling", "--set", "geometry.radius=5",
            "--set", "geometry.length=20", "--set", "geometry.domain_length=30",
            "--set", "geometry.domain_radius=10", "--set", "mesh.h=1", "--set", "mesh.h_far=2",
            "--set", "time.t_end=0", "--set", "initial.relax=0"]
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"))
    quiet = subprocess.run(args + ["--out", tmp_path / "quiet"], env=env, capture_output=True, text=True)
    assert quiet.returncode == 0, quiet.stderr[-2000:]
    assert any((tmp_path / "cache").rglob("*.so")), "nothing was compiled: the test proves nothing"
    assert not re.search(r"^INFO|gcc ", quiet.stdout + quiet.stderr, re.M), quiet.stderr[-2000:]
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache-2")
    loud = subprocess.run(args + ["--out", tmp_path / "loud", "-v"], env=env, capture_output=True, text=True)
    assert loud.returncode == 0, loud.stderr[-2000:]
    # dolfinx 0.5's ffcx builds with cffi verbose, which logs each command at INFO; 0.9's logs
    # none, so there -v has nothing to show
    from dolfinx_pearl import compat
    assert bool(re.search(r"^INFO", loud.stderr, re.M)) == compat.LEGACY, loud.stderr[-2000:]
