"""geometry.coordinates = "3d": the coordinates object, the azimuthally averaged profile on a
tetrahedral mesh against the analytic shape, the door's refusals, the sphere's energy against
the sharp-interface oracle, a small tube run read back from its files, the block solver against
LU on it, and the same run on two ranks against serial."""
import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from conftest import TINY_TUBE_3D, cli, history, stored_frames, summary
from dolfinx_pearl import analysis, coordinates, scenes

QUARTER, FULL = coordinates.Cartesian3D("quarter"), coordinates.Cartesian3D("full")


def box_tets(lo, hi, n):
    """A structured tetrahedral mesh of the box [lo, hi] with n cells per side (6 per cube,
    the Kuhn split): (points (N, 3), cells (M, 4))."""
    axes = [np.linspace(a, b, k + 1) for a, b, k in zip(lo, hi, n)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    index = np.arange(len(grid)).reshape([k + 1 for k in n])
    corner = index[:-1, :-1, :-1].ravel()
    stride = np.array([(n[1] + 1) * (n[2] + 1), n[2] + 1, 1])
    cells = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        path = [corner]
        for axis in perm:  # walk from the cube's corner to the opposite one, one axis at a time
            path.append(path[-1] + stride[axis])
        cells.append(np.column_stack(path))
    return grid, np.concatenate(cells)


def test_cartesian3d_axis_radius_and_weights():
    x = np.array([[3.0, 0.0], [4.0, -2.0], [7.0, 1.0]])  # two points, (3, n) as dolfinx passes
    assert QUARTER.axial(x).tolist() == [7.0, 1.0]
    assert QUARTER.radial(x).tolist() == [5.0, 2.0]
    assert QUARTER.azimuth(x)[1] == pytest.approx(-math.pi / 2)
    points, cells = box_tets((0, 0, 0), (2, 3, 5), (4, 3, 5))
    # the lumped masses sum to the volume; the quarter counts the whole body (4 quarters)
    assert FULL.vertex_weights(points, cells).sum() == pytest.approx(30.0, rel=1e-12)
    assert QUARTER.vertex_weights(points, cells).sum() == pytest.approx(120.0, rel=1e-12)
    assert coordinates.of_mesh(points, cells).symmetry == "quarter"
    assert coordinates.of_mesh(points - 1.0, cells).symmetry == "full"
    assert coordinates.of_mesh(points[:, :2], np.zeros((1, 3), int)) is coordinates.AXISYMMETRIC


def tube_field(points, radius_of, eps=0.7):
    """tanh((r - R(z, theta)) / (sqrt2 eps)) (the radial distance: enough for a profile)."""
    x = points.T
    return np.tanh((QUARTER.radial(x) - radius_of(x[2], np.arctan2(x[1], x[0]))) / (math.sqrt(2) * eps))


@pytest.mark.parametrize("symmetry", ["quarter", "full"])
def test_profile_averages_over_azimuth_and_measures_the_spread(symmetry):
    """An m = 2 tube R(z, theta) = R_z (1 + a cos 2 theta), R_z = 5 (1 + 0.1 cos(2 pi z / 20)):
    the averaged profile is R_z and the spread over azimuth 2 a R_z.  The sector's outermost r
    is taken over its width (pi/16), so at a = 0.1 both carry an error of about the slope times
    the width (measured: r 0.07, spread 0.055 at most); axisymmetric (a = 0), what is left is
    the P1 interpolant's at h = 0.5 (measured: r 0.006, spread 0.014)."""
    lo = (0, 0, 0) if symmetry == "quarter" else (-8, -8, 0)
    n = (16, 16, 40) if symmetry == "quarter" else (32, 32, 40)
    points, cells = box_tets(lo, (8, 8, 20), n)
    coords = coordinates.Cartesian3D(symmetry)

    def r_z(z):
        return 5.0 * (1 + 0.1 * np.cos(2 * np.pi * z / 20.0))
    for a, r_tol, spread_tol in ((0.0, 0.02, 0.03), (0.1, 0.1, 0.1)):
        phi = tube_field(points, lambda z, th: r_z(z) * (1 + a * np.cos(2 * th)))
        prof = analysis.membrane_profile(points, phi, cells=cells, coords=coords)
        inner = (prof.z > 0.5) & (prof.z < 19.5)
        assert np.abs(prof.r[inner] - r_z(prof.z[inner])).max() < r_tol
        assert np.abs(prof.spread[inner] - 2 * a * r_z(prof.z[inner])).max() < spread_tol
        assert abs(prof.z[inner][np.argmin(prof.r[inner])] - 10.0) < 1.0  # the waist


def test_door_refuses_what_3d_does_not_build(tmp_path):
    for sets, says in ((["geometry.shape=spheres", "geometry.radii=[3, 3]", "boundary.base=closed"],
                        "builds shapes tube and sphere"),
                       (["mesh.structured=true"], "mesh.structured=true is a 2D mesh")):
        out = tmp_path / "refused"
        p = cli("run", "tip-pearling", "--out", out, "--set", 'geometry.coordinates="3d"',
                *[a for s in sets for a in ("--set", s)], check=False)
        assert p.returncode == 2 and p.stderr.strip().count("\n") == 0, p.stderr
        assert says in p.stderr and not out.exists()
    fd = subprocess.run([sys.executable, "-m", "dolfinx_pearl.fd_explicit", "tip-pearling",
                         "--set", 'geometry.coordinates="3d"', "--set", "mesh.h=2",
                         "--set", "geometry.domain_length=40", "--set", "geometry.length=30",
                         "--set", "geometry.radius=6", "--set", "geometry.domain_radius=14"],
                        capture_output=True, text=True)
    assert fd.returncode == 2 and "an axisymmetric lattice only" in fd.stderr, fd.stderr


def test_memory_estimate_counts_tetrahedra(tmp_path):
    """The door's vertex estimate against gmsh's count for the tiny tube (1 160 vertices)."""
    scene = tmp_path / "tiny-tube-3d.toml"
    scene.write_text(TINY_TUBE_3D)
    assert 1160 / 1.3 < scenes.estimate_nodes(scenes.load(scene)) < 1160 * 1.3


def test_sphere_energy_against_the_sharp_interface_oracle(tmp_path):
    """8 pi (1 - C0 R / 2)^2 at R = 8, C0 = 0.1 (9.048), eps = 2, h = eps/2 in the quarter
    (~11 500 unknowns): measured -4.0 % (gmsh 4.8, Debian 12) and -3.5 % (gmsh 4.13, Debian 13:
    another tetrahedral mesh), where the axisymmetric run at the same eps and h shows -4.4 %
    (the eps/R = 0.25 profile error and the h = eps/2 interface error, both in
    tests/test_oracles.py's range): the 3D discretisation is 0.4-1.0 % from it.  (A wrong
    quarter weight would be a factor 4, a mirror plane that is not one a different shape.)
    The area against 4 pi R^2: -0.2 %."""
    R, c0, eps = 8.0, 0.1, 2.0
    args = ["--set", "geometry.shape=sphere", "--set", "boundary.base=closed",
            "--set", f"geometry.radius={R}", "--set", "geometry.domain_length=36",
            "--set", "geometry.domain_radius=18", "--set", f"model.eps={eps}",
            "--set", f"model.c0={c0}", "--set", f"mesh.h={eps / 2}", "--set", "time.t_end=0"]
    # the 3D run on the block solver: the same energy as LU's to 1e-14, 2.6x faster (a 3D
    # factorisation is ~4 s here: 5e9 flops, fronts of 1 263)
    cli("run", "tip-pearling", "--out", tmp_path / "3d", "--set", 'geometry.coordinates="3d"', *args,
        "--set", 'solver.linear="gmres-fprime"')
    cli("run", "tip-pearling", "--out", tmp_path / "axi", *args)
    e3, e2 = summary(tmp_path / "3d")["energy_helfrich"], summary(tmp_path / "axi")["energy_helfrich"]
    oracle = 8 * math.pi * (1 - c0 * R / 2) ** 2
    print("3d", e3 / oracle - 1, "axisymmetric", e2 / oracle - 1)
    assert abs(e3 / oracle - 1) < 0.06
    assert abs(e3 / e2 - 1) < 0.02
    assert summary(tmp_path / "3d")["area"] == pytest.approx(4 * math.pi * R ** 2, rel=0.01)


@pytest.mark.parametrize("symmetry", ["quarter", "full"])
def test_revolved_mesh_is_conforming_and_fills_the_swept_body(symmetry):
    """mesh.revolved: the tube's half-plane mesh swept about the axis.  Every tetrahedron has
    volume, no face is shared by more than two, the faces used once are exactly the named
    boundary, the volume is the swept polygon's (sin(dtheta)/dtheta of the cylinder's, exactly),
    and every 2D vertex appears once per plane (once on the axis)."""
    gmsh = pytest.importorskip("gmsh")
    from dolfinx_pearl import domain
    p = scenes.load("tip-pearling", ["geometry.radius=4", "geometry.length=12",
                                     "geometry.domain_length=16", "geometry.domain_radius=8",
                                     "mesh.h=1", 'geometry.coordinates="3d"',
                                     f'geometry.symmetry="{symmetry}"', "mesh.revolved=true"])
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("half-plane")
        coordinates.AXISYMMETRIC.build_gmsh(gmsh.model, domain.domains, p)
        z_r = gmsh.model.mesh.getNodes()[1].reshape(-1, 3)[:, :2]
        gmsh.model.add("domain")
        coordinates.of_scene(p).build_gmsh(gmsh.model, domain.domains, p)
        points = gmsh.model.mesh.getNodes()[1].reshape(-1, 3)
        tets = np.asarray(gmsh.model.mesh.getElements(3)[2][0]).reshape(-1, 4) - 1
        named = {}
        for dim, tag in gmsh.model.getPhysicalGroups(2):
            (entity,) = gmsh.model.getEntitiesForPhysicalGroup(dim, tag)
            named[gmsh.model.getPhysicalName(dim, tag)] = np.asarray(
                gmsh.model.mesh.getElements(2, entity)[2][0]).reshape(-1, 3) - 1
    finally:
        gmsh.finalize()
    layers = scenes.revolved_layers(p.geometry, p.mesh.h)
    on_axis = int((z_r[:, 1] < 1e-12).sum())
    planes = layers + (symmetry == "quarter")
    assert len(points) == on_axis + planes * (len(z_r) - on_axis)
    corners = points[tets]
    volume = np.abs(np.linalg.det(corners[:, 1:] - corners[:, :1])) / 6
    assert volume.min() > 1e-3 * volume.mean()
    turn = 0.5 * math.pi if symmetry == "quarter" else 2 * math.pi
    dtheta = turn / layers
    assert volume.sum() == pytest.approx(0.5 * 8 ** 2 * 16 * layers * math.sin(dtheta), rel=1e-12)
    faces = np.sort(tets[:, [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]].reshape(-1, 3), axis=1)
    unique, count = np.unique(faces, axis=0, return_counts=True)
    assert count.max() == 2
    boundary = np.unique(np.sort(np.concatenate(list(named.values())), axis=1), axis=0)
    assert np.array_equal(boundary, unique[count == 1])
    expected = {"wall", "base", "end"} | ({"mirror_x", "mirror_y"} if symmetry == "quarter" else set())
    assert set(named) == expected
    if symmetry == "quarter":
        assert np.allclose(points[np.unique(named["mirror_x"]), 0], 0.0, atol=0)
        assert np.allclose(points[np.unique(named["mirror_y"]), 1], 0.0, atol=0)


def test_revolved_tube_relaxes_to_the_axisymmetric_energy(tmp_path):
    """The relaxed capped tube (r0 = 4, eps = h = 1) on the revolved quarter mesh against the
    axisymmetric run on the same (z, r) mesh: measured -0.47 % (7 angular steps, 7 191 unknowns; -0.07 % at
    h = eps/2, where free tetrahedra are +4.2 %: results/3d/README.md).  A wrong sweep, weight
    or mirror would be off by far more."""
    args = ["--set", "geometry.radius=4", "--set", "geometry.length=24", "--set",
            "geometry.domain_length=28", "--set", "geometry.domain_radius=9", "--set",
            "geometry.fine_radius=7.2", "--set", "mesh.h=1", "--set", "mesh.h_far=2",
            "--set", "model.eps=1", "--set", "time.t_end=0"]
    cli("run", "tip-pearling", "--out", tmp_path / "axi", *args)
    cli("run", "tip-pearling", "--out", tmp_path / "revolved", *args, "--set",
        'geometry.coordinates="3d"', "--set", "mesh.revolved=true", "--set", 'solver.linear="gmres-fprime"')
    s2, s3 = summary(tmp_path / "axi"), summary(tmp_path / "revolved")
    print(s3["energy_helfrich"] / s2["energy_helfrich"] - 1)
    assert s3["energy_helfrich"] == pytest.approx(s2["energy_helfrich"], rel=6e-3)
    assert s3["area"] == pytest.approx(s2["area"], rel=6e-3)
    # the sweep's chords: the quarter circle as 7 segments holds sin(dtheta)/dtheta = 0.992 of
    # its area (measured: the volume -1.3 %, the area -0.37 %)
    assert s3["volume"] == pytest.approx(s2["volume"], rel=2e-2)


def test_tube_run_writes_tetrahedra_history_and_pearl_columns(tiny_tube_3d):
    s = summary(tiny_tube_3d)
    assert s["status"] == "completed" and s["unknowns"]["phi"] > 1000
    frames = stored_frames(tiny_tube_3d)
    assert len(frames) == s["steps"] + 1
    assert all(f.points.shape[1] == 3 and f.cells.shape[1] == 4 for f in frames)
    assert frames[-1].points[:, :2].min() > -1e-9  # the quarter x, y >= 0
    base = [np.abs(f.points[:, 2]) < 1e-9 for f in (frames[0], frames[-1])]
    assert base[0].sum() > 20  # the reservoir (facet tag "base", the plane z = 0) holds phi
    assert np.array_equal(frames[0].values[base[0]], frames[-1].values[base[1]])
    rows = history(tiny_tube_3d)
    # an axisymmetric start stays axisymmetric: the spread is mesh noise (h = 1), under h / 2
    assert max(float(r["azimuthal_spread"]) for r in rows) < 0.5
    assert s["azimuthal_spread"] == pytest.approx(float(rows[-1]["azimuthal_spread"]))
    # the tube is there in the averaged profile: about r0 = 4, closed at the tip (z = 16)
    prof = analysis.membrane_profile(frames[-1].points, frames[-1].values, cells=frames[-1].cells,
                                     coords=QUARTER)
    assert 3.0 < np.median(prof.r[(prof.z > 2) & (prof.z < 10)]) < 5.0
    spacing = np.diff(prof.z).max()
    assert 16.0 - spacing <= prof.z[prof.r > 0].max() < 16.0 + spacing
    assert prof.r[prof.z > 16.0 + spacing].max() == 0.0



def test_shipped_3d_scene_builds_and_starts(tmp_path):
    """tip-pearling-3d builds (gmsh's quarter cylinder, the gmres-amg solver, its initial Phi
    and mu) and records itself as it is, coarsened to h = 2 eps, h_far = 4 to stay small (the
    shipped h = eps has 104 202 unknowns: results/3d/README.md); the door's estimate, which
    guards memory, is an upper bound of its unknowns (measured: 1.31x here, 1.47x at h = eps)."""
    out = tmp_path / "tip3d"
    cli("run", "tip-pearling-3d", "--out", out, "--set", "mesh.h=2", "--set", "mesh.h_far=4",
        "--set", "time.t_end=0", "--set", "initial.relax=0")
    s = summary(out)
    assert s["status"] == "completed" and s["parameters"]["solver"]["linear"] == "gmres-amg"
    p = scenes.load("tip-pearling-3d", ["mesh.h=2", "mesh.h_far=4"])
    estimate = scenes.estimate_unknowns(p, scenes.estimate_nodes(p))
    assert 1.0 < estimate / s["unknowns_total"] < 1.6, (estimate, s["unknowns_total"])
    assert [f.points.shape[1] for f in stored_frames(out)] == [3]


@pytest.mark.parametrize("linear", ["gmres-fprime", "gmres-amg"])
def test_block_solver_reproduces_lu_in_3d(tiny_tube_3d, tmp_path, linear):
    """solver.linear = "gmres-fprime" and its AMG-only variant "gmres-amg" on tetrahedra: the
    same steps and energies as LU (measured: ~20 GMRES iterations per Newton step, energies
    equal to round-off)."""
    scene = tmp_path / "tiny-tube-3d.toml"
    scene.write_text(TINY_TUBE_3D)
    cli("run", scene, "--out", tmp_path / "gmres", "--set", f'solver.linear="{linear}"')
    lu, gm = history(tiny_tube_3d), history(tmp_path / "gmres")
    assert len(lu) == len(gm)
    assert max(int(r["linear_its"]) / max(int(r["newton_its"]), 1) for r in gm[1:]) < 40
    for col in ("t", "energy_helfrich", "area", "volume"):
        a, b = (np.array([float(r[col]) for r in h]) for h in (lu, gm))
        assert np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-300)) < 1e-8, col


