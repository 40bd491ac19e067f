"""The volumetric pass of the lattice step (preset `volumetric_stiffness`): every cell's
volumetric force from one state slot, scattered to its 8 corners (one kernel; its adjoint is
kernel.grad). The physics is volumetric.py's."""
import taichi as ti

from ..base import OK
from .volumetric import cell_gradient, cell_pressure, corner_push, rest_volume


@ti.kernel
def cell_pass(ad: ti.template(), a: ti.i32, t: ti.i32):
    """Every cell that carries the volumetric term once, from slot a under drive-table row t:
    its corner forces added into f[a] (cell by cell, as the engine's pre-pass)."""
    ti.loop_config(serialize=ad.serial)
    for b, u in ti.ndrange(ad.B, ad.Cb):
        if ad.status[b] == OK and u < ad.eng.n_bulk[b]:
            g = ti.static(0.25 / ad.eng.L_cell)
            dr = ad.tab[t]
            nodes = ad.eng.bulk_node[b, u]
            kc = ad.eng.bulk_p[b, u]
            q = ad.bulk_q[b, u]
            f0, f1, f2, d0, d1, d2 = cell_gradient(ad, a, b, nodes, g)
            p, c0, c1, c2 = cell_pressure(f0, f1, f2, d0, d1, d2, kc[0], kc[1],
                                          rest_volume(q[0], q[1], dr[0], dr[1]))
            for c in ti.static(range(8)):
                ad.f[a, b, nodes[c]] -= corner_push(c, c0, c1, c2, p * g)
