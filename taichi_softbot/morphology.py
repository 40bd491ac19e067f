"""Voxel morphologies: a canvas of material ids with a fixed (clamped) region.

Arrays are indexed [x, y, z]; x is the actuator's long axis, the base is the x=0 slab.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import MorphologyError
from .materials import ACTIVE, EMPTY, MATERIALS, PASSIVE, actuated_ids

DEFAULT_SHAPE = (20, 8, 8)


def shell_mask(shape=DEFAULT_SHAPE) -> np.ndarray:
    """Boolean mask of the one-voxel passive enclosure (the authors' 'bioreactor').

    Layers z=0 and z=nz-1 are whole; in the other layers the rows y=0, y=ny-1 and the columns
    x=0, x=nx-1 belong to it. For 20x8x8 that is 632 voxels around an 18x6x6 core.
    """
    m = np.zeros(shape, dtype=bool)
    m[:, :, 0] = m[:, :, -1] = True
    m[:, 0, :] = m[:, -1, :] = True
    m[0, :, :] = m[-1, :, :] = True
    return m


def x0_slab(shape=DEFAULT_SHAPE) -> np.ndarray:
    m = np.zeros(shape, dtype=bool)
    m[0] = True
    return m


@dataclass
class Morphology:
    """A voxel canvas of material ids (uint8 [nx, ny, nz]) and the mask of clamped voxels."""

    materials: np.ndarray
    name: str = ""
    fixed_region: np.ndarray | None = None  # bool mask; None: the x=0 slab
    source: str = ""                        # file it came from, for error messages
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.materials = np.ascontiguousarray(self.materials, dtype=np.uint8)
        if self.materials.ndim != 3:
            raise MorphologyError(f"{self._where()}materials must be a 3-D array, "
                                  f"got shape {self.materials.shape}")
        if self.fixed_region is None:
            self.fixed_region = x0_slab(self.shape)
        self.fixed_region = np.asarray(self.fixed_region, dtype=bool)
        if self.fixed_region.shape != self.shape:
            raise MorphologyError(f"{self._where()}fixed region shape {self.fixed_region.shape} "
                                  f"differs from canvas {self.shape}")

    def _where(self) -> str:
        return f"{self.source or self.name}: " if (self.source or self.name) else ""

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def with_shell(cls, core: np.ndarray | None = None, shape=DEFAULT_SHAPE, name: str = "",
                   fill: int = ACTIVE) -> "Morphology":
        """A passive shell around `core` (material ids of the (nx-2, ny-2, nz-2) interior);
        with no core, the interior is filled with `fill`."""
        mats = np.full(shape, PASSIVE, dtype=np.uint8)
        inner = tuple(slice(1, n - 1) for n in shape)
        if core is None:
            mats[inner] = fill
        else:
            core = np.asarray(core)
            want = tuple(n - 2 for n in shape)
            if core.shape != want:
                raise MorphologyError(f"core shape {core.shape} does not fit canvas {shape}; "
                                      f"expected {want}")
            mats[inner] = core
        return cls(mats, name=name)

    @classmethod
    def block(cls, shape=DEFAULT_SHAPE, material: int = PASSIVE, name: str = "") -> "Morphology":
        return cls(np.full(shape, material, dtype=np.uint8), name=name or f"block-{material}")

    # -- properties -----------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.materials.shape)  # type: ignore[return-value]

    @property
    def filled(self) -> np.ndarray:
        return self.materials != EMPTY

    @property
    def active(self) -> np.ndarray:
        return np.isin(self.materials, actuated_ids())

    @property
    def fixed(self) -> np.ndarray:
        """Clamped voxels: the fixed region's non-empty voxels."""
        return self.fixed_region & self.filled

    @property
    def n_voxels(self) -> int:
        return int(self.filled.sum())

    @property
    def n_active(self) -> int:
        return int(self.active.sum())

    @property
    def n_passive(self) -> int:
        return int((self.materials == PASSIVE).sum())

    def counts(self) -> dict[str, int]:
        """Voxel count per material name (empty excluded) and the total."""
        out = {MATERIALS[int(i)].name if int(i) in MATERIALS else str(int(i)): int(c)
               for i, c in zip(*np.unique(self.materials, return_counts=True)) if i != EMPTY}
        out["total"] = self.n_voxels
        return out

    def has_shell(self) -> bool:
        return bool(np.all(self.materials[shell_mask(self.shape)] == PASSIVE))

    def attached(self) -> np.ndarray:
        """Voxels connected to the fixed region through face neighbours."""
        from scipy.ndimage import label
        lab, _ = label(self.filled)  # face (6-)connectivity by default
        ids = np.unique(lab[self.fixed])
        ids = ids[ids > 0]
        return np.isin(lab, ids)

    # -- checks ---------------------------------------------------------------------------
    def validate(self) -> "Morphology":
        """Raise MorphologyError naming the problem if this canvas cannot be simulated."""
        unknown = sorted(set(np.unique(self.materials).tolist()) - set(MATERIALS))
        if unknown:
            raise MorphologyError(f"{self._where()}unknown material id(s) {unknown}; "
                                  f"known: {sorted(MATERIALS)}")
        if self.n_voxels == 0:
            raise MorphologyError(f"{self._where()}the morphology is empty (no voxel)")
        if not self.fixed.any():
            raise MorphologyError(f"{self._where()}nothing is attached to the fixed region "
                                  f"(no voxel in it)")
        return self

    def copy(self, **changes) -> "Morphology":
        kw = dict(materials=self.materials.copy(), name=self.name,
                  fixed_region=self.fixed_region.copy(), source=self.source, meta=dict(self.meta))
        kw.update(changes)
        return Morphology(**kw)

    def __repr__(self) -> str:
        c = self.counts()
        return (f"Morphology({self.name!r}, shape={self.shape}, voxels={c['total']}, "
                f"active={self.n_active})")