def test_analyze_reads_a_3d_run(tiny_tube_3d, tmp_path):
    out = tmp_path / "analysis.json"
    cli("analyze", tiny_tube_3d, "--out", out)
    report = json.loads(out.read_text())
    assert report["n_pearls"] == summary(tiny_tube_3d)["n_pearls"]
    assert out.with_suffix(".png").stat().st_size > 0


@pytest.mark.mpi
def test_two_ranks_agree_with_serial_in_3d(tmp_path_factory):
    """Under mpirun -n 2: the tiny 3D tube on both ranks and, on rank 0 alone, serially; every
    history column the same to 1e-8."""
    from mpi4py import MPI

    from dolfinx_pearl import run
    comm = MPI.COMM_WORLD
    base = pathlib.Path(comm.bcast(str(tmp_path_factory.mktemp("mpi3d")) if comm.rank == 0 else None))
    scene = base / "tiny-tube-3d.toml"
    if comm.rank == 0:
        scene.write_text(TINY_TUBE_3D)
    comm.barrier()
    p = scenes.load(scene, ["time.t_end=30"])
    assert run.run(p, base / "n2", comm=comm)["status"] == "completed"
    if comm.rank == 0:
        assert run.run(p, base / "n1", comm=MPI.COMM_SELF)["status"] == "completed"
        h1, h2 = history(base / "n1"), history(base / "n2")
        assert len(h1) == len(h2) > 3
        for col in ("energy_helfrich", "area", "volume", "newton_its", "min_neck", "azimuthal_spread"):
            a, b = (np.array([float(r[col]) for r in h]) for h in (h1, h2))
            assert np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-300)) < 1e-8, col
    comm.barrier()


