"""Property-based tests of every command line: arguments and input files drawn by Hypothesis.

Each entry point's main(argv) is called in process. Whatever the input, a call either ends with
exit code 2 and one line on stderr (no traceback), or gets as far as the work itself, which is
replaced here by a stub raising `Reached` (no simulation inside the fuzz loop). Paths are drawn
missing, as a folder where a file is expected, under a regular file (so that no folder can be
made there), with random or mutated contents, or unreadable: the tests run as root, so chmod
cannot deny reading; `denied` paths are refused by a patched `open` (builtins.open and io.open
raise PermissionError for that path only).
"""
import builtins
import contextlib
import io
import json
import os
import shutil
import tempfile
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st

from evolution import analyze

# For a longer search by hand: FUZZ_EXAMPLES=N (default 40), FUZZ_RANDOM=1 (fresh inputs, not
# the fixed derandomized ones of CI), FUZZ_NO_SHRINK=1 (report the first failing input as drawn;
# shrinking can take minutes).
PHASES = [p for p in Phase if p != Phase.shrink or not os.environ.get("FUZZ_NO_SHRINK")]
N = int(os.environ.get("FUZZ_EXAMPLES", 40))
FIXED = not os.environ.get("FUZZ_RANDOM")
FUZZ = settings(max_examples=N, deadline=None, derandomize=FIXED, phases=PHASES,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


class Reached(Exception):
    """The input was accepted and the stubbed-out work began."""


def _reached(*_a, **_k):
    raise Reached


# -- inputs ----------------------------------------------------------------------------------
scalars = (st.none() | st.booleans() | st.integers(-10 ** 12, 10 ** 12)
           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12))
values = st.recursive(scalars, lambda c: st.lists(c, max_size=3)
                      | st.dictionaries(st.text(max_size=8), c, max_size=3), max_leaves=6)
numbers = st.one_of(st.integers(-10 ** 9, 10 ** 9).map(str), st.sampled_from(
    ["0", "-1", "1e999", "nan", "inf", "-inf", "", "x", "0x10", "1.5"]))


def often_none(strategy):
    return st.booleans().flatmap(lambda b: st.none() if b else strategy)


