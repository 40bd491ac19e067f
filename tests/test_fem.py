"""The finite-element reference (taichi_softbot.validation) against beam theory and exact
elasticity, its convergence with refinement, and one small morphology against the lattice."""
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from taichi_softbot import Morphology, load_preset
from taichi_softbot.errors import SoftbotError
from taichi_softbot.materials import ACTIVE, PASSIVE
from taichi_softbot.simulator import free_end_weights
from taichi_softbot.validation.cases import fem_quantities, project_quantities
from taichi_softbot.validation.fem import build_model

P = load_preset("physical")          # 1 cm voxels, E 5 MPa, nu 0.35, rho 1000 kg/m^3
L = P.voxel_size
BAR = (30, 1, 1)                     # x = 0 voxel clamped: free length 29 L, l / h = 29


def bar_theory():
    """Euler-Bernoulli deflection under self-weight at the trace point (the x = 29 voxel's
    centre, 28.5 L from the clamp plane x = L) and first bending frequency (Hz) of the bar."""
    E, rho, g = P.youngs_modulus, P.density, P.gravity
    A, I, l = L * L, L ** 4 / 12, (BAR[0] - 1) * L
    a, w = l - L / 2, rho * g * L * L
    sag = w * a ** 2 * (6 * l ** 2 - 4 * l * a + a ** 2) / (24 * E * I)
    f1 = 1.875104 ** 2 / (2 * math.pi * l ** 2) * math.sqrt(E * I / (rho * A))
    return sag, f1


def bar_fem(n, element):
    m = Morphology.block(shape=BAR, material=PASSIVE)
    model = build_model(m, P, n, element)
    u = model.corner_mean(model.solve(model.gravity_load(P.gravity)),
                          free_end_weights(m, "x_face"))
    f, _ = model.modes(2)
    return -u[2], f[0]


def test_slender_cantilever_matches_euler_bernoulli():
    # quadratic (serendipity) hexahedra, one per voxel: shear and rotary inertia are below
    # 0.3% at l / h = 29; measured -1.2% in sag and +0.6% in frequency at n = 1
    sag_eb, f_eb = bar_theory()
    sag, f = bar_fem(1, "hexs2")
    assert sag == pytest.approx(sag_eb, rel=0.02)
    assert f == pytest.approx(f_eb, rel=0.01)


def test_linear_elements_lock_and_refinement_converges():
    # trilinear hexahedra lock in bending (-38%, -14%, -7% in sag at n = 1, 2, 3: error ~1/n);
    # the serendipity elements change by under 1% from n = 1 to 2 and move towards theory
    sag_eb, _ = bar_theory()
    err = [abs(bar_fem(n, "hex1")[0] / sag_eb - 1) for n in (1, 2, 3)]
    assert err[0] > 0.2 and err[0] > 2 * err[1] > 0 and err[1] > err[2]
    s1, f1 = bar_fem(1, "hexs2")
    s2, f2 = bar_fem(2, "hexs2")
    assert abs(s2 / s1 - 1) < 0.01 and abs(f2 / f1 - 1) < 0.01
    assert abs(s2 / sag_eb - 1) < abs(s1 / sag_eb - 1)


def test_free_heated_block_expands_uniformly():
    # an eigenstrain a in a body held only against rigid motion: u = a x exactly, stress-free
    a = 0.1
    m = Morphology.block(shape=(4, 3, 2), material=ACTIVE)
    model = build_model(m, P, 1, "hexs2", support="free")
    u = model.solve(model.eigenstrain_load(a))
    exact = np.zeros_like(u)
    for c in range(3):
        d = model.component_dofs(c)
        exact[d] = a * model.basis.doflocs[c, d]
    assert np.abs(u - exact).max() < 1e-9 * a * L


def test_clamped_heated_bar_elongates_by_the_strain():
    # all-active slender bar clamped at x <= L: the trace point 28.5 L from the clamp moves
    # a * 28.5 L along x (the clamp's lateral constraint adds a local +0.7%, measured), and
    # by symmetry not at all across
    a = 0.1
    m = Morphology.block(shape=BAR, material=ACTIVE)
    model = build_model(m, P, 1, "hexs2")
    tip = model.corner_mean(model.solve(model.eigenstrain_load(a)), free_end_weights(m, "x_face"))
    assert tip[0] == pytest.approx(a * 28.5 * L, rel=0.015)
    assert np.abs(tip[1:]).max() < 1e-6 * tip[0]


