"""The self-collision pass of the lattice step: penalty forces between candidate surface voxels
from one state slot, added into its force slot (one kernel; its adjoint is kernel.grad)."""
import taichi as ti

from ..base import OK


@ti.kernel
def contact_pass(ad: ti.template(), a: ti.i32, t: ti.i32):
    """Self-collision forces from slot a added into f[a], candidate by candidate in the
    engine's order (one serial task per pair, as in the engine)."""
    ti.loop_config(serialize=ad.serial)
    for b in range(ad.B):
        if ad.status[b] == OK:
            dr = ad.tab[t]
            for c in range(ad.eng.n_cand[b]):
                uv = ad.eng.cand[b, c]
                n1, n2 = ad.eng.sv_corner[b, uv[0]], ad.eng.sv_corner[b, uv[1]]
                c1 = ti.Vector([0.0, 0.0, 0.0])
                w1 = ti.Vector([0.0, 0.0, 0.0])
                c2 = ti.Vector([0.0, 0.0, 0.0])
                w2 = ti.Vector([0.0, 0.0, 0.0])
                for k in ti.static(range(8)):
                    c1 += ad.x[a, b, n1[k]]
                    w1 += ad.v[a, b, n1[k]]
                    c2 += ad.x[a, b, n2[k]]
                    w2 += ad.v[a, b, n2[k]]
                q1, q2 = ad.sv_act[b, uv[0]], ad.sv_act[b, uv[1]]
                s1 = 1.0 + q1[0] * dr[0] + q1[1] * dr[1]
                s2 = 1.0 + q2[0] * dr[0] + q2[1] * dr[1]
                touch, fv = ad.eng._contact_force(c1 / 8, c2 / 8, w1 / 8, w2 / 8, s1, s2)
                if touch:
                    for k in ti.static(range(8)):
                        ad.f[a, b, n1[k]] -= fv
                        ad.f[a, b, n2[k]] += fv
