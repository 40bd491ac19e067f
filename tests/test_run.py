"""Evaluation, the run folder, and resume-after-kill equality of `python -m evolution.run`."""
import csv
import json
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from evolution.config import resolve_config
from evolution.evaluate import EvaluationResult, EvaluationTask, evaluate_task
from evolution.executors import make_executor
from evolution.optimizer import Optimizer
from evolution.registry import OPTIMIZERS
from evolution.run import main
from evolution.store import HISTORY_COLUMNS, TIMING_COLUMNS, RunStore
from taichi_softbot.engines.base import NONFINITE, OK
from taichi_softbot.errors import SimulationError, SoftbotError
from taichi_softbot.preset import load_preset
from taichi_softbot.simulator import BatchResult

# -- evaluation with a stand-in simulator ---------------------------------------------------
class FakeSimulator:
    """dz of a pair = mean phase over the canvas + 1 mm per morphology index; a phase of 99
    marks a pair the 'engine' reports as failed; a phase of -99 makes it refuse the batch."""

    def __init__(self, morphologies):
        self.index = {id(m): k for k, m in enumerate(morphologies)}
        self.calls = []

    def run(self, morphs, phases):
        self.calls.append(len(morphs))
        if (phases == -99).any():
            raise SimulationError("refused")
        B = len(morphs)
        dz = phases.reshape(B, -1).mean(axis=1) + 1e-3 * np.array([self.index[id(m)]
                                                                   for m in morphs])
        trace = np.zeros((B, 2, 4))
        trace[:, 1, 3] = dz
        bad = (phases == 99).reshape(B, -1).any(axis=1)
        return BatchResult(trace, np.where(bad, NONFINITE, OK), np.where(bad, 0.01, np.nan),
                           1e-3, 2)


def _task(authors, C, rng):
    return EvaluationTask(rng.uniform(-1, 1, size=(C, 3, 20, 8, 8)), authors,
                          load_preset("paper"), "dz", "mean")


def test_pairs_are_controller_major_and_fitness_is_the_mean_over_morphologies(authors, rng):
    task = _task(authors, 4, rng)
    res = evaluate_task(task, FakeSimulator(authors))
    expect = task.phases.reshape(4, 3, -1).mean(axis=2) + 1e-3 * np.arange(3)
    np.testing.assert_allclose(res.pair_fitness, expect, rtol=0, atol=1e-15)
    np.testing.assert_allclose(res.fitness, expect.mean(axis=1), rtol=0, atol=1e-15)
    assert res.n_failed == 0 and res.reasons == [None] * 4


def test_result_is_independent_of_how_the_batch_is_split(authors, rng):
    task = _task(authors, 5, rng)
    whole = evaluate_task(task, FakeSimulator(authors))
    for max_pairs in (1, 2, 4, 7, 15, 100):
        sim = FakeSimulator(authors)
        part = evaluate_task(task, sim, max_pairs)
        np.testing.assert_array_equal(part.fitness, whole.fitness)
        assert len(set(sim.calls)) == 1          # last call padded: one batch shape only
    for parts in (1, 2, 3, 5, 9):
        res = EvaluationResult.concat([evaluate_task(t, FakeSimulator(authors))
                                       for t in task.split(parts)])
        np.testing.assert_array_equal(res.fitness, whole.fitness)


def test_failures_give_nan_with_a_reason_and_never_touch_the_others(authors, rng):
    task = _task(authors, 4, rng)
    task.phases[1, 0, 3, 3, 3] = np.nan          # decoder output not finite
    task.phases[2, 2, 5, 5, 5] = 99.0            # engine reports one pair failed
    clean = task.phases.copy()
    clean[1] = 0.0
    clean[2, 2, 5, 5, 5] = 0.0
    res = evaluate_task(task, FakeSimulator(authors))
    ref = evaluate_task(EvaluationTask(clean, authors, task.preset), FakeSimulator(authors))
    assert np.isnan(res.fitness[1]) and np.isnan(res.fitness[2]) and res.n_failed == 2
    np.testing.assert_array_equal(res.fitness[[0, 3]], ref.fitness[[0, 3]])
    assert "NaN/inf" in res.reasons[1] and "state became NaN" in res.reasons[2]
    assert np.isfinite(res.pair_fitness[2, :2]).all() and np.isnan(res.pair_fitness[2, 2])
    task.phases[3, 1, 0, 0, 0] = -99.0           # a refused batch: its pairs fail, no raise
    res = evaluate_task(task, FakeSimulator(authors), max_pairs=3)
    assert np.isnan(res.fitness[3]) and "refused" in res.reasons[3]
    np.testing.assert_array_equal(res.fitness[0], ref.fitness[0])


