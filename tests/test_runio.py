"""runio, the one reader of run output: each step on its own mesh, both XInclude namespaces,
one-line errors, and the lock a live writer holds.  Synthetic files (h5py only), no run."""
import threading
import time

import h5py
import numpy as np
import pytest

from dolfinx_pearl import runio

STEP = """      <Grid Name="phi" GridType="Uniform">
        <xi:include xpointer="xpointer(/Xdmf/Domain/Grid[{mesh}]/*[self::Topology or self::Geometry])" />
        <Time Value="{t}" />
        <Attribute Name="phi" AttributeType="Scalar" Center="Node">
          <DataItem Dimensions="{n} 1" Format="HDF">fields.h5:/Function/phi/{key}</DataItem>
        </Attribute>
      </Grid>
"""
MESH = """    <Grid Name="{name}" GridType="Uniform">
      <Topology TopologyType="Triangle" NumberOfElements="{m}" NodesPerElement="3">
        <DataItem Dimensions="{m} 3" NumberType="Int" Format="HDF">fields.h5:/Mesh/{name}/topology</DataItem>
      </Topology>
      <Geometry GeometryType="XY">
        <DataItem Dimensions="{n} 2" Format="HDF">fields.h5:/Mesh/{name}/geometry</DataItem>
      </Geometry>
    </Grid>
"""


def phi_of(points, t):
    return np.tanh(points[:, 0] - 0.1 * t) * (1 + points[:, 1])


def write_series(run, scheme="https", collection_first=False):
    """Two mesh blocks (the second with the vertices in another order, as a restart on other
    ranks writes it) and steps 0, 1 on 'mesh', 2, 3 on 'mesh_1' -- laid out as dolfinx 0.9
    (https namespace, a DOCTYPE) or 0.5 (http) writes it."""
    zz, rr = np.meshgrid(np.linspace(0, 4, 5), np.linspace(0, 2, 3))
    points = np.column_stack([zz.ravel(), rr.ravel()])
    v = (np.arange(2)[:, None] * 5 + np.arange(4)[None, :]).ravel()
    cells = np.concatenate([np.column_stack([v, v + 1, v + 6]), np.column_stack([v, v + 6, v + 5])])
    perm = np.random.default_rng(1).permutation(len(points))      # new index -> old index
    inverse = np.argsort(perm)
    meshes = {"mesh": (points, cells), "mesh_1": (points[perm], inverse[cells])}
    steps = []
    with h5py.File(run / "fields.h5", "w") as f:
        for name, (p, c) in meshes.items():
            f[f"Mesh/{name}/geometry"], f[f"Mesh/{name}/topology"] = p, c
        for t in range(4):
            name = "mesh" if t < 2 else "mesh_1"
            f[f"Function/phi/{t}"] = phi_of(meshes[name][0], t)[:, None]
            ref = "@GridType='Uniform'][1" if name == "mesh" else f"@Name='{name}'"
            steps.append(STEP.format(mesh=ref, t=t, n=len(points), key=t))
    blocks = [MESH.format(name=k, m=len(cells), n=len(points)) for k in meshes]
    series = ('    <Grid Name="phi" GridType="Collection" CollectionType="Temporal">\n'
              + "".join(steps) + "    </Grid>\n")
    body = (series + "".join(blocks)) if collection_first else (blocks[0] + series + blocks[1])
    doctype = '<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n' if scheme == "https" else ""
    (run / "fields.xdmf").write_text(
        f'<?xml version="1.0"?>\n{doctype}<Xdmf Version="3.0" xmlns:xi="{scheme}://www.w3.org/2001/XInclude">\n'
        f"  <Domain>\n{body}  </Domain>\n</Xdmf>\n")
    return meshes


