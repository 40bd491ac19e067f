"""The Taichi runtime settings of taichi_softbot.backend: what reaches Taichi, a bad switch
value in one line, and the test suite's compile setting against the default's results."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from taichi_softbot import backend
from taichi_softbot.errors import SimulationError

ROOT = Path(__file__).resolve().parents[1]

# the `small` body (tests/conftest.py), paper preset, a batch of 2: trace and gradient
RESULTS = """
import sys, numpy as np
from taichi_softbot import Simulator, grad
from taichi_softbot.morphology import Morphology
r = np.random.default_rng(7)
m = Morphology(np.where(r.random((6, 3, 3)) < 0.5, 3, 1).astype(np.uint8), name="small-6x3x3")
ph = np.random.default_rng(3).random((2,) + m.shape)
np.savez(sys.argv[1], trace=Simulator("paper").run([m, m], ph).trace,
         grad=grad.value_and_grad("paper", m, ph)[1])
"""


def test_the_cfg_setting_reaches_taichi():
    import taichi as ti
    backend.init("cpu", "f64")
    assert ti.lang.impl.current_cfg().cfg_optimization is backend.cfg_optimization()
    assert backend.cfg_optimization() is False          # the suite's setting (conftest.py)


@pytest.mark.parametrize("name,call", [
    ("TAICHI_SOFTBOT_FAST_MATH", backend.fast_math),
    ("TAICHI_SOFTBOT_CFG_OPTIMIZATION", backend.cfg_optimization)])
def test_a_bad_switch_value_is_one_line(monkeypatch, name, call):
    monkeypatch.setenv(name, "maybe")
    with pytest.raises(SimulationError, match=f"{name} must be 0 or 1"):
        call()
    monkeypatch.delenv(name)
    assert call() is True                               # both default to on


@pytest.mark.slow
def test_the_suites_compile_setting_gives_the_defaults_results_to_rounding(small, tmp_path):
    """The suite compiles without Taichi's CFG passes (for time); a process with the default
    (the passes on) gives the same trace and gradient to 1e-12 of their largest entries."""
    from taichi_softbot import Simulator, grad
    out = tmp_path / "default.npz"
    env = dict(os.environ, TAICHI_SOFTBOT_CFG_OPTIMIZATION="1")
    res = subprocess.run([sys.executable, "-c", RESULTS, str(out)], capture_output=True,
                         text=True, cwd=ROOT, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    ref = np.load(out)
    ph = np.random.default_rng(3).random((2,) + small.shape)
    got = {"trace": Simulator("paper").run([small, small], ph).trace,
           "grad": grad.value_and_grad("paper", small, ph)[1]}
    for name in ("trace", "grad"):
        scale = np.abs(ref[name]).max()
        assert scale > 0 and np.abs(got[name] - ref[name]).max() <= 1e-12 * scale, name
