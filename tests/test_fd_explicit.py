"""The explicit finite-difference reference solver (dolfinx_pearl/fd_explicit.py).

(a) it agrees with the FEM solver on a small closed sphere, within a difference that shrinks
    at second order under refinement (the two are different O(h^2) discretisations of one
    equation: a cell-centred lattice and lumped P1 on a vertex-centred structured mesh);
(b) it conserves the enclosed volume exactly (flux form) on a closed domain;
(c) it blows up at 1.5x the stability limit measured here by bisection and stays bounded at
    0.7x, and that limit lies where the linearised (von Neumann) analysis puts it.
"""
import math

import numpy as np
import pytest

from conftest import cli, summary
from dolfinx_pearl import analysis, compare, scenes
from dolfinx_pearl.fd_explicit import FDExplicit, bisect_dt_max, main as fd_main

SPHERE = ["geometry.shape=sphere", "geometry.radius=4", "geometry.domain_length=14",
          "geometry.domain_radius=7", "boundary.base=closed", "model.eps=1", "model.c0=0.1"]
T_END = 0.25


def sphere_scene():
    return scenes.load("tip-pearling", SPHERE)


def equator_radius(points, cells, phi):
    return float(analysis.membrane_profile(points, phi, z_bins=np.array([0.0]), cells=cells).r[0])


def fd_state(h):
    sim = FDExplicit(sphere_scene(), h)
    res = sim.run(t_end=T_END, dt=0.9 * sim.linear_dt_bound())
    assert res["status"] == "completed" and abs(res["t"] - T_END) < 1e-12
    first, last = res["history"][0], res["history"][-1]
    return dict(energy0=first["energy_helfrich"], energy=last["energy_helfrich"],
                area=last["area"], volume=last["volume"], radius=equator_radius(sim.points, sim.cells(), sim.phi.ravel()))


def fem_state(tmp_path, h):
    out = tmp_path / f"fem{h}"
    sets = SPHERE + [f"mesh.h={h}", f"mesh.h_far={h}", "mesh.structured=true",
                     f"time.t_end={T_END}", "time.dt=0.0125", "time.dt_min=0.0125",
                     "time.dt_max=0.0125", "output.every=100000", "output.progress=false",
                     "initial.relax=0"]  # both start from the sampled tanh
    cli("run", "tip-pearling", "--out", out, *[a for s in sets for a in ("--set", s)])
    s = summary(out)
    points, cells, phi, t = compare.read_run_phi(out)
    assert abs(t - T_END) < 1e-9
    return dict(energy0=s["energy_helfrich_initial"], energy=s["energy_helfrich"],
                area=s["area"], volume=s["volume"], radius=equator_radius(points, cells, phi))


def test_fd_agrees_with_fem_and_the_difference_converges(tmp_path):
    diff = {}
    for h in (1.0, 0.5):
        fd, fem = fd_state(h), fem_state(tmp_path, h)
        assert fd["energy"] < fd["energy0"] and fem["energy"] < fem["energy0"]
        diff[h] = dict(energy0=abs(fd["energy0"] / fem["energy0"] - 1),
                       energy=abs(fd["energy"] / fem["energy"] - 1),
                       area=abs(fd["area"] / fem["area"] - 1),
                       volume=abs(fd["volume"] / fem["volume"] - 1),
                       radius=abs(fd["radius"] - fem["radius"]))
    # Shape: the difference is discretisation error, halving h cuts it by well over 2x
    # (measured: 4x in volume, 6x in the radius), and at h = eps/2 it is a small part of h.
    for key in ("volume", "radius"):
        assert diff[0.5][key] < 0.5 * diff[1.0][key], (key, diff)
    assert diff[0.5]["volume"] < 5e-3 and diff[0.5]["radius"] < 0.05 * 0.5, diff
    assert diff[0.5]["area"] < 5e-3, diff  # the reported membrane area, same definition
    # Energy: at h = eps and eps/2 the energy of either discretisation is far from converged
    # (results/oracles: +32 % at h = eps), so no order is expected between them.  But the sampled
    # initial profile's energies differ by ~3 % at h = eps/2 and the same dynamics take both to
    # the same relaxed state: at t_end they agree to 0.5 % (measured 0.3 %), several times
    # better than at t = 0 -- a wrong sign, mobility or C0 would not.
    assert diff[0.5]["energy"] < 5e-3 and diff[0.5]["energy"] < 0.3 * diff[0.5]["energy0"], diff