def test_drive_response_is_the_actuated_tip_when_slow_and_superposes():
    """fem_z_amplitudes, the FE reference of the z_amplitude fitness: at a quasi-static drive
    period a uniform phase 0.25 (every voxel at peak expansion at t' = 0, at -a half a cycle
    later) swings the free end by twice the static actuated tip; a per-voxel eigenstrain field
    of one value equals the uniform eigenstrain load; the response is linear in the field."""
    from taichi_softbot.validation.cases import fem_z_amplitudes

    mats = np.full((6, 3, 3), PASSIVE, np.uint8)
    mats[:, :, 0] = ACTIVE
    m = Morphology(mats, name="bimorph6")
    slow = P.replace(actuation_period=1e6)
    model = build_model(m, P, 1)
    a = P.actuation_amplitude
    assert np.allclose(model.eigenstrain_field_load(np.full(m.shape, a)),
                       model.eigenstrain_load(a), rtol=0, atol=1e-12 * a * P.youngs_modulus)
    tip = fem_quantities(m, P, 1)["actuated_tip"][2]
    rng = np.random.default_rng(1)
    field = rng.uniform(0, 1, m.shape)
    za = fem_z_amplitudes(m, [np.full(m.shape, 0.25), field, field + 0.5], slow, 1)
    assert za["z_amplitude"][0] == pytest.approx(2 * abs(tip), rel=1e-10)
    assert za["z_amplitude"][2] == pytest.approx(za["z_amplitude"][1], rel=1e-10)  # sign only
    # at the 4 Hz drive, below the first mode, inertia amplifies the swing a little
    fast = fem_z_amplitudes(m, [np.full(m.shape, 0.25)], P, 1)["z_amplitude"][0]
    assert 1.0 < fast / za["z_amplitude"][0] < 1.1


def test_shifted_two_grid_solve_equals_the_direct_one():
    """(K - w^2 M) u = f by two-grid CG on the n = 1 model equals the direct LU at n = 2."""
    mats = np.full((5, 2, 2), PASSIVE, np.uint8)
    mats[:, :, 0] = ACTIVE
    m = Morphology(mats, name="strip5")
    direct = build_model(m, P, 2)
    two = build_model(m, P, 2)
    two.use_coarse(build_model(m, P, 1))
    f = direct.eigenstrain_field_load(np.random.default_rng(2).uniform(-0.1, 0.1, m.shape))
    w = 2 * math.pi / P.actuation_period
    u0, u1 = direct.solve_shifted(f, w), two.solve_shifted(f, w)
    assert np.abs(u1 - u0).max() < 1e-7 * np.abs(u0).max()
    assert np.abs(u0 - direct.solve(f)).max() > 1e-4 * np.abs(u0).max()   # the shift acts


def test_bad_element_and_support_are_one_line_errors():
    m = Morphology.block(shape=(3, 1, 1))
    with pytest.raises(SoftbotError, match="unknown element"):
        build_model(m, P, 1, "tet4")
    with pytest.raises(SoftbotError, match="unknown support"):
        build_model(m, P, 1, "hexs2", support="pinned")
    with pytest.raises(SoftbotError, match="refinement"):
        build_model(m, P, 0, "hexs2")


def test_lattice_against_fem_on_a_small_bimorph():
    # 8x4x4 block, lower half (z < 2) active, physical preset, mass_spring engine through the
    # public Simulator. Measured against FE at n = 1 (n = 2 differs by 1%): sag -5.7%, actuated
    # z (the largest component) -9.1%, actuated elongation x -1.1%. The corner lattice has one
    # cell per voxel, so a section only 4 voxels deep is over-stiff in bending as linear
    # elements are (on the 8-deep 20x8x8 block it is 1.2% stiff); elongation is not bending.
    mats = np.full((8, 4, 4), PASSIVE, np.uint8)
    mats[:, :, :2] = ACTIVE
    m = Morphology(mats, name="bimorph_8x4x4")
    fem = fem_quantities(m, P, 1, "hexs2")
    proj, _ = project_quantities({"b": m}, P, "mass_spring", quantities=("sag_z", "actuated_tip"))
    proj = proj["b"]
    sag_err = proj["sag_z"] / fem["sag_z"] - 1
    bend_err = proj["actuated_tip"][2] / fem["actuated_tip"][2] - 1
    assert -0.10 < sag_err < 0.0
    assert -0.14 < bend_err < 0.0
    assert proj["actuated_tip"][0] == pytest.approx(fem["actuated_tip"][0], rel=0.02)
    assert abs(fem["actuated_tip"][2]) > abs(fem["actuated_tip"][0])   # the bend is the largest


