"""The processes and dask executors: same result as `local` for any worker count, through the
loss of a worker in the middle of a generation; dask stays optional.

One pool of 2 processes and one local Dask cluster of 2 workers are shared by the tests of
this module (a worker's start and first compile cost seconds); runs reach them through
`ResolvedRun.make_executor`, after checking that the command line asked for them.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evolution.config import ResolvedRun
from evolution.evaluate import EvaluationTask, evaluate_task
from evolution.executor_processes import (CRASH_ENV, ProcessesExecutor, join_slices,
                                          padded_slices, threads_per_worker)
from evolution.executors import make_executor
from evolution.run import main
from evolution.store import TIMING_COLUMNS, RunStore
from taichi_softbot.errors import ConfigError, SimulationError
from taichi_softbot.preset import load_preset

ROOT = Path(__file__).resolve().parents[1]
RUN = ["--algo", "neat", "--dict", "fd", "--pop-size", "7", "--seed", "4", "--quiet"]
GENERATIONS = 3


# -- shared workers -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def crash_dir(tmp_path_factory):
    """The folder of the crash test hook, known to every worker started by this module."""
    folder = tmp_path_factory.mktemp("crash")
    old = os.environ.get(CRASH_ENV)
    os.environ[CRASH_ENV] = str(folder)
    yield folder
    if old is None:
        os.environ.pop(CRASH_ENV, None)
    else:
        os.environ[CRASH_ENV] = old


def arm_crash(folder: Path, wait_for_slices: int) -> None:
    """Make one worker die in its next slice, after `wait_for_slices` other slices are done."""
    for p in folder.iterdir():
        p.unlink()
    (folder / "crash").write_text(str(wait_for_slices))


@pytest.fixture(scope="module")
def shared(crash_dir):
    pools = {"processes": make_executor("processes", options={"workers": 2}),
             "dask": make_executor("dask", options={"workers": 2})}
    yield pools
    for ex in pools.values():
        ex.close()


class _Borrowed:
    """A shared executor lent to one run: the run's close() leaves it open."""

    def __init__(self, ex):
        self.ex = ex

    def evaluate(self, task):
        return self.ex.evaluate(task)

    def close(self):
        pass


def run_with(shared, monkeypatch, out, name, *extra, base=RUN):
    """`python -m evolution.run` on the shared executor `name` (2 workers); returns rc."""
    def factory(resolved):
        assert resolved.run.executor == name
        assert resolved.run.executor_options.get("workers") == 2
        return _Borrowed(shared[name])

    monkeypatch.setattr(ResolvedRun, "make_executor", factory)
    return main([*base, "--out", str(out), "--executor", name, *extra])


def outcome(out: Path) -> dict:
    """What a run produced, timing columns left out: history rows and every champion file."""
    rows = [{k: v for k, v in r.items() if k not in TIMING_COLUMNS}
            for r in RunStore(out).read_history()]
    champs = {p.name: p.read_text() for p in sorted((out / "champions").iterdir())}
    return {"history": rows, "champions": champs,
            "champion": json.loads((out / "champion.json").read_text())}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "run"
    assert main([*RUN, "--out", str(out), "--generations", str(GENERATIONS)]) == 0
    ref = outcome(out)
    assert len(ref["history"]) == GENERATIONS and len(ref["champions"]) == GENERATIONS
    return ref


# -- slicing ----------------------------------------------------------------------------------
class _SumSimulator:
    """dz of a pair = sum of its phases; records the batch sizes it was called with."""

    def __init__(self):
        self.sizes = []

    def run(self, morphs, phases):
        from taichi_softbot.simulator import BatchResult
        B = len(morphs)
        self.sizes.append(B)
        trace = np.zeros((B, 2, 4))
        trace[:, 1, 3] = phases.reshape(B, -1).sum(axis=1)
        return BatchResult(trace, np.zeros(B, dtype=np.int32), np.full(B, np.nan), 1e-3, 2)


