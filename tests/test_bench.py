"""The throughput benchmark counts the steps that run: the engines stop at the last trace
sample, so a preset whose trace ends early would credit steps that never ran."""
import numpy as np
import pytest

from taichi_softbot import Simulator, load_preset, load_morphology
from taichi_softbot.bench import stepped


@pytest.mark.parametrize("steps", [2, 37, 1000])
def test_stepped_preset_runs_exactly_its_steps(steps):
    p = load_preset("physical")
    dt = 6.3631221719457015e-06
    q = stepped(p, dt, steps)
    assert q.dt == dt and q.settle_time == 0.0
    if steps == 37:
        m = load_morphology("catheter_2")
        res = Simulator(q).run([m], np.full((1,) + m.shape, 0.25))
        assert res.steps == steps
        assert res.trace[0, -1, 0] == pytest.approx(steps * dt, rel=1e-12)   # last sample
