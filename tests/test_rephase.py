"""evolution.rephase: an exported champion's phases decoded again equal the run's own."""
import json
import shutil

import numpy as np
import pytest

from evolution.export import slim_champion
from evolution.rephase import main as rephase_main
from evolution.run import main as run_main
from taichi_softbot.cli import main as softbot_main


@pytest.mark.parametrize("algo", ["neat", "sga"])
def test_rephased_champion_equals_the_runs_and_shows(algo, small_file, tmp_path, capsys):
    run = tmp_path / f"{algo}-x"
    args = ["--algo", algo, "--sams", str(small_file), "--pop-size", "4", "--generations",
            "2", "--seed", "5", "--out", str(run), "--quiet"]
    assert run_main(args) == 0
    slim = tmp_path / "exported"          # what evolution.export keeps of a run folder
    slim.mkdir()
    shutil.copyfile(run / "config.yaml", slim / "config.yaml")
    (slim / "champion.json").write_bytes(slim_champion((run / "champion.json").read_bytes()))
    assert json.loads((slim / "champion.json").read_text())["phases"] is None
    # show names the remedy in one line
    assert softbot_main(["show", str(slim), "--out", str(tmp_path / "s0")]) == 2
    assert "evolution.rephase" in capsys.readouterr().err
    assert rephase_main([str(slim), "--out", str(tmp_path / "back")]) == 0
    own = json.loads((run / "champion.json").read_text())["phases"]
    back = json.loads((tmp_path / "back" / "champion.json").read_text())["phases"]
    assert own.keys() == back.keys()
    for k in own:
        np.testing.assert_array_equal(np.array(back[k]), np.array(own[k]))
    assert softbot_main(["show", str(tmp_path / "back"), "--out", str(tmp_path / "s1")]) == 0
    assert any(p.suffix == ".png" for p in (tmp_path / "s1").iterdir())


def test_rephase_errors_are_one_line(tmp_path, small_file, capsys):
    assert rephase_main([str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "not a run folder" in capsys.readouterr().err
    run = tmp_path / "r"
    assert run_main(["--algo", "sga", "--sams", str(small_file), "--pop-size", "4",
                     "--generations", "1", "--out", str(run), "--quiet"]) == 0
    (tmp_path / "file").write_text("")
    assert rephase_main([str(run), "--out", str(tmp_path / "file" / "sub")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --out") and len(err.strip().splitlines()) == 1
