"""Shared fixtures. Every test uses the CPU backend in float64 (one Taichi runtime per session)."""
import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def authors():
    from taichi_softbot import load_set
    return load_set("authors")


@pytest.fixture(scope="session")
def catheter_2():
    from taichi_softbot import load_morphology
    return load_morphology("catheter_2")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
