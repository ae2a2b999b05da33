"""The mesh's split across MPI ranks, by coordinates (numpy only).

dolfinx's default graph partitioner (SCOTCH/ParMETIS) does not give the same partition from one
run to the next on a loaded machine, and a different partition is a different summation order:
two `mpirun -n 2` runs of the same scene then differ at round-off, which cancellation in the
drift columns lifts to 1e-12 (results/redesign/).  Recursive coordinate bisection of the cell
centroids, computed where gmsh's cells are (rank 0), is a function of the mesh alone.
"""
import numpy as np


def coordinate_bisection(points, nparts):
    """Part index (0 .. nparts-1) per point: split along the longest extent into halves whose
    sizes are in proportion to the parts on each side, and recurse.  Stable sorts, so equal
    coordinates are ordered by input index and the result depends on the points only."""
    points = np.asarray(points, dtype=float)
    parts = np.zeros(len(points), dtype=np.int32)
    _bisect(points, np.arange(len(points)), 0, nparts, parts)
    return parts


def _bisect(points, index, first, nparts, parts):
    if nparts == 1 or len(index) == 0:
        parts[index] = first
        return
    extent = points[index].max(axis=0) - points[index].min(axis=0)
    axis = int(np.argmax(extent))
    order = index[np.argsort(points[index, axis], kind="stable")]
    left = nparts // 2
    cut = (len(order) * left) // nparts
    _bisect(points, order[:cut], first, left, parts)
    _bisect(points, order[cut:], first + left, nparts - left, parts)


def with_ghost_owners(owner, offsets, neighbours):
    """(data, offsets) of the destination lists dolfinx wants when cells are ghosted: each
    cell's owner first, then the other ranks that own a cell across one of its facets.
    ``offsets``/``neighbours``: the dual graph (cell i's neighbours are
    neighbours[offsets[i]:offsets[i + 1]], indices into ``owner``)."""
    owner = np.asarray(owner, dtype=np.int32)
    n = len(owner)
    cell = np.repeat(np.arange(n), np.diff(offsets))
    other = owner[np.asarray(neighbours, dtype=np.int64)]
    ghost = np.unique(np.stack([cell, other], axis=1)[other != owner[cell]], axis=0)
    # rows (cell, rank, 0 for the owner / 1 for a ghost), sorted so the owner comes first
    rows = np.concatenate([np.stack([np.arange(n), owner, np.zeros(n, np.int64)], axis=1),
                           np.concatenate([ghost, np.ones((len(ghost), 1), np.int64)], axis=1)])
    rows = rows[np.lexsort((rows[:, 1], rows[:, 2], rows[:, 0]))]
    counts = np.bincount(rows[:, 0], minlength=n)
    return rows[:, 1].astype(np.int32), np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
