"""The experiment grid: cells, run folders, skip/resume, index and robustness."""
import pytest
import csv

import yaml

from evolution.experiment import Experiment, grid, load_experiment_config
from evolution.run import main as run_main
from taichi_softbot.errors import ConfigError


def _cfg(tmp_path, **kw):
    data = {"name": "tiny", "preset": "paper", "algorithms": ["neat", "sga"],
            "dictionaries": ["fd", "rd"], "groups": ["authors"], "seeds": 1, "generations": 2,
            "pop_size": 4}
    data.update(kw)
    p = tmp_path / "tiny.yaml"
    p.write_text(yaml.safe_dump(data))
    return load_experiment_config(p)


def _index(exp):
    with open(exp.path / "index.csv") as f:
        return {r["run_id"]: r for r in csv.DictReader(f)}


def test_grid_cells_follow_the_paper_axes(tmp_path):
    cfg = _cfg(tmp_path, algorithms=["neat", "hyperneat", "sga"], groups=["nf", "nw"], seeds=20)
    cells = grid(cfg)
    # neat and hyperneat: 2 dictionaries x 2 groups x 20 seeds; sga: 2 groups x 20 seeds
    assert len(cells) == 2 * 2 * 2 * 20 + 2 * 20
    assert len({c.run_id for c in cells}) == len(cells)
    assert {c.dict for c in cells if c.algo == "sga"} == {None}


@pytest.mark.slow
def test_experiment_runs_skips_and_resumes(tmp_path):
    cfg = _cfg(tmp_path)
    exp = Experiment(cfg, tmp_path / "exp")
    exp.check()
    # a partial run, as if an earlier invocation was interrupted after one generation
    partial = [c for c in exp.cells if c.algo == "neat" and c.dict == "rd"][0]
    cfg_path = tmp_path / "partial.yaml"
    from evolution.experiment import run_config
    cfg_path.write_text(yaml.safe_dump(run_config(cfg, partial, None)))
    assert run_main(["--config", str(cfg_path), "--out", str(exp.run_dir(partial)),
                     "--generations", "1", "--quiet"]) == 0
    assert exp.progress_of(partial) == 1
    rows = exp.run(jobs=1, quiet=True)
    assert [r["status"] for r in rows] == ["done"] * 3
    idx = _index(exp)
    assert set(idx) == {"neat-fd-authors-s00", "neat-rd-authors-s00", "sga-none-authors-s00"}
    assert all(int(r["generations_done"]) == 2 for r in idx.values())
    with open(exp.run_dir(partial) / "history.csv") as f:
        assert [int(r["generation"]) for r in csv.DictReader(f)] == [0, 1]
    # robustness: every champion on every morphology of its group (3 authors' SAMs)
    with open(exp.path / "robustness.csv") as f:
        rob = list(csv.DictReader(f))
    assert len(rob) == 3 * 3 and all(r["fitness"] != "nan" for r in rob)
    # a second invocation finds everything finished and changes no run
    before = {c.run_id: exp.run_dir(c).joinpath("history.csv").read_bytes() for c in exp.cells}
    exp.run(jobs=1, quiet=True)
    assert before == {c.run_id: exp.run_dir(c).joinpath("history.csv").read_bytes()
                      for c in exp.cells}


def test_bad_experiment_config_is_one_line(tmp_path):
    import subprocess
    import sys
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump({"algorithms": ["neat", "no_such_algo"], "groups": ["authors"]}))
    r = subprocess.run([sys.executable, "-m", "evolution.experiment", str(p), "--quiet"],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and "unknown algorithm 'no_such_algo'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_adopted_runs_complete_a_grid_as_if_run_here(tmp_path):
    """A grid finished over two sittings (the first one's runs adopted from its export) has
    the same histories and robustness as one run in one go; adopted runs cannot be extended."""
    import shutil

    from evolution.export import export
    cfg = _cfg(tmp_path, algorithms=["neat"], dictionaries=["fd"], seeds=[0, 1])
    whole = Experiment(cfg, tmp_path / "whole")
    whole.check()
    whole.run(jobs=1, quiet=True)
    export(whole.path, tmp_path / "export")
    shutil.rmtree(tmp_path / "export" / "runs" / "neat-fd-authors-s01")   # not yet run there
    again = Experiment(cfg, tmp_path / "again")
    assert again.adopt(tmp_path / "export") == 1
    assert [c.run_id for c in again.cells if not again.finished(c)] == ["neat-fd-authors-s01"]
    rows = again.run(jobs=1, quiet=True)
    assert [r["status"] for r in rows] == ["done", "done"]
    untimed = lambda e, c: [{k: v for k, v in r.items() if k not in ("eval_time_s", "evals_per_s")}
                            for r in csv.DictReader(open(e.run_dir(c) / "history.csv"))]
    for c in whole.cells:
        assert untimed(whole, c) == untimed(again, c)
    read = lambda e: sorted(map(tuple, csv.reader(open(e.path / "robustness.csv"))))
    assert read(whole) == read(again)
    assert [r["sim_steps"] for r in _index(whole).values()] == \
        [r["sim_steps"] for r in _index(again).values()]
    # an adopted run holds no optimiser state: extending it is refused in one line
    code = run_main(["--resume", str(again.run_dir(again.cells[0])), "--generations", "3",
                     "--quiet"])
    assert code == 2
    # a damaged champion in an export is refused in one line, before anything is copied
    # (the second of its two runs damaged: the first is not taken either)
    bad = tmp_path / "bad-export"
    export(whole.path, bad)
    (bad / "runs" / "neat-fd-authors-s01" / "champion.json").write_text("{not json")
    third = Experiment(cfg, tmp_path / "third")
    with pytest.raises(ConfigError, match="s01/champion.json: unreadable") as err:
        third.adopt(bad)
    assert "\n" not in str(err.value)
    assert not any((third.run_dir(c) / "champion.json").exists() for c in third.cells)
    # an export of another grid is refused, naming the run
    other = Experiment(_cfg(tmp_path, algorithms=["neat"], dictionaries=["fd"], seeds=[0, 1],
                            pop_size=6), tmp_path / "other")
    with pytest.raises(Exception, match="another grid"):
        other.adopt(tmp_path / "export")