def _m2_decay(coordinates, steps=20, dt=3.0, a=0.05, r0=5.0, h=0.5):
    """ln(a(t_end)/a(t_0)) / t of the m = 2, k = 0 mode r = r0 (1 +- a cos 2 theta) of a straight
    tube (3D quarter slab, z-invariant) or of its cross-section (cartesian2d disk); the odd part
    of the +a and -a runs, which cancels the 3D mesh's own cos 2 theta imprint to first order."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from dolfinx_pearl.simulation import Simulation
    g = (dict(shape="tube", coordinates="3d", cap=False, radius=r0, length=2.0, domain_length=2.0,
              domain_radius=12.0, fine_radius=9.0) if coordinates == "3d" else
         dict(shape="sphere", coordinates="cartesian2d", radius=r0, domain_length=24.0,
              domain_radius=12.0, fine_margin=4.0))
    scene = scenes.resolve({"scene": {"name": f"m2-{coordinates}"}, "geometry": g,
                            "model": dict(eps=1.0, c0=0.272), "boundary": dict(base="closed"),
                            "mesh": dict(h=h, h_far=2.0), "output": dict(progress=False),
                            "solver": dict(linear="gmres-fprime" if coordinates == "3d" else "lu"),
                            "time": dict(t_end=steps * dt, dt=dt, dt_max=dt, adaptive="fixed")})
    odd = 0.0
    for sign in (1.0, -1.0):
        sim = Simulation.from_scene(scene, MPI.COMM_SELF)
        model = sim.model
        model.set_initial(lambda x: np.tanh((np.hypot(x[0], x[1]) - r0 * (1 + sign * a * (x[0] ** 2 - x[1] ** 2)
                                                                           / (x[0] ** 2 + x[1] ** 2 + 1e-300)))
                                            / math.sqrt(2.0)))
        sim.compute_initial_state()
        x, chi = ufl.SpatialCoordinate(model.mesh), (1 - ufl.split(model.u)[0]) / 2
        forms = [fem.form(model._integral(chi * w)) for w in ((x[0] ** 2 - x[1] ** 2) / (x[0] ** 2 + x[1] ** 2), 1.0)]
        amplitude = lambda: model.assemble(forms[0]) / model.assemble(forms[1])
        seen = []
        sim.start_stepping(None).run(lambda info: seen.append(amplitude()))
        odd = odd + sign * np.array([seen[4], seen[-1]]) / 2  # after the profile's first 5 steps
    return math.log(odd[1] / odd[0]) / ((steps - 5) * dt)


def test_m2_mode_of_a_tube_decays_in_3d_as_its_cross_section_does_in_2d():
    """A z-invariant field of the 3D model obeys the 2D model in the cross-section, so the m = 2,
    k = 0 mode of a cylinder (r0 = 5, C0 lambda = 0.68) in the 3D quarter must decay as the same
    disk's in cartesian2d: an independent discretisation (triangles) of the only non-axisymmetric
    dynamics 3D adds (a mirror plane that is not one, or an azimuthal error in the 3D operator,
    moves it).  At h = eps/2, t in [15, 60], measured: 3D 0.00822 (gmsh 4.8, Debian 12) and
    0.00828 (gmsh 4.13, Debian 13) against 2D 0.00861 on both, per unit time (-4.5 %, -3.8 %);
    the 3D rate carries its tetrahedral mesh's imprint (a 1-long slab: +2 % on one release, +15 %
    on the other; at h = eps the 4.13 mesh gave +36 %), hence the 2-long slab and 12 %.  The 2D
    rate is 0.0076 / 0.0087 / 0.0089 at h = eps, eps/2, eps/4 (results/3d/m2.py, README there).
    About 40 s of CPU."""
    rate_3d, rate_2d = _m2_decay("3d"), _m2_decay("cartesian2d")
    print("m = 2 decay rates: 3d", rate_3d, "2d", rate_2d)
    assert rate_2d < -0.005  # it decays: m = 2 is stable on a Helfrich tube
    assert rate_3d == pytest.approx(rate_2d, rel=0.12)
