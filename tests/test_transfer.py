"""`python -m evolution.transfer`: champions decoded afresh per morphology and re-simulated."""
import csv
import json

import numpy as np
import pytest

from evolution import transfer as T
from evolution.run import main as run_main
from taichi_softbot import Simulator, load_set


@pytest.fixture(scope="module")
def exp(tmp_path_factory):
    """An experiment folder with two one-generation runs: NEAT (a CPPN genome) on nf and the
    SGA (a direct genome) on nw."""
    root = tmp_path_factory.mktemp("exp")
    for algo, sams in (("neat", "nf"), ("sga", "nw")):
        code = run_main(["--algo", algo, "--sams", sams, "--generations", "1", "--pop-size", "2",
                         "--seed", "3", "--out", str(root / "runs" / f"{algo}-{sams}"),
                         "--quiet"])
        assert code == 0
    return root


def _read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_decoding_a_champion_on_its_own_group_gives_its_stored_phases(exp):
    for run in ("neat-nf", "sga-nw"):
        c = T.Champion(exp / "runs" / run)
        morphs = load_set(c.sams)
        ph = c.phases(morphs)
        stored = c.champ["phases"]
        for k, p in zip(c.champ["morphologies"], ph):
            assert np.array_equal(p, np.asarray(stored[k]))


@pytest.mark.slow
def test_transfer_writes_each_run_and_matches_the_run_on_its_own_group(exp, capsys):
    assert T.main([str(exp), "--sets", "other,authors,nf"]) == 0
    err = capsys.readouterr().err
    assert "authors: 2 champions x 3 morphologies under paper" in err, err
    neat = _read(exp / "runs" / "neat-nf" / "transfer.csv")
    sga = _read(exp / "runs" / "sga-nw" / "transfer.csv")
    assert list(neat[0]) == ["run", "set", "morphology", "fitness"]
    assert [(r["set"]) for r in neat] == ["nw"] * 9 + ["authors"] * 3 + ["nf"] * 9
    assert {r["run"] for r in neat} == {"neat-nf"}
    assert [r["set"] for r in sga] == ["nf"] * 9 + ["authors"] * 3   # nf once: 'other' is nf
    # on its own group the re-simulated champion scores what the run recorded
    champ = json.loads((exp / "runs" / "neat-nf" / "champion.json").read_text())
    own = [float(r["fitness"]) for r in neat if r["set"] == "nf"]
    mean = np.mean(own)
    assert np.isclose(mean, champ["fitness"], rtol=1e-9)
    # a direct genome is one phase field for every morphology: simulate it alone on authors
    c = T.Champion(exp / "runs" / "sga-nw")
    authors = load_set("authors")
    alone = Simulator("paper").run(authors, c.phases(authors)).fitness(c.resolved.metric)
    got = [float(r["fitness"]) for r in sga if r["set"] == "authors"]
    assert np.allclose(got, alone, rtol=1e-9)
    assert [r["morphology"] for r in sga if r["set"] == "authors"] == [m.name for m in authors]


def test_other_group_and_bad_input(tmp_path, capsys):
    assert T.other_group("nf-paper") == "nw-paper" and T.other_group("nw") == "nf"
    assert T.other_group("authors") is None and T.other_group("nfx") is None
    assert T.main([str(tmp_path / "absent")]) == 2
    assert T.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and "champion.json" in err[-1]
