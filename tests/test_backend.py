"""The Taichi runtime settings of taichi_softbot.backend: a bad switch value is one line."""
import pytest

from taichi_softbot import backend
from taichi_softbot.errors import SimulationError


def test_a_bad_fast_math_value_is_one_line(monkeypatch):
    monkeypatch.setenv("TAICHI_SOFTBOT_FAST_MATH", "maybe")
    with pytest.raises(SimulationError, match="TAICHI_SOFTBOT_FAST_MATH must be 0 or 1"):
        backend.fast_math()
    monkeypatch.setenv("TAICHI_SOFTBOT_FAST_MATH", "0")
    assert backend.fast_math() is False
    monkeypatch.delenv("TAICHI_SOFTBOT_FAST_MATH")
    assert backend.fast_math() is True                  # the default
