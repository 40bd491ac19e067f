"""The committed MAP-Elites SAM groups (nf-/nw- paper, clean, physical) and the held-out set:
diversity asserted from the files, NF/NW separation re-simulated under each group's preset."""
import json
from pathlib import Path

import numpy as np
import pytest

from evolution.map_elites import core_of, hamming, min_distance_cells
from taichi_softbot import Simulator, load_set

SAMS = Path(__file__).resolve().parents[1] / "configs" / "sams"
TAGS = {"paper": "paper", "clean": "paper-clean", "physical": "physical"}
CORE_CELLS = 18 * 6 * 6


def _cores(name):
    return [core_of(m) for m in load_set(name)]


def _min_pairwise(cores):
    return min(hamming(a, b) for i, a in enumerate(cores) for b in cores[i + 1:])


def _info(tag):
    return json.loads((SAMS / f"groups-{tag}.json").read_text())


@pytest.mark.parametrize("tag", sorted(TAGS))
def test_group_files_are_complete_and_diverse(tag):
    d = min_distance_cells(CORE_CELLS)
    assert d == 98                                     # 15% of the 648 core cells
    info = _info(tag)
    assert info["preset"] == TAGS[tag] and "--seed" in info["command"]
    groups = {}
    for g in (f"nf-{tag}", f"nw-{tag}"):
        ms = load_set(g)
        assert len(ms) == 9
        assert all(m.shape == (20, 8, 8) and m.has_shell() and m.n_active > 0
                   and m.attached().sum() == m.n_voxels for m in ms)
        assert (SAMS / g / f"{g}.png").is_file()
        readme = (SAMS / g / "README.md").read_text()
        assert info["command"] in readme and all(m.name in readme for m in ms)
        cores = [core_of(m) for m in ms]
        assert _min_pairwise(cores) >= d, g
        stored = [r["min_distance"] for r in info["groups"][g]]
        assert stored == [min(hamming(a, b) for j, b in enumerate(cores) if j != i)
                          for i, a in enumerate(cores)]
        groups[g] = cores
    across = min(hamming(a, b) for a in groups[f"nf-{tag}"] for b in groups[f"nw-{tag}"])
    assert across >= d


def test_heldout_is_distinct_from_every_group_and_itself():
    held = _cores("heldout")
    assert len(held) == 9 and _min_pairwise(held) >= 98
    for d in SAMS.iterdir():
        if d.is_dir() and d.name[:2] in ("nf", "nw"):
            assert min(hamming(a, b) for a in held for b in _cores(d.name)) >= 98, d.name


def _reference(morphs, preset):
    res = Simulator(preset).run(morphs, np.zeros((len(morphs),) + morphs[0].shape))
    assert res.ok.all()
    return res.fitness("yz_distance")


@pytest.mark.slow
@pytest.mark.parametrize("tag", ["paper", "clean"])
def test_nf_beats_nw_under_the_reference_controller(tag):
    """Re-simulated under the group's own preset: the worst NF bends further than the best NW,
    and the fitness matches the stored one."""
    nf, nw = load_set(f"nf-{tag}"), load_set(f"nw-{tag}")
    yz = _reference(nf + nw, TAGS[tag])
    assert yz[:9].min() > yz[9:].max()
    info = _info(tag)
    stored = [r["fitness_m"] for g in (f"nf-{tag}", f"nw-{tag}") for r in info["groups"][g]]
    assert np.allclose(yz, stored, rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_physical_separation_stored_and_one_pair_resimulated():
    """Physical costs ~1000 paper evaluations: the stored fitness of all 18 members, and the
    critical pair (worst NF, best NW) re-simulated under `physical` as it is."""
    from taichi_softbot import load_preset
    info = _info("physical")
    f_nf = [r["fitness_m"] for r in info["groups"]["nf-physical"]]
    f_nw = [r["fitness_m"] for r in info["groups"]["nw-physical"]]
    assert min(f_nf) > max(f_nw)
    nf, nw = load_set("nf-physical"), load_set("nw-physical")
    i, j = int(np.argmin(f_nf)), int(np.argmax(f_nw))
    yz = _reference([nf[i], nw[j]], load_preset("physical"))
    assert np.allclose(yz, [f_nf[i], f_nw[j]], rtol=1e-9, atol=1e-12)
    assert yz[0] > yz[1]
