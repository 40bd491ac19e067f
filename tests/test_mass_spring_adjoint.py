"""The hand-written adjoint of the mass_spring engine (engines/mass_spring/reverse_sweep.py and
the adjoints beside the forward physics) against Taichi's generated adjoints: piece by piece
on random inputs that reach every branch, and whole gradients (`MassSpringAdjoint` against
`GeneratedMassSpringAdjoint`) to rounding, with drag, the floor and both self-collision
modes, in one segment and checkpointed; and the volumetric term's cell adjoint."""
import numpy as np
import pytest
import taichi as ti

from taichi_softbot.morphology import Morphology


def _engine(**kw):
    from taichi_softbot import backend
    from taichi_softbot.engines.mass_spring import MassSpringEngine
    from taichi_softbot.preset import load_preset
    p = load_preset("physical").replace(**kw)
    backend.init("cpu", p.precision)
    return MassSpringEngine(p, 1, (1, 1, 1))


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _both(force, out, g, adjoint, hand):
    """Taichi's reverse mode of the kernel `force` seeded with g on its output `out` (into
    its inputs' .grad), then the hand-written `adjoint` kernel: its results `hand`."""
    force()
    out.grad.from_numpy(g)
    force.grad()
    adjoint()
    return hand.to_numpy()


def test_spring_force_adjoint_matches_taichi_autodiff():
    """spring_force_adjoint (d loss / d (x_j - x_i), (v_j - v_i), rest) equals Taichi's
    reverse mode of spring_force for 200 random springs, stretched and compressed."""
    from taichi_softbot.engines.mass_spring.engine import spring_force
    from taichi_softbot.engines.mass_spring.spring_pass import spring_force_adjoint
    _engine()
    n = 200
    rng = np.random.default_rng(0)
    d = ti.Vector.field(3, float, shape=n, needs_grad=True)
    u = ti.Vector.field(3, float, shape=n, needs_grad=True)
    rest = ti.field(float, shape=n, needs_grad=True)
    kc = ti.Vector.field(2, float, shape=n)
    g = ti.Vector.field(3, float, shape=n)
    out = ti.Vector.field(3, float, shape=n, needs_grad=True)
    hand = ti.Vector.field(7, float, shape=n)

    @ti.kernel
    def force():
        for s in range(n):
            z = ti.Vector([0.0, 0.0, 0.0])
            out[s] = spring_force(z, z, d[s], u[s], kc[s][0], kc[s][1], rest[s])

    @ti.kernel
    def adjoint():
        for s in range(n):
            z = ti.Vector([0.0, 0.0, 0.0])
            gd, gu, gr = spring_force_adjoint(z, z, d[s], u[s], kc[s][0], kc[s][1], rest[s], g[s])
            hand[s] = ti.Vector([gd[0], gd[1], gd[2], gu[0], gu[1], gu[2], gr])

    dv = rng.normal(0, 0.01, (n, 3))
    d.from_numpy(dv)
    u.from_numpy(rng.normal(0, 0.1, (n, 3)))
    rest.from_numpy(np.linalg.norm(dv, axis=1) * rng.uniform(0.8, 1.2, n))
    kc.from_numpy(np.stack([rng.uniform(1e3, 1e4, n), rng.uniform(0.1, 2.0, n)], 1))
    gv = rng.standard_normal((n, 3))
    g.from_numpy(gv)
    h = _both(force, out, gv, adjoint, hand)
    for got, want in ((h[:, :3], d.grad.to_numpy()), (h[:, 3:6], u.grad.to_numpy()),
                      (h[:, 6], rest.grad.to_numpy())):
        assert _rel(got, want) < 1e-12