def test_benchmark_rejects_unknown_case(capsys):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from validate_fem import main

    assert main(["--cases", "no_such_sam", "--engines", "none"]) == 2
    assert main(["--engines", "voxelyze", "--cases", "block"]) == 2
    assert main(["--engines", "lattice_linear", "--nodes-per-edge", "0", "--cases", "block"]) == 2
    assert main(["--engines", "lattice_linear", "--nodes-per-edge", "1,x", "--cases",
                 "block"]) == 2
    assert main(["--engines", "none", "--poisson-ratio", "0.5", "--cases", "block"]) == 2
    assert main(["--engines", "none", "--refinements", "1,x", "--cases", "block"]) == 2
    assert main(["--engines", "lattice_linear", "--volumetric", "maybe", "--cases",
                 "block"]) == 2
    assert main(["--engines", "lattice_linear", "--volumetric", "on", "--poisson-ratio", "0.2",
                 "--cases", "block"]) == 2      # the volumetric term needs nu >= 1/4
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 8 and all(line.startswith("error: ") for line in err)


def test_benchmark_takes_fe_values_from_an_earlier_output(tmp_path, capsys):
    """--fem-from: the FE series of a JSON output (here the committed one) are reported as
    they are, without solving; an unreadable file or another preset's values are one-line
    errors."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from validate_fem import main
    committed = Path(__file__).resolve().parents[1] / "results" / "validation" / "fem.json"
    assert main(["--fem-from", str(committed), "--engines", "none", "--cases", "catheter_1",
                 "--refinements", "1,2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    ref = json.loads(committed.read_text())["fem"]["catheter_1"]
    assert out["fem"]["catheter_1"] == ref and out["wall_s"] < 5.0
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["--fem-from", str(bad), "--engines", "none", "--cases", "block"]) == 2
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"preset": "paper", "fem": {}}))
    assert main(["--fem-from", str(other), "--engines", "none", "--cases", "block"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "cannot read FE values" in err[0] and "'paper'" in err[1]


def test_benchmark_refines_each_case_until_it_converges(capsys):
    """--until: a case is refined only while its quantities still change by 1% or more (the
    committed FE series: catheter_2 stops at n = 2, catheter_3 goes on to n = 3), without
    solving anything the committed file holds; a Poisson ratio other than the file's is a
    one-line error."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from validate_fem import fem_change, main
    committed = Path(__file__).resolve().parents[1] / "results" / "validation" / "fem.json"
    ref = json.loads(committed.read_text())["fem"]
    assert fem_change(ref["catheter_2"][1], ref["catheter_2"][0]) < 0.01
    assert fem_change(ref["catheter_3"][1], ref["catheter_3"][0]) >= 0.01
    assert main(["--fem-from", str(committed), "--engines", "none", "--cases",
                 "catheter_2,catheter_3", "--refinements", "1,2,3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["n"] for r in out["fem"]["catheter_2"]] == [1, 2]
    assert [r["n"] for r in out["fem"]["catheter_3"]] == [1, 2, 3]
    assert fem_change(out["fem"]["catheter_3"][2], out["fem"]["catheter_3"][1]) < 0.01
    assert out["wall_s"] < 5.0
    assert main(["--fem-from", str(committed), "--engines", "none", "--cases", "block",
                 "--poisson-ratio", "0.25"]) == 2
    assert "Poisson ratio" in capsys.readouterr().err


def test_richardson_extrapolation_recovers_a_power_law():
    """The benchmark's extrapolation of the last three refinements: v(n) = 3 - 0.7 n^-1.6 at
    n = 1, 2, 3 gives back p = 1.6 and the limit 3; changes that do not shrink give None."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from validate_fem import extrapolate

    p, limit = extrapolate([3 - 0.7 * n ** -1.6 for n in (1, 2, 3)], [1, 2, 3])
    assert p == pytest.approx(1.6, rel=1e-9) and limit == pytest.approx(3.0, rel=1e-12)
    assert extrapolate([1.0, 1.1, 1.0], [1, 2, 3]) == (None, None)
    assert extrapolate([1.0, 1.1, 1.3], [1, 2, 3]) == (None, None)      # growing changes