@pytest.mark.slow
def test_local_executor_matches_a_direct_simulator_call(authors, rng):
    from taichi_softbot import Simulator
    task = EvaluationTask(rng.uniform(-2, 2, size=(6, 3, 20, 8, 8)), authors,
                          load_preset("paper"), "dz", "mean")
    with make_executor("local") as ex:
        res = ex.evaluate(task)
    direct = Simulator("paper").run(authors * 6, task.phases.reshape(18, 20, 8, 8))
    np.testing.assert_array_equal(res.pair_fitness.reshape(-1), direct.fitness("dz"))


# -- gradient evaluations ---------------------------------------------------------------------
def _small_pair():
    """Two 6x3x3 morphologies, half active, and their file folder contents."""
    from taichi_softbot.morphology import Morphology
    r = np.random.default_rng(7)
    a = Morphology(np.where(r.random((6, 3, 3)) < 0.5, 3, 1).astype(np.uint8), name="small")
    b = Morphology(a.materials[::-1].copy(), name="small-mirrored")
    return a, b


@pytest.mark.slow
def test_a_gradient_task_is_the_mean_over_morphologies_of_value_and_grad(rng, gradient_preset):
    """values+grad: fitness = mean pair fitness, gradient = pair gradients / M, steps = M x
    the runner's sweep per pair; non-finite phases fail that controller alone."""
    from evolution.evaluate import gradient_sweep_steps, run_task
    from taichi_softbot import grad
    a, b = _small_pair()
    task = EvaluationTask(rng.uniform(0, 1, (1, 2) + a.shape), [a, b], gradient_preset,
                          "dz", "mean", "values+grad")
    res = run_task(task)
    fit, g, runner = grad.value_and_grad(gradient_preset.replace(metric="dz"), [a, b],
                                         task.phases[0], return_runner=True)
    np.testing.assert_array_equal(res.pair_fitness[0], fit)
    np.testing.assert_array_equal(res.fitness, [fit.mean()])
    np.testing.assert_array_equal(res.grad[0], g / 2)
    assert res.sim_steps.tolist() == [2 * gradient_sweep_steps(runner)]
    fwd = run_task(replace(task, need="values"))
    np.testing.assert_array_equal(fwd.fitness, res.fitness)   # the gradient's forward, exactly
    assert fwd.grad is None
    bad = replace(task, phases=np.concatenate([task.phases, task.phases]))
    bad.phases[1, 0, 0, 0, 0] = np.nan
    res2 = run_task(bad, max_pairs=2)
    np.testing.assert_array_equal(res2.fitness[0], res.fitness[0])
    assert np.isnan(res2.fitness[1]) and np.isnan(res2.grad[1]).all()
    assert "NaN/inf" in res2.reasons[1] and res2.reasons[0] is None
    with pytest.raises(SimulationError, match="aggregate 'mean'"):
        run_task(replace(task, aggregate="min"))


# -- whole runs -------------------------------------------------------------------------------
def _history(path):
    with open(Path(path) / "history.csv", newline="") as f:
        return list(csv.DictReader(f))