def _paths(obj):
    """Dotted paths of every key of nested dicts."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield (k,)
            for p in _paths(v):
                yield (k,) + p


@st.composite
def mutated(draw, base: dict, always: bool = False):
    """`base` with one key (at any depth) set to a random value, deleted, or (unless `always`)
    left alone."""
    data = json.loads(json.dumps(base))
    keys = list(_paths(data))
    if keys and (always or draw(st.booleans())):
        path = draw(st.sampled_from(keys))
        node = data
        for k in path[:-1]:
            node = node[k]
        if draw(st.booleans()):
            node[path[-1]] = draw(values)
        else:
            del node[path[-1]]
    return data


def texts_of(base: dict | None = None, raw: str | None = None):
    """File contents: random bytes or text, random YAML/JSON, or mutations of a valid file."""
    kinds = [st.binary(max_size=200), st.text(max_size=200).map(str.encode),
             values.map(lambda v: yaml.safe_dump(v).encode()),
             values.map(lambda v: json.dumps(v).encode())]
    if base is not None:
        kinds += [mutated(base).map(lambda d: yaml.safe_dump(d).encode()),
                  mutated(base).map(lambda d: json.dumps(d).encode())] * 2
    if raw is not None:
        b = raw.encode()
        kinds.append(st.tuples(st.integers(0, len(b)), st.integers(0, len(b)),
                               st.binary(max_size=20)).map(
            lambda t: b[:min(t[:2])] + t[2] + b[max(t[:2]):]))
    return st.one_of(kinds)


def path_kinds(contents, valid=()):
    """(kind, content) of a path argument; `valid` kinds name files the test makes valid."""
    return st.one_of(st.sampled_from([("missing", None), ("folder", None),
                                      ("under_file", None), ("denied", b"")]
                                     + [(v, None) for v in valid]),
                     st.tuples(st.just("file"), contents))


class Paths:
    """Materialises drawn paths in one temporary folder; `denied` ones refuse to open."""

    def __init__(self, root: Path):
        self.root = root
        self.denied: set[str] = set()
        self.n = 0

    def make(self, kind, content=None, suffix=".yaml") -> str:
        self.n += 1
        p = self.root / f"p{self.n}{suffix}"
        if kind == "missing":
            pass
        elif kind == "folder":
            p.mkdir()
        elif kind == "under_file":
            blocker = self.root / f"file{self.n}"
            blocker.write_text("x")
            p = blocker / f"sub{suffix}"
        elif kind == "denied":
            p.write_bytes(content or b"")
            self.denied.add(os.path.abspath(p))
        elif kind == "file":
            p.write_bytes(content)
        else:
            raise AssertionError(kind)
        return str(p)

    @contextlib.contextmanager
    def refusing(self):
        real = builtins.open
        denied = self.denied

        def guarded(file, *a, **k):
            if isinstance(file, (str, bytes, os.PathLike)) and \
                    os.path.abspath(os.fsdecode(file)) in denied:
                raise PermissionError(13, "Permission denied", os.fsdecode(file))
            return real(file, *a, **k)

        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(builtins, "open", guarded)
            mp.setattr(io, "open", guarded)
            yield


@contextlib.contextmanager
def scratch():
    root = Path(tempfile.mkdtemp(prefix="fuzz"))
    try:
        yield Paths(root)
    finally:
        shutil.rmtree(root, ignore_errors=True)


def call(main, argv, paths: Paths | None = None, done_ok: bool = False):
    """Run main(argv); returns 'reached', or the exit code after checking the error line
    (`done_ok`: exit code 0 without output is allowed too, as for a run already finished)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), \
            (paths.refusing() if paths else contextlib.nullcontext()):
        try:
            rc = main(argv)
        except Reached:
            event("accepted")
            return "reached"
        except SystemExit as exc:          # argparse
            rc = exc.code
    text = err.getvalue()
    assert "Traceback" not in text, text
    if done_ok and rc == 0 and not text:
        event("finished")
        return rc
    assert rc == 2, (argv, rc, text)
    # Taichi's own start-up banner is not an error line
    lines = [ln for ln in text.strip().splitlines() if not ln.startswith("[Taichi] Starting")]
    assert len(lines) == 1 and lines[0].strip(), (argv, text)
    event("refused")
    return rc


@pytest.fixture
def no_simulation(monkeypatch):
    from taichi_softbot.simulator import Simulator
    monkeypatch.setattr(Simulator, "run", _reached)
    monkeypatch.setattr(Simulator, "time_step", _reached)


# -- python -m taichi_softbot ------------------------------------------------------------------
def _design(ext):
    from taichi_softbot import load_morphology
    from taichi_softbot.formats import write_morphology
    d = Path(tempfile.mkdtemp())
    write_morphology(load_morphology("catheter_2"), d / f"c.{ext}")
    return (d / f"c.{ext}").read_text()


VXA, MORPH_JSON = _design("vxa"), _design("json")
PRESET = {"name": "fuzz", "engine": "voxel_body", "dt": 1e-4, "duration": 0.01}
morph_arg = st.one_of(st.sampled_from(["catheter_2", "nope"]).map(lambda s: ("name", s)),
                      path_kinds(texts_of(raw=VXA)).map(lambda k: ("vxa",) + k),
                      path_kinds(texts_of(json.loads(MORPH_JSON), raw=MORPH_JSON)).map(
                          lambda k: ("json",) + k))
npy = st.one_of(st.binary(max_size=100), st.just(None).map(lambda _: _npy(np.zeros((20, 8, 8)))),
                st.tuples(st.integers(0, 3), st.integers(1, 21)).map(
                    lambda t: _npy(np.zeros((t[1],) * t[0]))),
                st.just(None).map(lambda _: _npy(np.zeros((20, 8, 8), dtype=object))),
                st.just(None).map(lambda _: _npy(np.full((20, 8, 8), np.nan))))


def _npy(a):
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=True)
    return buf.getvalue()