@pytest.mark.parametrize("scheme", ["http", "https"])
@pytest.mark.parametrize("collection_first", [False, True])
def test_every_step_is_read_on_its_own_mesh(tmp_path, scheme, collection_first):
    """With the values written in each mesh block's own vertex order, a step read against any
    other block would not match phi_of(its points)."""
    meshes = write_series(tmp_path, scheme, collection_first)
    out = runio.RunOutput(tmp_path)
    assert out.fields == ["phi"] and out.times() == [0.0, 1.0, 2.0, 3.0]
    for frame in out.frames():
        name = "mesh" if frame.t < 2 else "mesh_1"
        assert frame.step.geometry.dataset == f"/Mesh/{name}/geometry"
        np.testing.assert_array_equal(frame.points, meshes[name][0])
        np.testing.assert_array_equal(frame.cells, meshes[name][1])
        np.testing.assert_array_equal(frame.values, phi_of(frame.points, frame.t))
    assert out.nearest(None).t == 3.0 and out.nearest(1.2).t == 1.0


def test_xpointer_position_counts_within_the_filtered_set(tmp_path):
    """Grid[@GridType='Uniform'][1] is the first *Uniform* grid even when a Collection comes
    first (ElementTree's own [1] would count all Grid siblings)."""
    write_series(tmp_path, collection_first=True)
    root = runio.RunOutput(tmp_path).root
    (grid,) = runio._select(root, "/Xdmf/Domain/Grid[@GridType='Uniform'][1]")
    assert grid.get("Name") == "mesh"
    assert runio._select(root, "/Xdmf/Domain/Grid[@Name='nope']") == []


def _break_mesh_reference(run):
    text = (run / "fields.xdmf").read_text()
    (run / "fields.xdmf").write_text(text.replace("@Name='mesh_1'", "@Name='mesh_7'"))


def _dangling_dataset(run):
    with h5py.File(run / "fields.h5", "a") as f:
        del f["Function/phi/3"]
        f["Function/phi/3"] = h5py.SoftLink("/Function/phi/not-written-yet")


def _missing_dataset(run):
    with h5py.File(run / "fields.h5", "a") as f:
        del f["Function/phi/3"]


def _short_values(run):
    with h5py.File(run / "fields.h5", "a") as f:
        del f["Function/phi/3"]
        f["Function/phi/3"] = np.zeros((4, 1))


DAMAGE = {
    "mesh-reference": (_break_mesh_reference, runio.RunOutputError, "refers to a mesh that is not there"),
    "not-yet-written": (_dangling_dataset, runio.StepNotReadable, "still being written"),
    "missing-dataset": (_missing_dataset, runio.RunOutputError, "which fields.h5 does not have"),
    "short-values": (_short_values, runio.RunOutputError, "values for 15 mesh vertices"),
}


@pytest.mark.parametrize("kind", DAMAGE)
def test_damage_is_one_line_of_one_exception_type(tmp_path, kind):
    write_series(tmp_path)
    damage, error, fragment = DAMAGE[kind]
    damage(tmp_path)
    with pytest.raises(error) as e:
        list(runio.RunOutput(tmp_path).frames())
    assert fragment in str(e.value) and "\n" not in str(e.value)
    assert isinstance(e.value, runio.RunOutputError)


def test_a_read_waits_while_the_writer_publishes(tmp_path):
    """A reader does not open the HDF5 while the writer holds the publishing lock; it reads as
    soon as the writer lets go (and gives up with StepNotReadable after its timeout)."""
    write_series(tmp_path)
    out = runio.RunOutput(tmp_path)
    held, release = threading.Event(), threading.Event()

    def writer():
        with runio.writing(tmp_path):
            held.set()
            release.wait(10)

    thread = threading.Thread(target=writer)
    thread.start()
    held.wait(10)
    with pytest.raises(runio.StepNotReadable, match="being written"), runio.reading(tmp_path, timeout=0.05):
        pass
    threading.Timer(0.3, release.set).start()
    t0 = time.monotonic()
    frame = out.read(out.steps()[-1])
    assert time.monotonic() - t0 >= 0.25 and frame.t == 3.0
    thread.join()
