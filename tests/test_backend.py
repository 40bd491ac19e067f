"""taichi_softbot.backend: a bad switch value is one line; the cache of field-holding objects
keeps the most recently used of the current runtime only."""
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


def test_the_runtime_cache_keeps_the_latest_of_the_current_runtime(monkeypatch):
    cache, built = backend.RuntimeCache(2), []

    def get(key):
        return cache.get(key, lambda: built.append(key) or object())

    monkeypatch.setitem(backend._state, "generation", 7)
    a = get("a")
    assert get("a") is a and built == ["a"]                 # built once
    get("b"), get("a"), get("c")                            # "b" least recently used: dropped
    assert len(cache) == 2 and get("a") is a and built == ["a", "b", "c"]
    get("b")
    assert built == ["a", "b", "c", "b"]
    monkeypatch.setitem(backend._state, "generation", 8)     # a restart freed their fields
    assert get("a") is not a and len(cache) == 1