@pytest.mark.parametrize("C,parts", [(7, 2), (7, 3), (6, 4), (5, 5), (3, 8), (1, 2)])
def test_padded_slices_share_one_shape_and_join_back_in_order(authors, rng, C, parts):
    task = EvaluationTask(rng.uniform(-1, 1, size=(C, 2, 20, 8, 8)), authors[:2],
                          load_preset("paper"))
    slices, counts = padded_slices(task, parts)
    size = slices[0].n_controllers
    assert sum(counts) == C and len(slices) == -(-C // size) <= min(parts, C)
    assert len({s.n_controllers for s in slices}) == 1       # one batch shape for every worker
    sim = _SumSimulator()
    joined = join_slices([evaluate_task(s, sim) for s in slices], counts)
    whole = evaluate_task(task, _SumSimulator())
    np.testing.assert_array_equal(joined.pair_fitness, whole.pair_fitness)
    np.testing.assert_array_equal(joined.fitness, whole.fitness)
    assert len(joined.reasons) == C


def test_each_worker_gets_an_equal_share_of_the_cores():
    cores = len(os.sched_getaffinity(0))
    assert threads_per_worker(1) == cores
    assert threads_per_worker(2) == max(1, cores // 2)
    assert threads_per_worker(4 * cores) == 1
    assert threads_per_worker(2, threads=3) == 3          # run.threads wins


# -- result independence ----------------------------------------------------------------------
@pytest.mark.slow
def test_a_run_does_not_depend_on_the_executor_or_the_worker_count(
        shared, reference, tmp_path, monkeypatch):
    # processes: 2 generations, then resumed to the third (with --workers on the resume line)
    out = tmp_path / "processes"
    assert run_with(shared, monkeypatch, out, "processes", "--workers", "2",
                    "--generations", str(GENERATIONS - 1)) == 0
    pids = shared["processes"].worker_pids
    assert len(pids) == 2
    assert main(["--resume", str(out), "--generations", str(GENERATIONS), "--workers", "2",
                 "--quiet"]) == 0
    assert RunStore(out).read_config()["run"]["executor_options"] == {"workers": 2}
    assert outcome(out) == reference
    ex = shared["processes"]
    assert ex.worker_pids == pids and ex.restarts == 0       # the same pool all along
    assert {i["pid"] for i in ex.log} <= set(pids)         # all done in the pool's workers
    # every worker started Taichi once and built one batch shape (slices padded alike)
    assert all(i["runtime"] == 1 and i["shapes"] == 1 for i in ex.log)

    out = tmp_path / "dask"
    assert run_with(shared, monkeypatch, out, "dask", "--workers", "2",
                    "--generations", str(GENERATIONS)) == 0
    assert outcome(out) == reference
    dask_pids = set(shared["dask"].client.run(os.getpid).values())
    assert len(dask_pids) == 2 and {i["pid"] for i in shared["dask"].log} <= dask_pids
    assert all(i["runtime"] == 1 for i in shared["dask"].log)


@pytest.mark.slow
def test_any_split_among_workers_gives_the_fitness_of_one_local_batch(shared, authors, rng):
    task = EvaluationTask(rng.uniform(-1.5, 1.5, size=(7, 3, 20, 8, 8)), authors,
                          load_preset("paper"))
    task.phases[2, 1, 0, 0, 0] = np.nan                      # one controller fails in a slice
    with make_executor("local") as local:
        ref = local.evaluate(task)
    assert ref.n_failed == 1 and np.isfinite(ref.fitness[[0, 1, 3, 4, 5, 6]]).all()
    got = [shared["processes"].evaluate(task)]
    dask = shared["dask"]
    for slices in (3,):                                      # 2 workers, 3 slices of 3
        dask.options.slices = slices
        try:
            got.append(dask.evaluate(task))
        finally:
            dask.options.slices = None
    for res in got:
        np.testing.assert_array_equal(res.pair_fitness, ref.pair_fitness)
        np.testing.assert_array_equal(res.fitness, ref.fitness)
        assert res.reasons == ref.reasons


# -- gradients on the workers ----------------------------------------------------------------------
GRADIENT_RUNS = {   # algo -> (its arguments, gradient slices per run)
    "gradient": (["--algo", "gradient", "--generations", "3",
                  "--set", "algorithm.patience=2"], 3),
    "neat+gradient": (["--algo", "neat+gradient", "--dict", "fd", "--generations", "2",
                       "--set", "algorithm.pop_size=4", "--set", "algorithm.every=1",
                       "--set", "algorithm.steps=2"], 2 * (1 + 2)),
}


def assert_close(a, b, path="", rtol=1e-9):
    """a == b, numbers to `rtol` (strings of numbers too), everything else exactly."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for k in a:
            assert_close(a[k], b[k], f"{path}.{k}", rtol)
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_close(x, y, f"{path}[{i}]", rtol)
    elif isinstance(a, str) and a.startswith("{"):
        assert_close(json.loads(a), json.loads(b), path, rtol)
    else:
        try:
            x, y = float(a), float(b)
        except (TypeError, ValueError):
            assert a == b, path
            return
        assert x == pytest.approx(y, rel=rtol, abs=1e-15, nan_ok=True), path


@pytest.mark.slow
@pytest.mark.parametrize("algo", sorted(GRADIENT_RUNS))
def test_gradient_optimisers_evaluate_on_the_workers_and_match_local(
        shared, small_file, gradient_preset_file, tmp_path, monkeypatch, algo):
    """A gradient optimiser's run with --executor processes --workers 2 writes what the local
    run with the workers' thread count writes: bit for bit with kernels compiled without fast
    math (`gradient`: each run its own command), to rounding with fast math (the default: a
    gradient's last bits then follow the memory alignment of each process's fields); and its
    gradients are computed in the workers (docs/gradients.md, "Determinism")."""
    args, n_grad = GRADIENT_RUNS[algo]
    threads = shared["processes"].worker_threads
    assert shared["dask"].worker_threads(2) == threads
    base = [*args, "--sams", str(small_file), "--preset", str(gradient_preset_file), "--seed", "3",
            "--threads", str(threads), "--quiet"]

    def command(name, env, tag):
        """`python -m evolution.run` on executor `name`, as a user starts it; its outcome."""
        out = tmp_path / f"{tag}-{name}"
        extra = [] if name == "local" else ["--executor", name, "--workers", "2"]
        subprocess.run([sys.executable, "-m", "evolution.run", *base, *extra, "--out",
                        str(out)], check=True, capture_output=True, env=env)
        return outcome(out)

    gens = int(args[args.index("--generations") + 1])
    if algo == "gradient":
        # each executor started as a user starts it, kernels without fast math: the same
        # history, bit for bit (TAICHI_SOFTBOT_FAST_MATH=0, inherited by the workers)
        exact = dict(os.environ, TAICHI_SOFTBOT_FAST_MATH="0")
        ref = command("local", exact, tag="exact")
        assert command("processes", exact, tag="exact") == ref
    else:
        # the local reference run in this process: the command line's code path, without
        # a new process that would compile the same kernels again
        assert main([*base, "--out", str(tmp_path / "fast-local")]) == 0
        ref = outcome(tmp_path / "fast-local")
    assert len(ref["history"]) == len(ref["champions"]) == gens
    # fast math, the module's pool (its log shows where the gradients were computed)
    ex = shared["processes"]
    logged = len(ex.log)
    assert run_with(shared, monkeypatch, tmp_path / "pool", "processes", "--workers", "2",
                    base=base) == 0
    assert_close(outcome(tmp_path / "pool"), ref)
    grads = [i for i in ex.log[logged:] if i["need"] == "values+grad"]
    assert len(grads) == n_grad and all(i["pid"] != os.getpid() for i in grads)
    assert all(i["runtime"] == 1 for i in ex.log[logged:])     # no runtime reset


@pytest.mark.slow
def test_gradient_tasks_on_the_workers_equal_local_ones_to_rounding(shared, small_file,
                                                                   gradient_preset):
    """Gradient evaluations on the CPU: the fitness is bit for bit the same on every
    executor, split and thread count; the gradient bit for bit when the same task is evaluated
    again in a runtime, also after a gradient of another batch shape, and to rounding in a
    process with another history (here the workers of earlier tests) or thread count."""
    from taichi_softbot.formats import read_morphology
    m = read_morphology(small_file)
    # 2 controllers: on 2 workers, slices of the one-pair shape that the gradient runs above
    # compiled there; here, a batch of 2 after one of 1
    task = EvaluationTask(np.random.default_rng(2).uniform(0, 1, (2, 1) + m.shape), [m],
                          gradient_preset, need="values+grad")
    threads = shared["processes"].worker_threads            # of every worker here
    other_task = EvaluationTask(np.random.default_rng(5).uniform(0, 1, (1, 1) + m.shape), [m],
                                gradient_preset, need="values+grad")
    with make_executor("local", threads=threads) as local:
        whole = local.evaluate(task)                        # 1 batch of 2
        local.evaluate(other_task)                          # fields of another shape
        again = local.evaluate(task)
    with make_executor("local", threads=threads + 1) as other:
        more = other.evaluate(task)
    np.testing.assert_array_equal(again.grad, whole.grad)
    assert whole.grad.shape == (2, 1) + m.shape and np.isfinite(whole.grad).all()
    scale = np.abs(whole.grad).max()
    assert scale > 0
    for name in ("processes", "dask"):
        shared[name].evaluate(other_task)
        got = shared[name].evaluate(task)
        np.testing.assert_array_equal(got.fitness, whole.fitness)
        np.testing.assert_array_equal(got.sim_steps, whole.sim_steps)
        np.testing.assert_allclose(got.grad, whole.grad, rtol=1e-9, atol=1e-12 * scale)
    np.testing.assert_array_equal(more.fitness, whole.fitness)
    np.testing.assert_allclose(more.grad, whole.grad, rtol=1e-9, atol=1e-12 * scale)


# -- a worker lost in the middle of a generation -------------------------------------------------
@pytest.mark.slow
def test_processes_rebuild_the_pool_and_resubmit_only_the_lost_slice(
        shared, reference, crash_dir, tmp_path, monkeypatch):
    ex = shared["processes"]
    restarts, resubmitted, logged = ex.restarts, ex.resubmitted, len(ex.log)
    arm_crash(crash_dir, wait_for_slices=1)      # dies once the other worker's slice is back
    out = tmp_path / "run"
    assert run_with(shared, monkeypatch, out, "processes", "--workers", "2",
                    "--generations", str(GENERATIONS)) == 0
    assert (crash_dir / "crashed").exists()                  # a worker really died
    assert outcome(out) == reference
    assert ex.restarts == restarts + 1
    assert ex.resubmitted == resubmitted + 1                 # the finished slice was kept
    survivor = ex.log[logged]["pid"]                         # the slice finished before
    assert survivor not in ex.worker_pids and len(ex.worker_pids) == 2


@pytest.mark.slow
def test_dask_reruns_the_slice_of_a_lost_worker(shared, reference, crash_dir, tmp_path,
                                                monkeypatch):
    client = shared["dask"].client or shared["dask"].connect()
    before = set(client.run(os.getpid).values())
    arm_crash(crash_dir, wait_for_slices=1)
    out = tmp_path / "run"
    assert run_with(shared, monkeypatch, out, "dask", "--workers", "2",
                    "--generations", str(GENERATIONS)) == 0
    assert (crash_dir / "crashed").exists()
    assert outcome(out) == reference
    client.wait_for_workers(2, timeout=60)                   # the nanny restarts the lost one
    after = set(client.run(os.getpid).values())
    assert len(after) == 2 and len(before & after) == 1


def test_a_worker_that_keeps_dying_gives_a_one_line_error(crash_dir, authors, rng):
    task = EvaluationTask(rng.uniform(-1, 1, size=(2, 3, 20, 8, 8)), authors,
                          load_preset("paper"))
    arm_crash(crash_dir, wait_for_slices=0)
    with ProcessesExecutor(options={"workers": 1, "max_restarts": 0}) as ex:
        with pytest.raises(SimulationError, match="died 1 times") as err:
            ex.evaluate(task)
    assert "\n" not in str(err.value) and ex.worker_pids == []


# -- dask is optional -----------------------------------------------------------------------------
def test_without_dask_the_dask_executor_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)    # `import distributed` fails
    out = tmp_path / "run"
    assert main(["--executor", "dask", "--generations", "1", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install .[dask]" in err
    assert not out.exists()                                  # refused before the run started
    with pytest.raises(ConfigError, match=r"pip install \.\[dask\]"):
        make_executor("dask")


def test_dask_is_not_imported_until_the_executor_is_built():
    code = ("import sys; from evolution.registry import EXECUTORS; EXECUTORS.get('dask'); "
            "print(any(m.split('.')[0] in ('dask', 'distributed') for m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == "False"


def test_bad_executor_options_are_one_line_errors(tmp_path, capsys):
    cases = [(["--executor", "processes", "--workers", "0"], "workers must be >= 1"),
             (["--executor", "dask", "--workers", "2", "--scheduler", "tcp://h:8786"],
              "not both"),
             (["--workers", "2"], "unknown key 'run.executor_options.workers'")]
    for k, (args, msg) in enumerate(cases):
        assert main([*args, "--out", str(tmp_path / str(k)), "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and msg in err


@pytest.mark.slow
def test_a_worker_runs_taichi_on_one_thread_whichever_thread_asks():
    # Taichi refuses calls from threads other than the one that started it; a Dask worker
    # with several threads hands slices to any of them, so they must all reach one thread
    code = """
import threading, numpy as np
from evolution.evaluate import EvaluationTask
from evolution.executor_processes import evaluate_slice
from taichi_softbot import load_set
from taichi_softbot.preset import load_preset
task = EvaluationTask(np.random.default_rng(0).uniform(-1, 1, (2, 3, 20, 8, 8)),
                      load_set("authors"), load_preset("paper"))
out = []
ts = [threading.Thread(target=lambda: out.append(evaluate_slice(task))) for _ in range(3)]
[t.start() for t in ts]
[t.join() for t in ts]
print(len(out), all((r.fitness == out[0][0].fitness).all() for r, _ in out),
      len({i["runtime"] for _, i in out}))
"""
    env = {k: v for k, v in os.environ.items() if k != CRASH_ENV}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == ["3", "True", "1"]
