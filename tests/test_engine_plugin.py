"""A plugin engine brings its own adjoint: the toy oscillator of tests/plugins registers an
engine and a SegmentedAdjoint from outside the package, and `gradcheck` checks its gradient
through the shared checkpointed driver; gradcheck's kink test on known functions."""
import json
from pathlib import Path

import numpy as np
import pytest

from taichi_softbot.morphology import Morphology

PLUGINS = Path(__file__).resolve().parent / "plugins"


@pytest.fixture(scope="module")
def toy():
    import sys
    sys.path.insert(0, str(PLUGINS))
    try:
        import toy_oscillator
    finally:
        sys.path.remove(str(PLUGINS))
    return toy_oscillator


@pytest.fixture(scope="module")
def body():
    rng = np.random.default_rng(3)
    mat = np.where(rng.random((4, 2, 2)) < 0.6, 3, 1).astype(np.uint8)
    mat[3, 1, 1] = 3          # the traced corner voxel is active
    mat[3, 0, 0] = 1          # and one voxel of the x face passive
    return Morphology(mat, name="toy-4x2x2")


def test_plugin_engine_gradcheck_through_the_cli(toy, body, tmp_path, capsys):
    """`gradcheck --engine toy_oscillator`: the plugin's adjoint (200 steps, checkpointed in
    15-step segments) within 1e-7 of central differences, every check smooth."""
    from taichi_softbot.cli import main
    from taichi_softbot.engines import ADJOINTS, ENGINES
    from taichi_softbot.formats import write_morphology
    assert "toy_oscillator" in ENGINES and "toy_oscillator" in ADJOINTS
    path = tmp_path / "toy.json"
    write_morphology(body, path)
    rc = main(["gradcheck", "--morphology", str(path), "--engine", "toy_oscillator",
               "--steps", "200", "--directions", "2", "--voxels", "2", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["engine"] == "toy_oscillator"
    assert out["non_smooth"] == [] and out["smooth_checks"] == 4
    assert out["max_rel_error"] < 1e-7, out
    assert max(abs(r["autodiff"]) for r in out["checks"]) > 1e-6      # not a zero gradient


@pytest.mark.slow
def test_plugin_adjoint_segments_agree_and_value_is_the_forward_run(toy, body):
    """The driver's checkpointing: 200 steps as one segment, 15-step (default) and 7-step
    segments give the same gradient to rounding; the fitness is the forward run's, bit for bit.
    The oscillators are independent, so the gradient is non-zero exactly on the active voxels
    of the traced x face."""
    from taichi_softbot import grad
    from taichi_softbot.grad_check import preset_with_steps
    from taichi_softbot.preset import load_preset
    p = preset_with_steps(load_preset("paper").replace(free_end="x_face"), 200,
                          engine="toy_oscillator")
    ph = np.random.default_rng(5).random((2,) + body.shape)
    fit, g1, runner = grad.value_and_grad(p, body, ph, segment=200, return_runner=True)
    assert runner.n_seg == 1
    fit_d, gd, runner = grad.value_and_grad(p, body, ph, return_runner=True)
    assert (runner.K, runner.n_seg) == (15, 14)
    _, g7 = grad.value_and_grad(p, body, ph, segment=7)
    assert np.array_equal(fit, fit_d) and np.array_equal(fit, grad.fitness(p, body, ph))
    for g in (gd, g7):
        assert np.abs(g - g1).max() <= 1e-12 * np.abs(g1).max()
    face = np.zeros(body.shape, dtype=bool)
    face[-1] = True
    assert np.all(g1[:, ~(body.active & face)] == 0.0)
    assert np.abs(g1[:, body.active & face]).min() > 0


def test_kink_gap_tells_a_kink_from_curvature():
    """One-sided differences of smooth functions (curvature up to 1.6e5 times the slope) leave
    no kink gap; a slope jump 3e-8, 3e-7 or 5e-7 from the point leaves one of its order."""
    from taichi_softbot.grad_check import KINK_TOL, kink_gap
    h = 1e-6

    def one_sided(f, x=0.0):
        return [(f(x + h) - f(x)) / h, (f(x) - f(x - h)) / h,
                (f(x + h / 10) - f(x)) / (h / 10), (f(x) - f(x - h / 10)) / (h / 10)]

    smooth = lambda x: np.sin(40.0 * x + 0.3)               # f'' / f' ~ 40 * 40
    assert kink_gap(*one_sided(smooth)) / 40.0 < 0.1 * KINK_TOL
    bent = lambda x: np.cos(40.0 * x) + 1e-2 * x            # f'' / f' = -1.6e5: still smooth
    assert kink_gap(*one_sided(bent)) / 1e-2 < 0.1 * KINK_TOL
    for at in (3e-7, 3e-8, -5e-7):
        kink = lambda x: np.sin(40.0 * x + 0.3) + 0.1 * abs(x - at)    # slope jump 0.2
        assert kink_gap(*one_sided(kink)) / 40.0 > 3 * KINK_TOL


def test_a_check_is_resolved_at_the_largest_scale_where_its_differences_agree():
    """gradcheck's classification on known functions: a smooth function is checked at h; a
    slope jump between h/10 and h moves the check to h/10; a slope jump within h/10, or small
    jumps at every scale (a body in many contacts), leaves it unresolved ("smooth": false); a
    wrong derivative on a smooth stretch is still reported as an error."""
    from taichi_softbot.grad_check import classify
    h = 1e-6
    steps = [h, h / 10, h / 100]

    def check(f, ad):
        fs = [f(sgn * s) for s in steps for sgn in (1.0, -1.0)]
        return classify(ad, f(0.0), fs, steps)

    smooth = lambda x: np.sin(40.0 * x + 0.3)
    slope = 40.0 * np.cos(0.3)
    c = check(smooth, slope)
    assert c["smooth"] and c["h_used"] == h and c["rel"] < 1e-8
    wrong = check(smooth, slope * (1 + 1e-3))       # an adjoint 0.1% off is not excused
    assert wrong["smooth"] and 5e-4 < wrong["rel"] < 2e-3
    for at in (3e-7, -5e-7):                        # a kink between h/10 and h
        c = check(lambda x: smooth(x) + 0.1 * abs(x - at), slope - 0.1 * np.sign(at))
        assert c["smooth"] and c["h_used"] == h / 10 and c["rel"] < 1e-8
    c = check(lambda x: smooth(x) + 0.1 * abs(x - 3e-9), slope - 0.1)   # within h/100
    assert not c["smooth"]
    # slope jumps of 1e-3 of the slope at random places on every scale from 1e-9 to 1e-5
    where = np.random.default_rng(0).choice([-1.0, 1.0], 60) * np.logspace(-9, -5, 60)
    rough = lambda x: smooth(x) + 0.02 * np.abs(x - where).sum()
    c = check(rough, slope)
    assert not c["smooth"]
