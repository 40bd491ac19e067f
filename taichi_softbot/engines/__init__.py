"""Simulation engines behind one interface (see base.py); registered by name in ENGINES."""
from ..registry import Registry

ENGINES = Registry("engine", "taichi_softbot.engines",
                   builtin_modules=["taichi_softbot.engines.voxel_body",
                                    "taichi_softbot.engines.mass_spring",
                                    "taichi_softbot.engines.mass_spring_nodes",
                                    "taichi_softbot.engines.mpm"])