def _morph(paths, m):
    return m[1] if m[0] == "name" else paths.make(m[1], m[2], "." + m[0])


sets = st.lists(st.one_of(st.text(max_size=15), st.tuples(
    st.sampled_from(["dt", "duration", "self_collision", "engine", "precision", "nope",
                     "materials.1.E", "frequency"]), st.text(max_size=8) | numbers).map(
    lambda t: f"{t[0]}={t[1]}")), max_size=2)


@FUZZ
@given(m=morph_arg, preset=st.one_of(st.sampled_from(["paper", "nope"]), path_kinds(
    texts_of(PRESET))), phase=st.one_of(numbers, path_kinds(npy)), s=sets,
       extra=st.lists(st.sampled_from([["--engine", "nope"], ["--metric", "nope"],
                                       ["--metric", "dz"], ["--json"], ["--arch", "nope"]]),
                      max_size=2))
def test_simulate(no_simulation, m, preset, phase, s, extra):
    from taichi_softbot.cli import main
    with scratch() as paths:
        argv = ["simulate", "--morphology", _morph(paths, m)]
        argv += ["--preset", preset if isinstance(preset, str) else paths.make(*preset)]
        if isinstance(phase, str):
            argv += ["--phase", phase]
        else:
            argv += ["--phases", paths.make(phase[0], phase[1], ".npy")]
        for kv in s:
            argv += ["--set", kv]
        call(main, argv + [a for e in extra for a in e], paths)


@FUZZ
@given(repeats=numbers, quick=st.booleans(), arch=st.sampled_from(["cpu", "nope"]))
def test_bench(no_simulation, repeats, quick, arch):
    from taichi_softbot.cli import main
    argv = ["bench", "--repeats", repeats, "--arch", arch] + (["--quick"] if quick else [])
    call(main, argv)


def test_bench_without_repeats_is_one_line(no_simulation):
    from taichi_softbot.cli import main
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["bench", "--repeats", "0", "--quick"]) == 2
    assert err.getvalue() == "error: --repeats must be >= 1, got 0\n"


@FUZZ
@given(command=st.sampled_from(["gradcheck", "sensitivity"]), m=morph_arg,
       phase=st.one_of(st.none(), numbers, path_kinds(npy)),
       nums=st.dictionaries(st.sampled_from(["--steps", "--seed", "--directions", "--voxels",
                                             "--h"]), numbers, max_size=3),  # --h: gradcheck
       out=st.one_of(st.none(), path_kinds(st.binary(max_size=5))))
def test_gradcheck_and_sensitivity(monkeypatch, command, m, phase, nums, out):
    from taichi_softbot import cli, grad_check, sensitivity
    monkeypatch.setattr(grad_check, "gradcheck", _reached)
    monkeypatch.setattr(sensitivity, "sensitivity_map", _reached)
    from taichi_softbot.simulator import Simulator
    monkeypatch.setattr(Simulator, "run", _reached)
    with scratch() as paths:
        argv = [command, "--morphology", _morph(paths, m)]
        if isinstance(phase, str):
            argv += ["--phase", phase]
        elif phase is not None:
            argv += ["--phases", paths.make(phase[0], phase[1], ".npy")]
        for k, v in nums.items():
            if command == "gradcheck" or k not in ("--h", "--directions", "--voxels"):
                argv += [k, v]
        if out is not None or command == "sensitivity":
            argv += ["--out", paths.make(*(out or ("missing", None)), suffix="")]
        call(cli.main, argv, paths)


# -- show -------------------------------------------------------------------------------------
CHAMPION = {"generation": 1, "fitness": 0.001, "genome": {"values": [0.0]},
            "morphologies": ["catheter_2"], "phases": {"catheter_2": np.zeros((20, 8, 8)).tolist()}}
RUN_CONFIG = {"run": {"algo": "sga", "sams": "authors", "preset": "paper", "metric": "dz"}}


SMALL_CHAMPION = {k: v for k, v in CHAMPION.items() if k != "phases"} | {
    "phases": {"catheter_2": [[[0.0]]]}}


