"""Which cells of the lattice share a node: the node copies at each lattice point (numpy).

`joins="all"` (the corner-node lattice): one node per lattice point, shared by every cell that
has a corner there, so cells that touch only along an edge or at a corner are joined through
it. `joins="face"` (the default): the up-to-8 cells around a lattice point are grouped into
the components joined through faces that contain the point, and each component gets its own
copy of the node. Two cells touching only along an edge or at a corner then share no node:
a contact of zero area carries no load, the continuum limit (docs/validation.md, "Edge and
corner contacts") and Voxelyze's topology (bonds between face neighbours only).

Numbering: node (i, j, k) of the grid keeps its flat index n = (i (ny + 1) + j)(nz + 1) + k
for the component with the smallest block position (the first copy); the further copies of
the points that have them follow after the grid's (nx + 1)(ny + 1)(nz + 1) nodes, point by
point in flat order. A body without edge or corner contacts has no further copy, so its
lattice is the corner-node lattice, index for index.

With refinement the rule is applied to the sub-cell canvas: the cells of one voxel are face
neighbours of each other, so only nodes on voxel edges and corners can be split, exactly
where the voxels touch along an edge or at a corner.
"""
from __future__ import annotations

import itertools

import numpy as np

from ...errors import SimulationError

JOINS = ("face", "all")
# the 2x2x2 block of cells around a lattice point: position q = 4 a + 2 b + c holds the cell
# (i - 1 + a, j - 1 + b, k - 1 + c) of the point (i, j, k); this is also the cells' corner
# order (lattice.CORNERS): the cell at position q has the point at its corner 7 - q
_POS = np.array(list(itertools.product((0, 1), repeat=3)))


def block_components() -> np.ndarray:
    """[256, 8] for each occupancy pattern of a 2x2x2 block of voxels around a lattice point
    (bit q: position _POS[q] filled), the smallest position of the face-connected component
    each position belongs to (shared with the FE reference's mesh, validation/mesh.py)."""
    rep = np.zeros((256, 8), dtype=np.int64)
    for pat in range(256):
        parent = list(range(8))

        def find(a):
            while parent[a] != a:
                a = parent[a]
            return a
        for a, b in itertools.combinations(range(8), 2):
            # two cells of the block share a face through the point when they differ in
            # one position coordinate
            if (pat >> a) & 1 and (pat >> b) & 1 and np.abs(_POS[a] - _POS[b]).sum() == 1:
                ra, rb = find(a), find(b)
                parent[max(ra, rb)] = min(ra, rb)
        rep[pat] = [find(q) for q in range(8)]
    return rep


def _block_copies() -> tuple[np.ndarray, np.ndarray]:
    """For each occupancy pattern of the block: [256, 8] the copy (0, 1, ...) each position
    uses, components numbered in the order of their smallest position, and [256] the number
    of components (0 for an empty block)."""
    rep = block_components()
    copy = np.zeros((256, 8), dtype=np.int64)
    count = np.zeros(256, dtype=np.int64)
    for pat in range(256):
        roots = sorted({int(rep[pat, q]) for q in range(8) if (pat >> q) & 1})
        rank = {r: c for c, r in enumerate(roots)}
        copy[pat] = [rank.get(int(rep[pat, q]), 0) for q in range(8)]
        count[pat] = len(roots)
    return copy, count


_COPY, _COUNT = _block_copies()


def check_joins(joins: str) -> str:
    if joins not in JOINS:
        raise SimulationError(f"engine mass_spring: unknown joins '{joins}'; known: "
                              f"{', '.join(JOINS)}")
    return joins


def _incident(canvas) -> np.ndarray:
    """[nx + 1, ny + 1, nz + 1] how many canvas cells have a corner at each lattice point."""
    per_axis = [np.minimum(np.arange(s + 1), 1) + np.minimum(s - np.arange(s + 1), 1)
                for s in canvas]
    return per_axis[0][:, None, None] * per_axis[1][None, :, None] * per_axis[2][None, None, :]


def extra_node_capacity(canvas, joins: str) -> int:
    """The most further copies any morphology of the cell canvas can need: a point inside the
    canvas (8 cells) up to 3 (4 cells on alternating positions touch pairwise along edges
    only), a point on a canvas face (4 cells) 1, any other point none."""
    if joins == "all":
        return 0
    m = _incident(canvas)
    return int(3 * (m == 8).sum() + (m == 4).sum())


def extra_spring_capacity(canvas, joins: str) -> int:
    """The most springs beyond one per (grid node, direction) any morphology can need: a
    segment of the grid with 4 cells around it, two diagonal ones filled, carries one edge
    spring for each (they are different node copies at both ends); a face diagonal belongs to
    at most two cells, which share that face, and a body diagonal to one."""
    if joins == "all":
        return 0
    nx, ny, nz = canvas
    return int(nx * (ny - 1) * (nz - 1) + (nx - 1) * ny * (nz - 1) + (nx - 1) * (ny - 1) * nz)


def corner_nodes(filled: np.ndarray, joins: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The node of every corner of every filled cell of the cell canvas `filled`: (cells
    [V, 3] in np.argwhere order, corner node [V, 8] in lattice.CORNERS order, the flat lattice
    point of every node [N]); nodes 0 .. (nx+1)(ny+1)(nz+1) - 1 are the grid's (first
    copies), the rest further copies (see the module's docstring)."""
    check_joins(joins)
    nx, ny, nz = filled.shape
    shape_n = (nx + 1, ny + 1, nz + 1)
    n_grid = int(np.prod(shape_n))
    cells = np.argwhere(filled)
    corners = cells[:, None, :] + _POS[None, :, :]                # [V, 8, 3] lattice points
    grid = (corners[..., 0] * shape_n[1] + corners[..., 1]) * shape_n[2] + corners[..., 2]
    if joins == "all" or len(cells) == 0:
        return cells, grid, np.arange(n_grid)
    pad = np.pad(filled, 1)
    pat = np.zeros(shape_n, dtype=np.int64)
    for q, (a, b, c) in enumerate(_POS):
        # block position q of point (i, j, k) is cell (i - 1 + a, ...), pad index i + a
        pat |= pad[a:a + nx + 1, b:b + ny + 1, c:c + nz + 1].astype(np.int64) << q
    extra = np.maximum(_COUNT[pat] - 1, 0).ravel()
    offset = n_grid + np.concatenate([[0], np.cumsum(extra)[:-1]])   # first further copy
    # a cell's corner c (offset _POS[c]) is the point where the cell sits at position 7 - c
    copy = _COPY[pat.ravel()[grid], 7 - np.arange(8)[None, :]]
    node = np.where(copy == 0, grid, offset[grid] + copy - 1)
    point = np.concatenate([np.arange(n_grid), np.repeat(np.arange(n_grid), extra)])
    return cells, node, point
