"""The volumetric term of the lattice (preset `volumetric_stiffness`): a cell's force on its 8
corners and the adjoint of it, shared by the engine's step, the split step's `cell_pass` and
the hand-written reverse sweep.

Central springs on a cubic lattice have Poisson's ratio 1/4 whatever their constants. With the
springs at the material's shear modulus mu (lattice.spring_modulus), each cell adds the
energy k (J - J_rest)^2 / 2, k = (lambda - mu) V, where J = det F is the cell's volume ratio
from F = sum_c x_c (x) grad N_c (its 8 corners' trilinear shape-function gradients at the
centre, sign_c / (4 h) for a cell of edge h) and J_rest = (1 + s)^3 the volume ratio of its
drive strain s. Linearised, this is (lambda - mu) V (theta - 3 s)^2 / 2: under a homogeneous
strain the lattice is the isotropic (E, nu) material. det F is unchanged by rotation, so a free
body turning on a floor feels nothing of it. The material's Kelvin-Voigt dashpot adds
c dJ/dt (c = tau k). The force on corner c is -P cof(F) grad N_c, P = k (J - J_rest) + c dJ/dt.

F is carried as its three columns f0, f1, f2 (F's column a = sum_c x_c sign_c[a] / (4 h)), and
cof(F) as its columns f1 x f2, f2 x f0, f0 x f1.
"""
import taichi as ti

from .lattice import CORNERS

SIGNS = tuple(tuple(int(2 * v - 1) for v in c) for c in CORNERS)  # sign_c of each corner


@ti.func
def rest_volume(q0, q1, sn, cs):
    """J_rest = (1 + s)^3 with the cell's drive strain s = q0 sin(w t') + q1 cos(w t') (q0, q1:
    a cos 2 pi phi, a sin 2 pi phi)."""
    s1 = 1.0 + q0 * sn + q1 * cs
    return s1 * s1 * s1


@ti.func
def cell_pressure(f0, f1, f2, d0, d1, d2, k, c, j_rest):
    """(P, the columns of cof(F)) of a cell with deformation gradient columns f0, f1, f2, their
    rates d0, d1, d2 (1/s), stiffness k (N m), dashpot c (N m s) and rest volume ratio j_rest:
    P = k (J - j_rest) + c dJ/dt (N m), dJ/dt = cof(F) : dF/dt."""
    c0 = f1.cross(f2)
    c1 = f2.cross(f0)
    c2 = f0.cross(f1)
    jv = f0.dot(c0)
    jd = d0.dot(c0) + d1.dot(c1) + d2.dot(c2)
    return k * (jv - j_rest) + c * jd, c0, c1, c2


@ti.func
def cell_pressure_adjoint(f0, f1, f2, d0, d1, d2, k, c, j_rest, h0, h1, h2):
    """Adjoint of the cell's corner forces -P cof(F) grad N_c: h0, h1, h2 = the columns of
    G = sum_c (d loss / d force on corner c) (x) grad N_c -> d loss / d (f0, f1, f2),
    d loss / d (d0, d1, d2) and d loss / d j_rest. The loss's part is -P cof(F) : G, so
    d / d P = -cof(F) : G, d / d cof(F) = -P G; dJ / dF = cof(F) and d (cof(F) : H) / d F has
    the columns h1 x f2 + f1 x h2, h2 x f0 + f2 x h0, h0 x f1 + f0 x h1."""
    p, c0, c1, c2 = cell_pressure(f0, f1, f2, d0, d1, d2, k, c, j_rest)
    gp = -(c0.dot(h0) + c1.dot(h1) + c2.dot(h2))
    gj = gp * k
    gjd = gp * c
    # the adjoint of cof(F): its own, -P G, and through dJ/dt = cof(F) : dF/dt, gjd dF/dt
    m0 = gjd * d0 - p * h0
    m1 = gjd * d1 - p * h1
    m2 = gjd * d2 - p * h2
    g0 = gj * c0 + m1.cross(f2) + f1.cross(m2)
    g1 = gj * c1 + m2.cross(f0) + f2.cross(m0)
    g2 = gj * c2 + m0.cross(f1) + f0.cross(m1)
    return g0, g1, g2, gjd * c0, gjd * c1, gjd * c2, -gj


@ti.func
def cell_gradient(owner: ti.template(), a, b, nodes, g):
    """The columns of a cell's F and of its rate from its 8 corner nodes, read through
    `owner.state(a, b, node)` (-> x, v: the engine's state, or slot a of the split step's or
    the reverse sweep's time-slot fields); g = 1 / (4 h)."""
    z = ti.Vector([0.0, 0.0, 0.0])
    f0, f1, f2, d0, d1, d2 = z, z, z, z, z, z
    for c in ti.static(range(8)):
        xc, vc = owner.state(a, b, nodes[c])
        f0 += SIGNS[c][0] * xc
        f1 += SIGNS[c][1] * xc
        f2 += SIGNS[c][2] * xc
        d0 += SIGNS[c][0] * vc
        d1 += SIGNS[c][1] * vc
        d2 += SIGNS[c][2] * vc
    return f0 * g, f1 * g, f2 * g, d0 * g, d1 * g, d2 * g


@ti.func
def corner_push(c: ti.template(), c0, c1, c2, pg):
    """P cof(F) grad N_c of corner c (pg = P / (4 h)): minus the force on it."""
    return pg * (SIGNS[c][0] * c0 + SIGNS[c][1] * c1 + SIGNS[c][2] * c2)