@FUZZ
@given(champ=often_none(st.booleans().flatmap(          # half of them valid JSON, mutated
    lambda b: mutated(SMALL_CHAMPION).map(lambda d: json.dumps(d).encode()) if b
    else texts_of(SMALL_CHAMPION))),
       config=st.booleans().flatmap(lambda b: st.just("valid") if b
                                    else st.none() | texts_of(RUN_CONFIG)),
       target=st.sampled_from(["folder", "champion", "missing", "under_file"]),
       out=often_none(path_kinds(st.binary(max_size=5))),
       overlay=often_none(path_kinds(npy)),
       morph=st.sampled_from([None, "catheter_2", "nope"]))
def test_show(monkeypatch, champ, config, target, out, overlay, morph):
    from taichi_softbot import cli, show
    monkeypatch.setattr(show, "simulate", _reached)
    with scratch() as paths:
        run = paths.root / "run"
        run.mkdir()
        (run / "champion.json").write_bytes(json.dumps(CHAMPION).encode() if champ is None
                                            else champ)
        if config == "valid":
            (run / "config.yaml").write_text(yaml.safe_dump(RUN_CONFIG))
        elif config is not None and config != "valid":
            (run / "config.yaml").write_bytes(config)
        tgt = {"folder": run, "champion": run / "champion.json", "missing": run / "nope",
               "under_file": run / "champion.json" / "x"}[target]
        argv = ["show", str(tgt)]
        if out is not None:
            argv += ["--out", paths.make(*out, suffix="")]
        if overlay is not None:
            argv += ["--overlay", paths.make(overlay[0], overlay[1], ".npy")]
        if morph:
            argv += ["--morphology", morph]
        call(cli.main, argv, paths)


def test_show_into_a_folder_under_a_file_is_one_line(monkeypatch, tmp_path):
    from taichi_softbot import cli, show
    monkeypatch.setattr(show, "simulate", _reached)
    champ = tmp_path / "champion.json"
    champ.write_text(json.dumps(CHAMPION))
    (tmp_path / "FILE").write_text("x")
    for out in (tmp_path / "FILE" / "sub", tmp_path / "FILE"):
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            assert cli.main(["show", str(champ), "--out", str(out)]) == 2
        assert err.getvalue().count("\n") == 1
        assert f"{out}: cannot create the output folder" in err.getvalue()


# -- python -m evolution.run -------------------------------------------------------------------
RUN = {"run": {"algo": "sga", "generations": 3, "seed": 1, "sams": "catheter_2",
               "preset": "paper"}, "algorithm": {"pop_size": 4}}
flags = st.dictionaries(st.sampled_from(
    ["--generations", "--budget-steps", "--pop-size", "--seed", "--workers", "--threads"]),
    numbers, max_size=3)
names = st.dictionaries(st.sampled_from(["--algo", "--dict", "--sams", "--preset", "--metric",
                                         "--executor", "--arch"]),
                        st.sampled_from(["neat", "sga", "fd", "nope", "catheter_2", "paper",
                                         "dz", "local", "processes", "", "cpu"]), max_size=3)


@FUZZ
@given(config=often_none(path_kinds(texts_of(RUN), valid=["valid"])), f=flags, n=names,
       s=sets, out=often_none(path_kinds(st.binary(max_size=5))))
