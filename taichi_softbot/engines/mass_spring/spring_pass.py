"""The spring pass of the lattice step: every spring's force from one state slot, scattered to
its two nodes (one kernel), and the adjoint of one spring's force.

`spring_pass(ad, a, t)` adds the force of every spring of the spring list, evaluated from slot
a of the state of `ad` (a LatticeAD) under drive-table row t, into the force slot f[a]; Taichi's generated
adjoint of it (`spring_pass.grad`) is the reverse step of `GeneratedMassSpringAdjoint`.
`spring_force_adjoint` is the derivative of one spring's force written out: the reverse
sweep of `MassSpringAdjoint` (reverse_sweep.py) calls it spring by spring.
"""
import taichi as ti

from ..base import OK
from .engine import rest_length, spring_force


@ti.kernel
def spring_pass(ad: ti.template(), a: ti.i32, t: ti.i32):
    """Every spring once, from slot a: its force added into f[a] at its lower node and
    subtracted at its upper one (in the lattice's storage order, by lower node then
    direction: the engine's sums)."""
    ti.loop_config(serialize=ad.serial)
    for b, s in ti.ndrange(ad.B, ad.S):
        if ad.status[b] == OK and s < ad.n_springs[b]:
            dr = ad.tab[t]
            e = ad.ends[b, s]
            i, j = e[0], e[1]
            kc = ad.spk[b, s]
            ab = ad.drv[b, s]
            fv = spring_force(ad.x[a, b, i], ad.v[a, b, i], ad.x[a, b, j], ad.v[a, b, j],
                              kc[0], kc[1], rest_length(kc[2], ab[0], ab[1], dr[0], dr[1]))
            ad.f[a, b, i] += fv
            ad.f[a, b, j] -= fv


@ti.func
def spring_force_adjoint(xi, vi, xj, vj, k, c, rest, g):
    """Adjoint of `spring_force`: g = d loss / d (force on node i) -> d loss / d (x_j - x_i),
    d loss / d (v_j - v_i), d loss / d rest. With d = x_j - x_i, u = v_j - v_i, l = |d|:
    force fs d, fs = k (1 - rest / l) + c (u.d) / l^2, so d fs / d d = (k rest / l -
    2 c (u.d) / l^2) d / l^2 + c u / l^2, d fs / d u = c d / l^2, d fs / d rest = -k / l."""
    d = xj - xi
    dv = vj - vi
    l2 = d.dot(d)
    il2 = 1.0 / l2                           # 1 / l^2 and l side by side (short chains)
    inv_l = ti.sqrt(l2) * il2
    kr = k * rest * inv_l                     # k rest / l
    cr = c * dv.dot(d) * il2                  # c (u.d) / l^2
    gs = g.dot(d)                             # d loss / d fs, fs = k - kr + cr
    gl = gs * il2
    cg = gl * c
    gd = (k - kr + cr) * g + gl * (kr - 2.0 * cr) * d + cg * dv
    return gd, cg * d, -gs * k * inv_l
