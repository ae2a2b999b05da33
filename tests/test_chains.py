"""Prepared chains of spheres (geometry.shape = "spheres"), the phase-field side of Fig. 4's
energy argument: each sphere's energy against the sharp interface 8 pi (1 - C0 R/2)^2, and a
chain's energy against the sum of the same spheres run alone (separated spheres do not interact:
an independent computation on other meshes)."""
import math

import pytest

from conftest import cli, summary

EPS, H = 0.5, 0.25    # eps/R = 0.1 for the smaller sphere, h = eps/2
ROOM = 6 * EPS        # sphere to wall: a no-flux wall closer than ~5 eps bends the profile's tail
RADII = (5.0, 7.0)
C0 = 0.1              # 1/length: C0 R/2 = 0.25, 0.35 (energies far from 0, as in results/oracles/)


def _sets(radii):
    length = 2 * sum(radii) + 4.0 * (len(radii) - 1) + 2 * ROOM
    return [f"geometry.radii={list(radii)}", "geometry.gap=4", f"geometry.domain_length={length}",
            f"geometry.domain_radius={max(radii) + ROOM}", f"geometry.fine_margin={4 * EPS}",
            f"model.eps={EPS}", f"model.c0={C0}", f"mesh.h={H}", "mesh.h_far=0.5"]


def _run(tmp_path, name, radii, extra=()):
    out = tmp_path / name
    cli("run", "chain-static", "--out", out, *[a for s in [*_sets(radii), *extra] for a in ("--set", s)])
    return summary(out)


@pytest.fixture(scope="module")
def chain_and_spheres(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("chains")
    return _run(tmp, "chain", RADII), [_run(tmp, f"alone{R:g}", [R]) for R in RADII]


def test_chain_energy_is_the_sum_of_its_spheres_run_alone(chain_and_spheres):
    chain, alone = chain_and_spheres
    total = sum(s["energy_helfrich"] for s in alone)
    assert chain["status"] == "completed" and chain["steps"] == 0
    assert abs(chain["energy_helfrich"] / total - 1) < 2e-3, (chain["energy_helfrich"], total)


def test_chain_against_the_sharp_interface(chain_and_spheres):
    """Energy within 4 % (h = eps/2, eps/R <= 0.1: the sphere oracle's -3.1 %, results/oracles/);
    the diffuse volume int (1 - phi)/2 of a tanh profile is the sphere's plus 4 pi R <x^2>, with
    <x^2> = pi^2 eps^2 / 6 the variance of the profile's sech^2 derivative (+4.9 % at eps/R = 0.1);
    lambda = V/A of the spheres as derived."""
    chain, _ = chain_and_spheres
    sharp = sum(8 * math.pi * (1 - C0 * R / 2) ** 2 for R in RADII)
    volume = sum(4 / 3 * math.pi * (R ** 3 + 3 * R * math.pi ** 2 * EPS ** 2 / 6) for R in RADII)
    print("chain", chain["energy_helfrich"], sharp, chain["volume"] / volume - 1)
    assert abs(chain["energy_helfrich"] / sharp - 1) < 0.04
    assert abs(chain["volume"] / volume - 1) < 5e-3
    assert chain["parameters"]["derived"]["lambda"] == pytest.approx(
        sum(R ** 3 for R in RADII) / (3 * sum(R ** 2 for R in RADII)))


def test_fine_band_agrees_with_the_boxes(chain_and_spheres, tmp_path):
    """geometry.fine_band (the mesh fine only within 4 eps of the membrane) gives the box mesh's
    energy, area and volume (another mesh: the same 2e-3 as the sum of spheres) with fewer
    unknowns."""
    chain, _ = chain_and_spheres
    band = _run(tmp_path, "band", RADII, [f"geometry.fine_band={4 * EPS}"])
    print("band", band["energy_helfrich"], chain["energy_helfrich"], band["unknowns_total"], chain["unknowns_total"])
    for key in ("energy_helfrich", "area", "volume"):
        assert abs(band[key] / chain[key] - 1) < 2e-3, (key, band[key], chain[key])
    assert band["unknowns_total"] < chain["unknowns_total"]


def test_fine_band_node_estimate_matches_gmsh():
    """The memory guard's node count for a band mesh (scenes.estimate_nodes) is within 15 % of
    gmsh's."""
    gmsh = pytest.importorskip("gmsh")
    from dolfinx_pearl import domain, scenes
    from dolfinx_pearl.shapes import chain_centres
    p = scenes.load("chain-static", ["geometry.radii=[12.0, 10.0]", "geometry.domain_length=64",
                                     "geometry.fine_band=2", "model.eps=0.5", "mesh.h=0.25"])
    g, m = p.geometry, p.mesh
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("band")
        domain.domains.spheres(gmsh.model, chain_centres(g.radii, g.gap), g.radii, g.domain_length / 2,
                               g.domain_radius, m.h, m.h_far, g.fine_margin, fine_band=g.fine_band)
        nodes = len(gmsh.model.mesh.getNodes()[0])
    finally:
        gmsh.finalize()
    assert 1 / 1.15 < scenes.estimate_nodes(p) / nodes < 1.15, (scenes.estimate_nodes(p), nodes)


def test_neck_joins_neighbours_in_a_circle_of_that_radius():
    """geometry.neck: neighbouring spheres overlap so that both surfaces pass through the circle
    r = neck in one plane (the signed distance of the union is 0 there and negative on the axis
    between them), the chain's extent is centred on z = 0, and neck = 0 keeps the gap layout."""
    import numpy as np
    from dolfinx_pearl.coordinates import AXISYMMETRIC
    from dolfinx_pearl.shapes import chain_centres, chain_distance, chain_length
    radii, a = [12.0, 7.0, 9.0], 3.0
    c = chain_centres(radii, 8.0, a)
    d = chain_distance(c, radii, AXISYMMETRIC)
    for (z0, R0), (z1, R1) in zip(zip(c, radii), zip(c[1:], radii[1:])):
        zp = z0 + math.sqrt(R0 ** 2 - a ** 2)
        assert zp == pytest.approx(z1 - math.sqrt(R1 ** 2 - a ** 2), abs=1e-12)
        ring = d(np.array([[zp], [a], [0.0]]))[0]
        inner = d(np.array([[zp], [0.5 * a], [0.0]]))[0]
        assert abs(ring) < 1e-12 and inner < 0
    assert c[0] - radii[0] == pytest.approx(-(c[-1] + radii[-1]), abs=1e-12)
    assert chain_length(radii, 8.0, a) == pytest.approx(c[-1] + radii[-1] - c[0] + radii[0])
    assert chain_centres(radii, 8.0) == pytest.approx([-24.0, 3.0, 27.0])   # 2*28 + 16 = 72 long
    assert chain_length(radii, 8.0) == pytest.approx(72.0)