def test_run_start(monkeypatch, config, f, n, s, out):
    from evolution import run
    monkeypatch.setattr(run.Run, "loop", _reached)
    with scratch() as paths:
        argv = ["--quiet", "--out", paths.make(*(out or ("missing", None)), suffix="")]
        if config is not None:
            argv += ["--config", paths.make("file", yaml.safe_dump(RUN).encode())
                     if config[0] == "valid" else paths.make(*config)]
        for k, v in {**f, **n}.items():
            argv += [k, v]
        for kv in s:
            argv += ["--set", "algorithm." + kv if "=" in kv and "." not in kv else kv]
        call(run.main, argv, paths)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A real tiny finished run (sga, one small morphology, 2 generations)."""
    from evolution.run import main
    from taichi_softbot.formats import write_morphology
    from taichi_softbot.morphology import Morphology
    root = tmp_path_factory.mktemp("fuzzrun")
    m = Morphology(np.where(np.random.default_rng(7).random((6, 3, 3)) < 0.5, 3, 1)
                   .astype(np.uint8), name="small")
    write_morphology(m, root / "small.json")
    out = root / "run"
    assert main(["--algo", "sga", "--pop-size", "3", "--generations", "2", "--sams",
                 str(root / "small.json"), "--out", str(out), "--quiet"]) == 0
    return out


def _snapshot(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*")
            if p.is_file()}


def _checkpoint_mutations(data: bytes, only_values: bool = False):
    from evolution.checkpoint_format import _DOC
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    doc = json.loads(arrays[_DOC].tobytes().decode())

    def rewrite(d):
        buf = io.BytesIO()
        np.savez(buf, **{**arrays, _DOC: np.frombuffer(json.dumps(d).encode(), np.uint8)})
        return buf.getvalue()

    if only_values:
        return mutated(doc, always=True).map(rewrite)
    return st.one_of(
        st.integers(0, len(data)).map(lambda n: data[:n]),                       # torn
        st.tuples(st.integers(0, len(data) - 1), st.integers(1, 255)).map(       # bit rot
            lambda t: data[:t[0]] + bytes([data[t[0]] ^ t[1]]) + data[t[0] + 1:]),
        mutated(doc).map(rewrite),                                               # wrong values
        st.binary(max_size=100))


@settings(max_examples=N * 3 // 2, deadline=None, derandomize=FIXED, phases=PHASES,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), which=st.sampled_from(["checkpoint.npz", "config.yaml", "history.csv",
                                              "champion.json", "folder_checkpoint"]),
       f=st.dictionaries(st.sampled_from(["--generations", "--budget-steps", "--threads"]),
                         numbers, max_size=2), pickle_ok=st.booleans())
def test_run_resume(monkeypatch, run_folder, data, which, f, pickle_ok):
    from evolution import run
    monkeypatch.setattr(run.Run, "loop", _reached)
    with scratch() as paths:
        folder = paths.root / "run"
        shutil.copytree(run_folder, folder)
        target = folder / which
        if which == "checkpoint.npz":
            target.write_bytes(data.draw(_checkpoint_mutations(target.read_bytes())))
        elif which == "folder_checkpoint":
            (folder / "checkpoint.npz").unlink()
            (folder / "checkpoint.npz").mkdir()
        elif which == "config.yaml":
            target.write_bytes(data.draw(texts_of(yaml.safe_load(target.read_text()))))
        else:
            target.write_bytes(data.draw(texts_of(raw=target.read_text())))
        before = _snapshot(folder)
        argv = ["--resume", str(folder), "--quiet"] + (["--allow-pickle"] if pickle_ok else [])
        f.setdefault("--generations", "3")      # the folder's run is finished at 2
        for k, v in f.items():
            argv += [k, v]
        if call(run.main, argv, done_ok=True) == 2:            # refused: the folder is as it was
            assert _snapshot(folder) == before


def test_a_fifo_checkpoint_is_refused_without_opening_it(tmp_path, run_folder, capsys):
    from evolution.run import main
    folder = tmp_path / "run"
    shutil.copytree(run_folder, folder)
    (folder / "checkpoint.npz").unlink()
    os.mkfifo(folder / "checkpoint.npz")
    opened = []

    def unblock():                   # if the run opened the FIFO, let it read EOF
        with open(folder / "checkpoint.npz", "wb"):
            opened.append(True)

    t = threading.Timer(20.0, unblock)
    t.start()
    try:
        assert main(["--resume", str(folder), "--quiet"]) == 2
    finally:
        t.cancel()
    err = capsys.readouterr().err
    assert not opened and err.count("\n") == 1 and "not a regular file" in err


# -- python -m evolution.experiment --------------------------------------------------------------
EXPERIMENT = {"name": "fz", "preset": "paper", "algorithms": ["sga"], "groups": ["catheter_2"],
              "seeds": 1, "generations": 2, "pop_size": 3}


@FUZZ
@given(config=path_kinds(texts_of(EXPERIMENT), valid=["valid"]), jobs=st.none() | numbers,
       out=st.one_of(st.none(), path_kinds(st.binary(max_size=5))),
       s=st.lists(st.sampled_from(["seeds=0", "seeds=-3", "generations=0", "pop_size=x",
                                   "budget_steps=-1", "algorithms=[]", "groups=[nope]",
                                   "nope=1", "seeds=[1, 1]", "x", "preset=nope"]), max_size=2))
@pytest.mark.slow
def test_experiment(monkeypatch, config, jobs, out, s):
    from evolution import experiment
    monkeypatch.setattr(experiment.Experiment, "_run_cell", _reached)
    monkeypatch.setattr(experiment.Experiment, "_run_lockstep", _reached)
    monkeypatch.setattr(experiment.Experiment, "robustness", _reached)
    with scratch() as paths:
        argv = [paths.make("file", yaml.safe_dump(EXPERIMENT).encode()) if config[0] == "valid"
                else paths.make(*config), "--quiet"]
        argv += ["--out", paths.make(*(out or ("missing", None)), suffix="")]
        if jobs is not None:
            argv += ["--jobs", jobs]
        for kv in s:
            argv += ["--set", kv]
        call(experiment.main, argv, paths)


@pytest.mark.slow
def test_an_unreadable_checkpoint_in_an_experiment_is_an_error_naming_it(run_folder, tmp_path,
                                                                          capsys):
    from evolution import experiment
    cfg = tmp_path / "e.yaml"
    cfg.write_text(yaml.safe_dump(EXPERIMENT))
    exp = experiment.Experiment(experiment.load_experiment_config(cfg), tmp_path / "exp")
    rd = exp.run_dir(exp.cells[0])
    shutil.copytree(run_folder, rd)
    data = (rd / "checkpoint.npz").read_bytes()
    (rd / "checkpoint.npz").write_bytes(data[: len(data) // 2])
    assert experiment.main([str(cfg), "--out", str(tmp_path / "exp"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(rd / "checkpoint.npz") in err
    assert (rd / "checkpoint.npz").read_bytes() == data[: len(data) // 2]   # left alone


# -- python -m evolution.analyze -----------------------------------------------------------------
INDEX = ("run_id,algo,dict,group,seed,status,generations_done,generations,path,error,sim_steps\n"
         "sga-none-g-s00,sga,none,g,0,done,2,2,runs/sga-none-g-s00,,\n")


LOAD_EXPERIMENT = analyze.load_experiment      # the original, before any test patches it


def _load_then_stop(path):
    """Read the experiment folder as the report does, then stop (no figures drawn)."""
    LOAD_EXPERIMENT(path)
    raise Reached


def _small_experiment(paths, which, data):
    """A one-run experiment folder under paths.root with its file `which` fuzzed."""
    from evolution.store import HISTORY_COLUMNS, RunStore
    exp = paths.root / "exp"
    exp.mkdir()
    (exp / "experiment.yaml").write_text(yaml.safe_dump(EXPERIMENT))
    (exp / "index.csv").write_text(INDEX)
    store = RunStore(exp / "runs" / "sga-none-g-s00")
    store.create({"run": {"algo": "sga"}})
    for g in range(2):
        store.append_history({c: 0 for c in HISTORY_COLUMNS} | {"generation": g})
    store.write_champion(store.champion_record(1, 0.0, {"values": [0.0]},
                                               [np.zeros((1, 1, 1))], []), best=True)
    (exp / "robustness.csv").write_text("run_id,algo,dict,group,seed,morphology,fitness\n")
    target = {"history.csv": store.history_path,
              "champion.json": store.path / "champion.json"}.get(which, exp / which)
    raw = target.read_text()
    base = yaml.safe_load(raw) if which == "experiment.yaml" else (
        json.loads(raw) if which == "champion.json" else None)
    target.write_bytes(data.draw(texts_of(base, raw=raw)))
    return exp


@FUZZ
@given(which=st.sampled_from(["experiment.yaml", "index.csv", "history.csv", "champion.json",
                              "robustness.csv"]), data=st.data(),
       nums=st.dictionaries(st.sampled_from(["--alpha", "--bootstrap", "--seed"]), numbers,
                            max_size=2),
       out=st.one_of(st.none(), path_kinds(st.binary(max_size=5))))
def test_claims(which, data, nums, out):
    """python -m evolution.claims on a fuzzed experiment folder: a page or one line."""
    from evolution import claims
    with scratch() as paths:
        exp = _small_experiment(paths, which, data)
        argv = [str(exp), "--bootstrap", "50"]
        for k, v in nums.items():
            argv += [k, v]
        argv += ["--out", paths.make(*out, suffix=".md") if out is not None
                 else str(paths.root / "claims.md")]
        call(claims.main, argv, paths, done_ok=True)     # a page, or one line


@FUZZ
@given(which=st.sampled_from(["experiment.yaml", "index.csv", "history.csv", "champion.json",
                              "robustness.csv"]), data=st.data(),
       dest=path_kinds(st.binary(max_size=5)), phases=st.booleans())
def test_export(which, data, dest, phases):
    """python -m evolution.export of a fuzzed experiment folder to any kind of destination."""
    from evolution import export
    with scratch() as paths:
        exp = _small_experiment(paths, which, data)
        argv = [str(exp), paths.make(*dest, suffix="")] + (["--phases"] if phases else [])
        call(export.main, argv, paths, done_ok=True)     # a copy, or one line


@FUZZ
@given(which=st.sampled_from(["experiment.yaml", "index.csv", "history.csv", "champion.json",
                              "robustness.csv"]), data=st.data(),
       nums=st.dictionaries(st.sampled_from(["--alpha", "--closeup", "--bootstrap", "--seed"]),
                            numbers, max_size=2),
       correction=st.none() | st.sampled_from(["holm", "none", "nope"]),
       out=st.one_of(st.none(), path_kinds(st.binary(max_size=5))))
def test_analyze(monkeypatch, which, data, nums, correction, out):
    import evolution.analysis.report as report
    monkeypatch.setattr(report, "load_experiment", _load_then_stop)
    with scratch() as paths:
        exp = _small_experiment(paths, which, data)
        argv = [str(exp)]
        for k, v in nums.items():
            argv += [k, v]
        if correction:
            argv += ["--correction", correction]
        if out is not None:
            argv += ["--out", paths.make(*out, suffix="")]
        call(analyze.main, argv, paths)


def test_an_unwritable_output_during_a_run_keeps_what_is_finished(tmp_path, run_folder, capsys):
    """champions/ replaced by a file: the next generation cannot write its champion, the run
    stops with one line, the last checkpoint stays, and the run resumes once it is writable."""
    from evolution.run import main
    from evolution.store import RunStore
    folder = tmp_path / "run"
    shutil.copytree(run_folder, folder)
    shutil.rmtree(folder / "champions")
    (folder / "champions").write_text("in the way")
    ck = (folder / "checkpoint.npz").read_bytes()
    assert main(["--resume", str(folder), "--generations", "3", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "champions" in err and "Traceback" not in err
    assert (folder / "checkpoint.npz").read_bytes() == ck
    assert RunStore(folder).read_checkpoint()["generation"] == 2
    (folder / "champions").unlink()
    shutil.copytree(run_folder / "champions", folder / "champions")
    assert main(["--resume", str(folder), "--generations", "3", "--quiet"]) == 0
    assert RunStore(folder).read_checkpoint()["generation"] == 3
    assert len(RunStore(folder).read_history()) == 3


@settings(FUZZ, max_examples=N * 5 // 2)
@given(champ=mutated(SMALL_CHAMPION | {"phases": {"catheter_2": CHAMPION["phases"]["catheter_2"]}},
                     always=True))
@pytest.mark.slow
def test_show_champion_contents(monkeypatch, champ):
    """The champion file alone varies (valid run folder, default output): every value of it."""
    from taichi_softbot import cli, show
    monkeypatch.setattr(show, "simulate", _reached)
    with scratch() as paths:
        run = paths.root / "run"
        run.mkdir()
        (run / "champion.json").write_text(json.dumps(champ))
        (run / "config.yaml").write_text(yaml.safe_dump(RUN_CONFIG))
        call(cli.main, ["show", str(run)], paths)


@pytest.mark.slow
@settings(FUZZ, max_examples=N * 5 // 2)
@given(which=st.sampled_from(["run", "experiment"]), data=st.data())
def test_config_values(monkeypatch, which, data):
    """A valid run or experiment configuration with one value changed, at any depth."""
    from evolution import experiment, run
    monkeypatch.setattr(run.Run, "loop", _reached)
    monkeypatch.setattr(experiment.Experiment, "_run_cell", _reached)
    monkeypatch.setattr(experiment.Experiment, "_run_lockstep", _reached)
    monkeypatch.setattr(experiment.Experiment, "robustness", _reached)
    base = RUN if which == "run" else EXPERIMENT
    cfg = data.draw(mutated(base, always=True))
    with scratch() as paths:
        path = paths.make("file", yaml.safe_dump(cfg).encode())
        out = str(paths.root / "out")
        if which == "run":
            call(run.main, ["--config", path, "--out", out, "--quiet"], paths)
        else:
            call(experiment.main, [path, "--out", out, "--quiet"], paths)


@pytest.mark.slow
@settings(FUZZ, max_examples=N * 5 // 2)
@given(data=st.data())
def test_checkpoint_values(monkeypatch, run_folder, data):
    """A valid checkpoint with one value of its JSON document changed, at any depth."""
    from evolution import run
    monkeypatch.setattr(run.Run, "loop", _reached)
    with scratch() as paths:
        folder = paths.root / "run"
        shutil.copytree(run_folder, folder)
        ck = folder / "checkpoint.npz"
        ck.write_bytes(data.draw(_checkpoint_mutations(ck.read_bytes(), only_values=True)))
        before = _snapshot(folder)
        if call(run.main, ["--resume", str(folder), "--generations", "3", "--quiet"],
                done_ok=True) == 2:
            assert _snapshot(folder) == before


def _fuzzed_run_copy(paths, run_folder, data, which):
    """A copy of the tiny run with one of its files drawn (or left valid)."""
    folder = paths.root / "run"
    shutil.copytree(run_folder, folder)
    target = folder / which
    if which == "config.yaml":
        target.write_bytes(data.draw(texts_of(yaml.safe_load(target.read_text()))))
    elif which == "champion.json":
        target.write_bytes(data.draw(texts_of(json.loads(target.read_text()))))
    elif which == "no_champion":
        (folder / "champion.json").unlink()
    return folder


@FUZZ
@given(data=st.data(), which=st.sampled_from(["config.yaml", "champion.json", "no_champion",
                                              "valid"]),
       out=path_kinds(st.binary(max_size=5)))
def test_rephase(run_folder, data, which, out):
    """python -m evolution.rephase of a fuzzed run folder into any kind of destination: the
    decoded champion, or one line."""
    from evolution import rephase
    with scratch() as paths:
        folder = _fuzzed_run_copy(paths, run_folder, data, which)
        dest = paths.make(*out, suffix="")
        if call(rephase.main, [str(folder), "--out", dest, "--quiet"], paths,
                done_ok=True) == 0:
            assert json.loads((Path(dest) / "champion.json").read_text())["phases"]


@FUZZ
@given(data=st.data(), which=st.sampled_from(["config.yaml", "champion.json", "no_champion",
                                              "valid"]),
       sets=st.sampled_from(["authors", "other", "nope", "", "authors,,heldout"]),
       preset=st.none() | st.sampled_from(["paper", "nope"]))
def test_transfer(no_simulation, run_folder, data, which, sets, preset):
    """python -m evolution.transfer of a fuzzed run folder: simulated (stubbed), or one line."""
    from evolution import transfer
    with scratch() as paths:
        folder = _fuzzed_run_copy(paths, run_folder, data, which)
        argv = [str(folder), "--sets", sets, "--quiet"] + (["--preset", preset] if preset else [])
        call(transfer.main, argv, paths, done_ok=True)
