"""Issue 15 §3: the time loop's pearl analysis takes only the membrane from each rank
(pearls.membrane_profile) and gets what the whole gathered field gives (analysis.membrane_profile
of fieldio.gather_phi), on the default scene (axisymmetric) and the tiny 3D tube, serial and on
2 ranks; on 2 ranks it also equals the serial analysis to round-off."""
import math

import numpy as np
import pytest

from dolfinx_pearl import analysis, fieldio, pearls, scenes
from test_3d import TINY_TUBE_3D

CASES = {
    "default": ("tip-pearling", ["mesh.h=1.0"]),
    "3d": (TINY_TUBE_3D, []),
}


def pearled_phi(coords, radius, length, eps):
    """A capped tube of radius r0 (1 + 0.3 cos(6 pi z / length)): three pearls, or about."""
    def phi(x):
        z, r = coords.axial(x), coords.radial(x)
        d = np.maximum(r - radius * (1.0 + 0.3 * np.cos(6.0 * math.pi * z / length)), z - length)
        return np.tanh(d / (math.sqrt(2.0) * eps))
    return phi


def built(case, comm, tmp_path):
    from dolfinx_pearl.simulation import Simulation
    source, sets = CASES[case]
    if source.lstrip().startswith("["):
        path = tmp_path / f"{case}.toml"
        if comm.rank == 0 or comm.size == 1:
            path.write_text(source)
        comm.barrier()
        source = path
    scene = scenes.load(source, sets)
    sim = Simulation.from_scene(scene, comm)
    g = scene.geometry
    sim.model.set_initial(pearled_phi(sim.model.coords, g.radius, g.length, scene.model.eps))
    return sim.model


def both_profiles(model):
    """(distributed, gathered) profiles on rank 0, (None, None) elsewhere."""
    ours = pearls.membrane_profile(model)
    points, phi, cells = fieldio.gather_phi(model)
    if points is None:
        return None, None
    return ours, analysis.membrane_profile(points, phi, cells=cells, coords=model.coords)


def assert_same(a, b, rtol, sector_atol=0.0):
    """Profiles and pearls equal to rtol; the 3D r and spread (the mean and max - min over
    azimuthal sectors) to sector_atol: a chord whose midpoint lies on a sector boundary (the
    quarter's diagonal, on a symmetric mesh) falls into either sector by round-off, and on
    another partition (another vertex order in a cell) the round-off is another."""
    np.testing.assert_allclose(a.z, b.z, rtol=rtol, atol=rtol * np.abs(b.z).max())
    np.testing.assert_allclose(a.r, b.r, rtol=rtol, atol=max(rtol, sector_atol))
    assert (a.spread is None) == (b.spread is None)
    if a.spread is not None:
        np.testing.assert_allclose(a.spread, b.spread, rtol=0, atol=sector_atol)
    assert a.segments.shape == b.segments.shape
    pa, pb = analysis.find_pearls(a), analysis.find_pearls(b)
    assert pa.n_pearls == pb.n_pearls >= 2
    np.testing.assert_allclose(pa.pearls, pb.pearls, rtol=rtol)
    np.testing.assert_allclose(pa.necks, pb.necks, rtol=rtol)


@pytest.mark.parametrize("case", sorted(CASES))
def test_serial_membrane_profile_is_the_whole_field_profile(case, tmp_path):
    from mpi4py import MPI
    ours, gathered = both_profiles(built(case, MPI.COMM_SELF, tmp_path))
    assert_same(ours, gathered, rtol=0)  # one part: the same arithmetic


@pytest.mark.mpi
@pytest.mark.parametrize("case", sorted(CASES))
def test_two_ranks_membrane_profile_equals_gathered_and_serial(case, tmp_path_factory):
    import pathlib

    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    base = pathlib.Path(comm.bcast(str(tmp_path_factory.mktemp("dist")) if comm.rank == 0 else None))
    ours, gathered = both_profiles(built(case, comm, base))
    failure = None
    if comm.rank == 0:
        try:
            # the same cells and vertices as the gathered field: only the order of segments differs
            assert_same(ours, gathered, rtol=0)
            serial, _ = both_profiles(built(case, MPI.COMM_SELF, base))
            # another partition: round-off, and in 3D the sector of a chord on a boundary
            assert_same(ours, serial, rtol=1e-12, sector_atol=0.05 if case == "3d" else 0.0)
        except AssertionError as e:
            failure = str(e)
    failure = comm.bcast(failure, root=0)  # every rank fails with rank 0 (none waits for it)
    assert failure is None, failure
