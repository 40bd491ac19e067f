"""Voxel morphology -> hexahedral finite-element mesh, each voxel split into n^3 cubes.

Coordinates are the engines' (m): voxel (i, j, k) fills [iL, (i+1)L] x [jL, (j+1)L] x [kL, (k+1)L].

Joints: by default (`joins="face"`) two voxels share mesh vertices only where the material is
continuous across a face, as in Voxelyze's face bonds. Voxels that touch only along an edge or
at a corner get separate vertex copies there: in a continuum such a joint has no area, its
stiffness tends to zero as the mesh is refined (a line or point load on an elastic solid), so
a mesh that shares those vertices never converges (docs/validation.md, "Edge and corner
contacts"). `joins="all"` shares every coincident vertex (the corner-node lattice's topology).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..engines.mass_spring.joins import JOINS, block_components
from ..errors import SoftbotError
from ..morphology import Morphology

_POS = np.array(list(itertools.product((0, 1), repeat=3)))     # 2x2x2 block positions, bit order
_REP = block_components()     # the lattice's own rule (engines/mass_spring/joins.py)


@dataclass
class VoxelMesh:
    """A skfem MeshHex of the filled voxels and, per element, the voxel it lies in."""

    mesh: object            # skfem.MeshHex
    voxel: np.ndarray       # [nelements, 3] int voxel index of each element
    voxel_size: float       # m
    n: int                  # elements per voxel edge
    corner_vertex: dict     # voxel corner point (i, j, k) -> a mesh vertex there (any copy)
    voxel_corners: dict     # voxel (i, j, k) -> its 8 corner vertices (a, b, c in 0/1 order)
    joins: str = "face"
    split_vertices: int = 0  # voxel-corner points that have more than one vertex copy

    def elements_where(self, mask: np.ndarray) -> np.ndarray:
        """Indices of the elements inside voxels where the [nx, ny, nz] mask is true."""
        v = self.voxel
        return np.flatnonzero(mask[v[:, 0], v[:, 1], v[:, 2]])

    def voxel_corner_vertices(self, i: int, j: int, k: int) -> list[int]:
        """Mesh vertex indices of the 8 corners of voxel (i, j, k), the copies it uses."""
        return self.voxel_corners[(int(i), int(j), int(k))]


def voxel_mesh(morph: Morphology, voxel_size: float, n: int = 1, joins: str = "face"
               ) -> VoxelMesh:
    """Hexahedral mesh of the morphology's filled voxels, n^3 elements per voxel; `joins`
    "face" (continuous across shared faces only) or "all" (every coincident vertex shared)."""
    from skfem import MeshHex

    if n < 1:
        raise SoftbotError(f"refinement n must be >= 1, got {n}")
    if joins not in JOINS:
        raise SoftbotError(f"unknown joins '{joins}'; known: {', '.join(JOINS)}")
    nx, ny, nz = morph.shape
    h = voxel_size / n
    axes = [h * np.arange(n * s + 1) for s in (nx, ny, nz)]
    full = MeshHex.init_tensor(*axes)
    centre = full.p[:, full.t].mean(axis=1)               # [3, nelements]
    vox = np.floor(centre.T / voxel_size).astype(int)
    keep = morph.filled[vox[:, 0], vox[:, 1], vox[:, 2]]
    if not keep.any():
        raise SoftbotError(f"{morph.name}: the morphology is empty (no voxel)")
    t = full.t[:, keep]                                   # [8, ne] full-grid vertex ids
    vox = vox[keep]
    g = np.rint(full.p[:, t] / h).astype(np.int64)        # [3, 8, ne] grid index of each vertex
    if joins == "face":
        # the voxels around each vertex: a 2x2x2 block along the axes where the vertex is on a
        # voxel boundary, one voxel (position 1) along the others
        on_b = g % n == 0
        base = g // n - 1                                 # block origin per axis
        pos = vox.T[:, None, :] - base                    # [3, 8, ne] this element's position
        pad = np.pad(morph.filled, 1)
        pat = np.zeros(t.shape, dtype=np.int64)
        for q, off in enumerate(_POS):
            occ = np.ones(t.shape, dtype=bool)
            idx = []
            for a in range(3):
                occ &= on_b[a] | (off[a] == 1)
                idx.append(base[a] + off[a] + 1)
            occ &= pad[idx[0], idx[1], idx[2]]
            pat |= occ.astype(np.int64) << q
        own = pos[0] * 4 + pos[1] * 2 + pos[2]
        copy = _REP[pat, own]
    else:
        copy = np.zeros(t.shape, dtype=np.int64)
    key = t.astype(np.int64) * 8 + copy
    uniq, tnew = np.unique(key.ravel(), return_inverse=True)
    tnew = tnew.reshape(t.shape)
    p = full.p[:, uniq // 8]
    mesh = MeshHex(np.ascontiguousarray(p), np.ascontiguousarray(tnew))
    # voxel corners: the vertices whose grid indices are multiples of n
    corner_vertex, voxel_corners = {}, {}
    is_corner = np.all(g % n == 0, axis=0)                # [8, ne]
    for lv, e in zip(*np.nonzero(is_corner)):
        c = tuple(int(x) for x in g[:, lv, e] // n)
        v = tuple(int(x) for x in vox[e])
        corner_vertex.setdefault(c, int(tnew[lv, e]))
        voxel_corners.setdefault(v, {})[tuple(c[a] - v[a] for a in range(3))] = int(tnew[lv, e])
    voxel_corners = {v: [d[(a, b, c)] for a in (0, 1) for b in (0, 1) for c in (0, 1)]
                     for v, d in voxel_corners.items()}
    copies = {}
    for d in voxel_corners:
        for q, vert in zip(itertools.product((0, 1), repeat=3), voxel_corners[d]):
            copies.setdefault(tuple(d[a] + q[a] for a in range(3)), set()).add(vert)
    split = sum(1 for s in copies.values() if len(s) > 1)
    return VoxelMesh(mesh, vox, voxel_size, n, corner_vertex, voxel_corners, joins, split)
