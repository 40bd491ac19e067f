"""Activation functions: the paper's formulas, neat-python's definitions, overflow safety."""
import math
import warnings

import numpy as np
import pytest

from evolution.registry import ACTIVATIONS, DICTIONARIES

NEAT_NAMES = ["sigmoid", "tanh", "sin", "gauss", "relu", "elu", "lelu", "selu", "softplus",
              "identity", "clamped", "inv", "log", "exp", "abs", "hat", "square", "cube"]
EXTRA = ["neg_sin", "neg_abs", "neg_square", "sqrt_abs", "neg_sqrt_abs"]


def sweep():
    """Every magnitude from subnormal to the largest double, both signs, plus a fine grid."""
    mags = np.concatenate([[0.0, 5e-324, np.finfo(float).max], np.logspace(-320, 308, 1500)])
    return np.concatenate([mags, -mags, np.linspace(-15.0, 15.0, 3001)])


def test_dictionaries_hold_the_papers_functions():
    fd, rd = DICTIONARIES.get("fd"), DICTIONARIES.get("rd")
    assert len(fd) == 23 and len(set(fd)) == 23
    assert set(fd) == set(NEAT_NAMES) | set(EXTRA)
    assert sorted(rd) == sorted(["sin", "neg_sin", "square", "neg_square", "sigmoid", "cube",
                                 "gauss", "log", "tanh"])
    assert set(rd) <= set(fd)
    for name in fd:
        assert callable(ACTIVATIONS.get(name))


@pytest.mark.parametrize("name", NEAT_NAMES + EXTRA)
def test_finite_and_silent_for_every_finite_input(name):
    z = sweep()
    f = ACTIVATIONS.get(name)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            y = f(z)
    assert y.shape == z.shape and y.dtype == np.float64
    assert np.isfinite(y).all()
    # element-wise: a 2-D input gives the same values
    np.testing.assert_array_equal(f(z[:3000].reshape(100, 30)).ravel(), y[:3000])


@pytest.mark.parametrize("name", NEAT_NAMES)
def test_agrees_with_neat_python(name):
    """Same values as neat-python 2.0's scalar functions wherever those are finite and our
    overflow guards (square, cube, inv) are not active."""
    from neat.activations import ActivationFunctionSet
    ref_fn = ActivationFunctionSet().get(name)
    z = sweep()
    if name == "square":
        z = z[np.abs(z) <= 1e150]
    elif name == "cube":
        z = z[np.abs(z) <= 1e100]
    elif name == "inv":
        z = z[np.abs(z) >= 1e-300]
    ours = ACTIVATIONS.get(name)(z)
    ref = []
    for v in z:
        try:
            ref.append(ref_fn(float(v)))
        except OverflowError:
            ref.append(math.nan)
    ref = np.array(ref)
    ok = np.isfinite(ref)
    assert ok.mean() > 0.9
    # numpy's exp/log/tanh may differ from libm's in the last bit
    np.testing.assert_allclose(ours[ok], ref[ok], rtol=4e-16, atol=5e-16)


def test_formulas_and_clips():
    A = ACTIVATIONS.get
    z = np.array([-2.0, -0.3, 0.0, 0.4, 1.7])
    np.testing.assert_allclose(A("sigmoid")(z), 1 / (1 + np.exp(-5 * z)), rtol=1e-15)
    np.testing.assert_allclose(A("tanh")(z), np.tanh(2.5 * z), rtol=1e-15)
    np.testing.assert_allclose(A("sin")(z), np.sin(5 * z), rtol=1e-15)
    np.testing.assert_allclose(A("softplus")(z), 0.2 * np.log1p(np.exp(5 * z)), rtol=1e-10)
    np.testing.assert_allclose(A("gauss")(z), np.exp(-5 * z ** 2), rtol=1e-15)
    # the paper's extras are unscaled: -sin(z), not -sin(5z)
    np.testing.assert_array_equal(A("neg_sin")(z), -np.sin(z))
    np.testing.assert_array_equal(A("neg_abs")(z), -np.abs(z))
    np.testing.assert_array_equal(A("neg_square")(z), -z ** 2)
    np.testing.assert_array_equal(A("sqrt_abs")(np.array([4.0, -9.0])), [2.0, 3.0])
    np.testing.assert_array_equal(A("neg_sqrt_abs")(np.array([4.0, -9.0])), [-2.0, -3.0])
    np.testing.assert_array_equal(A("lelu")(np.array([-2.0, 3.0])), [-0.01, 3.0])
    np.testing.assert_array_equal(A("hat")(np.array([-2.0, 0.25, 0.0])), [0.0, 0.75, 1.0])
    np.testing.assert_array_equal(A("clamped")(np.array([-2.0, 0.5, 7.0])), [-1.0, 0.5, 1.0])
    # clips: gauss at +-3.4, exp at +-60, log at 1e-7
    assert A("gauss")(np.array([10.0]))[0] == math.exp(-5 * 3.4 ** 2)
    assert A("exp")(np.array([1e5]))[0] == math.exp(60.0)
    assert A("log")(np.array([-5.0]))[0] == math.log(1e-7)
    assert A("sigmoid")(np.array([1e308]))[0] == 1.0
    # overflow guards: square/cube never exceed 1e300, inv is 0 at 0 and +-1e300 near 0
    assert A("square")(np.array([-1e308]))[0] == pytest.approx(1e300, rel=1e-15)
    assert A("neg_square")(np.array([1e308]))[0] == pytest.approx(-1e300, rel=1e-15)
    assert A("cube")(np.array([-1e308]))[0] == pytest.approx(-1e300, rel=1e-15)
    assert A("cube")(np.array([1e200]))[0] == pytest.approx(1e300, rel=1e-15)
    np.testing.assert_array_equal(A("inv")(np.array([0.0, 1e-320, -1e-320, 4.0])),
                                  [0.0, 1e300, -1e300, 0.25])


def test_researchers_can_register_functions_and_dictionaries():
    @ACTIVATIONS.register("test_softsign", overwrite=True)
    def softsign(z):
        z = np.asarray(z, dtype=np.float64)
        return z / (1.0 + np.abs(z))

    DICTIONARIES.register("test_dict", ["sin", "test_softsign"], overwrite=True)
    assert ACTIVATIONS.get("test_softsign")(np.array([1.0]))[0] == 0.5
    assert DICTIONARIES.get("test_dict") == ["sin", "test_softsign"]
    from evolution.neat.config import NEATConfig
    NEATConfig(activation_options=DICTIONARIES.get("test_dict")).check()
