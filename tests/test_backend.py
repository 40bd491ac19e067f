"""The Taichi runtime settings of taichi_softbot.backend: the compile setting of reverse sweeps
is scoped to them and restored, also on an error; a bad environment value is one line."""
import pytest

from taichi_softbot import backend
from taichi_softbot.errors import SimulationError


def test_reverse_mode_kernels_scope_the_cfg_setting_and_restore_it(monkeypatch):
    import taichi as ti
    backend.init("cpu", "f64")
    cfg = ti.lang.impl.current_cfg()
    assert cfg.cfg_optimization is True                     # forward kernels: Taichi's default
    for value in ("0", "1"):
        monkeypatch.setenv("TAICHI_SOFTBOT_REVERSE_CFG_OPTIMIZATION", value)
        with backend.reverse_mode_kernels():
            assert cfg.cfg_optimization is (value == "1")
        assert cfg.cfg_optimization is True
    monkeypatch.setenv("TAICHI_SOFTBOT_REVERSE_CFG_OPTIMIZATION", "0")
    with pytest.raises(RuntimeError):
        with backend.reverse_mode_kernels():
            raise RuntimeError("a failing sweep")
    assert cfg.cfg_optimization is True
    monkeypatch.delenv("TAICHI_SOFTBOT_REVERSE_CFG_OPTIMIZATION")
    assert backend.reverse_cfg_optimization() is True       # the default: Taichi's passes


@pytest.mark.parametrize("name,call", [
    ("TAICHI_SOFTBOT_FAST_MATH", backend.fast_math),
    ("TAICHI_SOFTBOT_REVERSE_CFG_OPTIMIZATION", backend.reverse_cfg_optimization)])
def test_a_bad_switch_value_is_one_line(monkeypatch, name, call):
    monkeypatch.setenv(name, "maybe")
    with pytest.raises(SimulationError, match=f"{name} must be 0 or 1"):
        call()
