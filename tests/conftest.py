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


@pytest.fixture(scope="session")
def small():
    """6x3x3, half active, x=0 slab fixed: quick to compile and run; the same batch shapes in
    every file that uses it, so its kernels are compiled once per worker."""
    from taichi_softbot.morphology import Morphology
    r = np.random.default_rng(7)
    return Morphology(np.where(r.random((6, 3, 3)) < 0.5, 3, 1).astype(np.uint8),
                      name="small-6x3x3")


@pytest.fixture(scope="session")
def small_file(small, tmp_path_factory):
    """`small` written as a morphology file (for the command lines)."""
    from taichi_softbot.formats import write_morphology
    path = tmp_path_factory.mktemp("sams") / "small.json"
    write_morphology(small, path)
    return path


@pytest.fixture(scope="session")
def gradient_preset():
    """`physical` (mass_spring, whose adjoint compiles in about 2 s where voxel_body's takes
    about 25 s in every process) cut to 200 steps, one actuation cycle: the physics of the
    tests about where gradients are computed and what reaches the run store."""
    from taichi_softbot.grad_check import preset_with_steps
    from taichi_softbot.preset import load_preset
    p = preset_with_steps(load_preset("physical"), 200)
    return p.replace(name="physical-short", actuation_period=p.duration)


@pytest.fixture(scope="session")
def gradient_preset_file(gradient_preset, tmp_path_factory):
    """gradient_preset as a preset file, for the command lines."""
    import yaml
    path = tmp_path_factory.mktemp("preset") / "physical-short.yaml"
    path.write_text(yaml.safe_dump(gradient_preset.to_dict()))
    return path


# Each test file runs on one xdist worker (`--dist loadgroup`, pyproject.toml), so that its
# kernels compile once in that process. These files build the same voxel_body gradient
# engines (paper preset, the 6x3x3 `small` body, batches of 1 and 2, whole-run and 5-step
# segments): one worker runs them all, and each adjoint engine compiles once.
SHARED_WORKER = {"test_budget.py", "test_determinism.py", "test_grad.py", "test_run.py"}
# the groups that take longest (TEST_TIMES_LOG, docs/testing.md), longest first: they start
# first and the short files fill the end, so that neither worker waits for the other
LONGEST_FIRST = ["voxel-body-gradients", "test_executors.py", "test_mpm.py",
                 "test_mass_spring.py", "test_lockstep.py", "test_quick_grid.py",
                 "test_voxel_body.py", "test_mass_spring_adjoint.py", "test_mass_spring_joins.py",
                 "test_materials.py", "test_diverse_groups.py", "test_experiment.py",
                 "test_show.py", "test_gpu_check_script.py"]


def _group(item) -> str:
    name = item.path.name
    return "voxel-body-gradients" if name in SHARED_WORKER else name


def pytest_collection_modifyitems(config, items):
    if not config.pluginmanager.hasplugin("xdist"):
        return
    rank = {g: i for i, g in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(_group(item), len(rank)))     # stable: file order kept
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_group(item)))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """With TEST_TIMES_LOG=FILE, append each test's wall and CPU seconds (this process and its
    reaped children) and the seconds Taichi spent compiling kernels in this process, as it
    ends: a profile that survives a killed run and, unlike wall time, hardly depends on the
    machine's load."""
    path = os.environ.get("TEST_TIMES_LOG")
    if not path:
        yield
        return
    import resource
    import time

    def cpu():
        a, b = (resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
        return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime
    def compiling():
        # Taichi's total compile time of the current runtime (0 before the first ti.init)
        try:
            import taichi as ti
            prog = ti.lang.impl.get_runtime().prog
            return (id(prog), prog.get_total_compilation_time() if prog else 0.0)
        except Exception:
            return (None, 0.0)
    t0, c0, k0 = time.perf_counter(), cpu(), compiling()
    yield
    k1 = compiling()
    comp = k1[1] - (k0[1] if k0[0] == k1[0] else 0.0)
    with open(path, "a") as f:
        f.write(f"{time.perf_counter() - t0:.2f} {cpu() - c0:.2f} {comp:.2f} {item.nodeid}\n")
