"""Layers you can see: the modules that need no dolfinx load none of dolfinx, ufl, petsc4py,
mpi4py or gmsh, neither when imported nor when used, checked in a fresh interpreter; compat.py is
the only module that knows the dolfinx version; and no function of the package is over ~80 lines
unless a comment says why."""
import ast
import json
import pathlib
import re
import subprocess
import sys

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parent.parent / "dolfinx_pearl"
FORBIDDEN = ("dolfinx", "ufl", "petsc4py", "mpi4py", "gmsh", "basix", "ffcx")
# scenes, numerics and readers of run output; cli and sweep check bad input before any of them
DOLFINX_FREE = ("scenes", "coordinates", "partition", "shapes", "timeint", "analysis", "energetics",
                "fd_explicit", "runio", "sentinel", "plots", "postprocess", "compare", "resume",
                "sweep", "cli", "counter_normals", "tube_modes")

# Imports each module in turn, then uses the numpy-only ones a little (the FD reference from
# a scene, a picture), and reports after each which forbidden packages sys.modules holds: the
# interpreter starts clean, so the first module after which one appears is the one that loads it.
PROBE = """
import importlib, json, sys
forbidden = set(sys.argv[1].split(","))
def loaded():
    return sorted(forbidden & {name.split(".")[0] for name in sys.modules})
report = {}
for name in sys.argv[2].split(","):
    importlib.import_module("dolfinx_pearl." + name)
    report["import " + name] = loaded()
if "fd_explicit" in sys.argv[2]:
    import numpy as np
    from dolfinx_pearl import fd_explicit, plots, scenes
    p = scenes.load("tip-pearling", ["geometry.shape=sphere", "geometry.radius=4",
        "geometry.domain_length=14", "geometry.domain_radius=7", "boundary.base=closed"])
    sim = fd_explicit.FDExplicit(p, 1.0)
    sim.run(n_steps=3, dt=0.5 * sim.linear_dt_bound())
    sim.profile()
    plots.plot_shape(sys.argv[3], sim.points, sim.phi.ravel(), "probe")
    report["use fd_explicit, plots"] = loaded()
print(json.dumps(report))
"""


def probe(modules, tmp_path):
    out = subprocess.run([sys.executable, "-c", PROBE, ",".join(FORBIDDEN), ",".join(modules),
                          str(tmp_path / "shape.png")],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.splitlines()[-1])


def test_dolfinx_free_modules_load_no_fem_library_when_imported_or_used(tmp_path):
    report = probe(DOLFINX_FREE, tmp_path)
    assert set(report) == {f"import {m}" for m in DOLFINX_FREE} | {"use fd_explicit, plots"}
    assert {step: libs for step, libs in report.items() if libs} == {}
    assert (tmp_path / "shape.png").stat().st_size > 0  # the use really ran


def test_the_probe_sees_a_module_that_loads_dolfinx(tmp_path):
    """The check above can fail: the FEM model, imported the same way, shows dolfinx at once."""
    report = probe(["scenes", "model"], tmp_path)
    assert report["import scenes"] == []
    assert {"dolfinx", "ufl", "petsc4py", "gmsh"} <= set(report["import model"])


VERSION_KNOWLEDGE = re.compile(r"__version__|DOLFINX_VERSION|compat\.LEGACY")


@pytest.mark.parametrize("source", sorted(p.name for p in PACKAGE.glob("*.py") if p.name != "compat.py"))
def test_only_compat_knows_the_dolfinx_version(source):
    hits = [f"{source}:{n}: {line.strip()}"
            for n, line in enumerate((PACKAGE / source).read_text().splitlines(), 1)
            if VERSION_KNOWLEDGE.search(line)]
    assert hits == []


MAX_FUNCTION_LINES = 80
LONG_REASON = re.compile(r"^\s*# long: \S")


def long_functions(source_text, name):
    """``file:function (n lines)`` of every function over MAX_FUNCTION_LINES (def line to last
    line) not preceded, just above its def or decorators, by a ``# long: <why>`` comment."""
    lines = source_text.splitlines()
    out = []
    for node in ast.walk(ast.parse(source_text)):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        n = node.end_lineno - node.lineno + 1
        first = min([node.lineno] + [d.lineno for d in node.decorator_list])
        above = lines[first - 2] if first >= 2 else ""
        if n > MAX_FUNCTION_LINES and not LONG_REASON.match(above):
            out.append(f"{name}:{node.name} ({n} lines)")
    return out


def test_no_function_over_80_lines_without_a_reason():
    found = [hit for source in sorted(PACKAGE.rglob("*.py"))
             for hit in long_functions(source.read_text(), source.relative_to(PACKAGE).as_posix())]
    assert found == []


def test_the_length_check_sees_a_long_function_and_reads_its_reason():
    body = "".join(f"    x = {k}\n" for k in range(MAX_FUNCTION_LINES))
    long_one = "def f():\n" + body
    assert long_functions(long_one, "m.py") == [f"m.py:f ({MAX_FUNCTION_LINES + 1} lines)"]
    assert long_functions("# long: one table, read top to bottom\n" + long_one, "m.py") == []
    assert long_functions("def f():\n" + body[:-len("    x = 79\n")], "m.py") == []