def _untimed(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.mark.slow
def test_run_folder_contents_and_champions_reproduce(tmp_path, authors):
    out = tmp_path / "neat"
    rc = main(["--algo", "neat", "--dict", "fd", "--pop-size", "6", "--generations", "3",
               "--seed", "5", "--out", str(out), "--quiet"])
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == ["champion.json", "champions",
                                                    "checkpoint.npz", "config.yaml",
                                                    "history.csv"]
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["run"]["algo"] == "neat" and cfg["run"]["dict"] == "fd"
    assert cfg["algorithm"]["pop_size"] == 6 and cfg["decoder"]["name"] == "cppn"
    assert cfg["run"]["preset"] == "paper" and cfg["run"]["metric"] == "dz"
    resolve_config(cfg)                          # the saved config is complete and valid
    rows = _history(out)
    assert list(rows[0]) == HISTORY_COLUMNS and [int(r["generation"]) for r in rows] == [0, 1, 2]
    best = [float(r["best"]) for r in rows]
    bsf = [float(r["best_so_far"]) for r in rows]
    assert bsf == list(np.maximum.accumulate(best))
    for r in rows:
        assert int(r["evals"]) == 6 and int(r["failed"]) == 0 and int(r["species"]) >= 1
        assert int(r["nodes"]) >= 1 and int(r["connections"]) >= 0
        assert float(r["std"]) >= 0 and float(r["best"]) >= float(r["median"])
    champs = sorted((out / "champions").iterdir())
    assert [p.name for p in champs] == ["gen_0000.json", "gen_0001.json", "gen_0002.json"]
    recs = [json.loads(p.read_text()) for p in champs]
    assert [r["fitness"] for r in recs] == best
    top = json.loads((out / "champion.json").read_text())
    assert top["fitness"] == max(best) and top == recs[int(np.argmax(best))]
    assert top["morphologies"] == ["catheter_1", "catheter_2", "catheter_3"]
    # the champion's genome decodes to the stored phases, and re-simulating them gives its fitness
    from evolution.decoders import make_decoder
    from evolution.neat.optimizer import genome_from_dict
    from taichi_softbot import Simulator
    g = genome_from_dict(top["genome"])
    opt = OPTIMIZERS.get("neat")
    ph = make_decoder("cppn").decode([g], authors, opt(None, np.random.default_rng(0)))[0]
    stored = np.array([top["phases"][k] for k in top["morphologies"]])
    np.testing.assert_array_equal(ph, stored)
    fit = Simulator("paper").run(authors, stored).fitness("dz")
    assert fit.mean() == top["fitness"]
    np.testing.assert_array_equal(fit, [top["fitness_per_morphology"][k]
                                        for k in top["morphologies"]])
    ck = RunStore(out).read_checkpoint()
    assert ck["generation"] == 3 and "state" in ck["rng"] and ck["optimizer"]["generation"] == 3
    assert not [p for p in out.iterdir() if p.name.startswith(".")]   # no temp files left


class HalfFailingES(Optimizer):
    """Random direct vectors; every other genome is NaN, to check that failures are counted."""
    name = "test_half_failing"
    config_class = None

    def _ask(self):
        g = [self.rng.uniform(-1, 1, self.genome_size) for _ in range(6)]
        for i in range(0, 6, 2):
            g[i][0] = np.nan
        return g

    def _tell(self, ev):
        # failures reach _tell as -inf; the phases evaluated come with the fitness
        assert (ev.fitness[::2] == -np.inf).all() and np.isfinite(ev.fitness[1::2]).all()
        assert ev.grad is None and ev.phases.shape == (6, 3, 20, 8, 8)


def test_failed_evaluations_are_counted_not_fatal(tmp_path):
    OPTIMIZERS.register("test_half_failing", HalfFailingES, overwrite=True)
    out = tmp_path / "half"
    assert main(["--algo", "test_half_failing", "--generations", "2", "--out", str(out),
                 "--quiet"]) == 0
    rows = _history(out)
    assert [r["failed"] for r in rows] == ["3", "3"] and [r["evals"] for r in rows] == ["6", "6"]
    assert all(np.isfinite(float(r["best"])) for r in rows)
    # a second start into the same folder is refused before any work
    assert main(["--algo", "test_half_failing", "--out", str(out), "--quiet"]) == 2


def test_an_optimiser_without_the_ask_tell_contract_is_a_one_line_error(tmp_path, capsys):
    class OldStyle(Optimizer):          # ask/tell of its own, no _ask/_tell
        name = "test_old_style"
        config_class = None

        def ask(self):
            return []

        def tell(self, fitnesses):
            pass

    OPTIMIZERS.register("test_old_style", OldStyle, overwrite=True)
    out = tmp_path / "old"
    assert main(["--algo", "test_old_style", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "does not implement _ask, _tell" in err
    assert not out.exists()


def _interactive_sigint():
    """Ctrl-C as in a terminal: a suite started in the background (`pytest &`, a CI runner)
    hands its children SIGINT ignored, and Python keeps an ignored SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(*args, cwd):
    return [sys.executable, "-m", "evolution.run", *args], dict(
        cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=_interactive_sigint)


def _checkpoint_generation(path):
    try:
        return (RunStore(path).read_checkpoint() or {})["generation"]
    except (SoftbotError, KeyError):
        return -1


def _start_and_stop(cmd, kw, folder, after, sig):
    """Start a run, send `sig` once `after` generations are checkpointed; returns (rc, the
    generation checkpointed when the run had stopped, stderr). A generation of these runs
    takes milliseconds once compiled, so the run goes on between the check and the signal:
    only the checkpoint read after it stopped says where it stopped."""
    p = subprocess.Popen(cmd, **kw)
    deadline = time.time() + 240
    while _checkpoint_generation(folder) < after and p.poll() is None:
        assert time.time() < deadline, "run did not progress"
        time.sleep(0.01)
    running = p.poll() is None
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert running, f"the run ended before it could be stopped: {err}"
    return p.returncode, _checkpoint_generation(folder), err


@pytest.mark.slow
def test_resume_after_sigkill_and_ctrl_c_ends_exactly_as_an_uninterrupted_run(tmp_path):
    gens = 12                     # enough that the signals land before the run's end
    args = ["--algo", "neat", "--pop-size", "6", "--generations", str(gens), "--seed", "11",
            "--quiet"]
    ref_cmd, ref_kw = _cli(*args, "--out", "ref", cwd=tmp_path)
    ref = subprocess.Popen(ref_cmd, **ref_kw)                   # runs beside the others
    cmd, kw = _cli(*args, "--out", "cut", cwd=tmp_path)
    cut = tmp_path / "cut"
    rc, gen, _ = _start_and_stop(cmd, kw, cut, 2, signal.SIGKILL)
    assert rc == -signal.SIGKILL and 2 <= gen <= gens - 4
    # a row (and a torn one) written after the last checkpoint must be dropped on resume, and
    # so must a champion file and the temp file of an atomic write cut short
    (cut / "champions" / f"gen_{gen:04d}.json").write_text("{}")
    (cut / ".checkpoint.npz.tmp999").write_bytes(b"partial")
    with open(cut / "history.csv", "a") as f:
        f.write(",".join([str(gen)] + ["0.5"] * (len(HISTORY_COLUMNS) - 1)) + "\n" + "9,0.1")
    rcmd, rkw = _cli("--resume", "cut", "--quiet", cwd=tmp_path)
    rc, gen2, err = _start_and_stop(rcmd, rkw, cut, gen + 1, signal.SIGINT)
    assert rc == 130, err
    assert gen < gen2 < gens and len(_history(cut)) == gen2
    done = subprocess.run([sys.executable, "-m", "evolution.run", "--resume", "cut"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    assert "resuming" in done.stderr
    ref.communicate(timeout=240)
    assert ref.returncode == 0
    a, b = _history(tmp_path / "ref"), _history(cut)
    assert len(a) == gens and _untimed(a) == _untimed(b)
    for name in ["champion.json"] + [f"champions/gen_{g:04d}.json" for g in range(gens)]:
        assert (tmp_path / "ref" / name).read_bytes() == (cut / name).read_bytes(), name
    assert not [p.name for p in cut.rglob(".*")]
    again = subprocess.run([sys.executable, "-m", "evolution.run", "--resume", "cut"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and "already finished" in again.stderr
    assert _untimed(_history(cut)) == _untimed(a)


@pytest.mark.slow
def test_a_gradient_run_resumed_ends_bit_identically_to_an_uninterrupted_one(tmp_path):
    """gradient (Adam state, restarts drawing from the run's rng): 3 generations, then
    resumed to 7, ends as a run of 7: history, champion files, checkpointed state."""
    from evolution.store import RunStore
    from taichi_softbot.formats import write_morphology
    small = tmp_path / "small.json"
    write_morphology(_small_pair()[0], small)
    args = ["--algo", "gradient", "--sams", str(small), "--seed", "4",
            "--set", "algorithm.patience=1", "--set", "algorithm.lr=0.5", "--quiet"]
    assert main([*args, "--generations", "7", "--out", str(tmp_path / "ref")]) == 0
    assert main([*args, "--generations", "3", "--out", str(tmp_path / "cut")]) == 0
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    restarts = RunStore(cut).read_checkpoint()["optimizer"]["restarts"]
    assert main(["--resume", str(cut), "--generations", "7", "--quiet"]) == 0
    a, b = _history(ref), _history(cut)
    assert len(a) == 7 and _untimed(a) == _untimed(b)
    for name in ["champion.json"] + [f"champions/gen_{g:04d}.json" for g in range(7)]:
        assert (ref / name).read_bytes() == (cut / name).read_bytes(), name
    sa, sb = RunStore(ref).read_checkpoint(), RunStore(cut).read_checkpoint()
    assert sa["rng"] == sb["rng"] and sa["sim_steps"] == sb["sim_steps"]
    oa, ob = sa["optimizer"], sb["optimizer"]
    assert oa["restarts"] == ob["restarts"] > restarts     # the restored rng was drawn from
    for k in ("x", "m", "v"):
        np.testing.assert_array_equal(oa["adam"][k], ob["adam"][k])
    assert oa["adam"]["t"] == ob["adam"]["t"]


def test_progress_bar_lines_and_in_place_redraw():
    import io
    from evolution.progress import ProgressBar

    log = io.StringIO()
    bar = ProgressBar(40, stream=log)
    for g in range(1, 41):
        bar.update(g, 1.234e-3, 12.5, failed=g % 2)
    lines = log.getvalue().splitlines()
    assert 20 <= len(lines) <= 21                     # about every 5% on a non-terminal
    assert lines[-1].startswith("gen 40/40 [" + "#" * 24 + "]")
    assert "best +1.2340 mm" in lines[-1] and "12.5 evals/s" in lines[-1]

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    bar = ProgressBar(3, stream=tty)
    for g in (1, 2, 3):
        bar.update(g, float("nan"), 1.0)
    bar.close()
    text = tty.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n") and "best n/a" in text
    quiet = io.StringIO()
    ProgressBar(3, stream=quiet, enabled=False).update(1, 0.0, 1.0)
    assert quiet.getvalue() == ""
