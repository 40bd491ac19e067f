"""End to end: the shipped quick grid (configs/experiments/quick.yaml) runs and its report builds."""
import csv
import dataclasses
import re
from pathlib import Path

import matplotlib.image as mpimg
import pytest

from evolution.analyze import build_report
from evolution.experiment import Experiment, load_experiment_config

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_quick_grid_runs_and_reports(tmp_path):
    """The shipped grid's 20 cells, each run for 2 of its generations (the rest of a run is
    more of the same; the report needs at least two)."""
    cfg = load_experiment_config(ROOT / "configs" / "experiments" / "quick.yaml")
    assert cfg.generations > 2
    cfg = dataclasses.replace(cfg, generations=2)
    exp = Experiment(cfg, tmp_path / "quick")
    exp.check()
    rows = exp.run(jobs=1, quiet=True)
    # neat and hyperneat x 2 dictionaries x 2 groups x 2 seeds, sga x 2 groups x 2 seeds
    assert len(rows) == 20 and all(r["status"] == "done" for r in rows)
    with open(exp.path / "robustness.csv") as f:
        rob = list(csv.DictReader(f))
    assert len(rob) == 20 * 9                      # every champion on its group's nine SAMs
    rep = build_report(exp.path)
    text = rep.path.read_text()
    named = re.findall(r"\]\(([^)]+\.(?:png|pdf))\)", text)
    assert named, "the report embeds its figures"
    for rel in named:
        p = rep.path.parent / rel
        assert p.is_file() and p.stat().st_size > 0
        if p.suffix == ".png":
            assert mpimg.imread(p).size > 0
    for p in rep.figures:
        if Path(p).suffix == ".pdf":
            assert Path(p).read_bytes()[:4] == b"%PDF"
    assert "Performance" in text and "Robustness" in text