def test_node_update_adjoint_matches_taichi_autodiff():
    """_node_update_adjoint equals Taichi's reverse mode of _node_update (gravity, linear and
    quadratic drag, floor push and Coulomb friction) on 400 random nodes, a quarter each
    above the floor, pushed and sticking, pushed and sliding, below it but pulled away (the
    clamp)."""
    from taichi_softbot.engines.mass_spring.engine import (N_NODE_PARAMS, NP_CC, NP_KC,
                                                         NP_MUD, NP_MUS)
    eng = _engine(floor=True, floor_height=0.0)
    assert eng._floor and eng._quad_drag
    n, dt, grav, mu_s, mu_d = 400, 1e-3, 9.81, 1.0, 0.5
    rng = np.random.default_rng(1)
    x = ti.Vector.field(3, float, shape=n, needs_grad=True)
    v = ti.Vector.field(3, float, shape=n, needs_grad=True)
    f = ti.Vector.field(3, float, shape=n, needs_grad=True)
    par = ti.Vector.field(N_NODE_PARAMS, float, shape=n)
    xn = ti.Vector.field(3, float, shape=n, needs_grad=True)
    vn = ti.Vector.field(3, float, shape=n, needs_grad=True)
    gx = ti.Vector.field(3, float, shape=n)
    gv = ti.Vector.field(3, float, shape=n)
    hand = ti.Vector.field(9, float, shape=n)
    kind = ti.field(ti.i32, shape=n)

    @ti.kernel
    def update():
        for i in range(n):
            xn[i], vn[i] = eng._node_update(x[i], v[i], f[i], par[i], dt, grav, 0.0)

    @ti.kernel
    def adjoint():
        for i in range(n):
            a, b, c = eng._node_update_adjoint(x[i], v[i], f[i], par[i], dt, grav, 0.0,
                                               gx[i], gv[i])
            hand[i] = ti.Vector([a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]])
            # which floor branch the node takes: 0 above, 1 clamp, 2 stick, 3 slide
            if x[i][2] < 0:
                kind[i] = 1
                an = par[i][NP_KC] * (-x[i][2]) - par[i][NP_CC] * v[i][2]
                if an > 0:
                    sp = ti.sqrt(vn[i][0] ** 2 + vn[i][1] ** 2)
                    kind[i] = ti.select(sp > 0, 3, 2)

    par_np = np.zeros((n, N_NODE_PARAMS))
    par_np[:, 0] = rng.uniform(500, 2000, n)              # 1 / m
    par_np[:, 1] = rng.uniform(0.1, 5.0, n)               # linear drag rate
    par_np[:, 2:8] = rng.uniform(0.0, 50.0, (n, 6))       # quadratic drag (+ and - faces)
    par_np[:, NP_KC] = rng.uniform(5e4, 1.5e5, n)
    par_np[:, NP_CC] = rng.uniform(100, 600, n)
    par_np[:, NP_MUS], par_np[:, NP_MUD] = mu_s, mu_d       # the node's friction coefficients
    xz = np.where(np.arange(n) % 4 == 0, rng.uniform(1e-4, 1e-3, n), -rng.uniform(1e-4, 1e-3, n))
    vel = rng.normal(0, 0.05, (n, 3))
    group = np.arange(n) % 4
    vel[group == 1, 2] = rng.uniform(1.0, 2.0, n // 4)              # pulled away: the clamp
    vel[group == 2, :2] *= 1e-3                                     # slow: sticks
    vel[group == 3, :2] = rng.uniform(0.5, 1.0, (n // 4, 2))        # fast: slides
    x.from_numpy(np.stack([rng.uniform(0, 0.1, n), rng.uniform(0, 0.1, n), xz], 1))
    v.from_numpy(vel)
    f.from_numpy(rng.normal(0, 1e-3, (n, 3)))
    par.from_numpy(par_np)
    gxv, gvv = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    gx.from_numpy(gxv)
    gv.from_numpy(gvv)
    update()
    xn.grad.from_numpy(gxv)
    vn.grad.from_numpy(gvv)
    update.grad()
    adjoint()
    # the branches reached: above the floor, the clamp, stick (vn planar 0) and slide
    k = kind.to_numpy()
    assert all((k == c).sum() >= 20 for c in range(4)), np.bincount(k)
    h = hand.to_numpy()
    for got, want in ((h[:, :3], x.grad.to_numpy()), (h[:, 3:6], v.grad.to_numpy()),
                      (h[:, 6:], f.grad.to_numpy())):
        assert _rel(got, want) < 1e-12


@pytest.mark.parametrize("mode", ["contact", "envelope"])
def test_contact_force_adjoint_matches_taichi_autodiff(mode):
    """_contact_force_adjoint equals Taichi's reverse mode of _contact_force for 300 touching
    voxel pairs (contact mode: both sides of its clamp at zero reached)."""
    eng = _engine(self_collision=mode)
    n = 300
    rng = np.random.default_rng(2)
    c0 = ti.Vector.field(3, float, shape=n, needs_grad=True)
    c1 = ti.Vector.field(3, float, shape=n, needs_grad=True)
    w0 = ti.Vector.field(3, float, shape=n, needs_grad=True)
    w1 = ti.Vector.field(3, float, shape=n, needs_grad=True)
    s0 = ti.field(float, shape=n, needs_grad=True)
    s1 = ti.field(float, shape=n, needs_grad=True)
    out = ti.Vector.field(3, float, shape=n, needs_grad=True)
    g = ti.Vector.field(3, float, shape=n)
    hand = ti.Vector.field(7, float, shape=n)
    clamped = ti.field(ti.i32, shape=n)

    @ti.kernel
    def force():
        for i in range(n):
            _, fv = eng._contact_force(c0[i], c1[i], w0[i], w1[i], s0[i], s1[i])
            out[i] = fv

    @ti.kernel
    def adjoint():
        for i in range(n):
            gd, gw, gs = eng._contact_force_adjoint(c0[i], c1[i], w0[i], w1[i], s0[i], s1[i],
                                                    g[i])
            hand[i] = ti.Vector([gd[0], gd[1], gd[2], gw[0], gw[1], gw[2], gs])
            touch, fv = eng._contact_force(c0[i], c1[i], w0[i], w1[i], s0[i], s1[i])
            clamped[i] = ti.select(touch and fv.dot(fv) == 0, 1, 0)

    reach = eng._c_reach
    sc = rng.uniform(0.9, 1.1, (n, 2))
    dirs = rng.standard_normal((n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dist = reach * sc.sum(1) * rng.uniform(0.5, 0.98, n)          # all touching
    a = rng.uniform(0, 0.1, (n, 3))
    c0.from_numpy(a)
    c1.from_numpy(a + dist[:, None] * dirs)
    w0.from_numpy(rng.normal(0, 10.0, (n, 3)))
    w1.from_numpy(rng.normal(0, 10.0, (n, 3)))
    s0.from_numpy(sc[:, 0])
    s1.from_numpy(sc[:, 1])
    gv = rng.standard_normal((n, 3))
    g.from_numpy(gv)
    h = _both(force, out, gv, adjoint, hand)
    if mode == "contact":
        assert 20 <= clamped.to_numpy().sum() <= n - 20
    gd = c1.grad.to_numpy()
    np.testing.assert_allclose(c0.grad.to_numpy(), -gd, rtol=1e-12, atol=1e-12 * np.abs(gd).max())
    assert _rel(h[:, :3], gd) < 1e-12
    gw = w1.grad.to_numpy()
    if mode == "contact":
        assert _rel(h[:, 3:6], gw) < 1e-12
    else:
        assert np.all(gw == 0) and np.all(h[:, 3:6] == 0)
    np.testing.assert_allclose(s0.grad.to_numpy(), s1.grad.to_numpy(), rtol=1e-12)
    assert _rel(h[:, 6], s0.grad.to_numpy()) < 1e-12


def test_cell_pressure_adjoint_matches_taichi_autodiff():
    """cell_pressure_adjoint (d loss / d F's columns, their rates, the rest volume) equals
    Taichi's reverse mode of a cell's 8 corner forces for 200 random deformed, moving cells."""
    from taichi_softbot.engines.mass_spring.volumetric import (SIGNS, cell_pressure,
                                                              cell_pressure_adjoint, corner_push)
    _engine(volumetric_stiffness=True)
    n = 200
    rng = np.random.default_rng(2)
    cols = ti.Vector.field(3, float, shape=(n, 6), needs_grad=True)   # f0 f1 f2 d0 d1 d2
    jr = ti.field(float, shape=n, needs_grad=True)
    kc = ti.Vector.field(2, float, shape=n)
    g = ti.Vector.field(3, float, shape=(n, 8))
    out = ti.Vector.field(3, float, shape=(n, 8), needs_grad=True)
    hand = ti.Vector.field(19, float, shape=n)

    @ti.kernel
    def force():
        for i in range(n):
            p, c0, c1, c2 = cell_pressure(cols[i, 0], cols[i, 1], cols[i, 2], cols[i, 3],
                                          cols[i, 4], cols[i, 5], kc[i][0], kc[i][1], jr[i])
            for c in ti.static(range(8)):
                out[i, c] = -corner_push(c, c0, c1, c2, p)

    @ti.kernel
    def adjoint():
        for i in range(n):
            h0 = ti.Vector([0.0, 0.0, 0.0])
            h1 = ti.Vector([0.0, 0.0, 0.0])
            h2 = ti.Vector([0.0, 0.0, 0.0])
            for c in ti.static(range(8)):
                h0 += SIGNS[c][0] * g[i, c]
                h1 += SIGNS[c][1] * g[i, c]
                h2 += SIGNS[c][2] * g[i, c]
            a0, a1, a2, b0, b1, b2, gj = cell_pressure_adjoint(
                cols[i, 0], cols[i, 1], cols[i, 2], cols[i, 3], cols[i, 4], cols[i, 5],
                kc[i][0], kc[i][1], jr[i], h0, h1, h2)
            hand[i] = ti.Vector([a0[0], a0[1], a0[2], a1[0], a1[1], a1[2], a2[0], a2[1], a2[2],
                                 b0[0], b0[1], b0[2], b1[0], b1[1], b1[2], b2[0], b2[1], b2[2],
                                 gj])

    F = np.eye(3)[None] + rng.normal(0, 0.1, (n, 3, 3))
    c = np.concatenate([F.transpose(0, 2, 1), rng.normal(0, 1.0, (n, 3, 3))], axis=1)
    cols.from_numpy(c)
    jr.from_numpy(rng.uniform(0.7, 1.4, n))
    kc.from_numpy(np.stack([rng.uniform(1e2, 1e3, n), rng.uniform(0.1, 1.0, n)], 1))
    gv = rng.standard_normal((n, 8, 3))
    g.from_numpy(gv)
    h = _both(force, out, gv, adjoint, hand)
    want = cols.grad.to_numpy()
    assert _rel(h[:, :9].reshape(n, 3, 3), want[:, :3]) < 1e-12
    assert _rel(h[:, 9:18].reshape(n, 3, 3), want[:, 3:]) < 1e-12
    assert _rel(h[:, 18], jr.grad.to_numpy()) < 1e-12


def _hook():
    """A flat hook whose tip overlaps its base diagonally at rest (a contact from the first
    step); lying on the floor it sinks into it."""
    mat = np.zeros((4, 3, 1), np.uint8)
    for x, y in [(1, 0), (2, 0), (3, 0), (3, 1), (3, 2), (2, 2), (1, 1)]:
        mat[x, y, 0] = 3
    mat[0, 0, 0] = 1
    return Morphology(mat, name="hook")


def _block():
    rng = np.random.default_rng(11)
    mat = np.where(rng.random((5, 3, 3)) < 0.5, 3, 1).astype(np.uint8)
    mat[1:, 1, 1] = 3
    mat[0] = 1
    return Morphology(mat, name="block-5x3x3")


@pytest.mark.slow
@pytest.mark.parametrize("case", ["drag", "floor+envelope", "floor+contact, checkpointed"])
def test_hand_written_gradient_equals_generated(case):
    """MassSpringAdjoint (hand-written sweep) and GeneratedMassSpringAdjoint (Taichi's
    kernel.grad of the split step) give the same fitness bit for bit and the same phase
    gradient to rounding (relative 1e-10), for a batch of 2 over 400 steps: the physical
    preset (drag) on a 5x3x3 block; with the floor and self-collision on a hook; the last in
    13-step checkpointed segments, recomputed from their checkpoints."""
    from taichi_softbot import grad
    from taichi_softbot.engines.mass_spring import GeneratedMassSpringAdjoint
    from taichi_softbot.grad_check import preset_with_steps
    from taichi_softbot.preset import load_preset
    from taichi_softbot.simulator import Simulator
    p = load_preset("physical")
    morph, segment = _block(), None
    if case != "drag":
        morph = _hook()
        p = p.replace(floor=True, floor_height=0.0,
                      self_collision="envelope" if "envelope" in case else "contact")
        segment = 13 if "checkpointed" in case else None
    p = preset_with_steps(p, 400)
    ph = np.random.default_rng(3).random((2,) + morph.shape)
    fit, g, hand = grad.value_and_grad(p, morph, ph, segment=segment, return_runner=True)
    assert (hand.n_seg > 1) == (segment is not None)
    batch = Simulator(p).prepare(morph, ph)
    gen = GeneratedMassSpringAdjoint(p, 2, batch.canvas, hand.steps, segment)
    f2, g2, _, _ = gen.value_and_grad(batch, lambda tr, ok: grad.metric_and_grad(p.metric, tr, ok))
    assert np.array_equal(fit, f2)
    assert np.abs(g2).max() > 1e-5
    assert _rel(g, g2) < 1e-10
    if case != "drag":            # both the floor and a contact act in this run
        e = hand.eng
        assert e.positions()[:, :, 2].min() < -1e-7 and e.n_cand.to_numpy().min() > 0
