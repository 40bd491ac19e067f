import math
from pathlib import Path

import pytest

from taichi_softbot import load_preset
from taichi_softbot.errors import PresetError
from taichi_softbot.preset import preset_names


def test_shipped_presets_load():
    assert {"paper", "paper-clean", "physical"} <= set(preset_names())
    paper = load_preset("paper")
    assert paper.engine == "voxel_body" and paper.self_collision == "envelope"
    assert paper.voxel_size == 0.05 and paper.density == 1e6 and paper.youngs_modulus == 5e6
    assert paper.duration == 0.07 and paper.sample_interval == 0.01 and paper.gravity == 0
    assert paper.free_end == "corner"


def test_paper_clean_differs_only_in_collision():
    a, b = load_preset("paper").to_dict(), load_preset("paper-clean").to_dict()
    diff = {k for k in a if a[k] != b[k]}
    assert diff == {"name", "description", "self_collision"}
    assert b["self_collision"] == "off"


def test_physical_preset_values():
    p = load_preset("physical")
    assert p.voxel_size == 0.01 and p.density == 1000 and p.gravity > 9
    assert p.free_end == "x_face" and p.metric == "z_amplitude"
    # damping per unit volume (Kelvin-Voigt) and per unit area (water's form drag), no
    # per-voxel dashpots
    assert p.material_viscosity > 0 and p.fluid_density > 900 and p.drag_coefficient > 1
    assert p.bond_damping == 0 and p.global_damping == 0 and p.nodes_per_edge == 1
    assert p.joins == "face"            # voxels join across faces only, as in the continuum
    # at least two full drive cycles after the settle phase
    assert p.duration >= 2 * p.actuation_period and p.settle_time > 0


def test_overrides_and_errors(tmp_path):
    p = load_preset("paper", overrides=["self_collision=off", "duration=0.1"])
    assert p.self_collision == "off" and math.isclose(p.duration, 0.1)
    with pytest.raises(PresetError, match="unknown preset 'nope'"):
        load_preset("nope")
    with pytest.raises(PresetError, match="unknown key 'viscocity'"):
        load_preset("paper", overrides=["viscocity=1"])
    with pytest.raises(PresetError, match="self_collision"):
        load_preset("paper", overrides=["self_collision=maybe"])
    with pytest.raises(PresetError, match="density"):
        load_preset("paper", overrides=["density=-1"])
    with pytest.raises(PresetError, match="expected a number"):
        load_preset("paper", overrides=["youngs_modulus=soft"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n  engine: [\n")
    with pytest.raises(PresetError, match="malformed YAML"):
        load_preset(str(bad))
    good = tmp_path / "mine.yaml"
    good.write_text("base: physical\ngravity: 0\n")
    q = load_preset(str(good))
    assert q.name == "mine" and q.gravity == 0 and q.voxel_size == 0.01


def test_no_preset_folder_is_named_in_the_error(monkeypatch):
    """With no preset found at all (an install pointing at a missing checkout), the error says
    where it looked instead of listing nothing."""
    import taichi_softbot.preset as P
    monkeypatch.setattr(P, "preset_dirs", lambda: [Path("/nonexistent/presets")])
    monkeypatch.setattr(P, "entry_points", lambda group: [])
    with pytest.raises(PresetError, match=r"no presets found \(looked in /nonexistent/presets\)"):
        P.load_preset("paper")
