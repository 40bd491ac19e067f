"""CPPN activation functions and the paper's two activation dictionaries (FD, RD).

Every function maps a float64 array to a float64 array of the same shape, element-wise, and is
safe for every finite input (1e308 included): no inf, no NaN, no floating-point warning.
The formulas are neat-python's scaled forms (its argument clips included) plus the paper's
five extra functions. Where a formula would overflow, the argument is clipped first so that the
result stays finite: square clips |z| to 1e150 and cube clips |z| to 1e100 (so neither exceeds
1e300), inv returns +-1e300 for |z| < 1e-300 and 0 at z = 0.

Researchers add a function or a dictionary by name::

    from evolution.registry import ACTIVATIONS, DICTIONARIES
    @ACTIVATIONS.register("my_fn")
    def my_fn(z): return np.tanh(z)          # float64 array in, float64 array out
    DICTIONARIES.register("my_dict", ["sin", "my_fn"])
"""
from __future__ import annotations

import numpy as np

from .registry import ACTIVATIONS, DICTIONARIES

#: Largest magnitude an activation returns for overflowing formulas (square, cube, inv).
BIG = 1e300
_SQUARE_CLIP = 1e150   # 1e150**2 = 1e300
_CUBE_CLIP = 1e100     # 1e100**3 = 1e300

# neat-python clips the argument of exp-like functions to +-60 *after* scaling (e.g. 5z);
# clipping z to +-60/scale first gives the same values without overflowing the product.
_SELU_LAMBDA = 1.0507009873554804934193349852946
_SELU_ALPHA = 1.6732632423543772848170429916717


def _f(z) -> np.ndarray:
    return np.asarray(z, dtype=np.float64)


@ACTIVATIONS.register("sigmoid")
def sigmoid(z):
    """1 / (1 + exp(-5z)), 5z clipped to +-60."""
    z = 5.0 * np.clip(_f(z), -12.0, 12.0)
    return 1.0 / (1.0 + np.exp(-z))


@ACTIVATIONS.register("tanh")
def tanh(z):
    """tanh(2.5z), 2.5z clipped to +-60."""
    return np.tanh(2.5 * np.clip(_f(z), -24.0, 24.0))


@ACTIVATIONS.register("sin")
def sin(z):
    """sin(5z), 5z clipped to +-60."""
    return np.sin(5.0 * np.clip(_f(z), -12.0, 12.0))


@ACTIVATIONS.register("gauss")
def gauss(z):
    """exp(-5 z^2), z clipped to +-3.4."""
    z = np.clip(_f(z), -3.4, 3.4)
    return np.exp(-5.0 * z ** 2)


@ACTIVATIONS.register("relu")
def relu(z):
    """max(z, 0)."""
    z = _f(z)
    return np.where(z > 0.0, z, 0.0)


@ACTIVATIONS.register("elu")
def elu(z):
    """z for z > 0, exp(z) - 1 otherwise."""
    z = _f(z)
    return np.where(z > 0.0, z, np.exp(np.minimum(z, 0.0)) - 1.0)


@ACTIVATIONS.register("lelu")
def lelu(z):
    """Leaky ReLU, leak 0.005."""
    z = _f(z)
    return np.where(z > 0.0, z, 0.005 * z)


@ACTIVATIONS.register("selu")
def selu(z):
    """Scaled ELU (lambda 1.0507, alpha 1.6733)."""
    z = _f(z)
    neg = _SELU_LAMBDA * _SELU_ALPHA * (np.exp(np.minimum(z, 0.0)) - 1.0)
    # lambda * z overflows only above 1.71e308; clip there so that 1e308-class inputs stay finite
    pos = _SELU_LAMBDA * np.clip(z, -1.7e308, 1.7e308)
    return np.where(z > 0.0, pos, neg)


@ACTIVATIONS.register("softplus")
def softplus(z):
    """0.2 * log(1 + exp(5z)), 5z clipped to +-60."""
    z = 5.0 * np.clip(_f(z), -12.0, 12.0)
    return 0.2 * np.log(1.0 + np.exp(z))


@ACTIVATIONS.register("identity")
def identity(z):
    """z."""
    return np.array(_f(z), dtype=np.float64, copy=True)


@ACTIVATIONS.register("clamped")
def clamped(z):
    """z clipped to [-1, 1]."""
    return np.clip(_f(z), -1.0, 1.0)


@ACTIVATIONS.register("inv")
def inv(z):
    """1/z, 0 at z = 0; +-1e300 where 1/z would exceed it."""
    z = _f(z)
    tiny = np.abs(z) < 1.0 / BIG
    safe = np.where(tiny, 1.0, z)
    out = 1.0 / safe
    return np.where(tiny, np.where(z == 0.0, 0.0, np.copysign(BIG, z)), out)


@ACTIVATIONS.register("log")
def log(z):
    """log(max(z, 1e-7))."""
    return np.log(np.maximum(_f(z), 1e-7))


@ACTIVATIONS.register("exp")
def exp(z):
    """exp(z), z clipped to +-60."""
    return np.exp(np.clip(_f(z), -60.0, 60.0))


@ACTIVATIONS.register("abs")
def abs_(z):
    """|z|."""
    return np.abs(_f(z))


@ACTIVATIONS.register("hat")
def hat(z):
    """max(0, 1 - |z|)."""
    return np.maximum(0.0, 1.0 - np.abs(_f(z)))


@ACTIVATIONS.register("square")
def square(z):
    """z^2, |z| clipped to 1e150."""
    return np.clip(_f(z), -_SQUARE_CLIP, _SQUARE_CLIP) ** 2


@ACTIVATIONS.register("cube")
def cube(z):
    """z^3, |z| clipped to 1e100."""
    return np.clip(_f(z), -_CUBE_CLIP, _CUBE_CLIP) ** 3


# --- the paper's extra functions (from the authors' code) ---

@ACTIVATIONS.register("neg_sin")
def neg_sin(z):
    """-sin(z) (unscaled, unlike neat-python's sin(5z))."""
    return -np.sin(_f(z))


@ACTIVATIONS.register("neg_abs")
def neg_abs(z):
    """-|z|."""
    return -np.abs(_f(z))


@ACTIVATIONS.register("neg_square")
def neg_square(z):
    """-z^2, |z| clipped to 1e150."""
    return -(np.clip(_f(z), -_SQUARE_CLIP, _SQUARE_CLIP) ** 2)


@ACTIVATIONS.register("sqrt_abs")
def sqrt_abs(z):
    """sqrt(|z|) (the paper's "squared absolute value")."""
    return np.sqrt(np.abs(_f(z)))


@ACTIVATIONS.register("neg_sqrt_abs")
def neg_sqrt_abs(z):
    """-sqrt(|z|)."""
    return -np.sqrt(np.abs(_f(z)))


#: The full dictionary: all 23 functions (paper: FD).
FD = ["sin", "neg_sin", "abs", "neg_abs", "square", "neg_square", "sqrt_abs", "neg_sqrt_abs",
      "sigmoid", "clamped", "cube", "exp", "gauss", "hat", "identity", "inv", "log", "relu",
      "selu", "lelu", "elu", "softplus", "tanh"]
#: The reduced dictionary (paper text): smooth functions only.
RD = ["sin", "neg_sin", "square", "neg_square", "sigmoid", "cube", "gauss", "log", "tanh"]

DICTIONARIES.register("fd", FD)
DICTIONARIES.register("rd", RD)
