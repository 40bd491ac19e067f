import pytest

from taichi_softbot.errors import RegistryError
from taichi_softbot.metrics import METRICS
from taichi_softbot.registry import Registry


def test_register_get_and_unknown_name():
    reg = Registry("widget", "taichi_softbot.test_widgets")

    @reg.register("spin")
    def spin():
        return 1

    assert reg.get("spin") is spin and "spin" in reg and reg.names() == ["spin"]
    with pytest.raises(RegistryError, match="unknown widget 'spun'; known: spin"):
        reg.get("spun")
    with pytest.raises(RegistryError, match="already registered"):
        reg.register("spin", lambda: 2)


def test_builtin_metrics_registered():
    assert {"dz", "yz_distance", "max_dz"} <= set(METRICS.names())


def test_every_builtin_module_exists():
    """The lazy imports of the registries name modules that exist (no silent skip)."""
    import importlib

    from evolution import registry as er
    from taichi_softbot.engines import ENGINES
    for reg in (ENGINES, er.OPTIMIZERS, er.DECODERS, er.ACTIVATIONS, er.DICTIONARIES,
                er.EXECUTORS):
        for mod in reg._builtin_modules:
            importlib.import_module(mod)