def test_volume_and_moment_conserved_exactly():
    sim = FDExplicit(sphere_scene(), 1.0)
    res = sim.run(t_end=2.0, dt=0.9 * sim.linear_dt_bound(), record_every=200)
    h = res["history"]
    v0, m0 = h[0]["volume"], h[0]["moment"]
    assert h[-1]["energy_helfrich"] < h[0]["energy_helfrich"]  # something happened
    assert max(abs(r["volume"] / v0 - 1) for r in h) < 1e-13
    assert max(abs(r["moment"] - m0) for r in h) < 1e-12 * np.sum(sim.r) * sim.nz


def test_blows_up_above_the_measured_limit_and_not_below():
    p = sphere_scene()
    n = 2000
    stable, unstable, evals = bisect_dt_max(p, 1.0, n_steps=n, rtol=0.02)
    assert stable < unstable and any(not ok for _, ok in evals)
    sim = FDExplicit(p, 1.0)
    # The linearised bound (about phi = -1 / +1) holds for an unbounded bulk phase; the bulk
    # regions of this 14 x 7 box are a few cells wide, which confines the fastest mode and
    # makes the real limit larger (measured here 1.4x; on 40 x 16 and larger lattices 1.12x
    # down to 1.005x, results/fd-stability).  The limit is never below the bound.
    lo_bound, hi_bound = sim.linear_dt_bound(phase=-1.0), sim.linear_dt_bound(phase=+1.0)
    assert 0.95 * lo_bound < stable < 1.6 * hi_bound, (stable, lo_bound, hi_bound)

    blowing = FDExplicit(p, 1.0, noise=1e-10)
    above = blowing.run(dt=1.5 * stable, n_steps=n)
    assert above["status"] == "blew_up" and "blew up" in above["message"]
    assert above["steps"] < n and all(math.isfinite(r["energy_helfrich"]) for r in above["history"])
    assert np.all(np.isfinite(blowing.phi))  # the last good state, not NaN

    below = FDExplicit(p, 1.0, noise=1e-10).run(dt=0.7 * stable, n_steps=3 * n)
    assert below["status"] == "completed" and below["history"][-1]["max_abs_phi"] < 1.2


def test_cli_runs_and_rejects_bad_lattice(tmp_path, capsys):
    sets = [a for s in SPHERE for a in ("--set", s)]
    assert fd_main(["tip-pearling", *sets, "--t-end", "0.05", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "history.csv").is_file() and (tmp_path / "summary.json").is_file()
    assert fd_main(["tip-pearling", *sets, "--h", "0.3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dolfinx_pearl: error:") and "multiple" in err[0]


@pytest.mark.parametrize("bad, expect", [(["--set", "model.area_constraint=global"], "not implemented"),
                                         (["--set", "model.eps=-1"], "must be > 0"),
                                         (["--dt", "fast"], "invalid float value")])
def test_bad_input_is_one_line_exit_2(bad, expect, capsys):
    with pytest.raises(SystemExit) if bad[0] == "--dt" else _no_exit() as e:
        code = fd_main(["tip-pearling", *[a for s in SPHERE for a in ("--set", s)], *bad])
    assert (e.value.code if bad[0] == "--dt" else code) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dolfinx_pearl: error:") and expect in err[0], err


def test_reservoir_base_holds_the_profile():
    p = scenes.load("tip-pearling", ["geometry.radius=5", "geometry.length=20",
                                     "geometry.domain_length=30", "geometry.domain_radius=12"])
    assert p.boundary.base == "reservoir"
    sim = FDExplicit(p, 1.0)
    res = sim.run(t_end=5.0, dt=0.9 * sim.linear_dt_bound())
    assert res["status"] == "completed"
    # the first column sits h/2 from the held face: it stays at the (z-invariant) tube profile,
    # up to the sampled tanh relaxing to the lattice's own profile (~0.02 at h = eps)
    assert np.max(np.abs(sim.phi[0] - sim.phi_base)) < 5e-2
    # and lipid crosses the base: the enclosed volume is not conserved, unlike a closed base
    h = res["history"]
    assert abs(h[-1]["volume"] / h[0]["volume"] - 1) > 1e-9


class _no_exit:
    value = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
